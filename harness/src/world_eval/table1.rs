//! Table 1 (the structure layer's mIOU, per model and context) as Markdown — beside the
//! paper's numbers when a split is given — as CSV, JSON and a plot of mIOU against step.

use std::path::Path;

use anyhow::Result;
use image::RgbImage;
use worldmodel::structure::eval::Row;

use super::world_models::WorldModelKind;
use crate::draw::plot::{color, line_plot, Series};
use crate::markdown::Table;
use crate::report::{pct_or_dash, write_file};

/// The paper's (1 step, 1–6 steps) for a row of Table 1: its model's name and context.
pub fn paper_for_row(row: &Row, split: &str) -> Option<(f64, f64)> {
    WorldModelKind::table1()
        .into_iter()
        .find(|m| m.structure_name() == Some(row.model.as_str()))
        .and_then(|m| m.paper(split))
        .and_then(|p| p.get(row.context.wrapping_sub(1)).copied())
}

/// The Markdown table of rows, with the paper's numbers beside when `split` is given.
pub fn markdown_table(rows: &[Row], split: Option<&str>) -> String {
    let mut header = vec![
        "Model",
        "Context",
        "1 step",
        "1–6 steps",
        "1 step (void incl.)",
        "1–6 steps (void incl.)",
    ];
    if split.is_some() {
        header.extend(["Paper 1 step", "Paper 1–6 steps"]);
    }
    header.push("Sequences");
    let mut t = Table::labelled(&header);
    for r in rows {
        let mut cells = row_cells(r, pct_or_dash);
        if let Some(split) = split {
            match paper_for_row(r, split) {
                Some((a, b)) => cells.extend([format!("{a:.1}"), format!("{b:.1}")]),
                None => cells.extend(["—".to_string(), "—".to_string()]),
            }
        }
        cells.push(r.sequences.to_string());
        t.row(&cells);
    }
    t.finish()
}

/// A row's model, context and its four mIOUs (1 step, 1–6 steps, each void excluded and
/// included) written by `number`: the first cells of Table 1 as Markdown and as CSV.
pub fn row_cells(r: &Row, number: impl Fn(Option<f64>) -> String) -> Vec<String> {
    vec![
        r.model.clone(),
        r.context.to_string(),
        number(r.step1),
        number(r.steps1to6),
        number(r.step1_void),
        number(r.steps1to6_void),
    ]
}

/// A header of `label` columns then `step 1` … `step n`.
pub fn step_header(label: &[&str], steps: usize) -> Vec<String> {
    label
        .iter()
        .map(|s| s.to_string())
        .chain((1..=steps).map(|k| format!("step {k}")))
        .collect()
}

/// The per-step mIOU (void excluded) of each row as a Markdown table.
pub fn per_step_table(rows: &[Row]) -> String {
    let steps = rows.iter().map(|r| r.per_step.len()).max().unwrap_or(0);
    let mut t = Table::labelled(&step_header(&["Model", "Context"], steps));
    for r in rows {
        let mut cells = vec![r.model.clone(), r.context.to_string()];
        cells.extend((0..steps).map(|k| {
            r.per_step
                .get(k)
                .map(|p| format!("{} ({})", pct_or_dash(p.miou), p.sequences))
                .unwrap_or_default()
        }));
        t.row(&cells);
    }
    t.finish()
}

/// Writes `<stem>.md`, `.csv`, `.json` and `.png`.
pub fn write_tables(
    dir: &Path,
    stem: &str,
    title: &str,
    rows: &[Row],
    split: Option<&str>,
    provenance: &str,
    paths: usize,
) -> Result<()> {
    let mut md = format!("# {title}\n\n{paths} paths. mIOU in percent over the classes present in the ground truth or the prediction; \"void excluded\" (the headline) leaves void out of the mean but keeps its pixels (an object predicted where nothing is annotated is a false positive), \"void incl.\" adds void's IoU to the mean. Context = ground-truth viewpoints given; every later step is predicted from the point cloud of the context and the earlier predictions.\n\n");
    md.push_str(&markdown_table(rows, split));
    if split.is_some() {
        md.push_str("\nThe paper's panoramas are dense Habitat renders, ours are painted from REVERIE's object boxes and the detector's boxes (most pixels still void), so the absolute numbers are not comparable; the ordering and the margins are. The paper has no guidance-only row and no filled-boxes row (each guided object's bounding box filled with its class at its mean depth: a rule, no learning, that undoes part of the shear a box suffers in re-projection).\n");
    }
    md.push_str("\nPer step (void excluded; sequences reaching the step in brackets):\n\n");
    md.push_str(&per_step_table(rows));
    md.push_str(&format!(
        "\n![mIOU against step]({stem}.png)\n\n{provenance}\n"
    ));
    write_file(&dir.join(format!("{stem}.md")), md.as_bytes())?;

    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "model",
        "context",
        "step1",
        "steps1to6",
        "step1_void",
        "steps1to6_void",
        "paper_step1",
        "paper_steps1to6",
        "sequences",
    ])?;
    let f = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x:.3}"));
    for r in rows {
        let paper = split.and_then(|s| paper_for_row(r, s));
        let mut record = row_cells(r, f);
        record.extend([
            f(paper.map(|p| p.0)),
            f(paper.map(|p| p.1)),
            r.sequences.to_string(),
        ]);
        w.write_record(&record)?;
    }
    let csv = w
        .into_inner()
        .map_err(|e| anyhow::anyhow!("cannot write the CSV: {e}"))?;
    write_file(&dir.join(format!("{stem}.csv")), &csv)?;
    let json = serde_json::to_string_pretty(&serde_json::json!({ "rows": rows }))? + "\n";
    write_file(&dir.join(format!("{stem}.json")), json.as_bytes())?;
    let png = dir.join(format!("{stem}.png"));
    crate::draw::save_png(&plot(title_short(stem), rows), &png)?;
    Ok(())
}

fn title_short(stem: &str) -> String {
    format!(
        "{}: mIOU (void excluded) against step",
        stem.trim_start_matches("worldmodel_")
    )
}

/// mIOU against step: one colour per model, solid for context 1, dashed for 2 and 3.
fn plot(title: String, rows: &[Row]) -> RgbImage {
    let steps = rows.iter().map(|r| r.per_step.len()).max().unwrap_or(1);
    let series: Vec<Series> = rows
        .iter()
        .map(|r| {
            let model = WorldModelKind::table1()
                .iter()
                .position(|m| m.structure_name() == Some(r.model.as_str()))
                .unwrap_or(0);
            let short = r
                .model
                .replace("Structure Generator", "SG")
                .replace("(teacher forcing)", "TF")
                .replace("(recurrent)", "rec.")
                .replace("Guidance only", "Guidance")
                .replace("Nearest Neighbor", "NN")
                .replace("Boxes filled", "Boxes");
            Series {
                name: format!("{short}, ctx {}", r.context),
                color: color(model),
                points: r
                    .per_step
                    .iter()
                    .filter_map(|p| p.miou.map(|m| (p.step as f64, m)))
                    .collect(),
                intervals: None,
                dashed: r.context > 1,
            }
        })
        .collect();
    let ticks: Vec<f64> = (1..=steps).map(|s| s as f64).collect();
    line_plot(&title, "step", "mIOU (%)", &series, &ticks)
}
