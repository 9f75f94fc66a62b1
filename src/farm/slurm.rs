//! `beamrad farm slurm`: one render as three Slurm jobs sharing a work folder.
//!
//! 1. `prepare` traces the photon maps once into a maps file (skipped when `--maps` names a
//!    file that exists).
//! 2. An array job, after `prepare` succeeded (`afterok`): task `i` renders band `i` of `N`
//!    from the maps file into `tiles/tile-i.exr`. A task retries within its job on exit code 1
//!    (an internal failure: a node's I/O error, a lost mount), never on 2 (bad input fails the
//!    same way every time).
//! 3. `assemble`, after every task ended whatever its outcome (`afterany`, so that it can say
//!    what is missing): pastes the bands into the image, or names each missing band with its
//!    task's job id `<array>_<i>` and log, and fails.
//!
//! The scripts hold absolute paths only: the scene (and what it loads), the maps file, the work
//! folder and the beamrad binary must be at the same path on every node (docs/farm.md). Every
//! sbatch option goes on sbatch's command line as one argument each, not in `#SBATCH` lines,
//! so that a path with spaces needs no quoting that Slurm's script parser would have to undo.
//! A [`Slurm`] runs the commands: [`SlurmCommands`] the real ones, the tests a recording fake.

mod commands;
mod script;
#[cfg(test)]
mod testing;
mod wait;

use std::fmt::Write as _;
use std::io::ErrorKind;
use std::path::{Path, PathBuf};

use commands::parse_job_id;
pub use commands::{Slurm, SlurmCommands};
pub use script::shell_quote;
pub use wait::{FailedTile, Outcome};

use crate::image::ImageFormat;
use crate::scene::{read_file, Format, Override, SceneError};

/// The most retries of a task: more only delays the report of a node that keeps failing.
pub const MAX_RETRIES: u32 = 100;

