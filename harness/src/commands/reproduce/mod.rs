//! `vln-bench reproduce …`: the paper's tables, regenerated into `results/` with the paper's
//! numbers beside ours.

mod vln;
mod worldmodel;

use anyhow::Result;

use super::Globals;

/// Subcommands of `vln-bench reproduce`.
#[derive(Debug, clap::Subcommand)]
pub enum ReproduceCommand {
    /// The paper's Table 1: world-model mIOU on val_seen and val_unseen (Guidance only,
    /// Nearest Neighbor, Boxes filled, Structure Generator teacher forcing and recurrent,
    /// context 1–3), plots, best-of-k diversity and random walks over the unseen test scans
    Worldmodel(worldmodel::WorldmodelArgs),
    /// The paper's Table 3: look-ahead planning with each observation source at 1–3 plan
    /// steps, beside the follower without look-ahead, with paired-bootstrap intervals
    Vln(vln::VlnArgs),
}

pub fn run(g: &Globals, cmd: ReproduceCommand) -> Result<()> {
    match cmd {
        ReproduceCommand::Worldmodel(args) => worldmodel::run(g, args),
        ReproduceCommand::Vln(args) => vln::run(g, args),
    }
}
