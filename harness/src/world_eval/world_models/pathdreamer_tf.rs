//! `--model pathdreamer-tf`: the shipped Structure Generator, then the View Generator's
//! weights after teacher forcing only.

use worldmodel::Stage;

use super::pathdreamer::with_view_stage;
use super::{sg, LanguageRow, Predictor, StructureRow, Tier, WorldModelInfo, WorldModelKind};

/// The registry's entry.
pub const MODEL: WorldModelKind = WorldModelKind::new(&WorldModelInfo {
    name: "pathdreamer-tf",
    help: "The shipped Structure Generator, then the View Generator's weights after teacher forcing only",
    tier: Tier::TeacherForcing,
    needs_structure_gen: true,
    predictor: Predictor::Model(|ck| with_view_stage(ck, Stage::TeacherForcing)),
    structure: Some(StructureRow {
        name: "Structure Generator (recurrent)",
        in_table: false,
        paper: None,
        via: Some(sg::recurrent),
    }),
    language: Some(LanguageRow {
        name: "View Generator (teacher forcing)",
        in_table: true,
    }),
});
