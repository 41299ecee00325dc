//! Algorithm 2 of Song & Scaramuzza 2020: the deep high-level policy.
//!
//! A small multilayer perceptron maps the 9-D observation `o = s_quad − s_gate` (SPEC §4) to the
//! MPC's traversal time `t_tra` (SPEC §6). This module holds
//!
//! - [`Dataset`]: the `(o, t_tra*)` samples that data collection records, with the state they came
//!   from, stored as a numpy-readable `.npz` ([`Dataset::write_npz`], [`Dataset::read_npz`],
//!   [`Dataset::read_dir`]);
//! - [`train`]: the MLP 9 → 32 → 32 → 1 (ReLU) fitted by Adam on the mean squared error, with
//!   candle, deterministic given [`TrainSettings::seed`];
//! - [`MlpPolicy`]: the trained network with its input/output normalisation, saved as
//!   safetensors in the layout of PyTorch's
//!   `nn.Sequential(nn.Linear(9, 32), nn.ReLU(), nn.Linear(32, 32), nn.ReLU(), nn.Linear(32, 1))`
//!   plus a JSON record, and a plain-Rust forward pass for fast inference
//!   ([`MlpPolicy::predict`]).
//!
//! Every file is written atomically: to a temporary file in the destination's folder, flushed to
//! disk, then renamed over the destination, so a reader never sees a partial file.

pub mod dataset;
pub mod mlp;

pub use dataset::{Dataset, DatasetError, Sample};
pub use mlp::{
    sidecar_path, train, EpochReport, LearnError, MlpPolicy, TrainRecord, TrainResult,
    TrainSettings, TrainingInfo, HIDDEN_DIM, OBS_DIM,
};

use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// A file staged next to its destination, renamed into place by [`StagedFile::commit`] and
/// removed if dropped uncommitted.
pub(crate) struct StagedFile {
    tmp: PathBuf,
    dest: PathBuf,
    committed: bool,
}

impl StagedFile {
    /// Writes `bytes` to a fresh temporary file in `dest`'s folder and flushes it to disk.
    pub(crate) fn stage(dest: &Path, bytes: &[u8]) -> io::Result<Self> {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let name = dest
            .file_name()
            .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "the path names no file"))?;
        let tmp = parent_dir(dest).join(format!(
            ".{}.tmp-{}-{}",
            name.to_string_lossy(),
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::Relaxed)
        ));
        let staged = StagedFile {
            tmp,
            dest: dest.to_path_buf(),
            committed: false,
        };
        let mut file = fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&staged.tmp)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        Ok(staged)
    }

    /// Renames the temporary file over the destination.
    pub(crate) fn commit(mut self) -> io::Result<()> {
        fs::rename(&self.tmp, &self.dest)?;
        self.committed = true;
        // Make the rename itself durable; not every platform can open a directory.
        if let Ok(dir) = fs::File::open(parent_dir(&self.dest)) {
            let _ = dir.sync_all();
        }
        Ok(())
    }
}

impl Drop for StagedFile {
    fn drop(&mut self) {
        if !self.committed {
            let _ = fs::remove_file(&self.tmp);
        }
    }
}

/// Writes `bytes` to `path` atomically (temporary file in the same folder, then rename).
pub fn write_atomically(path: &Path, bytes: &[u8]) -> io::Result<()> {
    StagedFile::stage(path, bytes)?.commit()
}

fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

#[cfg(test)]
/// A fresh, empty folder under the system's temporary directory for one test.
pub(crate) fn scratch_dir(tag: &str) -> PathBuf {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let dir = std::env::temp_dir().join(format!(
        "highmpc-learn-{tag}-{}-{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_and_leaves_no_temporary() {
        let dir = scratch_dir("atomic");
        let path = dir.join("a.bin");
        write_atomically(&path, b"first").unwrap();
        write_atomically(&path, b"second").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"second");
        let names: Vec<_> = fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
        // A staged file dropped without commit disappears and leaves the destination alone.
        drop(StagedFile::stage(&path, b"third").unwrap());
        assert_eq!(fs::read(&path).unwrap(), b"second");
        assert_eq!(fs::read_dir(&dir).unwrap().count(), 1);
        // A missing folder is an error, not a panic.
        assert!(write_atomically(&dir.join("missing/a.bin"), b"x").is_err());
        let _ = fs::remove_dir_all(&dir);
    }
}
