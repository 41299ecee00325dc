//! Training the policy network of `m` gates ahead (the single gate: m = 1; see the
//! [`mlp`](super::mlp) module's docs for the procedure): the split, the normalisation, the
//! candle network and Adam, epoch by epoch. A row's padding labels (a gate that does not exist,
//! `Dataset::gates`) are left out of the loss, the normalisation and every reported error.

use super::mlp::{MlpPolicy, HIDDEN_DIM, SINGLE_TRACK, STD_FLOOR};
use super::policy_file::PolicyTensors;
use super::record::{
    EpochReport, LearnError, SplitBy, TrackTrainRecord, TrainRecord, TrainSettings, Training,
    TrainingInfo,
};
use super::Dataset;
use candle_core::{DType, Device, Module, Tensor, Var};
use candle_nn::{AdamW, Linear, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::HashMap;
use std::time::Instant;

/// Adam (β = 0.9, 0.999, ε = 1e-8) as PyTorch's defaults: candle's AdamW without weight decay.
fn adam(vars: Vec<Var>, learning_rate: f64) -> candle_core::Result<AdamW> {
    let params = ParamsAdamW {
        lr: learning_rate,
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
        weight_decay: 0.0,
    };
    AdamW::new(vars, params)
}

/// The mean and the (population) standard deviation of `values` (`None` when empty).
fn mean_std(values: impl Iterator<Item = f64> + Clone) -> Option<(f64, f64)> {
    let n = values.clone().count();
    if n == 0 {
        return None;
    }
    let mean = values.clone().sum::<f64>() / n as f64;
    let var = values.map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
    Some((mean, var.sqrt()))
}

/// The labels of output `j` in `rows` that belong to gates (padding left out).
fn gate_labels<'a>(
    data: &'a Dataset,
    rows: &'a [usize],
    j: usize,
) -> impl Iterator<Item = f64> + Clone + 'a {
    rows.iter()
        .filter(move |&&r| data.is_gate(r, j))
        .map(move |&r| data.t_tra_row(r)[j] as f64)
}

/// Per-feature normalisation of the training split.
#[derive(Debug, Clone)]
struct Normalisation {
    input_mean: Vec<f32>,
    input_std: Vec<f32>,
    output_mean: Vec<f32>,
    output_std: Vec<f32>,
}

impl Normalisation {
    /// Means and standard deviations (floored at [`STD_FLOOR`]) over `rows`; a label's over
    /// the rows where it is a gate's (an output without any: 0 and 1).
    fn of(data: &Dataset, rows: &[usize]) -> Self {
        let n_in = data.inputs();
        let floor = |(mean, std): (f64, f64)| (mean as f32, std.max(STD_FLOOR) as f32);
        let (input_mean, input_std) = (0..n_in)
            .map(|j| {
                let column = rows.iter().map(move |&r| data.obs[r * n_in + j] as f64);
                mean_std(column).map_or((0.0, 1.0), floor)
            })
            .unzip();
        let (output_mean, output_std) = (0..data.outputs)
            .map(|j| mean_std(gate_labels(data, rows, j)).map_or((0.0, 1.0), floor))
            .unzip();
        Self {
            input_mean,
            input_std,
            output_mean,
            output_std,
        }
    }
}

