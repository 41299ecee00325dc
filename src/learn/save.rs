//! Saving and loading an [`MlpPolicy`]: the single gate's safetensors with its JSON record
//! beside it, any other policy's safetensors with its track and record in the metadata (both
//! in the [policy file](super::policy_file)'s format), and earlier versions' JSON track policies.

use super::mlp::{sidecar_path, MlpPolicy, ARCHITECTURE, HIDDEN_DIM, OBS_DIM, SINGLE_TRACK};
use super::policy_file::{FileError, PolicyTensors, ARCH_KEY, RECORD_KEY, TENSOR_NAMES, TRACK_KEY};
use super::record::{LearnError, TrackTrainRecord, Training};
use crate::io::StagedFile;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

/// The policy's files: the single gate's safetensors with its JSON record beside it, any other
/// policy's safetensors with its track and record in the metadata, and earlier versions' JSON.
impl MlpPolicy {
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
    /// the single gate's network, unless it holds a track's training record.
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
    /// it holds a track's training record) gets its JSON record beside it,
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
