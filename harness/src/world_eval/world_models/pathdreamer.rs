//! `--model pathdreamer`: both stages — the shipped Structure Generator, then the View
//! Generator's recurrent-stage weights. Its structure layer is the Structure Generator's
//! (`sg`'s row), so Table 1 leaves it out.

use anyhow::Result;
use worldmodel::{Pathdreamer, Stage, WorldModel};

use super::{
    sg, Checkpoints, LanguageRow, Predictor, StructureRow, Tier, WorldModelInfo, WorldModelKind,
};
use crate::world_eval::{load_stage, load_view_stage};

/// The registry's entry.
pub const MODEL: WorldModelKind = WorldModelKind::new(&WorldModelInfo {
    name: "pathdreamer",
    help: "Both stages: the shipped Structure Generator, then the View Generator's recurrent-stage weights (on the structure layer the same as `sg`)",
    tier: Tier::Recurrent,
    needs_structure_gen: true,
    predictor: Predictor::Model(|ck| with_view_stage(ck, Stage::Recurrent)),
    structure: Some(StructureRow {
        name: "Structure Generator (recurrent)",
        in_table: false,
        paper: None,
        via: Some(sg::recurrent),
    }),
    language: Some(LanguageRow {
        name: "View Generator (recurrent)",
        in_table: true,
    }),
});

/// The recurrent Structure Generator, then the View Generator's weights of `stage`.
pub fn with_view_stage(
    checkpoints: &Checkpoints<'_>,
    stage: Stage,
) -> Result<Box<dyn WorldModel + Send>> {
    let structure = load_stage(checkpoints.structure, Stage::Recurrent)?;
    let size = structure.size();
    Ok(Box::new(Pathdreamer {
        structure,
        views: Some(load_view_stage(checkpoints.views, stage, size)?),
    }))
}
