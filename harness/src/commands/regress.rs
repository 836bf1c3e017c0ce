//! `vln-bench regress`: reruns a fixed subset of the planning cells and compares every
//! episode with the committed tables in `results/regression/`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use harness::experiment::{default_plan, seconds, Experiment};
use harness::planner::PhaseClock;
use harness::runs::regression::{cells, diff_tables, table, REGRESSION_EPISODES};
use harness::runs::shard::Shard;
use harness::timing::Timer;
use r2r::Split;

use super::args::{Globals, ModelsDir};

/// Arguments of `vln-bench regress`.
#[derive(Debug, clap::Args)]
pub struct RegressArgs {
    /// Rewrite the tables after an intended change instead of comparing
    #[arg(long)]
    update: bool,
    /// Where the tables live
    #[arg(long, default_value = "results/regression")]
    dir: PathBuf,
    #[command(flatten)]
    models: ModelsDir,
}

pub fn run(g: &Globals, args: RegressArgs) -> Result<()> {
    let start = Instant::now();
    // The committed tables are read before any cell runs: a missing one fails at once.
    let old: Vec<Option<String>> = cells()
        .into_iter()
        .map(|(obs, h)| {
            if args.update {
                return Ok(None);
            }
            let file = args.dir.join(format!("{}-h{h}.csv", obs.name()));
            std::fs::read_to_string(&file).map(Some).with_context(|| {
                format!(
                    "cannot read {} (create the tables with `vln-bench regress --update`)",
                    file.display()
                )
            })
        })
        .collect::<Result<_>>()?;
    let data = g.data()?;
    let exp = Experiment::load(&data, &Split::ValUnseen.into(), &args.models.models, true)?;
    let episodes = exp.episodes(Shard::ALL, Some(REGRESSION_EPISODES));
    // Removed when dropped, on an error too: regress always recomputes, from nothing.
    let scratch = tempfile::Builder::new()
        .prefix("vln-bench-regress-")
        .tempdir()
        .context("cannot create a scratch directory under the system's temp dir")?;
    let mut changed = Vec::new();
    let timer = Timer::new(g.timing);
    for ((obs, h), old) in cells().into_iter().zip(old) {
        let plan = default_plan(h);
        let config = exp.config(obs, plan, Shard::ALL);
        let name = format!("{}-h{h}", obs.name());
        let clock = PhaseClock::default();
        let dir = scratch.path().join(&name);
        let records = exp.run_cell(&config, &episodes, &dir, &name, &clock)?;
        timer.note(&format!("{name}: {}", clock.report()));
        let table = table(&records);
        let file = args.dir.join(format!("{name}.csv"));
        let Some(old) = old else {
            std::fs::create_dir_all(&args.dir)
                .with_context(|| format!("cannot create {}", args.dir.display()))?;
            r2r::fs::write_atomic(&file, table.as_bytes())
                .with_context(|| format!("cannot write {}", file.display()))?;
            eprintln!("wrote {}", file.display());
            continue;
        };
        let diff = diff_tables(&old, &table);
        if diff.is_empty() {
            eprintln!("{name}: {} episodes unchanged", records.len());
        } else {
            for line in &diff {
                eprintln!("{name}: {line}");
            }
            changed.push(format!("{name} ({} episodes)", diff.len()));
        }
    }
    drop(scratch);
    eprintln!("regress: {:.1} s", seconds(start));
    if !changed.is_empty() {
        bail!(
            "regression tables changed: {}; if intended, rerun with --update and commit results/regression",
            changed.join(", ")
        );
    }
    println!(
        "regress: {} cells x {} episodes {} {}",
        cells().len(),
        episodes.len(),
        if args.update { "written to" } else { "match" },
        args.dir.display()
    );
    Ok(())
}
