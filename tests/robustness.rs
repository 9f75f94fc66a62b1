//! Stiff and extreme scenes through every estimator and backend (issue 8, docs/robustness.md):
//! optical thickness 1e-8..1e4, albedo 0 and 1, |g| -> 1, radii from 1e-9 to 1e6 times the
//! scene, one photon and k > n, scenes offset by 1e6 and scaled by 1e-6, cameras and lights on
//! and inside surfaces, zero-power lights, degenerate triangles, coincident photons; and the
//! accumulation and far-photon precision of the beam estimate.
//!
//! Every render asserts a finite, non-negative image with no dropped sample
//! (`non_finite_samples == 0`: the renderer drops NaN samples, so a finite image alone would
//! hide them); where an answer is known it is checked with the tolerance a well-conditioned
//! case gets. Images are 8x8 with a few thousand photons so the whole file runs in seconds.

mod common;

use std::path::Path;

use beamrad::camera::Camera;
use beamrad::embree::Device;
use beamrad::estimate::maps::PhotonDiscs;
use beamrad::estimate::Counters;
use beamrad::image::Image;
use beamrad::math::{exp, powf, Ray, Vec3};
use beamrad::photon::disc::disc_hit;
use beamrad::photon::map::{Photon, PhotonMap};
use beamrad::render::{render, render_pixels, Prepared, RenderOptions};
use beamrad::rng::{Domain, Rng};
use beamrad::sampler::Sampler;
use beamrad::scene::{parse_str, Backend, LightDesc, Override, Scene};
use beamrad::stats::Stats;
use common::{mean_and_stderr, single_scatter_quadrature};

/// Every estimator, and both gathering backends of the beam estimate.
const VARIANTS: [(&str, &str); 4] = [
    ("path", "bbh"),
    ("conventional", "bbh"),
    ("beam", "bbh"),
    ("beam", "embree"),
];

fn overrides(list: &[(&str, String)]) -> Vec<Override> {
    list.iter()
        .map(|(k, v)| Override {
            key: k.to_string(),
            value: v.clone(),
        })
        .collect()
}

fn parse(text: &str, set: &[(&str, String)]) -> Scene {
    parse_str(text, Path::new("robustness.toml"), &overrides(set))
        .unwrap_or_else(|e| panic!("{e}\n{text}"))
}

fn options() -> RenderOptions<'static> {
    RenderOptions {
        threads: Some(2),
        ..Default::default()
    }
}

/// Renders and checks the invariant every render keeps: finite, non-negative, nothing dropped.
fn render_checked(scene: &Scene, label: &str) -> (Image, Stats) {
    let out = render(scene, &options()).unwrap_or_else(|e| panic!("{label}: {e}"));
    assert_eq!(
        out.stats.non_finite_samples, 0,
        "{label}: samples came out NaN/inf/negative and were dropped"
    );
    for (i, p) in out.image.pixels.iter().enumerate() {
        assert!(
            p.is_finite() && p.min_element() >= 0.0,
            "{label}: pixel {i} = {p}"
        );
    }
    (out.image, out.stats)
}

/// `text` rendered by every estimator and backend.
fn render_all(text: &str, set: &[(&str, String)], label: &str) -> Vec<(String, Image)> {
    VARIANTS
        .iter()
        .map(|(est, backend)| {
            let mut s = set.to_vec();
            s.push(("integrator.estimator", format!("\"{est}\"")));
            s.push(("integrator.backend", format!("\"{backend}\"")));
            let scene = parse(text, &s);
            let name = format!("{label} [{est}/{backend}]");
            let (image, _) = render_checked(&scene, &name);
            (name, image)
        })
        .collect()
}

fn mean(image: &Image) -> f64 {
    image.pixels.iter().map(|p| p.x as f64).sum::<f64>() / image.pixels.len() as f64
}

