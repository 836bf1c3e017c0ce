//! `vln-bench obs`: the ground-truth observations — the object map behind them, building
//! and caching every viewpoint's panorama and features, and the grounding measurement that
//! chose their layers.

mod build;
mod grounding;
mod stats;

use anyhow::Result;

use super::Globals;

/// Subcommands of `vln-bench obs`.
#[derive(Debug, clap::Subcommand)]
pub enum ObsCommand {
    /// Triangulate every annotated object of every scan and report how well the centroids
    /// fit the boxes
    Stats {
        /// Print one JSON object instead of a summary
        #[arg(long)]
        json: bool,
        /// How the box-centre rays of an object become its centroid
        #[arg(long, value_enum, default_value_t = stats::Method::Robust)]
        triangulation: stats::Method,
    },
    /// Build (and cache) the ground-truth panoramas and features of every included viewpoint
    Build(build::BuildArgs),
    /// Measure, for each layer setting, how many of the object classes an instruction
    /// mentions appear along the gold path versus along a random walk
    Grounding {
        /// The split whose instructions and gold paths are used
        #[arg(long, default_value = "val_unseen")]
        split: String,
        /// Print JSON instead of a table
        #[arg(long)]
        json: bool,
    },
}

pub fn run(g: &Globals, cmd: ObsCommand) -> Result<()> {
    match cmd {
        ObsCommand::Stats {
            json,
            triangulation,
        } => stats::run(g, json, triangulation),
        ObsCommand::Build(args) => build::run(g, args),
        ObsCommand::Grounding { split, json } => grounding::run(g, &split, json),
    }
}
