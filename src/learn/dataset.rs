//! The `(observation, t_tra*)` samples of Algorithm 2, `m` gates ahead (the single gate: m = 1),
//! stored as numpy `.npz` files.
//!
//! A row holds the observation of each of the `m` gates ahead and one traversal time per gate
//! ahead. When fewer than `m` gates are left, a missing gate's observation is the goal at rest
//! and its label is padding (the longest traversal time `2T`, which the controller does not
//! use): `gates` says how many of a row's labels belong to gates, and training leaves the rest
//! out (see [`train`](super::train)).
//!
//! # File format
//! A `.npz` is a zip archive of `.npy` files; [`Dataset::write_npz`] writes these entries,
//! stored uncompressed (what `np.savez` does), so `np.load(path)` reads them as-is:
//!
//! | entry | dtype | shape | meaning |
//! |---|---|---|---|
//! | `obs.npy` | float32 (`<f4`) | `\[n, 9·m\]` | observation of each gate ahead, `o = s_quad − s_gate` (docs/problem.md §4), gate after gate |
//! | `t_tra.npy` | float32 | `\[n, m\]` | labels: traversal time `t_tra*` (s) of each gate ahead |
//! | `gates.npy` | int64 (`<i8`) | `\[n\]` | how many of the row's labels belong to gates (1..=m; the rest are padding) |
//! | `episode.npy` | int64 | `\[n\]` | episode number |
//! | `step.npy` | int64 | `\[n\]` | simulation step inside the episode |
//! | `quad.npy` | float64 (`<f8`) | `\[n, 10\]` | quadrotor state `\[p, q, v\]` the sample came from |
//! | `gate.npy` | float64 | `\[n, 2·m\]` | state `\[θ, θ̇\]` of each gate ahead (a missing gate: 0, 0) |
//!
//! `step`, `quad` and `gate` (where a row came from, [`Origin`]) are written together or not at
//! all: every collection records them, track files of earlier versions have none. `gates` may
//! be left out of a file with one gate ahead (every label is then a gate's), and a `t_tra` of
//! shape `\[n\]` is the single gate's file of earlier versions (m = 1): both still read.
//!
//! [`Dataset::read_npz`] accepts exactly these dtypes (either byte order, C or Fortran order),
//! takes `m` from `t_tra`, requires one common `n`, `gates` in 1..=m and finite values, ignores
//! any further entries, and refuses compressed entries (`np.savez_compressed`): this build has
//! no decompressor. The archive is read with `zip`, each member with `npyz`. A damaged or hostile
//! file (an absurd shape, a deeply nested or huge header, a truncated body) returns an error
//! instead of panicking, hanging or allocating without bound: a short check runs before npyz
//! sees a header, and nothing is allocated beyond what the archive on disk actually holds.
//! Errors name the file, the member, what was found and what was expected.

use super::track::MIRROR_SIGNS;
use crate::io::npz::{NpzError, NpzReader, NpzWriter};
use crate::task::observation::OBS_DIM;
use crate::task::track::MAX_GATES_AHEAD;
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

/// The arrays of a dataset file, in the order they are written.
pub const ARRAY_NAMES: [&str; 7] = ["obs", "t_tra", "gates", "episode", "step", "quad", "gate"];

/// Values of a quadrotor state `\[px py pz qw qx qy qz vx vy vz\]`.
pub const QUAD_DIM: usize = 10;

/// Values of a gate state `\[θ, θ̇\]`.
pub const GATE_DIM: usize = 2;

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
         gates, episode, step, quad, gate), or a damaged one: {message}",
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
        "{}: member `{array}` ({array}.npy) is missing; a dataset holds obs, t_tra, gates (may \
         be left out with one gate ahead) and episode, and step, quad and gate together or not \
         at all, as written by np.savez(path, obs=..., t_tra=..., ...)",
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
    /// [`Dataset::read_dir`] found some shards of a run but not this one.
    #[error(
        "{}: every shard of a run: {} is missing (collect ... --shard {shard}/{shards})",
        dir.display(),
        missing.display()
    )]
    MissingShard {
        /// The folder.
        dir: PathBuf,
        /// The missing shard's file.
        missing: PathBuf,
        /// Its shard number `I`.
        shard: usize,
        /// The run's shard count `K`.
        shards: usize,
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

    /// A validation failure `(array, message)` of the file `path`.
    fn of_check(path: &Path, (array, message): (&'static str, String)) -> Self {
        DatasetError::Array {
            path: path.to_path_buf(),
            array,
            message,
        }
    }
}

/// One recorded row, as computed (stored in f32 where the file format says so).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample<'a> {
    /// Observation of each of the `m` gates ahead (`9·m` values), the network's input.
    pub obs: &'a [f64],
    /// The labels: traversal time `t_tra*` (s) of each gate ahead (`m` values).
    pub t_tra: &'a [f64],
    /// How many of the labels belong to gates (1..=m); the rest are padding.
    pub gates: usize,
    /// Episode number.
    pub episode: i64,
    /// Where the row came from, when recorded.
    pub origin: Option<SampleOrigin<'a>>,
}

