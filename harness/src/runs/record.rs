//! What a run records of each episode: the trajectory, every decision with the candidates
//! considered and their scores, and the episode's metrics.

use r2r::metrics::EpisodeMetrics;
use r2r::submission::Step;
use serde::{Deserialize, Serialize};

/// One candidate future considered at a decision.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CandidateRecord {
    /// Future viewpoints after the current one (empty: stop now).
    pub path: Vec<String>,
    /// Whether the proposal ends with STOP (else it was cut at the horizon).
    pub stops: bool,
    /// The proposer's log-probability.
    pub log_prob: f64,
    /// The scorer's score (the proposer's log-probability when nothing else ranks).
    pub score: f64,
    /// What the candidates were ranked by: `score` + the follower weight × `log_prob`.
    pub rank_score: f64,
}

/// One decision of the agent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DecisionRecord {
    /// Where the agent was.
    pub at: String,
    /// The candidates, in the proposer's order.
    pub candidates: Vec<CandidateRecord>,
    /// Index of the chosen candidate.
    pub chosen: usize,
}

/// One finished episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// `"<path_id>_<k>"`.
    pub instr_id: String,
    /// The trajectory in the leaderboard format.
    pub trajectory: Vec<Step>,
    /// Every decision taken.
    pub decisions: Vec<DecisionRecord>,
    /// The episode's metrics (absent on the test split, which has no gold path).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub metrics: Option<EpisodeMetrics>,
}
