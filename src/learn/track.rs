//! Algorithm 2 for a track of gates: samples `(o, z*)` with one 9-D observation and one
//! traversal time per gate ahead, and an MLP `9·m → 32 → 32 → m` (ReLU) fitted to them.
//!
//! The observation of gate `i` ahead is the quadrotor minus that gate (position, Euler angles
//! with the gate's roll removed, velocity), as in the one-gate task; when fewer than `m` gates
//! are left, a missing gate is the goal at rest and its label is the longest traversal time
//! `2T` (the one-gate task's label past its gate). That label is padding: the controller does
//! not use it, so training leaves it out (the loss, the normalisation and the reported errors
//! count only the labels of gates that exist, `gates` per row).
//!
//! A dataset is an uncompressed `.npz` numpy reads (`obs` float32 `[n, 9·m]`, `t_tra` float32
//! `[n, m]`, `gates` int64 `[n]`, `episode` int64 `[n]`); the policy [`train_track`] returns is
//! the single gate's type, [`MlpPolicy`] with `m` outputs, saved as the one
//! [policy file](super::policy_file) of any `m` with the track and the training record in its
//! metadata. Training uses the one-gate
//! [`TrainSettings`] (epochs, Adam's step, batches, the split by episode, the seed) and is
//! deterministic given the seed.

use super::dataset::DatasetError;
use super::mlp::{MlpPolicy, HIDDEN_DIM};
use super::policy_file::PolicyTensors;
pub use super::record::TrackTrainRecord;
use super::record::{LearnError, SplitBy, TrainSettings, Training};
use crate::io::npz::{NpzReader, NpzWriter};
use crate::task::mpc::{GateState, State};
use crate::task::observation::{euler_zyx, OBS_DIM};
use crate::task::track::TrackGate;
use candle_core::{DType, Device, Module, Tensor, Var};
use candle_nn::{Optimizer, VarBuilder, VarMap};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::io;
use std::path::Path;

/// The observation of the quadrotor relative to one gate (see the [module](self) docs).
pub fn gate_observation(gate: &TrackGate, quad: &State, s: &GateState) -> [f64; OBS_DIM] {
    let p = gate.position(s);
    let v = gate.velocity(s);
    let e = euler_zyx([quad[3], quad[4], quad[5], quad[6]]);
    [
        quad[0] - p[0],
        quad[1] - p[1],
        quad[2] - p[2],
        e[0] - gate.roll(s),
        e[1],
        e[2],
        quad[7] - v[0],
        quad[8] - v[1],
        quad[9] - v[2],
    ]
}

/// The signs that turn one gate's observation into that of the scene's mirror image in the
/// plane `y = 0`: `Δy`, the roll and yaw differences and `Δv_y` change sign. (A missing gate,
/// the goal at rest, mirrors the same way when the goal lies in that plane.)
pub const MIRROR_SIGNS: [f64; OBS_DIM] = [1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0];

/// The observation of `m` gates from `next` on (a missing gate is the goal at rest).
pub fn track_observation(
    gates: &[TrackGate],
    states: &[GateState],
    next: usize,
    m: usize,
    goal: &[f64; 3],
    quad: &State,
) -> Vec<f64> {
    let mut obs = vec![0.0; OBS_DIM * m];
    track_observation_into(gates, states, next, goal, quad, &mut obs);
    obs
}

/// [`track_observation`] into `obs`, of `obs.len() / 9` gates (no allocation: the closed loop
/// calls it every step).
pub fn track_observation_into(
    gates: &[TrackGate],
    states: &[GateState],
    next: usize,
    goal: &[f64; 3],
    quad: &State,
    obs: &mut [f64],
) {
    for (i, o) in (next..).zip(obs.chunks_exact_mut(OBS_DIM)) {
        o.copy_from_slice(&match (gates.get(i), states.get(i)) {
            (Some(g), Some(s)) => gate_observation(g, quad, s),
            _ => {
                let e = euler_zyx([quad[3], quad[4], quad[5], quad[6]]);
                [
                    quad[0] - goal[0],
                    quad[1] - goal[1],
                    quad[2] - goal[2],
                    e[0],
                    e[1],
                    e[2],
                    quad[7],
                    quad[8],
                    quad[9],
                ]
            }
        });
    }
}

