//! The high-level policy network: MLP 9 → 32 → 32 → 1 with ReLU, its forward pass and its files
//! here; trained by Adam on the mean squared error (docs/problem.md §6) in
//! [`training`](super::training).
//!
//! # Training ([`train`](super::training::train), in [`training`](super::training))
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
//! # Files ([`MlpPolicy::save`], [`MlpPolicy::load`])
//! `policy.safetensors` holds, as little-endian f32, the tensors of PyTorch's
//! `nn.Sequential(nn.Linear(9, 32), nn.ReLU(), nn.Linear(32, 32), nn.ReLU(), nn.Linear(32, 1))`
//! — `0.weight` `\[32, 9\]`, `0.bias` `\[32\]`, `2.weight` `\[32, 32\]`, `2.bias` `\[32\]`,
//! `4.weight` `\[1, 32\]`, `4.bias` `\[1\]` (weights `\[out, in\]`, `y = x Wᵀ + b`) — plus
//! `input_mean` `\[9\]`, `input_std` `\[9\]`, `output_mean` `\[1\]`, `output_std` `\[1\]`; its metadata
//! names the architecture. In Python: `w = safetensors.torch.load_file(p)`,
//! `net.load_state_dict({k: v for k, v in w.items() if k\[0\].isdigit()})`, then
//! `t_tra = w\["output_mean"\] + w\["output_std"\] * net((o - w\["input_mean"\]) / w\["input_std"\])`.
//! Beside it, [`sidecar_path`] (`policy.json`: same stem, extension `json`) records the
//! architecture, the normalisation, the training settings and the per-epoch losses. Both are
//! written atomically.

use super::policy_file::{PolicyTensors, ARCH_KEY, TENSOR_NAMES};
use crate::io::StagedFile;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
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

/// A trained high-level policy: the MLP weights (f32) with input and output normalisation.
///
/// [`MlpPolicy::predict`] is a plain-Rust forward pass (about 0.1 µs here; no candle, no
/// threads, no allocation), computing in f32 what the candle network computes.
#[derive(Debug, Clone, PartialEq)]
pub struct MlpPolicy {
    /// First layer, transposed: `w1t[j][i]` = PyTorch's `0.weight[i][j]`.
    pub(super) w1t: [[f32; HIDDEN_DIM]; OBS_DIM],
    pub(super) b1: [f32; HIDDEN_DIM],
    /// Second layer, transposed: `w2t[j][i]` = `2.weight[i][j]`.
    pub(super) w2t: [[f32; HIDDEN_DIM]; HIDDEN_DIM],
    pub(super) b2: [f32; HIDDEN_DIM],
    /// `4.weight\[0\]`.
    pub(super) w3: [f32; HIDDEN_DIM],
    pub(super) b3: f32,
    pub(super) input_mean: [f32; OBS_DIM],
    pub(super) input_std: [f32; OBS_DIM],
    pub(super) output_mean: f32,
    pub(super) output_std: f32,
    pub(super) training: Option<TrainingInfo>,
}

/// The JSON file beside a policy's weights: `policy.safetensors` → `policy.json` (same stem,
/// extension replaced). [`MlpPolicy::save`] refuses a weights path ending in `.json`.
pub fn sidecar_path(weights: &Path) -> PathBuf {
    weights.with_extension("json")
}

impl MlpPolicy {
    /// The predicted traversal time `t_tra` (s) for observation `obs` (docs/problem.md §4); NaN
    /// if `obs` has a non-finite entry. The output is not clipped.
    pub fn predict(&self, obs: &[f64; OBS_DIM]) -> f64 {
        if obs.iter().any(|v| !v.is_finite()) {
            return f64::NAN;
        }
        self.predict_f32(&obs.map(|v| v as f32)) as f64
    }

    /// [`MlpPolicy::predict`] on an f32 observation, as stored in a [`Dataset`].
    pub fn predict_f32(&self, obs: &[f32; OBS_DIM]) -> f32 {
        let mut x = [0f32; OBS_DIM];
        for j in 0..OBS_DIM {
            x[j] = (obs[j] - self.input_mean[j]) / self.input_std[j];
        }
        // Each layer: h = b + Σ_j x_j W[:, j], accumulated over j, vectorised over outputs.
        let mut h1 = self.b1;
        for j in 0..OBS_DIM {
            for i in 0..HIDDEN_DIM {
                h1[i] += self.w1t[j][i] * x[j];
            }
        }
        let h1 = h1.map(|v| v.max(0.0));
        let mut h2 = self.b2;
        for j in 0..HIDDEN_DIM {
            for i in 0..HIDDEN_DIM {
                h2[i] += self.w2t[j][i] * h1[j];
            }
        }
        let mut y = 0f32;
        for i in 0..HIDDEN_DIM {
            y += self.w3[i] * h2[i].max(0.0);
        }
        self.output_mean + self.output_std * (y + self.b3)
    }

