//! The bounding-box hierarchy over photon discs (Jarosz et al. 2008, section 4, step 4), built on
//! the kD-tree's own hierarchy: node `i`'s box encloses photon `i`'s sphere `x_i +- r_i` and
//! both children's boxes, so a segment that misses a box gathers nothing in that subtree.
//!
//! A sphere bounds the disc of every orientation, which is what a beam query needs: the disc
//! always faces the ray.

use super::kdtree::KdTree;
use crate::math::{Aabb, Ray, Vec3};

/// Relative slack of the traversal, in units of `f32::EPSILON * (|o| + extent)`. [`disc_hit`]
/// rounds `x - o`, `t` and `v - w t` (a few ulps of `|x - o|` each), and the slab test rounds
/// `(min - o) / d`; padding every box and the segment by this much keeps the traversal
/// conservative, so it never culls a photon that `disc_hit` would gather. 32 is ~4x the sum of
/// those error bounds; for a scene of size 10 it pads by 4e-5.
///
/// [`disc_hit`]: super::disc::disc_hit
const SLACK_EPSILONS: f32 = 32.0;

/// Subtrees of at most this many discs are not traversed: all their slots go to the disc
/// test (measured: see docs/benchmarks.md).
const LEAF_SCAN: u32 = 16;

/// One node: its box and the kD-tree's `len << 2 | axis`, 32 bytes (two per cache line), so a
/// visit reads one line instead of a box array and a split array.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(32))]
struct Node {
    min: [f32; 3],
    meta: u32,
    max: [f32; 3],
    _pad: u32,
}

/// One box per kD-tree node, in tree order.
#[derive(Clone, Debug)]
pub struct Bbh {
    nodes: Vec<Node>,
    /// `max_i |x_i| + r_i`: the scale of the coordinates the traversal rounds.
    extent: f32,
}

impl Bbh {
    /// Builds the boxes bottom-up: `box_i = [x_i - r_i, x_i + r_i] U box_left U box_right`.
    ///
    /// Children have larger slots than their parent (pre-order), so one reverse pass over the
    /// slots completes every child before its parent: no recursion, no stack. `radii` is in
    /// tree order (e.g. from [`super::radius::adaptive_radii`]).
    ///
    /// # Panics
    /// When `radii.len() != tree.len()`.
    pub fn build(tree: &KdTree, radii: &[f32]) -> Bbh {
        assert_eq!(radii.len(), tree.len(), "one radius per photon");
        let points = tree.points();
        let mut nodes: Vec<Node> = points
            .iter()
            .zip(radii)
            .enumerate()
            .map(|(i, (&x, &r))| Node {
                min: (x - r).to_array(),
                meta: (tree.subtree_len(i as u32) << 2) | tree.split_axis(i as u32) as u32,
                max: (x + r).to_array(),
                _pad: 0,
            })
            .collect();
        for node in (0..tree.len()).rev() {
            let len = nodes[node].meta >> 2;
            let children = [
                (len >= 2).then_some(node + 1),
                (len >= 3).then(|| node + 1 + (len / 2) as usize),
            ];
            for child in children.into_iter().flatten() {
                let c = nodes[child];
                let n = &mut nodes[node];
                for a in 0..3 {
                    n.min[a] = n.min[a].min(c.min[a]);
                    n.max[a] = n.max[a].max(c.max[a]);
                }
            }
        }
        let extent = points
            .iter()
            .zip(radii)
            .map(|(x, &r)| x.length() + r)
            .fold(0.0f32, f32::max);
        Bbh { nodes, extent }
    }

    /// The box of `node` (photon `node`'s sphere and all its descendants' spheres).
    pub fn node_box(&self, node: u32) -> Aabb {
        let n = &self.nodes[node as usize];
        Aabb::new(Vec3::from_array(n.min), Vec3::from_array(n.max))
    }