/// Samples of a track: `inputs = 9·m` observation values and `outputs = m` labels per row.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrackDataset {
    /// Gates ahead `m` (labels per row).
    pub outputs: usize,
    /// Observations, row-major `[n, 9·m]`.
    pub obs: Vec<f32>,
    /// Labels (traversal times \[s\]), row-major `[n, m]`.
    pub t_tra: Vec<f32>,
    /// How many of each row's `m` labels belong to a gate (1..=m); the rest are padding.
    pub gates: Vec<i64>,
    /// The episode each row came from.
    pub episode: Vec<i64>,
}

impl TrackDataset {
    /// An empty dataset with `m` gates ahead.
    pub fn new(outputs: usize) -> Self {
        Self {
            outputs,
            ..Self::default()
        }
    }

    /// Observation values per row.
    pub fn inputs(&self) -> usize {
        OBS_DIM * self.outputs
    }

    /// Rows.
    pub fn len(&self) -> usize {
        self.episode.len()
    }

    /// No rows.
    pub fn is_empty(&self) -> bool {
        self.episode.is_empty()
    }

    /// Appends a row: its first `gates` labels belong to gates, the rest are padding.
    pub fn push(&mut self, obs: &[f64], labels: &[f64], gates: usize, episode: i64) {
        self.obs.extend(obs.iter().map(|&v| v as f32));
        self.t_tra.extend(labels.iter().map(|&v| v as f32));
        self.gates.push(gates as i64);
        self.episode.push(episode);
    }

    /// Whether label `j` of row `r` belongs to a gate (not padding).
    pub fn is_gate(&self, r: usize, j: usize) -> bool {
        (j as i64) < self.gates[r]
    }

    /// The rows followed by their mirror images in the plane `y = 0` ([`MIRROR_SIGNS`] on
    /// every gate's observation; the same labels, gates and episodes). On a track that is its
    /// own mirror image ([`Track::mirror_symmetric`](crate::task::track::Track::mirror_symmetric))
    /// the mirror image of a sample is a sample the teacher could have labelled.
    pub fn with_mirror_images(&self) -> TrackDataset {
        let mut out = self.clone();
        out.obs.extend(
            self.obs
                .iter()
                .enumerate()
                .map(|(i, &v)| v * MIRROR_SIGNS[i % OBS_DIM] as f32),
        );
        out.t_tra.extend_from_slice(&self.t_tra);
        out.gates.extend_from_slice(&self.gates);
        out.episode.extend_from_slice(&self.episode);
        out
    }

    /// The rows in episode order, each episode's in the order recorded (a stable sort): the
    /// shards of a run, read one after another, become the whole run's rows.
    pub fn in_episode_order(&self) -> TrackDataset {
        let mut rows: Vec<usize> = (0..self.len()).collect();
        rows.sort_by_key(|&r| self.episode[r]);
        let (i, o) = (self.inputs(), self.outputs);
        let mut out = TrackDataset::new(o);
        for r in rows {
            out.obs.extend_from_slice(&self.obs[r * i..(r + 1) * i]);
            out.t_tra.extend_from_slice(&self.t_tra[r * o..(r + 1) * o]);
            out.gates.push(self.gates[r]);
            out.episode.push(self.episode[r]);
        }
        out
    }

    /// Appends another dataset's rows (of the same `m`).
    pub fn extend(&mut self, other: &TrackDataset) {
        self.obs.extend_from_slice(&other.obs);
        self.t_tra.extend_from_slice(&other.t_tra);
        self.gates.extend_from_slice(&other.gates);
        self.episode.extend_from_slice(&other.episode);
    }

    fn check(&self) -> Result<(), (&'static str, String)> {
        let n = self.len();
        if self.outputs == 0 {
            return Err(("t_tra", "has no columns".into()));
        }
        if self.obs.len() != n * self.inputs() {
            return Err(("obs", format!("has {} values for {n} rows", self.obs.len())));
        }
        if self.t_tra.len() != n * self.outputs {
            return Err((
                "t_tra",
                format!("has {} values for {n} rows", self.t_tra.len()),
            ));
        }
        if self.gates.len() != n {
            return Err((
                "gates",
                format!("has {} values for {n} rows", self.gates.len()),
            ));
        }
        if let Some(k) = self
            .gates
            .iter()
            .position(|&g| g < 1 || g > self.outputs as i64)
        {
            return Err((
                "gates",
                format!(
                    "value {} at index {k}: expected 1..={} (gates among the labels)",
                    self.gates[k], self.outputs
                ),
            ));
        }
        for (name, values) in [("obs", &self.obs), ("t_tra", &self.t_tra)] {
            if let Some(k) = values.iter().position(|v| !v.is_finite()) {
                return Err((
                    name,
                    format!("value {} at index {k} is not finite", values[k]),
                ));
            }
        }
        Ok(())
    }

