//! The `(observation, t_tra*)` samples of Algorithm 2, stored as numpy `.npz` files.
//!
//! # File format
//! A `.npz` is a zip archive of `.npy` files; [`Dataset::write_npz`] writes these entries,
//! stored uncompressed (what `np.savez` does), so `np.load(path)` reads them as-is:
//!
//! | entry | dtype | shape | meaning |
//! |---|---|---|---|
//! | `obs.npy` | float32 (`<f4`) | `\[n, 9\]` | observation `o = s_quad − s_gate` (docs/problem.md §4) |
//! | `t_tra.npy` | float32 | `\[n\]` | label: traversal time `t_tra*` (s) |
//! | `episode.npy` | int64 (`<i8`) | `\[n\]` | episode number |
//! | `step.npy` | int64 | `\[n\]` | simulation step inside the episode |
//! | `quad.npy` | float64 (`<f8`) | `\[n, 10\]` | quadrotor state `\[p, q, v\]` the sample came from |
//! | `gate.npy` | float64 | `\[n, 2\]` | gate state `\[θ, θ̇\]` |
//!
//! [`Dataset::read_npz`] accepts exactly these dtypes (either byte order, C or Fortran order),
//! requires one common `n` and finite values, ignores any further entries, and refuses compressed
//! entries (`np.savez_compressed`): this build has no decompressor. The archive is read with
//! `zip`, each member with `npyz`. A damaged or hostile file (an absurd shape, a deeply nested
//! or huge header, a truncated body) returns an error instead of panicking, hanging or allocating
//! without bound: a short check runs before npyz sees a header, and nothing is allocated beyond
//! what the archive on disk actually holds. Errors name the file, the member, what was found and
//! what was expected.

use crate::io::npz::{NpzError, NpzReader, NpzWriter};
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

/// The arrays of a dataset file, in the order they are written.
pub const ARRAY_NAMES: [&str; 6] = ["obs", "t_tra", "episode", "step", "quad", "gate"];

/// A failure to read, validate or write a dataset; every message names the file and, where it
/// applies, the array and what is wrong with it.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The file or folder could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The operating system's error.
        source: io::Error,
    },
    /// The file is not a readable zip archive (truncated, corrupted, or not a `.npz`).
    #[error(
        "{}: not an .npz archive (numpy's savez format: a zip of the .npy arrays obs, t_tra, \
         episode, step, quad, gate), or a damaged one: {message}",
        path.display()
    )]
    Archive {
        /// The file.
        path: PathBuf,
        /// What the zip reader reported.
        message: String,
    },
    /// A required array is not in the archive.
    #[error(
        "{}: member `{array}` ({array}.npy) is missing; a dataset holds obs, t_tra, episode, \
         step, quad and gate, as written by np.savez(path, obs=..., t_tra=..., ...)",
        path.display()
    )]
    MissingArray {
        /// The file.
        path: PathBuf,
        /// The array's name.
        array: &'static str,
    },
    /// An array is present but wrong: damaged, wrong dtype or shape, inconsistent length, or
    /// non-finite values.
    #[error("{}: member `{array}`: {message}", path.display())]
    Array {
        /// The file (for a write: the destination).
        path: PathBuf,
        /// The array's name.
        array: &'static str,
        /// What is wrong.
        message: String,
    },
    /// [`Dataset::read_dir`] found no `.npz` file in the folder.
    #[error(
        "{}: no .npz files in this folder (expected the dataset files written by `highmpc collect`)",
        dir.display()
    )]
    EmptyDir {
        /// The folder.
        dir: PathBuf,
    },
}

impl DatasetError {
    /// An `.npz` codec error of the file `path`.
    pub(crate) fn of_npz(path: &Path, e: NpzError) -> Self {
        let path = path.to_path_buf();
        match e {
            NpzError::Io(source) => DatasetError::Io { path, source },
            NpzError::Archive(message) => DatasetError::Archive { path, message },
            NpzError::Missing(array) => DatasetError::MissingArray { path, array },
            NpzError::Array(array, message) => DatasetError::Array {
                path,
                array,
                message,
            },
        }
    }
}

