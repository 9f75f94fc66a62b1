//! The renderable world: a validated [`Scene`] turned into what the estimators query —
//! Embree surfaces, per-shape materials and emission, lights, media and the camera.
//! Built once; read-only and shared by every thread afterwards.

use crate::camera::Camera;
use crate::embree::{Device, EmbreeError, SurfaceScene, TriangleMesh};
use crate::geometry::TriMesh;
use crate::light::{AreaLight, Light};
use crate::material::Bsdf;
use crate::math::{acos, atan2, Aabb, Ray, Rgb, Vec3};
use crate::medium::Media;
use crate::scene::{MaterialKind, Scene};

/// A ray's first surface hit, in world terms.
#[derive(Clone, Copy, Debug)]
pub struct SurfaceHit {
    pub t: f32,
    pub p: Vec3,
    /// Unit geometric normal, oriented as the triangle is wound (outwards for closed shapes).
    pub ng: Vec3,
    /// Unit shading normal on the same side as `ng` (the true normal for spheres).
    pub ns: Vec3,
    pub shape: u32,
    /// Texture coordinates: the mesh's interpolated, a quad's `(a, b)`, a sphere's
    /// longitude and colatitude as Mitsuba's (`u = phi / 2 pi` about +z from +x,
    /// `v = theta / pi` from +z); `[0, 0]` on surfaces without them.
    pub uv: [f32; 2],
}

impl SurfaceHit {
    /// True when `w` is on the same side of the surface by its shading normal as by its
    /// geometric one. A direction sampled about an interpolated normal can point into the
    /// surface it left; following it would leak light through (the usual guard: such
    /// samples end the path).
    pub fn sides_agree(&self, w: Vec3) -> bool {
        w.dot(self.ns) * w.dot(self.ng) > 0.0
    }
}

pub struct World {
    pub camera: Camera,
    pub media: Media,
    /// Point and spot lights, then one area light per emissive shape.
    pub lights: Vec<Light>,
    pub meshes: Vec<TriMesh>,
    /// Per shape (a textured material's with its mean colours: [`World::bsdf`] looks the
    /// texture up at a hit).
    pub bsdfs: Vec<Bsdf>,
    /// Per shape: its material when a colour of it is a texture.
    textured: Vec<Option<MaterialKind>>,
    /// Per shape: one-sided emitted radiance.
    pub emission: Vec<Rgb>,
    /// Per shape: its index in `lights` when emissive.
    pub light_of_shape: Vec<Option<u32>>,
    /// The environment light's index in `lights` (a scene has at most one).
    pub environment: Option<u32>,
    /// Everything that matters for scale: shapes, lights, media boxes and the camera.
    pub bounds: Aabb,
    /// Offset along normals for rays leaving a surface, relative to the scene's extent.
    epsilon: f32,
    surfaces: SurfaceScene,
}

impl World {
    pub fn new(scene: &Scene, device: &Device) -> Result<World, EmbreeError> {
        let camera = Camera::new(&scene.camera, scene.render.width, scene.render.height);
        let media = Media::from_scene(scene);
        let meshes: Vec<TriMesh> = scene
            .shapes
            .iter()
            .map(|s| TriMesh::from_geometry(&s.geometry))
            .collect();
        let mut lights: Vec<Light> = scene.lights.iter().map(Light::from_desc).collect();
        let mut light_of_shape = vec![None; meshes.len()];
        for (i, (shape, mesh)) in scene.shapes.iter().zip(&meshes).enumerate() {
            if shape.emission.max_element() > 0.0 {
                if let Some(a) = AreaLight::new(i as u32, mesh, shape.emission) {
                    light_of_shape[i] = Some(lights.len() as u32);
                    lights.push(Light::Area(a));
                }
            }
        }
        let bsdfs = scene
            .shapes
            .iter()
            .map(|s| Bsdf::from_kind(s.material.map(|m| &scene.materials[m].kind)))
            .collect();
        let textured = scene
            .shapes
            .iter()
            .map(|s| {
                let kind = &scene.materials[s.material?].kind;
                kind.is_textured().then(|| kind.clone())
            })
            .collect();
        let emission = scene.shapes.iter().map(|s| s.emission).collect();

        let mut bounds = Aabb::EMPTY;
        for m in &meshes {
            bounds = bounds.union(&m.bounds());
        }
        for l in &lights {
            match l {
                Light::Point { position, .. } | Light::Spot { position, .. } => {
                    bounds.grow_point(*position)
                }
                Light::Area(_) | Light::Distant(_) | Light::Environment(_) => {}
            }
        }
        for m in &media.media {
            if let Some(b) = m.bounds {
                bounds = bounds.union(&b);
            }
        }
        bounds.grow_point(scene.camera.from);
        let extent = bounds.diagonal().max_element().max(f32::MIN_POSITIVE);
        let reach = view_reach(&camera, &media, scene);
        for l in &mut lights {
            match l {
                Light::Distant(d) => d.fit(&bounds, &reach),
                Light::Environment(e) => e.fit(&bounds, &reach),
                _ => {}
            }
        }
        let environment = lights
            .iter()
            .position(|l| matches!(l, Light::Environment(_)))
            .map(|i| i as u32);

        // A shape that only bounds a medium is no surface: its id is never hit.
        let tri: Vec<TriangleMesh> = meshes
            .iter()
            .zip(&scene.shapes)
            .map(|(m, s)| TriangleMesh {
                positions: &m.positions,
                indices: if s.is_boundary_only() {
                    &[]
                } else {
                    &m.indices
                },
            })
            .collect();
        let surfaces = SurfaceScene::new(device, &tri)?;
        Ok(World {
            camera,
            media,
            lights,
            meshes,
            bsdfs,
            textured,
            emission,
            light_of_shape,
            environment,
            bounds,
            epsilon: 1e-5 * extent,
            surfaces,
        })
    }

