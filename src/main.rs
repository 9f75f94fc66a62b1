//! `beamrad`: the command line, a thin shell over the library (flags, progress, exit codes).
//! Exit codes: 0 success, 2 bad usage or bad input, 1 internal failure, 130 interrupted.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use clap::{Parser, Subcommand};

use beamrad::atomic_file::write_atomically;
use beamrad::compare::{compare, Crop};
use beamrad::farm::tiles::{self, Band, TileError, TileInfo};
use beamrad::image::{Image, ImageError, ImageFormat};
use beamrad::plan::Plan;
use beamrad::render::{render_region, Prepared, RenderError, RenderOptions};
use beamrad::scene::{self, Format, Loaded, Override};

/// `println!` for a command's output on stdout, except that a closed pipe (`beamrad compare a b
/// | head -1`) ends the output quietly: `println!` panics there, with a backtrace.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

#[derive(Parser)]
#[command(
    name = "beamrad",
    version,
    about = "Volumetric photon mapping with the beam radiance estimate"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene to an image.
    #[command(
        after_help = "Examples:\n  beamrad render scenes/smoky-box.toml -o box.exr\n  beamrad render scenes/smoky-box.toml --estimator path --spp 16 -o ref.exr --stats s.json\n  beamrad render scene.toml --set integrator.volume_photons=200000 --set medium.0.g=0.8 -o out.png\n  beamrad render scenes/smoky-box.toml --crop 256,0,512,256 -o tile-1-0.exr\n  beamrad render scenes/smoky-box.toml --tile 2/8 -o band-2.exr   (rows 2H/8 to 3H/8)\n  beamrad render scenes/smoky-box-mitsuba.xml -D spp=16 -o box.exr"
    )]
    Render {
        /// The scene file: beamrad TOML or Mitsuba XML (by extension, or --format).
        scene: PathBuf,
        #[command(flatten)]
        source: SourceArgs,
        /// Output image; the extension picks the format (.exr, .pfm, .hdr, .png, .jpg). Repeat
        /// to write several formats of one render. Default: the scene's name with .exr, in the
        /// current folder.
        #[arg(short = 'o', long = "output")]
        output: Vec<PathBuf>,
        /// Override integrator.estimator.
        #[arg(long, value_parser = ["beam", "conventional", "path", "analytic"])]
        estimator: Option<String>,
        /// Override any scene key by its dotted path, e.g. medium.0.g=0.8 (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Override render.spp (>= 1).
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
        spp: Option<u32>,
        /// Override render.seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Worker threads (default: all cores). The image does not depend on it.
        #[arg(long)]
        threads: Option<usize>,
        /// Write render statistics as JSON.
        #[arg(long)]
        stats: Option<PathBuf>,
        /// Print nothing but errors.
        #[arg(long, short = 'q')]
        quiet: bool,
        /// Render only the pixels [X0, X1) x [Y0, Y1) of the image, into an image of that
        /// size holding exactly the full render's values there (tiles rendered apart
        /// assemble into the full image, bit for bit).
        #[arg(long, value_name = "X0,Y0,X1,Y1")]
        crop: Option<String>,
        /// Render from the photon maps, radii, disc hierarchy and irradiance cache of a maps
        /// file written by `beamrad prepare` for this scene and settings, instead of tracing
        /// them: the image is bit-identical.
        #[arg(long, value_name = "MAPS.bpm")]
        maps: Option<PathBuf>,
        /// Render only the I-th (from 0) of N horizontal bands of the image: the rows
        /// [floor(I*H/N), floor((I+1)*H/N)) across the full width, as a --crop.
        #[arg(long, value_name = "I/N", conflicts_with = "crop")]
        tile: Option<String>,
    },
    /// Trace a scene's photon maps once and write them, with everything else a render reuses
    /// across pixels, to a maps file for `render --maps` (tiles on a render farm).
    #[command(
        after_help = "The file holds the photon maps (kD-tree order), the photon radii, the disc hierarchy and the irradiance cache's records, with the scene's and the settings' fingerprints: `render --maps` refuses a file made for another scene, other settings (the samples per pixel may differ) or another build of beamrad, and a truncated or damaged one.\n\nExamples:\n  beamrad prepare scenes/smoky-box.toml -o box.bpm\n  beamrad render scenes/smoky-box.toml --maps box.bpm --crop 0,0,256,128 -o tile-0.exr\n  beamrad prepare scene.toml --set integrator.volume_photons=10000000 -o big.bpm --stats prepare.json"
    )]
    Prepare {
        /// The scene file: beamrad TOML or Mitsuba XML (by extension, or --format).
        scene: PathBuf,
        #[command(flatten)]
        source: SourceArgs,
        /// The maps file to write (conventionally .bpm).
        #[arg(short = 'o', long = "output", value_name = "MAPS.bpm")]
        output: PathBuf,
        /// Override integrator.estimator.
        #[arg(long, value_parser = ["beam", "conventional", "path", "analytic"])]
        estimator: Option<String>,
        /// Override any scene key by its dotted path (repeatable): the renders from the
        /// file must use the same settings.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Override render.seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Worker threads (default: all cores). The file does not depend on it.
        #[arg(long)]
        threads: Option<usize>,
        /// Write the photon stages' statistics as JSON.
        #[arg(long)]
        stats: Option<PathBuf>,
        /// Print nothing but errors.
        #[arg(long, short = 'q')]
        quiet: bool,
    },
    /// Put tiles of one render (from render --crop or --tile) together into the full image.
    #[command(
        after_help = "Each tile says where it belongs: an EXR in its data and display windows and its beamrad:render_id attribute, any other format in the sidecar OUT.tile.json that render writes beside it. The tiles must be of one render (the same scene, settings, samples, seed and beamrad version) and hold every pixel exactly once; the output's pixels are then bit for bit those of the full render.\n\nExamples:\n  beamrad assemble band-*.exr -o full.exr\n  beamrad assemble tile-0.pfm tile-1.pfm tile-2.pfm -o full.pfm -o full.png"
    )]
    Assemble {
        /// The tiles (EXR, or PFM, HDR, PNG, JPEG with their .tile.json sidecars).
        #[arg(required = true)]
        tiles: Vec<PathBuf>,
        /// Output image; the extension picks the format (.exr, .pfm, .hdr, .png, .jpg).
        /// Repeat to write several formats.
        #[arg(short = 'o', long = "output", required = true)]
        output: Vec<PathBuf>,
        /// Print nothing but errors.
        #[arg(long, short = 'q')]
        quiet: bool,
    },
    /// Validate a scene and print what a render would do.
    #[command(
        after_help = "Examples:\n  beamrad info scenes/smoky-box.toml\n  beamrad info scenes/smoky-box-mitsuba.xml   (also lists how each XML element was read)"
    )]
    Info {
        /// The scene file: beamrad TOML or Mitsuba XML (by extension, or --format).
        scene: PathBuf,
        #[command(flatten)]
        source: SourceArgs,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
    /// Print the error of TEST against REFERENCE (RMSE, relMSE, MAE, max absolute error).
    #[command(
        after_help = "Examples:\n  beamrad compare beam.exr reference.exr\n  beamrad compare beam.exr reference.exr --json --crop 0,0,64,64"
    )]
    Compare {
        test: PathBuf,
        reference: PathBuf,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Compare only the pixels [X0, X1) x [Y0, Y1).
        #[arg(long, value_name = "X0,Y0,X1,Y1")]
        crop: Option<String>,
    },
    /// Time the photon-disc hierarchy build and the beam gather of each backend.
    #[command(
        after_help = "Times each backend on a fixed synthetic workload (volume photons of the built-in smoky box, 64x64 camera rays) and prints one row per backend and photon count. brute runs only up to 200000 photons.\n\nExamples:\n  beamrad bench\n  beamrad bench --photons 200000 --backend bbh --backend embree --json\n  beamrad bench --photons 1000000 --threads 1"
    )]
    Bench {
        /// Volume photons (repeatable; default 1e4, 1e5, 1e6, 1e7).
        #[arg(long)]
        photons: Vec<usize>,
        /// Backend to time (repeatable; default all three).
        #[arg(long, value_parser = ["bbh", "embree", "brute"])]
        backend: Vec<String>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Print the rows as JSON.
        #[arg(long)]
        json: bool,
        /// Camera rays per image side (default 64).
        #[arg(long, default_value_t = 64)]
        resolution: u32,
        /// Print nothing but the result and errors.
        #[arg(long, short = 'q')]
        quiet: bool,
    },
    /// Render a scene over a sweep of estimators, backends and settings; report error
    /// against run time (sweep.csv, sweep.md, sweep.png in the output folder).
    #[command(
        after_help = "Without --reference, a reference is rendered in two halves (to estimate its own noise) and cached in the output folder: `analytic` (quadrature) for scenes it can render, `path` otherwise.\n\nExamples:\n  beamrad sweep scenes/lighthouse.toml --preset quick --out sweep-lighthouse\n  beamrad sweep scenes/smoky-box.toml --preset full --seeds 4 --out sweep-box\n  beamrad sweep scenes/foggy-street.toml --preset paper --out paper-street\n  beamrad sweep scenes/smoky-box.toml --reference ref.exr --out sweep-box"
    )]
    Sweep {
        /// The scene file: beamrad TOML or Mitsuba XML (by extension, or --format).
        scene: PathBuf,
        #[command(flatten)]
        source: SourceArgs,
        /// Reference image (EXR/PFM/HDR) to compare with; its size sets the renders' size.
        #[arg(long)]
        reference: Option<PathBuf>,
        /// quick: 160 pixels wide, 2 seeds; full: 320 wide, 3 seeds, more settings; paper:
        /// 1024 wide, 3 seeds, beam and ray marching on identical photon maps (hours).
        #[arg(long, default_value = "quick", value_parser = ["quick", "full", "paper"])]
        preset: String,
        /// Output folder (created). Default: sweep-<scene name>.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Seeds per configuration (default: 2 for quick, 3 for full and paper).
        #[arg(long)]
        seeds: Option<u32>,
        /// Samples per pixel of each half of the rendered reference (default: the preset's,
        /// 4 or 8 times the scene's path_spp and at least 1024 or 4096). The report says how
        /// far the reference resolves the rows, so a reader sees what fewer samples cost.
        #[arg(long)]
        reference_spp: Option<u32>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Render nothing: rewrite sweep.md and sweep.png from the output folder's sweep.csv
        /// (of an interrupted sweep, or after an update of the report).
        #[arg(long)]
        report_only: bool,
        /// Render nothing but the reference (or what is missing of it) into the output folder,
        /// and stop. It is rendered in pieces of minutes, each kept as it is done, so a long
        /// reference can be built over several runs: the sweep then finds it cached.
        #[arg(long, conflicts_with_all = ["reference", "report_only"])]
        reference_only: bool,
        /// Render nothing but what the reference lacks: measure the renders the sweep kept in
        /// the output folder (renders/*.exr) again, against the reference of --reference-spp
        /// samples (or --reference), and rewrite sweep.csv, sweep.md, sweep.png and
        /// renders/reference.png. The times stay those measured; the errors are new.
        #[arg(long, conflicts_with_all = ["report_only", "reference_only"])]
        rescore: bool,
        /// Print nothing but errors.
        #[arg(long, short = 'q')]
        quiet: bool,
    },
    /// Render a scene on a cluster's batch system, in tiles (docs/farm.md).
    Farm {
        #[command(subcommand)]
        scheduler: FarmScheduler,
    },
}

