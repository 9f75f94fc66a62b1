//! `<shape>` -> the geometry of a `[[shape]]`, with its BSDF, area emitter and media as
//! written (resolved by `translate.rs`).
//!
//! Exact mappings (the transform `M`, with linear part `L`, computed in f64):
//! - `rectangle` ([-1, 1]^2 at z = 0, normal +z) -> `quad` with `origin = M(-1, -1, 0)` and
//!   edges to `M(1, -1, 0)` and `M(-1, 1, 0)`. Mitsuba's normal is `L^-T z`; the edges'
//!   cross product is `det(L) L^-T z` (times 4), so the edges swap when `det L < 0` (and
//!   again for `flipNormals`).
//! - `cube` ([-1, 1]^3) -> `box` when `L` maps axes onto axes, else an inline mesh of its 12
//!   triangles, wound outwards.
//! - `sphere` (`center`, `radius`) -> `sphere` at `M center` of radius `radius |L x|`; `L`
//!   must be a uniform scale times a rotation (a sphere must stay a sphere).
//! - `obj`, `ply` -> `mesh` with `file` and `transform.matrix = M`.
//!
//! One approximation: `disk` (the unit disk at z = 0) -> an inline mesh, a 64-sided polygon
//! of the disk's area (so an emitting disk keeps its power), with a warning.

use glam::{DMat4, DVec3};

use super::document::Element;
use super::plugin::{Child, Plugin, Reader, Result};
use crate::math::{sin, sin_cos};

/// Sides of the polygon a disk becomes.
const DISK_SIDES: usize = 64;

/// A shape's geometry in beamrad's terms.
#[derive(Clone, Debug, PartialEq)]
pub(super) enum Geometry {
    Quad {
        origin: DVec3,
        edge_u: DVec3,
        edge_v: DVec3,
    },
    Box {
        min: DVec3,
        max: DVec3,
    },
    Sphere {
        center: DVec3,
        radius: f64,
    },
    MeshFile {
        file: String,
        matrix: Option<DMat4>,
        face_normals: bool,
    },
    Inline {
        positions: Vec<DVec3>,
        triangles: Vec<[u32; 3]>,
    },
}

/// One `<shape>`, its attachments unresolved.
pub(super) struct Shape<'d> {
    pub geometry: Geometry,
    pub bsdf: Option<Child<'d>>,
    pub emitter: Option<Child<'d>>,
    pub interior: Option<Child<'d>>,
    pub exterior: Option<Child<'d>>,
    /// Where the geometry came from (the transform, or the file name).
    pub geometry_el: &'d Element,
}

