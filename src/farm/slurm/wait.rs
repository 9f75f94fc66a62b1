//! `--wait`: polls Slurm until the assemble job has ended, then tells success from failure and
//! names what failed (the prepare job, each missing tile's task, the assemble job).

use std::path::PathBuf;
use std::time::Duration;

use super::{Farm, FarmError, Job, Slurm, Submission};

/// A task of the array whose tile is missing after the farm ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FailedTile {
    pub index: u32,
    /// `<array>_<index>`.
    pub job: String,
    /// Slurm's state and exit code of the task (`FAILED, exit code 2:0`), while it knows them.
    pub state: Option<String>,
    pub log: PathBuf,
}

/// How a farm ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Outcome {
    Assembled,
    Failed {
        /// The prepare job's failure (`job 12 FAILED, exit code 1:0`), if it failed.
        prepare: Option<String>,
        tiles: Vec<FailedTile>,
        /// The assemble job's state (`FAILED, exit code 1:0`), or why it is not known.
        assemble: String,
    },
}

impl Farm {
    /// Waits for the assemble job to end, polling Slurm every `poll`; `progress` hears of each
    /// change (tiles written, the assemble job's state).
    pub fn wait(
        &self,
        s: &Submission,
        slurm: &dyn Slurm,
        poll: Duration,
        progress: &dyn Fn(&str),
    ) -> Result<Outcome, FarmError> {
        // Slurm's controller may be briefly unreachable (a restart, a busy moment): a minute
        // of failed polls is an error, one is not.
        let patience = (60.0 / poll.as_secs_f64().max(0.1)).ceil() as u32;
        let mut failures = 0;
        let mut last = String::new();
        let state = loop {
            let record = match slurm.show_job(&s.assemble) {
                Ok(r) => {
                    failures = 0;
                    r.and_then(|text| parse_records(&text).into_iter().next())
                }
                Err(e) if e.is_bad_input() || failures >= patience => return Err(e),
                Err(_) => {
                    failures += 1;
                    std::thread::sleep(poll);
                    continue;
                }
            };
            let done = (0..self.tiles).filter(|&i| self.tile(i).is_file()).count();
            let now = format!(
                "{done} of {} tiles rendered; assemble job {}: {}",
                self.tiles,
                s.assemble,
                record.as_ref().map_or("ended", |r| r.state.as_str())
            );
            if now != last {
                progress(&now);
                last = now;
            }
            match record {
                Some(r) if r.is_active() => std::thread::sleep(poll),
                other => break other,
            }
        };
        let done_marker = self.log(Job::Assemble, &s.assemble).with_extension("done");
        let assembled = match &state {
            Some(r) => r.state == "COMPLETED",
            None => done_marker.is_file(),
        };
        if assembled {
            return Ok(Outcome::Assembled);
        }
        let ended = |r: &JobRecord| {
            let mut e = format!("{}, exit code {}", r.state, r.exit_code);
            if r.reason != "None" {
                e.push_str(&format!(", reason {}", r.reason));
            }
            e
        };
        let tasks = slurm
            .show_job(&s.array)
            .ok()
            .flatten()
            .map(|t| parse_records(&t))
            .unwrap_or_default();
        let tiles = (0..self.tiles)
            .filter(|&i| !self.tile(i).is_file())
            .map(|i| {
                let job = format!("{}_{i}", s.array);
                FailedTile {
                    index: i,
                    state: tasks.iter().find(|t| t.covers(i)).map(ended),
                    log: self.log(Job::Render, &job),
                    job,
                }
            })
            .collect();
        let prepare = s.prepare.as_ref().and_then(|id| {
            let r = slurm.show_job(id).ok().flatten()?;
            let r = parse_records(&r).into_iter().next()?;
            (r.state != "COMPLETED").then(|| {
                format!(
                    "job {id} {}, log {}",
                    ended(&r),
                    self.log(Job::Prepare, id).display()
                )
            })
        });
        Ok(Outcome::Failed {
            prepare,
            tiles,
            assemble: state
                .as_ref()
                .map_or_else(|| "ended; Slurm no longer knows how".to_string(), ended),
        })
    }

