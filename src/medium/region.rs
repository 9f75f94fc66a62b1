//! Where a shape's `interior` medium is: inside a sphere, or inside a closed triangle mesh.
//!
//! A medium is a function of position (the module's model), so a shape's interior is the set
//! of points inside the shape, and a ray's pieces in it are where it is inside: for a sphere
//! the chord between the two roots of `|o + t d - c|^2 = r^2` (f64), for a mesh the spans
//! between its crossings, each crossing entering or leaving by the side of the triangle it
//! passes (the mesh is closed and its triangles wound consistently, checked when the scene is
//! read). Leaving by a triangle before entering one means the ray started inside. Crossings
//! are found by a bounding-volume hierarchy over the triangles and computed by
//! [`ray_triangle`] in f64, so they have the same bits on every CPU (docs/determinism.md).
//! A sphere shape's surface (when it has a material) is its tessellation; its medium is the
//! exact sphere: the two differ by the tessellation's chord error (5e-4 of the radius).

use smallvec::SmallVec;

use crate::math::{ray_triangle, Aabb, DVec3, Ray, Vec3};

/// The inside of a closed shape.
#[derive(Clone, Debug)]
pub enum Region {
    Sphere { center: DVec3, radius: f64 },
    Mesh(ClosedMesh),
}

/// Spans `[t0, t1]` of a ray, sorted and disjoint.
pub type Spans = SmallVec<[(f32, f32); 2]>;

/// Triangles per hierarchy leaf.
const LEAF: usize = 4;

/// A closed, consistently wound triangle mesh with a bounding-volume hierarchy.
#[derive(Clone, Debug)]
pub struct ClosedMesh {
    triangles: Vec<[Vec3; 3]>,
    nodes: Vec<Node>,
    /// +1 when the triangles' normals `(p1 - p0) x (p2 - p0)` point outwards, -1 inwards
    /// (from the sign of the enclosed volume).
    outward: f64,
}

#[derive(Clone, Copy, Debug)]
struct Node {
    bounds: Aabb,
    /// A leaf's first triangle, or an inner node's second child (the first follows it).
    index: u32,
    /// Triangles in a leaf; 0 for an inner node.
    count: u32,
}

impl ClosedMesh {
    /// The mesh of `positions` and `indices` (validated: indices in range).
    pub fn new(positions: &[Vec3], indices: &[[u32; 3]]) -> ClosedMesh {
        let mut triangles: Vec<[Vec3; 3]> = indices
            .iter()
            .map(|t| t.map(|i| positions[i as usize]))
            .collect();
        // Six times the enclosed volume (divergence theorem), in f64.
        let volume: f64 = triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|p| p.as_dvec3());
                a.dot(b.cross(c))
            })
            .sum();
        let mut nodes = Vec::with_capacity(2 * triangles.len() / LEAF + 1);
        let n = triangles.len();
        build(&mut triangles, 0, n, &mut nodes);
        ClosedMesh {
            triangles,
            nodes,
            outward: if volume < 0.0 { -1.0 } else { 1.0 },
        }
    }

    /// Whether the mesh encloses exactly its bounding box: every vertex at one of the box's
    /// corners and the enclosed volume the box's (to rounding).
    pub fn is_its_box(&self) -> bool {
        let Some(root) = self.nodes.first() else {
            return false;
        };
        let b = root.bounds;
        let corner = |p: &Vec3| (0..3).all(|a| p[a] == b.min[a] || p[a] == b.max[a]);
        let d = b.diagonal().as_dvec3();
        let volume: f64 = self
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|p| p.as_dvec3());
                a.dot(b.cross(c)) / 6.0
            })
            .sum();
        self.triangles.iter().flatten().all(corner)
            && (volume.abs() - d.x * d.y * d.z).abs() <= 1e-6 * d.x * d.y * d.z
    }

    /// Every crossing of `ray` with `t >= tmin`: `(t, entering)`, sorted by `t`.
    fn crossings(&self, ray: &Ray, tmin: f32) -> SmallVec<[(f64, bool); 8]> {
        let mut out: SmallVec<[(f64, bool); 8]> = SmallVec::new();
        if self.nodes.is_empty() {
            return out;
        }
        let inv = ray.dir.recip();
        let d = ray.dir.as_dvec3();
        let mut stack: SmallVec<[u32; 32]> = SmallVec::new();
        stack.push(0);
        while let Some(i) = stack.pop() {
            let node = self.nodes[i as usize];
            if node.bounds.clip(ray, inv, tmin, f32::INFINITY).is_none() {
                continue;
            }
            if node.count == 0 {
                stack.push(node.index);
                stack.push(i + 1);
                continue;
            }
            let first = node.index as usize;
            for tri in &self.triangles[first..first + node.count as usize] {
                let Some(h) = ray_triangle(ray, *tri) else {
                    continue;
                };
                if h.u >= 0.0 && h.v >= 0.0 && h.u + h.v <= 1.0 && h.t >= f64::from(tmin) {
                    out.push((h.t, h.ng.dot(d) * self.outward < 0.0));
                }
            }
        }
        out.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)));
        out
    }
}

