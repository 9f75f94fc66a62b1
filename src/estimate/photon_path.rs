//! The camera side of the photon-map estimators: follow the camera ray through specular
//! surfaces; on each segment add the medium's in-scattered radiance (from a
//! [`VolumeEstimate`]) and the surface's radiance (direct light plus the surface photon map),
//! all times the transmittance back to the camera.
//!
//! Depth bookkeeping (so every estimator truncates paths as `path` does): after `c` camera
//! events, a volume photon stored at its i-th interaction closes a path of `i + c` events and
//! is used while `i <= max_depth - c`; a surface photon gathered at the c-th camera event
//! closes `i + c - 1` events.

use crate::material::Transport;
use crate::math::{Ray, Rgb};
use crate::sampler::Sampler;
use crate::world::World;

use super::maps::PhotonMaps;
use super::surface::{direct_light, indirect_from_photons, Mis};
use super::Counters;

/// In-scattered radiance of the medium along a camera ray segment.
pub trait VolumeEstimate: Sync {
    /// `integral_tmin^tmax Tr(0, t) sigma_s L_i(x_t, -w) dt` along `ray` (unit direction), using
    /// volume photons stored at interactions `<= max_photon_depth`.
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
    ) -> Rgb;
}

/// One radiance sample along a camera ray.
pub fn photon_path_radiance(
    world: &World,
    maps: &PhotonMaps,
    volume: &impl VolumeEstimate,
    mut ray: Ray,
    max_depth: u32,
    k: usize,
    sampler: &mut Sampler,
    c: &mut Counters,
) -> Rgb {
    let mut radiance = Rgb::ZERO;
    let mut beta = Rgb::ONE;
    let mut events = 0u32;
    loop {
        c.rays += 1;
        let hit = world.intersect(&ray, f32::INFINITY);
        let tmax = hit.map_or(f32::INFINITY, |h| h.t);
        if !maps.volume.is_empty() && events < max_depth {
            radiance +=
                beta * volume.segment(world, maps, &ray, 0.0, tmax, max_depth - events, sampler, c);
        }
        let Some(h) = hit else { break };
        beta *= world.media.transmittance(&ray, 0.0, h.t);
        if beta == Rgb::ZERO {
            break;
        }
        let emission = world.emission[h.shape as usize];
        if emission.max_element() > 0.0 && ray.dir.dot(h.ng) < 0.0 {
            radiance += beta * emission;
        }
        events += 1;
        if events > max_depth {
            break;
        }
        let bsdf = world.bsdfs[h.shape as usize];
        let wo = -ray.dir;
        if bsdf.is_diffuse() {
            let direct = direct_light(world, h.p, h.ng, h.ns, wo, &bsdf, Mis::Off, sampler, c);
            let indirect = indirect_from_photons(
                &maps.surface,
                h.p,
                h.ns,
                wo,
                &bsdf,
                k,
                max_depth + 1 - events,
                c,
            );
            radiance += beta * (direct + indirect);
            break;
        }
        let u = sampler.next_3d();
        let Some(s) = bsdf.sample(wo, h.ns, u, Transport::Radiance) else {
            break;
        };
        beta *= s.weight;
        ray = Ray::new(world.offset(h.p, h.ng, s.wi), s.wi);
    }
    radiance
}
