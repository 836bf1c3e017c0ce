//! OSR: oracle success, the oracle error under the success radius (strictly).

use super::oracle_error::OE;
use super::{indicator, Metric, Scoring, Unit, SUCCESS_RADIUS};

/// Oracle success: 1 when the oracle error < 3 m (its mean is the oracle success rate).
pub static OSR: Metric = Metric {
    key: "oracle_success",
    mean_key: "oracle_success_rate",
    name: "OSR",
    unit: Unit::Fraction,
    summary_column: Some(2),
    unscored: 0.0,
    compute,
};

fn compute(s: &Scoring<'_>) -> f64 {
    indicator(s.value(&OE) < SUCCESS_RADIUS)
}
