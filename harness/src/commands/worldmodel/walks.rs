//! `vln-bench worldmodel walks`: random walks over a split's scans, in R2R format, so that
//! `worldmodel eval --paths` can roll out along trajectories on scans the model never saw
//! (e.g. the 18 test scans, which hold no gold paths).

use std::path::PathBuf;

use anyhow::Result;
use r2r::{Dataset, Split};
use worldmodel::eval::random_walk_paths;

use super::{write_file, World};
use crate::commands::Globals;

/// Arguments of `vln-bench worldmodel walks`.
#[derive(Debug, clap::Args)]
pub struct WalksArgs {
    /// Walk over the scans of this split (train, val_seen, val_unseen, test)
    #[arg(long)]
    split: String,
    /// Number of walks (spread round robin over the scans)
    #[arg(long, default_value_t = 500)]
    count: usize,
    /// Shortest walk, in viewpoints
    #[arg(long, default_value_t = 5)]
    min_len: usize,
    /// Longest walk, in viewpoints
    #[arg(long, default_value_t = 7)]
    max_len: usize,
    /// Seed (walk i uses the stream (seed, i))
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The file to write
    #[arg(long)]
    out: PathBuf,
}

pub fn run(g: &Globals, args: WalksArgs) -> Result<()> {
    if args.min_len < 2 || args.max_len < args.min_len {
        anyhow::bail!(
            "--min-len {} and --max-len {} must satisfy 2 <= min <= max",
            args.min_len,
            args.max_len
        );
    }
    let split: Split = args.split.parse()?;
    let world = World::load(g)?;
    let scans = Dataset::load(world.data(), split)?.scans();
    let graphs: Vec<_> = scans.iter().filter_map(|s| world.graphs().get(s)).collect();
    let walks = random_walk_paths(&graphs, args.count, args.min_len, args.max_len, args.seed);
    write_file(&args.out, serde_json::to_string_pretty(&walks)?.as_bytes())?;
    println!(
        "wrote {} random walks of {}..={} viewpoints over the {} scans of {split} to {}",
        walks.len(),
        args.min_len,
        args.max_len,
        graphs.len(),
        args.out.display()
    );
    Ok(())
}
