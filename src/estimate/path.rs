//! The `path` estimator: unbiased volumetric path tracing, the reference for everything else.
//!
//! Solves the volume rendering equation
//! `L(x, w) = Tr(x, x_s) L_s(x_s, w) + integral_0^s Tr(x, x_t) sigma_s(x_t) L_i(x_t, w) dt`
//! by free-flight distance sampling (spectral MIS, see [`Media::sample_free_flight`]),
//! next-event estimation to every light with analytic transmittance, phase/BSDF sampling for
//! the continuation, multiple importance sampling (power heuristic) between light sampling and
//! phase/BSDF sampling for area lights, and Russian roulette after three events.
//!
//! Single scattering in media has a third strategy: on every segment that crosses a
//! scattering medium, one distance per light drawn by equiangular sampling towards it (or
//! towards a point drawn on an area light; Kulla & Fajardo 2012), with its light sample; for a
//! spot light only over the part of the segment inside its cone
//! ([`EquiangularSegment::toward`]), where a thin beam crossed far from its lamp is.
//! Distance sampling finds the light near a point light or in a thin spot beam only by chance
//! (the integrand grows as `1 / d^2` there, the free-flight density does not); equiangular
//! sampling follows the `1 / d^2`. The three are combined by the power heuristic over their
//! densities per unit distance and solid angle ([`single_scatter_weight`]), so the estimate
//! stays unbiased and takes each strategy where it is best.
//!
//! Depth: every medium scattering and every surface interaction (specular ones included) is
//! one event; next-event estimation at the d-th event forms a path of d events, so it runs
//! while d <= max_depth, and emission seen after d events is counted for d <= max_depth.
//!
//! [`Media::sample_free_flight`]: crate::medium::Media::sample_free_flight

use crate::light::Light;
use crate::material::{Bsdf, Transport};
use crate::math::{Ray, Rgb, Vec3};
use crate::medium::{Along, FreeFlight};
use crate::phase::HenyeyGreenstein;
use crate::sampler::Sampler;
use crate::world::World;

use super::equiangular::EquiangularSegment;
use super::mis::{power_heuristic, power_heuristic_of};
use super::surface::{direct_light, next_event, Mis, Scatter};
use super::Counters;

/// A scattering vertex in a medium, for the MIS weights against equiangular sampling: the
/// segment it was sampled on (restricted to where its media scatter), its `t` there and the
/// free-flight density of that `t`.
#[derive(Clone, Copy)]
struct MediumVertex {
    segment: EquiangularSegment,
    t: f32,
    pdf_distance: f32,
}

/// Where the last direction was sampled, for MIS when the path then hits an emitter.
#[derive(Clone, Copy)]
enum Previous {
    /// The camera, or a specular bounce: emission is counted with weight 1.
    Delta,
    /// A phase or diffuse sample from `point` with solid-angle pdf `pdf`; `medium` when the
    /// point is a medium scattering vertex.
    Sampled {
        point: Vec3,
        pdf: f32,
        medium: Option<MediumVertex>,
    },
}

/// The position of a light sample for equiangular sampling: the light itself, or a point
/// drawn uniformly on an area light (with its normal); `None` for a distant light (no point
/// to be equiangular about: distance sampling and its light samples find it).
fn light_point(light: &Light, sampler: &mut Sampler) -> Option<(Vec3, Option<Vec3>)> {
    match light {
        Light::Point { position, .. } | Light::Spot { position, .. } => Some((*position, None)),
        Light::Area(a) => {
            let (q, n) = a.sample_point(sampler.next_2d());
            Some((q, Some(n)))
        }
        Light::Distant(_) | Light::Environment(_) => None,
    }
}

/// The MIS weight of a single-scattering light sample at a medium vertex among the three
/// strategies that find it (densities per unit `t` and solid angle): distance sampling then
/// light sampling (`pdf_distance * pdf_light`), distance sampling then phase sampling
/// (`pdf_distance * pdf_phase`, area lights only: `pdf_light` finite) and equiangular
/// sampling towards a light point (`pdf_equiangular * pdf_light`). `strategy` is the index of
/// the one that drew the sample. Delta lights (`pdf_light = 0`, a delta) leave the first and
/// third, with the light's delta cancelling.
fn single_scatter_weight(
    strategy: usize,
    pdf_distance: f32,
    pdf_equiangular: f32,
    pdf_light: f32,
    pdf_phase: f32,
) -> f32 {
    let pdfs = if pdf_light > 0.0 {
        [
            pdf_distance * pdf_light,
            pdf_distance * pdf_phase,
            pdf_equiangular * pdf_light,
        ]
    } else {
        [pdf_distance, 0.0, pdf_equiangular]
    };
    power_heuristic_of(pdfs[strategy], &pdfs)
}

