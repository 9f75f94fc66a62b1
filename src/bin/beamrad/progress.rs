//! Progress on a terminal and interrupts: what every long command shows and how it stops.

use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use crate::Failure;

/// A progress bar on stderr while a terminal is attached and not `--quiet`.
pub(crate) fn progress_bar(quiet: bool) -> Option<indicatif::ProgressBar> {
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
pub(crate) struct Progress {
    bar: Option<indicatif::ProgressBar>,
    stage: Mutex<String>,
}

impl Progress {
    pub(crate) fn new(quiet: bool) -> Progress {
        Progress {
            bar: progress_bar(quiet),
            stage: Mutex::new(String::new()),
        }
    }

    /// The library's progress callback: `(stage, done, total)`, from worker threads.
    pub(crate) fn report(&self, name: &str, done: u64, total: u64) {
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

    /// A line above the bar (a finished pass); nothing without a bar (not a terminal, or
    /// `--quiet`).
    pub(crate) fn println(&self, line: &str) {
        if let Some(b) = &self.bar {
            b.println(line);
        }
    }

    pub(crate) fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// SIGINT/SIGTERM set the returned cancel flag, so the work stops at its next check and
/// nothing is written. The second flag is to be set once outputs are being written: from then
/// on a signal no longer ends the process early (a temporary file could be left behind).
pub(crate) fn cancel_on_signal() -> (Arc<AtomicBool>, Arc<AtomicBool>) {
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

pub(crate) fn interrupted() -> Failure {
    Failure {
        code: 130,
        message: "interrupted: nothing was written".into(),
    }
}
