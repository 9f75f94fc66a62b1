//! A balanced kD-tree over photon positions, one photon per node (Jensen's photon map layout).
//!
//! # Layout
//! Nodes live in **pre-order**: the root is slot 0, a node's left child (if any) is the next slot
//! and its right child follows the whole left subtree. So
//! - every subtree is one contiguous slot range `[node, node + len)`, which makes tree order
//!   spatially coherent (radius queries in tree order hit warm cache lines) and lets a k-NN query
//!   prune a subtree on ties by index alone (every slot in it is `>= node`);
//! - the near-child descent of a query, which takes the left child half the time, reads the very
//!   next 16-byte node, usually in the same cache line;
//! - children have larger slots than their parent, so a bottom-up pass (the BBH) is one reverse
//!   loop over the slots, with no recursion and no stack.
//!
//! A node is 16 bytes: the photon position and `len << 2 | axis`. Children are implicit: a node
//! of subtree length `len` has a left child iff `len >= 2`, of length `len / 2`, and a right
//! child iff `len >= 3`, of length `len - 1 - len / 2`.
//!
//! # Splits
//! Each node splits at the median along the **widest axis of its points' bounds** rather than
//! cycling x, y, z: photon maps are anisotropic (beams, caustics, thin media), and on collinear
//! or planar sets cycling would spend two levels of every three on axes that separate nothing.
//! Median splits keep the tree balanced whatever the data: depth `<= floor(log2 n) + 1`.

use crate::math::Vec3;
use crate::memory::{try_collect, try_filled, AllocError};

/// Largest photon count a tree can hold. A node packs `len << 2 | axis` into the bits of an f32
/// lane; keeping it below the NaN exponent means no platform can quiet it in a copy.
pub const MAX_POINTS: usize = (0x7f80_0000 >> 2) - 1;

/// Subtrees of at most this many points are scanned as one bucket by
/// [`KdTree::kth_nearest_dist2`] (a bucket of contiguous slots, like kiddo's leaves).
const LEAF_SCAN: u32 = 32;

/// Below this subtree size the build stays on the current thread.
const PARALLEL_BUILD_THRESHOLD: usize = 1 << 14;

/// One k-NN result: the squared distance `|x_index - q|^2` and the tree slot `index`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Neighbor {
    pub dist2: f32,
    pub index: u32,
}

impl Neighbor {
    /// The total order of k-NN results: by distance, ties by slot.
    #[inline]
    fn precedes(&self, other: &Neighbor) -> bool {
        self.dist2 < other.dist2 || (self.dist2 == other.dist2 && self.index < other.index)
    }
}

/// Reusable scratch space of [`KdTree::kth_nearest_dist2`] (one per thread).
#[derive(Clone, Debug, Default)]
pub struct KthScratch {
    cand: Vec<f32>,
    stack: Vec<StackEntry>,
}

/// A pending far subtree of a k-NN query: its lower distance bound and cell offsets.
#[derive(Clone, Copy, Debug)]
struct StackEntry {
    node: u32,
    bound: f32,
    off: [f32; 4],
}

/// A tree node as stored (and as a maps file holds it): public only so that the file's
/// reader can allocate and fill an array of them ([`KdTree::from_parts`] checks them).
#[derive(Clone, Copy, Debug, Default, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct Node {
    /// x, y, z, then the bits of `meta`: 16 bytes, and `c[axis]` needs no bounds check.
    c: [f32; 4],
}

impl Node {
    /// `len << 2 | axis`, with `len` the subtree length and `axis` the split axis.
    #[inline]
    fn meta(&self) -> u32 {
        self.c[3].to_bits()
    }

    #[inline]
    fn len(&self) -> u32 {
        self.meta() >> 2
    }

    #[inline]
    fn axis(&self) -> usize {
        (self.meta() & 3) as usize
    }

    #[inline]
    fn point(&self) -> Vec3 {
        Vec3::new(self.c[0], self.c[1], self.c[2])
    }
}

/// A balanced kD-tree over a set of points, stored in tree order (see the module doc).
#[derive(Clone, Debug)]
pub struct KdTree {
    nodes: Vec<Node>,
    points: Vec<Vec3>,
    order: Vec<u32>,
}

/// The squared Euclidean distance every query and every oracle uses, so that results compare
/// bit for bit.
#[inline]
pub fn dist2(a: Vec3, b: Vec3) -> f32 {
    let d = a - b;
    d.x * d.x + d.y * d.y + d.z * d.z
}

impl KdTree {
    /// Builds the tree by recursive median splits on the widest axis: `O(n log n)` time.
    ///
    /// The recursion depth is at most `floor(log2 n) + 1` because every split halves the
    /// subtree, so it cannot overflow the call stack. Subtrees of at least 16 Ki points are built
    /// in parallel. Points must be finite (NaN coordinates give a valid but useless tree).
    ///
    /// # Panics
    /// When `points.len() > MAX_POINTS`, or when the tree does not fit in memory (see
    /// [`try_build`](Self::try_build)).
    pub fn build(points: &[Vec3]) -> KdTree {
        Self::try_build(points).unwrap_or_else(|e| panic!("{e}"))
    }

