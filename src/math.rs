//! Geometric primitives shared by every stage: rays, boxes, orthonormal frames, the
//! ray-triangle hit.
//!
//! Geometry is f32 (Embree's precision); sums over many contributions are f64 at their use site.

mod elementary;

pub use elementary::{
    acos, asin, atan, atan2, cbrt, cos, exp, exp2, hypot, ln, log10, log2, powf, sin, sin_cos, tan,
    Real,
};
use glam::{DMat4, DVec4, Quat};
pub use glam::{DVec3, Vec3};

/// `sin` and `cos` of `degrees`, exact at multiples of 90.
fn sin_cos_deg(degrees: f64) -> (f64, f64) {
    let quarter = degrees / 90.0;
    if quarter == quarter.round() && quarter.abs() < 1e15 {
        return match (quarter as i64).rem_euclid(4) {
            0 => (0.0, 1.0),
            1 => (1.0, 0.0),
            2 => (0.0, -1.0),
            _ => (-1.0, 0.0),
        };
    }
    sin_cos(degrees.to_radians())
}

/// Right-handed rotation by `degrees` about `axis` (normalised here): Rodrigues' formula
/// `R = c I + s [a]x + (1 - c) a a^T`, in f64, exact at whole multiples of 90 degrees (so a
/// quarter turn maps axes onto axes without a 6e-17 residue) and computed with
/// [`sin_cos`], so the same on every CPU.
pub fn rotation_degrees(axis: DVec3, degrees: f64) -> DMat4 {
    let a = axis.normalize();
    let (s, c) = sin_cos_deg(degrees);
    let t = 1.0 - c;
    DMat4::from_cols(
        DVec4::new(
            t * a.x * a.x + c,
            t * a.x * a.y + s * a.z,
            t * a.x * a.z - s * a.y,
            0.0,
        ),
        DVec4::new(
            t * a.x * a.y - s * a.z,
            t * a.y * a.y + c,
            t * a.y * a.z + s * a.x,
            0.0,
        ),
        DVec4::new(
            t * a.x * a.z + s * a.y,
            t * a.y * a.z - s * a.x,
            t * a.z * a.z + c,
            0.0,
        ),
        DVec4::W,
    )
}

/// The unit quaternion of a right-handed rotation by `radians` about the unit `axis`:
/// `(axis sin(a/2), cos(a/2))`, glam's `Quat::from_axis_angle` with [`sin_cos`] (glam's
/// own calls the system libm).
pub fn quat_from_axis_angle(axis: Vec3, radians: f32) -> Quat {
    let (s, c) = sin_cos(0.5 * radians);
    let v = axis * s;
    Quat::from_xyzw(v.x, v.y, v.z, c)
}

/// Linear RGB radiance, power or coefficient triple.
pub type Rgb = Vec3;

/// A ray `o + t d`. `dir` need not be unit length unless a function says so.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    pub origin: Vec3,
    pub dir: Vec3,
}

impl Ray {
    pub fn new(origin: Vec3, dir: Vec3) -> Ray {
        Ray { origin, dir }
    }

    /// The point at parameter `t`.
    pub fn at(&self, t: f32) -> Vec3 {
        self.origin + self.dir * t
    }
}

/// An axis-aligned box. The empty box has `min = +inf`, `max = -inf`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub min: Vec3,
    pub max: Vec3,
}

impl Aabb {
    pub const EMPTY: Aabb = Aabb {
        min: Vec3::splat(f32::INFINITY),
        max: Vec3::splat(f32::NEG_INFINITY),
    };

    pub fn new(min: Vec3, max: Vec3) -> Aabb {
        Aabb { min, max }
    }

    pub fn is_empty(&self) -> bool {
        self.min.cmpgt(self.max).any()
    }

    pub fn grow_point(&mut self, p: Vec3) {
        self.min = self.min.min(p);
        self.max = self.max.max(p);
    }

    pub fn union(&self, o: &Aabb) -> Aabb {
        Aabb::new(self.min.min(o.min), self.max.max(o.max))
    }

    pub fn contains(&self, p: Vec3) -> bool {
        p.cmpge(self.min).all() && p.cmple(self.max).all()
    }

    /// Whether `o` lies inside this box (faces may touch).
    pub fn holds(&self, o: &Aabb) -> bool {
        self.min.cmple(o.min).all() && self.max.cmpge(o.max).all()
    }

    pub fn overlaps(&self, o: &Aabb) -> bool {
        self.min.cmplt(o.max).all() && o.min.cmplt(self.max).all()
    }

