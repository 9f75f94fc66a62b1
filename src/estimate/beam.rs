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
//! discs with `t_i` inside the camera segment (see [`crate::photon::disc::disc_hit`]),
//! inside a medium or not, with the ray's transmittance to `t_i` and the phase function of the
//! photon's medium ([`DiscTerms`]). The transmittance `Tr` is evaluated in f32 (see
//! [`transmittance_f32`]); on a grey segment (the common case) the whole term is f32 (the
//! kernel by [`kernel_f32`]); the sum is accumulated in f64 per ray.

use std::f64::consts::PI;

use smallvec::SmallVec;

use crate::math::{Ray, Rgb, Vec3};
use crate::medium::{DepthProfile, PhasesToward};
use crate::phase::PhaseToward;
use crate::sampler::Sampler;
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

/// [`kernel`] in f32, for the per-photon loop of a grey segment: the same expressions,
/// within a few ulps of it (the radius floor, `1e-6` of the scene's extent, keeps `pi r2` a
/// normal f32 and `K` finite for any scene whose extent is above `1e-13`).
#[inline(always)]
pub fn kernel_f32(kind: Kernel, d2: f32, r2: f32) -> f32 {
    const PI32: f32 = std::f32::consts::PI;
    match kind {
        Kernel::Constant => 1.0 / (PI32 * r2),
        Kernel::Biweight => {
            let s = (1.0 - d2 / r2).max(0.0);
            3.0 / PI32 * s * s / r2
        }
    }
}

/// Settings of the beam estimate.
#[derive(Clone, Copy, Debug)]
pub struct Beam {
    pub kernel: Kernel,
}

/// The per-segment constants of the beam estimate's per-disc work on one camera segment
/// `[tmin, tmax]`: everything in `K(d_i, r_i) Tr(0, t_i) p(w_i, -w) Phi_i` that does not
/// depend on the photon. Shared by [`Beam`] and the benchmark's floor (`crate::bench`), so both
/// time exactly the same arithmetic.
///
/// The transmittance is the ray's own from its origin to `t_i` wherever `t_i` lies (the optical
/// depth profile of the media it crosses, [`DepthProfile`]), and the phase function the one of
/// the medium the photon scattered in: a disc that straddles a medium's boundary delivers all
/// of its power, also to rays that pass outside the medium.
#[derive(Clone, Debug)]
pub struct DiscTerms {
    depth: DepthProfile,
    /// The phase functions towards `-w` (the direction the in-scattered light leaves towards
    /// the camera), their per-ray constants hoisted: f32 for `|g| <= 0.999`, f64 beyond.
    phases: PhasesToward,
    kernel: Kernel,
    max_photon_depth: u32,
}

