//! Progress of long experiments, reported to whoever runs them (a terminal bar, a notebook, or
//! nobody).

/// Receives the progress of an experiment. Every method has an empty default, so an
/// implementation picks what it shows. Phases do not overlap: [`Progress::begin`] …
/// [`Progress::finish`]; [`Progress::advance`] may be called from several threads at once.
pub trait Progress: Sync {
    /// A phase of `total` units begins (`label` such as `collect` or a controller's name,
    /// `unit` such as `samples` or `episodes`).
    fn begin(&self, label: &str, unit: &'static str, total: u64) {
        let _ = (label, unit, total);
    }

    /// `n` more units of the current phase are done; `message` is a short status (may be
    /// empty).
    fn advance(&self, n: u64, message: &str) {
        let _ = (n, message);
    }

    /// The current phase ended.
    fn finish(&self) {}

    /// A stage of a multi-stage pipeline begins (e.g. `[2/5] data collection: 400 samples`).
    fn stage(&self, message: &str) {
        let _ = message;
    }
}

/// Reports nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct Silent;

impl Progress for Silent {}
