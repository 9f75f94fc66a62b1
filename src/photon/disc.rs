//! The photon-disc test of the beam radiance estimate (Jarosz et al. 2008, eq. 14): photon `i`
//! is a disc of radius `r_i` centred on `x_i` and facing the ray, so a ray segment gathers it
//! when the photon projects inside the segment and lies within `r_i` of the ray's line.
//!
//! Every gathering backend (BBH, Embree, brute force) calls [`disc_hit`], so all of them agree
//! on which photons a segment gathers, boundary cases included.

use crate::math::Vec3;

/// Where a ray gathers a photon disc: the ray parameter `t` of the photon's projection onto the
/// ray and the squared distance `d2` of the photon from the ray's line (world units squared).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DiscHit {
    pub t: f32,
    pub d2: f32,
}

/// A gathered disc as the beam gather stores it: the photon's slot and its [`DiscHit`], 12
/// bytes with no padding, so a slice of them is a plain array of 32-bit words that the
/// vectorised disc test writes one record per 16-byte store (each store's fourth lane is
/// overwritten by the next record; measured: see docs/benchmarks.md).
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct Gathered {
    pub slot: u32,
    pub t: f32,
    pub d2: f32,
}

impl Gathered {
    /// The record of photon `slot` gathered at `hit`.
    #[inline]
    pub fn new(slot: u32, hit: DiscHit) -> Gathered {
        Gathered {
            slot,
            t: hit.t,
            d2: hit.d2,
        }
    }

    /// Where the segment gathered it.
    #[inline(always)]
    pub fn hit(self) -> DiscHit {
        DiscHit {
            t: self.t,
            d2: self.d2,
        }
    }
}

/// A ray segment `[tmin, tmax]` (unit direction `w`) gathers photon `x` when
/// `t = (x - o) . w` lies in the OPEN interval `(tmin, tmax)` and its distance from the ray's
/// line is below `r`: `d2 = |v - w t|^2 < r2` with `v = x - o`.
///
/// `d2` is computed from the perpendicular vector `v - w t`, never as `|v|^2 - t^2`: that
/// difference of two large squares loses all precision for photons far along the ray.
/// A zero-length segment (`tmin >= tmax`) gathers nothing; NaN inputs gather nothing.
#[inline]
pub fn disc_hit(origin: Vec3, w: Vec3, tmin: f32, tmax: f32, x: Vec3, r2: f32) -> Option<DiscHit> {
    let v = x - origin;
    let t = v.dot(w);
    if !(t > tmin && t < tmax) {
        return None;
    }
    let perp = v - w * t;
    let d2 = perp.length_squared();
    (d2 < r2).then_some(DiscHit { t, d2 })
}

/// [`disc_hit`]'s projection lane by lane over four points `[x, y, z]`: the ray parameter `t`
/// of each point's projection onto the line `o + t w` (unit `w`) and its squared distance
/// `d2` from it, `o` and `w` splat over the lanes. The same expressions in the same order as
/// `disc_hit` (`wide` fuses nothing, nor do glam's Vec3 ops), so every lane rounds exactly as
/// the scalar test does. Shared by the beam gather's disc test and the BBH's quad spheres.
#[inline(always)]
pub fn project_lanes(
    p: [wide::f32x4; 3],
    o: [wide::f32x4; 3],
    w: [wide::f32x4; 3],
) -> (wide::f32x4, wide::f32x4) {
    let [x, y, z] = p;
    let (vx, vy, vz) = (x - o[0], y - o[1], z - o[2]);
    let t = vx * w[0] + vy * w[1] + vz * w[2];
    let (px, py, pz) = (vx - w[0] * t, vy - w[1] * t, vz - w[2] * t);
    (t, px * px + py * py + pz * pz)
}

#[cfg(test)]
mod tests {
    use super::*;

    const O: Vec3 = Vec3::ZERO;

    #[test]
    fn photon_in_front_within_radius_is_gathered() {
        let hit = disc_hit(O, Vec3::X, 0.0, 10.0, Vec3::new(3.0, 0.1, 0.0), 0.04).unwrap();
        assert_eq!(hit.t, 3.0);
        assert!((hit.d2 - 0.01).abs() < 1e-7);
        assert!(disc_hit(O, Vec3::X, 0.0, 10.0, Vec3::new(3.0, 0.3, 0.0), 0.04).is_none());
        // The disc's rim is not part of it.
        assert!(disc_hit(O, Vec3::X, 0.0, 10.0, Vec3::new(3.0, 0.5, 0.0), 0.25).is_none());
    }

    #[test]
    fn photons_behind_the_origin_are_not_gathered() {
        assert!(disc_hit(O, Vec3::X, 0.0, 10.0, Vec3::new(-0.5, 0.0, 0.0), 1.0).is_none());
        assert!(disc_hit(
            O,
            Vec3::X,
            0.0,
            f32::INFINITY,
            Vec3::new(-1e-6, 0.0, 0.0),
            1.0
        )
        .is_none());
    }

    #[test]
    fn photons_projecting_beyond_tmax_are_not_gathered() {
        assert!(disc_hit(O, Vec3::X, 0.0, 2.0, Vec3::new(2.5, 0.0, 0.0), 1.0).is_none());
        // Exactly at tmax: open interval.
        assert!(disc_hit(O, Vec3::X, 0.0, 2.0, Vec3::new(2.0, 0.0, 0.0), 1.0).is_none());
        assert!(disc_hit(O, Vec3::X, 0.0, 2.0, Vec3::new(1.999, 0.0, 0.0), 1.0).is_some());
    }

    #[test]
    fn ray_starting_inside_a_disc_gathers_it_when_t_exceeds_tmin() {
        let x = Vec3::new(0.1, 0.05, 0.0);
        assert!(disc_hit(O, Vec3::X, 0.0, 1.0, x, 0.25).is_some());
        assert!(disc_hit(O, Vec3::X, 0.2, 1.0, x, 0.25).is_none());
        assert!(disc_hit(O, -Vec3::X, 0.0, 1.0, x, 0.25).is_none());
    }

    #[test]
    fn zero_length_segments_gather_nothing() {
        let x = Vec3::new(1.0, 0.0, 0.0);
        assert!(disc_hit(O, Vec3::X, 1.0, 1.0, x, 1.0).is_none());
        assert!(disc_hit(O, Vec3::X, 0.5, 0.5, x, 100.0).is_none());
        assert!(disc_hit(O, Vec3::X, 0.0, 0.0, Vec3::ZERO, 1.0).is_none());
    }

    #[test]
    fn distance_is_accurate_far_along_the_ray() {
        // |v|^2 - t^2 would be 1e8 - 1e8: catastrophic. The perpendicular form keeps it.
        let w = Vec3::new(1.0, 0.0, 0.0);
        let hit = disc_hit(O, w, 0.0, f32::INFINITY, Vec3::new(1.0e4, 1e-3, 0.0), 1.0).unwrap();
        assert!((hit.d2 - 1e-6).abs() < 1e-9, "d2 = {}", hit.d2);
    }
}
