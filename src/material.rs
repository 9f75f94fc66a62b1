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
}
