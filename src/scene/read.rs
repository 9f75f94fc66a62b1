//! Which reader reads a scene file: beamrad's TOML or Mitsuba's XML (both produce the same
//! validated [`Scene`]), and what a reader says about how it read the file.
//!
//! The format is the `--format` given, else the file's extension (`.toml`, `.xml`), else its
//! content: text whose first non-blank character is `<` is XML (no TOML document starts with
//! one), anything else TOML.
//!
//! `--set` overrides apply to both: a Mitsuba scene is translated into the TOML scene model
//! first, so `--set integrator.k=32` means the same everywhere. An override whose key starts
//! with `$` (`$spp=16`, what `-D spp=16` makes) sets a Mitsuba scene parameter instead; a TOML
//! scene refuses it.

use std::fmt;
use std::path::{Path, PathBuf};

use super::parse::parse_toml;
use super::{mitsuba, Override, Scene, SceneError};

/// A scene file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// beamrad's own (`../shared/scene-format.md`).
    Toml,
    /// Mitsuba 0.6 and 3 XML scenes, the subset of `docs/mitsuba.md`.
    Mitsuba,
}

impl Format {
    /// The format of `path` by its extension, else of `text` by its first non-blank character.
    pub fn detect(path: &Path, text: &str) -> Format {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("toml") => Format::Toml,
            Some("xml") => Format::Mitsuba,
            _ if text
                .trim_start_matches('\u{feff}')
                .trim_start()
                .starts_with('<') =>
            {
                Format::Mitsuba
            }
            _ => Format::Toml,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Format::Toml => "toml",
            Format::Mitsuba => "mitsuba",
        }
    }
}

impl std::str::FromStr for Format {
    type Err = String;

    fn from_str(s: &str) -> Result<Format, String> {
        match s {
            "toml" => Ok(Format::Toml),
            "mitsuba" | "xml" => Ok(Format::Mitsuba),
            _ => Err(format!(
                "unknown scene format `{s}` (expected `toml` or `mitsuba`)"
            )),
        }
    }
}

/// How one element of a translated file was read: what it became, or an approximation made
/// (a warning). `beamrad info` lists them all; `beamrad render` prints the warnings.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Note {
    pub file: PathBuf,
    /// 1-based line and column of the element.
    pub line: usize,
    pub col: usize,
    /// The element, e.g. `<bsdf type="conductor" id="metal">`.
    pub element: String,
    pub text: String,
    /// An approximation: the render differs from the source renderer's here.
    pub warning: bool,
}

impl fmt::Display for Note {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}:{}:{}: {}: {}",
            self.file.display(),
            self.line,
            self.col,
            self.element,
            self.text
        )
    }
}

/// A scene and what its reader said about it.
#[derive(Clone, Debug)]
pub struct Loaded {
    pub scene: Scene,
    pub format: Format,
    /// How each element was read (empty for TOML, which maps one to one).
    pub notes: Vec<Note>,
    /// The image format the file asks for (`exr`, `hdr`, `pfm`: a Mitsuba film's
    /// `fileFormat`), for the default output name.
    pub output_extension: Option<&'static str>,
}

/// Reads and validates the scene at `path` in `format` (`None`: detected), with `overrides`
/// applied in order.
pub fn read_file(
    path: &Path,
    format: Option<Format>,
    overrides: &[Override],
) -> Result<Loaded, SceneError> {
    let text = std::fs::read_to_string(path).map_err(|e| SceneError {
        file: path.to_path_buf(),
        location: None,
        key: String::new(),
        reason: format!("cannot read the scene file: {e}"),
    })?;
    read_str(&text, path, format, overrides)
}

/// Validates scene text; `path` names it in errors and anchors relative paths (meshes, and
/// a Mitsuba scene's `<include>`s).
pub fn read_str(
    text: &str,
    path: &Path,
    format: Option<Format>,
    overrides: &[Override],
) -> Result<Loaded, SceneError> {
    match format.unwrap_or_else(|| Format::detect(path, text)) {
        Format::Toml => Ok(Loaded {
            scene: parse_toml(text, path, overrides)?,
            format: Format::Toml,
            notes: Vec::new(),
            output_extension: None,
        }),
        Format::Mitsuba => mitsuba::read(text, path, overrides),
    }
}

/// Reads and validates the scene at `path` (format detected), with `overrides` applied in
/// order.
pub fn load(path: &Path, overrides: &[Override]) -> Result<Scene, SceneError> {
    read_file(path, None, overrides).map(|l| l.scene)
}

/// Validates scene text (format detected); `path` names it in errors and anchors relative
/// paths.
pub fn parse_str(text: &str, path: &Path, overrides: &[Override]) -> Result<Scene, SceneError> {
    read_str(text, path, None, overrides).map(|l| l.scene)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn format_by_extension_then_content() {
        let p = Path::new;
        assert_eq!(Format::detect(p("a.toml"), "<scene/>"), Format::Toml);
        assert_eq!(Format::detect(p("a.XML"), "[render]"), Format::Mitsuba);
        assert_eq!(
            Format::detect(p("a.scene"), "\u{feff}\n  <?xml?>"),
            Format::Mitsuba
        );
        assert_eq!(Format::detect(p("a"), "# comment\n[render]"), Format::Toml);
        assert_eq!(Format::detect(p("<in-memory scene>"), ""), Format::Toml);
        assert_eq!("mitsuba".parse::<Format>(), Ok(Format::Mitsuba));
        assert!("json".parse::<Format>().is_err());
    }

    #[test]
    fn a_toml_scene_refuses_mitsuba_parameters() {
        let e = parse_str(
            "",
            Path::new("a.toml"),
            &[Override {
                key: "$spp".into(),
                value: "4".into(),
            }],
        )
        .unwrap_err();
        assert!(e.reason.contains("Mitsuba scene parameter"), "{e}");
    }
}
