//! What the agents read of a predicted panorama, against what they read of the real one: the
//! structure features of every view ([`view_features`]: class coverage and mean depth) of a
//! world model's most likely panorama one to three steps ahead of one real viewpoint, against
//! the ground truth's there, along the gold paths of a split. mIOU scores pixels, the agents
//! read coverage per view: a prediction can gain mIOU and still move the features away from
//! the truth. Columns: the coverages' L1 per view (40 classes), the mean depth's absolute error
//! (views the truth shows something in), precision / recall / F1 of the classes in a view,
//! and a view's annotated share, predicted and true.
//! ```sh
//! cargo run --release -p harness --example structure_features -- --split val_seen guidance boxes models/structure_gen.safetensors
//! cargo run --release -p harness --example structure_features -- --void-offset 2 models/structure_gen.safetensors
//! ```

use std::path::Path;

use anyhow::{anyhow, Context, Result};
use clap::{Parser, ValueEnum};
use harness::world_eval::world_models::{Checkpoints, WorldModelKind};
use harness::world_eval::{load_stage, World, DEFAULT_CHECKPOINT, DEFAULT_VIEW_CHECKPOINT};
use r2r::observation::features::{view_features, CLASS_FEATURES, FEATURES_PER_VIEW};
use r2r::{DataDir, Split};
use worldmodel::language::eval::context_cloud;
use worldmodel::{Stage, WorldModel};

#[derive(Parser)]
struct Args {
    /// The split whose gold paths are rolled out along.
    #[arg(long, default_value = "val_seen")]
    split: Split,
    /// Steps predicted after the one real viewpoint.
    #[arg(long, default_value_t = 3)]
    steps: usize,
    /// The void offset of every Structure Generator given [default: its checkpoint's].
    #[arg(long)]
    void_offset: Option<f32>,
    /// The models: `guidance`, `nn`, `boxes`, or a Structure Generator checkpoint (its
    /// recurrent stage).
    #[arg(required = true)]
    models: Vec<String>,
}

/// Sums over every view of every prediction at one step.
#[derive(Default, Clone, Copy)]
struct Sums {
    views: f64,
    coverage_l1: f64,
    depth_error: f64,
    depth_views: f64,
    true_positive: f64,
    false_positive: f64,
    false_negative: f64,
    predicted_share: f64,
    true_share: f64,
}

impl Sums {
    fn add(&mut self, predicted: &[f32], truth: &[f32]) {
        for (p, t) in predicted
            .chunks_exact(FEATURES_PER_VIEW)
            .zip(truth.chunks_exact(FEATURES_PER_VIEW))
        {
            self.views += 1.0;
            for (&a, &b) in p.iter().zip(t).take(CLASS_FEATURES) {
                self.coverage_l1 += f64::from((a - b).abs());
                self.predicted_share += f64::from(a);
                self.true_share += f64::from(b);
                match (a > 0.0, b > 0.0) {
                    (true, true) => self.true_positive += 1.0,
                    (true, false) => self.false_positive += 1.0,
                    (false, true) => self.false_negative += 1.0,
                    (false, false) => {}
                }
            }
            if let (Some(&a), Some(&b)) = (p.get(CLASS_FEATURES), t.get(CLASS_FEATURES)) {
                if b > 0.0 {
                    self.depth_error += f64::from((a - b).abs());
                    self.depth_views += 1.0;
                }
            }
        }
    }

    fn row(&self, model: &str, step: usize) -> String {
        let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { 0.0 };
        let precision = ratio(self.true_positive, self.true_positive + self.false_positive);
        let recall = ratio(self.true_positive, self.true_positive + self.false_negative);
        format!(
            "| {model} | {step} | {:.4} | {:.4} | {precision:.3} | {recall:.3} | {:.3} | {:.3} / {:.3} |",
            ratio(self.coverage_l1, self.views),
            ratio(self.depth_error, self.depth_views),
            ratio(2.0 * precision * recall, precision + recall),
            ratio(self.predicted_share, self.views),
            ratio(self.true_share, self.views),
        )
    }
}

/// A baseline by its `worldmodel eval --model` name, else the recurrent stage of the
/// Structure Generator checkpoint at `spec` (with `void_offset` when given).
fn load(spec: &str, void_offset: Option<f32>) -> Result<Box<dyn WorldModel + Send>> {
    if let Ok(choice) = WorldModelKind::from_str(spec, true) {
        if !choice.needs_structure_gen() {
            return choice.load(&Checkpoints {
                structure: Path::new(DEFAULT_CHECKPOINT),
                views: Path::new(DEFAULT_VIEW_CHECKPOINT),
            });
        }
    }
    let sg = load_stage(Path::new(spec), Stage::Recurrent)
        .with_context(|| format!("model {spec}: not guidance, nn, boxes or a checkpoint"))?;
    Ok(match void_offset {
        Some(o) => Box::new(sg.with_void_offset(o)),
        None => Box::new(sg),
    })
}

fn main() -> Result<()> {
    let args = Args::parse();
    let models = args
        .models
        .iter()
        .map(|spec| Ok((spec, load(spec, args.void_offset)?)))
        .collect::<Result<Vec<_>>>()?;
    let data = DataDir::resolve(None)?;
    let world = World::load(&data)?;
    let (sequences, label) = world.sequences(Some(args.split), None)?;
    let gt = world.gt();
    let eval_world = world.eval_world();
    println!(
        "{label}, {} paths, one real viewpoint; the structure features of each view of the most likely predicted panorama against the truth's\n",
        sequences.len()
    );
    println!("| model | step | coverage L1 per view | depth error | presence P | presence R | presence F1 | annotated share, predicted / true |");
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    for (spec, model) in &models {
        let mut sums = vec![Sums::default(); args.steps];
        for s in &sequences {
            let graph = world
                .graphs()
                .get(&s.scan)
                .ok_or_else(|| anyhow!("no graph of scan {}", s.scan))?;
            let pano = |n| {
                gt.pano(&s.scan, n)
                    .ok_or_else(|| anyhow!("no ground truth for node {n} of {}", s.scan))
            };
            let mut cloud = context_cloud(&eval_world, s, 1)?;
            for (sum, &n) in sums.iter_mut().zip(s.nodes.iter().skip(1)) {
                let guidance = cloud.guidance(graph.position(n));
                let prediction = model
                    .predict(std::slice::from_ref(&guidance))?
                    .into_iter()
                    .next()
                    .ok_or_else(|| anyhow!("{spec} returned no prediction"))?;
                sum.add(
                    &view_features(&prediction.argmax(), gt.frusta()),
                    &view_features(pano(n)?, gt.frusta()),
                );
                cloud.add_predicted(graph.position(n), &prediction);
            }
        }
        for (k, sum) in sums.iter().enumerate() {
            println!("{}", sum.row(spec, k + 1));
        }
    }
    Ok(())
}
