//! SPL: success weighted by path length, SR · d(start, goal) / max(TL, d(start, goal)); SR
//! where the optimal path has length 0 (`docs/decisions/spl-zero-length-paths.md`).

use super::length::TL;
use super::success::SR;
use super::{Metric, Scoring, Unit};

/// Success weighted by path length.
pub static SPL: Metric = Metric {
    key: "spl",
    mean_key: "spl",
    name: "SPL",
    unit: Unit::Fraction,
    summary_column: Some(4),
    unscored: 0.0,
    compute,
};

fn compute(s: &Scoring<'_>) -> f64 {
    let success = s.value(&SR);
    let shortest = s.graph.distance(s.start, s.goal);
    if shortest == 0.0 {
        // No optimal path to measure efficiency against.
        success
    } else if shortest.is_finite() {
        success * shortest / s.value(&TL).max(shortest)
    } else {
        0.0
    }
}
