//! The Henyey-Greenstein phase function.
//!
//! Convention: `cos_theta = dot(w_in, w_out)` with both directions of *propagation* (the
//! direction light travels before and after scattering), so `g > 0` scatters forwards.
//!
//! Evaluated and sampled in f64 on the quantities `1 - cos` and `1 + cos`, never on `cos`
//! itself: near `|g| = 1` the lobe is narrower than the spacing of f32 cosines around 1, and
//! the textbook inversion `cos = (1 + g^2 - s^2) / 2g` cancels catastrophically.

use std::f64::consts::PI;

use crate::math::{sin_cos, Frame, Vec3};

/// Henyey-Greenstein with asymmetry `g` in (-1, 1):
/// `p(cos) = (1 - g^2) / (4 pi (1 + g^2 - 2 g cos)^(3/2))`, normalised over the sphere (1/sr).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HenyeyGreenstein {
    g: f64,
}

/// A sampled scattering direction and its pdf (solid angle, equal to the phase value).
#[derive(Clone, Copy, Debug)]
pub struct PhaseSample {
    pub dir: Vec3,
    pub pdf: f32,
}

impl HenyeyGreenstein {
    pub fn new(g: f64) -> HenyeyGreenstein {
        HenyeyGreenstein { g }
    }

    pub fn g(&self) -> f64 {
        self.g
    }

    /// `1 + g^2 - 2 g cos`, written as a sum of non-negative terms for either sign of `g`.
    fn denominator(&self, one_minus_cos: f64, one_plus_cos: f64) -> f64 {
        let g = self.g;
        if g >= 0.0 {
            (1.0 - g) * (1.0 - g) + 2.0 * g * one_minus_cos
        } else {
            (1.0 + g) * (1.0 + g) - 2.0 * g * one_plus_cos
        }
    }

    /// The phase function for two unit propagation directions.
    pub fn eval(&self, w_in: Vec3, w_out: Vec3) -> f32 {
        let w_in = w_in.as_dvec3();
        let w_out = w_out.as_dvec3();
        // |a - b|^2 = 2 (1 - cos) and |a + b|^2 = 2 (1 + cos), both exact-ish near the poles.
        let one_minus_cos = 0.5 * (w_in - w_out).length_squared();
        let one_plus_cos = 0.5 * (w_in + w_out).length_squared();
        self.eval_parts(one_minus_cos, one_plus_cos) as f32
    }

    /// The phase function at `cos_theta` (less accurate than [`eval`](Self::eval) near `|g| = 1`).
    pub fn eval_cos(&self, cos_theta: f64) -> f64 {
        let c = cos_theta.clamp(-1.0, 1.0);
        self.eval_parts(1.0 - c, 1.0 + c)
    }

    fn eval_parts(&self, one_minus_cos: f64, one_plus_cos: f64) -> f64 {
        let g = self.g;
        let d = self.denominator(one_minus_cos.max(0.0), one_plus_cos.max(0.0));
        let num = (1.0 - g) * (1.0 + g);
        if d <= 0.0 {
            // Only reachable when |g| rounds to 1 in f64 (not a valid scene): a delta lobe,
            // reported as the largest finite value rather than inf or NaN.
            return f32::MAX as f64;
        }
        (num / (4.0 * PI * d * d.sqrt())).min(f32::MAX as f64)
    }

