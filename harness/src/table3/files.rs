//! Table 3's files: `vln_<split>.json` (the table as computed), `.csv` (our numbers and the
//! paper's per cell), `.md` (for people: the table beside the paper's, the gap Pathdreamer
//! closes, the paired differences, each cell's wall time) and `.png` (SR against plan steps).

use std::path::Path;

use anyhow::{Context, Result};
use r2r::Split;

use super::{paper, Cell, Difference, Table3};
use crate::draw::plot::{color, line_plot, Series};
use crate::markdown::{Align, Table};
use crate::planner::SourceKind;
use crate::report::pct;

/// Writes `vln_<split>.json`, `.csv`, `.md` and `.png` into `dir` (of the first `limit`
/// episodes, when limited).
pub fn write_tables(dir: &Path, split: Split, limit: Option<usize>, t: &Table3) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let stem = dir.join(format!("vln_{split}"));
    crate::report::write_json(&stem.with_extension("json"), t)?;
    write_csv(&stem.with_extension("csv"), t)?;
    let md = markdown(split, limit, t);
    crate::report::write_file(&stem.with_extension("md"), md.as_bytes())?;
    let png = dir.join(format!("vln_{split}.png"));
    crate::draw::save_png(&plot(split, t), &png)?;
    Ok(())
}

/// The CSV: our numbers and the paper's (as fractions, NE in metres) per cell.
fn write_csv(path: &Path, t: &Table3) -> Result<()> {
    let mut csv = csv::Writer::from_writer(Vec::new());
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
    let bytes = csv
        .into_inner()
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    crate::report::write_file(path, &bytes)
}

/// Our metrics of a cell as table cells: NE, SR with its interval, SPL, nDTW, sDTW.
fn ours(c: &Cell) -> [String; 5] {
    [
        format!("{:.2}", c.nav_error),
        format!(
            "{} ({}–{})",
            pct(c.success_rate),
            pct(c.sr_ci[0]),
            pct(c.sr_ci[1])
        ),
        pct(c.spl),
        pct(c.ndtw),
        pct(c.sdtw),
    ]
}

