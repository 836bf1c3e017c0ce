//! The paper's Table 1 protocol: along each path, the ground truth of the first `context`
//! viewpoints fills the point cloud; then the model predicts the rest of the path one step
//! at a time, each prediction joining the cloud before the next. Per step, one confusion
//! matrix accumulates over all sequences; "1 step" is the first step's mIOU and "1–6 steps"
//! the mean of the per-step mIOUs of steps 1 to 6 (those that occur).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::miou::Confusion;
use crate::cloud::{Guidance, PointCloud};
use crate::sequences::{usable_sequences, EvalWorld, Sequence, MAX_REPORTED_STEP};
use crate::structure_gen::{Latent, StructureGenerator};
use crate::{WorldModel, WorldModelError};

/// Sequences evaluated together (one batch through the model per step).
const CHUNK: usize = 64;

/// The confusion matrices of one evaluation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Evaluation {
    /// Ground-truth context viewpoints.
    pub context: usize,
    /// Sequences long enough to predict at least one step.
    pub sequences: usize,
    /// One matrix per step (index 0 = step 1).
    pub per_step: Vec<Confusion>,
    /// Sequences reaching each step.
    pub per_step_sequences: Vec<usize>,
}

/// One step's numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRow {
    /// Step (1 = the first predicted viewpoint).
    pub step: usize,
    /// mIOU, void excluded (percent).
    pub miou: Option<f64>,
    /// mIOU, void included (percent).
    pub miou_void: Option<f64>,
    /// Sequences reaching the step.
    pub sequences: usize,
}

/// A row of the table (the JSON schema of `worldmodel eval --json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// The model's name.
    pub model: String,
    /// Ground-truth context viewpoints.
    pub context: usize,
    /// Always `miou` (the rows of the language layer name their own metrics).
    #[serde(default = "miou")]
    pub metric: String,
    /// "1 step" mIOU, void excluded.
    pub step1: Option<f64>,
    /// "1–6 steps" mIOU, void excluded.
    pub steps1to6: Option<f64>,
    /// "1 step" mIOU, void included.
    pub step1_void: Option<f64>,
    /// "1–6 steps" mIOU, void included.
    pub steps1to6_void: Option<f64>,
    /// Every step.
    pub per_step: Vec<StepRow>,
    /// Sequences evaluated.
    pub sequences: usize,
}

fn miou() -> String {
    "miou".to_string()
}

