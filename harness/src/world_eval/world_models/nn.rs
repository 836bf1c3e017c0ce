//! `--model nn`: every guidance hole filled from its nearest guided pixel, every unguided
//! view from the nearest guided view ([`worldmodel::NearestNeighbor`]; the paper's
//! baseline).

use worldmodel::NearestNeighbor;

use super::{
    LanguageRow, PaperTable1, Predictor, StructureRow, Tier, WorldModelInfo, WorldModelKind,
};

/// The registry's entry.
pub const MODEL: WorldModelKind = WorldModelKind::new(&WorldModelInfo {
    name: "nn",
    help: "Nearest-neighbour fill of the guidance holes (pixels, and views from the nearest guided view)",
    tier: Tier::Rule,
    needs_structure_gen: false,
    predictor: Predictor::Model(|_| Ok(Box::new(NearestNeighbor))),
    structure: Some(StructureRow {
        name: "Nearest Neighbor",
        in_table: true,
        paper: Some(PaperTable1 {
            val_seen: [(59.5, 32.0), (57.4, 35.2), (57.4, 38.7)],
            val_unseen: [(59.1, 30.6), (56.5, 33.8), (56.1, 37.7)],
        }),
        via: None,
    }),
    language: Some(LanguageRow {
        name: "Nearest Neighbor",
        in_table: true,
    }),
});
