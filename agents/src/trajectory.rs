//! Walks as leaderboard trajectories.

use r2r::submission::{Prediction, Step};
use r2r::{NavGraph, Node};

/// The leaderboard steps of a walk: the first heading is the episode's, every later one the
/// direction of travel of the move that reached the viewpoint; elevation 0 (the agent looks
/// at the horizon).
pub fn to_steps(graph: &NavGraph, walk: &[Node], start_heading: f64) -> Vec<Step> {
    let mut heading = start_heading;
    walk.iter()
        .enumerate()
        .map(|(i, &n)| {
            if i > 0 {
                heading = graph.heading(walk[i - 1], n);
            }
            Step::new(graph.id(n), heading, 0.0)
        })
        .collect()
}

/// A walk as one entry of a submission.
pub fn to_prediction(
    instr_id: String,
    graph: &NavGraph,
    walk: &[Node],
    start_heading: f64,
) -> Prediction {
    Prediction {
        instr_id,
        trajectory: to_steps(graph, walk, start_heading),
    }
}
