//! The bounding-box hierarchy over photon discs (Jarosz et al. 2008, section 4, step 4), built on
//! the kD-tree's own hierarchy: kD-tree node `i`'s box encloses photon `i`'s sphere
//! `x_i +- r_i` and both children's boxes, so a segment that misses a box gathers nothing in
//! that subtree.
//!
//! A sphere bounds the disc of every orientation, which is what a beam query needs: the disc
//! always faces the ray.
//!
//! Traversal runs on the kD-tree's hierarchy collapsed two levels at a time: a wide node stands
//! for a kD-tree node `n`, its children and its grandchildren, keeps the photons of `n` and of
//! its inner children as its own, and holds the boxes of up to four grandchild subtrees, tested
//! at once (four lanes). Subtrees of at most `LEAF_SCAN` photons are not divided further: their
//! slots are contiguous (pre-order), and copies of their discs are packed into [`LeafQuad`]s in
//! the hierarchy, four consecutive slots a quad, each quad with a bounding sphere. An
//! overlapped leaf tests its quads' spheres in one four-lane step and runs the disc test on the
//! quads whose spheres the segment crosses. No box is changed, merged or re-fitted: every box
//! is a kD-tree node's box, and every subtree a kD-tree subtree.

use super::kdtree::KdTree;
use crate::math::{Aabb, Ray, Vec3};
use crate::memory::{try_collect, try_push, try_with_capacity, AllocError};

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
pub const LEAF_SCAN: u32 = 16;

/// Entries of the traversal stack. The traversal pops two nodes a step and pushes the
/// second one's children first, so the wide levels on the stack never decrease from bottom
/// to top: a level's entries are all gone whenever a node of the level above is popped, and
/// then at most the 8 children of the two popped nodes come in. So a tree of `D` wide levels
/// needs `8 D` entries and 4 more for the writes past the top: 256 cover 31 levels (a
/// balanced tree of 2^66 photons; `build` checks it).
const STACK: usize = 256;

/// Leaves a traversal tests per batch (see [`Bbh::visit_segment_blocks`]). With their records
/// read ahead of the tests, 32 measured ~3% faster than 16 at 1e6 photons (more misses in
/// flight at once), 64 no faster again.
const BATCH: usize = 32;

/// Entries of the traversal's leaf queue: a power of two above `BATCH - 1 + 8 + 4`.
const QUEUE: usize = 64;

/// Entries of a leaf batch's quad list: a power of two, at least `4 BATCH` (each leaf has at
/// most four quads).
const QUAD_LIST: usize = 4 * BATCH;

/// No wide node below this lane: an unused lane (a leaf lane's `inner` holds its sphere
/// record), and the slot of an own photon's padding lane.
const NO_NODE: u32 = u32::MAX;

/// One wide node: the boxes of up to four kD-tree subtrees (structure of arrays, so one
/// four-lane slab test covers them all), each subtree's slot range, the wide node that
/// continues it (or [`NO_NODE`] for a leaf subtree), and up to three photons of its own.
///
/// Public only so that a maps file's reader can allocate and fill an array of them
/// ([`Bbh::from_parts`] checks them).
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C, align(16))]
pub struct Wide {
    lo: [[f32; 4]; 3],
    hi: [[f32; 4]; 3],
    /// First slot and length of each lane's kD-tree subtree.
    first: [u32; 4],
    len: [u32; 4],
    /// The wide node of an inner lane; for a leaf lane, its sphere record in `Bbh::quads`
    /// (its quads follow).
    inner: [u32; 4],
    /// The photons the node tests itself.
    own: OwnDiscs,
    /// Bit `j` set when lane `j` holds a subtree.
    valid: u32,
    /// Bit `j` set when lane `j` holds a leaf subtree.
    leaves: u32,
    /// Explicit padding to the 16-byte alignment, so the node has no uninitialised bytes and
    /// can be written to a file as it is.
    pad: u32,
}

/// A wide node's own photons (1 to 3), copied into the node so that testing them reads the
/// node's cache lines and not four arrays at three scattered slots (measured: see
/// docs/benchmarks.md). Padded to four lanes with a disc at the origin with `r^2 = 0`, which
/// no segment gathers (`d2 < 0` is false), so all four can be tested without a branch.
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct OwnDiscs {
    pub x: [f32; 4],
    pub y: [f32; 4],
    pub z: [f32; 4],
    /// `r * r` in f32, as [`crate::estimate::maps::PhotonDiscs`] squares its radii,
    /// so the test gives the same bits from either copy.
    pub r2: [f32; 4],
    pub slots: [u32; 4],
    pub count: u32,
}

