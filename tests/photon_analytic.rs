//! The photon-map estimators (conventional and beam) against the single-scattering quadrature,
//! against each other, and against the `path` reference.

mod common;

use beamrad::compare::compare;
use beamrad::estimate::Counters;
use beamrad::image::Image;
use beamrad::math::Ray;
use beamrad::render::{render, Prepared, RenderOptions};
use beamrad::scene::{LightDesc, Scene};
use common::*;

/// Camera rays through the centres of an n x n grid of the scene's image.
fn grid_rays(scene: &Scene, n: u32) -> Vec<Ray> {
    let cam = beamrad::camera::Camera::new(&scene.camera, n, n);
    (0..n * n)
        .map(|i| cam.ray((i % n) as f32 + 0.5, (i / n) as f32 + 0.5))
        .collect()
}

fn quadrature(scene: &Scene, rays: &[Ray]) -> Vec<f64> {
    let m = &scene.media[0];
    let LightDesc::Point {
        position,
        intensity,
    } = scene.lights[0]
    else {
        panic!("point light expected")
    };
    rays.iter()
        .map(|r| {
            single_scatter_quadrature(
                r,
                position,
                intensity.x as f64,
                m.sigma_s.x as f64,
                (m.sigma_s.x + m.sigma_a.x) as f64,
                m.g as f64,
            )
        })
        .collect()
}

/// relMSE as cli.md defines it, and the relative bias of the mean.
fn errors(test: &[f64], reference: &[f64]) -> (f64, f64) {
    let n = test.len() as f64;
    let relmse = test
        .iter()
        .zip(reference)
        .map(|(t, r)| (t - r).powi(2) / (r * r + 1e-2))
        .sum::<f64>()
        / n;
    let bias = test.iter().sum::<f64>() / reference.iter().sum::<f64>() - 1.0;
    (relmse, bias)
}

fn estimate(scene: &Scene, rays: &[Ray]) -> Vec<f64> {
    let prepared = Prepared::new(scene.clone(), &RenderOptions::default()).unwrap();
    let mut c = Counters::default();
    rays.iter()
        .enumerate()
        .map(|(i, r)| prepared.radiance(*r, i as u64, &mut c).x as f64)
        .collect()
}

/// On the analytic scene, at 400k photons and k = 32: the beam estimate has relMSE < 1e-3, the
/// conventional one < 2e-3, both decrease from 100k to 400k photons and both have a mean bias
/// within 3%; for isotropic, forward and backward scattering.
///
/// At equal photon count and equal k the two estimates are close: measured (12x12 rays, one
/// photon map) beam 2.3e-4 / 2.6e-4 / 1.8e-4 against conventional at step 0.01
/// 1.8e-4 / 2.7e-4 / 1.5e-4 for g = 0 / 0.7 / -0.6. The beam estimate is not uniformly lower
/// here: its advantage is time (no marching; see docs/results.md) and freedom from marching
/// noise, which this smooth scene at a fine step does not show. So the test pins what holds:
/// the beam error stays within 1.3x of a fine-step conventional estimate.
#[test]
fn single_scattering_beam_and_conventional_converge_to_quadrature() {
    for g in ["0.0", "0.7", "-0.6"] {
        let base = load(
            "single-scatter.toml",
            &[("medium.0.g", g), ("integrator.k", "32")],
        );
        let rays = grid_rays(&base, 12);
        let exact = quadrature(&base, &rays);
        let mut results = Vec::new();
        for est in ["beam", "conventional"] {
            let mut row = Vec::new();
            for n in ["100000", "400000"] {
                let scene = load(
                    "single-scatter.toml",
                    &[
                        ("medium.0.g", g),
                        ("integrator.k", "32"),
                        ("integrator.estimator", est),
                        ("integrator.volume_photons", n),
                    ],
                );
                let (relmse, bias) = errors(&estimate(&scene, &rays), &exact);
                eprintln!(
                    "g = {g:>4} {est:>12} {n:>6} photons: relMSE {relmse:.3e}, bias {:+.2}%",
                    100.0 * bias
                );
                row.push((relmse, bias));
            }
            results.push(row);
        }
        let (beam, conv) = (&results[0], &results[1]);
        assert!(
            beam[1].0 < 1e-3,
            "g = {g}: beam relMSE {:.3e} at 400k",
            beam[1].0
        );
        assert!(
            conv[1].0 < 2e-3,
            "g = {g}: conventional relMSE {:.3e} at 400k",
            conv[1].0
        );
        assert!(
            beam[1].0 < beam[0].0,
            "g = {g}: beam relMSE does not decrease with photon count"
        );
        assert!(
            conv[1].0 < conv[0].0,
            "g = {g}: conventional relMSE does not decrease with photon count"
        );
        assert!(
            beam[1].1.abs() < 0.03 && conv[1].1.abs() < 0.03,
            "g = {g}: bias beam {:.3} conventional {:.3}",
            beam[1].1,
            conv[1].1
        );
        assert!(
            beam[1].0 < 1.3 * conv[1].0,
            "g = {g}: beam {:.3e} against conventional {:.3e}",
            beam[1].0,
            conv[1].0
        );
    }
}