/// Where one row came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleOrigin<'a> {
    /// Simulation step inside the episode.
    pub step: i64,
    /// Quadrotor state `\[px py pz qw qx qy qz vx vy vz\]` ([`QUAD_DIM`] values).
    pub quad: &'a [f64],
    /// State `\[θ, θ̇\]` of each gate ahead (`2·m` values; a missing gate: 0, 0).
    pub gate: &'a [f64],
}

/// Where the rows came from, one entry per row (see the [module](self) docs).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Origin {
    /// Step numbers inside the episode.
    pub step: Vec<i64>,
    /// Quadrotor states, row-major `\[n, 10\]`.
    pub quad: Vec<f64>,
    /// States of the gates ahead, row-major `\[n, 2·m\]`.
    pub gate: Vec<f64>,
}

impl Origin {
    fn extend(&mut self, other: &Origin) {
        self.step.extend_from_slice(&other.step);
        self.quad.extend_from_slice(&other.quad);
        self.gate.extend_from_slice(&other.gate);
    }
}

/// Samples in columns, one vector per array of the file format (see the [module](self) docs),
/// row-major.
///
/// The fields are public for direct access; keep them consistent ([`Dataset::push`] and
/// [`Dataset::extend`] do). [`Dataset::write_npz`] and [`train`](super::train) check lengths,
/// gate counts and finiteness.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Gates ahead `m`: labels per row.
    pub outputs: usize,
    /// Observations (network inputs), `\[n, 9·m\]`.
    pub obs: Vec<f32>,
    /// Labels `t_tra*` (s), `\[n, m\]`.
    pub t_tra: Vec<f32>,
    /// How many of each row's labels belong to gates (1..=m), `\[n\]`.
    pub gates: Vec<i64>,
    /// Episode numbers, `\[n\]`.
    pub episode: Vec<i64>,
    /// Where the rows came from; kept while every row has it (`None`: not recorded, as in the
    /// track files of earlier versions).
    pub origin: Option<Origin>,
}

/// An empty dataset of the single gate (one gate ahead).
impl Default for Dataset {
    fn default() -> Self {
        Dataset::new(1)
    }
}

impl Dataset {
    /// An empty dataset with `m` gates ahead.
    pub fn new(outputs: usize) -> Self {
        Self {
            outputs,
            obs: Vec::new(),
            t_tra: Vec::new(),
            gates: Vec::new(),
            episode: Vec::new(),
            origin: Some(Origin::default()),
        }
    }

    /// Observation values per row (`9·m`).
    pub fn inputs(&self) -> usize {
        OBS_DIM * self.outputs
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.episode.len()
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.episode.is_empty()
    }

    /// The observation of row `r` (`9·m` values).
    pub fn obs_row(&self, r: usize) -> &[f32] {
        let i = self.inputs();
        &self.obs[r * i..(r + 1) * i]
    }

    /// The labels of row `r` (`m` values).
    pub fn t_tra_row(&self, r: usize) -> &[f32] {
        let m = self.outputs;
        &self.t_tra[r * m..(r + 1) * m]
    }

    /// Whether label `j` of row `r` belongs to a gate (not padding).
    pub fn is_gate(&self, r: usize, j: usize) -> bool {
        (j as i64) < self.gates[r]
    }

    /// Appends a row. A row without its origin drops the origin of the whole dataset (it is
    /// kept only while every row has one).
    pub fn push(&mut self, s: Sample<'_>) {
        self.obs.extend(s.obs.iter().map(|&v| v as f32));
        self.t_tra.extend(s.t_tra.iter().map(|&v| v as f32));
        self.gates.push(s.gates as i64);
        self.episode.push(s.episode);
        match (&mut self.origin, s.origin) {
            (Some(o), Some(s)) => {
                o.step.push(s.step);
                o.quad.extend_from_slice(s.quad);
                o.gate.extend_from_slice(s.gate);
            }
            (o, _) => *o = None,
        }
    }

    /// Appends all rows of `other` (of the same `m`); the origin stays when both have it.
    pub fn extend(&mut self, other: &Dataset) {
        self.obs.extend_from_slice(&other.obs);
        self.t_tra.extend_from_slice(&other.t_tra);
        self.gates.extend_from_slice(&other.gates);
        self.episode.extend_from_slice(&other.episode);
        match (&mut self.origin, &other.origin) {
            (Some(o), Some(other)) => o.extend(other),
            (o, _) => *o = None,
        }
    }

    /// The rows followed by their mirror images in the plane `y = 0` ([`MIRROR_SIGNS`] on
    /// every gate's observation; the same labels, gates and episodes; no origin). On a track
    /// that is its own mirror image
    /// ([`Track::mirror_symmetric`](crate::task::track::Track::mirror_symmetric)) the mirror
    /// image of a sample is a sample the teacher could have labelled.
    pub fn with_mirror_images(&self) -> Dataset {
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
        out.origin = None;
        out
    }

