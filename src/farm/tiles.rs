//! Tiles of one render: the horizontal bands `render --tile I/N` splits an image into, the
//! window and render id every tile file carries, and `assemble`, which puts tiles back into the
//! full image bit for bit.
//!
//! A tile is an image of the pixels `[x0, x1) x [y0, y1)` of a `full_width` x `full_height`
//! render, holding exactly the full render's values there (the renderer's per-pixel sample
//! streams make that so; see `render.rs`). An OpenEXR tile says where it belongs in its header:
//! the data window is the crop, the display window the full frame (origin 0, 0), and the string
//! attributes `beamrad:render_id` and `beamrad:version` say which render it is of. The other
//! formats (PFM, HDR, PNG, JPEG) hold no windows, so a crop of one gets a sidecar
//! `OUT.tile.json` beside it: `{"format": "beamrad-tile", "version": 1, "x0", "y0", "x1", "y1",
//! "full_width", "full_height", "render_id"}`. A full render in those formats has none.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::atomic_file::write_atomically;
use crate::fingerprint;
use crate::image::{Crop, Image, ImageError, ImageFormat, ImageHeader};
use crate::scene::Scene;

/// The EXR attribute holding [`fingerprint::render_id`].
pub const RENDER_ID_ATTRIBUTE: &str = "beamrad:render_id";
/// The EXR attribute holding the version of beamrad that wrote the file.
pub const VERSION_ATTRIBUTE: &str = "beamrad:version";
/// What a sidecar's name adds to its image's name.
pub const SIDECAR_SUFFIX: &str = ".tile.json";
/// The sidecar's `format` field.
const SIDECAR_FORMAT: &str = "beamrad-tile";
/// The sidecar's `version` field: the layout of the file, not beamrad's version.
const SIDECAR_VERSION: u32 = 1;

/// A failure splitting a render into tiles, writing a tile or assembling tiles.
#[derive(Debug, Error)]
pub enum TileError {
    /// A band that is malformed or does not fit the image.
    #[error("{0}")]
    Band(String),
    /// Reading or writing an image.
    #[error(transparent)]
    Image(#[from] ImageError),
    /// The file does not say which window of which render it holds.
    #[error("{}: no tile window: {reason}", path.display())]
    NoWindow {
        /// The tile.
        path: PathBuf,
        /// What is missing.
        reason: String,
    },
    /// The sidecar or the EXR header is unreadable or contradicts the image.
    #[error("{}: {reason}", path.display())]
    BadWindow {
        /// The file (the sidecar, or the EXR).
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Two tiles of different renders.
    #[error(
        "{} and {} are tiles of different renders (render id {first_id} and {other_id}): the \
         scene, a setting, the samples or the seed differ, or the beamrad version",
        first.display(),
        other.display()
    )]
    DifferentRenders {
        /// The first tile given.
        first: PathBuf,
        /// The tile that differs from it.
        other: PathBuf,
        /// The first tile's render id.
        first_id: String,
        /// The other tile's render id.
        other_id: String,
    },
    /// Two tiles of full images of different sizes.
    #[error(
        "{} is a tile of a {}x{} image but {} of a {}x{} one",
        first.display(),
        first_size.0,
        first_size.1,
        other.display(),
        other_size.0,
        other_size.1
    )]
    DifferentSizes {
        /// The first tile given.
        first: PathBuf,
        /// The first tile's full image size.
        first_size: (u32, u32),
        /// The tile that differs from it.
        other: PathBuf,
        /// Its full image size.
        other_size: (u32, u32),
    },
    /// One file given twice.
    #[error("{} is given twice", path.display())]
    Duplicate {
        /// The tile.
        path: PathBuf,
    },
    /// Two tiles sharing pixels.
    #[error(
        "{} (window {a_window}) and {} (window {b_window}) overlap in the window {overlap} \
         (X0,Y0,X1,Y1)",
        a.display(),
        b.display()
    )]
    Overlap {
        /// One tile.
        a: PathBuf,
        /// Its window.
        a_window: Crop,
        /// Another tile.
        b: PathBuf,
        /// Its window.
        b_window: Crop,
        /// The pixels both hold.
        overlap: Crop,
    },
    /// Pixels no tile holds.
    #[error("{}", gap_message(*.full, *.first, *.missing))]
    Gap {
        /// The full image's size.
        full: (u32, u32),
        /// Where the first pixel no tile holds is.
        first: FirstGap,
        /// How many pixels no tile holds.
        missing: u64,
    },
    /// `assemble` was given no tiles.
    #[error("no tiles given")]
    NoTiles,
    /// Writing or removing a sidecar.
    #[error("{}: {operation}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What was being done.
        operation: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

