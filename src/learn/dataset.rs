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

use npyz::WriterBuilder;
use std::fs;
use std::io::{self, Cursor, Read};
use std::path::{Path, PathBuf};
use zip::write::SimpleFileOptions;
use zip::CompressionMethod;

/// The arrays of a dataset file, in the order they are written.
pub const ARRAY_NAMES: [&str; 6] = ["obs", "t_tra", "episode", "step", "quad", "gate"];

/// Longest `.npy` header read: numpy's own limit (`max_header_size`); numpy writes 128 bytes.
const MAX_HEADER_LEN: usize = 10_000;
/// Deepest bracket nesting read in a `.npy` header; numpy's `{…, 'shape': (n, 9), }` has 2.
const MAX_HEADER_NESTING: usize = 4;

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
        let options = SimpleFileOptions::default().compression_method(CompressionMethod::Stored);
        let mut zip = zip::ZipWriter::new(Cursor::new(Vec::new()));
        let entry = |zip: &mut zip::ZipWriter<Cursor<Vec<u8>>>, name: &str| {
            zip.start_file(format!("{name}.npy"), options)
                .map_err(io::Error::other)
        };
        entry(&mut zip, "obs")?;
        write_npy(&mut zip, &[n, 9], self.obs.iter().flatten().copied())?;
        entry(&mut zip, "t_tra")?;
        write_npy(&mut zip, &[n], self.t_tra.iter().copied())?;
        entry(&mut zip, "episode")?;
        write_npy(&mut zip, &[n], self.episode.iter().copied())?;
        entry(&mut zip, "step")?;
        write_npy(&mut zip, &[n], self.step.iter().copied())?;
        entry(&mut zip, "quad")?;
        write_npy(&mut zip, &[n, 10], self.quad.iter().flatten().copied())?;
        entry(&mut zip, "gate")?;
        write_npy(&mut zip, &[n, 2], self.gate.iter().flatten().copied())?;
        let cursor = zip.finish().map_err(io::Error::other)?;
        Ok(cursor.into_inner())
    }

    /// Reads and validates a `.npz` written by [`Dataset::write_npz`] or by
    /// `np.savez(path, obs=..., t_tra=..., episode=..., step=..., quad=..., gate=...)` with the
    /// dtypes of the [module](self) docs. Never panics on a damaged file.
    pub fn read_npz(path: &Path) -> Result<Self, DatasetError> {
        let io_err = |source| DatasetError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = fs::File::open(path).map_err(io_err)?;
        let archive_len = file.metadata().map_err(io_err)?.len();
        let zip =
            zip::ZipArchive::new(io::BufReader::new(file)).map_err(|e| DatasetError::Archive {
                path: path.to_path_buf(),
                message: e.to_string(),
            })?;
        let mut npz = Npz {
            path,
            zip,
            archive_len,
        };
        let obs = npz.array::<f32>("obs", "f4", Some(9), None)?;
        let rows = Some(obs.len() / 9);
        let data = Dataset {
            obs: in_rows(&obs),
            t_tra: npz.array("t_tra", "f4", None, rows)?,
            episode: npz.array("episode", "i8", None, rows)?,
            step: npz.array("step", "i8", None, rows)?,
            quad: in_rows(&npz.array("quad", "f8", Some(10), rows)?),
            gate: in_rows(&npz.array("gate", "f8", Some(2), rows)?),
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

/// Writes one `.npy` (header and little-endian data) to `w`.
pub(crate) fn write_npy<T, W>(
    w: &mut W,
    shape: &[u64],
    values: impl Iterator<Item = T>,
) -> io::Result<()>
where
    T: npyz::AutoSerialize,
    W: io::Write,
{
    let mut writer = npyz::WriteOptions::new()
        .default_dtype()
        .shape(shape)
        .writer(w)
        .begin_nd()?;
    writer.extend(values)?;
    writer.finish()
}

/// `C`-element rows of a flat, row-major vector whose length is a multiple of `C`.
fn in_rows<T: Copy, const C: usize>(flat: &[T]) -> Vec<[T; C]> {
    flat.chunks_exact(C)
        .map(|row| std::array::from_fn(|j| row[j]))
        .collect()
}

/// The numpy name of a dtype code (`"f4"` → `float32`).
fn numpy_name(code: &str) -> String {
    let kind = if code.starts_with('f') {
        "float"
    } else {
        "int"
    };
    format!("{kind}{}", 8 * code[1..].parse::<usize>().unwrap_or(0))
}

/// An open `.npz` archive being read.
pub(crate) struct Npz<'a, R: Read + io::Seek> {
    pub(crate) path: &'a Path,
    pub(crate) zip: zip::ZipArchive<R>,
    pub(crate) archive_len: u64,
}

impl<R: Read + io::Seek> Npz<'_, R> {
    /// Member `<name>.npy`, stored uncompressed, as values of dtype `code` (`"f4"`, `"i8"`,
    /// `"f8"`; either byte order, C or Fortran order) with shape `\[n\]` (`cols` `None`) or
    /// `\[n, cols\]`, and `n` equal to `rows` when that is given. Returns the values in C order.
    pub(crate) fn array<T: npyz::Deserialize + Copy>(
        &mut self,
        name: &'static str,
        code: &str,
        cols: Option<usize>,
        rows: Option<usize>,
    ) -> Result<Vec<T>, DatasetError> {
        let path = self.path;
        let bad = |message: String| DatasetError::Array {
            path: path.to_path_buf(),
            array: name,
            message,
        };
        let mut entry = match self.zip.by_name(&format!("{name}.npy")) {
            Ok(e) => e,
            Err(zip::result::ZipError::FileNotFound) => {
                return Err(DatasetError::MissingArray {
                    path: path.to_path_buf(),
                    array: name,
                })
            }
            Err(e) => return Err(bad(format!("cannot open the member: {e}"))),
        };
        if entry.compression() != CompressionMethod::Stored {
            return Err(bad(format!(
                "compressed ({}); only uncompressed .npz files (np.savez, not \
                 np.savez_compressed) can be read",
                entry.compression()
            )));
        }
        // A stored member cannot be larger than the archive holding it: checked before reading,
        // so a damaged size field cannot make us allocate.
        if entry.size() > self.archive_len {
            return Err(bad(format!(
                "claims {} bytes, more than the whole archive ({} bytes)",
                entry.size(),
                self.archive_len
            )));
        }
        let mut bytes = Vec::with_capacity(entry.size() as usize);
        (&mut entry)
            .take(self.archive_len)
            .read_to_end(&mut bytes)
            .map_err(|e| bad(format!("cannot read the member (damaged file?): {e}")))?;
        let (n, values) = decode_npy(&bytes, code, cols).map_err(bad)?;
        match rows {
            Some(rows) if rows != n => Err(bad(format!("has {n} rows but `obs` has {rows}"))),
            _ => Ok(values),
        }
    }
}

