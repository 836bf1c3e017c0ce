//! Two agents on the same instructions, compared metric by metric with paired bootstrap
//! intervals over R2R paths (`vln-bench eval --baseline`).
//!
//! Why paired: two agents scored on the same 1,021 or 2,349 instructions succeed and fail
//! on many of the same ones, so the interval of their difference is far narrower than
//! either's own. Why over paths: a path's three instructions share its start and goal
//! ([`crate::bootstrap`]).

use std::collections::{BTreeMap, HashMap};

use anyhow::Result;
use r2r::metrics::{EpisodeMetrics, Summary, COUNT, METRICS};
use r2r::Episode;
use serde::Serialize;

use crate::bootstrap::{interval95, path_indices, PathSums, RESAMPLES, SEED};
use crate::markdown::Table;
use crate::report::metric_cell;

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
    /// Per metric (by its summary key), these episodes minus the baseline's.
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

/// Each episode's metrics by instruction id.
fn by_id<'m>(v: &'m [(Episode<'_>, EpisodeMetrics)]) -> HashMap<String, &'m EpisodeMetrics> {
    v.iter().map(|(e, m)| (e.instr_id(), m)).collect()
}

/// The error for instruction `id`, which `has` scores and `lacking` does not.
fn unpaired(lacking: &str, id: &str, has: &str) -> anyhow::Error {
    anyhow::anyhow!(
        "{lacking} has no trajectory for {id}, which {has} has: a paired comparison needs the same instructions in both"
    )
}

/// Compares `scored` with `baseline`, both per episode; they must score the same
/// instructions (`what` and `baseline_what` name them in the error).
pub fn compare(
    scored: &[(Episode<'_>, EpisodeMetrics)],
    baseline: &[(Episode<'_>, EpisodeMetrics)],
    what: &str,
    baseline_what: &str,
) -> Result<Paired> {
    let base = by_id(baseline);
    // Cells 2k and 2k + 1: metric k of these episodes and of the baseline's.
    let mut cells: Vec<Vec<f64>> = (0..2 * COUNT)
        .map(|_| Vec::with_capacity(scored.len()))
        .collect();
    for (e, m) in scored {
        let id = e.instr_id();
        let b = base
            .get(&id)
            .ok_or_else(|| unpaired(baseline_what, &id, what))?;
        for (k, (x, y)) in m.values().into_iter().zip(b.values()).enumerate() {
            cells[2 * k].push(x);
            cells[2 * k + 1].push(y);
        }
    }
    let ours = by_id(scored);
    if let Some((e, _)) = baseline
        .iter()
        .find(|(e, _)| !ours.contains_key(&e.instr_id()))
    {
        return Err(unpaired(what, &e.instr_id(), baseline_what));
    }
    let episodes: Vec<Episode<'_>> = scored.iter().map(|(e, _)| *e).collect();
    let (path_of, paths) = path_indices(&episodes);
    let draws = PathSums::new(&cells, &path_of, paths).resample(RESAMPLES, SEED);
    // In the baseline's own order, so that its summary sums as a plain eval of it does.
    let theirs = Summary::of(baseline.iter().map(|(_, m)| m));
    let mine = Summary::of(scored.iter().map(|(_, m)| m)).values();
    let their_values = theirs.values();
    let difference = METRICS
        .iter()
        .enumerate()
        .map(|(k, metric)| {
            let value = mine[k] - their_values[k];
            let d: Vec<f64> = draws.iter().map(|c| c[2 * k] - c[2 * k + 1]).collect();
            let ci = interval95(&d).unwrap_or([value; 2]);
            (metric.mean_key, Difference { value, ci })
        })
        .collect();
    Ok(Paired {
        baseline: theirs,
        difference,
        instructions: scored.len(),
        paths,
        resamples: RESAMPLES,
        seed: SEED,
    })
}

/// The comparison as a Markdown table: per metric these episodes, the baseline, the
/// difference and its interval (rates in percent, distances in metres). The two value
/// columns are headed by the runs' labels (`(baseline)` marks the second where they agree).
pub fn table(labels: [&str; 2], ours: &Summary, paired: &Paired) -> Table {
    let [ours_label, base_label] = labels;
    let base_label = if base_label == ours_label {
        format!("{base_label} (baseline)")
    } else {
        base_label.to_string()
    };
    let mut t = Table::labelled(&["Metric", ours_label, &base_label, "Difference", "95% CI"]);
    for metric in METRICS {
        let f = |x: f64| metric_cell(metric, x);
        let Some(d) = paired.difference.get(metric.mean_key) else {
            continue;
        };
        t.row(&[
            metric.mean_key.to_string(),
            f(ours[metric]),
            f(paired.baseline[metric]),
            format!("{}{}", if d.value >= 0.0 { "+" } else { "" }, f(d.value)),
            format!("{} to {}", f(d.ci[0]), f(d.ci[1])),
        ]);
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use r2r::metrics::success::SR;
    use r2r::{Dataset, R2rPath, Split};

    /// NE, OE, SR, OSR, SPL, TL, nDTW, sDTW, CLS.
    fn metrics(success: f64) -> EpisodeMetrics {
        EpisodeMetrics::from_values([
            3.0 * (1.0 - success),
            0.0,
            success,
            1.0,
            success / 2.0,
            10.0,
            0.5,
            success / 2.0,
            0.5,
        ])
    }

    /// A split of `paths` R2R paths with three instructions each.
    fn dataset(paths: u64) -> Dataset {
        let paths = (0..paths)
            .map(|path_id| R2rPath {
                scan: "s".into(),
                path_id,
                path: vec!["a".into()],
                heading: 0.0,
                distance: None,
                instructions: vec![String::new(); 3],
            })
            .collect();
        Dataset::from_paths(Split::ValSeen, paths).unwrap()
    }

    /// The first `successes.len()` episodes of `d` with those outcomes.
    fn episodes<'a>(d: &'a Dataset, successes: &[f64]) -> Vec<(Episode<'a>, EpisodeMetrics)> {
        d.episodes()
            .zip(successes)
            .map(|(e, &s)| (e, metrics(s)))
            .collect()
    }

    #[test]
    fn the_difference_and_its_interval_are_paired() {
        let d60 = dataset(60);
        let episodes = |s: &[f64]| episodes(&d60, s);
        // 60 paths of 3; the new agent succeeds on every episode the baseline does, and on
        // one more per path: +1/3 SR with an interval that is a single point.
        let base: Vec<f64> = (0..180).map(|i| f64::from(i % 3 == 0)).collect();
        let new: Vec<f64> = (0..180).map(|i| f64::from(i % 3 != 2)).collect();
        let p = compare(&episodes(&new), &episodes(&base), "new", "base").unwrap();
        let sr = p.difference["success_rate"];
        assert!((sr.value - 1.0 / 3.0).abs() < 1e-12, "{p:?}");
        assert!((sr.ci[0] - 1.0 / 3.0).abs() < 1e-12 && (sr.ci[1] - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!((p.instructions, p.paths), (180, 60));
        assert!((p.baseline[&SR] - 1.0 / 3.0).abs() < 1e-12);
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
    fn the_table_is_headed_by_the_runs_labels() {
        let d = dataset(2);
        let (a, b) = (
            episodes(&d, &[1.0; 6]),
            episodes(&d, &[1.0, 0.0, 1.0, 0.0, 1.0, 0.0]),
        );
        let p = compare(&a, &b, "a", "b").unwrap();
        let ours = Summary::of(a.iter().map(|(_, m)| m));
        let text = table(["agent", "rival"], &ours, &p).to_string();
        assert!(
            text.starts_with("| Metric | agent | rival | Difference |"),
            "{text}"
        );
        assert!(
            text.contains("| success_rate | 100.0 | 50.0 | +50.0 |"),
            "{text}"
        );
        let same = table(["agent", "agent"], &ours, &p).to_string();
        assert!(
            same.starts_with("| Metric | agent | agent (baseline) |"),
            "{same}"
        );
    }

    #[test]
    fn different_instructions_are_refused() {
        let d = dataset(1);
        let a = episodes(&d, &[1.0, 0.0, 1.0]);
        let b = episodes(&d, &[1.0, 0.0]);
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
