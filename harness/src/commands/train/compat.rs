//! `vln-bench train compat`: contrastive training of the compatibility model on R2R train,
//! keeping the best val_seen epoch (`harness::training::compat`).

use std::path::PathBuf;

use anyhow::Result;
use compat_model::train::TrainConfig;
use harness::lock::Lock;
use harness::training::compat::{self, Options};
use r2r::observation::fixed::ObservationKind;

use crate::commands::args::{
    at_least_one, dropout, non_negative, observation_kind, positive, Globals, Tokenizer,
};

/// Arguments of `vln-bench train compat`.
#[derive(Debug, clap::Args)]
pub struct CompatArgs {
    /// Where to write the best checkpoint (and its .json beside it) [default:
    /// runs/compat/seed<SEED>.safetensors]; `vln-bench compat ensemble` packs several seeds
    /// into the shipped models/compat.safetensors
    #[arg(long, value_name = "FILE.safetensors")]
    out: Option<PathBuf>,
    #[command(flatten)]
    tokenizer: Tokenizer,
    /// Observations to train with (blank: a geometry-only model)
    #[arg(long, default_value = "gt", value_parser = observation_kind())]
    obs: ObservationKind,
    /// Seed of the initialisation, batches and negatives
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Passes over the train instructions
    #[arg(long, default_value_t = TrainConfig::default().epochs, value_parser = at_least_one())]
    epochs: usize,
    /// Instructions per batch
    #[arg(long, default_value_t = TrainConfig::default().batch_size, value_parser = at_least_one())]
    batch_size: usize,
    /// Peak learning rate
    #[arg(long, default_value_t = TrainConfig::default().lr, value_parser = positive)]
    lr: f64,
    /// Weight of the ranking loss over truncated and overshooting paths
    #[arg(long, default_value_t = TrainConfig::default().rank_weight, value_parser = non_negative)]
    rank_weight: f64,
    /// Environment dropout: the probability that a scan hides one of the structure
    /// features' 41 numbers in every view of all its trajectories of a batch (0: none)
    #[arg(long, default_value_t = 0.0, value_parser = dropout)]
    env_dropout: f32,
    /// Extra negatives per instruction: random walks from its start as long as its gold
    /// path, like the distractors of `compat eval` (0: none beyond the eight slots)
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u16).range(..=64))]
    walks: u16,
    /// Train on the first N instructions only (for quick checks)
    #[arg(long, value_name = "N", value_parser = at_least_one())]
    limit: Option<usize>,
    /// The per-epoch log [default: <out>.log]
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
    /// Read the structure layer alone at every step (the v1 model) instead of every layer
    /// of the direction-of-travel view
    #[arg(long)]
    structure_only: bool,
    /// Train on the structure layer of before observations v2: the annotations alone,
    /// without the detections (what members 1-3 of the shipped ensemble read). Only with
    /// --structure-only: the v2 layout's other layers have no "before v2"
    #[arg(long, requires = "structure_only")]
    annotations_only: bool,
}

impl CompatArgs {
    fn config(&self) -> TrainConfig {
        TrainConfig {
            epochs: self.epochs,
            batch_size: self.batch_size,
            lr: self.lr,
            rank_weight: self.rank_weight,
            seed: self.seed,
            limit: self.limit,
            env_dropout: self.env_dropout,
            walks: usize::from(self.walks),
            ..TrainConfig::default()
        }
    }
}

pub fn run(g: &Globals, args: CompatArgs) -> Result<()> {
    if args.epochs == 0 || args.batch_size < 2 {
        anyhow::bail!("--epochs must be at least 1 and --batch-size at least 2");
    }
    // Where the results go is settled before any work: a folder that cannot be made fails
    // now, not after the epochs.
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/compat/seed{}.safetensors", args.seed)));
    let log = args
        .log
        .clone()
        .unwrap_or_else(|| out.with_extension("log"));
    let _lock = Lock::file(&out)?;
    let options = Options {
        out,
        log,
        tokenizer: args.tokenizer.tokenizer.clone(),
        obs: args.obs,
        structure_only: args.structure_only,
        annotations_only: args.annotations_only,
        config: args.config(),
    };
    if let Some(line) = compat::train(&options, || g.data())? {
        println!("{line}");
    }
    Ok(())
}
