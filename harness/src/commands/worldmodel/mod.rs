//! `vln-bench worldmodel …`: the Pathdreamer-style world model — Table 1 evaluation, the
//! diversity of its samples, its speed, random-walk path files for `--paths`, and the
//! upper bounds of what the context determines.

mod bench;
mod bounds;
mod diversity;
mod eval;
mod walks;

use anyhow::Result;

use super::Globals;

/// Subcommands of `vln-bench worldmodel`.
#[derive(Debug, clap::Subcommand)]
pub enum WorldmodelCommand {
    /// mIOU of predicted panoramas along R2R paths (the paper's Table 1)
    Eval(eval::EvalArgs),
    /// Best-of-k mIOU of prior samples at step 1: how much real alternatives the noise
    /// carries
    Diversity(diversity::DiversityArgs),
    /// Predictions per second at batch 1 and 16, achieved GFLOP/s beside a matmul peak, the
    /// re-projection time, and whether a batch predicts bit for bit what its targets alone do
    Bench(bench::BenchArgs),
    /// Write random walks over a split's scans as an R2R-format file (for `eval --paths`)
    Walks(walks::WalksArgs),
    /// How much of each target the context determines: the guidance beside oracle upper
    /// bounds (vanished objects removed, exact target shapes, seen objects only)
    Bounds(bounds::BoundsArgs),
}

pub fn run(g: &Globals, cmd: WorldmodelCommand) -> Result<()> {
    match cmd {
        WorldmodelCommand::Eval(args) => eval::run(g, args),
        WorldmodelCommand::Diversity(args) => diversity::run(g, args),
        WorldmodelCommand::Bench(args) => bench::run(g, args),
        WorldmodelCommand::Walks(args) => walks::run(g, args),
        WorldmodelCommand::Bounds(args) => bounds::run(g, args),
    }
}
