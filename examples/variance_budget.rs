//! The beam estimate's error budget per camera ray, split into bias and variance over seeds,
//! against the exact single scattering of a point light in fog (the `analytic` estimator's
//! quadrature): the study behind docs/accuracy.md.
//!
//! ```sh
//! cargo run --release --example variance_budget -- [--seeds 8] [--quick]
//! ```
//!
//! For each phase asymmetry `g`, nearest-neighbour count `k` and photon count `N`, rays pass the
//! light at distances `h` (8 rays per `h`, around it); each seed traces its own photon map.
//! Per ray, `bias = mean_s(L_s) - L` and `var = var_s(L_s)` over the seeds `s`; the table gives,
//! per `h`, the relative bias `mean(bias / L)`, the relative noise `sqrt(mean(var / L^2))` and
//! the relative RMS error `sqrt(mean((bias^2 + var) / L^2))`. The bias's own uncertainty is
//! the noise over `sqrt(seeds)`.

use beamrad::estimate::analytic::single_scatter_radiance;
use beamrad::estimate::Counters;
use beamrad::math::{cos, sin, Ray, Vec3};
use beamrad::render::{Prepared, RenderOptions};
use beamrad::scene::{parse_str, Scene};

const LIGHT: Vec3 = Vec3::new(0.3, 1.6, 0.5);
const CAMERA: Vec3 = Vec3::new(0.0, 0.0, -3.0);
const HS: [f32; 3] = [0.1, 0.4, 1.6];

fn scene(g: f64, k: usize, photons: usize, extra: &str) -> Scene {
    let text = format!(
        r#"
[render]
width = 1
height = 1
max_depth = 1
[camera]
from = [0, 0, -3]
to = [0, 0, 0]
fov = 50
[integrator]
volume_photons = {photons}
k = {k}
{extra}
[scene]
medium = "fog"
[[medium]]
name = "fog"
sigma_a = [0.05, 0.05, 0.05]
sigma_s = [0.25, 0.25, 0.25]
g = {g}
[[light]]
type = "point"
position = [{}, {}, {}]
intensity = [4, 4, 4]
"#,
        LIGHT.x, LIGHT.y, LIGHT.z
    );
    parse_str(&text, std::path::Path::new("variance-budget.toml"), &[]).expect("valid scene")
}

/// 8 rays from the camera whose closest approach to the light is about `h`, around it.
fn rays(h: f32) -> Vec<Ray> {
    let axis = (LIGHT - CAMERA).normalize();
    let side = axis.cross(Vec3::Y).normalize();
    let up = side.cross(axis);
    (0..8)
        .map(|i| {
            let a = i as f32 * std::f32::consts::TAU / 8.0;
            let target = LIGHT + (side * cos(a) + up * sin(a)) * h;
            // The closest point of the ray to the light is `target` when the ray is
            // perpendicular there: aim at the point of the circle, then correct the miss.
            let dir = (target - CAMERA).normalize();
            let along = (LIGHT - CAMERA).dot(dir);
            let miss = (CAMERA + dir * along - LIGHT).length();
            let target = LIGHT + (CAMERA + dir * along - LIGHT) * (h / miss);
            Ray::new(CAMERA, (target - CAMERA).normalize())
        })
        .collect()
}

struct Row {
    bias: f64,
    noise: f64,
    rms: f64,
}