/// One 64-byte record (one cache line) of a leaf. A leaf is one record of bounding spheres
/// followed by its quads:
/// - A quad holds four consecutive discs, `lanes = [x, y, z, r^2]`, four lanes each (`r^2 =
///   r * r` in f32, as for [`OwnDiscs::r2`]): one four-lane disc test per quad, reading one
///   line instead of four arrays at an unaligned slot each. A leaf's last quad is padded with
///   discs at the origin with `r^2 = -1`, which no segment gathers and which mark the padding.
/// - The sphere record holds, in lane `k`, the centre and radius `[cx, cy, cz, R]` of a
///   sphere around quad `k`'s discs (see `Bbh::leaf_spheres`); `R = -inf` past the last
///   quad.
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C, align(64))]
pub struct LeafQuad {
    pub lanes: [[f32; 4]; 4],
}

const EMPTY_QUAD: LeafQuad = LeafQuad {
    lanes: [[0.0; 4], [0.0; 4], [0.0; 4], [-1.0; 4]],
};

/// A quad a traversal reached: its index among the hierarchy's records and its first slot.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct QuadRef {
    pub quad: u32,
    pub slot: u32,
}

/// What a traversal step hands to the disc test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Visit<'a> {
    /// A wide node's own photons.
    Own(&'a OwnDiscs),
    /// The quads of overlapped leaves whose bounding spheres the segment crosses: for each
    /// `r` of `refs`, lane `j` of `quads[r.quad]` holds the disc of slot `r.slot + j`, or
    /// padding (`r^2 < 0`) past the leaf's last slot.
    Quads {
        refs: &'a [QuadRef],
        quads: &'a [LeafQuad],
    },
}

/// Receives what a traversal reaches (see [`Bbh::visit_segment_blocks`]). A closure
/// `FnMut(Visit)` is one; the beam gather implements it on its own type so that its disc tests
/// are inlined into the traversal loop (as a closure they were called, ~40 instructions per
/// visit: measured with callgrind, see docs/benchmarks.md).
pub trait BlockVisitor {
    /// Called with a reached wide node's own photons, or an overlapped leaf subtree.
    fn visit(&mut self, v: Visit<'_>);
}

impl<F: FnMut(Visit<'_>)> BlockVisitor for F {
    #[inline(always)]
    fn visit(&mut self, v: Visit<'_>) {
        self(v)
    }
}

/// A segment splat over four lanes for the leaves' sphere tests: origin, unit direction, the
/// padded bounds `[tmin - slack, tmax + slack]` and the slack itself.
struct SphereLanes {
    o: [wide::f32x4; 3],
    w: [wide::f32x4; 3],
    seg: [wide::f32x4; 2],
    slack: wide::f32x4,
}

impl SphereLanes {
    /// The lanes of a sphere record (`[cx, cy, cz, R]`) whose sphere, its radius grown by the
    /// slack, the segment's line crosses at `t` within the padded bounds grown by the same
    /// radius. Every quad holding a disc that [`disc_hit`](super::disc::disc_hit) gathers
    /// passes: the disc's centre `x` lies within `R - r` of `c`, so a line within `r` of `x`
    /// passes within `R` of `c`, and at a `t` within `R` of the disc's own. The slack covers
    /// the rounding of both tests, as for the boxes (see `SLACK_EPSILONS`).
    #[inline(always)]
    fn crosses(&self, rec: &LeafQuad) -> u32 {
        use wide::{f32x4, CmpGt, CmpLt};
        let [cx, cy, cz, r] = rec.lanes.map(f32x4::new);
        let r = r + self.slack;
        let (t, d2) = super::disc::project_lanes([cx, cy, cz], self.o, self.w);
        let hit = t.cmp_gt(self.seg[0] - r) & t.cmp_lt(self.seg[1] + r) & d2.cmp_lt(r * r);
        hit.move_mask() as u32
    }
}

impl Wide {
    fn lane_box(&self, j: usize) -> Aabb {
        Aabb::new(
            Vec3::new(self.lo[0][j], self.lo[1][j], self.lo[2][j]),
            Vec3::new(self.hi[0][j], self.hi[1][j], self.hi[2][j]),
        )
    }

