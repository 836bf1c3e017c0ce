//! `--model sg`: the Structure Generator's recurrent-stage weights, the shipped model's
//! structure stage alone.

use anyhow::Result;
use worldmodel::{Stage, WorldModel};

use super::{
    Checkpoints, PaperTable1, Predictor, StructureRow, Tier, WorldModelInfo, WorldModelKind,
};
use crate::world_eval::load_stage;

/// The registry's entry.
pub const MODEL: WorldModelKind = WorldModelKind::new(&WorldModelInfo {
    name: "sg",
    help: "Structure Generator, recurrent-stage weights (the shipped model; its structure stage alone)",
    tier: Tier::Recurrent,
    needs_structure_gen: true,
    predictor: Predictor::Model(recurrent),
    structure: Some(StructureRow {
        name: "Structure Generator (recurrent)",
        in_table: true,
        paper: Some(PaperTable1 {
            val_seen: [(84.7, 65.9), (85.1, 70.2), (84.6, 72.7)],
            val_unseen: [(77.5, 50.9), (76.6, 55.7), (76.8, 60.8)],
        }),
        via: None,
    }),
    language: None,
});

/// The recurrent stage of the Structure Generator.
pub fn recurrent(checkpoints: &Checkpoints<'_>) -> Result<Box<dyn WorldModel + Send>> {
    Ok(Box::new(load_stage(
        checkpoints.structure,
        Stage::Recurrent,
    )?))
}