/// With a fixed radius on the same photon map, the conventional estimate's marching limit
/// (step -> 0) of `sum_j p Phi_j / (4/3 pi R^3)` integrated along the ray equals the beam
/// estimate with the kernel that integrates the sphere's chord:
/// `integral over t of 1_{|x_t - x_j| < R} / (4/3 pi R^3) dt = 2 sqrt(R^2 - d^2) / (4/3 pi R^3)`,
/// whose disc integral is 1. Its mean over the disc equals the constant kernel's `1 / (pi R^2)`,
/// so on a smooth photon density the two estimates agree up to noise; we check agreement
/// of image means to 1% and per-ray relMSE against each other below 2e-3.
#[test]
fn beam_equals_conventional_in_the_small_step_limit_with_fixed_radius() {
    let set = |est: &'static str| {
        load(
            "single-scatter.toml",
            &[
                ("integrator.estimator", est),
                ("integrator.radius", "0.15"),
                ("integrator.step", "0.002"),
                ("integrator.volume_photons", "200000"),
            ],
        )
    };
    let rays = grid_rays(&set("beam"), 8);
    let beam = estimate(&set("beam"), &rays);
    let conv = estimate(&set("conventional"), &rays);
    let (relmse, bias) = errors(&conv, &beam);
    eprintln!(
        "conventional vs beam, fixed radius: relMSE {relmse:.3e}, bias {:+.3}%",
        100.0 * bias
    );
    assert!(bias.abs() < 0.01, "mean differs by {:.3}%", 100.0 * bias);
    assert!(relmse < 2e-3, "relMSE {relmse:.3e}");
}

/// Multiple scattering in the smoky box: the beam estimate (and the conventional one) against
/// a `path` reference. The tolerance, relMSE < 0.02 on a 32x32 image, is set by the
/// reference's own noise (a path-traced glass caustic in smoke at 2048 spp) and the
/// photon-map blur at 200k photons; a missing or doubled light transport term (e.g. double
/// counted direct light, a wrong sigma_s convention) gives relMSE > 0.1 and a bias > 10%.
#[test]
fn smoky_box_multiple_scattering_matches_path_reference() {
    let small = [("render.width", "32"), ("render.height", "32")];
    let with = |extra: &[(&'static str, &'static str)]| {
        let mut o = small.to_vec();
        o.extend_from_slice(extra);
        load("smoky-box.toml", &o)
    };
    let opts = RenderOptions::default();
    let reference = render(
        &with(&[
            ("integrator.estimator", "path"),
            ("integrator.path_spp", "2048"),
        ]),
        &opts,
    )
    .unwrap()
    .image;
    let photons = [
        ("integrator.volume_photons", "200000"),
        ("integrator.surface_photons", "100000"),
        ("render.spp", "16"),
    ];
    for est in ["beam", "conventional"] {
        let mut o = photons.to_vec();
        o.push(("integrator.estimator", est));
        let image: Image = render(&with(&o), &opts).unwrap().image;
        let e = compare(&image, &reference, None).unwrap();
        eprintln!(
            "{est}: relMSE {:.3e}, bias {:+.2}%",
            e.relmse,
            100.0 * e.relative_bias
        );
        assert!(e.relmse < 0.02, "{est}: relMSE {:.3e}", e.relmse);
        assert!(
            e.relative_bias.abs() < 0.05,
            "{est}: bias {:.3}",
            e.relative_bias
        );
    }
}
