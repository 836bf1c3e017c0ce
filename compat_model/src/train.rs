//! Contrastive training on R2R train with ground-truth (or blank) observations.
//!
//! Each batch holds `batch_size` instructions. For each, eight trajectories (and `walks`
//! more) are built from its gold path with the batch's seeded generator (`slots` lists
//! them), and the loss (`batch_loss`) orders them the way the planner compares partial
//! trajectories.
//!
//! Every random choice comes from a generator seeded by (seed, epoch, batch), and the
//! parameters from one seeded by the seed, so a run is reproduced by its seed.

use std::collections::{BTreeMap, HashMap};
use std::time::Instant;

use agents::nn::{CosineSchedule, Progress};
use agents::tokenizer::InstructionTokenizer;
use candle_core::{Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarMap};
use r2r::{Dataset, NavGraph, Node};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::distractors::DistractorSet;
use crate::ensemble::Ensemble;
use crate::eval::{evaluate, EvalData};
use crate::metrics::Summary;
use crate::model::{CompatModel, ModelConfig, PaddedSteps};
use crate::negatives::{overshoot, walk_unlike, wrong_ending};
use crate::steps::OBS_DIM;
use crate::{CompatError, TrajectoryInput};
use r2r::observation::features::Features;
use r2r::observation::features::FEATURES_PER_VIEW;
use r2r::observation::fixed::Observations;

/// Trajectories per instruction in a batch.
pub const SLOTS: usize = 8;

/// The training hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Passes over the train instructions.
    pub epochs: usize,
    /// Instructions per batch.
    pub batch_size: usize,
    /// Peak learning rate (AdamW; linear warm-up, then cosine decay to 5%).
    pub lr: f64,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// Warm-up steps.
    pub warmup: usize,
    /// Weight of the ranking loss.
    pub rank_weight: f64,
    /// Global gradient-norm clip.
    pub clip: f64,
    /// The seed of everything random.
    pub seed: u64,
    /// Use only the first this many train instructions (short development runs).
    pub limit: Option<usize>,
    /// The per-epoch evaluation uses every this-many-th path of the validation split.
    pub val_every: usize,
    /// Environment dropout: in each batch, each scan hides each of the 41 numbers of a view's
    /// structure features with this probability, in every view and step of every one of its
    /// trajectories (the rest scaled up to keep the mean), so that the model learns from
    /// houses that look unlike the train houses. 0 (the default) draws nothing.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub env_dropout: f32,
    /// Extra negatives per instruction: random walks from its start with as many viewpoints
    /// as its gold path, the distractors `compat eval` ranks gold among (slots
    /// [`SLOTS`] and up). 0 (the default) draws nothing.
    #[serde(default, skip_serializing_if = "is_no_count")]
    pub walks: usize,
}

fn is_zero(x: &f32) -> bool {
    *x == 0.0
}

fn is_no_count(x: &usize) -> bool {
    *x == 0
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            epochs: 24,
            batch_size: 64,
            lr: 2e-3,
            weight_decay: 1e-4,
            warmup: 100,
            rank_weight: 4.0,
            clip: 5.0,
            seed: 1,
            limit: None,
            val_every: 1,
            env_dropout: 0.0,
            walks: 0,
        }
    }
}

/// What training reads.
pub struct TrainData<'a> {
    /// R2R train.
    pub train: &'a Dataset,
    /// The validation split (val_seen), for the per-epoch evaluation and the choice of the
    /// best epoch.
    pub val: &'a Dataset,
    /// The val distractors (fixed seed).
    pub val_set: &'a DistractorSet,
    /// Graphs of every scan of both splits.
    pub graphs: &'a BTreeMap<String, NavGraph>,
    /// Observations (ground truth, or blank for a geometry-only model).
    pub obs: &'a Observations,
    /// The tokenizer.
    pub tokenizer: &'a InstructionTokenizer,
}

/// The end of an epoch.
#[derive(Debug, Clone, Serialize)]
pub struct EpochReport {
    /// 1-based.
    pub epoch: usize,
    /// Mean training loss.
    pub train_loss: f64,
    /// The validation evaluation.
    pub val: Summary,
    /// Whether it is the best so far by [`Summary::selection_score`].
    pub best: bool,
    /// Seconds since training started.
    pub elapsed_s: f64,
    /// Seconds of this epoch's training steps.
    pub train_s: f64,
    /// Seconds of this epoch's evaluation.
    pub eval_s: f64,
}