/// Next-event estimation from a point in a medium at `vertex` of its segment: [`next_event`]
/// with the phase function as the scattering value, each light sample weighted against phase
/// sampling and equiangular sampling.
fn direct_in_medium(
    world: &World,
    vertex: &MediumVertex,
    w_in: Vec3,
    phase: &HenyeyGreenstein,
    sampler: &mut Sampler,
    c: &mut Counters,
) -> Rgb {
    let p = vertex.segment.ray.at(vertex.t);
    next_event(world, p, sampler, c, |light, ls| {
        let f = phase.eval(w_in, ls.wi);
        let pdf_e = vertex
            .segment
            .toward(light)
            .map_or(0.0, |s| s.pdf(ls.point, vertex.t));
        (f > 0.0).then(|| Scatter {
            f: Rgb::splat(f),
            from: p,
            weight: single_scatter_weight(0, vertex.pdf_distance, pdf_e, ls.pdf, f),
        })
    })
}

/// Single scattering along `segment` by equiangular sampling, one sample per light:
/// `sum_lights Tr(0, t) sigma_s(t) p L_i(t) w / pdf_e(t)`, `t` drawn towards the light (or a
/// point of an area light), each weighted against the distance-sampled vertex's light and
/// phase samples (see [`single_scatter_weight`]). Carries no path throughput: the caller
/// multiplies. `along` holds the media of `segment.ray`.
fn equiangular_direct(
    world: &World,
    segment: &EquiangularSegment,
    along: &Along,
    sampler: &mut Sampler,
    c: &mut Counters,
) -> Rgb {
    let ray = &segment.ray;
    let mut sum = Rgb::ZERO;
    for light in &world.lights {
        let Some((point, normal)) = light_point(light, sampler) else {
            continue;
        };
        let u = sampler.next_1d();
        let Some((t, pdf_e)) = segment.toward(light).and_then(|s| s.sample(point, u)) else {
            continue;
        };
        let Some(medium) = along.medium_at(t) else {
            continue;
        };
        let m = world.media.get(medium);
        if m.sigma_s.max_element() <= 0.0 {
            continue;
        }
        let x = ray.at(t);
        let (incident, pdf_light) = match (light, normal) {
            (Light::Area(a), Some(n)) => {
                let d = point - x;
                let dist2 = d.length_squared();
                let cos_l = -(d / dist2.sqrt()).dot(n);
                if !(cos_l > 0.0 && dist2 > 0.0) {
                    continue;
                }
                // Uniform area sampling seen from x: pdf_light = d^2 / (cos_l A).
                let pdf_light = dist2 / (cos_l * a.area());
                (a.emission / pdf_light, pdf_light)
            }
            _ => match light.sample_li(x, (0.5, 0.5)) {
                Some(ls) => (ls.weight, 0.0),
                None => continue,
            },
        };
        let wi = (point - x).normalize_or_zero();
        let f = m.phase.eval(ray.dir, wi);
        if !(f > 0.0) || incident.max_element() <= 0.0 {
            continue;
        }
        c.rays += 1;
        if !world.unoccluded(x, point, normal) {
            continue;
        }
        let pdf_d = along.free_flight_pdf(t);
        let w = single_scatter_weight(2, pdf_d, pdf_e, pdf_light, f);
        let tr = along.transmittance_to(t) * world.transmittance(x, point);
        sum += tr * m.sigma_s_at(x) * incident * (f * w / pdf_e);
    }
    sum
}

/// The MIS weight of the environment's light seen by a ray that escaped after `previous`
/// sampled it, against the environment's light samples from the same point (weighted the
/// other way in [`direct_in_medium`] and `direct_light`).
fn escape_weight(world: &World, ray: &Ray, previous: Previous) -> f32 {
    let Previous::Sampled { pdf, medium, .. } = previous else {
        return 1.0;
    };
    let pdf_light = world.environment_pdf(ray);
    match medium {
        // No equiangular strategy toward the environment.
        Some(v) => single_scatter_weight(1, v.pdf_distance, 0.0, pdf_light, pdf),
        None => power_heuristic(pdf, pdf_light),
    }
}

