//! Final gathering (Jensen 1996, "Global Illumination using Photon Maps", the two-pass method):
//! at the first diffuse hit of a camera path the indirect light is not read from the surface
//! photon map there, whose low-frequency noise shows as blotches, but estimated by gather rays
//! that read the maps one bounce later, where that noise is averaged over the hemisphere.
//!
//! For a diffuse point `x` with reflectance `rho`, the reflected indirect radiance
//! `L_r(x, wo) = integral_H (rho / pi) L_i(x, wi) cos(theta_i) dwi` is estimated with `N`
//! cosine-distributed directions (pdf `cos / pi`) as `(1 / N) sum_j rho L_i(x, w_j)`, where
//! `L_i` is what the caller's `incident` returns: for the photon-map estimators, the medium's
//! in-scattered radiance along the gather ray by the camera ray's own volume estimate (beam or
//! conventional), with the transmittance, plus the light leaving the surface it lands on (see
//! [`crate::estimate::photon_path`] for what each part counts, and its depth rules).
//!
//! Cost control (measured on the smoky box, docs/results.md, "Smoky box with final
//! gathering"): a gather ray costs about what a camera ray costs, its volume estimate across
//! the smoke (~450 photon discs with the beam estimate) being most of it, so `N` gather rays
//! make a camera sample about `N` times dearer. The `N` rays of a hit are traced back to back
//! on the thread that renders the pixel, reusing its BBH hit buffer and k-NN buffer (no
//! allocation per gather ray), and their directions come from [`Sampler::split`], so the
//! `spp N` gather rays of a pixel are one stratified set. That alone does not lower the relMSE
//! at equal time; the irradiance cache ([`super::cache`], `integrator.irradiance_cache`) does,
//! by making one gather per record of a deterministic pre-pass and sharing it between the
//! pixels around it (0.40x the direct read's relMSE in 0.81x the time on the smoky box).

use crate::material::{Bsdf, Transport};
use crate::math::{Ray, Rgb, Vec3};
use crate::sampler::Sampler;
use crate::world::World;

/// The final gather at the diffuse point `p` (geometric normal `ng`, shading normal `ns`) seen
/// from `wo`: `(1 / n) sum_j rho L_i(p, w_j)` over `n` cosine-distributed `w_j`, with
/// `incident(ray, sampler)` giving `L_i` along the gather ray leaving `p` (its origin just off
/// the surface) and the gather ray's own sampler. Directions below the geometric surface (a
/// shading normal tilted past it) count as zero rather than leak light through it.
pub fn final_gather(
    world: &World,
    p: Vec3,
    ng: Vec3,
    ns: Vec3,
    wo: Vec3,
    bsdf: &Bsdf,
    n: u32,
    sampler: &mut Sampler,
    mut incident: impl FnMut(Ray, &mut Sampler) -> Rgb,
) -> Rgb {
    if n == 0 {
        return Rgb::ZERO;
    }
    let split = sampler.split(n);
    let mut sum = glam::DVec3::ZERO;
    for j in 0..n {
        let mut s = split.sampler(j);
        let (u0, u1) = s.next_2d();
        let Some(b) = bsdf.sample(wo, ns, (u0, u1, 0.0), Transport::Radiance) else {
            continue;
        };
        if b.specular || b.wi.dot(ng) * wo.dot(ng) <= 0.0 {
            continue;
        }
        let ray = Ray::new(world.offset(p, ng, b.wi), b.wi);
        let li = incident(ray, &mut s);
        sum += (b.weight * li).as_dvec3();
    }
    (sum / n as f64).as_vec3()
}
