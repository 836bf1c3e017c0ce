//! `reproduce worldmodel`'s work: the paper's Table 1 on each split, a plot of mIOU against
//! step, the upper bounds of what the context determines, best-of-k diversity, and
//! rollouts along random walks over the 18 test scans (never trained on, no gold paths)
//! through the `--paths` machinery; and the same for the language layer — the counterpart
//! of the paper's Table 2 (which scores RGB by FID): caption-word F1 and view retrieval R@1,
//! the View Generator beside its baselines, the copy bounds and best-of-k.

use std::path::Path;
use std::time::Instant;

use anyhow::Result;
use r2r::Split;
use worldmodel::language::eval::MetricRow;
use worldmodel::sequences::{random_walk_paths, Sequence};
use worldmodel::structure::eval::Row;
use worldmodel::{Pathdreamer, Stage, WorldModel};

use super::language::{self, evaluate_language_rows};
use super::table1;
use super::world_models::{Checkpoints, WorldModelKind};
use super::{
    bounds, diversity, evaluate_rows, load_stage, load_view_stage, World, DEFAULT_VIEW_CHECKPOINT,
};
use crate::report::{pct_or_dash as pct, write_file};

/// What a reproduction writes.
#[derive(Debug, Clone, Copy)]
pub struct Reproduction<'a> {
    /// The splits whose gold paths are rolled out along.
    pub splits: &'a [Split],
    /// Only the first this many paths of each split.
    pub limit: Option<usize>,
    /// Random walks over the test scans to roll out along (0: none).
    pub test_walks: usize,
    /// Whether to measure best-of-k diversity.
    pub diversity: bool,
    /// The folder of the tables and plots.
    pub out_dir: &'a Path,
}

const CONTEXTS: [usize; 3] = [1, 2, 3];

/// The models of Table 1, loaded once.
type Models = Vec<(WorldModelKind, Box<dyn WorldModel + Send>)>;

/// The structure layer's tables; returns summary lines.
pub fn structure_tables(
    world: &World,
    checkpoint: &Path,
    args: &Reproduction<'_>,
) -> Result<Vec<String>> {
    let checkpoints = Checkpoints {
        structure: checkpoint,
        views: Path::new(DEFAULT_VIEW_CHECKPOINT),
    };
    let models = WorldModelKind::table1()
        .into_iter()
        .map(|m| Ok((m, m.load_structure(&checkpoints)?)))
        .collect::<Result<Models>>()?;
    let sha = r2r::manifest::sha256_file(checkpoint).unwrap_or_default();
    let provenance = format!(
        "Produced by `vln-bench reproduce worldmodel` with `{}` (sha256 {}…).",
        checkpoint.display(),
        sha.get(..16).unwrap_or("")
    );
    let mut summary = Vec::new();
    for &split in args.splits {
        let t = Instant::now();
        let rows = split_tables(
            world,
            &models,
            (split, args.limit),
            args.out_dir,
            &provenance,
        )?;
        let secs = t.elapsed().as_secs_f64();
        summary.push(format!("{split}: {rows} rows in {secs:.0} s"));
        eprintln!("reproduce worldmodel: {split} done in {secs:.0} s");
    }
    if args.test_walks > 0 {
        let t = Instant::now();
        let rows = test_walks(world, &models, args.test_walks, args.out_dir, &provenance)?;
        summary.push(format!(
            "test walks: {rows} rows in {:.0} s",
            t.elapsed().as_secs_f64()
        ));
    }
    if args.diversity {
        let t = Instant::now();
        let d = diversity_tables(world, checkpoint, args.out_dir, &provenance)?;
        let best: Vec<String> = d
            .best_of
            .iter()
            .map(|(k, v)| format!("best-of-{k} {}", pct(*v)))
            .collect();
        summary.push(format!(
            "diversity: {} in {:.0} s",
            best.join(", "),
            t.elapsed().as_secs_f64()
        ));
    }
    Ok(summary)
}

/// Every model at contexts 1–3 on `seqs`.
fn rows_of(
    world: &World,
    models: &Models,
    seqs: &[Sequence],
    contexts: &[usize],
) -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    for (m, model) in models {
        let name = m.structure_name().unwrap_or(m.name());
        rows.extend(evaluate_rows(world, &**model, name, seqs, contexts)?);
    }
    Ok(rows)
}