/// The layers of the file format for `n_in` inputs and `m` outputs: (tensor-name prefix,
/// inputs, outputs), in file order.
fn layers(n_in: usize, m: usize) -> [(&'static str, usize, usize); 3] {
    [
        ("0", n_in, HIDDEN_DIM),
        ("2", HIDDEN_DIM, HIDDEN_DIM),
        ("4", HIDDEN_DIM, m),
    ]
}

/// The network for training: three `candle_nn::Linear` layers whose weights live in a
/// `VarMap` under the file's tensor names (`0.weight`, `0.bias`, …; PyTorch layouts).
struct Net {
    vars: VarMap,
    shape: [(&'static str, usize, usize); 3],
    layers: [Linear; 3],
}

impl Net {
    /// PyTorch's default `nn.Linear` initialisation: weight and bias uniform in
    /// `(−1/√fan_in, 1/√fan_in)`, drawn in the order w1, b1, w2, b2, w3, b3 (row-major).
    fn init(
        rng: &mut ChaCha8Rng,
        n_in: usize,
        m: usize,
        device: &Device,
    ) -> candle_core::Result<Self> {
        let mut values = Vec::new();
        for (prefix, fan_in, fan_out) in layers(n_in, m) {
            let bound = 1.0 / (fan_in as f32).sqrt();
            let mut draw = |len: usize| -> Vec<f32> {
                (0..len).map(|_| rng.random_range(-bound..bound)).collect()
            };
            let (w, b) = (draw(fan_out * fan_in), draw(fan_out));
            values.push((format!("{prefix}.weight"), vec![fan_out, fan_in], w));
            values.push((format!("{prefix}.bias"), vec![fan_out], b));
        }
        Self::with_values(values, layers(n_in, m), device)
    }

    /// The network of a policy (for tests comparing the two forward passes).
    #[cfg(test)]
    fn from_policy(p: &MlpPolicy, device: &Device) -> candle_core::Result<Self> {
        let shape = layers(p.inputs(), p.outputs());
        let mut values = Vec::new();
        for ((prefix, fan_in, fan_out), (w, b)) in shape.iter().zip(p.layers()) {
            values.push((
                format!("{prefix}.weight"),
                vec![*fan_out, *fan_in],
                w.clone(),
            ));
            values.push((format!("{prefix}.bias"), vec![*fan_out], b.clone()));
        }
        Self::with_values(values, shape, device)
    }

    /// Puts the (name, shape, values) tensors into a `VarMap`, then builds the layers from it
    /// with `candle_nn::linear`, which takes the variables already there.
    fn with_values(
        values: Vec<(String, Vec<usize>, Vec<f32>)>,
        shape: [(&'static str, usize, usize); 3],
        device: &Device,
    ) -> candle_core::Result<Self> {
        let vars = VarMap::new();
        {
            let mut map = vars.data().lock().expect("a fresh VarMap is not poisoned");
            for (name, shape, v) in values {
                map.insert(name, Var::from_vec(v, shape, device)?);
            }
        }
        let vb = VarBuilder::from_varmap(&vars, DType::F32, device);
        let layer = |(prefix, fan_in, fan_out)| candle_nn::linear(fan_in, fan_out, vb.pp(prefix));
        let layers = [layer(shape[0])?, layer(shape[1])?, layer(shape[2])?];
        Ok(Self {
            vars,
            shape,
            layers,
        })
    }

    /// Normalised outputs `\[B, m\]` of normalised inputs `\[B, 9·m\]`: `y = x Wᵀ + b` per
    /// layer (`Linear::forward`), ReLU between layers.
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let [l0, l2, l4] = &self.layers;
        let h = l0.forward(x)?.relu()?;
        let h = l2.forward(&h)?.relu()?;
        l4.forward(&h)
    }

    /// The current weights with the given normalisation, for `track`.
    fn policy(&self, norm: &Normalisation, track: &str) -> Result<MlpPolicy, LearnError> {
        let mut weights = HashMap::new();
        for (name, var) in self.vars.data().lock().expect("VarMap lock").iter() {
            weights.insert(name.clone(), var.flatten_all()?.to_vec1::<f32>()?);
        }
        let mut layer = |prefix: &str| {
            let mut take = |name: String| weights.remove(&name).unwrap_or_default();
            (
                take(format!("{prefix}.weight")),
                take(format!("{prefix}.bias")),
            )
        };
        let t = PolicyTensors {
            layers: self
                .shape
                .iter()
                .map(|(prefix, _, _)| layer(prefix))
                .collect(),
            input_mean: norm.input_mean.clone(),
            input_std: norm.input_std.clone(),
            output_mean: norm.output_mean.clone(),
            output_std: norm.output_std.clone(),
            metadata: Default::default(),
        };
        MlpPolicy::from_tensors(t, track).map_err(|e| {
            let name = e.tensor.unwrap_or_default();
            LearnError::Data(format!("network tensor `{name}`: {}", e.message))
        })
    }
}

/// The squared errors of `policy` on `rows`, per output, over the labels of gates: the sums
/// and the counts. Predictions in f32 from the f32 observations, as in training.
fn squared_errors(policy: &MlpPolicy, data: &Dataset, rows: &[usize]) -> (Vec<f64>, Vec<usize>) {
    let m = data.outputs;
    let (mut se, mut count) = (vec![0f64; m], vec![0usize; m]);
    let mut y = vec![0f32; m];
    for &r in rows {
        policy.predict_f32(data.obs_row(r), &mut y);
        for (j, t) in data.t_tra_row(r).iter().enumerate() {
            if data.is_gate(r, j) {
                se[j] += (y[j] as f64 - *t as f64).powi(2);
                count[j] += 1;
            }
        }
    }
    (se, count)
}

/// The mean squared error per output (0 for an output without a gate's label in `rows`).
fn mse_per_output(policy: &MlpPolicy, data: &Dataset, rows: &[usize]) -> Vec<f64> {
    let (se, count) = squared_errors(policy, data, rows);
    se.iter()
        .zip(&count)
        .map(|(s, &c)| if c > 0 { s / c as f64 } else { 0.0 })
        .collect()
}

/// The root mean squared error over every gate's label of `rows` with a label below `below`.
fn pooled_rmse(policy: &MlpPolicy, data: &Dataset, rows: &[usize], below: f32) -> f64 {
    let (mut se, mut count) = (0f64, 0usize);
    let mut y = vec![0f32; data.outputs];
    for &r in rows {
        policy.predict_f32(data.obs_row(r), &mut y);
        for (j, &t) in data.t_tra_row(r).iter().enumerate() {
            if data.is_gate(r, j) && t < below {
                se += (y[j] as f64 - t as f64).powi(2);
                count += 1;
            }
        }
    }
    (se / count as f64).sqrt()
}

/// Every gate's label of `rows` (row by row), below `below`.
fn pooled_labels<'a>(
    data: &'a Dataset,
    rows: &'a [usize],
    below: f32,
) -> impl Iterator<Item = f64> + Clone + 'a {
    rows.iter().flat_map(move |&r| {
        data.t_tra_row(r)
            .iter()
            .enumerate()
            .filter(move |&(j, &t)| data.is_gate(r, j) && t < below)
            .map(|(_, &t)| t as f64)
    })
}

/// Trains the policy network for `track` on `data` (see the [module](self) docs for the
/// procedure) and returns the epoch with the lowest validation loss. With `mirror` every
/// sample's mirror image joins the data in its sample's episode before the split
/// ([`Dataset::with_mirror_images`]; only for a track that is its own mirror image), so each
/// split holds both. `on_epoch` is called after every epoch.
///
/// The policy holds its record: the single gate's network (track [`SINGLE_TRACK`], one gate
/// ahead, no mirror images) the settings and [`TrainRecord`] its JSON file keeps
/// ([`Training::Gate`]), any other the per-gate [`TrackTrainRecord`] ([`Training::Track`]).
///
/// Errors: invalid settings, fewer than 2 samples, inconsistent or non-finite data, too few
/// episodes to split, a diverging loss.
pub fn train(
    data: &Dataset,
    track: &str,
    settings: &TrainSettings,
    mirror: bool,
    mut on_epoch: impl FnMut(EpochReport),
) -> Result<TrainResult, LearnError> {
    settings.validate()?;
    stop_candle_cpu_probe();
    let start = Instant::now();
    let n = data.len();
    if n < 2 {
        return Err(LearnError::Data(format!(
            "{n} samples; need at least 2 (one to train on, one to validate)"
        )));
    }
    data.check()
        .map_err(|(array, message)| LearnError::Data(format!("`{array}` {message}")))?;
    // Each mirror image keeps its sample's episode, so it lands in the same split: no image
    // of a held-out episode is trained on, and validation (which picks the epoch) has twice
    // the rows.
    let images = if mirror { n } else { 0 };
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

    // Split: validation, test, training.
    let (val_rows, test_rows, train_rows) = split(data, settings, &mut split_rng)?;
    let (val_rows, test_rows, train_rows) = (&val_rows[..], &test_rows[..], &train_rows[..]);
    let norm = Normalisation::of(data, train_rows);

    // Normalised training inputs and labels, and which labels are gates' (the loss's mask).
    let mut x_train = Vec::with_capacity(train_rows.len() * n_in);
    let mut y_train = Vec::with_capacity(train_rows.len() * m);
    let mut mask_train = Vec::with_capacity(train_rows.len() * m);
    for &r in train_rows {
        for (j, &o) in data.obs_row(r).iter().enumerate() {
            x_train.push((o - norm.input_mean[j]) / norm.input_std[j]);
        }
        for (j, &t) in data.t_tra_row(r).iter().enumerate() {
            let gate = data.is_gate(r, j);
            let y = (t - norm.output_mean[j]) / norm.output_std[j];
            y_train.push(if gate { y } else { 0.0 });
            mask_train.push(if gate { 1.0f32 } else { 0.0 });
        }
    }
    let labels_trained = mask_train.iter().filter(|&&v| v > 0.0).count();
    let validation_label_std =
        mean_std(pooled_labels(data, val_rows, f32::INFINITY)).map_or(f64::NAN, |(_, std)| std);

    let device = Device::Cpu;
    let net = Net::init(&mut init_rng, n_in, m, &device)?;
    // In the map's order: Adam updates each variable on its own.
    let mut opt = adam(net.vars.all_vars(), settings.learning_rate)?;

    // The training loss is in normalised units: back to s² with the labels' mean variance.
    let out_var = norm
        .output_std
        .iter()
        .map(|&s| (s as f64).powi(2))
        .sum::<f64>()
        / m as f64;
    let n_train = train_rows.len();
    let mut order: Vec<usize> = (0..n_train).collect();
    let mut xb: Vec<f32> = Vec::with_capacity(settings.batch_size * n_in);
    let mut yb: Vec<f32> = Vec::with_capacity(settings.batch_size * m);
    let mut mb: Vec<f32> = Vec::with_capacity(settings.batch_size * m);
    let mut record = TrainRecord {
        n_train,
        n_validation: val_rows.len(),
        train_mse: Vec::with_capacity(settings.epochs),
        validation_mse: Vec::with_capacity(settings.epochs),
        best_epoch: 0,
        best_validation_mse: f64::INFINITY,
        validation_rmse: f64::NAN,
        validation_label_std,
        n_test: 0,
        test_rmse: f64::NAN,
        test_rmse_below_max: f64::NAN,
        test_label_std_below_max: f64::NAN,
        seconds: 0.0,
    };
    let mut best: Option<MlpPolicy> = None;
    for epoch in 0..settings.epochs {
        order.shuffle(&mut shuffle_rng);
        let mut sum = 0.0f64;
        for batch in order.chunks(settings.batch_size) {
            xb.clear();
            yb.clear();
            mb.clear();
            for &k in batch {
                xb.extend_from_slice(&x_train[k * n_in..(k + 1) * n_in]);
                yb.extend_from_slice(&y_train[k * m..(k + 1) * m]);
                mb.extend_from_slice(&mask_train[k * m..(k + 1) * m]);
            }
            let b = batch.len();
            let x = Tensor::from_slice(&xb, (b, n_in), &device)?;
            let y = Tensor::from_slice(&yb, (b, m), &device)?;
            // The mean over the batch's labels of gates (every row has its first gate); the
            // mask only where the batch holds padding (elsewhere it would multiply by ones).
            let labels = mb.iter().filter(|&&v| v > 0.0).count();
            let mut squared = net.forward(&x)?.sub(&y)?.sqr()?;
            if labels < b * m {
                squared = squared.mul(&Tensor::from_slice(&mb, (b, m), &device)?)?;
            }
            let loss = squared.sum_all()?.affine(1.0 / labels as f64, 0.0)?;
            let value = loss.to_scalar::<f32>()? as f64;
            if !value.is_finite() {
                return Err(LearnError::Diverged { epoch });
            }
            sum += value * labels as f64;
            opt.backward_step(&loss)?;
        }
        let train_mse = sum / labels_trained as f64 * out_var;
        let policy = net.policy(&norm, track).map_err(|e| match e {
            LearnError::Data(_) => LearnError::Diverged { epoch },
            e => e,
        })?;
        let validation_mse = mse_per_output(&policy, data, val_rows).iter().sum::<f64>() / m as f64;
        if !validation_mse.is_finite() {
            return Err(LearnError::Diverged { epoch });
        }
        if validation_mse < record.best_validation_mse {
            record.best_validation_mse = validation_mse;
            record.best_epoch = epoch;
            best = Some(policy);
        }
        record.train_mse.push(train_mse);
        record.validation_mse.push(validation_mse);
        on_epoch(EpochReport {
            epoch,
            epochs: settings.epochs,
            train_mse,
            validation_mse,
            best_epoch: record.best_epoch,
            best_validation_mse: record.best_validation_mse,
            elapsed: start.elapsed(),
        });
    }
    record.validation_rmse = record.best_validation_mse.sqrt();
    let mut policy = best.ok_or(LearnError::Diverged { epoch: 0 })?;
    // The test split, with the kept epoch only; "below the largest label": for the single
    // gate, before the gate, where the label is not the constant 2T.
    let top = pooled_labels(data, test_rows, f32::INFINITY).fold(f64::NEG_INFINITY, f64::max);
    record.n_test = test_rows.len();
    record.test_rmse = pooled_rmse(&policy, data, test_rows, f32::INFINITY);
    record.test_rmse_below_max = pooled_rmse(&policy, data, test_rows, top as f32);
    record.test_label_std_below_max =
        mean_std(pooled_labels(data, test_rows, top as f32)).map_or(f64::NAN, |(_, std)| std);
    record.seconds = start.elapsed().as_secs_f64();
    policy.training = Some(if track == SINGLE_TRACK && m == 1 && images == 0 {
        Training::Gate(TrainingInfo {
            settings: *settings,
            record: record.clone(),
        })
    } else {
        Training::Track(TrackTrainRecord {
            n_train,
            mirror_images: images,
            n_validation: val_rows.len(),
            n_test: test_rows.len(),
            train_mse: record.train_mse.clone(),
            validation_mse: record.validation_mse.clone(),
            best_epoch: record.best_epoch,
            test_rmse: mse_per_output(&policy, data, test_rows)
                .iter()
                .map(|v| v.sqrt())
                .collect(),
            test_label_std: (0..m)
                .map(|j| mean_std(gate_labels(data, test_rows, j)).map_or(0.0, |(_, std)| std))
                .collect(),
            seconds: record.seconds,
        })
    });
    Ok(TrainResult { policy, record })
}

/// Row indices of the validation, test and training splits.
type Splits = (Vec<usize>, Vec<usize>, Vec<usize>);

/// The rows of the validation, test and training splits. By episode: the episodes are shuffled
/// and taken whole into validation, then test, until each holds its share of the samples; by
/// sample: the rows themselves. Every split keeps at least one row when the data allow (test may
/// be empty with `test_fraction = 0`).
fn split(
    data: &Dataset,
    settings: &TrainSettings,
    rng: &mut ChaCha8Rng,
) -> Result<Splits, LearnError> {
    let n = data.len();
    let groups: Vec<Vec<usize>> = match settings.split {
        SplitBy::Sample => (0..n).map(|r| vec![r]).collect(),
        SplitBy::Episode => {
            let mut by: std::collections::BTreeMap<i64, Vec<usize>> = Default::default();
            for r in 0..n {
                by.entry(data.episode[r]).or_default().push(r);
            }
            by.into_values().collect()
        }
    };
    let need = 2 + usize::from(settings.test_fraction > 0.0);
    if groups.len() < need {
        return Err(LearnError::Data(format!(
            "{} {}: need at least {need} to train, validate{} (split = {:?})",
            groups.len(),
            if settings.split == SplitBy::Episode {
                "episodes"
            } else {
                "samples"
            },
            if need == 3 { " and test" } else { "" },
            settings.split
        )));
    }
    let mut order: Vec<usize> = (0..groups.len()).collect();
    order.shuffle(rng);
    let mut take = |fraction: f64, keep: usize| {
        let want = ((fraction * n as f64).round() as usize).max(usize::from(fraction > 0.0));
        let mut rows = Vec::new();
        while rows.len() < want && order.len() > keep {
            rows.extend_from_slice(&groups[order.remove(0)]);
        }
        rows
    };
    let val = take(settings.validation_fraction, need - 1);
    let test = take(settings.test_fraction, 1);
    let train: Vec<usize> = order
        .iter()
        .flat_map(|&g| groups[g].iter().copied())
        .collect();
    Ok((val, test, train))
}

/// Sets `RAYON_NUM_THREADS`, once per process and only if it does not hold a positive integer,
/// to the thread count rayon would choose anyway, so that candle's matrix product stops reading
/// `/proc/cpuinfo` on every call (see the [module](self) docs).
fn stop_candle_cpu_probe() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let positive = |name: &str| {
            std::env::var(name)
                .ok()
                .and_then(|s| s.parse::<usize>().ok())
                .filter(|&n| n > 0)
        };
        if positive("RAYON_NUM_THREADS").is_none() {
            let n = positive("RAYON_RS_NUM_CPUS")
                .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            std::env::set_var("RAYON_NUM_THREADS", n.to_string());
        }
    });
}

