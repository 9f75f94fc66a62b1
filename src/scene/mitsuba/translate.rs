//! The walk over a Mitsuba `<scene>`: each element translated (by the sibling modules) into
//! beamrad's scene document, with the origin of every key and a note of every mapping.
//!
//! Where media are: beamrad's media fill axis-aligned boxes or all space, and a point's
//! medium is the box it lies in, else the one filling all space; Mitsuba's are declared on
//! shapes (`interior`, `exterior`) and on the sensor and emitters. So:
//! - a `cube` (axis-aligned after its transform) with an `interior` medium becomes a
//!   `[[medium]]` with those `bounds` (and a `box` shape too unless its BSDF is `null`);
//! - the sensor's medium fills all space (`[scene] medium`), unless the camera sits in a box
//!   of that medium;
//! - any other `interior` must be the medium already around the shape (its `exterior`, or the
//!   one filling all space): beamrad cannot fill a sphere or a mesh;
//! - an `exterior` must be the medium filling all space or that of a box; a box's exterior
//!   must fill all space (boxes cannot nest);
//! - a light or camera whose declared medium differs from the one at its position gets a
//!   warning (beamrad goes by position).
//!
//! Output order, which `--set medium.N` and a hand-written equivalent follow: the medium
//! filling all space first, then box media in shape order; materials in order of first use
//! (named by their `id`, else `<type>-<n>`; Mitsuba's default BSDF is `default-diffuse`);
//! shapes and lights in file order.

use std::collections::HashSet;

use glam::{DMat4, DVec3};
use toml_edit::{value, Array, ArrayOfTables, DocumentMut, InlineTable, Item, Table, Value};

use super::bsdf::{self, Kind};
use super::camera::{self, Camera};
use super::document::{Dialect, Document, Element};
use super::emitter::{self, Light};
use super::integrator;
use super::medium::{self, GridPlacement, Medium};
use super::plugin::{Child, Reader, Result};
use super::shape::{self, Geometry};
use super::texture::{Colour, TextureSpec};
use crate::scene::origins::{Origin, Origins};
use crate::scene::Note;

/// A translated scene: the document for the shared validation, and what was done.
pub(super) struct Translation {
    pub document: Item,
    pub origins: Origins,
    pub notes: Vec<Note>,
    pub output_extension: &'static str,
}

fn vec3(v: DVec3) -> Value {
    Value::Array(Array::from_iter(v.to_array()))
}

fn item3(v: DVec3) -> Item {
    Item::Value(vec3(v))
}

/// A dielectric's tint keys, where not white.
fn tint_keys(t: &mut Table, tint: bsdf::GlassTint, textures: &[TextureSpec]) {
    let white = Colour::Rgb(DVec3::ONE);
    for (key, c) in [
        ("specular_reflectance", tint.reflectance),
        ("specular_transmittance", tint.transmittance),
    ] {
        if c != white {
            t[key] = colour_item(c, textures);
        }
    }
}

/// `roughness = [alpha_u, alpha_v]` and `distribution`, when rough.
fn roughness_keys(t: &mut Table, r: Option<bsdf::Rough>) {
    if let Some(r) = r {
        t["roughness"] = value(Array::from_iter([r.alpha_u, r.alpha_v]));
        t["distribution"] = value(r.distribution);
    }
}

/// A colour as the scene format writes it: `[r, g, b]` or a texture table.
fn colour_item(c: Colour, textures: &[TextureSpec]) -> Item {
    let uv = |m: &[f64; 6]| {
        let row = |r: &[f64]| Value::Array(Array::from_iter(r.iter().copied()));
        Value::Array(Array::from_iter([row(&m[0..3]), row(&m[3..6])]))
    };
    let mut t = InlineTable::new();
    match c {
        Colour::Rgb(c) => return item3(c),
        Colour::Texture(i) => match &textures[i] {
            TextureSpec::Bitmap {
                file,
                filter,
                wrap,
                raw,
                to_uv,
            } => {
                t.insert("bitmap", file.as_str().into());
                t.insert("filter", (*filter).into());
                t.insert("wrap", (*wrap).into());
                if *raw {
                    t.insert("raw", true.into());
                }
                t.insert("to_uv", uv(to_uv));
            }
            TextureSpec::Checkerboard {
                color0,
                color1,
                to_uv,
            } => {
                t.insert(
                    "checkerboard",
                    Value::Array(Array::from_iter([vec3(*color0), vec3(*color1)])),
                );
                t.insert("to_uv", uv(to_uv));
            }
        },
    }
    Item::Value(Value::InlineTable(t))
}

