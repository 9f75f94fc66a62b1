//! Where a pixel's camera samples go: uniformly over the pixel (a box filter), except next to
//! a point or spot light seen inside a scattering medium.
//!
//! A camera ray passing a point light at distance `h` through a medium carries single-scattered
//! radiance that grows as `1/h` (the line integral of `1/d^2` is `pi/h`). Over the pixel that
//! holds the light's image-plane projection `q`, that is `1/rho` in the distance `rho` from
//! `q`: integrable, but its square is not (the variance of a uniform pixel sample diverges
//! logarithmically), so a few samples per pixel leave a heavy tail there however they are
//! stratified. The pixel holding `q` (on its closed square) therefore takes half of its
//! samples from a pdf proportional to `1/rho` over the polar rectangle
//! `[phi0, phi0 + dphi] x [rho0, rho0 + drho]` around `q` that covers the pixel,
//!
//! `p_r(x) = 1 / (dphi drho |x - q|)`,
//!
//! and combine them with the uniform half by the balance heuristic of Veach's multi-sample
//! model: every sample `x` of the pixel (unit area, so `p_u = 1`), whichever strategy drew it,
//! is weighted `1 / (n_u + n_r p_r(x))`, and a radial sample outside the pixel counts zero.
//! The pixel's value stays the unbiased box-filtered integral; `f / (n_r p_r)` is bounded where
//! `f ~ 1/rho`, which removes the tail. Every other pixel samples exactly as before.

use std::f64::consts::TAU;

use crate::camera::Camera;
use crate::math::{atan2, cos, hypot, sin, Vec3};
use crate::medium::Media;
use crate::scene::{LightDesc, Scene};

/// How close (in pixels) a light's projection must come to a pixel's square for the pixel to
/// sample toward it. Outside the square `1/rho` is bounded over the pixel and stratified
/// uniform samples beat the mixture: measured in the tests, the mixture has 2.5x their variance
/// at 0.1 pixels off and 19x at 0.4.
const NEAR: f64 = 0.0;

/// The image-plane points `(px, py)` of the scene's point and spot lights that sit in a
/// scattering medium in front of the camera.
#[derive(Clone, Debug, Default)]
pub struct LightsInView {
    points: Vec<(f64, f64)>,
}

/// How the samples of one pixel are placed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Placement {
    /// All samples uniform over the pixel, each weighing `1/spp`.
    Uniform,
    /// The multi-sample mixture of the module's doc toward `q`.
    TowardLight(Wedge),
}

/// The polar rectangle around the light's projection `q` that covers a pixel, in the pixel's
/// own coordinates (the pixel is `[0, 1)^2`), and the split of the pixel's samples.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Wedge {
    q: (f64, f64),
    phi0: f64,
    dphi: f64,
    rho0: f64,
    drho: f64,
    uniform: u32,
    radial: u32,
}

impl LightsInView {
    /// The projections of the lights of `scene` seen by `camera`; empty when no light sits
    /// in a scattering medium (nothing to gain there).
    pub fn new(scene: &Scene, camera: &Camera) -> LightsInView {
        let media = Media::from_scene(scene);
        let scatters_at = |p: Vec3| {
            media
                .at(p)
                .is_some_and(|m| media.get(m).sigma_s.max_element() > 0.0)
        };
        let points = scene
            .lights
            .iter()
            .filter_map(|l| match l {
                LightDesc::Point { position, .. } | LightDesc::Spot { position, .. } => {
                    Some(*position)
                }
                // No image in the frame.
                LightDesc::Distant { .. }
                | LightDesc::Environment { .. }
                | LightDesc::EnvironmentMap { .. } => None,
            })
            .filter(|&p| scatters_at(p))
            .filter_map(|p| camera.project(p))
            .map(|(x, y)| (x as f64, y as f64))
            .collect();
        LightsInView { points }
    }

    /// The placement of the `spp` samples of pixel `(i, j)`: toward the nearest light
    /// projection no farther than [`NEAR`] from the pixel's square, when `spp >= 2`.
    pub fn placement(&self, i: u32, j: u32, spp: u32) -> Placement {
        if spp < 2 {
            return Placement::Uniform;
        }
        let nearest = self
            .points
            .iter()
            .map(|&(x, y)| (x - i as f64, y - j as f64))
            .map(|q| (distance_to_unit_square(q), q))
            .filter(|&(d, _)| d <= NEAR)
            .min_by(|a, b| a.0.total_cmp(&b.0));
        match nearest {
            Some((rho0, q)) => Placement::TowardLight(Wedge::new(q, rho0, spp)),
            None => Placement::Uniform,
        }
    }
}

