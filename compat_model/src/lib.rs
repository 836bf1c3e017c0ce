//! The instruction-trajectory compatibility model: a text encoder and a trajectory encoder
//! into one space, score = a learned scale times the cosine of the two embeddings.
//!
//! - [`steps`]: what the trajectory encoder reads at each viewpoint, in the travel's frame.
//! - [`model`]: the encoders (candle) and checkpoints of one network.
//! - [`ensemble`]: several networks scored as one, the [`Scorer`] implementation; [`shards`]:
//!   its weights across files when one file would pass the size limit.
//! - [`negatives`]: the hard negatives of training (random walks, truncations, overshoots).
//! - [`distractors`]: the fixed-seed distractor sets of the evaluation, written and read back.
//! - [`metrics`]: ranks, AUC and progress consistency from score lists.
//! - [`word_match`]: the word-match head added to the dual encoder's score.
//! - [`eval`]: the evaluation of a model on a split; [`train`]: contrastive training.

pub mod distractors;
pub mod ensemble;
pub mod eval;
pub mod metrics;
pub mod model;
pub mod negatives;
pub mod shards;
pub mod steps;
pub mod train;
pub mod word_match;
pub mod word_match_fit;

pub use ensemble::Ensemble;
pub use model::{CompatModel, ModelConfig};

use r2r::observation::features::Features;

/// Errors of the compatibility model.
#[derive(Debug, thiserror::Error)]
pub enum CompatError {
    /// A checkpoint or its config could not be read or does not fit the model.
    #[error("checkpoint {path}: {msg}")]
    Checkpoint {
        /// The offending file.
        path: String,
        /// What is wrong with it.
        msg: String,
    },
    /// A distractor file could not be read or does not fit the data.
    #[error("distractor file {path}: {msg}")]
    Distractors {
        /// The offending file.
        path: String,
        /// What is wrong with it.
        msg: String,
    },
    /// An input to scoring is malformed (a token outside the vocabulary, an empty
    /// trajectory, features of the wrong size, a node outside the graph).
    #[error("{0}")]
    Input(String),
    /// A tensor operation failed.
    #[error("tensor: {0}")]
    Tensor(#[from] candle_core::Error),
    /// Reading or writing a file failed.
    #[error("{path}: {msg}")]
    Io {
        /// The file.
        path: String,
        /// What went wrong.
        msg: String,
    },
    /// The data (graphs, splits, observations) could not be used.
    #[error(transparent)]
    Data(#[from] r2r::Error),
}

impl CompatError {
    pub(crate) fn io(path: &std::path::Path, e: impl std::fmt::Display) -> Self {
        CompatError::Io {
            path: path.display().to_string(),
            msg: e.to_string(),
        }
    }
}

/// One instruction's embedding, computed once and reused for every scoring call of an
/// episode.
#[derive(Debug, Clone)]
pub struct TextEmbedding {
    /// The members' unit-length embeddings, each times its weight, concatenated (see
    /// [`ensemble`]).
    pub(crate) unit: Vec<f32>,
    /// The instruction's caption words, for the word-match head (empty without one).
    pub(crate) words: word_match::InstructionWords,
    /// Which model made it, so that an embedding is not scored by another model.
    pub(crate) model_id: u64,
    /// The instruction's text, for a scorer that embeds it itself ([`Self::of_text`]).
    pub(crate) text: Option<std::sync::Arc<str>>,
}

/// The model id of embeddings that only carry their text.
const TEXT_ONLY: u64 = u64::MAX;

impl TextEmbedding {
    /// An embedding that is only the instruction's text: for a scorer outside this crate
    /// (a Python object, say) that embeds instructions its own way. No model of this crate
    /// scores it.
    pub fn of_text(text: &str) -> Self {
        TextEmbedding {
            unit: Vec::new(),
            words: word_match::InstructionWords::default(),
            model_id: TEXT_ONLY,
            text: Some(std::sync::Arc::from(text)),
        }
    }

    /// The instruction's text, for an embedding made by [`Self::of_text`].
    pub fn text(&self) -> Option<&str> {
        self.text.as_deref()
    }

    /// The embedding vector (see [`ensemble`]).
    pub fn as_slice(&self) -> &[f32] {
        &self.unit
    }
}

/// A trajectory to score: its viewpoints in order (start first) and the observation
/// features at each.
#[derive(Debug, Clone, Copy)]
pub struct TrajectoryInput<'a> {
    /// Viewpoints of the graph, start first; consecutive ones need not be checked adjacent.
    pub nodes: &'a [r2r::Node],
    /// One [`Features`] per node.
    pub features: &'a [Features],
}

/// Scores instructions against trajectories; the look-ahead planner's plug point.
pub trait Scorer: Sync {
    /// Embeds the instruction's token ids (from `agents::tokenizer::InstructionTokenizer`).
    fn embed_instruction(&self, tokens: &[u32]) -> Result<TextEmbedding, CompatError>;
    /// Embeds an instruction given both as text and as its token ids: what the planner
    /// calls. A scorer that reads the text (a plug-in, say) overrides it; the default embeds
    /// the tokens.
    fn embed_text(&self, text: &str, tokens: &[u32]) -> Result<TextEmbedding, CompatError> {
        let _ = text;
        self.embed_instruction(tokens)
    }
    /// One score per trajectory (higher = more compatible), batched. A trajectory's score
    /// does not depend on the other trajectories of the batch.
    fn score(
        &self,
        text: &TextEmbedding,
        graph: &r2r::NavGraph,
        trajectories: &[TrajectoryInput<'_>],
    ) -> Result<Vec<f32>, CompatError>;
}
