//! `highmpc train`: Algorithm 2's network — fit the MLP policy to a folder of datasets.

use super::{experiment_error, CliError, CliResult};
use highmpc::experiments::train::{loss_curve_stem, train_policy, TrainingRun};
use highmpc::experiments::ExperimentError;
use highmpc::learn::{sidecar_path, LearnError, TrainSettings};
use std::path::PathBuf;

/// Options of `highmpc train`.
#[derive(clap::Args)]
pub struct TrainArgs {
    /// Train a track policy (`9·m` inputs, one traversal time per gate ahead) on the `.npz`
    /// files of `collect --track` for this track (a built-in one or a TOML file); --out is the
    /// same policy file format (safetensors, `9·m` inputs).
    #[arg(long, value_name = "NAME|FILE")]
    track: Option<String>,
    /// No progress output (neither the bar nor the periodic lines).
    #[arg(long)]
    quiet: bool,
    /// With --track: train on the flown samples only. By default a track that is its own
    /// mirror image in the plane y = 0 (mg2 is: gates and goal at y = 0, symmetric body-rate
    /// bounds) adds the mirror image of every sample (Δy, roll, yaw and Δv_y negated, the same
    /// traversal times) to its episode before the split, which doubles the data for free.
    #[arg(long)]
    no_mirror: bool,
    /// Folder of datasets: every `*.npz` in it (as written by data collection) is read, in file
    /// name order, and concatenated; the shards of one `collect --shard I/K` run must all be
    /// there and are merged in episode order (as the single-machine run).
    #[arg(long, value_name = "DIR")]
    data: PathBuf,
    /// Weights to write (safetensors, PyTorch layout). The JSON record goes beside it (same stem,
    /// `.json`), the loss curve to `<stem>_loss.png` / `.svg`. Files are replaced atomically and
    /// only after training succeeds.
    #[arg(long, value_name = "FILE.safetensors")]
    out: PathBuf,
    /// Passes over the training split (1 ..= 1000000) [default: 1000, or `train.epochs`].
    #[arg(long)]
    epochs: Option<usize>,
    /// Seed of initialisation, train/validation split and shuffles.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Adam learning rate (0, 1] [default: 1e-4, or `train.learning_rate`].
    #[arg(long)]
    lr: Option<f64>,
    /// Mini-batch size (1 ..= 512) [default: 128, or `train.batch_size`].
    #[arg(long)]
    batch_size: Option<usize>,
    /// Share of samples held out for validation and for choosing the best epoch (0, 0.5]
    /// [default: 0.1, or `train.validation_fraction`].
    #[arg(long)]
    validation_fraction: Option<f64>,
}

/// The command-line option that sets a field of [`TrainSettings`] (or of the training).
fn option_of(field: &str) -> &str {
    match field {
        "epochs" => "--epochs",
        "learning_rate" => "--lr",
        "batch_size" => "--batch-size",
        "validation_fraction" => "--validation-fraction",
        "seed" => "--seed",
        "policy" => "--out",
        other => other,
    }
}

/// Reads the datasets, trains, saves the policy, its JSON record and the loss curve, and prints
/// a summary. Bad options or data: exit code 2.
pub fn run(args: TrainArgs, cfg: &highmpc::config::Config) -> CliResult {
    let d = cfg.train_settings(args.seed);
    let settings = TrainSettings {
        epochs: args.epochs.unwrap_or(d.epochs),
        learning_rate: args.lr.unwrap_or(d.learning_rate),
        batch_size: args.batch_size.unwrap_or(d.batch_size),
        validation_fraction: args.validation_fraction.unwrap_or(d.validation_fraction),
        seed: args.seed,
        ..d
    };
    let training = match super::track::chosen_track(args.track.as_deref(), cfg)? {
        // Every sample's mirror image in the plane `y = 0` joins the data when the track is its
        // own mirror image (`mg2` is) and `--no-mirror` is not set.
        Some(track) => {
            let mirror = !args.no_mirror && track.mirror_symmetric(&cfg.scenario.mpc);
            let (data, out) = (args.data.clone(), args.out.clone());
            TrainingRun::for_track(data, out, settings, &track, mirror)
        }
        None => {
            super::track::track_only("--no-mirror", args.no_mirror)?;
            TrainingRun::single_gate(args.data.clone(), args.out.clone(), settings)
        }
    };
    let progress = super::progress::Terminal::new(args.quiet);
    let outcome = train_policy(&training, &progress).map_err(|e| match e {
        ExperimentError::Learn(e) if matches!(*e, LearnError::Settings(_)) => match *e {
            LearnError::Settings(e) => {
                let message = format!("must be {}, got {}", e.expected, e.value);
                CliError::input(format!("{} {message}", option_of(&e.path)))
            }
            other => CliError::input(other.to_string()),
        },
        ExperimentError::Setting {
            field,
            value,
            expected,
        } => CliError::input(format!("{} {value}: expected {expected}", option_of(field))),
        e => experiment_error(e),
    })?;
    let policy = &outcome.result.policy;
    let mut written = vec![args.out.display().to_string()];
    // The single gate's network keeps its record in a JSON file beside the weights; any other
    // in the file's metadata.
    if policy.training().is_some() {
        written.push(sidecar_path(&args.out).display().to_string());
    }
    let stem = loss_curve_stem(&args.out);
    match &outcome.loss_curve {
        Some(Ok(())) => {
            written.push(format!("{}.png", stem.display()));
            written.push(format!("{}.svg", stem.display()));
        }
        // The policy is saved; a figure that cannot be drawn is worth a warning, not a failure.
        Some(Err(e)) => eprintln!("warning: loss curve not written: {e}"),
        None => {}
    }
    print!("{}", outcome.text(&settings, &written));
    if let Some(r) = policy.track_record() {
        println!("track {}: {}", training.track, r.summary());
    }
    Ok(())
}
