//! Algorithm 2's network as an experiment: read a folder of datasets, train the MLP, save the
//! policy (safetensors and its JSON record) and draw the loss curve.

use super::error::ExperimentError;
use super::progress::Progress;
use crate::learn::{train, Dataset, TrainResult, TrainSettings, SINGLE_TRACK};
use crate::plot::{loss_curve, PlotError};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What to train and where the results go.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingRun {
    /// Folder of datasets: every `*.npz` in it, in file name order.
    pub data: PathBuf,
    /// Weights to write (`.safetensors`, in an existing folder); the JSON record goes beside it.
    pub policy: PathBuf,
    /// Stem of the loss curve (`<stem>.png`, `<stem>.svg`), or none.
    pub loss_curve: Option<PathBuf>,
    /// The training settings.
    pub settings: TrainSettings,
    /// The track the policy flies ([`SINGLE_TRACK`]: the single gate), recorded in its file.
    pub track: String,
    /// Gates ahead `m` the datasets must have (the track's; 1 on the single gate).
    pub gates_ahead: usize,
    /// Train on every sample's mirror image in the plane `y = 0` too (for a track that is its
    /// own mirror image; see [`train`]).
    pub mirror: bool,
}

impl TrainingRun {
    /// The single gate's training: the datasets in `data`, the weights to `policy`, the loss
    /// curve beside them ([`loss_curve_stem`]).
    pub fn single_gate(data: PathBuf, policy: PathBuf, settings: TrainSettings) -> Self {
        Self {
            loss_curve: Some(loss_curve_stem(&policy)),
            data,
            policy,
            settings,
            track: SINGLE_TRACK.into(),
            gates_ahead: 1,
            mirror: false,
        }
    }

    /// The same for `track` (its `m` gates ahead), on the mirror images too if `mirror`.
    pub fn for_track(
        data: PathBuf,
        policy: PathBuf,
        settings: TrainSettings,
        track: &crate::task::track::Track,
        mirror: bool,
    ) -> Self {
        Self {
            track: track.name.clone(),
            gates_ahead: track.gates_ahead,
            mirror,
            ..Self::single_gate(data, policy, settings)
        }
    }
}

/// The result of [`train_policy`].
#[derive(Debug)]
pub struct TrainingOutcome {
    /// The trained policy and its record.
    pub result: TrainResult,
    /// Samples read.
    pub samples: usize,
    /// Wall time of the training alone \[s\].
    pub seconds: f64,
    /// The loss curve's outcome (`None`: not asked for). The policy is saved either way.
    pub loss_curve: Option<Result<(), PlotError>>,
}

impl TrainingOutcome {
    /// The plain-text summary of `highmpc train`: the split, the best epoch, the errors, the
    /// time and the files written (`written`).
    pub fn text(&self, settings: &TrainSettings, written: &[String]) -> String {
        let rec = &self.result.record;
        let epochs = rec.train_mse.len().max(1);
        let seconds = |s: f64| match s != 0.0 && s.abs() < 0.01 {
            true => format!("{s:.3e}"),
            false => format!("{s:.4}"),
        };
        let mut out = format!(
            "samples      {} ({} training, {} validation, {} test; split by {:?})\n\
             epochs       {epochs}; best: epoch {} (0-based, as in the JSON and the figure), \
             train MSE {:.4e} s², validation MSE {:.4e} s²\n\
             validation   RMSE {} s (std of the labels {} s)\n",
            rec.n_train + rec.n_validation + rec.n_test,
            rec.n_train,
            rec.n_validation,
            rec.n_test,
            settings.split,
            rec.best_epoch,
            rec.train_mse
                .get(rec.best_epoch)
                .copied()
                .unwrap_or(f64::NAN),
            rec.best_validation_mse,
            seconds(rec.validation_rmse),
            seconds(rec.validation_label_std)
        );
        if rec.n_test > 0 {
            out += &format!(
                "test         RMSE {} s; below the largest label (before the gate) {} s (std of \
                 those labels {} s)\n",
                seconds(rec.test_rmse),
                seconds(rec.test_rmse_below_max),
                seconds(rec.test_label_std_below_max)
            );
        }
        out += &format!(
            "time         {:.1} s ({:.4} s/epoch)\nwrote        {}\n",
            self.seconds,
            rec.seconds / epochs as f64,
            written.join(", ")
        );
        out
    }
}