/// One recorded sample: the network's input and label plus the state it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Observation `o = s_quad − s_gate` (docs/problem.md §4), the network's input.
    pub obs: [f32; 9],
    /// The label: traversal time `t_tra*` (s) found by Algorithm 1.
    pub t_tra: f32,
    /// Episode number.
    pub episode: i64,
    /// Simulation step inside the episode.
    pub step: i64,
    /// Quadrotor state `\[px py pz qw qx qy qz vx vy vz\]`.
    pub quad: [f64; 10],
    /// Gate state `\[θ, θ̇\]`.
    pub gate: [f64; 2],
}

/// Samples in columns, one vector per array of the file format (see the [module](self) docs).
///
/// The fields are public for direct access; keep them the same length ([`Dataset::push`] and
/// [`Dataset::extend`] do). [`Dataset::write_npz`] checks lengths and finiteness before writing.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Dataset {
    /// Observations (network inputs).
    pub obs: Vec<[f32; 9]>,
    /// Labels `t_tra*` (s).
    pub t_tra: Vec<f32>,
    /// Episode numbers.
    pub episode: Vec<i64>,
    /// Step numbers inside the episode.
    pub step: Vec<i64>,
    /// Quadrotor states.
    pub quad: Vec<[f64; 10]>,
    /// Gate states `\[θ, θ̇\]`.
    pub gate: Vec<[f64; 2]>,
}

impl Dataset {
    /// An empty dataset.
    pub fn new() -> Self {
        Self::default()
    }

    /// An empty dataset with room for `n` samples.
    pub fn with_capacity(n: usize) -> Self {
        Self {
            obs: Vec::with_capacity(n),
            t_tra: Vec::with_capacity(n),
            episode: Vec::with_capacity(n),
            step: Vec::with_capacity(n),
            quad: Vec::with_capacity(n),
            gate: Vec::with_capacity(n),
        }
    }

    /// Number of samples (the length of `obs`).
    pub fn len(&self) -> usize {
        self.obs.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.obs.is_empty()
    }

    /// Appends one sample.
    pub fn push(&mut self, s: Sample) {
        self.obs.push(s.obs);
        self.t_tra.push(s.t_tra);
        self.episode.push(s.episode);
        self.step.push(s.step);
        self.quad.push(s.quad);
        self.gate.push(s.gate);
    }

    /// Appends all samples of `other`.
    pub fn extend(&mut self, other: &Dataset) {
        self.obs.extend_from_slice(&other.obs);
        self.t_tra.extend_from_slice(&other.t_tra);
        self.episode.extend_from_slice(&other.episode);
        self.step.extend_from_slice(&other.step);
        self.quad.extend_from_slice(&other.quad);
        self.gate.extend_from_slice(&other.gate);
    }

    /// Sample `i`, if every column has it.
    pub fn get(&self, i: usize) -> Option<Sample> {
        Some(Sample {
            obs: *self.obs.get(i)?,
            t_tra: *self.t_tra.get(i)?,
            episode: *self.episode.get(i)?,
            step: *self.step.get(i)?,
            quad: *self.quad.get(i)?,
            gate: *self.gate.get(i)?,
        })
    }

    /// Checks that every column has `len()` rows and that all floating-point values are
    /// finite; the error is `(array, message)`.
    fn check(&self) -> Result<(), (&'static str, String)> {
        let n = self.obs.len();
        let lens = [
            ("t_tra", self.t_tra.len()),
            ("episode", self.episode.len()),
            ("step", self.step.len()),
            ("quad", self.quad.len()),
            ("gate", self.gate.len()),
        ];
        for (name, len) in lens {
            if len != n {
                return Err((name, format!("has {len} rows but `obs` has {n}")));
            }
        }
        first_non_finite("obs", self.obs.iter().flatten().map(|&v| v as f64), 9)?;
        first_non_finite("t_tra", self.t_tra.iter().map(|&v| v as f64), 1)?;
        first_non_finite("quad", self.quad.iter().flatten().copied(), 10)?;
        first_non_finite("gate", self.gate.iter().flatten().copied(), 2)?;
        Ok(())
    }

