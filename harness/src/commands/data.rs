//! `vln-bench data stats|verify|fetch|r4r`: what the data directory holds, whether it is
//! intact, filling it, and R4R built from its R2R splits.

use std::collections::{BTreeMap, HashSet};

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use r2r::boxes::load_scan_boxes;
use r2r::categories::Categories;
use r2r::connectivity::{load_graphs, read_scans};
use r2r::manifest::{verify, verify_with, ChecksumSource};
use r2r::r4r;
use r2r::{DataDir, Dataset, Split};
use rayon::prelude::*;
use serde::Serialize;

use super::args::{Globals, Json};
use harness::fetch::{fetch, Source};
use harness::timing::Timer;

/// Subcommands of `vln-bench data`.
#[derive(Debug, clap::Subcommand)]
pub enum DataCommand {
    /// Count scans, viewpoints, edges, paths, instructions and annotated objects
    Stats {
        #[command(flatten)]
        json: Json,
    },
    /// Check that every file of the reference data is present and matches the checksums
    /// compiled into this program (not the data dir's own MANIFEST.sha256, which whoever
    /// changed a file could have changed too)
    Verify {
        /// Check against this checksum list instead (another data set, e.g. a mirror's)
        #[arg(long, value_name = "FILE")]
        manifest: Option<std::path::PathBuf>,
    },
    /// Fill the data directory (created if needed), checksum-verified and resumable
    ///
    /// Files come from their pinned upstream URLs, or from `--from`: a local copy of a data
    /// directory or the base URL of a mirror with the same layout. The checksums are the
    /// source's MANIFEST.sha256 where it has one, else the pinned ones. Files already present
    /// with the right checksum are skipped; an interrupted download continues from its
    /// `.part` file. One fetch at a time fills a directory: a second is refused.
    Fetch {
        /// A local data directory or an http(s):// mirror base URL [default: the pinned
        /// upstream URLs]
        #[arg(long, value_name = "DIR|URL")]
        from: Option<String>,
    },
    /// Build R4R from R2R by the published rule (Jain et al., ACL 2019): join P1 to P2 of
    /// the same scan when P1's end is at most 3 m (shortest path, floor points) from P2's
    /// start, connect them by that shortest path, and pair every instruction of P1 with
    /// every instruction of P2; prints the published script's summary
    ///
    /// The file is in R2R's format (with R4R's extra keys), so every `--split` takes it.
    R4r {
        /// The R2R split to join: train, val_seen or val_unseen
        #[arg(long)]
        split: Split,
        /// Where to write the R4R episodes (JSON)
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
        /// Print the summary as JSON instead of text
        #[arg(long)]
        json: bool,
    },
}

/// Runs one `vln-bench data` subcommand.
pub fn run(g: &Globals, cmd: DataCommand) -> Result<()> {
    match cmd {
        DataCommand::Stats { json } => stats(g, json.json),
        DataCommand::Verify { manifest } => verify_cmd(g, manifest.as_deref()),
        DataCommand::Fetch { from } => fetch_cmd(g, from.as_deref()),
        DataCommand::R4r { split, out, json } => r4r_cmd(g, split, &out, json),
    }
}

fn r4r_cmd(g: &Globals, split: Split, out: &Path, json: bool) -> Result<()> {
    let mut timer = Timer::new(g.timing);
    if !split.has_gold() {
        bail!("the {split} split has no gold paths to join into R4R paths");
    }
    let data = g.data()?;
    let r2r = Dataset::load(&data, split)?;
    let built = r4r::generate(&data, &r2r, r4r::MAX_JOIN_DISTANCE)?;
    timer.phase("join paths");
    r4r::write(out, &built.paths)?;
    timer.phase("write");
    if json {
        println!("{}", serde_json::to_string(&built.summary)?);
    } else {
        println!("R4R from R2R {split} -> {}", out.display());
        println!("{}", built.summary);
    }
    Ok(())
}

fn fetch_cmd(g: &Globals, from: Option<&str>) -> Result<()> {
    let mut timer = Timer::new(g.timing);
    // Chosen like every data directory, but it need not exist yet.
    let target = DataDir::unchecked(DataDir::locate(g.data_dir.as_deref()));
    let report = fetch(target.root(), &Source::from_arg(from))?;
    timer.phase("fetch");
    println!("{}", report.summary(target.root()));
    Ok(())
}

