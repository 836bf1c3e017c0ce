//! Two agents on the same instructions, compared metric by metric with paired bootstrap
//! intervals over R2R paths (`vln-bench eval --baseline`).
//!
//! Why paired: two agents scored on the same 1,021 or 2,349 instructions succeed and fail
//! on many of the same ones, so the interval of their difference is far narrower than
//! either's own. Why over paths: a path's three instructions share its start and goal
//! ([`crate::bootstrap`]).

use std::collections::{BTreeMap, HashMap};

use anyhow::{bail, Result};
use r2r::metrics::{EpisodeMetrics, Summary};
use serde::Serialize;

use crate::bootstrap::{interval95, PathSums};
use crate::markdown::Table;

/// Bootstrap resamples of the paths.
pub const RESAMPLES: usize = 2000;
/// The resampling seed (fixed, so that the same files give the same intervals).
pub const SEED: u64 = 2021;

/// One metric's difference, these episodes minus the baseline's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Difference {
    /// The difference of the means.
    pub value: f64,
    /// Its paired 95% bootstrap interval.
    pub ci: [f64; 2],
}

/// What the comparison found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Paired {
    /// The baseline's summary over the same instructions.
    pub baseline: Summary,
    /// Per metric ([`Summary::NAMES`]), these episodes minus the baseline's.
    pub difference: BTreeMap<&'static str, Difference>,
    /// Instructions compared.
    pub instructions: usize,
    /// R2R paths they belong to (the resampled unit).
    pub paths: usize,
    /// Bootstrap resamples.
    pub resamples: usize,
    /// Their seed.
    pub seed: u64,
}

/// The R2R path of an instruction id `"<path_id>_<k>"`.
fn path_of(instr_id: &str) -> &str {
    instr_id.rsplit_once('_').map_or(instr_id, |(p, _)| p)
}

/// Compares `scored` with `baseline`, both per instruction; they must score the same
/// instructions (`what` and `baseline_what` name them in the error).
pub fn compare(
    scored: &[(String, EpisodeMetrics)],
    baseline: &[(String, EpisodeMetrics)],
    what: &str,
    baseline_what: &str,
) -> Result<Paired> {
    let base: HashMap<&str, &EpisodeMetrics> =
        baseline.iter().map(|(id, m)| (id.as_str(), m)).collect();
    if let Some((id, _)) = scored
        .iter()
        .find(|(id, _)| !base.contains_key(id.as_str()))
    {
        bail!(
            "{baseline_what} has no trajectory for {id}, which {what} has: a paired comparison needs the same instructions in both"
        );
    }
    if baseline.len() != scored.len() {
        let ours: std::collections::HashSet<&str> =
            scored.iter().map(|(id, _)| id.as_str()).collect();
        let extra = baseline
            .iter()
            .find(|(id, _)| !ours.contains(id.as_str()))
            .map_or("one", |(id, _)| id.as_str());
        bail!(
            "{what} has no trajectory for {extra}, which {baseline_what} has: a paired comparison needs the same instructions in both"
        );
    }
    let mut paths: Vec<&str> = scored.iter().map(|(id, _)| path_of(id)).collect();
    paths.sort_unstable();
    paths.dedup();
    let index: HashMap<&str, usize> = paths.iter().enumerate().map(|(i, p)| (*p, i)).collect();
    let path_ix: Vec<usize> = scored
        .iter()
        .map(|(id, _)| index.get(path_of(id)).copied().unwrap_or(0))
        .collect();
    let pairs: Vec<(&EpisodeMetrics, &EpisodeMetrics)> = scored
        .iter()
        .filter_map(|(id, m)| base.get(id.as_str()).map(|b| (m, *b)))
        .collect();
    // Cells 2k and 2k + 1: metric k of these episodes and of the baseline's.
    let mut cells = vec![Vec::with_capacity(pairs.len()); 2 * Summary::NAMES.len()];
    for (m, b) in &pairs {
        for (k, (x, y)) in m.values().iter().zip(b.values()).enumerate() {
            cells[2 * k].push(*x);
            cells[2 * k + 1].push(y);
        }
    }
    let draws = PathSums::new(&cells, &path_ix, paths.len()).resample(RESAMPLES, SEED);
    let ours = Summary::of(pairs.iter().map(|(m, _)| *m));
    let theirs = Summary::of(pairs.iter().map(|(_, b)| *b));
    let difference = Summary::NAMES
        .iter()
        .enumerate()
        .map(|(k, &name)| {
            let value = ours.values()[k] - theirs.values()[k];
            let d: Vec<f64> = draws.iter().map(|c| c[2 * k] - c[2 * k + 1]).collect();
            let ci = interval95(&d).unwrap_or([value; 2]);
            (name, Difference { value, ci })
        })
        .collect();
    Ok(Paired {
        baseline: theirs,
        difference,
        instructions: pairs.len(),
        paths: paths.len(),
        resamples: RESAMPLES,
        seed: SEED,
    })
}