    /// The rows in episode order, each episode's in the order recorded (a stable sort): the
    /// shards of a run, read one after another, become the whole run's rows.
    pub fn in_episode_order(&self) -> Dataset {
        let mut rows: Vec<usize> = (0..self.len()).collect();
        rows.sort_by_key(|&r| self.episode[r]);
        let mut out = Dataset::new(self.outputs);
        out.origin = self.origin.as_ref().map(|_| Origin::default());
        let g = GATE_DIM * self.outputs;
        for r in rows {
            out.obs.extend_from_slice(self.obs_row(r));
            out.t_tra.extend_from_slice(self.t_tra_row(r));
            out.gates.push(self.gates[r]);
            out.episode.push(self.episode[r]);
            if let (Some(o), Some(from)) = (&mut out.origin, &self.origin) {
                o.step.push(from.step[r]);
                o.quad
                    .extend_from_slice(&from.quad[r * QUAD_DIM..(r + 1) * QUAD_DIM]);
                o.gate.extend_from_slice(&from.gate[r * g..(r + 1) * g]);
            }
        }
        out
    }

    /// Checks that every column has `len()` rows of its width, that the gate counts are in
    /// 1..=m and that all floating-point values are finite; the error is `(array, message)`.
    pub(crate) fn check(&self) -> Result<(), (&'static str, String)> {
        let (n, m) = (self.len(), self.outputs);
        if m == 0 {
            return Err((
                "t_tra",
                "has no columns: a dataset has at least one gate ahead".into(),
            ));
        }
        let mut widths = vec![
            ("obs", self.obs.len(), self.inputs()),
            ("t_tra", self.t_tra.len(), m),
            ("gates", self.gates.len(), 1),
        ];
        if let Some(o) = &self.origin {
            widths.push(("step", o.step.len(), 1));
            widths.push(("quad", o.quad.len(), QUAD_DIM));
            widths.push(("gate", o.gate.len(), GATE_DIM * m));
        }
        for (name, len, width) in widths {
            if len != n * width {
                return Err((
                    name,
                    format!(
                        "has {len} values, expected {n} rows of {width} (the rows of `episode`)"
                    ),
                ));
            }
        }
        if let Some(r) = self.gates.iter().position(|&g| g < 1 || g > m as i64) {
            return Err((
                "gates",
                format!(
                    "value {} at row {r}: expected 1..={m} (the labels of gates among the row's {m})",
                    self.gates[r]
                ),
            ));
        }
        first_non_finite("obs", self.obs.iter().map(|&v| v as f64), self.inputs())?;
        first_non_finite("t_tra", self.t_tra.iter().map(|&v| v as f64), m)?;
        if let Some(o) = &self.origin {
            first_non_finite("quad", o.quad.iter().copied(), QUAD_DIM)?;
            first_non_finite("gate", o.gate.iter().copied(), GATE_DIM * m)?;
        }
        Ok(())
    }

    /// Writes the dataset to `path` as an uncompressed `.npz` that `np.load` reads as-is (see the
    /// [module](self) docs), atomically: a temporary file in the same folder, then a rename, so
    /// `path` is never a partial file. Fails without writing if the columns' lengths differ, a
    /// gate count is out of range or a value is not finite.
    pub fn write_npz(&self, path: &Path) -> Result<(), DatasetError> {
        self.check().map_err(|e| DatasetError::of_check(path, e))?;
        let io_err = |source| DatasetError::Io {
            path: path.to_path_buf(),
            source,
        };
        let bytes = self.npz_bytes().map_err(io_err)?;
        crate::io::write_atomic(path, &bytes).map_err(io_err)
    }

    /// The bytes of the `.npz` file. Deterministic: entries carry the zip format's default
    /// timestamp, so equal datasets give identical files.
    fn npz_bytes(&self) -> io::Result<Vec<u8>> {
        let (n, m) = (self.len() as u64, self.outputs as u64);
        let mut npz = NpzWriter::new();
        npz.array("obs", &[n, self.inputs() as u64], self.obs.iter().copied())?;
        npz.array("t_tra", &[n, m], self.t_tra.iter().copied())?;
        npz.array("gates", &[n], self.gates.iter().copied())?;
        npz.array("episode", &[n], self.episode.iter().copied())?;
        if let Some(o) = &self.origin {
            npz.array("step", &[n], o.step.iter().copied())?;
            npz.array("quad", &[n, QUAD_DIM as u64], o.quad.iter().copied())?;
            npz.array("gate", &[n, GATE_DIM as u64 * m], o.gate.iter().copied())?;
        }
        npz.finish()
    }

