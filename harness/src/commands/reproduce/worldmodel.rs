//! `vln-bench reproduce worldmodel`: the paper's Table 1 on val_seen and val_unseen, a plot
//! of mIOU against step, the upper bounds of what the context determines on each split,
//! best-of-k diversity, and rollouts along random walks over the 18 test scans (never
//! trained on, no gold paths) through the `--paths` machinery; and the same for the language
//! layer ([`super::worldmodel_language`]).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;
use harness::draw::plot::{color, line_plot, Series};
use harness::report::{pct_or_dash as pct, write_file};
use harness::world_eval::world_models::{Checkpoints, WorldModelKind};
use harness::world_eval::{
    bounds, checkpoint_path, diversity, evaluate_rows, load_stage, markdown_table, paper_for_row,
    per_step_table, row_cells, World, DEFAULT_VIEW_CHECKPOINT,
};
use image::RgbImage;
use r2r::Split;
use worldmodel::sequences::{random_walk_paths, Sequence};
use worldmodel::structure::eval::Row;
use worldmodel::{Stage, WorldModel};

use super::worldmodel_language::language_tables;
use crate::commands::args::{at_least_one, count_in, Globals, SgCheckpoint};

/// The layers `reproduce worldmodel` writes tables of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Layer {
    /// Table 1 (mIOU), bounds, diversity and test walks of the structure
    Structure,
    /// Caption-word F1 and view R@1 of the language layer, its test walks and diversity
    Language,
}

/// Arguments of `vln-bench reproduce worldmodel`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("checkpoint", |a| a.help("The Structure Generator checkpoint (both stages)")))]
pub struct WorldmodelArgs {
    #[command(flatten)]
    checkpoint: SgCheckpoint,
    /// The View Generator checkpoint (both stages) [default: view_gen.safetensors beside
    /// --checkpoint]
    #[arg(long)]
    view_checkpoint: Option<PathBuf>,
    /// The layers to write tables of [default: structure, and language when the View
    /// Generator checkpoint exists]
    #[arg(long, value_enum, value_delimiter = ',')]
    layers: Option<Vec<Layer>>,
    /// Folder for the tables and plots
    #[arg(long, default_value = "results")]
    out_dir: PathBuf,
    /// Splits to evaluate
    #[arg(long, value_delimiter = ',', default_value = "val_seen,val_unseen")]
    splits: Vec<Split>,
    /// Random walks over the test scans to roll out along (0: skip; at most 100000)
    #[arg(long, default_value_t = 500, value_parser = count_in(0, 100_000))]
    test_walks: usize,
    /// Skip the best-of-k diversity measurement
    #[arg(long)]
    skip_diversity: bool,
    /// Only the first N paths of each split (quick checks; the tables then go elsewhere
    /// than results/, with --out-dir)
    #[arg(long, value_name = "N", value_parser = at_least_one())]
    limit: Option<usize>,
}

const CONTEXTS: [usize; 3] = [1, 2, 3];

/// The models of Table 1, loaded once.
type Models = Vec<(WorldModelKind, Box<dyn WorldModel + Send>)>;

pub fn run(g: &Globals, args: WorldmodelArgs) -> Result<()> {
    let start = Instant::now();
    if let Some(n) = args.limit {
        // Tables of the first N paths are not Table 1: never over the committed ones,
        // however the folder is spelled.
        if harness::report::same_place(&args.out_dir, Path::new("results")) {
            anyhow::bail!(
                "--limit {n} gives tables of the first {n} paths only; write them elsewhere with --out-dir DIR, not over results/"
            );
        }
    }
    let checkpoint = checkpoint_path(&args.checkpoint.checkpoint)?;
    let views = args
        .view_checkpoint
        .clone()
        .unwrap_or_else(|| checkpoint.with_file_name("view_gen.safetensors"));
    let layers = match &args.layers {
        Some(l) => l.clone(),
        None if views.is_file() => vec![Layer::Structure, Layer::Language],
        None => {
            eprintln!(
                "reproduce worldmodel: no View Generator at {}: the language tables are skipped",
                views.display()
            );
            vec![Layer::Structure]
        }
    };
    let world = World::load(&g.data()?)?;
    let mut summary = Vec::new();
    if layers.contains(&Layer::Structure) {
        summary.extend(structure_tables(&world, &checkpoint, &args)?);
    }
    if layers.contains(&Layer::Language) {
        let ck = Checkpoints {
            structure: &checkpoint,
            views: &views,
        };
        summary.extend(language_tables(
            &world,
            &ck,
            (&args.splits, args.limit),
            &args.out_dir,
            !args.skip_diversity,
        )?);
    }
    for s in &summary {
        println!("{s}");
    }
    println!(
        "reproduce worldmodel: wrote {} in {:.0} s",
        args.out_dir.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The structure layer's tables; returns summary lines.
fn structure_tables(
    world: &World,
    checkpoint: &Path,
    args: &WorldmodelArgs,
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
    for &split in &args.splits {
        let t = Instant::now();
        let rows = split_tables(
            world,
            &models,
            (split, args.limit),
            &args.out_dir,
            &provenance,
        )?;
        let secs = t.elapsed().as_secs_f64();
        summary.push(format!("{split}: {rows} rows in {secs:.0} s"));
        eprintln!("reproduce worldmodel: {split} done in {secs:.0} s");
    }
    if args.test_walks > 0 {
        let t = Instant::now();
        let rows = test_walks(world, &models, args.test_walks, &args.out_dir, &provenance)?;
        summary.push(format!(
            "test walks: {rows} rows in {:.0} s",
            t.elapsed().as_secs_f64()
        ));
    }
    if !args.skip_diversity {
        let t = Instant::now();
        let d = diversity_tables(world, checkpoint, &args.out_dir, &provenance)?;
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
    write_tables(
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
    write_tables(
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

/// Writes `<stem>.md`, `.csv`, `.json` and `.png`.
fn write_tables(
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
    harness::draw::save_png(&plot(title_short(stem), rows), &png)?;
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