    /// [`build`](Self::build), with an error instead of an abort when a buffer (44 bytes per
    /// point at the peak) cannot be allocated.
    ///
    /// # Panics
    /// When `points.len() > MAX_POINTS`.
    pub fn try_build(points: &[Vec3]) -> Result<KdTree, AllocError> {
        assert!(
            points.len() <= MAX_POINTS,
            "kD-tree holds at most {MAX_POINTS} points"
        );
        let mut items: Vec<(Vec3, u32)> = try_collect(
            points.iter().enumerate().map(|(i, &p)| (p, i as u32)),
            "the kD-tree build's points",
        )?;
        let mut nodes = try_filled(points.len(), Node::default(), "the kD-tree nodes")?;
        build_subtree(&mut items, &mut nodes);
        Ok(KdTree {
            nodes,
            points: try_collect(items.iter().map(|&(p, _)| p), "the kD-tree's points")?,
            order: try_collect(items.iter().map(|&(_, i)| i), "the kD-tree's order")?,
        })
    }

    /// The tree's arrays (nodes, points, order), for a maps file.
    pub fn parts(&self) -> (&[Node], &[Vec3], &[u32]) {
        (&self.nodes, &self.points, &self.order)
    }

    /// A tree from the arrays [`parts`](Self::parts) gave, after checking that they are one
    /// tree's: equal lengths, the root spanning every slot, and every node's subtree inside the
    /// slots after it with its children's lengths adding up (so no query can index out of
    /// bounds). `Err` names what is inconsistent.
    pub fn from_parts(
        nodes: Vec<Node>,
        points: Vec<Vec3>,
        order: Vec<u32>,
    ) -> Result<KdTree, String> {
        let n = nodes.len();
        if points.len() != n || order.len() != n || n > MAX_POINTS {
            return Err(format!(
                "a kD-tree of {n} nodes with {} points and {} order entries",
                points.len(),
                order.len()
            ));
        }
        if n > 0 && nodes[0].len() as usize != n {
            return Err(format!(
                "a kD-tree whose root spans {} of {n} slots",
                nodes[0].len()
            ));
        }
        for (i, node) in nodes.iter().enumerate() {
            // The build's layout: pre-order, the left subtree (`len / 2` nodes) right after
            // the node, the right one (the rest) after it.
            let len = node.len() as usize;
            let (left, right) = (len / 2, len.saturating_sub(1 + len / 2));
            let child = |c: usize, want: usize| {
                want == 0 || nodes.get(c).is_some_and(|c| c.len() as usize == want)
            };
            if len == 0
                || i + len > n
                || node.axis() > 2
                || node.point().to_array().map(f32::to_bits)
                    != points[i].to_array().map(f32::to_bits)
                || !child(i + 1, left)
                || !child(i + 1 + left, right)
            {
                return Err(format!("kD-tree node {i} is inconsistent"));
            }
        }
        Ok(KdTree {
            nodes,
            points,
            order,
        })
    }

    /// Memory held by the tree (nodes, points in tree order, order), in bytes.
    pub fn bytes(&self) -> u64 {
        (self.nodes.len() * std::mem::size_of::<Node>()
            + self.points.len() * std::mem::size_of::<Vec3>()
            + self.order.len() * 4) as u64
    }

    /// Number of points (= nodes).
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Whether the tree holds no point.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// The points in tree order: slot `i` holds node `i`'s point.
    pub fn points(&self) -> &[Vec3] {
        &self.points
    }

    /// Tree slot -> index into the slice given to [`KdTree::build`]. Permute per-photon
    /// attributes with `attr_tree[i] = attr_input[order[i]]`.
    pub fn order(&self) -> &[u32] {
        &self.order
    }

    /// The root's slot, `None` for an empty tree.
    pub fn root(&self) -> Option<u32> {
        (!self.nodes.is_empty()).then_some(0)
    }

    /// The left and right children of `node`. The left subtree's points have
    /// `p[axis] <= split`, the right's `p[axis] >= split`, with `split = points()[node][axis]`.
    pub fn children(&self, node: u32) -> (Option<u32>, Option<u32>) {
        let len = self.nodes[node as usize].len();
        let left = (len >= 2).then_some(node + 1);
        let right = (len >= 3).then(|| node + 1 + len / 2);
        (left, right)
    }

    /// The split axis (0 = x, 1 = y, 2 = z) of `node`.
    pub fn split_axis(&self, node: u32) -> usize {
        self.nodes[node as usize].axis()
    }

