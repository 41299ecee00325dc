//! Progress reporting: a bar on a terminal, plain periodic lines otherwise.

use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Progress of a long job counted in units (samples, episodes, ...).
pub struct UnitProgress {
    bar: Option<ProgressBar>,
    label: String,
    unit: &'static str,
    total: u64,
    quiet: bool,
    state: Mutex<PlainState>,
}

struct PlainState {
    done: u64,
    start: Instant,
    last_print: Instant,
    message: String,
}

impl UnitProgress {
    /// A progress report for `total` units; `quiet` hides it.
    pub fn new(label: &str, unit: &'static str, total: u64, quiet: bool) -> Self {
        let bar = if !quiet && std::io::stderr().is_terminal() {
            let b = ProgressBar::new(total);
            b.set_style(
                ProgressStyle::with_template(
                    "{prefix:>10} [{bar:30}] {pos}/{len} ({per_sec}, ETA {eta}) {msg}",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
            b.set_prefix(format!("{label} ({unit})"));
            Some(b)
        } else {
            None
        };
        let now = Instant::now();
        Self {
            bar,
            label: label.to_string(),
            unit,
            total,
            quiet,
            state: Mutex::new(PlainState {
                done: 0,
                start: now,
                last_print: now,
                message: String::new(),
            }),
        }
    }

    /// Adds `n` finished units, with a status message (e.g. episodes, failures).
    pub fn advance(&self, n: u64, message: impl Into<String>) {
        let message = message.into();
        if let Some(b) = &self.bar {
            b.inc(n);
            b.set_message(message);
            return;
        }
        if self.quiet {
            return;
        }
        if let Ok(mut s) = self.state.lock() {
            s.done += n;
            s.message = message;
            let now = Instant::now();
            if now.duration_since(s.last_print) >= Duration::from_secs(5) {
                s.last_print = now;
                let elapsed = now.duration_since(s.start).as_secs_f64();
                let rate = s.done as f64 / elapsed.max(1e-9);
                let eta = (self.total.saturating_sub(s.done)) as f64 / rate.max(1e-9);
                eprintln!(
                    "{}: {}/{} {} ({:.1}/s, ETA {:.0} s) {}",
                    self.label, s.done, self.total, self.unit, rate, eta, s.message
                );
            }
        }
    }

    /// Ends the report.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish();
        }
    }
}

/// The library's progress reports rendered on standard error: one [`Progress`] per phase,
/// pipeline stages as plain lines.
pub struct Terminal {
    quiet: bool,
    current: Mutex<Option<UnitProgress>>,
}

impl Terminal {
    /// A renderer; `quiet` hides the phases (stages are still printed).
    pub fn new(quiet: bool) -> Self {
        Self {
            quiet,
            current: Mutex::new(None),
        }
    }
}

impl highmpc::experiments::Progress for Terminal {
    fn begin(&self, label: &str, unit: &'static str, total: u64) {
        if let Ok(mut c) = self.current.lock() {
            *c = Some(UnitProgress::new(label, unit, total, self.quiet));
        }
    }

    fn advance(&self, n: u64, message: &str) {
        if let Ok(c) = self.current.lock() {
            if let Some(p) = c.as_ref() {
                p.advance(n, message);
            }
        }
    }

    fn finish(&self) {
        if let Ok(mut c) = self.current.lock() {
            if let Some(p) = c.take() {
                p.finish();
            }
        }
    }

    fn stage(&self, message: &str) {
        eprintln!("{message}");
    }
}
