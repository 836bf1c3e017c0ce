//! The options that several commands share, declared once and typed; a command flattens
//! them into its own arguments (`#[command(flatten)]`) and, where its flag means something
//! more particular, says so in its own help text (`mut_arg`).

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use harness::report::Format;
use harness::world_eval::DEFAULT_CHECKPOINT;
use r2r::episode_file::SplitArg;
use r2r::observation::fixed::ObservationKind;
use r2r::{DataDir, Dataset, NavGraph, Split};

/// Options every subcommand takes.
#[derive(Debug, Clone, clap::Args)]
pub struct Globals {
    /// The data directory [default: $VLN_BENCH_DATA, else ./data, else the per-user cache
    /// (~/.cache/vln-bench/data on Linux), filled on first use from the pinned sources]
    #[arg(long, global = true, value_name = "DIR")]
    pub data_dir: Option<PathBuf>,
    /// Print the wall time on stderr: in all, and of each phase where the command has them
    #[arg(long, global = true)]
    pub timing: bool,
}

impl Globals {
    /// The data directory chosen by `--data-dir`, `$VLN_BENCH_DATA` or `./data`, else the
    /// per-user cache, filled first if it is not yet complete.
    pub fn data(&self) -> Result<DataDir> {
        harness::fetch::data_dir_or_fetch(self.data_dir.as_deref())
    }
}

/// `--split`, a split with gold paths or an episode file.
#[derive(Debug, Clone, clap::Args)]
pub struct GoldSplit {
    /// The episodes: train, val_seen, val_unseen, or an R2R-format episode file (a file
    /// named like a split is given with a directory: ./train)
    #[arg(long, value_name = "SPLIT|FILE")]
    pub split: SplitArg,
}

impl GoldSplit {
    /// The episodes and the graphs of their scans; the test split is refused, it has no
    /// gold paths.
    pub fn load_gold(
        &self,
        data: &DataDir,
        what: &str,
    ) -> Result<(Dataset, BTreeMap<String, NavGraph>)> {
        if !self.split.has_gold() {
            bail!("the {} split has no gold paths, so {what}", self.split);
        }
        Ok(self.split.load(data)?)
    }
}

/// `--split`, any split or an episode file.
#[derive(Debug, Clone, clap::Args)]
pub struct AnySplit {
    /// The episodes: train, val_seen, val_unseen, test, or an R2R-format episode file (a
    /// file named like a split is given with a directory: ./train)
    #[arg(long, value_name = "SPLIT|FILE")]
    pub split: SplitArg,
}

/// `--split`, val_unseen unless given; a split or an episode file.
#[derive(Debug, Clone, clap::Args)]
pub struct SplitOrUnseen {
    /// The episodes: train, val_seen, val_unseen, test, or an R2R-format episode file (a
    /// file named like a split is given with a directory: ./train)
    #[arg(long, value_name = "SPLIT|FILE", default_value = "val_unseen")]
    pub split: SplitArg,
}

/// `--split`, one of R2R's four splits (where an episode file makes no sense).
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct SplitName {
    /// The split: train, val_seen, val_unseen or test
    #[arg(long)]
    pub split: Split,
}

/// `--split`, one of R2R's four splits, val_unseen unless given.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct SplitNameOrUnseen {
    /// The split: train, val_seen, val_unseen or test
    #[arg(long, default_value = "val_unseen")]
    pub split: Split,
}

/// `--split S` or `--paths FILE`: the sequences a world model rolls out along.
#[derive(Debug, Clone, clap::Args)]
pub struct Sequences {
    /// The R2R split whose gold paths are rolled out along: val_seen, val_unseen (or train)
    #[arg(long, conflicts_with = "paths", required_unless_present = "paths")]
    pub split: Option<Split>,
    /// Any R2R-format JSON file (a list of objects with `scan` and `path`), on any scan
    #[arg(long, value_name = "FILE")]
    pub paths: Option<PathBuf>,
}

/// `--layer`: which layer of the world model's predictions is scored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Layer {
    /// Semantics: mIOU per step (void excluded, and included)
    Structure,
    /// Captions: caption-word F1 and view retrieval R@1 per step
    Language,
}

/// `--json`.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct Json {
    /// Print JSON instead of text
    #[arg(long)]
    pub json: bool,
}

impl Json {
    /// Prints `value` as pretty JSON with `--json`, else the `title` line, a blank line and
    /// the `text` (tables, which end with a newline).
    pub fn print(
        &self,
        value: &impl serde::Serialize,
        title: impl FnOnce() -> String,
        text: impl FnOnce() -> String,
    ) -> Result<()> {
        if self.json {
            println!("{}", serde_json::to_string_pretty(value)?);
        } else {
            println!("{}", title());
            println!();
            print!("{}", text());
        }
        Ok(())
    }
}

/// `--json` of the commands that print a metrics summary.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct MetricsJson {
    /// Print the metrics as one JSON object with the keys of `vln-bench eval` instead of a
    /// table
    #[arg(long)]
    pub json: bool,
}

