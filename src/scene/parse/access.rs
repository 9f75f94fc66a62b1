//! The helper layer of the scene parser: typed reads of TOML items that carry their dotted key
//! path and byte span, so that every failure becomes one [`SceneError`] with file, line:column,
//! key and reason.

use std::ops::Range;
use std::path::Path;

use toml_edit::{Item, TableLike, Value};

use crate::math::{Rgb, Vec3};
use crate::scene::origins::Origins;
use crate::scene::SceneError;

/// What every error needs: the file, its text (for line:column) and the keys set by `--set`.
pub(super) struct Context<'a> {
    pub file: &'a Path,
    pub text: &'a str,
    /// `(key, value)` of every `--set`, the key's components trimmed.
    pub overridden: Vec<(String, String)>,
    /// For a document translated from another format (no text, no spans): where each key
    /// came from. Errors then name that file, line:column and element.
    pub origins: Option<&'a Origins>,
}

impl Context<'_> {
    /// 1-based line and column of a byte offset (column in characters).
    pub fn line_col(&self, offset: usize) -> Option<(usize, usize)> {
        let before = self.text.get(..offset)?;
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        let col = before[line_start..].chars().count() + 1;
        Some((line, col))
    }

    /// The `--set` key that produced `key` (the key itself or one of its parents), if any.
    fn override_of(&self, key: &str) -> Option<&(String, String)> {
        self.overridden
            .iter()
            .rev()
            .find(|(o, _)| key == o.as_str() || key.starts_with(&format!("{o}.")))
    }

    /// The `--set` that created the key `key` (it or one of its children) when `key` is not
    /// in the file.
    fn created_by(&self, key: &str) -> Option<&(String, String)> {
        self.overridden
            .iter()
            .rev()
            .find(|(o, _)| key == o.as_str() || o.starts_with(&format!("{key}.")))
    }

    /// One error at `key`. A value that came from `--set` has no place in the file: the location
    /// is dropped and the reason says where the value came from.
    pub fn error(
        &self,
        key: &str,
        span: Option<Range<usize>>,
        reason: impl Into<String>,
    ) -> SceneError {
        let mut reason = reason.into();
        let location = match self.override_of(key) {
            Some((o, value)) => {
                reason.push_str(&format!(" (from `--set {o}={value}`)"));
                None
            }
            None => {
                if let Some(origins) = self.origins {
                    // The key is ours, not the user's: name their element, and the key in
                    // passing (it is what `--set` would change).
                    let origin = origins.find(key);
                    if !key.is_empty() {
                        reason.push_str(&format!(" (beamrad's `{key}`)"));
                    }
                    return SceneError {
                        file: origin.file.clone(),
                        location: Some((origin.line, origin.col)),
                        key: origin.element.clone(),
                        reason,
                    };
                }
                span.and_then(|s| self.line_col(s.start))
            }
        };
        SceneError {
            file: self.file.to_path_buf(),
            location,
            key: key.to_string(),
            reason,
        }
    }
}

pub(super) type Result<T> = std::result::Result<T, SceneError>;

/// "a string", "an integer", ... for messages.
fn item_type(item: &Item) -> &'static str {
    match item {
        Item::None => "nothing",
        Item::Value(v) => value_type(v),
        Item::Table(_) => "a table",
        Item::ArrayOfTables(_) => "an array of tables",
    }
}

fn value_type(value: &Value) -> &'static str {
    match value {
        Value::String(_) => "a string",
        Value::Integer(_) => "an integer",
        Value::Float(_) => "a float",
        Value::Boolean(_) => "a boolean",
        Value::Datetime(_) => "a date-time",
        Value::Array(_) => "an array",
        Value::InlineTable(_) => "an inline table",
    }
}

/// Levenshtein distance, for "did you mean" hints.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diagonal = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let above = row[j + 1];
            row[j + 1] = (diagonal + usize::from(ca != cb))
                .min(row[j] + 1)
                .min(above + 1);
            diagonal = above;
        }
    }
    row[b.len()]
}

/// `"; did you mean `x`?"` when one of `known` is close to `word`, else `""`.
pub(super) fn suggestion<'k>(word: &str, known: impl IntoIterator<Item = &'k str>) -> String {
    let best = known
        .into_iter()
        .map(|k| (edit_distance(word, k), k))
        .min_by_key(|&(d, _)| d);
    match best {
        Some((d, k)) if d <= 2 || d * 3 <= word.chars().count() => {
            format!("; did you mean `{k}`?")
        }
        _ => String::new(),
    }
}

fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

