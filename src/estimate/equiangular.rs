//! Equiangular sampling (Kulla & Fajardo 2012, "Importance Sampling Techniques for Path
//! Tracing in Participating Media"): distances along a ray segment drawn in proportion to the
//! inverse squared distance to a point (a light, or a sampled point of one).
//!
//! With `t0` the point's projection on the ray and `h` its distance from it, the substitution
//! `t = t0 + h tan(theta)` makes `dt / (h^2 + (t - t0)^2) = dtheta / h`, so `theta` uniform on
//! `[theta_a, theta_b]` (the angles of the segment's ends) gives
//! `pdf(t) = h / ((theta_b - theta_a) (h^2 + (t - t0)^2))`: exactly proportional to `1 / d^2`,
//! the singular factor of single scattering near a light. In f64: `h` may be tiny next to `t`.

use crate::math::{Ray, Vec3};

/// A ray segment `[ta, tb]` (unit direction; `tb` may be infinite) to sample distances on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EquiangularSegment {
    pub ray: Ray,
    pub ta: f32,
    pub tb: f32,
}

/// The segment's geometry with respect to one point.
struct Frame {
    t0: f64,
    h: f64,
    theta_a: f64,
    theta_b: f64,
}

impl EquiangularSegment {
    fn frame(&self, point: Vec3) -> Option<Frame> {
        let o = self.ray.origin.as_dvec3();
        let w = self.ray.dir.as_dvec3();
        let v = point.as_dvec3() - o;
        let t0 = v.dot(w);
        let h = (v - w * t0).length();
        // A segment through the point has no equiangular density (it would be a delta);
        // distance sampling alone covers that set of rays of measure zero.
        if !(h > 1e-9 * (1.0 + t0.abs())) || !(self.tb > self.ta) {
            return None;
        }
        let angle = |t: f32| {
            if t.is_infinite() {
                std::f64::consts::FRAC_PI_2.copysign(t as f64)
            } else {
                ((t as f64 - t0) / h).atan()
            }
        };
        let (theta_a, theta_b) = (angle(self.ta), angle(self.tb));
        (theta_b > theta_a).then_some(Frame {
            t0,
            h,
            theta_a,
            theta_b,
        })
    }

    /// A distance in `[ta, tb]` drawn with the equiangular density towards `point`, and that
    /// density; `None` when the segment runs through the point or is empty.
    pub fn sample(&self, point: Vec3, u: f32) -> Option<(f32, f32)> {
        let f = self.frame(point)?;
        let theta = f.theta_a + u as f64 * (f.theta_b - f.theta_a);
        let t = (f.t0 + f.h * theta.tan()).clamp(self.ta as f64, self.tb as f64);
        let pdf = f.h / ((f.theta_b - f.theta_a) * (f.h * f.h + (t - f.t0) * (t - f.t0)));
        (t.is_finite() && pdf.is_finite() && pdf > 0.0).then_some((t as f32, pdf as f32))
    }

    /// The density with which [`sample`](Self::sample) draws `t` towards `point` (0 outside
    /// the segment or when it cannot sample).
    pub fn pdf(&self, point: Vec3, t: f32) -> f32 {
        if !(t >= self.ta && t <= self.tb) {
            return 0.0;
        }
        let Some(f) = self.frame(point) else {
            return 0.0;
        };
        let dt = t as f64 - f.t0;
        let pdf = f.h / ((f.theta_b - f.theta_a) * (f.h * f.h + dt * dt));
        if pdf.is_finite() {
            pdf as f32
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Domain, Rng};

    #[test]
    fn the_density_integrates_to_one_and_matches_the_samples() {
        let point = Vec3::new(0.3, 0.4, 1.0);
        for (ta, tb) in [(0.0f32, 3.0f32), (1.5, 2.0), (0.0, f32::INFINITY)] {
            let seg = EquiangularSegment {
                ray: Ray::new(Vec3::ZERO, Vec3::Z),
                ta,
                tb,
            };
            // Integral of the pdf in theta-space substitution, checked by a fine midpoint sum
            // over t on a long but finite range.
            let end = if tb.is_finite() { tb } else { 4000.0 };
            let n = 2_000_000;
            let dt = (end - ta) as f64 / n as f64;
            let total: f64 = (0..n)
                .map(|i| seg.pdf(point, ta + ((i as f64 + 0.5) * dt) as f32) as f64 * dt)
                .sum();
            let expect = if tb.is_finite() { 1.0 } else { 1.0 - 5e-4 };
            assert!((total - expect).abs() < 2e-3, "[{ta}, {tb}]: {total}");
            // Histogram of samples against the pdf on 20 bins of [ta, min(tb, 3)].
            let hi = end.min(3.0);
            let mut rng = Rng::new(1, Domain::Test, 0);
            let bins = 20;
            let mut counts = vec![0usize; bins];
            let m = 200_000;
            for _ in 0..m {
                let (t, pdf) = seg.sample(point, rng.next_f32()).unwrap();
                assert!(t >= ta && t <= tb);
                assert!((pdf / seg.pdf(point, t) - 1.0).abs() < 1e-4);
                if t < hi {
                    counts[((t - ta) / (hi - ta) * bins as f32) as usize] += 1;
                }
            }
            let w = (hi - ta) as f64 / bins as f64;
            for (b, &count) in counts.iter().enumerate() {
                let steps = 200;
                let p: f64 = (0..steps)
                    .map(|s| {
                        let t = ta as f64 + w * (b as f64 + (s as f64 + 0.5) / steps as f64);
                        seg.pdf(point, t as f32) as f64 * w / steps as f64
                    })
                    .sum();
                let expect = p * m as f64;
                assert!(
                    (count as f64 - expect).abs() < 5.0 * expect.sqrt() + 5.0,
                    "[{ta}, {tb}] bin {b}: {count} vs {expect:.0}"
                );
            }
        }
    }

    #[test]
    fn a_segment_through_the_point_is_not_sampled() {
        let seg = EquiangularSegment {
            ray: Ray::new(Vec3::ZERO, Vec3::Z),
            ta: 0.0,
            tb: 2.0,
        };
        assert_eq!(seg.sample(Vec3::new(0.0, 0.0, 1.0), 0.5), None);
        assert_eq!(seg.pdf(Vec3::new(0.0, 0.0, 1.0), 1.0), 0.0);
        assert_eq!(seg.pdf(Vec3::new(0.0, 1.0, 1.0), 2.5), 0.0);
    }
}