/// The end of an epoch as training reports it (`Progress::End`): its report and the
/// model's variables now, to save when the epoch is the best.
pub struct EpochEnd<'a> {
    /// The report.
    pub report: &'a EpochReport,
    /// The model's variables after the epoch.
    pub map: &'a VarMap,
}

/// What training reports: each epoch's begin (its batches), every batch's loss, and each
/// epoch's end.
pub type Event<'a, 'b> = Progress<'a, f64, EpochEnd<'b>>;

/// One training example: an instruction and its gold path.
struct Example {
    tokens: Vec<u32>,
    path: usize,
}

/// The gold nodes of every path of a split.
fn golds(
    dataset: &Dataset,
    graphs: &BTreeMap<String, NavGraph>,
) -> Result<Vec<Vec<Node>>, CompatError> {
    dataset
        .paths
        .iter()
        .map(|p| Ok(r2r::navgraph::resolve(graphs, &p.scan, &p.path)?.1))
        .collect()
}

/// The trajectories of one example and its ranking pairs (better, worse) as slots, from its
/// gold path of `n` viewpoints:
/// 0. the gold path (the positive);
/// 1. gold minus its last viewpoint;
/// 2. gold minus its last two viewpoints, or (half of the time) a shorter gold prefix of
///    1 ..= n − 2 viewpoints;
/// 3. an overshoot: gold plus one step beyond the goal;
/// 4. a wrong ending: a gold prefix that leaves the path, about as long as gold;
/// 5. a random walk from the start, n − 1 ..= n + 1 viewpoints;
/// 6. another gold path from the same start (of the train split), else another walk;
/// 7. a longer overshoot: slot 3 plus one more step;
/// 8. and on, `walks` of them: random walks from the start with as many viewpoints as gold.
fn slots(
    g: &NavGraph,
    gold: &[Node],
    same_start: &[&Vec<Node>],
    walks: usize,
    rng: &mut ChaCha8Rng,
) -> (Vec<Vec<Node>>, Vec<(usize, usize)>) {
    let n = gold.len();
    let prefix = |k: usize| gold[..k.clamp(1, n)].to_vec();
    let short_k = if n >= 3 && rng.random::<bool>() {
        rng.random_range(1..=n - 2)
    } else {
        n.saturating_sub(2).max(1)
    };
    let over = overshoot(g, gold, 1, rng);
    let over2 = overshoot(g, &over, 1, rng);
    let walk_len = |rng: &mut ChaCha8Rng| (n as i64 + rng.random_range(-1..=1)).max(2) as usize;
    // A walk from the start that is not gold, else gold without its last viewpoint.
    let walk_of = |len: usize, rng: &mut ChaCha8Rng| {
        walk_unlike(g, gold[0], len, gold, rng).unwrap_or_else(|| prefix(n - 1))
    };
    let fallback = |rng: &mut ChaCha8Rng| {
        let len = walk_len(rng);
        walk_of(len, rng)
    };
    let keep = rng.random_range(1..n.max(2));
    let wrong_len = walk_len(rng);
    let wrong =
        wrong_ending(g, gold, keep, wrong_len.max(keep + 1), rng).unwrap_or_else(|| fallback(rng));
    let walk = fallback(rng);
    let other = if same_start.is_empty() {
        fallback(rng)
    } else {
        same_start[rng.random_range(0..same_start.len())].clone()
    };
    let mut trajs = vec![
        gold.to_vec(),
        prefix(n - 1),
        prefix(short_k),
        over,
        wrong,
        walk,
        other,
        over2,
    ];
    // Drawn after the rest, so that `walks` = 0 gives the trajectories it always gave.
    trajs.extend((0..walks).map(|_| walk_of(n.max(2), rng)));
    let mut pairs = vec![(0, 1), (0, 3), (0, 4), (0, 7)];
    if trajs[7].len() > trajs[3].len() {
        pairs.push((3, 7));
    }
    if trajs[2].len() < trajs[1].len() {
        pairs.push((1, 2));
    }
    (trajs, pairs)
}

/// `softplus(x) = relu(x) + log(1 + exp(−|x|))`, stable for large |x|.
fn softplus(x: &Tensor) -> candle_core::Result<Tensor> {
    x.relu()? + ((x.abs()?.neg()?.exp()? + 1.0)?.log()?)
}