    /// Memory held by the hierarchy, in bytes.
    pub fn bytes(&self) -> u64 {
        (self.nodes.len() * std::mem::size_of::<Node>()) as u64
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Whether the hierarchy holds no node.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// Visits every node whose box the segment `ray.origin + t ray.dir`, `t in [tmin, tmax]`,
    /// overlaps (boxes and segment padded by a few ulps, see [`SLACK_EPSILONS`]), and every
    /// node of an overlapped subtree of at most `LEAF_SCAN` nodes; calls `visit(node)` for each
    /// such node (the caller runs `disc_hit` on that node's photon) and
    /// returns the number of nodes visited. `ray.dir` must be the unit `w` given to `disc_hit`.
    ///
    /// Nodes are visited in tree (pre-)order, by a forward scan that jumps over culled
    /// subtrees: no stack, so there is no depth limit. A gather visits every overlap, so
    /// front-to-back order buys nothing (no early exit; measured: the stack-based front-to-back
    /// traversal ran at the same speed, see docs/benchmarks.md). A segment with
    /// `tmin >= tmax` (or NaN bounds) gathers nothing under the open-interval rule and visits
    /// nothing.
    pub fn visit_segment(
        &self,
        ray: &Ray,
        tmin: f32,
        tmax: f32,
        mut visit: impl FnMut(u32),
    ) -> u64 {
        self.visit_segment_ranges(ray, tmin, tmax, |start, len| {
            for slot in start..start + len {
                visit(slot);
            }
        })
    }

    /// [`visit_segment`](Self::visit_segment) by slot ranges: calls `visit(start, len)` for
    /// the slots `start..start + len`, either one overlapped node (`len == 1`, a node with
    /// children, or a leaf) or a whole overlapped subtree of at most `LEAF_SCAN` nodes, so
    /// the caller can test a small subtree's discs in one vectorised loop. The same nodes, in
    /// the same order, as `visit_segment`; returns their number.
    pub fn visit_segment_ranges(
        &self,
        ray: &Ray,
        tmin: f32,
        tmax: f32,
        mut visit: impl FnMut(u32, u32),
    ) -> u64 {
        if self.nodes.is_empty() || tmin.is_nan() || tmax.is_nan() || tmin >= tmax {
            return 0;
        }
        let slack = SLACK_EPSILONS * f32::EPSILON * (ray.origin.length() + self.extent);
        // The slab test without a branch per axis. Padding a box by `slack` is padding the
        // origin the other way: `(min - slack) - o ~ min - (o + slack)` (within the slack's
        // own margin). For `dir[a] == 0`, `inv = +-inf`: a ray outside the slab gives
        // `-inf..-inf` or `inf..inf` and is culled; on a slab plane `0 * inf = NaN`, which
        // `f32::max/min` ignore, so that axis never culls (conservative, never wrong).
        let inv = ray.dir.recip().to_array();
        let o = ray.origin.to_array();
        let lo_o = [o[0] + slack, o[1] + slack, o[2] + slack];
        let hi_o = [o[0] - slack, o[1] - slack, o[2] - slack];
        let (seg0, seg1) = (tmin - slack, tmax + slack);
        let overlaps = |n: &Node| {
            let mut t0 = seg0;
            let mut t1 = seg1;
            for a in 0..3 {
                let ta = (n.min[a] - lo_o[a]) * inv[a];
                let tb = (n.max[a] - hi_o[a]) * inv[a];
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
            t0 <= t1
        };
        // Pre-order: node `i`'s subtree is the slots `i..i + len_i`, so a forward scan with
        // skips is a complete depth-first traversal: an overlapped node steps into its first
        // child (`i + 1`), a culled or leaf-scanned subtree is jumped over (`i + len_i`). No
        // stack, each box is tested once, and memory is read strictly forward.
        let end = self.nodes.len() as u32;
        let mut visited = 0u64;
        let mut node = 0u32;
        let mut touch = 0u32;
        while node < end {
            let n = &self.nodes[node as usize];
            let len = n.meta >> 2;
            if !overlaps(n) {
                node += len;
            } else if len <= LEAF_SCAN {
                // A small subtree's slots are contiguous: hand them all to the disc test, which
                // is cheaper than the box tests that would cull a few of them.
                visit(node, len);
                visited += len as u64;
                node += len;
            } else {
                // Touch the right child now: it is tested after the left subtree whatever
                // happens there, and its line, far ahead, would otherwise miss then.
                touch = touch.wrapping_add(self.nodes[(node + 1 + len / 2) as usize].meta);
                visit(node, 1);
                visited += 1;
                node += 1;
            }
        }
        std::hint::black_box(touch);
        visited
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::photon::disc::disc_hit;
    use crate::photon::radius::{adaptive_radii, fixed_radii};
    use crate::rng::{Domain, Rng};

    fn rand3(rng: &mut Rng) -> Vec3 {
        Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32())
    }

    fn rand_dir(rng: &mut Rng) -> Vec3 {
        loop {
            let v = rand3(rng) * 2.0 - 1.0;
            if v.length_squared() > 1e-4 && v.length_squared() <= 1.0 {
                return v.normalize();
            }
        }
    }

    /// The oracle: `disc_hit` on every photon.
    fn gather_brute(points: &[Vec3], radii: &[f32], ray: &Ray, tmin: f32, tmax: f32) -> Vec<u32> {
        (0..points.len() as u32)
            .filter(|&i| {
                let r = radii[i as usize];
                disc_hit(ray.origin, ray.dir, tmin, tmax, points[i as usize], r * r).is_some()
            })
            .collect()
    }

    fn gather_bbh(
        bbh: &Bbh,
        points: &[Vec3],
        radii: &[f32],
        ray: &Ray,
        tmin: f32,
        tmax: f32,
    ) -> Vec<u32> {
        let mut hits = Vec::new();
        bbh.visit_segment(ray, tmin, tmax, |i| {
            let r = radii[i as usize];
            if disc_hit(ray.origin, ray.dir, tmin, tmax, points[i as usize], r * r).is_some() {
                hits.push(i);
            }
        });
        hits.sort_unstable();
        hits
    }

    /// Segments of every awkward kind against one photon set.
    /// `points` and `radii` are in input order; the check runs in the tree's order.
    fn check_segments(
        input: &[Vec3],
        input_radii: &[f32],
        center: Vec3,
        size: f32,
        seed: u64,
        count: usize,
    ) {
        let tree = KdTree::build(input);
        let points = tree.points();
        let radii: Vec<f32> = tree
            .order()
            .iter()
            .map(|&i| input_radii[i as usize])
            .collect();
        let radii = &radii[..];
        let bbh = Bbh::build(&tree, radii);
        let mut rng = Rng::new(seed, Domain::Test, 7);
        let mut total_hits = 0usize;
        for s in 0..count {
            let (origin, dir, tmin, tmax) = match s % 6 {
                // Random segment through the cloud.
                0 => {
                    let o = center + (rand3(&mut rng) - 0.5) * 2.0 * size;
                    (o, rand_dir(&mut rng), 0.0, rng.next_f32() * 2.0 * size)
                }
                // Starting inside a photon's disc.
                1 => {
                    let i = (rng.next_u32() as usize) % points.len();
                    let o = points[i] + rand_dir(&mut rng) * radii[i] * rng.next_f32();
                    (o, rand_dir(&mut rng), rng.next_f32() * 0.1 * radii[i], size)
                }
                // Grazing: the line passes at ~r from a photon.
                2 => {
                    let i = (rng.next_u32() as usize) % points.len();
                    let d = rand_dir(&mut rng);
                    let perp = d.any_orthonormal_vector();
                    let f = 1.0 + (rng.next_f32() - 0.5) * 1e-5;
                    let o = points[i] + perp * radii[i] * f - d * size;
                    (o, d, 0.0, f32::INFINITY)
                }
                // Axis-aligned, along +-x, +-y, +-z.
                3 => {
                    let axis = (rng.next_u32() % 6) as usize;
                    let mut d = Vec3::ZERO;
                    d[axis % 3] = if axis < 3 { 1.0 } else { -1.0 };
                    let o = center + (rand3(&mut rng) - 0.5) * size - d * size;
                    (o, d, 0.0, 3.0 * size)
                }
                // From 1e6 away, aimed at the cloud.
                4 => {
                    let far = center + rand_dir(&mut rng) * 1e6;
                    let target = center + (rand3(&mut rng) - 0.5) * size;
                    (far, (target - far).normalize(), 0.0, f32::INFINITY)
                }
                // Zero-length, inside the cloud.
                _ => {
                    let o = center + (rand3(&mut rng) - 0.5) * size;
                    let t = rng.next_f32() * size;
                    (o, rand_dir(&mut rng), t, t)
                }
            };
            let ray = Ray::new(origin, dir);
            let expect = gather_brute(points, radii, &ray, tmin, tmax);
            let got = gather_bbh(&bbh, points, radii, &ray, tmin, tmax);
            assert_eq!(got, expect, "segment {s}: {ray:?} [{tmin}, {tmax}]");
            total_hits += expect.len();
        }
        assert!(
            total_hits > count,
            "the segments must actually gather photons"
        );
    }

    fn random_cloud(n: usize, seed: u64, center: Vec3, size: f32) -> (Vec<Vec3>, Vec<f32>) {
        let mut rng = Rng::new(seed, Domain::Test, 8);
        let pts: Vec<Vec3> = (0..n)
            .map(|_| center + (rand3(&mut rng) - 0.5) * size)
            .collect();
        let radii: Vec<f32> = (0..n)
            .map(|_| size * 0.002 * (1.0 + 20.0 * rng.next_f32()))
            .collect();
        (pts, radii)
    }

    #[test]
    fn gathers_exactly_the_brute_force_set() {
        let (pts, radii) = random_cloud(4000, 1, Vec3::ZERO, 2.0);
        check_segments(&pts, &radii, Vec3::ZERO, 2.0, 2, 12_000);
    }

    #[test]
    fn gathers_exactly_with_adaptive_radii_on_clusters() {
        let mut rng = Rng::new(3, Domain::Test, 9);
        let pts: Vec<Vec3> = (0..3000)
            .map(|i| Vec3::new((i % 3) as f32, 0.0, 0.0) + (rand3(&mut rng) - 0.5) * 0.2)
            .collect();
        let tree = KdTree::build(&pts);
        let radii = adaptive_radii(&tree, 16, 1e-4, 0.1);
        check_segments(
            tree.points(),
            &radii,
            Vec3::new(1.0, 0.0, 0.0),
            3.0,
            4,
            6000,
        );
    }

    #[test]
    fn gathers_exactly_far_from_the_origin() {
        let center = Vec3::new(1e6, -1e6, 5e5);
        let (pts, radii) = random_cloud(2000, 5, center, 50.0);
        check_segments(&pts, &radii, center, 50.0, 6, 6000);
    }

    #[test]
    fn every_box_contains_its_photon_sphere_and_its_children() {
        let (pts, radii) = random_cloud(5000, 7, Vec3::ONE, 3.0);
        let tree = KdTree::build(&pts);
        let radii: Vec<f32> = tree.order().iter().map(|&i| radii[i as usize]).collect();
        let bbh = Bbh::build(&tree, &radii);
        for node in 0..tree.len() as u32 {
            let b = bbh.node_box(node);
            let (x, r) = (tree.points()[node as usize], radii[node as usize]);
            assert!(
                b.contains(x - r) && b.contains(x + r),
                "node {node} leaves out its own photon"
            );
            let (l, rt) = tree.children(node);
            for c in [l, rt].into_iter().flatten() {
                let cb = bbh.node_box(c);
                assert!(
                    b.contains(cb.min) && b.contains(cb.max),
                    "node {node} leaves out child {c}"
                );
            }
        }
    }

    #[test]
    fn million_degenerate_photons_overflow_nothing() {
        let n = 1_000_000;
        for pts in [
            vec![Vec3::splat(0.25); n],
            (0..n)
                .map(|i| Vec3::new(i as f32 * 1e-3, 0.5, 0.5))
                .collect::<Vec<_>>(),
        ] {
            let tree = KdTree::build(&pts);
            let radii = fixed_radii(n, 0.01);
            let bbh = Bbh::build(&tree, &radii);
            // Along the set: gathers every photon in range.
            let ray = Ray::new(Vec3::new(-1.0, 0.25, 0.25), Vec3::X);
            let mut hits = 0usize;
            let p = tree.points();
            bbh.visit_segment(&ray, 0.0, f32::INFINITY, |i| {
                hits += disc_hit(ray.origin, ray.dir, 0.0, f32::INFINITY, p[i as usize], 1e-4)
                    .is_some() as usize;
            });
            assert_eq!(
                hits,
                gather_brute(p, &radii, &ray, 0.0, f32::INFINITY).len()
            );
            // Across, missing: prunes at the root.
            let miss = Ray::new(Vec3::new(0.5, 5.0, 5.0), Vec3::Y);
            assert_eq!(bbh.visit_segment(&miss, 0.0, f32::INFINITY, |_| {}), 0);
        }
    }

    #[test]
    fn empty_and_zero_length_visit_nothing() {
        let tree = KdTree::build(&[]);
        let bbh = Bbh::build(&tree, &[]);
        assert!(bbh.is_empty());
        assert_eq!(
            bbh.visit_segment(&Ray::new(Vec3::ZERO, Vec3::X), 0.0, 1.0, |_| panic!()),
            0
        );
        let tree = KdTree::build(&[Vec3::ZERO]);
        let bbh = Bbh::build(&tree, &[1.0]);
        assert_eq!(
            bbh.visit_segment(&Ray::new(Vec3::ZERO, Vec3::X), 0.5, 0.5, |_| panic!()),
            0
        );
        assert_eq!(
            bbh.visit_segment(&Ray::new(Vec3::ZERO, Vec3::X), -0.5, 0.5, |_| {}),
            1
        );
    }
}
