//! `vln-bench merge`: combines the shards of a run.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use harness::experiment::RunConfig;
use harness::lock::Lock;
use harness::runs::journal::{describe_difference, scan_records, Journal, JOURNAL_FILE};
use harness::runs::record::EpisodeRecord;
use harness::runs::shard::{select, Shard};
use harness::runs::{finish_run, rescore, shard_note};
use r2r::submission::{InvalidEntry, LISTED_INVALID};

use super::args::{Globals, MetricsJson};

/// Arguments of `vln-bench merge`.
#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// Run directories of the shards
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// Where to write the merged run
    #[arg(long)]
    out: PathBuf,
    /// Also write a leaderboard file (always written for the test split)
    #[arg(long)]
    submit: Option<PathBuf>,
    #[command(flatten)]
    json: MetricsJson,
    /// Merge the valid records and list the invalid ones (on stderr) instead of refusing
    /// the shards
    #[arg(long)]
    skip_invalid: bool,
}

pub fn run(g: &Globals, args: MergeArgs) -> Result<()> {
    let start = Instant::now();
    let out_dir = canonical(&args.out);
    if let Some(d) = args.dirs.iter().find(|d| canonical(d) == out_dir) {
        bail!(
            "--out {} is one of the shards being merged ({}); merge into another directory",
            args.out.display(),
            d.display()
        );
    }
    let mut config: Option<RunConfig> = None;
    let mut shards = Vec::new();
    let mut read = Vec::new();
    for dir in &args.dirs {
        let file = dir.join("config.json");
        let text = std::fs::read_to_string(&file).with_context(|| {
            format!("{} is not a run directory (no config.json)", dir.display())
        })?;
        let c: RunConfig = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a run config", file.display()))?;
        shards.push(c.shard);
        let unsharded = RunConfig {
            shard: Shard::ALL,
            ..c.clone()
        };
        match &config {
            None => config = Some(unsharded),
            Some(first) if *first != unsharded => {
                bail!(
                    "{} is a run with other settings than {} ({})",
                    dir.display(),
                    args.dirs[0].display(),
                    describe_difference(&unsharded, first)
                )
            }
            Some(_) => {}
        }
        let journal = dir.join(JOURNAL_FILE);
        let lines = scan_records(&journal)?;
        if lines.torn {
            eprintln!(
                "note: {} ends with a partial line (a run interrupted mid-write); that episode is not merged",
                journal.display()
            );
        }
        read.push((c, journal, lines.records));
    }
    let Some(config) = config else {
        bail!("no run directories given");
    };
    let data = g.data()?;
    let (dataset, graphs) = config.split.load(&data)?;
    config.check_data(&data, &args.dirs[0])?;
    // Each shard's records must be episodes of that shard; then every metric is recomputed.
    let mut checked = Vec::new();
    let mut notes = Vec::new();
    for (c, journal, records) in read {
        let allowed = select(&dataset, c.shard, c.limit);
        notes.extend(shard_note(&journal, c.shard, &records, allowed.len()));
        let own: Vec<_> = records.into_iter().map(|r| (journal.clone(), r)).collect();
        let (rescored, skipped) = rescore(own, &allowed, &dataset, &graphs, args.skip_invalid)?;
        note_skipped(&journal, &skipped);
        checked.extend(rescored.into_iter().map(|r| (journal.clone(), r)));
    }
    let (records, skipped) = rescore(
        checked,
        &select(&dataset, Shard::ALL, config.limit),
        &dataset,
        &graphs,
        args.skip_invalid,
    )?;
    note_skipped(&args.out, &skipped);
    if records.is_empty() {
        bail!(
            "the run directories hold no finished episodes ({})",
            args.dirs
                .iter()
                .map(|d| d.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    // Said once the merge is known to go ahead: a refused one gets its one line.
    for note in notes {
        eprintln!("note: {note}");
    }
    shards.sort_by_key(|s| (s.count, s.index));
    shards.dedup();
    if let Some(n) = shards.first().map(|s| s.count) {
        if shards.len() != n || shards.iter().any(|s| s.count != n) {
            eprintln!(
                "note: merging shards {:?}, not all shards of one split",
                shards.iter().map(ToString::to_string).collect::<Vec<_>>()
            );
        }
    }
    // Held until the summary is written, as a run holds its directory.
    let _lock = Lock::dir(&args.out)?;
    replace_run(&args.out, &config, &records)?;
    finish_run(
        &args.out,
        &config.split,
        &records,
        args.submit.as_deref(),
        args.json.json,
        start,
    )
}

/// Says on stderr which records of `what` were left out as invalid.
fn note_skipped(what: &Path, skipped: &[InvalidEntry]) {
    if skipped.is_empty() {
        return;
    }
    eprintln!(
        "note: skipped {} invalid records of {}:",
        skipped.len(),
        what.display()
    );
    for e in skipped.iter().take(LISTED_INVALID) {
        eprintln!("  {e}");
    }
    if skipped.len() > LISTED_INVALID {
        eprintln!("  … and {} more", skipped.len() - LISTED_INVALID);
    }
}

/// A path made absolute where it exists, to tell whether two names are one directory.
fn canonical(p: &Path) -> PathBuf {
    std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf())
}

/// Makes `dir` hold exactly the merged run, whatever it held before (an older merge
/// included): the old config goes first, so that an interruption leaves a directory that a
/// rerun of `merge` replaces and that `run` refuses (episodes without a config), never a
/// mix of old and new episodes under one config.
fn replace_run(dir: &Path, config: &RunConfig, records: &[EpisodeRecord]) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let config_file = dir.join("config.json");
    match std::fs::remove_file(&config_file) {
        Ok(()) => eprintln!("note: replacing the run in {}", dir.display()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => {
            return Err(e).with_context(|| format!("cannot replace {}", config_file.display()))
        }
    }
    let mut lines = String::new();
    for r in records {
        lines.push_str(&serde_json::to_string(r)?);
        lines.push('\n');
    }
    let journal = dir.join(JOURNAL_FILE);
    r2r::fs::write_atomic(&journal, lines.as_bytes())
        .with_context(|| format!("cannot write {}", journal.display()))?;
    r2r::fs::write_atomic(
        &config_file,
        (serde_json::to_string_pretty(config)? + "\n").as_bytes(),
    )
    .with_context(|| format!("cannot write {}", config_file.display()))?;
    // Through the journal, which checks the config and the episodes read back.
    let reopened = Journal::open(dir, config)?;
    if reopened.done().len() != records.len() {
        bail!("{} did not read back as written", journal.display());
    }
    Ok(())
}
