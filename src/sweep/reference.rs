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

use std::path::{Path, PathBuf};

use crate::image::Image;
use crate::render::RenderOptions;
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
}

/// The mean of two halves and its noise, as the module documentation derives.
pub fn from_halves(
    a: &Image,
    b: &Image,
    spp_per_half: u32,
) -> Result<(Image, ReferenceNoise), SweepError> {
    if (a.width, a.height) != (b.width, b.height) {
        return Err(SweepError::Reference(format!(
            "reference halves differ in size: {}x{} and {}x{}",
            a.width, a.height, b.width, b.height
        )));
    }
    let mut mean = Image::new(a.width, a.height);
    let (mut mse, mut rel) = (0.0f64, 0.0f64);
    for ((m, pa), pb) in mean.pixels.iter_mut().zip(&a.pixels).zip(&b.pixels) {
        *m = (*pa + *pb) * 0.5;
        for c in 0..3 {
            let (x, y) = (pa[c] as f64, pb[c] as f64);
            let r = 0.5 * (x + y);
            let var = 0.25 * (x - y) * (x - y);
            mse += var;
            rel += var / (r * r + 1e-2);
        }
    }
    let n = (a.pixels.len() * 3).max(1) as f64;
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
/// any edit of the scene renders a new reference. [`describe_cached`] reads the name back.
pub fn cache_path(
    source: &SceneSource,
    estimator: &str,
    dir: &Path,
    width: u32,
    height: u32,
    spp_per_half: u32,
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
    dir.join(format!(
        "reference-{kind}{stem}-{width}x{height}-{}spp-{:016x}.exr",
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
    Some(format!(
        "`{estimator}`, {spp} samples per pixel in two halves, `{}`",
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
/// sweep seed), their mean, and the noise estimated from them. The estimator is
/// [`reference_estimator`]'s.
pub fn cached_reference(
    source: &SceneSource,
    dir: &Path,
    width: u32,
    height: u32,
    spp_per_half: u32,
    options: &RenderOptions,
    log: &dyn Fn(&str),
) -> Result<Reference, SweepError> {
    let estimator = reference_estimator(source)?;
    let path = cache_path(source, estimator, dir, width, height, spp_per_half);
    let halves = [half_path(&path, 0), half_path(&path, 1)];
    let mut images = Vec::new();
    for (h, half) in halves.iter().enumerate() {
        if half.is_file() {
            log(&format!("reference: reusing {}", half.display()));
            images.push(Image::read(half)?);
            continue;
        }
        log(&format!(
            "reference: rendering half {} of {} ({width}x{height}, {estimator}, {spp_per_half} spp)",
            h + 1,
            path.display()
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
        let out = crate::render::render(&scene, options)?;
        out.image.write(half)?;
        images.push(out.image);
    }
    let (image, noise) = from_halves(&images[0], &images[1], spp_per_half)?;
    if !path.is_file() {
        image.write(&path)?;
    }
    Ok(Reference {
        image,
        estimator: Some(estimator),
        noise: Some(noise),
        path,
    })
}