/// A slab `z in [-0.5, 0.5]` of optical thickness `tau` (along the axis) and albedo `albedo`
/// between the camera and an emitter of radiance 2 (the only light).
fn slab(tau: f64, albedo: f64, max_depth: u32) -> String {
    let ss = tau * albedo;
    let sa = tau - ss;
    format!(
        r#"
[render]
width = 8
height = 8
spp = 2
max_depth = {max_depth}

[camera]
from = [0, 0, -1]
to = [0, 0, 0]
fov = 20

[integrator]
volume_photons = 2000
surface_photons = 0
k = 16
step = 0.05
path_spp = 2

[[medium]]
name = "slab"
sigma_a = [{sa:e}, {sa:e}, {sa:e}]
sigma_s = [{ss:e}, {ss:e}, {ss:e}]
bounds = {{ min = [-5, -5, -0.5], max = [5, 5, 0.5] }}

[[shape]]
type = "quad"
origin = [-1, -1, 1]
edge_u = [0, 2, 0]
edge_v = [2, 0, 0]
emission = [2, 2, 2]
"#
    )
}

/// `Le exp(-tau / cos)` averaged over exactly the camera samples `render_pixels` takes.
fn slab_absorption_exact(scene: &Scene, tau: f64, spp: u32) -> Vec<f64> {
    let (w, h) = (scene.render.width, scene.render.height);
    let camera = Camera::new(&scene.camera, w, h);
    (0..w as u64 * h as u64)
        .map(|pixel| {
            let (i, j) = (pixel % w as u64, pixel / w as u64);
            (0..spp)
                .map(|s| {
                    let mut sampler =
                        Sampler::pixel(scene.render.seed, Domain::Camera, pixel, s, spp);
                    let (dx, dy) = sampler.next_2d();
                    let ray = camera.ray(i as f32 + dx, j as f32 + dy);
                    2.0 * exp(-tau / ray.dir.z as f64)
                })
                .sum::<f64>()
                / spp as f64
        })
        .collect()
}

#[test]
fn optical_thickness_from_1e_minus_8_to_1e4_absorbing() {
    for tau in [1e-8, 1e-4, 1.0, 10.0, 100.0, 1e4] {
        let text = slab(tau, 0.0, 4);
        let exact = slab_absorption_exact(&parse(&text, &[]), tau, 2);
        for (label, image) in render_all(&text, &[], &format!("tau = {tau:e}, albedo 0")) {
            for (p, e) in image.pixels.iter().zip(&exact) {
                let got = p.x as f64;
                assert!(
                    (got - e).abs() <= 2e-6 * e + 1e-30,
                    "{label}: {got} vs exp(-tau/cos) = {e}"
                );
            }
        }
    }
}

#[test]
fn optical_thickness_from_1e_minus_8_to_1e4_conservative_with_deep_paths() {
    // Albedo 1 and max_depth = 1000: Russian roulette alone ends camera paths and photon paths.
    for tau in [1e-8, 1e-4, 1.0, 100.0, 1e4] {
        let text = slab(tau, 1.0, 1000);
        let images = render_all(&text, &[], &format!("tau = {tau:e}, albedo 1"));
        for (label, image) in &images {
            let m = mean(image);
            if tau <= 1e-4 {
                // Thin: the emitter's transmittance plus a scattered part of order tau.
                assert!((m - 2.0).abs() < 2.0 * 5.0 * tau + 1e-6, "{label}: {m}");
            }
            if label.contains("path") {
                // Only one source, of radiance 2, and no surface: radiance never exceeds it.
                // The estimate's mean may exceed it, by noise, by at most what single
                // scattering along the rays can add in a thin slab (tau times the source):
                // the equiangular samples add that to every camera sample, while the light
                // scattering removes shows only in the rare samples whose free flight ends in
                // the slab.
                assert!(m <= 2.0 * (1.0 + tau.min(1e-3) + 1e-6), "{label}: {m}");
            }
        }
    }
}