    /// Samples `w_out` for light travelling along `w_in` from `u = (u1, u2)` in [0, 1)^2.
    ///
    /// Inverts the HG cdf for `|g|` in the form
    /// `1 - cos = 2 (1 - |g|)^2 (1 - u1)(1 + |g| u1) / (1 - |g| + 2 |g| u1)^2`, derived from the
    /// textbook inversion by factoring out `(1 - |g|)`; every term is a sum of non-negative
    /// numbers, so it stays accurate as `|g| -> 1`. Negative `g` mirrors the lobe.
    pub fn sample(&self, w_in: Vec3, u: (f32, f32)) -> PhaseSample {
        let a = self.g.abs();
        let u1 = u.0 as f64;
        let den = 1.0 - a + 2.0 * a * u1;
        let x = (2.0 * (1.0 - a) * (1.0 - a) * (1.0 - u1) * (1.0 + a * u1) / (den * den))
            .clamp(0.0, 2.0);
        // x = 1 - cos' for the lobe of |g|; the mirrored lobe has cos = -cos'.
        let (one_minus_cos, one_plus_cos) = if self.g >= 0.0 {
            (x, 2.0 - x)
        } else {
            (2.0 - x, x)
        };
        let cos = if self.g >= 0.0 { 1.0 - x } else { x - 1.0 };
        let sin = (x * (2.0 - x)).max(0.0).sqrt();
        let (sin_phi, cos_phi) = sin_cos(2.0 * PI * u.1 as f64);
        let local = glam::DVec3::new(sin * cos_phi, sin * sin_phi, cos);
        let frame = Frame::from_normal(w_in);
        let dir = frame.to_world(local.as_vec3()).normalize();
        PhaseSample {
            dir,
            pdf: self.eval_parts(one_minus_cos, one_plus_cos) as f32,
        }
    }
}

/// Largest `|g|` for which [`PhaseToward`] uses the f32 path.
///
/// Error analysis of the f32 path (`u = 2^-24`): with `s = w_in + sigma w_out` (`sigma = -1`
/// for `g >= 0`, `+1` for `g < 0`), every term of `d = (1 - |g|)^2 + |g| |s|^2` is
/// non-negative, so nothing cancels: each component of `s` is rounded once, `|s|^2` adds
/// `<= 3u`, the two products and the sum `<= 3u`, the constant `(1 - |g|)^2` (from f64) `u`:
/// `d` is within `~8u` relative, `d^(3/2)` within `~13u`, the quotient `~15u ~ 9e-7`, whatever
/// `g`. What does depend on `g` is the range: `d >= (1 - |g|)^2`, and `d^(3/2)` must stay a
/// normal f32 (FTZ is on in the render threads) with room to spare. At `|g| = 0.999`,
/// `d^(3/2) >= 1e-9` and the peak is `~3.2e5`, far inside f32; beyond it the careful f64 path
/// is used.
pub const FAST_MAX_ABS_G: f64 = 0.999;

/// Henyey-Greenstein with one fixed `w_out` (e.g. towards the camera along a ray), evaluated
/// for many `w_in`: the constants of `p(w_in, w_out)` that do not depend on `w_in` hoisted,
/// and an f32 evaluation for `|g| <= FAST_MAX_ABS_G` (within ~1e-6 relative of
/// [`HenyeyGreenstein::eval`], see [`FAST_MAX_ABS_G`]); the careful f64 path beyond.
#[derive(Clone, Copy, Debug)]
pub enum PhaseToward {
    Fast(FastToward),
    Careful { hg: HenyeyGreenstein, w_out: Vec3 },
}

/// The f32 path of [`PhaseToward`] on its own, so a loop over many photons can call it
/// inline with no per-photon test of the variant.
#[derive(Clone, Copy, Debug)]
pub struct FastToward {
    /// `sigma w_out`, so `s = w_in + w_s` is `w_in - w_out` (g >= 0) or `w_in + w_out`.
    w_s: Vec3,
    /// `(1 - |g|)^2`.
    a: f32,
    abs_g: f32,
    /// `(1 - g^2) / (4 pi)`.
    c: f32,
}

impl FastToward {
    /// `p(w_in, w_out)` (1/sr) for a unit propagation direction `w_in`.
    // Always inlined: as a call inside `PhaseToward::eval` (which the compiler kept out of
    // line for its f64 branch) it was 13% of the smoke cube's render (perf).
    #[inline(always)]
    pub fn eval(&self, w_in: Vec3) -> f32 {
        let s = w_in + self.w_s;
        // |s|^2 = 2 (1 -+ cos): the denominator 1 + g^2 - 2 g cos as a sum of non-negative
        // terms (the f64 path's `denominator`).
        let d = self.a + self.abs_g * s.length_squared();
        self.c / (d * d.sqrt())
    }
}

