//! `vln-bench worldmodel bench`: how fast the world model runs on this machine.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Result};
use serde::Serialize;
use worldmodel::{
    Guidance, GuidanceOnly, NearestNeighbor, PointCloud, Stage, StructureGenerator, WorldModel,
};

use super::{checkpoint_path, World, DEFAULT_CHECKPOINT};
use crate::commands::Globals;

/// Arguments of `vln-bench worldmodel bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// The Structure Generator checkpoint
    #[arg(long, default_value = DEFAULT_CHECKPOINT)]
    checkpoint: PathBuf,
    /// Seconds to spend on each measurement (at least one repetition each)
    #[arg(long, default_value_t = 2.0)]
    seconds: f64,
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Serialize)]
struct Throughput {
    model: &'static str,
    batch: usize,
    predictions_per_s: f64,
    gflops: Option<f64>,
}

#[derive(Debug, Serialize)]
struct Report {
    threads: usize,
    matmul_peak_gflops: f64,
    sg_gflop_per_prediction: f64,
    reprojection_history_views: usize,
    reprojection_points: usize,
    reprojection_ms_median: f64,
    reprojection_ms_p90: f64,
    clone_and_add_predicted_ms_median: f64,
    throughput: Vec<Throughput>,
}

/// Repeats `f` for about `seconds` (at least `min` times) and returns the per-call times.
fn repeat(seconds: f64, min: usize, mut f: impl FnMut() -> Result<()>) -> Result<Vec<f64>> {
    let start = Instant::now();
    let mut times = Vec::new();
    while times.len() < min || start.elapsed().as_secs_f64() < seconds {
        let t = Instant::now();
        f()?;
        times.push(t.elapsed().as_secs_f64());
        if times.len() > 100_000 {
            break;
        }
    }
    Ok(times)
}

fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s.get(((s.len() as f64 - 1.0) * q).round() as usize)
        .copied()
        .unwrap_or(0.0)
}

pub fn run(g: &Globals, args: BenchArgs) -> Result<()> {
    if !(args.seconds > 0.0 && args.seconds.is_finite()) {
        bail!("--seconds {} must be positive", args.seconds);
    }
    let sg = StructureGenerator::load_stage(&checkpoint_path(&args.checkpoint)?, Stage::Recurrent)?;
    let world = World::load(g)?;
    let (seqs, _) = world.sequences(Some("val_unseen"), None)?;

    // Matmul peak, same process, same threads.
    let reps = (args.seconds * 20.0).ceil() as usize;
    let peak = worldmodel::net::matmul_peak_gflops(1024, reps)?;

    // Re-projection of a 5-view history into the 6th viewpoint of real paths (shorter
    // histories only where no path is long enough, e.g. in the synthetic test world).
    let size = world.gt().settings().size;
    let longest = seqs.iter().map(|s| s.nodes.len()).max().unwrap_or(0);
    let history = longest.saturating_sub(1).min(5);
    if history == 0 {
        bail!("no val_unseen path of two viewpoints to time the re-projection on");
    }
    let mut clouds = Vec::new();
    for s in seqs.iter().filter(|s| s.nodes.len() > history).take(50) {
        let graph = world
            .graphs()
            .get(&s.scan)
            .ok_or_else(|| anyhow::anyhow!("no graph for {}", s.scan))?;
        let mut cloud = PointCloud::new(size);
        for &node in &s.nodes[..history] {
            let pano = world
                .gt()
                .pano(&s.scan, node)
                .ok_or_else(|| anyhow::anyhow!("no ground truth for {}", graph.id(node)))?;
            cloud.add_observed(graph.position(node), pano);
        }
        clouds.push((cloud, graph.position(s.nodes[history])));
    }
    let points = clouds.iter().map(|c| c.0.len()).sum::<usize>() / clouds.len();
    let mut i = 0;
    let rp = repeat(args.seconds, clouds.len(), || {
        let (c, p) = &clouds[i % clouds.len()];
        i += 1;
        std::hint::black_box(c.guidance(*p));
        Ok(())
    })?;

    // Guidance batches of real targets.
    let guidance: Vec<Guidance> = clouds
        .iter()
        .cycle()
        .take(16)
        .map(|(c, p)| c.guidance(*p))
        .collect();
    let pred = sg.predict(&guidance[..1])?;
    let mut j = 0;
    let ca = repeat(args.seconds, 10, || {
        let (c, p) = &clouds[j % clouds.len()];
        j += 1;
        let mut c2 = c.clone();
        c2.add_predicted(*p, &pred[0]);
        std::hint::black_box(c2.guidance(*p));
        Ok(())
    })?;
    let flops = sg.net().flops_per_prediction();
    let mut throughput = Vec::new();
    let models: [(&'static str, &dyn WorldModel, bool); 3] = [
        ("Structure Generator", &sg, true),
        ("Nearest Neighbor", &NearestNeighbor, false),
        ("Guidance only", &GuidanceOnly, false),
    ];
    for (name, model, is_sg) in models {
        for batch in [1usize, 16] {
            let t = repeat(args.seconds, 2, || {
                model.predict(&guidance[..batch])?;
                Ok(())
            })?;
            let per_s = batch as f64 / quantile(&t, 0.5);
            throughput.push(Throughput {
                model: name,
                batch,
                predictions_per_s: per_s,
                gflops: is_sg.then(|| per_s * flops / 1e9),
            });
        }
    }
    let report = Report {
        threads: rayon::current_num_threads(),
        matmul_peak_gflops: peak,
        sg_gflop_per_prediction: flops / 1e9,
        reprojection_history_views: history,
        reprojection_points: points,
        reprojection_ms_median: 1e3 * quantile(&rp, 0.5),
        reprojection_ms_p90: 1e3 * quantile(&rp, 0.9),
        clone_and_add_predicted_ms_median: 1e3 * quantile(&ca, 0.5),
        throughput,
    };
    if args.json {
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
    println!("| model | batch | predictions/s | GFLOP/s | of matmul peak |");
    println!("|---|---:|---:|---:|---:|");
    for t in &report.throughput {
        let (gf, frac) = match t.gflops {
            Some(g) => (
                format!("{g:.1}"),
                format!("{:.0}%", 100.0 * g / report.matmul_peak_gflops),
            ),
            None => ("—".into(), "—".into()),
        };
        println!(
            "| {} | {} | {:.1} | {gf} | {frac} |",
            t.model, t.batch, t.predictions_per_s
        );
    }
    Ok(())
}
