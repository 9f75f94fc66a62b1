//! `beamrad sweep`: error against run time over a sweep of estimators, backends and settings,
//! against a `path` reference whose own noise is known.
//!
//! A sweep is a list of [`Config`]s (a [`Preset`] makes one, a test may make its own). Each is
//! applied to the scene file as `--set` overrides, so each is validated like the file: a bad
//! one fails alone, with its reason in its CSV row. Configurations that share photon maps
//! (same photon count, seed, and for the beam estimate the same radii and backend) share one
//! [`Prepared`] scene: the maps are built once and each row counts their build time whole, as
//! its own render would. A progressive configuration (`passes > 0`) is one progressive render
//! ([`crate::progressive`], its photon maps its own) that gives a row at each of its
//! [`checkpoints`](config::checkpoints): the running mean's error after that many passes, at
//! the time the render had taken by then. Rows are appended and flushed to `sweep.csv` as they
//! finish;
//! `sweep.md` and `sweep.png` are rewritten after every configuration's last seed and at the
//! end, from the rows alone ([`regenerate`] does the same from a CSV on disk).

mod config;
pub mod plot;
pub mod reference;
pub mod report;

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::time::Instant;

pub use config::{checkpoints, Config, Preset};
pub use reference::{Reference, ReferenceNoise};
pub use report::{ReportContext, Row};

use crate::compare::{compare, CompareError};
use crate::estimate::conventional::Conventional;
use crate::estimate::photon_path::{photon_path_radiance, SurfaceShading};
use crate::image::{Crop, Image, ImageError};
use crate::plan::Plan;
use crate::progressive::{self, Budget};
use crate::render::{
    build_cache, check_march, render_pixels, Prepared, RenderError, RenderOptions,
};
use crate::scene::{EstimatorKind, Override, Scene, SceneError};

