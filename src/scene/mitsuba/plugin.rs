//! Typed reads of a Mitsuba plugin element (`<shape type="cube">`, `<bsdf>`, ...): its named
//! properties (`<float name="fov" value="40"/>`, `<rgb>`, `<point>`, `<transform>`) and its
//! child objects (inline or `<ref id>`), in either dialect's parameter names.
//!
//! Every property and child must be read or explicitly passed over (with a note saying
//! why): [`Plugin::finish`] refuses whatever is left, so a misspelt parameter, or one from the
//! other dialect, is an error rather than silently ignored (Mitsuba 0.6 would only warn).

use std::cell::RefCell;
use std::collections::HashMap;

use glam::DVec3;

use super::colour::TextureSpec;
use super::document::{Dialect, Document, Element};
use crate::math::powf;
use crate::scene::{Note, SceneError};

pub(super) type Result<T> = std::result::Result<T, SceneError>;

/// Property elements: a named value.
const PROPERTY_TAGS: &[&str] = &[
    "integer",
    "float",
    "boolean",
    "string",
    "point",
    "vector",
    "rgb",
    "srgb",
    "spectrum",
    "blackbody",
    "transform",
    "animation",
];

/// Object elements (plugins) and references to them.
pub(super) const OBJECT_TAGS: &[&str] = &[
    "bsdf",
    "emitter",
    "medium",
    "phase",
    "shape",
    "sensor",
    "film",
    "sampler",
    "rfilter",
    "texture",
    "integrator",
    "subsurface",
    "volume",
    "ref",
];

/// The whole read: the document, every `id`, and the notes made so far.
pub(super) struct Reader<'d> {
    pub doc: &'d Document,
    ids: HashMap<&'d str, &'d Element>,
    notes: RefCell<Vec<Note>>,
    /// The textures read so far, with the element each came from (see `texture.rs`).
    pub(super) textures: RefCell<Vec<(TextureSpec, &'d Element)>>,
}

impl<'d> Reader<'d> {
    /// Registers every `id` (and `<alias id as>`) of the document; an `id` used twice is an
    /// error, as in Mitsuba.
    pub fn new(doc: &'d Document) -> Result<Reader<'d>> {
        let mut r = Reader {
            doc,
            ids: HashMap::new(),
            notes: RefCell::new(Vec::new()),
            textures: RefCell::new(Vec::new()),
        };
        let mut aliases = Vec::new();
        let mut stack = vec![&doc.root];
        while let Some(el) = stack.pop() {
            if el.name == "alias" {
                aliases.push(el);
                continue;
            }
            if el.name != "ref" {
                if let Some(id) = el.attr("id") {
                    if let Some(first) = r.ids.insert(id, el) {
                        let (a, b) = if (first.file, first.line) < (el.file, el.line) {
                            (first, el)
                        } else {
                            (el, first)
                        };
                        return Err(doc.error(
                            b,
                            format!(
                                "duplicate id \"{id}\" (also {}:{}:{})",
                                doc.files[a.file].display(),
                                a.line,
                                a.col
                            ),
                        ));
                    }
                }
            }
            stack.extend(el.children.iter().rev());
        }
        for el in aliases {
            let (Some(id), Some(to)) = (el.attr("id"), el.attr("as")) else {
                return Err(doc.error(el, "an <alias> has `id` and `as`"));
            };
            let target = *r
                .ids
                .get(id)
                .ok_or_else(|| doc.error(el, format!("<alias>: no element has id \"{id}\"")))?;
            if r.ids.insert(to, target).is_some() {
                return Err(doc.error(el, format!("<alias>: duplicate id \"{to}\"")));
            }
        }
        Ok(r)
    }

    /// The element `id` names.
    pub fn lookup(&self, id: &str) -> Option<&'d Element> {
        self.ids.get(id).copied()
    }

    pub fn error(&self, el: &Element, reason: impl Into<String>) -> SceneError {
        self.doc.error(el, reason)
    }

