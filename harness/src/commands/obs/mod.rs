//! `vln-bench obs`: the ground-truth observations — the object map behind them, building
//! and caching every viewpoint's panorama and features, and the grounding measurement that
//! chose their layers.

mod build;
mod grounding;
mod layers;
mod stats;

use anyhow::Result;

use super::args::{Globals, Json, SplitNameOrUnseen};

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
    /// Build (and cache) the ground-truth observations of every included viewpoint: all
    /// layers and the structure's features
    Build(build::BuildArgs),
    /// Measure, for each observation layer (structure, language, detections, all), how many
    /// of an instruction's words appear along the gold path versus a random walk, and how
    /// often the neighbour holding the most of them is the gold next step
    #[command(mut_arg("split", |a| a.help("The split whose instructions and gold paths are used")))]
    Grounding {
        #[command(flatten)]
        split: SplitNameOrUnseen,
        #[command(flatten)]
        json: Json,
        /// Compare instead the annotation layer settings of the structure (own, far:R), by
        /// the object classes instructions mention
        #[arg(long)]
        settings: bool,
    },
}

pub fn run(g: &Globals, cmd: ObsCommand) -> Result<()> {
    match cmd {
        ObsCommand::Stats {
            json,
            triangulation,
        } => stats::run(g, json.json, triangulation),
        ObsCommand::Build(args) => build::run(g, args),
        ObsCommand::Grounding {
            split,
            json,
            settings: true,
        } => grounding::run_settings(g, split.split, json.json),
        ObsCommand::Grounding { split, json, .. } => grounding::run(g, split.split, json.json),
    }
}
