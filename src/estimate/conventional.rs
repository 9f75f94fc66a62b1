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

use crate::math::{powf, Ray, Rgb};
use crate::medium::exp_neg;
use crate::sampler::Sampler;
use crate::scene::IntegratorSettings;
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

impl Conventional {
    /// The scene's settings (`integrator.step`, `k`, `radius`).
    pub fn of(i: &IntegratorSettings) -> Conventional {
        Conventional {
            step: i.step,
            k: i.k,
            radius: i.radius,
        }
    }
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
        let spans = match &maps.occupancy {
            Some(o) => o.spans(ray, a, b),
            None => std::iter::once((a, b)).collect(),
        };
        'spans: for (lo, hi) in spans {
            // The march's one lattice `t_s = a + (s + u) step` from the photons' bounds,
            // restricted to the span: the points a march through the empty space between
            // spans would visit here, so the estimate where photons are does not change.
            let first = ((lo - a) / self.step - u).ceil().max(0.0) as u64;
            for s in first.. {
                let t = a + (s as f32 + u) * self.step;
                if t >= hi {
                    break;
                }
                if t < lo {
                    continue;
                }
                let x = ray.at(t);
                let tr = exp_neg(depth.at(t));
                if tr.max_element() <= 0.0 {
                    break 'spans;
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
                    4.0 / 3.0 * PI * powf(r2 as f64, 1.5)
                };
                c.nodes_visited += 1;
                if volume > 0.0 {
                    sum += tr.as_dvec3() * inscatter * (self.step as f64 / volume);
                }
            }
        }
        c.gather_segments += 1;
        sum.as_vec3()
    }
}

/// Most marching steps one camera ray may take through the photons' occupied space.
pub const MAX_MARCH_STEPS: f64 = 1e6;
/// The longest render the conventional estimator accepts by default, by [`march_cost`]'s
/// estimate (`BEAMRAD_MARCH_LIMIT=<seconds>` or `off` changes it).
pub const MAX_MARCH_SECONDS: f64 = 3600.0;
/// Time per photon a density estimate visits (k-NN results or photons within the radius), per
/// thread: 20 ns measured with a fixed radius that holds every photon (3.3e9 visits in 66 s
/// on one thread of this project's 2-vCPU machine); k-NN steps cost more per neighbour, so the
/// estimate errs towards accepting.
const SECONDS_PER_PHOTON_VISIT: f64 = 2e-8;

/// The time limit of [`check_march_cost`]: `BEAMRAD_MARCH_LIMIT` (seconds, or `off` for none),
/// else [`MAX_MARCH_SECONDS`].
pub fn march_limit() -> Result<Option<f64>, String> {
    match std::env::var("BEAMRAD_MARCH_LIMIT") {
        Err(_) => Ok(Some(MAX_MARCH_SECONDS)),
        Ok(v) if v.trim() == "off" => Ok(None),
        Ok(v) => match v.trim().parse::<f64>() {
            Ok(x) if x > 0.0 => Ok(Some(x)),
            _ => Err(format!(
                "BEAMRAD_MARCH_LIMIT = {v:?}: expected a number of seconds > 0, or `off`"
            )),
        },
    }
}

/// What a conventional render's march will do, measured on a grid of 16 x 16 primary camera
/// rays: the mean steps per ray through the photons' occupied space (see
/// [`crate::photon::occupancy`]), the photons each step visits, and the resulting time
/// estimate for the whole image on `threads` threads.
#[derive(Clone, Copy, Debug)]
pub struct MarchCost {
    pub steps_per_ray: f64,
    pub photons_per_step: f64,
    pub seconds: f64,
}

/// Measures [`MarchCost`] for `est` on the scene's camera rays (see its doc).
pub fn march_cost(
    world: &World,
    maps: &PhotonMaps,
    est: &Conventional,
    width: u32,
    height: u32,
    spp: u32,
    threads: usize,
) -> MarchCost {
    const GRID: u32 = 16;
    let (mut steps, mut visits, mut probes) = (0.0f64, 0.0f64, 0usize);
    let mut found = Vec::new();
    for j in 0..GRID {
        for i in 0..GRID {
            let px = (i as f32 + 0.5) / GRID as f32 * width as f32;
            let py = (j as f32 + 0.5) / GRID as f32 * height as f32;
            let ray = world.camera.ray(px, py);
            let tmax = world
                .intersect(&ray, f32::INFINITY)
                .map_or(f32::INFINITY, |h| h.t);
            let Some((a, b)) = maps.volume_bounds.clip(&ray, ray.dir.recip(), 0.0, tmax) else {
                continue;
            };
            // The march also stops where the transmittance underflows to 0 (f32 `exp(-tau)`
            // for tau > 104).
            let b = b.min(world.media.depth_profile(&ray, b).distance_to(104.0));
            if !(b > a) {
                continue;
            }
            let spans = match &maps.occupancy {
                Some(o) => o.spans(&ray, a, b),
                None => std::iter::once((a, b)).collect(),
            };
            for (lo, hi) in spans {
                steps += ((hi - lo) / est.step) as f64;
                // A fixed radius visits every photon within it: count them at the span's
                // middle, once per span (a k-NN step visits about k).
                if est.radius > 0.0 && probes < 64 {
                    maps.volume
                        .tree
                        .within_radius(ray.at(0.5 * (lo + hi)), est.radius, &mut found);
                    visits += found.len() as f64;
                    probes += 1;
                }
            }
        }
    }
    let steps_per_ray = steps / (GRID * GRID) as f64;
    let photons_per_step = if est.radius > 0.0 {
        (visits / probes.max(1) as f64).max(1.0)
    } else {
        est.k as f64
    };
    let rays = width as f64 * height as f64 * spp as f64;
    let seconds =
        steps_per_ray * rays * photons_per_step * SECONDS_PER_PHOTON_VISIT / threads.max(1) as f64;
    MarchCost {
        steps_per_ray,
        photons_per_step,
        seconds,
    }
}

/// Refuses a conventional render that cannot finish: one whose camera rays would march more
/// than [`MAX_MARCH_STEPS`] steps each through the photons' occupied space, or whose
/// [`march_cost`] estimate exceeds [`march_limit`]. The message names the key to change.
pub fn check_march_cost(cost: &MarchCost, step: f32, threads: usize) -> Result<(), String> {
    let limit = march_limit()?;
    let smallest = step as f64 * cost.steps_per_ray / MAX_MARCH_STEPS;
    if cost.steps_per_ray > MAX_MARCH_STEPS {
        return Err(format!(
            "`integrator.step` = {step:e} would march {:.1e} steps per camera ray through the space the volume photons occupy (at most {MAX_MARCH_STEPS:e}): use a step of at least {smallest:.3e}, or the beam estimator, which does not march",
            cost.steps_per_ray
        ));
    }
    if limit.is_some_and(|l| cost.seconds > l) {
        return Err(format!(
            "the conventional estimate would take about {:.1} hours on {threads} thread(s) ({:.1e} steps per camera ray, {:.1e} photons per step; the limit is {:.1} hours, BEAMRAD_MARCH_LIMIT=off lifts it): use a larger `integrator.step`, a smaller `integrator.radius` or `integrator.k`, or the beam estimator",
            cost.seconds / 3600.0,
            cost.steps_per_ray,
            cost.photons_per_step,
            limit.unwrap_or(0.0) / 3600.0
        ));
    }
    Ok(())
}
