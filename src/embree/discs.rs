//! Photon discs as Embree user geometry: Embree's BVH finds every disc whose bounding box a
//! query segment may touch, and the caller's visitor does the exact ray-disc test (the beam
//! radiance estimate's gather, Jarosz et al. 2008, Sec. 4).

use std::any::Any;
use std::ffi::c_void;
use std::panic::{self, AssertUnwindSafe};
use std::ptr;

use crate::math::{Aabb, Ray};

use super::device::Device;
use super::error::{EmbreeError, RayError};
use super::ray;
use super::scene::OwnedScene;
use super::sys;

/// Counters from one [`DiscScene::visit`] query.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct VisitStats {
    /// How many times Embree called the intersect callback (= visitor calls).
    pub callbacks: u64,
}

/// An Embree BVH over photon-disc bounding boxes (one user primitive per box, prim id = index);
/// committed, immutable, queried from any number of threads.
pub struct DiscScene {
    scene: OwnedScene,
    /// The boxes the bounds callback reads through `geometryUserPtr`. Boxed so that their heap
    /// address stays fixed when the `DiscScene` moves; declared after `scene` so the scene is
    /// released first.
    bounds: Box<[Aabb]>,
}

// SAFETY: committed before it is handed out and never modified; Embree allows concurrent
// rtcIntersect1 on a committed scene; the per-query state lives in each call's own context.
unsafe impl Send for DiscScene {}
// SAFETY: as above.
unsafe impl Sync for DiscScene {}

impl std::fmt::Debug for DiscScene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DiscScene")
            .field("discs", &self.bounds.len())
            .finish_non_exhaustive()
    }
}

/// `RTCIntersectContext` extended with the per-query state the intersect callback needs.
/// `repr(C)` with the Embree context FIRST, so the `*mut RTCIntersectContext` Embree hands the
/// callback is also a pointer to this whole struct.
#[repr(C)]
struct VisitContext<'v, 'f> {
    base: sys::RTCIntersectContext,
    /// A thin pointer to the caller's fat `&mut dyn FnMut`.
    visitor: *mut &'v mut (dyn FnMut(u32) + 'f),
    callbacks: u64,
    /// A panic caught in the visitor, re-raised after `rtcIntersect1` returns.
    panic: Option<Box<dyn Any + Send + 'static>>,
}

/// Embree's bounds callback: copies box `primID` out of the array at `geometryUserPtr`.
/// (In Embree 3.13.5 `RTCBoundsFunctionArguments` has no separate `userPtr`.)
unsafe extern "C" fn disc_bounds(args: *const sys::RTCBoundsFunctionArguments) {
    // SAFETY: Embree passes valid arguments for the duration of the call; `geometryUserPtr`
    // is `DiscScene::bounds.as_ptr()` (set in `DiscScene::new`, alive while the scene is), and
    // Embree only asks for prim ids below the primitive count, which is `bounds.len()`.
    unsafe {
        let args = &*args;
        let b = *(args.geometryUserPtr as *const Aabb).add(args.primID as usize);
        *args.bounds_o = sys::RTCBounds {
            lower_x: b.min.x,
            lower_y: b.min.y,
            lower_z: b.min.z,
            upper_x: b.max.x,
            upper_y: b.max.y,
            upper_z: b.max.z,
            ..Default::default()
        };
    }
}

/// Embree's intersect callback: calls the visitor and reports NO hit (tfar and the hit record
/// stay untouched), so traversal goes on and reaches every overlapping primitive.
unsafe extern "C" fn disc_intersect(args: *const sys::RTCIntersectFunctionNArguments) {
    // SAFETY: Embree passes valid arguments; `valid` has `N` lanes.
    let args = unsafe { &*args };
    // Only `rtcIntersect1` is used, so N == 1; anything else is not a query of ours.
    // SAFETY: for N == 1, `valid` points at one int.
    if args.N != 1 || unsafe { *args.valid } == 0 {
        return;
    }
    // SAFETY: every rtcIntersect1 on a DiscScene passes a `VisitContext` (see `visit`), whose
    // first field is the RTCIntersectContext Embree hands back here; nothing else accesses it
    // while rtcIntersect1 runs.
    let context = unsafe { &mut *(args.context as *mut VisitContext) };
    if context.panic.is_some() {
        // The visitor already panicked for this query; do not call it again.
        return;
    }
    context.callbacks += 1;
    let prim_id = args.primID;
    // SAFETY: `visitor` points at the `&mut dyn FnMut` borrowed by `visit`, which outlives the
    // rtcIntersect1 call this callback runs inside.
    let visitor = unsafe { &mut **context.visitor };
    // A panic must not unwind through Embree's C++ frames: catch it and re-raise it later.
    if let Err(payload) = panic::catch_unwind(AssertUnwindSafe(|| visitor(prim_id))) {
        context.panic = Some(payload);
    }
}

