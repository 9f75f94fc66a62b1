//! `render`, `prepare` and `assemble`: images and maps files, their outputs checked before
//! the work and written whole.

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;

use beamrad::atomic_file::write_atomically;
use beamrad::compare::Crop;
use beamrad::farm::tiles::{self, Band, TileError, TileInfo};
use beamrad::image::{Image, ImageError, ImageFormat};
use beamrad::progressive::{self, Budget, PassReport, State, Stop};
use beamrad::render::{render_region, Prepared, RenderError, RenderOptions};
use beamrad::scene::{Format, Override, Scene};
use beamrad::stats::Stats;

use crate::{internal, load_scene, usage, Failure};

use crate::progress::{cancel_on_signal, interrupted, Progress};

/// `render`'s progressive budgets and checkpoint (any budget makes the render progressive).
#[derive(clap::Args, Default)]
pub(crate) struct ProgressiveArgs {
    /// Progressive: render N passes (each with fresh photons and shrunk radii) and average.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    passes: Option<u32>,
    /// Progressive: start no pass that would end after this much wall time (at least one
    /// pass runs): 90, 90s, 5m, 1.5h.
    #[arg(long, value_name = "DURATION", value_parser = parse_duration)]
    time: Option<f64>,
    /// Progressive: stop once the estimated relMSE of the image's noise (the spread of the
    /// passes about their mean, as `compare` measures relMSE) is at most E.
    #[arg(long, value_name = "E", value_parser = parse_target_error)]
    target_error: Option<f64>,
    /// Progressive: save the passes' state to FILE (after a pass at most every 30 s, and when
    /// the render stops or is interrupted), so that --resume can continue it.
    #[arg(long, value_name = "FILE")]
    checkpoint: Option<PathBuf>,
    /// Continue the progressive render saved in --checkpoint (same scene, settings and
    /// pixels); the budgets count its passes and time.
    #[arg(long, requires = "checkpoint")]
    resume: bool,
}

impl ProgressiveArgs {
    fn budget(&self) -> Option<Budget> {
        let b = Budget {
            passes: self.passes,
            seconds: self.time,
            target_error: self.target_error,
        };
        (b != Budget::default()).then_some(b)
    }
}

/// `--time`: seconds, or a number with `ms`, `s`, `m` or `h`.
fn parse_duration(s: &str) -> Result<f64, String> {
    let t = s.trim();
    let (number, unit) = match t.char_indices().last() {
        _ if t.ends_with("ms") => (&t[..t.len() - 2], 1e-3),
        Some((i, 's')) => (&t[..i], 1.0),
        Some((i, 'm')) => (&t[..i], 60.0),
        Some((i, 'h')) => (&t[..i], 3600.0),
        _ => (t, 1.0),
    };
    match number.trim().parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 => Ok(x * unit),
        _ => Err(format!(
            "`{s}`: expected a positive duration such as 90, 90s, 5m or 1.5h"
        )),
    }
}

fn parse_target_error(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
        _ => Err(format!("`{s}`: expected a positive relMSE such as 1e-4")),
    }
}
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

