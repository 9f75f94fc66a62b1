//! `info`, `compare`, `bench` and `sweep`: what a render will do, and error against time.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use beamrad::compare::compare;
use beamrad::image::Image;
use beamrad::plan::Plan;
use beamrad::render::RenderOptions;
use beamrad::scene::{Format, Override};

use crate::{internal, load_scene, usage, Failure, SourceArgs};

use crate::render::parse_crop;
pub(crate) fn cmd_info(
    scene_path: &Path,
    format: Option<Format>,
    overrides: &[Override],
) -> Result<(), Failure> {
    let loaded = load_scene(scene_path, format, overrides)?;
    let plan = Plan::new(&loaded.scene);
    print!("{}", beamrad::info::describe(&loaded.scene, &plan));
    print!("{}", beamrad::info::describe_notes(&loaded.notes));
    Ok(())
}

pub(crate) fn cmd_compare(
    test: &Path,
    reference: &Path,
    json: bool,
    crop: Option<&str>,
) -> Result<(), Failure> {
    let crop = crop.map(parse_crop).transpose()?;
    let t = Image::read(test).map_err(|e| usage(e.to_string()))?;
    let r = Image::read(reference).map_err(|e| usage(e.to_string()))?;
    let e = compare(&t, &r, crop).map_err(|e| {
        usage(format!(
            "{} vs {}: {e}",
            test.display(),
            reference.display()
        ))
    })?;
    if json {
        say!(
            "{}",
            serde_json::to_string(&e).map_err(|e| internal(e.to_string()))?
        );
    } else {
        say!("rmse     {:.6e}", e.rmse);
        say!("relmse   {:.6e}", e.relmse);
        say!("mae      {:.6e}", e.mae);
        say!("max_abs  {:.6e}", e.max_abs);
        say!("bias     {:+.4}%", 100.0 * e.relative_bias);
    }
    Ok(())
}

pub(crate) fn cmd_bench(
    photons: Vec<usize>,
    backends: &[String],
    threads: Option<usize>,
    json: bool,
    resolution: u32,
    quiet: bool,
) -> Result<(), Failure> {
    use beamrad::bench::{self, BenchError, BenchSettings};
    use beamrad::scene::Backend;
    if threads == Some(0) {
        return Err(usage("--threads must be at least 1"));
    }
    if resolution == 0 {
        return Err(usage("--resolution must be at least 1"));
    }
    let mut settings = BenchSettings {
        threads,
        resolution,
        ..BenchSettings::default()
    };
    if !photons.is_empty() {
        settings.photons = photons;
    }
    if !backends.is_empty() {
        settings.backends = backends
            .iter()
            .map(|b| match b.as_str() {
                "bbh" => Backend::Bbh,
                "embree" => Backend::Embree,
                _ => Backend::Brute,
            })
            .collect();
    }
    let log = |line: &str| {
        if !quiet {
            eprintln!("{line}");
        }
    };
    let report = bench::run(&settings, &log).map_err(|e| match e {
        BenchError::TooLarge(_) | BenchError::BadSettings(_) | BenchError::OutOfMemory(_) => {
            usage(e.to_string())
        }
        other => internal(other.to_string()),
    })?;
    if json {
        say!(
            "{}",
            serde_json::to_string_pretty(&report).map_err(|e| internal(e.to_string()))?
        );
    } else {
        print!("{}", bench::format_table(&report));
    }
    Ok(())
}

/// The most samples per pixel `--reference-spp` takes: 2^20 per half is days of rendering
/// for the smallest sweep; more is a typo.
pub(crate) const MAX_REFERENCE_SPP: u32 = 1 << 20;

/// What `beamrad sweep` does: everything, only the report, only the reference, or measure
/// the kept renders against the reference again.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) enum SweepMode {
    Run,
    ReportOnly,
    ReferenceOnly,
    Rescore,
}

