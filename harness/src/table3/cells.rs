//! Running Table 3's cells: the follower without look-ahead, then every registered source at
//! 1–3 plan steps, each cell through its journal under `runs/` (so that a rerun resumes).

use std::time::Instant;

use anyhow::Result;
use r2r::episode_file::SplitSource;
use r2r::metrics::success::SR;
use r2r::{Episode, Split};

use super::{table, Run, Setting, Table3};
use crate::experiment::{
    default_dir, default_plan, seconds, summarize, Experiment, DEFAULT_BEAM,
    DEFAULT_FOLLOWER_WEIGHT, MAX_MOVES,
};
use crate::planner::{PhaseClock, SourceKind};
use crate::runs::shard::Shard;
use crate::timing::Timer;

/// Plans every cell of Table 3 on `episodes` of `split` with `exp`'s models and computes
/// the table; `start` is when the reproduction began (its wall time is the table's).
pub fn reproduce(
    exp: &Experiment,
    split: Split,
    episodes: &[Episode<'_>],
    timer: &Timer,
    start: Instant,
) -> Result<Table3> {
    // Every cell's records in the same (split) order, for the paired bootstrap.
    let mut runs: Vec<Run> = exp
        .baselines(episodes, DEFAULT_BEAM)?
        .into_iter()
        .map(|(name, records)| Run {
            name,
            plan_steps: 0,
            records,
            wall_seconds: None,
        })
        .collect();
    let baselines = runs.len();
    for h in 1..=3 {
        for obs in SourceKind::in_table_order() {
            let config = exp.config(obs, default_plan(h), Shard::ALL);
            let dir = default_dir(&SplitSource::Split(split), obs.name(), h, Shard::ALL);
            let label = format!("{} h={h}", obs.name());
            let cell_start = Instant::now();
            let clock = PhaseClock::default();
            let records = exp.run_cell(&config, episodes, &dir, &label, &clock)?;
            timer.note(&format!("{label}: {}", clock.report()));
            let wall = seconds(cell_start);
            eprintln!(
                "{label}: SR {:.1} ({wall:.0} s)",
                100.0 * summarize(&records)[&SR]
            );
            runs.push(Run {
                name: obs.name().to_string(),
                plan_steps: h,
                records,
                wall_seconds: Some(wall),
            });
        }
    }
    let setting = Setting {
        split: split.to_string(),
        beam: DEFAULT_BEAM,
        max_moves: MAX_MOVES,
        follower_weight: DEFAULT_FOLLOWER_WEIGHT,
        models: exp.models.fingerprints(true),
        wall_seconds: seconds(start),
    };
    table(&runs, baselines, episodes, setting)
}