    /// Per-feature input mean used for normalisation.
    pub fn input_mean(&self) -> [f32; OBS_DIM] {
        self.input_mean
    }

    /// Per-feature input standard deviation (floored) used for normalisation.
    pub fn input_std(&self) -> [f32; OBS_DIM] {
        self.input_std
    }

    /// Output de-normalisation: `t_tra = output_mean + output_std · net(·)`; returns
    /// `(output_mean, output_std)`.
    pub fn output_normalisation(&self) -> (f32, f32) {
        (self.output_mean, self.output_std)
    }

    /// Settings and record of the training that produced this policy; `None` for a loaded one.
    pub fn training(&self) -> Option<&TrainingInfo> {
        self.training.as_ref()
    }

    /// The ten tensors of the file format, in file order: (name, shape, values).
    pub(super) fn tensors(&self) -> Vec<(&'static str, Vec<usize>, Vec<f32>)> {
        let mut w1 = Vec::with_capacity(HIDDEN_DIM * OBS_DIM);
        for i in 0..HIDDEN_DIM {
            w1.extend((0..OBS_DIM).map(|j| self.w1t[j][i]));
        }
        let mut w2 = Vec::with_capacity(HIDDEN_DIM * HIDDEN_DIM);
        for i in 0..HIDDEN_DIM {
            w2.extend((0..HIDDEN_DIM).map(|j| self.w2t[j][i]));
        }
        vec![
            ("0.weight", vec![HIDDEN_DIM, OBS_DIM], w1),
            ("0.bias", vec![HIDDEN_DIM], self.b1.to_vec()),
            ("2.weight", vec![HIDDEN_DIM, HIDDEN_DIM], w2),
            ("2.bias", vec![HIDDEN_DIM], self.b2.to_vec()),
            ("4.weight", vec![1, HIDDEN_DIM], self.w3.to_vec()),
            ("4.bias", vec![1], vec![self.b3]),
            ("input_mean", vec![OBS_DIM], self.input_mean.to_vec()),
            ("input_std", vec![OBS_DIM], self.input_std.to_vec()),
            ("output_mean", vec![1], vec![self.output_mean]),
            ("output_std", vec![1], vec![self.output_std]),
        ]
    }