    fn push(&self, el: &Element, text: String, warning: bool) {
        self.notes.borrow_mut().push(Note {
            file: self.doc.files[el.file].clone(),
            line: el.line,
            col: el.col,
            element: el.describe(),
            text,
            warning,
        });
    }

    /// Records how `el` was read.
    pub fn note(&self, el: &Element, text: impl Into<String>) {
        self.push(el, text.into(), false);
    }

    /// Records an approximation made at `el`.
    pub fn warn(&self, el: &Element, text: impl Into<String>) {
        self.push(el, text.into(), true);
    }

    pub fn into_notes(self) -> Vec<Note> {
        self.notes.into_inner()
    }
}

/// A parameter name as Mitsuba 3 spells it: 0.x files are camelCase (`toWorld`,
/// `intIOR`), converted the way Mitsuba 3 upgrades them (`to_world`, `int_ior`).
pub(super) fn snake_case(name: &str) -> String {
    let c: Vec<char> = name.chars().collect();
    let mut out = String::with_capacity(name.len() + 4);
    let mut i = 0;
    while i < c.len() {
        out.push(c[i]);
        if c[i].is_ascii_lowercase() && i + 1 < c.len() && c[i + 1].is_ascii_uppercase() {
            out.push('_');
            i += 1;
            while i < c.len() && c[i].is_ascii_uppercase() {
                out.push(c[i].to_ascii_lowercase());
                i += 1;
            }
            continue;
        }
        i += 1;
    }
    out
}

/// `to_world` -> `toWorld` (for hints; Mitsuba 0.6's acronyms such as `intIOR` are not
/// recovered).
fn camel_case(name: &str) -> String {
    let mut out = String::new();
    let mut upper = false;
    for ch in name.chars() {
        if ch == '_' {
            upper = true;
        } else if upper {
            out.push(ch.to_ascii_uppercase());
            upper = false;
        } else {
            out.push(ch);
        }
    }
    out
}

/// One child object of a plugin: as written (`<ref>` or inline) and the element it is.
#[derive(Clone, Copy)]
pub(super) struct Child<'d> {
    /// Its `name` attribute (`interior`, `exterior`, ...).
    pub name: Option<&'d str>,
    /// The `<ref>` or the inline element.
    pub written: &'d Element,
    /// The object itself (the referenced element for a `<ref>`).
    pub el: &'d Element,
}

/// A plugin element being read.
pub(super) struct Plugin<'r, 'd> {
    pub r: &'r Reader<'d>,
    pub el: &'d Element,
    /// The `type` attribute, lowercased (Mitsuba matches plugin names case-insensitively).
    pub ty: String,
    /// Which children were read.
    pub(super) used: RefCell<Vec<bool>>,
}

impl<'r, 'd> Plugin<'r, 'd> {
    /// `el` as a plugin: only `type`, `id` and `name` attributes, properties and objects as
    /// children, no property given twice.
    pub fn new(r: &'r Reader<'d>, el: &'d Element) -> Result<Plugin<'r, 'd>> {
        if let Some((a, _)) = el
            .attrs
            .iter()
            .find(|(a, _)| !matches!(a.as_str(), "type" | "id" | "name"))
        {
            return Err(r.error(
                el,
                format!("unknown attribute `{a}` (a plugin has `type`, `id` and `name`)"),
            ));
        }
        let mut seen: Vec<String> = Vec::new();
        for c in &el.children {
            if PROPERTY_TAGS.contains(&c.name.as_str()) {
                let name = c
                    .attr("name")
                    .ok_or_else(|| r.error(c, format!("<{}> has no `name`", c.name)))?;
                let key = canonical(c, name);
                if seen.contains(&key) {
                    return Err(r.error(c, format!("`{name}` is given twice")));
                }
                seen.push(key);
            } else if !OBJECT_TAGS.contains(&c.name.as_str()) {
                return Err(r.error(
                    c,
                    match c.name.as_str() {
                        "translate" | "rotate" | "scale" | "matrix" | "lookat" | "lookAt" => {
                            format!("<{}> belongs inside a <transform>", c.name)
                        }
                        "null" => "<null> objects are not supported".to_string(),
                        _ => format!("unknown element <{}> inside {}", c.name, el.describe()),
                    },
                ));
            }
        }
        Ok(Plugin {
            r,
            el,
            ty: el.attr("type").unwrap_or_default().to_ascii_lowercase(),
            used: RefCell::new(vec![false; el.children.len()]),
        })
    }

