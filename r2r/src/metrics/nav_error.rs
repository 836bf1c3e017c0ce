//! NE: the distance from the final viewpoint to the goal.

use super::{Metric, Scoring, Unit};

/// Navigation error (m).
pub static NE: Metric = Metric {
    key: "nav_error",
    mean_key: "nav_error",
    name: "NE",
    unit: Unit::Metres,
    summary_column: Some(1),
    unscored: f64::INFINITY,
    compute,
};

fn compute(s: &Scoring<'_>) -> f64 {
    s.graph.distance(s.goal, s.last)
}
