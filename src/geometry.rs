//! Shapes as triangle meshes: the form Embree intersects and area lights sample.
//!
//! Quads and boxes are exact; spheres are tessellated finely enough for rendering but keep
//! their analytic centre so shading normals are the true sphere normals.

use crate::math::{cos, sin, Aabb, Vec3};
use crate::scene::Geometry;

/// Triangles of one shape, with outward (or `edge_u x edge_v`) winding.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriMesh {
    pub positions: Vec<Vec3>,
    pub indices: Vec<[u32; 3]>,
    /// Centre of the sphere this mesh approximates: shading normal = normalize(p - centre).
    pub sphere_center: Option<Vec3>,
    /// Per-vertex shading normals (a mesh file's), or empty: the faces' normals.
    pub normals: Vec<Vec3>,
    /// Per-vertex texture coordinates, or empty (a sphere's are computed at the hit).
    pub uvs: Vec<[f32; 2]>,
}

/// Longitude and latitude segments of a tessellated sphere: the chord error at r = 1 is
/// 1 - cos(pi / 96) = 5e-4, below a pixel for any sphere smaller than the frame.
const SPHERE_SEGMENTS: (u32, u32) = (96, 48);

impl TriMesh {
    pub fn from_geometry(g: &Geometry) -> TriMesh {
        match g {
            Geometry::Quad {
                origin,
                edge_u,
                edge_v,
            } => TriMesh {
                positions: vec![
                    *origin,
                    *origin + *edge_u,
                    *origin + *edge_u + *edge_v,
                    *origin + *edge_v,
                ],
                indices: vec![[0, 1, 2], [0, 2, 3]],
                sphere_center: None,
                normals: Vec::new(),
                // `(a, b)` of `origin + a edge_u + b edge_v`, as Mitsuba's rectangle.
                uvs: vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
            },
            Geometry::Box { min, max } => box_mesh(*min, *max),
            Geometry::Sphere { center, radius } => sphere_mesh(*center, *radius),
            Geometry::Mesh {
                positions,
                indices,
                normals,
                uvs,
                ..
            } => TriMesh {
                positions: positions.clone(),
                indices: indices.clone(),
                sphere_center: None,
                normals: normals.clone(),
                uvs: uvs.clone(),
            },
        }
    }

    /// Corner positions of triangle `i`.
    pub fn triangle(&self, i: usize) -> [Vec3; 3] {
        let [a, b, c] = self.indices[i];
        [
            self.positions[a as usize],
            self.positions[b as usize],
            self.positions[c as usize],
        ]
    }

    /// Area of triangle `i`.
    pub fn triangle_area(&self, i: usize) -> f32 {
        let [a, b, c] = self.triangle(i);
        0.5 * (b - a).cross(c - a).length()
    }

    pub fn bounds(&self) -> Aabb {
        let mut b = Aabb::EMPTY;
        for &p in &self.positions {
            b.grow_point(p);
        }
        b
    }
}

fn box_mesh(min: Vec3, max: Vec3) -> TriMesh {
    let c = |x: bool, y: bool, z: bool| {
        Vec3::new(
            if x { max.x } else { min.x },
            if y { max.y } else { min.y },
            if z { max.z } else { min.z },
        )
    };
    let positions = vec![
        c(false, false, false),
        c(true, false, false),
        c(true, true, false),
        c(false, true, false),
        c(false, false, true),
        c(true, false, true),
        c(true, true, true),
        c(false, true, true),
    ];
    // Counter-clockwise seen from outside, so (b - a) x (c - a) points outwards.
    let quads = [
        [0, 3, 2, 1], // -z
        [4, 5, 6, 7], // +z
        [0, 4, 7, 3], // -x
        [1, 2, 6, 5], // +x
        [0, 1, 5, 4], // -y
        [3, 7, 6, 2], // +y
    ];
    let mut indices = Vec::with_capacity(12);
    for q in quads {
        indices.push([q[0], q[1], q[2]]);
        indices.push([q[0], q[2], q[3]]);
    }
    TriMesh {
        positions,
        indices,
        sphere_center: None,
        normals: Vec::new(),
        uvs: Vec::new(),
    }
}

fn sphere_mesh(center: Vec3, radius: f32) -> TriMesh {
    let (nu, nv) = SPHERE_SEGMENTS;
    let mut positions = Vec::with_capacity(((nu + 1) * (nv + 1)) as usize);
    for j in 0..=nv {
        let theta = std::f32::consts::PI * j as f32 / nv as f32;
        for i in 0..=nu {
            let phi = 2.0 * std::f32::consts::PI * i as f32 / nu as f32;
            let d = Vec3::new(sin(theta) * cos(phi), cos(theta), sin(theta) * sin(phi));
            positions.push(center + radius * d);
        }
    }
    let mut indices = Vec::with_capacity((2 * nu * nv) as usize);
    let idx = |i: u32, j: u32| j * (nu + 1) + i;
    for j in 0..nv {
        for i in 0..nu {
            let (a, b, c, d) = (idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1));
            // Outward winding: seen from outside, (a, b, c) runs counter-clockwise.
            if j != 0 {
                indices.push([a, b, d]);
            }
            if j != nv - 1 {
                indices.push([b, c, d]);
            }
        }
    }
    TriMesh {
        positions,
        indices,
        sphere_center: Some(center),
        normals: Vec::new(),
        uvs: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outward(m: &TriMesh, center: Vec3) {
        for i in 0..m.indices.len() {
            let [a, b, c] = m.triangle(i);
            let n = (b - a).cross(c - a);
            let mid = (a + b + c) / 3.0;
            assert!(n.dot(mid - center) > 0.0, "triangle {i} faces inwards");
        }
    }

    #[test]
    fn box_and_sphere_normals_point_outwards() {
        let b = TriMesh::from_geometry(&Geometry::Box {
            min: Vec3::ZERO,
            max: Vec3::new(1.0, 2.0, 3.0),
        });
        outward(&b, Vec3::new(0.5, 1.0, 1.5));
        let area: f32 = (0..12).map(|i| b.triangle_area(i)).sum();
        assert!((area - 2.0 * (2.0 + 3.0 + 6.0)).abs() < 1e-5);
        let s = TriMesh::from_geometry(&Geometry::Sphere {
            center: Vec3::ONE,
            radius: 2.0,
        });
        outward(&s, Vec3::ONE);
        let area: f32 = (0..s.indices.len()).map(|i| s.triangle_area(i)).sum();
        let exact = 4.0 * std::f32::consts::PI * 4.0;
        assert!((area / exact - 1.0).abs() < 2e-3, "{area} vs {exact}");
    }

    #[test]
    fn quad_normal_is_u_cross_v() {
        let q = TriMesh::from_geometry(&Geometry::Quad {
            origin: Vec3::ZERO,
            edge_u: Vec3::X,
            edge_v: Vec3::Z,
        });
        for i in 0..2 {
            let [a, b, c] = q.triangle(i);
            assert!((b - a).cross(c - a).normalize().dot(Vec3::X.cross(Vec3::Z)) > 0.999);
        }
    }
}
