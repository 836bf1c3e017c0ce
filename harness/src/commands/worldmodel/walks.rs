//! `vln-bench worldmodel walks`: random walks over a split's scans, in R2R format, so that
//! `worldmodel eval --paths` can roll out along trajectories on scans the model never saw
//! (e.g. the 18 test scans, which hold no gold paths).

use std::path::PathBuf;

use anyhow::Result;
use harness::report::write_file;
use harness::world_eval::World;
use worldmodel::sequences::random_walk_paths;

use crate::commands::args::{at_least_one, count_in, Globals, SplitName};

/// Arguments of `vln-bench worldmodel walks`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("split", |a| a.help("Walk over the scans of this split (train, val_seen, val_unseen, test)")))]
pub struct WalksArgs {
    #[command(flatten)]
    split: SplitName,
    /// Number of walks (spread round robin over the scans; 1 to 100000)
    #[arg(long, default_value_t = 500, value_parser = count_in(1, 100_000))]
    count: usize,
    /// Shortest walk, in viewpoints
    #[arg(long, default_value_t = 5, value_parser = at_least_one())]
    min_len: usize,
    /// Longest walk, in viewpoints
    #[arg(long, default_value_t = 7, value_parser = at_least_one())]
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
    let split = args.split.split;
    let world = World::load(&g.data()?)?;
    let graphs = world.split_graphs(split)?;
    let walks = random_walk_paths(&graphs, args.count, args.min_len, args.max_len, args.seed);
    if walks.is_empty() {
        anyhow::bail!(
            "no walk of {}..={} viewpoints without repeats was found on the {} scans of {split}; nothing written to {}",
            args.min_len,
            args.max_len,
            graphs.len(),
            args.out.display()
        );
    }
    if walks.len() < args.count {
        eprintln!(
            "note: only {} of the {} walks asked for were found (the others ran into dead ends)",
            walks.len(),
            args.count
        );
    }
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
