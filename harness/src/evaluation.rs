//! Scoring an agent's predictions with the official R2R metrics: what `vln-bench eval` and
//! the Python `vln_bench.evaluate` share, so that both give the same numbers.
//!
//! Predictions come from a leaderboard-format file, a run directory of `vln-bench run` (or
//! its journal), or a list built in memory; [`evaluate`] checks them against a split's gold
//! paths ([`r2r::submission::check`]) and scores every valid one.

use std::collections::BTreeMap;
use std::ffi::OsStr;
use std::path::Path;

use anyhow::{bail, Result};
use r2r::metrics::{score, EpisodeMetrics, Summary};
use r2r::submission::{
    check, read_prediction_file, CheckOptions, InvalidEntry, PredictionFile, LISTED_INVALID,
};
use r2r::{Dataset, Episode, NavGraph};
use rayon::prelude::*;

use crate::runs::journal::JOURNAL_FILE;
use crate::runs::predictions_of_run;

/// The episodes of `split` and the graphs of their scans, for scoring: the test split is
/// refused (it has no gold paths; the leaderboard scores it).
pub fn load_gold(
    data: &r2r::DataDir,
    split: &r2r::episode_file::SplitArg,
) -> Result<(Dataset, BTreeMap<String, NavGraph>)> {
    if !split.has_gold() {
        bail!(
            "the {split} split has no gold paths, so predictions of it cannot be scored here; \
             submit them to the R2R leaderboard"
        );
    }
    Ok(split.load(data)?)
}

/// A leaderboard file, or the trajectories of a run directory (given as the directory or as
/// its journal, which is JSON Lines and would otherwise fail as "not JSON").
pub fn read_any(path: &Path) -> Result<PredictionFile> {
    if path.is_dir() {
        return Ok(PredictionFile::from_predictions(predictions_of_run(path)?));
    }
    if path.file_name() == Some(OsStr::new(JOURNAL_FILE)) && path.is_file() {
        let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
        return Ok(PredictionFile::from_predictions(predictions_of_run(
            dir.unwrap_or(Path::new(".")),
        )?));
    }
    Ok(read_prediction_file(path)?)
}

/// The name of a table row of predictions read from `path`: the file's stem, or the run
/// directory's name (also when its journal was named).
pub fn label(path: &Path) -> String {
    let named = |p: &Path| p.file_name().map(|n| n.to_string_lossy().into_owned());
    let dir = if path.is_dir() {
        std::fs::canonicalize(path).ok()
    } else if path.file_name() == Some(OsStr::new(JOURNAL_FILE)) {
        std::fs::canonicalize(path)
            .ok()
            .and_then(|p| p.parent().map(Path::to_path_buf))
    } else {
        None
    };
    dir.as_deref()
        .and_then(named)
        .or_else(|| path.file_stem().map(|s| s.to_string_lossy().into_owned()))
        .unwrap_or_else(|| path.display().to_string())
}

/// The scored predictions of one agent.
pub struct Evaluation<'a> {
    /// Every valid prediction's episode and metrics, in file order.
    pub scored: Vec<(Episode<'a>, EpisodeMetrics)>,
    /// Instructions of the split without a prediction.
    pub missing: Vec<String>,
    /// The invalid entries left out (only with [`CheckOptions::skip_invalid`]).
    pub skipped: Vec<InvalidEntry>,
}

impl Evaluation<'_> {
    /// The mean of each metric over the scored episodes.
    pub fn summary(&self) -> Summary {
        Summary::of(self.scored.iter().map(|(_, m)| m))
    }

    /// The summary as `vln-bench eval --format json` prints it: the official keys in the
    /// official order, then `skipped` (`count`, and each skipped `entry`, `instr_id`,
    /// `reason`) when `skip_invalid` was asked for.
    pub fn to_json(&self, options: CheckOptions) -> Result<String> {
        #[derive(serde::Serialize)]
        struct Skipped<'a> {
            count: usize,
            entries: &'a [InvalidEntry],
        }
        #[derive(serde::Serialize)]
        struct Printed<'a> {
            #[serde(flatten)]
            summary: Summary,
            #[serde(skip_serializing_if = "Option::is_none")]
            skipped: Option<Skipped<'a>>,
        }
        let printed = Printed {
            summary: self.summary(),
            skipped: options.skip_invalid.then_some(Skipped {
                count: self.skipped.len(),
                entries: &self.skipped,
            }),
        };
        Ok(serde_json::to_string(&printed)?)
    }

    /// The note for stderr about what was not scored: instructions without a prediction and
    /// skipped entries, or `None` when everything was scored.
    pub fn note(&self, path: &Path, dataset: &Dataset) -> Option<String> {
        let notes: Vec<String> = [self.missing_note(dataset), self.skipped_note(path)]
            .into_iter()
            .flatten()
            .collect();
        (!notes.is_empty()).then(|| notes.join("\n"))
    }

    /// How many instructions have no prediction, when some have none.
    pub fn missing_note(&self, dataset: &Dataset) -> Option<String> {
        (!self.missing.is_empty()).then(|| {
            format!(
                "note: {} of {} instructions of {} have no prediction and were not scored",
                self.missing.len(),
                dataset.num_instructions(),
                dataset.label()
            )
        })
    }

    /// The skipped entries (their count and the first [`LISTED_INVALID`]), when some were.
    pub fn skipped_note(&self, path: &Path) -> Option<String> {
        if self.skipped.is_empty() {
            return None;
        }
        let mut text = format!(
            "note: skipped {} invalid entries of {}:",
            self.skipped.len(),
            path.display()
        );
        for e in self.skipped.iter().take(LISTED_INVALID) {
            text.push_str(&format!("\n  {e}"));
        }
        let more = self.skipped.len().saturating_sub(LISTED_INVALID);
        if more > 0 {
            text.push_str(&format!("\n  … and {more} more"));
        }
        Some(text)
    }
}

/// Checks `file` (read from `path`, named in messages) against `dataset` and scores every
/// valid prediction; an error when nothing is left to score.
pub fn evaluate<'a>(
    path: &Path,
    file: &PredictionFile,
    dataset: &'a Dataset,
    graphs: &BTreeMap<String, NavGraph>,
    options: CheckOptions,
) -> Result<Evaluation<'a>> {
    let resolved = check(path, file, dataset, graphs, options)?;
    let scored: Vec<(Episode<'a>, EpisodeMetrics)> = resolved
        .entries
        .par_iter()
        .map(|r| -> Result<_> {
            let graph = graphs
                .get(&r.episode.path.scan)
                .ok_or_else(|| anyhow::anyhow!("no graph for scan {}", r.episode.path.scan))?;
            Ok((r.episode, score(graph, &r.reference, &r.nodes)))
        })
        .collect::<Result<_>>()?;
    if scored.is_empty() {
        bail!(
            "{}: no trajectory to score (it holds no valid prediction for an instruction of {})",
            path.display(),
            dataset.label()
        );
    }
    Ok(Evaluation {
        scored,
        missing: resolved.missing,
        skipped: resolved.skipped,
    })
}