/// The first pixel, in row-major order, that no tile holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FirstGap {
    /// Its column.
    pub x: u32,
    /// Its row.
    pub y: u32,
    /// When no tile holds any pixel of the row, the end (exclusive) of the run of such rows.
    pub rows_end: Option<u32>,
}

fn gap_message(full: (u32, u32), first: FirstGap, missing: u64) -> String {
    let (w, h) = full;
    let total = u64::from(w) * u64::from(h);
    let y = first.y;
    let what = match first.rows_end {
        Some(end) if end == y + 1 => format!("row {y} of the {w}x{h} image is"),
        Some(end) => format!("rows {y} to {} of the {w}x{h} image are", end - 1),
        None => format!("pixel ({}, {y}) of the {w}x{h} image is", first.x),
    };
    format!("{what} in no tile ({missing} of {total} pixels missing); is a tile missing?")
}

/// The `index`-th of `count` horizontal bands of an image (`render --tile I/N`, 0-based).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Band {
    pub index: u32,
    pub count: u32,
}

impl FromStr for Band {
    type Err = TileError;

    /// `I/N`, e.g. `0/4`.
    fn from_str(s: &str) -> Result<Band, TileError> {
        let malformed = || {
            TileError::Band(
                "expected I/N: the 0-based index I of one of N horizontal bands, e.g. 0/4".into(),
            )
        };
        let (i, n) = s.split_once('/').ok_or_else(malformed)?;
        let index: u32 = i.trim().parse().map_err(|_| malformed())?;
        let count: u32 = n.trim().parse().map_err(|_| malformed())?;
        if count == 0 {
            return Err(TileError::Band(
                "the number of bands N must be at least 1".into(),
            ));
        }
        if index >= count {
            return Err(TileError::Band(format!(
                "the band index {index} is not below the number of bands {count} (bands are \
                 numbered 0 to {})",
                count - 1
            )));
        }
        Ok(Band { index, count })
    }
}

impl Band {
    /// The band's window of a `width` x `height` image: every column, and the rows
    /// `[floor(i H / N), floor((i + 1) H / N))`. The bands cover every row once and their
    /// heights differ by at most one; none is empty while `N <= H`.
    pub fn crop(self, width: u32, height: u32) -> Result<Crop, TileError> {
        if self.count > height {
            return Err(TileError::Band(format!(
                "{} bands do not fit in the {height} rows of the {width}x{height} image (at most \
                 {height})",
                self.count
            )));
        }
        // In u64: i * H overflows u32 for large images split many ways.
        let row = |i: u32| (u64::from(i) * u64::from(height) / u64::from(self.count)) as u32;
        Ok(Crop {
            x0: 0,
            y0: row(self.index),
            x1: width,
            y1: row(self.index + 1),
        })
    }
}

/// Where a tile's pixels belong and which render they are of.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TileInfo {
    /// The tile's pixels in the full image.
    pub window: Crop,
    /// The full image's width.
    pub full_width: u32,
    /// The full image's height.
    pub full_height: u32,
    /// [`fingerprint::render_id`] of the render.
    pub render_id: String,
}

