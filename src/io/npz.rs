//! The `.npz` codec: numpy's `savez` format (a zip of `.npy` arrays, stored uncompressed),
//! written deterministically and read defensively (a damaged or hostile file is an error, never
//! a panic, a hang or a huge allocation). The datasets of `learn` are its users.

use npyz::WriterBuilder;
use std::io::{self, Cursor, Read};
use std::path::Path;
use zip::write::SimpleFileOptions;
use zip::CompressionMethod;

/// Longest `.npy` header read: numpy's own limit (`max_header_size`); numpy writes 128 bytes.
pub(crate) const MAX_HEADER_LEN: usize = 10_000;
/// Deepest bracket nesting read in a `.npy` header; numpy's `{…, 'shape': (n, 9), }` has 2.
const MAX_HEADER_NESTING: usize = 4;

/// Why an `.npz` could not be read: the caller adds the file's name.
#[derive(Debug)]
pub(crate) enum NpzError {
    /// The file could not be opened or read.
    Io(io::Error),
    /// Not a readable zip archive.
    Archive(String),
    /// Member `<name>.npy` is missing.
    Missing(&'static str),
    /// Member `<name>.npy` is wrong (damaged, dtype, shape, rows).
    Array(&'static str, String),
}

/// An `.npz` being written in memory: members in the order added, each stored uncompressed
/// with the zip format's default timestamp, so equal arrays give identical bytes.
pub(crate) struct NpzWriter {
    zip: zip::ZipWriter<Cursor<Vec<u8>>>,
}

impl NpzWriter {
    pub(crate) fn new() -> Self {
        Self {
            zip: zip::ZipWriter::new(Cursor::new(Vec::new())),
        }
    }

    /// Adds member `<name>.npy` of `shape` (row-major `values`).
    pub(crate) fn array<T: npyz::AutoSerialize>(
        &mut self,
        name: &str,
        shape: &[u64],
        values: impl Iterator<Item = T>,
    ) -> io::Result<()> {
        let options = SimpleFileOptions::default().compression_method(CompressionMethod::Stored);
        self.zip
            .start_file(format!("{name}.npy"), options)
            .map_err(io::Error::other)?;
        write_npy(&mut self.zip, shape, values)
    }

    /// The archive's bytes.
    pub(crate) fn finish(self) -> io::Result<Vec<u8>> {
        Ok(self.zip.finish().map_err(io::Error::other)?.into_inner())
    }
}

/// An `.npz` file open for reading.
pub(crate) struct NpzReader {
    zip: zip::ZipArchive<io::BufReader<std::fs::File>>,
    archive_len: u64,
}

impl NpzReader {
    /// Opens `path` as a zip archive.
    pub(crate) fn open(path: &Path) -> Result<Self, NpzError> {
        let file = std::fs::File::open(path).map_err(NpzError::Io)?;
        let archive_len = file.metadata().map_err(NpzError::Io)?.len();
        let zip = zip::ZipArchive::new(io::BufReader::new(file))
            .map_err(|e| NpzError::Archive(e.to_string()))?;
        Ok(Self { zip, archive_len })
    }

    /// Whether the archive holds member `<name>.npy`.
    pub(crate) fn has(&self, name: &str) -> bool {
        self.zip.index_for_name(&format!("{name}.npy")).is_some()
    }

    /// The shape member `<name>.npy` declares (only its header is read), for a reader that
    /// takes the number of columns from the file.
    pub(crate) fn shape(&mut self, name: &'static str) -> Result<Vec<u64>, NpzError> {
        let bytes = self.member(name)?;
        let bad = |message: String| NpzError::Array(name, message);
        guard_npy_header(&bytes).map_err(bad)?;
        let header = npyz::NpyHeader::from_reader(&mut &bytes[..])
            .map_err(|e| bad(format!("not a .npy array (numpy's format): {e}")))?;
        Ok(header.shape().to_vec())
    }

    /// Member `<name>.npy`, stored uncompressed, as values of dtype `code` (`"f4"`, `"i8"`,
    /// `"f8"`; either byte order, C or Fortran order) with shape `\[n\]` (`cols` `None`) or
    /// `\[n, cols\]`, and `n` equal to `rows` when that is given. Returns the values in C order.
    pub(crate) fn array<T: npyz::Deserialize + Copy>(
        &mut self,
        name: &'static str,
        code: &str,
        cols: Option<usize>,
        rows: Option<usize>,
    ) -> Result<Vec<T>, NpzError> {
        let bytes = self.member(name)?;
        let bad = |message: String| NpzError::Array(name, message);
        let (n, values) = decode_npy(&bytes, code, cols).map_err(bad)?;
        match rows {
            Some(rows) if rows != n => Err(bad(format!("has {n} rows but `obs` has {rows}"))),
            _ => Ok(values),
        }
    }

    /// The bytes of member `<name>.npy`, which must be stored uncompressed.
    fn member(&mut self, name: &'static str) -> Result<Vec<u8>, NpzError> {
        let bad = |message: String| NpzError::Array(name, message);
        let mut entry = match self.zip.by_name(&format!("{name}.npy")) {
            Ok(e) => e,
            Err(zip::result::ZipError::FileNotFound) => return Err(NpzError::Missing(name)),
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
        Ok(bytes)
    }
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

/// The numpy name of a dtype code (`"f4"` → `float32`).
fn numpy_name(code: &str) -> String {
    let kind = if code.starts_with('f') {
        "float"
    } else {
        "int"
    };
    format!("{kind}{}", 8 * code[1..].parse::<usize>().unwrap_or(0))
}

/// Decodes one `.npy` file with npyz: dtype `code` in either byte order, shape `\[n\]` or
/// `\[n, cols\]`, data exactly as long as the shape says; returns `n` and the values in C order.
/// [`guard_npy_header`] runs first.
pub(crate) fn decode_npy<T: npyz::Deserialize + Copy>(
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
