//! `vln-bench compat`: the instruction-trajectory compatibility model — its evaluation on a
//! split against fixed-seed distractors, writing those distractors, a scoring benchmark,
//! and packing several seeds into one ensemble.

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use compat_model::distractors::{DistractorSet, DEFAULT_COUNT, DEFAULT_SEED};
use compat_model::Ensemble;
use harness::compat_eval::{self, EvalSetup, DEFAULT_MODEL};
use harness::models::sha256_or_note;
use harness::timing::Timer;
use r2r::observation::fixed::ObservationKind;

use super::args::{at_least_one, observation_kind, Globals, GoldSplit, Json, Tokenizer};

/// Subcommands of `vln-bench compat`.
#[derive(Debug, clap::Subcommand)]
pub enum CompatCommand {
    /// Rank every instruction's gold path among its distractors; AUC, R@1, R@5, mean rank
    /// and progress consistency
    Eval(EvalArgs),
    /// Write the fixed-seed distractor set of a split (JSON lines)
    Distractors(DistractorArgs),
    /// Time scoring a batch of trajectories against one instruction
    Bench(BenchArgs),
    /// Pack checkpoints trained with different seeds into one ensemble checkpoint, which
    /// scores by the mean of their scores
    Ensemble(EnsembleArgs),
}

/// Options shared by the subcommands that load the model.
#[derive(Debug, Clone, clap::Args)]
pub struct ModelArgs {
    /// The checkpoint (its config is the .json beside it)
    #[arg(long, default_value = DEFAULT_MODEL, value_name = "FILE.safetensors")]
    pub model: PathBuf,
    #[command(flatten)]
    pub tokenizer: Tokenizer,
}

/// `--seed` of the distractors.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct DistractorSeed {
    /// Seed of the distractors
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
}

/// Arguments of `vln-bench compat eval`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("seed", |a| a.help("Seed of the distractors when they are drawn here")))]
pub struct EvalArgs {
    #[command(flatten)]
    split: GoldSplit,
    /// Observations along the trajectories (blank: geometry only; one layer: the ablations)
    #[arg(long, default_value = "gt", value_parser = observation_kind())]
    obs: ObservationKind,
    /// Read the distractors from FILE (written by `compat distractors`) instead of drawing
    /// them with --seed
    #[arg(long, value_name = "FILE")]
    distractors: Option<PathBuf>,
    #[command(flatten)]
    seed: DistractorSeed,
    #[command(flatten)]
    json: Json,
    #[command(flatten)]
    model: ModelArgs,
}

/// Arguments of `vln-bench compat distractors`.
#[derive(Debug, clap::Args)]
pub struct DistractorArgs {
    #[command(flatten)]
    split: GoldSplit,
    #[command(flatten)]
    seed: DistractorSeed,
    /// Distractors per gold path
    #[arg(long, default_value_t = DEFAULT_COUNT, value_parser = at_least_one())]
    count: usize,
    /// Where to write them
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
}

/// Arguments of `vln-bench compat ensemble`.
#[derive(Debug, clap::Args)]
pub struct EnsembleArgs {
    /// Where to write the ensemble (and its .json beside it)
    #[arg(long, value_name = "FILE.safetensors")]
    out: PathBuf,
    /// The members: checkpoints written by `vln-bench train compat`, or packed ensembles,
    /// whose members join (a packed ensemble's word-match head does not: `vln-bench train
    /// compat-match` fits one for the new ensemble); at least two files
    #[arg(required = true, num_args = 2.., value_name = "MEMBER.safetensors")]
    members: Vec<PathBuf>,
}

/// Arguments of `vln-bench compat bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Trajectories per scoring call
    #[arg(long, default_value_t = 64, value_parser = at_least_one())]
    trajectories: usize,
    /// Viewpoints per trajectory
    #[arg(long, default_value_t = 10, value_parser = at_least_one())]
    steps: usize,
    /// Timed scoring calls (after 5 untimed ones)
    #[arg(long, default_value_t = 200, value_parser = at_least_one())]
    iters: usize,
    #[command(flatten)]
    json: Json,
    #[command(flatten)]
    model: ModelArgs,
}

pub fn run(g: &Globals, cmd: CompatCommand) -> Result<()> {
    match cmd {
        CompatCommand::Eval(args) => run_eval(g, args),
        CompatCommand::Distractors(args) => run_distractors(g, args),
        CompatCommand::Bench(args) => run_bench(g, args),
        CompatCommand::Ensemble(args) => run_ensemble(args),
    }
}

fn run_eval(g: &Globals, args: EvalArgs) -> Result<()> {
    let mut timer = Timer::new(g.timing);
    let data = g.data()?;
    let (dataset, graphs) = args
        .split
        .load_gold(&data, "the compatibility model cannot be evaluated on it")?;
    timer.phase("load episodes and graphs");
    let setup = EvalSetup {
        dataset: &dataset,
        graphs: &graphs,
        obs: args.obs,
        model: &args.model.model,
        tokenizer: &args.model.tokenizer.tokenizer,
        distractors: args.distractors.as_deref(),
        seed: args.seed.seed,
    };
    let report = compat_eval::eval(&data, setup, &mut timer)?;
    if args.json.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{}", report.text());
    }
    Ok(())
}

fn run_distractors(g: &Globals, args: DistractorArgs) -> Result<()> {
    let data = g.data()?;
    let (dataset, graphs) = args
        .split
        .load_gold(&data, "the compatibility model cannot be evaluated on it")?;
    let split = dataset.label();
    let set = DistractorSet::generate(&dataset, &graphs, args.seed.seed, args.count)?;
    set.write(&args.out)?;
    let n: usize = set.paths.iter().map(|p| p.distractors.len()).sum();
    let other: usize = set.paths.iter().map(|p| p.other_gold).sum();
    println!(
        "wrote {} distractors ({} of them other gold paths from the same start) for {} paths of {split} (seed {}) to {}",
        n,
        other,
        set.paths.len(),
        args.seed.seed,
        args.out.display()
    );
    Ok(())
}

fn run_ensemble(args: EnsembleArgs) -> Result<()> {
    if let Some(m) = args.members.iter().find(|m| **m == args.out) {
        bail!(
            "--out {} is also a member; write the ensemble elsewhere",
            m.display()
        );
    }
    let members: Vec<&Path> = args.members.iter().map(PathBuf::as_path).collect();
    let meta = Ensemble::pack(&members, &args.out)?;
    println!(
        "wrote an ensemble of {} members to {} (sha256 {})",
        meta.members.len(),
        args.out.display(),
        sha256_or_note(&args.out)
    );
    for (i, m) in meta.members.iter().enumerate() {
        println!("  member{i}: {} (sha256 {})", m.packed_from, m.sha256);
    }
    Ok(())
}

fn run_bench(g: &Globals, args: BenchArgs) -> Result<()> {
    if args.trajectories == 0 || args.steps == 0 || args.iters == 0 {
        bail!("--trajectories, --steps and --iters must be positive");
    }
    let report = compat_eval::bench(
        &g.data()?,
        &args.model.model,
        &args.model.tokenizer.tokenizer,
        (args.trajectories, args.steps, args.iters),
    )?;
    if args.json.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!("{}", report.text());
    }
    Ok(())
}