    fn set_box(&mut self, j: usize, b: Aabb) {
        for a in 0..3 {
            self.lo[a][j] = b.min[a];
            self.hi[a][j] = b.max[a];
        }
    }
}

impl OwnDiscs {
    fn set(&mut self, lane: usize, slot: u32, x: Vec3, r: f32) {
        self.x[lane] = x.x;
        self.y[lane] = x.y;
        self.z[lane] = x.z;
        self.r2[lane] = r * r;
        self.slots[lane] = slot;
    }
}

/// The disc hierarchy of a kD-tree.
#[derive(Clone, Debug)]
pub struct Bbh {
    wide: Vec<Wide>,
    /// The discs of every leaf, in slot order.
    quads: Vec<LeafQuad>,
    /// The whole tree's box in lane 0 (the root wide node's own photons lie in it).
    root: Box<Wide>,
    /// `max_i |x_i| + r_i`: the scale of the coordinates the traversal rounds.
    extent: f32,
}

impl Bbh {
    /// Builds the kD-tree nodes' boxes bottom-up, `box_i = [x_i - r_i, x_i + r_i] U box_left U
    /// box_right`, then the wide nodes over them.
    ///
    /// Children have larger slots than their parent (pre-order), so one reverse pass over the
    /// slots completes every child before its parent: no recursion, no stack. `radii` is in
    /// tree order (e.g. from [`super::radius::adaptive_radii`]).
    ///
    /// # Panics
    /// When `radii.len() != tree.len()`, or when the hierarchy does not fit in memory (see
    /// [`try_build`](Self::try_build)).
    pub fn build(tree: &KdTree, radii: &[f32]) -> Bbh {
        Self::try_build(tree, radii).unwrap_or_else(|e| panic!("{e}"))
    }

    /// [`build`](Self::build), with an error instead of an abort when the boxes, the wide
    /// nodes or the leaf records cannot be allocated.
    ///
    /// # Panics
    /// When `radii.len() != tree.len()`.
    pub fn try_build(tree: &KdTree, radii: &[f32]) -> Result<Bbh, AllocError> {
        assert_eq!(radii.len(), tree.len(), "one radius per photon");
        let points = tree.points();
        let mut boxes: Vec<Aabb> = try_collect(
            points
                .iter()
                .zip(radii)
                .map(|(&x, &r)| Aabb::new(x - r, x + r)),
            "the photon-disc hierarchy's boxes",
        )?;
        for node in (0..tree.len() as u32).rev() {
            let (l, r) = tree.children(node);
            for child in [l, r].into_iter().flatten() {
                let c = boxes[child as usize];
                boxes[node as usize] = boxes[node as usize].union(&c);
            }
        }
        let extent = points
            .iter()
            .zip(radii)
            .map(|(x, &r)| x.length() + r)
            .fold(0.0f32, f32::max);
        const WIDE: &str = "the photon-disc hierarchy's wide nodes";
        const LEAVES: &str = "the photon-disc hierarchy's leaf list";
        let mut wide = Vec::new();
        let mut leaf_lanes: Vec<(u32, usize, usize)> = Vec::new();
        if !points.is_empty() {
            // A worklist instead of recursion: the kD-tree node each wide node stands for.
            let mut pending = vec![(0u32, 0usize, 1usize)];
            wide.push(Self::empty_wide());
            while let Some((root, index, depth)) = pending.pop() {
                assert!(
                    8 * depth + 4 <= STACK,
                    "BBH deeper than a balanced kD-tree allows ({depth} wide levels)"
                );
                let mut w = Self::empty_wide();
                let mut own = 0;
                let mut lanes: Vec<u32> = Vec::with_capacity(4);
                // Own photons first, then lanes: `own` counts the former.
                if tree.subtree_len(root) <= LEAF_SCAN {
                    lanes.push(root);
                } else {
                    w.own
                        .set(own, root, points[root as usize], radii[root as usize]);
                    own += 1;
                    let (l, r) = tree.children(root);
                    for c in [l, r].into_iter().flatten() {
                        if tree.subtree_len(c) <= LEAF_SCAN {
                            lanes.push(c);
                        } else {
                            w.own.set(own, c, points[c as usize], radii[c as usize]);
                            own += 1;
                            let (gl, gr) = tree.children(c);
                            lanes.extend([gl, gr].into_iter().flatten());
                        }
                    }
                }
                w.own.count = own as u32;
                for (j, &sub) in lanes.iter().enumerate() {
                    w.set_box(j, boxes[sub as usize]);
                    w.first[j] = sub;
                    w.len[j] = tree.subtree_len(sub);
                    w.valid |= 1 << j;
                    if w.len[j] <= LEAF_SCAN {
                        w.leaves |= 1 << j;
                        try_push(&mut leaf_lanes, (sub, index, j), LEAVES)?;
                    } else {
                        w.inner[j] = wide.len() as u32;
                        pending.push((sub, wide.len(), depth + 1));
                        try_push(&mut wide, Self::empty_wide(), WIDE)?;
                    }
                }
                wide[index] = w;
            }
            // The traversal's partner for a lone node: no lane, no photon of its own.
            try_push(&mut wide, Self::empty_wide(), WIDE)?;
        }
        let mut root = Self::empty_wide();
        if let Some(&b) = boxes.first() {
            root.set_box(0, b);
            root.len[0] = tree.len() as u32;
            root.valid = 1;
        }
        // The kD-tree nodes' boxes are in the wide nodes now: freed before the quads are
        // allocated, so the build's peak holds one of the two.
        drop(boxes);
        // Leaves in slot order, so the quads follow the photons' tree order.
        leaf_lanes.sort_unstable();
        let n_quads = leaf_lanes
            .iter()
            .map(|&(_, index, j)| 1 + (wide[index].len[j] as usize).div_ceil(4))
            .sum();
        let mut quads = try_with_capacity(n_quads, "the photon-disc hierarchy's leaf records")?;
        for &(first, index, j) in &leaf_lanes {
            let w = &mut wide[index];
            w.inner[j] = quads.len() as u32;
            quads.push(Self::leaf_spheres(points, radii, first, w.len[j]));
            for q in (first..first + w.len[j]).step_by(4) {
                let mut quad = EMPTY_QUAD;
                for (lane, slot) in (q..(q + 4).min(first + w.len[j])).enumerate() {
                    let (x, r) = (points[slot as usize], radii[slot as usize]);
                    quad.lanes[0][lane] = x.x;
                    quad.lanes[1][lane] = x.y;
                    quad.lanes[2][lane] = x.z;
                    quad.lanes[3][lane] = r * r;
                }
                quads.push(quad);
            }
        }
        Ok(Bbh {
            wide,
            quads,
            root: Box::new(root),
            extent,
        })
    }