    /// The first surface along `ray` in `(0, tmax)`; a ray Embree would refuse (non-finite,
    /// astronomically far) is treated as escaping.
    pub fn intersect(&self, ray: &Ray, tmax: f32) -> Option<SurfaceHit> {
        let hit = self.surfaces.intersect(ray, 0.0, tmax).ok()??;
        let p = ray.at(hit.t);
        let ng = hit.ng.normalize_or_zero();
        if ng == Vec3::ZERO {
            return None;
        }
        let shape = hit.geom_id;
        let mesh = &self.meshes[shape as usize];
        let n = match mesh.sphere_center {
            Some(c) => (p - c).normalize_or_zero(),
            None if !mesh.normals.is_empty() => {
                // The vertex normals interpolated by the hit's barycentrics.
                let [a, b, c] =
                    mesh.indices[hit.prim_id as usize].map(|i| mesh.normals[i as usize]);
                (a * (1.0 - hit.u - hit.v) + b * hit.u + c * hit.v).normalize_or_zero()
            }
            None => ng,
        };
        // The shading normal on the geometric normal's side (a file's vertex normals may
        // face against its winding: their flip), the face's own where it is zero or at
        // right angles. Which side a direction is on is always decided by `ng` (direct light
        // and BSDF samples test it), so a shading normal bends shading, never lets light
        // through a surface.
        let cos = n.dot(ng);
        let ns = if cos > 1e-6 {
            n
        } else if cos < -1e-6 && mesh.sphere_center.is_none() {
            -n
        } else {
            ng
        };
        let uv = match mesh.sphere_center {
            Some(c) => {
                let d = (p - c).normalize_or_zero();
                let phi = atan2(d.y, d.x) * std::f32::consts::FRAC_1_PI * 0.5;
                [
                    phi - phi.floor(),
                    acos(d.z.clamp(-1.0, 1.0)) * std::f32::consts::FRAC_1_PI,
                ]
            }
            None if !mesh.uvs.is_empty() => {
                let [a, b, c] = mesh.indices[hit.prim_id as usize].map(|i| mesh.uvs[i as usize]);
                let w = 1.0 - hit.u - hit.v;
                [
                    a[0] * w + b[0] * hit.u + c[0] * hit.v,
                    a[1] * w + b[1] * hit.u + c[1] * hit.v,
                ]
            }
            None => [0.0, 0.0],
        };
        Some(SurfaceHit {
            t: hit.t,
            p,
            ng,
            ns,
            shape,
            uv,
        })
    }

    /// The solid-angle pdf with which next-event estimation from `ray.origin` samples the
    /// environment along `ray.dir` (0 without an environment): what a BSDF or phase sample
    /// that escaped is weighted against.
    pub fn environment_pdf(&self, ray: &Ray) -> f32 {
        match self.environment.map(|l| &self.lights[l as usize]) {
            Some(Light::Environment(e)) => e.pdf(ray.origin, ray.dir),
            _ => 0.0,
        }
    }

    /// The scattering function at a hit: the shape's, with its textures looked up at the
    /// hit's `uv`.
    pub fn bsdf(&self, h: &SurfaceHit) -> Bsdf {
        let bsdf = self.bsdfs[h.shape as usize];
        match &self.textured[h.shape as usize] {
            Some(kind) => bsdf.textured(kind, h.uv),
            None => bsdf,
        }
    }

