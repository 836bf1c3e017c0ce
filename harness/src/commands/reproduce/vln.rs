//! `vln-bench reproduce vln`: the paper's Table 3 — the planner with each observation source
//! at 1–3 plan steps, beside the greedy follower and beam search without look-ahead, with
//! paired-bootstrap intervals over R2R paths and the share of the Repeated → Ground-truth gap
//! that Pathdreamer closes.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use r2r::Split;
use serde::Serialize;

use crate::bootstrap::{interval95, PathSums};
use crate::commands::Globals;
use crate::experiment::{
    default_dir, default_plan, seconds, summarize, Experiment, DEFAULT_BEAM,
    DEFAULT_FOLLOWER_WEIGHT, MAX_MOVES,
};
use crate::planner::ObsKind;
use crate::plot::{color, line_plot, Series};
use crate::runs::record::EpisodeRecord;
use crate::runs::shard::Shard;

/// Paired-bootstrap resamples.
const RESAMPLES: usize = 2000;
/// Their seed.
const SEED: u64 = 2021;

/// The paper's Table 3 (R2R val_unseen): source, plan steps, NE, SR, SPL, nDTW, sDTW.
const PAPER: [(ObsKind, usize, [f64; 5]); 12] = [
    (ObsKind::Repeated, 1, [6.75, 35.7, 33.8, 52.0, 31.2]),
    (ObsKind::Blank, 1, [7.29, 35.9, 33.7, 50.9, 31.5]),
    (ObsKind::Pathdreamer, 1, [6.55, 39.9, 38.3, 54.6, 35.2]),
    (ObsKind::Gt, 1, [5.80, 44.6, 42.7, 58.9, 39.4]),
    (ObsKind::Repeated, 2, [6.76, 36.8, 34.0, 51.8, 31.7]),
    (ObsKind::Blank, 2, [6.65, 40.0, 37.2, 53.3, 34.8]),
    (ObsKind::Pathdreamer, 2, [5.8, 46.5, 43.9, 59.1, 41.2]),
    (ObsKind::Gt, 2, [4.95, 54.3, 51.3, 64.9, 48.3]),
    (ObsKind::Repeated, 3, [6.25, 40.6, 37.7, 55.6, 35.2]),
    (ObsKind::Blank, 3, [6.48, 41.9, 38.8, 54.2, 36.1]),
    (ObsKind::Pathdreamer, 3, [5.32, 50.4, 47.3, 61.8, 44.4]),
    (ObsKind::Gt, 3, [4.44, 59.3, 55.8, 67.9, 52.7]),
];

/// Arguments of `vln-bench reproduce vln`.
#[derive(Debug, clap::Args)]
pub struct VlnArgs {
    /// The split (the paper's table is val_unseen)
    #[arg(long, default_value = "val_unseen")]
    split: String,
    /// Only the first N episodes (for a quick look; the committed table uses all)
    #[arg(long)]
    limit: Option<usize>,
    /// Directory of the checkpoints
    #[arg(long, default_value = "models")]
    models: PathBuf,
    /// Where the tables go
    #[arg(long, default_value = "results")]
    out: PathBuf,
}

/// One cell of the JSON table.
#[derive(Debug, Serialize)]
struct Cell {
    obs: String,
    plan_steps: usize,
    episodes: usize,
    nav_error: f64,
    success_rate: f64,
    spl: f64,
    ndtw: f64,
    sdtw: f64,
    sr_ci: [f64; 2],
}

#[derive(Debug, Serialize)]
struct Gap {
    plan_steps: usize,
    value: f64,
    ci: [f64; 2],
    /// Resamples where Ground truth did not beat Repeated, so the share is undefined.
    undefined_resamples: usize,
}

#[derive(Debug, Serialize)]
struct Difference {
    plan_steps: usize,
    minus: String,
    value: f64,
    ci: [f64; 2],
}