    /// The sphere record of the leaf of slots `first..first + len`: lane `k` bounds quad `k`'s
    /// discs, centred on their boxes' centre `c`, with `R >= |x_i - c| + r_i` for each (in f64,
    /// then rounded up to f32).
    fn leaf_spheres(points: &[Vec3], radii: &[f32], first: u32, len: u32) -> LeafQuad {
        let mut rec = LeafQuad {
            lanes: [[0.0; 4], [0.0; 4], [0.0; 4], [f32::NEG_INFINITY; 4]],
        };
        for (k, q) in (first..first + len).step_by(4).enumerate() {
            let slots = q as usize..(q + 4).min(first + len) as usize;
            let mut b = Aabb::EMPTY;
            for i in slots.clone() {
                b = b.union(&Aabb::new(points[i] - radii[i], points[i] + radii[i]));
            }
            let c = (b.min + b.max) * 0.5;
            let r = slots
                .map(|i| (points[i].as_dvec3() - c.as_dvec3()).length() + radii[i] as f64)
                .fold(0.0f64, f64::max);
            let mut r32 = r as f32;
            if (r32 as f64) < r {
                // The next f32 up (`r32` is finite and not negative; `f32::next_up` is newer
                // than the MSRV).
                r32 = f32::from_bits(r32.to_bits() + 1);
            }
            for (a, v) in [c.x, c.y, c.z, r32].into_iter().enumerate() {
                rec.lanes[a][k] = v;
            }
        }
        rec
    }

    fn empty_wide() -> Wide {
        Wide {
            lo: [[0.0; 4]; 3],
            hi: [[0.0; 4]; 3],
            first: [0; 4],
            len: [0; 4],
            inner: [NO_NODE; 4],
            own: OwnDiscs {
                x: [0.0; 4],
                y: [0.0; 4],
                z: [0.0; 4],
                r2: [0.0; 4],
                slots: [NO_NODE; 4],
                count: 0,
            },
            valid: 0,
            leaves: 0,
            pad: 0,
        }
    }

    /// The hierarchy's arrays (wide nodes, leaf records, the root, the coordinates' extent),
    /// for a maps file.
    pub fn parts(&self) -> (&[Wide], &[LeafQuad], &Wide, f32) {
        (&self.wide, &self.quads, &self.root, self.extent)
    }

