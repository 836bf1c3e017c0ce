//! `vln-bench dream`: diverse futures along a path — for each predicted step a PNG strip of
//! the guidance, the prior-mean prediction, several prior samples and the ground truth, like
//! the paper's room-reveal figures.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use harness::draw::{strip, upscale, Row};
use harness::report::pct_or_dash as pct;
use harness::world_eval::{load_stage, miou_against, World};
use r2r::categories::Categories;
use r2r::observation::pano::SoftPano;
use worldmodel::structure_gen::Latent;
use worldmodel::{PointCloud, Stage, WorldModel};

use super::args::{Globals, SgCheckpoint};

/// Arguments of `vln-bench dream`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("checkpoint", |a| a.help("The Structure Generator checkpoint (recurrent-stage weights)")))]
pub struct DreamArgs {
    /// The building
    #[arg(long)]
    scan: String,
    /// The path: viewpoints separated by commas
    #[arg(long, value_delimiter = ',', required = true)]
    path: Vec<String>,
    /// Ground-truth viewpoints given as context
    #[arg(long, default_value_t = 1)]
    context: usize,
    /// Prior samples per step
    #[arg(long, default_value_t = 4)]
    samples: usize,
    /// Folder for the PNG strips (step1.png, step2.png, ...)
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    checkpoint: SgCheckpoint,
    /// Seed of the samples
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Width of each drawn panorama in pixels (nearest-neighbour upscaling)
    #[arg(long, default_value_t = 512)]
    width: usize,
}

pub fn run(g: &Globals, args: DreamArgs) -> Result<()> {
    if args.context == 0 || args.path.len() <= args.context {
        bail!(
            "--path has {} viewpoints: it needs more than --context {} (at least one to predict)",
            args.path.len(),
            args.context
        );
    }
    if args.samples == 0 || args.samples > 64 {
        bail!("--samples {} must be in 1..=64", args.samples);
    }
    if !(64..=4096).contains(&args.width) {
        bail!("--width {} must be in 64..=4096", args.width);
    }
    let sg = load_stage(&args.checkpoint.checkpoint, Stage::Recurrent)?;
    let world = World::load(&g.data()?)?;
    let categories = Categories::load(world.data())?;
    let graph = world
        .graphs()
        .get(&args.scan)
        .ok_or_else(|| r2r::Error::UnknownScan(args.scan.clone()))?;
    let nodes = args
        .path
        .iter()
        .map(|v| {
            graph.node(v).ok_or_else(|| r2r::Error::UnknownViewpoint {
                scan: args.scan.clone(),
                viewpoint: v.clone(),
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let truth = nodes
        .iter()
        .map(|&n| {
            world.gt().pano(&args.scan, n).cloned().ok_or_else(|| {
                anyhow::anyhow!("no ground truth for {} in {}", graph.id(n), args.scan)
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let size = world.gt().settings().size;
    let mut base = PointCloud::new(size);
    for (&n, p) in nodes.iter().zip(&truth).take(args.context) {
        base.add_observed(graph.position(n), p);
    }
    // The prior-mean rollout, and one rollout per sample (each sample's own predictions
    // join its own memory).
    let mut mean_cloud = base.clone();
    let mut sample_clouds = vec![base.clone(); args.samples];
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    for j in args.context..nodes.len() {
        let step = j - args.context + 1;
        let pos = graph.position(nodes[j]);
        let guidance = mean_cloud.guidance(pos);
        let mean: SoftPano = sg
            .predict(std::slice::from_ref(&guidance))?
            .pop()
            .ok_or_else(|| anyhow::anyhow!("no prediction"))?;
        mean_cloud.add_predicted(pos, &mean);
        let mut samples = Vec::new();
        for (s, cloud) in sample_clouds.iter_mut().enumerate() {
            let gs = cloud.guidance(pos);
            let seed = args.seed.wrapping_add((s as u64) << 20 | j as u64);
            let p = sg
                .predict_with(std::slice::from_ref(&gs), Latent::Sample { seed })?
                .pop()
                .ok_or_else(|| anyhow::anyhow!("no prediction"))?;
            cloud.add_predicted(pos, &p);
            samples.push(p.argmax());
        }
        let gt = &truth[j];
        let mean_hard = mean.argmax();
        let guide = guidance.to_pano();
        let mut panos = vec![(
            format!(
                "step {step} ({}): guidance from {} ground-truth + {} predicted views, {:.0}% of pixels",
                graph.id(nodes[j]),
                args.context,
                step - 1,
                100.0 * guidance.guided() as f64 / size.pixels() as f64
            ),
            upscale(&guide, args.width),
        )];
        panos.push((
            format!("prior mean (mIOU {})", pct(miou_against(gt, &mean_hard))),
            upscale(&mean_hard, args.width),
        ));
        for (s, p) in samples.iter().enumerate() {
            panos.push((
                format!("sample {} (mIOU {})", s + 1, pct(miou_against(gt, p))),
                upscale(p, args.width),
            ));
        }
        panos.push(("ground truth".to_string(), upscale(gt, args.width)));
        let rows: Vec<Row<'_>> = panos
            .iter()
            .map(|(caption, pano)| Row {
                caption: caption.clone(),
                pano,
            })
            .collect();
        let img = strip(&rows, &categories);
        let file = args.out.join(format!("step{step}.png"));
        img.save(&file)
            .with_context(|| format!("cannot write {}", file.display()))?;
        let sample_scores: Vec<String> = samples.iter().map(|p| pct(miou_against(gt, p))).collect();
        println!(
            "step {step}: wrote {} — guidance {:.0}% of pixels; mIOU prior mean {}, samples {}",
            file.display(),
            100.0 * guidance.guided() as f64 / size.pixels() as f64,
            pct(miou_against(gt, &mean_hard)),
            sample_scores.join(" ")
        );
    }
    Ok(())
}
