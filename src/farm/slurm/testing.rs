//! What the farm's tests share: a request for a small scene, a stand-in for the beamrad binary
//! that records its runs, and a stand-in for Slurm.

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use super::{set_executable, shell_quote, Farm, FarmError, Job, Request, Resources, Slurm};

pub(super) fn scene() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/smoky-box.toml")
}

pub(super) fn request(dir: &Path) -> Request {
    Request {
        scene: scene(),
        format: None,
        overrides: vec![
            "render.width=64".parse().unwrap(),
            "render.height=48".parse().unwrap(),
        ],
        tiles: 4,
        output: dir.join("box.exr"),
        maps: None,
        work_dir: None,
        resources: Resources::default(),
        retries: 2,
        beamrad: dir.join("beamrad"),
    }
}

/// A stand-in for beamrad: logs its arguments one per line (a blank line ends a run) and
/// exits with the codes listed in `codes`, one per run, then 0.
pub(super) fn fake_beamrad(path: &Path, codes: &[u8]) {
    let dir = path.parent().unwrap();
    let codes: Vec<String> = codes.iter().map(|c| c.to_string()).collect();
    std::fs::write(dir.join("codes"), codes.join("\n") + "\n").unwrap();
    let script = format!(
        "#!/bin/bash\nd={d}\nprintf '%s\\n' \"$@\" >> \"$d/argv\"\necho >> \"$d/argv\"\n\
         code=$(head -n 1 \"$d/codes\"); sed -i 1d \"$d/codes\"\nexit \"${{code:-0}}\"\n",
        d = shell_quote(dir.to_str().unwrap())
    );
    std::fs::write(path, script).unwrap();
    set_executable(path).unwrap();
}

/// The fake's runs, each as its argument list.
pub(super) fn runs(dir: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(dir.join("argv")).unwrap_or_default();
    text.split("\n\n")
        .filter(|r| !r.is_empty())
        .map(|r| r.lines().map(str::to_string).collect())
        .collect()
}

pub(super) fn run_script(farm: &Farm, job: Job, task: Option<u32>, args: &[&str]) -> Output {
    let mut c = Command::new("bash");
    c.arg(farm.script(job)).args(args);
    if let Some(i) = task {
        c.env("SLURM_ARRAY_TASK_ID", i.to_string());
    }
    c.env("SLURM_JOB_ID", "99").output().unwrap()
}

/// Answers sbatch with ids from 11 on, or refuses the `refuse`-th job.
pub(super) struct FakeSlurm {
    pub(super) calls: RefCell<Vec<(Job, Vec<String>)>>,
    pub(super) cancelled: RefCell<Vec<String>>,
    pub(super) refuse: Option<usize>,
    /// What `show_job` answers, by job id, in turn (the last one repeats).
    pub(super) states: RefCell<Vec<(String, Vec<Option<String>>)>>,
}

impl FakeSlurm {
    pub(super) fn new(refuse: Option<usize>) -> FakeSlurm {
        FakeSlurm {
            calls: RefCell::new(Vec::new()),
            cancelled: RefCell::new(Vec::new()),
            refuse,
            states: RefCell::new(Vec::new()),
        }
    }
}

impl Slurm for FakeSlurm {
    fn sbatch(&self, job: Job, args: &[String]) -> Result<String, FarmError> {
        let mut calls = self.calls.borrow_mut();
        calls.push((job, args.to_vec()));
        if self.refuse == Some(calls.len()) {
            return Err(FarmError::Refused {
                job: job.name(),
                message: "Invalid partition name specified".into(),
            });
        }
        Ok(format!("{};cluster\n", 10 + calls.len()))
    }

    fn show_job(&self, id: &str) -> Result<Option<String>, FarmError> {
        let mut states = self.states.borrow_mut();
        let Some((_, answers)) = states.iter_mut().find(|(i, _)| i == id) else {
            return Ok(None);
        };
        Ok(if answers.len() > 1 {
            answers.remove(0)
        } else {
            answers[0].clone()
        })
    }

    fn cancel(&self, ids: &[String]) -> Result<(), FarmError> {
        self.cancelled.borrow_mut().extend(ids.iter().cloned());
        Ok(())
    }
}
