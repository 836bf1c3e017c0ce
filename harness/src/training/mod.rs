//! Training every shipped model: one runner per model ([`follower`], [`compat`] and its
//! [`word_match`] head, [`structure_gen`], [`view_gen`]: its loop, validation, resume where
//! it has one, log and record), which the `vln-bench train …` commands call; and what every
//! record holds beside the checkpoint it describes — the command line as users call it, the
//! checksum of the data manifest (and of other inputs such as the tokenizer), the thread
//! count and the wall time.

pub mod compat;
pub mod follower;
pub mod structure_gen;
pub mod view_gen;
pub mod word_match;

use std::fs::File;
use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Context};

use r2r::manifest::sha256_file;
use r2r::DataDir;
use serde_json::{Map, Value};

/// What a record says of the structure layer a model was trained on: the annotations alone
/// (`--annotations-only`, the panoramas of before observations v2) or with the detections.
pub fn structure_record(annotations_only: bool) -> &'static str {
    if annotations_only {
        "annotations only (before observations v2)"
    } else {
        "annotations and detections (observations v2)"
    }
}

/// A training run, from its start.
#[derive(Debug, Clone)]
pub struct TrainingRun {
    start: Instant,
    command: String,
    data_manifest_sha256: Option<String>,
}

impl TrainingRun {
    /// Starts the clock and reads what the record needs of the data directory.
    pub fn start(data: &DataDir) -> Self {
        TrainingRun {
            start: Instant::now(),
            command: command_line(),
            data_manifest_sha256: sha256_of(&data.manifest_file()),
        }
    }

    /// The command line, `vln-bench …` whatever copy of the binary ran.
    pub fn command(&self) -> &str {
        &self.command
    }

    /// Seconds since the start.
    pub fn elapsed_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// The facts every record holds: `command`, `data_manifest_sha256`, `threads` and
    /// `matmul_l1d` (see [`matmul_l1d`]), to merge into a record's JSON object.
    pub fn facts(&self) -> Map<String, Value> {
        let mut m = Map::new();
        m.insert("command".into(), Value::from(self.command.clone()));
        m.insert(
            "data_manifest_sha256".into(),
            self.data_manifest_sha256
                .clone()
                .map_or(Value::Null, Value::from),
        );
        m.insert("threads".into(), Value::from(rayon::current_num_threads()));
        m.insert("matmul_l1d".into(), Value::from(matmul_l1d()));
        m
    }
}

/// The L1 data cache as the matrix products see it, e.g. "48 KiB, 12-way".
///
/// gemm (under candle) sizes the depth blocks of a product from it, so a long sum over
/// the depth is added in an order that follows this cache: two machines whose L1d reads
/// the same give a training run's checkpoint to the bit (the thread count does not
/// matter), while others differ in the last bits, which training then grows.
pub fn matmul_l1d() -> String {
    let l1 = gemm_common::cache::CACHE_INFO[0];
    format!("{} KiB, {}-way", l1.cache_bytes / 1024, l1.associativity)
}

/// The program's command line as users call it: `vln-bench` and the arguments.
pub fn command_line() -> String {
    std::iter::once("vln-bench".to_string())
        .chain(std::env::args().skip(1))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The sha256 of a file, if it can be read.
pub fn sha256_of(path: &Path) -> Option<String> {
    if path.is_file() {
        sha256_file(path).ok()
    } else {
        None
    }
}

/// Merges `facts` into the JSON object `record` (a record's own keys win).
pub fn with_facts(mut record: Value, facts: Map<String, Value>) -> Value {
    if let Value::Object(obj) = &mut record {
        for (k, v) in facts {
            obj.entry(k).or_insert(v);
        }
    }
    record
}

/// Opens a training log for writing (from its end when `append`, else emptied), refusing a
/// file that this program's stdout or stderr already writes to: with `train … > x.log` and
/// the log at `x.log`, the two would write over each other from their own offsets and leave
/// neither whole.
pub fn open_log(path: &Path, append: bool) -> anyhow::Result<File> {
    if let Some(stream) = std_stream_writing_to(path) {
        bail!(
            "the log {} is the file {stream} is redirected to: the two would overwrite each other; redirect {stream} elsewhere or give the log another path with --log",
            path.display()
        );
    }
    std::fs::OpenOptions::new()
        .create(true)
        .write(true)
        .append(append)
        .truncate(!append)
        .open(path)
        .with_context(|| format!("cannot write {}", path.display()))
}

/// `"stdout"` or `"stderr"` if that stream goes to the regular file at `path`.
#[cfg(unix)]
fn std_stream_writing_to(path: &Path) -> Option<&'static str> {
    use std::os::fd::AsFd;
    use std::os::unix::fs::MetadataExt;
    let target = std::fs::metadata(path).ok().filter(|m| m.is_file())?;
    let same = |fd: std::os::fd::BorrowedFd<'_>| {
        fd.try_clone_to_owned()
            .ok()
            .and_then(|fd| File::from(fd).metadata().ok())
            .is_some_and(|m| m.dev() == target.dev() && m.ino() == target.ino())
    };
    if same(std::io::stdout().as_fd()) {
        Some("stdout")
    } else if same(std::io::stderr().as_fd()) {
        Some("stderr")
    } else {
        None
    }
}

#[cfg(not(unix))]
fn std_stream_writing_to(_path: &Path) -> Option<&'static str> {
    None
}