/// Occlusion callback: never used by `DiscScene` queries; it reports nothing.
unsafe extern "C" fn disc_occluded(_args: *const sys::RTCOccludedFunctionNArguments) {}

fn check_bounds(bounds: &[Aabb]) -> Result<(), EmbreeError> {
    for (index, b) in bounds.iter().enumerate() {
        for value in b.min.to_array().into_iter().chain(b.max.to_array()) {
            if !ray::coordinate_in_range(value) {
                let what = format!("disc bounds {index}");
                return Err(EmbreeError::BadCoordinate { what, value });
            }
        }
        if b.is_empty() {
            return Err(EmbreeError::EmptyBounds { index });
        }
    }
    Ok(())
}

impl DiscScene {
    /// Builds the BVH with one user primitive per box; the prim id of a box is its index.
    /// Boxes must be finite (magnitude at most 1e18) and non-empty; an empty list is valid.
    pub fn new(device: &Device, bounds: &[Aabb]) -> Result<DiscScene, EmbreeError> {
        let count = u32::try_from(bounds.len()).map_err(|_| EmbreeError::TooMany {
            what: String::from("disc bounds"),
            count: bounds.len(),
        })?;
        check_bounds(bounds)?;
        let bounds: Box<[Aabb]> = bounds.into();
        // Not robust: the visitor does the exact disc test, so traversal only has to reach
        // the boxes, and robust traversal would slow the gather it is benchmarked against.
        let scene = OwnedScene::new(device, false)?;
        if count > 0 {
            // SAFETY: live device; USER is a valid geometry type.
            let geometry =
                unsafe { sys::rtcNewGeometry(device.raw(), sys::RTC_GEOMETRY_TYPE_USER) };
            device.check_new("rtcNewGeometry", geometry)?;
            // SAFETY: live, unattached geometry. The user pointer is the boxed slice, whose heap
            // address is stable and which lives as long as the scene (field order of DiscScene).
            unsafe {
                sys::rtcSetGeometryUserPrimitiveCount(geometry, count);
                sys::rtcSetGeometryUserData(geometry, bounds.as_ptr() as *mut c_void);
                sys::rtcSetGeometryBoundsFunction(geometry, Some(disc_bounds), ptr::null_mut());
                sys::rtcSetGeometryIntersectFunction(geometry, Some(disc_intersect));
                sys::rtcSetGeometryOccludedFunction(geometry, Some(disc_occluded));
            }
            if let Err(e) = device.check("rtcSetGeometryUserPrimitiveCount") {
                // SAFETY: the only reference to the unattached geometry.
                unsafe { sys::rtcReleaseGeometry(geometry) };
                return Err(e);
            }
            scene.attach(geometry, 0)?;
        }
        scene.commit()?;
        Ok(DiscScene { scene, bounds })
    }

    /// Number of discs (boxes) in the scene.
    pub fn len(&self) -> usize {
        self.bounds.len()
    }

    /// Whether the scene has no discs.
    pub fn is_empty(&self) -> bool {
        self.bounds.is_empty()
    }

