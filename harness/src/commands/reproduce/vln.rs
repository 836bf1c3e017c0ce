//! `vln-bench reproduce vln`: the paper's Table 3 — the planner with each observation source
//! at 1–3 plan steps, beside the greedy follower and beam search without look-ahead, with
//! paired-bootstrap intervals over R2R paths and the share of the Repeated → Ground-truth gap
//! that Pathdreamer closes (planned and written by `harness::table3`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;
use harness::experiment::Experiment;
use harness::report::same_place;
use harness::runs::shard::Shard;
use harness::table3::{cells, files};
use harness::timing::Timer;

use crate::commands::args::{Globals, Limit, ModelsDir, SplitNameOrUnseen};

/// Arguments of `vln-bench reproduce vln`.
#[derive(Debug, clap::Args)]
#[command(
    mut_arg("split", |a| a.help("The split (the paper's table is val_unseen)")),
    mut_arg("limit", |a| a.help("Only the first N episodes (for a quick look; the committed table uses all)"))
)]
pub struct VlnArgs {
    #[command(flatten)]
    split: SplitNameOrUnseen,
    #[command(flatten)]
    limit: Limit,
    #[command(flatten)]
    models: ModelsDir,
    /// Where the tables go (with --limit, somewhere else than results/)
    #[arg(long, default_value = DEFAULT_OUT)]
    out: PathBuf,
}

/// The committed tables' folder.
const DEFAULT_OUT: &str = "results";

pub fn run(g: &Globals, args: VlnArgs) -> Result<()> {
    let start = Instant::now();
    let split = args.split.split;
    if !split.has_gold() {
        anyhow::bail!("the test split has no gold paths to score the table on");
    }
    if let Some(n) = args.limit.limit {
        // A table of the first N episodes is not Table 3: it must not replace the
        // committed one, however the folder is spelled, and its file names do not say it
        // was limited.
        if same_place(&args.out, Path::new(DEFAULT_OUT)) {
            anyhow::bail!(
                "--limit {n} gives a table of the first {n} episodes only; write it elsewhere with --out DIR, not over the tables in {DEFAULT_OUT}/ ({} is that folder)",
                args.out.display()
            );
        }
    }
    let data = g.data()?;
    let exp = Experiment::load(&data, &split.into(), &args.models.models, true)?;
    if let Some(note) = exp.models.structure_only_note() {
        eprintln!("note: {note}");
    }
    let episodes = exp.episodes(Shard::ALL, args.limit.limit);
    let t = cells::reproduce(&exp, split, &episodes, &Timer::new(g.timing), start)?;
    files::write_tables(&args.out, split, args.limit.limit, &t)?;
    println!(
        "reproduce vln: {} cells on {} episodes in {:.1} s (wall)",
        t.cells.len(),
        episodes.len(),
        t.wall_seconds
    );
    Ok(())
}