    /// Builds a policy from the ten tensors (names as in the file, PyTorch layouts), checking
    /// each one's length, finiteness and (for the standard deviations) positivity; the error is
    /// `(tensor, message)`.
    pub(super) fn from_tensors(
        mut get: impl FnMut(&'static str) -> Vec<f32>,
    ) -> Result<Self, (&'static str, String)> {
        let mut p = Self::zero();
        for (name, shape, _) in p.tensors() {
            let v = get(name);
            let len: usize = shape.iter().product();
            if v.len() != len {
                return Err((name, format!("has {} values, expected {len}", v.len())));
            }
            if let Some(k) = v.iter().position(|x| !x.is_finite()) {
                return Err((
                    name,
                    format!("value {} at flat index {k} is not finite", v[k]),
                ));
            }
            if name.ends_with("_std") {
                if let Some(k) = v.iter().position(|&x| x <= 0.0) {
                    return Err((name, format!("value {} at index {k} is not positive", v[k])));
                }
            }
            match name {
                "0.weight" => {
                    for (k, &x) in v.iter().enumerate() {
                        p.w1t[k % OBS_DIM][k / OBS_DIM] = x;
                    }
                }
                "0.bias" => p.b1.copy_from_slice(&v),
                "2.weight" => {
                    for (k, &x) in v.iter().enumerate() {
                        p.w2t[k % HIDDEN_DIM][k / HIDDEN_DIM] = x;
                    }
                }
                "2.bias" => p.b2.copy_from_slice(&v),
                "4.weight" => p.w3.copy_from_slice(&v),
                "4.bias" => p.b3 = v[0],
                "input_mean" => p.input_mean.copy_from_slice(&v),
                "input_std" => p.input_std.copy_from_slice(&v),
                "output_mean" => p.output_mean = v[0],
                "output_std" => p.output_std = v[0],
                _ => unreachable!("tensors() lists exactly these names"),
            }
        }
        Ok(p)
    }

    /// The JSON record written beside the weights.
    fn sidecar_json(&self, weights: &Path) -> serde_json::Value {
        let file = weights
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let tensors: serde_json::Map<String, serde_json::Value> = self
            .tensors()
            .into_iter()
            .map(|(name, shape, _)| (name.to_string(), serde_json::json!(shape)))
            .collect();
        serde_json::json!({
            "format": "highmpc MLP policy",
            "weights": file,
            "architecture": {
                "name": ARCHITECTURE,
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
                "output_mean": self.output_mean,
                "output_std": self.output_std,
            },
            "input": "observation o = s_quad - s_gate: [dpx, dpy, dpz, droll, dpitch, dyaw, \
                      dvx, dvy, dvz] (docs/problem.md §4)",
            "output": "traversal time t_tra [s]",
            "record_units": "losses are mean squared errors in s^2 (training: mean over the \
                             epoch's mini-batches; validation: after the epoch); epochs are \
                             0-based indices into the loss lists",
            "training": self.training,
        })
    }

    /// Saves the weights to `path` (safetensors, PyTorch layout; see the [module](self) docs)
    /// and the JSON record to [`sidecar_path`]`(path)`. Each file is written to a temporary file
    /// beside it and renamed into place, so neither is ever left partial; the JSON is renamed
    /// first, the weights last.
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
                "the weights file must not end in .json (the JSON record goes beside it)".into(),
            ));
        }
        let st = self
            .file_tensors()
            .encode()
            .map_err(|e| file_err(format!("cannot serialise: {}", e.message)))?;
        let json_path = sidecar_path(path);
        let json = serde_json::to_string_pretty(&self.sidecar_json(path))
            .map_err(|e| file_err(format!("cannot serialise the JSON record: {e}")))?;
        let io_err = |p: &Path| {
            let p = p.to_path_buf();
            move |source| LearnError::Io { path: p, source }
        };
        let staged_json = StagedFile::stage(&json_path, format!("{json}\n").as_bytes())
            .map_err(io_err(&json_path))?;
        let staged_weights = StagedFile::stage(path, &st).map_err(io_err(path))?;
        staged_json.commit().map_err(io_err(&json_path))?;
        staged_weights.commit().map_err(io_err(path))
    }

    /// Loads a policy saved by [`MlpPolicy::save`] (or exported from PyTorch with the same
    /// tensor names): checks that exactly the ten expected tensors are present with dtype F32,
    /// the expected shapes and finite values, positive standard deviations, and — when the
    /// metadata names an architecture — that it is this one. Reads only the weights file, so
    /// [`MlpPolicy::training`] is `None`.
    pub fn load(path: &Path) -> Result<Self, LearnError> {
        let bytes = fs::read(path).map_err(|source| LearnError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let file_err = |message: String| LearnError::File {
            path: path.to_path_buf(),
            message,
        };
        let tensor_err = |tensor: &str, message: String| LearnError::Tensor {
            path: path.to_path_buf(),
            tensor: tensor.to_string(),
            message,
        };
        let p = PolicyTensors::decode(&bytes).map_err(|e| match e.tensor {
            Some(t) => tensor_err(&t, e.message),
            None => file_err(e.message),
        })?;
        if let Some(arch) = p.metadata.get(ARCH_KEY) {
            if arch != ARCHITECTURE {
                return Err(file_err(format!(
                    "architecture is '{arch}', expected '{ARCHITECTURE}'"
                )));
            }
        }
        let mut values: HashMap<&'static str, Vec<f32>> = HashMap::new();
        let mut layers = p.layers.into_iter();
        for k in 0..3 {
            let (w, b) = layers.next().unwrap_or_default();
            values.insert(TENSOR_NAMES[2 * k], w);
            values.insert(TENSOR_NAMES[2 * k + 1], b);
        }
        values.insert("input_mean", p.input_mean);
        values.insert("input_std", p.input_std);
        values.insert("output_mean", p.output_mean);
        values.insert("output_std", p.output_std);
        // A file of another size (a track policy's 9·m inputs): the first tensor whose size
        // is not this architecture's is named.
        for (name, shape, _) in Self::zero().tensors() {
            let len: usize = shape.iter().product();
            let got = values.get(name).map_or(0, Vec::len);
            if got != len {
                return Err(tensor_err(
                    name,
                    format!("has {got} values, expected {len} ({ARCHITECTURE})"),
                ));
            }
        }
        MlpPolicy::from_tensors(|name| values.remove(name).unwrap_or_default())
            .map_err(|(name, message)| tensor_err(name, message))
    }

    /// The tensors in the [policy file](super::policy_file)'s form.
    fn file_tensors(&self) -> PolicyTensors {
        let mut t = self.tensors().into_iter().map(|(_, _, v)| v);
        let mut next = || t.next().unwrap_or_default();
        let layers = (0..3).map(|_| (next(), next())).collect();
        PolicyTensors {
            layers,
            input_mean: next(),
            input_std: next(),
            output_mean: next(),
            output_std: next(),
            metadata: std::collections::BTreeMap::from([(
                ARCH_KEY.to_string(),
                ARCHITECTURE.to_string(),
            )]),
        }
    }

    /// An all-zero network with identity normalisation (a template).
    pub(super) fn zero() -> Self {
        MlpPolicy {
            w1t: [[0.0; HIDDEN_DIM]; OBS_DIM],
            b1: [0.0; HIDDEN_DIM],
            w2t: [[0.0; HIDDEN_DIM]; HIDDEN_DIM],
            b2: [0.0; HIDDEN_DIM],
            w3: [0.0; HIDDEN_DIM],
            b3: 0.0,
            input_mean: [0.0; OBS_DIM],
            input_std: [1.0; OBS_DIM],
            output_mean: 0.0,
            output_std: 1.0,
            training: None,
        }
    }
}