    /// Calls `visit(prim_id)` once for every primitive whose bounds Embree's traversal reaches
    /// for the segment `[tmin, tmax]` of `ray`: a superset of the boxes the segment overlaps.
    /// The visitor does the exact disc test itself. A panic in the visitor is re-raised here,
    /// after Embree has returned.
    pub fn visit(
        &self,
        ray: &Ray,
        tmin: f32,
        tmax: f32,
        visit: &mut dyn FnMut(u32),
    ) -> Result<VisitStats, RayError> {
        ray::validate(ray, tmin, tmax)?;
        let mut visitor = visit;
        let mut context = VisitContext {
            base: sys::rtcInitIntersectContext(),
            visitor: &mut visitor,
            callbacks: 0,
            panic: None,
        };
        let mut ray_hit = ray::to_rtc_ray_hit(ray, tmin, tmax);
        // SAFETY: committed scene; validated ray; `context` is a VisitContext whose first field
        // is the RTCIntersectContext, as the callback expects, and it and `visitor` outlive the
        // call. The callback never unwinds.
        unsafe {
            sys::rtcIntersect1(
                self.scene.raw,
                &mut context as *mut VisitContext as *mut sys::RTCIntersectContext,
                &mut ray_hit,
            )
        };
        if let Some(payload) = context.panic.take() {
            panic::resume_unwind(payload);
        }
        Ok(VisitStats {
            callbacks: context.callbacks,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Vec3;

    /// A small PCG-free LCG so the test does not depend on the rng module's API.
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 40) as f32 / (1u64 << 24) as f32
        }
        fn vec(&mut self) -> Vec3 {
            Vec3::new(self.next(), self.next(), self.next())
        }
    }

    fn random_boxes(n: usize, rng: &mut Lcg) -> Vec<Aabb> {
        (0..n)
            .map(|_| {
                let c = rng.vec() * 10.0;
                let r = 0.05 + 0.3 * rng.next();
                Aabb::new(c - Vec3::splat(r), c + Vec3::splat(r))
            })
            .collect()
    }

    #[test]
    fn visits_a_superset_of_overlapped_boxes_each_once() {
        let mut rng = Lcg(7);
        let boxes = random_boxes(1000, &mut rng);
        let device = Device::new().unwrap();
        let scene = DiscScene::new(&device, &boxes).unwrap();
        assert_eq!(scene.len(), 1000);
        let mut total_true = 0;
        for query in 0..300 {
            let origin = rng.vec() * 12.0 - Vec3::ONE;
            let mut dir = rng.vec() * 2.0 - Vec3::ONE;
            if query % 10 == 0 {
                dir.y = 0.0; // axis-parallel rays exercise the slab test's special case
            }
            let ray = Ray::new(origin, dir);
            let (tmin, tmax) = if query % 3 == 0 {
                (0.0, f32::INFINITY)
            } else {
                (0.5 * rng.next(), 0.5 + 4.0 * rng.next())
            };
            let mut counts = vec![0u32; boxes.len()];
            let stats = scene
                .visit(&ray, tmin, tmax, &mut |id| counts[id as usize] += 1)
                .unwrap();
            assert_eq!(
                stats.callbacks,
                counts.iter().map(|&c| u64::from(c)).sum::<u64>()
            );
            assert!(
                counts.iter().all(|&c| c <= 1),
                "a primitive was visited twice"
            );
            let inv = ray.dir.recip();
            for (id, b) in boxes.iter().enumerate() {
                if b.clip(&ray, inv, tmin, tmax).is_some() {
                    total_true += 1;
                    assert_eq!(
                        counts[id], 1,
                        "query {query}: box {id} overlaps but was not visited"
                    );
                }
            }
        }
        assert!(
            total_true > 100,
            "the test rays should overlap many boxes ({total_true})"
        );
    }

    #[test]
    fn empty_disc_scene_visits_nothing() {
        let device = Device::new().unwrap();
        let scene = DiscScene::new(&device, &[]).unwrap();
        assert!(scene.is_empty());
        let stats = scene
            .visit(
                &Ray::new(Vec3::ZERO, Vec3::X),
                0.0,
                f32::INFINITY,
                &mut |_| panic!("no discs"),
            )
            .unwrap();
        assert_eq!(stats.callbacks, 0);
    }

