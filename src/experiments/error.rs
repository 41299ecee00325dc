//! The experiments' one error type.

use crate::learn::{DatasetError, LearnError};
use crate::plot::PlotError;
use crate::policy::SearchError;
use crate::solver::SolveError;
use crate::task::MpcError;
use std::path::PathBuf;

/// Why an experiment failed. [`ExperimentError::is_input`] tells a caller's bad input (a
/// setting, a file, a folder) from a failure of the computation itself.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// A setting outside its allowed range, named as the library's field.
    #[error("{field} = {value}: expected {expected}")]
    Setting {
        /// The setting's field name (e.g. `samples`, `shard`).
        field: &'static str,
        /// The rejected value, formatted.
        value: String,
        /// What is allowed.
        expected: String,
    },
    /// The `high-mlp` controller was asked for without a trained policy.
    #[error("controller {controller} needs a trained policy (a .safetensors from training)")]
    PolicyRequired {
        /// The controller's name.
        controller: String,
    },
    /// An output folder cannot be created.
    #[error("{}: cannot create: {source}", path.display())]
    CreateDir {
        /// The folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A result file cannot be written.
    #[error("{}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A dataset cannot be read (missing, unreadable or malformed input).
    #[error(transparent)]
    Data(#[from] DatasetError),
    /// A dataset cannot be written.
    #[error(transparent)]
    WriteData(DatasetError),
    /// A trained policy cannot be loaded.
    #[error(transparent)]
    LoadPolicy(Box<LearnError>),
    /// A trained policy cannot be saved.
    #[error(transparent)]
    SavePolicy(Box<LearnError>),
    /// Training failed. (Learning errors are boxed: they are the largest, and an error's size
    /// is paid by every `Result` that can carry it.)
    #[error(transparent)]
    Learn(Box<LearnError>),
    /// The gradient search rejected its settings or every start failed.
    #[error("gradient search: {0}")]
    Gradient(#[from] crate::policy::GradientError),
    /// Algorithm 1 rejected its settings or failed.
    #[error(transparent)]
    Search(#[from] SearchError),
    /// The MPC could not be built.
    #[error(transparent)]
    Mpc(#[from] MpcError),
    /// A solver could not be built or a solve failed.
    #[error(transparent)]
    Solve(#[from] SolveError),
    /// Sensitivities were asked of a parameter the problem does not have, or of a solve that
    /// did not converge.
    #[error("sensitivity: {0}")]
    Sensitivity(#[from] crate::task::MpcSensitivityError),
    /// A figure could not be drawn or written.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// A collection would resume from chunks made with other settings.
    #[error("{}: its chunks were collected with `{key}` = {was}, not {now}: collect into a new folder, or resume with the settings they were made with", manifest.display())]
    Resume {
        /// The folder's manifest, which records the chunks' settings.
        manifest: PathBuf,
        /// The first setting that differs (a path into the manifest's `data_settings`).
        key: String,
        /// Its value there.
        was: String,
        /// Its value now.
        now: String,
    },
    /// A track file or name is bad.
    #[error(transparent)]
    Track(#[from] crate::task::track::TrackError),
    /// A worker pool could not be started.
    #[error("thread pool: {0}")]
    ThreadPool(#[from] rayon::ThreadPoolBuildError),
    /// A result could not be serialised.
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
}

impl From<LearnError> for ExperimentError {
    fn from(e: LearnError) -> Self {
        Self::Learn(Box::new(e))
    }
}

impl ExperimentError {
    /// A setting error.
    pub fn setting(
        field: &'static str,
        value: impl std::fmt::Display,
        expected: impl Into<String>,
    ) -> Self {
        Self::Setting {
            field,
            value: value.to_string(),
            expected: expected.into(),
        }
    }

    /// Whether the caller's input is at fault (settings, input files, output folders,
    /// datasets read, policies loaded, Algorithm 1's settings, an invalid problem or solver
    /// setting, bad training data or a diverging training) rather than the computation.
    pub fn is_input(&self) -> bool {
        match self {
            Self::Setting { .. }
            | Self::PolicyRequired { .. }
            | Self::CreateDir { .. }
            | Self::Resume { .. }
            | Self::Search(_)
            | Self::Data(_)
            | Self::Track(_)
            | Self::LoadPolicy(_) => true,
            Self::Solve(e) => !matches!(e, SolveError::NotPrepared),
            Self::Gradient(e) => matches!(e, crate::policy::GradientError::Settings(_)),
            Self::Sensitivity(e) => {
                matches!(e, crate::task::MpcSensitivityError::NotAParameter(_))
            }
            Self::Learn(e) => matches!(
                **e,
                LearnError::Settings(_) | LearnError::Data(_) | LearnError::Diverged { .. }
            ),
            Self::Write { .. }
            | Self::WriteData(_)
            | Self::SavePolicy(_)
            | Self::Mpc(_)
            | Self::Plot(_)
            | Self::ThreadPool(_)
            | Self::Json(_) => false,
        }
    }
}

/// Attaches a path to an I/O error of writing a result file.
pub(crate) fn write_err(
    path: &std::path::Path,
) -> impl FnOnce(std::io::Error) -> ExperimentError + '_ {
    move |source| ExperimentError::Write {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes a run's files into `out` together: each staged beside its destination first, then
/// all renamed into place, so that a failure to write any of them leaves the previous run's
/// files as they were.
pub(crate) fn write_together(
    out: &std::path::Path,
    files: &[(&str, &[u8])],
) -> Result<(), ExperimentError> {
    let staged = files
        .iter()
        .map(|(name, bytes)| {
            let path = out.join(name);
            crate::io::StagedFile::stage(&path, bytes).map_err(write_err(&path))
        })
        .collect::<Result<Vec<_>, _>>()?;
    crate::io::commit_all(staged).map_err(write_err(out))
}

/// Creates an output folder (and its parents).
pub(crate) fn create_dir(path: &std::path::Path) -> Result<(), ExperimentError> {
    std::fs::create_dir_all(path).map_err(|source| ExperimentError::CreateDir {
        path: path.to_path_buf(),
        source,
    })
}
