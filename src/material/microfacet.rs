//! Rough surfaces: the Beckmann and GGX microfacet distributions and the BSDFs built on them
//! (rough conductor, rough dielectric, Mitsuba 3's plastic and roughplastic).
//!
//! Everything works in the local shading frame: `z` is the shading normal, directions are unit
//! vectors pointing away from the surface, `wo` towards where the light goes, `wi` towards where
//! it comes from (the caller converts with `Frame::from_normal(n).to_local(..)`).
//!
//! The model is Walter et al. 2007, "Microfacet Models for Refraction through Rough Surfaces"
//! (WMLT07), with the height-correlated Smith masking-shadowing of Heitz 2014, "Understanding
//! the Masking-Shadowing Function in Microfacet-Based BRDFs", and visible-normal sampling: Heitz
//! 2018, "Sampling the GGX Distribution of Visible Normals", and Heitz & d'Eon 2014,
//! "Importance Sampling Microfacet-Based BSDFs using the Distribution of Visible Normals", with
//! Jakob's numerical inversion for Beckmann (as Mitsuba 3). No finite input makes a function
//! panic or return NaN: cosines near zero give zero values and `None` samples.

use std::f32::consts::{FRAC_1_PI, FRAC_2_SQRT_PI, PI};

use glam::Vec2;

use crate::material::Transport::{self, Power, Radiance};
use crate::material::{fresnel_dielectric, reflect, refract};
use crate::math::{average, cos, exp, ln, sin_cos, Rgb, Vec3};

/// The smallest roughness: the lobe tends to a delta, which no density represents, and `D`
/// (about `1/(pi alpha^2)`) leaves f32's useful range. Callers treat `alpha = 0` as smooth.
const ALPHA_MIN: f32 = 1e-4;
/// The largest: beyond it stretched directions (`alpha * w.x`) and slopes overflow.
const ALPHA_MAX: f32 = 1e3;
const FRAC_1_SQRT_PI: f32 = 0.5 * FRAC_2_SQRT_PI;
/// `|ior - 1|` below which a rough dielectric is index-matched: its transmitted lobe is then
/// narrower than f32 resolves (`h_t = -(wo + eta wi)` cancels), so it becomes the
/// straight-through delta it tends to.
const INDEX_MATCHED: f32 = 1e-3;
/// Cosines at which roughplastic tabulates its coating's transmittance (Mitsuba 3's
/// `MI_ROUGH_TRANSMITTANCE_RES`).
const TRANSMITTANCE_RES: usize = 64;

/// `erfc` fit of Press et al., "Numerical Recipes" (`erfcc`), lowest power first.
#[rustfmt::skip]
#[allow(clippy::excessive_precision)]
const ERFC_FIT: [f32; 10] = [-1.26551223, 1.00002368, 0.37409196, 0.09678418, -0.18628806,
    0.27886807, -1.13520398, 1.48851587, -0.82215223, 0.17087277];
/// Giles 2010, "Approximating the erfinv function", single precision, highest power first:
/// for `w = -ln(1 - x^2) < 5` in `w - 2.5`, else in `sqrt(w) - 3`.
#[rustfmt::skip]
#[allow(clippy::excessive_precision)]
const ERFINV_FIT: [[f32; 9]; 2] = [
    [2.81022636e-08, 3.43273939e-07, -3.5233877e-06, -4.39150654e-06, 0.00021858087,
        -0.00125372503, -0.00417768164, 0.246640727, 1.50140941],
    [-0.000200214257, 0.000100950558, 0.00134934322, -0.00367342844, 0.00573950773,
        -0.0076224613, 0.00943887047, 1.00167406, 2.83297682],
];

/// `x` if it is finite and positive, else 0.
fn positive(x: f32) -> f32 {
    if x > 0.0 && x.is_finite() {
        x
    } else {
        0.0
    }
}

/// `x` in [lo, hi], NaN giving `lo` (`f32::clamp` would keep the NaN).
fn clamp(x: f32, lo: f32, hi: f32) -> f32 {
    x.max(lo).min(hi)
}

/// A non-delta sample, its weight made finite and non-negative.
fn glossy(wi: Vec3, weight: Rgb, pdf: f32) -> LobeSample {
    let weight = non_negative(weight);
    LobeSample {
        wi,
        weight,
        pdf,
        specular: false,
    }
}

/// `c` with negative channels clamped to 0, or 0 if a channel is not finite.
fn non_negative(c: Rgb) -> Rgb {
    if c.is_finite() {
        c.max(Rgb::ZERO)
    } else {
        Rgb::ZERO
    }
}

/// `erfc(x)` for `x >= 0` with relative error below 1.2e-7 everywhere ([`ERFC_FIT`]), so
/// Beckmann's `Lambda`, which needs `1 - erf(a)` at large `a`, keeps its digits.
fn erfc_positive(x: f32) -> f32 {
    let t = 1.0 / (1.0 + 0.5 * x);
    t * exp(-x * x + ERFC_FIT.iter().rev().fold(0.0, |p, &c| c + t * p))
}

/// The error function, absolute error below 2e-7: its Taylor series below 0.5 (where
/// `1 - erfc` would lose the relative accuracy of small values), `1 - erfc` above.
fn erf(x: f32) -> f32 {
    let a = x.abs();
    let a2 = a * a;
    let tail = 1.0 / 42.0 - a2 * (1.0 / 216.0 - a2 / 1320.0);
    let series = 1.0 - a2 * (1.0 / 3.0 - a2 * (0.1 - a2 * tail));
    let r = if a < 0.5 {
        FRAC_2_SQRT_PI * a * series
    } else {
        1.0 - erfc_positive(a)
    };
    r.copysign(x)
}

/// The inverse error function ([`ERFINV_FIT`], relative error about 4e-7), `x` kept inside
/// (-1, 1) so the result stays finite (|erfinv| <= 3.9).
fn erfinv(x: f32) -> f32 {
    let x = clamp(x, -1.0 + 6e-8, 1.0 - 6e-8);
    let w = -ln((1.0 - x) * (1.0 + x));
    let (fit, w) = if w < 5.0 {
        (&ERFINV_FIT[0], w - 2.5)
    } else {
        (&ERFINV_FIT[1], w.sqrt() - 3.0)
    };
    fit.iter().fold(0.0, |p, &c| c + p * w) * x
}

/// Which microfacet normal distribution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Distribution {
    /// Gaussian slopes (WMLT07 eq. 25).
    Beckmann,
    /// Trowbridge-Reitz, long-tailed (WMLT07 eq. 33).
    Ggx,
}

/// Anisotropic microfacet distribution (alpha_u along local x, alpha_v along local y). Build it
/// with [`Microfacet::new`], which clamps the roughness to the representable range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Microfacet {
    pub distribution: Distribution,
    pub alpha_u: f32,
    pub alpha_v: f32,
}

impl Microfacet {
    /// Clamps each `alpha` to [1e-4, 1e3] (NaN gives 1e-4): below 1e-4 the lobe tends to a
    /// delta, which no density represents; callers treat `alpha = 0` as smooth themselves.
    pub fn new(distribution: Distribution, alpha_u: f32, alpha_v: f32) -> Microfacet {
        let (alpha_u, alpha_v) = (
            clamp(alpha_u, ALPHA_MIN, ALPHA_MAX),
            clamp(alpha_v, ALPHA_MIN, ALPHA_MAX),
        );
        Microfacet {
            distribution,
            alpha_u,
            alpha_v,
        }
    }

    /// The normal distribution `D(m)` (1/sr), `int D(m) cos(theta_m) dw = 1`, 0 for `m.z <= 0`:
    /// Beckmann `exp(-(x^2/au^2 + y^2/av^2) / z^2) / (pi au av z^4)`, GGX
    /// `1 / (pi au av (x^2/au^2 + y^2/av^2 + z^2)^2)` (WMLT07 eqs. 25, 33, anisotropic form).
    /// Values whose projected density is below 1e-20 are flushed to 0 (as Mitsuba 3), so no
    /// pdf is so small that a weight overflows.
    pub fn d(&self, m: Vec3) -> f32 {
        let (x, y, z2) = (m.x / self.alpha_u, m.y / self.alpha_v, m.z * m.z);
        let norm = PI * self.alpha_u * self.alpha_v;
        let d = match self.distribution {
            Distribution::Beckmann => exp(-(x * x + y * y) / z2) / (norm * z2 * z2),
            Distribution::Ggx => 1.0 / (norm * (x * x + y * y + z2).powi(2)),
        };
        if m.z > 0.0 && d * m.z > 1e-20 && d.is_finite() {
            d
        } else {
            0.0
        }
    }

