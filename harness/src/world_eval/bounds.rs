//! How much of each target the context determines: oracle upper bounds beside the guidance
//! for the structure (see [`worldmodel::structure::bounds`]) and copy oracles for the captions (see
//! [`worldmodel::language::bounds`]), for `worldmodel bounds` and `reproduce worldmodel`.

use anyhow::Result;
use indicatif::ProgressBar;
use serde::Serialize;
use worldmodel::language::bounds::copy_bounds;
use worldmodel::language::eval::MetricRow;
use worldmodel::sequences::Sequence;
use worldmodel::structure::eval::Row;

use super::language::{language_per_step_table, language_table};
use super::table1::{markdown_table, per_step_table, step_header};
use super::World;
use crate::markdown::{Align, Table};
use crate::progress::bar;
use crate::report::pct_or_dash;

/// The share of the targets' annotated pixels that belong to objects the context saw.
#[derive(Debug, Clone, Serialize)]
pub struct SeenShare {
    /// Ground-truth context viewpoints.
    pub context: usize,
    /// Per step (index 0 = step 1), a fraction in [0, 1].
    pub per_step: Vec<Option<f64>>,
}

/// The bounds of every context length.
#[derive(Debug, Clone, Serialize)]
pub struct BoundsReport {
    /// One row per bound and context.
    pub rows: Vec<Row>,
    /// One entry per context.
    pub seen_share: Vec<SeenShare>,
}

/// A progress bar over the sequences longer than `context`; none is an error.
fn context_bar(seqs: &[Sequence], context: usize, what: &str) -> Result<ProgressBar> {
    let n = seqs.iter().filter(|s| s.nodes.len() > context).count();
    if n == 0 {
        anyhow::bail!(
            "no path is longer than the context of {context} viewpoints: nothing to measure"
        );
    }
    Ok(bar(n, &format!("{what}, context {context}")))
}

/// Measures the bounds at each context length, with a progress bar.
pub fn measure(world: &World, seqs: &[Sequence], contexts: &[usize]) -> Result<BoundsReport> {
    let ew = world.eval_world();
    let mut rows = Vec::new();
    let mut seen_share = Vec::new();
    for &k in contexts {
        let pb = context_bar(seqs, k, "bounds")?;
        let b = worldmodel::structure::bounds::bounds(&ew, seqs, k, &|d| pb.inc(d as u64))?;
        pb.finish_and_clear();
        rows.extend(b.evaluations.iter().map(|(bound, e)| e.row(bound.name())));
        seen_share.push(SeenShare {
            context: k,
            per_step: b.seen_share,
        });
    }
    Ok(BoundsReport { rows, seen_share })
}

/// Measures the language layer's copy bounds at each context length, with a progress bar:
/// two rows (`caption_f1`, `view_r_at_1`) per bound and context.
pub fn measure_language(
    world: &World,
    seqs: &[Sequence],
    contexts: &[usize],
) -> Result<Vec<MetricRow>> {
    let ew = world.eval_world();
    let mut rows = Vec::new();
    for &k in contexts {
        let pb = context_bar(seqs, k, "caption copy bounds")?;
        let bounds = copy_bounds(&ew, seqs, k, &|d| pb.inc(d as u64))?;
        pb.finish_and_clear();
        for (bound, e) in &bounds {
            rows.extend(e.rows(bound.name()));
        }
    }
    Ok(rows)
}

/// The tables of the language layer's bounds, with what each row means.
pub fn language_markdown(rows: &[MetricRow]) -> String {
    format!(
        "{}\nPer step (sequences reaching the step in brackets):\n\n{}\nEvery target view is predicted as one real caption of the context, chosen by an oracle that reads the target's caption (the best caption-word F1): not models but ceilings for any predictor that copies a whole caption. A copied caption is retrieved first exactly when it is the target's own, so view R@1 here is the share of target views whose caption is word for word one of the candidates. The context stays real at every step.\n",
        language_table(rows),
        language_per_step_table(rows)
    )
}

/// The tables of a report, with what each row means.
pub fn markdown(report: &BoundsReport) -> String {
    let mut s = markdown_table(&report.rows, None);
    s.push_str("\nPer step (void excluded; sequences reaching the step in brackets):\n\n");
    s.push_str(&per_step_table(&report.rows));
    s.push_str(
        "\nShare of the targets' annotated pixels that belong to an object a context panorama saw:\n\n",
    );
    let steps = report
        .seen_share
        .iter()
        .map(|x| x.per_step.len())
        .max()
        .unwrap_or(0);
    let header = step_header(&["Context"], steps);
    let align = vec![Align::Right; header.len()];
    let mut t = Table::new(&header, &align);
    for x in &report.seen_share {
        let mut cells = vec![x.context.to_string()];
        cells.extend(x.per_step.iter().map(|v| pct_or_dash(v.map(|f| 100.0 * f))));
        t.row(&cells);
    }
    s.push_str(&t.finish());
    s.push_str(
        "\nThe cloud holds the context's ground truth only. \"Vanished\" objects are seen in the context but absent from the target's annotations. The oracle rows read the target's ground truth (its instance ids): they are not models but ceilings, saying which error of the guidance costs what. \"Seen objects only, exact shapes\" is the most a world model can reach from the context without placing objects it never saw.\n",
    );
    s
}
