//! Progress of a campaign run on stderr: a bar with rate and ETA on a terminal, a plain line
//! every few seconds otherwise (logs of cron and CI), nothing when quiet; and the run's
//! warnings. Worker threads report each run as it ends, so progress moves even when single
//! runs are slow (margin searches).

use std::io::IsTerminal;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressState, ProgressStyle};

use adaptmc::run::Events;

/// Plain lines at most this often.
const LINE_EVERY: Duration = Duration::from_secs(10);

pub struct Progress {
    quiet: bool,
    terminal: bool,
    done: AtomicU64,
    started: Instant,
    /// When the last plain line was printed.
    last_line: Mutex<Instant>,
    bar: OnceLock<ProgressBar>,
}

impl Progress {
    /// Progress shown unless `quiet`; warnings are shown always.
    pub fn new(quiet: bool) -> Self {
        Progress {
            quiet,
            terminal: std::io::stderr().is_terminal(),
            done: AtomicU64::new(0),
            started: Instant::now(),
            last_line: Mutex::new(Instant::now()),
            bar: OnceLock::new(),
        }
    }

    /// Clears the bar, if there is one.
    pub fn finish(&self) {
        if let Some(bar) = self.bar.get() {
            bar.finish_and_clear();
        }
    }

    fn bar(&self, total: u64) -> &ProgressBar {
        self.bar.get_or_init(|| {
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
        })
    }
}

impl Events for Progress {
    fn flown(&self, runs: u64, total: u64) {
        if self.quiet {
            return;
        }
        let done = self.done.fetch_add(runs, Ordering::Relaxed) + runs;
        if self.terminal {
            self.bar(total).inc(runs);
            return;
        }
        let mut last = self.last_line.lock().expect("no thread panics holding it");
        if last.elapsed() < LINE_EVERY && done < total {
            return;
        }
        *last = Instant::now();
        let secs = self.started.elapsed().as_secs_f64().max(1e-9);
        let rate = done as f64 / secs;
        let eta = total.saturating_sub(done) as f64 / rate.max(1e-9);
        eprintln!(
            "progress: {done}/{total} runs ({:.0}%), {rate:.0} runs/s, ETA {eta:.0} s",
            100.0 * done as f64 / total.max(1) as f64
        );
    }

    fn warning(&self, text: &str) {
        match self.bar.get() {
            Some(bar) => bar.suspend(|| eprintln!("warning: {text}")),
            None => eprintln!("warning: {text}"),
        }
    }
}