impl SweepMode {
    /// From the three flags, which clap keeps apart.
    pub(crate) fn of(report_only: bool, reference_only: bool, rescore: bool) -> SweepMode {
        match (report_only, reference_only, rescore) {
            (true, _, _) => SweepMode::ReportOnly,
            (_, true, _) => SweepMode::ReferenceOnly,
            (_, _, true) => SweepMode::Rescore,
            _ => SweepMode::Run,
        }
    }
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn cmd_sweep(
    scene_path: &Path,
    source_args: &SourceArgs,
    reference: Option<PathBuf>,
    preset: &str,
    out: Option<PathBuf>,
    seeds: Option<u32>,
    reference_spp: Option<u32>,
    threads: Option<usize>,
    mode: SweepMode,
    quiet: bool,
) -> Result<(), Failure> {
    use beamrad::sweep::{self, Preset, SceneSource, SweepError, SweepOptions};
    let to_failure = |e: SweepError| match e {
        SweepError::Scene(_)
        | SweepError::Image(_)
        | SweepError::Compare(_)
        | SweepError::Reference(_) => usage(e.to_string()),
        other => internal(other.to_string()),
    };
    let preset: Preset = preset.parse().map_err(usage)?;
    if seeds == Some(0) {
        return Err(usage("--seeds must be at least 1"));
    }
    if threads == Some(0) {
        return Err(usage("--threads must be at least 1"));
    }
    if let Some(n) = reference_spp {
        if !(1..=MAX_REFERENCE_SPP).contains(&n) {
            return Err(usage(format!(
                "--reference-spp {n}: must be in 1..={MAX_REFERENCE_SPP}"
            )));
        }
        if reference.is_some() {
            return Err(usage(
                "--reference-spp sets the samples of a reference the sweep renders; with \
                 --reference it renders none",
            ));
        }
    }
    if let Some(r) = &reference {
        if !r.is_file() {
            return Err(usage(format!("--reference {}: no such file", r.display())));
        }
    }
    // Built here rather than by `SceneSource::load` so that a Mitsuba scene's `-D`
    // parameters reach every configuration (as base overrides, `$name=value`).
    let text = std::fs::read_to_string(scene_path).map_err(|e| {
        usage(format!(
            "{}: cannot read the scene file: {e}",
            scene_path.display()
        ))
    })?;
    if let Some(f) = source_args.format() {
        let detected = Format::detect(scene_path, &text);
        if f != detected {
            return Err(usage(format!(
                "{}: sweep reads this file as {} (by its name or content); --format {} needs a \
                 file named .{}",
                scene_path.display(),
                detected.name(),
                f.name(),
                if f == Format::Toml { "toml" } else { "xml" }
            )));
        }
    }
    let source = SceneSource {
        path: scene_path.to_path_buf(),
        text,
        base: source_args.defines()?,
    };
    let scene = source.scene(&[]).map_err(|e| usage(e.to_string()))?;
    let out = out.unwrap_or_else(|| {
        let stem = scene_path
            .file_stem()
            .map_or_else(|| "scene".into(), |s| s.to_string_lossy().into_owned());
        PathBuf::from(format!("sweep-{stem}"))
    });
    if mode == SweepMode::ReportOnly {
        if !out.join("sweep.csv").is_file() {
            return Err(usage(format!(
                "--report-only: {} has no sweep.csv",
                out.display()
            )));
        }
        let cx = sweep::ReportContext::new(
            scene_path,
            &scene,
            preset.name(),
            sweep::reference::describe_cached(&out)
                .unwrap_or_else(|| format!("that of the sweep in `{}`", out.display())),
            threads,
        );
        sweep::regenerate(&out, &cx).map_err(to_failure)?;
        if !quiet {
            eprintln!("sweep: rewrote {}/sweep.md and sweep.png", out.display());
        }
        return Ok(());
    }
    let chatty = !quiet && std::io::stderr().is_terminal();
    let log = |s: &str| {
        if chatty {
            eprintln!("{s}");
        }
    };
    let (width, height) = preset.size(&scene);
    let reference_spp = reference_spp.unwrap_or_else(|| preset.reference_spp(&scene));
    let options = RenderOptions {
        threads,
        ..Default::default()
    };
    // The reference cached in the output folder (rendered, or completed, if it is not there).
    let cached_reference = || {
        sweep::reference::cached_reference(
            &source,
            &out,
            width,
            height,
            reference_spp,
            &options,
            &log,
        )
    };
    if mode == SweepMode::ReferenceOnly {
        std::fs::create_dir_all(&out)
            .map_err(|e| usage(format!("--out {}: cannot create it: {e}", out.display())))?;
        let r = cached_reference().map_err(to_failure)?;
        if let (Some(n), false) = (r.noise, quiet) {
            say!(
                "reference: {} ({}x{}, {} samples per pixel in two halves), its own relMSE {:.3e}",
                r.path.display(),
                width,
                height,
                n.spp,
                n.relmse
            );
        }
        return Ok(());
    }
    if mode == SweepMode::Rescore {
        if !out.join("sweep.csv").is_file() {
            return Err(usage(format!(
                "--rescore: {} has no sweep.csv",
                out.display()
            )));
        }
        let r = match &reference {
            Some(path) => sweep::Reference::given(path),
            None => cached_reference(),
        }
        .map_err(to_failure)?;
        let cx =
            sweep::ReportContext::new(scene_path, &scene, preset.name(), r.describe(), threads);
        let rows = sweep::rescore(&out, &r, &cx).map_err(to_failure)?;
        if !quiet {
            eprintln!(
                "sweep: measured {} renders against {}; rewrote {}/sweep.csv, sweep.md, sweep.png and renders/reference.png",
                rows.iter().filter(|r| r.ok()).count(),
                r.describe(),
                out.display()
            );
        }
        return Ok(());
    }
    let radius = sweep::typical_radius(&source, threads).map_err(to_failure)?;
    let configs = preset.configs(&scene, seeds.unwrap_or(preset.default_seeds()), radius);
    let on_row = |r: &sweep::Row, i: usize, n: usize| {
        if chatty {
            eprintln!(
                "[{i}/{n}] {} seed {}: {:.2} s, relMSE {:.3e}, {}",
                r.group(),
                r.seed,
                r.seconds_total,
                r.relmse,
                r.status
            );
        }
    };
    let options = SweepOptions {
        out_dir: out,
        width,
        height,
        reference_spp,
        reference,
        threads,
        preset: preset.name().to_string(),
        keep_renders: true,
        on_row: Some(&on_row),
        log: Some(&log),
    };
    let start = std::time::Instant::now();
    let outcome = sweep::run(&source, &configs, &options).map_err(to_failure)?;
    if !quiet {
        let failed = outcome.rows.iter().filter(|r| !r.ok()).count();
        eprintln!(
            "sweep: {} renders ({failed} failed) in {:.1} s; wrote {}, {} and {}",
            outcome.rows.len(),
            start.elapsed().as_secs_f64(),
            outcome.csv.display(),
            outcome.markdown.display(),
            outcome.plot.display()
        );
    }
    Ok(())
}