/// A material entry.
struct MaterialOut<'d> {
    name: String,
    kind: Kind,
    el: &'d Element,
    value_el: &'d Element,
}

/// A medium entry.
struct MediumOut<'d> {
    name: String,
    m: Medium<'d>,
    bounds: Option<(DVec3, DVec3)>,
    /// The element that placed it (the sensor's medium reference, or the cube).
    placed_by: &'d Element,
}

/// A shape entry.
struct ShapeOut<'d> {
    geometry: Geometry,
    /// `None` on a null shape that bounds a medium (no surface).
    material: Option<usize>,
    /// The medium inside (a sphere's or mesh's `interior`), by its output name.
    interior: Option<String>,
    emission: Option<(DVec3, &'d Element)>,
    el: &'d Element,
    geometry_el: &'d Element,
    material_el: &'d Element,
}

struct Walk<'r, 'd> {
    r: &'r Reader<'d>,
    materials: Vec<MaterialOut<'d>>,
    /// Media read so far (by element), each read once.
    media_read: Vec<Medium<'d>>,
    used: HashSet<*const Element>,
    material_names: HashSet<String>,
    medium_names: HashSet<String>,
}

/// `base`, or `base-2`, `base-3`, ... if taken.
fn unique(names: &mut HashSet<String>, base: &str) -> String {
    let mut name = base.to_string();
    let mut n = 2;
    while !names.insert(name.clone()) {
        name = format!("{base}-{n}");
        n += 1;
    }
    name
}

impl<'r, 'd> Walk<'r, 'd> {
    fn unique(&mut self, base: &str) -> String {
        unique(&mut self.material_names, base)
    }

    fn medium_name(&mut self, base: &str) -> String {
        unique(&mut self.medium_names, base)
    }

    /// The output name of the medium a shape holds, the last one read: its `id`, else
    /// `medium-<n>`, made unique.
    fn held_medium_name(&mut self, m: &Medium<'d>) -> String {
        let base = m.el.attr("id").map_or_else(
            || format!("medium-{}", self.media_read.len() - 1),
            str::to_string,
        );
        self.medium_name(&base)
    }

    /// The material of the `<bsdf>` `c` (read once per element).
    fn material(&mut self, c: Child<'d>) -> Result<(Kind, Option<usize>)> {
        let key: *const Element = c.el;
        self.used.insert(key);
        if let Some(i) = self.materials.iter().position(|m| std::ptr::eq(m.el, c.el)) {
            return Ok((self.materials[i].kind, Some(i)));
        }
        let m = bsdf::bsdf(self.r, c.el)?;
        if m.kind == Kind::Null {
            return Ok((Kind::Null, None));
        }
        let base = match c.el.attr("id") {
            Some(id) => id.to_string(),
            None => format!(
                "{}-{}",
                c.el.attr("type").unwrap_or("bsdf").to_ascii_lowercase(),
                self.materials.len()
            ),
        };
        let name = self.unique(&base);
        self.materials.push(MaterialOut {
            name,
            kind: m.kind,
            el: c.el,
            value_el: m.value_el,
        });
        Ok((m.kind, Some(self.materials.len() - 1)))
    }

    /// Mitsuba's default BSDF for a shape without one: diffuse 0.5.
    fn default_material(&mut self, shape: &'d Element) -> usize {
        if let Some(i) = self
            .materials
            .iter()
            .position(|m| m.name == "default-diffuse")
        {
            return i;
        }
        self.r.note(
            shape,
            "no <bsdf>: Mitsuba's default, diffuse with reflectance 0.5",
        );
        let name = self.unique("default-diffuse");
        self.materials.push(MaterialOut {
            name,
            kind: Kind::Diffuse(Colour::Rgb(DVec3::splat(0.5))),
            el: shape,
            value_el: shape,
        });
        self.materials.len() - 1
    }

