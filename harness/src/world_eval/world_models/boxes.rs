//! `--model boxes`: each guided object's bounding box filled with its class at its mean
//! depth, a rule for panoramas painted from boxes ([`worldmodel::BoxFill`]); its views are
//! the guidance's, so the language table leaves it out.

use worldmodel::BoxFill;

use super::{LanguageRow, Predictor, StructureRow, Tier, WorldModelInfo, WorldModelKind};

/// The registry's entry.
pub const MODEL: WorldModelKind = WorldModelKind::new(&WorldModelInfo {
    name: "boxes",
    help: "Each guided object's bounding box filled (a rule for panoramas painted from boxes; views as the guidance's)",
    tier: Tier::Rule,
    needs_structure_gen: false,
    predictor: Predictor::Model(|_| Ok(Box::new(BoxFill))),
    structure: Some(StructureRow {
        name: "Boxes filled",
        in_table: true,
        paper: None,
        via: None,
    }),
    language: Some(LanguageRow {
        name: "Boxes filled",
        in_table: false,
    }),
});
