//! The sweep's reference: a render in two independent halves, and its own noise.
//!
//! The reference is the `analytic` estimate (quadrature of single scattering; its only noise
//! is the pixel footprint's sampling) for the scenes it renders (see
//! [`crate::estimate::analytic::unsupported`]), and the `path` estimate otherwise.
//!
//! With halves `a` and `b` (same samples per pixel, different seeds) the reference is
//! `r = (a + b) / 2`, and `(a - b)^2 / 4` is an unbiased estimate of the variance of `r` at
//! each pixel channel (`Var(a - b) = 2 Var(a)`, `Var(r) = Var(a) / 2`). Measured against a
//! noisy reference, a test image's expected error is its own error plus the reference's:
//! `E[MSE(t, r)] = MSE(t, truth) + Var(r)`. So an error no larger than about twice the
//! reference's noise says nothing about the test image: the report calls it unresolved.
//!
//! At the paper's scale a reference that resolves the rows costs hours on every pixel, so the
//! reference may cover a stratified sample of the pixels only ([`Subset`]): one tile of
//! [`Subset::TILE`] pixels square, at a random place in every block of `stride x stride`
//! tiles. Every error (of the rows and of the reference itself) is then the weighted mean over
//! that sample, an unbiased estimate of the whole image's mean error, and `stride^2` times the
//! samples per pixel cost what a whole reference did: `stride^2` times less noise.

use std::path::{Path, PathBuf};

use crate::image::{Crop, Image};
use crate::render::{Prepared, RenderOptions};
use crate::scene::Override;

use super::{SceneSource, SweepError};

/// The reference's own expected error against the converged image, per pixel channel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceNoise {
    /// `mean (a - b)^2 / 4`: the reference's expected MSE.
    pub mse: f64,
    /// `mean ((a - b)^2 / 4) / (r^2 + 1e-2)`: the reference's expected relMSE.
    pub relmse: f64,
    /// Samples per pixel of the whole reference (both halves).
    pub spp: u32,
}

/// The pixels a reference covers and every error is measured on: all of them (stride 1), or
/// one [`TILE`](Self::TILE)-square tile per block of `stride x stride` tiles, the tile drawn
/// with probability proportional to its area inside the block, each of its pixels weighted by
/// the block's area over the tile's (so the weights sum to the image's pixel count and a
/// weighted mean is an unbiased estimate of the whole image's mean over the draw).
#[derive(Clone, Debug, PartialEq)]
pub struct Subset {
    pub stride: u32,
    /// The tiles (inside the image) and the weight of each of their pixels.
    pub tiles: Vec<(Crop, f64)>,
    width: u32,
}

impl Subset {
    /// Tile side in pixels: small enough for many strata, large enough that a tile's pixels
    /// share the scene setup of one crop render.
    pub const TILE: u32 = 8;
    /// The largest stride: beyond it a 1024-wide image has fewer than two blocks per row.
    pub const MAX_STRIDE: u32 = 64;

    /// The subset of a `width x height` image for `stride` (1 = every pixel, one tile of
    /// weight 1). The draw is a fixed hash of the block and the image size: the same subset
    /// for every run, so cached references stay valid.
    pub fn new(width: u32, height: u32, stride: u32) -> Subset {
        let stride = stride.max(1);
        if stride == 1 {
            return Subset {
                stride,
                tiles: vec![(Crop::full(width, height), 1.0)],
                width,
            };
        }
        let block = Self::TILE * stride;
        let mut tiles = Vec::new();
        for by in (0..height).step_by(block as usize) {
            for bx in (0..width).step_by(block as usize) {
                let (bw, bh) = ((width - bx).min(block), (height - by).min(block));
                // A pixel uniform in the block picks the tile holding it: a tile's chance is
                // its area inside the block.
                let h = fnv1a(&[bx.to_le_bytes(), by.to_le_bytes(), width.to_le_bytes()].concat());
                let (px, py) = (
                    bx + (h % bw as u64) as u32,
                    by + ((h >> 32) % bh as u64) as u32,
                );
                tiles.push(Self::tile_at(
                    Crop {
                        x0: bx,
                        y0: by,
                        x1: bx + bw,
                        y1: by + bh,
                    },
                    px,
                    py,
                ));
            }
        }
        Subset {
            stride,
            tiles,
            width,
        }
    }

