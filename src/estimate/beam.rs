//! The beam radiance estimate (Jarosz, Zwicker & Jensen 2008): every photon disc the camera
//! ray crosses contributes, with no marching.
//!
//! From the measurement equation, the in-scattered radiance along a ray,
//! `L_b = integral_0^s Tr(0, t) sigma_s(x_t) L_i(x_t, -w) dt`, with the photon map standing for
//! `sigma_s L` (see [`crate::photon::map`]) and each photon blurred by a 3D kernel, reduces
//! after the integration along the ray to the paper's eq. 14 (with `sigma_s` inside `Phi_i`):
//! `L_b ~ sum_i K(d_i, r_i) Tr(0, t_i) p(w_i, -w) Phi_i`,
//! where `K` is a 2D kernel normalised over the photon's disc of radius `r_i` facing the ray,
//! `d_i` the photon's distance from the ray and `t_i` its projection on it. The sum runs over
//! discs with `t_i` inside the segment (see [`crate::photon::disc::disc_hit`]); it is
//! accumulated in f64 per ray; the transmittance `Tr` is evaluated in f32 (see
//! [`transmittance_f32`]).

use std::f64::consts::PI;

use smallvec::SmallVec;

use crate::math::{Ray, Rgb};
use crate::rng::Rng;
use crate::scene::Kernel;
use crate::world::World;

use crate::photon::disc::{DiscHit, Gathered};
use crate::photon::map::PhotonMap;

use super::maps::{Hits, PhotonDiscs, PhotonMaps};
use super::photon_path::VolumeEstimate;
use super::Counters;

/// The 2D kernel `K(d, r)` at squared distance `d2` for radius squared `r2`:
/// constant `1 / (pi r^2)` or biweight `(3 / pi) (1 - d^2/r^2)^2 / r^2`; both integrate to 1
/// over the disc and are finite and non-negative for every `d2 < r2`, `r2 > 0`.
#[inline]
pub fn kernel(kind: Kernel, d2: f64, r2: f64) -> f64 {
    match kind {
        Kernel::Constant => 1.0 / (PI * r2),
        Kernel::Biweight => {
            let s = (1.0 - d2 / r2).max(0.0);
            3.0 / PI * s * s / r2
        }
    }
}

/// Settings of the beam estimate.
#[derive(Clone, Copy, Debug)]
pub struct Beam {
    pub kernel: Kernel,
}

/// The per-segment constants of the beam estimate's per-disc work on one medium interval
/// `[t0, t1]` of a ray: everything in `K(d_i, r_i) Tr(0, t_i) p(w_i, -w) Phi_i` that does not
/// depend on the photon. Shared by [`Beam`] and the benchmark's floor (`crate::bench`), so both
/// time exactly the same arithmetic.
#[derive(Clone, Copy, Debug)]
pub struct DiscTerms {
    /// Optical depth from the ray origin to `t0`.
    tau0: glam::DVec3,
    sigma_t: glam::DVec3,
    t0: f32,
    /// The phase function towards `-w` (the direction the in-scattered light leaves towards
    /// the camera), its per-ray constants hoisted: f32 for `|g| <= 0.999`, f64 beyond.
    phase: crate::phase::PhaseToward,
    kernel: Kernel,
    max_photon_depth: u32,
}

impl DiscTerms {
    /// The constants of the interval `iv` of `ray` in `world`.
    pub fn new(
        world: &World,
        ray: &Ray,
        iv: &crate::medium::Interval,
        kernel: Kernel,
        max_photon_depth: u32,
    ) -> DiscTerms {
        let medium = world.media.get(iv.medium);
        DiscTerms {
            tau0: world.media.optical_depth(ray, 0.0, iv.t0).as_dvec3(),
            sigma_t: medium.sigma_t.as_dvec3(),
            t0: iv.t0,
            phase: medium.phase.toward(-ray.dir),
            kernel,
            max_photon_depth,
        }
    }

    /// Photon `slot`'s term `K(d, r) Tr(0, t) p(w_i, -w) Phi_i` (W/m^2/sr), or `None` when the
    /// photon is deeper than the path budget allows.
    #[inline]
    pub fn contribution(
        &self,
        map: &PhotonMap,
        radii2: &[f32],
        slot: u32,
        hit: DiscHit,
    ) -> Option<glam::DVec3> {
        let i = slot as usize;
        if map.depths[i] as u32 > self.max_photon_depth {
            return None;
        }
        let tau = self.tau0 + self.sigma_t * (hit.t - self.t0) as f64;
        // A grey medium (the common case) needs one exp, not three.
        let tr_f32 = |tau: f64| transmittance_f32(tau as f32) as f64;
        let tr = if tau.x == tau.y && tau.y == tau.z {
            glam::DVec3::splat(tr_f32(tau.x))
        } else {
            glam::DVec3::new(tr_f32(tau.x), tr_f32(tau.y), tr_f32(tau.z))
        };
        Some(self.contribution_with(map, radii2, slot, hit, tr))
    }

