//! The XML layer of the Mitsuba reader: the file (and its `<include>`s) parsed by `roxmltree`
//! into a plain element tree, with `$name` parameters substituted, `<default>`s applied and
//! every element's file, line and column kept for messages.
//!
//! Mitsuba's rules, from its scene loaders (0.6 `scenehandler.cpp`, 3 `xml.cpp`):
//! - The root is `<scene version="...">`; the version selects the dialect (0.x: camelCase
//!   parameter names, `toWorld`; 2.x and 3.x: snake_case, `to_world`). An included file has
//!   its own version, hence its own dialect.
//! - `$name` in any attribute value is replaced by the parameter `name` (longest names
//!   first, so `$spp2` is not read as `$spp`); parameters come from `-D name=value` and, for
//!   names `-D` does not give, from `<default name="..." value="..."/>`, in document order
//!   (a `<default>` applies to what follows it). A `$` left over is an error, and so (as in
//!   Mitsuba 3) is a `-D` the scene never uses: a misspelt name must not go unnoticed.
//! - `<include filename="..."/>` inserts the children of another file's `<scene>`; relative
//!   names resolve against the main scene's folder (Mitsuba's file resolver).
//! - `<path value="..."/>` adds a folder to that resolver, searched (latest first) before the
//!   scene's folder for every file named after it: includes, meshes, grids. Includes nest
//!   at most 15 deep (Mitsuba 3's limit) and a file may not include itself.
//!
//! Beyond Mitsuba: text inside elements is an error (0.6 warns), and a scene is at most one
//! million elements in all (so that nested includes cannot multiply without bound). DTDs
//! are refused (roxmltree's default), so entity expansion cannot blow up either.

use std::path::{Path, PathBuf};

use crate::scene::SceneError;

/// How deep `<include>`s may nest (Mitsuba 3's `MI_XML_INCLUDE_MAX_RECURSION`).
const MAX_INCLUDE_DEPTH: usize = 15;
/// Most elements in a scene, includes counted.
const MAX_ELEMENTS: usize = 1_000_000;

/// The naming conventions of a Mitsuba version.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Dialect {
    /// Mitsuba 0.4-0.6: `toWorld`, `sampleCount`, `sigmaA`.
    V06,
    /// Mitsuba 2 and 3: `to_world`, `sample_count`, `sigma_a`.
    V3,
}

/// One XML element after substitution.
#[derive(Clone, Debug)]
pub(super) struct Element {
    pub name: String,
    /// Attributes in file order, `$` parameters substituted.
    pub attrs: Vec<(String, String)>,
    pub children: Vec<Element>,
    /// Index into [`Document::files`].
    pub file: usize,
    pub line: usize,
    pub col: usize,
    pub dialect: Dialect,
}

impl Element {
    pub fn attr(&self, name: &str) -> Option<&str> {
        self.attrs
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }

    /// `<name type=".." name=".." id="..">`: the element as messages name it.
    pub fn describe(&self) -> String {
        let mut s = format!("<{}", self.name);
        for key in ["type", "name", "id"] {
            if let Some(v) = self.attr(key) {
                let v: String = v.chars().take(60).collect();
                s.push_str(&format!(" {key}=\"{v}\""));
            }
        }
        s.push('>');
        s
    }
}

/// A parsed scene: the root `<scene>` with includes spliced in, and the files it came from.
#[derive(Clone, Debug)]
pub(super) struct Document {
    pub root: Element,
    pub files: Vec<PathBuf>,
    /// The folders of `<path value="..."/>`, the latest first, each relative to the main
    /// scene's folder (or absolute): Mitsuba's file resolver, which looks in them before the
    /// scene's folder.
    pub search: Vec<PathBuf>,
    /// The main scene's folder.
    pub base_dir: PathBuf,
}

