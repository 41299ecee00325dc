//! The high-level policy network, one type for the single gate and for a track: [`MlpPolicy`],
//! the MLP `9·m → 32 → 32 → m` with ReLU for `m` gates ahead (`m = 1`: the single gate's
//! `9 → 32 → 32 → 1`), its forward pass and its files here; trained by Adam on the mean squared
//! error (docs/problem.md §6) in [`training`](super::training) (the single gate's
//! [`Dataset`](super::Dataset)) or [`track`](super::track) (a track's, with `m` labels per row).
//!
//! # Training the single gate's network ([`train`](super::training::train), in [`training`](super::training))
//! - **Split**: a seeded permutation of the samples; the first `round(f·n)` (at least one) are
//!   the validation set, the rest the training set. The split is by sample, like the reference
//!   code: consecutive steps of one episode are similar, so validation error measured this way
//!   is somewhat optimistic.
//! - **Normalisation**: inputs by the training split's per-feature mean and standard deviation
//!   (population, floored at [`STD_FLOOR`]); the label likewise. The network learns
//!   `(t_tra − output_mean) / output_std` from `(o − input_mean) / input_std`; the four vectors
//!   are saved with the weights and applied by [`MlpPolicy::predict`].
//! - **Network**: three `candle_nn::Linear` layers whose variables live in a `candle_nn::VarMap`
//!   under the file's tensor names (`0.weight`, `0.bias`, …).
//! - **Initialisation**: PyTorch's default for `nn.Linear`: weight and bias uniform in
//!   `(−1/√fan_in, 1/√fan_in)`, drawn here from a seeded ChaCha8 generator.
//! - **Optimiser**: `candle_nn::AdamW` with `weight_decay = 0`, which is Adam (β = 0.9, 0.999,
//!   ε = 1e-8); mini-batches of a fresh seeded permutation every epoch, the last batch possibly
//!   smaller (PyTorch's `drop_last = False`).
//! - **Losses**: the training loss of an epoch is the mean of its mini-batch losses (weighted by
//!   batch size, each measured before its update step), the validation loss is measured after the
//!   epoch; both are in the label's units, s². The returned policy is the epoch with the lowest
//!   validation loss.
//! - **Determinism**: the seed fixes initialisation, split and every shuffle (three separate
//!   ChaCha8 streams); the arithmetic is single-threaded (below), so the same seed and data give
//!   bit-identical weights.
//!
//! # Threads and speed
//! Training runs on the calling thread. candle's CPU matrix product picks its parallelism from
//! `RAYON_NUM_THREADS` on every call, and when that variable is unset (or not a positive
//! integer) candle 0.11 falls back to `num_cpus::get_physical()`, which re-reads
//! `/proc/cpuinfo` on every product: measured here, 0.12 s per epoch instead of 0.04 (that, not
//! thread contention, is why two threads train slower than one here). candle has no
//! programmatic setting, so the first call of [`train`](super::training::train) sets `RAYON_NUM_THREADS` — only if it
//! does not already hold a positive integer — to the value rayon itself would use
//! (`RAYON_RS_NUM_CPUS` if valid, else `std::thread::available_parallelism()`): rayon's pools
//! are sized exactly as before, and candle stops probing the CPU. Threads are then avoided by
//! size: mini-batches are limited to [`MAX_BATCH_SIZE`] = 512 samples, so every product stays
//! below `gemm`'s threading threshold (48·48·256 multiply-adds; the largest here is
//! 512·32·32) and every element-wise kernel below candle's (65 536 elements), and both run on
//! the calling thread whatever the variables say; the per-epoch validation pass uses the
//! plain-Rust forward of [`MlpPolicy`], not candle. (Forcing `RAYON_NUM_THREADS=1` instead
//! would also shrink rayon's global pool for data collection in the same process.)
//!
//! # Forward pass
//! [`MlpPolicy::predict_into`] sums in one fixed order for every `m`, the single gate's since its
//! first version (so its predictions, and every closed loop flown with them, stay bit-identical):
//! a hidden unit starts from its bias and adds `w[i][j]·x[j]` for `j` in order; an output sums
//! `w[k][i]·relu(h[i])` from 0, then adds its bias, then `output_mean + output_std · (…)`.
//!
//! # Files ([`MlpPolicy::save`], [`MlpPolicy::load`])
//! One [policy file](super::policy_file) for any `m`: safetensors holding, as little-endian f32,
//! the tensors of PyTorch's `nn.Sequential(nn.Linear(9·m, 32), nn.ReLU(), nn.Linear(32, 32),
//! nn.ReLU(), nn.Linear(32, m))` — `0.weight` `\[32, 9·m\]`, `0.bias` `\[32\]`, `2.weight`
//! `\[32, 32\]`, `2.bias` `\[32\]`, `4.weight` `\[m, 32\]`, `4.bias` `\[m\]` (weights
//! `\[out, in\]`, `y = x Wᵀ + b`) — plus `input_mean`, `input_std` `\[9·m\]`, `output_mean`,
//! `output_std` `\[m\]`; its metadata names the architecture. In Python:
//! `w = safetensors.torch.load_file(p)`,
//! `net.load_state_dict({k: v for k, v in w.items() if k\[0\].isdigit()})`, then
//! `t_tra = w\["output_mean"\] + w\["output_std"\] * net((o - w\["input_mean"\]) / w\["input_std"\])`.
//!
//! The file's form follows what produced it, so both trainers write what they always have:
//! - the single gate's network (`highmpc train`): no track named, and beside it
//!   [`sidecar_path`] (`policy.json`: same stem, extension `json`) recording the architecture,
//!   the normalisation, the training settings and the per-epoch losses;
//! - a track's (`highmpc train --track`): the track and its [`TrackTrainRecord`] in the
//!   metadata, nothing beside it.
//!
//! Both are written atomically. [`MlpPolicy::load`] reads either (and the JSON track policies
//! of earlier versions); [`MlpPolicy::load_single_gate`], what the single gate's commands use,
//! refuses a policy of more than one gate ahead, saying what it holds and what was expected.

