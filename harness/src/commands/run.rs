//! `vln-bench run`: the look-ahead planner over a split, written as it goes and resumable.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Result};
use harness::experiment::{
    default_dir, Experiment, RunConfig, DEFAULT_BEAM, DEFAULT_FOLLOWER_WEIGHT, MAX_MOVES,
};
use harness::lock::Lock;
use harness::planner::{PhaseClock, PlanSettings, SourceKind};
use harness::runs::finish_run;
use harness::runs::shard::Shard;
use harness::timing::Timer;

use super::args::{
    count_in, non_negative, Globals, Limit, MetricsJson, ModelsDir, SplitOrUnseen, MAX_BEAM,
};

/// Arguments of `vln-bench run`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("limit", |a| a.help("Only the first N episodes of the split (taken before sharding, so the shards of a limited run merge into that run)")))]
pub struct RunArgs {
    /// Where the observations of unvisited viewpoints come from
    #[arg(long, value_enum)]
    obs: SourceKind,
    /// Moves of look-ahead per candidate
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u8).range(1..=5))]
    plan_steps: u8,
    #[command(flatten)]
    split: SplitOrUnseen,
    #[command(flatten)]
    limit: Limit,
    /// Only every N-th R2R path, all its instructions, starting at the I-th (I/N, 1-based;
    /// a path's instructions share what they imagine); merge shards with `vln-bench merge`
    #[arg(long, default_value = "1/1")]
    shard: Shard,
    /// The run directory (config.json, episodes.jsonl, summary.json)
    /// [default: runs/<split>/<obs>-h<steps>]
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also write the trajectories as a leaderboard file (always written on the test split,
    /// by default to <out>/submit_test.json)
    #[arg(long)]
    submit: Option<PathBuf>,
    #[command(flatten)]
    json: MetricsJson,
    /// Candidates the follower proposes at each decision (1 to 64)
    #[arg(long, default_value_t = DEFAULT_BEAM, value_parser = count_in(1, MAX_BEAM))]
    beam: usize,
    /// Weight of the follower's log-probability beside the compatibility score in the ranking
    #[arg(long, default_value_t = DEFAULT_FOLLOWER_WEIGHT, value_parser = non_negative)]
    follower_weight: f64,
    #[command(flatten)]
    models: ModelsDir,
}

pub fn run(g: &Globals, args: RunArgs) -> Result<()> {
    let start = Instant::now();
    let mut timer = Timer::new(g.timing);
    let limit = args.limit.limit;
    let data = g.data()?;
    let exp = Experiment::load(
        &data,
        &args.split.split,
        &args.models.models,
        args.obs.needs_world_model(),
    )?;
    let plan = PlanSettings {
        plan_steps: usize::from(args.plan_steps),
        beam: args.beam,
        max_moves: MAX_MOVES,
        follower_weight: args.follower_weight,
    };
    let config = RunConfig {
        limit,
        ..exp.config(args.obs, plan, args.shard)
    };
    let split = &config.split;
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| default_dir(split, args.obs.name(), plan.plan_steps, args.shard));
    let episodes = exp.episodes(args.shard, limit);
    if episodes.is_empty() {
        bail!(
            "shard {} selects none of the {} episodes of {}{}",
            args.shard,
            exp.dataset.describe(),
            exp.dataset.episodes().count(),
            limit
                .map(|n| format!(" (first {n} taken)"))
                .unwrap_or_default()
        );
    }
    // Held until the summary is written: a merge into the directory meanwhile would leave
    // the episodes of one and the summary of the other.
    let _lock = Lock::dir(&dir)?;
    if let Some(note) = exp.models.structure_only_note() {
        eprintln!("note: {note}");
    }
    let label = format!("{} h={}", args.obs.name(), plan.plan_steps);
    timer.phase("load data and models");
    let clock = PhaseClock::default();
    let records = exp.run_cell(&config, &episodes, &dir, &label, &clock)?;
    timer.phase("plan");
    timer.note(&clock.report());
    finish_run(
        &dir,
        split,
        &records,
        args.submit.as_deref(),
        args.json.json,
        start,
    )?;
    timer.phase("write summary");
    Ok(())
}
