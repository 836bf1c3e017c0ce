//! `vln-bench obs grounding`: how much of what instructions say each observation layer
//! shows (`r2r::observation::word_grounding`), and, with `--settings`, which annotation
//! layers of the structure carry the objects instructions mention.

use anyhow::Result;
use r2r::categories::Categories;
use r2r::connectivity::{load_graphs, read_scans};
use r2r::observation::annotations::Annotations;
use r2r::observation::grounding::{measure, Grounding};
use r2r::observation::lexicon::{ClassSet, Lexicon};
use r2r::observation::painting::Layers;
use r2r::observation::store::{default_cache_dir, GroundTruth, ObsSettings};
use r2r::observation::word_grounding::{self, holdings_of, LayerGrounding};
use r2r::{DataDir, Dataset, Split};
use serde::Serialize;

use crate::commands::Globals;
use harness::markdown::Table;
use harness::timing::Timer;

/// Seed of the random walks.
const SEED: u64 = 2021;

#[derive(Serialize)]
struct Row {
    layers: String,
    #[serde(flatten)]
    grounding: Grounding,
    gap: f64,
    default: bool,
}

/// The JSON of the layer table.
#[derive(Serialize)]
struct LayersJson {
    layers: Vec<LayerGrounding>,
}

/// What both tables read: the categories, the lexicon and the split (which needs gold).
fn load(g: &Globals, split: Split) -> Result<(DataDir, Categories, Lexicon, Dataset)> {
    if !split.has_gold() {
        anyhow::bail!("the test split has no gold paths to measure grounding on");
    }
    let data = g.data()?;
    let categories = Categories::load(&data)?;
    let lexicon = Lexicon::new(&categories);
    let dataset = Dataset::load(&data, split)?;
    Ok((data, categories, lexicon, dataset))
}

/// The observation layers: structure (the annotation panorama), language, detections, all.
pub fn run(g: &Globals, split: Split, json: bool) -> Result<()> {
    let mut timer = Timer::new(g.timing);
    let (data, categories, lexicon, dataset) = load(g, split)?;
    let split = dataset.split;
    let annotations = Annotations::load(&data, &categories)?;
    timer.phase("load");
    let settings = ObsSettings::default();
    let structure = GroundTruth::from_annotations(&annotations, settings.annotations_only());
    let all = GroundTruth::from_annotations(&annotations, settings);
    timer.phase("build the observations");
    let hold = |scan: &str, node| holdings_of(&structure, &all, scan, node);
    let rows = word_grounding::measure(
        &dataset,
        annotations.graphs(),
        all.vocab(),
        &lexicon,
        &hold,
        SEED,
    );
    timer.phase("measure");
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&LayersJson { layers: rows })?
        );
    } else {
        println!("grounding on {split}: the share of an instruction's words that each layer holds along the gold path vs a random walk,");
        println!("and how often the neighbour whose observation holds the most of them is the gold next viewpoint");
        let mut t = Table::labelled(&[
            "layer",
            "gold",
            "random",
            "next-step pick",
            "chance",
            "pick - chance",
        ]);
        for r in &rows {
            t.row(&[
                serde_json::to_value(r.layer)?
                    .as_str()
                    .unwrap_or("?")
                    .to_string(),
                format!("{:.3}", r.gold),
                format!("{:.3}", r.random),
                format!("{:.3}", r.next_step_pick),
                format!("{:.3}", r.chance),
                format!("{:+.3}", r.next_step_pick - r.chance),
            ]);
        }
        print!("{t}");
    }
    Ok(())
}

/// The annotation layer settings of the structure (`--settings`).
pub fn run_settings(g: &Globals, split: Split, json: bool) -> Result<()> {
    let mut timer = Timer::new(g.timing);
    let (data, categories, lexicon, dataset) = load(g, split)?;
    let split = dataset.split;
    let graphs = load_graphs(&data, &read_scans(&data)?)?;
    timer.phase("load");
    // The settings compare the annotations alone, as they did when the default was chosen.
    let default = ObsSettings::default().annotations_only();
    let mut rows = Vec::new();
    for layers in Layers::CANDIDATES {
        let settings = ObsSettings { layers, ..default };
        let (gt, _) = GroundTruth::load_or_build(
            &data,
            &categories,
            settings,
            default_cache_dir().as_deref(),
        )?;
        let seen = |scan: &str, node| {
            gt.pano(scan, node)
                .map(|p| p.classes_present().into_iter().collect())
                .unwrap_or_default()
        };
        let m = measure(
            &dataset,
            &graphs,
            &lexicon,
            &seen as &(dyn Fn(&str, u32) -> ClassSet + Sync),
            SEED,
        );
        timer.phase(&format!("layers {layers}"));
        rows.push(Row {
            layers: layers.to_string(),
            gap: m.gap(),
            grounding: m,
            default: layers == default.layers,
        });
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        println!("grounding on {split}: fraction of the object classes an instruction mentions that appear");
        println!(
            "along the gold path vs along a random walk of the same length from the same start"
        );
        let mut t = Table::labelled(&["layers", "instructions", "gold", "random", "gap"]);
        for r in &rows {
            t.row(&[
                format!("{}{}", r.layers, if r.default { " (default)" } else { "" }),
                r.grounding.instructions.to_string(),
                format!("{:.3}", r.grounding.gold),
                format!("{:.3}", r.grounding.random),
                format!("{:.3}", r.gap),
            ]);
        }
        print!("{t}");
        if let Some(best) = rows.iter().max_by(|a, b| a.gap.total_cmp(&b.gap)) {
            println!(
                "largest gap: {}{}",
                best.layers,
                if best.default {
                    " (the default)"
                } else {
                    " (NOT the default)"
                }
            );
        }
    }
    Ok(())
}
