//! The language half of `vln-bench reproduce worldmodel`: the counterpart of the paper's
//! Table 2 (which scores RGB by FID) — caption-word F1 and view retrieval R@1 of the
//! predicted language layer, the View Generator beside the repeated, guidance-only and
//! nearest-view baselines, at contexts 1–3 on each split and along the random walks over
//! the test scans; the copy bounds of what the context determines of the captions; and the
//! best-of-k caption F1 of the View Generator's samples.

use std::path::Path;

use anyhow::Result;
use harness::report::write_file;
use harness::world_eval::language::{
    evaluate_language_rows, language_per_step_table, language_table,
};
use harness::world_eval::world_models::{Checkpoints, WorldModelKind};
use harness::world_eval::{bounds, diversity};
use harness::world_eval::{load_stage, load_view_stage, World};
use r2r::Split;
use worldmodel::language::eval::MetricRow;
use worldmodel::sequences::Sequence;
use worldmodel::{Pathdreamer, Stage};

const NOTE: &str = "Caption-word F1: each view's predicted bag decoded to its round(Σp) most probable words, against the words of the real caption. View R@1: the real view's bag ranked among the distinct bags of every view of the same scan by cosine similarity to the prediction (a hit when strictly first). Both are means over every view whose real caption has a vocabulary word, and fractions (not percent). Context = real viewpoints (panoramas and captions) given; every later step is predicted from the point cloud of the context and the earlier predictions of both stages. Repeated: each view is the last real viewpoint's view in the same world direction; Guidance only: the language the point cloud re-projects into each view, blank where nothing lands; Nearest Neighbor: unguided views take the nearest guided view's bag; the View Generator runs over the shipped Structure Generator's prediction.";

fn rows_of(
    world: &World,
    ck: &Checkpoints<'_>,
    seqs: &[Sequence],
    contexts: &[usize],
) -> Result<Vec<MetricRow>> {
    let mut rows = Vec::new();
    for m in WorldModelKind::language_table() {
        rows.extend(evaluate_language_rows(world, m, ck, seqs, contexts)?);
    }
    Ok(rows)
}

fn write_tables(
    dir: &Path,
    stem: &str,
    title: &str,
    rows: &[MetricRow],
    paths: usize,
    provenance: &str,
) -> Result<()> {
    let md = format!(
        "# {title}\n\n{paths} paths. {NOTE}\n\n{}\nPer step (sequences reaching the step in brackets):\n\n{}\n{provenance}\n",
        language_table(rows),
        language_per_step_table(rows)
    );
    write_file(&dir.join(format!("{stem}.md")), md.as_bytes())?;
    let json = serde_json::to_string_pretty(&serde_json::json!({ "rows": rows }))? + "\n";
    write_file(&dir.join(format!("{stem}.json")), json.as_bytes())
}

/// Writes `worldmodel_language_<split>.{md,json}` for each split (first `limit` paths), the
/// test walks' table when their paths file is in `out_dir`, and the diversity table;
/// returns summary lines.
pub fn language_tables(
    world: &World,
    ck: &Checkpoints<'_>,
    (splits, limit): (&[Split], Option<usize>),
    out_dir: &Path,
    with_diversity: bool,
) -> Result<Vec<String>> {
    let sha = |p: &Path| {
        r2r::manifest::sha256_file(p)
            .unwrap_or_default()
            .chars()
            .take(16)
            .collect::<String>()
    };
    let provenance = format!(
        "Produced by `vln-bench reproduce worldmodel --layers language` with `{}` (sha256 {}…) and `{}` (sha256 {}…).",
        ck.structure.display(),
        sha(ck.structure),
        ck.views.display(),
        sha(ck.views)
    );
    let mut summary = Vec::new();
    for &split in splits {
        let t = std::time::Instant::now();
        let (mut seqs, label) = world.sequences(Some(split), None)?;
        seqs.truncate(limit.unwrap_or(usize::MAX));
        let rows = rows_of(world, ck, &seqs, &[1, 2, 3])?;
        let title = format!("World model on R2R {label}: the language layer of predicted views");
        write_tables(
            out_dir,
            &format!("worldmodel_language_{label}"),
            &title,
            &rows,
            seqs.len(),
            &provenance,
        )?;
        let bound_rows = bounds::measure_language(world, &seqs, &[1, 2, 3])?;
        let md = format!(
            "# World model on R2R {label}: how much of each target's captions the context determines\n\n{} paths.\n\n{}\nProduced by `vln-bench reproduce worldmodel --layers language` (also `vln-bench worldmodel bounds --layer language --split {label} --context 1,2,3`); no model is involved.\n",
            seqs.len(),
            bounds::language_markdown(&bound_rows)
        );
        let stem = format!("worldmodel_language_bounds_{label}");
        write_file(&out_dir.join(format!("{stem}.md")), md.as_bytes())?;
        let json = serde_json::to_string_pretty(&serde_json::json!({ "rows": bound_rows }))? + "\n";
        write_file(&out_dir.join(format!("{stem}.json")), json.as_bytes())?;
        summary.push(format!(
            "language {label}: {} rows and {} bound rows in {:.0} s",
            rows.len(),
            bound_rows.len(),
            t.elapsed().as_secs_f64()
        ));
    }
    let walks = out_dir.join("worldmodel_test_walks_paths.json");
    if walks.is_file() {
        let (seqs, _) = world.sequences(None, Some(&walks))?;
        let rows = rows_of(world, ck, &seqs, &[1])?;
        let title = format!(
            "World model along {} random walks over the test scans, which training never saw: the language layer of predicted views (paths in `worldmodel_test_walks_paths.json`, through `worldmodel eval --paths`)",
            seqs.len()
        );
        write_tables(
            out_dir,
            "worldmodel_language_test_walks",
            &title,
            &rows,
            seqs.len(),
            &provenance,
        )?;
        summary.push(format!("language test walks: {} rows", rows.len()));
    }
    if with_diversity {
        let structure = load_stage(ck.structure, Stage::Recurrent)?;
        let size = structure.size();
        let model = Pathdreamer {
            structure,
            views: Some(load_view_stage(ck.views, Stage::Recurrent, size)?),
        };
        let (seqs, label) = world.sequences(Some(Split::ValUnseen), None)?;
        let d = diversity::measure_language(world, &model, &seqs, &label, 1, &[1, 4, 8], 0)?;
        let md = format!(
            "# World model: diversity of the View Generator's samples\n\n{}\n{provenance}\n",
            diversity::markdown(&d)
        );
        write_file(
            &out_dir.join("worldmodel_language_diversity.md"),
            md.as_bytes(),
        )?;
        write_file(
            &out_dir.join("worldmodel_language_diversity.json"),
            (serde_json::to_string_pretty(&d)? + "\n").as_bytes(),
        )?;
        let best: Vec<String> = d
            .best_of
            .iter()
            .map(|(k, v)| {
                format!(
                    "best-of-{k} {}",
                    v.map_or("—".into(), |v| format!("{v:.3}"))
                )
            })
            .collect();
        summary.push(format!("language diversity: {}", best.join(", ")));
    }
    Ok(summary)
}
