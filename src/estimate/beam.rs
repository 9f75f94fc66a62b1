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
//! accumulated in f64 per ray.

use std::f64::consts::PI;

use crate::math::{Ray, Rgb};
use crate::rng::Rng;
use crate::scene::Kernel;
use crate::world::World;

use super::maps::PhotonMaps;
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
        let map = &maps.volume;
        let mut sum = glam::DVec3::ZERO;
        let mut gathered = 0u64;
        for iv in world.media.intervals(ray, tmin, tmax) {
            let medium = world.media.get(iv.medium);
            let tau0 = world.media.optical_depth(ray, 0.0, iv.t0).as_dvec3();
            let sigma_t = medium.sigma_t.as_dvec3();
            let visited = discs.gather(map, ray, iv.t0, iv.t1, |slot, hit| {
                let i = slot as usize;
                if map.depths[i] as u32 > max_photon_depth {
                    return;
                }
                gathered += 1;
                let tau = tau0 + sigma_t * (hit.t - iv.t0) as f64;
                let tr = glam::DVec3::new((-tau.x).exp(), (-tau.y).exp(), (-tau.z).exp());
                let k = kernel(self.kernel, hit.d2 as f64, discs.radii2[i] as f64);
                let p = medium.phase.eval(map.directions[i], -ray.dir) as f64;
                sum += tr * map.powers[i].as_dvec3() * (k * p);
            });
            c.nodes_visited += visited;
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