/// The comparison as a Markdown table: per metric these episodes, the baseline, the
/// difference and its interval (rates in percent, distances in metres).
pub fn table(ours: &Summary, paired: &Paired) -> Table {
    let mut t = Table::labelled(&["Metric", "This", "Baseline", "Difference", "95% CI"]);
    for (k, &name) in Summary::NAMES.iter().enumerate() {
        let metres = matches!(name, "nav_error" | "oracle_error" | "length");
        let f = |x: f64| {
            if metres {
                format!("{x:.2}")
            } else {
                format!("{:.1}", 100.0 * x)
            }
        };
        let Some(d) = paired.difference.get(name) else {
            continue;
        };
        t.row(&[
            name.to_string(),
            f(ours.values()[k]),
            f(paired.baseline.values()[k]),
            format!("{}{}", if d.value >= 0.0 { "+" } else { "" }, f(d.value)),
            format!("{} to {}", f(d.ci[0]), f(d.ci[1])),
        ]);
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metrics(success: f64) -> EpisodeMetrics {
        EpisodeMetrics {
            nav_error: 3.0 * (1.0 - success),
            oracle_error: 0.0,
            success,
            oracle_success: 1.0,
            spl: success / 2.0,
            length: 10.0,
            ndtw: 0.5,
            sdtw: success / 2.0,
            cls: 0.5,
        }
    }

    fn episodes(successes: &[f64]) -> Vec<(String, EpisodeMetrics)> {
        successes
            .iter()
            .enumerate()
            .map(|(i, &s)| (format!("{}_{}", i / 3, i % 3), metrics(s)))
            .collect()
    }

    #[test]
    fn the_difference_and_its_interval_are_paired() {
        // 60 paths of 3; the new agent succeeds on every episode the baseline does, and on
        // one more per path: +1/3 SR with an interval that is a single point.
        let base: Vec<f64> = (0..180).map(|i| f64::from(i % 3 == 0)).collect();
        let new: Vec<f64> = (0..180).map(|i| f64::from(i % 3 != 2)).collect();
        let p = compare(&episodes(&new), &episodes(&base), "new", "base").unwrap();
        let sr = p.difference["success_rate"];
        assert!((sr.value - 1.0 / 3.0).abs() < 1e-12, "{p:?}");
        assert!((sr.ci[0] - 1.0 / 3.0).abs() < 1e-12 && (sr.ci[1] - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!((p.instructions, p.paths), (180, 60));
        assert!((p.baseline.success_rate - 1.0 / 3.0).abs() < 1e-12);
        // Unrelated outcomes: the interval is wide and holds the difference.
        let noisy: Vec<f64> = (0..180).map(|i| f64::from((i * 7) % 5 < 2)).collect();
        let q = compare(&episodes(&noisy), &episodes(&base), "new", "base").unwrap();
        let d = q.difference["success_rate"];
        assert!(d.ci[0] < d.value && d.value < d.ci[1], "{d:?}");
        assert!(d.ci[1] - d.ci[0] > 0.05, "{d:?}");
        assert_eq!(
            q,
            compare(&episodes(&noisy), &episodes(&base), "new", "base").unwrap()
        );
    }

    #[test]
    fn different_instructions_are_refused() {
        let a = episodes(&[1.0, 0.0, 1.0]);
        let b = episodes(&[1.0, 0.0]);
        let e = compare(&a, &b, "new.json", "old.json").unwrap_err();
        assert!(
            e.to_string().contains("old.json has no trajectory for 0_2"),
            "{e}"
        );
        let e = compare(&b, &a, "new.json", "old.json").unwrap_err();
        assert!(
            e.to_string().contains("new.json has no trajectory for 0_2"),
            "{e}"
        );
    }
}