    /// The report of a failed farm, one line per failure.
    pub fn describe_failure(&self, s: &Submission, outcome: &Outcome) -> Vec<String> {
        let Outcome::Failed {
            prepare,
            tiles,
            assemble,
        } = outcome
        else {
            return Vec::new();
        };
        let mut lines = Vec::new();
        if let Some(p) = prepare {
            lines.push(format!("prepare failed: {p}"));
        }
        for t in tiles {
            lines.push(format!(
                "tile {}/{} missing: job {}{}, log {}",
                t.index,
                self.tiles,
                t.job,
                t.state
                    .as_ref()
                    .map_or_else(String::new, |s| format!(" ({s})")),
                t.log.display()
            ));
        }
        lines.push(format!(
            "assemble job {} {assemble}: log {}",
            s.assemble,
            self.log(Job::Assemble, &s.assemble).display()
        ));
        lines
    }
}

/// What the farm reads of a job in `scontrol show job -o`.
#[derive(Clone, Debug, PartialEq, Eq)]
struct JobRecord {
    /// `ArrayTaskId`: one index for a task that ran, ranges (`0-3`, `1,5-7`) for tasks that
    /// never started (pending, or cancelled before they ran).
    array_task: Option<String>,
    state: String,
    exit_code: String,
    reason: String,
}

impl JobRecord {
    /// Whether the record is that of array task `i`.
    fn covers(&self, i: u32) -> bool {
        let Some(tasks) = &self.array_task else {
            return false;
        };
        let tasks = tasks.trim_matches(['[', ']']);
        let tasks = tasks.split('%').next().unwrap_or_default();
        tasks.split(',').any(|range| {
            let (a, b) = range.split_once('-').unwrap_or((range, range));
            matches!((a.parse::<u32>(), b.parse::<u32>()), (Ok(a), Ok(b)) if (a..=b).contains(&i))
        })
    }

    /// Whether the job may still run (anything else has ended).
    fn is_active(&self) -> bool {
        [
            "PENDING",
            "RUNNING",
            "CONFIGURING",
            "COMPLETING",
            "SUSPENDED",
            "REQUEUED",
            "REQUEUE_HOLD",
            "REQUEUE_FED",
            "RESIZING",
            "SIGNALING",
            "STAGE_OUT",
            "STOPPED",
            "RESV_DEL_HOLD",
        ]
        .contains(&self.state.as_str())
    }
}

