//! Triangle scenes for surface ray casting: an owned, committed `RTCScene`.

use std::ffi::c_void;
use std::mem::size_of;

use smallvec::SmallVec;

use crate::math::{ray_triangle, Ray, TriangleHit, Vec3};

use super::device::Device;
use super::error::{EmbreeError, RayError};
use super::ray;
use super::sys;

/// One triangle mesh: vertex positions and counter-clockwise vertex index triples.
#[derive(Clone, Copy, Debug)]
pub struct TriangleMesh<'a> {
    /// Vertex positions (world space).
    pub positions: &'a [Vec3],
    /// Triangles as indices into `positions`.
    pub indices: &'a [[u32; 3]],
}

/// The closest intersection of a ray with a [`SurfaceScene`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Ray parameter of the hit: the point is `ray.origin + t * ray.dir`.
    pub t: f32,
    /// Index of the mesh in the list given to [`SurfaceScene::new`].
    pub geom_id: u32,
    /// Index of the triangle within that mesh.
    pub prim_id: u32,
    /// Barycentric coordinate of vertex 1: `p = (1 - u - v) p0 + u p1 + v p2`.
    pub u: f32,
    /// Barycentric coordinate of vertex 2.
    pub v: f32,
    /// Unnormalised geometric normal `(p1 - p0) x (p2 - p0)`: it faces the side from which the
    /// triangle's vertices appear counter-clockwise.
    pub ng: Vec3,
}

/// An owned `RTCScene`, released in `Drop`. Holding a
/// [`Device`] clone keeps the device alive without a lifetime parameter.
pub(super) struct OwnedScene {
    pub(super) raw: sys::RTCScene,
    pub(super) device: Device,
}

impl OwnedScene {
    /// `rtcNewScene` with medium build quality, robust (watertight) or not.
    pub(super) fn new(device: &Device, robust: bool) -> Result<OwnedScene, EmbreeError> {
        // SAFETY: the device is live.
        let raw = unsafe { sys::rtcNewScene(device.raw()) };
        device.check_new("rtcNewScene", raw)?;
        let scene = OwnedScene {
            raw,
            device: device.clone(),
        };
        // SAFETY: `raw` is a live, uncommitted scene.
        unsafe {
            let flags = if robust {
                sys::RTC_SCENE_FLAG_ROBUST
            } else {
                sys::RTC_SCENE_FLAG_NONE
            };
            sys::rtcSetSceneFlags(raw, flags);
            sys::rtcSetSceneBuildQuality(raw, sys::RTC_BUILD_QUALITY_MEDIUM);
        }
        device.check("rtcSetSceneFlags")?;
        Ok(scene)
    }

    /// Commits `geometry`, attaches it under `id` and drops our reference to it (the scene
    /// keeps its own).
    pub(super) fn attach(&self, geometry: sys::RTCGeometry, id: u32) -> Result<(), EmbreeError> {
        // SAFETY: `geometry` is a live geometry of this device, fully set up by the caller.
        unsafe { sys::rtcCommitGeometry(geometry) };
        let committed = self.device.check("rtcCommitGeometry");
        if committed.is_ok() {
            // SAFETY: live scene and geometry; ids are unique because callers pass indices.
            unsafe { sys::rtcAttachGeometryByID(self.raw, geometry, id) };
        }
        // SAFETY: releases the reference from rtcNewGeometry; the scene retained its own.
        unsafe { sys::rtcReleaseGeometry(geometry) };
        committed?;
        self.device.check("rtcAttachGeometryByID")
    }

    /// Builds the BVH. After this the scene is only read.
    pub(super) fn commit(&self) -> Result<(), EmbreeError> {
        // SAFETY: live scene, not yet committed, not shared with other threads yet.
        unsafe { sys::rtcCommitScene(self.raw) };
        self.device.check("rtcCommitScene")
    }
}

impl Drop for OwnedScene {
    fn drop(&mut self) {
        // SAFETY: releases the reference from rtcNewScene; `device` (dropped after this) keeps
        // the device alive for the call.
        unsafe { sys::rtcReleaseScene(self.raw) };
    }
}