    /// Smith's `Lambda(w)` in the closed forms of Heitz 2014 (sec. 5), with
    /// `a = 1 / (alpha_w tan(theta))` and `alpha_w` the roughness projected on `w`'s azimuth:
    /// GGX `(sqrt(1 + 1/a^2) - 1) / 2`, Beckmann `(erf(a) - 1) / 2 + exp(-a^2) / (2 a sqrt(pi))`,
    /// exact rather than Walter's rational fit so the visible-normal pdf integrates to 1.
    /// Saturates at `f32::MAX` (it is infinite at `w.z = 0`).
    pub fn lambda(&self, w: Vec3) -> f32 {
        let xy = (self.alpha_u * w.x).powi(2) + (self.alpha_v * w.y).powi(2);
        // alpha_w^2 tan^2(theta) = 1 / a^2.
        let t2 = xy / (w.z * w.z);
        if !(xy > 0.0) {
            return 0.0;
        } else if !t2.is_finite() {
            return f32::MAX;
        }
        let l = match self.distribution {
            // sqrt(1 + t2) - 1 without its cancellation at small t2.
            Distribution::Ggx => t2 / (2.0 * (1.0 + (1.0 + t2).sqrt())),
            Distribution::Beckmann if t2 < 0.01 => 0.0, // a > 10: below 1e-45
            Distribution::Beckmann => {
                let a = 1.0 / t2.sqrt();
                0.5 * (exp(-a * a) * FRAC_1_SQRT_PI / a - erfc_positive(a))
            }
        };
        clamp(l, 0.0, f32::MAX)
    }

    /// Smith's masking `G1(w, m) = 1 / (1 + Lambda(w))` (Heitz 2014), 0 when `w` sees
    /// the back of `m` or lies on the other side of the macrosurface: `(w.m) w.z <= 0`.
    pub fn g1(&self, w: Vec3, m: Vec3) -> f32 {
        if !(w.dot(m) * w.z > 0.0) {
            return 0.0;
        }
        1.0 / (1.0 + self.lambda(w))
    }

    /// Height-correlated masking-shadowing `G2 = 1 / (1 + Lambda(wo) + Lambda(wi))` (Heitz 2014
    /// eq. 99; also for transmission, `Lambda` being even in `w.z`), 0 unless `(wo.m) wo.z > 0`
    /// and `(wi.m) wi.z > 0`.
    pub fn g(&self, wo: Vec3, wi: Vec3, m: Vec3) -> f32 {
        if !(wo.dot(m) * wo.z > 0.0 && wi.dot(m) * wi.z > 0.0) {
            return 0.0;
        }
        1.0 / (1.0 + self.lambda(wo) + self.lambda(wi))
    }

    /// Samples a visible normal for `wo` (wo.z > 0 assumed; the caller flips): GGX by Heitz
    /// 2018, Beckmann by Heitz & d'Eon 2014 with Jakob's Newton inversion of the slope CDF
    /// (Mitsuba 3's `sample_visible_11`), both in the configuration stretched to alpha = 1
    /// (Heitz & d'Eon 2014 sec. 4). For `wo.z < 0` it samples for `(wo.x, wo.y, -wo.z)`.
    /// Returns a unit `m` with `m.z >= 0`.
    pub fn sample_visible(&self, wo: Vec3, u: (f32, f32)) -> Vec3 {
        let (au, av) = (self.alpha_u, self.alpha_v);
        let v = Vec3::new(au * wo.x, av * wo.y, wo.z.abs()).normalize_or(Vec3::Z);
        let m = match self.distribution {
            Distribution::Ggx => ggx_visible_11(v, u),
            Distribution::Beckmann => {
                let (c, s) = Vec2::new(v.x, v.y).normalize_or(Vec2::X).into();
                // The slopes are drawn for wo in the xz plane: rotate them to wo's azimuth.
                let (sx, sy) = beckmann_visible_slopes_11(v.z, u);
                Vec3::new(s * sy - c * sx, -(s * sx + c * sy), 1.0)
            }
        };
        Vec3::new(au * m.x, av * m.y, m.z.max(0.0)).normalize_or(Vec3::Z)
    }

    /// pdf of [`sample_visible`](Self::sample_visible) over `m`'s solid angle, the distribution
    /// of visible normals `G1(wo, m) max(0, wo.m) D(m) / wo.z` (Heitz 2014 sec. 3, Heitz & d'Eon
    /// 2014).
    pub fn pdf_visible(&self, wo: Vec3, m: Vec3) -> f32 {
        let cos_om = wo.dot(m);
        if !(wo.z > 0.0 && cos_om > 0.0) {
            return 0.0;
        }
        positive(self.g1(wo, m) * cos_om * self.d(m) / wo.z)
    }
}

/// Heitz 2018, listing 1, for alpha = 1: a point on the disc seen from `v`, the half hidden
/// behind the hemisphere shrunk away, lifted onto the hemisphere.
fn ggx_visible_11(v: Vec3, u: (f32, f32)) -> Vec3 {
    let t1 = Vec3::new(-v.y, v.x, 0.0).normalize_or(Vec3::X);
    let t2 = v.cross(t1);
    let r = u.0.max(0.0).sqrt();
    let (sin_phi, cos_phi) = sin_cos(2.0 * PI * u.1);
    let (p1, s) = (r * cos_phi, 0.5 * (1.0 + v.z));
    let p2 = (1.0 - s) * (1.0 - p1 * p1).max(0.0).sqrt() + s * r * sin_phi;
    p1 * t1 + p2 * t2 + (1.0 - p1 * p1 - p2 * p2).max(0.0).sqrt() * v
}

/// Slopes of a visible Beckmann normal for alpha = 1 and `wo` at `cos_theta` in the xz plane.
/// In the `x = erf(slope)` domain the slope CDF is `1 + x + tan exp(-erfinv(x)^2) / sqrt(pi)`
/// (unnormalised) on `[-1, erf(cot)]`; Jakob's three Newton steps from the exact grazing-angle
/// solution invert it without the original fit's discontinuities. The other slope is Gaussian.
fn beckmann_visible_slopes_11(cos_theta: f32, u: (f32, f32)) -> (f32, f32) {
    // Below 1e-6 the CDF's normalisation (~ tan) swamps f32; the distribution stops changing.
    let cos_theta = clamp(cos_theta, 1e-6, 1.0);
    let tan_theta = (1.0 - cos_theta * cos_theta).max(0.0).sqrt() / cos_theta;
    // cot = inf at normal incidence: erf(inf) = 1 and tan exp(-inf) = 0, as they should.
    let cot_theta = 1.0 / tan_theta;
    let max_x = erf(cot_theta);
    let (u0, u1) = (clamp(u.0, 1e-6, 1.0 - 1e-6), clamp(u.1, 1e-6, 1.0 - 1e-6));
    let mut x = max_x - (max_x + 1.0) * erf((-ln(u0)).sqrt());
    let target = u0 * (1.0 + max_x + FRAC_1_SQRT_PI * tan_theta * exp(-cot_theta * cot_theta));
    for _ in 0..3 {
        let slope = erfinv(x);
        let value = 1.0 + x + FRAC_1_SQRT_PI * tan_theta * exp(-slope * slope) - target;
        let step = value / (1.0 - slope * tan_theta);
        if !step.is_finite() {
            break;
        }
        // The CDF's derivative vanishes at max_x: keep overshooting steps in the domain.
        x = clamp(x - step, -1.0, max_x);
    }
    (erfinv(x), erfinv(2.0 * u1 - 1.0))
}

/// Fresnel reflectance of a conductor with complex index eta + i k (per channel), exact
/// unpolarised formula (as in Mitsuba 3's `fresnel_conductor` and pbrt-v4's `FrComplex`):
/// `R = (r_s + r_p) / 2` with `a^2 + b^2 = sqrt((eta^2 - k^2 - sin^2)^2 + 4 eta^2 k^2)`.
/// `cos_i` is clamped to [0, 1]; 1 at grazing incidence.
pub fn fresnel_conductor(cos_i: f32, eta: Rgb, k: Rgb) -> Rgb {
    let c2 = cos_i.clamp(0.0, 1.0).powi(2);
    let s2 = 1.0 - c2;
    let channel = |i: usize| {
        let (eta, k) = (eta[i], k[i]);
        let t0 = eta * eta - k * k - s2;
        let a2b2 = (t0 * t0 + 4.0 * eta * eta * k * k).max(0.0).sqrt();
        let (t1, t2) = (a2b2 + c2, 2.0 * (c2 * 0.5 * (a2b2 + t0)).max(0.0).sqrt());
        let (t3, t4) = (a2b2 * c2 + s2 * s2, t2 * s2);
        // NaN only for eta = 1, k = 0 at grazing (0/0), where 0 is as good a limit as any.
        let rs = (t1 - t2) / (t1 + t2);
        // r_p / r_s is 0/0 only at normal incidence on eta = k = 0 (the perfect reflector),
        // where s and p coincide: 1.
        let rp_rs = if t3 + t4 > 0.0 {
            (t3 - t4) / (t3 + t4)
        } else {
            1.0
        };
        clamp(0.5 * rs * (1.0 + rp_rs), 0.0, 1.0)
    };
    Rgb::from_array([0, 1, 2].map(channel))
}

