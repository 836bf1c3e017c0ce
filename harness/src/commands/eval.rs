//! `vln-bench eval`: the official R2R metrics of a leaderboard-format file or a run directory,
//! and with `--baseline` their differences from another agent's on the same instructions.

use std::collections::BTreeMap;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use harness::paired;
use harness::report::{print_summary, summary_table, write_per_episode, Format};
use harness::runs::journal::JOURNAL_FILE;
use harness::runs::predictions_of_run;
use harness::timing::Timer;
use r2r::metrics::{score, EpisodeMetrics, Summary};
use r2r::submission::{read_predictions, resolve, Prediction};
use r2r::{Dataset, Episode, NavGraph};
use rayon::prelude::*;

use super::args::{Globals, GoldSplit};

/// Arguments of `vln-bench eval`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("split", |a| a.help("The episodes the predictions answer: train, val_seen, val_unseen, or an R2R-format episode file (a file named like a split is given with a directory: ./train)")))]
pub struct EvalArgs {
    #[command(flatten)]
    split: GoldSplit,
    /// Predictions in the leaderboard format
    /// `[{"instr_id": "<path_id>_<k>", "trajectory": [[viewpoint, heading, elevation], ...]}]`,
    /// or a run directory of `vln-bench run` (or its `episodes.jsonl`)
    #[arg(value_name = "PREDICTIONS|RUN_DIR")]
    predictions: PathBuf,
    /// Another agent's predictions (file or run directory) on the same instructions: also
    /// print its metrics and the difference of each, with a paired 95% bootstrap interval
    /// over R2R paths (2,000 resamples, seed 2021)
    #[arg(long, value_name = "PREDICTIONS|RUN_DIR")]
    baseline: Option<PathBuf>,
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

/// A leaderboard file, or the trajectories of a run directory (given as the directory or as
/// its journal, which is JSON Lines and would otherwise fail as "not JSON").
fn read_any(path: &Path) -> Result<Vec<Prediction>> {
    if path.is_dir() {
        return predictions_of_run(path);
    }
    if path.file_name() == Some(OsStr::new(JOURNAL_FILE)) && path.is_file() {
        let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
        return predictions_of_run(dir.unwrap_or(Path::new(".")));
    }
    Ok(read_predictions(path)?)
}

/// The metrics of every trajectory of `predictions` (read from `path`) on `dataset`, and
/// how many instructions have none; checking and scoring are `timer` phases.
fn score_all<'a>(
    path: &Path,
    predictions: &[Prediction],
    dataset: &'a Dataset,
    graphs: &BTreeMap<String, NavGraph>,
    allow_missing: bool,
    timer: &mut Timer,
) -> Result<(Vec<(Episode<'a>, EpisodeMetrics)>, usize)> {
    let resolved = resolve(path, predictions, dataset, graphs, allow_missing)?;
    timer.phase(&format!("check trajectories of {}", path.display()));
    let scored: Vec<(Episode<'a>, EpisodeMetrics)> = resolved
        .entries
        .par_iter()
        .map(|r| {
            let graph = &graphs[&r.episode.path.scan];
            (r.episode, score(graph, &r.reference, &r.nodes))
        })
        .collect();
    timer.phase(&format!("score {}", path.display()));
    let missing = resolved.missing.len();
    std::mem::forget(resolved);
    Ok((scored, missing))
}

pub fn run(g: &Globals, args: EvalArgs) -> Result<()> {
    let mut timer = Timer::new(g.timing);
    let what = format!(
        "it cannot be scored here; submit {} to the R2R leaderboard",
        args.predictions.display()
    );
    let data = g.data()?;
    // The predictions are parsed while the episodes and their graphs load.
    let (loaded, (predictions, baseline)) = rayon::join(
        || args.split.load_gold(&data, &what),
        || {
            rayon::join(
                || read_any(&args.predictions),
                || args.baseline.as_deref().map(read_any).transpose(),
            )
        },
    );
    let (dataset, graphs) = loaded?;
    harness::runs::check_run_episodes(&args.predictions, &dataset)?;
    if let Some(base) = &args.baseline {
        harness::runs::check_run_episodes(base, &dataset)?;
    }
    // Ends with the process: handing tens of thousands of small allocations back to the
    // allocator would only add to the wall time.
    let dataset = std::mem::ManuallyDrop::new(dataset);
    let predictions = predictions?;
    let baseline = baseline?;
    timer.phase("load split, graphs and predictions");
    let (scored, missing) = score_all(
        &args.predictions,
        &predictions,
        &dataset,
        &graphs,
        args.allow_missing,
        &mut timer,
    )?;
    let split = dataset.label();
    if scored.is_empty() {
        bail!(
            "{}: no trajectory to score (it holds no prediction for an instruction of {split})",
            args.predictions.display()
        );
    }
    if missing > 0 {
        eprintln!(
            "note: {missing} of {} instructions of {split} have no prediction and were not scored",
            dataset.num_instructions()
        );
    }
    let summary = Summary::of(scored.iter().map(|(_, m)| m));
    if let Some(path) = &args.per_episode {
        write_per_episode(path, scored.iter().map(|(e, m)| (e.instr_id(), m)))?;
    }
    let (Some(base_path), Some(base)) = (&args.baseline, baseline) else {
        print_summary(&split, &summary, args.format)?;
        std::mem::forget((scored, predictions, graphs));
        return Ok(());
    };
    let (base_scored, _) = score_all(
        base_path,
        &base,
        &dataset,
        &graphs,
        args.allow_missing,
        &mut timer,
    )?;
    let paired = paired::compare(
        &scored,
        &base_scored,
        &args.predictions.display().to_string(),
        &base_path.display().to_string(),
    )?;
    timer.phase("paired comparison");
    match args.format {
        Format::Json => {
            let mut out = serde_json::to_value(summary)?;
            if let Some(map) = out.as_object_mut() {
                map.insert("paired".into(), serde_json::to_value(&paired)?);
            }
            println!("{out}");
        }
        Format::Md => {
            print!("{}", summary_table(&split, &summary));
            println!();
            print!("{}", paired::table(&summary, &paired));
        }
    }
    std::mem::forget((scored, base_scored, predictions, base, graphs));
    Ok(())
}
