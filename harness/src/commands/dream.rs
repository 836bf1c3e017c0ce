//! `vln-bench dream`: diverse futures along a path — for each predicted step a PNG strip of
//! the guidance, the prior-mean prediction, several prior samples and the ground truth, like
//! the paper's room-reveal figures; with a View Generator, under each prediction the caption
//! of each horizon view (the train scans' real caption nearest to the predicted bag), and
//! the real captions under the ground truth.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use harness::draw::save_png;
use harness::report::pct_or_dash as pct;
use harness::world_eval::dream::{draw_step, dream, path_nodes, Captions};
use harness::world_eval::{
    load_stage, miou_against, optional_view_stage, World, DEFAULT_VIEW_CHECKPOINT,
};
use r2r::categories::Categories;
use worldmodel::{Pathdreamer, Stage};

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
    /// The View Generator checkpoint; without the file the strips show the structure only
    #[arg(long, default_value = DEFAULT_VIEW_CHECKPOINT)]
    view_checkpoint: PathBuf,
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
    let views = optional_view_stage(&args.view_checkpoint, sg.size())?;
    let structure_only = views.is_none();
    let model = Pathdreamer {
        structure: sg,
        views,
    };
    let world = World::load(&g.data()?)?;
    let index = world.gt().train_language_index();
    let categories = Categories::load(world.data())?;
    let (graph, nodes) = path_nodes(&world, &args.scan, &args.path)?;
    // Said only once the input is known to be good: a bad input gets one line, the error.
    if structure_only {
        eprintln!(
            "dream: no View Generator at {}: the strips show the structure only",
            args.view_checkpoint.display()
        );
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let pixels = world.gt().settings().size.pixels() as f64;
    dream(
        &world,
        &model,
        (graph, &nodes),
        (args.context, args.samples, args.seed),
        &mut |d| {
            let guided = 100.0 * d.guidance.guided() as f64 / pixels;
            let file = args.out.join(format!("step{}.png", d.step));
            let captions = Captions {
                world: &world,
                index: &index,
                scan: graph.scan(),
            };
            let strip = draw_step(
                &d,
                graph,
                (args.context, args.width),
                guided,
                &categories,
                &captions,
            );
            save_png(&strip, &file)?;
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