/// Decodes one `.npy` file with npyz: dtype `code` in either byte order, shape `\[n\]` or
/// `\[n, cols\]`, data exactly as long as the shape says; returns `n` and the values in C order.
/// [`guard_npy_header`] runs first.
fn decode_npy<T: npyz::Deserialize + Copy>(
    bytes: &[u8],
    code: &str,
    cols: Option<usize>,
) -> Result<(usize, Vec<T>), String> {
    guard_npy_header(bytes)?;
    let mut data = bytes;
    let header = npyz::NpyHeader::from_reader(&mut data)
        .map_err(|e| format!("not a .npy array (numpy's format): {e}"))?;
    let dtype = header.dtype();
    let expected_shape = match cols {
        None => "[n]".to_string(),
        Some(c) => format!("[n, {c}]"),
    };
    let numpy = numpy_name(code);
    if !matches!(&dtype, npyz::DType::Plain(t) if t.to_string().get(1..) == Some(code)) {
        return Err(format!(
            "dtype is {}, expected {numpy} ('<{code}') with shape {expected_shape} \
             (in numpy: `.astype(np.{numpy})`)",
            dtype.descr()
        ));
    }
    let shape = header.shape().to_vec();
    let (rows, ncols) = match (cols, shape.as_slice()) {
        (None, &[n]) => (n, 1),
        (Some(c), &[n, m]) if m == c as u64 => (n, m),
        _ => {
            return Err(format!(
                "shape is {shape:?}, expected {expected_shape} ({numpy})"
            ))
        }
    };
    let needed = (rows.checked_mul(ncols)).and_then(|k| k.checked_mul(size_of::<T>() as u64));
    if needed != Some(data.len() as u64) {
        return Err(format!(
            "shape {shape:?} needs {} bytes of data, the member holds {} (truncated or damaged)",
            needed.map_or("too many".to_string(), |b| b.to_string()),
            data.len()
        ));
    }
    let fortran = header.order() == npyz::Order::Fortran;
    let values: Vec<T> = npyz::NpyFile::with_header(header, data)
        .into_vec()
        .map_err(|e| format!("dtype {}: {e}", dtype.descr()))?;
    let (rows, ncols) = (rows as usize, ncols as usize);
    if fortran && ncols > 1 {
        // Column-major on disk: element (i, j) is at j·rows + i.
        let c_order = (0..rows * ncols)
            .map(|k| values[(k % ncols) * rows + k / ncols])
            .collect();
        return Ok((rows, c_order));
    }
    Ok((rows, values))
}

