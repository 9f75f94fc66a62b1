//! Final gathering (`integrator.final_gather`, src/estimate/gather.rs) against known answers:
//! a closed diffuse box that glows (the furnace: every radiance is known in closed form, and
//! each `max_depth` gives another), and a smoky Cornell box against the `path` reference.

mod common;

use beamrad::image::{Crop, Image};
use beamrad::render::{render, render_region, RenderOptions, RenderOutput};
use beamrad::scene::Scene;
use common::*;

fn run(scene: &Scene, threads: Option<usize>) -> RenderOutput {
    let options = RenderOptions {
        threads,
        ..RenderOptions::default()
    };
    render(scene, &options).unwrap_or_else(|e| panic!("{e}"))
}

fn mean(image: &Image) -> f64 {
    let sum: f64 = image
        .pixels
        .iter()
        .map(|p| p.as_dvec3().element_sum())
        .sum();
    sum / (3 * image.pixels.len()) as f64
}

/// Reflectance of every wall of the furnace.
const RHO: f64 = 0.5;

/// A closed 2 x 2 x 2 box of six inward-facing quads, each diffuse with reflectance `RHO` and
/// emitting radiance 1, seen from inside: every radiance in it is `sum_{d=0}^{max_depth}
/// RHO^d` (emission seen after `d` bounces, `d` up to `max_depth`), whatever the point and
/// direction, since a uniformly bright closed enclosure irradiates every point with `pi L`.
/// The camera sees the middle of the back wall only: next-event estimation to the adjacent
/// walls is heavy-tailed near an edge (`1 / d^2`), which would make the test a test of
/// luck (a 12x12 view of a corner at 2 spp measured +3% at `max_depth = 1` from one pixel).
fn furnace(overrides: &[(&str, &str)]) -> Scene {
    let mut text = String::from(
        r#"
[render]
width = 8
height = 8
spp = 8
max_depth = 3
[camera]
from = [0, 1, -0.8]
to = [0, 1, 1]
fov = 30
[integrator]
estimator = "beam"
volume_photons = 0
surface_photons = 60_000
k = 16
final_gather = 16
[[material]]
name = "wall"
type = "diffuse"
reflectance = [0.5, 0.5, 0.5]
"#,
    );
    // (origin, edge_u, edge_v) with edge_u x edge_v pointing into the box.
    let quads = [
        ("[-1, 0, -1]", "[0, 0, 2]", "[2, 0, 0]"), // floor, +y
        ("[-1, 2, -1]", "[2, 0, 0]", "[0, 0, 2]"), // ceiling, -y
        ("[-1, 0, 1]", "[0, 2, 0]", "[2, 0, 0]"),  // back, -z
        ("[-1, 0, -1]", "[2, 0, 0]", "[0, 2, 0]"), // front, +z
        ("[-1, 0, -1]", "[0, 2, 0]", "[0, 0, 2]"), // left, +x
        ("[1, 0, -1]", "[0, 0, 2]", "[0, 2, 0]"),  // right, -x
    ];
    for (o, u, v) in quads {
        text += &format!(
            "[[shape]]\ntype = \"quad\"\norigin = {o}\nedge_u = {u}\nedge_v = {v}\nmaterial = \"wall\"\nemission = [1, 1, 1]\n"
        );
    }
    parse(&text, "furnace.toml", overrides)
}

fn furnace_truth(max_depth: u32) -> f64 {
    (0..=max_depth).map(|d| RHO.powi(d as i32)).sum()
}

/// The furnace's image mean equals the closed form at `max_depth` 2 and 3, with final
/// gathering (16 and 4 rays) and with the direct read: the depth rules of both count each path
/// once and stop where `path` stops (one event more or less is off by `RHO^3 / 1.875` = 6.7%
/// at depth 3, `RHO^2 / 1.75` = 14% at depth 2). Measured over seeds 1-6 per configuration:
/// mean relative errors within +-0.16%, standard deviations 0.27-0.48%; the tolerance, 1.5%,
/// is three of the largest deviations and far from a bounce's 6.7%.
#[test]
fn a_glowing_closed_box_has_its_closed_form_radiance() {
    for (max_depth, final_gather) in [(3u32, 16u32), (2, 16), (3, 4), (3, 0)] {
        let truth = furnace_truth(max_depth);
        let depth = max_depth.to_string();
        let gather = final_gather.to_string();
        let scene = furnace(&[
            ("render.max_depth", depth.as_str()),
            ("integrator.final_gather", gather.as_str()),
            ("render.seed", "1"),
        ]);
        let out = run(&scene, None);
        let m = mean(&out.image);
        assert!(
            (m / truth - 1.0).abs() < 0.015,
            "max_depth {max_depth}, final_gather {final_gather}: mean {m:.4}, truth {truth:.4}"
        );
        // One batch of gather rays per camera sample (every camera ray hits a diffuse wall).
        assert_eq!(out.stats.gather_rays, 8 * 8 * 8 * final_gather as u64);
        assert_eq!(out.stats.final_gather, final_gather);
    }
}

