//! OBJ and PLY triangle meshes, and the `transform` of a `mesh` shape.
//!
//! OBJ goes through `tobj` (triangulated, one index per vertex). PLY is read here: a small reader
//! for `ascii 1.0`, `binary_little_endian 1.0` and `binary_big_endian 1.0` that keeps the `x y z`
//! properties of `vertex` and the `vertex_indices` (or `vertex_index`) list of `face`,
//! triangulating polygons as fans. (`ply-rs-bw`, the maintained crate, needs Rust 1.87 and
//! edition 2024, above this crate's `rust-version`; the subset we need is small.)
//!
//! Every failure is a `String` reason naming the file; the scene parser attaches the key
//! (`shape.N.file`). Nothing here panics on any input: counts in a header are never trusted for
//! allocation and every read is bounds-checked.

use std::path::Path;

use glam::{DMat4, Mat3};

use crate::math::Vec3;

/// A triangle mesh as read from a file (before its transform).
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct TriMesh {
    pub positions: Vec<Vec3>,
    pub indices: Vec<[u32; 3]>,
    /// Per-vertex normals from the file (OBJ `vn`, PLY `nx ny nz`), or empty.
    pub normals: Vec<Vec3>,
    /// Per-vertex texture coordinates (OBJ `vt` with `v` flipped, PLY `u v`, `s t` or
    /// `texture_u texture_v`), or empty.
    pub uvs: Vec<[f32; 2]>,
}

/// The `transform` table of a mesh shape: `p' = R (S p) + t`, scale first, then the rotation
/// about `axis` by `angle_deg` (right-handed), then the translation; or (an extension) a
/// general affine `matrix`, which replaces the three.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct MeshTransform {
    pub scale: Vec3,
    /// Unit axis and angle in degrees.
    pub rotate: Option<(Vec3, f32)>,
    pub translate: Vec3,
    /// `p' = M p` (column vectors, last row `[0, 0, 0, 1]`), applied in f64 and rounded once:
    /// the form a Mitsuba `toWorld` takes.
    pub matrix: Option<DMat4>,
}

impl Default for MeshTransform {
    fn default() -> Self {
        MeshTransform {
            scale: Vec3::ONE,
            rotate: None,
            translate: Vec3::ZERO,
            matrix: None,
        }
    }
}

impl MeshTransform {
    /// The transform as one affine matrix (column vectors), in f64.
    pub fn to_dmat4(self) -> DMat4 {
        if let Some(m) = self.matrix {
            return m;
        }
        let rotation = match self.rotate {
            Some((axis, deg)) => crate::math::rotation_degrees(axis.as_dvec3(), deg as f64),
            None => DMat4::IDENTITY,
        };
        DMat4::from_translation(self.translate.as_dvec3())
            * rotation
            * DMat4::from_scale(self.scale.as_dvec3())
    }

    /// The matrix that takes normals along with [`MeshTransform::apply`]: the inverse
    /// transpose of its linear part.
    pub fn normal_matrix(&self) -> glam::DMat3 {
        glam::DMat3::from_mat4(self.to_dmat4())
            .inverse()
            .transpose()
    }

    /// Applies the transform to one point.
    pub fn apply(&self, p: Vec3) -> Vec3 {
        if let Some(m) = self.matrix {
            return m.transform_point3(p.as_dvec3()).as_vec3();
        }
        let rotation = match self.rotate {
            Some((axis, deg)) => {
                Mat3::from_quat(crate::math::quat_from_axis_angle(axis, deg.to_radians()))
            }
            None => Mat3::IDENTITY,
        };
        rotation * (self.scale * p) + self.translate
    }
}