pub(super) fn shape<'d>(r: &Reader<'d>, el: &'d Element) -> Result<Shape<'d>> {
    let p = Plugin::new(r, el)?;
    let transform = p.transform("to_world")?;
    let (m, t_el) = match transform {
        Some((t, t_el)) => (t.matrix, t_el),
        None => (DMat4::IDENTITY, el),
    };
    let det = m.determinant();
    if det == 0.0 {
        return Err(r.error(t_el, "the transform is singular: the shape would collapse"));
    }
    let flip = p.boolean("flip_normals")?;
    let flip_normals = flip.is_some_and(|(f, _)| f);
    let refuse_flip = |what: &str| -> Result<()> {
        match flip {
            Some((true, f_el)) => Err(r.error(
                f_el,
                format!("flipNormals on a {what}: beamrad's {what} faces as written"),
            )),
            _ => Ok(()),
        }
    };
    let mut geometry_el = t_el;
    let geometry = match p.ty.as_str() {
        "rectangle" => {
            let origin = m.transform_point3(DVec3::new(-1.0, -1.0, 0.0));
            let mut u = m.transform_point3(DVec3::new(1.0, -1.0, 0.0)) - origin;
            let mut v = m.transform_point3(DVec3::new(-1.0, 1.0, 0.0)) - origin;
            if (det < 0.0) != flip_normals {
                std::mem::swap(&mut u, &mut v);
            }
            p.note(format!("-> quad, origin {origin}, edges {u} and {v}"));
            Geometry::Quad {
                origin,
                edge_u: u,
                edge_v: v,
            }
        }
        "cube" => {
            refuse_flip("cube")?;
            cube(&p, &m)
        }
        "sphere" => {
            refuse_flip("sphere")?;
            let (c, _) = p.point("center")?.unwrap_or((DVec3::ZERO, el));
            let (radius, rad_el) = p.float("radius")?.unwrap_or((1.0, el));
            if !(radius > 0.0) {
                return Err(r.error(rad_el, format!("`radius` must be > 0, found {radius}")));
            }
            let (x, y, z) = (
                m.transform_vector3(DVec3::X),
                m.transform_vector3(DVec3::Y),
                m.transform_vector3(DVec3::Z),
            );
            let s = x.length();
            let close = |a: f64| (a - s).abs() <= 1e-6 * s;
            let tol = 1e-6 * s * s;
            if !(close(y.length()) && close(z.length()))
                || x.dot(y).abs() > tol
                || y.dot(z).abs() > tol
                || x.dot(z).abs() > tol
            {
                return Err(r.error(
                    t_el,
                    "the sphere's transform scales unevenly or shears: an ellipsoid is not \
                     supported",
                ));
            }
            let center = m.transform_point3(c);
            p.note(format!("-> sphere, center {center}, radius {}", radius * s));
            Geometry::Sphere {
                center,
                radius: radius * s,
            }
        }
        "disk" => {
            let mut g = disk(&m);
            if (det < 0.0) != flip_normals {
                if let Geometry::Inline { triangles, .. } = &mut g {
                    for t in triangles.iter_mut() {
                        t.swap(1, 2);
                    }
                }
            }
            p.warn(format!(
                "a disk as a {DISK_SIDES}-sided polygon of the same area (an inline mesh)"
            ));
            g
        }
        "obj" | "ply" => {
            refuse_flip("mesh")?;
            let (file, f_el) = p
                .string("filename")?
                .ok_or_else(|| p.error("a mesh needs a `filename`"))?;
            geometry_el = f_el;
            // As Mitsuba: the file's vertex normals, if it has any, unless faceNormals.
            let face_normals = p.boolean("face_normals")?.is_some_and(|(b, _)| b);
            if let Some((_, a_el)) = p.float("max_smooth_angle")? {
                r.warn(
                    a_el,
                    "maxSmoothAngle: beamrad does not compute normals (it interpolates the \
                     file's vertex normals, or shades with the faces')",
                );
            }
            p.ignore(
                &["flip_tex_coords", "srgb", "collapse", "shape_index"],
                "beamrad reads only the triangles",
            );
            p.note(format!(
                "-> mesh `{file}`{}",
                if m == DMat4::IDENTITY {
                    ""
                } else {
                    ", transformed by toWorld"
                }
            ));
            Geometry::MeshFile {
                file: r.doc.resolve(file),
                matrix: (m != DMat4::IDENTITY).then_some(m),
                face_normals,
            }
        }
        "serialized" => {
            return Err(p.error(
                "Mitsuba's .serialized meshes have no maintained Rust reader: export the mesh \
                 as PLY or OBJ (e.g. with Mitsuba's tools) and use type=\"ply\" or \"obj\"",
            ))
        }
        other => {
            return Err(p.error(format!(
                "shape type \"{other}\" is not supported (beamrad reads rectangle, cube, \
                 sphere, disk, obj and ply)"
            )))
        }
    };
    let bsdf = p.take_one("bsdf")?;
    let emitter = p.take_one("emitter")?;
    let mut interior = None;
    let mut exterior = None;
    for c in p.take("medium")? {
        let slot = match c.name {
            Some("interior") => &mut interior,
            Some("exterior") => &mut exterior,
            _ => {
                return Err(r.error(
                    c.written,
                    "a shape's medium is named \"interior\" or \"exterior\"",
                ))
            }
        };
        if slot.is_some() {
            return Err(r.error(c.written, "a second medium of the same name"));
        }
        *slot = Some(c);
    }
    p.finish()?;
    Ok(Shape {
        geometry,
        bsdf,
        emitter,
        interior,
        exterior,
        geometry_el,
    })
}

