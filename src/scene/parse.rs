//! TOML -> [`Scene`], with every check of the contract. (Being written: see the foundation issue.)

use std::path::Path;

use super::{Scene, SceneError};

/// One `--set KEY=VALUE` override, applied to the document before validation.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Override {
    pub key: String,
    pub value: String,
}

/// Reads and validates the scene at `path`, with `overrides` applied in order.
pub fn load(path: &Path, overrides: &[Override]) -> Result<Scene, SceneError> {
    let text = std::fs::read_to_string(path).map_err(|e| SceneError {
        file: path.to_path_buf(),
        location: None,
        key: String::new(),
        reason: format!("cannot read the scene file: {e}"),
    })?;
    parse_str(&text, path, overrides)
}

/// Validates scene text; `path` names it in errors and anchors relative mesh paths.
pub fn parse_str(_text: &str, path: &Path, _overrides: &[Override]) -> Result<Scene, SceneError> {
    Err(SceneError {
        file: path.to_path_buf(),
        location: None,
        key: String::new(),
        reason: "scene parsing is not implemented yet".into(),
    })
}
