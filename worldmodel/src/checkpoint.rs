//! The file format both generators share: one safetensors file holding each training
//! stage's weights under the stage's prefix (`teacher_forcing/…`, `recurrent/…`) and the
//! model's settings as JSON strings in the metadata, written with sorted keys so that the
//! same weights always give the same bytes.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use crate::structure_gen::Stage;
use crate::WorldModelError;

/// Weights by tensor name.
pub type Weights = HashMap<String, Tensor>;

/// What a staged checkpoint holds: its metadata and each stage's weights.
pub struct Staged {
    /// The metadata's entries.
    pub metadata: HashMap<String, String>,
    /// Weights by stage.
    pub stages: HashMap<Stage, Weights>,
}

fn bad(path: &Path, msg: String) -> WorldModelError {
    WorldModelError::Checkpoint {
        path: path.to_path_buf(),
        msg,
    }
}

/// Writes the stages' weights (names sorted) and `metadata`, whole, then renamed.
pub fn write_staged(
    path: &Path,
    metadata: HashMap<String, String>,
    stages: &[(Stage, &Weights)],
) -> Result<(), WorldModelError> {
    let mut named: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for (stage, weights) in stages {
        let mut names: Vec<&String> = weights.keys().collect();
        names.sort();
        for name in names {
            let t = &weights[name];
            let data = t.flatten_all()?.to_vec1::<f32>()?;
            named.push((
                format!("{}/{name}", stage.prefix()),
                t.dims().to_vec(),
                data.iter().flat_map(|v| v.to_le_bytes()).collect(),
            ));
        }
    }
    let views = named
        .iter()
        .map(|(n, shape, bytes)| {
            TensorView::new(Dtype::F32, shape.clone(), bytes)
                .map(|v| (n.clone(), v))
                .map_err(|e| bad(path, e.to_string()))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let bytes = safetensors::tensor::serialize(views, Some(metadata))
        .map_err(|e| bad(path, e.to_string()))?;
    let bytes = sorted_header(bytes).map_err(|e| bad(path, e))?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| bad(path, format!("cannot create {}: {e}", dir.display())))?;
    }
    r2r::fs::write_atomic(path, &bytes).map_err(|e| bad(path, format!("cannot write: {e}")))
}

/// Rewrites a safetensors file's header with its keys (and the metadata's) in sorted
/// order: the crate writes its metadata map in hash order, which differs between runs. The
/// tensor offsets are relative to the data, so only the header's length changes.
fn sorted_header(bytes: Vec<u8>) -> Result<Vec<u8>, String> {
    let len_bytes: [u8; 8] = bytes
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .ok_or("a serialized checkpoint without a header")?;
    let len = usize::try_from(u64::from_le_bytes(len_bytes)).map_err(|e| e.to_string())?;
    let end = 8usize
        .checked_add(len)
        .ok_or("a header length out of range")?;
    let header: serde_json::Value = bytes
        .get(8..end)
        .ok_or("a header longer than the file")
        .and_then(|h| serde_json::from_slice(h).map_err(|_| "a header that is not JSON"))?;
    let mut text = header.to_string().into_bytes();
    // Safetensors pads the header with spaces so that the data stays 8-byte aligned.
    while !text.len().is_multiple_of(8) {
        text.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + text.len() + bytes.len() - end);
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(&text);
    out.extend_from_slice(bytes.get(end..).unwrap_or_default());
    Ok(out)
}

/// Reads a staged checkpoint; every problem (missing, truncated, a tensor of no stage or
/// not F32, a non-finite weight) is an error naming the file.
pub fn read_staged(path: &Path) -> Result<Staged, WorldModelError> {
    let bytes = std::fs::read(path).map_err(|e| bad(path, format!("cannot read: {e}")))?;
    let (_, header) = SafeTensors::read_metadata(&bytes)
        .map_err(|e| bad(path, format!("not a safetensors file or truncated ({e})")))?;
    let metadata = header.metadata().clone().unwrap_or_default();
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| bad(path, format!("not a safetensors file or truncated ({e})")))?;
    let mut stages: HashMap<Stage, Weights> = HashMap::new();
    for (name, view) in st.tensors() {
        let stage = name.split_once('/').and_then(|(prefix, rest)| {
            Stage::ALL
                .into_iter()
                .find(|s| s.prefix() == prefix)
                .map(|s| (s, rest))
        });
        let Some((stage, rest)) = stage else {
            return Err(bad(path, format!("unexpected tensor {name}")));
        };
        if view.dtype() != Dtype::F32 {
            return Err(bad(
                path,
                format!("tensor {name} is {:?}, expected F32", view.dtype()),
            ));
        }
        let data: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let t = Tensor::from_vec(data, view.shape(), &Device::Cpu)
            .map_err(|e| bad(path, format!("tensor {name}: {e}")))?;
        stages.entry(stage).or_default().insert(rest.to_string(), t);
    }
    for (stage, weights) in &stages {
        agents::nn::check_finite(weights)
            .map_err(|m| bad(path, format!("{}: {m}", stage.prefix())))?;
    }
    Ok(Staged { metadata, stages })
}

/// A JSON setting of the metadata, parsed; `what` names it in the error.
pub fn setting<T: serde::de::DeserializeOwned>(
    path: &Path,
    metadata: &HashMap<String, String>,
    key: &str,
    what: &str,
) -> Result<T, WorldModelError> {
    let text = metadata
        .get(key)
        .ok_or_else(|| bad(path, format!("no {what} in its metadata")))?;
    serde_json::from_str(text).map_err(|e| bad(path, format!("bad {what}: {e}")))
}
