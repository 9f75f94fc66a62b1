//! Where a photon map's photons are: a hierarchy of boxes over the kD-tree's subtrees, each
//! grown by the reach of a density estimate (the search radius), so a ray march can skip the
//! empty space between them.
//!
//! The kD-tree's subtrees are contiguous slot ranges (see [`super::kdtree`]), so a subtree of
//! at most [`LEAF`] photons becomes one leaf box (the bounds of its photons); above that, each
//! node holds its own photon as a point box and the union of its children, unless its
//! children fill most of it (a dense cloud): then it is a leaf too. Every box is grown
//! by a margin: the fixed search radius, or for k-nearest-neighbour estimates twice the k-NN
//! radius the box's own photon density implies, `2 (3 k V / (4 pi n))^(1/3)`. A point farther
//! than that from every box sees no photon within a fixed radius (its estimate is exactly
//! zero), or, with k-NN, a sphere at least twice as wide as those in the box, whose density is
//! at most an eighth of theirs and falls as the distance cubed.

use smallvec::SmallVec;

use crate::math::{cbrt, Aabb, Ray, Vec3};

use super::kdtree::KdTree;

/// Photons per leaf box: small enough to hug thin beams, large enough that a ray meets few.
pub const LEAF: u32 = 256;
/// A node whose children's boxes fill at least this share of its own is kept whole.
const FILL: f64 = 0.6;

#[derive(Clone, Debug)]
struct Node {
    /// Covers everything below, grown.
    bounds: Aabb,
    /// An inner node's own photon, grown; `None` for a leaf (its `bounds` is its box).
    point: Option<Aabb>,
    children: [Option<u32>; 2],
}

/// The photon-holding boxes of a map (see the module documentation).
#[derive(Clone, Debug, Default)]
pub struct Occupancy {
    nodes: Vec<Node>,
}

/// How far a density estimate reaches from its photons.
#[derive(Clone, Copy, Debug)]
pub enum Reach {
    /// A fixed search radius.
    Radius(f32),
    /// The k nearest photons.
    Nearest(usize),
}

/// The parameter ranges of a ray inside occupied boxes, sorted and disjoint.
pub type Spans = SmallVec<[(f32, f32); 8]>;

impl Occupancy {
    /// The boxes of `tree` for estimates of `reach`.
    pub fn build(tree: &KdTree, reach: Reach) -> Occupancy {
        let mut occupancy = Occupancy { nodes: Vec::new() };
        if let Some(root) = tree.root() {
            occupancy.add(tree, root, reach);
        }
        occupancy
    }

    /// Adds the subtree of `node`; returns its index in `nodes`.
    fn add(&mut self, tree: &KdTree, node: u32, reach: Reach) -> u32 {
        let len = tree.subtree_len(node);
        let slots = &tree.points()[node as usize..(node + len) as usize];
        let mut tight = Aabb::EMPTY;
        for &p in slots {
            tight.grow_point(p);
        }
        let margin = match reach {
            Reach::Radius(r) => r,
            Reach::Nearest(k) => {
                let d = tight.diagonal();
                let floor = d.max_element().max(f32::MIN_POSITIVE) * 1e-3;
                let volume = d.max(Vec3::splat(floor));
                let volume = volume.x as f64 * volume.y as f64 * volume.z as f64;
                let r = cbrt(3.0 * k as f64 * volume / (4.0 * std::f64::consts::PI * len as f64));
                2.0 * r as f32
            }
        };
        let grow = |b: Aabb| Aabb::new(b.min - Vec3::splat(margin), b.max + Vec3::splat(margin));
        let index = self.nodes.len() as u32;
        self.nodes.push(Node {
            bounds: grow(tight),
            point: None,
            children: [None, None],
        });
        if len > LEAF {
            let p = tree.points()[node as usize];
            let (left, right) = tree.children(node);
            let children = [
                left.map(|c| self.add(tree, c, reach)),
                right.map(|c| self.add(tree, c, reach)),
            ];
            // Children that fill most of their parent skip nothing worth a descent: the node
            // becomes a leaf (its descendants stay in `nodes`, unreachable), so a ray through
            // a dense cloud meets one box, not hundreds.
            let volume = |b: &Aabb| {
                let d = b.diagonal().max(Vec3::ZERO);
                d.x as f64 * d.y as f64 * d.z as f64
            };
            let inner: f64 = children
                .iter()
                .flatten()
                .map(|&c| volume(&self.nodes[c as usize].bounds))
                .sum();
            let n = &mut self.nodes[index as usize];
            if inner < FILL * volume(&n.bounds) {
                n.point = Some(grow(Aabb::new(p, p)));
                n.children = children;
            }
        }
        index
    }

