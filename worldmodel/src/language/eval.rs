//! The language layer along paths, the protocol of the structure's Table 1: the first
//! `context` viewpoints of a path are real (panoramas and captions); each later one is
//! predicted from the point cloud and joins it (both stages) before the next. Per step,
//! caption-word F1 and view retrieval R@1 are averaged over every view of every sequence
//! reaching it ([`super::metrics`]); "1 step" is the first step's value and "1–6 steps" the
//! mean of the per-step values of steps 1 to 6.

use std::collections::HashMap;
use std::sync::Arc;

use r2r::geometry::NUM_VIEWS;
use r2r::observation::language::{ViewWords, WordId};
use r2r::Node;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::metrics::{decode, f1, ScanBags};
use super::{dense, view_bag, VIEW_BAGS};
use crate::cloud::{Guidance, PointCloud};
use crate::sequences::{usable_sequences, EvalWorld, Sequence, MAX_REPORTED_STEP};
use crate::{Prediction, WorldModel, WorldModelError};

/// Sequences evaluated together.
const CHUNK: usize = 64;

/// What predicts the language layer.
#[derive(Clone, Copy)]
pub enum LanguageModel<'a> {
    /// Each target view is the last real viewpoint's view at the same world direction.
    Repeated,
    /// A world model's second stage (its first stage's panoramas join the cloud).
    World(&'a dyn WorldModel),
}

/// The sums of one step.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StepSums {
    /// Sum of the views' caption-word F1.
    pub f1: f64,
    /// Views whose real bag was retrieved first.
    pub hits: u64,
    /// Views scored (real caption with a vocabulary word).
    pub views: u64,
    /// Sequences reaching the step.
    pub sequences: usize,
}

/// One evaluation of the language layer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LanguageEvaluation {
    /// Ground-truth context viewpoints.
    pub context: usize,
    /// Sequences long enough to predict at least one step.
    pub sequences: usize,
    /// Per step (index 0 = step 1).
    pub per_step: Vec<StepSums>,
}

/// One step of a metric row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricStep {
    /// Step (1 = the first predicted viewpoint).
    pub step: usize,
    /// The metric's value (a fraction).
    pub value: Option<f64>,
    /// Sequences reaching the step.
    pub sequences: usize,
}

/// A row of `worldmodel eval --layer language --json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricRow {
    /// The model's name.
    pub model: String,
    /// Ground-truth context viewpoints.
    pub context: usize,
    /// `caption_f1` or `view_r_at_1`.
    pub metric: String,
    /// "1 step".
    pub step1: Option<f64>,
    /// "1–6 steps".
    pub steps1to6: Option<f64>,
    /// Every step.
    pub per_step: Vec<MetricStep>,
    /// Sequences evaluated.
    pub sequences: usize,
}

impl LanguageEvaluation {
    /// The `caption_f1` and `view_r_at_1` rows of this evaluation.
    pub fn rows(&self, model: &str) -> [MetricRow; 2] {
        let row = |metric: &str, value: fn(&StepSums) -> f64| {
            let per_step: Vec<MetricStep> = self
                .per_step
                .iter()
                .enumerate()
                .map(|(i, s)| MetricStep {
                    step: i + 1,
                    value: (s.views > 0).then(|| value(s) / s.views as f64),
                    sequences: s.sequences,
                })
                .collect();
            let first6: Vec<f64> = per_step
                .iter()
                .take(MAX_REPORTED_STEP)
                .filter_map(|s| s.value)
                .collect();
            MetricRow {
                model: model.to_string(),
                context: self.context,
                metric: metric.to_string(),
                step1: per_step.first().and_then(|s| s.value),
                steps1to6: (!first6.is_empty())
                    .then(|| first6.iter().sum::<f64>() / first6.len() as f64),
                per_step,
                sequences: self.sequences,
            }
        };
        [
            row("caption_f1", |s| s.f1),
            row("view_r_at_1", |s| s.hits as f64),
        ]
    }
}