/// A committed, immutable triangle scene; queries may run on any number of threads at once.
///
/// Robust (watertight: a ray does not slip between two triangles that share an edge). Embree
/// decides which triangle a ray hits; where, with which barycentrics and normal is computed
/// here from the triangle's vertices ([`ray_triangle`]), and near an edge the triangle is
/// chosen again here, so a [`Hit`] does not depend on how Embree's kernels (SSE2 to
/// AVX-512) or the CPU's approximate reciprocal round (docs/determinism.md).
pub struct SurfaceScene {
    /// Released before `meshes`, whose buffers it reads (fields drop in declaration order).
    scene: OwnedScene,
    /// The vertices and triangles of every mesh, indexed by geometry id, shared with Embree.
    meshes: Vec<SharedMesh>,
}

/// One mesh's buffers, owned here and read by Embree through `rtcSetSharedGeometryBuffer`.
struct SharedMesh {
    /// `x, y, z` per vertex and one more float: Embree reads every vertex, the last one
    /// included, with a 16-byte load.
    positions: Box<[f32]>,
    indices: Box<[[u32; 3]]>,
}

impl SharedMesh {
    fn new(mesh: &TriangleMesh) -> SharedMesh {
        let mut positions = Vec::with_capacity(3 * mesh.positions.len() + 1);
        for p in mesh.positions {
            positions.extend_from_slice(&p.to_array());
        }
        positions.push(0.0);
        SharedMesh {
            positions: positions.into_boxed_slice(),
            indices: mesh.indices.into(),
        }
    }

    fn vertex(&self, index: u32) -> Vec3 {
        let i = 3 * index as usize;
        Vec3::new(
            self.positions[i],
            self.positions[i + 1],
            self.positions[i + 2],
        )
    }

    fn triangle(&self, prim_id: u32) -> Option<[Vec3; 3]> {
        let tri = self.indices.get(prim_id as usize)?;
        Some(tri.map(|i| self.vertex(i)))
    }
}

/// A triangle the ray meets, as [`SurfaceScene::intersect`] weighs it.
#[derive(Clone, Copy, Debug)]
struct Candidate {
    geom_id: u32,
    prim_id: u32,
    triangle: [Vec3; 3],
    exact: TriangleHit,
}

impl Candidate {
    /// The barycentrics `(w, u, v)` of vertices 0, 1, 2 and the squared lengths of the edges
    /// opposite them.
    fn barycentrics_and_edges(&self) -> ([f64; 3], [f64; 3]) {
        let [p0, p1, p2] = self.triangle.map(|v| v.as_dvec3());
        let h = &self.exact;
        (
            [1.0 - h.u - h.v, h.u, h.v],
            [
                (p2 - p1).length_squared(),
                (p2 - p0).length_squared(),
                (p1 - p0).length_squared(),
            ],
        )
    }

    /// Whether the ray meets the plane less than `band` from an edge (or outside): barycentric
    /// `b_i` times the height `|ng| / |e_i|` over the opposite edge below `band`, compared
    /// squared so the common case takes no square root.
    fn is_near_edge(&self, band: f64) -> bool {
        let (b, e2) = self.barycentrics_and_edges();
        let area2 = self.exact.ng.length_squared();
        (0..3).any(|i| b[i] < 0.0 || b[i] * b[i] * area2 < band * band * e2[i])
    }

    /// The signed distance from where the ray meets the plane to the nearest edge (negative
    /// outside the triangle).
    fn edge_distance(&self) -> f64 {
        let (b, e2) = self.barycentrics_and_edges();
        let twice_area = self.exact.ng.length();
        (0..3)
            .map(|i| b[i] * twice_area / e2[i].sqrt())
            .fold(f64::INFINITY, f64::min)
    }

    fn to_hit(self, tmin: f32, tmax: f32) -> Hit {
        let u = (self.exact.u as f32).clamp(0.0, 1.0);
        Hit {
            t: (self.exact.t as f32).clamp(tmin, tmax),
            geom_id: self.geom_id,
            prim_id: self.prim_id,
            u,
            v: (self.exact.v as f32).clamp(0.0, 1.0 - u),
            ng: self.exact.ng.as_vec3(),
        }
    }
}

/// Rounding ulps of the f32 coordinates that a hit so close to an edge may be decided
/// differently by Embree's kernels: 32, far above the few ulps their edge tests err by.
const EDGE_ULPS: f64 = 32.0;

/// The distance from an edge within which [`SurfaceScene::intersect`] settles the hit itself:
/// [`EDGE_ULPS`] f32 ulps of the magnitudes Embree's edge tests work with (the ray's origin,
/// the point and the distance between them).
fn edge_band(ray: &Ray, t: f64) -> f64 {
    let o = ray.origin.as_dvec3();
    let travel = ray.dir.as_dvec3() * t;
    // Max norms: within a factor sqrt(3) of the lengths, and no square root per hit.
    let scale =
        o.abs().max_element() + (o + travel).abs().max_element() + travel.abs().max_element();
    EDGE_ULPS * f64::from(f32::EPSILON) * scale
}

