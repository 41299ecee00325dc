//! The one policy file: safetensors holding, as little-endian f32, the state dict of PyTorch's
//! `nn.Sequential(nn.Linear(9·m, h1), nn.ReLU(), nn.Linear(h1, h2), nn.ReLU(),
//! nn.Linear(h2, m))` — `0.weight` `[h1, 9·m]`, `0.bias`, `2.weight` `[h2, h1]`, `2.bias`,
//! `4.weight` `[m, h2]`, `4.bias` `[m]` (weights `[out, in]`, `y = x Wᵀ + b`) — and the
//! normalisation `input_mean`, `input_std` `[9·m]`, `output_mean`, `output_std` `[m]`, for any
//! number `m` of gates ahead (`m = 1`: the single gate's `9 → 32 → 32 → 1`). String metadata
//! names the architecture and, for a track policy, the track and its training record.
//!
//! The header is written with its keys sorted, so equal policies are equal files.

use std::collections::{BTreeMap, HashMap};

/// The tensor names of the file, layers first, in file order.
pub const TENSOR_NAMES: [&str; 10] = [
    "0.weight",
    "0.bias",
    "2.weight",
    "2.bias",
    "4.weight",
    "4.bias",
    "input_mean",
    "input_std",
    "output_mean",
    "output_std",
];

/// The metadata key of the architecture's description.
pub const ARCH_KEY: &str = "highmpc.architecture";
/// The metadata key of the track a policy was trained for (absent: the single gate).
pub const TRACK_KEY: &str = "highmpc.track";
/// The metadata key of a track policy's training record (JSON).
pub const RECORD_KEY: &str = "highmpc.record";

/// The architecture's description for `n_in` inputs, hidden widths `h` and `m` outputs, as
/// the metadata records it (`mlp 9-32-32-1 relu (torch nn.Sequential 0,2,4)` for one gate).
pub fn architecture(n_in: usize, h: [usize; 2], m: usize) -> String {
    format!(
        "mlp {n_in}-{}-{}-{m} relu (torch nn.Sequential 0,2,4)",
        h[0], h[1]
    )
}

/// A policy's tensors: three layers (weights row-major `[out, in]`, biases) and the
/// normalisation, with the file's metadata.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicyTensors {
    /// `(weights, biases)` of layers 0, 2 and 4, input to output.
    pub layers: Vec<(Vec<f32>, Vec<f32>)>,
    /// Per-input mean.
    pub input_mean: Vec<f32>,
    /// Per-input standard deviation (positive).
    pub input_std: Vec<f32>,
    /// Per-output mean.
    pub output_mean: Vec<f32>,
    /// Per-output standard deviation (positive).
    pub output_std: Vec<f32>,
    /// String metadata (the architecture under [`ARCH_KEY`], and what the writer adds).
    pub metadata: BTreeMap<String, String>,
}

/// Why a policy file was rejected: the tensor concerned (if one) and what is wrong.
#[derive(Clone, Debug, PartialEq)]
pub struct FileError {
    /// The tensor, or `None` for the file as a whole.
    pub tensor: Option<String>,
    /// What is wrong, and what was expected.
    pub message: String,
}

impl FileError {
    pub(crate) fn file(message: String) -> Self {
        Self {
            tensor: None,
            message,
        }
    }

    pub(crate) fn tensor(name: &str, message: String) -> Self {
        Self {
            tensor: Some(name.to_string()),
            message,
        }
    }
}

impl PolicyTensors {
    /// Inputs `n_in` (the first layer's width in).
    pub fn inputs(&self) -> usize {
        self.input_mean.len()
    }

    /// Outputs `m`.
    pub fn outputs(&self) -> usize {
        self.output_mean.len()
    }

    /// The shape of each tensor of [`TENSOR_NAMES`], from the layers' sizes.
    pub fn shapes(&self) -> Vec<Vec<usize>> {
        let mut shapes = Vec::new();
        let mut n_in = self.inputs();
        for (_, b) in &self.layers {
            shapes.push(vec![b.len(), n_in]);
            shapes.push(vec![b.len()]);
            n_in = b.len();
        }
        let (i, o) = (self.inputs(), self.outputs());
        shapes.extend([vec![i], vec![i], vec![o], vec![o]]);
        shapes
    }