/// Writes `--stats` JSON, if asked for, whole.
fn write_stats(path: Option<&Path>, stats: &Stats) -> Result<(), Failure> {
    match path {
        Some(p) => write_atomically(p, stats.to_json().as_bytes())
            .map_err(|e| internal(format!("{}: {e}", p.display()))),
        None => Ok(()),
    }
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
    write_stats(stats_path.as_deref(), &stats)?;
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
    progressive: &ProgressiveArgs,
) -> Result<(), Failure> {
    let budget = progressive.budget();
    if budget.is_none() && progressive.checkpoint.is_some() {
        return Err(usage(
            "--checkpoint saves a progressive render: give --passes, --time or --target-error",
        ));
    }
    if budget.is_some() && maps.is_some() {
        return Err(usage(
            "--maps: a progressive render traces every pass's photons afresh; drop --maps or \
             the budget (--passes, --time, --target-error)",
        ));
    }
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
    if let Some(budget) = budget {
        let job = ProgressiveJob {
            scene_path,
            scene,
            crop,
            budget,
            args: progressive,
            outputs: &outputs,
            stats_path: stats_path.as_deref(),
            threads,
            quiet,
        };
        return job.run();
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
    write_stats(stats_path.as_deref(), &out.stats)?;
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

/// A progressive `render`: its checks done, the passes to run and where they go.
struct ProgressiveJob<'a> {
    scene_path: &'a Path,
    scene: Scene,
    crop: Crop,
    budget: Budget,
    args: &'a ProgressiveArgs,
    outputs: &'a [PathBuf],
    stats_path: Option<&'a Path>,
    threads: Option<usize>,
    quiet: bool,
}

/// The shortest time between two checkpoint saves during a render (each writes 48 bytes per
/// pixel); the last state is always saved when the render stops.
const CHECKPOINT_INTERVAL_S: f64 = 30.0;

impl ProgressiveJob<'_> {
    fn run(self) -> Result<(), Failure> {
        let (scene, crop) = (&self.scene, self.crop);
        if let Some(why) = progressive::unsupported(scene) {
            return Err(usage(format!(
                "{}: --passes/--time/--target-error with the {} estimator: {why}",
                self.scene_path.display(),
                scene.integrator.estimator.name()
            )));
        }
        let resume = match &self.args.checkpoint {
            Some(c) => {
                check_folder(c)?;
                if c.is_dir() {
                    return Err(usage(format!("--checkpoint {}: is a folder", c.display())));
                }
                match (self.args.resume, c.exists()) {
                    (true, true) => {
                        Some(State::read(c, scene, crop).map_err(|e| usage(e.to_string()))?)
                    }
                    (true, false) => {
                        return Err(usage(format!(
                            "--resume: {}: no such checkpoint",
                            c.display()
                        )))
                    }
                    (false, true) => {
                        return Err(usage(format!(
                            "--checkpoint {}: exists; add --resume to continue its render, \
                             or remove it to start afresh",
                            c.display()
                        )))
                    }
                    (false, false) => None,
                }
            }
            None => None,
        };
        let progress = Progress::new(self.quiet);
        let pass_now = std::sync::atomic::AtomicU32::new(resume.as_ref().map_or(0, State::passes));
        let report = |name: &str, done: u64, total: u64| {
            let pass = pass_now.load(Ordering::Relaxed);
            progress.report(&format!("pass {pass} {name}"), done, total)
        };
        let (cancel, writing) = cancel_on_signal();
        let options = RenderOptions {
            threads: self.threads,
            progress: Some(&report),
            cancel: Some(&cancel),
        };
        let mut saved_at = std::time::Instant::now();
        let mut save_failed = None;
        let mut on_pass = |r: &PassReport| {
            // From now on an interrupt writes the passes done instead of ending the process.
            writing.store(true, Ordering::SeqCst);
            pass_now.store(r.state.passes(), Ordering::Relaxed);
            progress.println(&format!(
                "pass {}: {:.2} s, {:.1} s in all, radius x{:.3}{}",
                r.pass.pass,
                r.pass.seconds,
                r.state.seconds,
                r.pass.radius_scale,
                r.pass
                    .error_estimate
                    .map_or(String::new(), |e| format!(", error estimate {e:.2e}"))
            ));
            if let Some(c) = &self.args.checkpoint {
                if saved_at.elapsed().as_secs_f64() >= CHECKPOINT_INTERVAL_S {
                    if let Err(e) = r.state.write(c, scene) {
                        save_failed.get_or_insert(format!("{}: {e}", c.display()));
                    }
                    saved_at = std::time::Instant::now();
                }
            }
        };
        let out = progressive::render(scene, crop, &self.budget, resume, &options, &mut on_pass)
            .map_err(|e| render_failure(self.scene_path, e))?;
        writing.store(true, Ordering::SeqCst);
        progress.finish();
        if let Some(e) = save_failed {
            return Err(internal(e));
        }
        let info = TileInfo::of_render(scene, crop);
        for o in self.outputs {
            write_image(&out.image, o, &info)?;
        }
        if let Some(c) = &self.args.checkpoint {
            out.state
                .write(c, scene)
                .map_err(|e| internal(format!("{}: {e}", c.display())))?;
        }
        write_stats(self.stats_path, &out.stats)?;
        let passes = out.state.passes();
        let estimate = out
            .stats
            .progressive
            .as_ref()
            .and_then(|p| p.error_estimate)
            .map_or(String::new(), |e| format!(", error estimate {e:.2e}"));
        if out.stop == Stop::Cancelled {
            return Err(Failure {
                code: 130,
                message: format!(
                    "interrupted: wrote {} with the {passes} pass(es) completed{estimate}{}",
                    joined(self.outputs),
                    self.args
                        .checkpoint
                        .as_ref()
                        .map_or(String::new(), |c| format!(
                            "; continue with --checkpoint {} --resume",
                            c.display()
                        ))
                ),
            });
        }
        if !self.quiet {
            eprintln!(
                "wrote {} ({}x{}, {} estimator, {passes} passes (stopped by {}){estimate}, {:.2} s)",
                joined(self.outputs),
                out.image.width,
                out.image.height,
                out.stats.estimator,
                out.stop.name(),
                out.state.seconds
            );
        }
        Ok(())
    }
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