impl MetricsJson {
    /// The summary's format.
    pub fn format(self) -> Format {
        if self.json {
            Format::Json
        } else {
            Format::Md
        }
    }
}

/// `--limit N`.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct Limit {
    /// Only the first N episodes of the split (file order; at least 1)
    #[arg(long, value_name = "N", value_parser = at_least_one())]
    pub limit: Option<usize>,
}

/// `--models DIR`.
#[derive(Debug, Clone, clap::Args)]
pub struct ModelsDir {
    /// Directory of the checkpoints
    #[arg(long, default_value = "models")]
    pub models: PathBuf,
}

/// `--checkpoint FILE` of the Structure Generator.
#[derive(Debug, Clone, clap::Args)]
pub struct SgCheckpoint {
    /// The Structure Generator checkpoint
    #[arg(long, default_value = DEFAULT_CHECKPOINT)]
    pub checkpoint: PathBuf,
}

/// `--tokenizer FILE`.
#[derive(Debug, Clone, clap::Args)]
pub struct Tokenizer {
    /// The instruction tokenizer
    #[arg(long, default_value = "models/tokenizer.json", value_name = "FILE")]
    pub tokenizer: PathBuf,
}

/// The values of `--obs` where an agent observes fixed observations, with their help.
pub fn observation_kind() -> impl TypedValueParser<Value = ObservationKind> {
    PossibleValuesParser::new(
        ObservationKind::ALL.map(|k| PossibleValue::new(k.name()).help(k.help())),
    )
    .try_map(|s| s.parse::<ObservationKind>())
}

// The one validation of numeric flags: every command's numbers go through these parsers, so a
// bad value is refused (exit 2, one line naming the flag) before any data is read or any
// work starts, and no NaN, infinity or negative rate reaches a trainer or a checkpoint.

/// A parsed float, or clap's one-line complaint.
fn finite(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a number"))?;
    if !v.is_finite() {
        return Err(format!("{s} is not a finite number"));
    }
    Ok(v)
}

/// A finite number > 0 (learning rates, durations).
pub fn positive(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v <= 0.0 {
        return Err(format!("{s} must be > 0"));
    }
    Ok(v)
}

/// A finite number >= 0 (loss weights, weight decay, distances).
pub fn non_negative(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v < 0.0 {
        return Err(format!("{s} must be >= 0"));
    }
    Ok(v)
}

/// A probability: a number in [0, 1].
pub fn probability(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if !(0.0..=1.0).contains(&v) {
        return Err(format!("{s} must be in [0, 1]"));
    }
    Ok(v)
}

/// A probability below 1 (dropout: at 1 nothing is left).
pub fn dropout(s: &str) -> Result<f32, String> {
    let v = probability(s)?;
    if v >= 1.0 {
        return Err(format!("{s} must be in [0, 1)"));
    }
    Ok(v as f32)
}

/// A count in `min..=max`: sizes the user gives are capped where larger ones would run
/// unbounded, and the cap is stated in the flag's help.
pub fn count_in(min: u64, max: u64) -> impl TypedValueParser<Value = usize> {
    move |s: &str| -> Result<usize, String> {
        let v: u64 = s
            .trim()
            .parse()
            .map_err(|_| format!("{s:?} is not a whole number"))?;
        if v < min {
            return Err(format!("{v} is less than {min}"));
        }
        if v > max {
            return Err(format!("{v} is more than the cap of {max}"));
        }
        usize::try_from(v).map_err(|_| format!("{v} is too large"))
    }
}

/// A count of at least 1, with no cap beyond what the data holds.
pub fn at_least_one() -> impl TypedValueParser<Value = usize> {
    count_in(1, u64::MAX)
}

/// The most candidates a beam search keeps (`--beam`): each one is a decoder state per step.
pub const MAX_BEAM: u64 = 64;

/// The most samples a world model draws per viewpoint (`dream`, `worldmodel diversity`).
pub const MAX_SAMPLES: u64 = 64;

/// The most worker threads `RAYON_NUM_THREADS` may ask for.
pub const MAX_THREADS: usize = 256;

/// Refuses a `RAYON_NUM_THREADS` that is not a number or asks for more than
/// [`MAX_THREADS`] threads (rayon would try to start them all, each with its own stack).
pub fn check_threads() -> Result<()> {
    let Some(v) = std::env::var_os("RAYON_NUM_THREADS") else {
        return Ok(());
    };
    let text = v.to_string_lossy();
    match text.trim().parse::<usize>() {
        // 0 is rayon's own "one per core".
        Ok(n) if n <= MAX_THREADS => Ok(()),
        Ok(n) => anyhow::bail!("RAYON_NUM_THREADS={n} is more than {MAX_THREADS} threads"),
        Err(_) => anyhow::bail!("RAYON_NUM_THREADS={text:?} is not a number of threads"),
    }
}
