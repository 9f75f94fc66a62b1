//! The `analytic` estimator: single scattering computed by quadrature, for the scenes that
//! have a closed-form answer up to one integral. It is the noise-free reference the other
//! estimators are measured against on those scenes.
//!
//! Along a camera ray `x_t = o + t w`, the radiance single-scattered from a point (or spot)
//! light of intensity `I(u)` at `c` is
//! `L = integral Tr(o, x_t) sigma_s(x_t) p(u . -w) I(u) Tr(c, x_t) / |x_t - c|^2 dt`,
//! with `u` the unit direction from `c` to `x_t`. With `h` the light's distance from the ray
//! and `t0` its projection on it, the substitution `t = t0 + h tan(phi)` gives
//! `dt / |x_t - c|^2 = dphi / h` and `u . -w = -sin(phi)`: the integrand becomes smooth and
//! bounded on every medium interval (in `t` it peaks with a width of `h`). Each interval is
//! integrated by adaptive Simpson quadrature in f64 to a relative tolerance of 1e-9.
//!
//! The scenes this covers: point and spot lights only, homogeneous media (bounded or not; no
//! density grids), no
//! surfaces, `max_depth = 1`. [`unsupported`] says why any other scene is refused.

use std::f64::consts::FRAC_PI_2;

use glam::DVec3;

use crate::light::{spot_falloff, Light};
use crate::math::{atan, exp, sin_cos, Ray, Rgb};
use crate::scene::Scene;
use crate::world::World;

/// Why `scene` has no analytic answer, or `None` when it has one.
pub fn unsupported(scene: &Scene) -> Option<String> {
    if !scene.shapes.is_empty() {
        return Some(format!(
            "the scene has {} shape(s); the analytic estimator handles media and point or spot lights only",
            scene.shapes.len()
        ));
    }
    if let Some(m) = scene.media.iter().find(|m| m.density.is_some()) {
        return Some(format!(
            "medium \"{}\" is a density grid; the analytic estimator integrates homogeneous media only (use `path` as the reference)",
            m.name
        ));
    }
    if scene.lights.iter().any(|l| {
        matches!(
            l,
            crate::scene::LightDesc::Distant { .. }
                | crate::scene::LightDesc::Environment { .. }
                | crate::scene::LightDesc::EnvironmentMap { .. }
        )
    }) {
        return Some(
            "the scene has a distant or environment light; the analytic estimator handles point or spot lights only (use `path` as the reference)"
                .to_string(),
        );
    }
    if scene.render.max_depth != 1 {
        return Some(format!(
            "render.max_depth = {}: the analytic estimator computes single scattering only (max_depth = 1)",
            scene.render.max_depth
        ));
    }
    None
}

/// Relative tolerance of the quadrature on each medium interval.
const TOLERANCE: f64 = 1e-9;
/// Deepest bisection of the adaptive quadrature (panels of `2^-30` of the first 16).
const MAX_LEVEL: u32 = 30;

/// The single-scattered radiance along `ray` (unit direction), `t >= 0`, of a world that
/// [`unsupported`] accepts; every light and medium interval summed in f64.
pub fn single_scatter_radiance(world: &World, ray: &Ray) -> Rgb {
    let mut sum = DVec3::ZERO;
    for iv in world.media.intervals(ray, 0.0, f32::INFINITY) {
        let medium = world.media.get(iv.medium);
        if medium.sigma_s.max_element() <= 0.0 {
            continue;
        }
        let tau0 = world.media.optical_depth(ray, 0.0, iv.t0).as_dvec3();
        let sigma_t = medium.sigma_t.as_dvec3();
        let sigma_s = medium.sigma_s.as_dvec3();
        for light in &world.lights {
            let (position, intensity) = match light {
                Light::Point {
                    position,
                    intensity,
                }
                | Light::Spot {
                    position,
                    intensity,
                    ..
                } => (*position, intensity.as_dvec3()),
                Light::Area(_) | Light::Distant(_) | Light::Environment(_) => continue,
            };
            let o = ray.origin.as_dvec3();
            let w = ray.dir.as_dvec3().normalize();
            let v = position.as_dvec3() - o;
            let t0 = v.dot(w);
            let h = (v - w * t0).length();
            if !(h > 0.0) {
                // The ray runs through the light: a set of rays of measure zero.
                continue;
            }
            let (a, b) = (iv.t0 as f64, iv.t1 as f64);
            let phi = |t: f64| {
                if t.is_infinite() {
                    FRAC_PI_2
                } else {
                    atan((t - t0) / h)
                }
            };
            let integrand = |phi: f64| -> DVec3 {
                let (s, c) = sin_cos(phi);
                if !(c > 0.0) {
                    return DVec3::ZERO;
                }
                let t = t0 + h * s / c;
                let x = o + w * t;
                let to_x = x - position.as_dvec3();
                let d = to_x.length();
                if !(d > 0.0) {
                    return DVec3::ZERO;
                }
                let u = to_x / d;
                let falloff = match light {
                    Light::Spot {
                        axis,
                        cos_cone,
                        cos_start,
                        ..
                    } => spot_falloff(u.dot(axis.as_dvec3()) as f32, *cos_cone, *cos_start) as f64,
                    _ => 1.0,
                };
                if falloff <= 0.0 {
                    return DVec3::ZERO;
                }
                let tau_light = world.media.optical_depth_between(position.as_dvec3(), x);
                let tau_cam = tau0 + sigma_t * (t - a).max(0.0);
                let tr = exp_neg(tau_cam + tau_light);
                let p = medium.phase.eval_cos(-s);
                tr * sigma_s * intensity * (p * falloff / h)
            };
            sum += integrate(&integrand, phi(a), phi(b));
        }
    }
    sum.as_vec3()
}

