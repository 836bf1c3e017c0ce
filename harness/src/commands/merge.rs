//! `vln-bench merge`: combines the shards of a run.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use harness::experiment::RunConfig;
use harness::runs::finish_run;
use harness::runs::journal::{read_records, Journal};
use harness::runs::shard::Shard;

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
}

pub fn run(_g: &Globals, args: MergeArgs) -> Result<()> {
    let start = Instant::now();
    let mut config: Option<RunConfig> = None;
    let mut records = BTreeMap::new();
    let mut shards = Vec::new();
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
            ..c
        };
        match &config {
            None => config = Some(unsharded),
            Some(first) if *first != unsharded => {
                bail!(
                    "{} is a run with other settings than {}",
                    dir.display(),
                    args.dirs[0].display()
                )
            }
            Some(_) => {}
        }
        for (id, r) in read_records(&dir.join("episodes.jsonl"))? {
            records.entry(id).or_insert(r);
        }
    }
    let Some(config) = config else {
        bail!("no run directories given");
    };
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
    let journal = Journal::open(&args.out, &config)?;
    for r in records.values().filter(|r| !journal.is_done(&r.instr_id)) {
        journal.append(r)?;
    }
    let records: Vec<_> = records.into_values().collect();
    finish_run(
        &args.out,
        &config.split,
        &records,
        args.submit.as_deref(),
        args.json.json,
        start,
    )
}
