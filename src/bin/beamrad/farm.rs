//! `farm slurm`: a render as jobs of a scheduler (the logic is `beamrad::farm::slurm`).

use std::io::IsTerminal;

use crate::{internal, usage, Failure};

pub(crate) fn cmd_farm_slurm(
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
