//! Atomic file output: a reader never sees a partial file.
//!
//! Every file is first written to a temporary sibling in the destination's folder (created by
//! the [`tempfile`] crate, so the name is unique and the file is removed if it is never
//! committed), flushed to disk, then renamed over the destination. [`write_atomic`] does this
//! for one file; [`StagedFile`] stages files so that several can be committed together (all
//! staged first, then renamed one after the other) or written by a library that wants a path
//! (an image encoder).

pub(crate) mod npz;

use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use tempfile::NamedTempFile;

/// A file staged next to its destination: renamed into place by [`StagedFile::commit`],
/// removed if dropped uncommitted.
#[derive(Debug)]
pub struct StagedFile {
    tmp: NamedTempFile,
    dest: PathBuf,
}

impl StagedFile {
    /// An empty temporary file in `dest`'s folder. Its name starts with a dot and keeps
    /// `dest`'s extension last (image encoders pick the format from it).
    pub fn new(dest: &Path) -> io::Result<Self> {
        let name = dest
            .file_name()
            .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "the path names no file"))?
            .to_string_lossy()
            .into_owned();
        let suffix = match dest.extension() {
            Some(e) => format!(".tmp.{}", e.to_string_lossy()),
            None => ".tmp".to_string(),
        };
        let tmp = tempfile::Builder::new()
            .prefix(&format!(".{name}."))
            .suffix(&suffix)
            .tempfile_in(parent_dir(dest))?;
        Ok(Self {
            tmp,
            dest: dest.to_path_buf(),
        })
    }

    /// Stages `bytes` for `dest`: written to a fresh temporary file and flushed to disk.
    pub fn stage(dest: &Path, bytes: &[u8]) -> io::Result<Self> {
        let mut staged = Self::new(dest)?;
        staged.tmp.as_file_mut().write_all(bytes)?;
        Ok(staged)
    }

    /// The temporary file's path (for writers that open a path themselves).
    pub fn path(&self) -> &Path {
        self.tmp.path()
    }

    /// The destination.
    pub fn destination(&self) -> &Path {
        &self.dest
    }

    /// Flushes the temporary file to disk and renames it over the destination.
    pub fn commit(self) -> io::Result<()> {
        // Re-open by path: a writer may have replaced the file's content through its own handle.
        fs::File::open(self.tmp.path())?.sync_all()?;
        self.tmp.persist(&self.dest).map_err(|e| e.error)?;
        // Make the rename itself durable; not every platform can open a directory.
        if let Ok(dir) = fs::File::open(parent_dir(&self.dest)) {
            let _ = dir.sync_all();
        }
        Ok(())
    }
}

/// Writes `bytes` to `path` atomically (temporary sibling flushed to disk, then renamed).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    StagedFile::stage(path, bytes)?.commit()
}

/// Commits staged files in order; stops at the first failure (the rest are removed).
pub fn commit_all(files: impl IntoIterator<Item = StagedFile>) -> io::Result<()> {
    for f in files {
        f.commit()?;
    }
    Ok(())
}

fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("highmpc-io-{tag}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn entries(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn write_atomic_replaces_and_leaves_no_temporary() {
        let dir = scratch("write");
        let p = dir.join("a.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"two");
        assert_eq!(entries(&dir), vec!["a.json".to_string()]);
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn staged_files_commit_together_or_vanish() {
        let dir = scratch("staged");
        let a = StagedFile::stage(&dir.join("a.txt"), b"a").unwrap();
        let b = StagedFile::new(&dir.join("b.png")).unwrap();
        assert!(b.path().to_string_lossy().ends_with(".png"));
        fs::write(b.path(), b"b").unwrap();
        // Nothing is visible before the commit.
        assert!(!dir.join("a.txt").exists() && !dir.join("b.png").exists());
        commit_all([a, b]).unwrap();
        assert_eq!(
            entries(&dir),
            vec!["a.txt".to_string(), "b.png".to_string()]
        );
        assert_eq!(fs::read(dir.join("b.png")).unwrap(), b"b");
        // Dropped uncommitted: removed.
        let c = StagedFile::stage(&dir.join("c.txt"), b"c").unwrap();
        drop(c);
        assert_eq!(
            entries(&dir),
            vec!["a.txt".to_string(), "b.png".to_string()]
        );
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_missing_folder_is_an_error() {
        let dir = scratch("missing");
        assert!(write_atomic(&dir.join("no/such/file"), b"x").is_err());
        assert!(StagedFile::new(Path::new("")).is_err());
        let _ = fs::remove_dir_all(&dir);
    }
}