/// With the irradiance cache (`integrator.irradiance_cache`, src/estimate/cache.rs) the
/// furnace keeps its closed form: every record there holds the same irradiance, so this
/// checks the records' depth rules and the interpolation's normalisation (a weight counted
/// twice or a record of the wrong depth would be off by a bounce, 6.7% or 14%). Measured over
/// seeds 1-4 at 256 rays per record: within +-0.6% at `max_depth` 3 (at 64 rays one seed was
/// +2.5%: the gather hits' next-event estimation near the walls' edges is heavy-tailed, and
/// here 64 records serve the whole image). The gathers are the records' alone, and few first
/// hits miss every record (they read the surface map, also the closed form).
#[test]
fn the_irradiance_cache_keeps_the_furnace_closed_form() {
    for max_depth in [3u32, 2] {
        let truth = furnace_truth(max_depth);
        let depth = max_depth.to_string();
        let scene = furnace(&[
            ("render.max_depth", depth.as_str()),
            ("integrator.final_gather", "256"),
            ("integrator.irradiance_cache", "0.3"),
            ("render.seed", "1"),
        ]);
        let out = run(&scene, None);
        let m = mean(&out.image);
        assert!(
            (m / truth - 1.0).abs() < 0.015,
            "max_depth {max_depth}: mean {m:.4}, truth {truth:.4}"
        );
        let s = &out.stats;
        assert!(s.cache_records > 0);
        assert_eq!(s.gather_rays, 256 * s.cache_records);
        assert!(s.cache_misses < 8 * 8 * 8 / 20, "{} misses", s.cache_misses);
    }
}

/// Final gathering gives the same image for any thread count and any crop, bit for bit (the
/// gather rays draw from their pixel sample's split sampler, never from shared state), with
/// and without the irradiance cache (its records are placed by a pre-pass over the whole
/// image, in a fixed order, and gathered from their own streams).
#[test]
fn final_gathering_is_deterministic_across_thread_counts() {
    for (gather, cache) in [("4", "0"), ("16", "0.3")] {
        deterministic_across_threads_and_crops(gather, cache);
    }
}

fn deterministic_across_threads_and_crops(gather: &str, cache: &str) {
    let scene = load(
        "smoky-box.toml",
        &[
            ("render.width", "16"),
            ("render.height", "16"),
            ("render.spp", "2"),
            ("integrator.volume_photons", "5000"),
            ("integrator.surface_photons", "5000"),
            ("integrator.final_gather", gather),
            ("integrator.irradiance_cache", cache),
        ],
    );
    let a = run(&scene, Some(1)).image;
    let b = run(&scene, Some(2)).image;
    let c = run(&scene, Some(3)).image;
    assert!(a.pixels.iter().any(|p| p.x > 0.0));
    assert_eq!(a.pixels, b.pixels);
    assert_eq!(a.pixels, c.pixels);
    // And for a crop: its pixels are those of the full image.
    let crop = Crop {
        x0: 5,
        y0: 3,
        x1: 12,
        y1: 9,
    };
    let tile = render_region(&scene, crop, &RenderOptions::default())
        .unwrap()
        .image;
    for (j, row) in tile.pixels.chunks(7).enumerate() {
        let start = (3 + j) * 16 + 5;
        assert_eq!(row, &a.pixels[start..start + 7], "row {j}");
    }
}

/// The smoky Cornell box (scenes/smoky-box.toml: area light, smoke, a diffuse block and a
/// glass sphere) at 24x24 and max_depth 8, with `over` applied.
fn smoky_box(over: &[(&str, &str)]) -> Scene {
    let mut o = vec![("render.width", "24"), ("render.height", "24")];
    o.extend_from_slice(over);
    load("smoky-box.toml", &o)
}

/// Mean over the pixels below the light's rows (rows 5..24 of 24), per channel summed: the
/// light's own edge pixels would make every mean a measure of where the samples fell on
/// its edge (the full-image mean of two path halves differs by 0.4%, of two photon-map seeds
/// by 8%).
fn lower_mean(image: &Image) -> f64 {
    let w = image.width as usize;
    let rows = &image.pixels[5 * w..];
    rows.iter().map(|p| p.as_dvec3().element_sum()).sum::<f64>() / (3 * rows.len()) as f64
}

