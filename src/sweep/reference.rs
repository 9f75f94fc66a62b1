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
//! A half is the mean of pieces of at most [`piece_spp`] samples, weighted by their samples,
//! each rendered with its own seed and kept in its own file: a reference of hours survives an
//! interruption, and one of more samples is the one of fewer plus new pieces.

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

impl Reference {
    /// A reference image the user gave (`--reference`): its noise, and so what its rows
    /// resolve, is unknown.
    pub fn given(path: &Path) -> Result<Reference, SweepError> {
        Ok(Reference {
            image: Image::read(path)?,
            estimator: None,
            noise: None,
            path: path.to_path_buf(),
        })
    }

    /// What the report says the reference is: "`path`, 4096 samples per pixel in two halves,
    /// `<file>`", or "given, `<file>`".
    pub fn describe(&self) -> String {
        match &self.noise {
            Some(n) => format!(
                "`{}`, {} samples per pixel in two halves, `{}`",
                self.estimator.unwrap_or("path"),
                n.spp,
                self.path.display()
            ),
            None => format!("given, `{}`", self.path.display()),
        }
    }
}

/// The file in a sweep's folder that names the reference its rows were measured against
/// (for `--report-only`: the folder may hold references of several sizes).
const RECORD: &str = "reference.txt";

/// Writes [`RECORD`]: `reference`'s [`Reference::describe`].
pub fn record(dir: &Path, reference: &Reference) -> Result<(), SweepError> {
    let path = dir.join(RECORD);
    super::report::write_atomically(&path, format!("{}\n", reference.describe()).as_bytes())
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

/// What the reference of the sweep in `dir` is, as the report says it ("`path`, 4096 samples
/// per pixel in two halves, `<file>`"): from [`RECORD`], or for a folder without one (a sweep
/// before it was written) from the [`cache_path`] name of the reference cached there; `None`
/// when there is none.
pub fn describe_cached(dir: &Path) -> Option<String> {
    if let Ok(text) = std::fs::read_to_string(dir.join(RECORD)) {
        if !text.trim().is_empty() {
            return Some(text.trim().to_string());
        }
    }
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

/// The estimator of `source`'s reference: `analytic` where it applies, else `path`.
pub fn reference_estimator(source: &SceneSource) -> Result<&'static str, SweepError> {
    let scene = source.scene(&[])?;
    Ok(match crate::estimate::analytic::unsupported(&scene) {
        None => "analytic",
        Some(_) => "path",
    })
}

/// Samples per pixel of one piece of a reference half at `width x height`: the largest power
/// of two with at most 2^27 samples in the piece (a quarter of an hour of `path` on 2 cores
/// at most), so that an interrupted reference keeps all but its last piece. A quick sweep's
/// half (160 wide, up to 4096 samples) is one piece, as before pieces existed.
pub fn piece_spp(width: u32, height: u32) -> u32 {
    let pixels = (width as u64 * height as u64).max(1);
    let most = ((1u64 << 27) / pixels).max(1);
    1 << (63 - most.leading_zeros()).min(20)
}

/// One stored piece of a reference half: its samples `from .. from + spp`.
#[derive(Clone, Debug, PartialEq, Eq)]
struct Piece {
    from: u32,
    spp: u32,
    path: PathBuf,
}

/// The seed of the piece of `half` that starts at sample `from`: `1_000_001 + half + 2 from`,
/// distinct for every piece and from every sweep seed. A half rendered in one piece has seed
/// `1_000_001 + half`, as references had before they came in pieces, so their cached halves
/// are the first pieces of today's.
fn piece_seed(half: u32, from: u32) -> u64 {
    1_000_001 + half as u64 + 2 * from as u64
}

/// The file of a piece: `<cache name less "-<n>spp-<hash>.exr">-<hash>.half<h>.<from>+<spp>spp.exr`,
/// except that a piece from sample 0 keeps the name halves had before pieces existed
/// (`<cache name of 2 spp samples less ".exr">.half<h>.exr`).
fn piece_path(
    source: &SceneSource,
    estimator: &str,
    dir: &Path,
    (width, height): (u32, u32),
    half: u32,
    from: u32,
    spp: u32,
) -> PathBuf {
    let whole = cache_path(source, estimator, dir, width, height, spp);
    let stem = whole
        .file_stem()
        .map_or_else(|| "reference".into(), |s| s.to_string_lossy().into_owned());
    if from == 0 {
        return whole.with_file_name(format!("{stem}.half{half}.exr"));
    }
    // `...-WxH-<n>spp-<hash>` without its samples: the pieces of one reference share it.
    let (head, hash) = stem.rsplit_once('-').unwrap_or((&stem, ""));
    let head = head.rsplit_once('-').map_or(head, |(h, _)| h);
    whole.with_file_name(format!("{head}-{hash}.half{half}.{from}+{spp}spp.exr"))
}

/// The pieces of `half` stored in `dir` for this reference, found by name (see
/// [`piece_path`]); a piece of `n` samples from `from` exists when its file does.
fn stored_pieces(
    source: &SceneSource,
    estimator: &str,
    dir: &Path,
    size: (u32, u32),
    half: u32,
) -> Vec<Piece> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut pieces = Vec::new();
    for name in entries.filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
    {
        let (Some(spp), Some(from)) = (piece_samples(&name), piece_start(&name)) else {
            continue;
        };
        let path = piece_path(source, estimator, dir, size, half, from, spp);
        if path
            .file_name()
            .is_some_and(|n| n.to_string_lossy() == name)
        {
            pieces.push(Piece { from, spp, path });
        }
    }
    pieces.sort_by_key(|p| (p.from, std::cmp::Reverse(p.spp)));
    pieces.dedup_by_key(|p| (p.from, p.spp));
    pieces
}

