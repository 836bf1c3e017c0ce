//! `vln-bench train view-gen`: the View Generator on random walks over the train scans
//! (teacher forcing, then recurrent), over the fixed shipped Structure Generator; one
//! checkpoint holding both stages plus a JSON record (`harness::training::view_gen`).

use std::path::PathBuf;

use anyhow::Result;
use harness::lock::Lock;
use harness::training::view_gen::{self, Options};
use worldmodel::view_gen::net::NetConfig;
use worldmodel::view_gen::train::TrainConfig;

use crate::commands::args::{at_least_one, positive, Globals, SgCheckpoint};

/// Arguments of `vln-bench train view-gen`.
#[derive(Debug, clap::Args)]
pub struct ViewGenArgs {
    /// Seed of weights, walks and noise
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Walks rolled out with real context (teacher forcing)
    #[arg(long, default_value_t = TrainConfig::default().tf_walks, value_parser = at_least_one())]
    tf_walks: usize,
    /// Walks rolled out on the model's own predictions (recurrent)
    #[arg(long, default_value_t = TrainConfig::default().rec_walks)]
    rec_walks: usize,
    /// Epochs of teacher forcing
    #[arg(long, default_value_t = TrainConfig::default().tf_epochs, value_parser = at_least_one())]
    tf_epochs: usize,
    /// Epochs of recurrent training (over both phases' rows)
    #[arg(long, default_value_t = TrainConfig::default().rec_epochs)]
    rec_epochs: usize,
    /// Views per optimisation step
    #[arg(long, default_value_t = TrainConfig::default().batch, value_parser = at_least_one())]
    batch: usize,
    /// Peak learning rate
    #[arg(long, default_value_t = TrainConfig::default().lr, value_parser = positive)]
    lr: f64,
    /// Weight of KL(q ‖ p)
    #[arg(long, default_value_t = TrainConfig::default().beta)]
    beta: f64,
    /// Width of the hidden layers
    #[arg(long, default_value_t = NetConfig::default().hidden, value_parser = at_least_one())]
    hidden: usize,
    #[command(flatten)]
    structure: SgCheckpoint,
    /// Where to write the checkpoint (the JSON record goes beside it)
    #[arg(long, default_value = "models/view_gen.safetensors")]
    out: PathBuf,
    /// Print a loss line every N steps
    #[arg(long, default_value_t = 100, value_parser = at_least_one())]
    log_every: usize,
    /// Skip the headline evaluation on val_seen after training
    #[arg(long)]
    no_eval: bool,
}

pub fn run(g: &Globals, args: ViewGenArgs) -> Result<()> {
    let config = TrainConfig {
        seed: args.seed,
        tf_walks: args.tf_walks,
        rec_walks: args.rec_walks,
        tf_epochs: args.tf_epochs,
        rec_epochs: args.rec_epochs,
        batch: args.batch,
        lr: args.lr,
        beta: args.beta,
        net: NetConfig {
            hidden: args.hidden,
            ..NetConfig::default()
        },
        ..TrainConfig::default()
    };
    let _lock = Lock::file(&args.out)?;
    let data = g.data()?;
    let options = Options {
        out: args.out,
        structure: args.structure.checkpoint,
        log_every: args.log_every,
        no_eval: args.no_eval,
        config,
    };
    for line in view_gen::train(&data, &options)? {
        println!("{line}");
    }
    Ok(())
}