#[derive(Debug, Serialize)]
struct SplitStats {
    paths: usize,
    instructions: usize,
    scans: usize,
}

#[derive(Debug, Serialize)]
struct Stats {
    scans: usize,
    included_viewpoints: usize,
    navigable_edges: usize,
    splits: BTreeMap<Split, SplitStats>,
    annotated_objects: usize,
    object_annotations: usize,
    unmapped_object_names: usize,
}

fn stats(g: &Globals, json: bool) -> Result<()> {
    let mut timer = Timer::new(g.timing);
    let data = g.data()?;
    let scans = read_scans(&data)?;
    let graphs = load_graphs(&data, &scans)?;
    timer.phase("load graphs");
    let mut splits = BTreeMap::new();
    for split in Split::ALL {
        let d = Dataset::load(&data, split)?;
        splits.insert(
            split,
            SplitStats {
                paths: d.paths.len(),
                instructions: d.num_instructions(),
                scans: d.scans().len(),
            },
        );
    }
    timer.phase("load splits");
    let categories = Categories::load(&data)?;
    let per_scan: Vec<(usize, usize, usize)> = graphs
        .par_iter()
        .map(|(_, graph)| -> Result<_> {
            let boxes = load_scan_boxes(&data, graph)?;
            let mut ids = HashSet::new();
            let mut annotations = 0;
            let mut unmapped = 0;
            for objects in &boxes {
                for o in objects {
                    ids.insert(o.id);
                    annotations += 1;
                    if categories.class_of(&o.name).is_none() {
                        unmapped += 1;
                    }
                }
            }
            Ok((ids.len(), annotations, unmapped))
        })
        .collect::<Result<_>>()?;
    timer.phase("load boxes and categories");
    let stats = Stats {
        scans: graphs.len(),
        included_viewpoints: graphs.values().map(|g| g.len()).sum(),
        navigable_edges: graphs.values().map(|g| g.num_edges()).sum(),
        splits,
        annotated_objects: per_scan.iter().map(|s| s.0).sum(),
        object_annotations: per_scan.iter().map(|s| s.1).sum(),
        unmapped_object_names: per_scan.iter().map(|s| s.2).sum(),
    };
    if json {
        println!("{}", serde_json::to_string_pretty(&stats)?);
    } else {
        println!("data dir: {}", data.root().display());
        println!("scans: {}", stats.scans);
        println!("included viewpoints: {}", stats.included_viewpoints);
        println!("navigable edges: {}", stats.navigable_edges);
        println!(
            "{:<11} {:>6} {:>13} {:>6}",
            "split", "paths", "instructions", "scans"
        );
        for (split, s) in &stats.splits {
            println!(
                "{:<11} {:>6} {:>13} {:>6}",
                split.name(),
                s.paths,
                s.instructions,
                s.scans
            );
        }
        println!(
            "annotated objects: {} ({} viewpoint-object annotations, {} with an unmapped category)",
            stats.annotated_objects, stats.object_annotations, stats.unmapped_object_names
        );
    }
    Ok(())
}

fn verify_cmd(g: &Globals, manifest: Option<&std::path::Path>) -> Result<()> {
    let data = g.data()?;
    let report = match manifest {
        Some(m) => verify_with(&data, m)?,
        None => verify(&data)?,
    };
    let source = match &report.source {
        ChecksumSource::File(f) => f.display().to_string(),
        ChecksumSource::Pinned => "the pinned checksums".to_string(),
    };
    if report.ok() {
        println!("ok: {} files present and matching {source}", report.checked);
        return Ok(());
    }
    for m in &report.missing {
        eprintln!("missing: {m}");
    }
    for m in &report.mismatched {
        eprintln!("checksum mismatch: {m}");
    }
    anyhow::bail!(
        "{}: {} files missing and {} changed (checked against {source}); refill it with `vln-bench data fetch`",
        data.root().display(),
        report.missing.len(),
        report.mismatched.len()
    )
}