    /// The tile of `block` holding pixel `(px, py)`, and its pixels' weight: the block's area
    /// over the tile's (so that, with `(px, py)` uniform in the block, the weighted sum over
    /// the tile has the block's sum as its expectation).
    fn tile_at(block: Crop, px: u32, py: u32) -> (Crop, f64) {
        let (tx, ty) = (px - px % Self::TILE, py - py % Self::TILE);
        let crop = Crop {
            x0: tx,
            y0: ty,
            x1: (tx + Self::TILE).min(block.x1),
            y1: (ty + Self::TILE).min(block.y1),
        };
        let area = |c: &Crop| (c.width() * c.height()) as f64;
        (crop, area(&block) / area(&crop))
    }

    /// Every pixel of the subset as (index in the image, weight).
    pub fn pixels(&self) -> Vec<(usize, f64)> {
        let w = self.width as usize;
        self.tiles
            .iter()
            .flat_map(|&(c, weight)| {
                (c.y0..c.y1).flat_map(move |y| {
                    (c.x0..c.x1).map(move |x| (y as usize * w + x as usize, weight))
                })
            })
            .collect()
    }

    /// The share of the image's pixels the subset holds (1 at stride 1).
    pub fn fraction(&self, height: u32) -> f64 {
        let n: u64 = self
            .tiles
            .iter()
            .map(|(c, _)| c.width() as u64 * c.height() as u64)
            .sum();
        n as f64 / (self.width as f64 * height as f64)
    }

    /// How the report names it: empty at stride 1.
    pub fn describe(&self) -> String {
        if self.stride == 1 {
            return String::new();
        }
        let t = Self::TILE;
        format!(
            " on a stratified 1/{} of the pixels (one {t}x{t} tile in each {b}x{b} block, where \
             every error below is measured)",
            self.stride * self.stride,
            b = t * self.stride
        )
    }
}

/// The image every sweep render is compared with.
#[derive(Clone, Debug)]
pub struct Reference {
    pub image: Image,
    /// `path` or `analytic`; `None` for a reference given by the user.
    pub estimator: Option<&'static str>,
    /// `None` for a reference given by the user (its noise is unknown).
    pub noise: Option<ReferenceNoise>,
    /// Where the reference image is (given, or cached by the sweep).
    pub path: PathBuf,
    /// The pixels it covers (black elsewhere) and errors are measured on.
    pub subset: Subset,
}

/// The mean of two halves and its noise, as the module documentation derives.
pub fn from_halves(
    a: &Image,
    b: &Image,
    spp_per_half: u32,
    subset: &Subset,
) -> Result<(Image, ReferenceNoise), SweepError> {
    if (a.width, a.height) != (b.width, b.height) {
        return Err(SweepError::Reference(format!(
            "reference halves differ in size: {}x{} and {}x{}",
            a.width, a.height, b.width, b.height
        )));
    }
    let mut mean = Image::new(a.width, a.height);
    for ((m, pa), pb) in mean.pixels.iter_mut().zip(&a.pixels).zip(&b.pixels) {
        *m = (*pa + *pb) * 0.5;
    }
    let (mut mse, mut rel, mut weight) = (0.0f64, 0.0f64, 0.0f64);
    for (i, w) in subset.pixels() {
        let (pa, pb) = (a.pixels[i], b.pixels[i]);
        for c in 0..3 {
            let (x, y) = (pa[c] as f64, pb[c] as f64);
            let r = 0.5 * (x + y);
            let var = 0.25 * (x - y) * (x - y);
            mse += w * var;
            rel += w * var / (r * r + 1e-2);
            weight += w;
        }
    }
    let n = weight.max(1.0);
    Ok((
        mean,
        ReferenceNoise {
            mse: mse / n,
            relmse: rel / n,
            spp: spp_per_half.saturating_mul(2),
        },
    ))
}