    /// Writes the dataset as an uncompressed `.npz`, atomically.
    pub fn write_npz(&self, path: &Path) -> Result<(), DatasetError> {
        self.check()
            .map_err(|(array, message)| DatasetError::Array {
                path: path.to_path_buf(),
                array,
                message,
            })?;
        let io_err = |source| DatasetError::Io {
            path: path.to_path_buf(),
            source,
        };
        let bytes = self.npz_bytes().map_err(io_err)?;
        crate::io::write_atomic(path, &bytes).map_err(io_err)
    }

    fn npz_bytes(&self) -> io::Result<Vec<u8>> {
        let n = self.len() as u64;
        let mut npz = NpzWriter::new();
        npz.array("obs", &[n, self.inputs() as u64], self.obs.iter().copied())?;
        npz.array(
            "t_tra",
            &[n, self.outputs as u64],
            self.t_tra.iter().copied(),
        )?;
        npz.array("gates", &[n], self.gates.iter().copied())?;
        npz.array("episode", &[n], self.episode.iter().copied())?;
        npz.finish()
    }

    /// Reads a dataset written by [`TrackDataset::write_npz`] with `m` gates ahead.
    pub fn read_npz(path: &Path, outputs: usize) -> Result<Self, DatasetError> {
        let at = |e| DatasetError::of_npz(path, e);
        let mut npz = NpzReader::open(path).map_err(at)?;
        let obs = npz
            .array::<f32>("obs", "f4", Some(OBS_DIM * outputs), None)
            .map_err(at)?;
        let rows = Some(obs.len() / (OBS_DIM * outputs).max(1));
        let data = Self {
            outputs,
            obs,
            t_tra: npz.array("t_tra", "f4", Some(outputs), rows).map_err(at)?,
            gates: npz.array("gates", "i8", None, rows).map_err(at)?,
            episode: npz.array("episode", "i8", None, rows).map_err(at)?,
        };
        data.check()
            .map_err(|(array, message)| DatasetError::Array {
                path: path.to_path_buf(),
                array,
                message,
            })?;
        Ok(data)
    }
}

/// One layer's weights and bias, flattened (row-major, as candle holds them).
type LayerWeights = (Vec<f32>, Vec<f32>);

/// Label `j` of the `rows` where it belongs to a gate (padding left out).
fn gate_labels(data: &TrackDataset, rows: &[usize], j: usize) -> Vec<f64> {
    let m = data.outputs;
    rows.iter()
        .filter(|&&r| data.is_gate(r, j))
        .map(|&r| data.t_tra[r * m + j] as f64)
        .collect()
}