#[derive(Subcommand)]
enum FarmScheduler {
    /// Submit a render to Slurm: a job tracing the photon maps once, an array job rendering
    /// one band of the image per task from them, and a job assembling the bands.
    #[command(
        after_help = "The scene (and every file it loads), the maps file, the work folder and this beamrad binary must be at the same path on every node: the job scripts hold absolute paths. A task that exits with code 1 (an internal failure) is run again, up to --retries times; code 2 (bad input) is not.\n\nExamples:\n  beamrad farm slurm scenes/smoky-box.toml --tiles 16 -o /shared/box.exr --partition batch --time 1:00:00 --wait\n  beamrad farm slurm scene.toml --tiles 64 -o /shared/out.exr --maps /shared/scene.bpm --mem 16G --cpus-per-task 8\n  beamrad farm slurm scene.xml -D spp=256 --tiles 8 -o /shared/out.exr --dry-run"
    )]
    Slurm {
        /// The scene file: beamrad TOML or Mitsuba XML (by extension, or --format).
        scene: PathBuf,
        #[command(flatten)]
        source: SourceArgs,
        /// Override any scene key by its dotted path (repeatable); every job reads the same.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Horizontal bands of the image, one array task each (at most its height in pixels).
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
        tiles: u32,
        /// The assembled image; the extension picks the format.
        #[arg(short = 'o', long = "output")]
        output: PathBuf,
        /// The photon-maps file: used as it is if it exists (no prepare job), else the prepare
        /// job writes it there. Default: maps.bpm in the work folder, traced anew.
        #[arg(long)]
        maps: Option<PathBuf>,
        /// Where the job scripts, tiles/ and logs/ go. Default: OUT's folder/OUT's stem-farm.
        #[arg(long, value_name = "DIR")]
        work_dir: Option<PathBuf>,
        /// Slurm partition of every job (sbatch -p).
        #[arg(long)]
        partition: Option<String>,
        /// Time limit of every job (sbatch -t), e.g. 30, 2:00:00, 1-00:00:00.
        #[arg(long)]
        time: Option<String>,
        /// Memory of every job (sbatch --mem), e.g. 4000M, 16G.
        #[arg(long)]
        mem: Option<String>,
        /// CPUs of every job (sbatch -c); a render uses all it is given.
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
        cpus_per_task: Option<u32>,
        /// Runs of a tile again after it exits with code 1.
        #[arg(long, default_value_t = 2)]
        retries: u32,
        /// Wait for the assembled image; exit 1 naming each failed tile's job if there is none.
        #[arg(long)]
        wait: bool,
        /// Write the scripts and print the sbatch commands without running them.
        #[arg(long, conflicts_with = "wait")]
        dry_run: bool,
        /// Print nothing but errors.
        #[arg(long, short = 'q')]
        quiet: bool,
    },
}