/// Per `h`: relative bias, noise and RMS error over `seeds` photon maps.
fn budget(base: &Scene, seeds: u64) -> Vec<Row> {
    let all: Vec<Vec<Ray>> = HS.iter().map(|&h| rays(h)).collect();
    let mut estimates: Vec<Vec<Vec<f64>>> = all.iter().map(|r| vec![Vec::new(); r.len()]).collect();
    let mut exact: Vec<Vec<f64>> = Vec::new();
    for seed in 1..=seeds {
        let mut s = base.clone();
        s.render.seed = seed;
        let prepared = Prepared::new(s, &RenderOptions::default()).expect("prepared");
        if exact.is_empty() {
            exact = all
                .iter()
                .map(|rs| {
                    rs.iter()
                        .map(|r| single_scatter_radiance(prepared.world(), r).x as f64)
                        .collect()
                })
                .collect();
        }
        let mut c = Counters::default();
        for (h, rs) in all.iter().enumerate() {
            for (i, r) in rs.iter().enumerate() {
                let l = prepared
                    .beam_radiance(r, 0.0, f32::INFINITY, &mut c)
                    .expect("beam estimator");
                estimates[h][i].push(l.x as f64);
            }
        }
    }
    estimates
        .iter()
        .zip(&exact)
        .map(|(per_ray, truth)| {
            let n = per_ray.len() as f64;
            let (mut bias, mut var, mut ms) = (0.0, 0.0, 0.0);
            for (samples, &l) in per_ray.iter().zip(truth) {
                let m = samples.iter().sum::<f64>() / samples.len() as f64;
                let v = samples.iter().map(|x| (x - m).powi(2)).sum::<f64>()
                    / (samples.len() as f64 - 1.0).max(1.0);
                bias += (m - l) / l / n;
                var += v / (l * l) / n;
                ms += ((m - l).powi(2) + v) / (l * l) / n;
            }
            Row {
                bias,
                noise: var.sqrt(),
                rms: ms.sqrt(),
            }
        })
        .collect()
}

fn print_rows(label: &str, rows: &[Row]) {
    let cells: Vec<String> = rows
        .iter()
        .map(|r| {
            format!(
                "{:+.2}% / {:.2}% / {:.2}%",
                100.0 * r.bias,
                100.0 * r.noise,
                100.0 * r.rms
            )
        })
        .collect();
    println!("| {label} | {} |", cells.join(" | "));
}

fn header(first: &str) {
    let hs: Vec<String> = HS.iter().map(|h| format!("h = {h}")).collect();
    println!("| {first} | {} |", hs.join(" | "));
    println!("|---|{}", "---|".repeat(HS.len()));
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seeds = args
        .iter()
        .position(|a| a == "--seeds")
        .and_then(|i| args.get(i + 1)?.parse().ok())
        .unwrap_or(8u64);
    let quick = args.iter().any(|a| a == "--quick");
    let (gs, ks, ns): (&[f64], &[usize], &[usize]) = if quick {
        (&[0.7], &[16, 120], &[100_000, 400_000])
    } else {
        (
            &[-0.6, 0.0, 0.7, 0.95],
            &[16, 120, 1000],
            &[100_000, 400_000, 1_600_000],
        )
    };
    println!(
        "Relative bias / noise / RMS error per ray over {seeds} seeds (defaults otherwise).\n"
    );
    for &g in gs {
        println!("### g = {g}\n");
        header("k, photons");
        for &k in ks {
            for &n in ns {
                print_rows(&format!("{k}, {n}"), &budget(&scene(g, k, n, ""), seeds));
            }
        }
        println!();
    }
    println!("### Rules and samplers at g = 0.7, 400000 photons\n");
    header("settings");
    for (label, extra) in [
        ("k = 32, constant", "kernel = \"constant\"\nk = 32"),
        ("k = 32, biweight", "kernel = \"biweight\"\nk = 32"),
        ("k = 120, constant", "kernel = \"constant\""),
        ("k = 120, biweight", "kernel = \"biweight\""),
        (
            "k = 120, biweight, knn-extrapolated",
            "kernel = \"biweight\"\nradius_rule = \"knn-extrapolated\"",
        ),
        (
            "k = 120, biweight, area-ratio",
            "kernel = \"biweight\"\nradius_rule = \"area-ratio\"",
        ),
        (
            "k = 120, biweight, independent photons",
            "kernel = \"biweight\"\nphoton_sampler = \"independent\"",
        ),
    ] {
        // The rows' `k`: 32 where the label says so, else 120.
        let k = if extra.contains("k = 32") { 32 } else { 120 };
        let extra = extra.replace("\nk = 32", "");
        print_rows(label, &budget(&scene(0.7, k, 400_000, &extra), seeds));
    }
}