/// Table 1 and the bounds of one split; returns the number of Table 1 rows.
fn split_tables(
    world: &World,
    models: &Models,
    (split, limit): (Split, Option<usize>),
    out_dir: &Path,
    provenance: &str,
) -> Result<usize> {
    let (mut seqs, label) = world.sequences(Some(split), None)?;
    seqs.truncate(limit.unwrap_or(usize::MAX));
    let rows = rows_of(world, models, &seqs, &CONTEXTS)?;
    let title = format!(
        "World model on R2R {label}: mIOU of predicted semantic panoramas (the paper's Table 1)"
    );
    table1::write_tables(
        out_dir,
        &format!("worldmodel_{label}"),
        &title,
        &rows,
        Some(&label),
        provenance,
        seqs.len(),
    )?;
    let report = bounds::measure(world, &seqs, &CONTEXTS)?;
    let md = format!(
        "# World model on R2R {label}: how much of each target the context determines\n\n{} paths.\n\n{}\nProduced by `vln-bench reproduce worldmodel` (also `vln-bench worldmodel bounds --split {label} --context 1,2,3`); no model is involved.\n",
        seqs.len(),
        bounds::markdown(&report)
    );
    let stem = format!("worldmodel_bounds_{label}");
    write_file(&out_dir.join(format!("{stem}.md")), md.as_bytes())?;
    write_file(
        &out_dir.join(format!("{stem}.json")),
        (serde_json::to_string_pretty(&report)? + "\n").as_bytes(),
    )?;
    Ok(rows.len())
}

/// Rollouts along random walks over the test scans (through the `--paths` machinery);
/// returns the number of rows.
fn test_walks(
    world: &World,
    models: &Models,
    count: usize,
    out_dir: &Path,
    provenance: &str,
) -> Result<usize> {
    let graphs = world.split_graphs(Split::Test)?;
    let walks = random_walk_paths(&graphs, count, 5, 7, 0);
    let paths_file = out_dir.join("worldmodel_test_walks_paths.json");
    write_file(&paths_file, serde_json::to_string(&walks)?.as_bytes())?;
    let (seqs, _) = world.sequences(None, Some(&paths_file))?;
    let rows = rows_of(world, models, &seqs, &[1])?;
    let title = format!(
        "World model along {} random walks (5–7 viewpoints, seed 0) over the {} test scans, which training never saw; paths in `worldmodel_test_walks_paths.json`, evaluated through `worldmodel eval --paths`",
        seqs.len(),
        graphs.len()
    );
    table1::write_tables(
        out_dir,
        "worldmodel_test_walks",
        &title,
        &rows,
        None,
        provenance,
        seqs.len(),
    )?;
    Ok(rows.len())
}

/// Best-of-k diversity on val_unseen.
fn diversity_tables(
    world: &World,
    checkpoint: &Path,
    out_dir: &Path,
    provenance: &str,
) -> Result<diversity::Diversity> {
    let sg = load_stage(checkpoint, Stage::Recurrent)?;
    let (seqs, label) = world.sequences(Some(Split::ValUnseen), None)?;
    let d = diversity::measure(world, &sg, &seqs, &label, 1, &[1, 4, 8], 0)?;
    let md = format!(
        "# World model: diversity of prior samples\n\n{}\n{provenance}\n",
        diversity::markdown(&d)
    );
    write_file(&out_dir.join("worldmodel_diversity.md"), md.as_bytes())?;
    write_file(
        &out_dir.join("worldmodel_diversity.json"),
        (serde_json::to_string_pretty(&d)? + "\n").as_bytes(),
    )?;
    Ok(d)
}

fn language_rows_of(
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

/// Writes `worldmodel_language_<split>.{md,json}` for each split (first `limit` paths), the
/// test walks' table when their paths file is in `out_dir`, and the diversity table;
/// returns summary lines.
pub fn language_tables(
    world: &World,
    ck: &Checkpoints<'_>,
    args: &Reproduction<'_>,
) -> Result<Vec<String>> {
    let (splits, limit, out_dir) = (args.splits, args.limit, args.out_dir);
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
        let rows = language_rows_of(world, ck, &seqs, &[1, 2, 3])?;
        let title = format!("World model on R2R {label}: the language layer of predicted views");
        language::write_tables(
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
        let rows = language_rows_of(world, ck, &seqs, &[1])?;
        let title = format!(
            "World model along {} random walks over the test scans, which training never saw: the language layer of predicted views (paths in `worldmodel_test_walks_paths.json`, through `worldmodel eval --paths`)",
            seqs.len()
        );
        language::write_tables(
            out_dir,
            "worldmodel_language_test_walks",
            &title,
            &rows,
            seqs.len(),
            &provenance,
        )?;
        summary.push(format!("language test walks: {} rows", rows.len()));
    }
    if args.diversity {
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
