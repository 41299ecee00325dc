//! Algorithm 2 of Song & Scaramuzza 2020: the deep high-level policy.
//!
//! A small multilayer perceptron maps the observation of the `m` gates ahead (9 values each,
//! `o = s_quad − s_gate`, docs/problem.md §4) to the MPC's traversal time of each (docs/problem.md
//! §6); the single gate is the track of one gate, `m = 1`. This module holds
//!
//! - [`Dataset`]: the `(o, t_tra*)` samples that data collection records, `m` gates ahead, with
//!   the state they came from, stored as a numpy-readable `.npz` ([`Dataset::write_npz`],
//!   [`Dataset::read_npz`], [`Dataset::read_dir`]);
//! - [`train`]: the MLP `9·m → 32 → 32 → m` (ReLU) fitted by Adam on the mean squared error
//!   over the labels of gates (padding left out), with candle, deterministic given
//!   [`TrainSettings::seed`];
//! - [`track`]: the observation of a track's gates ahead;
//! - [`MlpPolicy`], what training returns: the network of any `m` with its input/output
//!   normalisation, the track it was trained for and its training record, saved as safetensors
//!   in the layout of PyTorch's `nn.Sequential(nn.Linear(9·m, 32), nn.ReLU(), nn.Linear(32, 32),
//!   nn.ReLU(), nn.Linear(32, m))` ([`policy_file`]; the single gate's with a JSON record
//!   beside it), with a plain-Rust forward pass for fast inference ([`MlpPolicy::predict`]),
//!   and the high-level policy of a track ([`flight`]).
//!
//! Every file is written atomically through [`crate::io`], so a reader never sees a partial file.

pub mod dataset;
pub mod flight;
pub mod mlp;
pub mod policy_file;
pub mod record;
pub mod save;
pub mod track;
pub mod training;

pub use dataset::{Dataset, DatasetError, Origin, Sample, SampleOrigin};
pub use mlp::{sidecar_path, MlpPolicy, HIDDEN_DIM, OBS_DIM, SINGLE_TRACK};
pub use record::{EpochReport, LearnError, TrainRecord, TrainSettings, Training, TrainingInfo};
pub use training::{train, TrainResult};

#[cfg(test)]
use std::fs;
#[cfg(test)]
use std::path::PathBuf;
#[cfg(test)]
use std::sync::atomic::{AtomicU64, Ordering};

#[cfg(test)]
/// A fresh, empty folder under the system's temporary directory for one test.
pub(crate) fn scratch_dir(tag: &str) -> PathBuf {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let dir = std::env::temp_dir().join(format!(
        "highmpc-learn-{tag}-{}-{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}