    /// The parts of `[tmin, tmax]` of `ray` inside some box, merged, in increasing `t`.
    pub fn spans(&self, ray: &Ray, tmin: f32, tmax: f32) -> Spans {
        let mut out = Spans::new();
        if self.nodes.is_empty() || !(tmin < tmax) {
            return out;
        }
        let inv = ray.dir.recip();
        let mut stack: SmallVec<[u32; 64]> = SmallVec::new();
        stack.push(0);
        while let Some(i) = stack.pop() {
            let n = &self.nodes[i as usize];
            let Some(span) = n.bounds.clip(ray, inv, tmin, tmax) else {
                continue;
            };
            match n.point {
                None => out.push(span),
                Some(point) => {
                    if let Some(s) = point.clip(ray, inv, tmin, tmax) {
                        out.push(s);
                    }
                    stack.extend(n.children.iter().flatten().copied());
                }
            }
        }
        out.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut merged = Spans::new();
        for (a, b) in out {
            match merged.last_mut() {
                Some(last) if a <= last.1 => last.1 = last.1.max(b),
                _ => merged.push((a, b)),
            }
        }
        merged
    }

    /// Memory held, in bytes.
    pub fn bytes(&self) -> u64 {
        (self.nodes.len() * std::mem::size_of::<Node>()) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::photon::kdtree::tests::random_points;

    /// Every photon's ball of the fixed radius lies inside the spans of any ray through it.
    #[test]
    fn spans_cover_every_photon_within_the_radius_and_skip_empty_space() {
        // Two clusters far apart: a ray through both must skip the gap between them.
        let mut pts = random_points(3000, 1);
        pts.extend(
            random_points(3000, 2)
                .iter()
                .map(|p| *p + Vec3::new(100.0, 0.0, 0.0)),
        );
        let tree = KdTree::build(&pts);
        let r = 0.05;
        let occupancy = Occupancy::build(&tree, Reach::Radius(r));
        let ray = Ray::new(Vec3::new(-10.0, 1.0, 0.5), Vec3::X);
        let spans = occupancy.spans(&ray, 0.0, 1e3);
        let covered: f32 = spans.iter().map(|(a, b)| b - a).sum();
        assert!(
            covered < 10.0,
            "spans {spans:?}: the 96-unit gap is not skipped"
        );
        for w in spans.windows(2) {
            assert!(w[0].1 < w[1].0, "spans overlap or are unsorted: {spans:?}");
        }
        // Any photon within r of the ray projects into a span.
        for &p in tree.points() {
            let t = (p - ray.origin).dot(ray.dir);
            let d = (ray.origin + ray.dir * t - p).length();
            if d < r {
                assert!(
                    spans.iter().any(|&(a, b)| t >= a && t <= b),
                    "photon {p:?} (t = {t}) outside {spans:?}"
                );
            }
        }
        // A ray that misses both clusters by far has no span; an empty map has none.
        let far = Ray::new(Vec3::new(-10.0, 50.0, 0.5), Vec3::X);
        assert!(occupancy.spans(&far, 0.0, 1e3).is_empty());
        assert!(Occupancy::build(&KdTree::build(&[]), Reach::Nearest(8))
            .spans(&ray, 0.0, 1.0)
            .is_empty());
    }

    #[test]
    fn nearest_neighbour_margins_follow_the_density() {
        // A dense unit cube: the k-NN margin is about twice the k-NN radius of its density.
        let tree = KdTree::build(&random_points(20_000, 3));
        let occupancy = Occupancy::build(&tree, Reach::Nearest(32));
        // Points in [0,4]x[0,2]x[0,1]: n / V = 2500, r_32 = (3 * 32 / (4 pi 2500))^(1/3).
        let r = cbrt(3.0 * 32.0 / (4.0 * std::f32::consts::PI * 2500.0));
        let root = &occupancy.nodes[0].bounds;
        let grown = -root.min.x;
        assert!(
            grown > 1.5 * r && grown < 3.0 * r,
            "root grown by {grown}, k-NN radius {r}"
        );
    }
}
