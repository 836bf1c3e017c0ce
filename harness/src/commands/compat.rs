//! `vln-bench compat`: the instruction-trajectory compatibility model — its evaluation on a
//! split against fixed-seed distractors, writing those distractors, and a scoring benchmark.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use agents::tokenizer::InstructionTokenizer;
use anyhow::{bail, Context, Result};
use compat_model::distractors::{DistractorSet, DEFAULT_COUNT, DEFAULT_SEED};
use compat_model::eval::evaluate;
use compat_model::{Ensemble, Features, ObsKind, Observations, Scorer, TrajectoryInput};
use indicatif::{ProgressBar, ProgressStyle};
use r2r::connectivity::load_graphs;
use r2r::observation::store::GroundTruth;
use r2r::{DataDir, Dataset, NavGraph, Split};
use serde::Serialize;

use super::Globals;
use crate::timing::Timer;

/// The shipped checkpoint.
pub const DEFAULT_MODEL: &str = "models/compat.safetensors";
/// The shipped tokenizer.
pub const DEFAULT_TOKENIZER: &str = "models/tokenizer.json";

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
    /// The tokenizer
    #[arg(long, default_value = DEFAULT_TOKENIZER, value_name = "FILE")]
    pub tokenizer: PathBuf,
}

/// Arguments of `vln-bench compat eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// The split: train, val_seen or val_unseen
    #[arg(long)]
    split: String,
    /// Observations along the trajectories: gt (ground truth) or blank (geometry only)
    #[arg(long, default_value = "gt")]
    obs: String,
    /// Read the distractors from FILE (written by `compat distractors`) instead of drawing
    /// them with --seed
    #[arg(long, value_name = "FILE")]
    distractors: Option<PathBuf>,
    /// Seed of the distractors when they are drawn here
    #[arg(long, default_value_t = DEFAULT_SEED)]
    seed: u64,
    /// Print one JSON object instead of a table
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    model: ModelArgs,
}

/// Arguments of `vln-bench compat distractors`.
#[derive(Debug, clap::Args)]
pub struct DistractorArgs {
    /// The split: train, val_seen or val_unseen
    #[arg(long)]
    split: String,
    /// The seed
    #[arg(long, default_value_t = DEFAULT_SEED)]
    seed: u64,
    /// Distractors per gold path
    #[arg(long, default_value_t = DEFAULT_COUNT)]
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
    /// The member checkpoints (written by `vln-bench train compat`), at least two
    #[arg(required = true, num_args = 2.., value_name = "MEMBER.safetensors")]
    members: Vec<PathBuf>,
}

/// Arguments of `vln-bench compat bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Trajectories per scoring call
    #[arg(long, default_value_t = 64)]
    trajectories: usize,
    /// Viewpoints per trajectory
    #[arg(long, default_value_t = 10)]
    steps: usize,
    /// Timed scoring calls (after 5 untimed ones)
    #[arg(long, default_value_t = 200)]
    iters: usize,
    /// Print one JSON object
    #[arg(long)]
    json: bool,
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

/// A split with gold paths.
pub fn gold_split(name: &str) -> Result<Split> {
    let split: Split = name.parse()?;
    if !split.has_gold() {
        bail!("the test split has no gold paths, so the compatibility model cannot be evaluated on it");
    }
    Ok(split)
}

/// Loads the model and the tokenizer and checks that they fit each other.
pub fn load_model(args: &ModelArgs) -> Result<(Ensemble, InstructionTokenizer)> {
    let tokenizer = InstructionTokenizer::load(&args.tokenizer)?;
    let model = Ensemble::load(&args.model)?;
    if model.vocab_size() != tokenizer.vocab_size() {
        bail!(
            "checkpoint {} was trained with a vocabulary of {} tokens, tokenizer {} has {}",
            args.model.display(),
            model.vocab_size(),
            args.tokenizer.display(),
            tokenizer.vocab_size()
        );
    }
    Ok((model, tokenizer))
}

/// Observations of the chosen kind for `graphs`.
pub fn observations(
    data: &DataDir,
    kind: ObsKind,
    graphs: &BTreeMap<String, NavGraph>,
) -> Result<Observations> {
    Ok(match kind {
        ObsKind::Blank => Observations::blank(),
        ObsKind::Gt => Observations::ground_truth(&GroundTruth::load_default(data)?, graphs)?,
    })
}

/// A progress bar over `len` items (hidden when stderr is not a terminal).
pub fn bar(len: usize, what: &str) -> ProgressBar {
    ProgressBar::new(len as u64).with_style(
        ProgressStyle::with_template(&format!("{what} {{bar:40}} {{pos}}/{{len}}, eta {{eta}}"))
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    )
}

#[derive(Serialize)]
struct EvalReport<'a> {
    split: String,
    obs: &'a str,
    model: String,
    distractors_from: String,
    seed: u64,
    #[serde(flatten)]
    summary: compat_model::metrics::Summary,
}

