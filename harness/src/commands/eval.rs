//! `vln-bench eval`: the official R2R metrics of a leaderboard-format file.

use std::path::PathBuf;

use anyhow::{bail, Result};
use harness::report::{print_summary, write_per_episode, Format};
use harness::timing::Timer;
use r2r::metrics::{score, EpisodeMetrics, Summary};
use r2r::submission::{read_predictions, resolve};
use rayon::prelude::*;

use super::args::{Globals, GoldSplit};

/// Arguments of `vln-bench eval`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("split", |a| a.help("The episodes the predictions answer: train, val_seen, val_unseen, or an R2R-format episode file (a file named like a split is given with a directory: ./train)")))]
pub struct EvalArgs {
    #[command(flatten)]
    split: GoldSplit,
    /// Predictions in the leaderboard format
    /// `[{"instr_id": "<path_id>_<k>", "trajectory": [[viewpoint, heading, elevation], ...]}]`
    predictions: PathBuf,
    /// Also write one CSV row of metrics per episode
    #[arg(long, value_name = "OUT.csv")]
    per_episode: Option<PathBuf>,
    /// Output format
    #[arg(long, value_enum, default_value = "json")]
    format: Format,
    /// Score a subset: instructions without a prediction are left out (and counted)
    #[arg(long)]
    allow_missing: bool,
}

pub fn run(g: &Globals, args: EvalArgs) -> Result<()> {
    let mut timer = Timer::new(g.timing);
    let what = format!(
        "it cannot be scored here; submit {} to the R2R leaderboard",
        args.predictions.display()
    );
    let data = g.data()?;
    // The predictions are parsed while the episodes and their graphs load.
    let (loaded, predictions) = rayon::join(
        || args.split.load_gold(&data, &what),
        || read_predictions(&args.predictions),
    );
    let (dataset, graphs) = loaded?;
    // Ends with the process: handing tens of thousands of small allocations back to the
    // allocator would only add to the wall time.
    let dataset = std::mem::ManuallyDrop::new(dataset);
    let predictions = predictions?;
    timer.phase("load split, graphs and predictions");
    let resolved = resolve(
        &args.predictions,
        &predictions,
        &dataset,
        &graphs,
        args.allow_missing,
    )?;
    timer.phase("check trajectories");
    let scored: Vec<(String, EpisodeMetrics)> = resolved
        .entries
        .par_iter()
        .map(|r| {
            let graph = &graphs[&r.episode.path.scan];
            (r.episode.instr_id(), score(graph, &r.reference, &r.nodes))
        })
        .collect();
    timer.phase("score");
    let split = dataset.label();
    if scored.is_empty() {
        bail!(
            "{}: no trajectory to score (it holds no prediction for an instruction of {split})",
            args.predictions.display()
        );
    }
    if !resolved.missing.is_empty() {
        eprintln!(
            "note: {} of {} instructions of {split} have no prediction and were not scored",
            resolved.missing.len(),
            dataset.num_instructions()
        );
    }
    let summary = Summary::of(scored.iter().map(|(_, m)| m));
    if let Some(path) = &args.per_episode {
        write_per_episode(path, scored.iter().map(|(id, m)| (id.clone(), m)))?;
    }
    print_summary(&split, &summary, args.format)?;
    std::mem::forget((scored, resolved, predictions, graphs));
    Ok(())
}
