//! SR: success, NE under the success radius (strictly).

use super::nav_error::NE;
use super::{indicator, Metric, Scoring, Unit, SUCCESS_RADIUS};

/// Success: 1 when NE < 3 m (its mean is the success rate).
pub static SR: Metric = Metric {
    key: "success",
    mean_key: "success_rate",
    name: "SR",
    unit: Unit::Fraction,
    summary_column: Some(3),
    unscored: 0.0,
    compute,
};

fn compute(s: &Scoring<'_>) -> f64 {
    indicator(s.value(&NE) < SUCCESS_RADIUS)
}
