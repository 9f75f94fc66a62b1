//! Lights: point, spot (smooth falloff), emissive shapes (area lights) and distant lights
//! (directional and sun).
//!
//! Units: point and spot `intensity` in W/sr; area `emission` is radiance (W/m^2/sr), emitted
//! one-sided along the triangle normal `(b - a) x (c - a)`; a distant light's `irradiance` in
//! W/m^2 on a surface facing it.
//!
//! A distant light reaches the scene through a disc (pbrt-v4's way): perpendicular to the
//! light's axis, tangent (on the light's side) to the sphere about the world's bounds (the
//! shapes, lights, media boxes and the camera), with a radius `R` that covers that sphere and,
//! for a medium filling all space, the camera's view as far as it sees into it
//! ([`DistantLight::fit`]). Light leaves the disc toward the scene, so every estimator sees
//! the same light: photons are emitted from the disc with exactly its power `E pi R^2`, and
//! next-event estimation at `p` follows the sampled direction back to the disc's plane (the
//! transmittance counted from there) and finds light only if it meets the disc. A medium
//! filling all space is thus lit from the disc's plane on, not from infinity (from where no
//! light would arrive): what the camera sees of it on the light's side of the plane, or
//! beyond the view depth, is unlit.

pub mod envmap;

use std::f32::consts::PI;
use std::sync::Arc;

use crate::geometry::TriMesh;
use crate::math::{cos, sin, sin_cos, Aabb, Frame, Ray, Rgb, Vec3};
use crate::sampler::Sampler;
use crate::scene::LightDesc;

/// An emissive shape: its triangles with an area cdf for uniform area sampling.
#[derive(Clone, Debug)]
pub struct AreaLight {
    pub shape: u32,
    pub emission: Rgb,
    pub triangles: Vec<[Vec3; 3]>,
    /// Inclusive prefix sums of triangle areas; the last entry is the total area.
    cdf: Vec<f32>,
}

#[derive(Clone, Debug)]
pub enum Light {
    Point {
        position: Vec3,
        intensity: Rgb,
    },
    Spot {
        position: Vec3,
        axis: Vec3,
        intensity: Rgb,
        cos_cone: f32,
        cos_start: f32,
    },
    Area(AreaLight),
    Distant(DistantLight),
    Environment(EnvironmentLight),
}

/// Where the ray from `p` against the travel direction `w` meets the disc of centre `o`,
/// normal `axis` (pointing the way light travels) and `radius`: the distance and the point;
/// `None` when it misses the disc or `p` is not past its plane.
fn back_to_disc(p: Vec3, w: Vec3, o: Vec3, axis: Vec3, radius: f32) -> Option<(f32, Vec3)> {
    let along = (p - o).dot(axis);
    let cos = w.dot(axis);
    if !(along > 0.0 && cos > 0.0) {
        return None;
    }
    let t = along / cos;
    let q = p - w * t;
    ((q - o).length_squared() <= radius * radius).then_some((t, q))
}

/// The sphere about `world` that light at infinity enters through: its centre and radius, a
/// hair beyond the box's half-diagonal (no shape touches a disc tangent to it).
fn entry_sphere(world: &Aabb) -> (glam::DVec3, f64) {
    let (lo, hi) = (world.min.as_dvec3(), world.max.as_dvec3());
    (
        0.5 * (lo + hi),
        (0.5 * (hi - lo).length() * (1.0 + 1e-4)).max(1e-6),
    )
}

/// The eight corners of `b` (none for an empty box).
fn corners(b: &Aabb) -> impl Iterator<Item = glam::DVec3> + '_ {
    let n = if b.min.cmple(b.max).all() { 8 } else { 0 };
    (0..n).map(move |c| {
        glam::DVec3::new(
            if c & 1 == 0 { b.min.x } else { b.max.x } as f64,
            if c & 2 == 0 { b.min.y } else { b.max.y } as f64,
            if c & 4 == 0 { b.min.z } else { b.max.z } as f64,
        )
    })
}