    /// The number of nodes in the subtree rooted at `node`: it spans slots
    /// `node..node + subtree_len(node)`.
    pub fn subtree_len(&self, node: u32) -> u32 {
        self.nodes[node as usize].len()
    }

    /// The `min(k, n)` points nearest to `q`, in increasing `(dist2, index)` order, where
    /// `dist2 = |x_index - q|^2` (see [`dist2`]): exactly the first `k` of all points sorted by
    /// that key. `out` is cleared first and used as the search's candidate buffer.
    pub fn k_nearest(&self, q: Vec3, k: usize, out: &mut Vec<Neighbor>) {
        // The same set as the unordered search (same key, same tie-break), then sorted.
        self.k_nearest_unordered(q, k, out);
        out.sort_unstable_by(|a, b| a.dist2.total_cmp(&b.dist2).then(a.index.cmp(&b.index)));
    }

    /// The smallest subtree around `q` (found by its coordinates alone) with more than `2 k`
    /// points, as `(first slot, end slot)`: the bucket the k-NN searches scan first.
    fn seed_subtree(&self, q: Vec3, k: usize) -> (u32, usize) {
        let nodes = &self.nodes[..];
        let qa = q.extend(0.0).to_array();
        let seed_max = (2 * k).max(8) as u32;
        let mut seed = 0u32;
        loop {
            let nd = nodes[seed as usize];
            let len = nd.len();
            if len <= seed_max || len < 3 {
                break;
            }
            let axis = nd.axis();
            let left = seed + 1;
            seed = if qa[axis] <= nd.c[axis] {
                left
            } else {
                left + len / 2
            };
        }
        (seed, (seed + nodes[seed as usize].len()) as usize)
    }

    /// The `k`-th smallest squared distance `|x_i - q|^2` over all points (`k = min(k, n)`,
    /// every point counted once, ties counted with multiplicity): the radius of the k-NN
    /// ball, without the neighbours themselves. `INFINITY` for `k == 0` or an empty tree.
    /// Equal to `k_nearest(q, k)`'s last `dist2`, bit for bit.
    ///
    /// Faster than [`k_nearest`](Self::k_nearest) for three reasons, each exact:
    /// - only the value matters, so no heap: distances below the current k-th bound are
    ///   appended branch-free and cut back to the k smallest by a selection now and then
    ///   (see `Candidates`), and a subtree prunes when its bound is `>=` that k-th
    ///   distance (a point at exactly that distance cannot change it);
    /// - the candidates are seeded by a linear scan of the smallest subtree around `q` with
    ///   more than `2 k` points (contiguous slots in pre-order: a bucket, like kiddo's
    ///   leaves), so the traversal that follows starts with a tight bound; it skips that
    ///   subtree, so every point is still counted once;
    /// - the stack and candidates live in `scratch`, allocated once per thread.
    pub fn kth_nearest_dist2(&self, q: Vec3, k: usize, scratch: &mut KthScratch) -> f32 {
        self.kth_nearest_dist2_below(q, k, f32::INFINITY, scratch)
            .unwrap_or(f32::INFINITY)
    }

    /// [`kth_nearest_dist2`](Self::kth_nearest_dist2) given an upper bound: `Some` of the
    /// very same value when at least `k` points have `dist2 < bound2`, `None` otherwise (the
    /// bound was too tight). A bound lets the search reject every farther point from the
    /// start (a photon's neighbour gives one: see [`super::radius::adaptive_radii`]).
    pub fn kth_nearest_dist2_below(
        &self,
        q: Vec3,
        k: usize,
        bound2: f32,
        scratch: &mut KthScratch,
    ) -> Option<f32> {
        let k = k.min(self.nodes.len());
        if k == 0 {
            return None;
        }
        let nodes = &self.nodes[..];
        let KthScratch { cand, stack } = scratch;
        let mut kth = Candidates::new(cand, k, bound2);
        let qa = q.extend(0.0).to_array();
        // Descend by coordinates to the seed subtree.
        let (seed, seed_end) = self.seed_subtree(q, k);
        scan_bucket(nodes, seed as usize, seed_end, q, &mut kth);
        stack.clear();
        stack.push(StackEntry {
            node: 0,
            bound: 0.0,
            off: [0.0; 4],
        });
        // The incremental cell distance of `k_nearest` (Arya & Mount), exact in f32.
        while let Some(StackEntry {
            mut node,
            bound,
            mut off,
        }) = stack.pop()
        {
            if bound >= kth.top {
                continue;
            }
            while node != seed {
                let nd = nodes[node as usize];
                let len = nd.len();
                if len <= LEAF_SCAN {
                    // A small subtree is a bucket of contiguous slots: scan it without the
                    // per-node descent (the seed, if inside, has been counted already).
                    // The bucket minus the seed's slots, as the two ranges around them (one
                    // of them empty unless the seed lies inside the bucket).
                    let (a, b) = (node as usize, (node + len) as usize);
                    scan_bucket(nodes, a, b.min(seed as usize).max(a), q, &mut kth);
                    scan_bucket(nodes, a.max(seed_end).min(b), b, q, &mut kth);
                    break;
                }
                kth.offer(dist2(nd.point(), q));
                let top = kth.top;
                let axis = nd.axis();
                let diff = qa[axis] - nd.c[axis];
                let left = node + 1;
                let mut far_off = off;
                far_off[axis] = diff;
                let far_bound =
                    far_off[0] * far_off[0] + far_off[1] * far_off[1] + far_off[2] * far_off[2];
                let q_left = diff <= 0.0;
                if len >= 3 {
                    let right = left + len / 2;
                    let (near, far) = if q_left { (left, right) } else { (right, left) };
                    if far_bound < top {
                        stack.push(StackEntry {
                            node: far,
                            bound: far_bound,
                            off: far_off,
                        });
                    }
                    node = near;
                } else if q_left {
                    node = left;
                } else if far_bound < top {
                    node = left;
                    off = far_off;
                } else {
                    break;
                }
            }
        }
        kth.finish()
    }