impl DiscTerms {
    /// The constants of the segment of `ray` (unit direction) ending at `tmax`, in `world`.
    pub fn new(
        world: &World,
        ray: &Ray,
        tmax: f32,
        kernel: Kernel,
        max_photon_depth: u32,
    ) -> DiscTerms {
        DiscTerms {
            depth: world.media.depth_profile(ray, tmax),
            phases: world.media.phases_toward(-ray.dir),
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
        let p = self.phases.eval(map.media[i], map.directions[i]);
        Some(self.contribution_with(map, radii2, slot, hit, self.transmittance(hit.t), p))
    }

    /// Whether the media along the segment are grey (equal `sigma_t` in all channels), so one
    /// transmittance per disc serves all three: see [`Self::grey_transmittance`].
    #[inline]
    pub fn is_grey(&self) -> bool {
        self.depth.is_grey()
    }

    /// The transmittance `Tr(0, t)` of a grey segment ([`Self::is_grey`]) at `t`, exactly as
    /// [`Self::contribution`] computes it: branch-free for a single medium piece, so a loop
    /// over a segment's discs vectorises.
    #[inline]
    pub fn grey_transmittance(&self, t: f32) -> f32 {
        transmittance_f32(self.depth.grey_at(t))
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
        // The two cases monomorphise the loops: no per-disc test of how many phases there are.
        match self.phases.single() {
            Some(PhaseToward::Fast(p)) => {
                self.evaluate_with(map, radii2, hits, trs, |_, w| p.eval(w))
            }
            Some(p) => self.evaluate_with(map, radii2, hits, trs, |_, w| p.eval(w)),
            None => self.evaluate_with(map, radii2, hits, trs, |i, w| {
                self.phases.eval(map.media[i], w)
            }),
        }
    }

    #[inline(always)]
    fn evaluate_with(
        &self,
        map: &PhotonMap,
        radii2: &[f32],
        hits: &[Gathered],
        trs: &mut SmallVec<[f32; 256]>,
        phase: impl Fn(usize, Vec3) -> f32,
    ) -> (glam::DVec3, u64) {
        let mut sum = glam::DVec3::ZERO;
        let mut counted = 0u64;
        if self.is_grey() {
            trs.clear();
            match self.depth.single_grey_piece() {
                Some(piece) => trs.extend(
                    hits.iter()
                        .map(|g| transmittance_f32(piece.grey_at(g.hit().t))),
                ),
                None => trs.extend(hits.iter().map(|g| self.grey_transmittance(g.hit().t))),
            }
            for (&g, &tr) in hits.iter().zip(trs.iter()) {
                let (slot, hit) = (g.slot, g.hit());
                let i = slot as usize;
                if map.depths[i] as u32 > self.max_photon_depth {
                    continue;
                }
                counted += 1;
                let p = phase(i, map.directions[i]);
                // The photon's term in f32 (every factor is finite and far from f32's range
                // ends: K <= 1/(pi r_min^2), p <= 3.2e5, Tr <= 1), only the sum in f64: one
                // f32 division instead of an f64 one and no widening per factor (measured:
                // the smoke cube's render 4% faster).
                let k = kernel_f32(self.kernel, hit.d2, radii2[i]);
                sum += (map.powers[i] * (tr * k * p)).as_dvec3();
            }
        } else {
            for &g in hits {
                let (slot, hit) = (g.slot, g.hit());
                let i = slot as usize;
                if map.depths[i] as u32 > self.max_photon_depth {
                    continue;
                }
                counted += 1;
                let p = phase(i, map.directions[i]);
                sum += self.contribution_with(map, radii2, slot, hit, self.transmittance(hit.t), p);
            }
        }
        (sum, counted)
    }

    /// `Tr(0, t)` per channel (one exp when the optical depth is grey there).
    #[inline]
    fn transmittance(&self, t: f32) -> glam::DVec3 {
        let tau = self.depth.at(t);
        if tau.x == tau.y && tau.y == tau.z {
            glam::DVec3::splat(transmittance_f32(tau.x) as f64)
        } else {
            tau.to_array().map(|t| transmittance_f32(t) as f64).into()
        }
    }

    /// [`Self::contribution`] given the transmittance `tr` to the photon and its phase
    /// function value `p` towards the camera (the same result when both are the ones
    /// `contribution` computes).
    // Always inlined: out of line, the call was ~15% of its own cost (callgrind).
    #[inline(always)]
    pub fn contribution_with(
        &self,
        map: &PhotonMap,
        radii2: &[f32],
        slot: u32,
        hit: DiscHit,
        tr: glam::DVec3,
        p: f32,
    ) -> glam::DVec3 {
        let i = slot as usize;
        let k = kernel(self.kernel, hit.d2 as f64, radii2[i] as f64);
        tr * map.powers[i].as_dvec3() * (k * p as f64)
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
        _sampler: &mut Sampler,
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
    /// [`Beam::gather_segment`]'s transmittance scratch, kept for the same reason: a segment
    /// gathers ~380 discs on average (the smoke cube), past the inline 256, so a fresh one was
    /// a malloc and a free per segment.
    static TRS: std::cell::RefCell<SmallVec<[f32; 256]>> =
        std::cell::RefCell::new(SmallVec::new());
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
        // The thread's hit buffer, kept across rays: a fresh one per ray was a malloc and a
        // fill, then two more as it grew to a ray's ~600 discs (2-4% of the gather at 1e6
        // photons, measured). Its contents never outlive a segment, so results do not depend
        // on which thread ran which ray.
        HITS.with(|h| {
            let hits = &mut *h.borrow_mut();
            hits.clear();
            // The whole segment, not only its medium intervals: a disc of a bounded medium's
            // photon reaches beyond the medium by up to its radius, and rays that pass there
            // must gather it, or the medium loses power at its boundary (a bias of the order
            // of the radius).
            c.nodes_visited += discs.gather_into(map, ray, tmin, tmax, hits);
            if !hits.is_empty() {
                let terms = DiscTerms::new(world, ray, tmax, self.kernel, max_photon_depth);
                let (s, n) = TRS.with(|t| {
                    terms.evaluate(map, &discs.radii2, hits.as_slice(), &mut t.borrow_mut())
                });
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
    use crate::math::exp;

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
            let exact = exp(-(tau as f64));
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