impl Document {
    /// The file `name` (as a scene writes it) names, as Mitsuba's file resolver finds it: an
    /// absolute name as it is, else the first of the `<path>` folders (latest first) that
    /// holds it, else the scene's folder. Relative to the scene's folder, like every file
    /// name of the translated scene.
    pub fn resolve(&self, name: &str) -> String {
        resolve_in(&self.search, &self.base_dir, name)
    }

    /// An error at `el`.
    pub fn error(&self, el: &Element, reason: impl Into<String>) -> SceneError {
        SceneError {
            file: self.files[el.file].clone(),
            location: Some((el.line, el.col)),
            key: el.describe(),
            reason: reason.into(),
        }
    }
}

/// One `$name` parameter.
struct Param {
    name: String,
    value: String,
    /// Given with `-D` (and so must be used).
    from_command_line: bool,
    used: bool,
}

struct Loader {
    files: Vec<PathBuf>,
    /// Where relative `<include>` names resolve: the main scene's folder.
    base_dir: PathBuf,
    /// Longest names first.
    params: Vec<Param>,
    elements: usize,
    /// The files being read, outermost first (for include cycles).
    including: Vec<PathBuf>,
    /// `<path>` folders so far, the latest first ([`Document::search`]).
    search: Vec<PathBuf>,
}

/// Parses the scene `text` of `path` with the `-D` parameters `defines` (name, value).
pub(super) fn load(
    text: &str,
    path: &Path,
    defines: &[(String, String)],
) -> Result<Document, SceneError> {
    let mut loader = Loader {
        files: vec![path.to_path_buf()],
        base_dir: path.parent().map(Path::to_path_buf).unwrap_or_default(),
        params: Vec::new(),
        elements: 0,
        including: vec![canonical(path)],
        search: Vec::new(),
    };
    for (name, value) in defines {
        if name.is_empty() || name.contains(|c: char| c == '$' || c.is_whitespace()) {
            return Err(file_error(
                path,
                None,
                format!("-D {name}={value}: a parameter name is a word without `$` or spaces"),
            ));
        }
        loader.params.retain(|p| &p.name != name);
        loader.add_param(name, value, true);
    }
    let root = loader.parse(text, 0)?;
    if let Some(p) = loader
        .params
        .iter()
        .find(|p| p.from_command_line && !p.used)
    {
        return Err(file_error(
            path,
            None,
            format!(
                "-D {}={}: the scene never uses `${}` (a misspelt name?)",
                p.name, p.value, p.name
            ),
        ));
    }
    Ok(Document {
        root,
        files: loader.files,
        search: loader.search,
        base_dir: loader.base_dir,
    })
}

fn resolve_in(search: &[PathBuf], base_dir: &Path, name: &str) -> String {
    if Path::new(name).is_absolute() {
        return name.to_string();
    }
    search
        .iter()
        .map(|dir| dir.join(name))
        .find(|p| base_dir.join(p).exists())
        .map_or_else(|| name.to_string(), |p| p.to_string_lossy().into_owned())
}

fn file_error(file: &Path, location: Option<(usize, usize)>, reason: String) -> SceneError {
    SceneError {
        file: file.to_path_buf(),
        location,
        key: String::new(),
        reason,
    }
}

fn canonical(path: &Path) -> PathBuf {
    std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf())
}

/// `0.6.0` -> `(0, 6)`.
fn parse_version(v: &str) -> Option<(u32, u32)> {
    let mut parts = v.trim().split('.');
    let major = parts.next()?.parse().ok()?;
    let minor = parts.next().map_or(Some(0), |m| m.parse().ok())?;
    if parts.any(|p| p.parse::<u32>().is_err()) {
        return None;
    }
    Some((major, minor))
}

impl Loader {
    fn add_param(&mut self, name: &str, value: &str, from_command_line: bool) {
        let at = self
            .params
            .iter()
            .position(|p| p.name.len() < name.len())
            .unwrap_or(self.params.len());
        self.params.insert(
            at,
            Param {
                name: name.to_string(),
                value: value.to_string(),
                from_command_line,
                used: false,
            },
        );
    }