/// Single scattering from a point light in an infinite medium (scenes/single-scatter.toml),
/// translated by `offset` and scaled by `scale` (coefficients / scale, intensity * scale^2, so
/// the radiance along corresponding rays is unchanged).
fn single_scatter(offset: f64, scale: f64, g: f64, extra_light: &str) -> String {
    let p = |x: f64, y: f64, z: f64| {
        format!(
            "[{:?}, {:?}, {:?}]",
            offset + scale * x,
            offset + scale * y,
            offset + scale * z
        )
    };
    let (sa, ss, i) = (0.05 / scale, 0.25 / scale, 4.0 * scale * scale);
    format!(
        r#"
[render]
width = 8
height = 8
spp = 1
max_depth = 1

[camera]
from = {from}
to = {to}
fov = 50

[integrator]
volume_photons = 20000
surface_photons = 0
k = 32
step = {step:?}
path_spp = 2

[scene]
medium = "fog"

[[medium]]
name = "fog"
sigma_a = [{sa:?}, {sa:?}, {sa:?}]
sigma_s = [{ss:?}, {ss:?}, {ss:?}]
g = {g:?}
{extra_light}
[[light]]
type = "point"
position = {light}
intensity = [{i:?}, {i:?}, {i:?}]
"#,
        from = p(0.0, 0.0, -3.0),
        to = p(0.0, 0.0, 0.0),
        light = p(0.3, 1.6, 0.5),
        step = 0.1 * scale,
    )
}

fn point_light(scene: &Scene) -> Vec3 {
    scene
        .lights
        .iter()
        .rev()
        .find_map(|l| match l {
            LightDesc::Point { position, .. } => Some(*position),
            _ => None,
        })
        .expect("a point light")
}

/// Camera rays of the single-scattering scene toward points given in its unscaled frame.
fn scatter_rays(scene: &Scene, offset: f64, scale: f64) -> Vec<Ray> {
    let cam = scene.camera.from;
    [
        (0.0, 0.0, 0.0),
        (0.3, 1.2, 0.0),
        (-0.8, 0.4, 0.0),
        (0.9, -0.9, 0.0),
    ]
    .iter()
    .map(|&(x, y, z)| {
        let t = glam::DVec3::new(x, y, z) * scale + glam::DVec3::splat(offset);
        Ray::new(cam, (t - cam.as_dvec3()).normalize().as_vec3())
    })
    .collect()
}

fn quadrature(scene: &Scene, ray: &Ray) -> f64 {
    let m = &scene.media[0];
    let intensity = match scene.lights.last() {
        Some(LightDesc::Point { intensity, .. }) => intensity.x as f64,
        _ => unreachable!(),
    };
    single_scatter_quadrature(
        ray,
        point_light(scene),
        intensity,
        m.sigma_s.x as f64,
        (m.sigma_s.x + m.sigma_a.x) as f64,
        m.g as f64,
    )
}

/// The `path` estimate along each ray (`n` samples) against the quadrature: z-scores.
fn path_z_scores(scene: &Scene, rays: &[Ray], n: usize) -> Vec<f64> {
    let mut s = scene.clone();
    s.integrator.estimator = beamrad::scene::EstimatorKind::Path;
    let prepared = Prepared::new(s, &options()).unwrap();
    let mut c = Counters::default();
    rays.iter()
        .enumerate()
        .map(|(k, ray)| {
            let samples: Vec<f64> = (0..n)
                .map(|i| {
                    let l = prepared.radiance(*ray, (k * n + i) as u64, &mut c);
                    assert!(l.is_finite() && l.min_element() >= 0.0);
                    l.x as f64
                })
                .collect();
            let (m, se) = mean_and_stderr(&samples);
            (m - quadrature(scene, ray)) / se.max(1e-300)
        })
        .collect()
}