use super::policy_file::{
    architecture, FileError, PolicyTensors, ARCH_KEY, RECORD_KEY, TENSOR_NAMES, TRACK_KEY,
};
use super::track::TrackTrainRecord;
use crate::io::StagedFile;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Dimension of the observation (the network's input).
pub const OBS_DIM: usize = 9;
/// Width of both hidden layers.
pub const HIDDEN_DIM: usize = 32;
/// Floor on the standard deviations used for normalisation, so a (nearly) constant feature or
/// label does not blow up.
pub const STD_FLOOR: f64 = 1e-3;
/// Largest mini-batch: keeps every candle kernel single-threaded (see the [module](self) docs).
pub const MAX_BATCH_SIZE: usize = 512;
/// The architecture string stored in the safetensors metadata and checked on load.
pub const ARCHITECTURE: &str = "mlp 9-32-32-1 relu (torch nn.Sequential 0,2,4)";

/// What can go wrong while training, saving or loading a policy. Messages name the setting, the
/// file or the tensor concerned.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// A training setting is out of range (the field of [`TrainSettings`], its value, what is
    /// allowed).
    #[error("training settings: {0}")]
    Settings(#[from] crate::param::ParamError),
    /// The training data cannot be used (too few samples, inconsistent columns, non-finite).
    #[error("training data: {0}")]
    Data(String),
    /// The loss became NaN or infinite.
    #[error("training diverged in epoch {epoch} (0-based): the loss is not finite; lower the learning rate")]
    Diverged {
        /// The epoch (0-based).
        epoch: usize,
    },
    /// An error inside candle.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A policy file is not what it should be (not safetensors, wrong architecture, bad path).
    #[error("{}: {message}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// One tensor of a policy file is missing, unexpected, or has the wrong dtype, shape or
    /// values.
    #[error("{}: tensor `{tensor}`: {message}", path.display())]
    Tensor {
        /// The file.
        path: PathBuf,
        /// The tensor's name.
        tensor: String,
        /// What is wrong.
        message: String,
    },
}

crate::schema! {
/// Settings of [`train`](super::training::train); [`Default`] gives the reference code's values. The configuration
/// file's `[train]` table (without the seed, a command-line option).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainSettings {
    /// Passes over the training split; an integer in 1..=1000000. Default 1000.
    pub epochs: usize,
    /// Adam's step size; in (0, 1]. Default 1e-4.
    pub learning_rate: f64,
    /// Samples per mini-batch; an integer in 1..=512 ([`MAX_BATCH_SIZE`]). Default 128.
    pub batch_size: usize,
    /// Share of the samples held out for validation (and for choosing the best epoch); in
    /// (0, 0.5]. Default 0.1.
    pub validation_fraction: f64,
    /// Share of the samples held out for the final test (never used to choose anything); in
    /// [0, 0.5), and validation + test < 1. Default 0.1.
    pub test_fraction: f64,
    /// How the held-out samples are chosen: "episode" (whole episodes, **used**: neighbouring
    /// samples of one episode are 20 ms apart and nearly equal, so a split by sample leaks) or
    /// "sample" (single samples, the reference code's).
    pub split: SplitBy,
    /// Seed of initialisation, split and shuffles. Default 0. (Not read from the
    /// configuration file: a command-line option.)
    #[serde(skip_deserializing)]
    pub seed: u64,
}
}

impl Default for TrainSettings {
    fn default() -> Self {
        Self {
            epochs: 1000,
            learning_rate: 1e-4,
            batch_size: 128,
            validation_fraction: 0.1,
            test_fraction: 0.1,
            split: SplitBy::Episode,
            seed: 0,
        }
    }
}

/// How [`train`](super::training::train) holds samples out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SplitBy {
    /// Whole episodes (the dataset's `episode` column).
    Episode,
    /// Single samples.
    Sample,
}

impl crate::param::Schema for SplitBy {}

impl TrainSettings {
    /// Checks every field against its documented range; the error names the field.
    pub fn validate(&self) -> Result<(), LearnError> {
        use crate::param::{check, count};
        count("epochs", self.epochs as u64, 1, 1_000_000)?;
        let lr = self.learning_rate;
        check(
            lr > 0.0 && lr <= 1.0,
            "learning_rate",
            lr,
            "a number in (0, 1]",
        )?;
        count(
            "batch_size",
            self.batch_size as u64,
            1,
            MAX_BATCH_SIZE as u64,
        )?;
        let f = self.validation_fraction;
        check(
            f > 0.0 && f <= 0.5,
            "validation_fraction",
            f,
            "a number in (0, 0.5]",
        )?;
        let t = self.test_fraction;
        check(
            (0.0..0.5).contains(&t),
            "test_fraction",
            t,
            "a number in [0, 0.5)",
        )?;
        Ok(())
    }
}

