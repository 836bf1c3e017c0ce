//! `vln-bench reproduce worldmodel`: the paper's Table 1 on val_seen and val_unseen, a plot
//! of mIOU against step, the upper bounds of what the context determines on each split,
//! best-of-k diversity, and rollouts along random walks over the 18 test scans; and the same
//! for the language layer (written by `harness::world_eval::reproduce`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;
use harness::world_eval::reproduce::{language_tables, structure_tables, Reproduction};
use harness::world_eval::world_models::Checkpoints;
use harness::world_eval::{checkpoint_path, World};
use r2r::Split;

use crate::commands::args::{at_least_one, count_in, Globals, SgCheckpoint};

/// The layers `reproduce worldmodel` writes tables of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Layer {
    /// Table 1 (mIOU), bounds, diversity and test walks of the structure
    Structure,
    /// Caption-word F1 and view R@1 of the language layer, its test walks and diversity
    Language,
}

/// Arguments of `vln-bench reproduce worldmodel`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("checkpoint", |a| a.help("The Structure Generator checkpoint (both stages)")))]
pub struct WorldmodelArgs {
    #[command(flatten)]
    checkpoint: SgCheckpoint,
    /// The View Generator checkpoint (both stages) [default: view_gen.safetensors beside
    /// --checkpoint]
    #[arg(long)]
    view_checkpoint: Option<PathBuf>,
    /// The layers to write tables of [default: structure, and language when the View
    /// Generator checkpoint exists]
    #[arg(long, value_enum, value_delimiter = ',')]
    layers: Option<Vec<Layer>>,
    /// Folder for the tables and plots
    #[arg(long, default_value = "results")]
    out_dir: PathBuf,
    /// Splits to evaluate
    #[arg(long, value_delimiter = ',', default_value = "val_seen,val_unseen")]
    splits: Vec<Split>,
    /// Random walks over the test scans to roll out along (0: skip; at most 100000)
    #[arg(long, default_value_t = 500, value_parser = count_in(0, 100_000))]
    test_walks: usize,
    /// Skip the best-of-k diversity measurement
    #[arg(long)]
    skip_diversity: bool,
    /// Only the first N paths of each split (quick checks; the tables then go elsewhere
    /// than results/, with --out-dir)
    #[arg(long, value_name = "N", value_parser = at_least_one())]
    limit: Option<usize>,
}

pub fn run(g: &Globals, args: WorldmodelArgs) -> Result<()> {
    let start = Instant::now();
    if let Some(n) = args.limit {
        // Tables of the first N paths are not Table 1: never over the committed ones,
        // however the folder is spelled.
        if harness::report::same_place(&args.out_dir, Path::new("results")) {
            anyhow::bail!(
                "--limit {n} gives tables of the first {n} paths only; write them elsewhere with --out-dir DIR, not over results/"
            );
        }
    }
    let checkpoint = checkpoint_path(&args.checkpoint.checkpoint)?;
    let views = args
        .view_checkpoint
        .clone()
        .unwrap_or_else(|| checkpoint.with_file_name("view_gen.safetensors"));
    let layers = match &args.layers {
        Some(l) => l.clone(),
        None if views.is_file() => vec![Layer::Structure, Layer::Language],
        None => {
            eprintln!(
                "reproduce worldmodel: no View Generator at {}: the language tables are skipped",
                views.display()
            );
            vec![Layer::Structure]
        }
    };
    let world = World::load(&g.data()?)?;
    let reproduction = Reproduction {
        splits: &args.splits,
        limit: args.limit,
        test_walks: args.test_walks,
        diversity: !args.skip_diversity,
        out_dir: &args.out_dir,
    };
    let mut summary = Vec::new();
    if layers.contains(&Layer::Structure) {
        summary.extend(structure_tables(&world, &checkpoint, &reproduction)?);
    }
    if layers.contains(&Layer::Language) {
        let ck = Checkpoints {
            structure: &checkpoint,
            views: &views,
        };
        summary.extend(language_tables(&world, &ck, &reproduction)?);
    }
    for s in &summary {
        println!("{s}");
    }
    println!(
        "reproduce worldmodel: wrote {} in {:.0} s",
        args.out_dir.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