/// `dir/policy.safetensors` → `dir/policy_loss` (the plot adds `.png` and `.svg`).
pub fn loss_curve_stem(policy: &Path) -> PathBuf {
    let stem = policy
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "policy".into());
    policy.with_file_name(format!("{stem}_loss"))
}

/// The weights file must be a `.safetensors` file in an existing folder: checked before
/// training, so a typo does not cost the whole run. Errors name the setting `policy`.
pub fn check_policy_path(policy: &Path) -> Result<(), ExperimentError> {
    let bad = |expected: String| {
        Err(ExperimentError::setting(
            "policy",
            policy.display(),
            expected,
        ))
    };
    let is_st = policy
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("safetensors"));
    if !is_st {
        return bad("a weights file ending in .safetensors".into());
    }
    let dir = match policy.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        return bad(format!(
            "a file in an existing folder (folder {} does not exist)",
            dir.display()
        ));
    }
    if policy.is_dir() {
        return bad("a file, not a folder".into());
    }
    Ok(())
}

/// Checks the settings and the weights path, reads the datasets (and that they have the
/// track's gates ahead), trains, saves the policy and its record, and draws the loss curve (a figure that cannot be drawn is reported in the
/// outcome, not as an error).
pub fn train_policy(
    training: &TrainingRun,
    progress: &dyn Progress,
) -> Result<TrainingOutcome, ExperimentError> {
    training.settings.validate()?;
    check_policy_path(&training.policy)?;
    let data = Dataset::read_dir(&training.data)?;
    if training.gates_ahead != 1 {
        let why = "(the track's gates_ahead)";
        Dataset::new(training.gates_ahead).outputs_match(&data, &training.data, why)?;
    } else if data.outputs != 1 {
        return Err(ExperimentError::setting(
            "data",
            training.data.display(),
            format!(
                "the single gate's datasets (one gate ahead; these have {}: train them with \
                 --track)",
                data.outputs
            ),
        ));
    }
    let s = &training.settings;
    let label = format!(
        "train on {} samples (batch {}, lr {}, seed {})",
        data.len(),
        s.batch_size,
        s.learning_rate,
        s.seed
    );
    progress.begin(&label, "epochs", s.epochs as u64);
    let start = Instant::now();
    let result = train(&data, &training.track, s, training.mirror, |r| {
        let message = format!(
            "train {:.3e} validation {:.3e} best {:.3e} (epoch {})",
            r.train_mse, r.validation_mse, r.best_validation_mse, r.best_epoch
        );
        progress.advance(1, &message);
    });
    progress.finish();
    let result = result?;
    let seconds = start.elapsed().as_secs_f64();
    result
        .policy
        .save(&training.policy)
        .map_err(|e| ExperimentError::SavePolicy(Box::new(e)))?;
    let rec = &result.record;
    let loss_curve = training.loss_curve.as_ref().map(|stem| {
        loss_curve(
            stem,
            &rec.train_mse,
            &rec.validation_mse,
            Some(rec.best_epoch),
        )
    });
    Ok(TrainingOutcome {
        result,
        samples: data.len(),
        seconds,
        loss_curve,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_policy_path_is_checked_before_training() {
        let field = |p: &str| match check_policy_path(Path::new(p)) {
            Err(ExperimentError::Setting {
                field, expected, ..
            }) => (field, expected),
            other => panic!("unexpected {other:?}"),
        };
        assert!(field("policy.pt").1.contains(".safetensors"));
        assert!(field("/no/such/folder/p.safetensors")
            .1
            .contains("does not exist"));
        assert_eq!(field("policy.pt").0, "policy");
        let dir = std::env::temp_dir().join(format!(
            "highmpc-exp-train-{}.safetensors",
            std::process::id()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        assert!(field(dir.to_str().unwrap()).1.contains("not a folder"));
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(check_policy_path(Path::new("p.safetensors")).is_ok());
        assert_eq!(
            loss_curve_stem(Path::new("out/p.safetensors")),
            PathBuf::from("out/p_loss")
        );
    }
}
