//! `highmpc config`: print the commented default configuration file, or check one.

use super::{read_input, CliError, CliResult};
use highmpc::config::Config;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Options of `highmpc config`.
#[derive(clap::Args)]
pub struct ConfigArgs {
    /// Validate this configuration file (`-`: standard input) and print its effective
    /// configuration (every key, defaults filled in) instead of the commented default file.
    /// A bad file is an input error (exit code 2) naming the file, the key and the line.
    #[arg(long, value_name = "FILE")]
    check: Option<PathBuf>,
}

/// Reads and validates a configuration file (`-`: standard input). Errors are input errors
/// (exit code 2) naming the file, the key's full path, and the line or the allowed range.
pub fn load_config(path: &Path) -> Result<Config, CliError> {
    let text = read_input(path)?;
    let name = if path == Path::new("-") {
        "standard input".to_string()
    } else {
        path.display().to_string()
    };
    Config::from_toml_str(&text).map_err(|e| CliError::input(format!("{name}: {e}")))
}

/// Prints the default configuration file (every key, its default and a comment), or with
/// `--check FILE` the effective configuration of `FILE`.
pub fn run(args: ConfigArgs) -> CliResult {
    let text = match &args.check {
        None => Config::default_toml(),
        Some(path) => load_config(path)?.to_toml(),
    };
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Ok(()) => Ok(()),
        // `highmpc config | head`: the reader left, nothing is wrong.
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        Err(e) => Err(CliError::internal(format!("standard output: {e}"))),
    }
}
