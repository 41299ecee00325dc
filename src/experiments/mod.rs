//! Experiments: every experiment of the crate as a function from settings to a result, with
//! typed errors ([`ExperimentError`]) and optional progress ([`Progress`]); nothing here prints.
//! The `highmpc` command line parses its options, calls one of these and prints the result;
//! the Python package calls the same functions.
//!
//! - [`solve`]: one MPC problem, cold.
//! - [`search`]: Algorithm 1 at one start with its traversal comparison and learning curves.
//! - [`collect`] (settings, episodes) and [`collection`] (the resumable, sharded run and its
//!   manifest): Algorithm 2's data collection.
//! - [`train`]: the MLP from a folder of datasets.
//! - [`flight`]: one flight of one controller (the controllers' names, the loop's settings).
//! - [`eval`]: closed-loop evaluation of controllers, and recorded single flights;
//!   [`report`]: one controller's statistics over its episodes and their table, on any track.
//! - [`robustness`]: every controller under each perturbation of the world, over levels.
//! - [`difficulty`]: the map of task parameters where the traversal time's choice matters.
//! - [`tuning`]: `heuristic:tuned`, the distance/speed rule's `V` chosen on tuning starts.
//! - [`track`](mod@track): tracks of gates: the search over one traversal time per gate, and
//!   the closed-loop evaluation.
//! - [`reproduce`]: the whole pipeline on the single gate or a track, stage by stage to typed
//!   results; [`track_reproduce`]: the stages only a track has; [`reproduce_report`]: the
//!   report, rendered from those results.
//! - [`bench`](mod@bench): solver and kernel benchmarks.
//! - [`stats`]: the quantiles every experiment reports; [`figures`]: the experiments' figures.

/// Appends formatted text to a `String` (the results' text renderings); `push_line!` adds a
/// newline. Writing to a `String` cannot fail.
macro_rules! push {
    ($s:expr, $($arg:tt)*) => {{
        let _ = std::fmt::Write::write_fmt(&mut $s, format_args!($($arg)*));
    }};
}
macro_rules! push_line {
    ($s:expr, $($arg:tt)*) => {{
        push!($s, $($arg)*);
        $s.push('\n');
    }};
}

pub mod bench;
pub mod collect;
pub mod collection;
pub mod difficulty;
pub mod error;
pub mod eval;
pub mod figures;
pub mod flight;
pub mod progress;
pub mod report;
pub mod reproduce;
pub mod reproduce_report;
pub mod reproduce_scale;
pub mod robustness;
pub mod search;
pub mod solve;
pub mod stats;
pub mod track;
pub mod track_reproduce;
pub mod train;
pub mod tuning;

pub use error::ExperimentError;
pub use progress::{Progress, Silent};
