//! Imagination: the Pathdreamer-style world model, in two stages — the Structure Generator
//! predicts semantics and depth at an unvisited viewpoint, the View Generator the language
//! of its 36 views from that structure and the language the point cloud carries. The planner
//! uses [`WorldModel`]: from the guidance an episode's point cloud re-projects into target
//! viewpoints, a panorama at each, then its views' language ([`WorldModel::imagine`]: both).
//!
//! - [`cloud`]: the point cloud ([`PointCloud`]) and its re-projection ([`Guidance`]);
//!   [`baselines`]: guidance only, nearest neighbour, filled boxes; [`random_walks`]: the
//!   walks both generators train on; [`sequences`]: the paths both layers are scored along.
//! - The generators, laid out alike: [`structure_gen`] and [`view_gen`] (network, inference,
//!   checkpoints, `train`); [`checkpoint`]: their staged format; [`pathdreamer`]: both as one.
//! - The layers scored, alike: [`structure`], [`language`] (`eval`, `bounds`, their metrics).

pub mod baselines;
pub mod checkpoint;
pub mod cloud;
pub mod language;
pub mod pathdreamer;
pub mod random_walks;
pub mod sequences;
pub mod structure;
pub mod structure_gen;
pub mod view_gen;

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
