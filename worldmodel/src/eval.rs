//! The paper's Table 1 protocol: along each path, the ground truth of the first `context`
//! viewpoints fills the point cloud; then the model predicts the rest of the path one step
//! at a time, each prediction joining the cloud before the next. Per step, one confusion
//! matrix accumulates over all sequences; "1 step" is the first step's mIOU and "1–6 steps"
//! the mean of the per-step mIOUs of steps 1 to 6 (those that occur).

use std::collections::BTreeMap;
use std::path::Path;

use r2r::observation::pano::SemanticPano;
use r2r::observation::store::GroundTruth;
use r2r::{NavGraph, Node};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cloud::{Guidance, PointCloud};
use crate::miou::Confusion;
use crate::structure_gen::{Latent, StructureGenerator};
use crate::walks::self_avoiding_walk;
use crate::{WorldModel, WorldModelError};

/// Sequences evaluated together (one batch through the model per step).
const CHUNK: usize = 64;
/// The last step of the "1–6 steps" mean.
pub const MAX_REPORTED_STEP: usize = 6;

/// A path to roll out along.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Sequence {
    /// The scan.
    pub scan: String,
    /// Viewpoints in order.
    pub nodes: Vec<Node>,
}

/// The scans' graphs and ground truth.
pub struct EvalWorld<'a> {
    /// Navigation graphs by scan.
    pub graphs: &'a BTreeMap<String, NavGraph>,
    /// Ground truth of every viewpoint.
    pub gt: &'a GroundTruth,
}

impl EvalWorld<'_> {
    pub(crate) fn graph(&self, scan: &str) -> Result<&NavGraph, WorldModelError> {
        self.graphs
            .get(scan)
            .ok_or_else(|| WorldModelError::Data(r2r::Error::UnknownScan(scan.to_string())))
    }

    pub(crate) fn pano(&self, scan: &str, node: Node) -> Result<&SemanticPano, WorldModelError> {
        self.gt.pano(scan, node).ok_or_else(|| {
            WorldModelError::Invalid(format!("no ground truth for node {node} of {scan}"))
        })
    }
}

/// An entry of an R2R-format file: only the scan and the path are read.
#[derive(Debug, Deserialize)]
struct PathEntry {
    scan: String,
    path: Vec<String>,
}

/// Reads the paths of any R2R-format JSON file (a list of objects with `scan` and `path`),
/// resolving viewpoint ids against the graphs.
pub fn read_paths(
    file: &Path,
    graphs: &BTreeMap<String, NavGraph>,
) -> Result<Vec<Sequence>, WorldModelError> {
    let bad = |msg: String| WorldModelError::Data(r2r::Error::format(file, msg));
    let bytes = std::fs::read(file).map_err(|e| WorldModelError::Data(r2r::Error::io(file, e)))?;
    let entries: Vec<PathEntry> = serde_json::from_slice(&bytes)
        .map_err(|e| bad(format!("not an R2R-format list of {{scan, path}}: {e}")))?;
    if entries.is_empty() {
        return Err(bad("holds no paths".into()));
    }
    entries
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let g = graphs
                .get(&e.scan)
                .ok_or_else(|| bad(format!("entry {i}: unknown scan {:?}", e.scan)))?;
            let nodes = e
                .path
                .iter()
                .map(|v| {
                    g.node(v).ok_or_else(|| {
                        bad(format!(
                            "entry {i}: unknown viewpoint {v:?} in scan {}",
                            e.scan
                        ))
                    })
                })
                .collect::<Result<Vec<_>, _>>()?;
            // A rollout predicts each viewpoint after the first from the ones before it,
            // moving along the graph's edges (or staying put); anything else is no sequence of
            // the task.
            if nodes.len() < 2 {
                return Err(bad(format!(
                    "entry {i}: a path of {} viewpoint(s) has nothing to predict (at least 2 are needed)",
                    nodes.len()
                )));
            }
            if let Some(w) = nodes.windows(2).find(|w| w[0] != w[1] && !g.is_adjacent(w[0], w[1])) {
                return Err(bad(format!(
                    "entry {i}: {} and {} are not neighbours in scan {} (a path moves along the navigation graph)",
                    g.id(w[0]),
                    g.id(w[1]),
                    e.scan
                )));
            }
            Ok(Sequence {
                scan: e.scan.clone(),
                nodes,
            })
        })
        .collect()
}

/// The sequences of an R2R split's gold paths.
pub fn split_sequences(
    dataset: &r2r::Dataset,
    graphs: &BTreeMap<String, NavGraph>,
) -> Result<Vec<Sequence>, WorldModelError> {
    dataset
        .paths
        .iter()
        .map(|p| {
            let (_, nodes) = r2r::navgraph::resolve(graphs, &p.scan, &p.path)?;
            Ok(Sequence {
                scan: p.scan.clone(),
                nodes,
            })
        })
        .collect()
}

/// `count` random walks of `min_len..=max_len` viewpoints over the given scans (round
/// robin), seeded per walk; in R2R format for `--paths`.
pub fn random_walk_paths(
    graphs: &[&NavGraph],
    count: usize,
    min_len: usize,
    max_len: usize,
    seed: u64,
) -> Vec<serde_json::Value> {
    (0..count)
        .filter_map(|i| {
            let g = graphs.get(i % graphs.len().max(1))?;
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(i as u64);
            let len = rand::Rng::random_range(&mut rng, min_len..=max_len.max(min_len));
            let walk = self_avoiding_walk(g, &mut rng, len)?;
            Some(serde_json::json!({
                "scan": g.scan(),
                "path_id": i,
                "path": walk.iter().map(|&n| g.id(n)).collect::<Vec<_>>(),
            }))
        })
        .collect()
}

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

/// The sequences longer than `context` (those with a step to predict) and the most steps
/// any of them has; a context of no viewpoint is an error.
pub(crate) fn usable_sequences(
    sequences: &[Sequence],
    context: usize,
) -> Result<(Vec<&Sequence>, usize), WorldModelError> {
    if context == 0 {
        return Err(WorldModelError::Invalid(
            "the context must hold at least one viewpoint".into(),
        ));
    }
    let usable: Vec<&Sequence> = sequences
        .iter()
        .filter(|s| s.nodes.len() > context)
        .collect();
    let steps = usable
        .iter()
        .map(|s| s.nodes.len() - context)
        .max()
        .unwrap_or(0);
    Ok((usable, steps))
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