/// The samples a piece's file name says it holds: `<spp>spp` in `.<from>+<spp>spp.exr`, or
/// half of the whole reference's `-<n>spp-` in a first piece's name.
fn piece_samples(name: &str) -> Option<u32> {
    if let Some(rest) = name.strip_suffix("spp.exr") {
        let (_, spp) = rest.rsplit_once('+')?;
        return spp.parse().ok();
    }
    let (stem, _) = name.split_once(".half")?;
    let n: u32 = stem
        .rsplit('-')
        .find_map(|part| part.strip_suffix("spp"))?
        .parse()
        .ok()?;
    (n % 2 == 0 && n > 0).then_some(n / 2)
}

/// Where a piece's file name says it starts (0 for a first piece's name).
fn piece_start(name: &str) -> Option<u32> {
    match name.strip_suffix("spp.exr") {
        Some(rest) => rest.rsplit_once('.')?.1.split_once('+')?.0.parse().ok(),
        None => Some(0),
    }
}

/// How `spp` samples of a half are made up: from sample 0 on, the largest stored piece that
/// starts there and fits, else a new piece of at most `most` samples that ends where the
/// next stored piece starts. `Err(from, spp)` is a piece to render.
fn cover(stored: &[Piece], spp: u32, most: u32) -> Vec<Result<Piece, (u32, u32)>> {
    let mut plan = Vec::new();
    let mut at = 0u32;
    while at < spp {
        let fits = stored
            .iter()
            .filter(|p| p.from == at && p.spp <= spp - at)
            .max_by_key(|p| p.spp);
        match fits {
            Some(p) => {
                plan.push(Ok(p.clone()));
                at += p.spp;
            }
            None => {
                let next = stored
                    .iter()
                    .map(|p| p.from)
                    .filter(|&f| f > at)
                    .min()
                    .unwrap_or(spp)
                    .min(spp);
                let n = (next - at).min(most.max(1));
                plan.push(Err((at, n)));
                at += n;
            }
        }
    }
    plan
}