/// The beam estimate along each ray, relative error against the quadrature.
fn beam_errors(scene: &Scene, rays: &[Ray], backend: Backend) -> Vec<f64> {
    let mut s = scene.clone();
    s.integrator.estimator = beamrad::scene::EstimatorKind::Beam;
    s.integrator.backend = backend;
    let prepared = Prepared::new(s, &options()).unwrap();
    let mut c = Counters::default();
    rays.iter()
        .map(|ray| {
            let l = prepared
                .beam_radiance(ray, 0.0, f32::INFINITY, &mut c)
                .expect("photon discs");
            assert!(l.is_finite() && l.min_element() >= 0.0);
            l.x as f64 / quadrature(scene, ray) - 1.0
        })
        .collect()
}

#[test]
fn extreme_anisotropy_g_to_plus_minus_one() {
    for g in [0.999, -0.999, 0.999_999, -0.999_999] {
        let text = single_scatter(0.0, 1.0, g, "");
        render_all(&text, &[], &format!("g = {g}"));
        // The reference against the quadrature: the same 4-sigma test as g = 0.
        let scene = parse(&text, &[]);
        let rays = scatter_rays(&scene, 0.0, 1.0);
        for (k, z) in path_z_scores(&scene, &rays, 4000).iter().enumerate() {
            assert!(z.abs() < 4.0, "g = {g}, ray {k}: path is {z:.2} sigma off");
        }
    }
}

/// Renders the shifted/scaled single-scattering scene by every estimator, checks `path`
/// against the quadrature (the 4-sigma test of the unshifted scene) and returns the beam
/// estimate's relative errors per backend next to the unshifted scene's.
fn shifted_scene_errors(offset: f64, scale: f64) -> Vec<(Backend, Vec<f64>, Vec<f64>)> {
    let base = parse(&single_scatter(0.0, 1.0, 0.3, ""), &[]);
    let base_rays = scatter_rays(&base, 0.0, 1.0);
    let text = single_scatter(offset, scale, 0.3, "");
    let label = format!("offset {offset:e}, scale {scale:e}");
    render_all(&text, &[], &label);
    let scene = parse(&text, &[]);
    let rays = scatter_rays(&scene, offset, scale);
    for (k, z) in path_z_scores(&scene, &rays, 4000).iter().enumerate() {
        assert!(z.abs() < 4.0, "{label}, ray {k}: path is {z:.2} sigma off");
    }
    [Backend::Bbh, Backend::Embree]
        .into_iter()
        .map(|b| {
            let e0 = beam_errors(&base, &base_rays, b);
            let e = beam_errors(&scene, &rays, b);
            eprintln!("{label} {b:?}: beam relative errors {e:.4?}, unshifted {e0:.4?}");
            (b, e, e0)
        })
        .collect()
}

#[test]
fn scaled_by_1e_minus_6_matches_the_unit_scene() {
    for (backend, e, e0) in shifted_scene_errors(0.0, 1e-6) {
        for (k, (e, e0)) in e.iter().zip(&e0).enumerate() {
            // The same photons (same random streams), every length times 1e-6: the same
            // error as the unit scene to f32 rounding.
            assert!(
                (e - e0).abs() < 1e-4,
                "{backend:?}, ray {k}: relative error {e:.6} vs {e0:.6} unscaled"
            );
        }
    }
}

#[test]
fn offset_by_1e6_path_reference_and_every_estimator() {
    // `path` is checked against the quadrature inside; the beam errors in the test below.
    shifted_scene_errors(1e6, 1.0);
}

#[test]
fn offset_by_1e6_beam_matches_the_unshifted_scene() {
    for (backend, e, e0) in shifted_scene_errors(1e6, 1.0) {
        for (k, (e, e0)) in e.iter().zip(&e0).enumerate() {
            // Positions at 1e6 are rounded to 1/16 in f32, which moves each photon and so the
            // k-NN radii (and undoes the evenness of the quasi-random photons): the error
            // stays at the level of the estimator's own noise with 20000 photons (|e0| up to
            // 0.05 measured), below 8% and within 10 points of the unshifted one.
            assert!(
                e.abs() < 0.08 && (e - e0).abs() < 0.1,
                "{backend:?}, ray {k}: relative error {e:.4} vs {e0:.4} unshifted"
            );
        }
    }
}

