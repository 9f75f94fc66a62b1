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
//! [`DiscTerms::contribution`]).

use std::f64::consts::PI;

use smallvec::SmallVec;

use crate::math::{Ray, Rgb};
use crate::rng::Rng;
use crate::scene::Kernel;
use crate::world::World;

use crate::photon::disc::DiscHit;
use crate::photon::map::PhotonMap;

use super::maps::{PhotonDiscs, PhotonMaps};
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
        // The transmittance `exp(-tau)` in f32: f32 `exp` is ~1 ulp (6e-8 relative), far
        // below the estimate's noise and the f32 image it ends in, and cheaper than f64's.
        // `tau >= 0` gives `Tr` in `[0, 1]` (it underflows to 0 past `tau ~ 104`, where f64
        // would give < 1e-45: a negligible absolute difference). A grey medium (the common
        // case) needs one exp, not three.
        let tr_f32 = |tau: f64| (-(tau as f32)).exp() as f64;
        let tr = if tau.x == tau.y && tau.y == tau.z {
            glam::DVec3::splat(tr_f32(tau.x))
        } else {
            glam::DVec3::new(tr_f32(tau.x), tr_f32(tau.y), tr_f32(tau.z))
        };
        let k = kernel(self.kernel, hit.d2 as f64, radii2[i] as f64);
        let p = self.phase.eval(map.directions[i]) as f64;
        Some(tr * map.powers[i].as_dvec3() * (k * p))
    }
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
        let mut hits: SmallVec<[(u32, DiscHit); 256]> = SmallVec::new();
        for iv in world.media.intervals(ray, tmin, tmax) {
            let terms = DiscTerms::new(world, ray, &iv, self.kernel, max_photon_depth);
            hits.clear();
            c.nodes_visited += discs.gather(map, ray, iv.t0, iv.t1, |slot, hit| {
                hits.push((slot, hit));
            });
            for &(slot, hit) in &hits {
                if let Some(v) = terms.contribution(map, &discs.radii2, slot, hit) {
                    gathered += 1;
                    sum += v;
                }
            }
        }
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
}
