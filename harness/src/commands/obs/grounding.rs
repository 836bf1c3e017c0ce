//! `vln-bench obs grounding`: which panorama layers carry the objects instructions mention.

use anyhow::Result;
use r2r::categories::Categories;
use r2r::connectivity::{load_graphs, read_scans};
use r2r::observation::grounding::{measure, Grounding};
use r2r::observation::lexicon::{ClassSet, Lexicon};
use r2r::observation::painting::Layers;
use r2r::observation::store::{default_cache_dir, GroundTruth, ObsSettings};
use r2r::{Dataset, Split};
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

pub fn run(g: &Globals, split: Split, json: bool) -> Result<()> {
    let mut timer = Timer::new(g.timing);
    if !split.has_gold() {
        anyhow::bail!("the test split has no gold paths to measure grounding on");
    }
    let data = g.data()?;
    let categories = Categories::load(&data)?;
    let lexicon = Lexicon::new(&categories);
    let dataset = Dataset::load(&data, split)?;
    let graphs = load_graphs(&data, &read_scans(&data)?)?;
    timer.phase("load");
    let default = ObsSettings::default();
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