    /// Reads and validates a `.npz` written by [`Dataset::write_npz`] or by
    /// `np.savez(path, obs=..., t_tra=..., gates=..., episode=..., step=..., quad=..., gate=...)`
    /// with the dtypes of the [module](self) docs, or a file of an earlier version (see there).
    /// `m` is `t_tra`'s number of columns. Never panics on a damaged file.
    pub fn read_npz(path: &Path) -> Result<Self, DatasetError> {
        let at = |e| DatasetError::of_npz(path, e);
        let mut npz = NpzReader::open(path).map_err(at)?;
        // A missing, compressed or damaged `obs` is reported first (as it always was), before
        // `m` is known.
        npz.shape("obs").map_err(at)?;
        // `m` from the labels' shape: `[n, m]`, or `[n]` (the single gate's earlier files).
        let labels = |message: String| DatasetError::Array {
            path: path.to_path_buf(),
            array: "t_tra",
            message,
        };
        let (m, flat_labels) = match npz.shape("t_tra").map_err(at)?[..] {
            [_] => (1, true),
            [_, m] if (1..=MAX_GATES_AHEAD as u64).contains(&m) => (m as usize, false),
            ref shape => {
                return Err(labels(format!(
                    "shape is {shape:?}, expected [n, m] with 1 <= m <= {MAX_GATES_AHEAD} gates \
                     ahead (float32; [n] for one gate)"
                )))
            }
        };
        let obs = npz
            .array::<f32>("obs", "f4", Some(OBS_DIM * m), None)
            .map_err(at)?;
        let n = obs.len() / (OBS_DIM * m);
        let rows = Some(n);
        let t_tra_cols = (!flat_labels).then_some(m);
        let t_tra = npz.array("t_tra", "f4", t_tra_cols, rows).map_err(at)?;
        // With one gate ahead every label is a gate's: `gates` may be left out.
        let gates = match m == 1 && !npz.has("gates") {
            true => vec![1; n],
            false => npz.array("gates", "i8", None, rows).map_err(at)?,
        };
        let episode = npz.array("episode", "i8", None, rows).map_err(at)?;
        let origin = match ["step", "quad", "gate"].iter().any(|a| npz.has(a)) {
            false => None,
            true => Some(Origin {
                step: npz.array("step", "i8", None, rows).map_err(at)?,
                quad: npz.array("quad", "f8", Some(QUAD_DIM), rows).map_err(at)?,
                gate: npz
                    .array("gate", "f8", Some(GATE_DIM * m), rows)
                    .map_err(at)?,
            }),
        };
        let data = Dataset {
            outputs: m,
            obs,
            t_tra,
            gates,
            episode,
            origin,
        };
        data.check().map_err(|e| DatasetError::of_check(path, e))?;
        Ok(data)
    }

    /// Reads every `*.npz` file directly inside `dir` (sorted by file name, so the result does
    /// not depend on the folder's listing order; hidden files, a writer's temporaries, skipped)
    /// and concatenates them; they must have one `m`. The shards of one run
    /// (`<stem>-shard<I>of<K>[-chunk<C>].npz` of one stem and `K`, as `collect --shard`
    /// writes them) must all be there; they are merged in episode order, so that they train
    /// exactly as the single-machine run's files (where the first of them sorts). Errors name the bad file; a
    /// folder without `.npz` files is an error.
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
            let hidden = path
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with('.'));
            if is_npz && !hidden && path.is_file() {
                files.push(path);
            }
        }
        files.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
        let Some(first) = files.first() else {
            return Err(DatasetError::EmptyDir {
                dir: dir.to_path_buf(),
            });
        };
        let as_first = format!("as in {}", first.display());
        let mut all: Option<Dataset> = None;
        let mut merged: Vec<(String, usize)> = Vec::new();
        for file in &files {
            let Some((stem, _, k, _)) = shard_of(file) else {
                append(&mut all, Dataset::read_npz(file)?, file, &as_first)?;
                continue;
            };
            if merged.contains(&(stem.clone(), k)) {
                continue;
            }
            // Every shard of this run (the same stem and K; whole or in chunks), each once,
            // merged in episode order.
            let parts: Vec<(&PathBuf, usize, bool)> = files
                .iter()
                .filter_map(|f| match shard_of(f)? {
                    (s, i, n, chunk) if s == stem && n == k => Some((f, i, chunk)),
                    _ => None,
                })
                .collect();
            let chunked = parts.iter().any(|p| p.2);
            if let Some(i) = (0..k).find(|i| !parts.iter().any(|p| p.1 == *i)) {
                let chunk = if chunked { "-chunk00000" } else { "" };
                return Err(DatasetError::MissingShard {
                    dir: dir.to_path_buf(),
                    missing: dir.join(format!("{stem}-shard{i:03}of{k:03}{chunk}.npz")),
                    shard: i,
                    shards: k,
                });
            }
            let mut shards: Option<Dataset> = None;
            for (part, _, _) in parts {
                let d = Dataset::read_npz(part)?;
                append(&mut shards, d, part, "as the run's other shards")?;
            }
            if let Some(run) = shards {
                append(&mut all, run.in_episode_order(), file, &as_first)?;
            }
            merged.push((stem, k));
        }
        Ok(all.unwrap_or_default())
    }

    /// Whether `other`, read from `file`, has this dataset's `m`; the error names the file and
    /// where the expected `m` comes `from` ("as in FILE").
    pub(crate) fn outputs_match(
        &self,
        other: &Dataset,
        file: &Path,
        from: &str,
    ) -> Result<(), DatasetError> {
        if other.outputs == self.outputs {
            return Ok(());
        }
        Err(DatasetError::Array {
            path: file.to_path_buf(),
            array: "t_tra",
            message: format!(
                "has {} columns (gates ahead), expected {} {from}",
                other.outputs, self.outputs
            ),
        })
    }
}