/// Why a farm could not be planned, submitted or waited for.
#[derive(Debug, thiserror::Error)]
pub enum FarmError {
    #[error("{0}")]
    Scene(#[from] SceneError),
    /// A flag or path that cannot work (exit 2).
    #[error("{0}")]
    Invalid(String),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A Slurm command is not installed here (exit 2: run on a machine that submits jobs).
    #[error("{command}: not found on PATH (submit from a machine of the Slurm cluster)")]
    NotFound { command: &'static str },
    /// sbatch did not take a job: a partition, time or memory Slurm does not have, or no
    /// Slurm configuration on this machine (exit 2).
    #[error("sbatch could not submit the {job} job: {message}")]
    Refused { job: &'static str, message: String },
    /// Slurm could not be reached or answered what cannot be read (exit 1).
    #[error("{command}: {message}")]
    Slurm {
        command: &'static str,
        message: String,
    },
}

impl FarmError {
    /// Whether the error is the user's to fix (exit code 2) rather than an internal failure.
    pub fn is_bad_input(&self) -> bool {
        matches!(
            self,
            FarmError::Scene(_)
                | FarmError::Invalid(_)
                | FarmError::NotFound { .. }
                | FarmError::Refused { .. }
        )
    }

    fn io(path: &Path, source: std::io::Error) -> FarmError {
        FarmError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// What every job asks of Slurm, in sbatch's own syntax (passed through as `-p`, `-t`,
/// `--mem`, `-c`).
#[derive(Clone, Debug, Default)]
pub struct Resources {
    pub partition: Option<String>,
    /// `minutes`, `MM:SS`, `HH:MM:SS`, `D-HH[:MM[:SS]]` or `UNLIMITED`.
    pub time: Option<String>,
    /// Memory per node: a number with an optional unit `K`, `M`, `G` or `T` (default M).
    pub mem: Option<String>,
    /// CPUs of each job; the renders use all of them.
    pub cpus_per_task: Option<u32>,
}

impl Resources {
    fn validate(&self) -> Result<(), FarmError> {
        if let Some(p) = &self.partition {
            if p.is_empty() || p.chars().any(char::is_whitespace) {
                return Err(FarmError::Invalid(format!(
                    "--partition `{p}`: expected a partition name (or a comma-separated list)"
                )));
            }
        }
        if let Some(t) = &self.time {
            let unlimited = ["unlimited", "infinite"].contains(&t.to_ascii_lowercase().as_str());
            let digits = t.starts_with(|c: char| c.is_ascii_digit())
                && t.chars()
                    .all(|c| c.is_ascii_digit() || c == ':' || c == '-');
            if !unlimited && !digits {
                return Err(FarmError::Invalid(format!(
                    "--time `{t}`: expected minutes, MM:SS, HH:MM:SS, D-HH:MM:SS or UNLIMITED"
                )));
            }
        }
        if let Some(m) = &self.mem {
            let number = m.trim_end_matches(['K', 'M', 'G', 'T', 'k', 'm', 'g', 't']);
            let one_unit = m.len() - number.len() <= 1;
            if number.is_empty() || !number.chars().all(|c| c.is_ascii_digit()) || !one_unit {
                return Err(FarmError::Invalid(format!(
                    "--mem `{m}`: expected a size such as 4000, 4000M or 16G"
                )));
            }
        }
        if self.cpus_per_task == Some(0) {
            return Err(FarmError::Invalid(
                "--cpus-per-task must be at least 1".into(),
            ));
        }
        Ok(())
    }

    fn sbatch_args(&self) -> Vec<String> {
        let mut args = Vec::new();
        let mut push = |flag: &str, value: &Option<String>| {
            if let Some(v) = value {
                args.push(flag.to_string());
                args.push(v.clone());
            }
        };
        push("-p", &self.partition);
        push("-t", &self.time);
        push("--mem", &self.mem);
        push("-c", &self.cpus_per_task.map(|c| c.to_string()));
        args
    }
}

/// What `beamrad farm slurm` was asked for; [`Farm::plan`] checks it and makes the paths
/// absolute.
#[derive(Clone, Debug)]
pub struct Request {
    pub scene: PathBuf,
    pub format: Option<Format>,
    /// `--set` overrides, and `-D` parameters as keys `$name` (as the scene readers take
    /// them); passed on to `prepare` and every `render` so that all read the same scene.
    pub overrides: Vec<Override>,
    pub tiles: u32,
    pub output: PathBuf,
    pub maps: Option<PathBuf>,
    /// Default: `<output's folder>/<output's stem>-farm`.
    pub work_dir: Option<PathBuf>,
    pub resources: Resources,
    /// Runs of a task after its first that ended with exit code 1.
    pub retries: u32,
    /// The binary the jobs run (the running one: `std::env::current_exe()`).
    pub beamrad: PathBuf,
}

/// One of the three jobs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Job {
    Prepare,
    Render,
    Assemble,
}

impl Job {
    pub fn name(self) -> &'static str {
        match self {
            Job::Prepare => "prepare",
            Job::Render => "render",
            Job::Assemble => "assemble",
        }
    }

    /// Slurm's `--output` pattern of the job's log, in the logs folder.
    fn log_pattern(self) -> String {
        match self {
            Job::Render => "render-%A_%a.log".into(),
            job => format!("{}-%j.log", job.name()),
        }
    }
}

/// The job ids of a submitted farm.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Submission {
    /// `None` when the maps file existed.
    pub prepare: Option<String>,
    pub array: String,
    pub assemble: String,
}

/// A checked farm: absolute paths, the scripts' text and the sbatch command of each job.
#[derive(Clone, Debug)]
pub struct Farm {
    scene: String,
    /// `--set`/`-D`/`--format` arguments for `prepare` and `render`.
    scene_args: Vec<String>,
    tiles: u32,
    output: String,
    maps: String,
    prepare: bool,
    work_dir: String,
    resources: Resources,
    retries: u32,
    beamrad: String,
    /// The scene file's stem, in the job names.
    name: String,
}

/// `path` made absolute without resolving symbolic links (a shared mount is often reached
/// through one whose target differs between nodes), as UTF-8 for the scripts.
fn absolute(what: &str, path: &Path) -> Result<String, FarmError> {
    let abs = std::path::absolute(path).map_err(|e| FarmError::io(path, e))?;
    abs.to_str().map(str::to_string).ok_or_else(|| {
        FarmError::Invalid(format!(
            "{what} {}: the job scripts need paths in UTF-8",
            path.display()
        ))
    })
}

fn existing_folder(what: &str, path: &str) -> Result<(), FarmError> {
    let parent = Path::new(path).parent().unwrap_or(Path::new("/"));
    if parent.is_dir() {
        Ok(())
    } else {
        Err(FarmError::Invalid(format!(
            "{what} {path}: the folder {} does not exist",
            parent.display()
        )))
    }
}

/// Stands for a job id in the dry run's commands, replaced there by a shell variable.
const PREPARE_ID: &str = "@prepare@";
const ARRAY_ID: &str = "@array@";

impl Farm {
    /// Checks `request` (the scene first, then the tile count against its height, the paths
    /// and the resources) and fixes every path the jobs use.
    pub fn plan(request: &Request) -> Result<Farm, FarmError> {
        let loaded = read_file(&request.scene, request.format, &request.overrides)?;
        let height = loaded.scene.render.height;
        if request.tiles == 0 || request.tiles > height {
            return Err(FarmError::Invalid(format!(
                "--tiles {}: must be in 1..={height}, the image's height in pixels (a band is \
                 at least one row)",
                request.tiles
            )));
        }
        if request.retries > MAX_RETRIES {
            return Err(FarmError::Invalid(format!(
                "--retries {}: at most {MAX_RETRIES}",
                request.retries
            )));
        }
        request.resources.validate()?;
        ImageFormat::from_path(&request.output).map_err(|e| FarmError::Invalid(e.to_string()))?;
        let output = absolute("-o", &request.output)?;
        existing_folder("-o", &output)?;
        let work_dir = match &request.work_dir {
            Some(w) => absolute("--work-dir", w)?,
            None => {
                let out = Path::new(&output);
                let stem = out.file_stem().and_then(|s| s.to_str()).unwrap_or("out");
                absolute("-o", &out.with_file_name(format!("{stem}-farm")))?
            }
        };
        // Slurm reads `%` in --output as a file-name pattern (%j, %A...).
        if work_dir.contains('%') {
            return Err(FarmError::Invalid(format!(
                "--work-dir {work_dir}: a `%` in the path would be read by Slurm as a log \
                 file-name pattern; choose another folder"
            )));
        }
        let (maps, prepare) = match &request.maps {
            Some(m) => {
                let maps = absolute("--maps", m)?;
                let p = Path::new(&maps);
                if p.is_dir() {
                    return Err(FarmError::Invalid(format!(
                        "--maps {maps}: is a folder, not a maps file"
                    )));
                }
                if !p.exists() {
                    existing_folder("--maps", &maps)?;
                }
                (maps.clone(), !p.exists())
            }
            None => (format!("{work_dir}/maps.bpm"), true),
        };
        let scene = absolute("scene", &request.scene)?;
        let mut scene_args = Vec::new();
        if let Some(f) = request.format {
            scene_args.extend(["--format".to_string(), f.name().to_string()]);
        }
        for o in &request.overrides {
            match o.key.strip_prefix('$') {
                Some(name) => scene_args.extend(["-D".into(), format!("{name}={}", o.value)]),
                None => scene_args.extend(["--set".into(), format!("{}={}", o.key, o.value)]),
            }
        }
        let name = Path::new(&scene)
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("scene")
            .to_string();
        Ok(Farm {
            scene,
            scene_args,
            tiles: request.tiles,
            output,
            maps,
            prepare,
            work_dir,
            resources: request.resources.clone(),
            retries: request.retries,
            beamrad: absolute("the beamrad binary", &request.beamrad)?,
            name,
        })
    }

    pub fn work_dir(&self) -> &Path {
        Path::new(&self.work_dir)
    }

    pub fn maps(&self) -> &Path {
        Path::new(&self.maps)
    }

    pub fn output(&self) -> &Path {
        Path::new(&self.output)
    }

    /// Whether a prepare job traces the maps (false: the maps file exists).
    pub fn prepares(&self) -> bool {
        self.prepare
    }

    fn logs_dir(&self) -> String {
        format!("{}/logs", self.work_dir)
    }

    fn tiles_dir(&self) -> String {
        format!("{}/tiles", self.work_dir)
    }

    fn script(&self, job: Job) -> String {
        format!("{}/{}.sh", self.work_dir, job.name())
    }

    /// The log of `job` once Slurm gave it `id` (for the array: `<array>_<i>` of task `i`).
    pub fn log(&self, job: Job, id: &str) -> PathBuf {
        PathBuf::from(format!("{}/{}-{id}.log", self.logs_dir(), job.name()))
    }

    fn tile(&self, i: u32) -> PathBuf {
        PathBuf::from(format!("{}/tile-{i}.exr", self.tiles_dir()))
    }

    /// sbatch's arguments for `job`; `after` is the id of the job it waits for (prepare's for
    /// the array, the array's for assemble).
    pub fn sbatch_args(&self, job: Job, after: Option<&str>) -> Vec<String> {
        let mut args = vec![
            "--parsable".to_string(),
            format!("--job-name=beamrad-{}-{}", job.name(), self.name),
            format!("--output={}/{}", self.logs_dir(), job.log_pattern()),
            // The submitting folder may not exist on the nodes.
            format!("--chdir={}", self.work_dir),
        ];
        args.extend(self.resources.sbatch_args());
        if job == Job::Render {
            args.push(format!("--array=0-{}", self.tiles - 1));
        }
        if let Some(id) = after {
            let kind = if job == Job::Assemble {
                "afterany"
            } else {
                "afterok"
            };
            args.push(format!("--dependency={kind}:{id}"));
            // Without it a failed prepare leaves the array pending forever
            // (DependencyNeverSatisfied), and `--wait` with it.
            args.push("--kill-on-invalid-dep=yes".into());
        }
        args.push(self.script(job));
        if job == Job::Assemble {
            args.push(after.unwrap_or_default().to_string());
        }
        args
    }

    /// Creates the work folder (with `tiles/` and `logs/`) and writes the three scripts.
    pub fn write_scripts(&self) -> Result<(), FarmError> {
        for dir in [self.work_dir.clone(), self.tiles_dir(), self.logs_dir()] {
            std::fs::create_dir_all(&dir).map_err(|e| FarmError::io(Path::new(&dir), e))?;
        }
        for job in [Job::Prepare, Job::Render, Job::Assemble] {
            let path = self.script(job);
            std::fs::write(&path, self.script_text(job))
                .map_err(|e| FarmError::io(Path::new(&path), e))?;
            set_executable(Path::new(&path))?;
        }
        Ok(())
    }

    /// The sbatch commands a submission runs, as shell lines (each job's id in a variable).
    pub fn dry_run(&self) -> String {
        let line = |job: Job, after: Option<&str>| {
            self.sbatch_args(job, after)
                .iter()
                .map(|a| {
                    let a = shell_quote(a);
                    if a.starts_with("--dependency=") || a == ARRAY_ID {
                        a.replace(PREPARE_ID, "$prepare")
                            .replace(ARRAY_ID, "$array")
                    } else {
                        a
                    }
                })
                .collect::<Vec<_>>()
                .join(" ")
        };
        let mut s = String::new();
        if self.prepare {
            let _ = writeln!(s, "prepare=$(sbatch {})", line(Job::Prepare, None));
        }
        let after = self.prepare.then_some(PREPARE_ID);
        let _ = writeln!(s, "array=$(sbatch {})", line(Job::Render, after));
        let _ = writeln!(s, "sbatch {}", line(Job::Assemble, Some(ARRAY_ID)));
        s
    }

    /// Removes this farm's tiles left by an earlier run, which `assemble` would take for this
    /// run's (and so hide a task that failed).
    fn remove_old_tiles(&self) -> Result<(), FarmError> {
        for i in 0..self.tiles {
            let t = self.tile(i);
            match std::fs::remove_file(&t) {
                Err(e) if e.kind() != ErrorKind::NotFound => return Err(FarmError::io(&t, e)),
                _ => {}
            }
        }
        Ok(())
    }

    /// Submits the jobs (after [`Farm::write_scripts`]). If one is refused, those already
    /// submitted are cancelled.
    pub fn submit(&self, slurm: &dyn Slurm) -> Result<Submission, FarmError> {
        self.remove_old_tiles()?;
        let mut submitted: Vec<String> = Vec::new();
        let mut sbatch = |job: Job, after: Option<&str>| {
            let result = slurm
                .sbatch(job, &self.sbatch_args(job, after))
                .and_then(|out| parse_job_id(&out));
            match result {
                Ok(id) => {
                    submitted.push(id.clone());
                    Ok(id)
                }
                Err(e) => {
                    if !submitted.is_empty() {
                        let _ = slurm.cancel(&submitted);
                    }
                    Err(e)
                }
            }
        };
        let prepare = if self.prepare {
            Some(sbatch(Job::Prepare, None)?)
        } else {
            None
        };
        let array = sbatch(Job::Render, prepare.as_deref())?;
        let assemble = sbatch(Job::Assemble, Some(&array))?;
        Ok(Submission {
            prepare,
            array,
            assemble,
        })
    }

    /// The report of a submission: each job's id and where its log goes.
    pub fn describe(&self, s: &Submission) -> String {
        let mut out = String::new();
        match &s.prepare {
            Some(id) => {
                let _ = writeln!(
                    out,
                    "prepare   job {id}: log {}",
                    self.log(Job::Prepare, id).display()
                );
            }
            None => {
                let _ = writeln!(out, "prepare   skipped: {} exists", self.maps);
            }
        }
        let _ = writeln!(
            out,
            "render    job {a}: {n} tasks {a}_0..{a}_{last}, logs {}",
            self.log(Job::Render, &format!("{}_<i>", s.array)).display(),
            a = s.array,
            n = self.tiles,
            last = self.tiles - 1,
        );
        let _ = writeln!(
            out,
            "assemble  job {}: log {}, then {}",
            s.assemble,
            self.log(Job::Assemble, &s.assemble).display(),
            self.output
        );
        out
    }
}

#[cfg(unix)]
fn set_executable(path: &Path) -> Result<(), FarmError> {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755))
        .map_err(|e| FarmError::io(path, e))
}