impl TileInfo {
    /// The pixels `window` of the render of `scene`.
    pub fn of_render(scene: &Scene, window: Crop) -> TileInfo {
        TileInfo {
            window,
            full_width: scene.render.width,
            full_height: scene.render.height,
            render_id: fingerprint::render_id(scene),
        }
    }

    fn is_full(&self) -> bool {
        self.window == Crop::full(self.full_width, self.full_height)
    }

    fn header(&self) -> ImageHeader {
        let mut h = ImageHeader::of_window(self.window, self.full_width, self.full_height);
        h.attributes = vec![
            (RENDER_ID_ATTRIBUTE.into(), self.render_id.clone()),
            (VERSION_ATTRIBUTE.into(), env!("CARGO_PKG_VERSION").into()),
        ];
        h
    }
}

/// The sidecar file's fields, in the order written.
#[derive(Serialize, Deserialize)]
struct Sidecar {
    format: String,
    version: u32,
    x0: u32,
    y0: u32,
    x1: u32,
    y1: u32,
    full_width: u32,
    full_height: u32,
    render_id: String,
}

/// The sidecar of the image `path`: `path` with [`SIDECAR_SUFFIX`] appended to its name.
pub fn sidecar_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(SIDECAR_SUFFIX);
    path.with_file_name(name)
}

/// Writes `image`, the pixels `info.window` of a render, to `path` (format by extension,
/// atomically) with its window and render id: in the header of an EXR, in a sidecar beside any
/// other format unless it is the full image.
///
/// A sidecar left from an earlier render to the same name is removed before the image is
/// written and the new one written after it, so a failure in between leaves an image without
/// a window (which `assemble` refuses) rather than one with a window that is not its own.
pub fn write_tile(image: &Image, path: &Path, info: &TileInfo) -> Result<(), TileError> {
    let header = info.header();
    if ImageFormat::from_path(path)?.holds_header() {
        return Ok(image.write_with_header(path, &header)?);
    }
    let sidecar = sidecar_path(path);
    match std::fs::remove_file(&sidecar) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            return Err(TileError::Io {
                path: sidecar,
                operation: "removing the earlier sidecar",
                source: e,
            })
        }
        _ => {}
    }
    image.write_with_header(path, &header)?;
    if info.is_full() {
        return Ok(());
    }
    let w = info.window;
    let fields = Sidecar {
        format: SIDECAR_FORMAT.into(),
        version: SIDECAR_VERSION,
        x0: w.x0,
        y0: w.y0,
        x1: w.x1,
        y1: w.y1,
        full_width: info.full_width,
        full_height: info.full_height,
        render_id: info.render_id.clone(),
    };
    // Serialising plain integers and a string cannot fail.
    let mut text = serde_json::to_string_pretty(&fields).unwrap_or_default();
    text.push('\n');
    write_atomically(&sidecar, text.as_bytes()).map_err(|source| TileError::Io {
        path: sidecar,
        operation: "writing the sidecar",
        source,
    })
}