    pub fn diagonal(&self) -> Vec3 {
        self.max - self.min
    }

    /// Slab test: the parameter interval `[t0, t1]` of `ray` inside the closed box, clipped to
    /// `[tmin, tmax]`, or `None` when the ray misses. `inv_dir` is `1 / ray.dir` per axis.
    #[inline]
    pub fn clip(&self, ray: &Ray, inv_dir: Vec3, tmin: f32, tmax: f32) -> Option<(f32, f32)> {
        let mut t0 = tmin;
        let mut t1 = tmax;
        for axis in 0..3 {
            let o = ray.origin[axis];
            if ray.dir[axis] == 0.0 {
                // A ray parallel to the slab: 0 * inf would be NaN, so decide by position.
                if o < self.min[axis] || o > self.max[axis] {
                    return None;
                }
                continue;
            }
            let a = (self.min[axis] - o) * inv_dir[axis];
            let b = (self.max[axis] - o) * inv_dir[axis];
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
        (t0 <= t1).then_some((t0, t1))
    }
}

/// Where a ray meets the plane of a triangle: the ray parameter, the barycentrics and the
/// unnormalised geometric normal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriangleHit {
    /// The hit point is `ray.origin + t * ray.dir`.
    pub t: f64,
    /// Barycentric coordinate of vertex 1: the point is `(1 - u - v) p0 + u p1 + v p2`.
    pub u: f64,
    /// Barycentric coordinate of vertex 2.
    pub v: f64,
    /// `(p1 - p0) x (p2 - p0)`: faces the side from which the vertices run counter-clockwise.
    pub ng: DVec3,
}

/// The ray-triangle hit of Moller & Trumbore (1997), eq. 5, in f64 from the f32 inputs:
/// with `e1 = p1 - p0`, `e2 = p2 - p0`, `s = o - p0` and `det = e1 . (d x e2)`,
/// `t = e2 . (s x e1) / det`, `u = s . (d x e2) / det`, `v = d . (s x e1) / det`
/// (multiplied by one reciprocal of `det`).
///
/// It does not decide whether the ray passes inside the triangle (the caller knows that, e.g.
/// from Embree): it only computes where. Every step is one correctly rounded IEEE-754
/// operation (f32 differences are exact in f64, no fused multiply-add, no approximate
/// reciprocal), so the result has the same bits on every CPU; Embree's own `t`, which its
/// SSE, AVX2 and AVX-512 kernels round differently, never reaches the renderer
/// (docs/determinism.md). `None` when the ray is parallel to the plane or the triangle is
/// degenerate.
pub fn ray_triangle(ray: &Ray, p: [Vec3; 3]) -> Option<TriangleHit> {
    let [p0, p1, p2] = p.map(|v| v.as_dvec3());
    let (o, d) = (ray.origin.as_dvec3(), ray.dir.as_dvec3());
    let (e1, e2) = (p1 - p0, p2 - p0);
    let pv = d.cross(e2);
    let det = e1.dot(pv);
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let s = o - p0;
    let qv = s.cross(e1);
    let inv_det = 1.0 / det;
    let hit = TriangleHit {
        t: e2.dot(qv) * inv_det,
        u: s.dot(pv) * inv_det,
        v: d.dot(qv) * inv_det,
        ng: e1.cross(e2),
    };
    (hit.t.is_finite() && hit.u.is_finite() && hit.v.is_finite()).then_some(hit)
}

/// An orthonormal basis with `n` as its third axis (Duff et al. 2017, "Building an
/// Orthonormal Basis, Revisited"): branch-free and exact for every unit `n`.
#[derive(Clone, Copy, Debug)]
pub struct Frame {
    pub s: Vec3,
    pub t: Vec3,
    pub n: Vec3,
}

impl Frame {
    pub fn from_normal(n: Vec3) -> Frame {
        let sign = 1.0f32.copysign(n.z);
        let a = -1.0 / (sign + n.z);
        let b = n.x * n.y * a;
        let s = Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x);
        let t = Vec3::new(b, sign + n.y * n.y * a, -n.y);
        Frame { s, t, n }
    }

    pub fn to_world(&self, v: Vec3) -> Vec3 {
        self.s * v.x + self.t * v.y + self.n * v.z
    }

    pub fn to_local(&self, v: Vec3) -> Vec3 {
        Vec3::new(v.dot(self.s), v.dot(self.t), v.dot(self.n))
    }
}