/// Checks a `.npy` file for what npyz's header reader leaves unchecked, before it runs: a
/// header length within [`MAX_HEADER_LEN`] and the file (npyz allocates whatever length it
/// reads), bracket nesting within [`MAX_HEADER_NESTING`] (its Python-literal parser takes time
/// exponential in the depth), and a shape whose element count fits in 64 bits (it multiplies
/// the dimensions unchecked, which panics where overflow checks are on). Magic string, version
/// and syntax are left to npyz.
fn guard_npy_header(bytes: &[u8]) -> Result<(), String> {
    use py_literal::Value;
    let (start, len) = match bytes {
        [0x93, b'N', b'U', b'M', b'P', b'Y', 1, _, a, b, ..] => {
            (10, u16::from_le_bytes([*a, *b]) as usize)
        }
        [0x93, b'N', b'U', b'M', b'P', b'Y', 2 | 3, _, a, b, c, d, ..] => {
            (12, u32::from_le_bytes([*a, *b, *c, *d]) as usize)
        }
        _ => return Ok(()),
    };
    if len > MAX_HEADER_LEN || bytes.len() < start + len {
        return Err(format!(
            "not a .npy array: header of {len} bytes, more than numpy's limit ({MAX_HEADER_LEN}) \
             or than the member holds"
        ));
    }
    let text = &bytes[start..start + len];
    let mut depth = 0usize;
    for &c in text {
        match c {
            b'(' | b'[' | b'{' => depth += 1,
            b')' | b']' | b'}' => depth = depth.saturating_sub(1),
            _ => {}
        }
        if depth > MAX_HEADER_NESTING {
            return Err(format!(
                "not a .npy array: header nests brackets more than {MAX_HEADER_NESTING} deep"
            ));
        }
    }
    // The text npyz parses: without one trailing newline.
    let text = text.strip_suffix(b"\n").unwrap_or(text);
    let Ok(Value::Dict(items)) = std::str::from_utf8(text).unwrap_or("").parse() else {
        return Ok(());
    };
    for (key, value) in &items {
        let (Value::String(k), Value::Tuple(dims) | Value::List(dims)) = (key, value) else {
            continue;
        };
        // Every partial product of the non-zero dimensions fits if their product does.
        let count = dims.iter().try_fold(1u64, |acc, d| match d {
            Value::Integer(i) => match u64::try_from(i) {
                Ok(0) | Err(_) => Some(acc), // npyz refuses a negative or a huge dimension
                Ok(d) => acc.checked_mul(d),
            },
            _ => Some(acc),
        });
        if k == "shape" && count.is_none() {
            return Err(format!("shape {value} needs too many bytes"));
        }
    }
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::learn::scratch_dir;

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