/// Trains a model; `on_event` sees every batch and epoch (and saves the best checkpoint).
/// Returns the model's variables after the last epoch and every epoch's report.
pub fn train(
    cfg: &TrainConfig,
    model_config: &ModelConfig,
    data: &TrainData<'_>,
    on_event: &mut dyn FnMut(Event<'_, '_>) -> Result<(), CompatError>,
) -> Result<(VarMap, Vec<EpochReport>), CompatError> {
    let start = Instant::now();
    let map = VarMap::new();
    let model = CompatModel::init(model_config, &map, cfg.seed)?;
    let gold = golds(data.train, data.graphs)?;
    let mut by_start: HashMap<(&str, Node), Vec<usize>> = HashMap::new();
    for (i, (p, g)) in data.train.paths.iter().zip(&gold).enumerate() {
        by_start.entry((p.scan.as_str(), g[0])).or_default().push(i);
    }
    let examples = examples(data, model_config.max_tokens, cfg.limit)?;
    let bs = cfg.batch_size.max(2);
    let batches = examples.len() / bs;
    if batches == 0 {
        return Err(CompatError::Input(format!(
            "{} train instructions do not fill one batch of {bs}",
            examples.len()
        )));
    }
    let params = ParamsAdamW {
        lr: cfg.lr,
        weight_decay: cfg.weight_decay,
        ..ParamsAdamW::default()
    };
    let vars = sorted_vars(&map)?;
    let mut opt = AdamW::new(vars.clone(), params)?;
    // Cosine decay to 5% of the peak over the whole run.
    let schedule = CosineSchedule {
        peak: cfg.lr,
        floor: 0.05 * cfg.lr,
        warmup: cfg.warmup,
        steps: batches * cfg.epochs,
    };
    let mut step = 0usize;
    let mut reports: Vec<EpochReport> = Vec::new();
    let mut best = f64::NEG_INFINITY;
    let mut order: Vec<usize> = (0..examples.len()).collect();
    let (val_set, val) = data.val_set.every_nth(data.val, cfg.val_every)?;
    for epoch in 1..=cfg.epochs {
        let batch_list = epoch_batches(&mut order, &examples, bs, cfg.seed, epoch);
        let mut loss_sum = 0.0;
        let epoch_start = Instant::now();
        on_event(Progress::Begin { steps: batches })?;
        for (b, members) in batch_list.iter().enumerate() {
            let mut rng = ChaCha8Rng::seed_from_u64(
                cfg.seed
                    .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                    .wrapping_add((epoch as u64) << 32)
                    .wrapping_add(b as u64),
            );
            let batch: Vec<&Example> = members.iter().map(|&i| &examples[i]).collect();
            let loss = batch_loss(&model, cfg, data, &gold, &by_start, &batch, &mut rng)?;
            opt.set_learning_rate(schedule.at(step));
            let mut grads = loss.backward()?;
            clip_gradients(&mut grads, &vars, cfg.clip)?;
            opt.step(&grads)?;
            step += 1;
            let l = f64::from(loss.to_scalar::<f32>()?);
            loss_sum += l;
            on_event(Progress::Step(&l))?;
        }
        let train_s = epoch_start.elapsed().as_secs_f64();
        let eval = evaluate(
            &Ensemble::new(vec![model.clone()])?,
            EvalData {
                tokenizer: data.tokenizer,
                dataset: &val,
                graphs: data.graphs,
                obs: data.obs,
                set: &val_set,
            },
            &|_| {},
        )?;
        let score = eval.summary.selection_score();
        let is_best = score > best;
        if is_best {
            best = score;
        }
        let report = EpochReport {
            epoch,
            train_loss: loss_sum / batches as f64,
            val: eval.summary,
            best: is_best,
            elapsed_s: start.elapsed().as_secs_f64(),
            train_s,
            eval_s: epoch_start.elapsed().as_secs_f64() - train_s,
        };
        on_event(Progress::End(&EpochEnd {
            report: &report,
            map: &map,
        }))?;
        reports.push(report);
    }
    Ok((map, reports))
}