    fn medium(&mut self, el: &'d Element) -> Result<Medium<'d>> {
        self.used.insert(el);
        if let Some(m) = self.media_read.iter().find(|m| std::ptr::eq(m.el, el)) {
            return Ok(*m);
        }
        let m = medium::medium(self.r, el)?;
        self.media_read.push(m);
        Ok(m)
    }
}

fn inside(p: DVec3, (min, max): (DVec3, DVec3)) -> bool {
    p.cmpge(min).all() && p.cmple(max).all()
}

pub(super) fn translate(doc: &Document) -> Result<Translation> {
    let r = Reader::new(doc)?;
    let root = &doc.root;
    if let Some((a, _)) = root.attrs.iter().find(|(a, _)| a != "version") {
        return Err(r.error(root, format!("unknown attribute `{a}` of <scene>")));
    }
    let mut sensor_el: Option<&Element> = None;
    let mut integrator_el: Option<&Element> = None;
    let mut shape_els = Vec::new();
    let mut emitter_els = Vec::new();
    let mut declared = Vec::new();
    for c in &root.children {
        let slot = match c.name.as_str() {
            "sensor" => &mut sensor_el,
            "integrator" => &mut integrator_el,
            "shape" => {
                shape_els.push(c);
                continue;
            }
            "emitter" => {
                emitter_els.push(c);
                continue;
            }
            "bsdf" | "medium" | "texture" | "phase" | "rfilter" | "film" | "sampler" | "volume" => {
                declared.push(c);
                continue;
            }
            "alias" => continue,
            "ref" => {
                return Err(r.error(
                    c,
                    "a <ref> at the top level: references go inside the element that uses them",
                ))
            }
            "subsurface" => {
                return Err(r.error(c, "subsurface scattering models are not supported"))
            }
            other => return Err(r.error(c, format!("unknown element <{other}> in <scene>"))),
        };
        if let Some(first) = slot {
            return Err(r.error(
                c,
                format!(
                    "a second <{}> (the first is at line {}): beamrad renders one {}",
                    c.name,
                    first.line,
                    if c.name == "sensor" {
                        "camera"
                    } else {
                        "integrator"
                    }
                ),
            ));
        }
        *slot = Some(c);
    }
    let sensor_el = sensor_el.ok_or_else(|| {
        r.error(
            root,
            "no <sensor>: beamrad needs a camera (a <sensor type=\"perspective\">)",
        )
    })?;
    let cam = camera::sensor(&r, sensor_el)?;

    let mut w = Walk {
        r: &r,
        materials: Vec::new(),
        media_read: Vec::new(),
        used: HashSet::new(),
        material_names: HashSet::new(),
        medium_names: HashSet::new(),
    };

    // Shapes: geometry, material, emission, and the media they declare.
    let mut shapes: Vec<ShapeOut<'_>> = Vec::new();
    let mut boxes: Vec<MediumOut<'_>> = Vec::new();
    // Media inside spheres and meshes, and the shape each fills.
    let mut shape_media: Vec<(MediumOut<'_>, Geometry)> = Vec::new();
    let mut declared_media: Vec<(&Element, Option<Medium<'_>>, Option<Medium<'_>>, bool)> =
        Vec::new();
    for el in &shape_els {
        let s = shape::shape(&r, el)?;
        let interior = match s.interior {
            Some(c) => Some(w.medium(c.el)?),
            None => None,
        };
        let exterior = match s.exterior {
            Some(c) => Some(w.medium(c.el)?),
            None => None,
        };
        let emission = match s.emitter {
            Some(c) => Some(emitter::area(&r, c.el)?),
            None => None,
        };
        let (kind, material, material_el) = match s.bsdf {
            Some(c) => {
                let (k, m) = w.material(c)?;
                (k, m, c.written)
            }
            None if emission.is_some() => {
                r.note(el, "no <bsdf> on an emitter: black (Mitsuba's rule)");
                (Kind::Diffuse(Colour::Rgb(DVec3::ZERO)), None, *el)
            }
            None if el.dialect == Dialect::V06 && (interior.is_some() || exterior.is_some()) => {
                r.note(
                    el,
                    "no <bsdf> on a medium boundary: null (Mitsuba 0.6's rule)",
                );
                (Kind::Null, None, *el)
            }
            None => {
                let i = w.default_material(el);
                (w.materials[i].kind, Some(i), *el)
            }
        };
        if kind == Kind::Null && emission.is_some() {
            return Err(r.error(
                el,
                "a null BSDF on an emitting shape (Mitsuba refuses this too)",
            ));
        }
        let is_box = match &s.geometry {
            Geometry::Box { min, max } => Some((*min, *max)),
            _ => None,
        };
        // The camera's medium fills all space: a shape declaring it inside is no boundary.
        let is_cameras = |m: &Medium<'_>| cam.medium.is_some_and(|c| std::ptr::eq(c.el, m.el));
        let exterior_differs = match (interior, exterior) {
            (Some(i), Some(e)) => !std::ptr::eq(i.el, e.el),
            (Some(i), None) => !is_cameras(&i),
            _ => false,
        };
        let mut shape_interior = None;
        let encloses = !matches!(s.geometry, Geometry::Quad { .. });
        match (interior, is_box) {
            (Some(m), Some(bounds)) if m.density.is_none() => {
                let name = w.held_medium_name(&m);
                r.note(el, format!("-> the box of medium \"{name}\""));
                boxes.push(MediumOut {
                    name,
                    m,
                    bounds: Some(bounds),
                    placed_by: el,
                });
            }
            // A sphere or a mesh holding a medium other than the one around it, or any
            // closed shape holding a grid (the medium is where the grid's box and the shape
            // overlap, as Mitsuba samples a heterogeneous medium only in its grid's box).
            (Some(m), _) if encloses && (m.density.is_some() || exterior_differs) => {
                let name = w.held_medium_name(&m);
                r.note(
                    el,
                    format!("-> `interior = \"{name}\"`: the medium fills the shape"),
                );
                // A medium inside several shapes is written once per shape, each under a
                // name of its own.
                shape_media.push((
                    MediumOut {
                        name: name.clone(),
                        m,
                        bounds: None,
                        placed_by: el,
                    },
                    s.geometry.clone(),
                ));
                shape_interior = Some(name);
                declared_media.push((el, None, exterior, false));
            }
            _ => declared_media.push((el, interior, exterior, false)),
        }
        if is_box.is_some() {
            if let (Some(ext), Some(_)) = (exterior, interior) {
                declared_media.push((el, None, Some(ext), true));
            }
        }
        if kind == Kind::Null && shape_interior.is_none() {
            if interior.is_none() {
                r.note(el, "a null BSDF and no interior medium: nothing to render");
            }
            continue;
        }
        shapes.push(ShapeOut {
            geometry: s.geometry,
            material: if kind == Kind::Null { None } else { material },
            interior: shape_interior,
            emission,
            el,
            geometry_el: s.geometry_el,
            material_el,
        });
    }

    // The medium around the camera fills all space, unless the camera is in its box.
    // Spheres and meshes first (they may lie inside a box); an inline mesh by its box, a
    // mesh file not at all (this only decides warnings and the camera's medium).
    let by_position = |p: DVec3| -> Option<&MediumOut<'_>> {
        shape_media
            .iter()
            .find(|(m, g)| match g {
                Geometry::Sphere { center, radius } => (p - *center).length() <= *radius,
                Geometry::Box { min, max } => inside(p, (*min, *max)) && m.m.density.is_some(),
                Geometry::Inline { positions, .. } => {
                    let lo = positions.iter().fold(DVec3::INFINITY, |a, &b| a.min(b));
                    let hi = positions.iter().fold(DVec3::NEG_INFINITY, |a, &b| a.max(b));
                    inside(p, (lo, hi))
                }
                // A mesh file is read after the translation: undecided here.
                _ => false,
            })
            .map(|(m, _)| m)
            .or_else(|| {
                boxes
                    .iter()
                    .find(|b| b.bounds.is_some_and(|bb| inside(p, bb)))
            })
    };
    let in_shape = |m: &Medium<'_>| shape_media.iter().any(|(s, _)| std::ptr::eq(s.m.el, m.el));
    let sensor_medium = match cam.medium {
        Some(c) => Some((w.medium(c.el)?, c.written)),
        None => None,
    };
    let camera_box = by_position(cam.from);
    let mut global: Option<MediumOut<'_>> = None;
    match (sensor_medium, camera_box) {
        (Some((m, written)), Some(b)) if std::ptr::eq(m.el, b.m.el) => {
            r.note(
                written,
                format!("the camera is inside medium \"{}\" (its box or shape)", b.name),
            );
        }
        (Some((m, written)), _) if in_shape(&m) => {
            r.warn(
                written,
                "the camera's medium fills a shape, and the camera is not inside it: beamrad \
                 goes by position",
            );
        }
        (Some((m, written)), b) => {
            if let Some(b) = b {
                r.warn(
                    written,
                    format!(
                        "the camera is inside medium \"{}\" (its box or shape) but declared in another \
                         medium: beamrad goes by position",
                        b.name
                    ),
                );
            }
            let base = m.el.attr("id").map_or("medium-0", |id| id);
            let name = w.medium_name(base);
            r.note(
                written,
                format!("-> [scene] medium = \"{name}\" (it fills all space)"),
            );
            global = Some(MediumOut {
                name,
                m,
                bounds: None,
                placed_by: written,
            });
        }
        (None, Some(b)) => r.warn(
            cam.el,
            format!(
                "the camera is inside medium \"{}\" (its box or shape) but declares no medium: beamrad \
                 goes by position",
                b.name
            ),
        ),
        (None, None) => {}
    }
    let global_el = global.as_ref().map(|g| g.m.el);
    let is_global = |m: &Medium<'_>| global_el.is_some_and(|g| std::ptr::eq(g, m.el));
    let is_boxed = |m: &Medium<'_>| boxes.iter().any(|b| std::ptr::eq(b.m.el, m.el));
    for (el, interior, exterior, is_box) in &declared_media {
        if let Some(ext) = exterior {
            let ok = if *is_box {
                is_global(ext) || in_shape(ext)
            } else {
                is_global(ext) || is_boxed(ext) || in_shape(ext)
            };
            if !ok {
                return Err(r.error(
                    el,
                    if *is_box {
                        "the exterior of a medium box must be the medium that fills all space \
                         (the camera's): beamrad's medium boxes do not nest"
                            .to_string()
                    } else {
                        "its exterior medium is neither the camera's (which fills all space) nor \
                         that of a medium box: beamrad places media by position"
                            .to_string()
                    },
                ));
            }
        }
        if let Some(int) = interior {
            let same_as_outside = match exterior {
                Some(ext) => std::ptr::eq(ext.el, int.el),
                None => is_global(int),
            };
            if !same_as_outside {
                return Err(r.error(
                    el,
                    "an interior medium other than the one around the shape, on a shape that \
                     cannot hold it (a rectangle or disk encloses nothing; a grid medium fills \
                     its grid's box: put it in a cube)",
                ));
            }
        }
    }

    // Lights.
    let mut lights: Vec<Light<'_>> = Vec::new();
    for el in &emitter_els {
        let l = emitter::light(&r, el)?;
        if l.direction.is_some() || l.environment || l.envmap.is_some() {
            lights.push(l);
            continue;
        }
        let declared = match l.medium {
            Some(c) => Some(w.medium(c.el)?),
            None => None,
        };
        let actual = by_position(l.position).map(|b| b.m.el).or(global_el);
        let same = match (declared, actual) {
            (Some(d), Some(a)) => std::ptr::eq(d.el, a),
            (None, None) => true,
            _ => false,
        };
        if !same {
            r.warn(
                el,
                "the light's declared medium differs from the one at its position: beamrad goes \
                 by position",
            );
        }
        lights.push(l);
    }
    if lights.is_empty() && shapes.iter().all(|s| s.emission.is_none()) {
        return Err(r.error(
            root,
            "no emitter: beamrad needs a point, spot, directional, constant, envmap or area light",
        ));
    }

    // The first medium fills all space when there is one such (boxes and shapes' media follow).
    let has_global = global.is_some();
    let media: Vec<MediumOut<'_>> = global
        .into_iter()
        .chain(boxes)
        .chain(shape_media.into_iter().map(|(m, _)| m))
        .collect();
    let integ = match integrator_el {
        Some(el) => Some(integrator::integrator(&r, el, !media.is_empty())?),
        None => {
            r.note(
                root,
                "no <integrator>: beamrad's default estimator (beam) and max_depth (16)",
            );
            None
        }
    };
    let textures_read: Vec<*const Element> = r
        .textures()
        .iter()
        .map(|(_, el)| *el as *const Element)
        .collect();
    for el in declared {
        let key = el as *const Element;
        if !w.used.contains(&key) && !textures_read.contains(&key) {
            r.note(el, "declared but never referenced: not read");
        }
    }

    // The document.
    let mut o = Emit {
        origins: Origins::new(origin(doc, root)),
        doc,
    };
    let mut d = DocumentMut::new();
    let mut render = Table::new();
    render["width"] = value(cam.width);
    render["height"] = value(cam.height);
    render["spp"] = value(cam.spp);
    o.set("render", cam.el);
    o.set("render.width", cam.width_el);
    o.set("render.height", cam.height_el);
    o.set("render.spp", cam.spp_el);
    if let Some((depth, depth_el)) = integ.as_ref().and_then(|i| i.max_depth) {
        render["max_depth"] = value(depth);
        o.set("render.max_depth", depth_el);
    }
    d["render"] = Item::Table(render);
    d["camera"] = Item::Table(camera_table(&cam, &mut o));
    if let Some(i) = &integ {
        let mut t = Table::new();
        t["estimator"] = value(i.estimator);
        o.set("integrator", i.el);
        if let Some(k) = i.kernel {
            t["kernel"] = value(k);
        }
        if let Some(rule) = i.radius_rule {
            t["radius_rule"] = value(rule);
        }
        for (key, v) in [
            ("volume_photons", i.volume_photons),
            ("surface_photons", i.surface_photons),
            ("k", i.k),
        ] {
            if let Some((n, n_el)) = v {
                t[key] = value(n);
                o.set(&format!("integrator.{key}"), n_el);
            }
        }
        if i.path_spp_from_sampler {
            t["path_spp"] = value(cam.spp);
            o.set("integrator.path_spp", cam.spp_el);
        }
        d["integrator"] = Item::Table(t);
    }
    if let Some(g) = media.first().filter(|_| has_global) {
        let mut t = Table::new();
        t["medium"] = value(g.name.as_str());
        o.set("scene.medium", g.placed_by);
        d["scene"] = Item::Table(t);
    }
    if !media.is_empty() {
        let mut a = ArrayOfTables::new();
        for (i, m) in media.iter().enumerate() {
            let mut t = Table::new();
            t["name"] = value(m.name.as_str());
            o.set(&format!("medium.{i}"), m.m.el);
            if let Some(((file, file_el), placement)) = m.m.albedo_grid {
                t["sigma_t"] = item3(m.m.sigma_s);
                t["albedo"] = value(grid_table(doc.resolve(file), placement));
                o.set(&format!("medium.{i}.sigma_t"), m.m.el);
                o.set(&format!("medium.{i}.albedo"), file_el);
                o.set(&format!("medium.{i}.albedo.file"), file_el);
            } else {
                t["sigma_a"] = item3(m.m.sigma_a);
                t["sigma_s"] = item3(m.m.sigma_s);
                o.set(&format!("medium.{i}.sigma_a"), m.m.sigma_a_el);
                o.set(&format!("medium.{i}.sigma_s"), m.m.sigma_s_el);
            }
            t["g"] = value(m.m.g);
            o.set(&format!("medium.{i}.g"), m.m.g_el);
            if let Some((file, file_el)) = m.m.density {
                // The grid's own box is the medium; the shape that held it only marked it.
                t["density"] = value(grid_table(doc.resolve(file), m.m.placement));
                o.set(&format!("medium.{i}.density"), m.m.el);
                o.set(&format!("medium.{i}.density.file"), file_el);
            } else if let Some((min, max)) = m.bounds {
                let mut b = InlineTable::new();
                b.insert("min", vec3(min));
                b.insert("max", vec3(max));
                t["bounds"] = value(b);
                o.set(&format!("medium.{i}.bounds"), m.placed_by);
            }
            a.push(t);
        }
        d["medium"] = Item::ArrayOfTables(a);
    }
    if !w.materials.is_empty() {
        let textures: Vec<TextureSpec> = r.textures().into_iter().map(|(t, _)| t).collect();
        let mut a = ArrayOfTables::new();
        for (i, m) in w.materials.iter().enumerate() {
            let mut t = Table::new();
            t["name"] = value(m.name.as_str());
            match m.kind {
                Kind::Diffuse(c) => {
                    t["type"] = value("diffuse");
                    t["reflectance"] = colour_item(c, &textures);
                }
                Kind::RoughDiffuse(c, alpha, fast) => {
                    t["type"] = value("diffuse");
                    t["reflectance"] = colour_item(c, &textures);
                    t["roughness"] = value(alpha);
                    if fast {
                        t["fast_approximation"] = value(true);
                    }
                }
                Kind::Dielectric(ior, tint) => {
                    t["type"] = value("dielectric");
                    t["ior"] = value(ior);
                    tint_keys(&mut t, tint, &textures);
                }
                Kind::ThinDielectric(ior, tint) => {
                    t["type"] = value("thindielectric");
                    t["ior"] = value(ior);
                    tint_keys(&mut t, tint, &textures);
                }
                // A smooth perfect reflector (`material="none"`) is exactly a mirror.
                Kind::Conductor {
                    eta,
                    k,
                    specular,
                    roughness: None,
                } if eta == DVec3::ZERO && k == DVec3::ZERO => {
                    t["type"] = value("mirror");
                    t["reflectance"] = colour_item(specular, &textures);
                }
                Kind::Conductor {
                    eta,
                    k,
                    specular,
                    roughness,
                } => {
                    t["type"] = value("conductor");
                    t["eta"] = item3(eta);
                    t["k"] = item3(k);
                    t["specular_reflectance"] = colour_item(specular, &textures);
                    roughness_keys(&mut t, roughness);
                }
                Kind::RoughDielectric {
                    ior,
                    roughness,
                    tint,
                } => {
                    t["type"] = value("roughdielectric");
                    t["ior"] = value(ior);
                    roughness_keys(&mut t, Some(roughness));
                    tint_keys(&mut t, tint, &textures);
                }
                Kind::Plastic {
                    ior,
                    diffuse,
                    specular,
                    roughness,
                } => {
                    t["type"] = value("plastic");
                    t["ior"] = value(ior);
                    t["reflectance"] = colour_item(diffuse, &textures);
                    t["specular_reflectance"] = item3(specular);
                    roughness_keys(&mut t, roughness);
                }
                Kind::Null => {}
            }
            o.set(&format!("material.{i}"), m.el);
            o.set(&format!("material.{i}.reflectance"), m.value_el);
            o.set(&format!("material.{i}.ior"), m.value_el);
            a.push(t);
        }
        d["material"] = Item::ArrayOfTables(a);
    }
    if !shapes.is_empty() {
        let mut a = ArrayOfTables::new();
        for (i, s) in shapes.iter().enumerate() {
            let key = format!("shape.{i}");
            let mut t = geometry_table(&s.geometry);
            o.set(&key, s.el);
            for k in [
                "origin",
                "edge_u",
                "edge_v",
                "min",
                "max",
                "center",
                "radius",
                "file",
                "transform",
                "positions",
                "triangles",
            ] {
                o.set(&format!("{key}.{k}"), s.geometry_el);
            }
            if let Some(m) = s.material {
                t["material"] = value(w.materials[m].name.as_str());
                o.set(&format!("{key}.material"), s.material_el);
            }
            if let Some((e, e_el)) = s.emission {
                t["emission"] = item3(e);
                o.set(&format!("{key}.emission"), e_el);
            }
            if let Some(name) = &s.interior {
                t["interior"] = value(name.as_str());
                o.set(&format!("{key}.interior"), s.el);
            }
            a.push(t);
        }
        d["shape"] = Item::ArrayOfTables(a);
    }
    if !lights.is_empty() {
        let mut a = ArrayOfTables::new();
        for (i, l) in lights.iter().enumerate() {
            let mut t = Table::new();
            if let Some(e) = &l.envmap {
                t["type"] = value("envmap");
                t["file"] = value(doc.resolve(e.file));
                t["scale"] = value(e.scale);
                if let Some(m) = e.to_world {
                    let mut tr = InlineTable::new();
                    tr.insert("matrix", matrix_rows(&m));
                    t["transform"] = value(tr);
                }
                o.set(&format!("light.{i}"), l.el);
                o.set(&format!("light.{i}.file"), e.file_el);
                o.set(&format!("light.{i}.transform"), l.el);
                a.push(t);
                continue;
            }
            if l.environment {
                t["type"] = value("constant");
                t["radiance"] = item3(l.intensity);
                o.set(&format!("light.{i}"), l.el);
                o.set(&format!("light.{i}.radiance"), l.intensity_el);
                a.push(t);
                continue;
            }
            if let Some(direction) = l.direction {
                t["type"] = value("directional");
                t["direction"] = item3(direction);
                t["irradiance"] = item3(l.intensity);
                o.set(&format!("light.{i}"), l.el);
                o.set(&format!("light.{i}.direction"), l.position_el);
                o.set(&format!("light.{i}.irradiance"), l.intensity_el);
                a.push(t);
                continue;
            }
            t["type"] = value(if l.spot.is_some() { "spot" } else { "point" });
            t["position"] = item3(l.position);
            if let Some(s) = &l.spot {
                t["to"] = item3(s.to);
            }
            t["intensity"] = item3(l.intensity);
            if let Some(s) = &l.spot {
                t["cone"] = value(s.cone_deg);
                t["falloff_start"] = value(s.falloff_start_deg);
                o.set(&format!("light.{i}.cone"), l.cone_el);
                o.set(&format!("light.{i}.falloff_start"), l.cone_el);
                o.set(&format!("light.{i}.to"), l.position_el);
            }
            o.set(&format!("light.{i}"), l.el);
            o.set(&format!("light.{i}.position"), l.position_el);
            o.set(&format!("light.{i}.intensity"), l.intensity_el);
            a.push(t);
        }
        d["light"] = Item::ArrayOfTables(a);
    }
    let origins = o.origins;
    let mut notes = r.into_notes();
    // In file order (the walk reads referenced elements when first used).
    notes.sort_by_key(|n| {
        let file = doc.files.iter().position(|f| *f == n.file).unwrap_or(0);
        (file, n.line, n.col)
    });
    Ok(Translation {
        document: d.into_item(),
        origins,
        notes,
        output_extension: cam.output_extension,
    })
}

fn origin(doc: &Document, el: &Element) -> Origin {
    Origin {
        file: doc.files[el.file].clone(),
        line: el.line,
        col: el.col,
        element: el.describe(),
    }
}

/// Records origins.
struct Emit<'d> {
    origins: Origins,
    doc: &'d Document,
}