#[derive(Debug, Serialize)]
struct Table {
    cells: Vec<Cell>,
    gap_closed: Vec<Gap>,
    wall_seconds: f64,
    baselines: Vec<Cell>,
    gt_minus_repeated: Vec<Difference>,
    split: String,
    resamples: usize,
    /// The follower's beam width (candidates per decision) and the move limit.
    beam: usize,
    max_moves: usize,
    /// The weight of the follower's log-probability in the ranking.
    follower_weight: f64,
    /// sha256 of every checkpoint used.
    models: BTreeMap<String, String>,
}

pub fn run(g: &Globals, args: VlnArgs) -> Result<()> {
    let start = Instant::now();
    let split: Split = args.split.parse()?;
    if !split.has_gold() {
        anyhow::bail!("the test split has no gold paths to score the table on");
    }
    let data = g.data()?;
    let exp = Experiment::load(&data, split, &args.models, true)?;
    let episodes = exp.episodes(Shard::ALL, args.limit);
    // Every cell's records in the same (split) order, for the paired bootstrap.
    let mut runs: Vec<(String, usize, Vec<EpisodeRecord>)> = Vec::new();
    for (name, records) in exp.baselines(&episodes, DEFAULT_BEAM)? {
        runs.push((name, 0, records));
    }
    let n_base = runs.len();
    for h in 1..=3 {
        for obs in ObsKind::ALL {
            let plan = default_plan(h);
            let config = exp.config(obs, plan, Shard::ALL);
            let dir = default_dir(split, obs, h, Shard::ALL);
            let label = format!("{} h={h}", obs.name());
            let records = exp.run_cell(&config, &episodes, &dir, &label)?;
            eprintln!(
                "{label}: SR {:.1}",
                100.0 * summarize(&records).success_rate
            );
            runs.push((obs.name().to_string(), h, records));
        }
    }
    // Path index of each episode, for resampling paths with their instructions together.
    let mut path_index = BTreeMap::new();
    let path_of: Vec<usize> = episodes
        .iter()
        .map(|e| {
            let n = path_index.len();
            *path_index.entry(e.path.path_id).or_insert(n)
        })
        .collect();
    let success: Vec<Vec<f64>> = runs
        .iter()
        .map(|(_, _, r)| {
            r.iter()
                .map(|x| x.metrics.as_ref().map_or(0.0, |m| m.success))
                .collect()
        })
        .collect();
    let draws = PathSums::new(&success, &path_of, path_index.len()).resample(RESAMPLES, SEED);
    let col = |i: usize| -> Vec<f64> { draws.iter().map(|d| d[i]).collect() };
    let cell = |i: usize| -> Cell {
        let (name, h, records) = &runs[i];
        let s = summarize(records);
        Cell {
            obs: name.clone(),
            plan_steps: *h,
            episodes: s.episodes,
            nav_error: s.nav_error,
            success_rate: s.success_rate,
            spl: s.spl,
            ndtw: s.ndtw,
            sdtw: s.sdtw,
            sr_ci: interval95(&col(i)).unwrap_or([s.success_rate; 2]),
        }
    };
    let index = |obs: ObsKind, h: usize| {
        runs.iter()
            .position(|(n, hh, _)| n == obs.name() && *hh == h)
            .unwrap_or(0)
    };
    let mut gaps = Vec::new();
    let mut diffs = Vec::new();
    for h in 1..=3 {
        let (rep, pd, gt) = (
            index(ObsKind::Repeated, h),
            index(ObsKind::Pathdreamer, h),
            index(ObsKind::Gt, h),
        );
        let sr = |i: usize| summarize(&runs[i].2).success_rate;
        let share = |r: f64, p: f64, t: f64| {
            if t - r > 0.0 {
                Some((p - r) / (t - r))
            } else {
                None
            }
        };
        let shares: Vec<Option<f64>> = draws.iter().map(|d| share(d[rep], d[pd], d[gt])).collect();
        let defined: Vec<f64> = shares.iter().flatten().copied().collect();
        gaps.push(Gap {
            plan_steps: h,
            value: share(sr(rep), sr(pd), sr(gt)).unwrap_or(f64::NAN),
            ci: interval95(&defined).unwrap_or([f64::NAN; 2]),
            undefined_resamples: shares.len() - defined.len(),
        });
        let d: Vec<f64> = draws.iter().map(|x| x[gt] - x[rep]).collect();
        diffs.push(Difference {
            plan_steps: h,
            minus: "repeated".into(),
            value: sr(gt) - sr(rep),
            ci: interval95(&d).unwrap_or([f64::NAN; 2]),
        });
    }
    let table = Table {
        baselines: (0..n_base).map(cell).collect(),
        cells: (n_base..runs.len()).map(cell).collect(),
        gap_closed: gaps,
        gt_minus_repeated: diffs,
        wall_seconds: seconds(start),
        split: split.to_string(),
        resamples: RESAMPLES,
        beam: DEFAULT_BEAM,
        max_moves: MAX_MOVES,
        follower_weight: DEFAULT_FOLLOWER_WEIGHT,
        models: exp.models.fingerprints(true),
    };
    write_tables(&args.out, split, &table)?;
    println!(
        "reproduce vln: {} cells on {} episodes in {:.1} s (wall)",
        table.cells.len(),
        episodes.len(),
        table.wall_seconds
    );
    Ok(())
}

