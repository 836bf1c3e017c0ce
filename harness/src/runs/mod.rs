//! Runs that write their results as they go: one JSON line per finished episode, resumed
//! after an interruption, split into shards and merged back; and the [`regression`] tables
//! a fixed subset of them is compared with.

pub mod journal;
pub mod record;
pub mod regression;
pub mod shard;

use std::path::{Path, PathBuf};
use std::time::Instant;

use std::collections::BTreeMap;

use anyhow::{anyhow, bail, Context, Result};
use r2r::episode_file::SplitSource;
use r2r::metrics::Summary;
use r2r::submission::{write_predictions, CheckOptions, InvalidEntry, Prediction, PredictionFile};

use crate::lock::Lock;
use crate::report::{print_summary, Format};
use journal::JOURNAL_FILE;
use record::EpisodeRecord;

/// The metrics of records (those of the test split have none), summed in instr_id order so
/// that a merged or resumed run gives the same numbers to the last bit.
pub fn summarize(records: &[EpisodeRecord]) -> Summary {
    let mut sorted: Vec<&EpisodeRecord> = records.iter().collect();
    sorted.sort_by(|a, b| a.instr_id.cmp(&b.instr_id));
    Summary::of(sorted.iter().filter_map(|r| r.metrics.as_ref()))
}

/// The trajectories of a run directory's journal, as predictions (`vln-bench eval` reads a
/// run like a leaderboard file): of an instruction recorded twice the first record, as a
/// resumed run reads it; a partial last line is left out and the file left as it is.
pub fn predictions_of_run(dir: &Path) -> Result<Vec<Prediction>> {
    let journal = dir.join(JOURNAL_FILE);
    if !journal.is_file() {
        bail!(
            "{} is a directory without {JOURNAL_FILE}: not a run directory of `vln-bench run`",
            dir.display()
        );
    }
    let mut seen = std::collections::HashSet::new();
    Ok(journal::scan_records(&journal)?
        .records
        .into_iter()
        .filter(|r| seen.insert(r.instr_id.clone()))
        .map(|r| Prediction {
            instr_id: r.instr_id,
            trajectory: r.trajectory,
        })
        .collect())
}

/// What to say of a shard (the journal `journal`, read as `records`) that is not complete
/// or still being written: how many of its `selected` episodes it holds, and who is
/// writing it (`None` for a finished, complete shard).
pub fn shard_note(
    journal: &Path,
    shard: shard::Shard,
    records: &[EpisodeRecord],
    selected: usize,
) -> Option<String> {
    let dir = journal.parent().unwrap_or(Path::new("."));
    let held = records
        .iter()
        .map(|r| r.instr_id.as_str())
        .collect::<std::collections::BTreeSet<_>>()
        .len();
    let writer = Lock::holder(dir, true);
    if held >= selected && writer.is_none() {
        return None;
    }
    Some(format!(
        "{} (shard {shard}) holds {held} of its {selected} episodes{}",
        dir.display(),
        writer.map_or(String::new(), |w| format!(
            "; it is still being written ({w})"
        ))
    ))
}

/// Refuses to score the run directory `path` (or its journal) against other episodes than
/// the ones it was planned on, as its `config.json` records them: a variant of a split with
/// the same instruction ids would otherwise be scored against the other one's gold paths.
/// A predictions file, or a run directory without a config, is not checked.
pub fn check_run_episodes(path: &Path, dataset: &r2r::Dataset) -> Result<()> {
    /// Only the episodes of a config are read.
    #[derive(serde::Deserialize)]
    struct Planned {
        split: SplitSource,
    }
    let dir = if path.is_dir() {
        path
    } else if path.file_name() == Some(std::ffi::OsStr::new(JOURNAL_FILE)) {
        path.parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."))
    } else {
        return Ok(());
    };
    let config = dir.join("config.json");
    let Ok(text) = std::fs::read_to_string(&config) else {
        return Ok(());
    };
    let planned: Planned = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a run config", config.display()))?;
    let now = dataset.source();
    if planned.split != now {
        bail!(
            "{} was planned on {}, not {}: score it with --split {}",
            path.display(),
            planned.split.label(),
            now.label(),
            planned.split.label()
        );
    }
    Ok(())
}