/// Fixed photon radii from 1e-9 to 1e6 times the scene's size.
#[test]
fn fixed_radii_from_1e_minus_9_to_1e6_times_the_scene() {
    let text = single_scatter(0.0, 1.0, 0.0, "");
    let size = 3.7; // the extent of the scene (camera to light)
    for f in [1e-9, 1e-6, 1e-3, 0.1, 1.0, 1e3, 1e6] {
        let set = [
            ("integrator.radius", format!("{:e}", f * size)),
            ("integrator.volume_photons", "500".to_string()),
            ("integrator.step", "0.5".to_string()),
        ];
        let images = render_all(&text, &set, &format!("radius {f:e} x scene"));
        if f <= 1e-6 {
            // Discs far smaller than a pixel's ray spacing: nothing (or almost nothing) is hit.
            for (label, image) in images.iter().filter(|(l, _)| l.contains("beam")) {
                assert!(mean(image) < 1e-3, "{label}: {}", mean(image));
            }
        }
    }
}

#[test]
fn one_photon_and_k_beyond_the_photon_count() {
    let text = single_scatter(0.0, 1.0, 0.0, "");
    for (n, k) in [(1, 1), (1, 50), (3, 1000), (50, 4_000_000)] {
        let set = [
            ("integrator.volume_photons", n.to_string()),
            ("integrator.k", k.to_string()),
        ];
        render_all(&text, &set, &format!("{n} photons, k = {k}"));
    }
    // Surface photons: one, and k beyond it.
    let text = common_box_scene("[0, 1.5, 0]", "[0, 1, -3.5]", "");
    let set = [
        ("integrator.surface_photons", "1".to_string()),
        ("integrator.volume_photons", "1".to_string()),
        ("integrator.k", "64".to_string()),
    ];
    render_all(&text, &set, "one surface photon");
}

/// A closed diffuse box `[-1, 1] x [0, 2] x [-1, 1]` in fog, with a point light and camera
/// placed by the caller.
fn common_box_scene(light: &str, camera: &str, extra: &str) -> String {
    format!(
        r#"
[render]
width = 8
height = 8
max_depth = 6

[camera]
from = {camera}
to = [0, 1, 0]
fov = 60

[integrator]
volume_photons = 2000
surface_photons = 1000
k = 16
step = 0.1
path_spp = 2

[scene]
medium = "fog"

[[medium]]
name = "fog"
sigma_a = [0.05, 0.05, 0.05]
sigma_s = [0.3, 0.3, 0.3]

[[material]]
name = "white"
type = "diffuse"
reflectance = [0.7, 0.7, 0.7]

[[shape]]
type = "box"
min = [-1, 0, -1]
max = [1, 2, 1]
material = "white"
{extra}
[[light]]
type = "point"
position = {light}
intensity = [5, 5, 5]
"#
    )
}

#[test]
fn cameras_and_lights_on_and_inside_surfaces() {
    // Light inside the closed box, camera outside: no light can reach the camera.
    let text = common_box_scene("[0, 1, 0]", "[0, 1, -3.5]", "");
    for (label, image) in render_all(&text, &[], "light sealed in a box") {
        if label.contains("path") {
            assert_eq!(mean(&image), 0.0, "{label}: light escaped a closed box");
        } else {
            // Density estimation blurs across walls (radii and k-NN spheres ignore surfaces):
            // a leak, bounded here and recorded in docs/robustness.md.
            eprintln!("{label}: leak {:.3e}", mean(&image));
            assert!(mean(&image) < 0.05, "{label}: leak {}", mean(&image));
        }
    }
    // Camera inside the box with the light: lit interior, finite.
    let text = common_box_scene("[0.3, 1.5, 0.2]", "[0, 1, -0.5]", "");
    for (label, image) in render_all(&text, &[], "camera inside the box") {
        assert!(mean(&image) > 0.0, "{label}: the lit interior is black");
    }
    // Light exactly on the box's ceiling, camera exactly on its front face.
    for (light, camera) in [
        ("[0, 2, 0]", "[0, 1, -3.5]"),
        ("[0.2, 1, 0.1]", "[0, 1, -1]"),
        ("[1, 2, 1]", "[0, 1, -1]"),
    ] {
        let text = common_box_scene(light, camera, "");
        render_all(&text, &[], &format!("light {light}, camera {camera}"));
    }
}