/// One path-traced radiance sample along the camera ray `ray` (unit direction).
pub fn path_radiance(
    world: &World,
    mut ray: Ray,
    max_depth: u32,
    sampler: &mut Sampler,
    c: &mut Counters,
) -> Rgb {
    let mut radiance = Rgb::ZERO;
    let mut beta = Rgb::ONE;
    let mut depth = 0u32;
    let mut previous = Previous::Delta;
    loop {
        c.rays += 1;
        let hit = world.intersect(&ray, f32::INFINITY);
        // A ray that escapes ends on the environment's disc, where its light comes from.
        let escape = hit.is_none().then(|| world.escape(&ray)).flatten();
        let tmax = hit.map_or(escape.map_or(f32::INFINITY, |e| e.0), |h| h.t);
        let segment = world
            .media
            .scattering_range(&ray, tmax)
            .map(|(ta, tb)| EquiangularSegment { ray, ta, tb });
        // The segment's media, found once for the equiangular samples of every light and for
        // the distance-sampled vertex's pdf.
        let along = segment.as_ref().map(|s| world.media.along(&s.ray));
        if let (Some(seg), Some(along)) = (&segment, &along) {
            if depth < max_depth {
                radiance += beta * equiangular_direct(world, seg, along, sampler, c);
            }
        }
        match world.media.sample_free_flight(&ray, 0.0, tmax, sampler) {
            FreeFlight::Scatter { t, medium, weight } => {
                beta *= weight;
                depth += 1;
                if depth > max_depth {
                    break;
                }
                let p = ray.at(t);
                let phase = world.media.get(medium).phase;
                let vertex = MediumVertex {
                    segment: segment.unwrap_or(EquiangularSegment { ray, ta: t, tb: t }),
                    t,
                    pdf_distance: along.as_ref().map_or_else(
                        || world.media.free_flight_pdf(&ray, t),
                        |a| a.free_flight_pdf(t),
                    ),
                };
                radiance += beta * direct_in_medium(world, &vertex, ray.dir, &phase, sampler, c);
                let s = phase.sample(ray.dir, sampler.next_2d());
                previous = Previous::Sampled {
                    point: p,
                    pdf: s.pdf,
                    medium: Some(vertex),
                };
                ray = Ray::new(p, s.dir);
            }
            FreeFlight::Pass { weight } => {
                beta *= weight;
                let Some(h) = hit else {
                    if let Some((_, le)) = escape {
                        radiance += beta * le * escape_weight(world, &ray, previous);
                    }
                    break;
                };
                let emission = world.emission[h.shape as usize];
                if emission.max_element() > 0.0 && ray.dir.dot(h.ng) < 0.0 {
                    let w = match (previous, world.light_of_shape[h.shape as usize]) {
                        (Previous::Sampled { point, pdf, medium }, Some(l)) => {
                            let pdf_light = world.lights[l as usize].pdf_li(point, h.p, h.ng);
                            match medium {
                                Some(v) => single_scatter_weight(
                                    1,
                                    v.pdf_distance,
                                    v.segment.pdf(h.p, v.t),
                                    pdf_light,
                                    pdf,
                                ),
                                None => power_heuristic(pdf, pdf_light),
                            }
                        }
                        _ => 1.0,
                    };
                    radiance += beta * emission * w;
                }
                depth += 1;
                if depth > max_depth {
                    break;
                }
                let bsdf = world.bsdf(&h);
                let wo = -ray.dir;
                if !bsdf.is_specular() && !matches!(bsdf, Bsdf::Black) {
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
                beta *= s.weight;
                previous = if s.specular {
                    Previous::Delta
                } else {
                    Previous::Sampled {
                        point: h.p,
                        pdf: s.pdf,
                        medium: None,
                    }
                };
                ray = Ray::new(world.offset(h.p, h.ng, s.wi), s.wi);
            }
        }
        if depth >= 3 {
            let q = beta.max_element().min(0.95);
            if !(q > 0.0) || sampler.next_1d() >= q {
                break;
            }
            beta /= q;
        }
    }
    radiance
}
