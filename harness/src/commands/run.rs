//! `vln-bench run`: the look-ahead planner over a split, written as it goes and resumable.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Result};
use r2r::submission::{write_predictions, Prediction};
use r2r::Split;

use super::Globals;
use crate::experiment::{
    default_dir, seconds, summarize, Experiment, DEFAULT_BEAM, DEFAULT_FOLLOWER_WEIGHT, MAX_MOVES,
};
use crate::planner::{ObsKind, PlanSettings};
use crate::report::{print_summary, Format};
use crate::runs::record::EpisodeRecord;
use crate::runs::shard::Shard;

/// Arguments of `vln-bench run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Where the observations of unvisited viewpoints come from
    #[arg(long, value_enum)]
    obs: ObsKind,
    /// Moves of look-ahead per candidate
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u8).range(1..=5))]
    plan_steps: u8,
    /// The split: train, val_seen, val_unseen or test
    #[arg(long, default_value = "val_unseen")]
    split: String,
    /// Only the first N episodes of the split (taken before sharding, so the shards of a
    /// limited run merge into that run)
    #[arg(long)]
    limit: Option<usize>,
    /// Only every N-th episode starting at the I-th (I/N, 1-based); merge shards with
    /// `vln-bench merge`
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
    /// Print the metrics as JSON (the keys of `vln-bench eval`) instead of a table
    #[arg(long)]
    json: bool,
    /// Candidates the follower proposes at each decision
    #[arg(long, default_value_t = DEFAULT_BEAM)]
    beam: usize,
    /// Weight of the follower's log-probability beside the compatibility score in the ranking
    #[arg(long, default_value_t = DEFAULT_FOLLOWER_WEIGHT)]
    follower_weight: f64,
    /// Directory of the checkpoints
    #[arg(long, default_value = "models")]
    models: PathBuf,
}

pub fn run(g: &Globals, args: RunArgs) -> Result<()> {
    let start = Instant::now();
    let split: Split = args.split.parse()?;
    if args.beam == 0 {
        bail!("--beam must be at least 1");
    }
    if args.limit == Some(0) {
        bail!("--limit must be at least 1");
    }
    if !args.follower_weight.is_finite() || args.follower_weight < 0.0 {
        bail!("--follower-weight must be a finite number >= 0");
    }
    let data = g.data()?;
    let exp = Experiment::load(&data, split, &args.models, args.obs == ObsKind::Pathdreamer)?;
    let plan = PlanSettings {
        plan_steps: usize::from(args.plan_steps),
        beam: args.beam,
        max_moves: MAX_MOVES,
        follower_weight: args.follower_weight,
    };
    let config = exp.config(args.obs, plan, args.shard);
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| default_dir(split, args.obs, plan.plan_steps, args.shard));
    let episodes = exp.episodes(args.shard, args.limit);
    if episodes.is_empty() {
        bail!(
            "shard {} selects none of the {} episodes of {split}{}",
            args.shard,
            exp.dataset.episodes().count(),
            args.limit
                .map(|n| format!(" (first {n} taken)"))
                .unwrap_or_default()
        );
    }
    let label = format!("{} h={}", args.obs.name(), plan.plan_steps);
    let records = exp.run_cell(&config, &episodes, &dir, &label)?;
    finish_run(
        &dir,
        split,
        &records,
        args.submit.as_deref(),
        args.json,
        start,
    )
}

/// Writes `summary.json` (and a leaderboard file when asked or on the test split) and prints
/// the metrics.
pub fn finish_run(
    dir: &std::path::Path,
    split: Split,
    records: &[EpisodeRecord],
    submit: Option<&std::path::Path>,
    json: bool,
    start: Instant,
) -> Result<()> {
    let summary = summarize(records);
    std::fs::write(
        dir.join("summary.json"),
        serde_json::to_string_pretty(&summary)? + "\n",
    )?;
    let submit = submit
        .map(PathBuf::from)
        .or_else(|| (!split.has_gold()).then(|| dir.join(format!("submit_{split}.json"))));
    if let Some(path) = &submit {
        let predictions: Vec<Prediction> = records
            .iter()
            .map(|r| Prediction {
                instr_id: r.instr_id.clone(),
                trajectory: r.trajectory.clone(),
            })
            .collect();
        write_predictions(path, &predictions)?;
        eprintln!(
            "wrote {} trajectories to {}",
            predictions.len(),
            path.display()
        );
    }
    if split.has_gold() {
        print_summary(
            &split.to_string(),
            &summary,
            if json { Format::Json } else { Format::Md },
        )?;
    } else {
        println!(
            "{} episodes of the test split planned (no gold paths to score)",
            records.len()
        );
    }
    eprintln!(
        "{} episodes in {} ({:.1} s)",
        records.len(),
        dir.display(),
        seconds(start)
    );
    Ok(())
}
