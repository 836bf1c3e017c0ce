//! `vln-bench train structure-gen`: the Structure Generator on random walks over the train
//! scans (teacher forcing, then recurrent), one checkpoint holding both stages plus a JSON
//! record (`harness::training::structure_gen`).

use std::path::PathBuf;

use anyhow::Result;
use harness::lock::Lock;
use harness::training::structure_gen::{self, Options};
use worldmodel::structure_gen::net::NetConfig;
use worldmodel::structure_gen::train::TrainConfig;

use crate::commands::args::{at_least_one, positive, Globals};

/// The default `--widths` as the flag is written, comma-separated (clap would show a list
/// default separated by spaces, which the flag does not accept).
fn default_widths() -> &'static str {
    static WIDTHS: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    WIDTHS.get_or_init(|| NetConfig::default().widths.map(|w| w.to_string()).join(","))
}

/// Arguments of `vln-bench train structure-gen`.
#[derive(Debug, clap::Args)]
pub struct StructureGenArgs {
    /// Seed of weights, walks, augmentation and noise
    #[arg(long, default_value_t = 2021)]
    seed: u64,
    /// Optimisation steps of teacher forcing
    #[arg(long, default_value_t = TrainConfig::default().tf_steps)]
    tf_steps: usize,
    /// Optimisation steps of recurrent training
    #[arg(long, default_value_t = TrainConfig::default().rec_steps)]
    rec_steps: usize,
    /// Walks per batch
    #[arg(long, default_value_t = TrainConfig::default().batch, value_parser = at_least_one())]
    batch: usize,
    /// Peak learning rate of teacher forcing
    #[arg(long, default_value_t = TrainConfig::default().lr, value_parser = positive)]
    lr: f64,
    /// Learning rate at the start of recurrent training
    #[arg(long, default_value_t = TrainConfig::default().rec_lr, value_parser = positive)]
    rec_lr: f64,
    /// Channels at 1/2, 1/4 and 1/8 resolution (small values for quick trials)
    #[arg(long, value_delimiter = ',', default_value = default_widths(), value_parser = at_least_one())]
    widths: Vec<usize>,
    /// Where to write the checkpoint (the JSON record goes beside it)
    #[arg(long, default_value = "models/structure_gen.safetensors")]
    out: PathBuf,
    /// Also write every step's losses as JSON lines to FILE
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
    /// Print a loss line every N steps
    #[arg(long, default_value_t = 50, value_parser = at_least_one())]
    log_every: usize,
    /// Skip the headline evaluation on val_unseen after training
    #[arg(long)]
    no_eval: bool,
    /// Train on panoramas painted from the REVERIE annotations alone, without the
    /// detections (the structure layer before observations v2; the shipped checkpoint was
    /// trained so). The headline evaluation reads today's structure either way
    #[arg(long)]
    annotations_only: bool,
}

impl StructureGenArgs {
    fn config(&self) -> Result<TrainConfig> {
        let widths: [usize; 3] = self
            .widths
            .as_slice()
            .try_into()
            .map_err(|_| anyhow::anyhow!("--widths needs three numbers, e.g. 32,64,128"))?;
        let cfg = TrainConfig {
            seed: self.seed,
            batch: self.batch,
            tf_steps: self.tf_steps,
            rec_steps: self.rec_steps,
            lr: self.lr,
            rec_lr: self.rec_lr,
            net: NetConfig {
                widths,
                ..NetConfig::default()
            },
            ..TrainConfig::default()
        };
        cfg.net.validate().map_err(anyhow::Error::msg)?;
        Ok(cfg)
    }
}

pub fn run(g: &Globals, args: StructureGenArgs) -> Result<()> {
    if args.tf_steps + args.rec_steps == 0 {
        anyhow::bail!("--tf-steps and --rec-steps are both 0: nothing to train");
    }
    let config = args.config()?;
    let _lock = Lock::file(&args.out)?;
    let data = g.data()?;
    let options = Options {
        out: args.out,
        log: args.log,
        log_every: args.log_every,
        no_eval: args.no_eval,
        annotations_only: args.annotations_only,
        config,
    };
    for line in structure_gen::train(&data, &options)? {
        println!("{line}");
    }
    Ok(())
}
