//! Both stages as one world model: the Structure Generator's panorama, then the View
//! Generator's language layer from that panorama and the language guidance.

use r2r::observation::pano::SoftPano;

use crate::cloud::Guidance;
use crate::structure_gen::{Latent, StructureGenerator};
use crate::view_gen::ViewGenerator;
use crate::{WorldModel, WorldModelError};

/// Pathdreamer: structure, then views (prior means: deterministic).
///
/// The planner reads the prior means too: scoring candidates over prior samples as well did
/// not pay on val_seen, at four times the wall time (`docs/decisions/prior-mean-planning.md`).
pub struct Pathdreamer {
    /// The first stage.
    pub structure: StructureGenerator,
    /// The second stage; without it the model predicts no language (a blank layer).
    pub views: Option<ViewGenerator>,
}

impl WorldModel for Pathdreamer {
    fn predict(&self, guidance: &[Guidance]) -> Result<Vec<SoftPano>, WorldModelError> {
        self.structure.predict(guidance)
    }

    fn predict_views(
        &self,
        guidance: &[Guidance],
        structure: &[SoftPano],
    ) -> Result<Vec<Vec<f32>>, WorldModelError> {
        match &self.views {
            Some(v) => v.predict_with(guidance, structure, Latent::Mean),
            None => Ok(vec![Vec::new(); guidance.len()]),
        }
    }
}
