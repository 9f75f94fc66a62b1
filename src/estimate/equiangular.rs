//! Equiangular sampling (Kulla & Fajardo 2012, "Importance Sampling Techniques for Path
//! Tracing in Participating Media"): distances along a ray segment drawn in proportion to the
//! inverse squared distance to a point (a light, or a sampled point of one).
//!
//! With `t0` the point's projection on the ray and `h` its distance from it, the substitution
//! `t = t0 + h tan(theta)` makes `dt / (h^2 + (t - t0)^2) = dtheta / h`, so `theta` uniform on
//! `[theta_a, theta_b]` (the angles of the segment's ends) gives
//! `pdf(t) = h / ((theta_b - theta_a) (h^2 + (t - t0)^2))`: exactly proportional to `1 / d^2`,
//! the singular factor of single scattering near a light. In f64: `h` may be tiny next to `t`.

use crate::light::Light;
use crate::math::{atan, tan, Ray, Vec3};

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
    /// The part of the segment where `light` can light the medium: for a spot light with a
    /// cone under 90 degrees, the segment clipped to the cone (a convex set, so one interval),
    /// `None` when the segment misses it; otherwise the whole segment. Sampling only there is
    /// what finds a thin spot beam crossed by a ray far from the lamp: toward the lamp alone
    /// the crossing is a sliver of the angles `[theta_a, theta_b]`. The MIS weights stay
    /// consistent as long as the same clipped segment gives the equiangular density of every
    /// sample of that light (it is a function of the segment and the light only).
    pub fn toward(&self, light: &Light) -> Option<EquiangularSegment> {
        match light {
            Light::Spot {
                position,
                axis,
                cos_cone,
                ..
            } if *cos_cone > 1e-6 => {
                let (ta, tb) =
                    cone_interval(&self.ray, self.ta, self.tb, *position, *axis, *cos_cone)?;
                Some(EquiangularSegment {
                    ray: self.ray,
                    ta,
                    tb,
                })
            }
            Light::Distant(_) | Light::Environment(_) => None,
            _ => Some(*self),
        }
    }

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
                atan((t as f64 - t0) / h)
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
        let t = (f.t0 + f.h * tan(theta)).clamp(self.ta as f64, self.tb as f64);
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

/// The interval of `[ta, tb]` (`tb` may be infinite) where `ray` lies inside the single cone
/// `(x - apex) . axis >= |x - apex| cos_cone` (`0 < cos_cone <= 1`, unit `axis`), in f64.
/// The cone is convex, so the points inside form one interval; its ends are among `ta`, `tb`
/// and the roots of `((v + t w) . a)^2 - c^2 |v + t w|^2 = 0`, and each piece between them is
/// tested at its middle (robust where the quadratic degenerates: a ray along the cone's side,
/// or through the apex).
fn cone_interval(
    ray: &Ray,
    ta: f32,
    tb: f32,
    apex: Vec3,
    axis: Vec3,
    cos_cone: f32,
) -> Option<(f32, f32)> {
    if !(tb > ta) {
        return None;
    }
    let (v, w, a) = (
        ray.origin.as_dvec3() - apex.as_dvec3(),
        ray.dir.as_dvec3(),
        axis.as_dvec3(),
    );
    let c2 = (cos_cone as f64) * (cos_cone as f64);
    let inside = |t: f64| {
        let x = v + w * t;
        let along = x.dot(a);
        along > 0.0 && along * along >= c2 * x.length_squared()
    };
    let (qa, qb, qc) = (
        w.dot(a) * w.dot(a) - c2,
        2.0 * (v.dot(a) * w.dot(a) - c2 * v.dot(w)),
        v.dot(a) * v.dot(a) - c2 * v.length_squared(),
    );
    let (ta, tb) = (ta as f64, tb as f64);
    let mut points = [ta, f64::INFINITY, f64::INFINITY, f64::INFINITY];
    let mut n = 1;
    let mut add = |r: f64| {
        if r > ta && r < tb {
            points[n] = r;
            n += 1;
        }
    };
    let disc = qb * qb - 4.0 * qa * qc;
    if qa != 0.0 && disc >= 0.0 {
        // The numerically stable pair of roots.
        let q = -0.5 * (qb + qb.signum() * disc.sqrt());
        add(q / qa);
        if q != 0.0 {
            add(qc / q);
        }
    } else if qa == 0.0 && qb != 0.0 {
        add(-qc / qb);
    }
    points[..n].sort_by(f64::total_cmp);
    points[n] = tb;
    let points = &points[..n + 1];
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for pair in points.windows(2) {
        let (p0, p1) = (pair[0], pair[1]);
        let mid = if p1.is_finite() {
            0.5 * (p0 + p1)
        } else {
            p0 + 1.0 + p0.abs()
        };
        if p1 > p0 && inside(mid) {
            lo = lo.min(p0);
            hi = hi.max(p1);
        }
    }
    (lo < hi).then_some((lo as f32, hi as f32))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Domain, Rng};

    #[test]
    fn the_cone_interval_is_where_the_ray_is_inside_the_cone() {
        let mut rng = Rng::new(5, Domain::Test, 0);
        let mut u = || rng.next_f32();
        let mut met = 0;
        for case in 0..20_000 {
            let apex = Vec3::new(u() - 0.5, u() - 0.5, u() - 0.5) * 4.0;
            let axis = Vec3::new(u() - 0.5, u() - 0.5, u() - 0.5).normalize_or(Vec3::Z);
            let cos_cone = [0.999, 0.95, 0.7, 0.2][case % 4];
            let origin = Vec3::new(u() - 0.5, u() - 0.5, u() - 0.5) * 6.0;
            // Every fourth ray starts at the apex or runs along the axis: the degenerate cases.
            let dir = match case % 16 {
                3 => axis,
                7 => -axis,
                _ => Vec3::new(u() - 0.5, u() - 0.5, u() - 0.5).normalize_or(Vec3::X),
            };
            let origin = if case % 16 == 11 { apex } else { origin };
            let ray = Ray::new(origin, dir);
            let (ta, tb) = if case % 2 == 0 {
                (0.0, 8.0)
            } else {
                (0.5, f32::INFINITY)
            };
            let inside = |t: f32| {
                let x = (ray.at(t) - apex).as_dvec3();
                let along = x.dot(axis.as_dvec3());
                along > 0.0 && along * along >= (cos_cone as f64).powi(2) * x.length_squared()
            };
            let got = cone_interval(&ray, ta, tb, apex, axis, cos_cone);
            let end = if tb.is_finite() { tb } else { 40.0 };
            let steps = 4000;
            for i in 0..steps {
                let t = ta + (end - ta) * (i as f32 + 0.5) / steps as f32;
                let within = got.is_some_and(|(lo, hi)| t >= lo && t <= hi);
                // Away from the interval's ends (f32 rounding there), inside <=> within.
                let near_end = got.is_some_and(|(lo, hi)| {
                    (t - lo).abs() < 1e-3 * (1.0 + lo.abs())
                        || (t - hi).abs() < 1e-3 * (1.0 + hi.abs())
                });
                if !near_end {
                    assert_eq!(
                        inside(t),
                        within,
                        "case {case} t {t}: {got:?} of [{ta}, {tb}]"
                    );
                }
            }
            if let Some((lo, hi)) = got {
                assert!(lo >= ta && hi <= tb && lo < hi, "case {case}: {got:?}");
                met += 1;
            }
        }
        assert!(met > 1000, "only {met} rays met a cone");
    }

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
