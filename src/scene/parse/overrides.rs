//! `--set KEY=VALUE`: edits of the parsed document before validation.
//!
//! `KEY` is a dotted path; a numeric component indexes an array of tables (`medium.0.g`) or an
//! array (`camera.from.1`). `VALUE` is parsed as a TOML value (`200000`, `0.8`, `"embree"`,
//! `[1, 2, 3]`, `true`, `{ min = [0, 0, 0], max = [1, 1, 1] }`); text that is not a TOML value
//! is taken as a bare string, so `--set integrator.backend=embree` works. A missing last key,
//! or missing tables on the way, are created (validation then refuses unknown keys); an index
//! beyond an array, or a path through a value that is not a table, is an error.

use toml_edit::{InlineTable, Item, TableLike, Value};

use super::Override;

/// Applies one override to the document root. The error is a reason; the caller names the key.
pub(super) fn apply(root: &mut Item, o: &Override) -> Result<(), String> {
    let parts: Vec<&str> = o.key.split('.').map(str::trim).collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err("`--set` needs a dotted key such as `medium.0.g`".into());
    }
    set_item(root, &parts, 0, override_value(&o.value))
}

/// The VALUE of `--set KEY=VALUE`: a TOML value, or else the text as a string.
fn override_value(text: &str) -> Value {
    text.trim()
        .parse::<Value>()
        .unwrap_or_else(|_| Value::from(text))
}

/// Sets `parts[i..]` below `item` (which is reached by `parts[..i]`).
fn set_item(item: &mut Item, parts: &[&str], i: usize, value: Value) -> Result<(), String> {
    let here = parts[..i].join(".");
    match item {
        Item::ArrayOfTables(array) => {
            let n = array.len();
            let table = index(parts[i], n, &here).and_then(|k| {
                array
                    .get_mut(k)
                    .ok_or_else(|| out_of_range(parts[i], n, &here))
            })?;
            if i + 1 == parts.len() {
                return Err(format!(
                    "`{}` is a whole table: set one of its keys instead",
                    parts.join(".")
                ));
            }
            set_in_table(table, parts, i + 1, value)
        }
        Item::Value(v) => set_value(v, parts, i, value),
        Item::Table(table) => set_in_table(table, parts, i, value),
        Item::None => Err(format!("`{here}` is empty")),
    }
}

fn set_value(target: &mut Value, parts: &[&str], i: usize, value: Value) -> Result<(), String> {
    let here = parts[..i].join(".");
    match target {
        Value::Array(array) => {
            let n = array.len();
            let k = index(parts[i], n, &here)?;
            let element = array
                .get_mut(k)
                .ok_or_else(|| out_of_range(parts[i], n, &here))?;
            if i + 1 == parts.len() {
                *element = value;
                Ok(())
            } else {
                set_value(element, parts, i + 1, value)
            }
        }
        Value::InlineTable(table) => set_in_table(table, parts, i, value),
        other => Err(format!(
            "`{here}` is {}, not a table: cannot set `{}`",
            match other {
                Value::String(_) => "a string",
                Value::Integer(_) => "an integer",
                Value::Float(_) => "a float",
                Value::Boolean(_) => "a boolean",
                _ => "a date-time",
            },
            parts.join(".")
        )),
    }
}

fn set_in_table(
    table: &mut dyn TableLike,
    parts: &[&str],
    i: usize,
    value: Value,
) -> Result<(), String> {
    let key = parts[i];
    if i + 1 == parts.len() {
        // Only ever insert `Item::Value`s: inline tables cannot hold anything else.
        table.insert(key, Item::Value(value));
        return Ok(());
    }
    let child = table
        .entry(key)
        .or_insert(Item::Value(Value::InlineTable(InlineTable::new())));
    set_item(child, parts, i + 1, value)
}

fn index(part: &str, n: usize, here: &str) -> Result<usize, String> {
    part.parse::<usize>()
        .map_err(|_| format!("`{here}` is an array: `{part}` must be an index (0..{n})"))
}

fn out_of_range(part: &str, n: usize, here: &str) -> String {
    format!(
        "index {part} is out of range: `{here}` has {n} element{}",
        if n == 1 { "" } else { "s" }
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use toml_edit::ImDocument;

    fn set(text: &str, key: &str, value: &str) -> Result<Item, String> {
        let mut root = ImDocument::parse(text.to_string())
            .map_err(|e| e.to_string())?
            .into_item();
        apply(
            &mut root,
            &Override {
                key: key.into(),
                value: value.into(),
            },
        )?;
        Ok(root)
    }

    #[test]
    fn values_are_toml_or_bare_strings() {
        let root = set("[integrator]\nk = 5\n", "integrator.k", "7").unwrap();
        assert_eq!(root["integrator"]["k"].as_integer(), Some(7));
        let root = set("[integrator]\n", "integrator.backend", "embree").unwrap();
        assert_eq!(root["integrator"]["backend"].as_str(), Some("embree"));
        let root = set("[integrator]\n", "integrator.backend", "\"bbh\"").unwrap();
        assert_eq!(root["integrator"]["backend"].as_str(), Some("bbh"));
        let root = set("", "camera.from", "[1, 2, 3]").unwrap();
        assert_eq!(root["camera"]["from"].as_array().map(|a| a.len()), Some(3));
    }

    #[test]
    fn numeric_components_index_arrays() {
        let text = "[[medium]]\ng = 0.1\n[[medium]]\ng = 0.2\nbounds = { min = [0, 0, 0] }\n";
        let root = set(text, "medium.1.g", "0.8").unwrap();
        assert_eq!(root["medium"][1]["g"].as_float(), Some(0.8));
        assert_eq!(root["medium"][0]["g"].as_float(), Some(0.1));
        let root = set(text, "medium.1.bounds.min.2", "5").unwrap();
        assert_eq!(root["medium"][1]["bounds"]["min"][2].as_integer(), Some(5));
    }

    #[test]
    fn bad_paths_are_errors() {
        let text = "[[medium]]\ng = 0.1\n[render]\nwidth = 3\n";
        let err = set(text, "medium.2.g", "0.8").unwrap_err();
        assert!(err.contains("out of range"), "{err}");
        let err = set(text, "medium.x.g", "0.8").unwrap_err();
        assert!(err.contains("must be an index"), "{err}");
        let err = set(text, "render.width.x", "1").unwrap_err();
        assert!(err.contains("not a table"), "{err}");
        let err = set(text, "render..width", "1").unwrap_err();
        assert!(err.contains("dotted key"), "{err}");
        let err = set(text, "medium.0", "1").unwrap_err();
        assert!(err.contains("whole table"), "{err}");
    }
}
