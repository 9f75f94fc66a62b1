//! Where the keys of a translated scene document came from.
//!
//! A reader other than the TOML one (the Mitsuba XML reader) translates its file into the
//! scene document and hands it to the shared validation of `parse.rs`. The document has no
//! text of its own, so an error found there could only name a key (`medium.0.g`); the reader
//! records, for each key it writes, the file, line:column and element it came from, and the
//! validation names that place instead (with the key, which `--set` uses, in parentheses).

use std::collections::HashMap;
use std::path::PathBuf;

/// One place in a source file: a file, its 1-based line and column, and the element there
/// (e.g. `<float name="g">`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Origin {
    pub file: PathBuf,
    pub line: usize,
    pub col: usize,
    pub element: String,
}

/// The origin of every key of a translated document, found by the longest recorded prefix of
/// a dotted key (`medium.0.g`, else `medium.0`, else the root).
#[derive(Clone, Debug)]
pub(crate) struct Origins {
    root: Origin,
    keys: HashMap<String, Origin>,
}

impl Origins {
    /// Origins whose fallback, for keys nobody recorded, is `root` (the document's root element).
    pub fn new(root: Origin) -> Origins {
        Origins {
            root,
            keys: HashMap::new(),
        }
    }

    /// Records that `key` (and the keys below it, unless recorded themselves) came from `origin`.
    pub fn insert(&mut self, key: impl Into<String>, origin: Origin) {
        self.keys.insert(key.into(), origin);
    }

    /// The origin of `key`: its own, its nearest recorded parent's, or the root's.
    pub fn find(&self, key: &str) -> &Origin {
        let mut k = key;
        loop {
            if let Some(o) = self.keys.get(k) {
                return o;
            }
            match k.rfind('.') {
                Some(i) => k = &k[..i],
                None => return &self.root,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(line: usize, element: &str) -> Origin {
        Origin {
            file: PathBuf::from("s.xml"),
            line,
            col: 1,
            element: element.into(),
        }
    }

    #[test]
    fn the_longest_recorded_prefix_wins() {
        let mut o = Origins::new(at(1, "<scene>"));
        o.insert("medium.0", at(5, "<medium>"));
        o.insert("medium.0.g", at(7, "<float name=\"g\">"));
        assert_eq!(o.find("medium.0.g").line, 7);
        assert_eq!(o.find("medium.0.sigma_a").line, 5);
        assert_eq!(o.find("medium.1.g").line, 1);
        assert_eq!(o.find("").line, 1);
    }
}