/// Mitsuba's `fresnel_diffuse_reflectance(eta)`: the Fresnel reflectance averaged over diffuse
/// (cosine-weighted) incidence, `2 int_0^1 F(mu, eta) mu dmu`, `eta = n_transmitted /
/// n_incident`. Mitsuba's pair of fits: Egan & Hilgeman 1973 for `eta < 1` (0.1% relative
/// error for 1/eta in [1, 1.5], 9.5% by 1/eta = 5), d'Eon & Irving 2011 for `eta >= 1` (0.2%
/// up to 10). Clamped to [0, 1].
pub fn fresnel_diffuse_reflectance(eta: f32) -> f32 {
    let x = 1.0 / eta;
    let r = if eta < 1.0 {
        -1.4399 * eta * eta + 0.7099 * eta + 0.6681 + 0.0636 * x
    } else {
        0.919_317 + x * (-3.4793 + x * (6.753_35 + x * (-7.809_89 + x * (4.985_54 - 1.368_81 * x))))
    };
    clamp(r, 0.0, 1.0)
}

/// A sampled direction: weight = f |cos wi| / pdf; pdf over solid angle of wi; `specular` true
/// only for delta lobes (pdf 0 then).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LobeSample {
    pub wi: Vec3,
    pub weight: Rgb,
    pub pdf: f32,
    pub specular: bool,
}

/// The half vector and `D(h) G(wo, wi, h) / (4 wo.z wi.z)` of microfacet reflection (WMLT07
/// eq. 20 without Fresnel); `None` unless both directions are above the surface.
fn reflection_dg(mf: &Microfacet, wo: Vec3, wi: Vec3) -> Option<(Vec3, f32)> {
    let (h, denom) = ((wo + wi).normalize_or_zero(), 4.0 * wo.z * wi.z);
    let ok = wo.z > 0.0 && wi.z > 0.0 && denom > 0.0 && h != Vec3::ZERO;
    ok.then(|| (h, positive(mf.d(h) * mf.g(wo, wi, h) / denom)))
}

/// pdf over `wi` of reflecting `wo` about a visible normal, `D_wo(h) / (4 wo.h)` (WMLT07 eq. 14).
fn reflection_pdf(mf: &Microfacet, wo: Vec3, wi: Vec3) -> f32 {
    let h = (wo + wi).normalize_or_zero();
    if !(wo.z > 0.0 && wi.z > 0.0 && wo.dot(h) > 0.0) {
        return 0.0;
    }
    positive(mf.pdf_visible(wo, h) / (4.0 * wo.dot(h)))
}

/// Reflects `wo` about a sampled visible normal `m`: `(wi, m, pdf, G2 / G1)`; `G2 / G1` is what
/// remains of `f cos / pdf` besides Fresnel.
fn sample_reflection(mf: &Microfacet, wo: Vec3, u: (f32, f32)) -> Option<(Vec3, Vec3, f32, f32)> {
    let m = mf.sample_visible(wo, u);
    let (cos_om, wi) = (wo.dot(m), reflect(wo, m));
    let pdf = positive(mf.pdf_visible(wo, m) / (4.0 * cos_om));
    let ok = wo.z > 0.0 && cos_om > 0.0 && wi.z > 0.0 && pdf > 0.0;
    ok.then(|| (wi, m, pdf, positive(mf.g(wo, wi, m) / mf.g1(wo, m))))
}

/// Rough conductor (WMLT07 eq. 20, reflection only):
/// `f = F(wo.h) D(h) G(wo, wi, h) / (4 |wo.z| |wi.z|) * specular_reflectance` with the exact
/// [`fresnel_conductor`]. Both directions on the z > 0 side (the caller flips so wo.z > 0;
/// conductors are two-sided in the caller).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RoughConductor {
    pub microfacet: Microfacet,
    pub eta: Rgb,
    pub k: Rgb,
    pub specular_reflectance: Rgb,
}

impl RoughConductor {
    /// `f(wo, wi)` (1/sr, no cosine); 0 unless both are above the surface.
    pub fn eval(&self, wo: Vec3, wi: Vec3) -> Rgb {
        reflection_dg(&self.microfacet, wo, wi).map_or(Rgb::ZERO, |(h, dg)| {
            let f = fresnel_conductor(wo.dot(h), self.eta, self.k);
            non_negative(f * self.specular_reflectance * dg)
        })
    }

    /// Solid-angle pdf of [`sample`](Self::sample), `D_wo(h) / (4 wo.h)`.
    pub fn pdf(&self, wo: Vec3, wi: Vec3) -> f32 {
        reflection_pdf(&self.microfacet, wo, wi)
    }

    /// Reflects `wo` about a visible normal, weight `F(wo.m) G2 / G1 * specular_reflectance`;
    /// `None` for `wo.z <= 0` or a reflection below the horizon.
    pub fn sample(&self, wo: Vec3, u: (f32, f32)) -> Option<LobeSample> {
        let (wi, m, pdf, g2_g1) = sample_reflection(&self.microfacet, wo, u)?;
        let f = fresnel_conductor(wo.dot(m), self.eta, self.k) * self.specular_reflectance;
        Some(glossy(wi, f * g2_g1, pdf))
    }
}

/// Rough dielectric (WMLT07: reflection eq. 20, transmission eq. 21) between the outside
/// (z > 0, index 1) and an inside of index `ior`; `wo` may be on either side. A visible normal
/// is sampled for `wo` (flipped to its side) and reflection chosen with probability `F(wo.m)`.
///
/// Transmission, with `n_o`, `n_i` the indices on `wo`'s and `wi`'s sides, `eta = n_i / n_o`
/// and `h = -(n_o wo + n_i wi) / |..|`: for [`Transport::Radiance`] WMLT07 eq. 21,
/// `f = |wi.h| |wo.h| n_o^2 (1 - F) D G / (|wi.z| |wo.z| (n_i wi.h + n_o wo.h)^2)`, which carries
/// the smooth dielectric's `1/eta^2` radiance scaling; for [`Transport::Power`] its adjoint
/// (`n_o^2` replaced by `n_i^2`: `f_power(wo, wi) = f_radiance(wi, wo)`, no scaling). So
/// `f_radiance(wo, wi) / n_o^2 = f_radiance(wi, wo) / n_i^2`. For `|ior - 1| < 1e-3` the
/// surface is index-matched: `sample` passes straight through (a delta), `eval`, `pdf` are 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RoughDielectric {
    pub microfacet: Microfacet,
    pub ior: f32,
}

/// WMLT07 eq. 16's `h_t` for `wo` above and `wi` below, `eta = n_wi / n_wo`, oriented to z > 0,
/// and `wo.h + eta wi.h` (the root of eq. 17's denominator).
fn transmission_half(wo: Vec3, wi: Vec3, eta: f32) -> Option<(Vec3, f32)> {
    let h = (-(wo + eta * wi)).normalize_or_zero();
    let h = if h.z < 0.0 { -h } else { h };
    let den = wo.dot(h) + eta * wi.dot(h);
    (h != Vec3::ZERO && den * den > 0.0).then_some((h, den))
}

impl RoughDielectric {
    /// The sign that puts `wo` above the surface, and `eta = n_other / n_wo`.
    fn side(&self, wo: Vec3) -> (f32, f32) {
        let (ior, s) = (clamp(self.ior, 1e-3, 1e3), 1f32.copysign(wo.z));
        (s, if s > 0.0 { ior } else { 1.0 / ior })
    }

    /// The flipped `(wo, wi, eta)`, or `None` when index-matched or either is grazing.
    fn oriented(&self, wo: Vec3, wi: Vec3) -> Option<(Vec3, Vec3, f32)> {
        let (s, eta) = self.side(wo);
        let ok = (self.ior - 1.0).abs() >= INDEX_MATCHED && wo.z != 0.0 && wi.z != 0.0;
        ok.then_some((wo * s, wi * s, eta))
    }

    /// `f(wo, wi)` (1/sr, no cosine): reflection when both are on one side, else transmission
    /// in `mode`'s convention (see the type).
    pub fn eval(&self, wo: Vec3, wi: Vec3, mode: Transport) -> Rgb {
        let Some((wo, wi, eta)) = self.oriented(wo, wi) else {
            return Rgb::ZERO;
        };
        let mf = &self.microfacet;
        if wi.z > 0.0 {
            let f =
                reflection_dg(mf, wo, wi).map(|(h, dg)| fresnel_dielectric(wo.dot(h), eta) * dg);
            return Rgb::splat(f.unwrap_or(0.0));
        }
        let Some((h, den)) = transmission_half(wo, wi, eta) else {
            return Rgb::ZERO;
        };
        let cos_oh = wo.dot(h);
        let t = (1.0 - fresnel_dielectric(cos_oh, eta)) * mf.d(h) * mf.g(wo, wi, h);
        let f = wi.dot(h).abs() * cos_oh * t / (wi.z.abs() * wo.z * den * den);
        let n2 = if mode == Power { eta * eta } else { 1.0 };
        Rgb::splat(positive(f * n2))
    }