/// The mean and the (population) standard deviation of `v` (zeros when empty).
fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// Trains the track MLP on `data` (split by episode or sample as `settings` says; the epoch
/// with the lowest validation MSE is kept). The loss, the labels' normalisation and the errors
/// count only the labels of gates that exist (`data.gates`). With `mirror` every sample's
/// mirror image joins the data in its sample's episode ([`TrackDataset::with_mirror_images`];
/// only for a track that is its own mirror image), so each split holds both.
/// `on_epoch(epoch, train_mse, validation_mse)`.
pub fn train_track(
    data: &TrackDataset,
    track: &str,
    settings: &TrainSettings,
    mirror: bool,
    mut on_epoch: impl FnMut(usize, f64, f64),
) -> Result<MlpPolicy, LearnError> {
    settings.validate()?;
    data.check()
        .map_err(|(a, m)| LearnError::Data(format!("`{a}` {m}")))?;
    let start = std::time::Instant::now();
    // Each mirror image keeps its sample's episode, so it lands in the same split: no image
    // of a held-out episode is trained on, and validation (which picks the epoch) has twice
    // the rows.
    let images = if mirror { data.len() } else { 0 };
    let with_images;
    let data = if mirror {
        with_images = data.with_mirror_images();
        &with_images
    } else {
        data
    };
    let (n_in, m) = (data.inputs(), data.outputs);
    let rng = |stream: u64| {
        let mut r = ChaCha8Rng::seed_from_u64(settings.seed);
        r.set_stream(stream);
        r
    };
    let (mut init_rng, mut split_rng, mut shuffle_rng) = (rng(0), rng(1), rng(2));
    // The split: whole episodes (or rows) into validation, test, training.
    let mut groups: Vec<Vec<usize>> = match settings.split {
        SplitBy::Sample => (0..data.len()).map(|r| vec![r]).collect(),
        SplitBy::Episode => {
            let mut by: std::collections::BTreeMap<i64, Vec<usize>> = Default::default();
            for (r, e) in data.episode.iter().enumerate() {
                by.entry(*e).or_default().push(r);
            }
            by.into_values().collect()
        }
    };
    if groups.len() < 3 {
        return Err(LearnError::Data(format!(
            "{} groups of samples (episodes or rows): need at least 3 to train, validate and test",
            groups.len()
        )));
    }
    groups.shuffle(&mut split_rng);
    let n = data.len();
    let mut take = |fraction: f64| {
        let want = ((fraction * n as f64).round() as usize).max(1);
        let mut rows = Vec::new();
        while rows.len() < want && groups.len() > 1 {
            rows.extend(groups.remove(0));
        }
        rows
    };
    let val_rows = take(settings.validation_fraction);
    let test_rows = take(settings.test_fraction.max(1e-9));
    let train_rows: Vec<usize> = groups.into_iter().flatten().collect();
    if train_rows.is_empty() || val_rows.is_empty() {
        return Err(LearnError::Data("too few samples to split".into()));
    }
    let stats = |cols: usize, values: &[f32]| {
        let mut mean = vec![0f64; cols];
        let mut sq = vec![0f64; cols];
        for &r in &train_rows {
            for j in 0..cols {
                let v = values[r * cols + j] as f64;
                mean[j] += v;
                sq[j] += v * v;
            }
        }
        let k = train_rows.len() as f64;
        let std: Vec<f32> = (0..cols)
            .map(|j| {
                let var = (sq[j] / k - (mean[j] / k).powi(2)).max(0.0);
                if var.sqrt() > 1e-6 {
                    var.sqrt() as f32
                } else {
                    1.0
                }
            })
            .collect();
        (
            mean.iter().map(|s| (s / k) as f32).collect::<Vec<f32>>(),
            std,
        )
    };
    let (input_mean, input_std) = stats(n_in, &data.obs);
    // The labels' normalisation, over the labels of gates only (padding left out).
    let (output_mean, output_std): (Vec<f32>, Vec<f32>) = (0..m)
        .map(|j| {
            let (mean, std) = mean_std(&gate_labels(data, &train_rows, j));
            (mean as f32, if std > 1e-6 { std as f32 } else { 1.0 })
        })
        .unzip();
    let (mut x_train, mut y_train, mut mask_train) = (Vec::new(), Vec::new(), Vec::new());
    for &r in &train_rows {
        for j in 0..n_in {
            x_train.push((data.obs[r * n_in + j] - input_mean[j]) / input_std[j]);
        }
        for j in 0..m {
            let gate = data.is_gate(r, j);
            y_train.push(if gate {
                (data.t_tra[r * m + j] - output_mean[j]) / output_std[j]
            } else {
                0.0
            });
            mask_train.push(if gate { 1.0f32 } else { 0.0 });
        }
    }

    let device = Device::Cpu;
    let dims = [
        (n_in, HIDDEN_DIM),
        (HIDDEN_DIM, HIDDEN_DIM),
        (HIDDEN_DIM, m),
    ];
    let vars = VarMap::new();
    {
        let mut map = vars.data().lock().expect("a fresh VarMap is not poisoned");
        for (k, (fan_in, fan_out)) in dims.iter().enumerate() {
            let bound = 1.0 / (*fan_in as f32).sqrt();
            let mut draw = |len: usize| -> Vec<f32> {
                (0..len)
                    .map(|_| init_rng.random_range(-bound..bound))
                    .collect()
            };
            let (w, b) = (draw(fan_out * fan_in), draw(*fan_out));
            map.insert(
                format!("{k}.weight"),
                Var::from_vec(w, (*fan_out, *fan_in), &device)?,
            );
            map.insert(format!("{k}.bias"), Var::from_vec(b, *fan_out, &device)?);
        }
    }
    let vb = VarBuilder::from_varmap(&vars, DType::F32, &device);
    let layers = dims
        .iter()
        .enumerate()
        .map(|(k, (i, o))| candle_nn::linear(*i, *o, vb.pp(k.to_string())))
        .collect::<candle_core::Result<Vec<_>>>()?;
    let forward = |x: &Tensor| -> candle_core::Result<Tensor> {
        let h = layers[0].forward(x)?.relu()?;
        let h = layers[1].forward(&h)?.relu()?;
        layers[2].forward(&h)
    };
    let mut opt = super::training::adam(vars.all_vars(), settings.learning_rate)?;
    let snapshot = || -> Result<Vec<LayerWeights>, LearnError> {
        let data = vars.data().lock().expect("VarMap lock");
        (0..dims.len())
            .map(|k| {
                let get = |name: String| -> Result<Vec<f32>, LearnError> {
                    let v = data
                        .get(&name)
                        .ok_or_else(|| LearnError::Data(format!("no variable {name}")))?;
                    Ok(v.flatten_all()?.to_vec1::<f32>()?)
                };
                Ok((get(format!("{k}.weight"))?, get(format!("{k}.bias"))?))
            })
            .collect()
    };
    // The network of the current weights (non-finite weights are a diverged training).
    let policy_of = |layers: Vec<LayerWeights>, epoch: usize| {
        let t = PolicyTensors {
            layers,
            input_mean: input_mean.clone(),
            input_std: input_std.clone(),
            output_mean: output_mean.clone(),
            output_std: output_std.clone(),
            metadata: Default::default(),
        };
        MlpPolicy::from_tensors(t, track).map_err(|_| LearnError::Diverged { epoch })
    };
    // Per output, the mean squared error over the rows where it is a gate's label.
    let mse = |p: &MlpPolicy, rows: &[usize]| -> Vec<f64> {
        let (mut se, mut count) = (vec![0f64; m], vec![0usize; m]);
        for &r in rows {
            let obs: Vec<f64> = data.obs[r * n_in..(r + 1) * n_in]
                .iter()
                .map(|&v| v as f64)
                .collect();
            for (j, y) in p.predict(&obs).iter().enumerate() {
                if data.is_gate(r, j) {
                    se[j] += (y - data.t_tra[r * m + j] as f64).powi(2);
                    count[j] += 1;
                }
            }
        }
        se.iter()
            .zip(&count)
            .map(|(s, &c)| if c > 0 { s / c as f64 } else { 0.0 })
            .collect()
    };
    let out_var: f64 = output_std.iter().map(|s| (*s as f64).powi(2)).sum::<f64>() / m as f64;
    let mut order: Vec<usize> = (0..train_rows.len()).collect();
    let (mut train_curve, mut val_curve) = (Vec::new(), Vec::new());
    let (mut best, mut best_epoch, mut best_mse) = (None, 0, f64::INFINITY);
    let (mut xb, mut yb, mut mb) = (Vec::new(), Vec::new(), Vec::new());
    let labels_trained = mask_train.iter().filter(|&&v| v > 0.0).count();
    for epoch in 0..settings.epochs {
        order.shuffle(&mut shuffle_rng);
        let mut sum = 0.0;
        for batch in order.chunks(settings.batch_size) {
            xb.clear();
            yb.clear();
            mb.clear();
            for &k in batch {
                xb.extend_from_slice(&x_train[k * n_in..(k + 1) * n_in]);
                yb.extend_from_slice(&y_train[k * m..(k + 1) * m]);
                mb.extend_from_slice(&mask_train[k * m..(k + 1) * m]);
            }
            let x = Tensor::from_slice(&xb, (batch.len(), n_in), &device)?;
            let y = Tensor::from_slice(&yb, (batch.len(), m), &device)?;
            let mask = Tensor::from_slice(&mb, (batch.len(), m), &device)?;
            // The mean over the gates' labels of the batch (every row has its first gate).
            let labels = mb.iter().filter(|&&v| v > 0.0).count();
            let loss = forward(&x)?
                .sub(&y)?
                .sqr()?
                .mul(&mask)?
                .sum_all()?
                .affine(1.0 / labels as f64, 0.0)?;
            let value = loss.to_scalar::<f32>()? as f64;
            if !value.is_finite() {
                return Err(LearnError::Diverged { epoch });
            }
            sum += value * labels as f64;
            opt.backward_step(&loss)?;
        }
        let policy = policy_of(snapshot()?, epoch)?;
        let train_mse = sum / labels_trained.max(1) as f64 * out_var;
        let val_mse = mse(&policy, &val_rows).iter().sum::<f64>() / m as f64;
        if !val_mse.is_finite() {
            return Err(LearnError::Diverged { epoch });
        }
        if val_mse < best_mse {
            (best, best_epoch, best_mse) = (Some(policy), epoch, val_mse);
        }
        train_curve.push(train_mse);
        val_curve.push(val_mse);
        on_epoch(epoch, train_mse, val_mse);
    }
    let mut policy = best.ok_or(LearnError::Diverged { epoch: 0 })?;
    let test_rmse = mse(&policy, &test_rows).iter().map(|v| v.sqrt()).collect();
    let test_label_std = (0..m)
        .map(|j| mean_std(&gate_labels(data, &test_rows, j)).1)
        .collect();
    policy.training = Some(Training::Track(TrackTrainRecord {
        n_train: train_rows.len(),
        mirror_images: images,
        n_validation: val_rows.len(),
        n_test: test_rows.len(),
        train_mse: train_curve,
        validation_mse: val_curve,
        best_epoch,
        test_rmse,
        test_label_std,
        seconds: start.elapsed().as_secs_f64(),
    }));
    Ok(policy)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic dataset whose labels are smooth functions of the observation; with
    /// `padded`, every other row has one gate and an absurd padding label (1000) in its second
    /// slot.
    fn synthetic(n_episodes: usize, padded: bool) -> TrackDataset {
        let mut d = TrackDataset::new(2);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for e in 0..n_episodes {
            for k in 0..40 {
                let obs: Vec<f64> = (0..18).map(|_| rng.random_range(-2.0..2.0)).collect();
                let one_gate = padded && k % 2 == 0;
                let second = if one_gate { 1000.0 } else { 2.0 + 0.4 * obs[9] };
                let labels = [1.0 + 0.3 * obs[0] - 0.2 * obs[1], second];
                d.push(&obs, &labels, if one_gate { 1 } else { 2 }, e as i64);
            }
        }
        d
    }

    /// The track MLP fitted to `data` in 60 epochs.
    fn fit(data: &TrackDataset) -> MlpPolicy {
        let settings = TrainSettings {
            epochs: 60,
            learning_rate: 3e-3,
            ..TrainSettings::default()
        };
        train_track(data, "test", &settings, false, |_, _, _| {}).unwrap()
    }

    /// Padding labels (a gate that does not exist) are left out of training: rows with one
    /// gate carry an absurd second label, and the second output still fits the real ones.
    #[test]
    fn padding_labels_are_not_trained_on() {
        let d = synthetic(30, true);
        let p = fit(&d);
        let record = p.track_record().unwrap();
        // The second output's statistics are over the real labels only (std ≈ 0.4·2/√3).
        assert!((p.output_mean[1] - 2.0).abs() < 0.1, "{:?}", p.output_mean);
        assert!(record.test_label_std[1] < 1.0, "{record:?}");
        for j in 0..2 {
            assert!(
                record.test_rmse[j] < 0.25 * record.test_label_std[j],
                "{record:?}"
            );
        }
        // Bad gate counts are rejected.
        let mut bad = d.clone();
        bad.gates[3] = 3;
        let path = std::env::temp_dir().join(format!("highmpc-pad-{}.npz", std::process::id()));
        assert!(bad.write_npz(&path).is_err() && !path.exists());
    }

    #[test]
    fn the_track_mlp_learns_a_smooth_map_and_round_trips() {
        let data = synthetic(30, false);
        let p = fit(&data);
        let record = p.track_record().unwrap();
        for j in 0..2 {
            // Far better than guessing the mean.
            assert!(
                record.test_rmse[j] < 0.25 * record.test_label_std[j],
                "{record:?}"
            );
        }
        let dir = crate::learn::scratch_dir("track-mlp");
        let path = dir.join("p.safetensors");
        p.save(&path).unwrap();
        // The track and the record in the metadata: it reads back whole.
        assert_eq!(MlpPolicy::load(&path).unwrap(), p);
        assert!(p.save(&dir.join("p.json")).is_err());
        let npz = dir.join("d.npz");
        data.write_npz(&npz).unwrap();
        assert_eq!(TrackDataset::read_npz(&npz, 2).unwrap(), data);
        assert!(TrackDataset::read_npz(&npz, 3).is_err());
        std::fs::write(&path, b"{\"track\": 1}").unwrap();
        assert!(MlpPolicy::load(&path).is_err());
        // Same seed, same network.
        let again = fit(&data);
        assert_eq!(again.layers, p.layers);
        std::fs::remove_dir_all(&dir).ok();
    }

    /// `train_track` on the one-gate track (m = 1) gives the single gate's network: its file
    /// names the track and holds the record, and the single gate's commands read it.
    #[test]
    fn a_one_gate_track_policy_is_a_single_gate_policy() {
        let mut d = TrackDataset::new(1);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for e in 0..10 {
            for _ in 0..20 {
                let o: Vec<f64> = (0..9).map(|_| rng.random_range(-2.0..2.0)).collect();
                d.push(&o, &[1.0 + 0.3 * o[0]], 1, e);
            }
        }
        let settings = TrainSettings {
            epochs: 3,
            ..TrainSettings::default()
        };
        let p = train_track(&d, "single", &settings, false, |_, _, _| {}).unwrap();
        let dir = crate::learn::scratch_dir("track-one");
        let path = dir.join("one.safetensors");
        p.save(&path).unwrap();
        assert!(!crate::learn::sidecar_path(&path).exists());
        let back = MlpPolicy::load_single_gate(&path).unwrap();
        assert_eq!(back, p);
        assert!(back.track_record().is_some() && back.training().is_none());
        std::fs::remove_dir_all(&dir).ok();
    }

    /// Training on mirror images teaches the mirrored half of a symmetric map: samples with
    /// `Δy > 0` only, labels even in `Δy` (as a symmetric track's are); with the images the
    /// network predicts the unseen `Δy < 0` half, without them it extrapolates wrongly.
    #[test]
    fn mirror_images_teach_the_unseen_half_of_a_symmetric_map() {
        let label = |o: &[f64]| 1.0 + 0.3 * o[0] + 0.5 * o[1].abs();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut d = TrackDataset::new(1);
        for e in 0..30 {
            for _ in 0..40 {
                let mut o: Vec<f64> = (0..9).map(|_| rng.random_range(-2.0..2.0)).collect();
                o[1] = o[1].abs();
                d.push(&o, &[label(&o)], 1, e);
            }
        }
        let images = d.with_mirror_images();
        assert_eq!(images.len(), 2 * d.len());
        assert_eq!(images.obs[d.obs.len() + 1], -d.obs[1]);
        assert_eq!(images.obs[d.obs.len()], d.obs[0]);
        let settings = TrainSettings {
            epochs: 80,
            learning_rate: 3e-3,
            ..TrainSettings::default()
        };
        let train = |mirror| train_track(&d, "test", &settings, mirror, |_, _, _| {}).unwrap();
        let (plain, mirrored) = (train(false), train(true));
        let (a, b) = (
            plain.track_record().cloned().unwrap(),
            mirrored.track_record().cloned().unwrap(),
        );
        assert_eq!((a.mirror_images, b.mirror_images), (0, d.len()));
        assert_eq!(
            (2 * a.n_train, 2 * a.n_validation, 2 * a.n_test),
            (b.n_train, b.n_validation, b.n_test)
        );
        let error = |p: &MlpPolicy| {
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            let mut se = 0.0;
            for _ in 0..400 {
                let mut o: Vec<f64> = (0..9).map(|_| rng.random_range(-1.5..1.5)).collect();
                o[1] = -o[1].abs();
                se += (p.predict(&o)[0] - label(&o)).powi(2);
            }
            (se / 400.0).sqrt()
        };
        let (without, with) = (error(&plain), error(&mirrored));
        assert!(with < 0.1 && without > 3.0 * with, "{without} vs {with}");
    }
}