    /// `value` with every `$name` replaced, longest names first.
    fn substitute(&mut self, value: &str) -> Result<String, String> {
        if !value.contains('$') {
            return Ok(value.to_string());
        }
        let mut out = value.to_string();
        for p in &mut self.params {
            let pattern = format!("${}", p.name);
            if out.contains(&pattern) {
                out = out.replace(&pattern, &p.value);
                p.used = true;
            }
        }
        if out.contains('$') {
            let start = out.find('$').unwrap_or(0);
            let name: String = out[start + 1..]
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            return Err(format!(
                "`${name}` is not defined: give `-D {name}=...` or a `<default name=\"{name}\" \
                 value=\"...\"/>` before this element"
            ));
        }
        Ok(out)
    }

    /// Parses one file's text; returns its root `<scene>`.
    fn parse(&mut self, text: &str, file: usize) -> Result<Element, SceneError> {
        let path = self.files[file].clone();
        let options = roxmltree::ParsingOptions {
            allow_dtd: false,
            nodes_limit: (2 * MAX_ELEMENTS) as u32,
            ..roxmltree::ParsingOptions::default()
        };
        let xml = roxmltree::Document::parse_with_options(text, options).map_err(|e| {
            let pos = e.pos();
            let reason = e.to_string().replace(&format!(" at {pos}"), "");
            file_error(
                &path,
                Some((pos.row as usize, pos.col as usize)),
                format!("XML syntax error: {reason}"),
            )
        })?;
        let root = xml.root_element();
        let at = |node: roxmltree::Node<'_, '_>| {
            let p = xml.text_pos_at(node.range().start);
            (p.row as usize, p.col as usize)
        };
        let (line, col) = at(root);
        let here = |reason: String| file_error(&path, Some((line, col)), reason);
        if root.tag_name().name() != "scene" {
            return Err(here(format!(
                "the root element is <{}>: a Mitsuba scene file has a <scene version=\"...\"> root",
                root.tag_name().name()
            )));
        }
        let version = root.attribute("version").ok_or_else(|| {
            here(
                "<scene> has no `version` attribute: Mitsuba needs it to read the file \
                  (e.g. version=\"0.6.0\" or version=\"3.0.0\")"
                    .into(),
            )
        })?;
        let version = self.substitute(version).map_err(&here)?;
        let dialect = match parse_version(&version) {
            Some((0, minor)) if minor >= 4 => Dialect::V06,
            Some((2 | 3, _)) => Dialect::V3,
            Some(_) => {
                return Err(here(format!(
                    "<scene version=\"{version}\">: beamrad reads Mitsuba 0.4-0.6 and 2-3 scenes"
                )))
            }
            None => {
                return Err(here(format!(
                    "<scene version=\"{version}\">: not a version number like \"0.6.0\""
                )))
            }
        };
        self.element(root, file, dialect, &at)
    }

    fn element(
        &mut self,
        node: roxmltree::Node<'_, '_>,
        file: usize,
        dialect: Dialect,
        at: &dyn Fn(roxmltree::Node<'_, '_>) -> (usize, usize),
    ) -> Result<Element, SceneError> {
        self.elements += 1;
        let (line, col) = at(node);
        let path = self.files[file].clone();
        let here = |reason: String| file_error(&path, Some((line, col)), reason);
        if self.elements > MAX_ELEMENTS {
            return Err(here(format!(
                "the scene has more than {MAX_ELEMENTS} elements (includes counted)"
            )));
        }
        let mut el = Element {
            name: node.tag_name().name().to_string(),
            attrs: Vec::new(),
            children: Vec::new(),
            file,
            line,
            col,
            dialect,
        };
        for a in node.attributes() {
            let value = self
                .substitute(a.value())
                .map_err(|r| here(format!("{}: attribute `{}`: {r}", el.describe(), a.name())))?;
            el.attrs.push((a.name().to_string(), value));
        }
        for child in node.children() {
            if child.is_text() {
                let text = child.text().unwrap_or_default().trim();
                if !text.is_empty() {
                    let (l, c) = at(child);
                    let shown: String = text.chars().take(40).collect();
                    return Err(file_error(
                        &path,
                        Some((l, c)),
                        format!(
                            "{}: unexpected text `{shown}` (Mitsuba elements hold only elements)",
                            el.describe()
                        ),
                    ));
                }
                continue;
            }
            if !child.is_element() {
                continue; // comments and processing instructions
            }
            match child.tag_name().name() {
                "default" => self.default(child, &path, at)?,
                "path" => self.search_path(child, &path, at)?,
                "include" => {
                    let inc = self.element(child, file, dialect, at)?;
                    let spliced = self.include(&inc)?;
                    el.children.extend(spliced);
                }
                _ => el.children.push(self.element(child, file, dialect, at)?),
            }
        }
        Ok(el)
    }