    pub fn error(&self, reason: impl Into<String>) -> SceneError {
        self.r.error(self.el, reason)
    }

    pub fn note(&self, text: impl Into<String>) {
        self.r.note(self.el, text);
    }

    pub fn warn(&self, text: impl Into<String>) {
        self.r.warn(self.el, text);
    }

    /// The property `name` (Mitsuba 3 spelling), marked as read.
    pub fn prop(&self, name: &str) -> Option<&'d Element> {
        let i = self.el.children.iter().position(|c| {
            PROPERTY_TAGS.contains(&c.name.as_str())
                && c.attr("name").is_some_and(|n| canonical(c, n) == name)
        })?;
        self.used.borrow_mut()[i] = true;
        Some(&self.el.children[i])
    }

    /// Whether the property `name` is given (without reading it).
    pub fn has(&self, name: &str) -> bool {
        self.el.children.iter().any(|c| {
            PROPERTY_TAGS.contains(&c.name.as_str())
                && c.attr("name").is_some_and(|n| canonical(c, n) == name)
        })
    }

    /// The value of a property element, checking its attributes against `allowed`.
    fn value<'a>(&self, p: &'a Element, allowed: &[&str]) -> Result<&'a str> {
        if let Some((a, _)) = p
            .attrs
            .iter()
            .find(|(a, _)| a != "name" && !allowed.contains(&a.as_str()))
        {
            return Err(self.r.error(p, format!("unknown attribute `{a}`")));
        }
        if !p.children.is_empty() && p.name != "transform" {
            return Err(self.r.error(p, format!("<{}> has no children", p.name)));
        }
        p.attr("value")
            .ok_or_else(|| self.r.error(p, "no `value` attribute"))
    }

    pub fn expect(&self, p: &Element, tags: &[&str]) -> Result<()> {
        if tags.contains(&p.name.as_str()) {
            return Ok(());
        }
        let list: Vec<String> = tags.iter().map(|t| format!("<{t}>")).collect();
        Err(self.r.error(
            p,
            format!("expected {} for this parameter", list.join(" or ")),
        ))
    }

    /// A `<float>` (or `<integer>`), finite.
    pub fn float(&self, name: &str) -> Result<Option<(f64, &'d Element)>> {
        let Some(p) = self.prop(name) else {
            return Ok(None);
        };
        self.expect(p, &["float", "integer"])?;
        let v = number(self.value(p, &["value"])?).map_err(|e| self.r.error(p, e))?;
        Ok(Some((v, p)))
    }

    /// `float(name)`, or `default`.
    pub fn float_or(&self, name: &str, default: f64) -> Result<f64> {
        Ok(self.float(name)?.map_or(default, |(v, _)| v))
    }

    /// An `<integer>`.
    pub fn int(&self, name: &str) -> Result<Option<(i64, &'d Element)>> {
        let Some(p) = self.prop(name) else {
            return Ok(None);
        };
        self.expect(p, &["integer"])?;
        let text = self.value(p, &["value"])?;
        let v = text
            .trim()
            .parse::<i64>()
            .map_err(|_| self.r.error(p, format!("`{text}` is not an integer")))?;
        Ok(Some((v, p)))
    }

    /// A `<boolean>` (`true` or `false`).
    pub fn boolean(&self, name: &str) -> Result<Option<(bool, &'d Element)>> {
        let Some(p) = self.prop(name) else {
            return Ok(None);
        };
        self.expect(p, &["boolean"])?;
        let text = self.value(p, &["value"])?;
        let v = match text.trim().to_ascii_lowercase().as_str() {
            "true" => true,
            "false" => false,
            _ => {
                return Err(self
                    .r
                    .error(p, format!("`{text}` is not `true` or `false`")))
            }
        };
        Ok(Some((v, p)))
    }

    /// A `<string>`.
    pub fn string(&self, name: &str) -> Result<Option<(&'d str, &'d Element)>> {
        let Some(p) = self.prop(name) else {
            return Ok(None);
        };
        self.expect(p, &["string"])?;
        Ok(Some((self.value(p, &["value"])?, p)))
    }

    /// A `<point>` or `<vector>`: `value="x, y, z"` or `x`, `y`, `z` attributes.
    pub fn point(&self, name: &str) -> Result<Option<(DVec3, &'d Element)>> {
        let Some(p) = self.prop(name) else {
            return Ok(None);
        };
        self.expect(p, &["point", "vector"])?;
        if let Some((a, _)) = p
            .attrs
            .iter()
            .find(|(a, _)| !matches!(a.as_str(), "name" | "value" | "x" | "y" | "z"))
        {
            return Err(self.r.error(p, format!("unknown attribute `{a}`")));
        }
        let v = if let Some(text) = p.attr("value") {
            if ["x", "y", "z"].iter().any(|a| p.attr(a).is_some()) {
                return Err(self.r.error(p, "give `value` or `x`, `y`, `z`, not both"));
            }
            let n = numbers(text).map_err(|e| self.r.error(p, e))?;
            match n[..] {
                [x] => DVec3::splat(x),
                [x, y, z] => DVec3::new(x, y, z),
                _ => return Err(self.r.error(p, "`value` needs 1 or 3 numbers")),
            }
        } else {
            let c = |a: &str| -> Result<f64> {
                match p.attr(a) {
                    Some(t) => number(t).map_err(|e| self.r.error(p, format!("`{a}`: {e}"))),
                    None => Err(self.r.error(p, format!("missing `{a}`"))),
                }
            };
            DVec3::new(c("x")?, c("y")?, c("z")?)
        };
        Ok(Some((v, p)))
    }

    /// A colour: `<rgb>` (linear; one or three numbers, or `#rrggbb` over 255), `<srgb>`
    /// (decoded with the sRGB curve), `<spectrum value="v">` (grey) or `<float>` (grey).
    /// Spectral data, black bodies and textures are refused: beamrad renders RGB.
    pub fn spectrum(&self, name: &str) -> Result<Option<(DVec3, &'d Element)>> {
        if let Some(c) = self.child_named(name) {
            return Err(self.r.error(
                c.written,
                format!(
                    "`{name}` is a {}: beamrad takes one colour here (a texture only on a \
                     diffuse reflectance or a specular reflectance)",
                    c.el.describe()
                ),
            ));
        }
        let Some(p) = self.prop(name) else {
            return Ok(None);
        };
        self.expect(p, &["rgb", "srgb", "spectrum", "float", "blackbody"])?;
        let v = match p.name.as_str() {
            "float" => {
                DVec3::splat(number(self.value(p, &["value"])?).map_err(|e| self.r.error(p, e))?)
            }
            "rgb" | "srgb" => {
                let text = self.value(p, &["value", "intent"])?;
                let c = colour(text).map_err(|e| self.r.error(p, e))?;
                if p.name == "srgb" {
                    DVec3::new(
                        srgb_to_linear(c.x),
                        srgb_to_linear(c.y),
                        srgb_to_linear(c.z),
                    )
                } else {
                    c
                }
            }
            "spectrum" => {
                if p.attr("filename").is_some() {
                    return Err(self.r.error(
                        p,
                        "spectral data from a file: beamrad renders RGB (give an <rgb>)",
                    ));
                }
                let text = self.value(p, &["value", "intent"])?;
                if text.contains(':') {
                    return Err(self.r.error(
                        p,
                        "a wavelength:value spectrum: beamrad renders RGB (give an <rgb>)",
                    ));
                }
                match numbers(text).map_err(|e| self.r.error(p, e))?[..] {
                    [v] => DVec3::splat(v),
                    _ => {
                        return Err(self
                            .r
                            .error(p, "a sampled spectrum: beamrad renders RGB (give an <rgb>)"))
                    }
                }
            }
            _ => {
                return Err(self.r.error(
                    p,
                    "a black-body spectrum: beamrad renders RGB (give its <rgb> colour)",
                ))
            }
        };
        Ok(Some((v, p)))
    }

    /// Passes over the properties `names` if given, with a note saying `why`.
    pub fn ignore(&self, names: &[&str], why: &str) {
        for name in names {
            if let Some(p) = self.prop(name) {
                self.r.note(p, format!("not used: {why}"));
            }
        }
    }

    /// The child objects, resolved, in file order (not yet marked as read).
    pub fn children(&self) -> Result<Vec<(usize, Child<'d>)>> {
        let mut out = Vec::new();
        for (i, c) in self.el.children.iter().enumerate() {
            if PROPERTY_TAGS.contains(&c.name.as_str()) {
                continue;
            }
            let el = if c.name == "ref" {
                if let Some((a, _)) = c.attrs.iter().find(|(a, _)| a != "id" && a != "name") {
                    return Err(self.r.error(c, format!("unknown attribute `{a}`")));
                }
                let id = c
                    .attr("id")
                    .ok_or_else(|| self.r.error(c, "<ref> has no `id`"))?;
                self.r
                    .lookup(id)
                    .ok_or_else(|| self.r.error(c, format!("no element has id \"{id}\"")))?
            } else {
                c
            };
            out.push((
                i,
                Child {
                    name: c.attr("name"),
                    written: c,
                    el,
                },
            ));
        }
        Ok(out)
    }

    /// The child objects of kind `tag` (`bsdf`, `medium`, ...), marked as read.
    pub fn take(&self, tag: &str) -> Result<Vec<Child<'d>>> {
        let mut out = Vec::new();
        for (i, c) in self.children()? {
            if c.el.name == tag {
                self.used.borrow_mut()[i] = true;
                out.push(c);
            }
        }
        Ok(out)
    }

    /// At most one child object of kind `tag`.
    pub fn take_one(&self, tag: &str) -> Result<Option<Child<'d>>> {
        let mut all = self.take(tag)?;
        if all.len() > 1 {
            return Err(self.r.error(
                all[1].written,
                format!("{} has more than one <{tag}>", self.el.describe()),
            ));
        }
        Ok(all.pop())
    }

    fn child_named(&self, name: &str) -> Option<Child<'d>> {
        let children = self.children().ok()?;
        children
            .into_iter()
            .find(|(_, c)| c.name.is_some_and(|n| canonical(c.written, n) == name))
            .map(|(_, c)| c)
    }

    /// Refuses every property and child not read: unknown parameters are errors.
    pub fn finish(&self) -> Result<()> {
        let used = self.used.borrow();
        for (c, &u) in self.el.children.iter().zip(used.iter()) {
            if u {
                continue;
            }
            if let Some(name) = c
                .attr("name")
                .filter(|_| PROPERTY_TAGS.contains(&c.name.as_str()))
            {
                let hint = match c.dialect {
                    Dialect::V06 if name.contains('_') => format!(
                        " (this file is Mitsuba 0.6, which spells parameters in camelCase, e.g. \
                         `{}`)",
                        camel_case(name)
                    ),
                    Dialect::V3 if name.chars().any(|ch| ch.is_ascii_uppercase()) => format!(
                        " (this file is Mitsuba 3, which spells parameters in snake_case, e.g. \
                         `{}`)",
                        snake_case(name)
                    ),
                    _ => String::new(),
                };
                return Err(self.r.error(
                    c,
                    format!(
                        "unknown or unsupported parameter `{name}` of {}{hint}",
                        self.el.describe()
                    ),
                ));
            }
            let what = if c.name == "ref" {
                c.attr("id")
                    .and_then(|id| self.r.lookup(id))
                    .map_or_else(|| "<ref>".to_string(), Element::describe)
            } else {
                c.describe()
            };
            return Err(self.r.error(
                c,
                format!("{what} is not supported inside {}", self.el.describe()),
            ));
        }
        Ok(())
    }
}