/// 64-bit FNV-1a: a stable hash (unlike `DefaultHasher`) for cache file names.
fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The cache file of the `estimator` reference of `source` at `width x height` with
/// `spp_per_half` samples per half, in `dir`:
/// `reference-[analytic-]<scene stem>-<w>x<h>-<spp>spp-<hash>.exr`, named by the estimator
/// (`path` is unnamed), the scene's stem, size, samples and a hash of the scene text, so that
/// any edit of the scene renders a new reference; `-s<stride>` after the samples marks a
/// [`Subset`] reference. [`describe_cached`] reads the name back.
pub fn cache_path(
    source: &SceneSource,
    estimator: &str,
    dir: &Path,
    width: u32,
    height: u32,
    spp_per_half: u32,
    stride: u32,
) -> PathBuf {
    let stem = source
        .path
        .file_stem()
        .map_or_else(|| "scene".into(), |s| s.to_string_lossy().into_owned());
    let kind = if estimator == "path" {
        String::new()
    } else {
        format!("{estimator}-")
    };
    let part = if stride > 1 {
        format!("-s{stride}")
    } else {
        String::new()
    };
    dir.join(format!(
        "reference-{kind}{stem}-{width}x{height}-{}spp{part}-{:016x}.exr",
        2 * spp_per_half,
        fnv1a(source.text.as_bytes())
    ))
}

/// What the reference cached in `dir` is, as the report says it ("`path`, 4096 samples per
/// pixel in two halves, `<file>`"), from its [`cache_path`] name; `None` when there is none.
pub fn describe_cached(dir: &Path) -> Option<String> {
    let name = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .filter(|n| n.starts_with("reference-") && n.ends_with(".exr") && !n.contains(".half"))
        .min()?;
    let estimator = if name.starts_with("reference-analytic-") {
        "analytic"
    } else {
        "path"
    };
    let spp = name
        .rsplit('-')
        .find_map(|part| part.strip_suffix("spp"))
        .unwrap_or("?");
    let size = name.split('-').find_map(|part| {
        let (w, h) = part.split_once('x')?;
        Some((w.parse::<u32>().ok()?, h.parse::<u32>().ok()?))
    });
    let stride = name
        .split('-')
        .find_map(|part| part.strip_prefix('s')?.parse::<u32>().ok());
    let subset = match (size, stride) {
        (Some((w, h)), Some(s)) => Subset::new(w, h, s).describe(),
        _ => String::new(),
    };
    Some(format!(
        "`{estimator}`, {spp} samples per pixel in two halves{subset}, `{}`",
        dir.join(&name).display()
    ))
}

fn half_path(path: &Path, half: u32) -> PathBuf {
    let stem = path
        .file_stem()
        .map_or_else(|| "reference".into(), |s| s.to_string_lossy().into_owned());
    path.with_file_name(format!("{stem}.half{half}.exr"))
}

/// The estimator of `source`'s reference: `analytic` where it applies, else `path`.
pub fn reference_estimator(source: &SceneSource) -> Result<&'static str, SweepError> {
    let scene = source.scene(&[])?;
    Ok(match crate::estimate::analytic::unsupported(&scene) {
        None => "analytic",
        Some(_) => "path",
    })
}

/// Loads the cached reference of `source`, or renders and caches it: two halves of
/// `spp_per_half` samples each with seeds `1_000_001` and `1_000_002` (independent of every
/// sweep seed), over the pixels of [`Subset::new`]`(width, height, stride)` (black
/// elsewhere), their mean, and the noise estimated from them. The estimator is
/// [`reference_estimator`]'s.
#[allow(clippy::too_many_arguments)]
pub fn cached_reference(
    source: &SceneSource,
    dir: &Path,
    width: u32,
    height: u32,
    spp_per_half: u32,
    stride: u32,
    options: &RenderOptions,
    log: &dyn Fn(&str),
) -> Result<Reference, SweepError> {
    let estimator = reference_estimator(source)?;
    let subset = Subset::new(width, height, stride);
    let path = cache_path(source, estimator, dir, width, height, spp_per_half, stride);
    let halves = [half_path(&path, 0), half_path(&path, 1)];
    let mut images = Vec::new();
    for (h, half) in halves.iter().enumerate() {
        if half.is_file() {
            log(&format!("reference: reusing {}", half.display()));
            images.push(Image::read(half)?);
            continue;
        }
        log(&format!(
            "reference: rendering half {} of {} ({width}x{height}{}, {estimator}, {spp_per_half} spp)",
            h + 1,
            path.display(),
            if stride > 1 {
                format!(", {} tiles", subset.tiles.len())
            } else {
                String::new()
            }
        ));
        let set = |k: &str, v: String| Override {
            key: k.into(),
            value: v,
        };
        let scene = source.scene(&[
            set("integrator.estimator", format!("\"{estimator}\"")),
            set("render.width", width.to_string()),
            set("render.height", height.to_string()),
            set("integrator.path_spp", spp_per_half.to_string()),
            set("render.seed", (1_000_001 + h as u64).to_string()),
        ])?;
        let image = render_subset(&scene, &subset, options, log)?;
        image.write(half)?;
        images.push(image);
    }
    let (image, noise) = from_halves(&images[0], &images[1], spp_per_half, &subset)?;
    if !path.is_file() {
        image.write(&path)?;
    }
    Ok(Reference {
        image,
        estimator: Some(estimator),
        noise: Some(noise),
        path,
        subset,
    })
}