    /// Solid-angle pdf of [`sample`](Self::sample): `D_wo(h) F / (4 wo.h)` for reflection,
    /// `D_wo(h) (1 - F) eta^2 |wi.h| / (wo.h + eta wi.h)^2` for transmission (WMLT07 eq. 17).
    pub fn pdf(&self, wo: Vec3, wi: Vec3) -> f32 {
        let Some((wo, wi, eta)) = self.oriented(wo, wi) else {
            return 0.0;
        };
        let mf = &self.microfacet;
        if wi.z > 0.0 {
            let h = (wo + wi).normalize_or_zero();
            return reflection_pdf(mf, wo, wi) * fresnel_dielectric(wo.dot(h), eta);
        }
        let Some((h, den)) = transmission_half(wo, wi, eta) else {
            return 0.0;
        };
        let (cos_oh, cos_ih) = (wo.dot(h), wi.dot(h));
        if !(cos_oh > 0.0 && cos_ih < 0.0) {
            return 0.0;
        }
        let t = 1.0 - fresnel_dielectric(cos_oh, eta);
        positive(mf.pdf_visible(wo, h) * t * eta * eta * -cos_ih / (den * den))
    }

    /// A visible normal for `wo` from `(u.0, u.1)`, reflection if `u.2 < F(wo.m)`, else
    /// refraction; weight `G2 / G1`, times `1/eta^2` for refracted radiance. `None` for grazing
    /// `wo` or a new direction on the wrong side.
    pub fn sample(&self, wo: Vec3, u: (f32, f32, f32), mode: Transport) -> Option<LobeSample> {
        let (s, eta) = self.side(wo);
        let n2 = if mode == Radiance {
            1.0 / (eta * eta)
        } else {
            1.0
        };
        if wo.z == 0.0 {
            return None;
        } else if !((self.ior - 1.0).abs() >= INDEX_MATCHED) {
            let (wi, weight) = (-wo, Rgb::splat(n2));
            return Some(LobeSample {
                wi,
                weight,
                pdf: 0.0,
                specular: true,
            });
        }
        let (wo, mf) = (wo * s, &self.microfacet);
        let m = mf.sample_visible(wo, (u.0, u.1));
        let f = fresnel_dielectric(wo.dot(m), eta);
        let reflected = u.2 < f;
        let wi = if reflected {
            reflect(wo, m)
        } else {
            refract(wo, m, eta)?
        };
        // pdf() itself rather than its terms at m: near the critical angle refraction is
        // ill-conditioned, and the two would differ by 1e-3, which MIS would see.
        let pdf = self.pdf(wo * s, wi * s);
        if !(wo.dot(m) > 0.0 && (wi.z > 0.0) == reflected && wi.z != 0.0 && pdf > 0.0) {
            return None;
        }
        let scale = if reflected { 1.0 } else { n2 };
        Some(glossy(
            wi * s,
            Rgb::splat(mf.g(wo, wi, m) / mf.g1(wo, m) * scale),
            pdf,
        ))
    }
}

/// Mitsuba 3's plastic / roughplastic: a dielectric coating of index `ior` over a diffuse base
/// of `diffuse_reflectance`, split into its two parts so a photon mapper can read its photon
/// map for the base and follow only the coating.
///
/// - base: `f_base = t(wo.z) t(wi.z) / eta^2 * diffuse / (pi (1 - R_int))` (Mitsuba's
///   `nonlinear = false`), or with `1 - diffuse R_int` for `nonlinear = true` (the geometric
///   series of internal bounces). Smooth: `t = 1 - F` at the macro normal and `R_int =
///   fresnel_diffuse_reflectance(1/eta)`, exactly Mitsuba 3's plastic. Rough, as Mitsuba 3's
///   roughplastic: `t(mu)` is one minus the coating lobe's directional albedo (tabulated at 64
///   cosines, interpolated linearly) and `R_int` that albedo seen from inside (`1/eta`),
///   cosine-averaged over the hemisphere; both integrated numerically in [`Plastic::new`]
///   (Gauss-Legendre, 24 x 24 nodes over the visible-normal sample space and 32 in `mu`;
///   averaged over azimuth for an anisotropic coating, which Mitsuba rejects).
/// - coating: smooth, a delta reflection of weight `F(wo.z) * specular_reflectance`; rough, the
///   microfacet lobe `F(wo.h) D G / (4 cos cos) * specular_reflectance`.
///
/// Both one-sided: zero when `wo.z <= 0` or `wi.z <= 0` (the caller flips for two-sided use).
/// Build once per material, not per hit: `new` integrates the rough tables (55k lobe samples,
/// four times that for an anisotropic coating: 6 ms for GGX, 30 ms for Beckmann, 120 ms for an
/// anisotropic Beckmann coating). The table makes the type 312 bytes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plastic {
    coating: Option<Microfacet>,
    eta: f32,
    diffuse_reflectance: Rgb,
    specular_reflectance: Rgb,
    nonlinear: bool,
    /// `R_int` (see the type).
    internal_reflectance: f32,
    /// `diffuse / (eta^2 (1 - R_int [diffuse]))`, the base's factor besides `t t / pi`.
    base_scale: Rgb,
    /// Mitsuba 3's `s_mean / (d_mean + s_mean)` of the mean reflectances.
    specular_sampling_weight: f32,
    /// `t(j / 63)` (rough coating only).
    external_transmittance: [f32; TRANSMITTANCE_RES],
}

/// Gauss-Legendre nodes and weights on [0, 1] (weights summing to 1): Newton on `P_n` in f64.
fn gauss_legendre(n: usize) -> Vec<(f32, f32)> {
    let node = |i: usize| {
        let (mut x, mut dp) = (
            cos(std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)),
            1.0,
        );
        for _ in 0..50 {
            let (mut p0, mut p1) = (1.0, x);
            for k in 1..n {
                let k = k as f64;
                (p0, p1) = (p1, ((2.0 * k + 1.0) * x * p1 - k * p0) / (k + 1.0));
            }
            dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
            x -= p1 / dp;
            if (p1 / dp).abs() < 1e-14 {
                break;
            }
        }
        (
            (0.5 * (1.0 + x)) as f32,
            (1.0 / ((1.0 - x * x) * dp * dp)) as f32,
        )
    };
    (0..n).map(node).collect()
}

/// Directional albedo at `cos_o = mu` of the coating lobe `F D G / (4 cos cos)`: the mean of
/// `F(wo.m) G2 / G1` over visible normals (Mitsuba 3's `eval_reflectance`, with this file's
/// height-correlated G), by quadrature over the sample space and the azimuths `(phi, weight)`.
fn coating_albedo(
    mf: &Microfacet,
    mu: f32,
    eta: f32,
    nodes: &[(f32, f32)],
    phis: &[(f32, f32)],
) -> f32 {
    let sin_o = (1.0 - mu * mu).max(0.0).sqrt();
    let mut sum = 0.0;
    for &(phi, w_phi) in phis {
        let (s, c) = sin_cos(phi);
        let wo = Vec3::new(sin_o * c, sin_o * s, mu);
        for &(x, wx) in nodes {
            for &(y, wy) in nodes {
                if let Some((_, m, _, g2_g1)) = sample_reflection(mf, wo, (x, y)) {
                    sum += w_phi * wx * wy * fresnel_dielectric(wo.dot(m), eta) * g2_g1;
                }
            }
        }
    }
    sum.clamp(0.0, 1.0)
}

/// Roughplastic's `(t(j / 63), R_int)` (see [`Plastic`]), the albedos by 24 x 24 node
/// Gauss-Legendre quadrature, `R_int = 2 int R(mu, 1/eta) mu dmu` by 32 nodes.
fn rough_coating_tables(mf: &Microfacet, eta: f32) -> ([f32; TRANSMITTANCE_RES], f32) {
    let nodes = gauss_legendre(24);
    // D is even in x and y: a quarter turn of azimuth covers them all.
    let quarter = gauss_legendre(4)
        .into_iter()
        .map(|(x, w)| (0.5 * PI * x, w));
    let phis: Vec<_> = if mf.alpha_u == mf.alpha_v {
        vec![(0.0, 1.0)]
    } else {
        quarter.collect()
    };
    let albedo = |mu: f32, eta: f32| coating_albedo(mf, mu, eta, &nodes, &phis);
    let mut t = [0.0; TRANSMITTANCE_RES];
    for (j, t) in t.iter_mut().enumerate() {
        *t = 1.0 - albedo((j as f32 / (TRANSMITTANCE_RES - 1) as f32).max(1e-6), eta);
    }
    let r_int = gauss_legendre(32)
        .into_iter()
        .map(|(mu, w)| 2.0 * w * mu * albedo(mu, 1.0 / eta));
    (t, clamp(r_int.sum(), 0.0, 1.0))
}

