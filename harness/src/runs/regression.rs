//! The regression tables of `vln-bench regress`: a fixed subset of the planning cells (every
//! registered source at 1–3 plan steps on the first val_unseen instructions), one CSV per
//! cell with every episode's trajectory and headline metrics, and what changed between two.

use std::collections::BTreeMap;

use r2r::metrics::nav_error::NE;
use r2r::metrics::ndtw::NDTW;
use r2r::metrics::spl::SPL;
use r2r::metrics::success::SR;

use super::record::EpisodeRecord;
use crate::planner::SourceKind;

/// The first this many val_unseen instructions.
pub const REGRESSION_EPISODES: usize = 60;

/// The cells rerun: every registered source at every horizon.
pub fn cells() -> Vec<(SourceKind, usize)> {
    SourceKind::in_table_order()
        .into_iter()
        .flat_map(|o| (1..=3).map(move |h| (o, h)))
        .collect()
}

/// One CSV row per episode: the trajectory and the headline metrics at fixed precision.
pub fn table(records: &[EpisodeRecord]) -> String {
    let mut out = String::from("instr_id,trajectory,nav_error,success,spl,ndtw\n");
    for r in records {
        let traj: Vec<&str> = r.trajectory.iter().map(|s| s.viewpoint.as_str()).collect();
        let m = r.metrics.as_ref();
        let f = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x:.6}"));
        out.push_str(&format!(
            "{},{},{},{},{},{}\n",
            r.instr_id,
            traj.join(" "),
            f(m.map(|m| m[&NE])),
            f(m.map(|m| m[&SR])),
            f(m.map(|m| m[&SPL])),
            f(m.map(|m| m[&NDTW])),
        ));
    }
    out
}

/// The rows that differ, as `instr_id: was … now …`.
pub fn diff_tables(old: &str, new: &str) -> Vec<String> {
    let rows = |t: &str| -> BTreeMap<String, String> {
        t.lines()
            .skip(1)
            .filter_map(|l| {
                l.split_once(',')
                    .map(|(id, rest)| (id.to_string(), rest.to_string()))
            })
            .collect()
    };
    let (a, b) = (rows(old), rows(new));
    let mut out = Vec::new();
    for (id, was) in &a {
        match b.get(id) {
            Some(now) if now == was => {}
            Some(now) => out.push(format!("{id}: was {was} now {now}")),
            None => out.push(format!("{id}: missing now")),
        }
    }
    for (id, now) in &b {
        if !a.contains_key(id) {
            out.push(format!("{id}: new {now}"));
        }
    }
    out
}