/// `relMSE` of `test` against `reference` over the same lower rows.
fn lower_relmse(test: &Image, reference: &[glam::DVec3], w: usize) -> f64 {
    let t = &test.pixels[5 * w..];
    let r = &reference[5 * w..];
    let sum: f64 = t
        .iter()
        .zip(r)
        .map(|(a, b)| {
            let d = a.as_dvec3() - *b;
            (d * d / (*b * *b + glam::DVec3::splat(1e-2))).element_sum() / 3.0
        })
        .sum();
    sum / t.len() as f64
}

/// Final gathering converges to the `path` reference in the smoky box, as the direct read
/// does: the depth rules agree down specular chains and through the medium. Measured at
/// 24x24, over the rows below the light, against `path` at 2 x 1024 spp (its halves' means
/// differ by 0.6%): the gathered mean is -2.1%, -1.8%, -1.8% off at 50 000 photons per map
/// (seeds 1-3), -1.4% at 200 000 and -0.8% at 800 000, the direct read's -1.0%, -0.6%, -0.2%:
/// both biases shrink as the photon radii do (`r ~ n^(-1/3)`: 0.40x from 50 000 to 800 000,
/// gathered 0.42x), the gather's being the beam estimate's blur at the two surface ends of each
/// gather segment, where no photons lie beyond. A missing or doubled bounce would shift the
/// mean by more than 10% (the indirect light is over a third of it). The relMSE over those
/// rows (seeds 1 and 2, each against the reference, whose own noise is 2.0e-3 of it): gathered
/// 4.5e-3 and 4.2e-3, direct 4.9e-3 and 4.4e-3 at equal camera samples. The irradiance
/// cache (64 rays per record, a = 0.3) is held to the same bounds: its mean to the
/// gathered one's, its relMSE below the direct read's.
#[test]
fn final_gathering_converges_to_path_in_the_smoky_box() {
    let photons = [
        ("integrator.volume_photons", "50000"),
        ("integrator.surface_photons", "50000"),
    ];
    let halves: Vec<Image> = [1u64, 2]
        .iter()
        .map(|&seed| {
            let mut s = smoky_box(&[
                ("integrator.estimator", "path"),
                ("integrator.path_spp", "1024"),
            ]);
            s.render.seed = seed;
            run(&s, None).image
        })
        .collect();
    let w = halves[0].width as usize;
    let reference: Vec<glam::DVec3> = halves[0]
        .pixels
        .iter()
        .zip(&halves[1].pixels)
        .map(|(a, b)| 0.5 * (a.as_dvec3() + b.as_dvec3()))
        .collect();
    let truth = reference[5 * w..]
        .iter()
        .map(|p| p.element_sum())
        .sum::<f64>()
        / (3 * (reference.len() - 5 * w)) as f64;
    let (mut gathered_err, mut direct_err, mut cached_err) = (0.0, 0.0, 0.0);
    for seed in [1u64, 2] {
        let seed = seed.to_string();
        let mut over = photons.to_vec();
        over.push(("render.seed", seed.as_str()));
        over.push(("integrator.final_gather", "8"));
        let gathered = run(&smoky_box(&over), None).image;
        over.pop();
        over.push(("integrator.final_gather", "0"));
        let direct = run(&smoky_box(&over), None).image;
        over.pop();
        over.push(("integrator.final_gather", "64"));
        over.push(("integrator.irradiance_cache", "0.3"));
        let cached = run(&smoky_box(&over), None).image;
        let c = lower_mean(&cached) / truth - 1.0;
        assert!(
            c.abs() < 0.035,
            "seed {seed}: cached mean off by {:.2}%",
            100.0 * c
        );
        cached_err += lower_relmse(&cached, &reference, w);
        let (g, d) = (
            lower_mean(&gathered) / truth - 1.0,
            lower_mean(&direct) / truth - 1.0,
        );
        assert!(
            g.abs() < 0.035,
            "seed {seed}: gathered mean off by {:.2}%",
            100.0 * g
        );
        assert!(
            d.abs() < 0.025,
            "seed {seed}: direct mean off by {:.2}%",
            100.0 * d
        );
        gathered_err += lower_relmse(&gathered, &reference, w);
        direct_err += lower_relmse(&direct, &reference, w);
    }
    // The margin is about the reference's own noise, so this is the strict order only.
    assert!(
        cached_err < direct_err,
        "relMSE cached {:.3e}, direct {:.3e}",
        cached_err / 2.0,
        direct_err / 2.0
    );
    assert!(
        gathered_err < direct_err,
        "relMSE gathered {:.3e}, direct {:.3e}",
        gathered_err / 2.0,
        direct_err / 2.0
    );
}