impl Plastic {
    /// A plastic with coating roughness `coating` (`None`: smooth) and index `ior` (clamped to
    /// [1e-3, 1e3]); `nonlinear = false` is Mitsuba's default (the base keeps the texture's
    /// colour). Precomputes `R_int`, the sampling weight and, for a rough coating, `t(mu)`.
    pub fn new(
        coating: Option<Microfacet>,
        ior: f32,
        diffuse_reflectance: Rgb,
        specular_reflectance: Rgb,
        nonlinear: bool,
    ) -> Plastic {
        let eta = clamp(ior, 1e-3, 1e3);
        let (external_transmittance, internal_reflectance) = match &coating {
            None => (
                [1.0; TRANSMITTANCE_RES],
                fresnel_diffuse_reflectance(1.0 / eta),
            ),
            Some(mf) => rough_coating_tables(mf, eta),
        };
        let plastic = Plastic {
            coating,
            eta,
            diffuse_reflectance,
            specular_reflectance,
            nonlinear,
            internal_reflectance,
            base_scale: Rgb::ZERO,
            specular_sampling_weight: 0.0,
            external_transmittance,
        };
        plastic.with_diffuse_reflectance(diffuse_reflectance)
    }

    /// The same plastic with another diffuse reflectance (a texture's value at a hit), cheaply:
    /// the coating's tables stay, the base's scale and the lobe choice's weight follow.
    pub fn with_diffuse_reflectance(&self, diffuse_reflectance: Rgb) -> Plastic {
        let diffuse = diffuse_reflectance.max(Rgb::ZERO);
        let s_mean = average(self.specular_reflectance.max(Rgb::ZERO));
        let r_int = Rgb::splat(self.internal_reflectance);
        let trapped = if self.nonlinear {
            diffuse * r_int
        } else {
            r_int
        };
        // The floor matters only for diffuse > 1 or an ior whose fit leaves R_int = 1.
        let escaping = (Rgb::ONE - trapped).max(Rgb::splat(1e-4)) * self.eta * self.eta;
        Plastic {
            diffuse_reflectance,
            base_scale: non_negative(diffuse / escaping),
            specular_sampling_weight: clamp(s_mean / (average(diffuse) + s_mean), 0.0, 1.0),
            ..*self
        }
    }

    pub fn coating(&self) -> Option<Microfacet> {
        self.coating
    }

    pub fn ior(&self) -> f32 {
        self.eta
    }

    pub fn diffuse_reflectance(&self) -> Rgb {
        self.diffuse_reflectance
    }

    pub fn specular_reflectance(&self) -> Rgb {
        self.specular_reflectance
    }

    /// The coating's transmittance `t(mu)` towards the base (see the type).
    fn transmittance(&self, mu: f32) -> f32 {
        if self.coating.is_none() {
            return 1.0 - fresnel_dielectric(mu, self.eta);
        }
        let (x, t) = (
            clamp(mu, 0.0, 1.0) * (TRANSMITTANCE_RES - 1) as f32,
            &self.external_transmittance,
        );
        let j = (x as usize).min(TRANSMITTANCE_RES - 2);
        t[j] + (x - j as f32) * (t[j + 1] - t[j])
    }

    /// The diffuse base `f_base(wo, wi)` (1/sr, no cosine); reciprocal.
    pub fn eval_base(&self, wo: Vec3, wi: Vec3) -> Rgb {
        if !(wo.z > 0.0 && wi.z > 0.0) {
            return Rgb::ZERO;
        }
        let t = self.transmittance(wo.z) * self.transmittance(wi.z);
        non_negative(self.base_scale * (t * FRAC_1_PI))
    }

    /// Cosine-weighted: `wi.z / pi` with both above the surface.
    pub fn pdf_base(&self, wo: Vec3, wi: Vec3) -> f32 {
        if wo.z > 0.0 && wi.z > 0.0 {
            wi.z * FRAC_1_PI
        } else {
            0.0
        }
    }

    /// A cosine-weighted (Malley) sample of the base, weight `pi f_base`.
    pub fn sample_base(&self, wo: Vec3, u: (f32, f32)) -> Option<LobeSample> {
        let (r, (s, c)) = (clamp(u.0, 0.0, 1.0).sqrt(), sin_cos(2.0 * PI * u.1));
        let wi = Vec3::new(r * c, r * s, (1.0 - r * r).max(0.0).sqrt()).normalize_or_zero();
        let t = self.transmittance(wo.z) * self.transmittance(wi.z);
        let pdf = self.pdf_base(wo, wi);
        (pdf > 0.0).then(|| glossy(wi, self.base_scale * t, pdf))
    }

    /// The rough coating `F(wo.h) D G / (4 wo.z wi.z) * specular_reflectance`; 0 for the smooth
    /// (delta) coating.
    pub fn eval_coating(&self, wo: Vec3, wi: Vec3) -> Rgb {
        let Some((h, dg)) = self.coating.and_then(|mf| reflection_dg(&mf, wo, wi)) else {
            return Rgb::ZERO;
        };
        non_negative(self.specular_reflectance * (fresnel_dielectric(wo.dot(h), self.eta) * dg))
    }

    /// `D_wo(h) / (4 wo.h)` for the rough coating; 0 for the smooth one.
    pub fn pdf_coating(&self, wo: Vec3, wi: Vec3) -> f32 {
        self.coating.map_or(0.0, |mf| reflection_pdf(&mf, wo, wi))
    }

    /// Smooth: the mirror direction, weight `F(wo.z) specular_reflectance`, `specular`. Rough: a
    /// visible normal's reflection, weight `F(wo.m) G2 / G1 specular_reflectance`.
    pub fn sample_coating(&self, wo: Vec3, u: (f32, f32)) -> Option<LobeSample> {
        let Some(mf) = &self.coating else {
            let f = self.specular_reflectance * fresnel_dielectric(wo.z, self.eta);
            let (wi, weight) = (Vec3::new(-wo.x, -wo.y, wo.z), non_negative(f));
            return (wo.z > 0.0).then_some(LobeSample {
                wi,
                weight,
                pdf: 0.0,
                specular: true,
            });
        };
        let (wi, m, pdf, g2_g1) = sample_reflection(mf, wo, u)?;
        let f = fresnel_dielectric(wo.dot(m), self.eta) * g2_g1;
        Some(glossy(wi, self.specular_reflectance * f, pdf))
    }

    /// The probability of choosing the coating, as Mitsuba 3: `p_s / (p_s + p_d)` with
    /// `p_s = R w`, `p_d = (1 - R)(1 - w)`, `w` the specular sampling weight and `R` the
    /// coating's reflectance at `wo` (`F(wo.z)` smooth, `1 - t(wo.z)` rough).
    pub fn coating_probability(&self, wo: Vec3) -> f32 {
        let (r, w) = (
            1.0 - self.transmittance(wo.z),
            self.specular_sampling_weight,
        );
        let p = r * w / (r * w + (1.0 - r) * (1.0 - w));
        if wo.z > 0.0 {
            clamp(p, 0.0, 1.0)
        } else {
            0.0
        }
    }

    /// The whole BSDF's non-delta part: base plus rough coating.
    pub fn eval(&self, wo: Vec3, wi: Vec3) -> Rgb {
        self.eval_base(wo, wi) + self.eval_coating(wo, wi)
    }

    /// The pdf of [`sample`](Self::sample): the lobes' mixture (the base's alone for the smooth
    /// coating, whose delta has no density).
    pub fn pdf(&self, wo: Vec3, wi: Vec3) -> f32 {
        let p = self.coating_probability(wo);
        (1.0 - p) * self.pdf_base(wo, wi) + p * self.pdf_coating(wo, wi)
    }