/// Reads the window and render id of the tile `path`: from its header (EXR) or its sidecar,
/// without its pixels.
pub fn read_tile_info(path: &Path) -> Result<TileInfo, TileError> {
    let format = ImageFormat::from_path(path)?;
    let header = ImageHeader::read(path, &[RENDER_ID_ATTRIBUTE])?;
    if format.holds_header() {
        let render_id = header
            .attribute(RENDER_ID_ATTRIBUTE)
            .ok_or_else(|| TileError::NoWindow {
                path: path.to_path_buf(),
                reason: format!(
                    "it has no {RENDER_ID_ATTRIBUTE} attribute, so it was not written by \
                     beamrad render or assemble"
                ),
            })?
            .to_string();
        let window = header.crop().ok_or_else(|| TileError::BadWindow {
            path: path.to_path_buf(),
            reason: format!(
                "its data window ({}, {}) {}x{} is not inside its display window ({}, {}) {}x{} \
                 at the origin",
                header.x,
                header.y,
                header.width,
                header.height,
                header.full_x,
                header.full_y,
                header.full_width,
                header.full_height
            ),
        })?;
        return Ok(TileInfo {
            window,
            full_width: header.full_width,
            full_height: header.full_height,
            render_id,
        });
    }
    let sidecar = sidecar_path(path);
    let text = match std::fs::read_to_string(&sidecar) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(TileError::NoWindow {
                path: path.to_path_buf(),
                reason: format!(
                    "{} does not exist (a {} file holds no window: beamrad render writes a \
                     sidecar beside each crop or tile it renders)",
                    sidecar.display(),
                    path.extension()
                        .map(|e| e.to_string_lossy().to_uppercase())
                        .unwrap_or_default()
                ),
            })
        }
        Err(source) => {
            return Err(TileError::Io {
                path: sidecar,
                operation: "reading the sidecar",
                source,
            })
        }
    };
    let bad = |reason: String| TileError::BadWindow {
        path: sidecar.clone(),
        reason,
    };
    let s: Sidecar =
        serde_json::from_str(&text).map_err(|e| bad(format!("not a beamrad tile sidecar: {e}")))?;
    if s.format != SIDECAR_FORMAT || s.version != SIDECAR_VERSION {
        return Err(bad(format!(
            "format \"{}\" version {}, expected \"{SIDECAR_FORMAT}\" version {SIDECAR_VERSION}",
            s.format, s.version
        )));
    }
    let window = Crop {
        x0: s.x0,
        y0: s.y0,
        x1: s.x1,
        y1: s.y1,
    };
    if !window.fits(s.full_width, s.full_height) {
        return Err(bad(format!(
            "the window {window} (X0,Y0,X1,Y1) is empty or not inside the {}x{} image",
            s.full_width, s.full_height
        )));
    }
    if (window.width(), window.height()) != (header.width, header.height) {
        return Err(bad(format!(
            "it describes a {}x{} window but {} is {}x{}; is the sidecar left from another \
             render?",
            window.width(),
            window.height(),
            path.display(),
            header.width,
            header.height
        )));
    }
    Ok(TileInfo {
        window,
        full_width: s.full_width,
        full_height: s.full_height,
        render_id: s.render_id,
    })
}

/// The pixels both windows hold, if any.
fn intersection(a: Crop, b: Crop) -> Option<Crop> {
    let c = Crop {
        x0: a.x0.max(b.x0),
        y0: a.y0.max(b.y0),
        x1: a.x1.min(b.x1),
        y1: a.y1.min(b.y1),
    };
    (c.x0 < c.x1 && c.y0 < c.y1).then_some(c)
}

/// The first pixel in row-major order that none of `windows` (which do not overlap) holds.
fn first_gap(windows: &[Crop], width: u32, height: u32) -> Option<FirstGap> {
    let row_spans = |y: u32| {
        let mut spans: Vec<(u32, u32)> = windows
            .iter()
            .filter(|w| (w.y0..w.y1).contains(&y))
            .map(|w| (w.x0, w.x1))
            .collect();
        spans.sort_unstable();
        spans
    };
    for y in 0..height {
        let spans = row_spans(y);
        let mut x = 0;
        for (x0, x1) in &spans {
            if *x0 > x {
                break;
            }
            x = x.max(*x1);
        }
        if x < width {
            if !spans.is_empty() {
                return Some(FirstGap {
                    x,
                    y,
                    rows_end: None,
                });
            }
            let end = (y + 1..height)
                .find(|&r| !row_spans(r).is_empty())
                .unwrap_or(height);
            return Some(FirstGap {
                x: 0,
                y,
                rows_end: Some(end),
            });
        }
    }
    None
}

