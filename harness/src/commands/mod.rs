//! The command line: one module per subcommand (or per group of subcommands), each parsing
//! and checking its arguments, calling the `harness` library and printing. No command
//! module imports another; what several share is in [`args`] or in the library.

use anyhow::Result;
use clap::{Parser, Subcommand};

mod agent;
pub mod args;
mod compat;
mod data;
mod dream;
mod eval;
mod merge;
mod obs;
mod regress;
mod render;
mod reproduce;
mod run;
mod train;
mod worldmodel;

pub use args::Globals;

/// R2R benchmark and look-ahead planning harness with a Pathdreamer-style world model.
#[derive(Debug, Parser)]
#[command(
    name = "vln-bench",
    version,
    // What `vln-bench --help` has always said (it was the package description).
    about = "The vln-bench binary: evaluation, data tools, look-ahead planning runs and result tables.",
    propagate_version = true
)]
pub struct Cli {
    #[command(flatten)]
    globals: Globals,
    #[command(subcommand)]
    command: Command,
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
    /// The instruction-trajectory compatibility model: evaluation, distractors, timing
    #[command(subcommand)]
    Compat(compat::CompatCommand),
    /// Run an agent (the follower or a trivial one) on a split and score it
    #[command(subcommand)]
    Agent(agent::AgentCommand),
    /// The world model: Table 1 evaluation, diversity, speed, random-walk path files
    #[command(subcommand)]
    Worldmodel(worldmodel::WorldmodelCommand),
    /// Diverse futures along a path: PNG strips of guidance, prior samples and ground truth
    Dream(dream::DreamArgs),
    /// Look-ahead planning on a split: the follower proposes, the compatibility model ranks,
    /// unvisited viewpoints are observed through --obs
    Run(run::RunArgs),
    /// Combine the shards of a run
    Merge(merge::MergeArgs),
    /// Rerun a fixed subset of planning cells and compare with results/regression
    Regress(regress::RegressArgs),
    /// Regenerate the paper's tables into results/ with the paper's numbers beside
    #[command(subcommand)]
    Reproduce(reproduce::ReproduceCommand),
}

impl Command {
    /// Whether the command parallelises with rayon over many small model calls (episodes,
    /// paths, ensemble members) rather than over the elements of a few large tensors.
    fn parallel_over_calls(&self) -> bool {
        matches!(
            self,
            Command::Compat(_)
                | Command::Agent(_)
                | Command::Run(_)
                | Command::Regress(_)
                | Command::Reproduce(_)
        )
    }
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    let g = &cli.globals;
    args::check_threads()?;
    if cli.command.parallel_over_calls() && std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        // candle splits large element-wise operations over its own pool of spinning
        // threads, one call at a time: calls from several rayon threads queue and spin on it
        // (scoring 64 trajectories with the three-seed compatibility ensemble took 25 ms
        // with the pool, 15 ms without). Element-wise results do not depend on the split,
        // so this changes only the speed. Set before any thread starts; a user's own
        // CANDLE_NUM_THREADS wins.
        std::env::set_var("CANDLE_NUM_THREADS", "1");
    }
    // Every command takes --timing: those with phases print them, and all the total.
    let timer = harness::timing::Timer::new(g.timing);
    match cli.command {
        Command::Eval(args) => eval::run(g, args),
        Command::Data(cmd) => data::run(g, cmd),
        Command::Obs(cmd) => obs::run(g, cmd),
        Command::Render(args) => render::run(g, args),
        Command::Train(cmd) => train::run(g, cmd),
        Command::Compat(cmd) => compat::run(g, cmd),
        Command::Agent(cmd) => agent::run(g, cmd),
        Command::Worldmodel(cmd) => worldmodel::run(g, cmd),
        Command::Dream(args) => dream::run(g, args),
        Command::Reproduce(cmd) => reproduce::run(g, cmd),
        Command::Run(args) => run::run(g, args),
        Command::Merge(args) => merge::run(g, args),
        Command::Regress(args) => regress::run(g, args),
    }?;
    timer.total();
    Ok(())
}
