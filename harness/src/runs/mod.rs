//! Runs that write their results as they go: one JSON line per finished episode, resumed
//! after an interruption, split into shards and merged back.

pub mod journal;
pub mod record;
pub mod shard;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;
use r2r::episode_file::SplitSource;
use r2r::metrics::Summary;
use r2r::submission::{write_predictions, Prediction};

use crate::report::{print_summary, Format};
use record::EpisodeRecord;

/// The metrics of records (those of the test split have none), summed in instr_id order so
/// that a merged or resumed run gives the same numbers to the last bit.
pub fn summarize(records: &[EpisodeRecord]) -> Summary {
    let mut sorted: Vec<&EpisodeRecord> = records.iter().collect();
    sorted.sort_by(|a, b| a.instr_id.cmp(&b.instr_id));
    Summary::of(sorted.iter().filter_map(|r| r.metrics.as_ref()))
}

/// Closes a run directory (`run`, `merge`): writes `summary.json` (and a leaderboard file
/// when asked, or on the test split) and prints the metrics (`json`: as one JSON object).
pub fn finish_run(
    dir: &Path,
    split: &SplitSource,
    records: &[EpisodeRecord],
    submit: Option<&Path>,
    json: bool,
    start: Instant,
) -> Result<()> {
    let summary = summarize(records);
    std::fs::write(
        dir.join("summary.json"),
        serde_json::to_string_pretty(&summary)? + "\n",
    )?;
    let submit = submit.map(PathBuf::from).or_else(|| {
        (!split.has_gold()).then(|| dir.join(format!("submit_{}.json", split.label())))
    });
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
            &split.label(),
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
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
