//! `vln-bench obs grounding`: how much of what instructions say each observation layer
//! shows (`r2r::observation::word_grounding`), and, with `--settings`, which annotation
//! layers of the structure carry the objects instructions mention.

use anyhow::Result;
use r2r::categories::Categories;
use r2r::connectivity::{load_graphs, read_scans};
use r2r::observation::annotations::Annotations;
use r2r::observation::grounding::measure;
use r2r::observation::lexicon::{ClassSet, Lexicon};
use r2r::observation::painting::Layers;
use r2r::observation::store::{default_cache_dir, GroundTruth, ObsSettings};
use r2r::observation::word_grounding::{self, holdings_of};
use r2r::{DataDir, Dataset, Split};

use crate::commands::Globals;
use harness::grounding::{layers_text, settings_text, LayersJson, SettingRow};
use harness::timing::Timer;

/// Seed of the random walks.
const SEED: u64 = 2021;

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
        print!("{}", layers_text(&split.to_string(), &rows)?);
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
        rows.push(SettingRow {
            layers: layers.to_string(),
            gap: m.gap(),
            grounding: m,
            default: layers == default.layers,
        });
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        print!("{}", settings_text(&split.to_string(), &rows));
    }
    Ok(())
}
