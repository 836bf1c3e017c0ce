//! `vln-bench dream`: diverse futures along a path — for each predicted step a PNG strip of
//! the guidance, the prior-mean prediction, several prior samples and the ground truth, like
//! the paper's room-reveal figures.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use harness::draw::{save_png, strip, upscale, Row};
use harness::report::pct_or_dash as pct;
use harness::world_eval::dream::{dream, path_nodes, DreamStep};
use harness::world_eval::{load_stage, miou_against, World};
use r2r::categories::Categories;
use r2r::NavGraph;
use worldmodel::Stage;

use super::args::{at_least_one, count_in, Globals, SgCheckpoint, MAX_SAMPLES};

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
    /// Ground-truth viewpoints given as context (at least 1)
    #[arg(long, default_value_t = 1, value_parser = at_least_one())]
    context: usize,
    /// Prior samples per step (1 to 64)
    #[arg(long, default_value_t = 4, value_parser = count_in(1, MAX_SAMPLES))]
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
    if args.path.len() <= args.context {
        bail!(
            "--path has {} viewpoints: it needs more than --context {} (at least one to predict)",
            args.path.len(),
            args.context
        );
    }
    if !(64..=4096).contains(&args.width) {
        bail!("--width {} must be in 64..=4096", args.width);
    }
    let sg = load_stage(&args.checkpoint.checkpoint, Stage::Recurrent)?;
    let world = World::load(&g.data()?)?;
    let categories = Categories::load(world.data())?;
    let (graph, nodes) = path_nodes(&world, &args.scan, &args.path)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let pixels = world.gt().settings().size.pixels() as f64;
    dream(
        &world,
        &sg,
        (graph, &nodes),
        (args.context, args.samples, args.seed),
        &mut |d| {
            let guided = 100.0 * d.guidance.guided() as f64 / pixels;
            let file = args.out.join(format!("step{}.png", d.step));
            save_png(&draw_step(&d, graph, &args, guided, &categories), &file)?;
            let sample_scores: Vec<String> = d
                .samples
                .iter()
                .map(|p| pct(miou_against(&d.truth, p)))
                .collect();
            println!(
                "step {}: wrote {} — guidance {guided:.0}% of pixels; mIOU prior mean {}, samples {}",
                d.step,
                file.display(),
                pct(miou_against(&d.truth, &d.mean)),
                sample_scores.join(" ")
            );
            Ok(())
        },
    )
}

/// The strip of a step: the guidance, the prior mean, the samples and the ground truth.
fn draw_step(
    d: &DreamStep,
    graph: &NavGraph,
    args: &DreamArgs,
    guided: f64,
    categories: &Categories,
) -> image::RgbImage {
    let mut panos = vec![(
        format!(
            "step {} ({}): guidance from {} ground-truth + {} predicted views, {guided:.0}% of pixels",
            d.step,
            graph.id(d.node),
            args.context,
            d.step - 1,
        ),
        upscale(&d.guidance.to_pano(), args.width),
    )];
    panos.push((
        format!("prior mean (mIOU {})", pct(miou_against(&d.truth, &d.mean))),
        upscale(&d.mean, args.width),
    ));
    for (s, p) in d.samples.iter().enumerate() {
        panos.push((
            format!("sample {} (mIOU {})", s + 1, pct(miou_against(&d.truth, p))),
            upscale(p, args.width),
        ));
    }
    panos.push(("ground truth".to_string(), upscale(&d.truth, args.width)));
    let rows: Vec<Row<'_>> = panos
        .iter()
        .map(|(caption, pano)| Row {
            caption: caption.clone(),
            pano,
        })
        .collect();
    strip(&rows, categories)
}
