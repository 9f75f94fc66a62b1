//! Triangle scenes for surface ray casting: an owned, committed `RTCScene`.

use std::ffi::c_void;
use std::mem::size_of;

use crate::math::{Ray, Vec3};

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
    /// Unnormalised geometric normal as Embree reports it: `(p1 - p0) x (p2 - p0)`, so it faces
    /// the side from which the triangle's vertices appear counter-clockwise.
    pub ng: Vec3,
}

/// An owned `RTCScene`, released in `Drop`. Holding a
/// [`Device`] clone keeps the device alive without a lifetime parameter.
pub(super) struct OwnedScene {
    pub(super) raw: sys::RTCScene,
    pub(super) device: Device,
}

impl OwnedScene {
    /// `rtcNewScene` with robust traversal off and medium build quality.
    pub(super) fn new(device: &Device) -> Result<OwnedScene, EmbreeError> {
        // SAFETY: the device is live.
        let raw = unsafe { sys::rtcNewScene(device.raw()) };
        device.check_new("rtcNewScene", raw)?;
        let scene = OwnedScene {
            raw,
            device: device.clone(),
        };
        // SAFETY: `raw` is a live, uncommitted scene.
        unsafe {
            sys::rtcSetSceneFlags(raw, sys::RTC_SCENE_FLAG_NONE);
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
pub struct SurfaceScene {
    scene: OwnedScene,
}

// SAFETY: the scene is committed before it is handed out and never modified afterwards;
// Embree allows concurrent rtcIntersect1/rtcOccluded1 on a committed scene.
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
        let scene = OwnedScene::new(device)?;
        for (id, mesh) in meshes.iter().enumerate() {
            if mesh.indices.is_empty() {
                continue;
            }
            attach_mesh(&scene, device, id as u32, mesh)?;
        }
        scene.commit()?;
        Ok(SurfaceScene { scene })
    }

    /// The closest hit with `t` in `[tmin, tmax]`, or `None`. Rays Embree would abort on are
    /// refused with a [`RayError`] (see [`ray::validate`]).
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
        Ok(Some(Hit {
            t: ray_hit.ray.tfar,
            geom_id: hit.geomID,
            prim_id: hit.primID,
            u: hit.u,
            v: hit.v,
            ng: Vec3::new(hit.Ng_x, hit.Ng_y, hit.Ng_z),
        }))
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

/// Creates, fills and attaches the triangle geometry of one (validated, non-empty) mesh.
fn attach_mesh(
    scene: &OwnedScene,
    device: &Device,
    id: u32,
    mesh: &TriangleMesh,
) -> Result<(), EmbreeError> {
    // SAFETY: live device; RTC_GEOMETRY_TYPE_TRIANGLE is a valid type.
    let geometry = unsafe { sys::rtcNewGeometry(device.raw(), sys::RTC_GEOMETRY_TYPE_TRIANGLE) };
    device.check_new("rtcNewGeometry", geometry)?;
    let vertex_count = mesh.positions.len();
    let triangle_count = mesh.indices.len();
    // SAFETY: live geometry; Embree allocates (with the padding its SSE loads need) a buffer of
    // `count` items of `stride` bytes and returns it, or null on failure.
    let vertices = unsafe {
        sys::rtcSetNewGeometryBuffer(
            geometry,
            sys::RTC_BUFFER_TYPE_VERTEX,
            0,
            sys::RTC_FORMAT_FLOAT3,
            3 * size_of::<f32>(),
            vertex_count,
        )
    } as *mut f32;
    // SAFETY: as above, for the index buffer.
    let indices = unsafe {
        sys::rtcSetNewGeometryBuffer(
            geometry,
            sys::RTC_BUFFER_TYPE_INDEX,
            0,
            sys::RTC_FORMAT_UINT3,
            3 * size_of::<u32>(),
            triangle_count,
        )
    } as *mut u32;
    if let Err(e) = device
        .check_new("rtcSetNewGeometryBuffer", vertices as *mut c_void)
        .and_then(|()| device.check_new("rtcSetNewGeometryBuffer", indices as *mut c_void))
    {
        // SAFETY: releases the only reference to the unattached geometry.
        unsafe { sys::rtcReleaseGeometry(geometry) };
        return Err(e);
    }
    // SAFETY: Embree returned buffers of exactly 3 * count f32 / u32 (tightly packed, stride
    // 12), suitably aligned, owned by the geometry and not aliased by anything else yet.
    let (vertex_slice, index_slice) = unsafe {
        (
            std::slice::from_raw_parts_mut(vertices, 3 * vertex_count),
            std::slice::from_raw_parts_mut(indices, 3 * triangle_count),
        )
    };
    for (dst, p) in vertex_slice.chunks_exact_mut(3).zip(mesh.positions) {
        dst.copy_from_slice(&p.to_array());
    }
    for (dst, tri) in index_slice.chunks_exact_mut(3).zip(mesh.indices) {
        dst.copy_from_slice(tri);
    }
    scene.attach(geometry, id)
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
