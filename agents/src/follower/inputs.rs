//! What the follower's network reads at one step, built from the observation features of the
//! current viewpoint and the graph around it (what is seen in a view: [`Layout`]).
//!
//! - View inputs: for each of the 36 views what is seen there ([`Layout::obs_dim`] numbers),
//!   then the sine and cosine of the view's heading relative to the agent's heading and of
//!   its elevation. The panoramas are world-aligned; the relative angles make what the agent
//!   sees egocentric, which the instructions are ("turn left").
//! - Candidate inputs: for each navigable neighbour, what the current panorama's view toward
//!   it shows ([`nearest_view`] of its heading and elevation), the sine and cosine of its
//!   heading relative to the agent and of its elevation, and its distance / 3 m. Nothing of
//!   the neighbour's own panorama is read: it has not been observed yet.

use r2r::geometry::{nearest_view, view_elevation, view_heading, NUM_VIEWS};
use r2r::observation::coco::NUM_COCO;
use r2r::observation::features::{FEATURES_PER_VIEW, FEATURE_DIM};
use r2r::observation::language::MAX_WORDS;
use r2r::observation::layered::{
    detection_view, is_feature_len, language_view, structure_view, LAYERED_FEATURE_DIM,
};
use r2r::{NavGraph, Node};

use crate::error::{AgentError, Result};

/// Numbers of the geometry of a view input (relative heading and elevation, sine and cosine).
pub const VIEW_GEOMETRY: usize = 4;
/// Numbers of the geometry of a candidate input (the view's four and the distance).
pub const CAND_GEOMETRY: usize = 5;

/// Which layers of a view the network reads, and so the sizes of its inputs. What is seen in
/// a view is its structure block (v1: class coverage and depth) and, for a network that
/// reads every layer ([`Layout::all_layers`]), also its language block (the caption's bag of
/// words) and its detection block, in that order: the layout of [`r2r::observation::layered`],
/// view by view. Features holding the structure block alone (a source that predicts only
/// the structure) give blank language and detections.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Structure, language and detections (true), or the structure alone (the v1 network).
    pub all_layers: bool,
}

impl Layout {
    /// Numbers of what is seen in one view.
    pub fn obs_dim(self) -> usize {
        if self.all_layers {
            FEATURES_PER_VIEW + MAX_WORDS + NUM_COCO
        } else {
            FEATURES_PER_VIEW
        }
    }

    /// Numbers per view input.
    pub fn view_dim(self) -> usize {
        self.obs_dim() + VIEW_GEOMETRY
    }

    /// Numbers per candidate input.
    pub fn cand_dim(self) -> usize {
        self.obs_dim() + CAND_GEOMETRY
    }

    /// Appends what view `ix` of `features` shows; missing blocks are blank (zeros).
    fn push_obs(self, features: &[f32], ix: usize, out: &mut Vec<f32>) {
        let mut block = |b: &[f32], n: usize| {
            if b.len() == n {
                out.extend_from_slice(b);
            } else {
                out.extend(std::iter::repeat_n(0.0, n));
            }
        };
        block(structure_view(features, ix), FEATURES_PER_VIEW);
        if self.all_layers {
            block(language_view(features, ix), MAX_WORDS);
            block(detection_view(features, ix), NUM_COCO);
        }
    }
}

/// Checks that `features` are one viewpoint's features.
pub fn check_features(graph: &NavGraph, node: Node, features: &[f32]) -> Result<()> {
    if !is_feature_len(features.len()) {
        return Err(AgentError::Observation {
            viewpoint: format!("{} of scan {}", graph.id(node), graph.scan()),
            msg: format!(
                "{} numbers, expected {LAYERED_FEATURE_DIM} (v2) or {FEATURE_DIM} (36 views x {FEATURES_PER_VIEW}, the structure alone)",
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

/// Appends the 36 view inputs (`NUM_VIEWS * layout.view_dim()` numbers) of a viewpoint seen
/// with `features` by an agent looking at `heading`.
pub fn push_view_inputs(layout: Layout, features: &[f32], heading: f64, out: &mut Vec<f32>) {
    for ix in 0..NUM_VIEWS {
        layout.push_obs(features, ix, out);
        let (sh, ch) = (view_heading(ix) - heading).sin_cos();
        let (se, ce) = view_elevation(ix).sin_cos();
        out.extend([sh as f32, ch as f32, se as f32, ce as f32]);
    }
}

/// Appends the input of the move from `node` to its neighbour `next` (`layout.cand_dim()`
/// numbers).
pub fn push_candidate_input(
    layout: Layout,
    graph: &NavGraph,
    node: Node,
    next: Node,
    features: &[f32],
    heading: f64,
    out: &mut Vec<f32>,
) {
    let h = graph.heading(node, next);
    let e = graph.elevation(node, next);
    layout.push_obs(features, nearest_view(h, e), out);
    let (sh, ch) = (h - heading).sin_cos();
    let (se, ce) = e.sin_cos();
    let dist = graph.edge_length(node, next) / 3.0;
    out.extend([sh as f32, ch as f32, se as f32, ce as f32, dist as f32]);
}

/// The input of a move, as its own vector (the next step's "previous action").
pub fn candidate_input(
    layout: Layout,
    graph: &NavGraph,
    node: Node,
    next: Node,
    features: &[f32],
    heading: f64,
) -> Vec<f32> {
    let mut v = Vec::with_capacity(layout.cand_dim());
    push_candidate_input(layout, graph, node, next, features, heading, &mut v);
    v
}