#[test]
fn zero_power_light_beside_a_non_zero_one() {
    let zero = "[[light]]\ntype = \"point\"\nposition = [0, 0, 0]\nintensity = [0, 0, 0]\n\
                [[light]]\ntype = \"spot\"\nposition = [0, 1, 0]\nto = [0, 0, 0]\n\
                intensity = [0, 0, 0]\ncone = 30\n";
    let with = parse(&single_scatter(0.0, 1.0, 0.0, zero), &[]);
    let without = parse(&single_scatter(0.0, 1.0, 0.0, ""), &[]);
    // The photon maps never choose a zero light, so the beam image is bit-identical.
    let (a, _) = render_checked(&with, "with zero lights");
    let (b, _) = render_checked(&without, "without");
    assert_eq!(a.pixels, b.pixels);
    render_all(&single_scatter(0.0, 1.0, 0.0, zero), &[], "zero lights");
    // A scene whose only lights are zero is refused by validation.
    let only_zero = single_scatter(0.0, 1.0, 0.0, "")
        .replace("intensity = [4.0, 4.0, 4.0]", "intensity = [0, 0, 0]");
    assert!(only_zero.contains("intensity = [0, 0, 0]"));
    let e = parse_str(&only_zero, Path::new("z.toml"), &[]).unwrap_err();
    assert_eq!(e.key, "light");
    assert!(e.to_string().contains("no light"), "{e}");
}

#[test]
fn degenerate_triangles() {
    let dir = tempfile::tempdir().unwrap();
    // One real triangle, one with a repeated vertex, one collinear, one with all three equal.
    std::fs::write(
        dir.path().join("degenerate.obj"),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nv 0.5 0.5 0.5\n\
         f 1 2 3\nf 1 1 2\nf 1 2 4\nf 5 5 5\n",
    )
    .unwrap();
    // Only zero-area faces: as an emitter it has no area and emits nothing.
    std::fs::write(
        dir.path().join("flat.obj"),
        "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\nf 1 1 1\n",
    )
    .unwrap();
    let extra = "[[shape]]\ntype = \"mesh\"\nfile = \"degenerate.obj\"\nmaterial = \"white\"\n\
                 emission = [1, 1, 1]\n\
                 [[shape]]\ntype = \"mesh\"\nfile = \"flat.obj\"\nmaterial = \"white\"\n\
                 emission = [1, 1, 1]\n";
    let text = common_box_scene("[0.3, 1.5, 0.2]", "[0, 1, -0.9]", extra);
    let path = dir.path().join("degenerate.toml");
    std::fs::write(&path, &text).unwrap();
    for (est, backend) in VARIANTS {
        let o = overrides(&[
            ("integrator.estimator", format!("\"{est}\"")),
            ("integrator.backend", format!("\"{backend}\"")),
        ]);
        let scene = beamrad::scene::load(&path, &o).unwrap();
        render_checked(&scene, &format!("degenerate triangles [{est}/{backend}]"));
    }
}

#[test]
fn nearly_coincident_photons_in_a_tiny_medium() {
    // A 1e-7 box of medium lit by a spot light of a 1e-6 degree cone and seen through a
    // 1e-5 degree camera: every photon lands within 1e-7 of the others, far below the
    // minimum radius (1e-6 of the scene).
    let text = r#"
[render]
width = 8
height = 8
max_depth = 2

[camera]
from = [0, -3, 0]
to = [0, 0, 0]
up = [0, 0, 1]
fov = 1e-5

[integrator]
volume_photons = 2000
surface_photons = 0
k = 8
step = 1e-9
path_spp = 2

[[medium]]
name = "speck"
sigma_a = [1e6, 1e6, 1e6]
sigma_s = [1e7, 1e7, 1e7]
bounds = { min = [-5e-8, -5e-8, -5e-8], max = [5e-8, 5e-8, 5e-8] }

[[light]]
type = "spot"
position = [0, 0, -1]
to = [0, 0, 0]
intensity = [1, 1, 1]
cone = 1e-6
"#;
    render_all(text, &[], "coincident photons");
}