    /// Whether the medium is grey (equal `sigma_t` and optical depth in all channels), so one
    /// transmittance per disc serves all three: see [`Self::grey_transmittance`].
    #[inline]
    pub fn is_grey(&self) -> bool {
        let (a, s) = (self.tau0, self.sigma_t);
        a.x == a.y && a.y == a.z && s.x == s.y && s.y == s.z
    }

    /// The transmittance `Tr(0, t)` of a grey medium ([`Self::is_grey`]) at `t`, exactly as
    /// [`Self::contribution`] computes it: branch-free, so a loop over a segment's discs
    /// vectorises.
    #[inline]
    pub fn grey_transmittance(&self, t: f32) -> f32 {
        transmittance_f32((self.tau0.x + self.sigma_t.x * (t - self.t0) as f64) as f32)
    }

    /// The sum of the contributions of one segment's gathered discs `hits` and how many
    /// counted (photons deeper than the path budget do not): the per-disc work of the beam
    /// estimate, used by [`Beam`] and by the benchmark's floor alike. In a grey medium the
    /// transmittances come first, in one vectorised loop (`trs` is scratch).
    pub fn evaluate(
        &self,
        map: &PhotonMap,
        radii2: &[f32],
        hits: &[Gathered],
        trs: &mut SmallVec<[f32; 256]>,
    ) -> (glam::DVec3, u64) {
        let mut sum = glam::DVec3::ZERO;
        let mut counted = 0u64;
        if self.is_grey() {
            trs.clear();
            trs.extend(hits.iter().map(|g| self.grey_transmittance(g.hit().t)));
            for (&g, &tr) in hits.iter().zip(trs.iter()) {
                let (slot, hit) = (g.slot, g.hit());
                if map.depths[slot as usize] as u32 > self.max_photon_depth {
                    continue;
                }
                counted += 1;
                sum +=
                    self.contribution_with(map, radii2, slot, hit, glam::DVec3::splat(tr as f64));
            }
        } else {
            for &g in hits {
                let (slot, hit) = (g.slot, g.hit());
                if let Some(v) = self.contribution(map, radii2, slot, hit) {
                    counted += 1;
                    sum += v;
                }
            }
        }
        (sum, counted)
    }

    /// [`Self::contribution`] given the transmittance `tr` to the photon (the same result when
    /// `tr` is the one `contribution` computes).
    // Always inlined: out of line, the call was ~15% of its own cost (callgrind).
    #[inline(always)]
    pub fn contribution_with(
        &self,
        map: &PhotonMap,
        radii2: &[f32],
        slot: u32,
        hit: DiscHit,
        tr: glam::DVec3,
    ) -> glam::DVec3 {
        let i = slot as usize;
        let k = kernel(self.kernel, hit.d2 as f64, radii2[i] as f64);
        let p = self.phase.eval(map.directions[i]) as f64;
        tr * map.powers[i].as_dvec3() * (k * p)
    }
}

/// The transmittance `exp(-tau)` in f32, inline and branch-free (a loop of them vectorises,
/// unlike calls to libm's `expf`): `exp(x) = 2^n exp(r)`, `n = round(x / ln 2)`, `r` by
/// Cody-Waite reduction into `[-ln2/2, ln2/2]`, `exp(r)` by its degree-7 Taylor polynomial
/// (truncation < 6e-9). Within ~2e-7 relative of the exact value for `tau <= 87` (tested
/// below), far below the estimate's noise and the f32 image it ends in. `tau` is clamped to
/// `[0, 87]`: the result is in `[0, 1]` (`tau = 0` gives exactly 1; beyond 87 it stays at
/// `exp(-87) ~ 1.6e-38` or flushes to 0 where f64 would give less: a negligible absolute
/// difference); `tau = inf` gives that tiny value, not NaN, and NaN stays NaN.
#[inline]
pub fn transmittance_f32(tau: f32) -> f32 {
    const LOG2_E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split so that `n * LN2_HI` is exact for |n| < 512.
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // 1.5 * 2^23: adding and subtracting it rounds to the nearest integer (no libm call).
    const ROUND: f32 = 12_582_912.0;
    let x = -tau.clamp(0.0, 87.0);
    let n = (x * LOG2_E + ROUND) - ROUND;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let p = 1.0 / 5040.0;
    let p = p * r + 1.0 / 720.0;
    let p = p * r + 1.0 / 120.0;
    let p = p * r + 1.0 / 24.0;
    let p = p * r + 1.0 / 6.0;
    let p = p * r + 0.5;
    let p = p * r + 1.0;
    let p = p * r + 1.0;
    // n in [-126, 0]: 2^n is a normal f32 (NaN gives n = 0 and a NaN p).
    // At most 1 with no clamp: `x > -ln2/2` has `n = 0` and `r = x <= 0`, so every Horner
    // step `p r + 1` with `p > 0` is `<= 1`; otherwise `p <= sqrt(2) (1 + 1e-6)` and
    // `2^n <= 1/2`.
    let scale = f32::from_bits((((n as i32) + 127) as u32) << 23);
    p * scale
}