    /// The same `min(k, n)` neighbours as [`k_nearest`](Self::k_nearest) (exactly the first
    /// `k` of all points by `(dist2, index)`), but not sorted: `out[0]` is the k-th nearest
    /// and `out[1..]` the `k - 1` nearer ones in no particular order. That is all a radiance
    /// estimate needs, and it saves the final sort. `out` is
    /// cleared first. Points must be finite (as for every query of the tree).
    ///
    /// The search of [`kth_nearest_dist2`](Self::kth_nearest_dist2) with [`Neighbor`]
    /// candidates (see `Candidates`): seeded by a scan of the smallest subtree around
    /// `q` with more than `2 k` points, buckets of at most `LEAF_SCAN` slots scanned linearly,
    /// and a subtree pruned when its bound and first slot come after the current k-th (the
    /// tie-break of `k_nearest`), so the kept set is the same whatever the visiting order.
    pub fn k_nearest_unordered(&self, q: Vec3, k: usize, out: &mut Vec<Neighbor>) {
        out.clear();
        let k = k.min(self.nodes.len());
        if k == 0 {
            return;
        }
        let nodes = &self.nodes[..];
        // Every real point precedes `NO_NEIGHBOR`.
        let mut kth = Candidates::new(out, k, NO_NEIGHBOR);
        let qa = q.extend(0.0).to_array();
        let (seed, seed_end) = self.seed_subtree(q, k);
        scan_bucket_neighbors(nodes, seed as usize, seed_end, q, &mut kth);
        // Every key in a subtree is at least (bound, first slot), as in `k_nearest`.
        let prunes = |bound: f32, node: u32, top: &Neighbor| {
            bound > top.dist2 || (bound == top.dist2 && node > top.index)
        };
        let mut stack: Vec<StackEntry> = Vec::with_capacity(64);
        stack.push(StackEntry {
            node: 0,
            bound: 0.0,
            off: [0.0; 4],
        });
        while let Some(StackEntry {
            mut node,
            bound,
            mut off,
        }) = stack.pop()
        {
            if prunes(bound, node, &kth.top) {
                continue;
            }
            while node != seed {
                let nd = nodes[node as usize];
                let len = nd.len();
                if len <= LEAF_SCAN {
                    let (a, b) = (node as usize, (node + len) as usize);
                    scan_bucket_neighbors(nodes, a, b.min(seed as usize).max(a), q, &mut kth);
                    scan_bucket_neighbors(nodes, a.max(seed_end).min(b), b, q, &mut kth);
                    break;
                }
                kth.offer(Neighbor {
                    dist2: dist2(nd.point(), q),
                    index: node,
                });
                let top = kth.top;
                let axis = nd.axis();
                let diff = qa[axis] - nd.c[axis];
                let left = node + 1;
                let mut far_off = off;
                far_off[axis] = diff;
                let far_bound =
                    far_off[0] * far_off[0] + far_off[1] * far_off[1] + far_off[2] * far_off[2];
                let q_left = diff <= 0.0;
                if len >= 3 {
                    let right = left + len / 2;
                    let (near, far) = if q_left { (left, right) } else { (right, left) };
                    if !prunes(far_bound, far, &top) {
                        stack.push(StackEntry {
                            node: far,
                            bound: far_bound,
                            off: far_off,
                        });
                    }
                    node = near;
                } else if q_left {
                    node = left;
                } else if !prunes(far_bound, left, &top) {
                    node = left;
                    off = far_off;
                } else {
                    break;
                }
            }
        }
        kth.finish();
    }

