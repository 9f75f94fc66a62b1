//! The Mitsuba XML reader: Mitsuba 0.6 and 3 scene files -> the same validated [`Scene`] as
//! the TOML reader produces (one model, two readers).
//!
//! The file is parsed into an element tree (`document.rs`: includes, `<default>`, `$name`),
//! translated element by element into beamrad's scene document (`translate.rs` and the
//! modules it calls, one per kind of element), and that document is validated by the TOML
//! reader's own checks (`parse.rs`), with `--set` overrides applied exactly as to a file.
//! Errors name the XML file, line:column and element; the translation's own refusals (what
//! beamrad does not render) say why. Every element read leaves a note of what it became,
//! and every approximation a warning (`beamrad info` lists them).
//!
//! The subset and its mapping: `docs/mitsuba.md`.

mod bsdf;
mod camera;
mod colour;
mod document;
mod emitter;
mod integrator;
mod medium;
mod plugin;
mod shape;
mod texture;
mod transform;
mod translate;

use std::path::Path;

use super::parse::parse_document;
use super::{Format, Loaded, Override, SceneError};

/// Reads the Mitsuba scene `text` of `path`. Overrides whose key starts with `$` are scene
/// parameters (`-D name=value`); the others apply to the translated scene like `--set`.
pub(super) fn read(text: &str, path: &Path, overrides: &[Override]) -> Result<Loaded, SceneError> {
    let (defines, sets): (Vec<&Override>, Vec<&Override>) =
        overrides.iter().partition(|o| o.key.starts_with('$'));
    let defines: Vec<(String, String)> = defines
        .into_iter()
        .map(|o| (o.key[1..].to_string(), o.value.clone()))
        .collect();
    let sets: Vec<Override> = sets.into_iter().cloned().collect();
    let doc = document::load(text, path, &defines).map_err(one_line_error)?;
    let t = translate::translate(&doc).map_err(one_line_error)?;
    let scene = parse_document(t.document, path, &t.origins, &sets).map_err(one_line_error)?;
    let mut notes = t.notes;
    for n in &mut notes {
        n.element = one_line(&n.element);
        n.text = one_line(&n.text);
    }
    Ok(Loaded {
        scene,
        format: Format::Mitsuba,
        notes,
        output_extension: Some(t.output_extension),
    })
}

/// `s` with control characters escaped: messages quote the file's text (attribute values may
/// hold `&#10;`), and an error is one line.
fn one_line(s: &str) -> String {
    if !s.contains(char::is_control) {
        return s.to_string();
    }
    s.chars()
        .map(|c| {
            if c.is_control() {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
}

fn one_line_error(mut e: SceneError) -> SceneError {
    e.key = one_line(&e.key);
    e.reason = one_line(&e.reason);
    e
}