fn run_eval(g: &Globals, args: EvalArgs) -> Result<()> {
    let mut timer = Timer::new(g.timing);
    let split = gold_split(&args.split)?;
    let kind: ObsKind = args.obs.parse()?;
    let (model, tokenizer) = load_model(&args.model)?;
    let data = g.data()?;
    let dataset = Dataset::load(&data, split)?;
    let graphs = load_graphs(&data, &dataset.scans())?;
    timer.phase("load model, split and graphs");
    let (set, from) = match &args.distractors {
        Some(file) => (
            DistractorSet::read(file, &dataset, &graphs)?,
            file.display().to_string(),
        ),
        None => (
            DistractorSet::generate(&dataset, &graphs, args.seed, DEFAULT_COUNT)?,
            format!("drawn with seed {}", args.seed),
        ),
    };
    timer.phase("distractors");
    let obs = observations(&data, kind, &graphs)?;
    timer.phase("observations");
    let pb = bar(set.paths.len(), "scoring paths");
    let result = evaluate(&model, &tokenizer, &dataset, &graphs, &obs, &set, &|n| {
        pb.inc(n as u64)
    })?;
    pb.finish_and_clear();
    timer.phase("score");
    let s = result.summary;
    let report = EvalReport {
        split: split.to_string(),
        obs: kind.name(),
        model: args.model.model.display().to_string(),
        distractors_from: from,
        seed: set.seed,
        summary: s,
    };
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "compat eval on {split}, {} observations, {} instructions, {:.1} distractors each ({})",
            kind, s.instructions, s.distractors, report.distractors_from
        );
        println!("| split | obs | auc | R@1 | R@5 | mean rank | progress consistency |");
        println!("|---|---|---:|---:|---:|---:|---:|");
        println!(
            "| {split} | {kind} | {:.3} | {:.3} | {:.3} | {:.2} | {:.3} |",
            s.auc, s.r_at_1, s.r_at_5, s.mean_rank, s.progress_consistency
        );
        println!(
            "progress parts: gold > minus one {:.3}, minus one > minus two {:.3}, gold > overshoot {:.3}",
            s.gold_over_minus_one, s.minus_one_over_minus_two, s.gold_over_overshoot
        );
    }
    timer.total();
    Ok(())
}

fn run_distractors(g: &Globals, args: DistractorArgs) -> Result<()> {
    let split = gold_split(&args.split)?;
    let data = g.data()?;
    let dataset = Dataset::load(&data, split)?;
    let graphs = load_graphs(&data, &dataset.scans())?;
    let set = DistractorSet::generate(&dataset, &graphs, args.seed, args.count)?;
    set.write(&args.out)?;
    let n: usize = set.paths.iter().map(|p| p.distractors.len()).sum();
    let other: usize = set.paths.iter().map(|p| p.other_gold).sum();
    println!(
        "wrote {} distractors ({} of them other gold paths from the same start) for {} paths of {split} (seed {}) to {}",
        n,
        other,
        set.paths.len(),
        args.seed,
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

#[derive(Serialize)]
struct BenchReport {
    trajectories: usize,
    steps: usize,
    iters: usize,
    threads: usize,
    embed_instruction_ms: f64,
    mean_ms: f64,
    median_ms: f64,
    p90_ms: f64,
    min_ms: f64,
}

fn run_bench(g: &Globals, args: BenchArgs) -> Result<()> {
    if args.trajectories == 0 || args.steps == 0 || args.iters == 0 {
        bail!("--trajectories, --steps and --iters must be positive");
    }
    let (model, tokenizer) = load_model(&args.model)?;
    let data = g.data()?;
    let dataset = Dataset::load(&data, Split::ValUnseen)?;
    let Some(first) = dataset.episodes().next() else {
        bail!("val_unseen has no instructions");
    };
    let graphs = load_graphs(&data, std::slice::from_ref(&first.path.scan))?;
    let graph = graphs
        .get(&first.path.scan)
        .with_context(|| format!("no graph for {}", first.path.scan))?;
    let obs = observations(&data, ObsKind::Gt, &graphs)?;
    let start = first
        .path
        .start()
        .and_then(|v| graph.node(v))
        .context("the first val_unseen path does not start on its graph")?;
    let walks = compat_model::walks::seeded_walks(
        graph,
        start,
        args.steps,
        args.trajectories,
        DEFAULT_SEED,
    );
    let feats: Vec<Vec<Features>> = walks.iter().map(|w| obs.along(graph.scan(), w)).collect();
    let inputs: Vec<TrajectoryInput<'_>> = walks
        .iter()
        .zip(&feats)
        .map(|(w, f)| TrajectoryInput {
            nodes: w,
            features: f,
        })
        .collect();
    let tokens = tokenizer.encode(first.instruction(), model.max_tokens())?;
    let t0 = Instant::now();
    let text = model.embed_instruction(&tokens)?;
    let embed_ms = t0.elapsed().as_secs_f64() * 1e3;
    for _ in 0..5 {
        model.score(&text, graph, &inputs)?;
    }
    let mut times = Vec::with_capacity(args.iters);
    for _ in 0..args.iters {
        let t = Instant::now();
        let s = model.score(&text, graph, &inputs)?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
        std::hint::black_box(s);
    }
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    times.sort_by(f64::total_cmp);
    let at = |q: f64| times[((times.len() - 1) as f64 * q).round() as usize];
    let steps = walks.iter().map(Vec::len).max().unwrap_or(0);
    let report = BenchReport {
        trajectories: args.trajectories,
        steps,
        iters: args.iters,
        threads: rayon::current_num_threads(),
        embed_instruction_ms: embed_ms,
        mean_ms: mean,
        median_ms: at(0.5),
        p90_ms: at(0.9),
        min_ms: times[0],
    };
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "score {} trajectories of {} viewpoints against one instruction ({} timed calls, {} threads): mean {:.2} ms, median {:.2} ms, p90 {:.2} ms, min {:.2} ms; embedding the instruction once: {:.2} ms",
            report.trajectories,
            report.steps,
            report.iters,
            report.threads,
            report.mean_ms,
            report.median_ms,
            report.p90_ms,
            report.min_ms,
            report.embed_instruction_ms
        );
    }
    Ok(())
}

/// The sha256 of a file, or a note why there is none.
pub fn sha256_or_note(path: &Path) -> String {
    r2r::manifest::sha256_file(path).unwrap_or_else(|e| format!("unreadable: {e}"))
}
