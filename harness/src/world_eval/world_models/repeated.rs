//! `--model repeated`: the language layer only — each view is the last real viewpoint's
//! view in the same direction (views are world-aligned: the same view index).

use super::{LanguageRow, Predictor, Tier, WorldModelInfo, WorldModelKind};

/// The registry's entry.
pub const MODEL: WorldModelKind = WorldModelKind::new(&WorldModelInfo {
    name: "repeated",
    help: "Language layer only: each view is the last real viewpoint's view in the same direction",
    tier: Tier::Copy,
    needs_structure_gen: false,
    predictor: Predictor::RepeatedViews,
    structure: None,
    language: Some(LanguageRow {
        name: "Repeated",
        in_table: true,
    }),
});
