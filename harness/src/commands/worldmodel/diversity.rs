//! `vln-bench worldmodel diversity`: best-of-k of prior samples at step 1 (mIOU of the
//! structure, or caption-word F1 of the language layer).

use std::path::PathBuf;

use anyhow::Result;
use harness::world_eval::diversity::{markdown, measure, measure_language};
use harness::world_eval::{load_stage, load_view_stage, World, DEFAULT_VIEW_CHECKPOINT};
use r2r::Split;
use worldmodel::{Pathdreamer, Stage};

use crate::commands::args::{
    at_least_one, count_in, Globals, Json, Layer, SgCheckpoint, MAX_SAMPLES,
};

/// Arguments of `vln-bench worldmodel diversity`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("checkpoint", |a| a.help("The Structure Generator checkpoint (recurrent-stage weights)")))]
pub struct DiversityArgs {
    /// The split whose gold paths give the step-1 targets
    #[arg(long, default_value = "val_unseen", conflicts_with = "paths")]
    split: Split,
    /// Any R2R-format JSON file instead of a split
    #[arg(long, value_name = "FILE")]
    paths: Option<PathBuf>,
    /// The values of k, the samples drawn per viewpoint (each 1 to 64)
    #[arg(long, value_delimiter = ',', default_value = "1,4,8", value_parser = count_in(1, MAX_SAMPLES))]
    samples: Vec<usize>,
    /// Ground-truth context viewpoints (at least 1)
    #[arg(long, default_value_t = 1, value_parser = at_least_one())]
    context: usize,
    /// Seed of the prior samples
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The layer: the Structure Generator's samples (mIOU) or the View Generator's over
    /// the Structure Generator's prior mean (caption-word F1)
    #[arg(long, value_enum, default_value = "structure")]
    layer: Layer,
    #[command(flatten)]
    checkpoint: SgCheckpoint,
    /// The View Generator checkpoint (for --layer language)
    #[arg(long, default_value = DEFAULT_VIEW_CHECKPOINT)]
    view_checkpoint: PathBuf,
    #[command(flatten)]
    json: Json,
}

pub fn run(g: &Globals, args: DiversityArgs) -> Result<()> {
    let sg = load_stage(&args.checkpoint.checkpoint, Stage::Recurrent)?;
    let world = World::load(&g.data()?)?;
    let (seqs, label) = world.sequences(Some(args.split), args.paths.as_deref())?;
    let d = if args.layer == Layer::Language {
        let size = sg.size();
        let model = Pathdreamer {
            structure: sg,
            views: Some(load_view_stage(
                &args.view_checkpoint,
                Stage::Recurrent,
                size,
            )?),
        };
        measure_language(
            &world,
            &model,
            &seqs,
            &label,
            args.context,
            &args.samples,
            args.seed,
        )?
    } else {
        measure(
            &world,
            &sg,
            &seqs,
            &label,
            args.context,
            &args.samples,
            args.seed,
        )?
    };
    if args.json.json {
        println!("{}", serde_json::to_string_pretty(&d)?);
    } else {
        print!("{}", markdown(&d));
    }
    Ok(())
}
