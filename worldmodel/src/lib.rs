//! Imagination: the Pathdreamer-style world model at the structure level (semantics and
//! depth).
//!
//! - [`cloud`]: the point-cloud memory of an episode ([`PointCloud`]) and its re-projection
//!   into a target viewpoint ([`Guidance`]).
//! - [`baselines`]: the paper's guidance-only and nearest-neighbour baselines.
//! - [`structure_gen`]: the Structure Generator (candle) — its network
//!   ([`structure_gen::net`]), inference and checkpoints.
//! - [`train`]: training on random walks over the train scans, teacher forcing then
//!   recurrent.
//! - [`bounds`]: how much of a target the context determines (oracle upper bounds).
//! - [`eval`]: rollouts along paths and the mIOU of the paper's Table 1 ([`miou`]), and the
//!   best-of-k diversity measurement.
//! - [`walks`]: self-avoiding random walks over a navigation graph (the training and
//!   `--paths` sequences).
//!
//! The planner uses the [`WorldModel`] trait: given the guidance that an episode's point
//! cloud re-projects into target viewpoints, predict a panorama (class probabilities and
//! depth) at each.

pub mod baselines;
pub mod bounds;
pub mod cloud;
pub mod eval;
pub mod miou;
pub mod structure_gen;
pub mod train;
pub mod walks;

pub use baselines::{GuidanceOnly, NearestNeighbor};
pub use cloud::{Guidance, PointCloud};
pub use structure_gen::{Stage, StructureGenerator};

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

/// A world model: predicts the panorama at each target viewpoint from the guidance the
/// episode's point cloud re-projects there.
pub trait WorldModel: Sync {
    /// One predicted panorama per guidance, batched; deterministic (the prior mean, for the
    /// Structure Generator) unless the implementation documents sampling.
    fn predict(&self, guidance: &[Guidance]) -> Result<Vec<SoftPano>, WorldModelError>;
}

impl<T: WorldModel + ?Sized> WorldModel for &T {
    fn predict(&self, guidance: &[Guidance]) -> Result<Vec<SoftPano>, WorldModelError> {
        (**self).predict(guidance)
    }
}

impl<T: WorldModel + ?Sized + Send> WorldModel for Box<T> {
    fn predict(&self, guidance: &[Guidance]) -> Result<Vec<SoftPano>, WorldModelError> {
        (**self).predict(guidance)
    }
}