/// Builds the subtree over `triangles[start..end]` (reordered) at the end of `nodes`:
/// median split of the centroids along their widest axis.
fn build(triangles: &mut [[Vec3; 3]], start: usize, end: usize, nodes: &mut Vec<Node>) {
    let mut bounds = Aabb::EMPTY;
    let mut centroids = Aabb::EMPTY;
    for t in &triangles[start..end] {
        for &p in t {
            bounds.grow_point(p);
        }
        centroids.grow_point((t[0] + t[1] + t[2]) / 3.0);
    }
    let me = nodes.len();
    nodes.push(Node {
        bounds,
        index: start as u32,
        count: (end - start) as u32,
    });
    if end - start <= LEAF {
        return;
    }
    let axis = centroids.diagonal().max_position();
    let mid = start + (end - start) / 2;
    let key = |t: &[Vec3; 3]| t[0][axis] + t[1][axis] + t[2][axis];
    triangles[start..end].select_nth_unstable_by(mid - start, |a, b| key(a).total_cmp(&key(b)));
    build(triangles, start, mid, nodes);
    let second = nodes.len() as u32;
    build(triangles, mid, end, nodes);
    nodes[me].index = second;
    nodes[me].count = 0;
}

impl Region {
    /// The box the region fits in.
    pub fn bounds(&self) -> Aabb {
        match self {
            Region::Sphere { center, radius } => {
                let r = DVec3::splat(*radius);
                Aabb::new((*center - r).as_vec3(), (*center + r).as_vec3())
            }
            Region::Mesh(m) => m.nodes.first().map_or(Aabb::EMPTY, |n| n.bounds),
        }
    }

    /// The spans of `[tmin, tmax]` of `ray` inside the region.
    pub fn spans(&self, ray: &Ray, tmin: f32, tmax: f32) -> Spans {
        let mut out = Spans::new();
        let mut push = |a: f64, b: f64| {
            let (a, b) = ((a as f32).max(tmin), (b as f32).min(tmax));
            if a < b {
                out.push((a, b));
            }
        };
        match self {
            Region::Sphere { center, radius } => {
                // |s + t d|^2 = r^2 with s = o - c: t = -b +- sqrt(b^2 - |d|^2 (|s|^2 - r^2)),
                // over |d|^2, with b = s.d; the root of smaller magnitude from the other by
                // Vieta, so neither cancels.
                let (s, d) = (ray.origin.as_dvec3() - *center, ray.dir.as_dvec3());
                let (a, b, c) = (d.dot(d), s.dot(d), s.dot(s) - radius * radius);
                let disc = b * b - a * c;
                if a > 0.0 && disc > 0.0 {
                    let q = -(b + b.signum() * disc.sqrt());
                    let (r0, r1) = if q == 0.0 { (0.0, 0.0) } else { (q / a, c / q) };
                    push(r0.min(r1), r0.max(r1));
                }
            }
            Region::Mesh(m) => {
                let crossings = m.crossings(ray, tmin);
                let mut start = match crossings.first() {
                    Some(&(_, false)) => Some(f64::from(tmin)),
                    _ => None,
                };
                for &(t, entering) in &crossings {
                    match (entering, start) {
                        (true, None) => start = Some(t),
                        (false, Some(a)) => {
                            push(a, t);
                            start = None;
                        }
                        // A second triangle at a shared edge, or a tangent graze.
                        _ => {}
                    }
                    if t > f64::from(tmax) {
                        break;
                    }
                }
                if let Some(a) = start {
                    push(a, f64::INFINITY);
                }
            }
        }
        out
    }

