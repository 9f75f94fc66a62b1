//! Oren-Nayar rough diffuse reflection (Oren & Nayar 1994, "Generalization of Lambert's
//! Reflectance Model"), Mitsuba's `roughdiffuse`: a surface of V-shaped Lambertian
//! microfacets whose slopes have the standard deviation `sigma = alpha / sqrt(2)` (radians),
//! with the model's interreflection term (Mitsuba's default, `use_fast_approx = false`) or
//! its common qualitative approximation.
//!
//! Local frame as in [`super::microfacet`]: `z` is the normal, both directions above it.
//! Sampled cosine-weighted, as a Lambertian surface (the lobe is close to it). The full
//! model's terms are fits: a white surface reflects up to 1.027 of the light (the fast
//! form 1.010) towards grazing incidence (measured in the tests), as in Mitsuba.

use std::f32::consts::{FRAC_1_PI, FRAC_2_PI, PI};

use crate::math::{tan, Rgb, Vec3};

use super::microfacet::LobeSample;

/// Oren-Nayar reflection of `reflectance` with roughness `alpha` (Mitsuba's, the facets'
/// RMS slope, `sigma = alpha / sqrt 2`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RoughDiffuse {
    pub reflectance: Rgb,
    pub alpha: f32,
    /// The qualitative model (Oren & Nayar's eq. 30) instead of the full one with
    /// interreflections (their eqs. 21-24 plus 29's second-order term).
    pub fast: bool,
}

impl RoughDiffuse {
    /// `f(wo, wi)` in 1/sr; 0 unless both are above the surface. For `alpha = 0` exactly
    /// `R / pi`.
    pub fn eval(&self, wo: Vec3, wi: Vec3) -> Rgb {
        if !(wo.z > 0.0 && wi.z > 0.0) {
            return Rgb::ZERO;
        }
        let sigma2 = 0.5 * self.alpha * self.alpha;
        let (cos_o, cos_i) = (wo.z.min(1.0), wi.z.min(1.0));
        let (sin_o, sin_i) = (
            (1.0 - cos_o * cos_o).max(0.0).sqrt(),
            (1.0 - cos_i * cos_i).max(0.0).sqrt(),
        );
        // cos(phi_i - phi_o) from the projections on the tangent plane (0 at the pole).
        let cos_phi = if sin_o > 1e-6 && sin_i > 1e-6 {
            ((wo.x * wi.x + wo.y * wi.y) / (sin_o * sin_i)).clamp(-1.0, 1.0)
        } else {
            0.0
        };
        // alpha = max(theta_i, theta_o), beta = min: sin of the larger, tan of the smaller.
        let (sin_alpha, tan_beta, theta_alpha, theta_beta) = if cos_i < cos_o {
            (
                sin_i,
                sin_o / cos_o,
                acos_clamped(cos_i),
                acos_clamped(cos_o),
            )
        } else {
            (
                sin_o,
                sin_i / cos_i,
                acos_clamped(cos_o),
                acos_clamped(cos_i),
            )
        };
        let r = self.reflectance;
        let a = 1.0 - 0.5 * sigma2 / (sigma2 + 0.33);
        if self.fast {
            let b = 0.45 * sigma2 / (sigma2 + 0.09);
            return r * (FRAC_1_PI * (a + b * cos_phi.max(0.0) * sin_alpha * tan_beta));
        }
        let c2 = 0.45 * sigma2 / (sigma2 + 0.09)
            * if cos_phi >= 0.0 {
                sin_alpha
            } else {
                let t = 2.0 * theta_beta * FRAC_1_PI;
                sin_alpha - t * t * t
            };
        let c3 = 0.125 * sigma2 / (sigma2 + 0.09) * {
            let t = 4.0 * theta_alpha * theta_beta * FRAC_1_PI * FRAC_1_PI;
            t * t
        };
        let half = 0.5 * (theta_alpha + theta_beta);
        let single = a + cos_phi * c2 * tan_beta + (1.0 - cos_phi.abs()) * c3 * tan(half);
        let t = theta_beta * FRAC_2_PI;
        let second = 0.17 * sigma2 / (sigma2 + 0.13) * (1.0 - cos_phi * t * t);
        let f = (r * single + r * r * second) * FRAC_1_PI;
        f.max(Rgb::ZERO)
    }

    /// Cosine-weighted pdf, `wi.z / pi`.
    pub fn pdf(&self, wo: Vec3, wi: Vec3) -> f32 {
        if wo.z > 0.0 && wi.z > 0.0 {
            wi.z * FRAC_1_PI
        } else {
            0.0
        }
    }

