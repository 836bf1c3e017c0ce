//! CLS (Jain et al. 2019): PC · LS, PC the mean over reference viewpoints of exp(−d(r, P)/3),
//! LS = EPL / (EPL + |EPL − TL|), EPL = PC · PL, PL the reference's length; 0 when EPL and
//! TL are both 0.

use super::length::TL;
use super::{path_length, Metric, Scoring, Unit, SUCCESS_RADIUS};

/// Coverage weighted by length score.
pub static CLS: Metric = Metric {
    key: "cls",
    mean_key: "cls",
    name: "CLS",
    unit: Unit::Fraction,
    summary_column: Some(7),
    unscored: 0.0,
    compute,
};

fn compute(s: &Scoring<'_>) -> f64 {
    let (graph, reference, trajectory) = (s.graph, s.reference, s.trajectory);
    let pc = reference
        .iter()
        .map(|&r| {
            let near = trajectory
                .iter()
                .map(|&p| graph.distance(r, p))
                .fold(f64::INFINITY, f64::min);
            (-near / SUCCESS_RADIUS).exp()
        })
        .sum::<f64>()
        / reference.len() as f64;
    let epl = pc * path_length(graph, reference);
    let denom = epl + (epl - s.value(&TL)).abs();
    if denom == 0.0 {
        0.0
    } else {
        pc * epl / denom
    }
}