    /// A hierarchy from the arrays [`parts`](Self::parts) gave for a tree of `photons` slots,
    /// after checking what a traversal relies on: slot ranges inside the tree, leaf records
    /// and inner nodes inside their arrays, children after their parents (so a traversal
    /// ends), the depth the fixed stack holds, and the empty sentinel last. `Err` names what
    /// is inconsistent.
    pub fn from_parts(
        wide: Vec<Wide>,
        quads: Vec<LeafQuad>,
        root: Wide,
        extent: f32,
        photons: usize,
    ) -> Result<Bbh, String> {
        let n = photons as u64;
        let bad = |what: String| Err(format!("the photon-disc hierarchy: {what}"));
        if !extent.is_finite() || extent < 0.0 {
            return bad(format!("extent {extent}"));
        }
        if root.valid > 1 || (n > 0 && (root.valid != 1 || root.len[0] as u64 != n)) {
            return bad("its root does not span the photons".into());
        }
        match wide.last() {
            None if n == 0 => {}
            Some(s) if n > 0 && s.valid == 0 && s.own.count == 0 => {}
            _ => return bad("no traversal sentinel where one belongs".into()),
        }
        let mut depth = vec![0u32; wide.len()];
        for (i, w) in wide.iter().enumerate() {
            if w.valid > 0xf || w.leaves & !w.valid != 0 || w.own.count > 3 {
                return bad(format!("wide node {i} has invalid lanes"));
            }
            if w.own.slots[..w.own.count as usize]
                .iter()
                .any(|&s| s as u64 >= n)
            {
                return bad(format!("wide node {i} holds a photon past the tree"));
            }
            for j in (0..4).filter(|j| w.valid >> j & 1 == 1) {
                let (first, len, inner) = (w.first[j] as u64, w.len[j] as u64, w.inner[j] as usize);
                if first + len > n {
                    return bad(format!("wide node {i} spans slots past the tree"));
                }
                let fits = if w.leaves >> j & 1 == 1 {
                    len <= LEAF_SCAN as u64
                        && (inner as u64) + 1 + len.div_ceil(4) <= quads.len() as u64
                } else {
                    inner > i && inner + 1 < wide.len()
                };
                if !fits {
                    return bad(format!("wide node {i} points past its arrays"));
                }
                if w.leaves >> j & 1 == 0 {
                    depth[inner] = depth[i] + 1;
                    if 8 * (depth[inner] as usize + 1) + 4 > STACK {
                        return bad("deeper than a traversal's stack holds".into());
                    }
                }
            }
        }
        Ok(Bbh {
            wide,
            quads,
            root: Box::new(root),
            extent,
        })
    }

    /// Every box of the hierarchy with the slots of the kD-tree subtree it bounds.
    pub fn boxes(&self) -> impl Iterator<Item = (Aabb, std::ops::Range<u32>)> + '_ {
        self.wide.iter().flat_map(|w| {
            (0..4)
                .filter(move |j| w.valid >> j & 1 == 1)
                .map(move |j| (w.lane_box(j), w.first[j]..w.first[j] + w.len[j]))
        })
    }

    /// Memory held by the hierarchy, in bytes.
    pub fn bytes(&self) -> u64 {
        (self.wide.len() * std::mem::size_of::<Wide>()
            + self.quads.len() * std::mem::size_of::<LeafQuad>()) as u64
    }

    /// Number of wide nodes (the traversal's empty sentinel not counted).
    pub fn len(&self) -> usize {
        self.wide.len().saturating_sub(1)
    }

    /// Whether the hierarchy holds no node.
    pub fn is_empty(&self) -> bool {
        self.wide.is_empty()
    }