impl Emit<'_> {
    fn set(&mut self, key: &str, el: &Element) {
        self.origins.insert(key, origin(self.doc, el));
    }
}

fn camera_table(cam: &Camera<'_>, o: &mut Emit<'_>) -> Table {
    let mut t = Table::new();
    t["from"] = item3(cam.from);
    t["to"] = item3(cam.to);
    t["up"] = item3(cam.up);
    t["fov"] = value(cam.fov_deg);
    o.set("camera", cam.el);
    for k in ["from", "to", "up"] {
        o.set(&format!("camera.{k}"), cam.transform_el);
    }
    o.set("camera.fov", cam.fov_el);
    t
}

fn matrix_rows(m: &DMat4) -> Value {
    let rows = m.transpose().to_cols_array_2d();
    Value::Array(Array::from_iter(
        rows.iter()
            .map(|r| Value::Array(Array::from_iter(r.iter().copied()))),
    ))
}

fn geometry_table(g: &Geometry) -> Table {
    let mut t = Table::new();
    match g {
        Geometry::Quad {
            origin,
            edge_u,
            edge_v,
        } => {
            t["type"] = value("quad");
            t["origin"] = item3(*origin);
            t["edge_u"] = item3(*edge_u);
            t["edge_v"] = item3(*edge_v);
        }
        Geometry::Box { min, max } => {
            t["type"] = value("box");
            t["min"] = item3(*min);
            t["max"] = item3(*max);
        }
        Geometry::Sphere { center, radius } => {
            t["type"] = value("sphere");
            t["center"] = item3(*center);
            t["radius"] = value(*radius);
        }
        Geometry::MeshFile {
            file,
            matrix,
            face_normals,
        } => {
            t["type"] = value("mesh");
            t["file"] = value(file.as_str());
            if *face_normals {
                t["face_normals"] = value(true);
            }
            if let Some(m) = matrix {
                let mut tr = InlineTable::new();
                tr.insert("matrix", matrix_rows(m));
                t["transform"] = value(tr);
            }
        }
        Geometry::Inline {
            positions,
            triangles,
        } => {
            t["type"] = value("mesh");
            t["positions"] = Item::Value(Value::Array(Array::from_iter(
                positions.iter().map(|p| vec3(*p)),
            )));
            t["triangles"] =
                Item::Value(Value::Array(Array::from_iter(triangles.iter().map(
                    |tri| Value::Array(Array::from_iter(tri.iter().map(|&i| i64::from(i)))),
                ))));
        }
    }
    t
}

/// A grid table (`density` or `albedo`): the file, and Mitsuba's placement of it (the unit
/// cube, then `to_world`).
fn grid_table(file: String, placement: GridPlacement) -> InlineTable {
    let mut d = InlineTable::new();
    d.insert("file", file.into());
    if placement.unit_cube {
        let mut b = InlineTable::new();
        b.insert("min", vec3(DVec3::ZERO));
        b.insert("max", vec3(DVec3::ONE));
        d.insert("box", b.into());
    }
    if let Some(to_world) = placement.to_world {
        let mut tr = InlineTable::new();
        tr.insert("matrix", matrix_rows(&to_world));
        d.insert("transform", tr.into());
    }
    d
}