/// Why a sweep as a whole could not run (a single configuration's failure is only a row).
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("{0}")]
    Scene(#[from] SceneError),
    #[error("{0}")]
    Image(#[from] ImageError),
    #[error("{0}")]
    Render(#[from] RenderError),
    #[error("{0}")]
    Compare(#[from] CompareError),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("reference: {0}")]
    Reference(String),
    #[error("{0}")]
    Csv(String),
    #[error("plot: {0}")]
    Plot(String),
    #[error("the sweep has no configurations")]
    Empty,
}

impl SweepError {
    fn io(path: &Path, source: std::io::Error) -> SweepError {
        SweepError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// A scene file's text and path: every configuration re-parses it with its overrides.
#[derive(Clone, Debug)]
pub struct SceneSource {
    pub path: PathBuf,
    pub text: String,
    /// Applied before every configuration's own (e.g. the sweep's image size).
    pub base: Vec<Override>,
}

impl SceneSource {
    /// Reads the scene file and checks that it parses.
    pub fn load(path: &Path) -> Result<SceneSource, SweepError> {
        // The same error as `scene::load` gives: a scene that cannot be read is bad input.
        let text = std::fs::read_to_string(path).map_err(|e| SceneError {
            file: path.to_path_buf(),
            location: None,
            key: String::new(),
            reason: format!("cannot read the scene file: {e}"),
        })?;
        let source = SceneSource {
            path: path.to_path_buf(),
            text,
            base: Vec::new(),
        };
        source.scene(&[])?;
        Ok(source)
    }

    /// The scene with the base overrides, then `overrides`.
    pub fn scene(&self, overrides: &[Override]) -> Result<Scene, SceneError> {
        let all: Vec<Override> = self.base.iter().chain(overrides).cloned().collect();
        crate::scene::parse_str(&self.text, &self.path, &all)
    }
}

/// Called with each finished row and its configuration's position `(i, n)` in the sweep (a
/// progressive configuration's rows share theirs).
pub type RowFn<'a> = dyn Fn(&Row, usize, usize) + Sync + 'a;

/// How to run a sweep.
pub struct SweepOptions<'a> {
    /// Where `sweep.csv`, `sweep.md`, `sweep.png`, the cached reference and the renders go.
    pub out_dir: PathBuf,
    /// Image size of every render.
    pub width: u32,
    pub height: u32,
    /// Samples per pixel of each half of the `path` reference (when none is given).
    pub reference_spp: u32,
    /// A reference image to use instead of rendering one (its noise is then unknown).
    pub reference: Option<PathBuf>,
    /// Worker threads; `None` = all cores.
    pub threads: Option<usize>,
    /// Preset name for the report (`custom` for a hand-made list).
    pub preset: String,
    /// Write every render (and the reference) to `out_dir/renders/` as EXR and PNG, for
    /// side-by-side images.
    pub keep_renders: bool,
    /// Called with each finished row and its configuration's position `(i, n)`.
    pub on_row: Option<&'a RowFn<'a>>,
    /// Called with progress lines (the reference's halves, warnings).
    pub log: Option<&'a (dyn Fn(&str) + Sync)>,
}

/// What a sweep wrote.
#[derive(Clone, Debug)]
pub struct SweepOutcome {
    pub rows: Vec<Row>,
    pub csv: PathBuf,
    pub markdown: PathBuf,
    pub plot: PathBuf,
    pub reference: Reference,
}

/// The median adaptive photon radius of `source` at its own settings (beam estimate, bbh):
/// the scale of the presets' fixed-radius points. 0 when the scene stores no volume photons.
pub fn typical_radius(source: &SceneSource, threads: Option<usize>) -> Result<f32, SweepError> {
    let scene = source.scene(&[
        Override {
            key: "integrator.estimator".into(),
            value: "\"beam\"".into(),
        },
        Override {
            key: "integrator.radius".into(),
            value: "0.0".into(),
        },
        Override {
            key: "integrator.surface_photons".into(),
            value: "0".into(),
        },
    ])?;
    let options = RenderOptions {
        threads,
        ..Default::default()
    };
    let prepared = Prepared::new(scene, &options)?;
    let mut radii: Vec<f32> = prepared
        .maps()
        .and_then(|m| m.discs.as_ref())
        .map(|d| d.radii.clone())
        .unwrap_or_default();
    if radii.is_empty() {
        return Ok(0.0);
    }
    let mid = radii.len() / 2;
    let (_, median, _) = radii.select_nth_unstable_by(mid, f32::total_cmp);
    Ok(*median)
}

/// The sweep compares estimators by CPU seconds (both run on the same threads; on a shared
/// machine wall time moves far more).
pub use crate::stats::process_cpu_seconds;

/// Photon maps shared by the configurations that agree on everything the build reads.
fn map_key(c: &Config) -> String {
    match c.estimator {
        EstimatorKind::Beam => format!(
            "beam {} N={} k={} r={} seed={}",
            c.backend.name(),
            c.volume_photons,
            c.k,
            c.radius,
            c.seed
        ),
        // The march's occupancy boxes grow by the search radius or the k-NN reach.
        _ => format!(
            "conventional N={} k={} r={} seed={}",
            c.volume_photons, c.k, c.radius, c.seed
        ),
    }
}

/// The last built photon maps and what building them cost.
struct Cached {
    key: String,
    prepared: Prepared,
    seconds_build: f64,
    cpu_build: f64,
}

/// Renders one configuration (building its maps, or reusing the cached ones).
fn render_config(
    source: &SceneSource,
    config: &Config,
    options: &RenderOptions,
    cache: &mut Option<Cached>,
) -> Result<(Image, [f64; 4]), String> {
    let scene = source
        .scene(&config.overrides())
        .map_err(|e| format!("invalid: {e}"))?;
    let key = map_key(config);
    if cache.as_ref().map(|c| &c.key) != Some(&key) {
        *cache = None;
        let (t, cpu) = (Instant::now(), process_cpu_seconds());
        // A ray-marching row gathers its irradiance cache with its own step, at render time
        // (below), so the shared maps are built without one.
        let mut build = scene.clone();
        if build.integrator.estimator == EstimatorKind::Conventional {
            build.integrator.irradiance_cache = 0.0;
        }
        let prepared = Prepared::new(build, options).map_err(|e| format!("error: {e}"))?;
        *cache = Some(Cached {
            key,
            prepared,
            seconds_build: t.elapsed().as_secs_f64(),
            cpu_build: process_cpu_seconds() - cpu,
        });
    }
    let cached = cache.as_ref().expect("just built");
    let (t, cpu) = (Instant::now(), process_cpu_seconds());
    let image = match scene.integrator.estimator {
        // The cached maps may have been built for another step or k; marching reads both
        // at render time only, so render with this configuration's values.
        EstimatorKind::Conventional => {
            let p = &cached.prepared;
            let i = &scene.integrator;
            let est = Conventional::of(i);
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(p.threads())
                .build()
                .map_err(|e| format!("error: {e}"))?;
            let maps = p.maps().ok_or("error: no photon maps were built")?;
            check_march(&scene, p.world(), maps, p.threads())
                .map_err(|e| format!("refused: {e}"))?;
            let cache = if Plan::new(&scene).runs("irradiance_cache") {
                let built = pool.install(|| build_cache(&scene, p.world(), maps, options));
                Some(built.map_err(|_| "error: cancelled".to_string())?.0)
            } else {
                None
            };
            let max_depth = scene.render.max_depth;
            let shading = SurfaceShading::of(i).with_cache(cache.as_ref());
            pool.install(|| {
                render_pixels(&scene, scene.render.spp, options, |ray, sampler, c| {
                    photon_path_radiance(p.world(), maps, &est, ray, max_depth, shading, sampler, c)
                })
            })
            .map_err(|e| format!("error: {e}"))?
            .0
        }
        _ => {
            cached
                .prepared
                .render(options)
                .map_err(|e| format!("error: {e}"))?
                .image
        }
    };
    Ok((
        image,
        [
            cached.seconds_build,
            t.elapsed().as_secs_f64(),
            cached.cpu_build,
            process_cpu_seconds() - cpu,
        ],
    ))
}

/// One checkpoint of a progressive render: the running mean after `passes` passes, and the
/// wall and CPU seconds the render had taken by then.
struct Checkpoint {
    passes: u32,
    image: Image,
    seconds: f64,
    cpu_seconds: f64,
}

/// Renders the progressive configuration `config` (its `passes` passes, from pass 0),
/// pushing the running mean at each of its [`checkpoints`] onto `reached` as the passes
/// finish, so that a failure (the status returned) keeps those before it.
fn render_progressive(
    source: &SceneSource,
    config: &Config,
    options: &RenderOptions,
    reached: &mut Vec<Checkpoint>,
) -> Result<(), String> {
    let scene = source
        .scene(&config.overrides())
        .map_err(|e| format!("invalid: {e}"))?;
    let marks = checkpoints(config.passes);
    let budget = Budget {
        passes: Some(config.passes),
        ..Default::default()
    };
    let crop = Crop::full(scene.render.width, scene.render.height);
    let cpu_start = process_cpu_seconds();
    // The render's clock runs on while the image is copied here: the later checkpoints'
    // times leave out what the earlier ones took.
    let (mut aside, mut cpu_aside) = (0.0f64, 0.0f64);
    let mut on_pass = |report: &progressive::PassReport| {
        let passes = report.state.passes();
        if !marks.contains(&passes) {
            return;
        }
        let (t, cpu) = (Instant::now(), process_cpu_seconds());
        reached.push(Checkpoint {
            passes,
            image: report.state.accumulator.image(),
            seconds: report.state.seconds - aside,
            cpu_seconds: cpu - cpu_start - cpu_aside,
        });
        aside += t.elapsed().as_secs_f64();
        cpu_aside += process_cpu_seconds() - cpu;
    };
    progressive::render(&scene, crop, &budget, None, options, &mut on_pass)
        .map(|_| ())
        .map_err(|e| match e {
            RenderError::Settings(_) => format!("refused: {e}"),
            _ => format!("error: {e}"),
        })
}

/// The panic payload as text (a configuration that panics fails alone).
fn panic_message(p: Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// Per-pixel-channel variance over the images of one group, and in relMSE's weighting.
fn group_variance(images: &[Image], reference: &Image) -> (f64, f64) {
    let n = images.len();
    if n < 2 {
        return (f64::NAN, f64::NAN);
    }
    let (mut var, mut rel) = (0.0f64, 0.0f64);
    for (p, r) in reference.pixels.iter().enumerate() {
        for c in 0..3 {
            let xs = images.iter().map(|im| im.pixels[p][c] as f64);
            let mean = xs.clone().sum::<f64>() / n as f64;
            let v = xs.map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1) as f64;
            var += v;
            let rr = r[c] as f64;
            rel += v / (rr * rr + 1e-2);
        }
    }
    let m = (reference.pixels.len() * 3).max(1) as f64;
    (var / m, rel / m)
}

/// Measures `image` against `reference` into `row`'s errors and marks it `ok`; the status
/// of the failure otherwise.
fn score(row: &mut Row, image: &Image, reference: &Image) -> Result<(), String> {
    match compare(image, reference, None) {
        Ok(e) if e.rmse.is_finite() && e.relmse.is_finite() => {
            row.rmse = e.rmse;
            row.relmse = e.relmse;
            row.mae = e.mae;
            row.bias = e.relative_bias;
            row.status = "ok".into();
            Ok(())
        }
        Ok(_) => Err("error: non-finite error against the reference".into()),
        Err(e) => Err(format!("error: {e}")),
    }
}

/// Splits the error of `row`'s group (`row`, the last of its group, and the earlier rows of
/// its group in `rows`, whose renders are `images`) into variance over the seeds and bias²:
/// the measured MSE holds the reference's own variance too, so bias² is what remains.
fn split_error(row: &mut Row, rows: &[Row], images: &[Image], reference: &Reference) {
    let (var, rel_var) = group_variance(images, &reference.image);
    if var.is_nan() {
        return;
    }
    let ok: Vec<&Row> = rows
        .iter()
        .chain(std::iter::once(&*row))
        .filter(|r| r.ok() && r.group() == row.group())
        .collect();
    let n = ok.len() as f64;
    let mse = ok.iter().map(|r| r.rmse * r.rmse).sum::<f64>() / n;
    let rel = ok.iter().map(|r| r.relmse).sum::<f64>() / n;
    row.variance = var;
    row.bias2 = mse - var - reference.noise.map_or(0.0, |n| n.mse);
    row.rel_variance = rel_var;
    row.rel_bias2 = rel - rel_var - reference.noise.map_or(0.0, |n| n.relmse);
}

/// Measures the renders a sweep kept (`dir/renders/<stem>.exr`) against `reference` again
/// and rewrites `sweep.csv`, `sweep.md` and `sweep.png`: the errors, their split and the
/// reference's noise are new, the times those measured. This is how a sweep's rows gain a
/// reference built after them (a longer one, over several runs): the renders are not made
/// again. A row that had failed stays as it was. `renders/reference.png`, when the sweep kept
/// its renders, becomes the new reference's, so figures made from that folder show it.
pub fn rescore(
    dir: &Path,
    reference: &Reference,
    cx: &ReportContext,
) -> Result<Vec<Row>, SweepError> {
    let csv = dir.join("sweep.csv");
    let old = report::read_csv(&csv)?;
    let size = (reference.image.width, reference.image.height);
    let mut rows: Vec<Row> = Vec::with_capacity(old.len());
    // A group's rows are next to each other, but for a progressive render's checkpoints,
    // whose seeds take turns: each group is split at its last row.
    let last_of_group: HashMap<String, usize> = old
        .iter()
        .enumerate()
        .map(|(i, r)| (r.group(), i))
        .collect();
    let mut images: HashMap<String, Vec<Image>> = HashMap::new();
    for (i, mut row) in old.iter().cloned().enumerate() {
        if row.ok() {
            if (row.width, row.height) != size {
                return Err(SweepError::Reference(format!(
                    "{}: its renders are {}x{}, the reference {}x{}",
                    csv.display(),
                    row.width,
                    row.height,
                    size.0,
                    size.1
                )));
            }
            let path = dir.join("renders").join(format!("{}.exr", row.file_stem()));
            let image = Image::read(&path)?;
            score(&mut row, &image, &reference.image)
                .map_err(|e| SweepError::Reference(format!("{}: {e}", path.display())))?;
            row.ref_relmse_noise = reference.noise.map_or(f64::NAN, |n| n.relmse);
            images.entry(row.group()).or_default().push(image);
        }
        if last_of_group[&row.group()] == i {
            let group = images.remove(&row.group()).unwrap_or_default();
            split_error(&mut row, &rows, &group, reference);
        }
        rows.push(row);
    }
    report::write_atomically(&csv, report::csv_text(&rows).as_bytes())?;
    reference::record(dir, reference)?;
    let renders = dir.join("renders");
    if renders.is_dir() {
        reference.image.write(&renders.join("reference.png"))?;
    }
    write_reports(dir, cx, &rows)?;
    Ok(rows)
}

/// Rewrites `sweep.md` and `sweep.png` from `rows`.
pub fn write_reports(
    dir: &Path,
    cx: &ReportContext,
    rows: &[Row],
) -> Result<(PathBuf, PathBuf), SweepError> {
    let md = dir.join("sweep.md");
    report::write_atomically(&md, report::markdown(cx, rows).as_bytes())?;
    let png = dir.join("sweep.png");
    plot::plot(&png, &cx.scene, rows)?;
    Ok((md, png))
}

/// Rewrites `sweep.md` and `sweep.png` in `dir` from its `sweep.csv` (e.g. after an
/// interrupted sweep).
pub fn regenerate(dir: &Path, cx: &ReportContext) -> Result<Vec<Row>, SweepError> {
    let rows = report::read_csv(&dir.join("sweep.csv"))?;
    write_reports(dir, cx, &rows)?;
    Ok(rows)
}

/// Runs `configs` on `source` (see the module documentation) and writes the three files.
pub fn run(
    source: &SceneSource,
    configs: &[Config],
    opts: &SweepOptions,
) -> Result<SweepOutcome, SweepError> {
    if configs.is_empty() {
        return Err(SweepError::Empty);
    }
    let dir = &opts.out_dir;
    std::fs::create_dir_all(dir).map_err(|e| SweepError::io(dir, e))?;
    let log = |s: &str| {
        if let Some(l) = opts.log {
            l(s)
        }
    };
    let render_options = RenderOptions {
        threads: opts.threads,
        ..Default::default()
    };
    let mut source = source.clone();
    let reference = match &opts.reference {
        Some(path) => Reference::given(path)?,
        None => reference::cached_reference(
            &source,
            dir,
            opts.width,
            opts.height,
            opts.reference_spp,
            &render_options,
            &log,
        )?,
    };
    // A given reference sets the size: every render must match it pixel for pixel.
    let (width, height) = (reference.image.width, reference.image.height);
    source.base.push(Override {
        key: "render.width".into(),
        value: width.to_string(),
    });
    source.base.push(Override {
        key: "render.height".into(),
        value: height.to_string(),
    });
    let defaults = source.scene(&[])?;
    let cx = ReportContext::new(
        &source.path,
        &defaults,
        &opts.preset,
        reference.describe(),
        opts.threads,
    );
    reference::record(dir, &reference)?;
    let noise = reference.noise.map_or(f64::NAN, |n| n.relmse);
    let renders = dir.join("renders");
    if opts.keep_renders {
        std::fs::create_dir_all(&renders).map_err(|e| SweepError::io(&renders, e))?;
        reference.image.write(&renders.join("reference.png"))?;
    }

    // Seeds of one group next to each other (for its variance), groups sharing maps next to
    // each other (for the cache), in the caller's order otherwise.
    let mut order: Vec<usize> = (0..configs.len()).collect();
    order.sort_by_key(|&i| {
        let c = &configs[i];
        let first = configs
            .iter()
            .position(|d| d.group() == c.group())
            .unwrap_or(i);
        (first, i)
    });

    let csv_path = dir.join("sweep.csv");
    let mut csv = report::CsvWriter::create(&csv_path)?;
    let mut rows: Vec<Row> = Vec::new();
    let mut cache: Option<Cached> = None;
    let mut group_images: Vec<Image> = Vec::new();
    // A progressive configuration's renders over its seeds, by checkpoint.
    let mut checkpoint_images: BTreeMap<u32, Vec<Image>> = BTreeMap::new();
    let blank_row = |config: &Config| Row {
        estimator: config.estimator_label().into(),
        backend: config.backend_label().into(),
        volume_photons: config.volume_photons,
        k: config.k,
        radius: config.radius,
        step: config.step_label(),
        seed: config.seed,
        width,
        height,
        spp: defaults.render.spp,
        seconds_build: f64::NAN,
        seconds_render: f64::NAN,
        seconds_total: f64::NAN,
        cpu_seconds: f64::NAN,
        rmse: f64::NAN,
        relmse: f64::NAN,
        mae: f64::NAN,
        bias: f64::NAN,
        variance: f64::NAN,
        bias2: f64::NAN,
        rel_variance: f64::NAN,
        rel_bias2: f64::NAN,
        ref_relmse_noise: noise,
        status: String::new(),
        passes: 0,
    };
    let keep = |image: &Image, stem: &str| {
        if opts.keep_renders {
            for ext in ["exr", "png"] {
                if let Err(e) = image.write(&renders.join(format!("{stem}.{ext}"))) {
                    log(&format!("warning: {e}"));
                }
            }
        }
    };
    for (pos, &i) in order.iter().enumerate() {
        let config = &configs[i];
        let last_of_group = order
            .get(pos + 1)
            .map_or(true, |&j| configs[j].group() != config.group());
        let mut finished: Vec<Row> = Vec::new();
        if config.passes > 0 {
            // It builds its own photon maps pass by pass: the cached ones would only hold
            // memory meanwhile.
            cache = None;
            let mut reached = Vec::new();
            let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                render_progressive(&source, config, &render_options, &mut reached)
            }))
            .unwrap_or_else(|p| Err(format!("panic: {}", panic_message(p))));
            for c in reached {
                let mut row = Row {
                    passes: c.passes,
                    ..blank_row(config)
                };
                match score(&mut row, &c.image, &reference.image) {
                    Ok(()) => {
                        row.seconds_total = c.seconds;
                        row.cpu_seconds = c.cpu_seconds;
                        keep(&c.image, &row.file_stem());
                        checkpoint_images.entry(c.passes).or_default().push(c.image);
                    }
                    Err(status) => row.status = status,
                }
                finished.push(row);
            }
            if let Err(status) = outcome {
                finished.push(Row {
                    passes: config.passes,
                    status,
                    ..blank_row(config)
                });
            }
            if last_of_group {
                for row in &mut finished {
                    let images = checkpoint_images.get(&row.passes);
                    split_error(row, &rows, images.map_or(&[], Vec::as_slice), &reference);
                }
                checkpoint_images.clear();
            }
        } else {
            let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                render_config(&source, config, &render_options, &mut cache)
            }))
            .unwrap_or_else(|p| {
                cache = None;
                Err(format!("panic: {}", panic_message(p)))
            });
            let mut row = blank_row(config);
            match result {
                Ok((image, [build, render, cpu_build, cpu_render])) => {
                    match score(&mut row, &image, &reference.image) {
                        Ok(()) => {
                            row.seconds_build = build;
                            row.seconds_render = render;
                            row.seconds_total = build + render;
                            row.cpu_seconds = cpu_build + cpu_render;
                            keep(&image, &config.file_stem());
                            group_images.push(image);
                        }
                        Err(status) => row.status = status,
                    }
                }
                Err(status) => row.status = status,
            }
            if last_of_group {
                split_error(&mut row, &rows, &group_images, &reference);
                group_images.clear();
            }
            finished.push(row);
        }
        for row in finished {
            csv.append(&row)?;
            if let Some(f) = opts.on_row {
                f(&row, pos + 1, order.len());
            }
            rows.push(row);
        }
        if last_of_group && pos + 1 < order.len() {
            // Interim reports; a failure here must not stop the sweep (the final one reports).
            if let Err(e) = write_reports(dir, &cx, &rows) {
                log(&format!("warning: {e}"));
            }
        }
    }
    drop(cache);
    let (markdown, plot) = write_reports(dir, &cx, &rows)?;
    Ok(SweepOutcome {
        rows,
        csv: csv_path,
        markdown,
        plot,
        reference,
    })
}