    /// A ray origin just off the surface at `p` on the side of `dir`, so the new ray does not
    /// hit the surface it leaves. The offset scales with the scene and with `|p|` (f32
    /// spacing grows with magnitude).
    pub fn offset(&self, p: Vec3, ng: Vec3, dir: Vec3) -> Vec3 {
        let eps = self.epsilon + 4.0 * f32::EPSILON * p.abs().max_element();
        if dir.dot(ng) >= 0.0 {
            p + ng * eps
        } else {
            p - ng * eps
        }
    }

    /// True when nothing blocks the straight segment from `from` (already off any surface it
    /// lies on) to `to`. When `to` lies on a surface of normal `to_normal` (a point sampled
    /// on an area light), the segment stops just off that surface on `from`'s side, as a
    /// ray leaving it would start: shortening the segment along its own direction instead
    /// leaves its end a distance of `epsilon` times the sine of the grazing angle from the
    /// surface, within rounding of it at grazing angles, where whether the surface blocks
    /// its own sample would be decided by Embree's rounding.
    pub fn unoccluded(&self, from: Vec3, to: Vec3, to_normal: Option<Vec3>) -> bool {
        let to = match to_normal {
            Some(n) => self.offset(to, n, from - to),
            None => to,
        };
        let d = to - from;
        let dist = d.length();
        if !(dist > 0.0) {
            return true;
        }
        let dir = d / dist;
        let tmax = dist - self.epsilon - 4.0 * f32::EPSILON * to.abs().max_element();
        if tmax <= 0.0 {
            return true;
        }
        matches!(
            self.surfaces.occluded(&Ray::new(from, dir), 0.0, tmax),
            Ok(false)
        )
    }

    /// Transmittance along the straight segment from `from` to `to`.
    pub fn transmittance(&self, from: Vec3, to: Vec3) -> Rgb {
        if self.media.is_empty() {
            return Rgb::ONE;
        }
        let d = to - from;
        let dist = d.length();
        if !(dist > 0.0) {
            return Rgb::ONE;
        }
        self.media
            .transmittance(&Ray::new(from, d / dist), 0.0, dist)
    }

    /// Where `ray` (unit direction, escaping: no surface ahead) reaches the environment: the
    /// distance to its disc and the radiance arriving from there; `None` without an
    /// environment or where the ray misses the disc.
    pub fn escape(&self, ray: &Ray) -> Option<(f32, Rgb)> {
        let Light::Environment(e) = &self.lights[self.environment? as usize] else {
            return None;
        };
        let t = e.escape(ray.origin, ray.dir)?;
        Some((t, e.le(ray.dir)))
    }

    /// Power of every light, for choosing lights in proportion to power.
    pub fn light_powers(&self) -> Vec<Rgb> {
        self.lights.iter().map(Light::power).collect()
    }

    /// True when some surface is diffuse (can hold photons / receive density estimates).
    pub fn has_diffuse_surfaces(&self) -> bool {
        self.bsdfs.iter().any(Bsdf::is_diffuse)
    }
}

/// Optical depth along a camera ray beyond which fog filling all space is not worth lighting:
/// `exp(-6.9) < 1e-3` of what lies behind, and at most that fraction of the fog's own
/// in-scattered light along the ray.
pub const VIEW_DEPTH: f32 = 6.9;

/// What a distant light must reach besides the world's bounds: where the camera sees into a
/// medium that fills all space, its view frustum out to the distance at which the medium's
/// optical depth reaches [`VIEW_DEPTH`] in its least-extinguishing channel (empty without
/// such a medium). Fog beyond that receives no distant light (documented loss: under 1e-3),
/// nor fog on the light's side of the disc it enters through ([`crate::light`]).
fn view_reach(camera: &Camera, media: &Media, scene: &Scene) -> Aabb {
    let mut reach = Aabb::EMPTY;
    let Some(global) = media.global() else {
        return reach;
    };
    let sigma_t = media.get(global).sigma_t;
    let least = [sigma_t.x, sigma_t.y, sigma_t.z]
        .into_iter()
        .filter(|&s| s > 0.0)
        .fold(f32::INFINITY, f32::min);
    if !least.is_finite() {
        return reach;
    }
    let distance = VIEW_DEPTH / least;
    let (w, h) = (scene.render.width as f32, scene.render.height as f32);
    reach.grow_point(camera.position());
    for (x, y) in [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h)] {
        let r = camera.ray(x, y);
        reach.grow_point(r.origin + r.dir * distance);
    }
    reach
}
