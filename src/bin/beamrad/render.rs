//! `render`, `prepare` and `assemble`: images and maps files, their outputs checked before
//! the work and written whole.

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;

use beamrad::atomic_file::write_atomically;
use beamrad::compare::Crop;
use beamrad::farm::tiles::{self, Band, TileError, TileInfo};
use beamrad::image::{Image, ImageError, ImageFormat};
use beamrad::render::{render_region, Prepared, RenderError, RenderOptions};
use beamrad::scene::{Format, Override};

use crate::{internal, load_scene, usage, Failure};

use crate::progress::{cancel_on_signal, interrupted, Progress};
/// Which pixels `render` renders: all, `--crop`, or `--tile` (with its text for messages).
pub(crate) enum Region {
    Full,
    Crop(Crop),
    Band(Band, String),
}

/// Refuses an output that cannot be written, before the work that would fill it.
pub(crate) fn check_output(p: &Path) -> Result<(), Failure> {
    check_folder(p)?;
    Image::check_writable(p).map_err(|e| usage(e.to_string()))
}

/// An output's folder must exist: refused before the work, not after it.
pub(crate) fn check_folder(p: &Path) -> Result<(), Failure> {
    let dir = p
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if dir.is_dir() {
        Ok(())
    } else {
        Err(usage(format!(
            "{}: the folder {} does not exist",
            p.display(),
            dir.display()
        )))
    }
}

/// Writes an image with its window, as `render` and `assemble` do.
pub(crate) fn write_image(image: &Image, path: &Path, info: &TileInfo) -> Result<(), Failure> {
    tiles::write_tile(image, path, info).map_err(|e| match e {
        TileError::Image(ImageError::OutOfMemory { .. }) => usage(e.to_string()),
        _ => internal(e.to_string()),
    })
}

/// A render's or prepare's failure as the CLI reports it: bad input (the scene, a maps file,
/// too large for memory) exits 2, an interrupt 130, the rest 1.
pub(crate) fn render_failure(scene_path: &Path, e: RenderError) -> Failure {
    match e {
        _ if e.is_out_of_memory() => usage(format!("{}: {e}", scene_path.display())),
        RenderError::Settings(_) => usage(format!("{}: {e}", scene_path.display())),
        RenderError::MapsFile(m) if m.is_bad_input() => usage(m.to_string()),
        RenderError::Cancelled => interrupted(),
        other => internal(other.to_string()),
    }
}

