//! `vln-bench eval`: the official R2R metrics of a leaderboard-format file or a run directory,
//! and with `--baseline` their differences from another agent's on the same instructions.

use std::path::PathBuf;

use anyhow::Result;
use harness::evaluation::{evaluate, label, read_any};
use harness::paired;
use harness::report::{print_summary, summary_table, write_per_episode, Format};
use harness::timing::Timer;
use r2r::submission::CheckOptions;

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
    /// Score the valid entries and list the invalid ones (on stderr, and in the JSON under
    /// `skipped`) instead of refusing the file
    #[arg(long)]
    skip_invalid: bool,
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
    let options = CheckOptions {
        allow_missing: args.allow_missing,
        skip_invalid: args.skip_invalid,
    };
    let ours = evaluate(&args.predictions, &predictions, &dataset, &graphs, options)?;
    timer.phase(&format!("check and score {}", args.predictions.display()));
    if let Some(note) = ours.note(&args.predictions, &dataset) {
        eprintln!("{note}");
    }
    let summary = ours.summary();
    if let Some(path) = &args.per_episode {
        write_per_episode(path, ours.scored.iter().map(|(e, m)| (e.instr_id(), m)))?;
    }
    let name = label(&args.predictions);
    let (Some(base_path), Some(base)) = (&args.baseline, baseline) else {
        match args.format {
            Format::Json => println!("{}", ours.to_json(options)?),
            Format::Md => print_summary(&name, &summary, args.format)?,
        }
        std::mem::forget((ours, predictions, graphs));
        return Ok(());
    };
    let theirs = evaluate(base_path, &base, &dataset, &graphs, options)?;
    timer.phase(&format!("check and score {}", base_path.display()));
    if let Some(note) = theirs.skipped_note(base_path) {
        eprintln!("{note}");
    }
    let paired = paired::compare(
        &ours.scored,
        &theirs.scored,
        &args.predictions.display().to_string(),
        &base_path.display().to_string(),
    )?;
    timer.phase("paired comparison");
    match args.format {
        Format::Json => {
            let mut out: serde_json::Value = serde_json::from_str(&ours.to_json(options)?)?;
            if let Some(map) = out.as_object_mut() {
                map.insert("paired".into(), serde_json::to_value(&paired)?);
            }
            println!("{out}");
        }
        Format::Md => {
            print!("{}", summary_table(&name, &summary));
            println!();
            let base_name = label(base_path);
            print!("{}", paired::table([&name, &base_name], &summary, &paired));
        }
    }
    std::mem::forget((ours, theirs, predictions, base, graphs));
    Ok(())
}