/// The outcome of [`train`].
#[derive(Debug, Clone)]
pub struct TrainResult {
    /// The best epoch's network (its [`MlpPolicy::training`] holds settings and record).
    pub policy: MlpPolicy,
    /// Per-epoch losses, best epoch, validation RMSE.
    pub record: TrainRecord,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learn::dataset::SampleOrigin;
    use crate::learn::mlp::*;
    use crate::learn::{scratch_dir, Sample};
    use std::fs;
    use std::path::{Path, PathBuf};
    use std::time::Duration;

    /// `n` samples of t = 1 + 0.3·o0 − 0.2·o1 with other features as distractors.
    fn synthetic(n: usize, seed: u64) -> Dataset {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut d = Dataset::new(1);
        for i in 0..n {
            let obs: [f32; 9] = std::array::from_fn(|_| rng.random_range(-2.0f32..2.0));
            d.push(Sample {
                obs: &obs.map(|v| v as f64),
                t_tra: &[(1.0 + 0.3 * obs[0] - 0.2 * obs[1]) as f64],
                gates: 1,
                episode: (i / 20) as i64,
                origin: Some(SampleOrigin {
                    step: (i % 20) as i64,
                    quad: &[0.0; 10],
                    gate: &[0.0; 2],
                }),
            });
        }
        d
    }