impl Placement {
    /// Sample `s` of the pixel from the pair `u` of its sequence: the offset inside the pixel
    /// and the sample's weight relative to `1/spp` (exactly 1 for uniform placement), or
    /// `None` for a radial sample that fell outside the pixel (it counts zero).
    pub fn place(&self, s: u32, u: (f32, f32)) -> Option<(f32, f32, f64)> {
        match self {
            Placement::Uniform => Some((u.0, u.1, 1.0)),
            Placement::TowardLight(w) => w.place(s, u),
        }
    }
}

impl Wedge {
    fn new(q: (f64, f64), rho0: f64, spp: u32) -> Wedge {
        let corners =
            [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)].map(|c| (c.0 - q.0, c.1 - q.1));
        let rho1 = corners.iter().map(|v| hypot(v.0, v.1)).fold(0.0, f64::max);
        let interior = q.0 > 0.0 && q.0 < 1.0 && q.1 > 0.0 && q.1 < 1.0;
        let (phi0, dphi) = if interior {
            (0.0, TAU)
        } else {
            // Outside the open square (on its boundary too: a light on a pixel corner, as
            // on a symmetric image's centre, is shared by four pixels) every corner lies
            // within half a turn of the direction to the centre, so the corners' angles about
            // that direction bound the wedge: a half disc on an edge, a quadrant at a corner,
            // where a whole disc would put 1/2 or 3/4 of the radial samples outside.
            let m = (0.5 - q.0, 0.5 - q.1);
            let phi_m = atan2(m.1, m.0);
            let (lo, hi) = corners.iter().fold((0.0f64, 0.0f64), |(lo, hi), v| {
                let a = atan2(m.0 * v.1 - m.1 * v.0, m.0 * v.0 + m.1 * v.1);
                (lo.min(a), hi.max(a))
            });
            (phi_m + lo, hi - lo)
        };
        let radial = spp / 2;
        Wedge {
            q,
            phi0,
            dphi,
            rho0,
            drho: rho1 - rho0,
            uniform: spp - radial,
            radial,
        }
    }

    fn place(&self, s: u32, u: (f32, f32)) -> Option<(f32, f32, f64)> {
        let (x, y) = if s < self.uniform {
            (u.0 as f64, u.1 as f64)
        } else {
            let rho = self.rho0 + u.0 as f64 * self.drho;
            let phi = self.phi0 + u.1 as f64 * self.dphi;
            (self.q.0 + rho * cos(phi), self.q.1 + rho * sin(phi))
        };
        if !((0.0..1.0).contains(&x) && (0.0..1.0).contains(&y)) {
            return None;
        }
        let rho = hypot(x - self.q.0, y - self.q.1);
        // At rho = 0 the radial pdf is infinite and the weight 0 (a point of measure zero).
        let pdf_radial = 1.0 / (self.dphi * self.drho * rho);
        let spp = (self.uniform + self.radial) as f64;
        let weight = spp / (self.uniform as f64 + self.radial as f64 * pdf_radial);
        Some((
            x as f32,
            y as f32,
            if weight.is_finite() { weight } else { 0.0 },
        ))
    }
}

