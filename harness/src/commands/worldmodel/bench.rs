//! `vln-bench worldmodel bench`: how fast the world model runs on this machine.

use anyhow::{bail, Result};
use harness::world_eval::bench::measure;
use std::path::PathBuf;

use harness::world_eval::{load_stage, optional_view_stage, World, DEFAULT_VIEW_CHECKPOINT};
use worldmodel::{Pathdreamer, Stage};

use crate::commands::args::{positive, Globals, Json, SgCheckpoint};

/// Arguments of `vln-bench worldmodel bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    #[command(flatten)]
    checkpoint: SgCheckpoint,
    /// The View Generator checkpoint (timed when the file exists)
    #[arg(long, default_value = DEFAULT_VIEW_CHECKPOINT)]
    view_checkpoint: PathBuf,
    /// Seconds to spend on each measurement (at least one repetition each)
    #[arg(long, default_value_t = 2.0, value_parser = positive)]
    seconds: f64,
    #[command(flatten)]
    json: Json,
}

pub fn run(g: &Globals, args: BenchArgs) -> Result<()> {
    if !(args.seconds > 0.0 && args.seconds.is_finite()) {
        bail!("--seconds {} must be positive", args.seconds);
    }
    let sg = load_stage(&args.checkpoint.checkpoint, Stage::Recurrent)?;
    let views = optional_view_stage(&args.view_checkpoint, sg.size())?;
    let model = Pathdreamer {
        structure: sg,
        views,
    };
    let world = World::load(&g.data()?)?;
    let report = measure(&world, &model, args.seconds)?;
    if args.json.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    print!("{}", report.text());
    Ok(())
}
