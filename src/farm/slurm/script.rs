//! The text of the three job scripts, and shell quoting: every path and value reaches beamrad
//! as one word, whatever spaces or quotes it holds.

use std::fmt::Write as _;

use super::{Farm, Job};

/// `s` as one shell word: bare when it holds only characters no shell treats specially, else
/// in single quotes (inside which only `'` itself needs care).
pub fn shell_quote(s: &str) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c);
    if !s.is_empty() && s.chars().all(plain) {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

fn shell_words<S: AsRef<str>>(words: &[S]) -> String {
    words
        .iter()
        .map(|w| shell_quote(w.as_ref()))
        .collect::<Vec<_>>()
        .join(" ")
}

impl Farm {
    /// The text of `job`'s script.
    pub fn script_text(&self, job: Job) -> String {
        let q = |s: &str| shell_quote(s);
        let n = self.tiles;
        let mut s = String::from("#!/bin/bash\n");
        let command = |tail: &[&str]| {
            let mut words = vec![self.beamrad.as_str(), job.name(), self.scene.as_str()];
            words.extend(self.scene_args.iter().map(String::as_str));
            let mut line = shell_words(&words);
            for t in tail {
                line.push(' ');
                line.push_str(t);
            }
            line
        };
        match job {
            Job::Prepare => {
                // The scene's name stays out of the comments: a newline in a file name would
                // end the comment and run the rest.
                let _ = writeln!(
                    s,
                    "# beamrad farm slurm, job 1 of 3: trace the photon maps once; the {n}\n\
                     # render tasks then read them from the maps file."
                );
                s.push_str("exec ");
                s.push_str(&command(&["-o", &q(&self.maps), "--quiet"]));
                s.push('\n');
            }
            Job::Render => {
                let _ = write!(
                    s,
                    "# beamrad farm slurm, job 2 of 3: task i of the array renders band i of {n}.\n\
                     # Exit code 1 (an internal failure) is retried here, up to {r} times; 2 (bad\n\
                     # input) is not: it would fail the same way again.\n\
                     set -u\n\
                     i=${{SLURM_ARRAY_TASK_ID:?run this as a task of a Slurm array job}}\n\
                     tiles={tiles}\n\
                     retries={r}\n\
                     attempt=0\n\
                     while true; do\n  {render}\n  status=$?\n\
                     \x20 if [ \"$status\" -ne 1 ] || [ \"$attempt\" -ge \"$retries\" ]; then\n\
                     \x20   exit \"$status\"\n  fi\n\
                     \x20 attempt=$((attempt + 1))\n\
                     \x20 echo \"beamrad farm: tile $i/{n} exited with code 1; retry $attempt of $retries\" >&2\n\
                     done\n",
                    r = self.retries,
                    tiles = q(&self.tiles_dir()),
                    render = command(&[
                        "--maps",
                        &q(&self.maps),
                        "--tile",
                        &format!("\"$i/{n}\""),
                        "-o",
                        "\"$tiles/tile-$i.exr\"",
                        "--quiet",
                    ]),
                );
            }
            Job::Assemble => {
                let _ = write!(
                    s,
                    "# beamrad farm slurm, job 3 of 3: once every task of the array has ended,\n\
                     # whatever its exit code, paste the {n} bands into the image; name each\n\
                     # missing band with its task's job id and log, and fail.\n\
                     set -u\n\
                     array=${{1:?the array job id}}\n\
                     tiles={tiles}\n\
                     logs={logs}\n\
                     missing=0\n\
                     for ((i = 0; i < {n}; i++)); do\n\
                     \x20 if [ ! -f \"$tiles/tile-$i.exr\" ]; then\n\
                     \x20   echo \"beamrad farm: tile $i/{n} is missing: job ${{array}}_$i, log $logs/render-${{array}}_$i.log\" >&2\n\
                     \x20   missing=$((missing + 1))\n\
                     \x20 fi\n\
                     done\n\
                     if [ \"$missing\" -gt 0 ]; then\n\
                     \x20 echo \"beamrad farm: $missing of {n} tiles missing; nothing assembled\" >&2\n\
                     \x20 exit 1\n\
                     fi\n\
                     {beamrad} assemble \"$tiles\"/tile-{{0..{last}}}.exr -o {out} || exit $?\n\
                     # The sign of success once Slurm has forgotten the job (MinJobAge).\n\
                     : > \"$logs/assemble-${{SLURM_JOB_ID:-0}}.done\"\n",
                    tiles = q(&self.tiles_dir()),
                    logs = q(&self.logs_dir()),
                    last = n - 1,
                    beamrad = q(&self.beamrad),
                    out = q(&self.output),
                );
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::farm::slurm::testing::*;
    use std::process::Command;

    #[test]
    fn paths_with_spaces_and_quotes_reach_beamrad_intact() {
        let dir = tempfile::tempdir().unwrap();
        let base = dir.path().join("it's a dir");
        std::fs::create_dir(&base).unwrap();
        let mut r = request(&base);
        r.overrides
            .push(r#"medium.0.name="it's $x smoke""#.parse().unwrap());
        fake_beamrad(&r.beamrad, &[]);
        let farm = Farm::plan(&r).unwrap();
        farm.write_scripts().unwrap();
        let work = base.join("box-farm");
        assert!(run_script(&farm, Job::Prepare, None, &[]).status.success());
        let out = run_script(&farm, Job::Render, Some(3), &[]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let maps = work.join("maps.bpm").to_str().unwrap().to_string();
        let s = scene().to_str().unwrap().to_string();
        let sets = [
            "--set",
            "render.width=64",
            "--set",
            "render.height=48",
            "--set",
            r#"medium.0.name="it's $x smoke""#,
        ];
        let mut prepare = vec!["prepare", &s];
        prepare.extend(sets);
        prepare.extend(["-o", &maps, "--quiet"]);
        let tile = work.join("tiles/tile-3.exr").to_str().unwrap().to_string();
        let mut render = vec!["render", &s];
        render.extend(sets);
        render.extend(["--maps", &maps, "--tile", "3/4", "-o", &tile, "--quiet"]);
        assert_eq!(runs(&base), vec![prepare, render]);
        // The dry run's lines are shell: a quoted path comes back whole, the ids as variables.
        let text = farm.dry_run();
        assert!(text.contains("--dependency=afterok:$prepare"), "{text}");
        assert!(text.contains("assemble.sh' $array\n"), "{text}");
        let echo = Command::new("bash")
            .arg("-c")
            .arg(format!("printf '%s\\n' {}", shell_quote(&maps)))
            .output()
            .unwrap();
        assert_eq!(String::from_utf8_lossy(&echo.stdout), format!("{maps}\n"));
    }

    #[test]
    fn a_task_retries_exit_code_1_up_to_the_limit_and_never_exit_code_2() {
        let dir = tempfile::tempdir().unwrap();
        let r = request(dir.path());
        let farm = Farm::plan(&r).unwrap();
        farm.write_scripts().unwrap();
        let attempts = |codes: &[u8]| {
            fake_beamrad(&r.beamrad, codes);
            let _ = std::fs::remove_file(dir.path().join("argv"));
            let out = run_script(&farm, Job::Render, Some(1), &[]);
            (runs(dir.path()).len(), out.status.code().unwrap())
        };
        assert_eq!(attempts(&[]), (1, 0));
        assert_eq!(
            attempts(&[1, 1]),
            (3, 0),
            "two retries, the third run succeeds"
        );
        assert_eq!(attempts(&[1, 1, 1, 1]), (3, 1), "at most two retries");
        assert_eq!(attempts(&[2]), (1, 2), "bad input is not retried");
        assert_eq!(attempts(&[1, 2]), (2, 2));
        assert_eq!(
            attempts(&[130]),
            (1, 130),
            "an interrupted task is not retried"
        );
    }

    #[test]
    fn assemble_names_each_missing_tile_with_its_job_and_log_or_pastes_all() {
        let dir = tempfile::tempdir().unwrap();
        let r = request(dir.path());
        fake_beamrad(&r.beamrad, &[]);
        let farm = Farm::plan(&r).unwrap();
        farm.write_scripts().unwrap();
        for i in [0, 2] {
            std::fs::write(farm.tile(i), "").unwrap();
        }
        let out = run_script(&farm, Job::Assemble, None, &["12"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1));
        let logs = dir.path().join("box-farm/logs");
        for i in [1, 3] {
            let line = format!(
                "tile {i}/4 is missing: job 12_{i}, log {}/render-12_{i}.log",
                logs.display()
            );
            assert!(err.contains(&line), "{err}");
        }
        assert!(err.contains("2 of 4 tiles missing"), "{err}");
        assert!(runs(dir.path()).is_empty(), "nothing assembled");
        for i in [1, 3] {
            std::fs::write(farm.tile(i), "").unwrap();
        }
        assert!(run_script(&farm, Job::Assemble, None, &["12"])
            .status
            .success());
        let tiles: Vec<String> = (0..4)
            .map(|i| farm.tile(i).to_str().unwrap().to_string())
            .collect();
        let mut expected = vec!["assemble".to_string()];
        expected.extend(tiles);
        expected.extend(["-o".into(), farm.output.clone()]);
        assert_eq!(runs(dir.path()), vec![expected]);
        assert!(logs.join("assemble-99.done").is_file());
    }
}
