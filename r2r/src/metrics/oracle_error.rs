//! Oracle error: the smallest distance of any viewpoint of the trajectory to the goal.

use super::{Metric, Scoring, Unit};

/// Oracle error (m).
pub static OE: Metric = Metric {
    key: "oracle_error",
    mean_key: "oracle_error",
    name: "OE",
    unit: Unit::Metres,
    summary_column: None,
    unscored: f64::INFINITY,
    compute,
};

fn compute(s: &Scoring<'_>) -> f64 {
    s.trajectory
        .iter()
        .map(|&n| s.graph.distance(s.goal, n))
        .fold(f64::INFINITY, f64::min)
}