/// The name of property `el`, `written` as in its file, in Mitsuba 3's spelling.
pub(super) fn canonical(el: &Element, written: &str) -> String {
    match el.dialect {
        // A 0.6 name with `_` is not a 0.6 name: keep it unmatched (and hint at the spelling).
        Dialect::V06 if written.contains('_') => format!("\u{0}{written}"),
        Dialect::V06 => snake_case(written),
        Dialect::V3 => written.to_string(),
    }
}

/// A finite number (Mitsuba parses with `strtod`: `1`, `1.5`, `.5`, `1e-3`).
pub(super) fn number(text: &str) -> std::result::Result<f64, String> {
    let t = text.trim();
    match t.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(v) => Err(format!("`{t}` is not finite ({v})")),
        Err(_) => Err(format!("`{t}` is not a number")),
    }
}

/// Numbers separated by commas and/or spaces, as Mitsuba tokenises them.
pub(super) fn numbers(text: &str) -> std::result::Result<Vec<f64>, String> {
    text.split(|c: char| c == ',' || c.is_whitespace())
        .filter(|t| !t.is_empty())
        .map(number)
        .collect()
}

/// `r, g, b`, one grey value, or `#rrggbb`.
fn colour(text: &str) -> std::result::Result<DVec3, String> {
    let t = text.trim();
    if let Some(hex) = t.strip_prefix('#') {
        if hex.len() == 6 && hex.chars().all(|c| c.is_ascii_hexdigit()) {
            let byte = |i: usize| f64::from(u8::from_str_radix(&hex[i..i + 2], 16).unwrap_or(0));
            return Ok(DVec3::new(byte(0), byte(2), byte(4)) / 255.0);
        }
        return Err(format!("`{t}` is not a colour `#rrggbb`"));
    }
    match numbers(t)?[..] {
        [v] => Ok(DVec3::splat(v)),
        [r, g, b] => Ok(DVec3::new(r, g, b)),
        _ => Err(format!("`{t}` is not 1 or 3 numbers")),
    }
}

