//! A world-model baseline added the way every model is: this file and one line in
//! [`super::MODELS`] (there for test builds only, so that `--model` stays the shipped
//! eight). It predicts void everywhere and blank views, the floor of every table;
//! `crate::option_tests` finds it in `--model`'s help and in Table 1.

use r2r::observation::pano::SoftPano;
use worldmodel::{Guidance, WorldModel, WorldModelError};

use super::{LanguageRow, Predictor, StructureRow, Tier, WorldModelInfo, WorldModelKind};

/// The registry's entry.
pub const MODEL: WorldModelKind = WorldModelKind::new(&WorldModelInfo {
    name: "all-void",
    help: "Void everywhere and blank views: the floor of every table",
    tier: Tier::Rule,
    needs_structure_gen: false,
    predictor: Predictor::Model(|_| Ok(Box::new(AllVoid))),
    structure: Some(StructureRow {
        name: "All void",
        in_table: true,
        paper: None,
        via: None,
    }),
    language: Some(LanguageRow {
        name: "All void",
        in_table: true,
    }),
});

/// Predicts nothing: every pixel void at depth 0, every view blank.
pub struct AllVoid;

impl WorldModel for AllVoid {
    fn predict(&self, guidance: &[Guidance]) -> Result<Vec<SoftPano>, WorldModelError> {
        Ok(guidance
            .iter()
            .map(|g| {
                let size = g.size;
                worldmodel::baselines::one_hot(
                    size,
                    &vec![0; size.pixels()],
                    &vec![0.0; size.pixels()],
                )
            })
            .collect())
    }
}