    /// The single gate's training (track `single`, no mirror images).
    fn train_gate(
        data: &Dataset,
        settings: &TrainSettings,
        on_epoch: impl FnMut(EpochReport),
    ) -> Result<TrainResult, LearnError> {
        train(data, SINGLE_TRACK, settings, false, on_epoch)
    }

    fn quick(epochs: usize, seed: u64) -> TrainSettings {
        TrainSettings {
            epochs,
            learning_rate: 3e-3,
            batch_size: 64,
            validation_fraction: 0.1,
            seed,
            ..TrainSettings::default()
        }
    }

    #[test]
    fn held_out_episodes_are_whole_and_disjoint_and_the_sample_split_is_the_old_one() {
        let data = synthetic(400, 3);
        let s = TrainSettings::default();
        let (val, test, train) = split(&data, &s, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
        let episodes = |rows: &[usize]| {
            let mut e: Vec<i64> = rows.iter().map(|&r| data.episode[r]).collect();
            e.sort();
            e.dedup();
            e
        };
        let (ev, et, er) = (episodes(&val), episodes(&test), episodes(&train));
        assert!(ev.iter().all(|e| !et.contains(e) && !er.contains(e)));
        assert!(et.iter().all(|e| !er.contains(e)));
        assert_eq!(val.len() + test.len() + train.len(), 400);
        assert_eq!((val.len(), test.len()), (40, 40));
        // split = "sample" without a test split: the permutation prefix, as before episodes.
        let old = TrainSettings {
            split: SplitBy::Sample,
            test_fraction: 0.0,
            ..s
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (val, test, train) = split(&data, &old, &mut rng).unwrap();
        let mut perm: Vec<usize> = (0..400).collect();
        perm.shuffle(&mut ChaCha8Rng::seed_from_u64(1));
        assert_eq!((val.as_slice(), test.len()), (&perm[..40], 0));
        assert_eq!(train.as_slice(), &perm[40..]);
        // Too few episodes: an error naming the need.
        let one = synthetic(20, 3);
        let e = split(&one, &s, &mut rng).unwrap_err();
        assert!(e.to_string().contains("need at least 3"), "{e}");
    }

    #[test]
    fn settings_validation_names_the_field() {
        assert!(TrainSettings::default().validate().is_ok());
        let cases = [
            (
                TrainSettings {
                    epochs: 0,
                    ..Default::default()
                },
                "epochs",
            ),
            (
                TrainSettings {
                    learning_rate: 0.0,
                    ..Default::default()
                },
                "learning_rate",
            ),
            (
                TrainSettings {
                    learning_rate: f64::NAN,
                    ..Default::default()
                },
                "learning_rate",
            ),
            (
                TrainSettings {
                    batch_size: 0,
                    ..Default::default()
                },
                "batch_size",
            ),
            (
                TrainSettings {
                    batch_size: MAX_BATCH_SIZE + 1,
                    ..Default::default()
                },
                "batch_size",
            ),
            (
                TrainSettings {
                    validation_fraction: 0.0,
                    ..Default::default()
                },
                "validation_fraction",
            ),
            (
                TrainSettings {
                    validation_fraction: 0.9,
                    ..Default::default()
                },
                "validation_fraction",
            ),
        ];
        for (s, field) in cases {
            let e = s.validate().unwrap_err().to_string();
            assert!(e.contains(&format!("`{field}`")), "{e}");
        }
    }

    #[test]
    fn learns_a_linear_function() {
        let data = synthetic(2000, 1);
        let mut reports = Vec::new();
        let r = train_gate(&data, &quick(200, 0), |e| reports.push(e)).unwrap();
        assert_eq!(reports.len(), 200);
        assert_eq!(r.record.train_mse.len(), 200);
        assert_eq!(
            r.record.n_train + r.record.n_validation + r.record.n_test,
            2000
        );
        // Whole episodes of 20 samples: 10 % is exactly 10 episodes for validation and test.
        assert_eq!((r.record.n_validation, r.record.n_test), (200, 200));
        assert!(r.record.test_rmse.is_finite() && r.record.test_rmse_below_max.is_finite());
        let std = r.record.validation_label_std;
        assert!(std > 0.3, "{std}");
        assert!(
            r.record.validation_rmse < 0.05 * std,
            "validation RMSE {} vs label std {std}",
            r.record.validation_rmse
        );
        let best = r.record.best_epoch;
        assert_eq!(r.record.best_validation_mse, r.record.validation_mse[best]);
        assert!(r
            .record
            .validation_mse
            .iter()
            .all(|&v| v >= r.record.best_validation_mse));
        assert!(r.record.train_mse[199] < r.record.train_mse[0] / 50.0);
        // The returned policy is the best epoch's, with its record attached.
        let info = r.policy.training().unwrap();
        assert_eq!(info.record, r.record);
        let o = [0.5, -1.0, 0.3, 0.0, 0.1, -0.2, 1.0, 0.0, 0.4];
        let t = 1.0 + 0.3 * 0.5 + 0.2;
        let y = r.policy.predict(&o)[0];
        assert!((y - t).abs() < 0.1, "{y}");
        assert!(r.policy.predict(&[f64::NAN; 9])[0].is_nan());
    }

    #[test]
    fn same_seed_same_weights() {
        let data = synthetic(500, 2);
        let a = train_gate(&data, &quick(5, 7), |_| {}).unwrap();
        let b = train_gate(&data, &quick(5, 7), |_| {}).unwrap();
        let c = train_gate(&data, &quick(5, 8), |_| {}).unwrap();
        let strip = |p: &MlpPolicy| MlpPolicy {
            training: None,
            ..p.clone()
        };
        assert_eq!(strip(&a.policy), strip(&b.policy));
        assert_eq!(a.record.train_mse, b.record.train_mse);
        assert_eq!(a.record.validation_mse, b.record.validation_mse);
        assert_ne!(strip(&a.policy), strip(&c.policy));
    }

    #[test]
    fn rejects_bad_data() {
        let e = train_gate(&synthetic(1, 0), &quick(1, 0), |_| {}).unwrap_err();
        assert!(e.to_string().contains("at least 2"), "{e}");
        let mut d = synthetic(10, 0);
        d.obs[3 * 9 + 2] = f32::INFINITY;
        let e = train_gate(&d, &quick(1, 0), |_| {}).unwrap_err();
        assert!(
            e.to_string()
                .contains("`obs` value inf at row 3, column 2 is not finite"),
            "{e}"
        );
        let e = train_gate(&synthetic(10, 0), &quick(0, 0), |_| {}).unwrap_err();
        assert!(e.to_string().contains("`epochs`"), "{e}");
    }

    #[test]
    fn plain_forward_matches_candle_forward() {
        let data = synthetic(300, 3);
        let r = train_gate(&data, &quick(3, 1), |_| {}).unwrap();
        let p = &r.policy;
        let device = Device::Cpu;
        let net = Net::from_policy(p, &device).unwrap();
        let mut x = Vec::new();
        for o in data.obs.chunks_exact(OBS_DIM) {
            for j in 0..OBS_DIM {
                x.push((o[j] - p.input_mean[j]) / p.input_std[j]);
            }
        }
        let x = Tensor::from_vec(x, (data.len(), OBS_DIM), &device).unwrap();
        let y: Vec<f32> = net
            .forward(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let mut worst = 0f64;
        for (o, y) in data.obs.chunks_exact(OBS_DIM).zip(&y) {
            let candle = (p.output_mean[0] + p.output_std[0] * y) as f64;
            let plain = p.predict(&o.iter().map(|&v| v as f64).collect::<Vec<_>>())[0];
            worst = worst.max((candle - plain).abs());
        }
        assert!(worst < 1e-5, "{worst}");
    }

    #[test]
    fn save_load_round_trip() {
        let dir = scratch_dir("mlp-save");
        let data = synthetic(300, 4);
        let r = train_gate(&data, &quick(3, 2), |_| {}).unwrap();
        let path = dir.join("policy.safetensors");
        r.policy.save(&path).unwrap();
        // The same weights give the same bytes: the header's keys are sorted (the metadata map
        // would otherwise come out in a random order), and saving again changes nothing.
        let bytes = fs::read(&path).unwrap();
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        let header = std::str::from_utf8(&bytes[8..8 + n]).unwrap().trim_end();
        let value: serde_json::Value = serde_json::from_str(header).unwrap();
        assert_eq!(serde_json::to_string(&value).unwrap(), header);
        assert!(header.find("\"__metadata__\"") < header.find("\"input_mean\""));
        for _ in 0..4 {
            r.policy.save(&path).unwrap();
            assert_eq!(fs::read(&path).unwrap(), bytes);
        }
        let loaded = MlpPolicy::load(&path).unwrap();
        assert!(loaded.training().is_none());
        assert_eq!(
            MlpPolicy {
                training: None,
                ..r.policy.clone()
            },
            loaded
        );
        for o in data.obs.chunks_exact(OBS_DIM).take(50) {
            let o: Vec<f64> = o.iter().map(|&v| v as f64).collect();
            assert_eq!(
                r.policy.predict(&o)[0].to_bits(),
                loaded.predict(&o)[0].to_bits()
            );
        }
        // The JSON record beside it.
        let json: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(dir.join("policy.json")).unwrap()).unwrap();
        assert_eq!(
            json["architecture"]["layers"],
            serde_json::json!([9, 32, 32, 1])
        );
        assert_eq!(
            json["training"]["record"]["best_epoch"],
            r.record.best_epoch
        );
        assert_eq!(json["training"]["settings"]["seed"], 2);
        assert_eq!(
            json["normalisation"]["input_std"].as_array().unwrap().len(),
            9
        );
        // Saving again replaces both; no temporaries left; a .json weights path is refused.
        loaded.save(&path).unwrap();
        assert_eq!(fs::read_dir(&dir).unwrap().count(), 2);
        assert!(loaded.save(&dir.join("p.json")).is_err());
        let _ = fs::remove_dir_all(&dir);
    }

    /// Writes a safetensors file from (name, shape, values).
    fn write_st(
        path: &Path,
        tensors: &[(String, Vec<usize>, Vec<f32>)],
        dtype: safetensors::Dtype,
    ) {
        let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
            .iter()
            .map(|(n, s, v)| {
                let b: Vec<u8> = if dtype == safetensors::Dtype::F64 {
                    v.iter().flat_map(|x| (*x as f64).to_le_bytes()).collect()
                } else {
                    v.iter().flat_map(|x| x.to_le_bytes()).collect()
                };
                (n.clone(), s.clone(), b)
            })
            .collect();
        let views: Vec<_> = bytes
            .iter()
            .map(|(n, s, b)| {
                (
                    n.clone(),
                    safetensors::tensor::TensorView::new(dtype, s.clone(), b).unwrap(),
                )
            })
            .collect();
        fs::write(path, safetensors::serialize(views, None).unwrap()).unwrap();
    }

    #[test]
    fn load_rejects_wrong_files() {
        let dir = scratch_dir("mlp-load");
        let path = dir.join("bad.safetensors");
        let good = MlpPolicy::zero(1).named_tensors();
        let expect = |what: &str| {
            let e = MlpPolicy::load(&path).unwrap_err().to_string();
            assert!(e.contains("bad.safetensors") && e.contains(what), "{e}");
        };
        // Without highmpc metadata but with the right tensors: accepted (a PyTorch export).
        write_st(&path, &good, safetensors::Dtype::F32);
        assert_eq!(MlpPolicy::load(&path).unwrap(), MlpPolicy::zero(1));
        // Wrong shape.
        let mut t = good.clone();
        t[2] = ("2.weight".into(), vec![32, 16], vec![0.0; 512]);
        write_st(&path, &t, safetensors::Dtype::F32);
        expect("`2.weight`: shape is [32, 16], expected [32, 32]");
        // Transposed first layer.
        let mut t = good.clone();
        t[0].1 = vec![9, 32];
        write_st(&path, &t, safetensors::Dtype::F32);
        expect("`0.weight`: shape is [9, 32]");
        // Missing tensor.
        let mut t = good.clone();
        t.remove(7);
        write_st(&path, &t, safetensors::Dtype::F32);
        expect(
            "`input_std`: is missing (a policy holds 0.weight, 0.bias, 2.weight, 2.bias, \
                4.weight, 4.bias, input_mean, input_std, output_mean, output_std)",
        );
        // Extra tensor (another architecture).
        let mut t = good.clone();
        t.push(("6.weight".into(), vec![1, 1], vec![0.0]));
        write_st(&path, &t, safetensors::Dtype::F32);
        expect("`6.weight`: unexpected tensor");
        // Wrong dtype.
        write_st(&path, &good, safetensors::Dtype::F64);
        expect("dtype is F64, expected F32");
        // Non-finite weight, non-positive std.
        let mut t = good.clone();
        t[3].2[5] = f32::NAN;
        write_st(&path, &t, safetensors::Dtype::F32);
        expect("`2.bias`: value NaN at flat index 5 is not finite");
        let mut t = good.clone();
        t[9].2[0] = 0.0;
        write_st(&path, &t, safetensors::Dtype::F32);
        expect("`output_std`: value 0 at index 0 is not positive");
        // Not safetensors at all: says so, and what a policy file holds.
        fs::write(&path, b"not a policy").unwrap();
        expect("not a safetensors file");
        expect("`highmpc train` writes, with the f32 tensors 0.weight, 0.bias, 2.weight");
        // Garbage and truncation.
        let p = dir.join("ok.safetensors");
        MlpPolicy::zero(1).save(&p).unwrap();
        let bytes = fs::read(&p).unwrap();
        for len in (0..bytes.len()).step_by(11) {
            fs::write(&path, &bytes[..len]).unwrap();
            assert!(MlpPolicy::load(&path).is_err(), "truncated to {len}");
        }
        // Another architecture named in the metadata.
        let other = crate::learn::dataset::tests::replace_bytes(&bytes, "9-32-32-1", "9-64-64-1");
        fs::write(&path, other).unwrap();
        expect("architecture is");
        assert!(MlpPolicy::load(&dir.join("missing.safetensors")).is_err());
        let _ = fs::remove_dir_all(&dir);
    }

    /// Not a test: writes `dataset.npz` and `policy.safetensors` (+ `.json`) into the folder
    /// named by `HIGHMPC_EXPORT`, for checking them in Python:
    /// `d = np.load("dataset.npz")`, `safetensors.numpy.load_file("policy.safetensors")`.
    #[test]
    #[ignore]
    fn export_for_python() {
        let Some(dir) = std::env::var_os("HIGHMPC_EXPORT") else {
            return;
        };
        let dir = PathBuf::from(dir);
        let mut data = synthetic(20, 9);
        data.episode[5] = -7;
        let origin = data.origin.as_mut().unwrap();
        origin.quad[3 * 10 + 4] = -1.0 / 3.0;
        origin.gate[7 * 2..8 * 2].copy_from_slice(&[0.1, -0.2]);
        origin.step[6] = i64::MAX;
        data.write_npz(&dir.join("dataset.npz")).unwrap();
        let r = train_gate(&data, &quick(2, 0), |_| {}).unwrap();
        r.policy.save(&dir.join("policy.safetensors")).unwrap();
        let mut lines = Vec::new();
        for o in data.obs.chunks_exact(OBS_DIM) {
            let o: Vec<f64> = o.iter().map(|&v| v as f64).collect();
            lines.push(format!("{:.9}", r.policy.predict(&o)[0]));
        }
        fs::write(dir.join("predictions.txt"), lines.join("\n")).unwrap();
    }

    /// Not a test: prints training seconds per epoch on 40 000 samples and inference latency.
    /// `cargo test --release --lib learn::training::tests::measure_speed -- --ignored --nocapture`
    #[test]
    #[ignore]
    fn measure_speed() {
        let data = synthetic(40_000, 5);
        let batch_size = std::env::var("HIGHMPC_BATCH")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(128);
        let settings = TrainSettings {
            epochs: 5,
            batch_size,
            ..TrainSettings::default()
        };
        let mut last = Duration::ZERO;
        let mut per_epoch = Vec::new();
        let r = train_gate(&data, &settings, |e| {
            per_epoch.push((e.elapsed - last).as_secs_f64());
            last = e.elapsed;
        })
        .unwrap();
        println!(
            "s/epoch (40000 samples, batch {batch_size}): {per_epoch:?}; total {:.3} s",
            r.record.seconds
        );
        let o = [0.3, -0.2, 0.1, 0.0, 0.05, -0.1, 0.5, 0.2, -0.3];
        let reps = 1_000_000;
        let t = Instant::now();
        let mut acc = 0.0;
        for k in 0..reps {
            let mut x = o;
            x[0] += k as f64 * 1e-9;
            let mut y = [0.0];
            r.policy.predict_into(std::hint::black_box(&x), &mut y);
            acc += y[0];
        }
        println!(
            "predict: {:.3} µs per call ({acc:.1})",
            t.elapsed().as_secs_f64() / reps as f64 * 1e6
        );
    }

    /// A synthetic dataset of two gates ahead whose labels are smooth functions of the
    /// observation; with `padded`, every other row has one gate and an absurd padding label
    /// (1000) in its second slot.
    fn two_ahead(n_episodes: usize, padded: bool) -> Dataset {
        let mut d = Dataset::new(2);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for e in 0..n_episodes {
            for k in 0..40 {
                let obs: Vec<f64> = (0..18).map(|_| rng.random_range(-2.0..2.0)).collect();
                let one_gate = padded && k % 2 == 0;
                let second = if one_gate { 1000.0 } else { 2.0 + 0.4 * obs[9] };
                d.push(Sample {
                    obs: &obs,
                    t_tra: &[1.0 + 0.3 * obs[0] - 0.2 * obs[1], second],
                    gates: if one_gate { 1 } else { 2 },
                    episode: e as i64,
                    origin: None,
                });
            }
        }
        d
    }

    /// The network of `data` in 60 epochs, for a track `test`.
    fn fit(data: &Dataset) -> MlpPolicy {
        let settings = TrainSettings {
            epochs: 60,
            learning_rate: 3e-3,
            ..TrainSettings::default()
        };
        train(data, "test", &settings, false, |_| {})
            .unwrap()
            .policy
    }

    /// Padding labels (a gate that does not exist) are left out of training: rows with one
    /// gate carry an absurd second label, and the second output still fits the real ones.
    #[test]
    fn padding_labels_are_not_trained_on() {
        let d = two_ahead(30, true);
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
        // Bad gate counts are rejected, by training and by writing.
        let mut bad = d.clone();
        bad.gates[3] = 3;
        let e = train(&bad, "test", &quick(1, 0), false, |_| {}).unwrap_err();
        assert!(e.to_string().contains("`gates` value 3 at row 3"), "{e}");
        let path = std::env::temp_dir().join(format!("highmpc-pad-{}.npz", std::process::id()));
        assert!(bad.write_npz(&path).is_err() && !path.exists());
    }

    #[test]
    fn the_track_network_learns_a_smooth_map_and_round_trips() {
        let data = two_ahead(30, false);
        let p = fit(&data);
        let record = p.track_record().unwrap();
        for j in 0..2 {
            // Far better than guessing the mean.
            assert!(
                record.test_rmse[j] < 0.25 * record.test_label_std[j],
                "{record:?}"
            );
        }
        let dir = scratch_dir("track-mlp");
        let path = dir.join("p.safetensors");
        p.save(&path).unwrap();
        // The track and the record in the metadata: it reads back whole.
        assert_eq!(MlpPolicy::load(&path).unwrap(), p);
        assert!(p.save(&dir.join("p.json")).is_err());
        let npz = dir.join("d.npz");
        data.write_npz(&npz).unwrap();
        assert_eq!(Dataset::read_npz(&npz).unwrap(), data);
        fs::write(&path, b"{\"track\": 1}").unwrap();
        assert!(MlpPolicy::load(&path).is_err());
        // Same seed, same network.
        let again = fit(&data);
        assert_eq!(again.layers, p.layers);
        fs::remove_dir_all(&dir).ok();
    }

    /// A one-gate track other than `single` keeps its name and its record in the file; the
    /// single gate's commands read it.
    #[test]
    fn a_one_gate_track_policy_is_a_single_gate_policy() {
        let data = synthetic(200, 5);
        let p = train(&data, "one", &quick(3, 0), false, |_| {})
            .unwrap()
            .policy;
        let dir = scratch_dir("track-one");
        let path = dir.join("one.safetensors");
        p.save(&path).unwrap();
        assert!(!crate::learn::sidecar_path(&path).exists());
        let back = MlpPolicy::load_single_gate(&path).unwrap();
        assert_eq!(back, p);
        assert!(back.track_record().is_some() && back.training().is_none());
        assert_eq!(back.track(), "one");
        fs::remove_dir_all(&dir).ok();
    }

    /// Training on mirror images teaches the mirrored half of a symmetric map: samples with
    /// `Δy > 0` only, labels even in `Δy` (as a symmetric track's are); with the images the
    /// network predicts the unseen `Δy < 0` half, without them it extrapolates wrongly.
    #[test]
    fn mirror_images_teach_the_unseen_half_of_a_symmetric_map() {
        let label = |o: &[f64]| 1.0 + 0.3 * o[0] + 0.5 * o[1].abs();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut d = Dataset::new(1);
        for e in 0..30 {
            for _ in 0..40 {
                let mut o: Vec<f64> = (0..9).map(|_| rng.random_range(-2.0..2.0)).collect();
                o[1] = o[1].abs();
                d.push(Sample {
                    obs: &o,
                    t_tra: &[label(&o)],
                    gates: 1,
                    episode: e,
                    origin: None,
                });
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
        let train = |mirror| {
            train(&d, SINGLE_TRACK, &settings, mirror, |_| {})
                .unwrap()
                .policy
        };
        let (plain, mirrored) = (train(false), train(true));
        // The single gate's network with mirror images keeps the track's record (it counts
        // them); without, the single gate's.
        assert!(plain.training().is_some() && plain.track_record().is_none());
        let (a, b) = (
            plain.training().unwrap().record.clone(),
            mirrored.track_record().cloned().unwrap(),
        );
        assert_eq!(b.mirror_images, d.len());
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
