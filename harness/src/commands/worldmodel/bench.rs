//! `vln-bench worldmodel bench`: how fast the world model runs on this machine.

use anyhow::{bail, Result};
use harness::markdown::Table;
use harness::world_eval::bench::measure;
use std::path::PathBuf;

use harness::world_eval::{load_stage, optional_view_stage, World, DEFAULT_VIEW_CHECKPOINT};
use worldmodel::{Pathdreamer, Stage};

use crate::commands::args::{positive, Globals, Json, SgCheckpoint};

/// Arguments of `vln-bench worldmodel bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    #[command(flatten)]
    checkpoint: SgCheckpoint,
    /// The View Generator checkpoint (timed when the file exists)
    #[arg(long, default_value = DEFAULT_VIEW_CHECKPOINT)]
    view_checkpoint: PathBuf,
    /// Seconds to spend on each measurement (at least one repetition each)
    #[arg(long, default_value_t = 2.0, value_parser = positive)]
    seconds: f64,
    #[command(flatten)]
    json: Json,
}

pub fn run(g: &Globals, args: BenchArgs) -> Result<()> {
    if !(args.seconds > 0.0 && args.seconds.is_finite()) {
        bail!("--seconds {} must be positive", args.seconds);
    }
    let sg = load_stage(&args.checkpoint.checkpoint, Stage::Recurrent)?;
    let views = optional_view_stage(&args.view_checkpoint, sg.size())?;
    let model = Pathdreamer {
        structure: sg,
        views,
    };
    let world = World::load(&g.data()?)?;
    let report = measure(&world, &model, args.seconds)?;
    if args.json.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!("threads: {}", report.threads);
    println!(
        "matmul peak (1024x1024 f32, best run): {:.1} GFLOP/s",
        report.matmul_peak_gflops
    );
    println!(
        "re-projection of a {}-view history ({} points on average) into one target: median {:.3} ms, p90 {:.3} ms",
        report.reprojection_history_views,
        report.reprojection_points, report.reprojection_ms_median, report.reprojection_ms_p90
    );
    println!(
        "clone the cloud + add one predicted panorama + re-project: median {:.3} ms",
        report.clone_and_add_predicted_ms_median
    );
    println!(
        "Structure Generator: {:.3} GFLOP per prediction (encoder, prior, decoder)",
        report.sg_gflop_per_prediction
    );
    if let Some(v) = report.vg_gflop_per_prediction {
        println!("View Generator: {v:.3} GFLOP per prediction (36 views: encoder, prior, decoder)");
    }
    let mut t = Table::labelled(&[
        "model",
        "batch",
        "predictions/s",
        "GFLOP/s",
        "of matmul peak",
    ]);
    for r in &report.throughput {
        let (gf, frac) = match r.gflops {
            Some(g) => (
                format!("{g:.1}"),
                format!("{:.0}%", 100.0 * g / report.matmul_peak_gflops),
            ),
            None => ("—".into(), "—".into()),
        };
        t.row(&[
            r.model.to_string(),
            r.batch.to_string(),
            format!("{:.1}", r.predictions_per_s),
            gf,
            frac,
        ]);
    }
    print!("{t}");
    for b in &report.batch_invariance {
        println!(
            "both stages at batch {}: {} of {} predictions bit-identical to batch 1 (largest difference {:.1e})",
            b.batch, b.identical, b.batch, b.max_abs_diff
        );
    }
    Ok(())
}