#[test]
fn exactly_coincident_photons_through_every_backend() {
    let n = 500;
    let photons = vec![
        Photon {
            position: Vec3::new(0.5, 0.25, 2.0),
            direction: Vec3::Z,
            power: Vec3::ONE,
            depth: 1,
            medium: 0,
            caustic: false,
        };
        n
    ];
    let map = PhotonMap::build(&photons, 10);
    let device = Device::new().unwrap();
    for backend in [Backend::Bbh, Backend::Embree, Backend::Brute] {
        let discs = PhotonDiscs::build(&map, 0.0, 16, 4.0, backend, &device, None).unwrap();
        // k-NN radii of coincident photons are zero: the minimum radius (1e-6 * extent) wins.
        assert!(discs.radii.iter().all(|&r| r == 4e-6), "{backend:?}");
        let ray = Ray::new(Vec3::new(0.5, 0.25 + 1e-6, 0.0), Vec3::Z);
        let mut count = 0;
        discs.gather(&map, &ray, 0.0, f32::INFINITY, |_, hit| {
            assert_eq!(hit.t, 2.0);
            assert!(hit.d2 > 0.0 && hit.d2 < 16e-12);
            count += 1;
        });
        assert_eq!(count, n, "{backend:?}");
    }
}

/// The image accumulation (`render_pixels`: per-pixel f64 sums of f32 samples) over 1e8
/// contributions of magnitudes from 1e-12 to 1e12 stays within 1e-6 of a compensated f64
/// reference, where a plain f32 sum of the same values does not come close.
#[test]
fn accumulation_of_1e8_contributions_stays_within_1e_minus_6() {
    let text = single_scatter(0.0, 1.0, 0.0, "");
    let mut scene = parse(&text, &[]);
    scene.render.width = 1;
    scene.render.height = 1;
    // Its light would sit in the one pixel, whose samples would then lean toward it
    // (`beamrad::pixel`): the sum checked here is that of plain uniform samples.
    scene.lights.clear();
    let n: u32 = 100_000_000;
    let value = |sampler: &mut Sampler| -> f32 { powf(10f32, 24.0 * sampler.next_1d() - 12.0) };
    let opts = RenderOptions {
        threads: Some(1),
        ..Default::default()
    };
    let (image, _) = render_pixels(&scene, n, &opts, |_, sampler, _| {
        Vec3::splat(value(sampler))
    })
    .unwrap();
    // Reference: the same 1e8 values (same samples, after the pixel offsets), Neumaier sum.
    let (mut sum, mut comp, mut f32_sum) = (0.0f64, 0.0f64, 0.0f32);
    for s in 0..n {
        let mut sampler = Sampler::pixel(scene.render.seed, Domain::Camera, 0, s, n);
        sampler.next_2d();
        let x = value(&mut sampler);
        f32_sum += x;
        let x = x as f64;
        let t = sum + x;
        comp += if sum.abs() >= x.abs() {
            (sum - t) + x
        } else {
            (x - t) + sum
        };
        sum = t;
    }
    let reference = (sum + comp) / n as f64;
    let got = image.pixels[0].x as f64;
    assert!(
        (got / reference - 1.0).abs() < 1e-6,
        "{got} vs reference {reference}"
    );
    // The naive f32 running sum stalls once the sum dwarfs the terms.
    let naive = f32_sum as f64 / n as f64;
    assert!(
        (naive / reference - 1.0).abs() > 1e-6,
        "the f32 sum should have failed: {naive} vs {reference}"
    );
}

