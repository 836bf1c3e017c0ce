//! The errors of the agents.

use crate::tokenizer::TokenizerError;

/// Everything that can go wrong loading, running or training an agent.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    /// A checkpoint or its configuration is missing, truncated or does not fit the model.
    #[error("checkpoint {path}: {msg}")]
    Checkpoint {
        /// The file.
        path: String,
        /// What is wrong with it.
        msg: String,
    },
    /// The tokenizer could not be loaded or used.
    #[error(transparent)]
    Tokenizer(#[from] TokenizerError),
    /// The episode state handed to the agent is not a walk on its graph.
    #[error("episode state: {0}")]
    State(String),
    /// An observation callback returned features of the wrong size.
    #[error("observation of viewpoint {viewpoint}: {msg}")]
    Observation {
        /// The viewpoint observed.
        viewpoint: String,
        /// What is wrong with its features.
        msg: String,
    },
    /// The network failed (a shape or tensor error).
    #[error("follower network: {0}")]
    Model(String),
    /// Anything else (a bad setting, an unwritable file).
    #[error("{0}")]
    Other(String),
}

impl From<candle_core::Error> for AgentError {
    fn from(e: candle_core::Error) -> Self {
        // candle's messages can hold a backtrace on later lines.
        let msg = e.to_string();
        AgentError::Model(msg.lines().next().unwrap_or("").to_string())
    }
}

/// The agents' result type.
pub type Result<T, E = AgentError> = std::result::Result<T, E>;
