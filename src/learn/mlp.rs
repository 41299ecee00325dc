//! The high-level policy network, one type for the single gate and for a track: [`MlpPolicy`],
//! the MLP `9·m → 32 → 32 → m` with ReLU for `m` gates ahead (`m = 1`: the single gate's
//! `9 → 32 → 32 → 1`), and its forward pass are here; its files (save, load) are in
//! [`policy_file`](super::policy_file); it is trained by Adam on the mean squared error
//! (docs/problem.md §6) in [`training`](super::training), on a [`Dataset`](super::Dataset) of
//! `m` labels per row (the settings and records re-exported here).
//!
//! # Training the network ([`train`](super::training::train), in [`training`](super::training))
//! - **Split**: a seeded permutation of the samples; the first `round(f·n)` (at least one) are
//!   the validation set, the rest the training set. The split is by sample, like the reference
//!   code: consecutive steps of one episode are similar, so validation error measured this way
//!   is somewhat optimistic.
//! - **Normalisation**: inputs by the training split's per-feature mean and standard deviation
//!   (population, floored at [`STD_FLOOR`]); each label likewise, over the rows where it is
//!   a gate's (padding labels are left out of the normalisation, the loss and the errors). The network learns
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
//! # Files ([`MlpPolicy::save`], [`MlpPolicy::load`], in [`policy_file`](super::policy_file))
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

use super::policy_file::{architecture, FileError, PolicyTensors, ARCH_KEY};
use super::record::TrackTrainRecord;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Dimension of the observation (the network's input).
pub const OBS_DIM: usize = 9;
/// Width of both hidden layers.
pub const HIDDEN_DIM: usize = 32;
/// Floor on the standard deviations used for normalisation, so a (nearly) constant feature or
/// label does not blow up.
pub const STD_FLOOR: f64 = 1e-3;
/// The architecture string stored in the safetensors metadata and checked on load.
pub const ARCHITECTURE: &str = "mlp 9-32-32-1 relu (torch nn.Sequential 0,2,4)";

pub use super::record::{
    EpochReport, LearnError, SplitBy, TrainRecord, TrainSettings, Training, TrainingInfo,
    MAX_BATCH_SIZE,
};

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

    /// The per-gate record of [`train`](super::training::train) when it produced this policy,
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
        super::policy_file::TENSOR_NAMES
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
    use crate::learn::policy_file::{RECORD_KEY, TRACK_KEY};
    use crate::learn::scratch_dir;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::fs;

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
