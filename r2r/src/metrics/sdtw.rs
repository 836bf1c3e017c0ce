//! sDTW: nDTW where the final viewpoint is within the success radius of the goal (inclusive,
//! as in Ilharco et al. 2019), else 0.

use super::nav_error::NE;
use super::ndtw::NDTW;
use super::{Metric, Scoring, Unit, SUCCESS_RADIUS};

/// Success-weighted nDTW.
pub static SDTW: Metric = Metric {
    key: "sdtw",
    mean_key: "sdtw",
    name: "sDTW",
    unit: Unit::Fraction,
    summary_column: Some(6),
    unscored: 0.0,
    compute,
};

fn compute(s: &Scoring<'_>) -> f64 {
    if s.value(&NE) <= SUCCESS_RADIUS {
        s.value(&NDTW)
    } else {
        0.0
    }
}