    /// Visits every photon the segment `ray.origin + t ray.dir`, `t in [tmin, tmax]`, may
    /// gather: the own photons of every wide node reached, and every slot of every leaf quad
    /// whose sphere the segment crosses in a leaf whose box it overlaps (boxes, spheres and
    /// segment padded by a few ulps, see `SLACK_EPSILONS`); calls `visit(slot)` for each (the
    /// caller runs `disc_hit` on that photon) and returns the number of slots visited.
    /// `ray.dir` must be the unit `w` given to `disc_hit`. No slot is visited twice.
    ///
    /// Wide nodes are visited depth first, two a step, from a fixed stack of `STACK` entries
    /// (`build` checks the depth), leaves in batches (see
    /// [`visit_segment_blocks`](Self::visit_segment_blocks)). A gather visits every overlap,
    /// so front-to-back order buys nothing (no early exit; measured: see
    /// docs/benchmarks.md). A segment with `tmin >= tmax` (or NaN
    /// bounds) gathers nothing under the open-interval rule and visits nothing.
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
    /// the slots `start..start + len`, either one own photon (`len == 1`) or the discs of one
    /// leaf quad (`len <= 4`). The same slots, in the same order, as `visit_segment`; returns
    /// their number.
    pub fn visit_segment_ranges(
        &self,
        ray: &Ray,
        tmin: f32,
        tmax: f32,
        mut visit: impl FnMut(u32, u32),
    ) -> u64 {
        let mut slots = 0u64;
        let mut blocks = |v: Visit<'_>| match v {
            Visit::Own(own) => {
                for &slot in &own.slots[..own.count as usize] {
                    visit(slot, 1);
                    slots += 1;
                }
            }
            Visit::Quads { refs, quads } => {
                for r in refs {
                    let r2 = quads[r.quad as usize].lanes[3];
                    let len = r2.iter().filter(|&&r2| r2 >= 0.0).count() as u32;
                    visit(r.slot, len);
                    slots += len as u64;
                }
            }
        };
        self.visit_segment_blocks(ray, tmin, tmax, &mut blocks);
        slots
    }

    /// The traversal itself: hands `visitor` every reached wide node's own photons and the
    /// quads of overlapped leaves whose spheres the segment crosses, so the caller can test
    /// four discs in one vectorised step; returns the disc lanes handed over (a quad's
    /// padding included: testing it costs the same). The order is fixed by the hierarchy and
    /// the segment alone.
    ///
    /// Two things keep the per-node dependency chain (pop, load, slab test, push: ~100
    /// cycles, measured) from setting the pace:
    /// - Two wide nodes per step, the top two of the stack (or the top one and an empty
    ///   sentinel), so their slab tests overlap. (Three or four per step measured no faster.)
    /// - Overlapped leaves wait in a small queue, written without a branch like the stack,
    ///   and are tested `BATCH` at a time, so the disc tests run in a loop of fixed length
    ///   instead of one whose length (0 to 4 leaves per node) mispredicted about once a node.
    ///
    /// A leaf's quad spheres spare about 40% of its quads the disc test (at 1e6 photons of
    /// the benchmark, 2.25 of a leaf's 4 quads remain; see docs/benchmarks.md).
    pub fn visit_segment_blocks(
        &self,
        ray: &Ray,
        tmin: f32,
        tmax: f32,
        visitor: &mut impl BlockVisitor,
    ) -> u64 {
        use wide::{f32x4, CmpLe};
        if self.wide.is_empty() || tmin.is_nan() || tmax.is_nan() || tmin >= tmax {
            return 0;
        }
        let slack = SLACK_EPSILONS * f32::EPSILON * (ray.origin.length() + self.extent);
        // The slab test, four boxes per step. Padding a box by `slack` is padding the origin
        // the other way: `(min - slack) - o ~ min - (o + slack)` (within the slack's own
        // margin). For `dir[a] == 0`, `inv = +-inf`: a ray outside the slab gives `-inf..-inf`
        // or `inf..inf` and is culled. `0 * inf = NaN` needs the origin exactly on a padded
        // box's plane, `slack` outside the photons' spheres, where culling is as safe as not.
        let inv = ray.dir.recip();
        let o = ray.origin;
        let lo_o = [o.x + slack, o.y + slack, o.z + slack].map(f32x4::splat);
        let hi_o = [o.x - slack, o.y - slack, o.z - slack].map(f32x4::splat);
        let inv = [inv.x, inv.y, inv.z].map(f32x4::splat);
        let (seg0, seg1) = (f32x4::splat(tmin - slack), f32x4::splat(tmax + slack));
        let overlaps = |w: &Wide| -> u32 {
            let ta = [0, 1, 2].map(|a| (f32x4::new(w.lo[a]) - lo_o[a]) * inv[a]);
            let tb = [0, 1, 2].map(|a| (f32x4::new(w.hi[a]) - hi_o[a]) * inv[a]);
            let near = [0, 1, 2].map(|a| ta[a].fast_min(tb[a]));
            let far = [0, 1, 2].map(|a| ta[a].fast_max(tb[a]));
            // Reduced pairwise: two dependent steps instead of three.
            let t0 = near[0].fast_max(near[1]).fast_max(near[2].fast_max(seg0));
            let t1 = far[0].fast_min(far[1]).fast_min(far[2].fast_min(seg1));
            t0.cmp_le(t1).move_mask() as u32 & w.valid
        };
        // The root wide node's own photons lie in the whole tree's box, which no lane holds.
        if overlaps(&self.root) == 0 {
            return 0;
        }
        let mut visited = 0u64;
        let spheres = SphereLanes {
            o: [o.x, o.y, o.z].map(f32x4::splat),
            w: [ray.dir.x, ray.dir.y, ray.dir.z].map(f32x4::splat),
            seg: [seg0, seg1],
            slack: f32x4::splat(slack),
        };
        // The stack without a branch per push: every lane's wide node is written and the top
        // advances only past the overlapped inner ones; `top & (STACK - 1)` never wraps
        // (`build` checks the depth against `STACK`) and only spares the bounds checks.
        let mut stack = [0u32; STACK];
        let mut top = 1usize;
        // Overlapped leaves, `(sphere record, first slot)`, in a ring: between two batches at
        // most `BATCH - 1 + 8` wait and 4 more are written past the tail.
        let mut queue = [(0u32, 0u32); QUEUE];
        let (mut head, mut tail) = (0usize, 0usize);
        let mut list = [QuadRef::default(); QUAD_LIST];
        let sentinel = (self.wide.len() - 1) as u32;
        while top > 0 {
            let mut ids = [sentinel; 2];
            for id in &mut ids {
                let take = (top > 0) as usize;
                top -= take;
                *id = if take == 1 {
                    stack[top & (STACK - 1)]
                } else {
                    sentinel
                };
            }
            // Reached only through a lane whose box the segment overlaps: that box holds the
            // node's own photons and its lanes' subtrees.
            let ws = ids.map(|i| &self.wide[i as usize]);
            let ms = ws.map(overlaps);
            for w in ws {
                if w.own.count > 0 {
                    visitor.visit(Visit::Own(&w.own));
                    visited += w.own.count as u64;
                }
            }
            for (w, m) in ws.iter().zip(ms) {
                let leaves = m & w.leaves;
                for j in 0..4 {
                    queue[tail & (QUEUE - 1)] = (w.inner[j], w.first[j]);
                    tail += ((leaves >> j) & 1) as usize;
                }
            }
            // The second node's children first: the levels on the stack then never decrease
            // from bottom to top, so a level holds at most the 8 children of the two nodes
            // last popped from the level above (see `STACK`). Lanes in reverse, so that the
            // subtrees of a node pop in tree order.
            for (w, m) in ws.iter().zip(ms).rev() {
                let inner = m & !w.leaves;
                for j in (0..4).rev() {
                    stack[top & (STACK - 1)] = w.inner[j];
                    top += ((inner >> j) & 1) as usize;
                }
            }
            if tail - head >= BATCH {
                let batch: [_; BATCH] = std::array::from_fn(|i| queue[(head + i) & (QUEUE - 1)]);
                visited += self.visit_leaves(&spheres, &batch, &mut list, visitor);
                head += BATCH;
            }
        }
        // Fewer than `BATCH` remain (a batch runs as soon as `BATCH` wait).
        let rest: [_; BATCH] = std::array::from_fn(|i| queue[(head + i) & (QUEUE - 1)]);
        visited + self.visit_leaves(&spheres, &rest[..tail - head], &mut list, visitor)
    }

    /// The leaf stage of a traversal, on at most `BATCH` queued leaves `(sphere record, first
    /// slot)`: reads all their records first, then tests each leaf's quad spheres in
    /// one four-lane step and hands the visitor, in one [`Visit::Quads`], every quad whose
    /// sphere the segment crosses; returns the disc lanes tested (padding included: it costs
    /// the same).
    ///
    /// Reading the records before the tests puts their cache misses in flight together; read
    /// by the tests as they came, they were waited for one leaf at a time (measured: see
    /// docs/benchmarks.md).
    #[inline(always)]
    fn visit_leaves(
        &self,
        spheres: &SphereLanes,
        leaves: &[(u32, u32)],
        list: &mut [QuadRef; QUAD_LIST],
        visitor: &mut impl BlockVisitor,
    ) -> u64 {
        // Five lines a leaf whatever its length (its sphere record and up to four quads; past
        // the end, the next leaf's), so the loop has no branch to mispredict.
        let last = self.quads.len() - 1;
        for &(rec, _) in leaves {
            for k in 0..5 {
                std::hint::black_box(self.quads[(rec as usize + k).min(last)].lanes[0][0]);
            }
        }
        // Written without a branch, like the stack: every lane's entry is written and the end
        // advances past the crossed ones only (lanes past a leaf's last quad never are).
        let mut n = 0usize;
        for &(rec, start) in leaves {
            let m = spheres.crosses(&self.quads[rec as usize]);
            for k in 0..4u32 {
                list[n & (QUAD_LIST - 1)] = QuadRef {
                    quad: rec + 1 + k,
                    slot: start + 4 * k,
                };
                n += ((m >> k) & 1) as usize;
            }
        }
        let refs = &list[..n.min(QUAD_LIST)];
        visitor.visit(Visit::Quads {
            refs,
            quads: &self.quads,
        });
        4 * refs.len() as u64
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

    /// Trees of one to a few wide nodes: the traversal pairs a lone node with the empty
    /// sentinel, and its leaf queue never fills a batch.
    #[test]
    fn small_trees_gather_exactly_the_brute_force_set() {
        let mut rng = Rng::new(11, Domain::Test, 10);
        for n in [1usize, 2, 15, 16, 17, 40, 100, 300] {
            let (pts, radii) = random_cloud(n, 12 + n as u64, Vec3::ZERO, 1.0);
            let tree = KdTree::build(&pts);
            let radii: Vec<f32> = tree
                .order()
                .iter()
                .map(|&i| radii[i as usize] * 20.0)
                .collect();
            let bbh = Bbh::build(&tree, &radii);
            let mut hits = 0;
            for s in 0..400 {
                let o = (rand3(&mut rng) - 0.5) * 3.0;
                let ray = Ray::new(o, rand_dir(&mut rng));
                let expect = gather_brute(tree.points(), &radii, &ray, 0.0, 4.0);
                let got = gather_bbh(&bbh, tree.points(), &radii, &ray, 0.0, 4.0);
                assert_eq!(got, expect, "n = {n}, segment {s}");
                hits += expect.len();
            }
            assert!(hits > 0, "n = {n}: the segments must gather photons");
        }
    }

    #[test]
    fn every_box_contains_its_subtree_and_every_photon_is_reached_once() {
        for n in [1usize, 5, 16, 17, 40, 5000] {
            let (pts, radii) = random_cloud(n, 7, Vec3::ONE, 3.0);
            let tree = KdTree::build(&pts);
            let radii: Vec<f32> = tree.order().iter().map(|&i| radii[i as usize]).collect();
            let bbh = Bbh::build(&tree, &radii);
            for (b, slots) in bbh.boxes() {
                for i in slots {
                    let (x, r) = (tree.points()[i as usize], radii[i as usize]);
                    assert!(
                        b.contains(x - r) && b.contains(x + r),
                        "a box leaves out photon {i} of its subtree"
                    );
                }
            }
            // Own photons and leaf lanes partition the slots: none left out, none twice. A
            // leaf's quads hold its discs, lane by lane, and padding that gathers nothing;
            // its sphere record bounds each quad's discs and no lane past its last quad.
            let mut seen = vec![0u32; n];
            for w in &bbh.wide {
                for &s in &w.own.slots[..w.own.count as usize] {
                    seen[s as usize] += 1;
                }
                for j in 0..4 {
                    if w.leaves >> j & 1 == 1 {
                        let spheres = bbh.quads[w.inner[j] as usize].lanes;
                        let n_quads = (w.len[j] as usize).div_ceil(4);
                        for (k, &r) in spheres[3].iter().enumerate() {
                            if k >= n_quads {
                                assert_eq!(r, f32::NEG_INFINITY, "lane {k} past the last quad");
                                continue;
                            }
                            let c = glam::DVec3::new(
                                spheres[0][k] as f64,
                                spheres[1][k] as f64,
                                spheres[2][k] as f64,
                            );
                            let first = w.first[j] as usize + 4 * k;
                            let end = (first + 4).min((w.first[j] + w.len[j]) as usize);
                            let discs = tree.points()[first..end].iter().zip(&radii[first..end]);
                            for (x, &rx) in discs {
                                let reach = (x.as_dvec3() - c).length() + rx as f64;
                                assert!(reach <= r as f64, "sphere {k} leaves out {x}");
                            }
                        }
                        let quads = &bbh.quads[w.inner[j] as usize + 1..];
                        for k in 0..n_quads * 4 {
                            let q = quads[k / 4].lanes;
                            let (x, r2) = (
                                Vec3::new(q[0][k % 4], q[1][k % 4], q[2][k % 4]),
                                q[3][k % 4],
                            );
                            let s = w.first[j] + k as u32;
                            if k < w.len[j] as usize {
                                seen[s as usize] += 1;
                                let r = radii[s as usize];
                                assert_eq!((x, r2), (tree.points()[s as usize], r * r));
                            } else {
                                assert_eq!(r2, -1.0, "padding lane {k} of a leaf of {}", w.len[j]);
                            }
                        }
                    }
                }
            }
            assert!(seen.iter().all(|&c| c == 1), "n = {n}: {seen:?}");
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