    /// `<default name="..." value="..."/>`: a parameter, unless `-D` (or an earlier default)
    /// already gave it.
    fn default(
        &mut self,
        node: roxmltree::Node<'_, '_>,
        path: &Path,
        at: &dyn Fn(roxmltree::Node<'_, '_>) -> (usize, usize),
    ) -> Result<(), SceneError> {
        self.elements += 1;
        let (line, col) = at(node);
        let here = |reason: String| file_error(path, Some((line, col)), reason);
        if let Some(a) = node
            .attributes()
            .find(|a| a.name() != "name" && a.name() != "value")
        {
            return Err(here(format!(
                "<default>: unknown attribute `{}` (a default has `name` and `value`)",
                a.name()
            )));
        }
        let name = node
            .attribute("name")
            .ok_or_else(|| here("<default> has no `name`".into()))?;
        let value = node
            .attribute("value")
            .ok_or_else(|| here(format!("<default name=\"{name}\"> has no `value`")))?;
        if name.is_empty() || name.contains(|c: char| c == '$' || c == ',' || c.is_whitespace()) {
            return Err(here(format!(
                "<default name=\"{name}\">: a parameter name is a word without `$`, `,` or spaces"
            )));
        }
        let value = self
            .substitute(value)
            .map_err(|r| here(format!("<default name=\"{name}\">: {r}")))?;
        if !self.params.iter().any(|p| p.name == name) {
            self.add_param(name, &value, false);
        }
        Ok(())
    }

    /// `<path value="..."/>`: a folder searched for the files named after it (and, as in
    /// Mitsuba, before the scene's own folder). A relative folder resolves like a file; one
    /// that does not exist is an error (Mitsuba's too).
    fn search_path(
        &mut self,
        node: roxmltree::Node<'_, '_>,
        path: &Path,
        at: &dyn Fn(roxmltree::Node<'_, '_>) -> (usize, usize),
    ) -> Result<(), SceneError> {
        self.elements += 1;
        let (line, col) = at(node);
        let here = |reason: String| file_error(path, Some((line, col)), reason);
        if let Some(a) = node.attributes().find(|a| a.name() != "value") {
            return Err(here(format!(
                "<path>: unknown attribute `{}` (a path has `value`)",
                a.name()
            )));
        }
        if node.children().any(|c| c.is_element()) {
            return Err(here("a <path> has no children".into()));
        }
        let value = node
            .attribute("value")
            .ok_or_else(|| here("<path> has no `value`".into()))?;
        let value = self
            .substitute(value)
            .map_err(|r| here(format!("<path>: {r}")))?;
        let dir = PathBuf::from(resolve_in(&self.search, &self.base_dir, &value));
        let full = self.base_dir.join(&dir);
        if !full.is_dir() {
            return Err(here(format!(
                "<path value=\"{value}\">: `{}` is not a folder",
                full.display()
            )));
        }
        self.search.insert(0, dir);
        Ok(())
    }

