//! Surface shading shared by the photon-map estimators (conventional and beam): direct light
//! by next-event estimation with transmittance, indirect light from the surface photon map.

use std::cell::RefCell;
use std::f32::consts::PI;

use crate::light::{Light, LightSample};
use crate::material::Bsdf;
use crate::math::{Rgb, Vec3};
use crate::photon::kdtree::Neighbor;
use crate::photon::map::PhotonMap;
use crate::sampler::Sampler;
use crate::world::World;

use super::mis::power_heuristic;
use super::Counters;

thread_local! {
    /// k-NN result buffer, reused by every query on this thread.
    pub(crate) static NEIGHBORS: RefCell<Vec<Neighbor>> = const { RefCell::new(Vec::new()) };
}

/// Whether light sampling shares area lights with BSDF sampling (the path tracer) or is the
/// only strategy that sees them (the photon-map estimators stop at diffuse surfaces).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mis {
    Off,
    /// Power-heuristic weight against the BSDF sampling pdf (Veach 1997, eq. 9.13).
    WithBsdfSampling,
}

/// What next-event estimation needs from the point it lights, for one light sample: the
/// scattering value towards the camera side (BSDF times cosine, or the phase function), the
/// origin of the shadow ray, and the sample's MIS weight (1 when light sampling is the only
/// strategy).
pub struct Scatter {
    pub f: Rgb,
    pub from: Vec3,
    pub weight: f32,
}

/// Next-event estimation to every light, one sample each:
/// `sum_lights f Li Tr V w / pdf_light`, with `w` the weight `scatter` gives the sample.
/// `scatter` returns `None` for a sample the point cannot scatter (no shadow ray is traced
/// then). Shared by surfaces and media.
pub fn next_event(
    world: &World,
    p: Vec3,
    sampler: &mut Sampler,
    c: &mut Counters,
    scatter: impl Fn(&Light, &LightSample) -> Option<Scatter>,
) -> Rgb {
    let mut sum = Rgb::ZERO;
    for light in &world.lights {
        let Some(ls) = light.sample_li(p, sampler.next_2d()) else {
            continue;
        };
        let Some(s) = scatter(light, &ls) else {
            continue;
        };
        c.rays += 1;
        if !world.unoccluded(s.from, ls.point, ls.normal) {
            continue;
        }
        sum += s.f * ls.weight * world.transmittance(s.from, ls.point) * s.weight;
    }
    sum
}

/// Direct light at a diffuse point: [`next_event`] with `f = bsdf cos`, the shadow ray leaving
/// from just off the surface, MIS against the BSDF's pdf when `mis` asks for it.
pub fn direct_light(
    world: &World,
    p: Vec3,
    ng: Vec3,
    ns: Vec3,
    wo: Vec3,
    bsdf: &Bsdf,
    mis: Mis,
    sampler: &mut Sampler,
    c: &mut Counters,
) -> Rgb {
    next_event(world, p, sampler, c, |_, ls| {
        let f = bsdf.eval(wo, ls.wi, ns);
        if f == Rgb::ZERO || ls.wi.dot(ng) * wo.dot(ng) <= 0.0 {
            return None;
        }
        Some(Scatter {
            f: f * ls.wi.dot(ns).abs(),
            from: world.offset(p, ng, ls.wi),
            weight: if mis == Mis::WithBsdfSampling && ls.pdf > 0.0 {
                power_heuristic(ls.pdf, bsdf.pdf(wo, ls.wi, ns))
            } else {
                1.0
            },
        })
    })
}

/// Which photons of the surface map a radiance estimate counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SurfacePhotons {
    /// Every photon: all the indirect light (the direct read, and a gather ray's hit).
    All,
    /// The caustic photons alone (paths `L S+ D`, [`PhotonMap::is_caustic`]): what final
    /// gathering cannot find by its gather rays, read where it gathers.
    Caustic,
}

/// Indirect light from the surface photon map (Jensen's radiance estimate):
/// `L = sum_j f(wo, -w_j) Phi_j / (pi r^2)` over the k - 1 nearest photons, `r` the distance
/// of the k-th; photons arriving from the other side of the surface, or stored deeper than
/// `max_photon_depth`, are not counted, nor non-caustic ones when `which` is
/// [`SurfacePhotons::Caustic`]. The radius is the k-th nearest of all photons either way: the
/// caustic ones among the k - 1 inside estimate the caustic density without bias (each photon
/// inside is caustic with the local fraction of caustic density), and where there are none
/// the estimate is exactly 0, not a caustic blurred from afar.
pub fn indirect_from_photons(
    map: &PhotonMap,
    p: Vec3,
    ns: Vec3,
    wo: Vec3,
    bsdf: &Bsdf,
    k: usize,
    max_photon_depth: u32,
    which: SurfacePhotons,
    c: &mut Counters,
) -> Rgb {
    if which == SurfacePhotons::Caustic && map.caustic.is_empty() {
        return Rgb::ZERO;
    }
    if map.is_empty() || max_photon_depth < 2 {
        return Rgb::ZERO;
    }
    let n = if wo.dot(ns) < 0.0 { -ns } else { ns };
    NEIGHBORS.with(|buf| {
        let mut nb = buf.borrow_mut();
        // Unsorted: `nb[0]` is the k-th nearest, `nb[1..]` the k - 1 inside.
        map.tree.k_nearest_unordered(p, k, &mut nb);
        let Some(r2) = nb.first().map(|x| x.dist2) else {
            return Rgb::ZERO;
        };
        if !(r2 > 0.0) {
            return Rgb::ZERO;
        }
        let mut sum = glam::DVec3::ZERO;
        // The k-th photon sits on the disc's edge: sum the k - 1 inside (unbiased for Poisson
        // photons, E[(k - 1) / (pi r_k^2)] = n rho; counting it would bias by k / (k - 1)).
        let inside = if nb.len() >= 2 { &nb[1..] } else { &nb[..] };
        for x in inside {
            let i = x.index as usize;
            let w = map.directions[i];
            if w.dot(n) >= 0.0
                || map.depths[i] as u32 > max_photon_depth
                || (which == SurfacePhotons::Caustic && !map.is_caustic(i))
            {
                continue;
            }
            sum += (bsdf.eval(wo, -w, n) * map.powers[i]).as_dvec3();
        }
        c.photons_gathered += nb.len() as u64;
        (sum / (PI as f64 * r2 as f64)).as_vec3()
    })
}