/// One example per train instruction (the first `limit`), cut to `max_tokens` tokens.
fn examples(
    data: &TrainData<'_>,
    max_tokens: usize,
    limit: Option<usize>,
) -> Result<Vec<Example>, CompatError> {
    let mut examples = Vec::new();
    for (i, p) in data.train.paths.iter().enumerate() {
        for text in &p.instructions {
            let tokens = data
                .tokenizer
                .encode(text, max_tokens)
                .map_err(|e| CompatError::Input(e.to_string()))?;
            examples.push(Example { tokens, path: i });
        }
    }
    if let Some(limit) = limit {
        examples.truncate(limit);
    }
    Ok(examples)
}

/// The variables of `map` in name order, so that nothing depends on the hash map's.
fn sorted_vars(map: &VarMap) -> Result<Vec<candle_core::Var>, CompatError> {
    let data = map
        .data()
        .lock()
        .map_err(|_| CompatError::Input("the parameter store is poisoned".into()))?;
    let mut named: Vec<(&String, &candle_core::Var)> = data.iter().collect();
    named.sort_by(|a, b| a.0.cmp(b.0));
    Ok(named.into_iter().map(|(_, v)| v.clone()).collect())
}

/// The batches of an epoch (1-based): `order` shuffled further (it carries over from epoch
/// to epoch), cut into batches of similar instruction lengths within groups of 16 batches,
/// in a shuffled order, so that little of the text encoder's work is padding. Whatever
/// does not fill a batch is left out.
fn epoch_batches(
    order: &mut [usize],
    examples: &[Example],
    bs: usize,
    seed: u64,
    epoch: usize,
) -> Vec<Vec<usize>> {
    let mut shuffle =
        ChaCha8Rng::seed_from_u64(seed.wrapping_mul(1_000_003).wrapping_add(epoch as u64));
    order.shuffle(&mut shuffle);
    let batches = examples.len() / bs;
    let mut batch_list: Vec<Vec<usize>> = Vec::with_capacity(batches);
    for group in order[..batches * bs].chunks(16 * bs) {
        let mut g = group.to_vec();
        g.sort_by_key(|&i| (examples[i].tokens.len(), i));
        batch_list.extend(g.chunks(bs).map(<[usize]>::to_vec));
    }
    batch_list.shuffle(&mut shuffle);
    batch_list
}

/// Scales the gradients down so that their global norm is at most `clip`.
fn clip_gradients(
    grads: &mut candle_core::backprop::GradStore,
    vars: &[candle_core::Var],
    clip: f64,
) -> Result<(), CompatError> {
    let mut sq = 0.0f64;
    for v in vars {
        if let Some(g) = grads.get(v.as_tensor()) {
            sq += f64::from(g.sqr()?.sum_all()?.to_scalar::<f32>()?);
        }
    }
    let norm = sq.sqrt();
    if norm.is_finite() && norm > clip {
        let f = clip / norm;
        for v in vars {
            if let Some(g) = grads.remove(v.as_tensor()) {
                grads.insert(v.as_tensor(), (g * f)?);
            }
        }
    }
    Ok(())
}

/// Per trajectory (of scan `scans[i]`), the multipliers of its step numbers: one draw of
/// the [`FEATURES_PER_VIEW`] structure numbers per scan, in order of first appearance, applied
/// to the travel view and every sector; geometry and the other layers untouched.
fn env_masks(scans: &[&str], step_dim: usize, p: f32, rng: &mut ChaCha8Rng) -> Vec<Vec<f32>> {
    let keep = 1.0 - p;
    let mut by_scan: Vec<(&str, Vec<f32>)> = Vec::new();
    scans
        .iter()
        .map(|&scan| {
            if let Some((_, m)) = by_scan.iter().find(|(s, _)| *s == scan) {
                return m.clone();
            }
            let channel: Vec<f32> = (0..FEATURES_PER_VIEW)
                .map(|_| {
                    if rng.random::<f32>() < p {
                        0.0
                    } else {
                        1.0 / keep
                    }
                })
                .collect();
            let m: Vec<f32> = (0..step_dim)
                .map(|d| {
                    if d < OBS_DIM {
                        channel[d % FEATURES_PER_VIEW]
                    } else {
                        1.0
                    }
                })
                .collect();
            by_scan.push((scan, m.clone()));
            m
        })
        .collect()
}