/// A uniform point of the disc of centre `o`, normal `axis` and `radius`, from `u`.
fn disc_point(o: Vec3, axis: Vec3, radius: f32, u: (f32, f32)) -> Vec3 {
    let r = radius * u.0.sqrt();
    let (sin_phi, cos_phi) = sin_cos(2.0 * PI * u.1);
    o + Frame::from_normal(axis).to_world(Vec3::new(r * cos_phi, r * sin_phi, 0.0))
}

/// An environment: uniform (`type = "constant"`, `radiance` from every direction) or an
/// environment map (`type = "envmap"`, [`envmap::EnvMap`]),
/// entering the scene through the disc perpendicular to each direction (module doc), tangent
/// to the sphere about the world's bounds and as wide as the sphere about them that holds the
/// camera's reach, so that a ray that escapes ends there, on the environment.
#[derive(Clone, Debug)]
pub struct EnvironmentLight {
    pub radiance: Rgb,
    pub map: Option<Arc<envmap::EnvMap>>,
    centre: Vec3,
    /// The distance of every direction's disc from `centre`.
    plane: f32,
    radius: f32,
}

impl EnvironmentLight {
    pub fn new(radiance: Rgb, map: Option<Arc<envmap::EnvMap>>) -> EnvironmentLight {
        EnvironmentLight {
            radiance,
            map,
            centre: Vec3::ZERO,
            plane: 1.0,
            radius: 1.0,
        }
    }

    /// Discs tangent to the sphere about `world`, wide enough for the sphere about it that
    /// holds `reach` too.
    pub fn fit(&mut self, world: &Aabb, reach: &Aabb) {
        let (centre, plane) = entry_sphere(world);
        let radius = corners(reach)
            .map(|c| (c - centre).length() * (1.0 + 1e-4))
            .fold(plane, f64::max);
        self.centre = centre.as_vec3();
        self.plane = plane as f32;
        self.radius = radius as f32;
    }

    /// The radiance arriving along `-w` (from direction `w`).
    #[inline]
    pub fn le(&self, w: Vec3) -> Rgb {
        match &self.map {
            Some(m) => m.le(w),
            None => self.radiance,
        }
    }

    /// A direction light arrives from and its solid-angle pdf: the map's distribution, or
    /// uniform over the sphere.
    fn sample_direction(&self, u: (f32, f32)) -> Option<(Vec3, f32)> {
        match &self.map {
            Some(m) => m.sample(u),
            None => Some((uniform_sphere(u), 1.0 / (4.0 * PI))),
        }
    }

    /// Where a ray from `p` along `w` reaches the environment: the distance to the disc of
    /// light arriving from `w`, `None` when it misses that disc.
    pub fn escape(&self, p: Vec3, w: Vec3) -> Option<f32> {
        back_to_disc(p, -w, self.centre + w * self.plane, -w, self.radius).map(|(t, _)| t)
    }

    /// The solid-angle pdf with which [`Light::sample_li`] draws `w` from `p` (where the
    /// disc is reached).
    pub fn pdf(&self, p: Vec3, w: Vec3) -> f32 {
        if self.escape(p, w).is_none() {
            return 0.0;
        }
        match &self.map {
            Some(m) => m.pdf(w),
            None => 1.0 / (4.0 * PI),
        }
    }

    /// Total power through the discs: `pi R^2 integral L dw` (`4 pi^2 R^2 L` when uniform).
    pub fn power(&self) -> Rgb {
        let integral = match &self.map {
            Some(m) => m.integral(),
            None => self.radiance * (4.0 * PI),
        };
        integral * (PI * self.radius * self.radius)
    }
}