    /// Writes the dataset to `path` as an uncompressed `.npz` that `np.load` reads as-is (see the
    /// [module](self) docs), atomically: a temporary file in the same folder, then a rename, so
    /// `path` is never a partial file. Fails without writing if the columns' lengths differ or a
    /// value is not finite.
    pub fn write_npz(&self, path: &Path) -> Result<(), DatasetError> {
        self.check()
            .map_err(|(array, message)| DatasetError::Array {
                path: path.to_path_buf(),
                array,
                message,
            })?;
        let bytes = self.npz_bytes().map_err(|source| DatasetError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        crate::io::write_atomic(path, &bytes).map_err(|source| DatasetError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// The bytes of the `.npz` file. Deterministic: entries carry the zip format's default
    /// timestamp, so equal datasets give identical files.
    fn npz_bytes(&self) -> io::Result<Vec<u8>> {
        let n = self.len() as u64;
        let mut npz = NpzWriter::new();
        npz.array("obs", &[n, 9], self.obs.iter().flatten().copied())?;
        npz.array("t_tra", &[n], self.t_tra.iter().copied())?;
        npz.array("episode", &[n], self.episode.iter().copied())?;
        npz.array("step", &[n], self.step.iter().copied())?;
        npz.array("quad", &[n, 10], self.quad.iter().flatten().copied())?;
        npz.array("gate", &[n, 2], self.gate.iter().flatten().copied())?;
        npz.finish()
    }

    /// Reads and validates a `.npz` written by [`Dataset::write_npz`] or by
    /// `np.savez(path, obs=..., t_tra=..., episode=..., step=..., quad=..., gate=...)` with the
    /// dtypes of the [module](self) docs. Never panics on a damaged file.
    pub fn read_npz(path: &Path) -> Result<Self, DatasetError> {
        let at = |e| DatasetError::of_npz(path, e);
        let mut npz = NpzReader::open(path).map_err(at)?;
        let obs = npz.array::<f32>("obs", "f4", Some(9), None).map_err(at)?;
        let rows = Some(obs.len() / 9);
        let data = Dataset {
            obs: in_rows(&obs),
            t_tra: npz.array("t_tra", "f4", None, rows).map_err(at)?,
            episode: npz.array("episode", "i8", None, rows).map_err(at)?,
            step: npz.array("step", "i8", None, rows).map_err(at)?,
            quad: in_rows(&npz.array("quad", "f8", Some(10), rows).map_err(at)?),
            gate: in_rows(&npz.array("gate", "f8", Some(2), rows).map_err(at)?),
        };
        data.check()
            .map_err(|(array, message)| DatasetError::Array {
                path: path.to_path_buf(),
                array,
                message,
            })?;
        Ok(data)
    }

    /// Reads every `*.npz` file directly inside `dir` (sorted by file name, so the result does
    /// not depend on the folder's listing order) and concatenates them. Errors name the bad file;
    /// a folder without `.npz` files is an error.
    pub fn read_dir(dir: &Path) -> Result<Self, DatasetError> {
        let io_err = |source| DatasetError::Io {
            path: dir.to_path_buf(),
            source,
        };
        let mut files = Vec::new();
        for entry in fs::read_dir(dir).map_err(io_err)? {
            let path = entry.map_err(io_err)?.path();
            let is_npz = path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("npz"));
            if is_npz && path.is_file() {
                files.push(path);
            }
        }
        if files.is_empty() {
            return Err(DatasetError::EmptyDir {
                dir: dir.to_path_buf(),
            });
        }
        files.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
        let mut all = Dataset::new();
        for file in &files {
            all.extend(&Dataset::read_npz(file)?);
        }
        Ok(all)
    }
}

/// Returns `(array, message)` for the first non-finite value of a row-major column.
fn first_non_finite(
    array: &'static str,
    values: impl Iterator<Item = f64>,
    cols: usize,
) -> Result<(), (&'static str, String)> {
    for (k, v) in values.enumerate() {
        if !v.is_finite() {
            let at = if cols == 1 {
                format!("row {}", k)
            } else {
                format!("row {}, column {}", k / cols, k % cols)
            };
            return Err((array, format!("value {v} at {at} is not finite")));
        }
    }
    Ok(())
}

/// `C`-element rows of a flat, row-major vector whose length is a multiple of `C`.
fn in_rows<T: Copy, const C: usize>(flat: &[T]) -> Vec<[T; C]> {
    flat.chunks_exact(C)
        .map(|row| std::array::from_fn(|j| row[j]))
        .collect()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::io::npz::{decode_npy, write_npy, MAX_HEADER_LEN};
    use crate::learn::scratch_dir;
    use std::io::Cursor;
    use zip::write::SimpleFileOptions;
    use zip::CompressionMethod;

    fn sample_data(n: usize, episode0: i64) -> Dataset {
        let mut d = Dataset::new();
        for i in 0..n {
            let x = i as f64;
            d.push(Sample {
                obs: std::array::from_fn(|j| (0.1 * x + j as f64).sin() as f32),
                t_tra: (1.0 + 0.01 * x) as f32,
                episode: episode0 + (i / 7) as i64,
                step: (i % 7) as i64,
                quad: std::array::from_fn(|j| x * 1e-3 - j as f64 + 1.0 / 3.0),
                gate: [(0.3 * x).cos(), -0.5 * x],
            });
        }
        d
    }

    /// An npz built entry by entry, for hostile-file tests: (name, npy bytes).
    fn npz_with(entries: &[(&str, Vec<u8>)]) -> Vec<u8> {
        let options = SimpleFileOptions::default().compression_method(CompressionMethod::Stored);
        let mut zip = zip::ZipWriter::new(Cursor::new(Vec::new()));
        for (name, bytes) in entries {
            zip.start_file(format!("{name}.npy"), options).unwrap();
            io::Write::write_all(&mut zip, bytes).unwrap();
        }
        zip.finish().unwrap().into_inner()
    }

    fn npy<T: npyz::AutoSerialize>(shape: &[u64], values: Vec<T>) -> Vec<u8> {
        let mut out = Vec::new();
        write_npy(&mut out, shape, values.into_iter()).unwrap();
        out
    }

    /// The six valid entries of `d`, as (name, npy bytes).
    fn entries(d: &Dataset) -> Vec<(&'static str, Vec<u8>)> {
        let n = d.len() as u64;
        vec![
            (
                "obs",
                npy(&[n, 9], d.obs.iter().flatten().copied().collect()),
            ),
            ("t_tra", npy(&[n], d.t_tra.clone())),
            ("episode", npy(&[n], d.episode.clone())),
            ("step", npy(&[n], d.step.clone())),
            (
                "quad",
                npy(&[n, 10], d.quad.iter().flatten().copied().collect()),
            ),
            (
                "gate",
                npy(&[n, 2], d.gate.iter().flatten().copied().collect()),
            ),
        ]
    }

    /// A `.npy` header (version 1, padded to 64 bytes) for hand-made test files.
    fn npy_header(descr: &str, fortran: bool, shape: &str) -> Vec<u8> {
        let mut text = format!(
            "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape}, }}",
            if fortran { "True" } else { "False" }
        );
        while (10 + text.len() + 1) % 64 != 0 {
            text.push(' ');
        }
        text.push('\n');
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend((text.len() as u16).to_le_bytes());
        b.extend(text.bytes());
        b
    }

    /// `bytes` with the first occurrence of `from` replaced by `to`.
    pub(crate) fn replace_bytes(bytes: &[u8], from: &str, to: &str) -> Vec<u8> {
        let from = from.as_bytes();
        let k = bytes
            .windows(from.len())
            .position(|w| w == from)
            .expect("pattern present");
        [&bytes[..k], to.as_bytes(), &bytes[k + from.len()..]].concat()
    }

    #[test]
    fn round_trip_is_exact_and_deterministic() {
        let dir = scratch_dir("ds-roundtrip");
        let d = sample_data(50, 3);
        let path = dir.join("a.npz");
        d.write_npz(&path).unwrap();
        let back = Dataset::read_npz(&path).unwrap();
        assert_eq!(back, d);
        // Same data, same bytes.
        let first = fs::read(&path).unwrap();
        d.write_npz(&path).unwrap();
        assert_eq!(fs::read(&path).unwrap(), first);
        // An empty dataset is a valid file too.
        Dataset::new().write_npz(&dir.join("empty.npz")).unwrap();
        assert!(Dataset::read_npz(&dir.join("empty.npz"))
            .unwrap()
            .is_empty());
        // Only the written files: no temporaries left behind.
        assert_eq!(fs::read_dir(&dir).unwrap().count(), 2);
        let _ = fs::remove_dir_all(&dir);
    }

    /// Files written by numpy 2.4 (`np.savez`, `np.savez_compressed`), kept in `testdata/`.
    fn fixture(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("src/learn/testdata")
            .join(name)
    }

    #[test]
    fn reads_files_written_by_numpy() {
        // np.savez(obs=float32 (3, 9), t_tra=[0.5, 1.25, 4], episode=[0, 0, 1], step=[0, 1, 0],
        //          quad=arange(30).reshape(3, 10) / 7, gate=..., extra=array(["ignored"]))
        let d = Dataset::read_npz(&fixture("numpy_small.npz")).unwrap();
        assert_eq!(d.len(), 3);
        assert_eq!(d.t_tra, vec![0.5, 1.25, 4.0]);
        assert_eq!(d.episode, vec![0, 0, 1]);
        assert_eq!(d.step, vec![0, 1, 0]);
        assert_eq!(d.obs[0][0], 0.1257302165031433f64 as f32);
        assert_eq!(d.obs[2][8], -0.7434992790222168f64 as f32);
        for i in 0..3 {
            for j in 0..10 {
                assert_eq!(d.quad[i][j], (i * 10 + j) as f64 / 7.0);
            }
        }
        assert_eq!(d.gate, vec![[0.1, -0.2], [1.5, 0.0], [-2.5, 0.3]]);
        // np.savez_compressed: a clear refusal.
        let e = Dataset::read_npz(&fixture("numpy_compressed.npz")).unwrap_err();
        assert!(e.to_string().contains("np.savez_compressed"), "{e}");
        // obs left as numpy's default float64.
        let e = Dataset::read_npz(&fixture("numpy_f64obs.npz")).unwrap_err();
        let e = e.to_string();
        assert!(
            e.contains("numpy_f64obs.npz: member `obs`: dtype is '<f8', expected float32"),
            "{e}"
        );
    }

    #[test]
    fn push_extend_get() {
        let a = sample_data(5, 0);
        let b = sample_data(3, 10);
        let mut c = a.clone();
        c.extend(&b);
        assert_eq!(c.len(), 8);
        assert_eq!(c.get(5), b.get(0));
        assert_eq!(c.get(8), None);
        assert!(!c.is_empty() && Dataset::with_capacity(4).is_empty());
    }

    #[test]
    fn read_dir_sorts_and_concatenates() {
        let dir = scratch_dir("ds-dir");
        assert!(matches!(
            Dataset::read_dir(&dir),
            Err(DatasetError::EmptyDir { .. })
        ));
        let (a, b) = (sample_data(4, 0), sample_data(6, 100));
        b.write_npz(&dir.join("run_b.npz")).unwrap();
        a.write_npz(&dir.join("run_a.NPZ")).unwrap();
        fs::write(dir.join("notes.txt"), "not data").unwrap();
        let all = Dataset::read_dir(&dir).unwrap();
        let mut expected = a.clone();
        expected.extend(&b);
        assert_eq!(all, expected);
        // A bad file is named.
        fs::write(dir.join("run_c.npz"), b"garbage").unwrap();
        let err = Dataset::read_dir(&dir).unwrap_err().to_string();
        assert!(err.contains("run_c.npz"), "{err}");
        assert!(Dataset::read_dir(&dir.join("missing")).is_err());
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn truncated_or_corrupted_files_are_errors_not_panics() {
        let dir = scratch_dir("ds-corrupt");
        let path = dir.join("d.npz");
        sample_data(40, 0).write_npz(&path).unwrap();
        let good = fs::read(&path).unwrap();
        let bad = dir.join("bad.npz");
        // Every truncation.
        for len in (0..good.len()).step_by(7) {
            fs::write(&bad, &good[..len]).unwrap();
            assert!(Dataset::read_npz(&bad).is_err(), "truncated to {len} bytes");
        }
        // Flipped bytes everywhere: must never panic; inside data or headers it must fail
        // (the zip CRC covers every entry's bytes).
        let mut failures = 0;
        for pos in (0..good.len()).step_by(3) {
            let mut b = good.clone();
            b[pos] ^= 0x5a;
            fs::write(&bad, &b).unwrap();
            if Dataset::read_npz(&bad).is_err() {
                failures += 1;
            }
        }
        assert!(failures > good.len() / 3 / 2, "{failures}");
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn wrong_dtype_shape_or_length_names_the_array() {
        let dir = scratch_dir("ds-dtype");
        let path = dir.join("x.npz");
        let d = sample_data(10, 0);
        let check = |entries: Vec<(&str, Vec<u8>)>, array: &str, what: &str| {
            fs::write(&path, npz_with(&entries)).unwrap();
            let err = Dataset::read_npz(&path).unwrap_err().to_string();
            assert!(err.contains("x.npz"), "{err}");
            assert!(err.contains(&format!("`{array}`")), "{err}");
            assert!(err.contains(what), "{err}");
        };
        // obs as float64.
        let mut e = entries(&d);
        e[0].1 = npy(
            &[10, 9],
            d.obs.iter().flatten().map(|&v| v as f64).collect(),
        );
        check(e, "obs", "'<f8', expected float32");
        // episode as int32.
        let mut e = entries(&d);
        e[2].1 = npy(&[10], d.episode.iter().map(|&v| v as i32).collect());
        check(e, "episode", "expected int64");
        // quad with 9 columns.
        let mut e = entries(&d);
        e[4].1 = npy(&[10, 9], vec![0.0f64; 90]);
        check(e, "quad", "shape is [10, 9], expected [n, 10]");
        // t_tra as a column vector.
        let mut e = entries(&d);
        e[1].1 = npy(&[10, 1], d.t_tra.clone());
        check(e, "t_tra", "expected [n]");
        // gate with fewer rows.
        let mut e = entries(&d);
        e[5].1 = npy(&[9, 2], vec![0.0f64; 18]);
        check(e, "gate", "has 9 rows but `obs` has 10");
        // A missing array.
        let mut e = entries(&d);
        e.remove(3);
        check(e, "step", "missing");
        // A non-finite label.
        let mut e = entries(&d);
        let mut t = d.t_tra.clone();
        t[4] = f32::NAN;
        e[1].1 = npy(&[10], t);
        check(e, "t_tra", "row 4 is not finite");
        // A header claiming more data than there is.
        let mut e = entries(&d);
        e[3].1 = replace_bytes(&e[3].1, "(10, )", "(99, )");
        check(e, "step", "truncated");
        // An absurd shape: no overflow, no allocation.
        let mut e = entries(&d);
        e[0].1 = npy_header("<f4", false, "(9999999999999999999, 9)");
        e[0].1.extend([0u8; 360]);
        check(e, "obs", "needs too many bytes");
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn messages_name_file_member_found_and_expected() {
        let dir = scratch_dir("ds-messages");
        let path = dir.join("chunk3.npz");
        let read_err = |bytes: &[u8]| {
            fs::write(&path, bytes).unwrap();
            Dataset::read_npz(&path).unwrap_err().to_string()
        };
        let p = path.display();
        // Not a zip at all (say, a .npy or a text file).
        let e = read_err(b"\x93NUMPY\x01\x00 not an archive");
        assert!(
            e.starts_with(&format!("{p}: not an .npz archive (numpy's savez format: a zip of the .npy arrays obs, t_tra, episode, step, quad, gate)")),
            "{e}"
        );
        let d = sample_data(12, 0);
        // Wrong shape, with the dtype expected.
        let mut e = entries(&d);
        e[0].1 = npy(&[12, 8], vec![0f32; 96]);
        let e = read_err(&npz_with(&e));
        assert!(
            e.starts_with(&format!(
                "{p}: member `obs`: shape is [12, 8], expected [n, 9] (float32)"
            )),
            "{e}"
        );
        // Wrong dtype, with the numpy fix.
        let mut e = entries(&d);
        e[5].1 = npy(&[12, 2], vec![0f32; 24]);
        let e = read_err(&npz_with(&e));
        assert_eq!(
            e,
            format!(
                "{p}: member `gate`: dtype is '<f4', expected float64 ('<f8') with shape [n, 2] \
                 (in numpy: `.astype(np.float64)`)"
            )
        );
        // A missing member: what a dataset holds.
        let mut e = entries(&d);
        e.remove(1);
        let e = read_err(&npz_with(&e));
        assert!(
            e.starts_with(&format!("{p}: member `t_tra` (t_tra.npy) is missing; a dataset holds obs, t_tra, episode, step, quad and gate")),
            "{e}"
        );
        // A member that is not a .npy.
        let mut e = entries(&d);
        e[2].1 = b"episode numbers".to_vec();
        let e = read_err(&npz_with(&e));
        assert!(
            e.starts_with(&format!(
                "{p}: member `episode`: not a .npy array (numpy's format)"
            )),
            "{e}"
        );
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn write_refuses_inconsistent_or_non_finite_data() {
        let dir = scratch_dir("ds-write");
        let path = dir.join("w.npz");
        let mut d = sample_data(5, 0);
        d.step.pop();
        let err = d.write_npz(&path).unwrap_err().to_string();
        assert!(err.contains("`step`") && err.contains("4 rows"), "{err}");
        let mut d = sample_data(5, 0);
        d.quad[2][7] = f64::INFINITY;
        let err = d.write_npz(&path).unwrap_err().to_string();
        assert!(
            err.contains("`quad`") && err.contains("row 2, column 7"),
            "{err}"
        );
        assert!(!path.exists());
        let _ = fs::remove_dir_all(&dir);
    }

    /// A `.npy` file: version-1 header `text` (unpadded), then `data`.
    fn raw_npy(text: &str, data: &[u8]) -> Vec<u8> {
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend((text.len() as u16).to_le_bytes());
        b.extend(text.bytes());
        b.extend(data);
        b
    }

    #[test]
    fn npy_headers_are_checked_before_npyz_reads_them() {
        // A plain header, Fortran order, big-endian: read back in C order.
        let data: Vec<u8> = (0..6i64).flat_map(|v| v.to_be_bytes()).collect();
        let h = raw_npy(
            "{'descr': '>i8', 'fortran_order': True, 'shape': (3, 2), }",
            &data,
        );
        assert_eq!(
            decode_npy::<i64>(&h, "i8", Some(2)).unwrap(),
            (3, vec![0, 3, 1, 4, 2, 5])
        );
        for bad in [
            &b"\x93NUMPY\x01\x00\x10\x00{'descr': [('a'"[..],
            b"\x93NUMPY\x09\x00\x00\x00",
            b"NUMPY",
            b"\x93NUMPY\x01\x00\x05\x00((((((",
        ] {
            assert!(decode_npy::<f32>(bad, "f4", None).is_err());
        }
        let plain = |shape: &str, pad: usize| {
            let text = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}");
            raw_npy(&format!("{text}{}", " ".repeat(pad)), &[])
        };
        let fails = |npy: Vec<u8>, what: &str| {
            let e = decode_npy::<f32>(&npy, "f4", None).unwrap_err();
            assert!(e.contains(what), "{e}");
        };
        // Deep nesting (npyz's parser would take ~2^depth steps): refused at once.
        fails(
            plain(&format!("{}1{}", "[".repeat(60), "]".repeat(60)), 0),
            "nests brackets",
        );
        // A header longer than numpy's limit, or than the file.
        fails(plain("(0,)", MAX_HEADER_LEN), "header of");
        let mut cut = plain("(0,)", 0);
        cut.truncate(30);
        fails(cut, "header of");
        // Shapes whose size overflows (npyz would multiply them unchecked), also behind a zero
        // dimension or a repeated key; a dimension beyond 64 bits (npyz refuses it).
        fails(plain("(0, 4294967296, 4294967296)", 0), "too many bytes");
        let twice = "(1,), 'shape': (4294967296, 4294967296)";
        fails(plain(twice, 0), "too many bytes");
        fails(plain("(0x10000000000000000,)", 0), "not a .npy array");
        // Zero rows are fine.
        assert_eq!(
            decode_npy::<f32>(&plain("(0,)", 0), "f4", None).unwrap(),
            (0, vec![])
        );
    }

    #[test]
    fn random_headers_never_panic_or_hang() {
        use rand::{Rng, SeedableRng};
        const TOKENS: [&str; 36] = [
            "{",
            "}",
            "(",
            ")",
            "[",
            "]",
            ",",
            ":",
            " ",
            "\n",
            "'",
            "\"",
            "\\",
            "L",
            "'descr'",
            "'shape'",
            "'fortran_order'",
            "'<f4'",
            "'>f4'",
            "'|f4'",
            "'<i8'",
            "'|O'",
            "'<U9'",
            "[('a', '<f4', (2, 3))]",
            "True",
            "False",
            "None",
            "0",
            "1",
            "9",
            "-1",
            "0x10",
            "1e5",
            "4294967296",
            "18446744073709551616",
            "b'x'",
        ];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        let start = std::time::Instant::now();
        for _ in 0..20_000 {
            let mut text = String::new();
            if rng.random_bool(0.7) {
                text.push_str("{'descr': '<f4', 'fortran_order': False, 'shape': ");
            }
            for _ in 0..rng.random_range(0..24) {
                text.push_str(TOKENS[rng.random_range(0..TOKENS.len())]);
            }
            let data: Vec<u8> = (0..rng.random_range(0..80)).map(|_| rng.random()).collect();
            let npy = raw_npy(&text, &data);
            let _ = decode_npy::<f32>(&npy, "f4", Some(9));
            let _ = decode_npy::<i64>(&npy, "i8", None);
        }
        assert!(
            start.elapsed().as_secs_f64() < 30.0,
            "{:?}",
            start.elapsed()
        );
    }

    #[test]
    fn fortran_order_and_big_endian_are_read_correctly() {
        // Hand-made .npy bodies: quad in Fortran order, t_tra big-endian.
        let d = sample_data(3, 0);
        let mut e = entries(&d);
        let mut quad = npy_header("<f8", true, "(3, 10)");
        for j in 0..10 {
            for i in 0..3 {
                quad.extend(d.quad[i][j].to_le_bytes());
            }
        }
        e[4].1 = quad;
        let mut t = npy_header(">f4", false, "(3,)");
        for v in &d.t_tra {
            t.extend(v.to_be_bytes());
        }
        e[1].1 = t;
        let dir = scratch_dir("ds-fortran");
        let path = dir.join("f.npz");
        fs::write(&path, npz_with(&e)).unwrap();
        assert_eq!(Dataset::read_npz(&path).unwrap(), d);
        let _ = fs::remove_dir_all(&dir);
    }
}