impl Evaluation {
    /// The table row of this evaluation.
    pub fn row(&self, model: &str) -> Row {
        let per_step: Vec<StepRow> = self
            .per_step
            .iter()
            .zip(&self.per_step_sequences)
            .enumerate()
            .map(|(i, (m, &n))| StepRow {
                step: i + 1,
                miou: m.miou(false),
                miou_void: m.miou(true),
                sequences: n,
            })
            .collect();
        let mean = |f: fn(&StepRow) -> Option<f64>| {
            let v: Vec<f64> = per_step
                .iter()
                .take(MAX_REPORTED_STEP)
                .filter_map(f)
                .collect();
            (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
        };
        Row {
            model: model.to_string(),
            context: self.context,
            metric: "miou".to_string(),
            step1: per_step.first().and_then(|s| s.miou),
            steps1to6: mean(|s| s.miou),
            step1_void: per_step.first().and_then(|s| s.miou_void),
            steps1to6_void: mean(|s| s.miou_void),
            per_step,
            sequences: self.sequences,
        }
    }
}

/// Rolls `model` out along every sequence from `context` ground-truth viewpoints and
/// accumulates the per-step confusion matrices; `progress` is told how many sequences are
/// done.
pub fn evaluate(
    model: &dyn WorldModel,
    world: &EvalWorld,
    sequences: &[Sequence],
    context: usize,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Evaluation, WorldModelError> {
    let size = world.gt.settings().size;
    let (usable, steps) = usable_sequences(sequences, context)?;
    let mut per_step = vec![Confusion::new(); steps];
    let mut per_step_sequences = vec![0usize; steps];
    for chunk in usable.chunks(CHUNK) {
        let mut clouds = chunk
            .iter()
            .map(|s| {
                let g = world.graph(&s.scan)?;
                let mut cloud = PointCloud::new(size);
                for &n in &s.nodes[..context] {
                    cloud.add_observed(g.position(n), world.pano(&s.scan, n)?);
                }
                Ok(cloud)
            })
            .collect::<Result<Vec<_>, WorldModelError>>()?;
        let longest = chunk.iter().map(|s| s.nodes.len()).max().unwrap_or(0);
        for j in context..longest {
            let active: Vec<usize> = (0..chunk.len())
                .filter(|&i| j < chunk[i].nodes.len())
                .collect();
            let targets = active
                .iter()
                .map(|&i| {
                    let s = chunk[i];
                    Ok((
                        world.graph(&s.scan)?.position(s.nodes[j]),
                        world.pano(&s.scan, s.nodes[j])?,
                    ))
                })
                .collect::<Result<Vec<_>, WorldModelError>>()?;
            let guidance: Vec<Guidance> = active
                .par_iter()
                .zip(&targets)
                .map(|(&i, (pos, _))| clouds[i].guidance(*pos))
                .collect();
            let preds = model.predict(&guidance)?;
            if preds.len() != guidance.len() {
                return Err(WorldModelError::Invalid(format!(
                    "the model returned {} panoramas for {} targets",
                    preds.len(),
                    guidance.len()
                )));
            }
            let step = j - context;
            for ((&i, (pos, gt)), pred) in active.iter().zip(&targets).zip(&preds) {
                per_step[step].add_all(&gt.class, &pred.argmax().class);
                per_step_sequences[step] += 1;
                clouds[i].add_predicted(*pos, pred);
            }
        }
        progress(chunk.len());
    }
    Ok(Evaluation {
        context,
        sequences: usable.len(),
        per_step,
        per_step_sequences,
    })
}

/// Best-of-k results: `(k, mIOU)` pairs and the prior mean's mIOU.
pub type BestOfK = (Vec<(usize, Option<f64>)>, Option<f64>);

/// Best-of-k mIOU of step-1 predictions: for each sequence, `max(ks)` prior samples are
/// drawn (sample `s` of sequence `i` from the stream `(seed + s, i)`); for each `k` the
/// sample with the highest per-panorama mIOU (void excluded, ties to the earlier sample)
/// among the first `k` goes into that `k`'s confusion matrix. Returns `(k, mIOU)` pairs,
/// and the prior mean's mIOU for reference.
pub fn best_of_k(
    model: &StructureGenerator,
    world: &EvalWorld,
    sequences: &[Sequence],
    context: usize,
    ks: &[usize],
    seed: u64,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<BestOfK, WorldModelError> {
    let size = world.gt.settings().size;
    let kmax = ks.iter().copied().max().unwrap_or(0);
    let (usable, _) = usable_sequences(sequences, context)?;
    let mut best = vec![Confusion::new(); ks.len()];
    let mut mean = Confusion::new();
    for chunk in usable.chunks(CHUNK) {
        let mut guidance = Vec::new();
        let mut truth = Vec::new();
        for s in chunk {
            let g = world.graph(&s.scan)?;
            let mut cloud = PointCloud::new(size);
            for &n in &s.nodes[..context] {
                cloud.add_observed(g.position(n), world.pano(&s.scan, n)?);
            }
            guidance.push(cloud.guidance(g.position(s.nodes[context])));
            truth.push(world.pano(&s.scan, s.nodes[context])?);
        }
        for (p, gt) in model.predict(&guidance)?.iter().zip(&truth) {
            mean.add_all(&gt.class, &p.argmax().class);
        }
        // samples[s][i]: sample s of sequence i of the chunk.
        let samples = (0..kmax)
            .map(|s| {
                model.predict_with(
                    &guidance,
                    Latent::Sample {
                        seed: seed.wrapping_add(s as u64),
                    },
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        for (i, gt) in truth.iter().enumerate() {
            let scored: Vec<(Confusion, f64)> = samples
                .iter()
                .map(|per| {
                    let mut c = Confusion::new();
                    c.add_all(&gt.class, &per[i].argmax().class);
                    let score = c.miou(false).unwrap_or(0.0);
                    (c, score)
                })
                .collect();
            for (slot, &k) in best.iter_mut().zip(ks) {
                let top = scored
                    .iter()
                    .take(k)
                    .fold(None, |acc: Option<&(Confusion, f64)>, x| match acc {
                        Some(a) if a.1 >= x.1 => Some(a),
                        _ => Some(x),
                    });
                if let Some((c, _)) = top {
                    slot.merge(c);
                }
            }
        }
        progress(chunk.len());
    }
    Ok((
        ks.iter()
            .zip(&best)
            .map(|(&k, c)| (k, c.miou(false)))
            .collect(),
        mean.miou(false),
    ))
}
