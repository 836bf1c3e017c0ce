//! TL: the trajectory's length.

use super::{path_length, Metric, Scoring, Unit};

/// Trajectory length (m).
pub static TL: Metric = Metric {
    key: "length",
    mean_key: "length",
    name: "TL",
    unit: Unit::Metres,
    summary_column: Some(0),
    unscored: 0.0,
    compute,
};

fn compute(s: &Scoring<'_>) -> f64 {
    path_length(s.graph, s.trajectory)
}