#[cfg(not(unix))]
fn set_executable(_: &Path) -> Result<(), FarmError> {
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::testing::*;
    use super::*;

    #[test]
    fn jobs_chain_prepare_afterok_then_assemble_afterany_over_the_whole_array() {
        let dir = tempfile::tempdir().unwrap();
        let farm = Farm::plan(&request(dir.path())).unwrap();
        let work = dir.path().join("box-farm");
        assert_eq!(farm.work_dir(), work);
        assert_eq!(farm.maps(), work.join("maps.bpm"));
        let render = farm.sbatch_args(Job::Render, Some("11"));
        assert!(render.contains(&"--array=0-3".to_string()));
        assert!(render.contains(&"--dependency=afterok:11".to_string()));
        assert!(render.contains(&"--kill-on-invalid-dep=yes".to_string()));
        let log = format!("--output={}/logs/render-%A_%a.log", work.display());
        assert!(render.contains(&log), "{render:?}");
        let assemble = farm.sbatch_args(Job::Assemble, Some("12"));
        assert!(assemble.contains(&"--dependency=afterany:12".to_string()));
        assert_eq!(
            assemble.last().unwrap(),
            "12",
            "the array id reaches the script"
        );
        assert!(!assemble.iter().any(|a| a.starts_with("--array")));
        let prepare = farm.sbatch_args(Job::Prepare, None);
        assert!(!prepare.iter().any(|a| a.starts_with("--dependency")));
        assert!(prepare.contains(&"--job-name=beamrad-prepare-smoky-box".to_string()));
        let text = farm.script_text(Job::Render);
        assert!(text.contains("--tile \"$i/4\""), "{text}");
        assert!(text.contains("retries=2\n"), "{text}");
        assert!(
            text.contains("--set render.width=64 --set render.height=48 --maps"),
            "{text}"
        );
    }

    #[test]
    fn resources_reach_every_job_and_bad_ones_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mut r = request(dir.path());
        r.resources = Resources {
            partition: Some("gpu".into()),
            time: Some("1-02:00:00".into()),
            mem: Some("16G".into()),
            cpus_per_task: Some(8),
        };
        let farm = Farm::plan(&r).unwrap();
        for job in [Job::Prepare, Job::Render, Job::Assemble] {
            let a = farm.sbatch_args(job, Some("1")).join(" ");
            assert!(a.contains("-p gpu -t 1-02:00:00 --mem 16G -c 8"), "{a}");
        }
        let bad = |f: &dyn Fn(&mut Request)| {
            let mut r = request(dir.path());
            f(&mut r);
            let e = Farm::plan(&r).unwrap_err();
            assert!(e.is_bad_input(), "{e}");
            e.to_string()
        };
        assert!(bad(&|r| r.resources.time = Some("soon".into())).contains("--time"));
        assert!(bad(&|r| r.resources.mem = Some("16GB".into())).contains("--mem"));
        assert!(bad(&|r| r.resources.partition = Some("a b".into())).contains("--partition"));
        assert!(bad(&|r| r.tiles = 49).contains("1..=48"));
        assert!(bad(&|r| r.tiles = 0).contains("--tiles"));
        assert!(bad(&|r| r.retries = MAX_RETRIES + 1).contains("--retries"));
        assert!(bad(&|r| r.work_dir = Some(dir.path().join("50%"))).contains('%'));
        assert!(bad(&|r| r.output = dir.path().join("no/such/box.exr")).contains("folder"));
        assert!(bad(&|r| r.output = dir.path().join("box.txt")).contains("box.txt"));
        let scene = bad(&|r| r.overrides.push("render.widht=3".parse().unwrap()));
        assert!(scene.contains("widht"), "{scene}");
    }

    #[test]
    fn mitsuba_parameters_and_the_format_are_passed_on_as_given() {
        let dir = tempfile::tempdir().unwrap();
        let mut r = request(dir.path());
        r.scene = scene().with_file_name("smoky-box-mitsuba.xml");
        r.format = Some(Format::Mitsuba);
        r.overrides = vec!["$res=16".parse().unwrap(), "$spp=2".parse().unwrap()];
        let farm = Farm::plan(&r).unwrap();
        assert_eq!(
            farm.scene_args,
            ["--format", "mitsuba", "-D", "res=16", "-D", "spp=2"]
        );
        r.tiles = 17;
        assert!(Farm::plan(&r).unwrap_err().to_string().contains("1..=16"));
    }

    #[test]
    fn submission_passes_each_job_id_on_and_skips_prepare_for_existing_maps() {
        let dir = tempfile::tempdir().unwrap();
        let farm = Farm::plan(&request(dir.path())).unwrap();
        farm.write_scripts().unwrap();
        std::fs::write(farm.tile(2), "old").unwrap();
        let slurm = FakeSlurm::new(None);
        let s = farm.submit(&slurm).unwrap();
        assert_eq!(
            s,
            Submission {
                prepare: Some("11".into()),
                array: "12".into(),
                assemble: "13".into()
            }
        );
        assert!(!farm.tile(2).exists(), "an old run's tile is not assembled");
        let calls = slurm.calls.borrow();
        assert_eq!(calls[1].1, farm.sbatch_args(Job::Render, Some("11")));
        assert_eq!(calls[2].1, farm.sbatch_args(Job::Assemble, Some("12")));
        let text = farm.describe(&s);
        assert!(
            text.contains("render    job 12: 4 tasks 12_0..12_3"),
            "{text}"
        );

        let maps = dir.path().join("box.bpm");
        std::fs::write(&maps, "maps").unwrap();
        let mut r = request(dir.path());
        r.maps = Some(maps);
        let farm = Farm::plan(&r).unwrap();
        assert!(!farm.prepares());
        let slurm = FakeSlurm::new(None);
        let s = farm.submit(&slurm).unwrap();
        assert_eq!(s.prepare, None);
        let calls = slurm.calls.borrow();
        assert_eq!(calls.len(), 2);
        assert!(!calls[0].1.iter().any(|a| a.starts_with("--dependency")));
        assert!(!farm.dry_run().contains("prepare"));
        assert!(farm.describe(&s).contains("prepare   skipped"));
    }

    #[test]
    fn a_refused_job_cancels_those_already_submitted() {
        let dir = tempfile::tempdir().unwrap();
        let farm = Farm::plan(&request(dir.path())).unwrap();
        let slurm = FakeSlurm::new(Some(3));
        let e = farm.submit(&slurm).unwrap_err();
        assert!(e.is_bad_input());
        assert!(e.to_string().contains("the assemble job"), "{e}");
        assert_eq!(*slurm.cancelled.borrow(), vec!["11", "12"]);
    }
}