/// A light at infinity: directional (`one_minus_cos = 0`, a delta in direction) or a sun of
/// uniform radiance over a cone of directions, entering the scene through a disc (module doc).
#[derive(Clone, Copy, Debug)]
pub struct DistantLight {
    /// The unit direction light travels along (the cone's axis).
    pub dir: Vec3,
    /// Irradiance on a surface facing the light: `E = L pi sin^2 theta` for the cone.
    pub irradiance: Rgb,
    /// `1 - cos theta` of the cone's half-angle, from f64 (a sun's is ~1e-5).
    one_minus_cos: f32,
    /// The cone's radiance `L = E / (pi sin^2 theta)` (0 for a delta).
    radiance: Rgb,
    /// The disc's centre (on the light's side of the world's bounding sphere) and radius.
    disc_centre: Vec3,
    radius: f32,
}

impl DistantLight {
    /// A distant light along the unit `dir` with half-angle `angle_deg`, through the unit
    /// sphere until [`DistantLight::fit`] places it.
    pub fn new(dir: Vec3, irradiance: Rgb, angle_deg: f32) -> DistantLight {
        let theta = f64::from(angle_deg).to_radians();
        let sin = crate::math::sin(theta);
        let one_minus_cos = if angle_deg > 0.0 {
            // 2 sin^2(theta / 2): no cancellation for small cones.
            let h = crate::math::sin(theta / 2.0);
            (2.0 * h * h) as f32
        } else {
            0.0
        };
        let radiance = if one_minus_cos > 0.0 {
            irradiance / (PI * (sin * sin) as f32)
        } else {
            Rgb::ZERO
        };
        DistantLight {
            dir,
            irradiance,
            one_minus_cos,
            radiance,
            disc_centre: -dir,
            radius: 1.0,
        }
    }

    /// Enters through the disc tangent to the sphere about `world` (the world's bounds: no
    /// shape reaches the disc's plane) on the light's side, wide enough to cover that sphere
    /// and every corner of `reach` (where the camera sees into a medium filling all space).
    pub fn fit(&mut self, world: &Aabb, reach: &Aabb) {
        let (centre, sphere) = entry_sphere(world);
        let axis = self.dir.as_dvec3();
        let radius = corners(reach)
            .map(|c| c - centre)
            .map(|c| (c - axis * c.dot(axis)).length() * (1.0 + 1e-4))
            .fold(sphere, f64::max);
        self.disc_centre = (centre - axis * sphere).as_vec3();
        self.radius = radius as f32;
    }

    fn disc_centre(&self) -> Vec3 {
        self.disc_centre
    }

    /// A direction of travel drawn from the cone (uniform in solid angle) and its weight
    /// `L / pdf` per unit projected area (for a delta: the irradiance).
    fn sample_direction(&self, u: (f32, f32)) -> (Vec3, Rgb) {
        if self.one_minus_cos == 0.0 {
            return (self.dir, self.irradiance);
        }
        let omc = u.0 * self.one_minus_cos;
        let cos = 1.0 - omc;
        let sin = (omc * (2.0 - omc)).max(0.0).sqrt();
        let (sin_phi, cos_phi) = sin_cos(2.0 * PI * u.1);
        let w = Frame::from_normal(self.dir)
            .to_world(Vec3::new(sin * cos_phi, sin * sin_phi, cos))
            .normalize();
        (w, self.radiance * (2.0 * PI * self.one_minus_cos))
    }

    /// Where the ray from `p` against the travel direction `w` meets the disc: the distance
    /// and the point; `None` when it misses the disc (or `p` is behind it).
    fn back_to_disc(&self, p: Vec3, w: Vec3) -> Option<(f32, Vec3)> {
        back_to_disc(p, w, self.disc_centre(), self.dir, self.radius)
    }

    /// Total power through the disc: `E pi R^2`.
    pub fn power(&self) -> Rgb {
        self.irradiance * (PI * self.radius * self.radius)
    }

    /// Whether the light is a single direction (no cone).
    pub fn is_directional(&self) -> bool {
        self.one_minus_cos == 0.0
    }
}