    /// The children of the `<scene>` of the file `<include>` names.
    fn include(&mut self, inc: &Element) -> Result<Vec<Element>, SceneError> {
        let at = |reason: String| SceneError {
            file: self.files[inc.file].clone(),
            location: Some((inc.line, inc.col)),
            key: inc.describe(),
            reason,
        };
        if let Some((a, _)) = inc.attrs.iter().find(|(a, _)| a != "filename") {
            return Err(at(format!(
                "unknown attribute `{a}` (an include has `filename`)"
            )));
        }
        if !inc.children.is_empty() {
            return Err(at("an <include> has no children".into()));
        }
        let name = inc
            .attr("filename")
            .ok_or_else(|| at("<include> has no `filename`".into()))?;
        let path = self
            .base_dir
            .join(resolve_in(&self.search, &self.base_dir, name));
        let key = canonical(&path);
        if self.including.contains(&key) {
            return Err(at(format!(
                "`{}` includes itself (through {} file{})",
                path.display(),
                self.including.len(),
                if self.including.len() == 1 { "" } else { "s" }
            )));
        }
        if self.including.len() > MAX_INCLUDE_DEPTH {
            return Err(at(format!(
                "includes nest more than {MAX_INCLUDE_DEPTH} deep"
            )));
        }
        let text = std::fs::read_to_string(&path)
            .map_err(|e| at(format!("cannot read `{}`: {e}", path.display())))?;
        let file = self.files.len();
        self.files.push(path);
        self.including.push(key);
        let root = self.parse(&text, file)?;
        self.including.pop();
        Ok(root.children)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str, defines: &[(&str, &str)]) -> Result<Document, SceneError> {
        let d: Vec<(String, String)> = defines
            .iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect();
        load(text, Path::new("t.xml"), &d)
    }

    #[test]
    fn parameters_substitute_longest_first_and_defaults_yield_to_defines() {
        let doc = parse(
            r#"<scene version="0.6.0">
  <default name="spp" value="4"/>
  <default name="spp2" value="8"/>
  <integer name="a" value="$spp2"/>
  <integer name="b" value="$spp"/>
</scene>"#,
            &[("spp", "16")],
        )
        .unwrap();
        let v: Vec<&str> = doc
            .root
            .children
            .iter()
            .map(|e| e.attr("value").unwrap())
            .collect();
        assert_eq!(v, ["8", "16"]);
        assert_eq!(doc.root.children[0].line, 4);
        assert_eq!(doc.root.children[0].dialect, Dialect::V06);
    }

    #[test]
    fn undefined_and_unused_parameters_are_errors() {
        let e = parse(
            r#"<scene version="3.0.0"><float name="x" value="$x"/></scene>"#,
            &[],
        )
        .unwrap_err();
        assert!(e.reason.contains("`$x` is not defined"), "{e}");
        assert_eq!(e.location, Some((1, 24)));
        let e = parse(r#"<scene version="3.0.0"/>"#, &[("spp", "4")]).unwrap_err();
        assert!(e.reason.contains("never uses `$spp`"), "{e}");
    }

    #[test]
    fn versions_and_roots() {
        assert!(parse(r#"<scene version="0.3.0"/>"#, &[]).is_err());
        assert!(parse(r#"<scene/>"#, &[])
            .unwrap_err()
            .reason
            .contains("version"));
        assert!(parse(r#"<shape version="3.0.0"/>"#, &[])
            .unwrap_err()
            .reason
            .contains("root"));
        let e = parse("<scene version=\"3.0.0\">\n  <a>\n</scene>", &[]).unwrap_err();
        assert!(e.reason.starts_with("XML syntax error"), "{e}");
        assert_eq!(e.location.map(|l| l.0), Some(3));
        let e = parse(r#"<scene version="3.0.0">oops</scene>"#, &[]).unwrap_err();
        assert!(e.reason.contains("unexpected text"), "{e}");
    }
}
