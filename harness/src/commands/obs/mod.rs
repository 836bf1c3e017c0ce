//! `vln-bench obs`: the ground-truth observations — the object map behind them, building
//! and caching every viewpoint's panorama and features, and the grounding measurement that
//! chose their layers.

mod build;
mod grounding;
mod stats;

use anyhow::Result;

use super::args::{Globals, Json, SplitOrUnseen};

/// Subcommands of `vln-bench obs`.
#[derive(Debug, clap::Subcommand)]
pub enum ObsCommand {
    /// Triangulate every annotated object of every scan and report how well the centroids
    /// fit the boxes
    Stats {
        #[command(flatten)]
        json: Json,
        /// How the box-centre rays of an object become its centroid
        #[arg(long, value_enum, default_value_t = stats::Method::Robust)]
        triangulation: stats::Method,
    },
    /// Build (and cache) the ground-truth panoramas and features of every included viewpoint
    Build(build::BuildArgs),
    /// Measure, for each layer setting, how many of the object classes an instruction
    /// mentions appear along the gold path versus along a random walk
    #[command(mut_arg("split", |a| a.help("The split whose instructions and gold paths are used")))]
    Grounding {
        #[command(flatten)]
        split: SplitOrUnseen,
        #[command(flatten)]
        json: Json,
    },
}

pub fn run(g: &Globals, cmd: ObsCommand) -> Result<()> {
    match cmd {
        ObsCommand::Stats {
            json,
            triangulation,
        } => stats::run(g, json.json, triangulation),
        ObsCommand::Build(args) => build::run(g, args),
        ObsCommand::Grounding { split, json } => grounding::run(g, split.split, json.json),
    }
}