/// Embree's point-query callback: records every primitive it visits (a superset of those
/// within the query's radius) in the `SmallVec` at `userPtr`. Never unwinds into Embree.
unsafe extern "C" fn collect_primitive(args: *mut sys::RTCPointQueryFunctionArguments) -> bool {
    let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        // SAFETY: Embree passes valid arguments for the duration of the call; `userPtr` is
        // the `SmallVec` of `settle_near_edge`, borrowed mutably by nothing else meanwhile.
        let args = unsafe { &*args };
        let found = unsafe { &mut *(args.userPtr as *mut SmallVec<[(u32, u32); 16]>) };
        found.push((args.geomID, args.primID));
    }));
    // The query's radius was not changed.
    false
}

// SAFETY: the scene is committed before it is handed out and never modified afterwards;
// Embree allows concurrent rtcIntersect1/rtcOccluded1 on a committed scene, and the shared
// buffers are only read.
unsafe impl Send for SurfaceScene {}
// SAFETY: as above.
unsafe impl Sync for SurfaceScene {}

impl std::fmt::Debug for SurfaceScene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SurfaceScene").finish_non_exhaustive()
    }
}

fn check_count(what: impl FnOnce() -> String, count: usize) -> Result<u32, EmbreeError> {
    u32::try_from(count).map_err(|_| EmbreeError::TooMany {
        what: what(),
        count,
    })
}

fn check_mesh(mesh_index: usize, mesh: &TriangleMesh) -> Result<(), EmbreeError> {
    check_count(
        || format!("mesh {mesh_index} vertex buffer"),
        mesh.positions.len(),
    )?;
    check_count(
        || format!("mesh {mesh_index} index buffer"),
        mesh.indices.len(),
    )?;
    for (vertex, p) in mesh.positions.iter().enumerate() {
        for value in p.to_array() {
            if !ray::coordinate_in_range(value) {
                let what = format!("mesh {mesh_index} vertex {vertex}");
                return Err(EmbreeError::BadCoordinate { what, value });
            }
        }
    }
    for (triangle, tri) in mesh.indices.iter().enumerate() {
        for &index in tri {
            if index as usize >= mesh.positions.len() {
                return Err(EmbreeError::IndexOutOfRange {
                    mesh: mesh_index,
                    triangle,
                    index,
                    vertex_count: mesh.positions.len(),
                });
            }
        }
    }
    Ok(())
}

impl SurfaceScene {
    /// Builds a scene with one Embree triangle geometry per mesh; the geometry id of a mesh is
    /// its index in `meshes`. Meshes without triangles are skipped (their id is simply never
    /// hit); an empty list is a valid scene that every ray misses. Vertices must be finite
    /// with magnitude at most 1e18, and every index must name a vertex.
    pub fn new(device: &Device, meshes: &[TriangleMesh]) -> Result<SurfaceScene, EmbreeError> {
        check_count(|| String::from("mesh list"), meshes.len())?;
        for (i, mesh) in meshes.iter().enumerate() {
            check_mesh(i, mesh)?;
        }
        let shared: Vec<SharedMesh> = meshes.iter().map(SharedMesh::new).collect();
        let scene = OwnedScene::new(device, true)?;
        for (id, mesh) in shared.iter().enumerate() {
            if mesh.indices.is_empty() {
                continue;
            }
            attach_mesh(&scene, device, id as u32, mesh)?;
        }
        scene.commit()?;
        Ok(SurfaceScene {
            scene,
            meshes: shared,
        })
    }

