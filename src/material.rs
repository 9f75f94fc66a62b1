//! Surface scattering: diffuse (Lambert), mirror, smooth dielectric and thin dielectric,
//! conductors (smooth and microfacet), rough dielectrics and Mitsuba's plastics (the
//! microfacet models are in [`microfacet`]).
//!
//! How the estimators treat a surface follows from three questions this module answers:
//! [`Bsdf::is_specular`] (every lobe a delta: followed, never lit by next-event estimation),
//! [`Bsdf::is_diffuse`] (a diffuse part: photons are stored there and the photon-map
//! estimators read them with that part, [`Bsdf::split`]) and otherwise glossy (lit by
//! next-event estimation and continued by sampling, as final gathering would).
//!
//! Directions point away from the surface: `wo` towards where the light goes (the camera side
//! for a camera path), `wi` towards where it comes from. `n` is the unit shading normal; for
//! diffuse and mirror surfaces both sides reflect (the normal is flipped towards `wo`), a
//! dielectric uses `n`'s orientation to tell outside (the side `n` points to) from inside.

use std::f32::consts::{FRAC_1_PI, PI};

use crate::math::{cos, sin, Frame, Rgb, Vec3};
use crate::scene::{DielectricTint, MaterialKind, MicrofacetKind, Roughness};
use crate::texture::SurfaceColour;

pub mod microfacet;
pub mod rough_diffuse;

use microfacet::{
    fresnel_conductor, Distribution, LobeSample, Microfacet, Plastic, RoughConductor,
    RoughDielectric,
};
use rough_diffuse::RoughDiffuse;

/// The scattering function of a surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Bsdf {
    /// Absorbs everything (a shape without material).
    Black,
    /// `f = reflectance / pi`.
    Diffuse { reflectance: Rgb },
    /// Perfect specular reflection scaled by `reflectance`.
    Mirror { reflectance: Rgb },
    /// Smooth glass of index `ior` (outside: 1), Fresnel-weighted reflection and refraction,
    /// each scaled by its `tint`.
    Dielectric { ior: f32, tint: Tint },
    /// A thin slab of glass of index `ior` (a window pane, a bottle's wall): light reflects
    /// with the slab's total reflectance [`thin_slab_reflectance`] and passes straight through
    /// with the rest, leaving into the medium it came from (no refraction, no `1/eta^2`).
    ThinDielectric { ior: f32, tint: Tint },
    /// A smooth metal: mirror reflection weighted by the conductor Fresnel reflectance of
    /// `eta + i k` ([`fresnel_conductor`]; `eta = k = 0` reflects everything) times
    /// `specular_reflectance`.
    Conductor {
        eta: Rgb,
        k: Rgb,
        specular_reflectance: Rgb,
    },
    /// Oren-Nayar reflection ([`RoughDiffuse`]), two-sided.
    RoughDiffuse(RoughDiffuse),
    /// A rough metal (Walter et al. 2007, eq. 20), two-sided.
    RoughConductor(RoughConductor),
    /// Frosted glass (Walter et al. 2007, eqs. 20-21), `n`'s side the outside, tinted.
    RoughDielectric(RoughDielectric, Tint),
    /// Mitsuba's plastic or roughplastic (a coating over a diffuse base), two-sided.
    Plastic(Plastic),
    /// A plastic's diffuse base alone (what the photon maps are read with, [`Bsdf::split`]).
    PlasticBase(Plastic),
    /// A plastic's coating alone (what a camera path continues by, [`Bsdf::split`]).
    PlasticCoating(Plastic),
}

/// The factors of a dielectric's reflection and transmission (1: clear glass).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tint {
    pub reflectance: Rgb,
    pub transmittance: Rgb,
}

impl Tint {
    pub const CLEAR: Tint = Tint {
        reflectance: Rgb::ONE,
        transmittance: Rgb::ONE,
    };

    fn of(tint: &DielectricTint, colour: impl Fn(&SurfaceColour) -> Rgb) -> Tint {
        Tint {
            reflectance: colour(&tint.reflectance),
            transmittance: colour(&tint.transmittance),
        }
    }

    /// The factor for light going from `wo` to `wi` about `n`: reflection when they are
    /// on one side.
    fn towards(&self, wo: Vec3, wi: Vec3, n: Vec3) -> Rgb {
        if wo.dot(n) * wi.dot(n) > 0.0 {
            self.reflectance
        } else {
            self.transmittance
        }
    }
}

/// A sampled incident direction; `weight = f cos / pdf` (for specular lobes the delta
/// cancels, `pdf` is then 0 by convention and MIS is not applied).
#[derive(Clone, Copy, Debug)]
pub struct BsdfSample {
    pub wi: Vec3,
    pub weight: Rgb,
    pub pdf: f32,
    pub specular: bool,
}

/// What the path carries: radiance (camera paths) or power (photon paths). Only refraction
/// differs: radiance scales by `1/eta^2` across an interface (radiance/n^2 is invariant),
/// power does not.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Transport {
    Radiance,
    Power,
}