    /// The slots of all points in the **closed** ball `dist2(x, q) <= r * r` (with `r * r`
    /// rounded to f32 once), in traversal order. `out` is cleared first. A negative or NaN `r`
    /// gives no point.
    pub fn within_radius(&self, q: Vec3, r: f32, out: &mut Vec<u32>) {
        out.clear();
        if self.nodes.is_empty() || r.is_nan() || r < 0.0 {
            return;
        }
        let r2 = r * r;
        let qa = q.extend(0.0).to_array();
        let mut stack: Vec<u32> = Vec::with_capacity(64);
        stack.push(0);
        while let Some(mut node) = stack.pop() {
            loop {
                let nd = self.nodes[node as usize];
                if dist2(nd.point(), q) <= r2 {
                    out.push(node);
                }
                let len = nd.len();
                if len < 2 {
                    break;
                }
                let axis = nd.axis();
                let diff = qa[axis] - nd.c[axis];
                let reaches_other_side = diff * diff <= r2;
                let left = node + 1;
                if len >= 3 {
                    let right = node + 1 + len / 2;
                    let (near, far) = if diff <= 0.0 {
                        (left, right)
                    } else {
                        (right, left)
                    };
                    if reaches_other_side {
                        stack.push(far);
                    }
                    node = near;
                } else if diff <= 0.0 || reaches_other_side {
                    node = left;
                } else {
                    break;
                }
            }
        }
    }
}

/// Builds `items` into the pre-order subtree `nodes` (same length), reordering `items` so that
/// `items[i]` is node `i`'s point.
fn build_subtree(items: &mut [(Vec3, u32)], nodes: &mut [Node]) {
    let len = items.len();
    if len == 0 {
        return;
    }
    let mut lo = Vec3::splat(f32::INFINITY);
    let mut hi = Vec3::splat(f32::NEG_INFINITY);
    for &(p, _) in items.iter() {
        lo = lo.min(p);
        hi = hi.max(p);
    }
    let extent = hi - lo;
    let axis = if extent.x >= extent.y && extent.x >= extent.z {
        0
    } else if extent.y >= extent.z {
        1
    } else {
        2
    };
    let n_left = len / 2;
    if len >= 2 {
        items.select_nth_unstable_by(n_left, |a, b| a.0[axis].total_cmp(&b.0[axis]));
        // Median first (pre-order); the displaced item at 0 is <= median so it joins the left.
        items.swap(0, n_left);
    }
    let p = items[0].0;
    let meta = ((len as u32) << 2) | axis as u32;
    nodes[0] = Node {
        c: [p.x, p.y, p.z, f32::from_bits(meta)],
    };
    let (left_items, right_items) = items[1..].split_at_mut(n_left);
    let (left_nodes, right_nodes) = nodes[1..].split_at_mut(n_left);
    if len >= PARALLEL_BUILD_THRESHOLD {
        rayon::join(
            || build_subtree(left_items, left_nodes),
            || build_subtree(right_items, right_nodes),
        );
    } else {
        build_subtree(left_items, left_nodes);
        build_subtree(right_items, right_nodes);
    }
}

/// Offers `dist2(point, q)` of every slot in `a..b` to the k-th-distance candidates. Per
/// block of [`SCAN_BLOCK`] slots, the distances are computed first, then appended
/// branch-free.
#[inline]
fn scan_bucket(nodes: &[Node], a: usize, b: usize, q: Vec3, kth: &mut Candidates<f32>) {
    for block in nodes[a..b].chunks(SCAN_BLOCK) {
        let mut d = [f32::INFINITY; SCAN_BLOCK];
        for (dj, nd) in d.iter_mut().zip(block) {
            *dj = dist2(nd.point(), q);
        }
        kth.offer_block(d.iter().copied());
    }
}

/// The k first candidates seen so far, kept lazily: every candidate that precedes `top` is
/// appended (branch-free), and only when `FLUSH_FACTOR * k` have piled up are they cut back to
/// the k first by one selection, which also tightens `top` to the k-th of them. A binary heap
/// pays a sift-down with unpredictable branches for every insertion instead (measured: the
/// sift-down was 60% of the radius pass). `top` is always at least the k-th candidate seen
/// (or the caller's bound), so pruning by it is exact. Bare distances for
/// [`KdTree::kth_nearest_dist2`], [`Neighbor`]s (a total order: slots are unique, so the k
/// kept are exactly the first k whatever the visiting order) for
/// [`KdTree::k_nearest_unordered`].
struct Candidates<'a, T> {
    buf: &'a mut Vec<T>,
    len: usize,
    k: usize,
    top: T,
}

/// Candidates kept before a selection, in units of k.
const FLUSH_FACTOR: usize = 2;

/// The order of [`Candidates`].
trait Candidate: Copy {
    /// Strictly before `other`.
    fn precedes(&self, other: &Self) -> bool;
    fn order(&self, other: &Self) -> std::cmp::Ordering;
}

impl Candidate for f32 {
    #[inline]
    fn precedes(&self, other: &f32) -> bool {
        self < other
    }

    fn order(&self, other: &f32) -> std::cmp::Ordering {
        self.total_cmp(other)
    }
}