/// The sRGB decoding curve (IEC 61966-2-1), as Mitsuba's `fromSRGB`.
fn srgb_to_linear(c: f64) -> f64 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        powf((c + 0.055) / 1.055, 2.4)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_upgrade_like_mitsuba_3() {
        assert_eq!(snake_case("toWorld"), "to_world");
        assert_eq!(snake_case("intIOR"), "int_ior");
        assert_eq!(snake_case("sigmaA"), "sigma_a");
        assert_eq!(snake_case("fovAxis"), "fov_axis");
        assert_eq!(snake_case("rrDepth"), "rr_depth");
        assert_eq!(snake_case("width"), "width");
        assert_eq!(camel_case("sample_count"), "sampleCount");
    }

    #[test]
    fn colours_and_numbers() {
        assert_eq!(colour("0.1, 0.2 0.3").unwrap(), DVec3::new(0.1, 0.2, 0.3));
        assert_eq!(colour("0.5").unwrap(), DVec3::splat(0.5));
        assert_eq!(colour("#ff0033").unwrap(), DVec3::new(1.0, 0.0, 0.2));
        assert!(colour("1, 2").is_err());
        assert!(number("nan").is_err() && number("1e400").is_err() && number("x").is_err());
        assert_eq!(number(" .5 ").unwrap(), 0.5);
        assert!((srgb_to_linear(0.5) - 0.214_041_140_482_232_55).abs() < 1e-15);
    }
}