    /// The closest hit with `t` in `[tmin, tmax]`, or `None`. Rays Embree would abort on are
    /// refused with a [`RayError`] (see [`ray::validate`]).
    ///
    /// Embree finds the triangle; `t`, the barycentrics and the normal are [`ray_triangle`]'s,
    /// rounded to f32, with `t` kept inside `[tmin, tmax]` and the barycentrics inside the
    /// triangle. Where the hit lies within rounding distance of the triangle's edge (the ray
    /// meets a shared edge, a corner where two shapes meet, the edge of a light), which
    /// triangle Embree reports depends on its kernels' rounding; there the choice is made
    /// again here ([`SurfaceScene::settle_near_edge`]), so it is the same on every CPU.
    pub fn intersect(&self, ray: &Ray, tmin: f32, tmax: f32) -> Result<Option<Hit>, RayError> {
        ray::validate(ray, tmin, tmax)?;
        let mut context = sys::rtcInitIntersectContext();
        let mut ray_hit = ray::to_rtc_ray_hit(ray, tmin, tmax);
        // SAFETY: committed scene; the ray was validated; context and ray_hit are live,
        // correctly aligned locals for the duration of the call.
        unsafe { sys::rtcIntersect1(self.scene.raw, &mut context, &mut ray_hit) };
        let hit = ray_hit.hit;
        if hit.geomID == sys::RTC_INVALID_GEOMETRY_ID {
            return Ok(None);
        }
        let Some(first) = self.candidate(ray, hit.geomID, hit.primID) else {
            // Embree hit a triangle whose plane the f64 test finds parallel to the ray (a
            // sliver at the limit of f32): keep Embree's answer rather than lose the hit.
            return Ok(Some(Hit {
                t: ray_hit.ray.tfar,
                geom_id: hit.geomID,
                prim_id: hit.primID,
                u: hit.u,
                v: hit.v,
                ng: Vec3::new(hit.Ng_x, hit.Ng_y, hit.Ng_z),
            }));
        };
        let band = edge_band(ray, first.exact.t);
        let chosen = if first.is_near_edge(band) {
            self.settle_near_edge(ray, tmin, tmax, &first, band)
                .unwrap_or(first)
        } else {
            first
        };
        Ok(Some(chosen.to_hit(tmin, tmax)))
    }

    /// Triangle `prim_id` of mesh `geom_id` as `ray` meets it.
    fn candidate(&self, ray: &Ray, geom_id: u32, prim_id: u32) -> Option<Candidate> {
        let triangle = self.meshes.get(geom_id as usize)?.triangle(prim_id)?;
        let exact = ray_triangle(ray, triangle)?;
        Some(Candidate {
            geom_id,
            prim_id,
            triangle,
            exact,
        })
    }

    /// The hit among every triangle near `first`'s hit point, by a rule that does not depend
    /// on Embree's rounding. The candidates are the triangles the ray meets inside `[tmin,
    /// tmax]`, no further than `band` outside their edges, at a point within the radius `4
    /// band` of `first`'s: an Embree point query of that radius finds all of them whatever the
    /// kernels' hierarchy (it returns a superset, whole leaves, which the radius then cuts to
    /// the same set), and both triangles at a shared edge, or both shapes at a corner, qualify
    /// wherever a kernel put the ray. Of those met within `band` of the nearest, the one the
    /// ray meets deepest inside (the floor rather than the corner of a block standing on it,
    /// which a kernel that reported the floor would never have questioned), then the least
    /// `(geom_id, prim_id)`. `None` when nothing qualifies (then `first` stands).
    fn settle_near_edge(
        &self,
        ray: &Ray,
        tmin: f32,
        tmax: f32,
        first: &Candidate,
        band: f64,
    ) -> Option<Candidate> {
        let radius = 4.0 * band;
        let p = ray.at(first.exact.t as f32);
        let mut query = sys::RTCPointQuery {
            x: p.x,
            y: p.y,
            z: p.z,
            time: 0.0,
            radius: radius as f32,
        };
        let mut context = sys::rtcInitPointQueryContext();
        let mut found: SmallVec<[(u32, u32); 16]> = SmallVec::new();
        // SAFETY: committed scene; `query` and `context` are live, aligned locals; the
        // callback only pushes onto `found`, which `userPtr` points at for the whole call.
        unsafe {
            sys::rtcPointQuery(
                self.scene.raw,
                &mut query,
                &mut context,
                Some(collect_primitive),
                &mut found as *mut SmallVec<[(u32, u32); 16]> as *mut c_void,
            )
        };
        found.sort_unstable();
        found.dedup();
        let (lo, hi) = (f64::from(tmin), f64::from(tmax));
        // Along the ray, the distance between two crossings is |t - t'| |d|.
        let reach = radius / ray.dir.as_dvec3().length();
        let qualified: SmallVec<[(Candidate, f64); 16]> = found
            .iter()
            .filter_map(|&(g, p)| self.candidate(ray, g, p))
            .filter(|c| c.exact.t >= lo && c.exact.t <= hi)
            .filter(|c| (c.exact.t - first.exact.t).abs() <= reach)
            .map(|c| (c, c.edge_distance()))
            .filter(|&(_, inside)| inside >= -band)
            .collect();
        let nearest = qualified
            .iter()
            .map(|(c, _)| c.exact.t)
            .fold(f64::INFINITY, f64::min);
        let window = nearest + band / ray.dir.as_dvec3().length();
        qualified
            .into_iter()
            .filter(|(c, _)| c.exact.t <= window)
            .min_by(|(a, inside_a), (b, inside_b)| {
                inside_b
                    .total_cmp(inside_a)
                    .then(a.geom_id.cmp(&b.geom_id))
                    .then(a.prim_id.cmp(&b.prim_id))
            })
            .map(|(c, _)| c)
    }