    /// A cosine-weighted direction (Malley), weight `f cos / pdf = pi f`.
    pub fn sample(&self, wo: Vec3, u: (f32, f32)) -> Option<LobeSample> {
        if !(wo.z > 0.0) {
            return None;
        }
        let r = u.0.sqrt();
        let (s, c) = crate::math::sin_cos(2.0 * PI * u.1);
        let z = (1.0 - u.0).max(0.0).sqrt();
        let wi = Vec3::new(r * c, r * s, z);
        let pdf = self.pdf(wo, wi);
        if !(pdf > 0.0) {
            return None;
        }
        let weight = self.eval(wo, wi) * PI;
        weight.is_finite().then_some(LobeSample {
            wi,
            weight,
            pdf,
            specular: false,
        })
    }
}

fn acos_clamped(c: f32) -> f32 {
    crate::math::acos(c.clamp(-1.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{cos, sin};

    fn dir(theta: f32, phi: f32) -> Vec3 {
        Vec3::new(sin(theta) * cos(phi), sin(theta) * sin(phi), cos(theta))
    }

    /// `int f cos dw` by a midpoint rule over the hemisphere.
    fn albedo(b: &RoughDiffuse, wo: Vec3) -> f32 {
        let (n_t, n_p) = (96, 192);
        let mut sum = 0.0f64;
        for i in 0..n_t {
            let theta = (i as f32 + 0.5) / n_t as f32 * 0.5 * PI;
            for j in 0..n_p {
                let phi = (j as f32 + 0.5) / n_p as f32 * 2.0 * PI;
                let wi = dir(theta, phi);
                let d = (0.5 * PI / n_t as f32) * (2.0 * PI / n_p as f32) * sin(theta);
                sum += (b.eval(wo, wi).x * wi.z * d) as f64;
            }
        }
        sum as f32
    }

    #[test]
    fn smooth_is_lambert_rough_is_reciprocal_and_bounded() {
        let wo = dir(0.7, 0.3);
        let wi = dir(1.1, 2.0);
        for fast in [false, true] {
            let smooth = RoughDiffuse {
                reflectance: Rgb::splat(0.6),
                alpha: 0.0,
                fast,
            };
            assert!(
                (smooth.eval(wo, wi) - Rgb::splat(0.6 * FRAC_1_PI))
                    .abs()
                    .max_element()
                    < 1e-7
            );
            for alpha in [0.2, 0.5, 1.0] {
                let b = RoughDiffuse {
                    reflectance: Rgb::ONE,
                    alpha,
                    fast,
                };
                for (o, i) in [
                    (wo, wi),
                    (dir(0.2, 0.0), dir(1.4, 0.1)),
                    (dir(1.3, 1.0), dir(0.9, 4.0)),
                ] {
                    let (a, b2) = (b.eval(o, i), b.eval(i, o));
                    assert!(
                        (a - b2).abs().max_element() < 1e-5 * a.max_element(),
                        "{a} {b2}"
                    );
                }
                // White: most of the light reflected (0.83 at alpha 1 head-on, 0.70 in the fast
                // form), and not more than all of it but for the models' fits, which return
                // up to 1.027 (full, alpha 0.5) and 1.010 (fast, alpha 0.2) at 86 degrees
                // (Oren & Nayar's approximations; Mitsuba's roughdiffuse is the same).
                for theta in [0.0, 0.6, 1.2, 1.5] {
                    let e = albedo(&b, dir(theta, 0.4));
                    let bound = if fast { 1.015 } else { 1.03 };
                    assert!(
                        e <= bound && e > 0.65,
                        "alpha {alpha} fast {fast} theta {theta}: {e}"
                    );
                }
            }
        }
        // Retro-reflection: rough surfaces are brighter back towards the light than Lambert.
        let rough = RoughDiffuse {
            reflectance: Rgb::ONE,
            alpha: 0.6,
            fast: false,
        };
        let w = dir(1.2, 0.0);
        assert!(rough.eval(w, w).x > rough.eval(w, dir(1.2, PI)).x);
        assert_eq!(rough.eval(w, Vec3::new(0.0, 0.0, -1.0)), Rgb::ZERO);
    }

    #[test]
    fn samples_weigh_eval_cos_over_pdf() {
        let b = RoughDiffuse {
            reflectance: Rgb::new(0.8, 0.5, 0.2),
            alpha: 0.4,
            fast: false,
        };
        let wo = dir(0.9, 1.0);
        let mut rng = crate::rng::Rng::new(3, crate::rng::Domain::Test, 0);
        let (mut sum, n) = (0.0f64, 50_000);
        for _ in 0..n {
            let s = b.sample(wo, (rng.next_f32(), rng.next_f32())).unwrap();
            let expect = b.eval(wo, s.wi) * s.wi.z / b.pdf(wo, s.wi);
            assert!((s.weight - expect).abs().max_element() < 1e-4);
            assert!((b.pdf(wo, s.wi) - s.pdf).abs() < 1e-6);
            sum += s.weight.x as f64;
        }
        let white = RoughDiffuse {
            reflectance: Rgb::new(0.8, 0.8, 0.8),
            ..b
        };
        let e = albedo(&white, wo) as f64;
        assert!(
            (sum / n as f64 - e).abs() < 0.01 * e,
            "{} vs {e}",
            sum / n as f64
        );
    }
}
