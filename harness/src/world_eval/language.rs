//! The world model's language layer seen from the harness: the rows of `worldmodel eval
//! --layer language` (caption-word F1 and view retrieval R@1 per step) and their tables, as
//! Markdown and as the files of `reproduce worldmodel --layers language`.

use std::path::Path;

use anyhow::Result;
use worldmodel::language::eval::{evaluate_language, LanguageModel, MetricRow};
use worldmodel::sequences::Sequence;

use super::table1::step_header;
use super::world_models::{Checkpoints, LanguagePredictor, WorldModelKind};
use super::World;
use crate::markdown::Table;
use crate::progress::bar;
use crate::report::write_file;

/// Evaluates one model's language layer at each context length, with a progress bar:
/// two rows (`caption_f1`, `view_r_at_1`) per context.
pub fn evaluate_language_rows(
    world: &World,
    kind: WorldModelKind,
    checkpoints: &Checkpoints<'_>,
    seqs: &[Sequence],
    contexts: &[usize],
) -> Result<Vec<MetricRow>> {
    let loaded = kind.load_language(checkpoints)?;
    let model = match &loaded {
        LanguagePredictor::Model(m) => LanguageModel::World(&**m),
        LanguagePredictor::RepeatedViews => LanguageModel::Repeated,
    };
    let name = kind.language_name().unwrap_or(kind.name());
    let ew = world.eval_world();
    let mut rows = Vec::new();
    for &k in contexts {
        let n = seqs.iter().filter(|s| s.nodes.len() > k).count();
        let pb = bar(n, &format!("{name} context {k}"));
        let e = evaluate_language(model, &ew, seqs, k, &|d| pb.inc(d as u64))?;
        pb.finish_and_clear();
        rows.extend(e.rows(name));
    }
    Ok(rows)
}

fn fraction(v: Option<f64>) -> String {
    v.map_or("—".to_string(), |v| format!("{v:.3}"))
}

/// The Markdown table of language rows: per model and context, caption F1 and view R@1
/// at 1 step and over 1–6 steps.
pub fn language_table(rows: &[MetricRow]) -> String {
    let mut t = Table::labelled(&[
        "Model",
        "Context",
        "Caption F1, 1 step",
        "Caption F1, 1–6 steps",
        "View R@1, 1 step",
        "View R@1, 1–6 steps",
        "Sequences",
    ]);
    let mut keys: Vec<(&str, usize)> = Vec::new();
    for r in rows {
        if !keys.contains(&(r.model.as_str(), r.context)) {
            keys.push((r.model.as_str(), r.context));
        }
    }
    for (model, context) in keys {
        let find = |metric: &str| {
            rows.iter()
                .find(|r| r.model == model && r.context == context && r.metric == metric)
        };
        let (f, v) = (find("caption_f1"), find("view_r_at_1"));
        t.row(&[
            model.to_string(),
            context.to_string(),
            fraction(f.and_then(|r| r.step1)),
            fraction(f.and_then(|r| r.steps1to6)),
            fraction(v.and_then(|r| r.step1)),
            fraction(v.and_then(|r| r.steps1to6)),
            f.or(v).map_or(0, |r| r.sequences).to_string(),
        ]);
    }
    t.finish()
}

/// Each language row's per-step values as a Markdown table.
pub fn language_per_step_table(rows: &[MetricRow]) -> String {
    let steps = rows.iter().map(|r| r.per_step.len()).max().unwrap_or(0);
    let mut t = Table::labelled(&step_header(&["Model", "Context", "Metric"], steps));
    for r in rows {
        let mut cells = vec![r.model.clone(), r.context.to_string(), r.metric.clone()];
        cells.extend((0..steps).map(|k| {
            r.per_step
                .get(k)
                .map(|p| format!("{} ({})", fraction(p.value), p.sequences))
                .unwrap_or_default()
        }));
        t.row(&cells);
    }
    t.finish()
}

/// What the language tables' Markdown says of their numbers.
pub const NOTE: &str = "Caption-word F1: each view's predicted bag decoded to its round(Σp) most probable words, against the words of the real caption. View R@1: the real view's bag ranked among the distinct bags of every view of the same scan by cosine similarity to the prediction (a hit when strictly first). Both are means over every view whose real caption has a vocabulary word, and fractions (not percent). Context = real viewpoints (panoramas and captions) given; every later step is predicted from the point cloud of the context and the earlier predictions of both stages. Repeated: each view is the last real viewpoint's view in the same world direction; Guidance only: the language the point cloud re-projects into each view, blank where nothing lands; Nearest Neighbor: unguided views take the nearest guided view's bag; the View Generator runs over the shipped Structure Generator's prediction.";

/// Writes `<stem>.md` and `.json` of language rows into `dir`.
pub fn write_tables(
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
