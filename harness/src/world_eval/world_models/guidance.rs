//! `--model guidance`: the re-projection alone — unguided pixels stay void, unguided views
//! blank ([`worldmodel::GuidanceOnly`]).

use worldmodel::GuidanceOnly;

use super::{LanguageRow, Predictor, StructureRow, Tier, WorldModelInfo, WorldModelKind};

/// The registry's entry.
pub const MODEL: WorldModelKind = WorldModelKind::new(&WorldModelInfo {
    name: "guidance",
    help: "Guidance only: unguided pixels stay void, unguided views blank",
    tier: Tier::Rule,
    needs_structure_gen: false,
    predictor: Predictor::Model(|_| Ok(Box::new(GuidanceOnly))),
    structure: Some(StructureRow {
        name: "Guidance only",
        in_table: true,
        paper: None,
        via: None,
    }),
    language: Some(LanguageRow {
        name: "Guidance only",
        in_table: true,
    }),
});