/// Appends `d`, read from `file`, to `to` (the first one read: it becomes `to`); `d` must
/// have the same `m` (the error says where that comes `from`).
fn append(
    to: &mut Option<Dataset>,
    d: Dataset,
    file: &Path,
    from: &str,
) -> Result<(), DatasetError> {
    match to {
        None => *to = Some(d),
        Some(all) => {
            all.outputs_match(&d, file, from)?;
            all.extend(&d);
        }
    }
    Ok(())
}

/// The run, shard, shard count and whether it is a chunk, of a shard's file name:
/// `<stem>-shard<I>of<K>.npz` (a whole shard) or `<stem>-shard<I>of<K>-chunk<C>.npz` (one chunk
/// of it, as `collect` writes them).
fn shard_of(path: &Path) -> Option<(String, usize, usize, bool)> {
    let name = path.file_name()?.to_str()?.strip_suffix(".npz")?;
    let number = |x: &str| match x.bytes().all(|b| b.is_ascii_digit()) {
        true => x.parse::<usize>().ok(),
        false => None,
    };
    let (name, chunk) = match name.rsplit_once("-chunk") {
        Some((n, c)) if number(c).is_some() => (n, true),
        _ => (name, false),
    };
    let (stem, ik) = name.rsplit_once("-shard")?;
    let (i, k) = ik.split_once("of")?;
    let (i, k) = (number(i)?, number(k)?);
    (k >= 1 && i < k).then(|| (stem.to_string(), i, k, chunk))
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

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::io::npz::{decode_npy, write_npy, MAX_HEADER_LEN};
    use crate::learn::scratch_dir;
    use std::io::Cursor;
    use zip::write::SimpleFileOptions;
    use zip::CompressionMethod;

    /// `n` rows of one gate ahead, 7 per episode from `episode0` on, with their origin.
    fn sample_data(n: usize, episode0: i64) -> Dataset {
        let mut d = Dataset::new(1);
        for i in 0..n {
            let x = i as f64;
            let obs: [f64; 9] = std::array::from_fn(|j| (0.1 * x + j as f64).sin() as f32 as f64);
            let quad: [f64; 10] = std::array::from_fn(|j| x * 1e-3 - j as f64 + 1.0 / 3.0);
            d.push(Sample {
                obs: &obs,
                t_tra: &[(1.0 + 0.01 * x) as f32 as f64],
                gates: 1,
                episode: episode0 + (i / 7) as i64,
                origin: Some(SampleOrigin {
                    step: (i % 7) as i64,
                    quad: &quad,
                    gate: &[(0.3 * x).cos(), -0.5 * x],
                }),
            });
        }
        d
    }

    /// `n` rows of two gates ahead (every third row with one gate and a padding label), 5 per
    /// episode, with or without their origin.
    fn two_ahead(n: usize, origin: bool) -> Dataset {
        let mut d = Dataset::new(2);
        for i in 0..n {
            let x = i as f64;
            let obs: Vec<f64> = (0..18)
                .map(|j| (0.2 * x - j as f64).cos() as f32 as f64)
                .collect();
            let quad = [x; 10];
            let gate = [0.1 * x, -0.1, if i % 3 == 0 { 0.0 } else { x }, 0.0];
            d.push(Sample {
                obs: &obs,
                t_tra: &[0.5 + 0.01 * x, 4.0],
                gates: if i % 3 == 0 { 1 } else { 2 },
                episode: (i / 5) as i64,
                origin: origin.then_some(SampleOrigin {
                    step: (i % 5) as i64,
                    quad: &quad,
                    gate: &gate,
                }),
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

    /// The seven valid entries of `d` (one gate ahead, with its origin), as (name, npy bytes).
    fn entries(d: &Dataset) -> Vec<(&'static str, Vec<u8>)> {
        let n = d.len() as u64;
        let o = d.origin.as_ref().unwrap();
        vec![
            ("obs", npy(&[n, 9], d.obs.clone())),
            ("t_tra", npy(&[n, 1], d.t_tra.clone())),
            ("gates", npy(&[n], d.gates.clone())),
            ("episode", npy(&[n], d.episode.clone())),
            ("step", npy(&[n], o.step.clone())),
            ("quad", npy(&[n, 10], o.quad.clone())),
            ("gate", npy(&[n, 2], o.gate.clone())),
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
        // An empty dataset is a valid file too, and so are two gates ahead, with or without
        // the rows' origin.
        Dataset::new(1).write_npz(&dir.join("empty.npz")).unwrap();
        assert!(Dataset::read_npz(&dir.join("empty.npz"))
            .unwrap()
            .is_empty());
        for origin in [true, false] {
            let d = two_ahead(12, origin);
            assert_eq!(d.origin.is_some(), origin);
            d.write_npz(&dir.join("two.npz")).unwrap();
            assert_eq!(Dataset::read_npz(&dir.join("two.npz")).unwrap(), d);
        }
        // Only the written files: no temporaries left behind.
        assert_eq!(fs::read_dir(&dir).unwrap().count(), 3);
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
        // The single gate's format of earlier versions: t_tra of shape [n], no `gates`; it
        // reads as one gate ahead with every label a gate's.
        let d = Dataset::read_npz(&fixture("numpy_small.npz")).unwrap();
        assert_eq!((d.len(), d.outputs), (3, 1));
        assert_eq!(d.t_tra, vec![0.5, 1.25, 4.0]);
        assert_eq!(d.gates, vec![1, 1, 1]);
        assert_eq!(d.episode, vec![0, 0, 1]);
        let o = d.origin.as_ref().unwrap();
        assert_eq!(o.step, vec![0, 1, 0]);
        assert_eq!(d.obs[0], 0.1257302165031433f64 as f32);
        assert_eq!(d.obs_row(2)[8], -0.7434992790222168f64 as f32);
        for i in 0..3 {
            for j in 0..10 {
                assert_eq!(o.quad[i * 10 + j], (i * 10 + j) as f64 / 7.0);
            }
        }
        assert_eq!(o.gate, vec![0.1, -0.2, 1.5, 0.0, -2.5, 0.3]);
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

    /// The track format of earlier versions: `t_tra` [n, m], `gates`, `episode`, no origin.
    #[test]
    fn reads_the_track_files_of_earlier_versions() {
        let dir = scratch_dir("ds-track-old");
        let path = dir.join("track-mg2-seed0.npz");
        let d = two_ahead(10, false);
        let entries = [
            ("obs", npy(&[10, 18], d.obs.clone())),
            ("t_tra", npy(&[10, 2], d.t_tra.clone())),
            ("gates", npy(&[10], d.gates.clone())),
            ("episode", npy(&[10], d.episode.clone())),
        ];
        fs::write(&path, npz_with(&entries)).unwrap();
        assert_eq!(Dataset::read_npz(&path).unwrap(), d);
        // With two gates ahead, `gates` is needed: padding cannot be told from labels.
        fs::write(&path, npz_with(&[&entries[..2], &entries[3..]].concat())).unwrap();
        let e = Dataset::read_npz(&path).unwrap_err().to_string();
        assert!(e.contains("member `gates` (gates.npy) is missing"), "{e}");
        // A gate count beyond the labels.
        let mut bad = entries.clone();
        bad[2].1 = npy(&[10], vec![1i64, 2, 3, 1, 1, 1, 1, 1, 1, 1]);
        fs::write(&path, npz_with(&bad)).unwrap();
        let e = Dataset::read_npz(&path).unwrap_err().to_string();
        assert!(
            e.contains("track-mg2-seed0.npz: member `gates`: value 3 at row 2: expected 1..=2"),
            "{e}"
        );
        // Only part of the origin.
        let mut part = entries.to_vec();
        part.push(("step", npy(&[10], vec![0i64; 10])));
        fs::write(&path, npz_with(&part)).unwrap();
        let e = Dataset::read_npz(&path).unwrap_err().to_string();
        assert!(e.contains("member `quad` (quad.npy) is missing"), "{e}");
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn push_and_extend_keep_the_origin_while_every_row_has_it() {
        let a = sample_data(5, 0);
        let b = sample_data(3, 10);
        let mut c = a.clone();
        c.extend(&b);
        assert_eq!(c.len(), 8);
        assert_eq!(c.obs_row(5), b.obs_row(0));
        assert_eq!(c.t_tra_row(7), b.t_tra_row(2));
        assert_eq!(
            c.origin.as_ref().unwrap().step[5..],
            b.origin.unwrap().step[..]
        );
        assert!(!c.is_empty() && Dataset::new(1).is_empty());
        c.push(Sample {
            obs: &[0.0; 9],
            t_tra: &[1.0],
            gates: 1,
            episode: 9,
            origin: None,
        });
        assert!(c.origin.is_none() && c.check().is_ok());
        let mut d = two_ahead(4, true);
        d.extend(&two_ahead(3, false));
        assert!(d.origin.is_none() && d.check().is_ok());
        // Episode order keeps each episode's rows and their origin in order.
        let mut shards = two_ahead(10, true).in_episode_order();
        assert_eq!(shards, two_ahead(10, true));
        shards.episode.reverse();
        let sorted = shards.in_episode_order();
        assert_eq!(sorted.episode, vec![0, 0, 0, 0, 0, 1, 1, 1, 1, 1]);
        assert_eq!(sorted.obs_row(0), shards.obs_row(5));
        assert_eq!(sorted.origin.unwrap().step[0], 0);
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
        // Files of another number of gates ahead: named, with the first file's.
        two_ahead(5, true)
            .write_npz(&dir.join("run_c.npz"))
            .unwrap();
        let err = Dataset::read_dir(&dir).unwrap_err().to_string();
        assert!(
            err.contains(
                "run_c.npz: member `t_tra`: has 2 columns (gates ahead), expected 1 as in"
            ) && err.contains("run_a.NPZ"),
            "{err}"
        );
        // A bad file is named.
        fs::write(dir.join("run_c.npz"), b"garbage").unwrap();
        let err = Dataset::read_dir(&dir).unwrap_err().to_string();
        assert!(err.contains("run_c.npz"), "{err}");
        assert!(Dataset::read_dir(&dir.join("missing")).is_err());
        let _ = fs::remove_dir_all(&dir);
    }

    /// The shards of a run are merged in episode order (the single-machine run's rows), hidden
    /// files are skipped, and a missing shard is named.
    #[test]
    fn read_dir_merges_a_runs_shards_in_episode_order() {
        let dir = scratch_dir("ds-shards");
        let whole = two_ahead(20, true);
        let rows_of = |shard: i64| {
            let mut d = Dataset::new(2);
            for r in (0..whole.len()).filter(|&r| whole.episode[r] % 2 == shard) {
                let o = whole.origin.as_ref().unwrap();
                let obs: Vec<f64> = whole.obs_row(r).iter().map(|&v| v as f64).collect();
                let t: Vec<f64> = whole.t_tra_row(r).iter().map(|&v| v as f64).collect();
                d.push(Sample {
                    obs: &obs,
                    t_tra: &t,
                    gates: whole.gates[r] as usize,
                    episode: whole.episode[r],
                    origin: Some(SampleOrigin {
                        step: o.step[r],
                        quad: &o.quad[r * 10..(r + 1) * 10],
                        gate: &o.gate[r * 4..(r + 1) * 4],
                    }),
                });
            }
            d
        };
        rows_of(1)
            .write_npz(&dir.join("run-shard001of002.npz"))
            .unwrap();
        rows_of(0)
            .write_npz(&dir.join("run-shard000of002.npz"))
            .unwrap();
        fs::write(dir.join(".run-shard001of002.npz.x.tmp.npz"), b"partial").unwrap();
        assert_eq!(Dataset::read_dir(&dir).unwrap(), whole);
        fs::remove_file(dir.join("run-shard000of002.npz")).unwrap();
        let err = Dataset::read_dir(&dir).unwrap_err().to_string();
        assert!(
            err.contains("run-shard000of002.npz is missing") && err.contains("--shard 0/2"),
            "{err}"
        );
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

    /// `entries` with member `name` replaced by `bytes`.
    fn with(
        mut entries: Vec<(&'static str, Vec<u8>)>,
        name: &str,
        bytes: Vec<u8>,
    ) -> Vec<(&'static str, Vec<u8>)> {
        let k = entries.iter().position(|(n, _)| *n == name).unwrap();
        entries[k].1 = bytes;
        entries
    }

    /// `entries` without member `name`.
    fn without(
        mut entries: Vec<(&'static str, Vec<u8>)>,
        name: &str,
    ) -> Vec<(&'static str, Vec<u8>)> {
        entries.retain(|(n, _)| *n != name);
        entries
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
        let e = || entries(&d);
        // (member replaced, its new bytes, the array named, what the message says)
        let cases = [
            // obs as float64; episode as int32; gates as float.
            (
                "obs",
                npy(&[10, 9], d.obs.iter().map(|&v| v as f64).collect()),
                "obs",
                "'<f8', expected float32",
            ),
            (
                "episode",
                npy(&[10], d.episode.iter().map(|&v| v as i32).collect()),
                "episode",
                "expected int64",
            ),
            (
                "gates",
                npy(&[10], vec![1.0f32; 10]),
                "gates",
                "expected int64",
            ),
            // quad with 9 columns.
            (
                "quad",
                npy(&[10, 9], vec![0.0f64; 90]),
                "quad",
                "shape is [10, 9], expected [n, 10]",
            ),
            // Three gates ahead in the labels, one in the observations.
            (
                "t_tra",
                npy(&[10, 3], vec![1.0f32; 30]),
                "obs",
                "shape is [10, 9], expected [n, 27]",
            ),
            // Labels in three dimensions, or of more gates ahead than a track can have.
            (
                "t_tra",
                npy(&[10, 1, 1], d.t_tra.clone()),
                "t_tra",
                "shape is [10, 1, 1], expected [n, m]",
            ),
            (
                "t_tra",
                npy(&[10, 9], vec![1.0f32; 90]),
                "t_tra",
                "expected [n, m] with 1 <= m <= 4",
            ),
            // gate of another number of gates ahead, and with fewer rows.
            (
                "gate",
                npy(&[10, 4], vec![0.0f64; 40]),
                "gate",
                "shape is [10, 4], expected [n, 2]",
            ),
            (
                "gate",
                npy(&[9, 2], vec![0.0f64; 18]),
                "gate",
                "has 9 rows but `obs` has 10",
            ),
        ];
        for (member, bytes, array, what) in cases {
            check(with(e(), member, bytes), array, what);
        }
        // A missing array.
        check(without(e(), "step"), "step", "missing");
        check(without(e(), "episode"), "episode", "missing");
        // A non-finite label.
        let mut t = d.t_tra.clone();
        t[4] = f32::NAN;
        check(
            with(e(), "t_tra", npy(&[10, 1], t)),
            "t_tra",
            "row 4 is not finite",
        );
        // A header claiming more data than there is.
        let step = replace_bytes(&e()[4].1, "(10, )", "(99, )");
        check(with(e(), "step", step), "step", "truncated");
        // An absurd shape: no overflow, no allocation.
        let mut obs = npy_header("<f4", false, "(9999999999999999999, 9)");
        obs.extend([0u8; 360]);
        check(with(e(), "obs", obs), "obs", "needs too many bytes");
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
            e.starts_with(&format!("{p}: not an .npz archive (numpy's savez format: a zip of the .npy arrays obs, t_tra, gates, episode, step, quad, gate)")),
            "{e}"
        );
        let d = sample_data(12, 0);
        // Wrong shape, with the dtype expected.
        let e = read_err(&npz_with(&with(
            entries(&d),
            "obs",
            npy(&[12, 8], vec![0f32; 96]),
        )));
        assert!(
            e.starts_with(&format!(
                "{p}: member `obs`: shape is [12, 8], expected [n, 9] (float32)"
            )),
            "{e}"
        );
        // Wrong dtype, with the numpy fix.
        let e = read_err(&npz_with(&with(
            entries(&d),
            "gate",
            npy(&[12, 2], vec![0f32; 24]),
        )));
        assert_eq!(
            e,
            format!(
                "{p}: member `gate`: dtype is '<f4', expected float64 ('<f8') with shape [n, 2] \
                 (in numpy: `.astype(np.float64)`)"
            )
        );
        // A missing member: what a dataset holds.
        let e = read_err(&npz_with(&without(entries(&d), "t_tra")));
        assert!(
            e.starts_with(&format!("{p}: member `t_tra` (t_tra.npy) is missing; a dataset holds obs, t_tra, gates (may be left out with one gate ahead) and episode, and step, quad and gate together or not at all")),
            "{e}"
        );
        // A member that is not a .npy.
        let e = read_err(&npz_with(&with(
            entries(&d),
            "episode",
            b"episode numbers".to_vec(),
        )));
        assert!(
            e.starts_with(&format!(
                "{p}: member `episode`: not a .npy array (numpy's format)"
            )),
            "{e}"
        );
        let e = read_err(&npz_with(&with(entries(&d), "t_tra", b"labels".to_vec())));
        assert!(
            e.starts_with(&format!(
                "{p}: member `t_tra`: not a .npy array (numpy's format)"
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
        d.origin.as_mut().unwrap().step.pop();
        let err = d.write_npz(&path).unwrap_err().to_string();
        assert!(
            err.contains("`step`") && err.contains("has 4 values, expected 5 rows of 1"),
            "{err}"
        );
        let mut d = sample_data(5, 0);
        d.origin.as_mut().unwrap().quad[2 * 10 + 7] = f64::INFINITY;
        let err = d.write_npz(&path).unwrap_err().to_string();
        assert!(
            err.contains("`quad`") && err.contains("row 2, column 7"),
            "{err}"
        );
        let mut d = two_ahead(6, false);
        d.gates[3] = 0;
        let err = d.write_npz(&path).unwrap_err().to_string();
        assert!(
            err.contains("`gates`: value 0 at row 3: expected 1..=2"),
            "{err}"
        );
        let mut d = two_ahead(6, false);
        d.obs.pop();
        let err = d.write_npz(&path).unwrap_err().to_string();
        assert!(
            err.contains("`obs`: has 107 values, expected 6 rows of 18"),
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
        // Hand-made .npy bodies: quad in Fortran order, t_tra big-endian (and of shape [n], the
        // single gate's earlier files).
        let d = sample_data(3, 0);
        let mut quad = npy_header("<f8", true, "(3, 10)");
        let q = &d.origin.as_ref().unwrap().quad;
        for j in 0..10 {
            for i in 0..3 {
                quad.extend(q[i * 10 + j].to_le_bytes());
            }
        }
        let mut t = npy_header(">f4", false, "(3,)");
        for v in &d.t_tra {
            t.extend(v.to_be_bytes());
        }
        let e = with(with(entries(&d), "quad", quad), "t_tra", t);
        let dir = scratch_dir("ds-fortran");
        let path = dir.join("f.npz");
        fs::write(&path, npz_with(&e)).unwrap();
        assert_eq!(Dataset::read_npz(&path).unwrap(), d);
        let _ = fs::remove_dir_all(&dir);
    }
}