/// Progress after one epoch, passed to [`train`](super::training::train)'s callback.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochReport {
    /// The epoch just finished (0-based).
    pub epoch: usize,
    /// Total number of epochs.
    pub epochs: usize,
    /// Training loss of this epoch, mean squared error in s².
    pub train_mse: f64,
    /// Validation loss after this epoch, mean squared error in s².
    pub validation_mse: f64,
    /// Epoch (0-based) with the lowest validation loss so far.
    pub best_epoch: usize,
    /// That lowest validation loss, s².
    pub best_validation_mse: f64,
    /// Time since training started.
    pub elapsed: Duration,
}

/// What happened during training: saved in the JSON beside the weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainRecord {
    /// Samples in the training split.
    pub n_train: usize,
    /// Samples in the validation split.
    pub n_validation: usize,
    /// Training loss per epoch (s²; index = 0-based epoch).
    pub train_mse: Vec<f64>,
    /// Validation loss per epoch (s²).
    pub validation_mse: Vec<f64>,
    /// The epoch (0-based index into the loss vectors) whose weights were kept.
    pub best_epoch: usize,
    /// Its validation loss, s².
    pub best_validation_mse: f64,
    /// `√best_validation_mse`: the policy's validation error in seconds.
    pub validation_rmse: f64,
    /// Standard deviation of the validation labels, s (the RMSE of predicting their mean).
    pub validation_label_std: f64,
    /// Samples in the test split (0 without one).
    #[serde(default)]
    pub n_test: usize,
    /// The kept epoch's RMSE on the test split, s (NaN without one).
    #[serde(default = "nan")]
    pub test_rmse: f64,
    /// Its RMSE on the test samples below the largest label (for the gate: before the gate,
    /// where the label is not the constant 2T), s.
    #[serde(default = "nan")]
    pub test_rmse_below_max: f64,
    /// Standard deviation of those test labels, s.
    #[serde(default = "nan")]
    pub test_label_std_below_max: f64,
    /// Wall-clock time of training, s.
    pub seconds: f64,
}

fn nan() -> f64 {
    f64::NAN
}

/// Settings and record of the training that produced a policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingInfo {
    /// The settings used.
    pub settings: TrainSettings,
    /// What happened.
    pub record: TrainRecord,
}

/// The outcome of [`train`](super::training::train).
#[derive(Debug, Clone)]
pub struct TrainResult {
    /// The best epoch's network (its [`MlpPolicy::training`] holds settings and record).
    pub policy: MlpPolicy,
    /// Per-epoch losses, best epoch, validation RMSE.
    pub record: TrainRecord,
}

/// How a policy was trained, as its files record it.
#[derive(Debug, Clone, PartialEq)]
pub enum Training {
    /// By [`train`](super::training::train) on the single gate's [`Dataset`](super::Dataset):
    /// settings and record, saved in the JSON beside the weights.
    Gate(TrainingInfo),
    /// By [`train_track`](super::track::train_track): the record, saved in the file's metadata.
    Track(TrackTrainRecord),
}

/// The track a single-gate policy flies (a file without a track named is this one's).
pub const SINGLE_TRACK: &str = "single";

/// A trained high-level policy: the MLP `9·m → 32 → 32 → m` (ReLU, f32) with its input and
/// output normalisation, for `m` gates ahead of the track it was trained for (`m = 1`: the
/// single gate's `9 → 32 → 32 → 1`).
///
/// [`MlpPolicy::predict_into`] is a plain-Rust forward pass (no candle, no threads, no
/// allocation), computing in f32 what the candle network computes.
#[derive(Debug, Clone, PartialEq)]
pub struct MlpPolicy {
    /// The track it was trained for ([`SINGLE_TRACK`] for the single gate).
    pub(super) track: String,
    /// Layers 0, 2, 4 as (weights row-major `[out, in]`, biases): `[32, 9·m]`, `[32, 32]`,
    /// `[m, 32]` (checked on construction, so the forward pass can index freely).
    pub(super) layers: Vec<(Vec<f32>, Vec<f32>)>,
    /// The first layer transposed, `[9·m, 32]`: the forward pass reads a column per input.
    pub(super) w1t: Vec<f32>,
    /// The second layer transposed, `[32, 32]`.
    pub(super) w2t: Vec<f32>,
    pub(super) input_mean: Vec<f32>,
    pub(super) input_std: Vec<f32>,
    pub(super) output_mean: Vec<f32>,
    pub(super) output_std: Vec<f32>,
    pub(super) training: Option<Training>,
}

/// The JSON file beside a single-gate policy's weights: `policy.safetensors` → `policy.json`
/// (same stem, extension replaced). [`MlpPolicy::save`] refuses a weights path ending in `.json`.
pub fn sidecar_path(weights: &Path) -> PathBuf {
    weights.with_extension("json")
}

/// `[rows, cols]` row-major → `[cols, rows]` row-major.
fn transpose(w: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    (0..cols * rows)
        .map(|k| w[(k % rows) * cols + k / rows])
        .collect()
}

