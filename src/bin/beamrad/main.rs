//! `beamrad`: the command line, a thin shell over the library (flags, progress, exit codes).
//! Exit codes: 0 success, 2 bad usage or bad input, 1 internal failure, 130 interrupted.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use beamrad::farm::tiles::TileError;
use beamrad::scene::{self, Format, Loaded, Override};

/// `println!` for a command's output on stdout, except that a closed pipe (`beamrad compare a b
/// | head -1`) ends the output quietly: `println!` panics there, with a backtrace.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

mod farm;
mod measure;
mod progress;
mod render;

use farm::cmd_farm_slurm;
use measure::{cmd_bench, cmd_compare, cmd_info, cmd_sweep, SweepMode};
use render::{cmd_assemble, cmd_prepare, cmd_render, parse_crop, Region};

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
        after_help = "Examples:\n  beamrad render scenes/smoky-box.toml -o box.exr\n  beamrad render scenes/smoky-box.toml --estimator path --spp 16 -o ref.exr --stats s.json\n  beamrad render scene.toml --set integrator.volume_photons=200000 --set medium.0.g=0.8 -o out.png\n  beamrad render scenes/smoky-box.toml --crop 256,0,512,256 -o tile-1-0.exr\n  beamrad render scenes/smoky-box.toml --tile 2/8 -o band-2.exr   (rows 2H/8 to 3H/8)\n  beamrad render scenes/smoky-box-mitsuba.xml -D spp=16 -o box.exr\n  beamrad render scenes/lighthouse.toml --time 5m -o lighthouse.exr   (progressive passes)\n  beamrad render scenes/smoky-box.toml --target-error 1e-4 --checkpoint box.ckpt -o box.exr\n  beamrad render scenes/smoky-box.toml --target-error 1e-4 --checkpoint box.ckpt --resume -o box.exr\n\nProgressive passes (--passes, --time, --target-error; beam and path estimators): each pass traces fresh photons with radii shrunk by integrator.alpha and renders the scene's spp; the image is their mean and converges to the exact answer. Ctrl-C stops at the current pass and writes the image of the passes completed (exit 130); with --checkpoint the render can be resumed."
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
        #[command(flatten)]
        progressive: render::ProgressiveArgs,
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
        /// quick: 160 pixels wide, 2 seeds, a progressive render of 16 passes; full: 320
        /// wide, 3 seeds, more settings, 64 passes; paper: 1024 wide, 3 seeds, beam and ray
        /// marching on identical photon maps (hours), no progressive render.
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
            progressive,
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
                &progressive,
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
