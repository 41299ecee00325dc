//! Figures: learning curves, planned trajectories, training loss, flight panels and an animated
//! 3-D view of a flight through the swinging gate.
//!
//! The module knows nothing of the rest of the crate: every function takes plain data
//! ([`LearningCurve`], [`PolicyTrace`], [`PlanSeries`], [`GateSeries`], [`Flight`]) and writes
//! files. Each static figure is written twice, as `<stem>.png` and `<stem>.svg` (the extension
//! is appended to the stem, never substituted); [`flight_gif`] writes one GIF.
//!
//! * Text is rendered with the DejaVu Sans font embedded in the binary, registered once with
//!   plotters' `ab_glyph` support under the family `"sans-serif"`, so no system font is needed.
//! * Files are written atomically: each is rendered to a temporary file in the destination
//!   folder and renamed over the destination only once complete, so a good existing file is
//!   never replaced by a partial one and a failed call leaves no partial or temporary file
//!   behind. (Both renderings of a figure are finished before either is renamed; only a failed
//!   rename of the SVG can leave the new PNG next to the old SVG.)
//! * Data are never trusted: values that are not finite (or absurdly large, `|v| >= 1e15`) are
//!   skipped, lines are broken where such values occur, series of unequal lengths are truncated
//!   to the shorter one and empty inputs give an empty (but valid) figure. No input panics.

mod anim;
mod difficulty;
mod figures;
mod output;
mod panel;
#[cfg(test)]
mod tests;
mod track;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

pub use anim::{flight_frame_rgb, flight_gif};
pub use difficulty::{margin_curves, MarginCurve, MarginPanel};
pub use figures::{
    flight_panels, learning_curves, loss_curve, planned_trajectories, rate_curves, RateCurve,
};
pub use track::{reward_heatmap, track_flights, Landscape, TrackFlight, TrackGates};

/// An error while rendering or writing a figure; every variant names the file concerned.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Creating, writing, syncing or renaming a file failed.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// The file that could not be written.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// plotters failed while drawing or encoding the figure.
    #[error("cannot render {}: {message}", path.display())]
    Render {
        /// The file being rendered.
        path: PathBuf,
        /// plotters' description of the failure.
        message: String,
    },
    /// The embedded font could not be registered with plotters.
    #[error("cannot render {}: the embedded DejaVu Sans font could not be loaded", path.display())]
    Font {
        /// The file being rendered.
        path: PathBuf,
    },
}

/// Mean reward per policy-search iteration over seeds, for one setting (e.g. one β0).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LearningCurve {
    /// Legend entry, e.g. `"β0 = 1.0"`.
    pub label: String,
    /// Mean over seeds of the reward at each iteration (iteration `i` is `mean\[i\]`).
    pub mean: Vec<f64>,
    /// Standard deviation over seeds at each iteration; the band is `mean ± std`.
    pub std: Vec<f64>,
}

/// The policy's Gaussian over the decision variable (e.g. the traversal time) across iterations.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PolicyTrace {
    /// Mean of the policy at each iteration.
    pub mu: Vec<f64>,
    /// Standard deviation of the policy at each iteration.
    pub sigma: Vec<f64>,
    /// The samples drawn at each iteration (`samples\[i\]` belongs to iteration `i`).
    pub samples: Vec<Vec<f64>>,
}

/// One planned trajectory: positions over time and the piecewise-constant inputs.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PlanSeries {
    /// Legend entry, e.g. `"High-MPC"`.
    pub label: String,
    /// Times of the planned states \[s\].
    pub t: Vec<f64>,
    /// Planned positions (px, py, pz) \[m\] at `t`.
    pub pos: Vec<[f64; 3]>,
    /// Times at which each input starts to be applied \[s\].
    pub t_input: Vec<f64>,
    /// Inputs (collective thrust c \[m/s²\], ωx, ωy, ωz \[rad/s\]), held from `t_input\[k\]` on.
    pub input: Vec<[f64; 4]>,
}

/// The gate centre's position over time.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GateSeries {
    /// Times \[s\].
    pub t: Vec<f64>,
    /// Gate centre (x, y, z) \[m\] at `t`.
    pub pos: Vec<[f64; 3]>,
}

/// A recorded closed-loop flight: the quadrotor, the gate, and what the controller planned.
///
/// All per-step vectors are indexed like `t`; shorter vectors are simply drawn shorter.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Flight {
    /// Time of each step \[s\].
    pub t: Vec<f64>,
    /// Quadrotor position \[m\].
    pub quad_pos: Vec<[f64; 3]>,
    /// Quadrotor velocity \[m/s\].
    pub quad_vel: Vec<[f64; 3]>,
    /// Quadrotor attitude as (roll, pitch, yaw) \[rad\].
    pub quad_euler: Vec<[f64; 3]>,
    /// Applied inputs (c \[m/s²\], ωx, ωy, ωz \[rad/s\]), held from `t\[k\]` to `t\[k + 1\]`.
    pub input: Vec<[f64; 4]>,
    /// Gate centre position \[m\].
    pub gate_pos: Vec<[f64; 3]>,
    /// Gate centre velocity \[m/s\].
    pub gate_vel: Vec<[f64; 3]>,
    /// Swing angle of the gate's cord about the x axis \[rad\] (0 = hanging straight down).
    pub gate_theta: Vec<f64>,
    /// Planned positions at each step (`plans\[k\]` is the plan computed at step `k`); may be
    /// empty.
    pub plans: Vec<Vec<[f64; 3]>>,
    /// Attitude quaternion (qw, qx, qy, qz), body to world.
    pub quad_quat: Vec<[f64; 4]>,
    /// Time at which the quadrotor crossed the gate plane, if it did.
    pub crossing_time: Option<f64>,
    /// Whether the crossing went through the gate, if known.
    pub passed: Option<bool>,
    /// Figure title.
    pub title: String,
    /// The pivot the gate's cord hangs from \[m\].
    pub pivot: [f64; 3],
    /// Gate extent across the cord \[m\] (1.0 in the paper).
    pub gate_width: f64,
    /// Gate extent along the cord \[m\] (0.5 in the paper).
    pub gate_height: f64,
}