impl MlpPolicy {
    /// The policy of a [policy file](super::policy_file)'s tensors, trained for `track`: checks
    /// them ([`PolicyTensors::check`]), then that the hidden layers are 32 wide and that there
    /// are 9 inputs per output. The metadata is not read. The error names the tensor.
    pub fn from_tensors(t: PolicyTensors, track: &str) -> Result<Self, FileError> {
        t.check()?;
        let (n_in, m) = (t.inputs(), t.outputs());
        for (k, name) in [(0, "0.weight"), (1, "2.weight")] {
            let h = t.layers[k].1.len();
            if h != HIDDEN_DIM {
                return Err(FileError::tensor(
                    name,
                    format!("has {h} rows (hidden units), expected {HIDDEN_DIM}"),
                ));
            }
        }
        if m == 0 || n_in != OBS_DIM * m {
            return Err(FileError::tensor(
                "input_mean",
                format!("{n_in} inputs for {m} outputs: expected {OBS_DIM} per gate ahead"),
            ));
        }
        Ok(Self {
            track: track.to_string(),
            w1t: transpose(&t.layers[0].0, HIDDEN_DIM, n_in),
            w2t: transpose(&t.layers[1].0, HIDDEN_DIM, HIDDEN_DIM),
            layers: t.layers,
            input_mean: t.input_mean,
            input_std: t.input_std,
            output_mean: t.output_mean,
            output_std: t.output_std,
            training: None,
        })
    }

    /// The policy's tensors in the [policy file](super::policy_file)'s form, with the
    /// architecture in the metadata.
    pub fn to_tensors(&self) -> PolicyTensors {
        PolicyTensors {
            layers: self.layers.clone(),
            input_mean: self.input_mean.clone(),
            input_std: self.input_std.clone(),
            output_mean: self.output_mean.clone(),
            output_std: self.output_std.clone(),
            metadata: BTreeMap::from([(ARCH_KEY.to_string(), self.architecture())]),
        }
    }

    /// The architecture as the file's metadata names it (`mlp 9-32-32-1 relu (torch
    /// nn.Sequential 0,2,4)` for the single gate).
    pub fn architecture(&self) -> String {
        architecture(self.inputs(), [HIDDEN_DIM; 2], self.outputs())
    }

    /// Observation values it reads, `9·m`.
    pub fn inputs(&self) -> usize {
        self.input_mean.len()
    }

    /// Gates ahead `m`: the traversal times it predicts.
    pub fn outputs(&self) -> usize {
        self.output_mean.len()
    }

    /// The track it was trained for ([`SINGLE_TRACK`] for a single-gate file).
    pub fn track(&self) -> &str {
        &self.track
    }

    /// Layers 0, 2, 4 of PyTorch's `nn.Sequential` as (weights row-major `[out, in]`, biases).
    pub fn layers(&self) -> &[(Vec<f32>, Vec<f32>)] {
        &self.layers
    }

    /// Per-input mean used for normalisation (`9·m`).
    pub fn input_mean(&self) -> &[f32] {
        &self.input_mean
    }

    /// Per-input standard deviation (floored) used for normalisation (`9·m`).
    pub fn input_std(&self) -> &[f32] {
        &self.input_std
    }

    /// Output de-normalisation `t_tra = output_mean + output_std · net(·)`: the means (`m`).
    pub fn output_mean(&self) -> &[f32] {
        &self.output_mean
    }

    /// The output standard deviations (`m`).
    pub fn output_std(&self) -> &[f32] {
        &self.output_std
    }

    /// Settings and record of [`train`](super::training::train) when it produced this policy;
    /// `None` for a loaded or a track's one.
    pub fn training(&self) -> Option<&TrainingInfo> {
        match &self.training {
            Some(Training::Gate(info)) => Some(info),
            _ => None,
        }
    }

    /// The record of [`train_track`](super::track::train_track) when it produced this policy,
    /// or when the file holds one.
    pub fn track_record(&self) -> Option<&TrackTrainRecord> {
        match &self.training {
            Some(Training::Track(record)) => Some(record),
            _ => None,
        }
    }