/// The loss of one batch: InfoNCE of every instruction against all trajectories of the
/// batch (its gold is the target; other trajectories identical to its gold are masked out),
/// plus InfoNCE of every gold path against the batch's instructions (same-path instructions
/// masked), plus `rank_weight` · the mean logistic ranking loss `softplus(s_worse −
/// s_better)` of the pairs gold > minus-one > slot 2, gold > overshoot > longer overshoot
/// and gold > wrong ending, so that partial trajectories are ordered the way the planner
/// compares them. The one-step overshoot has its own slot because it is the comparison the
/// planner makes at the goal (stop, or one more step) and the one `progress_consistency`
/// measures (`docs/decisions/compat-overshoot-slot.md`).
fn batch_loss(
    model: &CompatModel,
    cfg: &TrainConfig,
    data: &TrainData<'_>,
    gold: &[Vec<Node>],
    by_start: &HashMap<(&str, Node), Vec<usize>>,
    batch: &[&Example],
    rng: &mut ChaCha8Rng,
) -> Result<Tensor, CompatError> {
    let b = batch.len();
    let per = SLOTS + cfg.walks;
    let mut trajs: Vec<(usize, Vec<Node>)> = Vec::with_capacity(b * per);
    let mut pairs: Vec<(usize, usize, usize)> = Vec::new();
    for (i, ex) in batch.iter().enumerate() {
        let p = &data.train.paths[ex.path];
        let g = data
            .graphs
            .get(&p.scan)
            .ok_or_else(|| CompatError::Input(format!("no graph for scan {}", p.scan)))?;
        let own = &gold[ex.path];
        let same: Vec<&Vec<Node>> = by_start
            .get(&(p.scan.as_str(), own[0]))
            .into_iter()
            .flatten()
            .map(|&j| &gold[j])
            .filter(|o| *o != own)
            .collect();
        let (ts, ps) = slots(g, own, &same, cfg.walks, rng);
        for (a, w) in ps {
            pairs.push((i, i * per + a, i * per + w));
        }
        trajs.extend(ts.into_iter().map(|t| (ex.path, t)));
    }
    let feats: Vec<Vec<Features>> = trajs
        .iter()
        .map(|(pi, t)| data.obs.along(&data.train.paths[*pi].scan, t))
        .collect();
    let mut inputs: Vec<(&NavGraph, TrajectoryInput<'_>)> = Vec::with_capacity(trajs.len());
    for ((pi, t), f) in trajs.iter().zip(&feats) {
        let scan = &data.train.paths[*pi].scan;
        let g = data
            .graphs
            .get(scan)
            .ok_or_else(|| CompatError::Input(format!("no graph for scan {scan}")))?;
        inputs.push((
            g,
            TrajectoryInput {
                nodes: t,
                features: f,
            },
        ));
    }
    let mut steps = PaddedSteps::build(&inputs, model.config().step_dim)?;
    if cfg.env_dropout > 0.0 {
        let scans: Vec<&str> = trajs
            .iter()
            .map(|(pi, _)| data.train.paths[*pi].scan.as_str())
            .collect();
        steps.scale_steps(&env_masks(
            &scans,
            model.config().step_dim,
            cfg.env_dropout,
            rng,
        ))?;
    }
    let tokens: Vec<&[u32]> = batch.iter().map(|e| e.tokens.as_slice()).collect();
    let text = model.encode_text(&tokens, Some(rng))?;
    let traj = model.encode_steps(&steps, Some(rng))?;
    let scale = model.log_scale().exp()?;
    let dev = Device::Cpu;
    let c = trajs.len();
    // Instruction → every trajectory; the instruction's gold is the target.
    let logits = text.matmul(&traj.t()?)?.broadcast_mul(&scale)?;
    let mut mask = vec![0.0f32; b * c];
    for (i, ex) in batch.iter().enumerate() {
        let scan = &data.train.paths[ex.path].scan;
        for (j, (pj, t)) in trajs.iter().enumerate() {
            if j != i * per && *t == gold[ex.path] && data.train.paths[*pj].scan == *scan {
                mask[i * c + j] = -1e4;
            }
        }
    }
    let masked = logits.broadcast_add(&Tensor::from_vec(mask, (b, c), &dev)?)?;
    let targets: Vec<u32> = (0..b).map(|i| (i * per) as u32).collect();
    let targets = Tensor::from_vec(targets, b, &dev)?;
    let ce_text = candle_nn::loss::cross_entropy(&masked, &targets)?;
    // Gold path → every instruction; the path's own instruction is the target.
    let gold_ix: Vec<u32> = (0..b).map(|i| (i * per) as u32).collect();
    let gold_emb = traj.index_select(&Tensor::from_vec(gold_ix, b, &dev)?, 0)?;
    let logits_t = gold_emb.matmul(&text.t()?)?.broadcast_mul(&scale)?;
    let mut mask_t = vec![0.0f32; b * b];
    for (i, ei) in batch.iter().enumerate() {
        for (j, ej) in batch.iter().enumerate() {
            if i != j && gold[ei.path] == gold[ej.path] {
                mask_t[i * b + j] = -1e4;
            }
        }
    }
    let masked_t = logits_t.broadcast_add(&Tensor::from_vec(mask_t, (b, b), &dev)?)?;
    let diag = Tensor::from_vec((0..b as u32).collect::<Vec<_>>(), b, &dev)?;
    let ce_traj = candle_nn::loss::cross_entropy(&masked_t, &diag)?;
    let mut loss = (ce_text + ce_traj)?;
    if !pairs.is_empty() && cfg.rank_weight > 0.0 {
        let flat = logits.flatten_all()?;
        let better: Vec<u32> = pairs.iter().map(|&(i, a, _)| (i * c + a) as u32).collect();
        let worse: Vec<u32> = pairs.iter().map(|&(i, _, w)| (i * c + w) as u32).collect();
        let n = pairs.len();
        let sb = flat.index_select(&Tensor::from_vec(better, n, &dev)?, 0)?;
        let sw = flat.index_select(&Tensor::from_vec(worse, n, &dev)?, 0)?;
        let rank = softplus(&(sw - sb)?)?.mean_all()?;
        loss = (loss + (rank * cfg.rank_weight)?)?;
    }
    Ok(loss)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::steps::STEP_DIM;

    #[test]
    fn extra_walks_leave_the_eight_slots_as_they_were() {
        let dir = tempfile::tempdir().unwrap();
        r2r::synthetic::write(dir.path(), 1).unwrap();
        let data = r2r::DataDir::open(dir.path()).unwrap();
        // The grid, where walks from a viewpoint branch.
        let g = r2r::connectivity::load_graph(&data, "synthA").unwrap();
        let second = g.neighbors(0)[0];
        let third = *g.neighbors(second).iter().find(|&&n| n != 0).unwrap();
        let gold: Vec<Node> = vec![0, second, third];
        let draw = |walks: usize| {
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            slots(&g, &gold, &[], walks, &mut rng)
        };
        let (base, base_pairs) = draw(0);
        let (more, more_pairs) = draw(5);
        assert_eq!(base.len(), SLOTS);
        assert_eq!(more.len(), SLOTS + 5);
        assert_eq!(&more[..SLOTS], base.as_slice());
        assert_eq!(
            more_pairs, base_pairs,
            "the walks are negatives of the softmax only"
        );
        for w in &more[SLOTS..] {
            assert_eq!(w.len(), gold.len(), "as long as gold: {w:?}");
            assert_ne!(w, &gold);
            assert_eq!(w[0], gold[0], "from gold's start: {w:?}");
            assert!(
                w.windows(2).all(|e| g.neighbors(e[0]).contains(&e[1])),
                "{w:?}"
            );
        }
    }

    #[test]
    fn environment_dropout_hides_the_same_channels_of_one_scan_everywhere() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let scans = ["a", "b", "a", "c", "b"];
        let masks = env_masks(&scans, STEP_DIM, 0.5, &mut rng);
        assert_eq!(masks.len(), scans.len());
        assert_eq!(masks[0], masks[2]);
        assert_eq!(masks[1], masks[4]);
        assert_ne!(masks[0], masks[1], "scans draw their own channels (seed 7)");
        for m in &masks {
            assert_eq!(m.len(), STEP_DIM);
            // The travel view and the four sectors hide the same channels.
            for d in FEATURES_PER_VIEW..OBS_DIM {
                assert_eq!(m[d], m[d % FEATURES_PER_VIEW]);
            }
            assert!(m[..FEATURES_PER_VIEW].iter().all(|&x| x == 0.0 || x == 2.0));
            assert!(m[..FEATURES_PER_VIEW].contains(&0.0));
            assert!(m[OBS_DIM..].iter().all(|&x| x == 1.0), "geometry is kept");
        }
    }
}
