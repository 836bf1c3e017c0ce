//! An ensemble checkpoint's tensors across files, so that no file passes the repository's
//! limit on a checkpoint file ([`MAX_FILE_BYTES`]).
//!
//! Why: one member of the shipped architecture is about 2.1 MB, so five members in one file
//! would be 10.4 MB. The first file (the one every command is given) holds the word-match
//! head and the first members; each further file, a shard, holds whole members
//! (`<stem>.shard<k>.safetensors` beside it). The JSON lists the shards with their sha256,
//! which is checked when they are read, so that a shard from another ensemble cannot
//! silently change the scores. An ensemble that fits in one file has no shards, and its
//! JSON no `shards` field.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::ensemble::{member_of, EnsembleMeta, ENSEMBLE_FORMAT};
use crate::model::{read_checkpoint, write_checkpoint_files};
use crate::CompatError;

/// The repository's limit on one checkpoint file (`models/README.md`), in bytes.
pub const MAX_FILE_BYTES: usize = 10_000_000;

/// What a tensor's entry in a safetensors header is allowed, on top of its data, when the
/// files are cut (the entries of the shipped members are under 100 bytes).
const HEADER_BYTES_PER_TENSOR: usize = 256;

/// A file beside an ensemble's weights that holds some of its members' tensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardMeta {
    /// Its file name, in the directory of the ensemble's first file.
    pub file: String,
    /// Its sha256, checked when it is read.
    pub sha256: String,
}

/// The paths of the shards `meta` lists, beside `weights`.
pub fn shard_paths(weights: &Path, meta: &EnsembleMeta) -> Vec<PathBuf> {
    let dir = weights.parent().unwrap_or(Path::new(""));
    meta.shards.iter().map(|s| dir.join(&s.file)).collect()
}

/// Reads an ensemble checkpoint: its JSON and the tensors of its first file and of every
/// shard. Every problem is an error naming the file.
pub(crate) fn read_ensemble(
    weights: &Path,
) -> Result<(EnsembleMeta, HashMap<String, Tensor>), CompatError> {
    let (meta, mut tensors) = read_checkpoint::<EnsembleMeta>(weights, ENSEMBLE_FORMAT)?;
    for (shard, path) in meta.shards.iter().zip(shard_paths(weights, &meta)) {
        let err = |msg: String| CompatError::Checkpoint {
            path: path.display().to_string(),
            msg,
        };
        if Path::new(&shard.file).file_name() != Some(std::ffi::OsStr::new(&shard.file)) {
            return Err(CompatError::Checkpoint {
                path: weights.with_extension("json").display().to_string(),
                msg: format!("lists shard {:?}, which is not a file name", shard.file),
            });
        }
        if !path.is_file() {
            return Err(err(format!(
                "no such file (a shard of {}: copy it with the ensemble)",
                weights.display()
            )));
        }
        // One read for both the hash and the tensors.
        let bytes = std::fs::read(&path).map_err(|e| CompatError::io(&path, e))?;
        let sha256 = r2r::manifest::sha256_bytes(&bytes);
        if sha256 != shard.sha256 {
            return Err(err(format!(
                "sha256 {sha256}, but {} lists {}: a shard of another ensemble",
                weights.with_extension("json").display(),
                shard.sha256
            )));
        }
        let part = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)
            .map_err(|e| err(format!("unreadable ({e})")))?;
        agents::nn::check_finite(&part).map_err(err)?;
        for (name, t) in part {
            if tensors.insert(name.clone(), t).is_some() {
                return Err(err(format!(
                    "holds tensor {name}, which an earlier file has"
                )));
            }
        }
    }
    Ok((meta, tensors))
}

/// Writes an ensemble checkpoint at `out` (its JSON beside it): the tensors that belong to
/// no member and the first members in `out`, the rest in shards of whole members, each file
/// under `limit` bytes where a member fits in one. Shards are written first, each whole and
/// then renamed, and the JSON last, so that a crash leaves no JSON naming missing files.
pub(crate) fn write_ensemble(
    out: &Path,
    mut meta: EnsembleMeta,
    tensors: HashMap<String, Tensor>,
    limit: usize,
) -> Result<EnsembleMeta, CompatError> {
    let size = |t: &Tensor| t.elem_count() * t.dtype().size_in_bytes() + HEADER_BYTES_PER_TENSOR;
    let mut first = HashMap::new();
    let mut members: BTreeMap<usize, HashMap<String, Tensor>> = BTreeMap::new();
    for (name, t) in tensors {
        match member_of(&name) {
            Some((i, _)) => members.entry(i).or_default().insert(name, t),
            None => first.insert(name, t),
        };
    }
    // Bytes in the last file so far.
    let mut last_bytes: usize = first.values().map(size).sum();
    let mut files = vec![first];
    for group in members.into_values() {
        let bytes: usize = group.values().map(size).sum();
        match files.last_mut() {
            Some(file) if file.is_empty() || last_bytes + bytes <= limit => {
                file.extend(group);
                last_bytes += bytes;
            }
            _ => {
                files.push(group);
                last_bytes = bytes;
            }
        }
    }
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let dir = out.parent().unwrap_or(Path::new(""));
    let mut files = files.into_iter();
    let head = files.next().unwrap_or_default();
    meta.shards.clear();
    for (k, part) in (1..).zip(files) {
        if k == 1 && !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir).map_err(|e| CompatError::io(dir, e))?;
        }
        let file = format!("{stem}.shard{k}.safetensors");
        let path = dir.join(&file);
        r2r::fs::write_atomic_with(&path, |tmp| {
            candle_core::safetensors::save(&part, tmp).map_err(std::io::Error::other)
        })
        .map_err(|e| CompatError::io(&path, e))?;
        let sha256 = r2r::manifest::sha256_file(&path).map_err(|e| CompatError::io(&path, e))?;
        meta.shards.push(ShardMeta { file, sha256 });
    }
    write_checkpoint_files(out, &meta, |tmp| candle_core::safetensors::save(&head, tmp))?;
    Ok(meta)
}
