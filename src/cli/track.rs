//! `highmpc track` (print a built-in track, or check a track file), and what the commands'
//! `--track` options share: loading a track, reading a start, the options' names.

use super::{read_input, CliError, CliResult};
use highmpc::config::Config;
use highmpc::experiments::track::{mirrored_start, parse_track_start};
use highmpc::learn::SINGLE_TRACK;
use highmpc::task::mpc::{GateState, State};
use highmpc::task::track::Track;
use std::path::{Path, PathBuf};

/// The track a command flies: `--track` (a built-in track or a track file) if given, else the
/// configuration's `[track]`, else none (the single gate). `--track single` is the single gate
/// itself — the configuration's gate, flown by the paper's rules, exactly as without `--track`
/// (it also overrides a `[track]` table) — so that the name means one thing everywhere.
pub fn chosen_track(arg: Option<&str>, cfg: &Config) -> Result<Option<Track>, CliError> {
    match arg {
        Some(SINGLE_TRACK) => Ok(None),
        Some(name) => Track::resolve(name)
            .map(Some)
            .map_err(|e| CliError::input(format!("--track: {e}"))),
        None => Ok(cfg.track.clone()),
    }
}

/// Refuses `flag` (when `given`) on the single gate: it is an option of a track's.
pub fn track_only(flag: &str, given: bool) -> CliResult {
    match given {
        true => Err(CliError::input(format!(
            "{flag} is for a track: give --track NAME|FILE or a configuration with [track] \
             (`--track single` is the single gate, which has no such option)"
        ))),
        false => Ok(()),
    }
}

/// A track start from `--case FILE` (`{"quad": [10], "gates": [[s, ṡ], ...]}`), or the mirrored
/// start.
pub fn start_of(track: &Track, case: Option<&Path>) -> Result<(State, Vec<GateState>), CliError> {
    match case {
        Some(path) => parse_track_start(&read_input(path)?, track)
            .map_err(|e| CliError::input(format!("{}: {e}", path.display()))),
        None => Ok(mirrored_start(track)),
    }
}

#[derive(clap::Args)]
pub struct TrackArgs {
    /// A built-in track (`single`, `mg2`) to print as TOML, the start of a file of your own.
    #[arg(default_value = "mg2")]
    name: String,
    /// Check a track file instead (exit 0 and "ok", or the field, the value and what is
    /// allowed).
    #[arg(long, value_name = "FILE", conflicts_with = "name")]
    check: Option<PathBuf>,
}

/// `highmpc track`.
pub fn run(args: TrackArgs) -> CliResult {
    if let Some(path) = &args.check {
        let text = read_input(path)?;
        Track::from_toml_str(&text, &path.display().to_string())
            .map_err(|e| CliError::input(e.to_string()))?;
        println!("{}: ok", path.display());
        return Ok(());
    }
    let track = Track::builtin(&args.name).ok_or_else(|| {
        CliError::input(format!(
            "unknown built-in track `{}`: expected single or mg2",
            args.name
        ))
    })?;
    print!(
        "# highmpc track `{}`: `--track FILE` reads a file like this one. Gates are flown in\n\
         # order of their planes (x = pivot[0] or center[0]); kind = \"pendulum\" or \"linear\".\n\
         # plane_weight: the High-MPC bump's weight on x (the gate plane); absent: the x weight\n\
         # of the configuration's q_track (0 by default, as the paper weighs its one gate).\n{}",
        track.name,
        track.to_toml()
    );
    Ok(())
}