    /// The predicted traversal times `t_tra` (s) of the `m` gates ahead for an observation of
    /// `9·m` values (docs/problem.md §4; [`track_observation`](super::track::track_observation)
    /// on a track). Not clipped. See [`MlpPolicy::predict_into`].
    pub fn predict(&self, obs: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.outputs()];
        self.predict_into(obs, &mut out);
        out
    }

    /// [`MlpPolicy::predict`] into `out` (its first `m` values; no allocation): every output is
    /// NaN when `obs` has a non-finite entry or is not `9·m` long.
    pub fn predict_into(&self, obs: &[f64], out: &mut [f64]) {
        if obs.len() != self.inputs() || obs.iter().any(|v| !v.is_finite()) {
            out.iter_mut().for_each(|y| *y = f64::NAN);
            return;
        }
        let len = out.len();
        self.forward(|j| obs[j] as f32, |k, y| out[k] = y as f64, len);
    }

    /// [`MlpPolicy::predict_into`] on an f32 observation, as a [`Dataset`](super::Dataset)
    /// stores it, in f32 (NaN when `obs` is not `9·m` long; a non-finite entry is not checked).
    pub fn predict_f32(&self, obs: &[f32], out: &mut [f32]) {
        if obs.len() != self.inputs() {
            out.iter_mut().for_each(|y| *y = f32::NAN);
            return;
        }
        let len = out.len();
        self.forward(|j| obs[j], |k, y| out[k] = y, len);
    }

    /// The forward pass on the raw inputs `x(j)`, emitting the first `len` outputs. The
    /// summation order is fixed (the single gate's since its first version, so its predictions
    /// stay bit-identical): each hidden unit starts from its bias and adds `w[i][j]·x[j]` for
    /// `j` in order (vectorised over the 32 units); an output sums `w[k][i]·relu(h[i])` from 0,
    /// then adds its bias and de-normalises.
    fn forward(&self, x: impl Fn(usize) -> f32, mut emit: impl FnMut(usize, f32), len: usize) {
        let n_in = self.inputs();
        let mut h1 = [0f32; HIDDEN_DIM];
        h1.copy_from_slice(&self.layers[0].1);
        for (j, column) in self.w1t.chunks_exact(HIDDEN_DIM).enumerate().take(n_in) {
            let xj = (x(j) - self.input_mean[j]) / self.input_std[j];
            for (h, w) in h1.iter_mut().zip(column) {
                *h += w * xj;
            }
        }
        let mut h2 = [0f32; HIDDEN_DIM];
        h2.copy_from_slice(&self.layers[1].1);
        for (column, a) in self.w2t.chunks_exact(HIDDEN_DIM).zip(h1) {
            let a = a.max(0.0);
            for (h, w) in h2.iter_mut().zip(column) {
                *h += w * a;
            }
        }
        let (w3, b3) = &self.layers[2];
        for (k, row) in w3.chunks_exact(HIDDEN_DIM).enumerate().take(len) {
            let mut y = 0f32;
            for (w, h) in row.iter().zip(h2) {
                y += w * h.max(0.0);
            }
            emit(k, self.output_mean[k] + self.output_std[k] * (y + b3[k]));
        }
    }

    /// This policy if it is a single gate's (`m = 1`); otherwise an error naming the file, what
    /// it holds and what was expected.
    pub fn single_gate(self, path: &Path) -> Result<Self, LearnError> {
        if self.outputs() == 1 {
            return Ok(self);
        }
        Err(LearnError::File {
            path: path.to_path_buf(),
            message: format!(
                "a policy for {} gates ahead of track `{}` ({}), expected a single-gate policy \
                 ({}; a track's policy flies its track, `--track {}`)",
                self.outputs(),
                self.track,
                self.architecture(),
                ARCHITECTURE,
                self.track
            ),
        })
    }

    /// [`MlpPolicy::load`], then [`MlpPolicy::single_gate`]: what the single gate's commands
    /// read.
    pub fn load_single_gate(path: &Path) -> Result<Self, LearnError> {
        Self::load(path)?.single_gate(path)
    }

    /// Whether [`MlpPolicy::save`] writes the single gate's form (weights + JSON beside them):
    /// the single gate's network, unless [`train_track`](super::track::train_track) trained it.
    fn is_single_gate_file(&self) -> bool {
        self.track == SINGLE_TRACK
            && self.outputs() == 1
            && !matches!(self.training, Some(Training::Track(_)))
    }

    /// The JSON record written beside a single gate's weights.
    fn sidecar_json(&self, weights: &Path) -> serde_json::Value {
        let file = weights
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let t = self.to_tensors();
        let tensors: serde_json::Map<String, serde_json::Value> = TENSOR_NAMES
            .iter()
            .zip(t.shapes())
            .map(|(name, shape)| (name.to_string(), serde_json::json!(shape)))
            .collect();
        serde_json::json!({
            "format": "highmpc MLP policy",
            "weights": file,
            "architecture": {
                "name": self.architecture(),
                "layers": [OBS_DIM, HIDDEN_DIM, HIDDEN_DIM, 1],
                "activation": "relu",
                "pytorch": "nn.Sequential(nn.Linear(9, 32), nn.ReLU(), nn.Linear(32, 32), \
                            nn.ReLU(), nn.Linear(32, 1))",
                "tensors": tensors,
                "dtype": "float32",
            },
            "normalisation": {
                "formula": "t_tra = output_mean + output_std * net((obs - input_mean) / input_std)",
                "input_mean": self.input_mean,
                "input_std": self.input_std,
                "output_mean": self.output_mean[0],
                "output_std": self.output_std[0],
            },
            "input": "observation o = s_quad - s_gate: [dpx, dpy, dpz, droll, dpitch, dyaw, \
                      dvx, dvy, dvz] (docs/problem.md §4)",
            "output": "traversal time t_tra [s]",
            "record_units": "losses are mean squared errors in s^2 (training: mean over the \
                             epoch's mini-batches; validation: after the epoch); epochs are \
                             0-based indices into the loss lists",
            "training": self.training(),
        })
    }

    /// Saves the policy to `path` (safetensors, PyTorch layout; see the [module](self) docs),
    /// atomically. The single gate's network (unless
    /// [`train_track`](super::track::train_track) trained it) gets its JSON record beside it,
    /// at [`sidecar_path`]`(path)` (the JSON renamed into place first, the weights last); any
    /// other names its track and holds its record in the file's metadata. A path ending in
    /// `.json` is refused.
    pub fn save(&self, path: &Path) -> Result<(), LearnError> {
        let file_err = |message: String| LearnError::File {
            path: path.to_path_buf(),
            message,
        };
        if path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("json"))
        {
            return Err(file_err(
                "a policy is a .safetensors file (the single gate's JSON record goes beside it; \
                 JSON policies of earlier versions still load)"
                    .into(),
            ));
        }
        let io_err = |p: &Path| {
            let p = p.to_path_buf();
            move |source| LearnError::Io { path: p, source }
        };
        let mut t = self.to_tensors();
        if !self.is_single_gate_file() {
            let record = serde_json::to_string(&self.track_record())
                .map_err(|e| file_err(format!("cannot encode the record: {e}")))?;
            t.metadata.insert(TRACK_KEY.into(), self.track.clone());
            t.metadata.insert(RECORD_KEY.into(), record);
            let st = t
                .encode()
                .map_err(|e| file_err(format!("cannot serialise: {}", e.message)))?;
            return crate::io::write_atomic(path, &st).map_err(io_err(path));
        }
        let st = t
            .encode()
            .map_err(|e| file_err(format!("cannot serialise: {}", e.message)))?;
        let json_path = sidecar_path(path);
        let json = serde_json::to_string_pretty(&self.sidecar_json(path))
            .map_err(|e| file_err(format!("cannot serialise the JSON record: {e}")))?;
        let staged_json = StagedFile::stage(&json_path, format!("{json}\n").as_bytes())
            .map_err(io_err(&json_path))?;
        let staged_weights = StagedFile::stage(path, &st).map_err(io_err(path))?;
        staged_json.commit().map_err(io_err(&json_path))?;
        staged_weights.commit().map_err(io_err(path))
    }

    /// Loads a policy of any number of gates ahead: the safetensors of [`MlpPolicy::save`] (or
    /// exported from PyTorch with the same tensor names), or the JSON of earlier versions'
    /// track policies. Checks that exactly the ten tensors are there, F32, of the shapes of
    /// `9·m → 32 → 32 → m`, finite, with positive standard deviations, and — when the metadata
    /// names an architecture — that it is the tensors'. A file without a track named is the
    /// single gate's ([`SINGLE_TRACK`]). Reads only the weights file, so
    /// [`MlpPolicy::training`] is `None` ([`MlpPolicy::track_record`] is the metadata's).
    pub fn load(path: &Path) -> Result<Self, LearnError> {
        let bytes = fs::read(path).map_err(|source| LearnError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let file_err = |message: String| LearnError::File {
            path: path.to_path_buf(),
            message,
        };
        let of_file = |e: FileError| match e.tensor {
            Some(tensor) => LearnError::Tensor {
                path: path.to_path_buf(),
                tensor,
                message: e.message,
            },
            None => file_err(e.message),
        };
        if bytes.trim_ascii_start().first() == Some(&b'{') {
            let old: LegacyJson = serde_json::from_slice(&bytes).map_err(|e| {
                file_err(format!(
                    "not a policy (safetensors, or the JSON of earlier versions): {e}"
                ))
            })?;
            if old.outputs != old.output_mean.len() {
                return Err(file_err(format!(
                    "`outputs` is {}, but `output_mean` has {} values",
                    old.outputs,
                    old.output_mean.len()
                )));
            }
            let t = PolicyTensors {
                layers: old.layers,
                input_mean: old.input_mean,
                input_std: old.input_std,
                output_mean: old.output_mean,
                output_std: old.output_std,
                metadata: BTreeMap::new(),
            };
            let mut p = Self::from_tensors(t, &old.track).map_err(of_file)?;
            p.training = old.record.map(Training::Track);
            return Ok(p);
        }
        let t = PolicyTensors::decode(&bytes).map_err(of_file)?;
        let track = t.metadata.get(TRACK_KEY).cloned();
        let record: Option<TrackTrainRecord> = match t.metadata.get(RECORD_KEY) {
            Some(r) => serde_json::from_str(r)
                .map_err(|e| file_err(format!("metadata `{RECORD_KEY}`: {e}")))?,
            None => None,
        };
        let arch = t.metadata.get(ARCH_KEY).cloned();
        let track = track.as_deref().unwrap_or(SINGLE_TRACK);
        let mut p = Self::from_tensors(t, track).map_err(of_file)?;
        if let Some(arch) = arch {
            if arch != p.architecture() {
                return Err(file_err(format!(
                    "architecture is '{arch}', but the tensors are '{}'",
                    p.architecture()
                )));
            }
        }
        p.training = record.map(Training::Track);
        Ok(p)
    }
}