/// Checks records written by runs against the split they claim to belong to and recomputes
/// their metrics from their trajectories: a record is never trusted for its own numbers.
///
/// `records` come with the file they were read from (for the messages). Every instr_id must
/// be one of `allowed` (the episodes the run was to plan: its split, shard and limit), each
/// trajectory a walk of its scan's graph from the episode's start; an instr_id recorded
/// twice must be recorded the same way both times. Every record that breaks a rule is named
/// in one error, or with `skip_invalid` left out and returned beside the rest (`entry` is
/// its position in `records`). Returns one record per instr_id, in instr_id order, with the
/// metrics of its trajectory against the gold path (none when the split has no gold paths).
pub fn rescore(
    records: Vec<(PathBuf, EpisodeRecord)>,
    allowed: &[r2r::Episode<'_>],
    dataset: &r2r::Dataset,
    graphs: &BTreeMap<String, r2r::NavGraph>,
    skip_invalid: bool,
) -> Result<(Vec<EpisodeRecord>, Vec<InvalidEntry>)> {
    let allowed: BTreeMap<String, ()> = allowed.iter().map(|e| (e.instr_id(), ())).collect();
    let total = records.len();
    // Messages name the first file read (each reason names its own).
    let label = records.first().map(|(f, _)| f.clone()).unwrap_or_default();
    let mut invalid = Vec::new();
    let mut by_id: BTreeMap<String, (usize, PathBuf, EpisodeRecord)> = BTreeMap::new();
    for (i, (file, r)) in records.into_iter().enumerate() {
        let mut bad = |reason: String| {
            invalid.push(InvalidEntry {
                entry: i,
                instr_id: Some(r.instr_id.clone()),
                reason,
            })
        };
        if !allowed.contains_key(&r.instr_id) {
            bad(format!(
                "{}: episode {} is not one of the episodes this run plans ({}{})",
                file.display(),
                r.instr_id,
                dataset.describe(),
                if dataset.episode(&r.instr_id).is_some() {
                    ", but outside its shard or --limit"
                } else {
                    ""
                }
            ));
            continue;
        }
        match by_id.get(&r.instr_id) {
            Some((_, first, old)) if old != &r => bad(format!(
                "episode {} is recorded differently in {} and {}",
                r.instr_id,
                first.display(),
                file.display()
            )),
            Some(_) => {}
            None => {
                by_id.insert(r.instr_id.clone(), (i, file, r));
            }
        }
    }
    let file = PredictionFile {
        predictions: by_id
            .values()
            .map(|(_, _, r)| Prediction {
                instr_id: r.instr_id.clone(),
                trajectory: r.trajectory.clone(),
            })
            .collect(),
        positions: by_id.values().map(|(i, _, _)| *i).collect(),
        malformed: Vec::new(),
    };
    // Every trajectory is checked, so that one error lists the bad records of every kind.
    let options = CheckOptions {
        allow_missing: true,
        skip_invalid: true,
    };
    let resolved = r2r::submission::check(&label, &file, dataset, graphs, options)?;
    invalid.extend(resolved.skipped);
    invalid.sort_by_key(|e| e.entry);
    if !invalid.is_empty() && !skip_invalid {
        return Err(r2r::Error::InvalidEntries {
            path: label,
            entries: total,
            invalid,
        }
        .into());
    }
    let mut checked: BTreeMap<String, r2r::submission::Resolved<'_>> = resolved
        .entries
        .into_iter()
        .map(|e| (e.episode.instr_id(), e))
        .collect();
    let gold = dataset.source().has_gold();
    let mut kept = Vec::with_capacity(checked.len());
    for (id, (_, _, mut r)) in by_id {
        // Records whose trajectory was skipped as invalid are not in `checked`.
        let Some(entry) = checked.remove(&id) else {
            continue;
        };
        r.metrics = if gold {
            let graph = graphs
                .get(&entry.episode.path.scan)
                .ok_or_else(|| anyhow!("no graph for scan {}", entry.episode.path.scan))?;
            Some(r2r::metrics::score(graph, &entry.reference, &entry.nodes))
        } else {
            None
        };
        kept.push(r);
    }
    Ok((kept, invalid))
}

/// Writes `summary.json` of a run directory (none on the test split, whose summary would
/// be zeros that look like results) and returns the summary.
pub fn write_summary(
    dir: &Path,
    split: &SplitSource,
    records: &[EpisodeRecord],
) -> Result<Summary> {
    if records.is_empty() {
        bail!("{} holds no finished episodes to summarise", dir.display());
    }
    let summary = summarize(records);
    if split.has_gold() {
        crate::report::write_json(&dir.join("summary.json"), &summary)?;
    } else {
        let stale = dir.join("summary.json");
        if stale.is_file() {
            std::fs::remove_file(&stale)
                .with_context(|| format!("cannot remove {}", stale.display()))?;
        }
    }
    Ok(summary)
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
    let summary = write_summary(dir, split, records)?;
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