    /// Each tensor in file order: (name, values).
    fn values(&self) -> Vec<(&'static str, &[f32])> {
        let mut v: Vec<&[f32]> = Vec::new();
        for (w, b) in &self.layers {
            v.push(w);
            v.push(b);
        }
        v.extend([
            self.input_mean.as_slice(),
            &self.input_std,
            &self.output_mean,
            &self.output_std,
        ]);
        TENSOR_NAMES.into_iter().zip(v).collect()
    }

    /// Checks sizes (three layers chaining from `n_in` inputs to `m` outputs), finiteness and
    /// positive deviations.
    pub fn check(&self) -> Result<(), FileError> {
        if self.layers.len() != 3 {
            return Err(FileError::file(format!(
                "{} layers, expected 3",
                self.layers.len()
            )));
        }
        let shapes = self.shapes();
        let last = self.layers[2].1.len();
        if last != self.outputs() || self.input_std.len() != self.inputs() {
            return Err(FileError::file(format!(
                "the normalisation has {} inputs and {} outputs; the network {} and {last}",
                self.inputs(),
                self.outputs(),
                self.inputs()
            )));
        }
        for ((name, v), shape) in self.values().into_iter().zip(&shapes) {
            let len: usize = shape.iter().product();
            if v.len() != len {
                let message = format!("has {} values, expected {len} ({shape:?})", v.len());
                return Err(FileError::tensor(name, message));
            }
            if let Some(k) = v.iter().position(|x| !x.is_finite()) {
                let message = format!("value {} at flat index {k} is not finite", v[k]);
                return Err(FileError::tensor(name, message));
            }
            if name.ends_with("_std") {
                if let Some(k) = v.iter().position(|&x| x <= 0.0) {
                    let message = format!("value {} at index {k} is not positive", v[k]);
                    return Err(FileError::tensor(name, message));
                }
            }
        }
        Ok(())
    }

    /// The file's bytes (after [`PolicyTensors::check`]).
    pub fn encode(&self) -> Result<Vec<u8>, FileError> {
        self.check()?;
        let bytes: Vec<(&str, Vec<usize>, Vec<u8>)> = self
            .values()
            .into_iter()
            .zip(self.shapes())
            .map(|((name, v), shape)| {
                (
                    name,
                    shape,
                    v.iter().flat_map(|x| x.to_le_bytes()).collect(),
                )
            })
            .collect();
        let views = bytes
            .iter()
            .map(|(name, shape, b)| {
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), b)
                    .map(|v| (name.to_string(), v))
            })
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| FileError::file(format!("cannot build tensors: {e}")))?;
        let mut metadata: HashMap<String, String> = self.metadata.clone().into_iter().collect();
        metadata.insert("format".into(), "pt".into());
        let st = safetensors::serialize(views, Some(metadata))
            .map_err(|e| FileError::file(format!("cannot serialise: {e}")))?;
        sorted_header(&st).map_err(|e| FileError::file(format!("cannot serialise: {e}")))
    }

    /// Reads the file's bytes: exactly the ten tensors of [`TENSOR_NAMES`], F32, of chaining
    /// shapes, finite, with positive deviations.
    pub fn decode(bytes: &[u8]) -> Result<Self, FileError> {
        let names = TENSOR_NAMES.join(", ");
        let not_safetensors = |e: safetensors::SafeTensorError| {
            FileError::file(format!(
                "not a safetensors file, or a damaged one ({e}); a policy is the safetensors \
                 file `highmpc train` writes, with the f32 tensors {names}"
            ))
        };
        let st = safetensors::SafeTensors::deserialize(bytes).map_err(not_safetensors)?;
        let (_, meta) = safetensors::SafeTensors::read_metadata(bytes).map_err(not_safetensors)?;
        let mut found: Vec<&str> = st.names();
        found.sort_unstable();
        if let Some(extra) = found.iter().find(|n| !TENSOR_NAMES.contains(n)) {
            let message = format!(
                "unexpected tensor: the file holds another architecture (expected {names})"
            );
            return Err(FileError::tensor(extra, message));
        }
        let metadata = meta
            .metadata()
            .clone()
            .unwrap_or_default()
            .into_iter()
            .filter(|(k, _)| k != "format")
            .collect();
        Self::from_named(
            |name| {
                let view = st.tensor(name).map_err(|_| {
                    FileError::tensor(name, format!("is missing (a policy holds {names})"))
                })?;
                if view.dtype() != safetensors::Dtype::F32 {
                    let message = format!("dtype is {:?}, expected F32", view.dtype());
                    return Err(FileError::tensor(name, message));
                }
                let v = view
                    .data()
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect();
                Ok((view.shape().to_vec(), v))
            },
            metadata,
        )
    }

    /// A policy from its ten tensors by name (`get` gives each one's shape and row-major
    /// values; a scalar's shape may be `[]`): the shapes must chain as PyTorch's layers do,
    /// then [`PolicyTensors::check`].
    pub fn from_named(
        mut get: impl FnMut(&'static str) -> Result<(Vec<usize>, Vec<f32>), FileError>,
        metadata: BTreeMap<String, String>,
    ) -> Result<Self, FileError> {
        let mut shapes = Vec::new();
        let mut values = Vec::new();
        for name in TENSOR_NAMES {
            let (shape, v) = get(name)?;
            shapes.push(if shape.is_empty() { vec![1] } else { shape });
            values.push(v);
        }
        let mut it = values.into_iter();
        let mut next = || it.next().unwrap_or_default();
        let layers = (0..3).map(|_| (next(), next())).collect();
        let p = Self {
            layers,
            input_mean: next(),
            input_std: next(),
            output_mean: next(),
            output_std: next(),
            metadata,
        };
        // The given shapes must be the ones the sizes imply (a transposed weight is wrong).
        for ((name, got), want) in TENSOR_NAMES.iter().zip(&shapes).zip(p.shapes()) {
            if *got != want {
                let message = format!("shape is {got:?}, expected {want:?}");
                return Err(FileError::tensor(name, message));
            }
        }
        p.check()?;
        Ok(p)
    }
}

