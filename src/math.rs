//! Geometric primitives shared by every stage: rays, boxes, orthonormal frames.
//!
//! Geometry is f32 (Embree's precision); sums over many contributions are f64 at their use site.

pub use glam::{DVec3, Vec3};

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
