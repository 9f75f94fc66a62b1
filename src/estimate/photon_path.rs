//! The camera side of the photon-map estimators: follow the camera ray through specular
//! surfaces; on each segment add the medium's in-scattered radiance (from a
//! [`VolumeEstimate`]) and the surface's radiance (direct light plus the surface photon map),
//! all times the transmittance back to the camera.
//!
//! Depth bookkeeping (so every estimator truncates paths as `path` does): after `c` camera
//! events, a volume photon stored at its i-th interaction closes a path of `i + c` events and
//! is used while `i <= max_depth - c`; a surface photon gathered at the c-th camera event
//! closes `i + c - 1` events.
//!
//! Final gathering (`integrator.final_gather = N > 0`, see [`super::gather`]) splits the
//! light at the first diffuse hit `x1` (camera event `c1`) so that every path is counted once:
//! - direct light by next-event estimation at `x1` (paths `L x1`, as without gathering);
//! - caustics from the **caustic photons** at `x1` (paths `L S+ x1`: light, then specular
//!   surfaces only; [`SurfacePhotons::Caustic`]). The gather rays never count emission they
//!   hit, directly or through specular surfaces: these two strategies own those paths;
//! - everything else (a path with a diffuse bounce or a medium scattering before `x1`) from
//!   `N` gather rays: each is followed like a camera ray that starts after `c1` events:
//!   the volume estimate along every segment (photons `i <= max_depth - c1`, and so on down
//!   specular chains), and at its diffuse hit `x2` (event `c1 + 1`) direct light plus **all**
//!   the surface photons (`i <= max_depth - c1`): the same depth rules, one event later.
//!
//! With `N = 0` the first diffuse hit reads all the surface photons directly (the direct
//! read): the same paths, each counted once, estimated by the photon density at `x1`.
//!
//! With an [`IrradianceCache`](super::cache::IrradianceCache) (`integrator.irradiance_cache > 0`) the gather rays are not
//! traced per camera sample: `x1` takes `rho E(x1)` from the cache's records of the same
//! camera depth, each the mean of `N` gather rays followed exactly as above, or, where no
//! record reaches, the direct read (all the surface photons at `x1`).

use crate::material::{Bsdf, Transport};
use crate::math::{Ray, Rgb, Vec3};
use crate::sampler::Sampler;
use crate::scene::IntegratorSettings;
use crate::world::World;

use super::gather::final_gather;
use super::maps::PhotonMaps;
use super::mis::power_heuristic;
use super::surface::{direct_light, indirect_from_photons, Mis, SurfacePhotons};
use super::Counters;

/// How the photon-map estimators shade diffuse surfaces.
#[derive(Clone, Copy, Debug)]
pub struct SurfaceShading<'a> {
    /// Nearest surface photons per radiance estimate (`integrator.k`).
    pub k: usize,
    /// Gather rays at the first diffuse hit of a camera path; 0 = read the surface photon
    /// map there directly (`integrator.final_gather`).
    pub final_gather: u32,
    /// Where the first diffuse hit takes its final gather from when `final_gather > 0`: the
    /// cached gathers near it ([`IrradianceCache`](super::cache::IrradianceCache)), or `None` for rays of its own.
    pub cache: Option<&'a dyn IrradianceLookup>,
}

/// Irradiance cached at diffuse points: what [`follow`] reads where a camera path's first
/// diffuse hit would gather. The irradiance cache implements it; a trait here because the
/// cache gathers its records through this module, which then need not import it.
pub trait IrradianceLookup: Sync + std::fmt::Debug {
    /// `E(x)` at the diffuse point `p` with unit normal `n` (on the side it is seen from)
    /// after `events` camera events, as the cache's records hold it (irradiance over pi, so
    /// that `rho E(x)` is the reflected radiance); `None` where no record reaches.
    fn lookup(&self, p: Vec3, n: Vec3, events: u32) -> Option<Rgb>;
}

impl SurfaceShading<'static> {
    /// The scene's settings, gathering without a cache.
    pub fn of(i: &IntegratorSettings) -> SurfaceShading<'static> {
        SurfaceShading {
            k: i.surface_k(),
            final_gather: i.final_gather,
            cache: None,
        }
    }
}

impl<'a> SurfaceShading<'a> {
    /// The same settings, gathering from `cache` where it has records.
    pub fn with_cache<C: IrradianceLookup>(self, cache: Option<&'a C>) -> SurfaceShading<'a> {
        SurfaceShading {
            cache: cache.map(|c| c as &dyn IrradianceLookup),
            ..self
        }
    }
}

/// Which ray [`follow`] follows: a camera ray (sees emitters, may gather at its first diffuse
/// hit) or a gather ray (sees no emitter, reads the surface map where it lands).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Leg {
    Camera,
    Gather,
}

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
    ray: Ray,
    max_depth: u32,
    shading: SurfaceShading,
    sampler: &mut Sampler,
    c: &mut Counters,
) -> Rgb {
    follow(
        world,
        maps,
        volume,
        ray,
        0,
        max_depth,
        shading,
        Leg::Camera,
        sampler,
        c,
    )
}

/// What a gather ray leaving after `events` camera events returns: the medium's in-scattered
/// radiance along it by `volume`, with the transmittance, and the light leaving the surface
/// it lands on, never emission (the module doc's split). Shared by the per-sample gather and
/// the records of the [`IrradianceCache`](super::cache::IrradianceCache).
pub fn gather_radiance(
    world: &World,
    maps: &PhotonMaps,
    volume: &impl VolumeEstimate,
    ray: Ray,
    events: u32,
    max_depth: u32,
    shading: SurfaceShading,
    sampler: &mut Sampler,
    c: &mut Counters,
) -> Rgb {
    let leg = Leg::Gather;
    follow(
        world, maps, volume, ray, events, max_depth, shading, leg, sampler, c,
    )
}