/// A table (`[render]`, `[[shape]]` element or inline table) with its dotted path.
pub(super) struct Tbl<'a> {
    pub cx: &'a Context<'a>,
    /// Dotted path, `""` for the root.
    pub path: String,
    pub table: &'a dyn TableLike,
    pub span: Option<Range<usize>>,
}

impl<'a> Tbl<'a> {
    fn span(&self) -> Option<Range<usize>> {
        self.span.clone()
    }

    /// Refuses every key not in `known` (a typo is never ignored).
    pub fn check_keys(&self, known: &[&str]) -> Result<()> {
        for (key, _) in self.table.iter() {
            if known.contains(&key) {
                continue;
            }
            let span = self.table.key(key).and_then(|k| k.span());
            let place = if self.path.is_empty() {
                "at the top level".to_string()
            } else {
                format!("in `{}`", self.path)
            };
            let hint = suggestion(key, known.iter().copied());
            let path = join(&self.path, key);
            let mut reason = format!(
                "unknown key `{key}` {place}{hint} (known keys: {})",
                known.join(", ")
            );
            // A key that `--set` created on its way to a deeper key, e.g. `rendr` of
            // `--set rendr.width=3`: say so (`error` only knows about the key itself).
            if span.is_none() {
                if let Some((o, value)) = self.cx.created_by(&path) {
                    if o != &path {
                        reason.push_str(&format!(" (from `--set {o}={value}`)"));
                    }
                }
            }
            return Err(self.cx.error(&path, span, reason));
        }
        Ok(())
    }

    /// The field `key`, if present.
    pub fn get(&self, key: &str) -> Option<Field<'a>> {
        let item = self.table.get(key)?;
        if item.is_none() {
            return None;
        }
        Some(Field {
            cx: self.cx,
            path: join(&self.path, key),
            item,
        })
    }

    /// The field `key`, which must be present.
    pub fn req(&self, key: &str) -> Result<Field<'a>> {
        self.get(key).ok_or_else(|| {
            let place = if self.path.is_empty() {
                String::new()
            } else {
                format!(" in `{}`", self.path)
            };
            self.cx.error(
                &join(&self.path, key),
                self.span(),
                format!("missing required key `{key}`{place}"),
            )
        })
    }

    /// An error about the table as a whole, or about `key` in it located at the table.
    pub fn error(&self, key: &str, reason: impl Into<String>) -> SceneError {
        let path = if key.is_empty() {
            self.path.to_string()
        } else {
            join(&self.path, key)
        };
        let span = self.get(key).and_then(|f| f.span()).or(self.span());
        self.cx.error(&path, span, reason)
    }

    /// `key` read by `read`, or `default` when absent.
    pub fn opt<T>(
        &self,
        key: &str,
        default: T,
        read: impl FnOnce(&Field<'a>) -> Result<T>,
    ) -> Result<T> {
        match self.get(key) {
            Some(field) => read(&field),
            None => Ok(default),
        }
    }
}

/// One item with its dotted key path.
pub(super) struct Field<'a> {
    pub cx: &'a Context<'a>,
    pub path: String,
    pub item: &'a Item,
}

impl<'a> Field<'a> {
    pub fn span(&self) -> Option<Range<usize>> {
        self.item.span()
    }

    /// An error about this field.
    pub fn error(&self, reason: impl Into<String>) -> SceneError {
        self.cx.error(&self.path, self.span(), reason)
    }

    fn expected(&self, what: &str) -> SceneError {
        self.error(format!("expected {what}, found {}", item_type(self.item)))
    }