pub(crate) fn cmd_prepare(
    scene_path: &Path,
    format: Option<Format>,
    overrides: &[Override],
    output: &Path,
    threads: Option<usize>,
    stats_path: Option<PathBuf>,
    quiet: bool,
) -> Result<(), Failure> {
    let loaded = load_scene(scene_path, format, overrides)?;
    if !quiet {
        for n in loaded.notes.iter().filter(|n| n.warning) {
            eprintln!("warning: {n}");
        }
    }
    for p in std::iter::once(output).chain(stats_path.as_deref()) {
        check_folder(p)?;
        if p.is_dir() {
            return Err(usage(format!("{}: is a folder", p.display())));
        }
    }
    if threads == Some(0) {
        return Err(usage("--threads must be at least 1"));
    }
    let progress = Progress::new(quiet);
    let report = |name: &str, done: u64, total: u64| progress.report(name, done, total);
    let (cancel, writing) = cancel_on_signal();
    let options = RenderOptions {
        threads,
        progress: Some(&report),
        cancel: Some(&cancel),
    };
    let start = std::time::Instant::now();
    let prepared =
        Prepared::new(loaded.scene, &options).map_err(|e| render_failure(scene_path, e))?;
    writing.store(true, Ordering::SeqCst);
    if cancel.load(Ordering::SeqCst) {
        return Err(interrupted());
    }
    progress.finish();
    let t = std::time::Instant::now();
    let bytes = prepared
        .write_maps(output)
        .map_err(|e| internal(format!("{}: {e}", output.display())))?;
    let mut stats = prepared.stats().clone();
    stats.record_seconds("maps_write", t.elapsed().as_secs_f64());
    stats
        .seconds
        .insert("total".into(), start.elapsed().as_secs_f64());
    if let Some(p) = &stats_path {
        write_atomically(p, stats.to_json().as_bytes())
            .map_err(|e| internal(format!("{}: {e}", p.display())))?;
    }
    if !quiet {
        let photons = |name: &str| stats.maps.get(name).map_or(0, |m| m.photons_stored);
        eprintln!(
            "wrote {} ({} volume and {} surface photons, {:.1} MB, {:.2} s)",
            output.display(),
            photons("volume"),
            photons("surface"),
            bytes as f64 / 1e6,
            start.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn cmd_render(
    scene_path: &Path,
    format: Option<Format>,
    overrides: &[Override],
    mut outputs: Vec<PathBuf>,
    threads: Option<usize>,
    stats_path: Option<PathBuf>,
    quiet: bool,
    region: Region,
    maps: Option<&Path>,
) -> Result<(), Failure> {
    let loaded = load_scene(scene_path, format, overrides)?;
    let (width, height) = (loaded.scene.render.width, loaded.scene.render.height);
    let crop = match region {
        Region::Full => Crop::full(width, height),
        Region::Crop(c) => c,
        Region::Band(b, text) => b
            .crop(width, height)
            .map_err(|e| usage(format!("--tile {text}: {e}")))?,
    };
    if !crop.fits(width, height) {
        return Err(usage(format!(
            "--crop {crop}: the window [{}, {}) x [{}, {}) is empty or not inside the \
             {width}x{height} image",
            crop.x0, crop.x1, crop.y0, crop.y1
        )));
    }
    if outputs.is_empty() {
        let stem = scene_path
            .file_stem()
            .map_or_else(|| "out".into(), |s| s.to_os_string());
        outputs.push(PathBuf::from(stem).with_extension(loaded.output_extension.unwrap_or("exr")));
    }
    if !quiet {
        for n in loaded.notes.iter().filter(|n| n.warning) {
            eprintln!("warning: {n}");
        }
    }
    let scene = loaded.scene;
    for o in &outputs {
        ImageFormat::from_path(o).map_err(|e| usage(e.to_string()))?;
    }
    for p in outputs.iter().chain(stats_path.as_ref()) {
        check_output(p)?;
    }
    if threads == Some(0) {
        return Err(usage("--threads must be at least 1"));
    }
    if let Some(m) = maps.filter(|m| !m.is_file()) {
        return Err(usage(format!("--maps {}: no such file", m.display())));
    }
    let progress = Progress::new(quiet);
    let report = |name: &str, done: u64, total: u64| progress.report(name, done, total);
    let (cancel, writing) = cancel_on_signal();
    let options = RenderOptions {
        threads,
        progress: Some(&report),
        cancel: Some(&cancel),
    };
    let info = TileInfo::of_render(&scene, crop);
    let out = match maps {
        Some(m) => Prepared::with_maps_file(scene, m, &options)
            .and_then(|p| p.render_region(&options, crop)),
        None => render_region(&scene, crop, &options),
    }
    .map_err(|e| render_failure(scene_path, e))?;
    writing.store(true, Ordering::SeqCst);
    if cancel.load(Ordering::SeqCst) {
        return Err(interrupted());
    }
    progress.finish();
    for o in &outputs {
        write_image(&out.image, o, &info)?;
    }
    if let Some(p) = &stats_path {
        write_atomically(p, out.stats.to_json().as_bytes())
            .map_err(|e| internal(format!("{}: {e}", p.display())))?;
    }
    if !quiet {
        eprintln!(
            "wrote {} ({}x{}, {} estimator, {:.2} s)",
            joined(&outputs),
            out.image.width,
            out.image.height,
            out.stats.estimator,
            out.stats.seconds.get("total").copied().unwrap_or(0.0)
        );
    }
    Ok(())
}

pub(crate) fn cmd_assemble(
    tile_paths: &[PathBuf],
    outputs: &[PathBuf],
    quiet: bool,
) -> Result<(), Failure> {
    for o in outputs {
        ImageFormat::from_path(o).map_err(|e| usage(e.to_string()))?;
        check_output(o)?;
    }
    // Every failure here is of the tiles given (as `compare` treats its inputs).
    let (image, info) = tiles::assemble(tile_paths).map_err(|e| usage(e.to_string()))?;
    for o in outputs {
        write_image(&image, o, &info)?;
    }
    if !quiet {
        eprintln!(
            "wrote {} ({}x{}, from {} tiles of render {})",
            joined(outputs),
            image.width,
            image.height,
            tile_paths.len(),
            info.render_id
        );
    }
    Ok(())
}

pub(crate) fn parse_crop(s: &str) -> Result<Crop, Failure> {
    let v: Vec<u32> = s
        .split(',')
        .map(|x| x.trim().parse::<u32>())
        .collect::<Result<_, _>>()
        .map_err(|_| {
            usage(format!(
                "--crop {s}: expected four non-negative integers X0,Y0,X1,Y1"
            ))
        })?;
    match v[..] {
        [x0, y0, x1, y1] => Ok(Crop { x0, y0, x1, y1 }),
        _ => Err(usage(format!(
            "--crop {s}: expected four numbers X0,Y0,X1,Y1"
        ))),
    }
}

/// Output paths as `a.exr, a.png`, for the `wrote ...` line.
fn joined(paths: &[PathBuf]) -> String {
    paths
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}