/// A light sample seen from a reference point.
#[derive(Clone, Copy, Debug)]
pub struct LightSample {
    /// Unit direction from the reference point towards the light.
    pub wi: Vec3,
    /// Distance to the sampled point.
    pub dist: f32,
    /// The sampled light point (for shadow rays).
    pub point: Vec3,
    /// The surface normal at `point` for lights with a surface (area lights), so a shadow
    /// ray can stop just off it ([`crate::world::World::unoccluded`]); `None` for point and
    /// spot lights.
    pub normal: Option<Vec3>,
    /// Incident radiance divided by the solid-angle pdf (for delta lights: `I / d^2`).
    pub weight: Rgb,
    /// Solid-angle pdf of the sample (0 for delta lights: no MIS).
    pub pdf: f32,
}

/// An emitted photon: a ray and the power it carries (before the 1/paths scaling).
#[derive(Clone, Copy, Debug)]
pub struct Emission {
    pub ray: Ray,
    pub power: Rgb,
}

/// Smooth spot falloff: 1 inside `cos_start`, 0 outside `cos_cone`, smoothstep between.
pub fn spot_falloff(cos: f32, cos_cone: f32, cos_start: f32) -> f32 {
    if cos >= cos_start {
        return 1.0;
    }
    if cos <= cos_cone {
        return 0.0;
    }
    let x = ((cos - cos_cone) / (cos_start - cos_cone)).clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Light from a point source of `intensity` at `position`, seen from `p`: `I / d^2` along
/// the unit direction to the light; `None` when `p` is the light's position.
fn delta_light_sample(p: Vec3, position: Vec3, intensity: Rgb) -> Option<LightSample> {
    let d = position - p;
    let dist2 = d.length_squared();
    if !(dist2 > 0.0) {
        return None;
    }
    let dist = dist2.sqrt();
    Some(LightSample {
        wi: d / dist,
        dist,
        point: position,
        normal: None,
        weight: intensity / dist2,
        pdf: 0.0,
    })
}

fn uniform_sphere(u: (f32, f32)) -> Vec3 {
    let z = 1.0 - 2.0 * u.0;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let phi = 2.0 * PI * u.1;
    Vec3::new(r * cos(phi), r * sin(phi), z)
}

impl AreaLight {
    pub fn new(shape: u32, mesh: &TriMesh, emission: Rgb) -> Option<AreaLight> {
        let mut triangles = Vec::new();
        let mut cdf = Vec::new();
        let mut total = 0.0f64;
        for i in 0..mesh.indices.len() {
            let a = mesh.triangle_area(i);
            if a > 0.0 && a.is_finite() {
                total += a as f64;
                triangles.push(mesh.triangle(i));
                cdf.push(total as f32);
            }
        }
        (total > 0.0).then_some(AreaLight {
            shape,
            emission,
            triangles,
            cdf,
        })
    }

    pub fn area(&self) -> f32 {
        *self.cdf.last().unwrap_or(&0.0)
    }

    /// A uniformly distributed point on the shape and its unit normal. `u.0` picks the
    /// triangle by area and, rescaled to its share of the area, places the point with `u.1`:
    /// two numbers, so a stratified pair stays stratified over the whole shape.
    pub fn sample_point(&self, u: (f32, f32)) -> (Vec3, Vec3) {
        let target = u.0 * self.area();
        let i = self
            .cdf
            .partition_point(|&c| c <= target)
            .min(self.triangles.len() - 1);
        let before = if i == 0 { 0.0 } else { self.cdf[i - 1] };
        let share = self.cdf[i] - before;
        let u0 = if share > 0.0 {
            ((target - before) / share).clamp(0.0, 1.0)
        } else {
            0.5
        };
        let [a, b, c] = self.triangles[i];
        // Uniform triangle sampling (square-root parametrisation).
        let s = u0.sqrt();
        let (b0, b1) = (1.0 - s, u.1 * s);
        let p = a * b0 + b * b1 + c * (1.0 - b0 - b1);
        let n = (b - a).cross(c - a).normalize();
        (p, n)
    }
}

/// The closest point to `p` of the triangle `[a, b, c]` (Ericson, "Real-Time Collision
/// Detection", 5.1.5: the Voronoi region of `p` among the vertices, edges and face).
fn closest_on_triangle(p: Vec3, [a, b, c]: [Vec3; 3]) -> Vec3 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = va + vb + vc;
    if !(denom > 0.0) {
        // A degenerate triangle (kept only with a positive area, so this is rounding).
        return a;
    }
    a + ab * (vb / denom) + ac * (vc / denom)
}

