//! What a policy's training is and records, below the network and its trainers: the errors of
//! training, saving and loading ([`LearnError`]), the single gate's settings and records
//! ([`TrainSettings`], [`TrainRecord`], [`TrainingInfo`]), a track's ([`TrackTrainRecord`]),
//! and which of the two a policy holds ([`Training`]).

use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Duration;

/// Largest mini-batch: keeps every candle kernel single-threaded (see the [`mlp`](super::mlp)
/// module's docs).
pub const MAX_BATCH_SIZE: usize = 512;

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
/// Settings of [`train`](super::train); [`Default`] gives the reference code's values. The configuration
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

/// How [`train`](super::train) holds samples out.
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

/// Progress after one epoch, passed to [`train`](super::train)'s callback.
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

/// How a policy was trained, as its files record it.
#[derive(Debug, Clone, PartialEq)]
pub enum Training {
    /// By [`train`](super::train) of the single gate's network (track `single`, one gate
    /// ahead, no mirror images):
    /// settings and record, saved in the JSON beside the weights.
    Gate(TrainingInfo),
    /// By [`train`](super::train) on any other network (another track, more gates ahead, or
    /// mirror images): the per-gate record, saved in the file's metadata.
    Track(TrackTrainRecord),
}

/// The training of a track policy by [`train`](super::train) (kept in the policy file's metadata).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrackTrainRecord {
    /// Rows trained on (their mirror images included).
    pub n_train: usize,
    /// Mirror images added to the data before the split (0: none; older files lack it).
    #[serde(default)]
    pub mirror_images: usize,
    /// Validation rows.
    pub n_validation: usize,
    /// Test rows.
    pub n_test: usize,
    /// Training MSE per epoch (in s², all outputs).
    pub train_mse: Vec<f64>,
    /// Validation MSE per epoch.
    pub validation_mse: Vec<f64>,
    /// The epoch kept (lowest validation MSE).
    pub best_epoch: usize,
    /// Test RMSE per output \[s\].
    pub test_rmse: Vec<f64>,
    /// Standard deviation of the test labels per output \[s\] (the RMSE of a constant guess).
    pub test_label_std: Vec<f64>,
    /// Wall time \[s\].
    pub seconds: f64,
}

impl TrackTrainRecord {
    /// One line: the split, the epoch kept, the test RMSE per gate against the labels' spread,
    /// the wall time.
    pub fn summary(&self) -> String {
        let list = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:.3}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        format!(
            "{} training / {} validation / {} test samples ({} of them mirror images), best \
             epoch {}, test RMSE per gate [{}] s (label std [{}] s), {:.0} s",
            self.n_train,
            self.n_validation,
            self.n_test,
            self.mirror_images,
            self.best_epoch,
            list(&self.test_rmse),
            list(&self.test_label_std),
            self.seconds
        )
    }
}