/// The mean of pieces weighted by their samples, accumulated in f64 (thousands of pieces
/// of one pixel may be summed); one piece is returned as it is.
fn weighted_mean(pieces: Vec<(Image, u32)>) -> Image {
    if pieces.len() == 1 {
        return pieces.into_iter().next().expect("one piece").0;
    }
    let (w, h) = (pieces[0].0.width, pieces[0].0.height);
    let total: f64 = pieces.iter().map(|(_, n)| *n as f64).sum();
    let mut sum = vec![[0.0f64; 3]; pieces[0].0.pixels.len()];
    for (image, n) in &pieces {
        for (s, p) in sum.iter_mut().zip(&image.pixels) {
            for c in 0..3 {
                s[c] += p[c] as f64 * *n as f64;
            }
        }
    }
    let mut mean = Image::new(w, h);
    for (m, s) in mean.pixels.iter_mut().zip(&sum) {
        *m = crate::math::Rgb::new(
            (s[0] / total) as f32,
            (s[1] / total) as f32,
            (s[2] / total) as f32,
        );
    }
    mean
}

/// Loads the cached reference of `source`, or renders and caches it: two halves of
/// `spp_per_half` samples each, their mean, and the noise estimated from them. The estimator
/// is [`reference_estimator`]'s.
///
/// Each half is made of pieces of at most [`piece_spp`] samples, each with its own seed
/// ([`piece_seed`]: independent of every sweep seed and of each other) and its own file, so
/// that a long reference survives an interruption (a run continues from the pieces it finds)
/// and a reference of more samples reuses those of fewer.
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
    let most = piece_spp(width, height);
    let mut halves = Vec::new();
    for half in 0..2u32 {
        let stored = stored_pieces(source, estimator, dir, (width, height), half);
        let plan = cover(&stored, spp_per_half, most);
        let count = plan.len();
        let mut pieces = Vec::new();
        for (i, step) in plan.into_iter().enumerate() {
            let piece = match step {
                Ok(p) => {
                    log(&format!("reference: reusing {}", p.path.display()));
                    (Image::read(&p.path)?, p.spp)
                }
                Err((from, spp)) => {
                    let file = piece_path(source, estimator, dir, (width, height), half, from, spp);
                    log(&format!(
                        "reference: half {} of {}, piece {} of {count}: samples {from}..{} of \
                         {spp_per_half} ({width}x{height}, {estimator}) to {}",
                        half + 1,
                        path.display(),
                        i + 1,
                        from + spp,
                        file.display()
                    ));
                    let set = |k: &str, v: String| Override {
                        key: k.into(),
                        value: v,
                    };
                    let scene = source.scene(&[
                        set("integrator.estimator", format!("\"{estimator}\"")),
                        set("render.width", width.to_string()),
                        set("render.height", height.to_string()),
                        set("integrator.path_spp", spp.to_string()),
                        set("render.seed", piece_seed(half, from).to_string()),
                    ])?;
                    let out = crate::render::render(&scene, options)?;
                    out.image.write(&file)?;
                    (out.image, spp)
                }
            };
            pieces.push(piece);
        }
        halves.push(weighted_mean(pieces));
    }
    let (image, noise) = from_halves(&halves[0], &halves[1], spp_per_half)?;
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

#[cfg(test)]
mod tests {
    use super::*;

    fn source() -> SceneSource {
        SceneSource {
            path: PathBuf::from("scenes/foggy-street.toml"),
            text: "[render]\n".into(),
            base: Vec::new(),
        }
    }

    fn piece(from: u32, spp: u32) -> Piece {
        Piece {
            from,
            spp,
            path: PathBuf::new(),
        }
    }

