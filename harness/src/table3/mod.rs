//! The paper's Table 3 (look-ahead planning on R2R val_unseen) beside ours: the cells'
//! metrics with paired-bootstrap intervals over R2R paths, the share of the Repeated →
//! Ground-truth success-rate gap that Pathdreamer closes, Ground truth minus Repeated, and
//! Pathdreamer minus its re-projection alone (`reproduce vln`; the paper's numbers are in
//! the sources' registry entries). [`cells`] plans the cells, [`files`] writes the table.

pub mod cells;
pub mod files;

use std::collections::BTreeMap;

use r2r::metrics::nav_error::NE;
use r2r::metrics::ndtw::NDTW;
use r2r::metrics::sdtw::SDTW;
use r2r::metrics::spl::SPL;
use r2r::metrics::success::SR;
use r2r::Episode;
use serde::Serialize;

use crate::bootstrap::{interval95, path_indices, PathSums, RESAMPLES, SEED};
use crate::experiment::summarize;
use crate::planner::sources::{gt, guidance, pathdreamer, repeated};
use crate::planner::SourceKind;
use crate::runs::record::EpisodeRecord;

/// The paper's NE, SR, SPL, nDTW and sDTW of a source (by name) at a horizon (R2R
/// val_unseen; each source's numbers are in its registry entry).
pub fn paper(obs: &str, h: usize) -> Option<[f64; 5]> {
    SourceKind::named(obs)?.paper(h)
}

/// One run of the table: its name (a source's, or a baseline's), plan steps (0 for the
/// baselines) and records in split order.
#[derive(Debug, Clone)]
pub struct Run {
    /// The source's name (`SourceKind::name`) or the baseline's.
    pub name: String,
    /// Plan steps (0: no look-ahead).
    pub plan_steps: usize,
    /// The episodes' records, in split order (the same episodes in every run).
    pub records: Vec<EpisodeRecord>,
    /// Wall time of this reproduction's work on the run (a cell resumed from its journal
    /// counts only what was left); `None` where it was not measured apart (the baselines
    /// run together).
    pub wall_seconds: Option<f64>,
}

/// One cell of the table.
#[derive(Debug, Serialize)]
pub struct Cell {
    /// The source or baseline.
    pub obs: String,
    /// Plan steps.
    pub plan_steps: usize,
    /// Episodes scored.
    pub episodes: usize,
    /// NE (m).
    pub nav_error: f64,
    /// SR.
    pub success_rate: f64,
    /// SPL.
    pub spl: f64,
    /// nDTW.
    pub ndtw: f64,
    /// sDTW.
    pub sdtw: f64,
    /// SR's 95% paired-bootstrap interval.
    pub sr_ci: [f64; 2],
    /// Wall time of the cell in this reproduction (see [`Run::wall_seconds`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wall_seconds: Option<f64>,
}

/// The share of the Repeated → Ground-truth SR gap that Pathdreamer closes at a horizon.
#[derive(Debug, Serialize)]
pub struct Gap {
    /// Plan steps.
    pub plan_steps: usize,
    /// The share.
    pub value: f64,
    /// Its 95% interval.
    pub ci: [f64; 2],
    /// Resamples where Ground truth did not beat Repeated, so the share is undefined.
    pub undefined_resamples: usize,
}

/// A difference of SR between two sources at a horizon (the field of [`Table3`] that holds
/// it names both).
#[derive(Debug, Serialize)]
pub struct Difference {
    /// Plan steps.
    pub plan_steps: usize,
    /// The source subtracted.
    pub minus: String,
    /// The difference.
    pub value: f64,
    /// Its 95% paired interval.
    pub ci: [f64; 2],
}

/// The table (its JSON is `results/vln_<split>.json`).
#[derive(Debug, Serialize)]
pub struct Table3 {
    /// The look-ahead cells.
    pub cells: Vec<Cell>,
    /// The gap Pathdreamer closes, per horizon.
    pub gap_closed: Vec<Gap>,
    /// Wall time of the whole reproduction.
    pub wall_seconds: f64,
    /// The follower without look-ahead.
    pub baselines: Vec<Cell>,
    /// Ground truth minus Repeated, per horizon.
    pub gt_minus_repeated: Vec<Difference>,
    /// Pathdreamer minus re-projection only (`guidance`), per horizon: what the learned
    /// generators add to the point cloud's geometry.
    pub pathdreamer_minus_guidance: Vec<Difference>,
    /// The split.
    pub split: String,
    /// Bootstrap resamples.
    pub resamples: usize,
    /// The follower's beam width (candidates per decision).
    pub beam: usize,
    /// The move limit.
    pub max_moves: usize,
    /// The weight of the follower's log-probability in the ranking.
    pub follower_weight: f64,
    /// sha256 of every checkpoint used.
    pub models: BTreeMap<String, String>,
}

