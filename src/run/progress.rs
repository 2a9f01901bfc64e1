//! Progress of a campaign run on stderr: a bar with rate and ETA on a terminal, a plain line
//! every few seconds otherwise (logs of cron and CI), nothing when quiet.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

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
    done: u64,
    started: Instant,
    last_line: Instant,
    bar: Option<ProgressBar>,
    lines: bool,
}

impl Progress {
    pub fn new(mode: Mode, total: u64) -> Self {
        let terminal = std::io::stderr().is_terminal();
        let bar = (mode == Mode::Auto && terminal).then(|| {
            let bar = ProgressBar::new(total);
            bar.set_style(
                ProgressStyle::with_template(
                    "{bar:40} {pos}/{len} runs  {per_sec}  ETA {eta}  {msg}",
                )
                .expect("valid template"),
            );
            bar
        });
        Progress {
            total,
            done: 0,
            started: Instant::now(),
            last_line: Instant::now(),
            bar,
            lines: mode == Mode::Auto && !terminal,
        }
    }

    pub fn advance(&mut self, runs: u64) {
        self.done += runs;
        if let Some(bar) = &self.bar {
            bar.inc(runs);
        } else if self.lines && (self.last_line.elapsed() >= LINE_EVERY || self.done == self.total)
        {
            self.last_line = Instant::now();
            let secs = self.started.elapsed().as_secs_f64().max(1e-9);
            let rate = self.done as f64 / secs;
            let eta = (self.total - self.done) as f64 / rate.max(1e-9);
            eprintln!(
                "progress: {}/{} runs ({:.0}%), {rate:.0} runs/s, ETA {eta:.0} s",
                self.done,
                self.total,
                100.0 * self.done as f64 / self.total.max(1) as f64
            );
        }
    }

    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}