/// A track policy as earlier versions wrote it (JSON).
#[derive(Deserialize)]
struct LegacyJson {
    track: String,
    outputs: usize,
    layers: Vec<(Vec<f32>, Vec<f32>)>,
    input_mean: Vec<f32>,
    input_std: Vec<f32>,
    output_mean: Vec<f32>,
    output_std: Vec<f32>,
    record: Option<TrackTrainRecord>,
}

#[cfg(test)]
impl MlpPolicy {
    /// An all-zero network of `m` outputs with identity normalisation (a template).
    pub(super) fn zero(m: usize) -> Self {
        let n_in = OBS_DIM * m;
        let t = PolicyTensors {
            layers: vec![
                (vec![0.0; HIDDEN_DIM * n_in], vec![0.0; HIDDEN_DIM]),
                (vec![0.0; HIDDEN_DIM * HIDDEN_DIM], vec![0.0; HIDDEN_DIM]),
                (vec![0.0; m * HIDDEN_DIM], vec![0.0; m]),
            ],
            input_mean: vec![0.0; n_in],
            input_std: vec![1.0; n_in],
            output_mean: vec![0.0; m],
            output_std: vec![1.0; m],
            metadata: BTreeMap::new(),
        };
        Self::from_tensors(t, SINGLE_TRACK).unwrap()
    }