impl Light {
    /// The distance from `p` to the light: to its position, or to the nearest point of its
    /// shape.
    pub fn distance(&self, p: Vec3) -> f32 {
        match self {
            Light::Point { position, .. } | Light::Spot { position, .. } => {
                (p - *position).length()
            }
            Light::Area(a) => a
                .triangles
                .iter()
                .map(|&t| (p - closest_on_triangle(p, t)).length())
                .fold(f32::INFINITY, f32::min),
            Light::Distant(_) | Light::Environment(_) => f32::INFINITY,
        }
    }

    pub fn from_desc(desc: &LightDesc) -> Light {
        match *desc {
            LightDesc::Point {
                position,
                intensity,
            } => Light::Point {
                position,
                intensity,
            },
            LightDesc::Spot {
                position,
                to,
                intensity,
                cone_deg,
                falloff_start_deg,
            } => Light::Spot {
                position,
                axis: (to - position).normalize(),
                intensity,
                cos_cone: cos(cone_deg.to_radians()),
                cos_start: cos(falloff_start_deg.min(cone_deg).to_radians()),
            },
            LightDesc::Distant {
                direction,
                irradiance,
                angle_deg,
            } => Light::Distant(DistantLight::new(direction, irradiance, angle_deg)),
            LightDesc::Environment { radiance } => {
                Light::Environment(EnvironmentLight::new(radiance, None))
            }
            LightDesc::EnvironmentMap { ref map } => {
                Light::Environment(EnvironmentLight::new(Rgb::ZERO, Some(map.clone())))
            }
        }
    }

    /// Whether no BSDF or phase sample can hit the light (no MIS against light sampling):
    /// point and spot lights, and distant lights, whose cone camera and scattered rays do not
    /// see (their light arrives by next-event estimation and photons only).
    pub fn is_delta(&self) -> bool {
        !matches!(self, Light::Area(_) | Light::Environment(_))
    }

    /// Total emitted power (W): `4 pi I` for a point light; for a spot,
    /// `2 pi I [(1 - cos_start) + (cos_start - cos_cone) / 2]` (the smoothstep integrates to
    /// one half over its range of cosines); `pi Le A` for a one-sided Lambertian emitter.
    pub fn power(&self) -> Rgb {
        match self {
            Light::Point { intensity, .. } => *intensity * (4.0 * PI),
            Light::Spot {
                intensity,
                cos_cone,
                cos_start,
                ..
            } => *intensity * (2.0 * PI * ((1.0 - cos_start) + 0.5 * (cos_start - cos_cone))),
            Light::Area(a) => a.emission * (PI * a.area()),
            Light::Distant(d) => d.power(),
            Light::Environment(e) => e.power(),
        }
    }