fn exp_neg(tau: DVec3) -> DVec3 {
    DVec3::new(exp(-tau.x), exp(-tau.y), exp(-tau.z))
}

/// Adaptive Simpson quadrature of `f` over `[a, b]` to [`TOLERANCE`] of the integral's
/// magnitude, started on 16 panels so that a narrow peak is not missed.
fn integrate(f: &dyn Fn(f64) -> DVec3, a: f64, b: f64) -> DVec3 {
    if !(b > a) {
        return DVec3::ZERO;
    }
    const PANELS: usize = 16;
    let dx = (b - a) / PANELS as f64;
    let xs: Vec<f64> = (0..=2 * PANELS).map(|i| a + 0.5 * dx * i as f64).collect();
    let fs: Vec<DVec3> = xs.iter().map(|&x| f(x)).collect();
    let mut coarse = DVec3::ZERO;
    for p in 0..PANELS {
        coarse += (fs[2 * p] + 4.0 * fs[2 * p + 1] + fs[2 * p + 2]) * (dx / 6.0);
    }
    let eps = (TOLERANCE * coarse.max_element().abs()).max(f64::MIN_POSITIVE) / PANELS as f64;
    let mut sum = DVec3::ZERO;
    for p in 0..PANELS {
        let (fa, fm, fb) = (fs[2 * p], fs[2 * p + 1], fs[2 * p + 2]);
        let whole = (fa + 4.0 * fm + fb) * (dx / 6.0);
        sum += simpson(f, xs[2 * p], xs[2 * p + 2], fa, fm, fb, whole, eps, 0);
    }
    sum
}

#[allow(clippy::too_many_arguments)]
fn simpson(
    f: &dyn Fn(f64) -> DVec3,
    a: f64,
    b: f64,
    fa: DVec3,
    fm: DVec3,
    fb: DVec3,
    whole: DVec3,
    eps: f64,
    level: u32,
) -> DVec3 {
    let m = 0.5 * (a + b);
    let (lm, rm) = (0.5 * (a + m), 0.5 * (m + b));
    let (flm, frm) = (f(lm), f(rm));
    let left = (fa + 4.0 * flm + fm) * ((m - a) / 6.0);
    let right = (fm + 4.0 * frm + fb) * ((b - m) / 6.0);
    let delta = left + right - whole;
    if level >= MAX_LEVEL || delta.abs().max_element() <= 15.0 * eps {
        // Richardson extrapolation of the two Simpson estimates.
        return left + right + delta / 15.0;
    }
    simpson(f, a, m, fa, flm, fm, left, 0.5 * eps, level + 1)
        + simpson(f, m, b, fm, frm, fb, right, 0.5 * eps, level + 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::embree::Device;
    use crate::scene::parse_str;
    use std::f64::consts::PI;

    fn world(text: &str) -> (Scene, World, Device) {
        let scene = parse_str(text, std::path::Path::new("test.toml"), &[]).unwrap();
        let device = Device::new().unwrap();
        let world = World::new(&scene, &device).unwrap();
        (scene, world, device)
    }

    const FOG: &str = r#"
        [render]
        width = 8
        height = 8
        max_depth = 1
        [camera]
        from = [0, 0, -3]
        to = [0, 0, 0]
        fov = 50
        [scene]
        medium = "fog"
        [[medium]]
        name = "fog"
        sigma_a = [SA, SA, SA]
        sigma_s = [0.25, 0.25, 0.25]
        g = 0.0
        [[light]]
        type = "point"
        position = [0.0, 1.0, 0.0]
        intensity = [4, 4, 4]
    "#;

    #[test]
    fn a_non_extinguishing_isotropic_medium_has_a_closed_form() {
        // With sigma_t -> 0 (here sigma_a = -sigma_s is impossible, so take the limit by a
        // medium so thin its extinction is below 1e-9 over the ray): L = sigma_s I / (4 pi h)
        // (pi/2 + atan(t0 / h)) from the origin on.
        let text = FOG
            .replace("SA, SA, SA", "0, 0, 0")
            .replace("0.25, 0.25, 0.25", "1e-12, 1e-12, 1e-12");
        let (_s, w, _d) = world(&text);
        for dir in [glam::Vec3::Z, glam::Vec3::new(0.3, 0.2, 1.0).normalize()] {
            let ray = Ray::new(glam::Vec3::new(0.0, 0.0, -3.0), dir);
            let got = single_scatter_radiance(&w, &ray).x as f64;
            let o = ray.origin.as_dvec3();
            let v = DVec3::new(0.0, 1.0, 0.0) - o;
            let d = ray.dir.as_dvec3();
            let t0 = v.dot(d);
            let h = (v - d * t0).length();
            let exact = 1e-12 * 4.0 / (4.0 * PI * h) * (FRAC_PI_2 + atan(t0 / h));
            assert!((got / exact - 1.0).abs() < 1e-6, "{got} vs {exact}");
        }
    }

    #[test]
    fn refuses_surfaces_and_multiple_scattering() {
        let (s, _w, _d) = world(&FOG.replace("SA, SA, SA", "0.05, 0.05, 0.05"));
        assert_eq!(unsupported(&s), None);
        let text = FOG
            .replace("SA, SA, SA", "0.05, 0.05, 0.05")
            .replace("max_depth = 1", "max_depth = 2");
        let (s, _w, _d) = world(&text);
        assert!(unsupported(&s).unwrap().contains("max_depth = 2"));
    }
}
