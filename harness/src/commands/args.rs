//! The options that several commands share, declared once and typed; a command flattens
//! them into its own arguments (`#[command(flatten)]`) and, where its flag means something
//! more particular, says so in its own help text (`mut_arg`).

use std::path::PathBuf;

use agents::observations::ObservationKind;
use anyhow::Result;
use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use harness::report::Format;
use harness::world_eval::DEFAULT_CHECKPOINT;
use r2r::{DataDir, Split};

/// Options every subcommand takes.
#[derive(Debug, Clone, clap::Args)]
pub struct Globals {
    /// The data directory [default: $VLN_BENCH_DATA, else ./data]
    #[arg(long, global = true, value_name = "DIR")]
    pub data_dir: Option<PathBuf>,
    /// Print the wall time of each phase on stderr
    #[arg(long, global = true)]
    pub timing: bool,
}

impl Globals {
    /// The data directory chosen by `--data-dir`, `$VLN_BENCH_DATA` or `./data`.
    pub fn data(&self) -> Result<DataDir> {
        Ok(DataDir::resolve(self.data_dir.as_deref())?)
    }
}

/// `--split`, a split with gold paths.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct GoldSplit {
    /// The split: train, val_seen or val_unseen
    #[arg(long)]
    pub split: Split,
}

/// `--split`, any split.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct AnySplit {
    /// The split: train, val_seen, val_unseen or test
    #[arg(long)]
    pub split: Split,
}

/// `--split`, val_unseen unless given.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct SplitOrUnseen {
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

/// `--json`.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct Json {
    /// Print JSON instead of text
    #[arg(long)]
    pub json: bool,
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
    /// Only the first N episodes of the split (file order)
    #[arg(long, value_name = "N")]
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