/// The records of `scontrol show job -o` (one line per job). The fields read come before any
/// that hold free text (`Command=`, `WorkDir=` may hold spaces), so the first `KEY=` wins.
fn parse_records(text: &str) -> Vec<JobRecord> {
    text.lines()
        .filter(|l| l.contains("JobState="))
        .map(|line| {
            let field = |key: &str| {
                line.split_whitespace()
                    .find_map(|w| w.strip_prefix(key)?.strip_prefix('='))
                    .map(str::to_string)
            };
            JobRecord {
                array_task: field("ArrayTaskId"),
                state: field("JobState").unwrap_or_default(),
                exit_code: field("ExitCode").unwrap_or_else(|| "?".into()),
                reason: field("Reason").unwrap_or_else(|| "None".into()),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::farm::slurm::testing::*;
    use std::cell::RefCell;

    fn record(id: &str, task: Option<u32>, state: &str, exit: &str) -> String {
        let task = task.map_or_else(String::new, |t| t.to_string());
        record_of(id, &task, state, exit, "None")
    }

    /// A line of `scontrol show job -o` (`tasks` empty: not an array).
    fn record_of(id: &str, tasks: &str, state: &str, exit: &str, reason: &str) -> String {
        let tasks = if tasks.is_empty() {
            String::new()
        } else {
            format!("ArrayJobId=12 ArrayTaskId={tasks} ")
        };
        format!(
            "JobId={id} {tasks}JobName=beamrad-render UserId=root(0) JobState={state} \
             Reason={reason} Dependency=(null) ExitCode={exit} Command=/a b/render.sh\n"
        )
    }

    #[test]
    fn a_failed_prepare_is_named_and_the_tasks_it_cancelled_with_it() {
        let dir = tempfile::tempdir().unwrap();
        let farm = Farm::plan(&request(dir.path())).unwrap();
        farm.write_scripts().unwrap();
        let s = Submission {
            prepare: Some("11".into()),
            array: "12".into(),
            assemble: "13".into(),
        };
        let slurm = FakeSlurm::new(None);
        slurm.states.borrow_mut().extend([
            ("13".into(), vec![Some(record("13", None, "FAILED", "1:0"))]),
            (
                "12".into(),
                vec![Some(record_of(
                    "12",
                    "0-3",
                    "CANCELLED",
                    "0:0",
                    "DependencyNeverSatisfied",
                ))],
            ),
            ("11".into(), vec![Some(record("11", None, "FAILED", "1:0"))]),
        ]);
        let outcome = farm
            .wait(&s, &slurm, Duration::from_millis(1), &|_| {})
            .unwrap();
        let lines = farm.describe_failure(&s, &outcome);
        assert_eq!(lines.len(), 6, "{lines:?}");
        assert!(lines[0].starts_with("prepare failed: job 11 FAILED, exit code 1:0, log"));
        assert!(lines[0].ends_with("logs/prepare-11.log"), "{}", lines[0]);
        for (i, line) in lines[1..5].iter().enumerate() {
            let start = format!(
                "tile {i}/4 missing: job 12_{i} (CANCELLED, exit code 0:0, reason \
                 DependencyNeverSatisfied), log"
            );
            assert!(line.starts_with(&start), "{line}");
        }
        let r = |tasks: &str| JobRecord {
            array_task: Some(tasks.into()),
            state: "PENDING".into(),
            exit_code: "0:0".into(),
            reason: "None".into(),
        };
        assert!(r("1,5-7%2").covers(6) && !r("1,5-7%2").covers(4) && r("[3]").covers(3));
    }

    #[test]
    fn wait_reports_success_or_each_missing_tile_with_its_task_state() {
        let dir = tempfile::tempdir().unwrap();
        let farm = Farm::plan(&request(dir.path())).unwrap();
        farm.write_scripts().unwrap();
        let s = Submission {
            prepare: Some("11".into()),
            array: "12".into(),
            assemble: "13".into(),
        };
        let fast = Duration::from_millis(1);
        let slurm = FakeSlurm::new(None);
        slurm.states.borrow_mut().push((
            "13".into(),
            vec![
                Some(record("13", None, "PENDING", "0:0")),
                Some(record("13", None, "RUNNING", "0:0")),
                Some(record("13", None, "COMPLETED", "0:0")),
            ],
        ));
        let heard = RefCell::new(Vec::new());
        let progress = |l: &str| heard.borrow_mut().push(l.to_string());
        assert_eq!(
            farm.wait(&s, &slurm, fast, &progress).unwrap(),
            Outcome::Assembled
        );
        assert_eq!(heard.borrow().len(), 3, "{:?}", heard.borrow());

        // Forgotten by Slurm: the assemble script's marker tells.
        let slurm = FakeSlurm::new(None);
        assert!(matches!(
            farm.wait(&s, &slurm, fast, &|_| {}).unwrap(),
            Outcome::Failed { .. }
        ));
        std::fs::write(farm.log(Job::Assemble, "13").with_extension("done"), "").unwrap();
        assert_eq!(
            farm.wait(&s, &slurm, fast, &|_| {}).unwrap(),
            Outcome::Assembled
        );

        for i in [0, 1, 3] {
            std::fs::write(farm.tile(i), "").unwrap();
        }
        let slurm = FakeSlurm::new(None);
        let tasks: String = (0..4)
            .map(|i| {
                let (state, exit) = if i == 2 {
                    ("FAILED", "2:0")
                } else {
                    ("COMPLETED", "0:0")
                };
                record(&(20 + i).to_string(), Some(i), state, exit)
            })
            .collect();
        slurm.states.borrow_mut().extend([
            ("13".into(), vec![Some(record("13", None, "FAILED", "1:0"))]),
            ("12".into(), vec![Some(tasks)]),
            (
                "11".into(),
                vec![Some(record("11", None, "COMPLETED", "0:0"))],
            ),
        ]);
        let outcome = farm.wait(&s, &slurm, fast, &|_| {}).unwrap();
        let tile = FailedTile {
            index: 2,
            job: "12_2".into(),
            state: Some("FAILED, exit code 2:0".into()),
            log: farm.log(Job::Render, "12_2"),
        };
        assert_eq!(
            outcome,
            Outcome::Failed {
                prepare: None,
                tiles: vec![tile],
                assemble: "FAILED, exit code 1:0".into()
            }
        );
        let lines = farm.describe_failure(&s, &outcome);
        assert!(lines[0].starts_with("tile 2/4 missing: job 12_2 (FAILED, exit code 2:0), log"));
        assert!(lines[1].starts_with("assemble job 13 FAILED, exit code 1:0: log"));
    }
}
