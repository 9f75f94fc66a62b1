//! The perspective camera exactly as `../shared/scene-format.md` defines it.

use crate::math::{tan, Ray, Vec3};
use crate::scene::CameraDesc;

/// Pinhole camera: `f = normalize(to - from)`, `r = normalize(f x up)`, `u = r x f`; the ray
/// through image-plane point `(px, py)` has direction `normalize(f + sx r + sy u)` with
/// `sx = (2 px / W - 1) tan(fov/2) W/H` and `sy = (1 - 2 py / H) tan(fov/2)`.
#[derive(Clone, Debug)]
pub struct Camera {
    origin: Vec3,
    forward: Vec3,
    right: Vec3,
    up: Vec3,
    width: f32,
    height: f32,
    tan_half_fov: f32,
}

impl Camera {
    /// `desc` must be validated (from != to, up not parallel to the view direction).
    pub fn new(desc: &CameraDesc, width: u32, height: u32) -> Camera {
        let forward = (desc.to - desc.from).normalize();
        let right = forward.cross(desc.up).normalize();
        let up = right.cross(forward);
        Camera {
            origin: desc.from,
            forward,
            right,
            up,
            width: width as f32,
            height: height as f32,
            tan_half_fov: tan(desc.fov_deg.to_radians() * 0.5),
        }
    }

    /// The camera ray through image-plane point `(px, py)` (pixel `(i, j)` covers
    /// `[i, i+1) x [j, j+1)`), with a unit direction.
    pub fn ray(&self, px: f32, py: f32) -> Ray {
        let sx = (2.0 * px / self.width - 1.0) * self.tan_half_fov * self.width / self.height;
        let sy = (1.0 - 2.0 * py / self.height) * self.tan_half_fov;
        let dir = (self.forward + sx * self.right + sy * self.up).normalize();
        Ray::new(self.origin, dir)
    }

    /// The image-plane point `(px, py)` whose ray passes through `p` (the inverse of
    /// [`ray`](Self::ray)), or `None` when `p` is not in front of the camera.
    pub fn project(&self, p: Vec3) -> Option<(f32, f32)> {
        let d = p - self.origin;
        let z = d.dot(self.forward);
        if z <= 0.0 || !z.is_finite() {
            return None;
        }
        let sx = d.dot(self.right) / z;
        let sy = d.dot(self.up) / z;
        let px = (sx / (self.tan_half_fov * self.width / self.height) + 1.0) * 0.5 * self.width;
        let py = (1.0 - sy / self.tan_half_fov) * 0.5 * self.height;
        Some((px, py))
    }

    pub fn position(&self) -> Vec3 {
        self.origin
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::acos;

    fn desc() -> CameraDesc {
        CameraDesc {
            from: Vec3::new(0.0, 1.0, -5.0),
            to: Vec3::new(0.0, 1.0, 0.0),
            up: Vec3::Y,
            fov_deg: 40.0,
        }
    }

    #[test]
    fn centre_ray_looks_at_target() {
        let cam = Camera::new(&desc(), 640, 480);
        let r = cam.ray(320.0, 240.0);
        assert!((r.dir - Vec3::Z).length() < 1e-6);
        assert_eq!(r.origin, Vec3::new(0.0, 1.0, -5.0));
    }

    #[test]
    fn project_inverts_ray() {
        let cam = Camera::new(&desc(), 200, 100);
        for (px, py) in [(0.0, 0.0), (37.25, 81.5), (199.0, 3.0)] {
            let r = cam.ray(px, py);
            let (x, y) = cam.project(r.origin + 7.0 * r.dir).unwrap();
            assert!(
                (x - px).abs() < 1e-3 && (y - py).abs() < 1e-3,
                "{x},{y} vs {px},{py}"
            );
        }
        assert_eq!(cam.project(Vec3::new(0.0, 1.0, -6.0)), None);
    }

    #[test]
    fn corners_follow_the_contract() {
        // Right-handed: f = +z, up = +y => r = f x up = -x. Top-left pixel corner (0,0) has
        // sx = -tan(fov/2) W/H (towards -r = +x) and sy = +tan(fov/2) (up).
        let cam = Camera::new(&desc(), 200, 100);
        let t = tan((20.0f32).to_radians());
        let r = cam.ray(0.0, 0.0);
        let expect = (Vec3::Z + (-t * 2.0) * Vec3::NEG_X + t * Vec3::Y).normalize();
        assert!(
            (r.dir - expect).length() < 1e-6,
            "{:?} vs {:?}",
            r.dir,
            expect
        );
        // Vertical field of view: the top edge centre ray makes fov/2 with the axis.
        let top = cam.ray(100.0, 0.0);
        assert!((acos(top.dir.dot(Vec3::Z)).to_degrees() - 20.0).abs() < 1e-3);
    }
}
