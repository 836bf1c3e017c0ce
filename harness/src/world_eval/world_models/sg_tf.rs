//! `--model sg-tf`: the Structure Generator's weights after teacher forcing only.

use worldmodel::Stage;

use super::{PaperTable1, Predictor, StructureRow, Tier, WorldModelInfo, WorldModelKind};
use crate::world_eval::load_stage;

/// The registry's entry.
pub const MODEL: WorldModelKind = WorldModelKind::new(&WorldModelInfo {
    name: "sg-tf",
    help: "Structure Generator, weights after teacher forcing only",
    tier: Tier::TeacherForcing,
    needs_structure_gen: true,
    predictor: Predictor::Model(|ck| {
        Ok(Box::new(load_stage(ck.structure, Stage::TeacherForcing)?))
    }),
    structure: Some(StructureRow {
        name: "Structure Generator (teacher forcing)",
        in_table: true,
        paper: Some(PaperTable1 {
            val_seen: [(84.9, 59.2), (85.4, 64.6), (85.1, 68.5)],
            val_unseen: [(78.3, 50.8), (77.4, 55.5), (77.3, 60.4)],
        }),
        via: None,
    }),
    language: None,
});