/// How the runs were made, for the table's record.
#[derive(Debug, Clone)]
pub struct Setting {
    /// The split.
    pub split: String,
    /// The follower's beam width.
    pub beam: usize,
    /// The move limit.
    pub max_moves: usize,
    /// The follower weight.
    pub follower_weight: f64,
    /// sha256 of every checkpoint.
    pub models: BTreeMap<String, String>,
    /// Wall time so far.
    pub wall_seconds: f64,
}

/// The share of the gap between `r` and `t` that `p` closes (undefined unless `t > r`).
fn share(r: f64, p: f64, t: f64) -> Option<f64> {
    (t - r > 0.0).then(|| (p - r) / (t - r))
}

/// The table of `runs` (the first `baselines` of them without look-ahead) over `episodes`;
/// an error if a source of the gaps and differences has no run at some horizon.
pub fn table(
    runs: &[Run],
    baselines: usize,
    episodes: &[Episode<'_>],
    setting: Setting,
) -> anyhow::Result<Table3> {
    let (path_of, paths) = path_indices(episodes);
    let success: Vec<Vec<f64>> = runs
        .iter()
        .map(|r| {
            r.records
                .iter()
                .map(|x| x.metrics.as_ref().map_or(0.0, |m| m[&SR]))
                .collect()
        })
        .collect();
    let draws = PathSums::new(&success, &path_of, paths).resample(RESAMPLES, SEED);
    let col = |i: usize| -> Vec<f64> { draws.iter().map(|d| d[i]).collect() };
    let cell = |i: usize| -> Cell {
        let r = &runs[i];
        let s = summarize(&r.records);
        Cell {
            obs: r.name.clone(),
            plan_steps: r.plan_steps,
            episodes: s.episodes,
            nav_error: s[&NE],
            success_rate: s[&SR],
            spl: s[&SPL],
            ndtw: s[&NDTW],
            sdtw: s[&SDTW],
            sr_ci: interval95(&col(i)).unwrap_or([s[&SR]; 2]),
            wall_seconds: r.wall_seconds,
        }
    };
    let index = |obs: SourceKind, h: usize| -> anyhow::Result<usize> {
        runs.iter()
            .position(|r| r.name == obs.name() && r.plan_steps == h)
            .ok_or_else(|| anyhow::anyhow!("Table 3 has no {} run at {h} plan steps", obs.name()))
    };
    let sr = |i: usize| summarize(&runs[i].records)[&SR];
    let mut gaps = Vec::new();
    let mut diffs = Vec::new();
    let mut learned = Vec::new();
    for h in 1..=3 {
        let (rep, pd, gt) = (
            index(repeated::SOURCE, h)?,
            index(pathdreamer::SOURCE, h)?,
            index(gt::SOURCE, h)?,
        );
        let shares: Vec<Option<f64>> = draws.iter().map(|d| share(d[rep], d[pd], d[gt])).collect();
        let defined: Vec<f64> = shares.iter().flatten().copied().collect();
        gaps.push(Gap {
            plan_steps: h,
            value: share(sr(rep), sr(pd), sr(gt)).unwrap_or(f64::NAN),
            ci: interval95(&defined).unwrap_or([f64::NAN; 2]),
            undefined_resamples: shares.len() - defined.len(),
        });
        let difference = |a: usize, b: usize| {
            let d: Vec<f64> = draws.iter().map(|x| x[a] - x[b]).collect();
            Difference {
                plan_steps: h,
                minus: runs[b].name.clone(),
                value: sr(a) - sr(b),
                ci: interval95(&d).unwrap_or([f64::NAN; 2]),
            }
        };
        diffs.push(difference(gt, rep));
        learned.push(difference(pd, index(guidance::SOURCE, h)?));
    }
    Ok(Table3 {
        baselines: (0..baselines).map(cell).collect(),
        cells: (baselines..runs.len()).map(cell).collect(),
        gap_closed: gaps,
        gt_minus_repeated: diffs,
        pathdreamer_minus_guidance: learned,
        wall_seconds: setting.wall_seconds,
        split: setting.split,
        resamples: RESAMPLES,
        beam: setting.beam,
        max_moves: setting.max_moves,
        follower_weight: setting.follower_weight,
        models: setting.models,
    })
}