    #[test]
    fn bad_boxes_are_refused() {
        let device = Device::new().unwrap();
        assert!(matches!(
            DiscScene::new(&device, &[Aabb::EMPTY]),
            Err(EmbreeError::BadCoordinate { .. })
        ));
        let inverted = Aabb::new(Vec3::ONE, Vec3::ZERO);
        assert!(matches!(
            DiscScene::new(&device, &[inverted]),
            Err(EmbreeError::EmptyBounds { index: 0 })
        ));
        let nan = Aabb::new(Vec3::ZERO, Vec3::new(1.0, f32::NAN, 1.0));
        assert!(matches!(
            DiscScene::new(&device, &[nan]),
            Err(EmbreeError::BadCoordinate { .. })
        ));
    }

    #[test]
    fn visitor_panic_is_reraised_in_rust() {
        let device = Device::new().unwrap();
        let boxes = [
            Aabb::new(Vec3::ZERO, Vec3::ONE),
            Aabb::new(Vec3::splat(2.0), Vec3::splat(3.0)),
        ];
        let scene = DiscScene::new(&device, &boxes).unwrap();
        let ray = Ray::new(Vec3::splat(-1.0), Vec3::ONE);
        let mut calls = 0;
        let caught = panic::catch_unwind(AssertUnwindSafe(|| {
            scene.visit(&ray, 0.0, f32::INFINITY, &mut |id| {
                calls += 1;
                panic!("visitor failed on {id}");
            })
        }));
        let payload = caught.unwrap_err();
        let message = payload.downcast_ref::<String>().unwrap();
        assert!(message.starts_with("visitor failed on"), "{message}");
        assert_eq!(
            calls, 1,
            "the visitor is not called again after it panicked"
        );
        // The scene is still usable afterwards.
        let mut seen = Vec::new();
        scene
            .visit(&ray, 0.0, f32::INFINITY, &mut |id| seen.push(id))
            .unwrap();
        seen.sort_unstable();
        assert_eq!(seen, [0, 1]);
    }

    #[test]
    fn bad_rays_are_refused_without_aborting() {
        let device = Device::new().unwrap();
        let scene = DiscScene::new(&device, &[Aabb::new(Vec3::ZERO, Vec3::ONE)]).unwrap();
        let mut never = |_: u32| panic!("must not be called");
        let nan = Ray::new(Vec3::splat(f32::NAN), Vec3::X);
        assert_eq!(
            scene.visit(&nan, 0.0, 1.0, &mut never),
            Err(RayError::NonFinite)
        );
        let inf = Ray::new(Vec3::ZERO, Vec3::new(f32::NEG_INFINITY, 0.0, 0.0));
        assert_eq!(
            scene.visit(&inf, 0.0, 1.0, &mut never),
            Err(RayError::NonFinite)
        );
        let huge = Ray::new(Vec3::new(1e19, 0.0, 0.0), Vec3::X);
        assert!(matches!(
            scene.visit(&huge, 0.0, 1.0, &mut never),
            Err(RayError::HugeCoordinate { .. })
        ));
        let ok = Ray::new(Vec3::ZERO, Vec3::X);
        assert!(matches!(
            scene.visit(&ok, -0.5, 1.0, &mut never),
            Err(RayError::BadInterval { .. })
        ));
    }

    #[test]
    fn concurrent_visits_agree() {
        let mut rng = Lcg(99);
        let boxes = random_boxes(500, &mut rng);
        let device = Device::new().unwrap();
        let scene = DiscScene::new(&device, &boxes).unwrap();
        let rays: Vec<Ray> = (0..200)
            .map(|_| Ray::new(rng.vec() * 10.0, rng.vec() - Vec3::splat(0.5)))
            .collect();
        let run = || {
            rays.iter()
                .map(|r| {
                    let mut ids = Vec::new();
                    scene
                        .visit(r, 0.0, f32::INFINITY, &mut |id| ids.push(id))
                        .unwrap();
                    ids.sort_unstable();
                    ids
                })
                .collect::<Vec<_>>()
        };
        let (a, b) = std::thread::scope(|s| {
            let a = s.spawn(run);
            let b = s.spawn(run);
            (a.join().unwrap(), b.join().unwrap())
        });
        assert_eq!(a, b);
    }
}