/// Distance from `q` to the unit square `[0, 1]^2`.
fn distance_to_unit_square(q: (f64, f64)) -> f64 {
    let dx = (-q.0).max(q.0 - 1.0).max(0.0);
    let dy = (-q.1).max(q.1 - 1.0).max(0.0);
    hypot(dx, dy)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Domain;
    use crate::sampler::Sampler;

    /// The mixture's estimate of `int_pixel f` over many scrambles of the pixel's sequence:
    /// its mean and the variance of one pixel estimate.
    fn estimate(p: &Placement, spp: u32, f: impl Fn(f64, f64) -> f64) -> (f64, f64) {
        let trials = 4000u64;
        let (mut sum, mut sum2) = (0.0, 0.0);
        for t in 0..trials {
            let mut e = 0.0;
            for s in 0..spp {
                let u = Sampler::pixel(t, Domain::Camera, 7, s, spp).next_2d();
                if let Some((x, y, w)) = p.place(s, u) {
                    e += w * f(x as f64, y as f64);
                }
            }
            e /= spp as f64;
            sum += e;
            sum2 += e * e;
        }
        let mean = sum / trials as f64;
        (mean, sum2 / trials as f64 - mean * mean)
    }

    /// `int_[0,1]^2 f` by a fine midpoint rule (f64).
    fn integral(f: impl Fn(f64, f64) -> f64) -> f64 {
        let n = 2000;
        let h = 1.0 / n as f64;
        let mut s = 0.0;
        for a in 0..n {
            for b in 0..n {
                s += f((a as f64 + 0.5) * h, (b as f64 + 0.5) * h);
            }
        }
        s * h * h
    }

    #[test]
    fn the_mixture_is_unbiased_and_cuts_the_variance_of_a_halo() {
        // q inside the pixel, on its edges, next to a corner and on corners.
        for q in [
            (0.3, 0.6),
            (1.0, 0.5),
            (0.02, 0.97),
            (0.5, 0.0),
            (0.0, 1.0),
            (1.0, 1.0),
        ] {
            let lights = LightsInView { points: vec![q] };
            let spp = 8;
            let p = lights.placement(0, 0, spp);
            assert!(matches!(p, Placement::TowardLight(_)), "{q:?}");
            let halo = |x: f64, y: f64| 1.0 / hypot(x - q.0, y - q.1).max(1e-9) + 0.5;
            let smooth = |x: f64, _: f64| 1.0 + x;
            for (name, f) in [
                ("halo", &halo as &dyn Fn(f64, f64) -> f64),
                ("smooth", &smooth),
            ] {
                let (mean, var) = estimate(&p, spp, f);
                let exact = integral(f);
                let sd_mean = (var / 4000.0).sqrt();
                assert!(
                    (mean - exact).abs() < 4.0 * sd_mean + 2e-3 * exact,
                    "{name} {q:?}: {mean} vs {exact} (sd {sd_mean})"
                );
            }
            let (_, var_mixed) = estimate(&p, spp, halo);
            let (_, var_uniform) = estimate(&Placement::Uniform, spp, halo);
            assert!(
                var_mixed < var_uniform,
                "{q:?}: {var_mixed} vs {var_uniform}"
            );
        }
    }

    #[test]
    fn the_light_pixel_loses_its_heavy_tail() {
        let q = (0.37, 0.52);
        let p = LightsInView { points: vec![q] }.placement(0, 0, 4);
        let halo = |x: f64, y: f64| 1.0 / hypot(x - q.0, y - q.1).max(1e-12);
        let (_, var_mixed) = estimate(&p, 4, halo);
        let (_, var_uniform) = estimate(&Placement::Uniform, 4, halo);
        assert!(
            var_mixed * 10.0 < var_uniform,
            "{var_mixed} vs {var_uniform}"
        );
    }

    #[test]
    fn lights_on_the_boundary_get_a_half_disc_or_a_quadrant() {
        let wedge = |q: (f64, f64)| match (LightsInView { points: vec![q] }).placement(0, 0, 4) {
            Placement::TowardLight(w) => w,
            Placement::Uniform => panic!("{q:?}"),
        };
        let eps = 1e-12;
        assert!((wedge((0.5, 0.5)).dphi - TAU).abs() < eps);
        assert!((wedge((0.0, 0.4)).dphi - std::f64::consts::PI).abs() < eps);
        assert!((wedge((1.0, 0.0)).dphi - std::f64::consts::FRAC_PI_2).abs() < eps);
        let w = wedge((1.0, 1.0));
        assert!((w.drho - 2f64.sqrt()).abs() < eps && w.rho0 == 0.0);
    }

    #[test]
    fn far_pixels_and_single_samples_stay_uniform() {
        let lights = LightsInView {
            points: vec![(10.5, 10.5)],
        };
        assert_eq!(lights.placement(12, 10, 4), Placement::Uniform);
        assert_eq!(lights.placement(11, 10, 4), Placement::Uniform);
        for (off, ratio) in [((1.1, 0.2), 2.0), ((1.4, 0.2), 10.0)] {
            let p = Wedge::new(off, distance_to_unit_square(off), 8);
            let halo = |x: f64, y: f64| 1.0 / hypot(x - off.0, y - off.1);
            let (_, var_mixed) = estimate(&Placement::TowardLight(p), 8, halo);
            let (_, var_uniform) = estimate(&Placement::Uniform, 8, halo);
            assert!(
                var_mixed > ratio * var_uniform,
                "NEAR: {var_mixed} vs {var_uniform}"
            );
        }
        assert_eq!(lights.placement(10, 10, 1), Placement::Uniform);
        assert!(matches!(
            lights.placement(10, 10, 2),
            Placement::TowardLight(_)
        ));
        assert_eq!(
            Placement::Uniform.place(3, (0.25, 0.5)),
            Some((0.25, 0.5, 1.0))
        );
    }
}
