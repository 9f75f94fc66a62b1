//! Shared helpers of the integration tests: scene loading, analytic answers.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use beamrad::math::{atan2, exp, powf, sin_cos, Ray, Vec3};
use beamrad::scene::{self, Override, Scene};

pub fn scene_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes")
        .join(name)
}

fn to_overrides(overrides: &[(&str, &str)]) -> Vec<Override> {
    overrides
        .iter()
        .map(|(k, v)| Override {
            key: k.to_string(),
            value: v.to_string(),
        })
        .collect()
}

/// Loads `scenes/<name>` with `--set`-style overrides.
pub fn load(name: &str, overrides: &[(&str, &str)]) -> Scene {
    let o = to_overrides(overrides);
    scene::load(&scene_path(name), &o).unwrap_or_else(|e| panic!("{e}"))
}

/// Parses scene `text` (called `name` in errors) with `--set`-style overrides.
pub fn parse(text: &str, name: &str, overrides: &[(&str, &str)]) -> Scene {
    let o = to_overrides(overrides);
    scene::parse_str(text, Path::new(name), &o).unwrap_or_else(|e| panic!("{e}"))
}

/// Henyey-Greenstein at `cos` (independent of the library's implementation).
pub fn hg(g: f64, cos: f64) -> f64 {
    (1.0 - g * g) / (4.0 * std::f64::consts::PI * powf(1.0 + g * g - 2.0 * g * cos, 1.5))
}

/// Single-scattered radiance along the whole ray `o + t w`, t >= 0, from a point light of
/// intensity `intensity` at `light` in an infinite homogeneous medium:
///   L = integral_0^inf Tr(t) sigma_s p(cos theta) I Tr(d) / d^2 dt.
/// Integrated in the angle phi subtended at the light (t = t0 + h tan phi, dt / d^2 = dphi / h,
/// cos theta = -sin phi), where the integrand is smooth; in t it would peak with a width of h.
pub fn single_scatter_quadrature(
    ray: &Ray,
    light: Vec3,
    intensity: f64,
    sigma_s: f64,
    sigma_t: f64,
    g: f64,
) -> f64 {
    let o = ray.origin.as_dvec3();
    let w = ray.dir.as_dvec3().normalize();
    let v = light.as_dvec3() - o;
    let t0 = v.dot(w);
    let h = (v - w * t0).length();
    let phi_a = atan2(-t0, h);
    let phi_b = std::f64::consts::FRAC_PI_2;
    let f = |phi: f64| {
        let (s, c) = sin_cos(phi);
        if c <= 0.0 {
            return 0.0;
        }
        exp(-sigma_t * (t0 + h * s / c + h / c)) * hg(g, -s)
    };
    // Composite Simpson; the integrand is smooth and bounded on [phi_a, pi/2].
    let n = 20_000;
    let dx = (phi_b - phi_a) / n as f64;
    let mut sum = f(phi_a) + f(phi_b);
    for i in 1..n {
        let x = phi_a + i as f64 * dx;
        sum += f(x) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    sigma_s * intensity / h * sum * dx / 3.0
}

/// Mean and standard error of `samples`.
pub fn mean_and_stderr(samples: &[f64]) -> (f64, f64) {
    let n = samples.len() as f64;
    let mean = samples.iter().sum::<f64>() / n;
    let var = samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}
