//! The conventional volume radiance estimate (Jensen & Christensen 1998): ray marching with
//! step `integrator.step` and one random offset per ray; at each step the in-scattered
//! radiance from the k nearest volume photons (or those within a fixed radius),
//! `sigma_s L_i(x, w) ~ sum_j p(w_j, -w) Phi_j / ((4/3) pi r^3)`,
//! times the transmittance back to the camera. The baseline the beam estimate must beat.
//!
//! With `t_k = t0 + (k + u) step` and `u` uniform per ray, `sum_k f(t_k) step` is an unbiased
//! estimate of `integral f dt` over each medium interval (a randomly shifted quadrature); the
//! estimate's bias is the density estimate's blur alone.
//!
//! The k-NN density uses the k - 1 photons strictly inside the sphere through the k-th:
//! for Poisson-distributed photons `E[(k - 1) / V_k] = n rho` exactly, while counting the k-th
//! photon, which lies on the sphere, biases the estimate up by `k / (k - 1)` (3% at k = 32).
//!
//! Marching is clipped to the bounds of the volume photons grown by the search radius: with
//! a fixed radius nothing lies beyond; with k-NN, a point farther than that from every photon
//! would find a density of nearly zero anyway. Within those bounds it runs over the whole
//! camera segment, inside a medium or not, so that near a bounded medium's boundary the
//! density blurred across it is still counted (as the beam estimate counts discs that
//! straddle it), with the ray's transmittance and each photon's own phase function.

use std::f64::consts::PI;

use crate::math::{Ray, Rgb};
use crate::medium::exp_neg;
use crate::sampler::Sampler;
use crate::world::World;

use super::maps::PhotonMaps;
use super::photon_path::VolumeEstimate;
use super::surface::NEIGHBORS;
use super::Counters;

/// Settings of the conventional estimate.
#[derive(Clone, Copy, Debug)]
pub struct Conventional {
    /// Marching step (> 0).
    pub step: f32,
    /// Nearest photons per estimate (when `radius == 0`).
    pub k: usize,
    /// Fixed search radius; 0 = k nearest.
    pub radius: f32,
}

impl VolumeEstimate for Conventional {
    fn segment(
        &self,
        world: &World,
        maps: &PhotonMaps,
        ray: &Ray,
        tmin: f32,
        tmax: f32,
        max_photon_depth: u32,
        sampler: &mut Sampler,
        c: &mut Counters,
    ) -> Rgb {
        let u = sampler.next_1d();
        let Some((a, b)) = maps.volume_bounds.clip(ray, ray.dir.recip(), tmin, tmax) else {
            return Rgb::ZERO;
        };
        let map = &maps.volume;
        let mut sum = glam::DVec3::ZERO;
        let mut range = Vec::new();
        // The march covers the segment's overlap with the photons' bounds whatever medium it
        // is in (as the beam estimate gathers discs across medium boundaries), with the ray's
        // transmittance and the phase function of each photon's own medium.
        let depth = world.media.depth_profile(ray, b);
        let phases = world.media.phases_toward(-ray.dir);
        let steps = ((b - a) / self.step).ceil() as u64;
        for s in 0..steps {
            let t = a + (s as f32 + u) * self.step;
            if t >= b {
                break;
            }
            let x = ray.at(t);
            let tr = exp_neg(depth.at(t));
            if tr.max_element() <= 0.0 {
                break;
            }
            let mut inscatter = glam::DVec3::ZERO;
            let mut add = |i: usize| {
                if map.depths[i] as u32 <= max_photon_depth {
                    let p = phases.eval(map.media[i], map.directions[i]) as f64;
                    inscatter += map.powers[i].as_dvec3() * p;
                }
            };
            let volume = if self.radius > 0.0 {
                map.tree.within_radius(x, self.radius, &mut range);
                c.photons_gathered += range.len() as u64;
                for &i in &range {
                    add(i as usize);
                }
                4.0 / 3.0 * PI * (self.radius as f64).powi(3)
            } else {
                let r2 = NEIGHBORS.with(|buf| {
                    let mut nb = buf.borrow_mut();
                    // Unsorted: `nb[0]` is the k-th nearest, `nb[1..]` the k - 1 inside.
                    map.tree.k_nearest_unordered(x, self.k, &mut nb);
                    c.photons_gathered += nb.len() as u64;
                    // The k-th photon defines the sphere; it is not inside it (see the
                    // module doc), so the sum runs over the k - 1 nearer ones.
                    let inside = if nb.len() >= 2 { &nb[1..] } else { &nb[..] };
                    for n in inside {
                        add(n.index as usize);
                    }
                    nb.first().map_or(0.0, |n| n.dist2)
                });
                4.0 / 3.0 * PI * (r2 as f64).powf(1.5)
            };
            c.nodes_visited += 1;
            if volume > 0.0 {
                sum += tr.as_dvec3() * inscatter * (self.step as f64 / volume);
            }
        }
        c.gather_segments += 1;
        sum.as_vec3()
    }
}
