//! nDTW: exp(−DTW / (3 · |reference|)), the dynamic time warping of the trajectory onto the
//! reference with graph distances as cost (Ilharco et al. 2019).

use super::{Metric, Scoring, Unit, SUCCESS_RADIUS};
use crate::navgraph::{NavGraph, Node};

/// Normalised dynamic time warping.
pub static NDTW: Metric = Metric {
    key: "ndtw",
    mean_key: "ndtw",
    name: "nDTW",
    unit: Unit::Fraction,
    summary_column: Some(5),
    unscored: 0.0,
    compute,
};

fn compute(s: &Scoring<'_>) -> f64 {
    (-dtw(s.graph, s.reference, s.trajectory) / (SUCCESS_RADIUS * s.reference.len() as f64)).exp()
}

/// Dynamic time warping between reference and trajectory with graph distances as cost.
fn dtw(graph: &NavGraph, reference: &[Node], trajectory: &[Node]) -> f64 {
    let m = trajectory.len();
    // One row of the (|R|+1) x (|P|+1) table at a time.
    let mut prev = vec![f64::INFINITY; m + 1];
    let mut cur = vec![f64::INFINITY; m + 1];
    prev[0] = 0.0;
    for &r in reference {
        cur[0] = f64::INFINITY;
        for (j, &p) in trajectory.iter().enumerate() {
            let best = prev[j].min(prev[j + 1]).min(cur[j]);
            cur[j + 1] = graph.distance(r, p) + best;
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[m]
}