    /// A table or inline table; its keys are not checked here.
    pub fn table(&self) -> Result<Tbl<'a>> {
        let table = self
            .item
            .as_table_like()
            .ok_or_else(|| self.expected("a table"))?;
        Ok(Tbl {
            cx: self.cx,
            path: self.path.clone(),
            table,
            span: self.span(),
        })
    }

    /// An array of tables (`[[name]]` or `name = [{...}, ...]`), each with its index path.
    pub fn tables(&self) -> Result<Vec<Tbl<'a>>> {
        let element = |i: usize, table: &'a dyn TableLike, span| Tbl {
            cx: self.cx,
            path: format!("{}.{i}", self.path),
            table,
            span,
        };
        match self.item {
            Item::ArrayOfTables(array) => Ok(array
                .iter()
                .enumerate()
                .map(|(i, t)| element(i, t, t.span()))
                .collect()),
            Item::Value(Value::Array(array)) => array
                .iter()
                .enumerate()
                .map(|(i, v)| match v {
                    Value::InlineTable(t) => Ok(element(i, t, v.span())),
                    _ => Err(self.cx.error(
                        &format!("{}.{i}", self.path),
                        v.span(),
                        format!("expected a table, found {}", value_type(v)),
                    )),
                })
                .collect(),
            _ => Err(self.expected(&format!(
                "an array of tables `[[{}]]`",
                self.path.rsplit('.').next().unwrap_or_default()
            ))),
        }
    }

    fn value(&self, what: &str) -> Result<&'a Value> {
        self.item.as_value().ok_or_else(|| self.expected(what))
    }

    /// `true` or `false`.
    pub fn boolean(&self) -> Result<bool> {
        let value = self.value("a boolean")?;
        value.as_bool().ok_or_else(|| self.expected("a boolean"))
    }

    pub fn str(&self) -> Result<&'a str> {
        let value = self.value("a string")?;
        value.as_str().ok_or_else(|| self.expected("a string"))
    }

    /// A non-empty string naming something.
    pub fn name(&self) -> Result<&'a str> {
        let name = self.str()?;
        if name.trim().is_empty() {
            return Err(self.error("must not be empty"));
        }
        Ok(name)
    }

    /// One of the `options`, by name.
    pub fn choice<T: Copy>(&self, what: &str, options: &[(&str, T)]) -> Result<T> {
        let word = self.str()?;
        if let Some(&(_, value)) = options.iter().find(|(name, _)| *name == word) {
            return Ok(value);
        }
        let names: Vec<String> = options.iter().map(|(n, _)| format!("\"{n}\"")).collect();
        let hint = suggestion(word, options.iter().map(|(n, _)| *n));
        Err(self.error(format!(
            "unknown {what} \"{word}\"{hint} (expected {})",
            names.join(" | ")
        )))
    }

    /// An array of arrays of `N` finite numbers each (`what` names one element), with
    /// errors naming the element's index.
    fn rows<const N: usize, T>(
        &self,
        what: &str,
        read: impl Fn(&Value) -> std::result::Result<T, String>,
    ) -> Result<Vec<[T; N]>>
    where
        T: Copy + Default,
    {
        let array = self
            .value("an array")?
            .as_array()
            .ok_or_else(|| self.expected("an array"))?;
        let mut out = Vec::with_capacity(array.len().min(1 << 20));
        for (i, row) in array.iter().enumerate() {
            let bad = |reason: String| {
                self.cx
                    .error(&self.path, row.span(), format!("element {i}: {reason}"))
            };
            let items = row
                .as_array()
                .filter(|a| a.len() == N)
                .ok_or_else(|| bad(format!("expected {what}")))?;
            let mut v = [T::default(); N];
            for (slot, x) in v.iter_mut().zip(items.iter()) {
                *slot = read(x).map_err(&bad)?;
            }
            out.push(v);
        }
        Ok(out)
    }

    /// `[[x, y, z], ...]`, finite (an inline mesh's `positions`).
    pub fn vec3_list(&self) -> Result<Vec<Vec3>> {
        let rows = self.rows::<3, f32>("an array of 3 numbers [x, y, z]", number)?;
        Ok(rows.into_iter().map(Vec3::from_array).collect())
    }

    /// `[[i, j, k], ...]` of integers in `0..2^32` (an inline mesh's `triangles`).
    pub fn index_triples(&self) -> Result<Vec<[u32; 3]>> {
        self.rows::<3, u32>("an array of 3 vertex indices [i, j, k]", |v| match v {
            Value::Integer(i) => u32::try_from(*i.value())
                .map_err(|_| format!("vertex index {} is out of range", i.value())),
            other => Err(format!("expected an integer, found {}", value_type(other))),
        })
    }

    /// `[[a, b, c, d], ...]`: four rows of four finite numbers in full precision.
    pub fn matrix4(&self) -> Result<[[f64; 4]; 4]> {
        let rows = self.rows::<4, f64>("an array of 4 numbers (a matrix row)", number_f64)?;
        <[[f64; 4]; 4]>::try_from(rows).map_err(|rows| {
            self.error(format!(
                "expected 4 rows of 4 numbers, found {} rows",
                rows.len()
            ))
        })
    }

    /// A finite number (TOML integer or float) as f32.
    pub fn f32(&self) -> Result<f32> {
        let value = self.value("a number")?;
        number(value).map_err(|reason| self.error(reason))
    }

    /// A number accepted by `ok`, which `rule` describes ("must be > 0").
    pub fn f32_where(&self, ok: impl Fn(f32) -> bool, rule: &str) -> Result<f32> {
        let x = self.f32()?;
        if ok(x) {
            Ok(x)
        } else {
            Err(self.error(format!("{rule}, found {x}")))
        }
    }

    /// Exactly `N` finite numbers.
    pub fn numbers<const N: usize>(&self, what: &str) -> Result<[f32; N]> {
        let array = self
            .value(what)?
            .as_array()
            .ok_or_else(|| self.expected(what))?;
        if array.len() != N {
            return Err(self.error(format!(
                "expected {what}, found an array of {} element{}",
                array.len(),
                if array.len() == 1 { "" } else { "s" }
            )));
        }
        let mut out = [0.0; N];
        for (i, (slot, v)) in out.iter_mut().zip(array.iter()).enumerate() {
            *slot = number(v).map_err(|reason| {
                self.cx
                    .error(&self.path, v.span(), format!("element {i}: {reason}"))
            })?;
        }
        Ok(out)
    }

    /// `[x, y, z]`, finite.
    pub fn vec3(&self) -> Result<Vec3> {
        self.numbers::<3>("an array of 3 numbers [x, y, z]")
            .map(Vec3::from_array)
    }

    /// `[r, g, b]`, finite and non-negative.
    pub fn colour(&self) -> Result<Rgb> {
        let c = Vec3::from_array(self.numbers::<3>("an array of 3 numbers [r, g, b]")?);
        if c.min_element() < 0.0 {
            return Err(self.error(format!(
                "must not be negative, found [{}, {}, {}]",
                c.x, c.y, c.z
            )));
        }
        Ok(c)
    }

    /// A TOML integer (floats are refused).
    fn int(&self) -> Result<i64> {
        let value = self.value("an integer")?;
        match value {
            Value::Integer(i) => Ok(*i.value()),
            Value::Float(f) => Err(self.error(format!(
                "expected an integer, found the float {:?}",
                f.value()
            ))),
            _ => Err(self.expected("an integer")),
        }
    }

    /// An integer in `lo..=hi`.
    pub fn int_in(&self, lo: i64, hi: i64) -> Result<i64> {
        let i = self.int()?;
        if i < lo || i > hi {
            return Err(self.error(format!("must be in {lo}..={hi}, found {i}")));
        }
        Ok(i)
    }

    pub fn u32_in(&self, lo: u32, hi: u32) -> Result<u32> {
        let i = self.int_in(i64::from(lo), i64::from(hi))?;
        u32::try_from(i).map_err(|_| self.error("out of range"))
    }

    pub fn usize_in(&self, lo: usize, hi: usize) -> Result<usize> {
        let to_i64 = |x: usize| i64::try_from(x).unwrap_or(i64::MAX);
        let i = self.int_in(to_i64(lo), to_i64(hi))?;
        usize::try_from(i).map_err(|_| self.error("out of range"))
    }

    /// A non-negative integer (TOML integers are i64, so up to 2^63 - 1).
    pub fn u64(&self) -> Result<u64> {
        let i = self.int()?;
        u64::try_from(i).map_err(|_| self.error(format!("must not be negative, found {i}")))
    }
}