/// Corners of [-1, 1]^3, index bits x, y, z.
fn corner(i: usize) -> DVec3 {
    let s = |bit: usize| if i & bit != 0 { 1.0 } else { -1.0 };
    DVec3::new(s(1), s(2), s(4))
}

/// The cube's triangles, wound outwards (each face's normal points away from the centre).
const CUBE_TRIANGLES: [[u32; 3]; 12] = [
    [0, 4, 6],
    [0, 6, 2],
    [1, 3, 7],
    [1, 7, 5],
    [0, 1, 5],
    [0, 5, 4],
    [2, 6, 7],
    [2, 7, 3],
    [0, 2, 3],
    [0, 3, 1],
    [4, 5, 7],
    [4, 7, 6],
];

fn cube(p: &Plugin<'_, '_>, m: &DMat4) -> Geometry {
    let corners: Vec<DVec3> = (0..8).map(|i| m.transform_point3(corner(i))).collect();
    // Axes onto axes: each column of L has one entry that is not (relatively) zero.
    let l = glam::DMat3::from_mat4(*m);
    let big = l
        .to_cols_array()
        .iter()
        .fold(0.0f64, |a, &b| a.max(b.abs()));
    let mut rows = [false; 3];
    let aligned = (0..3).all(|j| {
        let col = l.col(j).to_array();
        let nonzero: Vec<usize> = (0..3).filter(|&i| col[i].abs() > 1e-12 * big).collect();
        match nonzero[..] {
            [i] if !rows[i] => {
                rows[i] = true;
                true
            }
            _ => false,
        }
    });
    if aligned {
        let min = corners.iter().fold(DVec3::INFINITY, |a, &b| a.min(b));
        let max = corners.iter().fold(DVec3::NEG_INFINITY, |a, &b| a.max(b));
        p.note(format!("-> box, min {min}, max {max}"));
        return Geometry::Box { min, max };
    }
    let mut triangles = CUBE_TRIANGLES.to_vec();
    if m.determinant() < 0.0 {
        for t in &mut triangles {
            t.swap(1, 2);
        }
    }
    p.note("-> a mesh of 12 triangles (the transform turns the cube off the axes)");
    Geometry::Inline {
        positions: corners,
        triangles,
    }
}

/// The unit disk as a polygon of equal area: `n` sides at radius `sqrt(2 pi / (n sin(2 pi/n)))`,
/// fanned around the centre, counter-clockwise seen from +z.
fn disk(m: &DMat4) -> Geometry {
    let n = DISK_SIDES;
    let step = std::f64::consts::TAU / n as f64;
    let rho = (std::f64::consts::TAU / (n as f64 * sin(step))).sqrt();
    let mut positions = vec![m.transform_point3(DVec3::ZERO)];
    for i in 0..n {
        let (s, c) = sin_cos(step * i as f64);
        positions.push(m.transform_point3(DVec3::new(rho * c, rho * s, 0.0)));
    }
    let triangles = (0..n as u32)
        .map(|i| [0, 1 + i, 1 + (i + 1) % n as u32])
        .collect();
    Geometry::Inline {
        positions,
        triangles,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cube_triangles_face_outwards() {
        for t in CUBE_TRIANGLES {
            let [a, b, c] = t.map(|i| corner(i as usize));
            let n = (b - a).cross(c - a);
            let centre = (a + b + c) / 3.0;
            assert!(n.dot(centre) > 0.0, "{t:?}");
        }
    }

    #[test]
    fn the_disk_polygon_keeps_the_area() {
        let Geometry::Inline {
            positions,
            triangles,
        } = disk(&DMat4::IDENTITY)
        else {
            unreachable!()
        };
        let area: f64 = triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| positions[i as usize]);
                (b - a).cross(c - a).z / 2.0
            })
            .sum();
        assert!((area - std::f64::consts::PI).abs() < 1e-12, "{area}");
    }
}
