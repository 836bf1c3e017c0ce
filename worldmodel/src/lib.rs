//! Imagination: the Pathdreamer-style world model, in two stages — the Structure Generator
//! predicts semantics and depth at an unvisited viewpoint, the View Generator the language
//! layer of its 36 views from that structure and the language the point cloud carries. The
//! planner uses the [`WorldModel`] trait: given the guidance an episode's point cloud
//! re-projects into target viewpoints, a panorama (class probabilities and depth) at each,
//! then the language layer of its views ([`WorldModel::imagine`] gives both).
//!
//! - [`cloud`]: the point cloud ([`PointCloud`]) and its re-projection ([`Guidance`]);
//!   [`baselines`]: guidance only, nearest neighbour, filled boxes; [`walks`]: random walks.
//! - The structure: [`structure_gen`] (network, inference, checkpoints), [`train`], [`eval`]
//!   (rollouts, Table 1's [`miou`], best-of-k), [`bounds`]; [`checkpoint`]: the staged format.
//! - The language: [`language`], [`view_gen`]; [`pathdreamer`]: both stages as one model.

pub mod baselines;
pub mod bounds;
pub mod checkpoint;
pub mod cloud;
pub mod eval;
pub mod language;
pub mod miou;
pub mod pathdreamer;
pub mod structure_gen;
pub mod train;
pub mod view_gen;
pub mod walks;

pub use baselines::{BoxFill, GuidanceOnly, NearestNeighbor};
pub use cloud::{Guidance, PointCloud};
pub use pathdreamer::Pathdreamer;
pub use structure_gen::{Stage, StructureGenerator};
pub use view_gen::ViewGenerator;

use r2r::observation::pano::SoftPano;

/// Everything that can go wrong in the world model.
#[derive(Debug, thiserror::Error)]
pub enum WorldModelError {
    /// A checkpoint that cannot be read, is truncated, or does not fit the network.
    #[error("checkpoint {}: {msg}", path.display())]
    Checkpoint {
        /// The checkpoint file.
        path: std::path::PathBuf,
        /// What was wrong.
        msg: String,
    },
    /// A request that cannot be answered (bad sizes, unknown ids, empty input).
    #[error("{0}")]
    Invalid(String),
    /// A tensor operation failed.
    #[error("tensor computation failed: {0}")]
    Candle(#[from] candle_core::Error),
    /// Loading data failed.
    #[error(transparent)]
    Data(#[from] r2r::Error),
}

/// What a world model imagines at one target viewpoint: both stages.
#[derive(Debug, Clone)]
pub struct Prediction {
    /// The structure: class probabilities and depth.
    pub structure: SoftPano,
    /// The language layer ([`language::VIEW_BAGS`] word probabilities, view-major); empty
    /// when the model predicts no language (a blank layer).
    pub language: Vec<f32>,
}

/// A world model: predicts the panorama at each target viewpoint from the guidance the
/// episode's point cloud re-projects there, then the language of its views.
pub trait WorldModel: Sync {
    /// One predicted panorama per guidance, batched; deterministic (the prior mean, for the
    /// Structure Generator) unless the implementation documents sampling.
    fn predict(&self, guidance: &[Guidance]) -> Result<Vec<SoftPano>, WorldModelError>;

    /// The second stage: one language layer per guidance, given the first stage's
    /// `structure` there. The default predicts none (empty layers): a structure-only model.
    fn predict_views(
        &self,
        guidance: &[Guidance],
        structure: &[SoftPano],
    ) -> Result<Vec<Vec<f32>>, WorldModelError> {
        let _ = structure;
        Ok(vec![Vec::new(); guidance.len()])
    }

    /// Both stages, batched.
    fn imagine(&self, guidance: &[Guidance]) -> Result<Vec<Prediction>, WorldModelError> {
        let structure = self.predict(guidance)?;
        let language = self.predict_views(guidance, &structure)?;
        if structure.len() != guidance.len() || language.len() != guidance.len() {
            return Err(WorldModelError::Invalid(format!(
                "the world model returned {} panoramas and {} language layers for {} targets",
                structure.len(),
                language.len(),
                guidance.len()
            )));
        }
        Ok(structure
            .into_iter()
            .zip(language)
            .map(|(structure, language)| Prediction {
                structure,
                language,
            })
            .collect())
    }
}

impl<T: WorldModel + ?Sized> WorldModel for &T {
    fn predict(&self, guidance: &[Guidance]) -> Result<Vec<SoftPano>, WorldModelError> {
        (**self).predict(guidance)
    }
    fn predict_views(
        &self,
        guidance: &[Guidance],
        structure: &[SoftPano],
    ) -> Result<Vec<Vec<f32>>, WorldModelError> {
        (**self).predict_views(guidance, structure)
    }
}

impl<T: WorldModel + ?Sized + Send> WorldModel for Box<T> {
    fn predict(&self, guidance: &[Guidance]) -> Result<Vec<SoftPano>, WorldModelError> {
        (**self).predict(guidance)
    }
    fn predict_views(
        &self,
        guidance: &[Guidance],
        structure: &[SoftPano],
    ) -> Result<Vec<Vec<f32>>, WorldModelError> {
        (**self).predict_views(guidance, structure)
    }
}
