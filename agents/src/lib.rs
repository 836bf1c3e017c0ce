//! Instruction-following agents for R2R. The plug point is [`Proposer`]: candidate futures
//! from any episode state, where every viewpoint's observation comes through an [`Observe`]
//! callback, never from ground truth.
//!
//! - [`tokenizer`]: the word-level instruction tokenizer, trained on R2R train instructions
//!   and shared with the compatibility model.
//! - [`follower`]: the seq2seq follower (candle) with greedy and beam-search decoding, the
//!   planner's [`Proposer`]; [`train`]: its imitation learning.
//! - [`trivial`]: the sanity agents (stop, random walk, shortest path); [`trajectory`]: walks
//!   as leaderboard trajectories (headings along the direction of travel).
//! - [`nn`]: the network parts and training plumbing that every crate's networks share.
//!   What the agents observe is `r2r::observation` (fixed observations: `fixed`).

pub mod error;
pub mod follower;
pub mod nn;
pub mod tokenizer;
pub mod train;
pub mod trajectory;
pub mod trivial;

#[cfg(test)]
mod test_world;

pub use error::AgentError;
pub use follower::{EpisodeStart, Follower};

use r2r::observation::features::Features;
use r2r::{NavGraph, Node};

/// Observes the viewpoint at the end of a path: the path so far (visited viewpoints, then
/// imagined ones), ending at the viewpoint to observe.
pub type Observe<'a> = dyn Fn(&[Node]) -> Features + Sync + 'a;

/// Where an episode stands: what the agent was told and where it has been.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeState<'a> {
    /// The scan's graph.
    pub graph: &'a NavGraph,
    /// Token ids of the instruction.
    pub instruction: &'a [u32],
    /// The agent's heading at the start of the episode.
    pub start_heading: f64,
    /// Viewpoints visited, start first, current last; never empty.
    pub visited: &'a [Node],
}

/// One candidate future of an episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// Future viewpoints after the current one; empty = stop now.
    pub steps: Vec<Node>,
    /// True if it ends with STOP, false if it was cut at the depth limit.
    pub stops: bool,
    /// Log-probability of the candidate under the agent (natural log).
    pub log_prob: f64,
}

/// Proposes candidate futures from any episode state: the look-ahead planner's proposer.
pub trait Proposer: Sync {
    /// Up to `beam` ranked candidates (best first) of at most `horizon` further moves from
    /// the state, "stop now" always among them.
    fn propose(
        &self,
        state: &EpisodeState<'_>,
        observe: &Observe<'_>,
        horizon: usize,
        beam: usize,
    ) -> Result<Vec<Candidate>, AgentError>;
}
