//! The command line: one module per subcommand.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Parser, Subcommand};
use r2r::DataDir;

mod data;
mod eval;
mod obs;
mod render;
mod train;

/// R2R benchmark and look-ahead planning harness with a Pathdreamer-style world model.
#[derive(Debug, Parser)]
#[command(name = "vln-bench", version, about, propagate_version = true)]
pub struct Cli {
    #[command(flatten)]
    globals: Globals,
    #[command(subcommand)]
    command: Command,
}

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

#[derive(Debug, Subcommand)]
enum Command {
    /// Score a leaderboard-format predictions file with the R2R metrics
    Eval(eval::EvalArgs),
    /// Inspect, verify or fetch the data
    #[command(subcommand)]
    Data(data::DataCommand),
    /// Ground-truth observations: the object map of every scan
    #[command(subcommand)]
    Obs(obs::ObsCommand),
    /// Draw the ground-truth semantic panorama of a viewpoint, or a strip along a path
    Render(render::RenderArgs),
    /// Train a model
    #[command(subcommand)]
    Train(train::TrainCommand),
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    let g = &cli.globals;
    match cli.command {
        Command::Eval(args) => eval::run(g, args),
        Command::Data(cmd) => data::run(g, cmd),
        Command::Obs(cmd) => obs::run(g, cmd),
        Command::Render(args) => render::run(g, args),
        Command::Train(cmd) => train::run(g, cmd),
    }
}