/// `scene` rendered on the tiles of `subset` only (crop renders: each tile holds exactly the
/// whole render's pixels), black elsewhere.
fn render_subset(
    scene: &crate::scene::Scene,
    subset: &Subset,
    options: &RenderOptions,
    log: &dyn Fn(&str),
) -> Result<Image, SweepError> {
    let prepared = Prepared::new(scene.clone(), options)?;
    if subset.stride == 1 {
        return Ok(prepared.render(options)?.image);
    }
    let (w, h) = (scene.render.width, scene.render.height);
    let mut image = Image::new(w, h);
    let n = subset.tiles.len();
    for (t, &(crop, _)) in subset.tiles.iter().enumerate() {
        let tile = prepared.render_region(options, crop)?.image;
        for y in crop.y0..crop.y1 {
            for x in crop.x0..crop.x1 {
                image.pixels[(y * w + x) as usize] =
                    tile.pixels[((y - crop.y0) * crop.width() + (x - crop.x0)) as usize];
            }
        }
        if (t + 1) % (n / 10).max(1) == 0 && t + 1 < n {
            log(&format!("reference: {} of {n} tiles", t + 1));
        }
    }
    Ok(image)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_subset_has_one_tile_per_block_and_weights_summing_to_the_image() {
        for &(w, h, stride) in &[
            (1024u32, 576u32, 8u32),
            (100, 37, 3),
            (64, 64, 8),
            (9, 5, 2),
        ] {
            let s = Subset::new(w, h, stride);
            let block = Subset::TILE * stride;
            assert_eq!(
                s.tiles.len() as u32,
                w.div_ceil(block) * h.div_ceil(block),
                "{w}x{h} stride {stride}"
            );
            let pixels = s.pixels();
            let total: f64 = pixels.iter().map(|p| p.1).sum();
            assert!((total - (w * h) as f64).abs() < 1e-6 * (w * h) as f64);
            let mut seen = std::collections::HashSet::new();
            for &(c, _) in &s.tiles {
                assert!(c.fits(w, h) && c.width() >= 1 && c.height() >= 1);
                // One block holds the whole tile.
                assert_eq!(
                    (c.x0 / block, c.y0 / block),
                    ((c.x1 - 1) / block, (c.y1 - 1) / block)
                );
                assert!(seen.insert((c.x0 / block, c.y0 / block)));
            }
            assert!(s.fraction(h) <= 1.0 / (stride * stride) as f64 * 4.0);
        }
        let full = Subset::new(30, 20, 1);
        assert_eq!(full.pixels().len(), 600);
        assert!(full.pixels().iter().all(|p| p.1 == 1.0));
        assert_eq!(full.describe(), "");
        assert_eq!(Subset::new(1024, 576, 8), Subset::new(1024, 576, 8));
    }

    #[test]
    fn a_subset_estimates_the_sum_of_a_block_without_bias() {
        // Over every pixel the draw can pick in a block the tiles do not divide (20 x 13 at
        // 16, 40), the expected weighted sum of the picked tile is the block's sum, exactly.
        let block = Crop {
            x0: 16,
            y0: 40,
            x1: 36,
            y1: 53,
        };
        let value = |x: u32, y: u32| ((x * 7 + y * 13) % 11) as f64 + 0.5;
        let exact: f64 = (block.y0..block.y1)
            .flat_map(|y| (block.x0..block.x1).map(move |x| value(x, y)))
            .sum();
        let mut expected = 0.0;
        for py in block.y0..block.y1 {
            for px in block.x0..block.x1 {
                let (c, w) = Subset::tile_at(block, px, py);
                let tile: f64 = (c.y0..c.y1)
                    .flat_map(|y| (c.x0..c.x1).map(move |x| value(x, y)))
                    .sum();
                expected += w * tile / (block.width() * block.height()) as f64;
            }
        }
        assert!(
            (expected - exact).abs() < 1e-9 * exact,
            "{expected} vs {exact}"
        );
    }
}
