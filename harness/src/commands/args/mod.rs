//! The options that several commands share, declared once and typed; a command flattens
//! them into its own arguments (`#[command(flatten)]`) and, where its flag means something
//! more particular, says so in its own help text (`mut_arg`). Every number a flag takes is
//! parsed by [`parsers`].

mod parsers;

pub use parsers::{
    at_least_one, check_threads, count_in, dropout, non_negative, observation_kind, positive,
    probability, MAX_BEAM, MAX_SAMPLES,
};

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{bail, Result};
use harness::report::Format;
use harness::world_eval::DEFAULT_CHECKPOINT;
use r2r::episode_file::SplitArg;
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