    /// The ten tensors in file order: (name, shape, values).
    pub(super) fn named_tensors(&self) -> Vec<(String, Vec<usize>, Vec<f32>)> {
        let t = self.to_tensors();
        let mut values: Vec<Vec<f32>> = Vec::new();
        for (w, b) in &t.layers {
            values.extend([w.clone(), b.clone()]);
        }
        values.extend([t.input_mean, t.input_std, t.output_mean, t.output_std]);
        let shapes = self.to_tensors().shapes();
        TENSOR_NAMES
            .iter()
            .zip(shapes)
            .zip(values)
            .map(|((n, s), v)| (n.to_string(), s, v))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learn::scratch_dir;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A policy of `m` outputs with random weights and normalisation.
    fn random_policy(m: usize, rng: &mut ChaCha8Rng) -> MlpPolicy {
        let n_in = OBS_DIM * m;
        let mut draw = |n: usize, lo: f32, hi: f32| -> Vec<f32> {
            (0..n).map(|_| rng.random_range(lo..hi)).collect()
        };
        let t = PolicyTensors {
            layers: vec![
                (
                    draw(HIDDEN_DIM * n_in, -0.5, 0.5),
                    draw(HIDDEN_DIM, -0.5, 0.5),
                ),
                (
                    draw(HIDDEN_DIM * HIDDEN_DIM, -0.3, 0.3),
                    draw(HIDDEN_DIM, -0.5, 0.5),
                ),
                (draw(m * HIDDEN_DIM, -0.3, 0.3), draw(m, -0.5, 0.5)),
            ],
            input_mean: draw(n_in, -1.0, 1.0),
            input_std: draw(n_in, 0.2, 2.0),
            output_mean: draw(m, 0.5, 2.0),
            output_std: draw(m, 0.1, 1.0),
            metadata: BTreeMap::new(),
        };
        MlpPolicy::from_tensors(t, "test").unwrap()
    }

    /// The forward pass written out as scalar loops over the row-major layers, in the order
    /// the single gate's network has always summed (bias first, then `j` in order; the output
    /// from 0, its bias added after).
    fn reference(p: &MlpPolicy, obs: &[f32]) -> Vec<f32> {
        let n_in = obs.len();
        let [(w1, b1), (w2, b2), (w3, b3)] = p.layers() else {
            panic!("three layers")
        };
        let x: Vec<f32> = (0..n_in)
            .map(|j| (obs[j] - p.input_mean()[j]) / p.input_std()[j])
            .collect();
        let layer = |w: &[f32], b: &[f32], x: &[f32]| -> Vec<f32> {
            (0..b.len())
                .map(|i| {
                    let mut h = b[i];
                    for j in 0..x.len() {
                        h += w[i * x.len() + j] * x[j];
                    }
                    if h > 0.0 {
                        h
                    } else {
                        0.0
                    }
                })
                .collect()
        };
        let h1 = layer(w1, b1, &x);
        let h2 = layer(w2, b2, &h1);
        (0..b3.len())
            .map(|k| {
                let mut y = 0f32;
                for i in 0..h2.len() {
                    y += w3[k * h2.len() + i] * h2[i];
                }
                p.output_mean()[k] + p.output_std()[k] * (y + b3[k])
            })
            .collect()
    }

    #[test]
    fn the_forward_pass_is_the_scalar_reference_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(25);
        for m in [1, 3] {
            for _ in 0..20 {
                let p = random_policy(m, &mut rng);
                for _ in 0..50 {
                    let obs: Vec<f64> = (0..OBS_DIM * m)
                        .map(|_| rng.random_range(-3.0..3.0))
                        .collect();
                    let obs32: Vec<f32> = obs.iter().map(|&v| v as f32).collect();
                    let want = reference(&p, &obs32);
                    let mut got = vec![0f32; m];
                    p.predict_f32(&obs32, &mut got);
                    let bits = |v: &[f32]| v.iter().map(|y| y.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&got), bits(&want), "m = {m}");
                    let got64: Vec<f32> = p.predict(&obs).iter().map(|&y| y as f32).collect();
                    assert_eq!(bits(&got64), bits(&want), "m = {m}");
                }
            }
        }
        // Not an observation of this policy: NaN, no panic.
        let p = random_policy(3, &mut rng);
        assert!(p.predict(&[0.0; 9]).iter().all(|y| y.is_nan()));
        let mut obs = vec![0.0; 27];
        obs[20] = f64::INFINITY;
        assert!(p.predict(&obs).iter().all(|y| y.is_nan()));
    }

    /// A track policy of an earlier version (JSON, `mg2`, m = 2; weights k/128) loads as the
    /// same network, with its record; its predictions moved by the summation order only.
    #[test]
    fn earlier_versions_json_track_policies_load() {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("src/learn/testdata/track_policy_v1.json");
        let p = MlpPolicy::load(&path).unwrap();
        assert_eq!((p.track(), p.inputs(), p.outputs()), ("mg2", 18, 2));
        let v = |n: usize, salt: usize| -> Vec<f32> {
            (0..n)
                .map(|k| (((k * 37 + salt * 11) % 101) as f32 - 50.0) / 128.0)
                .collect()
        };
        assert_eq!(p.layers()[0], (v(32 * 18, 1), v(32, 2)));
        assert_eq!(p.layers()[2], (v(64, 5), v(2, 6)));
        assert_eq!(p.input_mean(), v(18, 7).as_slice());
        assert_eq!(p.output_std(), &[0.375, 0.5]);
        let record = p.track_record().unwrap();
        assert_eq!(
            (record.n_train, record.mirror_images, record.best_epoch),
            (100, 50, 1)
        );
        assert!(p.training().is_none());
        // What the earlier forward pass (sums from 0, bias added after) gave, bit for bit.
        let obs: Vec<f64> = (0..18).map(|k| (k as f64 - 8.0) / 4.0).collect();
        let before = [f32::from_bits(0x3f8e8004), f32::from_bits(0x4016cebc)];
        for (y, b) in p.predict(&obs).iter().zip(before) {
            assert!(
                (*y as f32 - b).abs() <= 4.0 * f32::EPSILON * b.abs(),
                "{y} vs {b}"
            );
        }
        // Saved again, it is the safetensors form, and reads back equal.
        let dir = scratch_dir("legacy-json");
        let st = dir.join("p.safetensors");
        p.save(&st).unwrap();
        assert_eq!(MlpPolicy::load(&st).unwrap(), p);
        assert!(!sidecar_path(&st).exists());
        // A JSON that is not a policy: an error naming the file.
        let bad = dir.join("bad.json");
        fs::write(&bad, b"{\"track\": 1}").unwrap();
        let e = MlpPolicy::load(&bad).unwrap_err().to_string();
        assert!(e.contains("bad.json") && e.contains("not a policy"), "{e}");
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn one_type_two_file_forms_and_the_single_gate_refuses_a_track_policy() {
        let dir = scratch_dir("policy-forms");
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // The single gate's network: weights and the JSON beside them, no track named.
        let one = MlpPolicy {
            track: SINGLE_TRACK.into(),
            ..random_policy(1, &mut rng)
        };
        let path = dir.join("one.safetensors");
        one.save(&path).unwrap();
        assert!(sidecar_path(&path).exists());
        let t = PolicyTensors::decode(&fs::read(&path).unwrap()).unwrap();
        assert_eq!(t.metadata.keys().collect::<Vec<_>>(), [ARCH_KEY]);
        assert_eq!(MlpPolicy::load(&path).unwrap(), one);
        assert_eq!(MlpPolicy::load_single_gate(&path).unwrap(), one);
        // A track's: its track and record in the metadata, nothing beside it.
        let two = random_policy(2, &mut rng);
        let path = dir.join("two.safetensors");
        two.save(&path).unwrap();
        assert!(!sidecar_path(&path).exists());
        let t = PolicyTensors::decode(&fs::read(&path).unwrap()).unwrap();
        assert_eq!(t.metadata[TRACK_KEY], "test");
        assert_eq!(t.metadata[RECORD_KEY], "null");
        assert_eq!(MlpPolicy::load(&path).unwrap(), two);
        let e = MlpPolicy::load_single_gate(&path).unwrap_err().to_string();
        assert!(
            e.contains("two.safetensors")
                && e.contains("2 gates ahead of track `test`")
                && e.contains("expected a single-gate policy (mlp 9-32-32-1 relu"),
            "{e}"
        );
        assert!(two.save(&dir.join("two.json")).is_err());
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_file_of_another_shape_is_refused_naming_the_tensor() {
        let check = |t: PolicyTensors, tensor: &str, what: &str| {
            let e = MlpPolicy::from_tensors(t, "test").unwrap_err();
            assert_eq!(e.tensor.as_deref(), Some(tensor), "{e:?}");
            assert!(e.message.contains(what), "{e:?}");
        };
        let base = MlpPolicy::zero(2).to_tensors();
        // Hidden layers of another width.
        let mut t = base.clone();
        t.layers[0] = (vec![0.0; 64 * 18], vec![0.0; 64]);
        t.layers[1] = (vec![0.0; 32 * 64], vec![0.0; 32]);
        check(t, "0.weight", "has 64 rows (hidden units), expected 32");
        // Inputs that are not 9 per output.
        let mut t = base.clone();
        t.layers[0].0 = vec![0.0; 32 * 27];
        (t.input_mean, t.input_std) = (vec![0.0; 27], vec![1.0; 27]);
        check(
            t,
            "input_mean",
            "27 inputs for 2 outputs: expected 9 per gate ahead",
        );
        // Non-finite and non-positive values (the file's checks).
        let mut t = base.clone();
        t.layers[2].0[3] = f32::NAN;
        check(t, "4.weight", "not finite");
        let mut t = base;
        t.input_std[4] = -1.0;
        check(t, "input_std", "not positive");
    }
}