/// Reads the tiles `paths` of one render and puts them together into the full image, bit for
/// bit as the tiles hold it; returns it with its [`TileInfo`] (the full window).
///
/// Every tile's window is read first, and refused before any pixel is: a tile without one,
/// tiles of different renders or image sizes, a file given twice, overlapping tiles, and
/// pixels no tile holds, each error naming the files and the pixels.
pub fn assemble(paths: &[PathBuf]) -> Result<(Image, TileInfo), TileError> {
    let first_path = paths.first().ok_or(TileError::NoTiles)?;
    let infos = paths
        .iter()
        .map(|p| read_tile_info(p))
        .collect::<Result<Vec<_>, _>>()?;
    let first = &infos[0];
    for (p, info) in paths.iter().zip(&infos).skip(1) {
        if info.render_id != first.render_id {
            return Err(TileError::DifferentRenders {
                first: first_path.clone(),
                other: p.clone(),
                first_id: first.render_id.clone(),
                other_id: info.render_id.clone(),
            });
        }
        let (fs, os) = (
            (first.full_width, first.full_height),
            (info.full_width, info.full_height),
        );
        if fs != os {
            return Err(TileError::DifferentSizes {
                first: first_path.clone(),
                first_size: fs,
                other: p.clone(),
                other_size: os,
            });
        }
    }
    // Pairwise: a farm's few thousand tiles at most, and only their windows.
    for (i, (a, ai)) in paths.iter().zip(&infos).enumerate() {
        for (b, bi) in paths.iter().zip(&infos).skip(i + 1) {
            if a == b {
                return Err(TileError::Duplicate { path: a.clone() });
            }
            if let Some(overlap) = intersection(ai.window, bi.window) {
                return Err(TileError::Overlap {
                    a: a.clone(),
                    a_window: ai.window,
                    b: b.clone(),
                    b_window: bi.window,
                    overlap,
                });
            }
        }
    }
    let (width, height) = (first.full_width, first.full_height);
    let covered: u64 = infos
        .iter()
        .map(|i| u64::from(i.window.width()) * u64::from(i.window.height()))
        .sum();
    let total = u64::from(width) * u64::from(height);
    // Windows inside the image that do not overlap cover it exactly when their areas add up.
    if covered < total {
        let windows: Vec<Crop> = infos.iter().map(|i| i.window).collect();
        if let Some(first) = first_gap(&windows, width, height) {
            return Err(TileError::Gap {
                full: (width, height),
                first,
                missing: total - covered,
            });
        }
    }
    let mut full = Image::try_new(width, height).map_err(|source| ImageError::OutOfMemory {
        path: first_path.clone(),
        source,
    })?;
    for (p, info) in paths.iter().zip(&infos) {
        let tile = Image::read(p)?;
        let w = info.window;
        if (tile.width, tile.height) != (w.width(), w.height()) {
            return Err(TileError::BadWindow {
                path: p.clone(),
                reason: format!(
                    "its window {w} is {}x{} but it holds {}x{} pixels (did it change while \
                     being read?)",
                    w.width(),
                    w.height(),
                    tile.width,
                    tile.height
                ),
            });
        }
        let (fw, tw) = (width as usize, tile.width as usize);
        for (j, row) in tile.pixels.chunks_exact(tw).enumerate() {
            let start = (w.y0 as usize + j) * fw + w.x0 as usize;
            full.pixels[start..start + tw].copy_from_slice(row);
        }
    }
    let info = TileInfo {
        window: Crop::full(width, height),
        full_width: width,
        full_height: height,
        render_id: first.render_id.clone(),
    };
    Ok((full, info))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Rgb;

    fn band(s: &str) -> Result<Band, TileError> {
        s.parse()
    }

    #[test]
    fn bands_cover_every_row_once_and_differ_by_at_most_one_row() {
        for height in [1u32, 2, 7, 24, 1000] {
            for count in 1..=height.min(40) {
                let mut next = 0;
                let mut sizes = Vec::new();
                for index in 0..count {
                    let c = Band { index, count }.crop(5, height).unwrap();
                    assert_eq!((c.x0, c.x1, c.y0), (0, 5, next));
                    assert!(c.y1 > c.y0);
                    sizes.push(c.height());
                    next = c.y1;
                }
                assert_eq!(next, height);
                let (lo, hi) = (sizes.iter().min().unwrap(), sizes.iter().max().unwrap());
                assert!(hi - lo <= 1, "{height} rows in {count}: {sizes:?}");
            }
        }
        // No overflow where i * H passes 2^32.
        let c = Band {
            index: 99_999,
            count: 100_000,
        }
        .crop(1, 4_000_000_000)
        .unwrap();
        assert_eq!((c.y0, c.y1), (3_999_960_000, 4_000_000_000));
    }

    #[test]
    fn malformed_or_impossible_bands_are_refused() {
        assert_eq!(band("2/3").unwrap(), Band { index: 2, count: 3 });
        for s in ["", "3", "a/3", "1/b", "-1/3", "1/3/4", "1.0/3"] {
            assert!(
                band(s).unwrap_err().to_string().starts_with("expected I/N"),
                "{s}"
            );
        }
        assert!(band("0/0").unwrap_err().to_string().contains("at least 1"));
        assert!(band("3/3").unwrap_err().to_string().contains("0 to 2"));
        let e = band("0/25").unwrap().crop(32, 24).unwrap_err().to_string();
        assert!(e.contains("25 bands do not fit in the 24 rows"), "{e}");
    }

    fn windows_of(list: &[(u32, u32, u32, u32)]) -> Vec<Crop> {
        list.iter()
            .map(|&(x0, y0, x1, y1)| Crop { x0, y0, x1, y1 })
            .collect()
    }

    #[test]
    fn the_first_gap_is_a_pixel_or_whole_rows() {
        let gap = |x, y, rows_end| Some(FirstGap { x, y, rows_end });
        let w = windows_of(&[(0, 0, 4, 2), (0, 2, 2, 3), (3, 2, 4, 3), (0, 5, 4, 6)]);
        assert_eq!(first_gap(&w, 4, 6), gap(2, 2, None));
        let w = windows_of(&[(0, 0, 4, 2), (0, 2, 4, 3), (0, 5, 4, 6)]);
        assert_eq!(first_gap(&w, 4, 6), gap(0, 3, Some(5)));
        let w = windows_of(&[(0, 0, 4, 6)]);
        assert_eq!(first_gap(&w, 4, 6), None);
        assert_eq!(first_gap(&w[..0], 4, 6), gap(0, 0, Some(6)));
    }

    #[test]
    fn sidecar_tiles_round_trip_and_a_stale_sidecar_goes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.pfm");
        let image = Image {
            width: 3,
            height: 2,
            pixels: (0..6).map(|i| Rgb::splat(i as f32 * 0.1)).collect(),
        };
        let info = TileInfo {
            window: Crop {
                x0: 1,
                y0: 4,
                x1: 4,
                y1: 6,
            },
            full_width: 4,
            full_height: 6,
            render_id: "00000000deadbeef".into(),
        };
        write_tile(&image, &path, &info).unwrap();
        assert_eq!(sidecar_path(&path), dir.path().join("t.pfm.tile.json"));
        assert_eq!(read_tile_info(&path).unwrap(), info);
        let full = Image {
            width: 4,
            height: 6,
            pixels: vec![Rgb::ZERO; 24],
        };
        let full_info = TileInfo {
            window: Crop::full(4, 6),
            ..info
        };
        write_tile(&full, &path, &full_info).unwrap();
        assert!(!sidecar_path(&path).exists());
        assert!(matches!(
            read_tile_info(&path),
            Err(TileError::NoWindow { .. })
        ));
    }
}