/// The Markdown report: the table with the paper's numbers beside, the gap Pathdreamer
/// closes and Ground truth minus Repeated; a table of the first `limit` episodes says so in
/// its title.
pub fn markdown(split: Split, limit: Option<usize>, t: &Table3) -> String {
    let (title, flags) = match limit {
        None => (
            format!("# Look-ahead planning on R2R {split} (the paper's Table 3)"),
            String::new(),
        ),
        Some(n) => (
            format!(
                "# Look-ahead planning on the first {n} episodes of R2R {split} (a quick look, not the paper's Table 3)"
            ),
            format!(" --limit {n}"),
        ),
    };
    let mut md = format!(
        "{title}\n\n\
         Produced by `vln-bench reproduce vln --split {split}{flags}`. Ours: SR with a 95% paired-bootstrap \
         interval over R2R paths ({} resamples). Paper: Koh et al., ICCV 2021, Table 3 (RGB \
         panoramas; ours are what public derivatives of those images say: semantic panoramas \
         painted from REVERIE's object boxes and the detector's, and each view's caption and \
         detections, so absolute numbers are not comparable — the ordering and the margins \
         are). Each decision ranks \
         the follower's {} beam candidates (\"stop now\" included) by compatibility score + {} × \
         the follower's log-probability; at most {} moves. Checkpoints (sha256): {}.\n\n",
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
    let (l, r) = (Align::Left, Align::Right);
    let mut cells = Table::new(
        &[
            "Observations",
            "Plan steps",
            "Episodes",
            "NE",
            "SR (95% CI)",
            "SPL",
            "nDTW",
            "sDTW",
            "paper NE",
            "paper SR",
            "paper SPL",
            "paper nDTW",
            "paper sDTW",
        ],
        &[l, r, r, r, l, r, r, r, r, r, r, r, r],
    );
    for c in &t.baselines {
        let mut row = vec![c.obs.clone(), "–".to_string(), c.episodes.to_string()];
        row.extend(ours(c));
        row.extend(std::iter::repeat_n(String::new(), 5));
        cells.row(&row);
    }
    for c in &t.cells {
        let name = SourceKind::named(&c.obs).map_or(c.obs.as_str(), |o| o.paper_name());
        let mut row = vec![
            name.to_string(),
            c.plan_steps.to_string(),
            c.episodes.to_string(),
        ];
        row.extend(ours(c));
        match paper(&c.obs, c.plan_steps) {
            Some(p) => {
                row.push(format!("{:.2}", p[0]));
                row.extend(p[1..].iter().map(|x| format!("{x:.1}")));
            }
            None => row.extend(std::iter::repeat_n(String::new(), 5)),
        }
        cells.row(&row);
    }
    md.push_str(&cells.finish());
    md.push_str("\n## Share of the Repeated → Ground-truth SR gap that Pathdreamer closes\n\n");
    let mut gaps = Table::new(
        &["Plan steps", "ours (95% CI)", "paper"],
        &[Align::Right, Align::Left, Align::Right],
    );
    for g in &t.gap_closed {
        let paper_share = match (
            paper("repeated", g.plan_steps),
            paper("pathdreamer", g.plan_steps),
            paper("gt", g.plan_steps),
        ) {
            (Some(r), Some(p), Some(t)) => format!("{:.0}%", 100.0 * (p[1] - r[1]) / (t[1] - r[1])),
            _ => String::new(),
        };
        gaps.row(&[
            g.plan_steps.to_string(),
            format!(
                "{:.0}% ({:.0}%–{:.0}%)",
                100.0 * g.value,
                100.0 * g.ci[0],
                100.0 * g.ci[1]
            ),
            paper_share,
        ]);
    }
    md.push_str(&gaps.finish());
    md.push_str("\n## Ground truth minus Repeated (SR points, paired 95% CI)\n\n");
    md.push_str(&differences(&t.gt_minus_repeated));
    md.push_str(
        "\n## Pathdreamer minus re-projection only (SR points, paired 95% CI)\n\n\
         What the learned generators add to the point cloud's geometry: the `guidance` source \
         feeds the agents the same re-projection of the real observations (and of its own \
         earlier guidance along the candidate) that Pathdreamer starts from, with no Structure \
         or View Generator (unseen pixels void, unseen views blank). Not in the paper.\n\n",
    );
    md.push_str(&differences(&t.pathdreamer_minus_guidance));
    md.push_str("\n## Wall time per cell\n\n");
    let mut walls = Table::new(
        &["Observations", "Plan steps", "seconds"],
        &[Align::Left, Align::Right, Align::Right],
    );
    for c in &t.cells {
        if let Some(w) = c.wall_seconds {
            walls.row(&[c.obs.clone(), c.plan_steps.to_string(), format!("{w:.0}")]);
        }
    }
    md.push_str(&walls.finish());
    md.push_str(&format!(
        "\nWall time of the whole reproduction: {:.0} s (a cell resumed from its journal counts only what was left).\n",
        t.wall_seconds
    ));
    md
}

/// A table of SR differences per horizon, each with its interval.
fn differences(ds: &[Difference]) -> String {
    let mut table = Table::new(&["Plan steps", "difference"], &[Align::Right, Align::Left]);
    for d in ds {
        table.row(&[
            d.plan_steps.to_string(),
            format!("{} ({}–{})", pct(d.value), pct(d.ci[0]), pct(d.ci[1])),
        ]);
    }
    table.finish()
}

/// SR against plan steps, one line per source with its intervals.
fn plot(split: Split, t: &Table3) -> image::RgbImage {
    let series: Vec<Series> = SourceKind::in_table_order()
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
    line_plot(
        &format!("SR on {split} vs plan steps"),
        "plan steps",
        "SR (%)",
        &series,
        &[1.0, 2.0, 3.0],
    )
}
