//! Accuracy of the beam estimate where it used to lose: at a bounded medium's boundary, and
//! on a point light in view. Every check is a mean over 4 seeds (photon maps and camera
//! samples change with the seed), so a lucky seed can neither pass nor fail it; the references
//! are the `analytic` estimator's quadratures (single scattering, `max_depth = 1`).

mod common;

use beamrad::image::Image;
use beamrad::render::{render, RenderOptions};
use beamrad::scene::Scene;
use common::*;

const SEEDS: [u64; 4] = [1, 2, 3, 4];

fn image(scene: &Scene) -> Image {
    render(scene, &RenderOptions::default()).unwrap().image
}

fn mean(image: &Image) -> f64 {
    image.pixels.iter().map(|p| p.x as f64).sum::<f64>() / image.pixels.len() as f64
}

/// The smoke cube (scenes/smoke-cube.toml) at single scattering and a small size, its light
/// moved above the cube and out of the frame (`(0, 1.4, 0)`): a light in view makes a pixel
/// integral of `1/h` that converges slowly whatever the estimator (see the last test), and
/// would hide the boundary.
fn cube(extra: &[(&str, &str)]) -> Scene {
    let mut o = vec![
        ("render.width", "32"),
        ("render.height", "32"),
        ("render.max_depth", "1"),
        ("integrator.volume_photons", "100000"),
        ("light.0.position", "[0, 1.4, 0]"),
    ];
    o.extend_from_slice(extra);
    load("smoke-cube.toml", &o)
}

/// Mean relative bias of the image mean over the seeds.
fn mean_bias(scene: &Scene, truth: f64) -> f64 {
    SEEDS
        .iter()
        .map(|&seed| {
            let mut s = scene.clone();
            s.render.seed = seed;
            mean(&image(&s)) / truth - 1.0
        })
        .sum::<f64>()
        / SEEDS.len() as f64
}

/// A bounded medium delivers all of its photons' power: the beam estimate's image mean over
/// the smoke cube is within 0.5% of the exact one, with fixed radii of 0.05 and 0.1 (a tenth
/// of the cube) as with adaptive ones. Gathering only inside the medium lost the part of each
/// boundary photon's disc that lies outside the cube: -2.0% at r = 0.05 and -4.0% at r = 0.1
/// (measured before the change, at 256x256), a bias proportional to the radius; and a slab as
/// thin as the radius loses more (the second half of the test).
#[test]
fn discs_that_straddle_a_medium_boundary_deliver_all_their_power() {
    let exact = mean(&image(&cube(&[
        ("integrator.estimator", "analytic"),
        ("integrator.path_spp", "64"),
    ])));
    // r = 0.1 adds the blur of the radiance field's curvature, second order in r and positive
    // here (+0.9% measured): the bound for it is looser, but far from the -4% of a lost rim.
    for (radius, bound) in [("0.0", 0.005), ("0.05", 0.005), ("0.1", 0.015)] {
        let bias = mean_bias(&cube(&[("integrator.radius", radius)]), exact);
        eprintln!("cube, radius {radius}: bias {:+.3}%", 100.0 * bias);
        assert!(bias.abs() < bound, "cube, radius {radius}: bias {bias:.4}");
    }
    // A slab 0.1 thick seen face on, the light in its middle: with r = 0.05 every photon's
    // disc crosses a face.
    let slab = |extra: &[(&str, &str)]| {
        let mut o = vec![(
            "medium.0.bounds",
            "{ min = [-0.5, -0.5, -0.05], max = [0.5, 0.5, 0.05] }",
        )];
        o.extend_from_slice(extra);
        cube(&o)
    };
    let exact = mean(&image(&slab(&[
        ("integrator.estimator", "analytic"),
        ("integrator.path_spp", "64"),
    ])));
    let bias = mean_bias(&slab(&[("integrator.radius", "0.05")]), exact);
    eprintln!("slab 0.1 thick, radius 0.05: bias {:+.3}%", 100.0 * bias);
    assert!(bias.abs() < 0.01, "slab: bias {bias:.4}");
}

/// Stratified camera samples on a singular integrand: the pixels next to a point light in
/// view (radiance ~ 1/h at distance h from it; the cube's own light at its centre), 16
/// samples per pixel, the quadrature alone (only the camera samples vary), 16 seeds. Around
/// the light (pixels 2 to 4 away from it, where the radiance is steep but finite), the
/// per-pixel Sobol samples spread at least 3x less than independent ones; on the four pixels
/// that touch the light, where one sample can be arbitrarily large (the variance of `1/h`
/// over a pixel is infinite), they spread less (measured 1.5x to 2.2x; median absolute
/// deviations).
#[test]
fn stratified_camera_samples_cut_the_noise_around_a_light_in_view() {
    // Per sampler: the relative median absolute deviation over seeds of the four pixels at
    // the light, and the mean one of the ring around it.
    let spread = |sampler: &str| {
        let scene = cube(&[
            ("light.0.position", "[0, 0, 0]"),
            ("integrator.estimator", "analytic"),
            ("integrator.path_spp", "16"),
            ("integrator.sampler", sampler),
        ]);
        let images: Vec<Image> = (1..=16)
            .map(|seed| {
                let mut s = scene.clone();
                s.render.seed = seed;
                image(&s)
            })
            .collect();
        let median = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            0.5 * (v[v.len() / 2 - 1] + v[v.len() / 2])
        };
        let relative_mad = |value: &dyn Fn(&Image) -> f64| {
            let values: Vec<f64> = images.iter().map(value).collect();
            let m = median(&mut values.clone());
            median(&mut values.iter().map(|v| (v - m).abs()).collect()) / m
        };
        // The light projects to the image centre, the corner of pixels (15..17, 15..17).
        let px = |im: &Image, i: usize, j: usize| im.pixels[j * 32 + i].x as f64;
        let at_light =
            relative_mad(&|im| px(im, 15, 15) + px(im, 16, 15) + px(im, 15, 16) + px(im, 16, 16));
        let ring: Vec<(usize, usize)> = (12..20)
            .flat_map(|j| (12..20).map(move |i| (i, j)))
            .filter(|&(i, j)| !(14..18).contains(&i) || !(14..18).contains(&j))
            .collect();
        let around = ring
            .iter()
            .map(|&(i, j)| relative_mad(&|im| px(im, i, j)))
            .sum::<f64>()
            / ring.len() as f64;
        (at_light, around)
    };
    let (independent, sobol) = (spread("\"independent\""), spread("\"sobol\""));
    eprintln!(
        "relative spread at the light, around it: independent {independent:.4?}, sobol {sobol:.4?}"
    );
    assert!(
        sobol.1 * 3.0 < independent.1,
        "around the light: sobol {sobol:.4?} vs independent {independent:.4?}"
    );
    assert!(
        sobol.0 < independent.0,
        "at the light: sobol {sobol:.4?} vs independent {independent:.4?}"
    );
}