/// Photons 1e6 from the origin gather exactly as the same configuration near the origin: the
/// disc test works on `x - o` (exact for nearby points, Sterbenz) and never forms `|v|^2 - t^2`.
#[test]
fn far_photons_gather_exactly_as_near_ones() {
    let mut rng = Rng::new(7, Domain::Test, 0);
    // Coordinates on a 1/16 grid, so every point and its translate by 1e6 are exact in f32.
    let q = |x: f32| (x * 16.0).round() / 16.0;
    let shift = Vec3::splat(1.0e6);
    let mut checked = 0;
    for _ in 0..20_000 {
        let x = Vec3::new(
            q(8.0 * rng.next_f32() - 4.0),
            q(8.0 * rng.next_f32() - 4.0),
            q(8.0 * rng.next_f32() - 4.0),
        );
        let o = Vec3::new(q(rng.next_f32()), q(rng.next_f32()), q(rng.next_f32()));
        let w = (Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) - 0.5).normalize();
        let r2 = 4.0 * rng.next_f32();
        let near = disc_hit(o, w, 0.0, 6.0, x, r2);
        let far = disc_hit(o + shift, w, 0.0, 6.0, x + shift, r2);
        assert_eq!(near, far, "x = {x}, o = {o}, w = {w}");
        checked += near.is_some() as u32;
    }
    assert!(checked > 1000, "too few hits to mean anything: {checked}");
    // A photon 1e-3 off a ray 1e6 long: the squared distance keeps its digits.
    let h = disc_hit(
        Vec3::ZERO,
        Vec3::X,
        0.0,
        f32::INFINITY,
        Vec3::new(1.0e6, 1e-3, 0.0),
        1.0,
    )
    .unwrap();
    assert!((h.d2 / 1e-6 - 1.0).abs() < 1e-5, "d2 = {}", h.d2);

    // The same through the hierarchies: one photon map and its translate by 1e6, gathered
    // along translated rays by every backend, give the same discs and the same (t, d2).
    let photons: Vec<Photon> = (0..2000)
        .map(|_| Photon {
            position: Vec3::new(
                q(4.0 * rng.next_f32() - 2.0),
                q(4.0 * rng.next_f32() - 2.0),
                q(4.0 * rng.next_f32() - 2.0),
            ),
            direction: Vec3::Z,
            power: Vec3::ONE,
            depth: 1,
            medium: 0,
            caustic: false,
        })
        .collect();
    let far_photons: Vec<Photon> = photons
        .iter()
        .map(|p| Photon {
            position: p.position + shift,
            ..*p
        })
        .collect();
    let (near_map, far_map) = (
        PhotonMap::build(&photons, 1),
        PhotonMap::build(&far_photons, 1),
    );
    let device = Device::new().unwrap();
    for backend in [Backend::Bbh, Backend::Embree, Backend::Brute] {
        let near = PhotonDiscs::build(&near_map, 0.25, 8, 4.0, backend, &device, None).unwrap();
        let far = PhotonDiscs::build(&far_map, 0.25, 8, 4.0, backend, &device, None).unwrap();
        for k in 0..64 {
            let o = Vec3::new(
                q(rng.next_f32()) - 3.0,
                q(rng.next_f32()),
                q(rng.next_f32()),
            );
            let w = Vec3::new(
                1.0,
                0.3 * rng.next_f32() - 0.15,
                0.3 * rng.next_f32() - 0.15,
            )
            .normalize();
            let collect = |d: &PhotonDiscs, m: &PhotonMap, o: Vec3| {
                let mut v = Vec::new();
                d.gather(m, &Ray::new(o, w), 0.0, 8.0, |slot, h| {
                    v.push((m.positions()[slot as usize] - o, h.t, h.d2))
                });
                v.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.2.total_cmp(&b.2)));
                v
            };
            let a = collect(&near, &near_map, o);
            let b = collect(&far, &far_map, o + shift);
            assert_eq!(a, b, "{backend:?} ray {k}");
        }
    }
}