/// The radiance arriving along `ray` after `events` events of the path so far, as the module
/// doc splits it between the camera and gather legs.
fn follow(
    world: &World,
    maps: &PhotonMaps,
    volume: &impl VolumeEstimate,
    mut ray: Ray,
    mut events: u32,
    max_depth: u32,
    shading: SurfaceShading,
    leg: Leg,
    sampler: &mut Sampler,
    c: &mut Counters,
) -> Rgb {
    let mut radiance = Rgb::ZERO;
    let mut beta = Rgb::ONE;
    // Emission and the environment are counted on the camera leg (a gather ray's first
    // segment is direct light, which next-event estimation at its origin counts) and after
    // a glossy bounce on either leg, weighted against that bounce's next-event estimation.
    let mut count_emission = leg == Leg::Camera;
    let mut glossy_from: Option<(Vec3, f32)> = None;
    loop {
        c.rays += 1;
        let hit = world.intersect(&ray, f32::INFINITY);
        // A ray that escapes ends on the environment's disc, where its light comes from.
        let escape = hit.is_none().then(|| world.escape(&ray)).flatten();
        let tmax = hit.map_or(escape.map_or(f32::INFINITY, |e| e.0), |h| h.t);
        if !maps.volume.is_empty() && events < max_depth {
            radiance +=
                beta * volume.segment(world, maps, &ray, 0.0, tmax, max_depth - events, sampler, c);
        }
        let Some(h) = hit else {
            // The environment seen, like emission.
            if let (true, Some((t, le))) = (count_emission, escape) {
                let w = glossy_from.map_or(1.0, |(_, pdf)| {
                    power_heuristic(pdf, world.environment_pdf(&ray))
                });
                radiance += beta * world.media.transmittance(&ray, 0.0, t) * le * w;
            }
            break;
        };
        beta *= world.media.transmittance(&ray, 0.0, h.t);
        if beta == Rgb::ZERO {
            break;
        }
        let emission = world.emission[h.shape as usize];
        if count_emission && emission.max_element() > 0.0 && ray.dir.dot(h.ng) < 0.0 {
            let w = match (glossy_from, world.light_of_shape[h.shape as usize]) {
                (Some((point, pdf)), Some(l)) => {
                    power_heuristic(pdf, world.lights[l as usize].pdf_li(point, h.p, h.ng))
                }
                _ => 1.0,
            };
            radiance += beta * emission * w;
        }
        events += 1;
        if events > max_depth {
            break;
        }
        let (base, rest) = world.bsdf(&h).split();
        let wo = -ray.dir;
        if let Some(bsdf) = base {
            let direct = direct_light(world, h.p, h.ng, h.ns, wo, &bsdf, Mis::Off, sampler, c);
            // Final gathering and its cache take the Lambertian base (a plastic's is read
            // from the photons directly).
            let lambertian = matches!(bsdf, Bsdf::Diffuse { .. });
            let mut gathers = match leg {
                Leg::Camera if lambertian => shading.final_gather,
                _ => 0,
            };
            // The cache's gather near `x1`, or (no record reaches) the direct read there.
            let mut cached = None;
            if let (Some(cache), true) = (shading.cache, gathers > 0 && events < max_depth) {
                let n = if wo.dot(h.ns) < 0.0 { -h.ns } else { h.ns };
                cached = cache.lookup(h.p, n, events);
                if cached.is_none() {
                    c.cache_misses += 1;
                }
                gathers = 0;
            }
            let which = if gathers > 0 || cached.is_some() {
                SurfacePhotons::Caustic
            } else {
                SurfacePhotons::All
            };
            let photons = indirect_from_photons(
                &maps.surface,
                h.p,
                h.ns,
                wo,
                &bsdf,
                shading.k,
                max_depth + 1 - events,
                which,
                c,
            );
            // At `events = max_depth` a gather ray could close no path (its medium needs
            // one more event, its hit too).
            let gathered = if gathers > 0 && events < max_depth {
                final_gather(
                    world,
                    h.p,
                    h.ng,
                    h.ns,
                    wo,
                    &bsdf,
                    gathers,
                    sampler,
                    |r, s| {
                        c.gather_rays += 1;
                        gather_radiance(world, maps, volume, r, events, max_depth, shading, s, c)
                    },
                )
            } else {
                match (cached, bsdf) {
                    (Some(e), Bsdf::Diffuse { reflectance }) => reflectance * e,
                    _ => Rgb::ZERO,
                }
            };
            radiance += beta * (direct + photons + gathered);
        }
        // A glossy or specular rest (all of a metal or glass, a plastic's coating) is
        // continued by sampling it; a glossy one takes next-event estimation first.
        let Some(bsdf) = rest else {
            break;
        };
        if !bsdf.is_specular() {
            radiance += beta
                * direct_light(
                    world,
                    h.p,
                    h.ng,
                    h.ns,
                    wo,
                    &bsdf,
                    Mis::WithBsdfSampling,
                    sampler,
                    c,
                );
        }
        let u = sampler.next_3d();
        let Some(s) = bsdf.sample(wo, h.ns, u, Transport::Radiance) else {
            break;
        };
        if !h.sides_agree(s.wi) {
            break;
        }
        if s.specular {
            glossy_from = None;
        } else {
            count_emission = true;
            glossy_from = Some((h.p, s.pdf));
        }
        beta *= s.weight;
        ray = Ray::new(world.offset(h.p, h.ng, s.wi), s.wi);
    }
    radiance
}