    /// `u.2 < coating_probability` picks the coating. The smooth coating's sample is `specular`
    /// with weight `F specular_reflectance / p`; every other is weighted by the whole
    /// `eval cos / pdf` (a one-sample mixture, as Mitsuba 3).
    pub fn sample(&self, wo: Vec3, u: (f32, f32, f32)) -> Option<LobeSample> {
        let p = self.coating_probability(wo);
        let coating = u.2 < p;
        let s = if coating {
            self.sample_coating(wo, (u.0, u.1))
        } else {
            self.sample_base(wo, (u.0, u.1))
        }?;
        if s.specular {
            return Some(LobeSample {
                weight: non_negative(s.weight / p),
                ..s
            });
        }
        let pdf = positive(self.pdf(wo, s.wi));
        (pdf > 0.0).then(|| glossy(s.wi, self.eval(wo, s.wi) * (s.wi.z / pdf), pdf))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::atan2;
    use crate::rng::{Domain, Rng};
    use std::f64::consts::PI as PI64;
    use Distribution::{Beckmann, Ggx};

    /// The unit vector at `z` and azimuth `phi` (radians).
    fn at(z: f64, phi: f64) -> Vec3 {
        let (s, c) = sin_cos(phi);
        let r = (1.0 - z * z).max(0.0).sqrt();
        Vec3::new((r * c) as f32, (r * s) as f32, z as f32)
    }

    fn dir(theta_deg: f64, phi_deg: f64) -> Vec3 {
        at(cos(theta_deg.to_radians()), phi_deg.to_radians())
    }

    fn conductor(microfacet: Microfacet, eta: Rgb, k: Rgb) -> RoughConductor {
        let specular_reflectance = Rgb::ONE;
        RoughConductor {
            microfacet,
            eta,
            k,
            specular_reflectance,
        }
    }

    /// `int f dw` at the midpoints of an `n.0 x n.1` grid in (v, phi), `(z, dz/dv) = z_of(v)`.
    fn quad(f: impl Fn(Vec3) -> f64, n: (usize, usize), z_of: impl Fn(f64) -> (f64, f64)) -> f64 {
        let cells = (0..n.0 * n.1).map(|i| ((i / n.1) as f64 + 0.5, (i % n.1) as f64 + 0.5));
        let sum: f64 = cells
            .map(|(v, phi)| {
                let (z, dz) = z_of(v / n.0 as f64);
                f(at(z, 2.0 * PI64 * phi / n.1 as f64)) * dz
            })
            .sum();
        sum * 2.0 * PI64 / (n.0 * n.1) as f64
    }

    /// The upper hemisphere at `theta = (pi/2) v^2`, resolving lobes down to alpha = 0.05.
    fn quad_pole(f: impl Fn(Vec3) -> f64, n: (usize, usize)) -> f64 {
        let theta = |v: f64| 0.5 * PI64 * v * v;
        quad(f, n, |v| {
            (cos(theta(v)), crate::math::sin(theta(v)) * PI64 * v)
        })
    }

    fn quad_sphere(f: impl Fn(Vec3) -> f64) -> f64 {
        quad(f, (256, 256), |v| (2.0 * v - 1.0, 2.0))
    }

    /// `u.0, u.1` on an n x n midpoint grid, `u.2` from the golden-ratio sequence: albedos
    /// converge without Monte Carlo noise.
    fn grid(n: usize) -> impl Iterator<Item = (f32, f32, f32)> {
        let mid = move |k: usize| (k as f32 + 0.5) / n as f32;
        let golden = |i: usize| (i as f64 * 0.618_033_988_749_895).fract() as f32;
        (0..n * n).map(move |i| (mid(i / n), mid(i % n), golden(i)))
    }

    /// The grid mean of `weight.x`, failed samples counting 0.
    fn albedo(sample: impl Fn((f32, f32, f32)) -> Option<LobeSample>, n: usize) -> f64 {
        let sum: f64 = grid(n).filter_map(sample).map(|s| s.weight.x as f64).sum();
        sum / (n * n) as f64
    }

    type Sample<'a> = &'a dyn Fn((f32, f32, f32)) -> Option<LobeSample>;

    /// Checks random samples against `eval` and `pdf` (`weight = f |cos| / pdf` and the same pdf
    /// to 1e-3), and that `int pdf` equals the fraction of non-specular samples, so is at most 1
    /// and short of it only by the samples rejected below the horizon.
    fn check_lobe(sample: Sample, eval: &dyn Fn(Vec3) -> Rgb, pdf: &dyn Fn(Vec3) -> f32) {
        let (mut rng, n, mut accepted) = (Rng::new(0, Domain::Test, 1), 10_000, 0);
        for _ in 0..n {
            let u = (rng.next_f32(), rng.next_f32(), rng.next_f32());
            let Some(s) = sample(u).filter(|s| !s.specular) else {
                continue;
            };
            accepted += 1;
            let p = pdf(s.wi);
            let expect = eval(s.wi) * s.wi.z.abs() / p;
            let error = (expect - s.weight).abs().max_element();
            assert!((s.wi.length() - 1.0).abs() < 1e-4, "{s:?}");
            assert!((p - s.pdf).abs() <= 1e-3 * s.pdf, "pdf {p} vs {s:?}");
            assert!(
                error <= 1e-3 * expect.max_element() + 1e-6,
                "{expect} vs {s:?}"
            );
        }
        let (total, accepted) = (quad_sphere(|wi| pdf(wi) as f64), accepted as f64 / n as f64);
        assert!(
            total <= 1.01 && (total - accepted).abs() < 1e-2,
            "{total} vs {accepted}"
        );
    }

    #[test]
    fn erf_and_erfinv_match_known_values() {
        let erfs: [(f32, f64); 3] = [
            (0.1, 0.112_462_916),
            (0.5, 0.520_499_878),
            (2.0, 0.995_322_265),
        ];
        for (x, e) in erfs.into_iter().chain([(-1.5, -0.966_105_146)]) {
            assert!((erf(x) as f64 - e).abs() < 3e-7, "erf({x}) = {}", erf(x));
        }
        assert!((erfc_positive(3.0) / 2.209_049_7e-5 - 1.0).abs() < 1e-5);
        let erfinvs: [(f32, f64); 3] = [
            (0.01, 0.008_862_501),
            (0.5, 0.476_936_276),
            (0.999, 2.326_753_766),
        ];
        for (x, e) in erfinvs.into_iter().chain([(-0.9, -1.163_087_154)]) {
            let relative = erfinv(x) as f64 / e - 1.0;
            assert!(relative.abs() < 1e-5, "erfinv({x}) = {}", erfinv(x));
        }
        for x in (-99..=99).map(|i| i as f32 / 100.0) {
            assert!((erf(erfinv(x)) - x).abs() < 1e-6, "{x}");
        }
    }

    #[test]
    fn d_integrates_to_one_over_the_projected_hemisphere() {
        let alphas = [
            (0.05, 0.05),
            (0.3, 0.3),
            (1.0, 1.0),
            (0.05, 0.3),
            (0.3, 1.0),
        ];
        for (dist, (au, av)) in [Beckmann, Ggx]
            .into_iter()
            .flat_map(|d| alphas.map(|a| (d, a)))
        {
            let mf = Microfacet::new(dist, au, av);
            let i = quad_pole(|m| (mf.d(m) * m.z) as f64, (1000, 32));
            assert!((i - 1.0).abs() < 1e-2, "{mf:?}: {i}");
        }
    }

    #[test]
    fn visible_normal_pdf_integrates_to_one() {
        let alphas = [(0.1, 0.1), (0.5, 0.5), (0.2, 0.8)];
        for (dist, (au, av)) in [Beckmann, Ggx]
            .into_iter()
            .flat_map(|d| alphas.map(|a| (d, a)))
        {
            for wo in [Vec3::Z, dir(45.0, 30.0), dir(80.0, 120.0)] {
                let mf = Microfacet::new(dist, au, av);
                let i = quad_pole(|m| mf.pdf_visible(wo, m) as f64, (500, 64));
                assert!((i - 1.0).abs() < 1e-2, "{mf:?} {wo}: {i}");
            }
        }
    }

    #[test]
    fn smith_lambda_and_height_correlated_g_match_closed_forms() {
        // alpha_w tan(theta) = 0.5 tan(60), then 1.0 tan(80) through the anisotropic projection
        // (w along y): Lambda from the closed forms in f64.
        let cases = [(0.5, dir(60.0, 0.0), 0.013_161_894, 0.161_437_83)];
        for (av, w, beckmann, ggx) in
            cases
                .into_iter()
                .chain([(1.0, dir(80.0, 90.0), 1.149_323_8, 2.379_385_2)])
        {
            for (dist, expect) in [(Beckmann, beckmann), (Ggx, ggx)] {
                let (mf, wi) = (Microfacet::new(dist, 0.5, av), dir(30.0, 200.0));
                let (lo, li) = (mf.lambda(w), mf.lambda(wi));
                assert!((lo / expect - 1.0).abs() < 1e-4, "{mf:?}: {lo} vs {expect}");
                assert!((mf.g1(w, Vec3::Z) - 1.0 / (1.0 + lo)).abs() < 1e-7);
                assert!((mf.g(w, wi, Vec3::Z) - 1.0 / (1.0 + lo + li)).abs() < 1e-7);
                // A microfacet facing away from w: masked.
                let away = Vec3::new(-w.x, -w.y, 0.01).normalize();
                assert_eq!(
                    (mf.g1(w, away), mf.g(w, wi, away), mf.g(wi, w, away)),
                    (0.0, 0.0, 0.0)
                );
            }
        }
    }

    /// Pearson's chi-square of 100k visible normals in 10 x 16 (cos theta, phi) bins against
    /// the pdf integrated per bin (32 x 4 midpoints, dw = dz dphi), sparse bins pooled;
    /// critical value at p = 0.001 (Wilson-Hilferty).
    fn chi_square_visible(mf: Microfacet, wo: Vec3) {
        let (mut observed, mut rng, tau) = ([0.0f64; 160], Rng::new(0, Domain::Test, 7), 2.0 * PI);
        for _ in 0..100_000 {
            let m = mf.sample_visible(wo, rng.next_2d());
            assert!((m.length() - 1.0).abs() < 1e-4 && m.z >= 0.0, "{m}");
            let phi_bin = ((atan2(m.y, m.x).rem_euclid(tau) / tau * 16.0) as usize).min(15);
            observed[((m.z * 10.0) as usize).min(9) * 16 + phi_bin] += 1.0;
        }
        let (mut chi2, mut bins, mut pool) = (0.0, 0.0f64, (0.0, 0.0));
        for (b, &o) in observed.iter().enumerate() {
            let (dz, dphi) = (1.0 / 320.0, PI64 / 32.0);
            let z = |k: usize| ((b / 16 * 32 + k / 4) as f64 + 0.5) * dz;
            let phi = |k: usize| ((b % 16 * 4 + k % 4) as f64 + 0.5) * dphi;
            let pdf = |k: usize| mf.pdf_visible(wo, at(z(k), phi(k))) as f64;
            let e = (0..128).map(pdf).sum::<f64>() * dz * dphi * 1e5;
            if e < 5.0 {
                pool = (pool.0 + o, pool.1 + e);
            } else {
                (chi2, bins) = (chi2 + (o - e) * (o - e) / e, bins + 1.0);
            }
        }
        assert!(pool.1 > 0.0 || pool.0 == 0.0, "samples where the pdf is 0");
        if pool.1 > 0.0 {
            (chi2, bins) = (chi2 + (pool.0 - pool.1).powi(2) / pool.1, bins + 1.0);
        }
        let k = bins - 1.0;
        let critical = k * (1.0 - 2.0 / (9.0 * k) + 3.09 * (2.0 / (9.0 * k)).sqrt()).powi(3);
        assert!(
            bins >= 20.0 && chi2 < critical,
            "{mf:?} {wo}: {chi2} > {critical}"
        );
    }

    #[test]
    fn visible_normals_pass_a_chi_square_test() {
        for dist in [Beckmann, Ggx] {
            chi_square_visible(Microfacet::new(dist, 0.5, 0.5), dir(60.0, 0.0));
            chi_square_visible(Microfacet::new(dist, 0.3, 0.3), dir(10.0, 45.0));
            chi_square_visible(Microfacet::new(dist, 0.2, 0.6), dir(75.0, 30.0));
        }
    }

    #[test]
    fn conductor_and_dielectric_samples_match_eval_and_pdf() {
        let roughness = [(0.3, 0.3), (0.15, 0.4)];
        for (dist, (au, av)) in [Beckmann, Ggx]
            .into_iter()
            .flat_map(|d| roughness.map(|a| (d, a)))
        {
            let mf = Microfacet::new(dist, au, av);
            let c = conductor(mf, Rgb::new(0.2, 0.9, 1.1), Rgb::new(3.6, 2.5, 2.3));
            for wo in [dir(30.0, 10.0), dir(70.0, 200.0)] {
                let sample = |u: (f32, f32, f32)| c.sample(wo, (u.0, u.1));
                check_lobe(&sample, &|wi| c.eval(wo, wi), &|wi| c.pdf(wo, wi));
            }
            // Outside, then inside below and beyond the critical angle (41.8 degrees).
            let d = RoughDielectric {
                microfacet: mf,
                ior: 1.5,
            };
            for wo in
                [(30.0, 10.0), (70.0, 100.0), (150.0, 40.0), (115.0, 250.0)].map(|(t, p)| dir(t, p))
            {
                for mode in [Radiance, Power] {
                    let sample = |u| d.sample(wo, u, mode);
                    check_lobe(&sample, &|wi| d.eval(wo, wi, mode), &|wi| d.pdf(wo, wi));
                }
            }
        }
    }

    #[test]
    fn plastic_samples_match_eval_and_pdf() {
        let rough =
            [(Ggx, 0.2, 0.2), (Beckmann, 0.3, 0.1)].map(|(d, u, v)| Microfacet::new(d, u, v));
        for coating in [None, Some(rough[0]), Some(rough[1])] {
            let p = Plastic::new(
                coating,
                1.5,
                Rgb::new(0.8, 0.4, 0.1),
                Rgb::splat(0.9),
                false,
            );
            for wo in [dir(20.0, 0.0), dir(75.0, 60.0)] {
                check_lobe(&|u| p.sample(wo, u), &|wi| p.eval(wo, wi), &|wi| {
                    p.pdf(wo, wi)
                });
                let base = |u: (f32, f32, f32)| p.sample_base(wo, (u.0, u.1));
                check_lobe(&base, &|wi| p.eval_base(wo, wi), &|wi| p.pdf_base(wo, wi));
                let coat = |u: (f32, f32, f32)| p.sample_coating(wo, (u.0, u.1));
                check_lobe(&coat, &|wi| p.eval_coating(wo, wi), &|wi| {
                    p.pdf_coating(wo, wi)
                });
                let Some(s) = p.sample(wo, (0.5, 0.5, 0.0)).filter(|_| coating.is_none()) else {
                    continue;
                };
                let expect = 0.9 * fresnel_dielectric(wo.z, 1.5) / p.coating_probability(wo);
                assert!(s.specular && (s.weight.x - expect).abs() < 1e-5, "{s:?}");
            }
        }
    }

    #[test]
    fn a_plastic_with_another_diffuse_reflectance_is_built_anew() {
        let coating = Some(Microfacet::new(Beckmann, 0.2, 0.2));
        for nonlinear in [false, true] {
            let (red, white) = (Rgb::new(0.9, 0.1, 0.0), Rgb::ONE);
            let p = Plastic::new(coating, 1.6, white, Rgb::splat(0.5), nonlinear);
            let q = Plastic::new(coating, 1.6, red, Rgb::splat(0.5), nonlinear);
            assert_eq!(p.with_diffuse_reflectance(red), q);
            // Linear: the colour as given; nonlinear: saturated by the internal bounces.
            let ratio = q.base_scale.x / q.base_scale.y;
            let expect = if nonlinear {
                ratio > 9.5
            } else {
                (ratio - 9.0).abs() < 1e-4
            };
            assert!(expect && q.base_scale.z == 0.0, "{:?}", q.base_scale);
        }
    }

    #[test]
    fn conductor_with_unit_fresnel_nearly_conserves_energy() {
        for dist in [Beckmann, Ggx] {
            let mut c = conductor(Microfacet::new(dist, 0.05, 0.05), Rgb::ONE, Rgb::splat(1e3));
            assert!(fresnel_conductor(1.0, c.eta, c.k).x > 0.9999);
            for theta in [0.0, 45.0, 70.0] {
                let a = albedo(|u| c.sample(dir(theta, 0.0), (u.0, u.1)), 128);
                assert!((0.95..=1.0 + 1e-6).contains(&a), "{dist:?} {theta}: {a}");
            }
            // The sampled albedo is eval's integral.
            c = conductor(Microfacet::new(dist, 0.3, 0.3), Rgb::splat(1.5), Rgb::ONE);
            let wo = dir(45.0, 0.0);
            let a = albedo(|u| c.sample(wo, (u.0, u.1)), 256);
            let q = quad_sphere(|wi| (c.eval(wo, wi).x * wi.z) as f64);
            assert!(a <= 1.0 && (q - a).abs() < 1e-2 * a, "{dist:?}: {q} vs {a}");
        }
    }

    #[test]
    fn rough_dielectric_conserves_energy_and_tends_to_fresnel() {
        let configurations = [0.3, 0.01].map(|a| [(Beckmann, a), (Ggx, a)]).concat();
        for (dist, alpha) in configurations {
            let microfacet = Microfacet::new(dist, alpha, alpha);
            let d = RoughDielectric {
                microfacet,
                ior: 1.5,
            };
            for wo in [0.0, 45.0, 75.0, 160.0, 130.0].map(|theta| dir(theta, 0.0)) {
                let eta = if wo.z > 0.0 { 1.5 } else { 1.0 / 1.5 };
                // The reflected and transmitted albedos.
                let split = |mode| {
                    let mut rt = (0.0, 0.0);
                    for s in grid(128).filter_map(|u| d.sample(wo, u, mode)) {
                        let w = s.weight.x as f64 / (128.0 * 128.0);
                        *(if s.wi.z * wo.z > 0.0 {
                            &mut rt.0
                        } else {
                            &mut rt.1
                        }) += w;
                    }
                    rt
                };
                let ((r, t), f) = (split(Power), fresnel_dielectric(wo.z.abs(), eta) as f64);
                assert!(r + t <= 1.0 + 1e-3, "{dist:?} {wo} {alpha}: {r} + {t}");
                if alpha == 0.01 {
                    let (t_radiance, eta2) = (split(Radiance).1, (eta * eta) as f64);
                    assert!((r - f).abs() < 5e-3, "{dist:?} {wo}: R {r} vs F {f}");
                    assert!((r + t - 1.0).abs() < 1e-2, "{dist:?} {wo}: {r} + {t}");
                    assert!((t_radiance * eta2 - t).abs() < 1e-4, "{t_radiance} vs {t}");
                }
            }
        }
    }

    #[test]
    fn plastic_reflects_at_most_all_light() {
        // The smooth model conserves energy up to its Fresnel fits. The rough one loses what
        // its coating loses to single scattering, outside and (through R_int) at every internal
        // bounce: 40% at alpha 0.6, as Mitsuba 3's roughplastic.
        let rough = [(Ggx, 0.1, 0.9), (Beckmann, 0.3, 0.7), (Ggx, 0.6, 0.5)];
        let rough = rough.map(|(d, a, least)| (Some(Microfacet::new(d, a, a)), least));
        for (coating, least) in [(None, 0.997)].into_iter().chain(rough) {
            let p = Plastic::new(coating, 1.5, Rgb::ONE, Rgb::ONE, false);
            for wo in [0.0, 30.0, 60.0, 80.0].map(|theta| dir(theta, 20.0)) {
                let base = albedo(|u| p.sample_base(wo, (u.0, u.1)), 64);
                let coat = albedo(|u| p.sample_coating(wo, (u.0, u.1)), 128);
                let tabulated = 1.0 - p.transmittance(wo.z) as f64;
                let total = base + coat;
                assert!(
                    (least..=1.002).contains(&total),
                    "{coating:?} {wo}: {base} + {coat}"
                );
                assert!((coat - tabulated).abs() < 5e-3, "{coat} vs {tabulated}");
            }
        }
    }

    #[test]
    fn reciprocity() {
        let close = |a: f32, b: f32| assert!(a > 0.0 && (a - b).abs() <= 1e-4 * a, "{a} vs {b}");
        for mf in [Beckmann, Ggx].map(|dist| Microfacet::new(dist, 0.4, 0.25)) {
            let c = conductor(mf, Rgb::splat(0.5), Rgb::splat(2.0));
            let p = Plastic::new(Some(mf), 1.5, Rgb::splat(0.5), Rgb::ONE, false);
            let d = RoughDielectric {
                microfacet: mf,
                ior: 1.5,
            };
            let f = |wo, wi, mode| d.eval(wo, wi, mode).x;
            for (a, b) in [(20.0, 50.0), (70.0, 10.0), (85.0, 40.0)]
                .map(|(a, b)| (dir(a, 10.0), dir(b, b * 5.0)))
            {
                close(c.eval(a, b).x, c.eval(b, a).x);
                close(p.eval_base(a, b).x, p.eval_base(b, a).x);
                close(p.eval_coating(a, b).x, p.eval_coating(b, a).x);
                close(f(a, b, Radiance), f(b, a, Radiance));
                close(f(-a, -b, Power), f(-b, -a, Power));
            }
            // Transmission, n_o and n_i the indices on wo's and wi's sides: radiance obeys
            // f(wo, wi) / n_o^2 = f(wi, wo) / n_i^2, power f(wo, wi) / n_i^2 = f(wi, wo) / n_o^2,
            // and power is radiance's adjoint, f_power(wo, wi) = f_radiance(wi, wo).
            for (a, b) in
                [(30.0, 150.0), (60.0, 160.0), (10.0, 170.0)].map(|(a, b)| (dir(a, 0.0), dir(b, b)))
            {
                close(2.25 * f(a, b, Radiance), f(b, a, Radiance));
                close(f(a, b, Power), 2.25 * f(b, a, Power));
                close(f(a, b, Power), f(b, a, Radiance));
                close(f(b, a, Power), f(a, b, Radiance));
            }
        }
    }

    #[test]
    fn fresnel_conductor_known_values() {
        let (eta, k, one) = (Rgb::new(0.2, 1.0, 1.5), Rgb::new(3.6, 2.0, 0.0), Rgb::ONE);
        let normal = ((eta - one) * (eta - one) + k * k) / ((eta + one) * (eta + one) + k * k);
        let error = |cos, expect: Rgb| {
            (fresnel_conductor(cos, eta, k) - expect)
                .abs()
                .max_element()
        };
        assert!(error(1.0, normal) < 1e-6 && error(0.0, one) < 1e-6 && error(1e-4, one) < 1e-2);
        for e in [1.5, 1.0 / 1.5, 1.33] {
            for c in (0..=100).map(|i| i as f32 / 100.0) {
                let (r, expect) = (
                    fresnel_conductor(c, Rgb::splat(e), Rgb::ZERO).x,
                    fresnel_dielectric(c, e),
                );
                assert!((r - expect).abs() < 1e-5, "{c} {e}: {r} vs {expect}");
            }
        }
    }

    #[test]
    fn fresnel_diffuse_reflectance_matches_the_hemisphere_integral() {
        for eta in [1.5, 1.0 / 1.5, 1.33, 1.0 / 1.33, 2.5] {
            let mu = |i: usize| (i as f64 + 0.5) / 1e5;
            let integrand = |i| 2.0 * fresnel_dielectric(mu(i) as f32, eta) as f64 * mu(i) / 1e5;
            let numeric: f64 = (0..100_000).map(integrand).sum();
            let fit = fresnel_diffuse_reflectance(eta) as f64;
            assert!(
                (fit / numeric - 1.0).abs() < 3e-3,
                "{eta}: {fit} vs {numeric}"
            );
        }
    }

    #[test]
    fn degenerate_inputs_give_finite_non_negative_values() {
        assert_eq!(Microfacet::new(Ggx, 0.0, -1.0).alpha_v, ALPHA_MIN);
        assert_eq!(Microfacet::new(Ggx, f32::NAN, 1e9).alpha_v, ALPHA_MAX);
        // Normal, grazing, 1e-8 and 1e-30 off grazing on both sides, the zero vector.
        let zs = [1.0, 0.0, 1e-8, -1e-8, 1e-30, -1.0, 0.8, -0.8];
        let mut dirs: Vec<_> = zs
            .iter()
            .enumerate()
            .map(|(i, &z)| at(z, i as f64))
            .collect();
        dirs.push(Vec3::ZERO);
        let ok = |x: f32| assert!(x.is_finite() && x >= 0.0, "{x}");
        let ok3 = |c: Rgb| assert!(c.is_finite() && c.min_element() >= 0.0, "{c}");
        let ok_sample = |s: Option<LobeSample>| {
            let Some(s) = s else { return };
            assert!(
                s.wi.is_finite() && (s.wi.length() - 1.0).abs() < 1e-3,
                "{s:?}"
            );
            ok3(s.weight);
            ok(s.pdf);
        };
        let roughness = [
            (Ggx, 0.0, 0.0),
            (Beckmann, 0.0, 0.0),
            (Ggx, 1e-4, 1.0),
            (Beckmann, 1.0, 1e-4),
        ];
        for (dist, au, av) in roughness.into_iter().chain([(Ggx, 1e3, 1e3)]) {
            let mf = Microfacet::new(dist, au, av);
            let c = conductor(mf, Rgb::new(0.0, 1.0, 1e4), Rgb::new(0.0, 1e4, 0.0));
            let dielectrics = [1.0, 1.5, 1.0 / 1.5, 1.0005].map(|ior| RoughDielectric {
                microfacet: mf,
                ior,
            });
            let mut plastics = vec![Plastic::new(None, 1.0, Rgb::splat(0.5), Rgb::ZERO, false)];
            if au == 0.0 {
                plastics = [0.0, 1.0, 1.5]
                    .map(|ior| Plastic::new(Some(mf), ior, Rgb::ONE, Rgb::ONE, true))
                    .to_vec();
            }
            for (&a, &b) in dirs.iter().flat_map(|a| dirs.iter().map(move |b| (a, b))) {
                let u = (b.x.abs(), b.y.abs(), b.z.abs());
                let m = mf.sample_visible(a, (u.0, u.1));
                assert!(
                    (m.length() - 1.0).abs() < 1e-4 && m.z >= 0.0,
                    "{mf:?} {a}: {m}"
                );
                for x in [
                    mf.d(a),
                    mf.lambda(a),
                    mf.g1(a, b),
                    mf.g(a, b, m),
                    mf.pdf_visible(a, b),
                    c.pdf(a, b),
                ] {
                    ok(x);
                }
                ok3(c.eval(a, b));
                ok_sample(c.sample(a, (u.0, u.1)));
                for d in &dielectrics {
                    ok(d.pdf(a, b));
                    ok3(d.eval(a, b, Radiance));
                    ok3(d.eval(a, b, Power));
                    ok_sample(d.sample(a, u, Radiance));
                    ok_sample(d.sample(a, u, Power));
                }
                for p in &plastics {
                    ok(p.pdf(a, b));
                    ok(p.coating_probability(a));
                    ok3(p.eval(a, b));
                    ok_sample(p.sample(a, u));
                    ok_sample(p.sample_base(a, (u.0, u.1)));
                    ok_sample(p.sample_coating(a, (u.0, u.1)));
                }
            }
        }
        for x in [0.0, 1e-3, 1.0, 1e3] {
            ok(fresnel_diffuse_reflectance(x));
            ok3(fresnel_conductor(x, Rgb::splat(x), Rgb::splat(x)));
        }
    }
}
