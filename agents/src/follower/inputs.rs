//! What the follower's network reads at one step, built from the observation features of the
//! current viewpoint and the graph around it.
//!
//! - View inputs: for each of the 36 views its [`FEATURES_PER_VIEW`] features, then the sine
//!   and cosine of the view's heading relative to the agent's heading and of its elevation.
//!   The panoramas are world-aligned; the relative angles make what the agent sees
//!   egocentric, which the instructions are ("turn left").
//! - Candidate inputs: for each navigable neighbour, the features of the current panorama's
//!   view toward it ([`nearest_view`] of its heading and elevation), the sine and cosine of
//!   its heading relative to the agent and of its elevation, and its distance / 3 m. Nothing
//!   of the neighbour's own panorama is read: it has not been observed yet.

use r2r::geometry::{nearest_view, view_elevation, view_heading, NUM_VIEWS};
use r2r::observation::features::{FEATURES_PER_VIEW, FEATURE_DIM};
use r2r::observation::v2::{is_feature_len, V2_FEATURE_DIM};
use r2r::{NavGraph, Node};

use crate::error::{AgentError, Result};

/// Numbers per view input.
pub const VIEW_DIM: usize = FEATURES_PER_VIEW + 4;
/// Numbers per candidate input.
pub const CAND_DIM: usize = FEATURES_PER_VIEW + 5;

/// Checks that `features` are one viewpoint's features.
pub fn check_features(graph: &NavGraph, node: Node, features: &[f32]) -> Result<()> {
    if !is_feature_len(features.len()) {
        return Err(AgentError::Observation {
            viewpoint: format!("{} of scan {}", graph.id(node), graph.scan()),
            msg: format!(
                "{} numbers, expected {V2_FEATURE_DIM} (v2) or {FEATURE_DIM} (36 views x {FEATURES_PER_VIEW}, the structure alone)",
                features.len()
            ),
        });
    }
    if let Some(x) = features.iter().find(|x| !x.is_finite()) {
        return Err(AgentError::Observation {
            viewpoint: format!("{} of scan {}", graph.id(node), graph.scan()),
            msg: format!("holds the non-finite number {x}"),
        });
    }
    Ok(())
}

/// Appends the 36 view inputs (`NUM_VIEWS * VIEW_DIM` numbers) of a viewpoint seen with
/// `features` by an agent looking at `heading`.
pub fn push_view_inputs(features: &[f32], heading: f64, out: &mut Vec<f32>) {
    for ix in 0..NUM_VIEWS {
        let start = ix * FEATURES_PER_VIEW;
        match features.get(start..start + FEATURES_PER_VIEW) {
            Some(f) => out.extend_from_slice(f),
            None => out.extend(std::iter::repeat_n(0.0, FEATURES_PER_VIEW)),
        }
        let (sh, ch) = (view_heading(ix) - heading).sin_cos();
        let (se, ce) = view_elevation(ix).sin_cos();
        out.extend([sh as f32, ch as f32, se as f32, ce as f32]);
    }
}

/// Appends the input of the move from `node` to its neighbour `next` (`CAND_DIM` numbers).
pub fn push_candidate_input(
    graph: &NavGraph,
    node: Node,
    next: Node,
    features: &[f32],
    heading: f64,
    out: &mut Vec<f32>,
) {
    let h = graph.heading(node, next);
    let e = graph.elevation(node, next);
    let start = nearest_view(h, e) * FEATURES_PER_VIEW;
    match features.get(start..start + FEATURES_PER_VIEW) {
        Some(f) => out.extend_from_slice(f),
        None => out.extend(std::iter::repeat_n(0.0, FEATURES_PER_VIEW)),
    }
    let (sh, ch) = (h - heading).sin_cos();
    let (se, ce) = e.sin_cos();
    let dist = graph.edge_length(node, next) / 3.0;
    out.extend([sh as f32, ch as f32, se as f32, ce as f32, dist as f32]);
}

/// The input of a move, as its own vector (the next step's "previous action").
pub fn candidate_input(
    graph: &NavGraph,
    node: Node,
    next: Node,
    features: &[f32],
    heading: f64,
) -> Vec<f32> {
    let mut v = Vec::with_capacity(CAND_DIM);
    push_candidate_input(graph, node, next, features, heading, &mut v);
    v
}
