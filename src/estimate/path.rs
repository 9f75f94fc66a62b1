//! The `path` estimator: unbiased volumetric path tracing, the reference for everything else.
//!
//! Solves the volume rendering equation
//! `L(x, w) = Tr(x, x_s) L_s(x_s, w) + integral_0^s Tr(x, x_t) sigma_s(x_t) L_i(x_t, w) dt`
//! by free-flight distance sampling (spectral MIS, see [`Media::sample_free_flight`]),
//! next-event estimation to every light with analytic transmittance, phase/BSDF sampling for
//! the continuation, multiple importance sampling (power heuristic) between light sampling and
//! phase/BSDF sampling for area lights, and Russian roulette after three events.
//!
//! Depth: every medium scattering and every surface interaction (specular ones included) is
//! one event; next-event estimation at the d-th event forms a path of d events, so it runs
//! while d <= max_depth, and emission seen after d events is counted for d <= max_depth.
//!
//! [`Media::sample_free_flight`]: crate::medium::Media::sample_free_flight

use crate::material::Transport;
use crate::math::{Ray, Rgb, Vec3};
use crate::medium::FreeFlight;
use crate::phase::HenyeyGreenstein;
use crate::rng::Rng;
use crate::world::World;

use super::surface::{direct_light, next_event, Mis, Scatter};
use super::Counters;

/// Power heuristic weight of strategy `a` against `b` (Veach 1997, eq. 9.13, beta = 2).
#[inline]
pub fn power_heuristic(a: f32, b: f32) -> f32 {
    let (a2, b2) = (a * a, b * b);
    if a2 + b2 > 0.0 && (a2 + b2).is_finite() {
        a2 / (a2 + b2)
    } else if a.is_infinite() {
        1.0
    } else {
        0.0
    }
}

/// Where the last direction was sampled, for MIS when the path then hits an emitter.
#[derive(Clone, Copy)]
enum Previous {
    /// The camera, or a specular bounce: emission is counted with weight 1.
    Delta,
    /// A phase or diffuse sample from `point` with solid-angle pdf `pdf`.
    Sampled { point: Vec3, pdf: f32 },
}

/// Next-event estimation from a point in a medium: [`next_event`] with the phase function as
/// the scattering value and as the MIS pdf (phase sampling draws exactly from it).
fn direct_in_medium(
    world: &World,
    p: Vec3,
    w_in: Vec3,
    phase: &HenyeyGreenstein,
    rng: &mut Rng,
    c: &mut Counters,
) -> Rgb {
    next_event(world, p, rng, c, |ls| {
        let f = phase.eval(w_in, ls.wi);
        (f > 0.0).then_some(Scatter {
            f: Rgb::splat(f),
            from: p,
            mis_pdf: Some(f),
        })
    })
}

/// One path-traced radiance sample along the camera ray `ray` (unit direction).
pub fn path_radiance(
    world: &World,
    mut ray: Ray,
    max_depth: u32,
    rng: &mut Rng,
    c: &mut Counters,
) -> Rgb {
    let mut radiance = Rgb::ZERO;
    let mut beta = Rgb::ONE;
    let mut depth = 0u32;
    let mut previous = Previous::Delta;
    loop {
        c.rays += 1;
        let hit = world.intersect(&ray, f32::INFINITY);
        let tmax = hit.map_or(f32::INFINITY, |h| h.t);
        match world.media.sample_free_flight(&ray, 0.0, tmax, rng) {
            FreeFlight::Scatter { t, medium, weight } => {
                beta *= weight;
                depth += 1;
                if depth > max_depth {
                    break;
                }
                let p = ray.at(t);
                let phase = world.media.get(medium).phase;
                radiance += beta * direct_in_medium(world, p, ray.dir, &phase, rng, c);
                let s = phase.sample(ray.dir, rng.next_2d());
                previous = Previous::Sampled {
                    point: p,
                    pdf: s.pdf,
                };
                ray = Ray::new(p, s.dir);
            }
            FreeFlight::Pass { weight } => {
                beta *= weight;
                let Some(h) = hit else { break };
                let emission = world.emission[h.shape as usize];
                if emission.max_element() > 0.0 && ray.dir.dot(h.ng) < 0.0 {
                    let w = match (previous, world.light_of_shape[h.shape as usize]) {
                        (Previous::Sampled { point, pdf }, Some(l)) => {
                            power_heuristic(pdf, world.lights[l as usize].pdf_li(point, h.p, h.ng))
                        }
                        _ => 1.0,
                    };
                    radiance += beta * emission * w;
                }
                depth += 1;
                if depth > max_depth {
                    break;
                }
                let bsdf = world.bsdfs[h.shape as usize];
                let wo = -ray.dir;
                if bsdf.is_diffuse() {
                    radiance += beta
                        * direct_light(
                            world,
                            h.p,
                            h.ng,
                            h.ns,
                            wo,
                            &bsdf,
                            Mis::WithBsdfSampling,
                            rng,
                            c,
                        );
                }
                let u = (rng.next_f32(), rng.next_f32(), rng.next_f32());
                let Some(s) = bsdf.sample(wo, h.ns, u, Transport::Radiance) else {
                    break;
                };
                beta *= s.weight;
                previous = if s.specular {
                    Previous::Delta
                } else {
                    Previous::Sampled {
                        point: h.p,
                        pdf: s.pdf,
                    }
                };
                ray = Ray::new(world.offset(h.p, h.ng, s.wi), s.wi);
            }
        }
        if depth >= 3 {
            let q = beta.max_element().min(0.95);
            if !(q > 0.0) || rng.next_f32() >= q {
                break;
            }
            beta /= q;
        }
    }
    radiance
}