impl Candidate for Neighbor {
    #[inline]
    fn precedes(&self, other: &Neighbor) -> bool {
        Neighbor::precedes(self, other)
    }

    fn order(&self, other: &Neighbor) -> std::cmp::Ordering {
        self.dist2
            .total_cmp(&other.dist2)
            .then(self.index.cmp(&other.index))
    }
}

impl<'a, T: Candidate> Candidates<'a, T> {
    /// No candidate yet; only those preceding `top` will be kept.
    fn new(buf: &'a mut Vec<T>, k: usize, top: T) -> Candidates<'a, T> {
        buf.clear();
        // Room for a whole block past the flush threshold, so appends need no check.
        buf.resize(FLUSH_FACTOR * k + SCAN_BLOCK + 1, top);
        Candidates {
            buf,
            len: 0,
            k,
            top,
        }
    }

    #[inline]
    fn offer(&mut self, c: T) {
        self.buf[self.len] = c;
        self.len += c.precedes(&self.top) as usize;
        if self.len >= FLUSH_FACTOR * self.k {
            self.flush();
        }
    }

    /// Offers at most `SCAN_BLOCK` candidates, without a branch per candidate.
    #[inline]
    fn offer_block(&mut self, block: impl Iterator<Item = T>) {
        let top = self.top;
        let out = &mut self.buf[self.len..self.len + SCAN_BLOCK];
        let mut n = 0usize;
        for c in block {
            out[n] = c;
            n += c.precedes(&top) as usize;
        }
        self.len += n;
        if self.len >= FLUSH_FACTOR * self.k {
            self.flush();
        }
    }

    /// Keeps the k first; `top` becomes the k-th.
    #[cold]
    fn flush(&mut self) {
        let live = &mut self.buf[..self.len];
        let (_, kth, _) = live.select_nth_unstable_by(self.k - 1, T::order);
        self.top = *kth;
        self.len = self.k;
    }
}

impl Candidates<'_, f32> {
    /// The k-th smallest distance offered below the initial bound, or `None` when fewer
    /// than k were.
    fn finish(mut self) -> Option<f32> {
        if self.len < self.k {
            return None;
        }
        self.flush();
        Some(self.top)
    }
}

impl Candidates<'_, Neighbor> {
    /// Leaves the k first in `buf`, the k-th at index 0. Fewer than k candidates (only
    /// possible with non-finite distances) are padded with `(INFINITY, u32::MAX)`.
    fn finish(mut self) {
        for c in &mut self.buf[self.len..self.k.max(self.len)] {
            *c = NO_NEIGHBOR;
        }
        self.len = self.len.max(self.k);
        self.flush();
        self.buf.truncate(self.k);
        self.buf.swap(0, self.k - 1);
    }
}

/// After every real point in the `(dist2, index)` order.
const NO_NEIGHBOR: Neighbor = Neighbor {
    dist2: f32::INFINITY,
    index: u32::MAX,
};

/// [`scan_bucket`] for [`KdTree::k_nearest_unordered`]: the distances of a block first,
/// then every `(dist2, slot)` that precedes the current k-th is appended branch-free.
#[inline]
fn scan_bucket_neighbors(
    nodes: &[Node],
    a: usize,
    b: usize,
    q: Vec3,
    kth: &mut Candidates<Neighbor>,
) {
    for (bi, block) in nodes[a..b].chunks(SCAN_BLOCK).enumerate() {
        let mut d = [f32::INFINITY; SCAN_BLOCK];
        for (dj, nd) in d.iter_mut().zip(block) {
            *dj = dist2(nd.point(), q);
        }
        let first = (a + bi * SCAN_BLOCK) as u32;
        kth.offer_block(
            d[..block.len()]
                .iter()
                .enumerate()
                .map(|(j, &dist2)| Neighbor {
                    dist2,
                    index: first + j as u32,
                }),
        );
    }
}