impl VolumeEstimate for Beam {
    fn segment(
        &self,
        world: &World,
        maps: &PhotonMaps,
        ray: &Ray,
        tmin: f32,
        tmax: f32,
        max_photon_depth: u32,
        _rng: &mut Rng,
        c: &mut Counters,
    ) -> Rgb {
        let Some(discs) = &maps.discs else {
            return Rgb::ZERO;
        };
        self.gather_segment(
            world,
            &maps.volume,
            discs,
            ray,
            tmin,
            tmax,
            max_photon_depth,
            c,
        )
    }
}

thread_local! {
    /// [`Beam::gather_segment`]'s hit buffer: one per thread, never borrowed twice (the
    /// gather calls nothing that could run another ray on this thread).
    static HITS: std::cell::RefCell<Hits> = std::cell::RefCell::new(Hits::new());
}

impl Beam {
    /// The beam radiance estimate (eq. 14) along `[tmin, tmax]` of `ray` from the volume
    /// photon map `map` and its discs: [`VolumeEstimate::segment`] without the surrounding
    /// [`PhotonMaps`], so the benchmark can gather from several backends over one map.
    #[allow(clippy::too_many_arguments)]
    pub fn gather_segment(
        &self,
        world: &World,
        map: &PhotonMap,
        discs: &PhotonDiscs,
        ray: &Ray,
        tmin: f32,
        tmax: f32,
        max_photon_depth: u32,
        c: &mut Counters,
    ) -> Rgb {
        let mut sum = glam::DVec3::ZERO;
        let mut gathered = 0u64;
        // Two phases: the traversal only collects the discs, then one tight loop evaluates
        // them. Interleaved, every mispredicted traversal branch also flushed the (long,
        // exp-bound) contribution in flight; separated, the contributions of consecutive
        // discs overlap like the benchmark's floor. The sum is the same, in the same order.
        let mut trs: SmallVec<[f32; 256]> = SmallVec::new();
        // The thread's hit buffer, kept across rays: a fresh one per ray was a malloc and a
        // fill, then two more as it grew to a ray's ~600 discs (2-4% of the gather at 1e6
        // photons, measured). Its contents never outlive a segment, so results do not depend
        // on which thread ran which ray.
        HITS.with(|h| {
            let hits = &mut *h.borrow_mut();
            for iv in world.media.intervals(ray, tmin, tmax) {
                let terms = DiscTerms::new(world, ray, &iv, self.kernel, max_photon_depth);
                hits.clear();
                c.nodes_visited += discs.gather_into(map, ray, iv.t0, iv.t1, hits);
                let (s, n) = terms.evaluate(map, &discs.radii2, hits.as_slice(), &mut trs);
                sum += s;
                gathered += n;
            }
        });
        c.photons_gathered += gathered;
        c.max_gathered = c.max_gathered.max(gathered);
        c.gather_segments += 1;
        sum.as_vec3()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernels_integrate_to_one_over_the_disc() {
        for kind in [Kernel::Constant, Kernel::Biweight] {
            for r in [1e-6f64, 0.3, 1e4] {
                let r2 = r * r;
                let n = 100_000;
                let mut sum = 0.0;
                for i in 0..n {
                    let rho = (i as f64 + 0.5) / n as f64 * r;
                    sum += kernel(kind, rho * rho, r2) * 2.0 * PI * rho * (r / n as f64);
                }
                assert!((sum - 1.0).abs() < 1e-6, "{kind:?} r={r}: {sum}");
            }
        }
        assert!(kernel(Kernel::Biweight, 1.0, 1.0) == 0.0);
    }

    #[test]
    fn f32_transmittance_matches_f64_exp() {
        let mut worst = 0.0f64;
        for i in 0..=2_000_000 {
            let tau = i as f32 * (87.0 / 2_000_000.0);
            let exact = (-(tau as f64)).exp();
            let rel = (transmittance_f32(tau) as f64 - exact).abs() / exact;
            worst = worst.max(rel);
        }
        assert!(worst < 3e-7, "max relative error {worst}");
        for i in 0..=200_000 {
            let tr = transmittance_f32(i as f32 * (90.0 / 200_000.0));
            assert!((0.0..=1.0).contains(&tr), "{tr}");
        }
        assert_eq!(transmittance_f32(0.0), 1.0);
        assert_eq!(transmittance_f32(-1.0), 1.0);
        assert!(transmittance_f32(f32::INFINITY) < 2e-38);
        assert!(transmittance_f32(1e30) >= 0.0);
        assert!(transmittance_f32(f32::NAN).is_nan());
    }
}