/// How to read the scene file: its format and a Mitsuba scene's parameters.
#[derive(clap::Args)]
struct SourceArgs {
    /// The scene format: toml or mitsuba (default: by the extension, .toml or .xml, else by
    /// the content).
    #[arg(long, value_name = "FORMAT", value_parser = ["toml", "mitsuba"])]
    format: Option<String>,
    /// Set a Mitsuba scene parameter ($name in the XML), as Mitsuba's own -D (repeatable).
    #[arg(short = 'D', value_name = "NAME=VALUE")]
    define: Vec<String>,
}

impl SourceArgs {
    fn format(&self) -> Option<Format> {
        self.format.as_deref().and_then(|f| f.parse().ok())
    }

    /// `-D name=value` as the `$name` overrides the scene readers take.
    fn defines(&self) -> Result<Vec<Override>, Failure> {
        self.define
            .iter()
            .map(|d| match d.split_once('=') {
                Some((k, v)) if !k.trim().is_empty() => Ok(Override {
                    key: format!("${}", k.trim()),
                    value: v.to_string(),
                }),
                _ => Err(usage(format!(
                    "-D {d}: expected NAME=VALUE, e.g. -D spp=16"
                ))),
            })
            .collect()
    }
}

/// A failure with its exit code.
struct Failure {
    code: u8,
    message: String,
}

