//! `vln-bench worldmodel diversity`: best-of-k mIOU of prior samples at step 1.

use std::path::PathBuf;

use anyhow::Result;
use serde::Serialize;
use worldmodel::eval::{best_of_k, Sequence};
use worldmodel::{Stage, StructureGenerator};

use super::{bar, checkpoint_path, pct, World, DEFAULT_CHECKPOINT};
use crate::commands::Globals;

/// Arguments of `vln-bench worldmodel diversity`.
#[derive(Debug, clap::Args)]
pub struct DiversityArgs {
    /// The split whose gold paths give the step-1 targets
    #[arg(long, default_value = "val_unseen", conflicts_with = "paths")]
    split: String,
    /// Any R2R-format JSON file instead of a split
    #[arg(long, value_name = "FILE")]
    paths: Option<PathBuf>,
    /// The values of k
    #[arg(long, value_delimiter = ',', default_value = "1,4,8")]
    samples: Vec<usize>,
    /// Ground-truth context viewpoints
    #[arg(long, default_value_t = 1)]
    context: usize,
    /// Seed of the prior samples
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The Structure Generator checkpoint (recurrent-stage weights)
    #[arg(long, default_value = DEFAULT_CHECKPOINT)]
    checkpoint: PathBuf,
    /// Print JSON instead of a table
    #[arg(long)]
    json: bool,
}

/// Best-of-k results.
#[derive(Debug, Clone, Serialize)]
pub struct Diversity {
    /// Where the paths came from.
    pub paths: String,
    /// Ground-truth context viewpoints.
    pub context: usize,
    /// Sequences evaluated.
    pub sequences: usize,
    /// Seed of the samples.
    pub seed: u64,
    /// mIOU (void excluded) of the prior mean.
    pub prior_mean: Option<f64>,
    /// (k, best-of-k mIOU).
    pub best_of: Vec<(usize, Option<f64>)>,
}

/// Measures best-of-k on `seqs`.
pub fn measure(
    world: &World,
    sg: &StructureGenerator,
    seqs: &[Sequence],
    label: &str,
    context: usize,
    ks: &[usize],
    seed: u64,
) -> Result<Diversity> {
    if ks.is_empty() || ks.contains(&0) {
        anyhow::bail!("--samples needs positive values of k, e.g. 1,4,8");
    }
    if context == 0 {
        anyhow::bail!("--context must be at least 1");
    }
    let n = seqs.iter().filter(|s| s.nodes.len() > context).count();
    let pb = bar(n, "best-of-k");
    let (best_of, prior_mean) =
        best_of_k(sg, &world.eval_world(), seqs, context, ks, seed, &|d| {
            pb.inc(d as u64)
        })?;
    pb.finish_and_clear();
    Ok(Diversity {
        paths: label.to_string(),
        context,
        sequences: n,
        seed,
        prior_mean,
        best_of,
    })
}

/// The Markdown table of a measurement.
pub fn markdown(d: &Diversity) -> String {
    let mut s = format!(
        "Best-of-k step-1 mIOU (void excluded) of Structure Generator prior samples on {}, context {}, {} sequences, seed {}:\n\n| k | best-of-k mIOU |\n|---:|---:|\n",
        d.paths, d.context, d.sequences, d.seed
    );
    for (k, v) in &d.best_of {
        s.push_str(&format!("| {k} | {} |\n", pct(*v)));
    }
    s.push_str(&format!("| prior mean | {} |\n", pct(d.prior_mean)));
    s
}

pub fn run(g: &Globals, args: DiversityArgs) -> Result<()> {
    let sg = StructureGenerator::load_stage(&checkpoint_path(&args.checkpoint)?, Stage::Recurrent)?;
    let world = World::load(g)?;
    let (seqs, label) = world.sequences(Some(&args.split), args.paths.as_deref())?;
    let d = measure(
        &world,
        &sg,
        &seqs,
        &label,
        args.context,
        &args.samples,
        args.seed,
    )?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&d)?);
    } else {
        print!("{}", markdown(&d));
    }
    Ok(())
}