    /// Samples incident light at `p` (next-event estimation) from the pair `u`.
    pub fn sample_li(&self, p: Vec3, u: (f32, f32)) -> Option<LightSample> {
        match self {
            Light::Point {
                position,
                intensity,
            } => delta_light_sample(p, *position, *intensity),
            Light::Spot {
                position,
                axis,
                intensity,
                cos_cone,
                cos_start,
            } => {
                let s = delta_light_sample(p, *position, *intensity)?;
                let f = spot_falloff((-s.wi).dot(*axis), *cos_cone, *cos_start);
                (f > 0.0).then(|| LightSample {
                    weight: s.weight * f,
                    ..s
                })
            }
            Light::Area(a) => {
                let (q, n) = a.sample_point(u);
                let d = q - p;
                let dist2 = d.length_squared();
                if !(dist2 > 0.0) {
                    return None;
                }
                let dist = dist2.sqrt();
                let wi = d / dist;
                let cos_l = -wi.dot(n);
                if cos_l <= 0.0 {
                    return None;
                }
                let pdf = dist2 / (cos_l * a.area());
                if !(pdf.is_finite() && pdf > 0.0) {
                    return None;
                }
                Some(LightSample {
                    wi,
                    dist,
                    point: q,
                    normal: Some(n),
                    weight: a.emission / pdf,
                    pdf,
                })
            }
            Light::Distant(d) => {
                let (w, weight) = d.sample_direction(u);
                let (dist, point) = d.back_to_disc(p, w)?;
                Some(LightSample {
                    wi: -w,
                    dist,
                    point,
                    normal: None,
                    weight,
                    pdf: 0.0,
                })
            }
            Light::Environment(e) => {
                let (wi, pdf) = e.sample_direction(u)?;
                let dist = e.escape(p, wi)?;
                Some(LightSample {
                    wi,
                    dist,
                    point: p + wi * dist,
                    normal: None,
                    weight: e.le(wi) / pdf,
                    pdf,
                })
            }
        }
    }

    /// Solid-angle pdf with which [`sample_li`](Self::sample_li) would pick the light point
    /// `q` (normal `n`) seen from `p`; 0 for delta lights.
    pub fn pdf_li(&self, p: Vec3, q: Vec3, n: Vec3) -> f32 {
        match self {
            Light::Area(a) => {
                let d = q - p;
                let dist2 = d.length_squared();
                let cos_l = (-d.normalize_or_zero()).dot(n);
                if cos_l <= 0.0 {
                    return 0.0;
                }
                dist2 / (cos_l * a.area())
            }
            _ => 0.0,
        }
    }

