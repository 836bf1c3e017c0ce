//! By-hand speed check of scoring R4R: builds R4R from an R2R split (val_unseen unless a
//! split is named), writes it and a predictions file for every one of its instructions into a
//! temporary directory, then times what `vln-bench eval --split FILE` does with them: read
//! and check the episode file and load its graphs, read the predictions, check them against
//! the episodes, score, average. Half the predictions follow the gold path, half go straight
//! to the goal, so both long and short trajectories are scored.
//!
//! Not a test (timings are not asserted). Run in release, with `VLN_BENCH_DATA` pointing at the
//! data (default `../shared/data`):
//! ```text
//! cargo run --release -p r2r --example r4r_eval_bench [-- val_seen|val_unseen|train]
//! ```

use std::error::Error;
use std::path::PathBuf;
use std::time::Instant;

use rayon::prelude::*;

use r2r::episode_file::load_episode_file;
use r2r::metrics::{score, Summary};
use r2r::r4r::{self, MAX_JOIN_DISTANCE};
use r2r::submission::{read_predictions, resolve, write_predictions, Prediction, Step};
use r2r::{DataDir, Dataset, Split};

fn main() -> Result<(), Box<dyn Error>> {
    let split: Split = std::env::args()
        .nth(1)
        .as_deref()
        .unwrap_or("val_unseen")
        .parse()?;
    let root = match std::env::var_os(r2r::data_dir::DATA_ENV) {
        Some(d) if !d.is_empty() => PathBuf::from(d),
        _ => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"),
    };
    let data = DataDir::open(root)?;
    let tmp = tempfile::tempdir()?;

    let t = Instant::now();
    let r2r = Dataset::load(&data, split)?;
    let built = r4r::generate(&data, &r2r, MAX_JOIN_DISTANCE)?;
    println!(
        "R4R from R2R {split}, built in {:.3} s:",
        t.elapsed().as_secs_f64()
    );
    println!("{}", built.summary);
    let episodes = tmp.path().join(format!("R4R_{split}.json"));
    r4r::write(&episodes, &built.paths)?;

    // Predictions from the file as eval will read it.
    let (dataset, graphs) = load_episode_file(&data, &episodes)?;
    let predictions: Vec<Prediction> = dataset
        .episodes()
        .enumerate()
        .map(|(i, e)| {
            let g = graphs.get(&e.path.scan).ok_or("a scan without a graph")?;
            let gold = &e.path.path;
            let ids: Vec<String> = match (i % 2, gold.first(), gold.last()) {
                (1, Some(a), Some(b)) => {
                    let (a, b) = (g.node(a).ok_or("start")?, g.node(b).ok_or("goal")?);
                    g.shortest_path(a, b)
                        .iter()
                        .map(|&n| g.id(n).to_string())
                        .collect()
                }
                _ => gold.clone(),
            };
            Ok(Prediction {
                instr_id: e.instr_id(),
                trajectory: ids
                    .into_iter()
                    .map(|viewpoint| Step::new(viewpoint, 0.0, 0.0))
                    .collect(),
            })
        })
        .collect::<Result<_, &str>>()?;
    let predictions_file = tmp.path().join("predictions.json");
    write_predictions(&predictions_file, &predictions)?;
    drop((dataset, graphs, predictions));

    let start = Instant::now();
    let mut last = start;
    let mut phase = |name: &str| {
        let now = Instant::now();
        println!("  {name:<40} {:>7.1} ms", (now - last).as_secs_f64() * 1e3);
        last = now;
    };
    println!("timing:");
    let (loaded, predictions) = rayon::join(
        || load_episode_file(&data, &episodes),
        || read_predictions(&predictions_file),
    );
    let ((dataset, graphs), predictions) = (loaded?, predictions?);
    phase("read episode file, graphs, predictions");
    let resolved = resolve(&predictions_file, &predictions, &dataset, &graphs, false)?;
    phase("check trajectories");
    let scored = resolved
        .entries
        .par_iter()
        .map(|r| {
            let g = graphs
                .get(&r.episode.path.scan)
                .ok_or("a scan without a graph")?;
            Ok(score(g, &r.reference, &r.nodes))
        })
        .collect::<Result<Vec<_>, &str>>()?;
    let summary = Summary::of(&scored);
    phase("score and average");
    println!(
        "  {:<40} {:>7.1} ms for {} predictions",
        "total",
        start.elapsed().as_secs_f64() * 1e3,
        scored.len()
    );
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}