/// Slots per branch-free block of [`scan_bucket`]: a whole `LEAF_SCAN` bucket.
const SCAN_BLOCK: usize = LEAF_SCAN as usize;

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::rng::{Domain, Rng};

    /// The oracle: all points sorted by `(dist2, slot)`, first `k`.
    pub(crate) fn brute_k_nearest(points: &[Vec3], q: Vec3, k: usize) -> Vec<Neighbor> {
        let mut all: Vec<Neighbor> = points
            .iter()
            .enumerate()
            .map(|(i, &p)| Neighbor {
                dist2: dist2(p, q),
                index: i as u32,
            })
            .collect();
        all.sort_unstable_by(|a, b| a.dist2.total_cmp(&b.dist2).then(a.index.cmp(&b.index)));
        all.truncate(k);
        all
    }

    fn brute_within(points: &[Vec3], q: Vec3, r: f32) -> Vec<u32> {
        if r.is_nan() || r < 0.0 {
            return Vec::new();
        }
        let r2 = r * r;
        (0..points.len() as u32)
            .filter(|&i| dist2(points[i as usize], q) <= r2)
            .collect()
    }

    pub(crate) fn random_points(n: usize, seed: u64) -> Vec<Vec3> {
        let mut rng = Rng::new(seed, Domain::Test, 0);
        (0..n)
            .map(|_| {
                Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * Vec3::new(4.0, 2.0, 1.0)
            })
            .collect()
    }

    /// Gaussian-ish blobs: a few tight clusters, like caustic photons.
    fn clustered_points(n: usize, seed: u64) -> Vec<Vec3> {
        let mut rng = Rng::new(seed, Domain::Test, 1);
        let centers: Vec<Vec3> = (0..8)
            .map(|_| Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 10.0)
            .collect();
        (0..n)
            .map(|i| {
                let s = 0.01 * (1 + i % 3) as f32;
                let u = Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32())
                    + Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32())
                    - Vec3::ONE;
                centers[i % centers.len()] + u * s
            })
            .collect()
    }

    fn check_against_brute(points: &[Vec3], queries: &[Vec3], ks: &[usize], radii: &[f32]) {
        let tree = KdTree::build(points);
        let tp = tree.points();
        let mut knn = Vec::new();
        let mut ball = Vec::new();
        let mut scratch = KthScratch::default();
        for (qi, &q) in queries.iter().enumerate() {
            let k = ks[qi % ks.len()];
            tree.k_nearest(q, k, &mut knn);
            assert_eq!(
                knn,
                brute_k_nearest(tp, q, k),
                "k-NN mismatch, q = {q}, k = {k}"
            );
            let mut unordered = Vec::new();
            tree.k_nearest_unordered(q, k, &mut unordered);
            if let Some(first) = unordered.first() {
                assert_eq!(Some(first), knn.last(), "unordered top, q = {q}, k = {k}");
            }
            unordered
                .sort_unstable_by(|a, b| a.dist2.total_cmp(&b.dist2).then(a.index.cmp(&b.index)));
            assert_eq!(
                unordered,
                brute_k_nearest(tp, q, k),
                "unordered k-NN set, q = {q}, k = {k}"
            );
            let kth = tree.kth_nearest_dist2(q, k, &mut scratch);
            let expect = knn.last().map_or(f32::INFINITY, |nb| nb.dist2);
            assert_eq!(
                kth.to_bits(),
                expect.to_bits(),
                "k-th distance, q = {q}, k = {k}"
            );
            // A bound above the answer gives the same bits; one at it is too tight (fewer
            // than k points lie strictly below the k-th distance).
            if expect.is_finite() && k > 0 {
                let above = tree.kth_nearest_dist2_below(q, k, expect * 1.01 + 1e-30, &mut scratch);
                assert_eq!(
                    above.map(f32::to_bits),
                    Some(expect.to_bits()),
                    "bounded, k = {k}"
                );
                assert_eq!(
                    tree.kth_nearest_dist2_below(q, k, expect, &mut scratch),
                    None
                );
            }
            let r = radii[qi % radii.len()];
            tree.within_radius(q, r, &mut ball);
            ball.sort_unstable();
            assert_eq!(
                ball,
                brute_within(tp, q, r),
                "range mismatch, q = {q}, r = {r}"
            );
        }
    }

    fn random_queries(n: usize, seed: u64, scale: Vec3) -> Vec<Vec3> {
        let mut rng = Rng::new(seed, Domain::Test, 2);
        (0..n)
            .map(|_| {
                (Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 1.2 - 0.1) * scale
            })
            .collect()
    }

    /// `cargo test --release --lib kth_timing -- --ignored --nocapture`: a quick A/B of the
    /// radius-pass queries (the criterion bench `knn/radius_pass` is the reference).
    #[test]
    #[ignore]
    fn kth_timing() {
        let pts = random_points(1_000_000, 4);
        let tree = KdTree::build(&pts);
        let qs: Vec<Vec3> = tree.points().iter().step_by(50).copied().collect();
        let mut scratch = KthScratch::default();
        let mut out = Vec::new();
        for round in 0..3 {
            let t = std::time::Instant::now();
            let mut a = 0.0;
            for q in &qs {
                a += tree.kth_nearest_dist2(*q, 33, &mut scratch);
            }
            let kth = t.elapsed().as_secs_f64();
            let t = std::time::Instant::now();
            let mut b = 0.0;
            for q in &qs {
                tree.k_nearest(*q, 33, &mut out);
                b += out[32].dist2;
            }
            let sorted = t.elapsed().as_secs_f64();
            assert_eq!(a, b);
            let arrays: Vec<[f32; 3]> = pts.iter().map(|p| p.to_array()).collect();
            let kd: kiddo::ImmutableKdTree<f32, 3> =
                kiddo::ImmutableKdTree::new_from_slice(&arrays).unwrap();
            let nk = std::num::NonZeroUsize::new(33).unwrap();
            let t = std::time::Instant::now();
            let mut c = 0.0;
            for q in &qs {
                let r = kd
                    .query(&q.to_array())
                    .nearest_n::<kiddo::SquaredEuclidean<f32>>(nk)
                    .execute();
                c += r[32].distance;
            }
            let kiddo_s = t.elapsed().as_secs_f64();
            assert_eq!(a, c);
            println!(
                "round {round}: kth {kth:.3} s, sorted {sorted:.3} s, kiddo {kiddo_s:.3} s, kth/kiddo {:.2}",
                kth / kiddo_s
            );
        }
    }

    #[test]
    fn order_and_points_are_a_permutation() {
        let pts = random_points(1000, 1);
        let tree = KdTree::build(&pts);
        let mut seen = vec![false; pts.len()];
        for (slot, &orig) in tree.order().iter().enumerate() {
            assert_eq!(tree.points()[slot], pts[orig as usize]);
            assert!(!std::mem::replace(&mut seen[orig as usize], true));
        }
    }

    #[test]
    fn hierarchy_is_preorder_and_respects_splits() {
        let pts = clustered_points(777, 3);
        let tree = KdTree::build(&pts);
        assert_eq!(tree.root(), Some(0));
        assert_eq!(tree.subtree_len(0) as usize, pts.len());
        for node in 0..tree.len() as u32 {
            let axis = tree.split_axis(node);
            let split = tree.points()[node as usize][axis];
            let (l, r) = tree.children(node);
            let len = tree.subtree_len(node);
            let child_len =
                l.map_or(0, |c| tree.subtree_len(c)) + r.map_or(0, |c| tree.subtree_len(c));
            assert_eq!(child_len + 1, len);
            if let Some(l) = l {
                assert_eq!(l, node + 1);
                for s in l..l + tree.subtree_len(l) {
                    assert!(tree.points()[s as usize][axis] <= split);
                }
            }
            if let Some(r) = r {
                assert_eq!(r, node + 1 + l.map_or(0, |c| tree.subtree_len(c)));
                for s in r..r + tree.subtree_len(r) {
                    assert!(tree.points()[s as usize][axis] >= split);
                }
            }
        }
    }

    #[test]
    fn uniform_points_match_brute_force() {
        let pts = random_points(5000, 11);
        let queries = random_queries(10_000, 12, Vec3::new(4.0, 2.0, 1.0));
        check_against_brute(&pts, &queries, &[1, 2, 7, 32, 64], &[0.0, 0.05, 0.1, 0.3]);
    }

    #[test]
    fn clustered_points_match_brute_force() {
        let pts = clustered_points(5000, 21);
        let mut queries = random_queries(5000, 22, Vec3::splat(10.0));
        // Queries on the photons themselves, the hard case for ties and zero distances.
        queries.extend(pts.iter().step_by(1).take(5000).copied());
        check_against_brute(&pts, &queries, &[1, 8, 32, 100], &[0.0, 0.01, 0.05, 1.0]);
    }

    #[test]
    fn degenerate_sets_match_brute_force() {
        let qs = random_queries(300, 31, Vec3::splat(2.0));
        let ks = [0, 1, 3, 10, 1000];
        let radii = [-1.0, 0.0, 0.5, 5.0];
        check_against_brute(&[], &qs, &ks, &radii);
        check_against_brute(&[Vec3::ONE], &qs, &ks, &radii);
        check_against_brute(&vec![Vec3::new(0.5, 0.5, 0.5); 500], &qs, &ks, &radii);
        let line: Vec<Vec3> = (0..500)
            .map(|i| Vec3::new(0.3, (i % 37) as f32 * 0.05, 0.7))
            .collect();
        check_against_brute(&line, &qs, &ks, &radii);
        let diagonal: Vec<Vec3> = (0..500).map(|i| Vec3::splat(i as f32 * 0.004)).collect();
        check_against_brute(&diagonal, &qs, &ks, &radii);
        let grid: Vec<Vec3> = (0..512)
            .map(|i| Vec3::new((i % 8) as f32, (i / 8 % 8) as f32, (i / 64) as f32) * 0.25)
            .collect();
        check_against_brute(&grid, &qs, &ks, &radii);
        // The queries on the photons of a coincident set: every distance ties at zero.
        check_against_brute(&vec![Vec3::ONE; 300], &[Vec3::ONE; 10], &ks, &radii);
    }

    #[test]
    fn many_coincident_points_stay_fast_and_exact() {
        let pts = vec![Vec3::splat(3.0); 200_000];
        let tree = KdTree::build(&pts);
        let mut out = Vec::new();
        tree.k_nearest(Vec3::splat(3.0), 32, &mut out);
        assert_eq!(out, brute_k_nearest(tree.points(), Vec3::splat(3.0), 32));
    }
}
