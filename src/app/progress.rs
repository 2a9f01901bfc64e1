//! Progress of a campaign run on stderr: a bar with rate and ETA on a terminal, a plain line
//! every few seconds otherwise (logs of cron and CI), nothing when quiet. Worker threads
//! report each run as it ends, so progress moves even when single runs are slow (margin
//! searches).

use std::io::IsTerminal;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressState, ProgressStyle};

/// How progress is shown.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// A bar on a terminal, plain lines otherwise.
    Auto,
    Quiet,
}

/// Plain lines at most this often.
const LINE_EVERY: Duration = Duration::from_secs(10);

pub struct Progress {
    total: u64,
    done: AtomicU64,
    started: Instant,
    /// When the last plain line was printed; `None` when plain lines are off.
    last_line: Option<Mutex<Instant>>,
    bar: Option<ProgressBar>,
}

impl Progress {
    pub fn new(mode: Mode, total: u64) -> Self {
        let terminal = std::io::stderr().is_terminal();
        let bar = (mode == Mode::Auto && terminal).then(|| {
            let bar = ProgressBar::new(total);
            // The rate as the plain lines give it, `54 runs/s`, not indicatif's `54.4812/s`.
            let rate = |state: &ProgressState, w: &mut dyn std::fmt::Write| {
                let _ = write!(w, "{:.0} runs/s", state.per_sec());
            };
            bar.set_style(
                ProgressStyle::with_template("{bar:40} {pos}/{len} runs  {rate}  ETA {eta}")
                    .expect("valid template")
                    .with_key("rate", rate),
            );
            bar
        });
        Progress {
            total,
            done: AtomicU64::new(0),
            started: Instant::now(),
            last_line: (mode == Mode::Auto && !terminal).then(|| Mutex::new(Instant::now())),
            bar,
        }
    }

    /// Counts `runs` more as done; safe to call from any thread.
    pub fn advance(&self, runs: u64) {
        let done = self.done.fetch_add(runs, Ordering::Relaxed) + runs;
        if let Some(bar) = &self.bar {
            bar.inc(runs);
            return;
        }
        let Some(last_line) = &self.last_line else {
            return;
        };
        let mut last = last_line.lock().expect("no thread panics holding it");
        if last.elapsed() < LINE_EVERY && done < self.total {
            return;
        }
        *last = Instant::now();
        let secs = self.started.elapsed().as_secs_f64().max(1e-9);
        let rate = done as f64 / secs;
        let eta = self.total.saturating_sub(done) as f64 / rate.max(1e-9);
        eprintln!(
            "progress: {done}/{} runs ({:.0}%), {rate:.0} runs/s, ETA {eta:.0} s",
            self.total,
            100.0 * done as f64 / self.total.max(1) as f64
        );
    }

    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}
