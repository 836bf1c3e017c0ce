//! Both stages as one world model: the Structure Generator's panorama, then the View
//! Generator's language layer from that panorama and the language guidance.

use r2r::observation::pano::SoftPano;

use crate::cloud::Guidance;
use crate::structure_gen::{Latent, StructureGenerator};
use crate::view_gen::ViewGenerator;
use crate::{WorldModel, WorldModelError};

/// Pathdreamer: structure, then views (prior means: deterministic).
///
/// The planner reads the prior means too. Scoring each candidate by the mean of the
/// compatibility scores under the prior mean and four prior samples (seeds 1–4, tried on
/// 2026-12-24 in an uncommitted build) did not pay on val_seen, `run --split val_seen --obs
/// pathdreamer --plan-steps 3` at the settings of that day: SR 51.52 with the View Generator
/// sampling, 48.58 with both stages sampling, against 51.91 with the means alone, at four
/// times the wall time (539 s against 133 s).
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