impl PhaseToward {
    /// `p(w_in, w_out)` (1/sr) for a unit propagation direction `w_in`.
    #[inline]
    pub fn eval(&self, w_in: Vec3) -> f32 {
        match self {
            PhaseToward::Fast(f) => f.eval(w_in),
            PhaseToward::Careful { hg, w_out } => hg.eval(w_in, *w_out),
        }
    }
}

impl HenyeyGreenstein {
    /// The phase function towards the fixed `w_out` (unit), for evaluation over many `w_in`.
    pub fn toward(&self, w_out: Vec3) -> PhaseToward {
        let g = self.g;
        let abs_g = g.abs();
        if abs_g <= FAST_MAX_ABS_G {
            let sigma = if g >= 0.0 { -1.0 } else { 1.0 };
            PhaseToward::Fast(FastToward {
                w_s: w_out * sigma,
                a: ((1.0 - abs_g) * (1.0 - abs_g)) as f32,
                abs_g: abs_g as f32,
                c: ((1.0 - g) * (1.0 + g) / (4.0 * PI)) as f32,
            })
        } else {
            PhaseToward::Careful { hg: *self, w_out }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Domain, Rng};

    /// Integral of the pdf over cos in [a, b]: the HG cdf in closed form.
    fn cdf_cos(g: f64, c: f64) -> f64 {
        // P(cos <= c) = (1 - g^2)/(2g) * (1/sqrt(1 + g^2 - 2gc) - 1/(1 + g)) for g != 0.
        if g.abs() < 1e-12 {
            return 0.5 * (c + 1.0);
        }
        (1.0 - g * g) / (2.0 * g) * (1.0 / (1.0 + g * g - 2.0 * g * c).sqrt() - 1.0 / (1.0 + g))
    }

    #[test]
    fn integrates_to_one() {
        for g in [-0.9, -0.3, 0.0, 0.5, 0.95] {
            let p = HenyeyGreenstein::new(g);
            let n = 200_000;
            let mut sum = 0.0;
            for i in 0..n {
                let c = -1.0 + 2.0 * (i as f64 + 0.5) / n as f64;
                sum += p.eval_cos(c) * 2.0 * PI * (2.0 / n as f64);
            }
            assert!((sum - 1.0).abs() < 1e-3, "g={g}: {sum}");
        }
    }

    /// Chi-square test of sampled cosines against the cdf, with bins of equal expected count
    /// (so that the narrow lobes at |g| = 0.99 are resolved).
    #[test]
    fn sampling_matches_pdf_chi_square() {
        for g in [-0.99, -0.5, 0.0, 0.5, 0.99] {
            let p = HenyeyGreenstein::new(g);
            let bins = 50usize;
            // Bin edges at equal cdf steps, found by bisection on the closed-form cdf.
            let edges: Vec<f64> = (0..=bins)
                .map(|i| {
                    let target = i as f64 / bins as f64;
                    let (mut lo, mut hi) = (-1.0f64, 1.0f64);
                    for _ in 0..200 {
                        let mid = 0.5 * (lo + hi);
                        if cdf_cos(g, mid) < target {
                            lo = mid
                        } else {
                            hi = mid
                        }
                    }
                    0.5 * (lo + hi)
                })
                .collect();
            let n = 100_000usize;
            let mut counts = vec![0usize; bins];
            let mut rng = Rng::new(1, Domain::Test, (g * 1000.0) as i64 as u64);
            let w_in = Vec3::new(0.3, -0.5, 0.8).normalize();
            for _ in 0..n {
                let s = p.sample(w_in, rng.next_2d());
                assert!(s.dir.is_finite() && s.pdf.is_finite() && s.pdf > 0.0);
                let c = s.dir.as_dvec3().dot(w_in.as_dvec3());
                let b = edges.partition_point(|&e| e < c).clamp(1, bins) - 1;
                counts[b] += 1;
            }
            let expected = n as f64 / bins as f64;
            let chi2: f64 = counts
                .iter()
                .map(|&o| (o as f64 - expected).powi(2) / expected)
                .sum();
            // 49 degrees of freedom: the 0.999 quantile is 85.4.
            assert!(chi2 < 85.4, "g={g}: chi2 = {chi2}, counts {counts:?}");
        }
    }

    #[test]
    fn pdf_of_sample_matches_eval() {
        let p = HenyeyGreenstein::new(0.7);
        let mut rng = Rng::new(2, Domain::Test, 0);
        let w_in = Vec3::Y;
        for _ in 0..1000 {
            let s = p.sample(w_in, rng.next_2d());
            let e = p.eval(w_in, s.dir);
            assert!((s.pdf - e).abs() <= 1e-3 * e, "{} vs {}", s.pdf, e);
        }
    }

    /// The f32 path of `PhaseToward` against the careful f64 `eval`, over random directions
    /// (and directions within 1e-3 rad of the lobe's peak and of its opposite) and random
    /// `g` up to the fast path's limit, and at the limit itself.
    #[test]
    fn fast_toward_matches_careful_eval() {
        let mut rng = Rng::new(4, Domain::Test, 2);
        let rand_dir = |rng: &mut Rng| loop {
            let v = Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 2.0 - 1.0;
            if v.length_squared() > 1e-4 && v.length_squared() <= 1.0 {
                return v.normalize();
            }
        };
        let mut worst = 0.0f64;
        for i in 0..2000 {
            let g = match i % 4 {
                0 => FAST_MAX_ABS_G,
                1 => -FAST_MAX_ABS_G,
                _ => (2.0 * rng.next_f32() as f64 - 1.0) * FAST_MAX_ABS_G,
            };
            let hg = HenyeyGreenstein::new(g);
            let w_out = rand_dir(&mut rng);
            let toward = hg.toward(w_out);
            assert!(matches!(toward, PhaseToward::Fast(_)), "g = {g}");
            for j in 0..200 {
                let w_in = match j % 3 {
                    0 => rand_dir(&mut rng),
                    // Near the forward peak and the backward one.
                    1 => (w_out + rand_dir(&mut rng) * 1e-3).normalize(),
                    _ => (-w_out + rand_dir(&mut rng) * 1e-3).normalize(),
                };
                let careful = hg.eval(w_in, w_out) as f64;
                let fast = toward.eval(w_in) as f64;
                let rel = (fast - careful).abs() / careful;
                worst = worst.max(rel);
                assert!(
                    rel < 2e-6,
                    "g={g} w_in={w_in} w_out={w_out}: {fast} vs {careful}"
                );
            }
        }
        assert!(worst > 0.0, "the two paths round differently somewhere");
        // Beyond the limit: the careful path itself.
        let hg = HenyeyGreenstein::new(0.9999);
        let toward = hg.toward(Vec3::Z);
        assert!(matches!(toward, PhaseToward::Careful { .. }));
        assert_eq!(toward.eval(Vec3::Z), hg.eval(Vec3::Z, Vec3::Z));
    }

    #[test]
    fn extreme_g_stays_finite() {
        for g in [0.9999, -0.9999, 0.999_999_99, -0.999_999_99] {
            let p = HenyeyGreenstein::new(g);
            let mut rng = Rng::new(3, Domain::Test, 1);
            for _ in 0..10_000 {
                let s = p.sample(Vec3::Z, rng.next_2d());
                assert!(s.dir.is_finite() && (s.dir.length() - 1.0).abs() < 1e-5);
                assert!(s.pdf.is_finite() && s.pdf > 0.0);
            }
            for w in [Vec3::Z, -Vec3::Z, Vec3::X] {
                let v = p.eval(Vec3::Z, w);
                assert!(v.is_finite() && v >= 0.0);
            }
        }
        // The forward peak of g = 0.9999 is (1 + g) / (4 pi (1 - g)^2).
        let g = 0.9999f64;
        let peak = HenyeyGreenstein::new(g).eval(Vec3::Z, Vec3::Z) as f64;
        let expect = (1.0 + g) / (4.0 * PI * (1.0 - g) * (1.0 - g));
        assert!((peak / expect - 1.0).abs() < 1e-5);
    }
}
