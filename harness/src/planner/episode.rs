//! Planning one episode.

use agents::trajectory::to_steps;
use agents::{EpisodeState, Proposer};
use anyhow::{anyhow, Result};
use compat_model::{Scorer, TrajectoryInput};
use r2r::metrics::score as episode_metrics;
use r2r::observation::store::GroundTruth;
use r2r::{Episode, NavGraph, Node};
use serde::{Deserialize, Serialize};

use super::sources::{DecisionObservations, ObservationSource, Visited};
use crate::runs::record::{CandidateRecord, DecisionRecord, EpisodeRecord};

/// How the planner searches.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlanSettings {
    /// Moves of look-ahead per candidate (the paper's "plan steps").
    pub plan_steps: usize,
    /// Candidates the follower's beam search proposes at each decision.
    pub beam: usize,
    /// Most moves in an episode (R2R's usual limit).
    pub max_moves: usize,
    /// Candidates are ranked by compatibility score + this × the follower's log-probability
    /// (as speaker–follower pragmatic inference combines its two models): the
    /// compatibility model judges whole trajectories, the follower the next move.
    pub follower_weight: f64,
}

/// Runs the planner on one episode (`gold`: the split has gold paths to score against): at each decision the follower proposes candidates, the
/// scorer ranks visited ⊕ candidate, and the agent takes the first step of the best one (ties
/// go to the proposer's order) or stops.
#[allow(clippy::too_many_arguments)]
pub fn plan_episode(
    episode: &Episode<'_>,
    graph: &NavGraph,
    tokens: &[u32],
    truth: &GroundTruth,
    proposer: &dyn Proposer,
    scorer: &dyn Scorer,
    source: &dyn ObservationSource,
    settings: PlanSettings,
    gold: bool,
) -> Result<EpisodeRecord> {
    let scan = episode.path.scan.as_str();
    let start = episode
        .path
        .start()
        .and_then(|v| graph.node(v))
        .ok_or_else(|| anyhow!("episode {} starts outside scan {scan}", episode.instr_id()))?;
    let text = scorer.embed_text(episode.instruction(), tokens)?;
    let mut visited = vec![start];
    let mut decisions = Vec::new();
    while visited.len() <= settings.max_moves {
        // visited.len() - 1 moves made so far.
        let obs = DecisionObservations::new(source, Visited::new(scan, graph, &visited, truth));
        let observe = |path: &[Node]| obs.observe(path);
        let state = EpisodeState {
            graph,
            instruction: tokens,
            start_heading: episode.path.heading,
            visited: &visited,
        };
        let candidates = proposer.propose(&state, &observe, settings.plan_steps, settings.beam)?;
        if let Some(e) = obs.take_error() {
            return Err(e.context(format!("observing for episode {}", episode.instr_id())));
        }
        if candidates.is_empty() {
            break;
        }
        let paths: Vec<Vec<Node>> = candidates
            .iter()
            .map(|c| visited.iter().chain(&c.steps).copied().collect())
            .collect();
        let features = paths
            .iter()
            .map(|p| (1..=p.len()).map(|k| obs.features(&p[..k])).collect())
            .collect::<Result<Vec<Vec<_>>>>()?;
        let inputs: Vec<TrajectoryInput<'_>> = paths
            .iter()
            .zip(&features)
            .map(|(nodes, features)| TrajectoryInput { nodes, features })
            .collect();
        let scores = scorer.score(&text, graph, &inputs)?;
        let ranking: Vec<f64> = scores
            .iter()
            .zip(&candidates)
            .map(|(&s, c)| f64::from(s) + settings.follower_weight * c.log_prob)
            .collect();
        let best = ranking
            .iter()
            .enumerate()
            .fold(None::<(usize, f64)>, |best, (i, &s)| match best {
                Some((_, b)) if s <= b => best,
                _ => Some((i, s)),
            })
            .map(|b| b.0)
            .ok_or_else(|| anyhow!("the scorer returned no scores"))?;
        decisions.push(DecisionRecord {
            at: graph.id(*visited.last().unwrap_or(&start)).to_string(),
            candidates: candidates
                .iter()
                .zip(scores.iter().zip(&ranking))
                .map(|(c, (&s, &r))| CandidateRecord {
                    path: c.steps.iter().map(|&n| graph.id(n).to_string()).collect(),
                    stops: c.stops,
                    log_prob: c.log_prob,
                    score: f64::from(s),
                    rank_score: r,
                })
                .collect(),
            chosen: best,
        });
        match candidates.get(best).and_then(|c| c.steps.first()) {
            Some(&next) => visited.push(next),
            None => break,
        }
    }
    Ok(finish(episode, graph, &visited, decisions, gold))
}

/// The record of an episode that ended at the last of `visited`; with metrics when the split
/// has `gold` paths.
pub fn finish(
    episode: &Episode<'_>,
    graph: &NavGraph,
    visited: &[Node],
    decisions: Vec<DecisionRecord>,
    gold: bool,
) -> EpisodeRecord {
    let reference: Option<Vec<Node>> = episode.path.path.iter().map(|v| graph.node(v)).collect();
    let metrics = reference
        .filter(|_| gold)
        .map(|r| episode_metrics(graph, &r, &r2r::metrics::collapse(visited.iter().copied())));
    EpisodeRecord {
        instr_id: episode.instr_id(),
        trajectory: to_steps(graph, visited, episode.path.heading),
        decisions,
        metrics,
    }
}
