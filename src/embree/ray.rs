//! Ray validation and conversion to Embree's ray layout.

use crate::math::Ray;

use super::error::{RayError, MAX_COORDINATE};
use super::sys;

/// Whether a vertex or box coordinate is safe to hand to Embree: finite, magnitude at most
/// [`MAX_COORDINATE`].
pub(super) fn coordinate_in_range(value: f32) -> bool {
    value.is_finite() && value.abs() <= MAX_COORDINATE
}

/// Checks what Embree's asserting build checks (and a bit more), so that it never aborts:
/// finite origin and direction with components of magnitude at most [`MAX_COORDINATE`], a
/// non-zero direction, and `0 <= tmin <= tmax` with `tmin` finite (`tmax = +inf` is fine).
pub fn validate(ray: &Ray, tmin: f32, tmax: f32) -> Result<(), RayError> {
    // Every ray passes here before Embree sees it: the common case is one branch. (NaN fails
    // every comparison, so `magnitude <= MAX_COORDINATE` alone would not catch it: `max`
    // drops NaN operands.)
    let finite = ray.origin.is_finite() && ray.dir.is_finite();
    let magnitude = ray.origin.abs().max(ray.dir.abs()).max_element();
    let interval_ok = tmin.is_finite() && tmin >= 0.0 && !tmax.is_nan() && tmin <= tmax;
    if finite && magnitude <= MAX_COORDINATE && ray.dir != crate::math::Vec3::ZERO && interval_ok {
        return Ok(());
    }
    let components = ray.origin.to_array().into_iter().chain(ray.dir.to_array());
    for value in components.clone() {
        if !value.is_finite() {
            return Err(RayError::NonFinite);
        }
    }
    for value in components {
        if value.abs() > MAX_COORDINATE {
            return Err(RayError::HugeCoordinate { value });
        }
    }
    if ray.dir == crate::math::Vec3::ZERO {
        return Err(RayError::ZeroDirection);
    }
    Err(RayError::BadInterval { tmin, tmax })
}

/// A validated ray in Embree's layout: every id invalid, full mask, time 0.
pub(super) fn to_rtc_ray(ray: &Ray, tmin: f32, tmax: f32) -> sys::RTCRay {
    sys::RTCRay {
        org_x: ray.origin.x,
        org_y: ray.origin.y,
        org_z: ray.origin.z,
        tnear: tmin,
        dir_x: ray.dir.x,
        dir_y: ray.dir.y,
        dir_z: ray.dir.z,
        time: 0.0,
        tfar: tmax,
        mask: u32::MAX,
        id: 0,
        flags: 0,
    }
}

/// A validated ray plus an empty hit record, for `rtcIntersect1`.
pub(super) fn to_rtc_ray_hit(ray: &Ray, tmin: f32, tmax: f32) -> sys::RTCRayHit {
    let mut hit = sys::RTCHit {
        geomID: sys::RTC_INVALID_GEOMETRY_ID,
        primID: sys::RTC_INVALID_GEOMETRY_ID,
        ..Default::default()
    };
    for id in hit.instID.iter_mut() {
        *id = sys::RTC_INVALID_GEOMETRY_ID;
    }
    sys::RTCRayHit {
        ray: to_rtc_ray(ray, tmin, tmax),
        hit,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Vec3;

    fn ray(o: Vec3, d: Vec3) -> Ray {
        Ray::new(o, d)
    }

    #[test]
    fn accepts_ordinary_rays_and_infinite_tmax() {
        let r = ray(Vec3::ZERO, Vec3::X);
        assert_eq!(validate(&r, 0.0, f32::INFINITY), Ok(()));
        assert_eq!(validate(&r, 1.0, 1.0), Ok(()));
        let big = ray(Vec3::splat(1e18), Vec3::splat(-1e18));
        assert_eq!(validate(&big, 0.0, 1.0), Ok(()));
    }

    #[test]
    fn refuses_what_embree_would_abort_on() {
        let ok = ray(Vec3::ZERO, Vec3::X);
        let nan = ray(Vec3::new(f32::NAN, 0.0, 0.0), Vec3::X);
        assert_eq!(validate(&nan, 0.0, 1.0), Err(RayError::NonFinite));
        let inf = ray(Vec3::ZERO, Vec3::new(0.0, f32::INFINITY, 0.0));
        assert_eq!(validate(&inf, 0.0, 1.0), Err(RayError::NonFinite));
        let huge = ray(Vec3::new(0.0, 0.0, 1e19), Vec3::X);
        assert_eq!(
            validate(&huge, 0.0, 1.0),
            Err(RayError::HugeCoordinate { value: 1e19 })
        );
        let zero = ray(Vec3::ZERO, Vec3::ZERO);
        assert_eq!(validate(&zero, 0.0, 1.0), Err(RayError::ZeroDirection));
        assert!(matches!(
            validate(&ok, -1.0, 1.0),
            Err(RayError::BadInterval { .. })
        ));
        assert!(matches!(
            validate(&ok, f32::NAN, 1.0),
            Err(RayError::BadInterval { .. })
        ));
        assert!(matches!(
            validate(&ok, 0.0, f32::NAN),
            Err(RayError::BadInterval { .. })
        ));
        assert!(matches!(
            validate(&ok, 2.0, 1.0),
            Err(RayError::BadInterval { .. })
        ));
        let bad = validate(&ok, f32::INFINITY, f32::INFINITY);
        assert!(matches!(bad, Err(RayError::BadInterval { .. })));
    }
}