/// The distinct bags of every view of each scan of `sequences`.
pub fn scan_bags(
    world: &EvalWorld,
    sequences: &[&Sequence],
) -> Result<HashMap<String, ScanBags>, WorldModelError> {
    let mut scans: Vec<&str> = sequences.iter().map(|s| s.scan.as_str()).collect();
    scans.sort_unstable();
    scans.dedup();
    scans
        .par_iter()
        .map(|&scan| {
            let n = world
                .gt
                .num_viewpoints_of(scan)
                .ok_or_else(|| WorldModelError::Data(r2r::Error::UnknownScan(scan.to_string())))?;
            let words: Vec<ViewWords<'_>> = (0..n as Node)
                .filter_map(|v| world.gt.words(scan, v))
                .collect();
            let bags = ScanBags::new(
                words
                    .iter()
                    .flat_map(|w| (0..NUM_VIEWS).map(move |ix| w.view(ix))),
            );
            Ok((scan.to_string(), bags))
        })
        .collect()
}

/// The real caption words of a viewpoint.
pub(crate) fn words<'w>(
    world: &'w EvalWorld,
    scan: &str,
    node: Node,
) -> Result<ViewWords<'w>, WorldModelError> {
    world
        .gt
        .words(scan, node)
        .ok_or_else(|| WorldModelError::Invalid(format!("no captions for node {node} of {scan}")))
}

/// The views a prediction is scored on, those whose real caption has words: each view's
/// predicted bag beside its real words.
pub fn scored_views<'a>(
    pred: &'a [f32],
    truth: &'a ViewWords<'a>,
) -> impl Iterator<Item = (&'a [f32], &'a [WordId])> + 'a {
    (0..NUM_VIEWS)
        .map(move |ix| (view_bag(pred, ix), truth.view(ix)))
        .filter(|(_, real)| !real.is_empty())
}

/// Adds one predicted layer's scores against the real words to `sums`.
pub fn score_layer(pred: &[f32], truth: &ViewWords<'_>, bags: &ScanBags, sums: &mut StepSums) {
    for (bag, real) in scored_views(pred, truth) {
        sums.views += 1;
        sums.f1 += f1(&decode(bag), real);
        sums.hits += u64::from(bags.hit(bag, real));
    }
}

/// The cloud of a sequence's first `context` real viewpoints, captions included.
pub fn context_cloud(
    world: &EvalWorld,
    s: &Sequence,
    context: usize,
) -> Result<PointCloud, WorldModelError> {
    let g = world.graph(&s.scan)?;
    let mut cloud = PointCloud::new(world.gt.settings().size);
    for &n in &s.nodes[..context.min(s.nodes.len())] {
        let lang: Arc<[f32]> = Arc::from(dense(&words(world, &s.scan, n)?));
        cloud.add_observed_with(g.position(n), world.pano(&s.scan, n)?, Some(lang));
    }
    Ok(cloud)
}