/// A TOML number as a finite f64.
fn number_f64(value: &Value) -> std::result::Result<f64, String> {
    let x = match value {
        Value::Integer(i) => *i.value() as f64,
        Value::Float(f) => *f.value(),
        other => return Err(format!("expected a number, found {}", value_type(other))),
    };
    if !x.is_finite() {
        return Err(format!("must be a finite number, found {x}"));
    }
    Ok(x)
}

/// A TOML number as a finite f32.
fn number(value: &Value) -> std::result::Result<f32, String> {
    let x = number_f64(value)?;
    let y = x as f32;
    if !y.is_finite() {
        return Err(format!("{x} is too large for a 32-bit float"));
    }
    Ok(y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edit_distance_and_suggestions() {
        assert_eq!(edit_distance("widht", "width"), 2);
        assert_eq!(edit_distance("", "abc"), 3);
        assert_eq!(
            suggestion("widht", ["height", "width", "spp"]),
            "; did you mean `width`?"
        );
        assert_eq!(suggestion("zzzzzz", ["height", "width"]), "");
    }

    #[test]
    fn line_col_counts_from_one() {
        let cx = Context {
            file: Path::new("x.toml"),
            text: "a = 1\nbé = 2\n",
            overridden: Vec::new(),
            origins: None,
        };
        assert_eq!(cx.line_col(0), Some((1, 1)));
        assert_eq!(cx.line_col(6), Some((2, 1)));
        assert_eq!(cx.line_col(9), Some((2, 3)));
    }
}