fn usage(message: impl Into<String>) -> Failure {
    Failure {
        code: 2,
        message: message.into(),
    }
}

fn internal(message: impl Into<String>) -> Failure {
    Failure {
        code: 1,
        message: message.into(),
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    let result = match cli.command {
        Command::Render {
            scene,
            source,
            output,
            estimator,
            set,
            spp,
            seed,
            threads,
            stats,
            quiet,
            crop,
            maps,
            tile,
        } => source.defines().and_then(|mut o| {
            o.extend(render_overrides(&set, estimator, spp, seed)?);
            let region = match (crop, tile) {
                (Some(c), _) => Region::Crop(parse_crop(&c)?),
                (None, Some(t)) => Region::Band(
                    t.parse()
                        .map_err(|e: TileError| usage(format!("--tile {t}: {e}")))?,
                    t,
                ),
                (None, None) => Region::Full,
            };
            cmd_render(
                &scene,
                source.format(),
                &o,
                output,
                threads,
                stats,
                quiet,
                region,
                maps.as_deref(),
            )
        }),
        Command::Prepare {
            scene,
            source,
            output,
            estimator,
            set,
            seed,
            threads,
            stats,
            quiet,
        } => source.defines().and_then(|mut o| {
            o.extend(render_overrides(&set, estimator, None, seed)?);
            cmd_prepare(&scene, source.format(), &o, &output, threads, stats, quiet)
        }),
        Command::Assemble {
            tiles,
            output,
            quiet,
        } => cmd_assemble(&tiles, &output, quiet),
        Command::Info { scene, source, set } => source.defines().and_then(|mut o| {
            o.extend(parse_overrides(&set)?);
            cmd_info(&scene, source.format(), &o)
        }),
        Command::Compare {
            test,
            reference,
            json,
            crop,
        } => cmd_compare(&test, &reference, json, crop.as_deref()),
        Command::Bench {
            photons,
            backend,
            threads,
            json,
            resolution,
            quiet,
        } => cmd_bench(photons, &backend, threads, json, resolution, quiet),
        Command::Sweep {
            scene,
            source,
            reference,
            preset,
            out,
            seeds,
            reference_spp,
            threads,
            report_only,
            reference_only,
            rescore,
            quiet,
        } => cmd_sweep(
            &scene,
            &source,
            reference,
            &preset,
            out,
            seeds,
            reference_spp,
            threads,
            SweepMode::of(report_only, reference_only, rescore),
            quiet,
        ),
        Command::Farm {
            scheduler:
                FarmScheduler::Slurm {
                    scene,
                    source,
                    set,
                    tiles,
                    output,
                    maps,
                    work_dir,
                    partition,
                    time,
                    mem,
                    cpus_per_task,
                    retries,
                    wait,
                    dry_run,
                    quiet,
                },
        } => source.defines().and_then(|mut overrides| {
            overrides.extend(parse_overrides(&set)?);
            let beamrad = std::env::current_exe()
                .map_err(|e| internal(format!("cannot find the running beamrad binary: {e}")))?;
            let request = beamrad::farm::slurm::Request {
                scene,
                format: source.format(),
                overrides,
                tiles,
                output,
                maps,
                work_dir,
                resources: beamrad::farm::slurm::Resources {
                    partition,
                    time,
                    mem,
                    cpus_per_task,
                },
                retries,
                beamrad,
            };
            cmd_farm_slurm(&request, wait, dry_run, quiet)
        }),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("error: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}

/// `--set` values, then the dedicated flags (which win, being more specific).
fn render_overrides(
    set: &[String],
    estimator: Option<String>,
    spp: Option<u32>,
    seed: Option<u64>,
) -> Result<Vec<Override>, Failure> {
    let mut overrides = parse_overrides(set)?;
    if let Some(e) = estimator {
        overrides.push(Override {
            key: "integrator.estimator".into(),
            value: format!("\"{e}\""),
        });
    }
    if let Some(s) = spp {
        overrides.push(Override {
            key: "render.spp".into(),
            value: s.to_string(),
        });
    }
    if let Some(s) = seed {
        overrides.push(Override {
            key: "render.seed".into(),
            value: s.to_string(),
        });
    }
    Ok(overrides)
}

fn parse_overrides(set: &[String]) -> Result<Vec<Override>, Failure> {
    set.iter()
        .map(|s| match s.split_once('=') {
            Some((k, v)) if !k.trim().is_empty() => Ok(Override {
                key: k.trim().to_string(),
                value: v.to_string(),
            }),
            _ => Err(usage(format!(
                "--set {s}: expected KEY=VALUE, e.g. --set integrator.k=32"
            ))),
        })
        .collect()
}

fn load_scene(
    path: &Path,
    format: Option<Format>,
    overrides: &[Override],
) -> Result<Loaded, Failure> {
    scene::read_file(path, format, overrides).map_err(|e| usage(e.to_string()))
}

/// A progress bar on stderr while a terminal is attached and not `--quiet`.
fn progress_bar(quiet: bool) -> Option<indicatif::ProgressBar> {
    if quiet || !std::io::stderr().is_terminal() {
        return None;
    }
    let bar = indicatif::ProgressBar::new(1);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix:>12} [{bar:40}] {percent:>3}% {elapsed_precise} eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    Some(bar)
}

/// A long command's progress: one bar on stderr, restarted at each stage.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    stage: Mutex<String>,
}

impl Progress {
    fn new(quiet: bool) -> Progress {
        Progress {
            bar: progress_bar(quiet),
            stage: Mutex::new(String::new()),
        }
    }

    /// The library's progress callback: `(stage, done, total)`, from worker threads.
    fn report(&self, name: &str, done: u64, total: u64) {
        if let Some(b) = &self.bar {
            if let Ok(mut s) = self.stage.lock() {
                if *s != name {
                    *s = name.to_string();
                    b.set_prefix(name.to_string());
                    b.reset();
                }
            }
            b.set_length(total);
            b.set_position(done);
        }
    }

    fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// SIGINT/SIGTERM set the returned cancel flag, so the work stops at its next check and
/// nothing is written. The second flag is to be set once outputs are being written: from then
/// on a signal no longer ends the process early (a temporary file could be left behind).
fn cancel_on_signal() -> (Arc<AtomicBool>, Arc<AtomicBool>) {
    let cancel = Arc::new(AtomicBool::new(false));
    let writing = Arc::new(AtomicBool::new(false));
    let (c, w) = (Arc::clone(&cancel), Arc::clone(&writing));
    // Without a handler the default SIGINT kills the process mid-write; with it the work stops
    // and nothing is written. If a handler cannot be installed the default stays, which is
    // still safe for the final name (outputs are renamed into place).
    let _ = ctrlc::set_handler(move || {
        c.store(true, Ordering::SeqCst);
        // The kD-tree and hierarchy builds do not poll the cancel flag: if the work has not
        // stopped on its own within the grace period and nothing is being written, stop here.
        std::thread::sleep(std::time::Duration::from_millis(1500));
        if !w.load(Ordering::SeqCst) {
            eprintln!("error: interrupted: nothing was written");
            std::process::exit(130);
        }
    });
    (cancel, writing)
}

fn interrupted() -> Failure {
    Failure {
        code: 130,
        message: "interrupted: nothing was written".into(),
    }
}

/// Which pixels `render` renders: all, `--crop`, or `--tile` (with its text for messages).
enum Region {
    Full,
    Crop(Crop),
    Band(Band, String),
}

/// Refuses an output that cannot be written, before the work that would fill it.
fn check_output(p: &Path) -> Result<(), Failure> {
    check_folder(p)?;
    Image::check_writable(p).map_err(|e| usage(e.to_string()))
}

/// An output's folder must exist: refused before the work, not after it.
fn check_folder(p: &Path) -> Result<(), Failure> {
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
fn write_image(image: &Image, path: &Path, info: &TileInfo) -> Result<(), Failure> {
    tiles::write_tile(image, path, info).map_err(|e| match e {
        TileError::Image(ImageError::OutOfMemory { .. }) => usage(e.to_string()),
        _ => internal(e.to_string()),
    })
}

/// A render's or prepare's failure as the CLI reports it: bad input (the scene, a maps file,
/// too large for memory) exits 2, an interrupt 130, the rest 1.
fn render_failure(scene_path: &Path, e: RenderError) -> Failure {
    match e {
        _ if e.is_out_of_memory() => usage(format!("{}: {e}", scene_path.display())),
        RenderError::Settings(_) => usage(format!("{}: {e}", scene_path.display())),
        RenderError::MapsFile(m) if m.is_bad_input() => usage(m.to_string()),
        RenderError::Cancelled => interrupted(),
        other => internal(other.to_string()),
    }
}

fn cmd_prepare(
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
fn cmd_render(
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
            outputs
                .iter()
                .map(|o| o.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
            out.image.width,
            out.image.height,
            out.stats.estimator,
            out.stats.seconds.get("total").copied().unwrap_or(0.0)
        );
    }
    Ok(())
}

fn cmd_assemble(tile_paths: &[PathBuf], outputs: &[PathBuf], quiet: bool) -> Result<(), Failure> {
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
            outputs
                .iter()
                .map(|o| o.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
            image.width,
            image.height,
            tile_paths.len(),
            info.render_id
        );
    }
    Ok(())
}

fn cmd_info(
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

fn parse_crop(s: &str) -> Result<Crop, Failure> {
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

fn cmd_compare(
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

fn cmd_bench(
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
const MAX_REFERENCE_SPP: u32 = 1 << 20;

/// What `beamrad sweep` does: everything, only the report, only the reference, or measure
/// the kept renders against the reference again.
#[derive(Clone, Copy, PartialEq, Eq)]
enum SweepMode {
    Run,
    ReportOnly,
    ReferenceOnly,
    Rescore,
}

impl SweepMode {
    /// From the three flags, which clap keeps apart.
    fn of(report_only: bool, reference_only: bool, rescore: bool) -> SweepMode {
        match (report_only, reference_only, rescore) {
            (true, _, _) => SweepMode::ReportOnly,
            (_, true, _) => SweepMode::ReferenceOnly,
            (_, _, true) => SweepMode::Rescore,
            _ => SweepMode::Run,
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn cmd_sweep(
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
    if mode == SweepMode::ReferenceOnly {
        std::fs::create_dir_all(&out)
            .map_err(|e| usage(format!("--out {}: cannot create it: {e}", out.display())))?;
        let r = sweep::reference::cached_reference(
            &source,
            &out,
            width,
            height,
            reference_spp,
            &options,
            &log,
        )
        .map_err(to_failure)?;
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
            None => sweep::reference::cached_reference(
                &source,
                &out,
                width,
                height,
                reference_spp,
                &options,
                &log,
            ),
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

fn cmd_farm_slurm(
    request: &beamrad::farm::slurm::Request,
    wait: bool,
    dry_run: bool,
    quiet: bool,
) -> Result<(), Failure> {
    use beamrad::farm::slurm::{Farm, FarmError, Outcome, SlurmCommands};
    let to_failure = |e: FarmError| {
        if e.is_bad_input() {
            usage(e.to_string())
        } else {
            internal(e.to_string())
        }
    };
    let farm = Farm::plan(request).map_err(to_failure)?;
    farm.write_scripts().map_err(to_failure)?;
    if dry_run {
        say!("# scripts in {}", farm.work_dir().display());
        print!("{}", farm.dry_run());
        return Ok(());
    }
    let slurm = SlurmCommands;
    let submission = farm.submit(&slurm).map_err(to_failure)?;
    if !quiet {
        print!("{}", farm.describe(&submission));
    }
    if !wait {
        return Ok(());
    }
    let chatty = !quiet && std::io::stderr().is_terminal();
    let progress = |line: &str| {
        if chatty {
            eprintln!("{line}");
        }
    };
    // Seconds apart: a farm runs for minutes at least, and Slurm asks clients not to poll
    // its controller in a tight loop.
    let poll = std::time::Duration::from_secs(3);
    let outcome = farm
        .wait(&submission, &slurm, poll, &progress)
        .map_err(to_failure)?;
    if outcome == Outcome::Assembled {
        if !quiet {
            say!("assembled {}", farm.output().display());
        }
        return Ok(());
    }
    for line in farm.describe_failure(&submission, &outcome) {
        eprintln!("{line}");
    }
    Err(internal(format!(
        "the farm did not assemble {}",
        farm.output().display()
    )))
}