    /// Emits a photon: origin and direction sampled in proportion to emitted power, with
    /// `power = Le cos / (pdf_pos pdf_dir)` so that its expectation is [`power`](Self::power).
    pub fn sample_emission(&self, sampler: &mut Sampler) -> Option<Emission> {
        match self {
            Light::Point {
                position,
                intensity,
            } => {
                let dir = uniform_sphere(sampler.next_2d());
                Some(Emission {
                    ray: Ray::new(*position, dir),
                    power: *intensity * (4.0 * PI),
                })
            }
            Light::Spot {
                position,
                axis,
                intensity,
                cos_cone,
                cos_start,
            } => {
                // Uniform in the cone's solid angle, weighted by the falloff.
                let (u1, u2) = sampler.next_2d();
                let cos = 1.0 - u1 * (1.0 - cos_cone);
                let sin = (1.0 - cos * cos).max(0.0).sqrt();
                let (sin_phi, cos_phi) = sin_cos(2.0 * PI * u2);
                let local = Vec3::new(sin * cos_phi, sin * sin_phi, cos);
                let dir = Frame::from_normal(*axis).to_world(local).normalize();
                let solid_angle = 2.0 * PI * (1.0 - cos_cone);
                let f = spot_falloff(cos, *cos_cone, *cos_start);
                Some(Emission {
                    ray: Ray::new(*position, dir),
                    power: *intensity * (f * solid_angle),
                })
            }
            Light::Area(a) => {
                let (p, n) = a.sample_point(sampler.next_2d());
                // Cosine-weighted direction: Le cos / (1/A * cos/pi) = pi A Le.
                let (u1, u2) = sampler.next_2d();
                let r = u1.sqrt();
                let phi = 2.0 * PI * u2;
                let local = Vec3::new(r * cos(phi), r * sin(phi), (1.0 - u1).max(0.0).sqrt());
                let dir = Frame::from_normal(n).to_world(local).normalize();
                Some(Emission {
                    ray: Ray::new(p, dir),
                    power: a.emission * (PI * a.area()),
                })
            }
            Light::Distant(d) => {
                // A uniform point of the disc, then a direction of the cone: power
                // L cos / (pdf_area pdf_dir), whose mean is E pi R^2 (cos = 1 for a delta).
                let origin = disc_point(d.disc_centre(), d.dir, d.radius, sampler.next_2d());
                let (w, weight) = if d.is_directional() {
                    (d.dir, d.irradiance)
                } else {
                    let (w, weight) = d.sample_direction(sampler.next_2d());
                    (w, weight * w.dot(d.dir))
                };
                Some(Emission {
                    ray: Ray::new(origin, w),
                    power: weight * (PI * d.radius * d.radius),
                })
            }
            Light::Environment(e) => {
                // A direction the light comes from, then a point of its disc: power
                // L(w) / (pdf_dir pdf_area) = L(w) pi R^2 / pdf_dir.
                let (w, pdf) = e.sample_direction(sampler.next_2d())?;
                let origin = disc_point(e.centre + w * e.plane, -w, e.radius, sampler.next_2d());
                Some(Emission {
                    ray: Ray::new(origin, -w),
                    power: e.le(w) * (PI * e.radius * e.radius / pdf),
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn distance_to_an_area_light_is_to_its_nearest_point() {
        // A unit square at y = 2 made of two triangles.
        let (a, b, c, d) = (
            Vec3::new(0.0, 2.0, 0.0),
            Vec3::new(1.0, 2.0, 0.0),
            Vec3::new(1.0, 2.0, 1.0),
            Vec3::new(0.0, 2.0, 1.0),
        );
        let l = Light::Area(AreaLight {
            shape: 0,
            emission: Rgb::ONE,
            triangles: vec![[a, b, c], [a, c, d]],
            cdf: vec![0.5, 1.0],
        });
        let close = |p: Vec3, want: f32| {
            let got = l.distance(p);
            assert!((got - want).abs() < 1e-6, "{p}: {got} against {want}");
        };
        close(Vec3::new(0.5, 1.5, 0.5), 0.5); // under the face
        close(Vec3::new(0.3, 2.0, 0.6), 0.0); // on it
        close(Vec3::new(2.0, 2.0, 0.5), 1.0); // beside an edge
        close(Vec3::new(-3.0, 2.0, -4.0), 5.0); // beyond a corner
        close(Vec3::new(1.5, 2.5, 1.5), (0.75f32).sqrt()); // above and beyond a corner
        let point = Light::Point {
            position: Vec3::ZERO,
            intensity: Rgb::ONE,
        };
        assert_eq!(point.distance(Vec3::new(3.0, 4.0, 0.0)), 5.0);
    }

    use super::*;
    use crate::rng::{Domain, Rng};
    use crate::scene::Geometry;

    #[test]
    fn spot_power_matches_integrated_intensity() {
        let l = Light::from_desc(&LightDesc::Spot {
            position: Vec3::ZERO,
            to: Vec3::Z,
            intensity: Rgb::ONE,
            cone_deg: 30.0,
            falloff_start_deg: 20.0,
        });
        // Integrate I(theta) over the sphere numerically.
        let (cos_cone, cos_start) = (cos(30f32.to_radians()), cos(20f32.to_radians()));
        let n = 100_000;
        let mut sum = 0.0f64;
        for i in 0..n {
            let c = -1.0 + 2.0 * (i as f64 + 0.5) / n as f64;
            sum += spot_falloff(c as f32, cos_cone, cos_start) as f64
                * 2.0
                * std::f64::consts::PI
                * 2.0
                / n as f64;
        }
        assert!((l.power().x as f64 / sum - 1.0).abs() < 1e-3);
        // Emission sampling averages to the same power.
        let mut rng = Sampler::independent(Rng::new(0, Domain::Test, 0));
        let m = 200_000;
        let mean: f64 = (0..m)
            .map(|_| l.sample_emission(&mut rng).unwrap().power.x as f64)
            .sum::<f64>()
            / m as f64;
        assert!((mean / sum - 1.0).abs() < 5e-3, "{mean} vs {sum}");
    }

    #[test]
    fn area_light_sampling_estimates_irradiance_of_a_disc_like_quad() {
        // A unit square emitter facing down at height h over the origin: irradiance at the
        // origin by numerical integration over the square vs the light-sampling estimator.
        let h = 0.5f32;
        let quad = TriMesh::from_geometry(&Geometry::Quad {
            origin: Vec3::new(-0.5, h, -0.5),
            edge_u: Vec3::X,
            edge_v: Vec3::Z,
        });
        let a = AreaLight::new(0, &quad, Rgb::ONE).unwrap();
        assert!((a.area() - 1.0).abs() < 1e-6);
        let l = Light::Area(a);
        let mut rng = Rng::new(0, Domain::Test, 1);
        let m = 200_000;
        let mut est = 0.0f64;
        for _ in 0..m {
            if let Some(s) = l.sample_li(Vec3::ZERO, rng.next_2d()) {
                est += (s.weight.x * s.wi.y) as f64;
            }
        }
        est /= m as f64;
        let k = 400;
        let mut exact = 0.0f64;
        for i in 0..k {
            for j in 0..k {
                let x = -0.5 + (i as f64 + 0.5) / k as f64;
                let z = -0.5 + (j as f64 + 0.5) / k as f64;
                let d2 = x * x + z * z + (h as f64).powi(2);
                exact += (h as f64 / d2.sqrt()).powi(2) / d2 / (k * k) as f64;
            }
        }
        assert!((est / exact - 1.0).abs() < 5e-3, "{est} vs {exact}");
    }

    /// A distant light's photons carry its power `E pi R^2` on average and leave its disc
    /// within its cone; next-event estimation meets the disc where a photon along the same
    /// direction would have left it, and only inside the disc.
    #[test]
    fn distant_light_emission_and_light_samples_agree() {
        let world = Aabb::new(Vec3::new(-2.0, 0.0, -1.0), Vec3::new(2.0, 1.0, 3.0));
        let reach = Aabb::new(Vec3::new(-6.0, -1.0, -1.0), Vec3::new(6.0, 1.0, 9.0));
        let dir = Vec3::new(0.2, -1.0, 0.3).normalize();
        for angle in [0.0f32, 3.0] {
            let mut d = DistantLight::new(dir, Rgb::new(1.0, 2.0, 3.0), angle);
            d.fit(&world, &reach);
            let light = Light::Distant(d);
            let cos_cone = cos(angle.to_radians()) - 1e-6;
            let mut s = Sampler::independent(Rng::new(5, Domain::Test, angle as u64));
            let n = 200_000;
            let mut sum = glam::DVec3::ZERO;
            for _ in 0..n {
                let e = light.sample_emission(&mut s).unwrap();
                sum += e.power.as_dvec3() / n as f64;
                assert!(e.ray.dir.dot(dir) >= cos_cone);
                // The photon starts on the disc: its light sample from a point further on
                // leads back to the photon's origin.
                let p = e.ray.at(5.0);
                let back = d.back_to_disc(p, e.ray.dir).expect("on the disc");
                assert!((back.1 - e.ray.origin).length() < 1e-4 * d.radius);
                assert!((back.0 - 5.0).abs() < 1e-4 * d.radius);
            }
            let power = light.power().as_dvec3();
            let tolerance = if angle == 0.0 { 1e-9 } else { 1e-5 };
            assert!(
                ((sum - power) / power).abs().max_element() < tolerance,
                "{sum} vs {power}"
            );
            // Every point of the world's box is lit; a point beside the disc is not.
            let ls = light
                .sample_li(Vec3::new(1.9, 0.1, 2.9), (0.3, 0.7))
                .unwrap();
            assert!(ls.pdf == 0.0 && ls.wi.dot(-dir) >= cos_cone);
            let far = d.disc_centre() + Frame::from_normal(dir).s * (1.01 * d.radius) + dir;
            assert!(light.sample_li(far, (0.5, 0.5)).is_none());
        }
    }
}