/// Luminance-like scalar for Russian roulette and importance decisions.
pub fn max_component(c: Rgb) -> f32 {
    c.max_element()
}

/// Mean of the three channels.
pub fn average(c: Rgb) -> f32 {
    (c.x + c.y + c.z) / 3.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_is_orthonormal_for_awkward_normals() {
        for n in [
            Vec3::Z,
            -Vec3::Z,
            Vec3::X,
            Vec3::new(0.0, 0.0, -0.999_999).normalize(),
            Vec3::new(1e-8, -1e-8, -1.0).normalize(),
            Vec3::new(0.3, -0.4, 0.866).normalize(),
        ] {
            let f = Frame::from_normal(n);
            assert!((f.s.length() - 1.0).abs() < 1e-5);
            assert!((f.t.length() - 1.0).abs() < 1e-5);
            assert!(f.s.dot(f.t).abs() < 1e-5);
            assert!(f.s.dot(n).abs() < 1e-5);
            assert!(f.t.dot(n).abs() < 1e-5);
            let v = Vec3::new(0.2, -0.7, 0.5);
            assert!((f.to_local(f.to_world(v)) - v).length() < 1e-5);
        }
    }

    #[test]
    fn ray_triangle_gives_t_barycentrics_and_normal() {
        let tri = [
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::new(2.0, 0.0, 1.0),
            Vec3::new(0.0, 4.0, 1.0),
        ];
        // Through (0.5, 1, 1) = p0 + 0.25 e1 + 0.25 e2, from z = 3 with a non-unit direction.
        let ray = Ray::new(Vec3::new(0.5, 1.0, 3.0), Vec3::new(0.0, 0.0, -0.5));
        let hit = ray_triangle(&ray, tri).unwrap();
        assert_eq!((hit.t, hit.u, hit.v), (4.0, 0.25, 0.25));
        assert_eq!(hit.ng, DVec3::new(0.0, 0.0, 8.0));
        // From below, the same point; the normal does not depend on the ray.
        let up = Ray::new(Vec3::new(0.5, 1.0, -1.0), Vec3::Z);
        let hit = ray_triangle(&up, tri).unwrap();
        assert_eq!((hit.t, hit.u, hit.v, hit.ng.z), (2.0, 0.25, 0.25, 8.0));
        // Outside the triangle it still reports where the plane is met (the caller decides).
        let beside = Ray::new(Vec3::new(3.0, 3.0, 2.0), -Vec3::Z);
        let hit = ray_triangle(&beside, tri).unwrap();
        assert_eq!((hit.t, hit.u, hit.v), (1.0, 1.5, 0.75));
        // Parallel to the plane, or a degenerate triangle: no answer.
        let along = Ray::new(Vec3::new(0.5, 1.0, 3.0), Vec3::X);
        assert_eq!(ray_triangle(&along, tri), None);
        assert_eq!(
            ray_triangle(&ray, [Vec3::ZERO, Vec3::X, Vec3::X * 2.0]),
            None
        );
    }

    #[test]
    fn ray_triangle_is_accurate_far_from_the_origin() {
        // A ray from 1e6 away at a grazing slope of 1e-3, where f32 Moller-Trumbore keeps few
        // digits of t.
        let tri = [
            Vec3::new(-1.0, -1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        ];
        let ray = Ray::new(Vec3::new(-1.0e6, 0.0, 1.0e3), Vec3::new(1.0, 0.0, -1.0e-3));
        let hit = ray_triangle(&ray, tri).unwrap();
        // Exactly: z = 1e3 - t 1e-3 (in f32 inputs) = 0 at t = 1e3 / f32(1e-3).
        let exact = 1.0e3 / f64::from(1.0e-3f32);
        assert!(
            (hit.t - exact).abs() <= 1e-9 * exact,
            "{} vs {exact}",
            hit.t
        );
    }

    #[test]
    fn slab_clip_handles_axis_parallel_rays() {
        let b = Aabb::new(Vec3::ZERO, Vec3::ONE);
        let r = Ray::new(Vec3::new(0.5, 0.5, -1.0), Vec3::Z);
        let (t0, t1) = b.clip(&r, r.dir.recip(), 0.0, f32::INFINITY).unwrap();
        assert!((t0 - 1.0).abs() < 1e-6 && (t1 - 2.0).abs() < 1e-6);
        let miss = Ray::new(Vec3::new(1.5, 0.5, -1.0), Vec3::Z);
        assert!(b
            .clip(&miss, miss.dir.recip(), 0.0, f32::INFINITY)
            .is_none());
    }
}