/// Reads the mesh at `path` (by extension: `.obj` or `.ply`, case-insensitive), applies
/// `transform`, and checks that there is at least one triangle, that every index is in range
/// and that every transformed vertex is finite. Degenerate triangles are kept.
pub(crate) fn load_mesh(path: &Path, transform: &MeshTransform) -> Result<TriMesh, String> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let mut mesh = match ext.as_str() {
        "obj" => read_obj(path)?,
        "ply" => {
            let bytes = std::fs::read(path)
                .map_err(|e| format!("cannot read mesh `{}`: {e}", path.display()))?;
            parse_ply(&bytes).map_err(|e| format!("mesh `{}`: {e}", path.display()))?
        }
        _ => {
            return Err(format!(
                "mesh `{}`: unknown mesh format (expected a `.obj` or `.ply` file)",
                path.display()
            ))
        }
    };
    check_mesh(&mesh).map_err(|e| format!("mesh `{}`: {e}", path.display()))?;
    for p in &mut mesh.positions {
        *p = transform.apply(*p);
    }
    if mesh.normals.len() != mesh.positions.len() {
        // Normals on some vertices only (or none): the faces' own.
        mesh.normals.clear();
    }
    if mesh.uvs.len() != mesh.positions.len() {
        mesh.uvs.clear();
    }
    if let Some(i) = mesh
        .uvs
        .iter()
        .position(|uv| !(uv[0].is_finite() && uv[1].is_finite()))
    {
        return Err(format!(
            "mesh `{}`: the texture coordinates of vertex {i} are not finite",
            path.display()
        ));
    }
    let normal_matrix = transform.normal_matrix();
    for n in &mut mesh.normals {
        // A zero or non-finite normal stays zero: the hit falls back to the face's normal.
        let m = (normal_matrix * n.as_dvec3()).normalize_or_zero().as_vec3();
        *n = if m.is_finite() { m } else { Vec3::ZERO };
    }
    if let Some(i) = mesh.positions.iter().position(|p| !p.is_finite()) {
        return Err(format!(
            "mesh `{}`: vertex {i} is not finite after the transform",
            path.display()
        ));
    }
    Ok(mesh)
}

/// An inline mesh (`positions` and `triangles` of a `mesh` shape): `transform` applied, then
/// the rules of a mesh file (at least one triangle, indices in range, finite vertices).
pub(crate) fn inline_mesh(
    positions: Vec<Vec3>,
    indices: Vec<[u32; 3]>,
    transform: &MeshTransform,
) -> Result<TriMesh, String> {
    let mut mesh = TriMesh {
        positions,
        indices,
        normals: Vec::new(),
        uvs: Vec::new(),
    };
    check_mesh(&mesh).map_err(|e| e.replace("the file has", "the mesh has"))?;
    for p in &mut mesh.positions {
        *p = transform.apply(*p);
    }
    if let Some(i) = mesh.positions.iter().position(|p| !p.is_finite()) {
        return Err(format!("vertex {i} is not finite after the transform"));
    }
    Ok(mesh)
}

/// The affine matrix of `rows` (row-major, as written), or why it is not one.
pub(crate) fn affine_matrix(rows: [[f64; 4]; 4]) -> Result<DMat4, String> {
    if rows[3] != [0.0, 0.0, 0.0, 1.0] {
        return Err(format!(
            "the last row must be [0, 0, 0, 1] (an affine transform), found {:?}",
            rows[3]
        ));
    }
    let m = DMat4::from_cols_array_2d(&rows).transpose();
    let det = m.determinant();
    if det == 0.0 || !det.is_finite() {
        return Err("the matrix is singular: the mesh would collapse".into());
    }
    Ok(m)
}

/// At least one triangle, indices in range, finite vertices.
pub(crate) fn check_mesh(mesh: &TriMesh) -> Result<(), String> {
    if mesh.indices.is_empty() {
        return Err("the file has no triangles".into());
    }
    if let Some(i) = mesh.positions.iter().position(|p| !p.is_finite()) {
        return Err(format!("vertex {i} is not finite"));
    }
    let n = mesh.positions.len();
    for (t, tri) in mesh.indices.iter().enumerate() {
        if let Some(&v) = tri.iter().find(|&&v| v as usize >= n) {
            return Err(format!(
                "triangle {t} refers to vertex {v}, but there are only {n} vertices"
            ));
        }
    }
    Ok(())
}

fn read_obj(path: &Path) -> Result<TriMesh, String> {
    let file = std::fs::File::open(path)
        .map_err(|e| format!("cannot read mesh `{}`: {e}", path.display()))?;
    parse_obj(&mut std::io::BufReader::new(file))
        .map_err(|e| format!("cannot read mesh `{}`: {e}", path.display()))
}