    /// Whether anything blocks the segment `[tmin, tmax]` of `ray` (shadow rays).
    pub fn occluded(&self, ray: &Ray, tmin: f32, tmax: f32) -> Result<bool, RayError> {
        ray::validate(ray, tmin, tmax)?;
        let mut context = sys::rtcInitIntersectContext();
        let mut rtc_ray = ray::to_rtc_ray(ray, tmin, tmax);
        // SAFETY: as in `intersect`.
        unsafe { sys::rtcOccluded1(self.scene.raw, &mut context, &mut rtc_ray) };
        // Embree marks an occluded ray by setting tfar to -inf.
        Ok(rtc_ray.tfar == f32::NEG_INFINITY)
    }
}

/// Creates the triangle geometry of one (validated, non-empty) mesh over its shared buffers,
/// and attaches it.
fn attach_mesh(
    scene: &OwnedScene,
    device: &Device,
    id: u32,
    mesh: &SharedMesh,
) -> Result<(), EmbreeError> {
    // SAFETY: live device; RTC_GEOMETRY_TYPE_TRIANGLE is a valid type.
    let geometry = unsafe { sys::rtcNewGeometry(device.raw(), sys::RTC_GEOMETRY_TYPE_TRIANGLE) };
    device.check_new("rtcNewGeometry", geometry)?;
    // SAFETY: live geometry. The buffers are tightly packed f32 triples (plus the trailing
    // float Embree's 16-byte loads need) and u32 triples, 4-byte aligned; they are owned by
    // the `SurfaceScene` that owns this scene, never written again, and outlive the scene,
    // which is released first (field order).
    unsafe {
        sys::rtcSetSharedGeometryBuffer(
            geometry,
            sys::RTC_BUFFER_TYPE_VERTEX,
            0,
            sys::RTC_FORMAT_FLOAT3,
            mesh.positions.as_ptr() as *const c_void,
            0,
            3 * size_of::<f32>(),
            mesh.positions.len() / 3,
        );
        sys::rtcSetSharedGeometryBuffer(
            geometry,
            sys::RTC_BUFFER_TYPE_INDEX,
            0,
            sys::RTC_FORMAT_UINT3,
            mesh.indices.as_ptr() as *const c_void,
            0,
            3 * size_of::<u32>(),
            mesh.indices.len(),
        );
    }
    if let Err(e) = device.check("rtcSetSharedGeometryBuffer") {
        // SAFETY: releases the only reference to the unattached geometry.
        unsafe { sys::rtcReleaseGeometry(geometry) };
        return Err(e);
    }
    scene.attach(geometry, id)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::embree::Kernels;

    /// Two unit right triangles in the z = 0 plane (mesh 0) and one at z = 2 (mesh 1).
    fn scene() -> SurfaceScene {
        let quad = [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        ];
        let quad_indices = [[0, 1, 2], [0, 2, 3]];
        let far = [
            Vec3::new(0.0, 0.0, 2.0),
            Vec3::new(4.0, 0.0, 2.0),
            Vec3::new(0.0, 4.0, 2.0),
        ];
        let far_indices = [[0, 1, 2]];
        let device = Device::new().unwrap();
        let meshes = [
            TriangleMesh {
                positions: &quad,
                indices: &quad_indices,
            },
            TriangleMesh {
                positions: &far,
                indices: &far_indices,
            },
        ];
        SurfaceScene::new(&device, &meshes).unwrap()
    }

    #[test]
    fn hits_report_t_ids_barycentrics_and_normal() {
        let s = scene();
        // Down onto the lower-right triangle (prim 0 of mesh 0) from z = 5 through z = 2 first.
        let r = Ray::new(Vec3::new(0.75, 0.25, 5.0), Vec3::new(0.0, 0.0, -1.0));
        let hit = s.intersect(&r, 0.0, f32::INFINITY).unwrap().unwrap();
        assert_eq!((hit.geom_id, hit.prim_id), (1, 0));
        assert!((hit.t - 3.0).abs() < 1e-6);
        // Past the far triangle: the near plane's prim 0, with p = p0 + u (p1 - p0) + v (p2 - p0).
        let hit = s.intersect(&r, 3.5, f32::INFINITY).unwrap().unwrap();
        assert_eq!((hit.geom_id, hit.prim_id), (0, 0));
        assert!((hit.t - 5.0).abs() < 1e-6);
        assert!(
            (hit.u - 0.5).abs() < 1e-6 && (hit.v - 0.25).abs() < 1e-6,
            "{hit:?}"
        );
        // (p1 - p0) x (p2 - p0) = x * (x + y) = +z, unnormalised (length = twice the area = 1).
        assert!((hit.ng - Vec3::Z).length() < 1e-6, "{:?}", hit.ng);
        let r = Ray::new(Vec3::new(0.25, 0.75, 1.0), Vec3::new(0.0, 0.0, -2.0));
        let hit = s.intersect(&r, 0.0, 10.0).unwrap().unwrap();
        assert_eq!((hit.geom_id, hit.prim_id), (0, 1));
        assert!((hit.t - 0.5).abs() < 1e-6);
    }

    #[test]
    fn misses_outside_geometry_and_interval() {
        let s = scene();
        let r = Ray::new(Vec3::new(0.5, 0.5, 1.0), Vec3::new(0.0, 0.0, -1.0));
        assert!(s.intersect(&r, 0.0, 0.99).unwrap().is_none());
        let away = Ray::new(Vec3::new(0.5, 0.5, 1.0), Vec3::Z);
        assert!(s.intersect(&away, 0.0, 0.5).unwrap().is_none());
        let beside = Ray::new(Vec3::new(5.0, 5.0, 5.0), Vec3::new(0.0, 0.0, -1.0));
        assert!(s.intersect(&beside, 0.0, f32::INFINITY).unwrap().is_none());
    }

    #[test]
    fn occlusion_respects_the_segment() {
        let s = scene();
        let r = Ray::new(Vec3::new(0.5, 0.5, 1.0), Vec3::new(0.0, 0.0, -1.0));
        assert!(s.occluded(&r, 0.0, 2.0).unwrap());
        assert!(!s.occluded(&r, 0.0, 0.5).unwrap());
        assert!(!s.occluded(&r, 1.5, f32::INFINITY).unwrap());
    }

    #[test]
    fn empty_scene_misses_everything() {
        let device = Device::new().unwrap();
        let s = SurfaceScene::new(&device, &[]).unwrap();
        let r = Ray::new(Vec3::ZERO, Vec3::X);
        assert_eq!(s.intersect(&r, 0.0, f32::INFINITY), Ok(None));
        assert_eq!(s.occluded(&r, 0.0, f32::INFINITY), Ok(false));
        let empty_mesh = TriangleMesh {
            positions: &[],
            indices: &[],
        };
        let s = SurfaceScene::new(&device, &[empty_mesh]).unwrap();
        assert_eq!(s.intersect(&r, 0.0, f32::INFINITY), Ok(None));
    }

    #[test]
    fn bad_meshes_are_refused() {
        let device = Device::new().unwrap();
        let p = [Vec3::ZERO, Vec3::X, Vec3::Y];
        let bad_index = TriangleMesh {
            positions: &p,
            indices: &[[0, 1, 3]],
        };
        assert!(matches!(
            SurfaceScene::new(&device, &[bad_index]),
            Err(EmbreeError::IndexOutOfRange {
                mesh: 0,
                triangle: 0,
                index: 3,
                vertex_count: 3
            })
        ));
        let nan = [Vec3::ZERO, Vec3::X, Vec3::new(0.0, f32::NAN, 0.0)];
        let nan_mesh = TriangleMesh {
            positions: &nan,
            indices: &[[0, 1, 2]],
        };
        assert!(matches!(
            SurfaceScene::new(&device, &[nan_mesh]),
            Err(EmbreeError::BadCoordinate { .. })
        ));
    }

    #[test]
    fn bad_rays_are_refused_without_aborting() {
        // Must be a non-empty scene: Embree returns before its ray assertions when the scene
        // has no geometry, so an empty scene would not prove anything.
        let s = scene();
        let down = Vec3::new(0.0, 0.0, -1.0);
        let cases = [
            (Ray::new(Vec3::new(f32::NAN, 0.5, 1.0), down), 0.0, 1.0),
            (
                Ray::new(
                    Vec3::new(0.5, 0.5, 1.0),
                    Vec3::new(0.0, f32::INFINITY, -1.0),
                ),
                0.0,
                1.0,
            ),
            (Ray::new(Vec3::new(1e19, 0.5, 1.0), down), 0.0, 1.0),
            (
                Ray::new(Vec3::new(0.5, 0.5, 1.0), Vec3::new(0.0, 0.0, -1e19)),
                0.0,
                1.0,
            ),
            (Ray::new(Vec3::new(0.5, 0.5, 1.0), Vec3::ZERO), 0.0, 1.0),
            (Ray::new(Vec3::new(0.5, 0.5, 1.0), down), -1.0, 1.0),
            (Ray::new(Vec3::new(0.5, 0.5, 1.0), down), f32::NAN, 1.0),
            (Ray::new(Vec3::new(0.5, 0.5, 1.0), down), 0.0, f32::NAN),
        ];
        for (ray, tmin, tmax) in cases {
            assert!(
                s.intersect(&ray, tmin, tmax).is_err(),
                "{ray:?} [{tmin}, {tmax}]"
            );
            assert!(
                s.occluded(&ray, tmin, tmax).is_err(),
                "{ray:?} [{tmin}, {tmax}]"
            );
        }
    }

    #[test]
    fn concurrent_queries_agree() {
        let s = scene();
        let rays: Vec<Ray> = (0..2000)
            .map(|i| {
                let x = (i % 50) as f32 / 40.0 - 0.1;
                let y = (i / 50) as f32 / 30.0 - 0.1;
                Ray::new(Vec3::new(x, y, 3.0), Vec3::new(0.01, -0.02, -1.0))
            })
            .collect();
        let run = || {
            rays.iter()
                .map(|r| s.intersect(r, 0.0, f32::INFINITY).unwrap())
                .collect::<Vec<_>>()
        };
        let (a, b) = std::thread::scope(|scope| {
            let a = scope.spawn(run);
            let b = scope.spawn(run);
            (a.join().unwrap(), b.join().unwrap())
        });
        assert_eq!(a, b);
        assert!(a.iter().any(|h| h.is_some()) && a.iter().any(|h| h.is_none()));
    }

    /// The 12 outward triangles of the box `[lo, hi]` (vertex `i` at corner bits x, y, z).
    fn box_mesh(lo: Vec3, hi: Vec3) -> (Vec<Vec3>, Vec<[u32; 3]>) {
        let corner = |i: u32| {
            Vec3::new(
                if i & 1 == 0 { lo.x } else { hi.x },
                if i & 2 == 0 { lo.y } else { hi.y },
                if i & 4 == 0 { lo.z } else { hi.z },
            )
        };
        let positions = (0..8).map(corner).collect();
        // Each face as two counter-clockwise triangles seen from outside.
        let faces = [
            [0, 4, 6, 2], // x = lo
            [1, 3, 7, 5], // x = hi
            [0, 1, 5, 4], // y = lo
            [2, 6, 7, 3], // y = hi
            [0, 2, 3, 1], // z = lo
            [4, 5, 7, 6], // z = hi
        ];
        let indices = faces
            .iter()
            .flat_map(|[a, b, c, d]| [[*a, *b, *c], [*a, *c, *d]])
            .collect();
        (positions, indices)
    }

    /// A small deterministic generator, so the tests need nothing from `rng`.
    fn lcg(state: &mut u64) -> f32 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*state >> 40) as f32 / (1u64 << 24) as f32
    }

    #[test]
    fn a_ray_at_the_foot_of_a_block_takes_the_floor() {
        // A block standing on a floor: its bottom edges lie in the floor's interior. A ray
        // that meets the floor exactly where a side face meets it is settled for the floor,
        // the surface it meets deepest inside, as a kernel that reported the floor (and never
        // looked further) would have it.
        let floor = [
            Vec3::new(-2.0, 0.0, -2.0),
            Vec3::new(-2.0, 0.0, 2.0),
            Vec3::new(2.0, 0.0, 2.0),
            Vec3::new(2.0, 0.0, -2.0),
        ];
        let floor_indices = [[0, 1, 2], [0, 2, 3]];
        let (block, block_indices) = box_mesh(Vec3::new(-0.5, 0.0, -0.5), Vec3::new(0.5, 1.0, 0.5));
        let device = Device::new().unwrap();
        let meshes = [
            TriangleMesh {
                positions: &floor,
                indices: &floor_indices,
            },
            TriangleMesh {
                positions: &block,
                indices: &block_indices,
            },
        ];
        let s = SurfaceScene::new(&device, &meshes).unwrap();
        let mut state = 3;
        for _ in 0..200 {
            // A point on the bottom edge z = -0.5 of the block, seen from in front of it.
            let foot = Vec3::new(lcg(&mut state) - 0.5, 0.0, -0.5);
            let origin = Vec3::new(2.0 * lcg(&mut state) - 1.0, 0.5 + lcg(&mut state), -2.0);
            let ray = Ray::new(origin, (foot - origin).normalize());
            let hit = s.intersect(&ray, 0.0, f32::INFINITY).unwrap().unwrap();
            assert_eq!(hit.geom_id, 0, "{ray:?}: {hit:?}");
            let exact = ray_triangle(&ray, s.meshes[0].triangle(hit.prim_id).unwrap()).unwrap();
            assert_eq!(hit.t, exact.t as f32);
        }
    }

    #[test]
    fn hits_inside_closed_meshes_are_the_same_under_every_kernel() {
        // Seen from inside a closed mesh every edge is a fold between triangles that face
        // the ray alike (no silhouette), so robust (watertight) traversal always hits and the
        // hit is settled by beamrad's own arithmetic near edges: the same bits under the
        // SSE2, SSE4.2 and AVX kernels for rays aimed exactly at edges and vertices (where
        // the kernels' orders of operations differ) as for any other. AVX2 and AVX-512 fuse
        // multiply-adds, which loses watertightness at vertices (measured: a ray through a
        // vertex of the sphere's pole slipped through): not compared.
        let (cube, cube_indices) = box_mesh(Vec3::new(-1.0, 0.0, -1.0), Vec3::new(1.0, 2.0, 1.0));
        let center = Vec3::new(0.3, 0.7, 0.1);
        let sphere = crate::geometry::TriMesh::from_geometry(&crate::scene::Geometry::Sphere {
            center,
            radius: 0.4,
        });
        let cases = [
            (&cube, &cube_indices, Vec3::new(0.0, 1.0, 0.0), 0.9),
            (&sphere.positions, &sphere.indices, center, 0.25),
        ];
        for (positions, indices, inside, spread) in cases {
            let mesh = [TriangleMesh { positions, indices }];
            let mut state = 11;
            let rays: Vec<Ray> = (0..3000)
                .map(|_| {
                    let t =
                        indices[(lcg(&mut state) * indices.len() as f32) as usize % indices.len()];
                    let second = t[1 + (lcg(&mut state) < 0.5) as usize];
                    let (a, b) = (positions[t[0] as usize], positions[second as usize]);
                    let f = if lcg(&mut state) < 0.2 {
                        0.0
                    } else {
                        lcg(&mut state)
                    };
                    let target = a + (b - a) * f;
                    let jitter = Vec3::new(lcg(&mut state), lcg(&mut state), lcg(&mut state));
                    let origin = inside + (2.0 * jitter - Vec3::ONE) * spread;
                    Ray::new(origin, (target - origin).normalize())
                })
                .collect();
            let hits_under = |kernels: Kernels| {
                let device = Device::with_config(&format!("isa={kernels}")).unwrap();
                assert_eq!(device.kernels(), kernels);
                let s = SurfaceScene::new(&device, &mesh).unwrap();
                rays.iter()
                    .map(|r| s.intersect(r, 0.0, f32::INFINITY).unwrap())
                    .collect::<Vec<_>>()
            };
            let available: Vec<Kernels> = Kernels::available()
                .into_iter()
                .filter(|k| !k.fuses_multiply_add())
                .collect();
            let reference = hits_under(available[0]);
            assert!(reference.iter().all(Option::is_some), "a ray left the mesh");
            for &k in &available[1..] {
                let hits = hits_under(k);
                for (i, (a, b)) in reference.iter().zip(&hits).enumerate() {
                    assert_eq!(a, b, "{k} kernels, ray {i} {:?}", rays[i]);
                }
            }
        }
    }
}