/// Rolls `model` out along every sequence from `context` real viewpoints and scores its
/// language layer per step; `progress` is told how many sequences are done.
pub fn evaluate_language(
    model: LanguageModel<'_>,
    world: &EvalWorld,
    sequences: &[Sequence],
    context: usize,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<LanguageEvaluation, WorldModelError> {
    let (usable, steps) = usable_sequences(sequences, context)?;
    let bags = scan_bags(world, &usable)?;
    let mut per_step = vec![StepSums::default(); steps];
    for chunk in usable.chunks(CHUNK) {
        let mut clouds = match model {
            LanguageModel::World(_) => chunk
                .iter()
                .map(|s| context_cloud(world, s, context))
                .collect::<Result<Vec<_>, _>>()?,
            LanguageModel::Repeated => Vec::new(),
        };
        let longest = chunk.iter().map(|s| s.nodes.len()).max().unwrap_or(0);
        for j in context..longest {
            let active: Vec<usize> = (0..chunk.len())
                .filter(|&i| j < chunk[i].nodes.len())
                .collect();
            let preds: Vec<Vec<f32>> = match model {
                LanguageModel::Repeated => active
                    .iter()
                    .map(|&i| {
                        Ok(dense(&words(
                            world,
                            &chunk[i].scan,
                            chunk[i].nodes[context - 1],
                        )?))
                    })
                    .collect::<Result<_, WorldModelError>>()?,
                LanguageModel::World(m) => {
                    let guidance: Vec<Guidance> = active
                        .par_iter()
                        .map(|&i| {
                            let s = chunk[i];
                            Ok(clouds[i].guidance(world.graph(&s.scan)?.position(s.nodes[j])))
                        })
                        .collect::<Result<_, WorldModelError>>()?;
                    let predictions: Vec<Prediction> = m.imagine(&guidance)?;
                    let mut out = Vec::with_capacity(predictions.len());
                    for (&i, p) in active.iter().zip(predictions) {
                        let s = chunk[i];
                        let pos = world.graph(&s.scan)?.position(s.nodes[j]);
                        let lang = (p.language.len() == VIEW_BAGS)
                            .then(|| Arc::from(p.language.as_slice()));
                        clouds[i].add_predicted_with(pos, &p.structure, lang);
                        out.push(p.language);
                    }
                    out
                }
            };
            let step = j - context;
            for (&i, pred) in active.iter().zip(&preds) {
                let s = chunk[i];
                let truth = words(world, &s.scan, s.nodes[j])?;
                let scan_bags = bags.get(&s.scan).ok_or_else(|| {
                    WorldModelError::Data(r2r::Error::UnknownScan(s.scan.clone()))
                })?;
                score_layer(pred, &truth, scan_bags, &mut per_step[step]);
                per_step[step].sequences += 1;
            }
        }
        progress(chunk.len());
    }
    Ok(LanguageEvaluation {
        context,
        sequences: usable.len(),
        per_step,
    })
}

/// Best-of-k caption-word F1 of View Generator prior samples at step 1: for each sequence
/// `max(ks)` samples are drawn over the Structure Generator's prior-mean panorama (sample
/// `s` from the stream `(seed + s, i)`); for each `k` the sample with the best mean F1 over
/// the target's views among the first `k` counts (ties to the earlier sample). Returns
/// `(k, caption F1)` pairs and the prior mean's caption F1.
pub fn best_of_k_language(
    model: &crate::Pathdreamer,
    world: &EvalWorld,
    sequences: &[Sequence],
    context: usize,
    ks: &[usize],
    seed: u64,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<crate::structure::eval::BestOfK, WorldModelError> {
    let views = model.views.as_ref().ok_or_else(|| {
        WorldModelError::Invalid("best-of-k of the language layer needs a View Generator".into())
    })?;
    let kmax = ks.iter().copied().max().unwrap_or(0);
    let (usable, _) = usable_sequences(sequences, context)?;
    let mut best = vec![(0.0f64, 0u64); ks.len()];
    let mut mean = (0.0f64, 0u64);
    let chunk_f1 = |pred: &[f32], truth: &ViewWords<'_>| -> (f64, u64) {
        scored_views(pred, truth).fold((0.0, 0u64), |(f, n), (bag, real)| {
            (f + f1(&decode(bag), real), n + 1)
        })
    };
    for chunk in usable.chunks(CHUNK) {
        let mut guidance = Vec::with_capacity(chunk.len());
        let mut truth = Vec::with_capacity(chunk.len());
        for s in chunk {
            let cloud = context_cloud(world, s, context)?;
            guidance.push(cloud.guidance(world.graph(&s.scan)?.position(s.nodes[context])));
            truth.push(words(world, &s.scan, s.nodes[context])?);
        }
        let structure = model.structure.predict(&guidance)?;
        let at_mean =
            views.predict_with(&guidance, &structure, crate::structure_gen::Latent::Mean)?;
        for (p, t) in at_mean.iter().zip(&truth) {
            let (f, n) = chunk_f1(p, t);
            mean.0 += f;
            mean.1 += n;
        }
        let samples = (0..kmax)
            .map(|s| {
                views.predict_with(
                    &guidance,
                    &structure,
                    crate::structure_gen::Latent::Sample {
                        seed: seed.wrapping_add(s as u64),
                    },
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        for (i, t) in truth.iter().enumerate() {
            let scored: Vec<(f64, u64)> = samples.iter().map(|per| chunk_f1(&per[i], t)).collect();
            for (slot, &k) in best.iter_mut().zip(ks) {
                let top =
                    scored
                        .iter()
                        .take(k)
                        .fold(None, |acc: Option<(f64, u64)>, &x| match acc {
                            Some(a) if a.0 >= x.0 => Some(a),
                            _ => Some(x),
                        });
                if let Some((f, n)) = top {
                    slot.0 += f;
                    slot.1 += n;
                }
            }
        }
        progress(chunk.len());
    }
    let ratio = |(f, n): (f64, u64)| (n > 0).then(|| f / n as f64);
    Ok((
        ks.iter().zip(&best).map(|(&k, &b)| (k, ratio(b))).collect(),
        ratio(mean),
    ))
}