    /// Whether `p` is inside: along a fixed direction (irrational-looking, so it rarely runs
    /// along an edge), the first crossing leaves the region.
    pub fn contains(&self, p: Vec3) -> bool {
        match self {
            Region::Sphere { center, radius } => {
                (p.as_dvec3() - *center).length_squared() <= radius * radius
            }
            Region::Mesh(m) => {
                let ray = Ray::new(p, Vec3::new(0.5773, 0.5791, 0.5757));
                matches!(m.crossings(&ray, 0.0).first(), Some(&(_, false)))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::TriMesh;
    use crate::scene::Geometry;

    fn cube_mesh(min: Vec3, max: Vec3) -> Region {
        let m = TriMesh::from_geometry(&Geometry::Box { min, max });
        Region::Mesh(ClosedMesh::new(&m.positions, &m.indices))
    }

    #[test]
    fn a_cube_mesh_has_the_spans_of_its_box() {
        let (lo, hi) = (Vec3::new(-1.0, 0.0, -0.5), Vec3::new(1.0, 2.0, 0.5));
        let region = cube_mesh(lo, hi);
        let Region::Mesh(m) = &region else { panic!() };
        assert!(m.is_its_box());
        // A tetrahedron at four of the corners is not.
        let tet = [
            lo,
            Vec3::new(hi.x, lo.y, lo.z),
            Vec3::new(lo.x, hi.y, lo.z),
            Vec3::new(lo.x, lo.y, hi.z),
        ];
        let t = ClosedMesh::new(&tet, &[[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]);
        assert!(!t.is_its_box());
        let b = Aabb::new(lo, hi);
        assert_eq!(region.bounds(), b);
        let mut state = 5u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        for _ in 0..2000 {
            let o = Vec3::new(4.0 * next() - 2.0, 4.0 * next() - 1.0, 4.0 * next() - 2.0);
            let d = Vec3::new(next() - 0.5, next() - 0.5, next() - 0.5).normalize();
            let ray = Ray::new(o, d);
            let expect = b.clip(&ray, d.recip(), 0.0, 10.0).filter(|(a, b)| a < b);
            let got = region.spans(&ray, 0.0, 10.0);
            match expect {
                None => assert!(got.is_empty(), "{ray:?}: {got:?}"),
                Some((a, e)) => {
                    assert_eq!(got.len(), 1, "{ray:?}: {got:?}");
                    assert!((got[0].0 - a).abs() < 1e-5 && (got[0].1 - e).abs() < 1e-5);
                }
            }
            assert_eq!(region.contains(o), b.contains(o), "{o}");
        }
    }

    #[test]
    fn sphere_spans_and_inverted_winding() {
        let s = Region::Sphere {
            center: DVec3::new(0.0, 1.0, 0.0),
            radius: 0.5,
        };
        let ray = Ray::new(Vec3::new(0.0, 1.0, -2.0), Vec3::Z);
        assert_eq!(s.spans(&ray, 0.0, 10.0).as_slice(), &[(1.5, 2.5)]);
        assert_eq!(s.spans(&ray, 2.0, 2.2).as_slice(), &[(2.0, 2.2)]);
        assert!(s.spans(&ray, 3.0, 9.0).is_empty());
        // A tessellated sphere wound inwards is the same region.
        let m = TriMesh::from_geometry(&Geometry::Sphere {
            center: Vec3::new(0.0, 1.0, 0.0),
            radius: 0.5,
        });
        let flipped: Vec<[u32; 3]> = m.indices.iter().map(|&[a, b, c]| [a, c, b]).collect();
        for indices in [m.indices.clone(), flipped] {
            let r = Region::Mesh(ClosedMesh::new(&m.positions, &indices));
            let spans = r.spans(&ray, 0.0, 10.0);
            assert_eq!(spans.len(), 1);
            assert!((spans[0].0 - 1.5).abs() < 1e-3 && (spans[0].1 - 2.5).abs() < 1e-3);
            assert!(r.contains(Vec3::new(0.1, 1.1, 0.0)));
            assert!(!r.contains(Vec3::new(0.0, 1.6, 0.0)));
            // From inside: the span starts at tmin.
            let inside = Ray::new(Vec3::new(0.0, 1.0, 0.0), Vec3::X);
            let s = r.spans(&inside, 0.0, 10.0);
            assert_eq!(s.len(), 1);
            assert_eq!(s[0].0, 0.0);
        }
    }
}