/// The safetensors bytes with the header's keys in sorted order. `safetensors::serialize` writes
/// the metadata map in a `HashMap`'s iteration order, which differs from process to process, so
/// the same weights would give different files; sorted, equal policies are equal files.
pub(crate) fn sorted_header(bytes: &[u8]) -> Result<Vec<u8>, String> {
    let n = bytes
        .get(..8)
        .map(|b| u64::from_le_bytes(b.try_into().unwrap_or_default()) as usize)
        .ok_or("no header")?;
    let header = bytes.get(8..8 + n).ok_or("header out of range")?;
    // serde_json's map is ordered by key (no `preserve_order`): re-encoding sorts.
    let value: serde_json::Value = serde_json::from_slice(header).map_err(|e| e.to_string())?;
    let mut text = serde_json::to_vec(&value).map_err(|e| e.to_string())?;
    // Pad with spaces to the 8-byte alignment safetensors itself keeps.
    while text.len() % 8 != 0 {
        text.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + text.len() + bytes.len() - 8 - n);
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(&text);
    out.extend_from_slice(&bytes[8 + n..]);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy(m: usize) -> PolicyTensors {
        let n_in = 9 * m;
        let ramp = |n: usize, s: f32| (0..n).map(|i| s * (i as f32 - n as f32 / 2.0)).collect();
        PolicyTensors {
            layers: vec![
                (ramp(32 * n_in, 0.01), ramp(32, 0.1)),
                (ramp(32 * 32, 0.003), ramp(32, 0.05)),
                (ramp(m * 32, 0.02), ramp(m, 0.2)),
            ],
            input_mean: ramp(n_in, 0.3),
            input_std: vec![0.5; n_in],
            output_mean: vec![1.2; m],
            output_std: vec![0.4; m],
            metadata: BTreeMap::from([(ARCH_KEY.into(), architecture(n_in, [32, 32], m))]),
        }
    }

    #[test]
    fn any_number_of_gates_round_trips_bit_for_bit_and_the_bytes_are_deterministic() {
        for m in [1, 2, 3] {
            let p = policy(m);
            let bytes = p.encode().unwrap();
            assert_eq!(bytes, p.encode().unwrap());
            assert_eq!(PolicyTensors::decode(&bytes).unwrap(), p);
        }
    }

    #[test]
    fn bad_tensors_are_named() {
        let mut p = policy(2);
        p.input_std[3] = 0.0;
        assert_eq!(p.encode().unwrap_err().tensor.as_deref(), Some("input_std"));
        let mut p = policy(2);
        p.layers[1].0.pop();
        assert_eq!(p.encode().unwrap_err().tensor.as_deref(), Some("2.weight"));
        let mut p = policy(1);
        p.layers[0].1[0] = f32::NAN;
        assert_eq!(p.encode().unwrap_err().tensor.as_deref(), Some("0.bias"));
        assert!(PolicyTensors::decode(b"{\"not\": \"safetensors\"}").is_err());
    }
}