fn paper(obs: &str, h: usize) -> Option<[f64; 5]> {
    PAPER
        .iter()
        .find(|(o, hh, _)| o.name() == obs && *hh == h)
        .map(|p| p.2)
}

fn write_tables(dir: &std::path::Path, split: Split, t: &Table) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let stem = dir.join(format!("vln_{split}"));
    std::fs::write(
        stem.with_extension("json"),
        serde_json::to_string_pretty(t)? + "\n",
    )?;
    let mut csv = csv::Writer::from_path(stem.with_extension("csv"))?;
    csv.write_record([
        "obs",
        "plan_steps",
        "episodes",
        "nav_error",
        "success_rate",
        "spl",
        "ndtw",
        "sdtw",
        "sr_lo",
        "sr_hi",
        "paper_nav_error",
        "paper_success_rate",
        "paper_spl",
        "paper_ndtw",
        "paper_sdtw",
    ])?;
    for c in t.baselines.iter().chain(&t.cells) {
        let p = paper(&c.obs, c.plan_steps);
        let mut row = vec![
            c.obs.clone(),
            c.plan_steps.to_string(),
            c.episodes.to_string(),
        ];
        row.extend(
            [
                c.nav_error,
                c.success_rate,
                c.spl,
                c.ndtw,
                c.sdtw,
                c.sr_ci[0],
                c.sr_ci[1],
            ]
            .map(|x| format!("{x:.6}")),
        );
        row.extend((0..5).map(|k| {
            p.map_or(String::new(), |p| {
                // The paper reports percentages except NE in metres; ours are fractions.
                if k == 0 {
                    format!("{:.2}", p[0])
                } else {
                    format!("{:.4}", p[k] / 100.0)
                }
            })
        }));
        csv.write_record(&row)?;
    }
    csv.flush()?;
    let pct = |x: f64| format!("{:.1}", 100.0 * x);
    let mut md = format!(
        "# Look-ahead planning on R2R {split} (the paper's Table 3)\n\n\
         Produced by `vln-bench reproduce vln --split {split}`. Ours: SR with a 95% paired-bootstrap \
         interval over R2R paths ({} resamples). Paper: Koh et al., ICCV 2021, Table 3 (RGB \
         panoramas; ours are semantic panoramas from REVERIE's object annotations, so absolute \
         numbers are not comparable — the ordering and the margins are). Each decision ranks \
         the follower's {} beam candidates (\"stop now\" included) by compatibility score + {} × \
         the follower's log-probability; at most {} moves. Checkpoints (sha256): {}.\n\n\
         | Observations | Plan steps | NE | SR (95% CI) | SPL | nDTW | sDTW | paper NE | paper SR | paper SPL | paper nDTW | paper sDTW |\n\
         |---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
        t.resamples,
        t.beam,
        t.follower_weight,
        t.max_moves,
        t.models
            .iter()
            .map(|(k, v)| format!("`{k}` {}", v.get(..12).unwrap_or(v)))
            .collect::<Vec<_>>()
            .join(", ")
    );
    for c in &t.baselines {
        md.push_str(&format!(
            "| {} | – | {:.2} | {} ({}–{}) | {} | {} | {} | | | | | |\n",
            c.obs,
            c.nav_error,
            pct(c.success_rate),
            pct(c.sr_ci[0]),
            pct(c.sr_ci[1]),
            pct(c.spl),
            pct(c.ndtw),
            pct(c.sdtw)
        ));
    }
    for c in &t.cells {
        let name = ObsKind::ALL
            .iter()
            .find(|o| o.name() == c.obs)
            .map_or(c.obs.as_str(), |o| o.paper_name());
        let p = paper(&c.obs, c.plan_steps).map_or(vec![String::new(); 5], |p| {
            vec![
                format!("{:.2}", p[0]),
                format!("{:.1}", p[1]),
                format!("{:.1}", p[2]),
                format!("{:.1}", p[3]),
                format!("{:.1}", p[4]),
            ]
        });
        md.push_str(&format!(
            "| {name} | {} | {:.2} | {} ({}–{}) | {} | {} | {} | {} |\n",
            c.plan_steps,
            c.nav_error,
            pct(c.success_rate),
            pct(c.sr_ci[0]),
            pct(c.sr_ci[1]),
            pct(c.spl),
            pct(c.ndtw),
            pct(c.sdtw),
            p.join(" | ")
        ));
    }
    md.push_str("\n## Share of the Repeated → Ground-truth SR gap that Pathdreamer closes\n\n| Plan steps | ours (95% CI) | paper |\n|---:|---|---:|\n");
    for g in &t.gap_closed {
        let paper_share = match (
            paper("repeated", g.plan_steps),
            paper("pathdreamer", g.plan_steps),
            paper("gt", g.plan_steps),
        ) {
            (Some(r), Some(p), Some(t)) => format!("{:.0}%", 100.0 * (p[1] - r[1]) / (t[1] - r[1])),
            _ => String::new(),
        };
        md.push_str(&format!(
            "| {} | {:.0}% ({:.0}%–{:.0}%) | {paper_share} |\n",
            g.plan_steps,
            100.0 * g.value,
            100.0 * g.ci[0],
            100.0 * g.ci[1]
        ));
    }
    md.push_str("\n## Ground truth minus Repeated (SR points, paired 95% CI)\n\n| Plan steps | difference |\n|---:|---|\n");
    for d in &t.gt_minus_repeated {
        md.push_str(&format!(
            "| {} | {} ({}–{}) |\n",
            d.plan_steps,
            pct(d.value),
            pct(d.ci[0]),
            pct(d.ci[1])
        ));
    }
    md.push_str(&format!("\nWall time: {:.0} s.\n", t.wall_seconds));
    std::fs::write(stem.with_extension("md"), md)?;
    let series: Vec<Series> = ObsKind::ALL
        .iter()
        .enumerate()
        .map(|(i, o)| {
            let cells: Vec<&Cell> = t.cells.iter().filter(|c| c.obs == o.name()).collect();
            Series {
                name: o.paper_name().to_string(),
                color: color(i),
                points: cells
                    .iter()
                    .map(|c| (c.plan_steps as f64, 100.0 * c.success_rate))
                    .collect(),
                intervals: Some(
                    cells
                        .iter()
                        .map(|c| (100.0 * c.sr_ci[0], 100.0 * c.sr_ci[1]))
                        .collect(),
                ),
                dashed: false,
            }
        })
        .collect();
    let img = line_plot(
        &format!("SR on {split} vs plan steps"),
        "plan steps",
        "SR (%)",
        &series,
        &[1.0, 2.0, 3.0],
    );
    let png = dir.join(format!("vln_{split}.png"));
    img.save(&png)
        .with_context(|| format!("cannot write {}", png.display()))?;
    Ok(())
}
