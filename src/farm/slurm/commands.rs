//! The Slurm commands the farm runs (`sbatch`, `scontrol`, `scancel`), behind a trait so that
//! the tests can stand in for a cluster; and how their answers and errors are read.

use std::io::ErrorKind;
use std::process::Command;

use super::{FarmError, Job};

/// Runs Slurm's commands.
pub trait Slurm {
    /// Runs `sbatch ARGS` for `job`; its standard output.
    fn sbatch(&self, job: Job, args: &[String]) -> Result<String, FarmError>;
    /// `scontrol show job -o ID`: one line per job (per task, for an array), or `None` once
    /// Slurm no longer knows the job (it keeps ended jobs for `MinJobAge`, 300 s by default).
    fn show_job(&self, id: &str) -> Result<Option<String>, FarmError>;
    /// `scancel IDS`.
    fn cancel(&self, ids: &[String]) -> Result<(), FarmError>;
}

/// The Slurm commands on `PATH`.
pub struct SlurmCommands;

fn run(command: &'static str, args: &[String]) -> Result<std::process::Output, FarmError> {
    Command::new(command)
        .args(args)
        .output()
        .map_err(|e| match e.kind() {
            ErrorKind::NotFound => FarmError::NotFound { command },
            _ => FarmError::Slurm {
                command,
                message: e.to_string(),
            },
        })
}

/// The last non-blank line of a command's stderr, without its `sbatch: error: ` (or
/// `fatal: `) prefix.
fn last_error_line(stderr: &[u8]) -> String {
    let text = String::from_utf8_lossy(stderr);
    let line = text
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("no message")
        .trim();
    ["error: ", "fatal: "]
        .iter()
        .find_map(|p| line.split_once(p).map(|(_, rest)| rest))
        .unwrap_or(line)
        .to_string()
}

/// Whether sbatch's message is about reaching Slurm (exit 1) rather than about the job (2).
fn is_unreachable(message: &str) -> bool {
    let m = message.to_ascii_lowercase();
    [
        "unable to contact",
        "connection refused",
        "timed out",
        "communication",
        "zero bytes",
        "munge",
    ]
    .iter()
    .any(|s| m.contains(s))
}

impl Slurm for SlurmCommands {
    fn sbatch(&self, job: Job, args: &[String]) -> Result<String, FarmError> {
        let out = run("sbatch", args)?;
        if out.status.success() {
            return Ok(String::from_utf8_lossy(&out.stdout).into_owned());
        }
        let message = last_error_line(&out.stderr);
        Err(if is_unreachable(&message) {
            FarmError::Slurm {
                command: "sbatch",
                message,
            }
        } else {
            FarmError::Refused {
                job: job.name(),
                message,
            }
        })
    }

    fn show_job(&self, id: &str) -> Result<Option<String>, FarmError> {
        let out = run(
            "scontrol",
            &["show".into(), "job".into(), "-o".into(), id.into()],
        )?;
        if out.status.success() {
            return Ok(Some(String::from_utf8_lossy(&out.stdout).into_owned()));
        }
        let message = last_error_line(&out.stderr);
        if message.contains("Invalid job id") {
            return Ok(None);
        }
        Err(FarmError::Slurm {
            command: "scontrol",
            message,
        })
    }

    fn cancel(&self, ids: &[String]) -> Result<(), FarmError> {
        let out = run("scancel", ids)?;
        if out.status.success() {
            Ok(())
        } else {
            Err(FarmError::Slurm {
                command: "scancel",
                message: last_error_line(&out.stderr),
            })
        }
    }
}

/// The job id of `sbatch --parsable`'s output: `ID` or, on a federation, `ID;CLUSTER`.
pub(super) fn parse_job_id(out: &str) -> Result<String, FarmError> {
    let id = out.trim().split(';').next().unwrap_or_default();
    if !id.is_empty() && id.chars().all(|c| c.is_ascii_digit()) {
        Ok(id.to_string())
    } else {
        Err(FarmError::Slurm {
            command: "sbatch",
            message: format!("expected a job id, got `{}`", out.trim()),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_about_reaching_slurm_are_told_from_refused_jobs() {
        assert!(is_unreachable(
            "Batch job submission failed: Unable to contact slurm controller (connect failure)"
        ));
        assert!(!is_unreachable(
            "Batch job submission failed: Invalid partition name specified"
        ));
        assert_eq!(
            last_error_line(b"sbatch: error: Invalid --time specification\n"),
            "Invalid --time specification"
        );
        assert_eq!(
            last_error_line(b"sbatch: fatal: Could not establish a configuration source\n"),
            "Could not establish a configuration source"
        );
        assert_eq!(parse_job_id("12;cluster\n").unwrap(), "12");
        assert!(parse_job_id("Submitted batch job 3").is_err());
    }
}