    #[test]
    fn pieces_hold_at_most_2_to_the_27_samples_and_quick_halves_are_one_piece() {
        assert_eq!(piece_spp(160, 90), 8192);
        assert_eq!(piece_spp(160, 160), 4096);
        assert_eq!(piece_spp(1024, 576), 128);
        assert_eq!(piece_spp(1 << 16, 1 << 16), 1);
        assert_eq!(piece_spp(1, 1), 1 << 20);
    }

    #[test]
    fn piece_names_read_back_and_a_first_piece_keeps_the_name_of_a_whole_half() {
        let s = source();
        let dir = Path::new("out");
        let first = piece_path(&s, "path", dir, (1024, 576), 1, 0, 2048);
        let whole = cache_path(&s, "path", dir, 1024, 576, 2048);
        assert_eq!(
            first.file_name().unwrap().to_string_lossy(),
            format!("{}.half1.exr", whole.file_stem().unwrap().to_string_lossy())
        );
        let later = piece_path(&s, "path", dir, (1024, 576), 0, 384, 128);
        let name = later.file_name().unwrap().to_string_lossy().into_owned();
        assert!(
            name.starts_with("reference-foggy-street-1024x576-")
                && name.ends_with(".half0.384+128spp.exr"),
            "{name}"
        );
        let first_name = first.file_name().unwrap().to_string_lossy().into_owned();
        assert_eq!(
            (piece_start(&first_name), piece_samples(&first_name)),
            (Some(0), Some(2048))
        );
        assert_eq!(
            (piece_start(&name), piece_samples(&name)),
            (Some(384), Some(128))
        );
        // The whole reference's file is not a piece.
        let whole_name = whole.file_name().unwrap().to_string_lossy().into_owned();
        assert_eq!(piece_samples(&whole_name), None);
    }

    #[test]
    fn pieces_have_distinct_seeds_apart_from_every_sweep_seed() {
        let mut seeds: Vec<u64> = (0..2)
            .flat_map(|h| (0..4096).step_by(64).map(move |f| piece_seed(h, f)))
            .collect();
        assert_eq!(piece_seed(0, 0), 1_000_001);
        assert_eq!(piece_seed(1, 0), 1_000_002);
        let n = seeds.len();
        seeds.sort_unstable();
        seeds.dedup();
        assert_eq!(seeds.len(), n);
        assert!(seeds[0] > 1_000_000);
    }

    #[test]
    fn a_half_reuses_the_stored_pieces_that_fit_and_renders_the_gaps() {
        // Nothing stored: pieces of at most 128 samples.
        let plan = cover(&[], 300, 128);
        assert_eq!(plan, vec![Err((0, 128)), Err((128, 128)), Err((256, 44))]);
        // An old whole half of 256 samples and a later piece at 384: the gap between them
        // ends where the stored piece starts; a stored piece that runs past the end is not used.
        let stored = [
            piece(0, 64),
            piece(0, 256),
            piece(384, 128),
            piece(512, 512),
        ];
        let plan = cover(&stored, 640, 128);
        assert_eq!(
            plan,
            vec![
                Ok(piece(0, 256)),
                Err((256, 128)),
                Ok(piece(384, 128)),
                Err((512, 128)),
            ]
        );
        assert_eq!(cover(&stored, 64, 128), vec![Ok(piece(0, 64))]);
    }

    #[test]
    fn the_weighted_mean_of_pieces_weights_by_samples_and_keeps_one_piece_as_it_is() {
        let mut a = Image::new(1, 1);
        let mut b = Image::new(1, 1);
        a.pixels[0] = crate::math::Rgb::new(1.0, 0.25, 3.0);
        b.pixels[0] = crate::math::Rgb::new(4.0, 0.5, 0.0);
        let m = weighted_mean(vec![(a.clone(), 64), (b, 192)]);
        assert_eq!(m.pixels[0], crate::math::Rgb::new(3.25, 0.4375, 0.75));
        assert_eq!(weighted_mean(vec![(a.clone(), 7)]).pixels, a.pixels);
    }
}