fn parse_obj(reader: &mut impl std::io::BufRead) -> Result<TriMesh, String> {
    let options = tobj::LoadOptions {
        single_index: true,
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
    };
    // Materials are not used: never open the `.mtl` files an OBJ names.
    let (models, _materials) =
        tobj::load_obj_buf(reader, &options, |_| Err(tobj::LoadError::OpenFileFailed))
            .map_err(|e| e.to_string())?;

    let mut mesh = TriMesh::default();
    for model in &models {
        let base = u32::try_from(mesh.positions.len()).map_err(|_| "too many vertices")?;
        let m = &model.mesh;
        mesh.positions.extend(
            m.positions
                .chunks_exact(3)
                .map(|c| Vec3::new(c[0], c[1], c[2])),
        );
        // With `single_index` tobj gives one normal per position when the file has them.
        if m.normals.len() == m.positions.len() {
            mesh.normals.extend(
                m.normals
                    .chunks_exact(3)
                    .map(|c| Vec3::new(c[0], c[1], c[2])),
            );
        }
        // OBJ's `vt` runs up from the image's bottom; ours (Mitsuba's) down from its top.
        if m.texcoords.len() * 3 == m.positions.len() * 2 {
            mesh.uvs
                .extend(m.texcoords.chunks_exact(2).map(|c| [c[0], 1.0 - c[1]]));
        }
        for tri in m.indices.chunks_exact(3) {
            let index = |k: usize| {
                tri[k]
                    .checked_add(base)
                    .ok_or_else(|| "vertex index out of range".to_string())
            };
            mesh.indices.push([index(0)?, index(1)?, index(2)?]);
        }
    }
    Ok(mesh)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum PlyFormat {
    Ascii,
    BinaryLe,
    BinaryBe,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Scalar> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
}

#[derive(Clone, Debug)]
enum PropertyKind {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

#[derive(Clone, Debug)]
struct Property {
    name: String,
    kind: PropertyKind,
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

/// Reads PLY bytes: header, then each element in order.
fn parse_ply(bytes: &[u8]) -> Result<TriMesh, String> {
    let (format, elements, body) = parse_ply_header(bytes)?;
    let mut reader = match format {
        PlyFormat::Ascii => {
            let text = std::str::from_utf8(body)
                .map_err(|_| "the ASCII body is not valid text".to_string())?;
            PlyReader::Ascii(text.split_ascii_whitespace())
        }
        PlyFormat::BinaryLe => PlyReader::Binary {
            bytes: body,
            pos: 0,
            big_endian: false,
        },
        PlyFormat::BinaryBe => PlyReader::Binary {
            bytes: body,
            pos: 0,
            big_endian: true,
        },
    };

    let mut mesh = TriMesh::default();
    for element in &elements {
        match element.name.as_str() {
            "vertex" => read_vertices(&mut reader, element, &mut mesh)?,
            "face" => read_faces(&mut reader, element, &mut mesh)?,
            // Nothing to read (and a huge count would only spin).
            _ if element.properties.is_empty() => {}
            _ => {
                for _ in 0..element.count {
                    for p in &element.properties {
                        read_property(&mut reader, &p.kind, &element.name, |_| Ok(()))?;
                    }
                }
            }
        }
    }
    Ok(mesh)
}

fn parse_ply_header(bytes: &[u8]) -> Result<(PlyFormat, Vec<Element>, &[u8]), String> {
    const END: &[u8] = b"end_header";
    if !bytes.starts_with(b"ply") {
        return Err("not a PLY file (it does not start with `ply`)".into());
    }
    let end = bytes
        .windows(END.len())
        .position(|w| w == END)
        .ok_or("the PLY header has no `end_header`")?;
    // The body starts after the newline that ends the `end_header` line.
    let after = end + END.len();
    let newline = bytes[after..]
        .iter()
        .position(|&b| b == b'\n')
        .ok_or("the PLY file ends after its header")?;
    let body = &bytes[after + newline + 1..];
    let header = std::str::from_utf8(&bytes[..end]).map_err(|_| "the PLY header is not text")?;

    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    for (n, line) in header.lines().enumerate().skip(1) {
        let words: Vec<&str> = line.split_ascii_whitespace().collect();
        let bad = || format!("bad PLY header line {}: `{}`", n + 1, line.trim());
        match words.as_slice() {
            [] => {}
            ["comment", ..] | ["obj_info", ..] => {}
            ["format", f, version] => {
                if *version != "1.0" {
                    return Err(format!("unsupported PLY version `{version}`"));
                }
                format = Some(match *f {
                    "ascii" => PlyFormat::Ascii,
                    "binary_little_endian" => PlyFormat::BinaryLe,
                    "binary_big_endian" => PlyFormat::BinaryBe,
                    _ => return Err(format!("unknown PLY format `{f}`")),
                });
            }
            ["element", name, count] => elements.push(Element {
                name: name.to_string(),
                count: count.parse().map_err(|_| bad())?,
                properties: Vec::new(),
            }),
            ["property", "list", count, item, name] => {
                let element = elements.last_mut().ok_or_else(bad)?;
                let count = Scalar::parse(count).ok_or_else(bad)?;
                let item = Scalar::parse(item).ok_or_else(bad)?;
                if matches!(count, Scalar::F32 | Scalar::F64) {
                    return Err(bad());
                }
                element.properties.push(Property {
                    name: name.to_string(),
                    kind: PropertyKind::List { count, item },
                });
            }
            ["property", ty, name] => {
                let element = elements.last_mut().ok_or_else(bad)?;
                let ty = Scalar::parse(ty).ok_or_else(bad)?;
                element.properties.push(Property {
                    name: name.to_string(),
                    kind: PropertyKind::Scalar(ty),
                });
            }
            _ => return Err(bad()),
        }
    }
    let format = format.ok_or("the PLY header has no `format` line")?;
    Ok((format, elements, body))
}

/// Sequential access to the values of a PLY body.
enum PlyReader<'a> {
    Ascii(std::str::SplitAsciiWhitespace<'a>),
    Binary {
        bytes: &'a [u8],
        pos: usize,
        big_endian: bool,
    },
}

impl PlyReader<'_> {
    /// The next value, as f64 (exact for every PLY integer type).
    fn next(&mut self, ty: Scalar, element: &str) -> Result<f64, String> {
        match self {
            PlyReader::Ascii(words) => {
                let word = words
                    .next()
                    .ok_or_else(|| format!("the file is truncated (in element `{element}`)"))?;
                let value: f64 = word
                    .parse()
                    .map_err(|_| format!("`{word}` is not a number (in element `{element}`)"))?;
                let integral = !matches!(ty, Scalar::F32 | Scalar::F64);
                if integral && value.fract() != 0.0 {
                    return Err(format!(
                        "`{word}` is not an integer (in element `{element}`)"
                    ));
                }
                Ok(value)
            }
            PlyReader::Binary {
                bytes,
                pos,
                big_endian,
            } => {
                let size = ty.size();
                let raw = bytes
                    .get(*pos..*pos + size)
                    .ok_or_else(|| format!("the file is truncated (in element `{element}`)"))?;
                *pos += size;
                let mut b = [0u8; 8];
                b[..size].copy_from_slice(raw);
                if *big_endian {
                    b[..size].reverse();
                }
                Ok(match ty {
                    Scalar::I8 => f64::from(b[0] as i8),
                    Scalar::U8 => f64::from(b[0]),
                    Scalar::I16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
                    Scalar::U16 => f64::from(u16::from_le_bytes([b[0], b[1]])),
                    Scalar::I32 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                    Scalar::U32 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                    Scalar::F32 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                    Scalar::F64 => f64::from_le_bytes(b),
                })
            }
        }
    }
}

/// Reads one property, giving each of its values (one, or a list's items) to `sink`.
fn read_property(
    reader: &mut PlyReader<'_>,
    kind: &PropertyKind,
    element: &str,
    mut sink: impl FnMut(f64) -> Result<(), String>,
) -> Result<(), String> {
    match kind {
        PropertyKind::Scalar(ty) => sink(reader.next(*ty, element)?),
        PropertyKind::List { count, item } => {
            let n = reader.next(*count, element)?;
            if n < 0.0 {
                return Err(format!("negative list length in element `{element}`"));
            }
            for _ in 0..n as u64 {
                sink(reader.next(*item, element)?)?;
            }
            Ok(())
        }
    }
}

fn read_vertices(
    reader: &mut PlyReader<'_>,
    element: &Element,
    mesh: &mut TriMesh,
) -> Result<(), String> {
    let axis = |name: &str| {
        element
            .properties
            .iter()
            .position(|p| p.name == name && matches!(p.kind, PropertyKind::Scalar(_)))
            .ok_or_else(|| format!("element `vertex` has no scalar property `{name}`"))
    };
    let (ix, iy, iz) = (axis("x")?, axis("y")?, axis("z")?);
    // Vertex normals when the file has all three.
    let normal = match (axis("nx"), axis("ny"), axis("nz")) {
        (Ok(a), Ok(b), Ok(c)) => Some([a, b, c]),
        _ => None,
    };
    // Texture coordinates under any of the names PLY writers use.
    let uv = [("u", "v"), ("s", "t"), ("texture_u", "texture_v")]
        .iter()
        .find_map(|(a, b)| Some([axis(a).ok()?, axis(b).ok()?]));
    for _ in 0..element.count {
        let mut p = [0.0f64; 3];
        let mut n = [0.0f64; 3];
        let mut t = [0.0f64; 2];
        for (k, prop) in element.properties.iter().enumerate() {
            read_property(reader, &prop.kind, "vertex", |v| {
                if k == ix {
                    p[0] = v;
                } else if k == iy {
                    p[1] = v;
                } else if k == iz {
                    p[2] = v;
                } else if let Some(a) = normal.and_then(|ns| ns.iter().position(|&i| i == k)) {
                    n[a] = v;
                } else if let Some(a) = uv.and_then(|ts| ts.iter().position(|&i| i == k)) {
                    t[a] = v;
                }
                Ok(())
            })?;
        }
        mesh.positions
            .push(Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32));
        if normal.is_some() {
            mesh.normals
                .push(Vec3::new(n[0] as f32, n[1] as f32, n[2] as f32));
        }
        if uv.is_some() {
            mesh.uvs.push([t[0] as f32, t[1] as f32]);
        }
    }
    Ok(())
}

fn read_faces(
    reader: &mut PlyReader<'_>,
    element: &Element,
    mesh: &mut TriMesh,
) -> Result<(), String> {
    let list = element
        .properties
        .iter()
        .position(|p| {
            (p.name == "vertex_indices" || p.name == "vertex_index")
                && matches!(p.kind, PropertyKind::List { .. })
        })
        .ok_or("element `face` has no list property `vertex_indices`")?;
    let mut polygon: Vec<u32> = Vec::new();
    for face in 0..element.count {
        polygon.clear();
        for (k, prop) in element.properties.iter().enumerate() {
            read_property(reader, &prop.kind, "face", |v| {
                if k == list {
                    if !(0.0..=f64::from(u32::MAX)).contains(&v) || v.fract() != 0.0 {
                        return Err(format!("face {face} has the vertex index {v}"));
                    }
                    polygon.push(v as u32);
                }
                Ok(())
            })?;
        }
        // A fan over the polygon; faces with fewer than three vertices give no triangle.
        for i in 2..polygon.len() {
            mesh.indices.push([polygon[0], polygon[i - 1], polygon[i]]);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn testdata(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("src/scene/testdata")
            .join(name)
    }

    fn load(name: &str) -> Result<TriMesh, String> {
        load_mesh(&testdata(name), &MeshTransform::default())
    }

    #[test]
    fn obj_quad_is_triangulated() {
        let mesh = load("quad.obj").unwrap();
        assert_eq!(mesh.positions.len(), 4);
        assert_eq!(mesh.indices.len(), 2);
        assert_eq!(mesh.positions[2], Vec3::new(1.0, 1.0, 0.0));
    }

    #[test]
    fn ascii_ply_quad_is_a_fan() {
        let mesh = load("quad_ascii.ply").unwrap();
        assert_eq!(mesh.positions.len(), 4);
        assert_eq!(mesh.indices, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(mesh.positions[1], Vec3::new(1.0, 0.0, 0.0));
    }

    #[test]
    fn binary_ply_matches_ascii() {
        let ascii = load("quad_ascii.ply").unwrap();
        assert_eq!(load("quad_binary.ply").unwrap(), ascii);
        assert_eq!(load("quad_binary_double.ply").unwrap(), ascii);
    }

    #[test]
    fn truncated_binary_ply_is_an_error() {
        let err = load("quad_truncated.ply").unwrap_err();
        assert!(err.contains("truncated"), "{err}");
        assert!(err.contains("quad_truncated.ply"), "{err}");
    }

    #[test]
    fn out_of_range_index_is_an_error() {
        let err = load("bad_index.ply").unwrap_err();
        assert!(err.contains("vertex 7"), "{err}");
        let err = load("bad_index.obj").unwrap_err();
        assert!(err.contains("bad_index.obj"), "{err}");
    }

    #[test]
    fn mesh_without_triangles_is_an_error() {
        let err = load("no_faces.ply").unwrap_err();
        assert!(err.contains("no triangles"), "{err}");
    }

    #[test]
    fn non_finite_vertex_is_an_error() {
        let err = load("nan_vertex.obj").unwrap_err();
        assert!(err.contains("not finite"), "{err}");
    }

    #[test]
    fn missing_file_and_unknown_format_are_errors() {
        let err = load("does_not_exist.obj").unwrap_err();
        assert!(err.contains("does_not_exist.obj"), "{err}");
        let err = load("quad.stl").unwrap_err();
        assert!(err.contains("unknown mesh format"), "{err}");
    }

    #[test]
    fn garbage_never_panics() {
        for bytes in [
            &b""[..],
            b"ply\n",
            b"ply\nformat ascii 1.0\nelement vertex 99999999999\nproperty float x\nend_header\n",
            b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty list uchar int x\nend_header\n\xff",
            b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n3 0 1 -2\n",
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n",
        ] {
            assert!(parse_ply(bytes).is_err() || check_mesh(&parse_ply(bytes).unwrap()).is_err());
        }
    }

    #[test]
    fn odd_obj_never_panics() {
        for text in [
            "",
            "v 1\nf 1 1 1\n",
            "v 0 0 0\nf 1\n",
            "v 0 0 0\nf 0 0 0\n",
            "v 0 0 0\nf -5 -6 -7\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/9 2/9 3/9\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1//4 2//4 3//4\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999\n",
            "v a b c\nf 1 2 3\n",
            "mtllib /etc/passwd\nusemtl x\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
            "f 1 2 3\n",
        ] {
            if let Ok(mesh) = parse_obj(&mut text.as_bytes()) {
                let _ = check_mesh(&mesh);
            }
        }
        let mesh = parse_obj(&mut "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n".as_bytes()).unwrap();
        assert!(check_mesh(&mesh).is_ok());
    }

    #[test]
    fn ply_element_with_no_properties_is_skipped() {
        let bytes = b"ply\nformat ascii 1.0\nelement junk 1000000000000000000\n\
element vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
element face 1\nproperty list uchar uint vertex_index\nend_header\n0 0 0 1 0 0 0 1 0 3 0 1 2\n";
        let mesh = parse_ply(bytes).unwrap();
        assert_eq!(mesh.indices, vec![[0, 1, 2]]);
    }

    #[test]
    fn vertex_normals_are_read_and_follow_the_inverse_transpose() {
        // A triangle in the plane x + y = 1 with its normal on every vertex, from PLY and OBJ.
        let dir = std::env::temp_dir().join(format!("beamrad-normals-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let ply = dir.join("tri.ply");
        std::fs::write(
            &ply,
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
             property float z\nproperty float nx\nproperty float ny\nproperty float nz\n\
             element face 1\nproperty list uchar int vertex_indices\nend_header\n\
             1 0 0 0.70710678 0.70710678 0\n0 1 0 0.70710678 0.70710678 0\n\
             1 0 1 0.70710678 0.70710678 0\n3 0 1 2\n",
        )
        .unwrap();
        let obj = dir.join("tri.obj");
        std::fs::write(
            &obj,
            "v 1 0 0\nv 0 1 0\nv 1 0 1\nvn 0.70710678 0.70710678 0\nf 1//1 2//1 3//1\n",
        )
        .unwrap();
        // Stretching x by 2 turns the plane into x/2 + y = 1: its normal is along (1, 2, 0),
        // not the stretched (2, 1, 0).
        let stretch = MeshTransform {
            scale: Vec3::new(2.0, 1.0, 1.0),
            ..MeshTransform::default()
        };
        let expect = Vec3::new(1.0, 2.0, 0.0).normalize();
        for path in [&ply, &obj] {
            let mesh = load_mesh(path, &stretch).unwrap();
            assert_eq!(mesh.normals.len(), 3, "{}", path.display());
            for n in &mesh.normals {
                assert!((*n - expect).length() < 1e-5, "{}: {n}", path.display());
            }
        }
        // Without normals in the file: none, the faces' own are used.
        assert!(load("quad.obj").unwrap().normals.is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn texture_coordinates_are_read_with_v_from_the_top() {
        let dir = std::env::temp_dir().join(format!("beamrad-uvs-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let obj = dir.join("tri.obj");
        std::fs::write(
            &obj,
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0.25\nvt 0 1\nf 1/1 2/2 3/3\n",
        )
        .unwrap();
        let mesh = load_mesh(&obj, &MeshTransform::default()).unwrap();
        // OBJ's v = 0 is the bottom row: flipped, as Mitsuba's flip_tex_coords.
        assert_eq!(mesh.uvs, vec![[0.0, 1.0], [1.0, 0.75], [0.0, 0.0]]);
        for names in [("u", "v"), ("s", "t"), ("texture_u", "texture_v")] {
            let ply = dir.join("tri.ply");
            std::fs::write(
                &ply,
                format!(
                    "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n\
                     property float y\nproperty float z\nproperty float {}\n\
                     property float {}\nelement face 1\n\
                     property list uchar int vertex_indices\nend_header\n\
                     0 0 0 0 0\n1 0 0 1 0.25\n0 1 0 0 1\n3 0 1 2\n",
                    names.0, names.1
                ),
            )
            .unwrap();
            let mesh = load_mesh(&ply, &MeshTransform::default()).unwrap();
            // PLY's as stored (Mitsuba reads them so).
            assert_eq!(
                mesh.uvs,
                vec![[0.0, 0.0], [1.0, 0.25], [0.0, 1.0]],
                "{names:?}"
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn transform_is_scale_then_rotate_then_translate() {
        let t = MeshTransform {
            scale: Vec3::new(2.0, 1.0, 1.0),
            rotate: Some((Vec3::Z, 90.0)),
            translate: Vec3::new(0.0, 0.0, 5.0),
            matrix: None,
        };
        let p = t.apply(Vec3::X);
        assert!((p - Vec3::new(0.0, 2.0, 5.0)).length() < 1e-5, "{p}");
    }

    #[test]
    fn a_matrix_is_row_major_and_affine() {
        let rows = [
            [0.0, -1.0, 0.0, 1.0],
            [1.0, 0.0, 0.0, 2.0],
            [0.0, 0.0, 2.0, 3.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let t = MeshTransform {
            matrix: Some(affine_matrix(rows).unwrap()),
            ..MeshTransform::default()
        };
        assert_eq!(t.apply(Vec3::X), Vec3::new(1.0, 3.0, 3.0));
        assert_eq!(t.apply(Vec3::Z), Vec3::new(1.0, 2.0, 5.0));
        let mut projective = rows;
        projective[3] = [0.0, 0.0, 1.0, 1.0];
        assert!(affine_matrix(projective).unwrap_err().contains("last row"));
        let mut flat = rows;
        flat[2] = [0.0, 0.0, 0.0, 3.0];
        assert!(affine_matrix(flat).unwrap_err().contains("singular"));
    }
}