/// Unpolarised Fresnel reflectance of a smooth dielectric for `cos_i` on the incident side,
/// with `eta = n_transmitted / n_incident`. Returns 1 under total internal reflection.
pub fn fresnel_dielectric(cos_i: f32, eta: f32) -> f32 {
    let cos_i = cos_i.clamp(0.0, 1.0);
    let sin2_t = (1.0 - cos_i * cos_i) / (eta * eta);
    if sin2_t >= 1.0 {
        return 1.0;
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    let rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    let rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    (0.5 * (rs * rs + rp * rp)).clamp(0.0, 1.0)
}

/// Reflectance of a thin, non-absorbing slab with interface reflectance `r` (the Fresnel
/// reflectance at the incidence angle): the sum over its internal bounces,
/// `R' = r + (1 - r)^2 r (1 + r^2 + r^4 + ...) = r + (1 - r)^2 r / (1 - r^2) = 2r / (1 + r)`
/// (Stokes' relations; Mitsuba's `thindielectric`). In [0, 1] for `r` in [0, 1].
pub fn thin_slab_reflectance(r: f32) -> f32 {
    let r = r.clamp(0.0, 1.0);
    (2.0 * r / (1.0 + r)).min(1.0)
}

impl Bsdf {
    /// The scattering function of a material, textured colours at their mean (see
    /// [`textured`](Self::textured)). A rough plastic integrates its coating's tables here:
    /// build it once per material.
    pub fn from_kind(kind: Option<&MaterialKind>) -> Bsdf {
        let Some(kind) = kind else {
            return Bsdf::Black;
        };
        let microfacet = |r: &Roughness| {
            let d = match r.distribution {
                MicrofacetKind::Ggx => Distribution::Ggx,
                MicrofacetKind::Beckmann => Distribution::Beckmann,
            };
            Microfacet::new(d, r.alpha_u, r.alpha_v)
        };
        match kind {
            MaterialKind::Diffuse { reflectance } => Bsdf::Diffuse {
                reflectance: reflectance.mean(),
            },
            MaterialKind::RoughDiffuse {
                reflectance,
                alpha,
                fast,
            } => Bsdf::RoughDiffuse(RoughDiffuse {
                reflectance: reflectance.mean(),
                alpha: *alpha,
                fast: *fast,
            }),
            MaterialKind::Mirror { reflectance } => Bsdf::Mirror {
                reflectance: reflectance.mean(),
            },
            MaterialKind::Dielectric { ior, tint } => Bsdf::Dielectric {
                ior: *ior,
                tint: Tint::of(tint, SurfaceColour::mean),
            },
            MaterialKind::ThinDielectric { ior, tint } => Bsdf::ThinDielectric {
                ior: *ior,
                tint: Tint::of(tint, SurfaceColour::mean),
            },
            MaterialKind::Conductor {
                eta,
                k,
                specular_reflectance,
                roughness,
            } => match roughness {
                None => Bsdf::Conductor {
                    eta: *eta,
                    k: *k,
                    specular_reflectance: specular_reflectance.mean(),
                },
                Some(r) => Bsdf::RoughConductor(RoughConductor {
                    microfacet: microfacet(r),
                    eta: *eta,
                    k: *k,
                    specular_reflectance: specular_reflectance.mean(),
                }),
            },
            MaterialKind::RoughDielectric {
                ior,
                roughness,
                tint,
            } => Bsdf::RoughDielectric(
                RoughDielectric {
                    microfacet: microfacet(roughness),
                    ior: *ior,
                },
                Tint::of(tint, SurfaceColour::mean),
            ),
            MaterialKind::Plastic {
                ior,
                reflectance,
                specular_reflectance,
                roughness,
            } => Bsdf::Plastic(Plastic::new(
                roughness.as_ref().map(microfacet),
                *ior,
                reflectance.mean(),
                *specular_reflectance,
                false,
            )),
        }
    }

    /// This material's scattering function (`self`, from [`from_kind`](Self::from_kind)
    /// of `kind`) with its textured colours looked up at `uv`.
    pub fn textured(&self, kind: &MaterialKind, uv: [f32; 2]) -> Bsdf {
        match (*self, kind) {
            (Bsdf::Diffuse { .. }, MaterialKind::Diffuse { reflectance }) => Bsdf::Diffuse {
                reflectance: reflectance.eval(uv),
            },
            (Bsdf::RoughDiffuse(d), MaterialKind::RoughDiffuse { reflectance, .. }) => {
                Bsdf::RoughDiffuse(RoughDiffuse {
                    reflectance: reflectance.eval(uv),
                    ..d
                })
            }
            (Bsdf::Mirror { .. }, MaterialKind::Mirror { reflectance }) => Bsdf::Mirror {
                reflectance: reflectance.eval(uv),
            },
            (
                Bsdf::Conductor { eta, k, .. },
                MaterialKind::Conductor {
                    specular_reflectance,
                    ..
                },
            ) => Bsdf::Conductor {
                eta,
                k,
                specular_reflectance: specular_reflectance.eval(uv),
            },
            (
                Bsdf::RoughConductor(c),
                MaterialKind::Conductor {
                    specular_reflectance,
                    ..
                },
            ) => Bsdf::RoughConductor(RoughConductor {
                specular_reflectance: specular_reflectance.eval(uv),
                ..c
            }),
            (Bsdf::Dielectric { ior, .. }, MaterialKind::Dielectric { tint, .. }) => {
                Bsdf::Dielectric {
                    ior,
                    tint: Tint::of(tint, |c| c.eval(uv)),
                }
            }
            (Bsdf::ThinDielectric { ior, .. }, MaterialKind::ThinDielectric { tint, .. }) => {
                Bsdf::ThinDielectric {
                    ior,
                    tint: Tint::of(tint, |c| c.eval(uv)),
                }
            }
            (Bsdf::RoughDielectric(d, _), MaterialKind::RoughDielectric { tint, .. }) => {
                Bsdf::RoughDielectric(d, Tint::of(tint, |c| c.eval(uv)))
            }
            (Bsdf::Plastic(p), MaterialKind::Plastic { reflectance, .. }) => {
                Bsdf::Plastic(p.with_diffuse_reflectance(reflectance.eval(uv)))
            }
            (b, _) => b,
        }
    }

    /// True for purely specular surfaces (every lobe a delta: followed, never shaded by
    /// density estimation or lit by next-event estimation).
    pub fn is_specular(&self) -> bool {
        match self {
            Bsdf::Mirror { .. }
            | Bsdf::Dielectric { .. }
            | Bsdf::ThinDielectric { .. }
            | Bsdf::Conductor { .. } => true,
            Bsdf::PlasticCoating(p) => p.coating().is_none(),
            _ => false,
        }
    }

    /// True for surfaces with a diffuse part, where photons are stored and the photon-map
    /// estimators read them (with [`split`](Self::split)'s base).
    pub fn is_diffuse(&self) -> bool {
        matches!(
            self,
            Bsdf::Diffuse { .. } | Bsdf::RoughDiffuse(_) | Bsdf::Plastic(_) | Bsdf::PlasticBase(_)
        )
    }

    /// The surface as the photon-map estimators shade it: the diffuse part they read the
    /// photon map with, and the rest, which camera paths continue by sampling. A diffuse
    /// surface is all base; a plastic is its base and its coating; every other surface is
    /// all rest; black is neither.
    pub fn split(&self) -> (Option<Bsdf>, Option<Bsdf>) {
        match *self {
            Bsdf::Black => (None, None),
            Bsdf::Diffuse { .. } | Bsdf::RoughDiffuse(_) | Bsdf::PlasticBase(_) => {
                (Some(*self), None)
            }
            Bsdf::Plastic(p) => (Some(Bsdf::PlasticBase(p)), Some(Bsdf::PlasticCoating(p))),
            b => (None, Some(b)),
        }
    }

    /// `n` turned to `wo`'s side: the two-sided surfaces' frame.
    fn facing(wo: Vec3, n: Vec3) -> Vec3 {
        if wo.dot(n) < 0.0 {
            -n
        } else {
            n
        }
    }

    /// The local frame of a microfacet lobe: a rough dielectric's `n` as given (its side
    /// tells outside from inside), the two-sided surfaces' turned to `wo`.
    fn lobe_frame(&self, wo: Vec3, n: Vec3) -> Frame {
        match self {
            Bsdf::RoughDielectric(..) => Frame::from_normal(n),
            _ => Frame::from_normal(Bsdf::facing(wo, n)),
        }
    }

    /// `f(wo, wi)` for the non-delta part, in 1/sr: `R/pi` for diffuse when both are on one
    /// side, the microfacet models' values, and 0 for delta lobes.
    pub fn eval(&self, wo: Vec3, wi: Vec3, n: Vec3) -> Rgb {
        self.eval_in(wo, wi, n, Transport::Radiance)
    }

    /// [`eval`](Self::eval) for a path carrying `mode` (only a rough dielectric's
    /// transmission differs).
    pub fn eval_in(&self, wo: Vec3, wi: Vec3, n: Vec3, mode: Transport) -> Rgb {
        if let Bsdf::Diffuse { reflectance } = self {
            return if wo.dot(n) * wi.dot(n) > 0.0 {
                *reflectance * FRAC_1_PI
            } else {
                Rgb::ZERO
            };
        }
        if self.is_specular() || matches!(self, Bsdf::Black) {
            return Rgb::ZERO;
        }
        let frame = self.lobe_frame(wo, n);
        let (o, i) = (frame.to_local(wo), frame.to_local(wi));
        match self {
            Bsdf::RoughDiffuse(d) => d.eval(o, i),
            Bsdf::RoughConductor(c) => c.eval(o, i),
            Bsdf::RoughDielectric(d, tint) => d.eval(o, i, mode) * tint.towards(wo, wi, n),
            Bsdf::Plastic(p) => p.eval(o, i),
            Bsdf::PlasticBase(p) => p.eval_base(o, i),
            Bsdf::PlasticCoating(p) => p.eval_coating(o, i),
            _ => Rgb::ZERO,
        }
    }

    /// Solid-angle pdf of [`sample`](Self::sample) for `wi` (its non-delta part).
    pub fn pdf(&self, wo: Vec3, wi: Vec3, n: Vec3) -> f32 {
        if let Bsdf::Diffuse { .. } = self {
            return if wo.dot(n) * wi.dot(n) > 0.0 {
                wi.dot(n).abs() * FRAC_1_PI
            } else {
                0.0
            };
        }
        if self.is_specular() || matches!(self, Bsdf::Black) {
            return 0.0;
        }
        let frame = self.lobe_frame(wo, n);
        let (o, i) = (frame.to_local(wo), frame.to_local(wi));
        match self {
            Bsdf::RoughDiffuse(d) => d.pdf(o, i),
            Bsdf::RoughConductor(c) => c.pdf(o, i),
            Bsdf::RoughDielectric(d, _) => d.pdf(o, i),
            Bsdf::Plastic(p) => p.pdf(o, i),
            Bsdf::PlasticBase(p) => p.pdf_base(o, i),
            Bsdf::PlasticCoating(p) => p.pdf_coating(o, i),
            _ => 0.0,
        }
    }

    /// Samples `wi` given `wo` from `u` in [0, 1)^3 (the third number picks reflection or
    /// refraction on a dielectric).
    pub fn sample(
        &self,
        wo: Vec3,
        n: Vec3,
        u: (f32, f32, f32),
        mode: Transport,
    ) -> Option<BsdfSample> {
        match *self {
            Bsdf::Black => None,
            Bsdf::Diffuse { reflectance } => {
                let n = if wo.dot(n) < 0.0 { -n } else { n };
                // Cosine-weighted hemisphere (Malley): weight = R/pi cos / (cos/pi) = R.
                let r = u.0.sqrt();
                let phi = 2.0 * PI * u.1;
                let z = (1.0 - u.0).max(0.0).sqrt();
                let local = Vec3::new(r * cos(phi), r * sin(phi), z);
                let wi = Frame::from_normal(n).to_world(local).normalize();
                let pdf = z * FRAC_1_PI;
                if !(pdf > 0.0) {
                    return None;
                }
                Some(BsdfSample {
                    wi,
                    weight: reflectance,
                    pdf,
                    specular: false,
                })
            }
            Bsdf::Mirror { reflectance } => {
                let wi = reflect(wo, n);
                Some(BsdfSample {
                    wi,
                    weight: reflectance,
                    pdf: 0.0,
                    specular: true,
                })
            }
            Bsdf::Dielectric { ior, tint } => {
                let cos_o = wo.dot(n);
                // Entering when wo is on the outside (n's side): eta = ior / 1.
                let (eta, nn) = if cos_o >= 0.0 {
                    (ior, n)
                } else {
                    (1.0 / ior, -n)
                };
                let cos_i = cos_o.abs();
                let f = fresnel_dielectric(cos_i, eta);
                if u.2 < f {
                    Some(BsdfSample {
                        wi: reflect(wo, nn),
                        weight: tint.reflectance,
                        pdf: 0.0,
                        specular: true,
                    })
                } else {
                    let wi = refract(wo, nn, eta)?;
                    let scale = match mode {
                        Transport::Radiance => 1.0 / (eta * eta),
                        Transport::Power => 1.0,
                    };
                    Some(BsdfSample {
                        wi,
                        weight: tint.transmittance * scale,
                        pdf: 0.0,
                        specular: true,
                    })
                }
            }
            Bsdf::Conductor {
                eta,
                k,
                specular_reflectance,
            } => {
                let nn = Bsdf::facing(wo, n);
                let f = fresnel_conductor(wo.dot(nn), eta, k);
                Some(BsdfSample {
                    wi: reflect(wo, nn),
                    weight: f * specular_reflectance,
                    pdf: 0.0,
                    specular: true,
                })
            }
            Bsdf::RoughConductor(_)
            | Bsdf::RoughDiffuse(_)
            | Bsdf::RoughDielectric(..)
            | Bsdf::Plastic(_)
            | Bsdf::PlasticBase(_)
            | Bsdf::PlasticCoating(_) => {
                let frame = self.lobe_frame(wo, n);
                let o = frame.to_local(wo);
                let s = match self {
                    Bsdf::RoughConductor(c) => c.sample(o, (u.0, u.1)),
                    Bsdf::RoughDiffuse(d) => d.sample(o, (u.0, u.1)),
                    Bsdf::RoughDielectric(d, tint) => d.sample(o, u, mode).map(|s| LobeSample {
                        weight: s.weight
                            * if s.wi.z * o.z > 0.0 {
                                tint.reflectance
                            } else {
                                tint.transmittance
                            },
                        ..s
                    }),
                    Bsdf::Plastic(p) => p.sample(o, u),
                    Bsdf::PlasticBase(p) => p.sample_base(o, (u.0, u.1)),
                    Bsdf::PlasticCoating(p) => p.sample_coating(o, (u.0, u.1)),
                    _ => None,
                };
                world_sample(&frame, s)
            }
            Bsdf::ThinDielectric { ior, tint } => {
                // Either side: the slab is symmetric, and light meets its first face from air.
                let f = thin_slab_reflectance(fresnel_dielectric(wo.dot(n).abs(), ior));
                let (wi, weight) = if u.2 < f {
                    let nn = if wo.dot(n) >= 0.0 { n } else { -n };
                    (reflect(wo, nn), tint.reflectance)
                } else {
                    (-wo, tint.transmittance)
                };
                Some(BsdfSample {
                    wi,
                    weight,
                    pdf: 0.0,
                    specular: true,
                })
            }
        }
    }
}

/// A local-frame lobe sample in world space.
fn world_sample(frame: &Frame, s: Option<LobeSample>) -> Option<BsdfSample> {
    let s = s?;
    Some(BsdfSample {
        wi: frame.to_world(s.wi).normalize(),
        weight: s.weight,
        pdf: s.pdf,
        specular: s.specular,
    })
}

/// Mirror `wo` about `n`.
pub fn reflect(wo: Vec3, n: Vec3) -> Vec3 {
    (2.0 * wo.dot(n) * n - wo).normalize()
}

/// Refracts `wo` (on `n`'s side) into the other side with `eta = n_other / n_this`;
/// `None` under total internal reflection.
pub fn refract(wo: Vec3, n: Vec3, eta: f32) -> Option<Vec3> {
    let cos_o = wo.dot(n);
    let sin2_t = (1.0 - cos_o * cos_o).max(0.0) / (eta * eta);
    if sin2_t >= 1.0 {
        return None;
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    Some((-wo / eta + (cos_o / eta - cos_t) * n).normalize())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Domain, Rng};

    #[test]
    fn diffuse_sampling_is_normalised_and_matches_pdf() {
        let b = Bsdf::Diffuse {
            reflectance: Rgb::splat(0.5),
        };
        let n = Vec3::new(0.2, 0.9, -0.1).normalize();
        let wo = Vec3::new(0.0, 1.0, 0.3).normalize();
        let mut rng = Rng::new(0, Domain::Test, 0);
        // Estimate the albedo by sampling and by the eval/pdf ratio: both must give R.
        let mut sum = 0.0f64;
        let n_samples = 20_000;
        for _ in 0..n_samples {
            let s = b
                .sample(
                    wo,
                    n,
                    (rng.next_f32(), rng.next_f32(), rng.next_f32()),
                    Transport::Radiance,
                )
                .unwrap();
            assert!(s.wi.dot(n) > 0.0);
            let ratio = b.eval(wo, s.wi, n) * s.wi.dot(n) / b.pdf(wo, s.wi, n);
            assert!((ratio - s.weight).abs().max_element() < 1e-4);
            sum += s.weight.x as f64;
        }
        assert!((sum / n_samples as f64 - 0.5).abs() < 1e-6);
    }

    #[test]
    fn fresnel_known_values() {
        // Normal incidence: ((eta - 1)/(eta + 1))^2 = 0.04 for eta = 1.5.
        assert!((fresnel_dielectric(1.0, 1.5) - 0.04).abs() < 1e-6);
        // Grazing: 1.
        assert!((fresnel_dielectric(0.0, 1.5) - 1.0).abs() < 1e-6);
        // Total internal reflection from inside glass beyond the critical angle (41.8 deg).
        let cos = cos(45f32.to_radians());
        assert_eq!(fresnel_dielectric(cos, 1.0 / 1.5), 1.0);
    }

    #[test]
    fn refraction_obeys_snell() {
        let n = Vec3::Y;
        let theta_o = 30f32.to_radians();
        let wo = Vec3::new(sin(theta_o), cos(theta_o), 0.0);
        let wi = refract(wo, n, 1.5).unwrap();
        let sin_t = wi.x.abs();
        assert!((sin_t - sin(theta_o) / 1.5).abs() < 1e-6);
        assert!(wi.y < 0.0);
    }

    #[test]
    fn a_thin_slab_reflects_twice_r_over_one_plus_r_and_passes_the_rest_straight_through() {
        // Normal incidence on ior 1.5: r = 0.04, R' = 0.08 / 1.04 (Stokes: the slab's
        // internal bounces summed), from either side.
        assert!((thin_slab_reflectance(0.04) - 0.08 / 1.04).abs() < 1e-7);
        assert_eq!(thin_slab_reflectance(0.0), 0.0);
        assert_eq!(thin_slab_reflectance(1.0), 1.0);
        let b = Bsdf::ThinDielectric {
            ior: 1.5,
            tint: Tint::CLEAR,
        };
        let n = Vec3::Y;
        for wo in [
            Vec3::new(0.6, 0.8, 0.0),
            Vec3::new(0.3, -0.9, 0.2).normalize(),
        ] {
            let expect = thin_slab_reflectance(fresnel_dielectric(wo.dot(n).abs(), 1.5));
            let mut reflected = 0u32;
            let samples = 20_000u32;
            for i in 0..samples {
                let u = (0.5, 0.5, (i as f32 + 0.5) / samples as f32);
                let s = b.sample(wo, n, u, Transport::Radiance).unwrap();
                assert!(s.specular && s.weight == Rgb::ONE);
                if s.wi.dot(n) * wo.dot(n) > 0.0 {
                    reflected += 1;
                    let mirrored = Vec3::new(-wo.x, wo.y, -wo.z);
                    assert!((s.wi - mirrored).length() < 1e-6, "{:?}", s.wi);
                } else {
                    // Straight through, no refraction.
                    assert_eq!(s.wi, -wo);
                }
            }
            let measured = reflected as f32 / samples as f32;
            assert!((measured - expect).abs() < 1e-4, "{measured} vs {expect}");
        }
    }

    #[test]
    fn mirror_reflects() {
        let wo = Vec3::new(1.0, 1.0, 0.0).normalize();
        let s = Bsdf::Mirror {
            reflectance: Rgb::ONE,
        }
        .sample(wo, Vec3::Y, (0.1, 0.2, 0.3), Transport::Radiance)
        .unwrap();
        assert!((s.wi - Vec3::new(-1.0, 1.0, 0.0).normalize()).length() < 1e-6);
    }

    // Every BSDF through the world-space interface (`Bsdf::sample`, `eval`, `pdf`) about a
    // tilted shading normal, so the frames, the flips to wo's side and the lobe choice are
    // tested along with the local models (which `microfacet`'s tests check on their own).

    use crate::math::{atan2, exp, ln, powf, sin_cos};
    use microfacet::Distribution::{Beckmann, Ggx};
    use Transport::{Power, Radiance};

    /// Samples per case.
    const SAMPLES: usize = 100_000;
    /// Histogram cells in `cos(theta)` about `n` and in `phi`; one more counts the samples
    /// that are specular or failed.
    const CELLS: (usize, usize) = (20, 40);
    const REST: usize = CELLS.0 * CELLS.1;
    /// Midpoints per cell side integrating the pdf and `f |cos|` over a cell.
    const MIDPOINTS: usize = 12;

    /// The shading normal of these tests: no axis, so every frame change shows.
    fn normal() -> Vec3 {
        Vec3::new(0.3, 0.8, -0.2).normalize()
    }

    /// A basis `(s, t)` about [`normal`] of the tests' own, not `Frame`'s.
    fn tangents() -> (Vec3, Vec3) {
        let s = normal().cross(Vec3::X).normalize();
        (s, normal().cross(s))
    }

    /// The unit vector at `z = cos(theta)` about [`normal`] and azimuth `phi` (radians).
    fn about(z: f64, phi: f64) -> Vec3 {
        let ((s, t), (sin_phi, cos_phi)) = (tangents(), sin_cos(phi));
        let r = (1.0 - z * z).max(0.0).sqrt();
        (s * (r * cos_phi) as f32 + t * (r * sin_phi) as f32 + normal() * z as f32).normalize()
    }

    fn dir((theta_deg, phi_deg): (f64, f64)) -> Vec3 {
        about(cos(theta_deg.to_radians()), phi_deg.to_radians())
    }

    /// The histogram cell of `w`.
    fn cell(w: Vec3) -> usize {
        let ((s, t), tau) = (tangents(), 2.0 * PI);
        let z = ((w.dot(normal()) + 1.0) * 0.5 * CELLS.0 as f32) as usize;
        let phi = atan2(w.dot(t), w.dot(s)).rem_euclid(tau) / tau * CELLS.1 as f32;
        z.min(CELLS.0 - 1) * CELLS.1 + (phi as usize).min(CELLS.1 - 1)
    }

    /// `ln Gamma(x)` for `x >= 0.5`: Lanczos' series (g = 7, 9 terms), relative error ~1e-15.
    fn ln_gamma(x: f64) -> f64 {
        #[allow(clippy::excessive_precision)]
        const C: [f64; 9] = [
            0.999_999_999_999_809_93,
            676.520_368_121_885_1,
            -1_259.139_216_722_402_8,
            771.323_428_777_653_13,
            -176.615_029_162_140_59,
            12.507_343_278_686_905,
            -0.138_571_095_265_720_12,
            9.984_369_578_019_571_6e-6,
            1.505_632_735_149_311_6e-7,
        ];
        let (x, tau) = (x - 1.0, 2.0 * std::f64::consts::PI);
        let series = (1..9).fold(C[0], |sum, i| sum + C[i] / (x + i as f64));
        0.5 * ln(tau) + (x + 0.5) * ln(x + 7.5) - (x + 7.5) + ln(series)
    }

    /// The chi-square distribution's upper tail `P(X > chi2)` for `dof` degrees of freedom,
    /// the regularised upper incomplete gamma function `Q(dof / 2, chi2 / 2)`: one minus the
    /// series of `P` below `x = a + 1`, Q's continued fraction (modified Lentz) above, so small
    /// tails keep their digits (Numerical Recipes, 3rd ed., sec. 6.2).
    fn chi_square_tail(chi2: f64, dof: f64) -> f64 {
        let (a, x) = (0.5 * dof, 0.5 * chi2);
        if !(x > 0.0) {
            return 1.0;
        }
        let prefactor = exp(a * ln(x) - x - ln_gamma(a));
        if x < a + 1.0 {
            let (mut term, mut sum, mut k) = (1.0 / a, 1.0 / a, a);
            while term > 1e-17 * sum {
                k += 1.0;
                term *= x / k;
                sum += term;
            }
            return 1.0 - prefactor * sum;
        }
        let floor = |v: f64| if v.abs() < 1e-300 { 1e-300 } else { v };
        let (mut b, mut c, mut d) = (x + 1.0 - a, 1e300, 1.0 / (x + 1.0 - a));
        let mut h = d;
        for i in (1..10_000).map(|i| i as f64) {
            let an = -i * (i - a);
            b += 2.0;
            (d, c) = (1.0 / floor(an * d + b), floor(b + an / c));
            h *= d * c;
            if (d * c - 1.0).abs() < 1e-16 {
                break;
            }
        }
        prefactor * h
    }

    /// Pearson's chi-square of `observed` against `expected` counts (equal totals), the cells
    /// sorted by expectation and those expecting fewer than 5 pooled until the pool does (as
    /// pbrt-v4's `Chi2Test`): `(chi2, degrees of freedom)`.
    fn pearson(observed: &[f64], expected: &[f64], label: &str) -> (f64, f64) {
        let mut order: Vec<usize> = (0..expected.len()).collect();
        order.sort_by(|&i, &j| expected[i].total_cmp(&expected[j]));
        let (mut chi2, mut cells, mut pool) = (0.0, 0.0, (0.0, 0.0));
        for (o, e) in order.into_iter().map(|i| (observed[i], expected[i])) {
            assert!(
                e > 0.0 || o == 0.0,
                "{label}: {o} samples in a cell the pdf leaves none to"
            );
            if e < 5.0 || (pool.1 > 0.0 && pool.1 < 5.0) {
                pool = (pool.0 + o, pool.1 + e);
            } else {
                (chi2, cells) = (chi2 + (o - e) * (o - e) / e, cells + 1.0);
            }
        }
        if pool.1 > 0.0 {
            (chi2, cells) = (chi2 + (pool.0 - pool.1).powi(2) / pool.1, cells + 1.0);
        }
        (chi2, cells - 1.0)
    }

    /// A sample's weight as power: radiance refracted into `eta = n_i / n_o` (the indices on
    /// wi's and wo's sides) is scaled by `1 / eta^2`, power is not.
    fn as_power(b: &Bsdf, wo: Vec3, wi: Vec3, mode: Transport) -> f64 {
        let (o, i) = (wo.dot(normal()), wi.dot(normal()));
        match b {
            Bsdf::RoughDielectric(d, _) if mode == Radiance && o * i < 0.0 => {
                (if o > 0.0 { d.ior } else { 1.0 / d.ior }).powi(2) as f64
            }
            _ => 1.0,
        }
    }

    /// How far a model's albedo may exceed 1: a smooth plastic's `R_int` is Egan and
    /// Hilgeman's fit, 0.08% above its integral for ior 1.5, so the plastic reflects 1.0011 at
    /// 30 degrees (f64 quadrature of the model), as Mitsuba 3's does.
    fn excess(b: &Bsdf) -> f64 {
        match b {
            Bsdf::Plastic(p) if p.coating().is_none() => 2e-3,
            _ => 0.0,
        }
    }

    type Case = (&'static str, Bsdf, (f64, f64), Transport);

    /// The cases of the tests below: name, BSDF, wo's (theta, phi) about n in degrees, mode.
    /// Every colour is 1 (the conductors' `eta = k = 0`: F = 1); wo also behind n where the
    /// surface is two-sided, and inside glass below and beyond the critical angle (41.8 deg).
    fn cases() -> Vec<Case> {
        let ggx = Microfacet::new(Ggx, 0.3, 0.3);
        let conductor = |microfacet| {
            Bsdf::RoughConductor(RoughConductor {
                microfacet,
                eta: Rgb::ZERO,
                k: Rgb::ZERO,
                specular_reflectance: Rgb::ONE,
            })
        };
        let beckmann = conductor(Microfacet::new(Beckmann, 0.15, 0.4));
        let diffuse = Bsdf::Diffuse {
            reflectance: Rgb::ONE,
        };
        let smooth = Plastic::new(None, 1.5, Rgb::ONE, Rgb::ONE, false);
        let rough_coating = Some(Microfacet::new(Ggx, 0.2, 0.2));
        let rough = Plastic::new(rough_coating, 1.5, Rgb::ONE, Rgb::ONE, false);
        let (plastic, base, coating) = (Bsdf::Plastic, Bsdf::PlasticBase, Bsdf::PlasticCoating);
        let mut cases: Vec<Case> = [
            ("diffuse", diffuse, (30.0, 10.0)),
            ("diffuse", diffuse, (120.0, 200.0)),
            ("GGX 0.3 conductor", conductor(ggx), (30.0, 10.0)),
            ("GGX 0.3 conductor", conductor(ggx), (70.0, 100.0)),
            ("GGX 0.3 conductor", conductor(ggx), (150.0, 250.0)),
            ("Beckmann 0.15 x 0.4 conductor", beckmann, (50.0, 40.0)),
            ("smooth plastic", plastic(smooth), (30.0, 0.0)),
            ("smooth plastic", plastic(smooth), (110.0, 60.0)),
            ("smooth plastic base", base(smooth), (40.0, 0.0)),
            ("GGX 0.2 plastic", plastic(rough), (30.0, 0.0)),
            ("GGX 0.2 plastic", plastic(rough), (110.0, 60.0)),
            ("GGX 0.2 plastic base", base(rough), (40.0, 0.0)),
            ("GGX 0.2 plastic coating", coating(rough), (40.0, 0.0)),
            ("GGX 0.2 plastic coating", coating(rough), (105.0, 300.0)),
        ]
        .map(|(name, b, wo)| (name, b, wo, Radiance))
        .into();
        let glass = Bsdf::RoughDielectric(
            RoughDielectric {
                microfacet: ggx,
                ior: 1.5,
            },
            Tint::CLEAR,
        );
        for wo in [(40.0, 20.0), (140.0, 80.0), (115.0, 300.0)] {
            cases.extend([Radiance, Power].map(|mode| ("GGX 0.3 glass", glass, wo, mode)));
        }
        cases
    }

    /// Draws [`SAMPLES`] samples of a case and checks that
    /// - each is finite and non-negative with a unit `wi` and, unless specular, has
    ///   `pdf(wi) = s.pdf` and `weight = f |cos| / pdf(wi)` to 1e-3 (or 1e-5 absolute: the
    ///   world frame's round trip moves `wi` by 1e-7, which near a microfacet's critical angle
    ///   changes f and the pdf by 0.4%, and a cosine below 1e-4, even its sign, by more than
    ///   1e-3, so such grazing samples go unchecked);
    /// - the non-specular directions pass Pearson's chi-square test against the pdf
    ///   integrated over each cell, at a significance of 0.01 Sidak-corrected over `tests`;
    /// - the albedo `E[weight]`, as power, is at most 1 plus 3 standard errors (plus
    ///   [`excess`]), and within 1% of `int f |cos| dw` plus the specular samples' share.
    ///
    /// Returns the albedo.
    fn check((name, bsdf, wo, mode): Case, tests: usize) -> f64 {
        let (n, label) = (normal(), format!("{name}, wo at {wo:?} deg, {mode:?}"));
        let mut rng = Rng::new(0, Domain::Test, (wo.0 * 1000.0 + wo.1) as u64);
        let wo = dir(wo);
        let (mut observed, mut moments, mut specular) = (vec![0.0; REST + 1], [0.0; 4], 0.0);
        for _ in 0..SAMPLES {
            let u = (rng.next_f32(), rng.next_f32(), rng.next_f32());
            let Some(s) = bsdf.sample(wo, n, u, mode) else {
                observed[REST] += 1.0;
                continue;
            };
            let (w, unit) = (s.weight, (s.wi.length() - 1.0).abs() < 1e-4);
            let finite = w.is_finite() && w.min_element() >= 0.0 && s.pdf.is_finite();
            assert!(unit && finite && s.pdf >= 0.0, "{label}: {s:?}");
            let (x, p) = (w.x as f64, w.x as f64 * as_power(&bsdf, wo, s.wi, mode));
            for (m, v) in moments.iter_mut().zip([x, x * x, p, p * p]) {
                *m += v / SAMPLES as f64;
            }
            if s.specular {
                assert_eq!(s.pdf, 0.0, "{label}");
                (specular, observed[REST]) = (specular + x / SAMPLES as f64, observed[REST] + 1.0);
                continue;
            }
            let pdf = bsdf.pdf(wo, s.wi, n);
            let f_cos_pdf = bsdf.eval_in(wo, s.wi, n, mode) * s.wi.dot(n).abs() / pdf;
            let error = (f_cos_pdf - w).abs().max_element();
            let grazing = s.wi.dot(n).abs() < 1e-4;
            let pdf_ok = (pdf - s.pdf).abs() <= 1e-3 * s.pdf + 1e-5;
            assert!(pdf_ok || grazing, "{label}: pdf {pdf}, {s:?}");
            let weight_ok = error <= 1e-3 * x as f32 + 1e-5;
            assert!(weight_ok || grazing, "{label}: {f_cos_pdf}, {s:?}");
            observed[cell(s.wi)] += 1.0;
        }
        // The expected counts and int f |cos| dw by the midpoint rule, dw = dz dphi.
        let (k, m) = (CELLS.0 * MIDPOINTS, CELLS.1 * MIDPOINTS);
        let dw = (2.0 / k as f64) * (2.0 * PI as f64 / m as f64);
        let (mut expected, mut integral) = (vec![0.0; REST + 1], specular);
        for (i, j) in (0..k).flat_map(|i| (0..m).map(move |j| (i, j))) {
            let z = -1.0 + (i as f64 + 0.5) * 2.0 / k as f64;
            let wi = about(z, (j as f64 + 0.5) * 2.0 * PI as f64 / m as f64);
            let c = i / MIDPOINTS * CELLS.1 + j / MIDPOINTS;
            expected[c] += bsdf.pdf(wo, wi, n) as f64 * dw * SAMPLES as f64;
            integral += bsdf.eval_in(wo, wi, n, mode).x as f64 * z.abs() * dw;
        }
        expected[REST] = (SAMPLES as f64 - expected.iter().sum::<f64>()).max(0.0);
        let (chi2, dof) = pearson(&observed, &expected, &label);
        let p_value = chi_square_tail(chi2, dof);
        let significance = 1.0 - powf(0.99, 1.0 / tests as f64);
        assert!(
            p_value > significance,
            "{label}: chi2 {chi2}, {dof} dof, p {p_value:e}"
        );
        let albedo = moments[0];
        let error = ((moments[3] - moments[2].powi(2)).max(0.0) / SAMPLES as f64).sqrt();
        let bound = 1.0 + 3.0 * error + 1e-6 + excess(&bsdf);
        assert!(
            moments[2] <= bound,
            "{label}: albedo {} > {bound}",
            moments[2]
        );
        assert!(
            (albedo - integral).abs() <= 1e-2 * integral,
            "{label}: {albedo} vs {integral}"
        );
        albedo
    }

    /// Checks the cases whose BSDF is `family`'s, returning their albedos.
    fn check_family(family: impl Fn(&Bsdf) -> bool) -> Vec<f64> {
        let cases = cases();
        let tests = cases.len();
        let family = cases.into_iter().filter(|c| family(&c.1));
        family.map(|c| check(c, tests)).collect()
    }

    #[test]
    fn chi_square_tail_matches_known_values() {
        // Quantiles of the chi-square distribution for 1, 10 and 100 dof, both branches.
        for (chi2, dof, tail) in [
            (3.841_458_820_694_124, 1.0, 0.05),
            (23.209_251_158_954_356, 10.0, 0.01),
            (2.558_212_160_187_206_3, 10.0, 0.99),
            (135.806_723_171_026_76, 100.0, 0.01),
        ] {
            let q = chi_square_tail(chi2, dof);
            assert!(
                (q / tail - 1.0).abs() < 1e-9,
                "{chi2}, {dof}: {q} vs {tail}"
            );
        }
        // Even dof: Q = exp(-x/2) sum_{j < dof/2} (x/2)^j / j!, down to tails of 1e-40.
        for (dof, chi2) in [(2, 0.5), (2, 180.0), (4, 3.0), (40, 30.0), (40, 300.0)] {
            let terms = (1..dof / 2).scan(1.0, |t, j| {
                *t *= 0.5 * chi2 / j as f64;
                Some(*t)
            });
            let closed = exp(-0.5 * chi2) * (1.0 + terms.sum::<f64>());
            let q = chi_square_tail(chi2, dof as f64);
            assert!(
                (q / closed - 1.0).abs() < 1e-9,
                "{chi2}, {dof}: {q} vs {closed}"
            );
        }
        assert!((ln_gamma(0.5) - 0.5 * ln(std::f64::consts::PI)).abs() < 1e-13);
    }

    #[test]
    fn diffuse_sampling_matches_its_pdf_and_reflects_all_light() {
        for albedo in check_family(|b| matches!(b, Bsdf::Diffuse { .. })) {
            assert!((albedo - 1.0).abs() < 1e-6, "{albedo}");
        }
    }

    /// The GGX 0.3 conductor of F = 1 reflects 0.864 at 30 degrees and 0.815 at 70 (f64
    /// quadrature of the model: 0.8639, 0.8153), losing the rest to single scattering: GGX's
    /// long tail sends 8% of normal incidence's reflections below the horizon.
    #[test]
    fn rough_conductor_sampling_matches_its_pdf_and_reflects_at_most_all_light() {
        let albedos = check_family(|b| matches!(b, Bsdf::RoughConductor(_)));
        for (albedo, expect) in albedos.into_iter().zip([0.8639, 0.8153, 0.8639]) {
            assert!((albedo - expect).abs() < 5e-3, "{albedo} vs {expect}");
        }
    }

    #[test]
    fn rough_dielectric_sampling_matches_its_pdf_and_scatters_at_most_all_light() {
        check_family(|b| matches!(b, Bsdf::RoughDielectric(..)));
    }

    #[test]
    fn plastic_sampling_matches_its_pdf_and_reflects_at_most_all_light() {
        check_family(|b| {
            matches!(
                b,
                Bsdf::Plastic(_) | Bsdf::PlasticBase(_) | Bsdf::PlasticCoating(_)
            )
        });
    }

    /// The delta BSDFs in a white furnace (every sample's power weight is 1): a perfect
    /// conductor (`eta = k = 0`, the scene format's `metal = "none"`) and a mirror reflect
    /// everything at every angle, normal incidence included; smooth and thin glass reflect or
    /// transmit all of it.
    #[test]
    fn delta_bsdfs_scatter_all_light() {
        let conductor = Bsdf::Conductor {
            eta: Rgb::ZERO,
            k: Rgb::ZERO,
            specular_reflectance: Rgb::ONE,
        };
        let mirror = Bsdf::Mirror {
            reflectance: Rgb::ONE,
        };
        let glass = [
            Bsdf::Dielectric {
                ior: 1.5,
                tint: Tint::CLEAR,
            },
            Bsdf::ThinDielectric {
                ior: 1.5,
                tint: Tint::CLEAR,
            },
        ];
        let n = normal();
        let directions = [
            (0.0, 0.0),
            (30.0, 10.0),
            (89.0, 0.0),
            (140.0, 80.0),
            (115.0, 300.0),
        ];
        let frames = directions.map(|wo| (n, dir(wo))).into_iter();
        for (n, wo) in frames.chain([(Vec3::Z, Vec3::Z), (Vec3::Z, -Vec3::Z)]) {
            for b in [conductor, mirror].into_iter().chain(glass) {
                for u in (0..100).map(|i| (0.5, 0.5, (i as f32 + 0.5) / 100.0)) {
                    let s = b.sample(wo, n, u, Power).unwrap();
                    let ok = s.specular && (s.weight - Rgb::ONE).abs().max_element() < 1e-6;
                    assert!(ok, "{b:?}, wo {wo}: {s:?}");
                }
            }
        }
    }

    #[test]
    fn bsdfs_are_reciprocal_in_world_space() {
        let close = |a: f32, b: f32, what: &str| {
            assert!(a > 0.0 && (a - b).abs() <= 1e-4 * a, "{what}: {a} vs {b}");
        };
        let pairs = [
            (20.0, 10.0, 50.0, 250.0),
            (70.0, 100.0, 10.0, 40.0),
            (85.0, 0.0, 40.0, 200.0),
        ];
        // Both above n, then both behind it (the two-sided surfaces, glass's inside).
        let behind = pairs.map(|(a, p, b, q)| (180.0 - a, p, 180.0 - b, q));
        for (name, b, _, _) in cases() {
            for (a, p, c, q) in pairs.into_iter().chain(behind) {
                let (a, c) = (dir((a, p)), dir((c, q)));
                close(b.eval(a, c, normal()).x, b.eval(c, a, normal()).x, name);
            }
        }
        // Transmission, n_o and n_i the indices on wo's and wi's sides: radiance obeys
        // f(wo, wi) / n_o^2 = f(wi, wo) / n_i^2 (see `RoughDielectric`), and power is
        // radiance's adjoint, f_power(wo, wi) = f_radiance(wi, wo).
        let glass = Bsdf::RoughDielectric(
            RoughDielectric {
                microfacet: Microfacet::new(Beckmann, 0.3, 0.2),
                ior: 1.5,
            },
            Tint::CLEAR,
        );
        let f = |wo, wi, mode| glass.eval_in(wo, wi, normal(), mode).x;
        let through = [
            (30.0, 0.0, 160.0, 170.0),
            (60.0, 45.0, 150.0, 230.0),
            (10.0, 300.0, 170.0, 100.0),
        ];
        for (a, p, c, q) in through {
            let (a, c) = (dir((a, p)), dir((c, q)));
            close(
                2.25 * f(a, c, Radiance),
                f(c, a, Radiance),
                "glass, radiance",
            );
            close(f(a, c, Power), f(c, a, Radiance), "glass, power entering");
            close(f(c, a, Power), f(a, c, Radiance), "glass, power leaving");
        }
    }
}
