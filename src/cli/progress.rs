//! The library's progress reports on standard error: a bar on a terminal, plain lines every
//! five seconds otherwise, nothing when quiet; pipeline stages always as plain lines.

use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// One [`Progress`](highmpc::experiments::Progress) phase at a time.
pub struct Terminal {
    quiet: bool,
    current: Mutex<Option<Phase>>,
}

/// A phase of `total` units: its bar, or the state of its plain lines.
struct Phase {
    bar: Option<ProgressBar>,
    label: String,
    unit: &'static str,
    total: u64,
    done: u64,
    start: Instant,
    last_print: Instant,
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
        let bar = (!self.quiet && std::io::stderr().is_terminal()).then(|| {
            let style = ProgressStyle::with_template(
                "{prefix:>10} [{bar:30}] {pos}/{len} ({per_sec}, ETA {eta}) {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ");
            let b = ProgressBar::new(total).with_style(style);
            b.set_prefix(format!("{label} ({unit})"));
            b
        });
        let now = Instant::now();
        if let Ok(mut c) = self.current.lock() {
            *c = Some(Phase {
                bar,
                label: label.to_string(),
                unit,
                total,
                done: 0,
                start: now,
                last_print: now,
            });
        }
    }

    fn advance(&self, n: u64, message: &str) {
        let Ok(mut c) = self.current.lock() else {
            return;
        };
        let Some(p) = c.as_mut() else { return };
        if let Some(b) = &p.bar {
            b.inc(n);
            b.set_message(message.to_string());
            return;
        }
        p.done += n;
        let now = Instant::now();
        if self.quiet || now.duration_since(p.last_print) < Duration::from_secs(5) {
            return;
        }
        p.last_print = now;
        let rate = p.done as f64 / now.duration_since(p.start).as_secs_f64().max(1e-9);
        let eta = p.total.saturating_sub(p.done) as f64 / rate.max(1e-9);
        eprintln!(
            "{}: {}/{} {} ({rate:.1}/s, ETA {eta:.0} s) {message}",
            p.label, p.done, p.total, p.unit
        );
    }

    fn finish(&self) {
        if let Ok(mut c) = self.current.lock() {
            if let Some(bar) = c.take().and_then(|p| p.bar) {
                bar.finish();
            }
        }
    }

    fn stage(&self, message: &str) {
        eprintln!("{message}");
    }
}
