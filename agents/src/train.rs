//! Imitation learning of the follower on R2R train with ground-truth (or any fixed)
//! observations.
//!
//! - Teacher forcing: the agent walks the gold path, told the next viewpoint at each one
//!   (STOP at the goal).
//! - Student forcing: the agent walks by its own sampled (or most likely) actions, told at
//!   each viewpoint the first move of a shortest path to the goal (STOP there), for at most
//!   `max_steps` moves.
//!
//! The loss is the mean cross-entropy per decision. Adam (with decoupled weight decay and
//! gradient-norm clipping) is here so that its state can be saved and a run resumed exactly.
//! Everything random is seeded per epoch and batch: a seed reproduces a run on any threads.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use r2r::metrics::{score, EpisodeMetrics, Summary};
use r2r::{NavGraph, Node};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{AgentError, Result};
use crate::follower::inputs::check_features;
use crate::follower::net::{Dropout, Net, Params, StepInputs};
use crate::follower::{advance, push_row, EpisodeStart, Follower, HasWalk, Walk};
use crate::nn::Progress;
use r2r::observation::features::Features;

/// The features of a viewpoint of a graph (the training and validation observations).
pub type FeatureFn<'a> = dyn Fn(&NavGraph, Node) -> Features + Sync + 'a;

/// An episode with its gold path, for training and validation.
#[derive(Debug, Clone)]
pub struct LabeledEpisode<'a> {
    /// `"<path_id>_<k>"`.
    pub instr_id: String,
    /// The scan's graph.
    pub graph: &'a NavGraph,
    /// Token ids of the instruction.
    pub tokens: Vec<u32>,
    /// The heading at the start.
    pub heading: f64,
    /// The gold path, start first.
    pub gold: Vec<Node>,
}

impl LabeledEpisode<'_> {
    /// The episode's start, for decoding.
    pub fn start(&self) -> EpisodeStart<'_> {
        EpisodeStart {
            graph: self.graph,
            instruction: &self.tokens,
            start_heading: self.heading,
            start: self.gold.first().copied().unwrap_or(0),
        }
    }
}

/// How the agent moves while it learns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Forcing {
    /// Along the gold path.
    Teacher,
    /// By actions sampled from its own policy.
    Sample,
    /// By its own most likely actions.
    Argmax,
}

impl Forcing {
    /// The name used in logs.
    pub fn name(self) -> &'static str {
        match self {
            Forcing::Teacher => "teacher",
            Forcing::Sample => "student(sample)",
            Forcing::Argmax => "student(argmax)",
        }
    }
}

/// The optimisation settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrainSettings {
    /// Passes over the training episodes.
    pub epochs: usize,
    /// The first this many epochs use teacher forcing, the rest `student`.
    pub teacher_epochs: usize,
    /// How the agent moves after the teacher epochs.
    pub student: Forcing,
    /// In the student epochs, the probability that a step follows the agent's own action
    /// rather than the teacher's (1 = pure student forcing; less keeps the walks nearer the
    /// gold path, as in scheduled sampling).
    #[serde(default = "one")]
    pub student_prob: f64,
    /// Episodes per batch.
    pub batch_size: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Decoupled weight decay.
    pub weight_decay: f64,
    /// Gradients are scaled down to at most this global norm.
    pub clip_norm: f64,
    /// The seed of everything random.
    pub seed: u64,
}

impl Default for TrainSettings {
    fn default() -> Self {
        TrainSettings {
            epochs: 12,
            teacher_epochs: 3,
            student: Forcing::Argmax,
            student_prob: 0.25,
            batch_size: 64,
            lr: 1e-3,
            weight_decay: 0.0,
            clip_norm: 5.0,
            seed: 1,
        }
    }
}

impl TrainSettings {
    /// How the agent moves in `epoch` (0-based).
    pub fn forcing(&self, epoch: usize) -> Forcing {
        if epoch < self.teacher_epochs {
            Forcing::Teacher
        } else {
            self.student
        }
    }
}

fn one() -> f64 {
    1.0
}

/// What one epoch of training did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpochStats {
    /// Mean cross-entropy per decision.
    pub loss: f64,
    /// Decisions supervised.
    pub decisions: usize,
    /// Batches.
    pub batches: usize,
}

/// Mixes a seed with up to two indices into an independent generator's seed.
fn mix(seed: u64, a: u64, b: u64) -> u64 {
    let mut x = seed ^ 0x9E37_79B9_7F4A_7C15;
    for v in [a, b] {
        x = (x ^ v).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x ^= x >> 31;
    }
    x
}

/// The first move of a shortest path from `node` to `goal`, or `None` at the goal. Ties go
/// to the lowest node index.
pub fn teacher_move(graph: &NavGraph, node: Node, goal: Node) -> Option<Node> {
    if node == goal {
        return None;
    }
    let mut best: Option<(f64, Node)> = None;
    for &n in graph.neighbors(node) {
        let d = graph.edge_length(node, n) + graph.distance(goal, n);
        if best.is_none_or(|(bd, _)| d < bd - 1e-9) {
            best = Some((d, n));
        }
    }
    best.map(|(_, n)| n)
}

/// The trainer: parameters, optimiser state, settings.
pub struct Trainer {
    params: Params,
    net: Net,
    follower: Follower,
    moments: Vec<(Tensor, Tensor)>,
    step: u64,
    settings: TrainSettings,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("settings", &self.settings)
            .field("step", &self.step)
            .finish()
    }
}

impl Trainer {
    /// A trainer of `params`.
    pub fn new(params: Params, settings: TrainSettings) -> Result<Self> {
        let moments = params
            .vars()
            .map(|(_, v)| {
                let z = Tensor::zeros(v.shape(), DType::F32, &Device::Cpu)?;
                Ok((z.clone(), z))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Trainer {
            net: params.net(true)?,
            follower: Follower::new(params.clone())?,
            params,
            moments,
            step: 0,
            settings,
        })
    }

    /// The parameters being trained.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The current parameters as a follower (sharing their storage).
    pub fn follower(&self) -> &Follower {
        &self.follower
    }

    /// The settings.
    pub fn settings(&self) -> &TrainSettings {
        &self.settings
    }

    /// The batches of an epoch: shuffled, then grouped by instruction length (within
    /// windows of 20 batches) so that little padding is encoded, in shuffled order.
    fn batches(&self, n_episodes: usize, lengths: &[usize], epoch: usize) -> Vec<Vec<usize>> {
        let bs = self.settings.batch_size.max(1);
        let mut rng = ChaCha8Rng::seed_from_u64(mix(self.settings.seed, epoch as u64, u64::MAX));
        let mut order: Vec<usize> = (0..n_episodes).collect();
        order.shuffle(&mut rng);
        let mut batches = Vec::new();
        for window in order.chunks_mut(bs * 20) {
            window.sort_by_key(|&i| lengths[i]);
            batches.extend(window.chunks(bs).map(<[usize]>::to_vec));
        }
        batches.shuffle(&mut rng);
        batches
    }

    /// One epoch over `episodes` (0-based `epoch`). `progress` sees the epoch begin, each
    /// batch's mean loss per decision, and the epoch's stats.
    pub fn train_epoch(
        &mut self,
        epoch: usize,
        episodes: &[LabeledEpisode<'_>],
        features: &FeatureFn<'_>,
        progress: &mut dyn FnMut(Progress<'_, f64, EpochStats>),
    ) -> Result<EpochStats> {
        let lengths: Vec<usize> = episodes.iter().map(|e| e.tokens.len()).collect();
        let batches = self.batches(episodes.len(), &lengths, epoch);
        let forcing = self.settings.forcing(epoch);
        let (mut loss_sum, mut decisions) = (0.0f64, 0usize);
        progress(Progress::Begin {
            steps: batches.len(),
        });
        for (bi, batch) in batches.iter().enumerate() {
            let eps: Vec<&LabeledEpisode<'_>> = batch.iter().map(|&i| &episodes[i]).collect();
            let mut rng =
                ChaCha8Rng::seed_from_u64(mix(self.settings.seed, epoch as u64, bi as u64));
            let (loss, n) = rollout_loss(
                &self.net,
                &eps,
                forcing,
                self.settings.student_prob,
                features,
                &mut rng,
            )?;
            let mut batch_loss = 0.0;
            if n > 0 {
                let mean = (loss / n as f64)?;
                batch_loss = f64::from(mean.to_scalar::<f32>()?);
                loss_sum += batch_loss * n as f64;
                decisions += n;
                let grads = mean.backward()?;
                self.update(&grads)?;
            }
            progress(Progress::Step(&batch_loss));
        }
        let stats = EpochStats {
            loss: if decisions > 0 {
                loss_sum / decisions as f64
            } else {
                0.0
            },
            decisions,
            batches: batches.len(),
        };
        progress(Progress::End(&stats));
        Ok(stats)
    }

    /// One Adam step with clipping.
    fn update(&mut self, grads: &candle_core::backprop::GradStore) -> Result<()> {
        let s = self.settings;
        let vars: Vec<_> = self.params.vars().map(|(_, v)| v.clone()).collect();
        let gs: Vec<Option<Tensor>> = vars
            .iter()
            .map(|v| grads.get(v.as_tensor()).map(Tensor::detach))
            .collect();
        let mut sq = 0.0f64;
        for g in gs.iter().flatten() {
            sq += f64::from(g.sqr()?.sum_all()?.to_scalar::<f32>()?);
        }
        let norm = sq.sqrt();
        let scale = if norm.is_finite() && norm > s.clip_norm && s.clip_norm > 0.0 {
            s.clip_norm / norm
        } else {
            1.0
        };
        if !norm.is_finite() {
            return Err(AgentError::Model(format!(
                "the gradient is not finite (norm {norm}) at step {}",
                self.step
            )));
        }
        self.step += 1;
        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8f64);
        let c1 = 1.0 - b1.powi(self.step as i32);
        let c2 = 1.0 - b2.powi(self.step as i32);
        for ((var, g), (m, v)) in vars.iter().zip(gs).zip(self.moments.iter_mut()) {
            let Some(g) = g else { continue };
            let g = (g * scale)?;
            *m = ((&*m * b1)? + (&g * (1.0 - b1))?)?;
            *v = ((&*v * b2)? + (g.sqr()? * (1.0 - b2))?)?;
            let denom = ((&*v / c2)?.sqrt()? + eps)?;
            let upd = ((&*m / c1)? / denom)?;
            let theta = var.as_detached_tensor();
            let mut next = (&theta - (upd * s.lr)?)?;
            if s.weight_decay > 0.0 {
                next = (next - (&theta * (s.lr * s.weight_decay))?)?;
            }
            var.set(&next)?;
        }
        Ok(())
    }

    /// Writes the parameters, the optimiser moments and the step count (to resume).
    pub fn save_state(&self, path: &Path) -> Result<()> {
        let mut t: HashMap<String, Tensor> = HashMap::new();
        for ((name, var), (m, v)) in self.params.vars().zip(&self.moments) {
            t.insert(format!("param.{name}"), var.as_detached_tensor());
            t.insert(format!("adam_m.{name}"), m.clone());
            t.insert(format!("adam_v.{name}"), v.clone());
        }
        let step = Tensor::from_vec(vec![self.step as u32], 1, &Device::Cpu)?;
        t.insert("adam_step".into(), step);
        r2r::fs::write_atomic_with(path, |tmp| {
            candle_core::safetensors::save(&t, tmp).map_err(std::io::Error::other)
        })
        .map_err(|e| AgentError::Other(format!("cannot write {}: {e}", path.display())))
    }

    /// Reads a state written by [`Trainer::save_state`] into this trainer.
    pub fn load_state(&mut self, path: &Path) -> Result<()> {
        let err = |msg: String| AgentError::Checkpoint {
            path: path.display().to_string(),
            msg,
        };
        let bytes = std::fs::read(path).map_err(|e| err(format!("cannot read: {e}")))?;
        let mut t = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)
            .map_err(|e| err(format!("not a readable safetensors file ({e})")))?;
        crate::nn::check_finite(&t).map_err(&err)?;
        let mut take = |name: String, like: &Tensor| -> Result<Tensor> {
            let x = t
                .remove(&name)
                .ok_or_else(|| err(format!("has no tensor {name}")))?;
            if x.dims() != like.dims() {
                return Err(err(format!("tensor {name} has shape {:?}", x.dims())));
            }
            Ok(x)
        };
        let names: Vec<String> = self.params.vars().map(|(n, _)| n.to_string()).collect();
        for (i, name) in names.iter().enumerate() {
            let var = self
                .params
                .vars()
                .nth(i)
                .map(|(_, v)| v.clone())
                .ok_or_else(|| err("parameter list changed".into()))?;
            let p = take(format!("param.{name}"), var.as_tensor())?;
            var.set(&p)?;
            let (m0, v0) = self.moments[i].clone();
            self.moments[i] = (
                take(format!("adam_m.{name}"), &m0)?,
                take(format!("adam_v.{name}"), &v0)?,
            );
        }
        let step = t
            .remove("adam_step")
            .ok_or_else(|| err("has no tensor adam_step".into()))?;
        self.step = u64::from(
            step.to_vec1::<u32>()
                .map_err(|e| err(e.to_string()))?
                .first()
                .copied()
                .unwrap_or(0),
        );
        Ok(())
    }
}

/// One walker of a training rollout: its episode and its walk.
struct Walker<'a> {
    ep: &'a LabeledEpisode<'a>,
    walk: Walk<'a>,
}

impl<'a> HasWalk<'a> for Walker<'a> {
    fn walk_mut(&mut self) -> &mut Walk<'a> {
        &mut self.walk
    }
}

/// The action the teacher takes at `node`, step `t` of an episode rolled out under
/// `forcing`: 0 for STOP, else 1 + the index of the move among the node's neighbours.
/// Teacher forcing follows the gold path (back to it by a shortest path where the walk
/// left it); student forcing is told the first move of a shortest path to the goal.
fn teacher_action(ep: &LabeledEpisode<'_>, node: Node, t: usize, forcing: Forcing) -> u32 {
    let g = ep.graph;
    let goal = ep.gold.last().copied().unwrap_or(node);
    let next = match forcing {
        Forcing::Teacher => match ep.gold.get(t + 1) {
            Some(&n) if g.is_adjacent(node, n) => Some(n),
            Some(_) => teacher_move(g, node, goal),
            None => None,
        },
        _ => teacher_move(g, node, goal),
    };
    let target = match next {
        None => 0,
        Some(n) => g
            .neighbors(node)
            .iter()
            .position(|&m| m == n)
            .map_or(0, |p| p + 1),
    };
    target as u32
}

/// Rolls a batch out under `forcing` and returns the summed cross-entropy of its decisions
/// and their number.
fn rollout_loss(
    net: &Net,
    eps: &[&LabeledEpisode<'_>],
    forcing: Forcing,
    student_prob: f64,
    features: &FeatureFn<'_>,
    rng: &mut ChaCha8Rng,
) -> Result<(Tensor, usize)> {
    let cfg = *net.config();
    let mut drop = Dropout {
        p: cfg.dropout,
        rng: ChaCha8Rng::seed_from_u64(rng.random()),
    };
    let tokens: Vec<&[u32]> = eps
        .iter()
        .map(|e| &e.tokens[..e.tokens.len().min(cfg.max_tokens)])
        .collect();
    let mut state = net.encode(&tokens, Some(&mut drop))?;
    let mut walkers: Vec<Walker<'_>> = eps
        .iter()
        .map(|e| Walker {
            ep: e,
            walk: Walk::new(
                cfg.layout(),
                e.graph,
                e.gold.first().copied().unwrap_or(0),
                e.heading,
            ),
        })
        .collect();
    let mut active: Vec<usize> = (0..eps.len()).collect();
    let mut terms: Vec<Tensor> = Vec::new();
    let mut decisions = 0usize;
    for t in 0..cfg.max_steps {
        if active.is_empty() {
            break;
        }
        let max_cands = active
            .iter()
            .map(|&i| {
                let w = &walkers[i].walk;
                w.graph.neighbors(w.node()).len()
            })
            .max()
            .unwrap_or(0);
        let mut inputs = StepInputs::new(cfg.layout(), active.len(), max_cands);
        let mut feats: Vec<Features> = Vec::with_capacity(active.len());
        let mut targets: Vec<u32> = Vec::with_capacity(active.len());
        for &i in &active {
            let Walker { ep, walk: w } = &walkers[i];
            let (g, node) = (w.graph, w.node());
            let f = features(g, node);
            check_features(g, node, &f)?;
            push_row(&mut inputs, g, node, w.heading, &f, &w.prev);
            feats.push(f);
            targets.push(teacher_action(ep, node, t, forcing));
        }
        let (logp, h, c) = net.step(&state, &state.h, &state.c, &inputs, Some(&mut drop))?;
        let idx = Tensor::from_vec(targets.clone(), (active.len(), 1), &Device::Cpu)?;
        terms.push(logp.gather(&idx, 1)?.sum_all()?);
        decisions += active.len();
        let rows = match forcing {
            Forcing::Teacher => Vec::new(),
            _ => logp.detach().to_vec2::<f32>()?,
        };
        let mut actions = Vec::with_capacity(active.len());
        for (r, &i) in active.iter().enumerate() {
            let w = &walkers[i].walk;
            let moves = w.graph.neighbors(w.node()).len();
            // The coin is tossed for every step of a student epoch, so that the draws do not
            // depend on which steps end up following whom.
            let own = forcing != Forcing::Teacher && rng.random::<f64>() < student_prob;
            actions.push(match forcing {
                _ if !own => targets[r] as usize,
                Forcing::Argmax => crate::follower::argmax(&rows[r], moves),
                _ => sample(&rows[r], moves, rng),
            });
        }
        (state, active) = advance(&mut walkers, &active, &actions, &feats, (state, h, c))?;
    }
    let total = if terms.is_empty() {
        Tensor::zeros((), DType::F32, &Device::Cpu)?
    } else {
        Tensor::stack(&terms, 0)?.sum_all()?.neg()?
    };
    Ok((total, decisions))
}

/// An action drawn from a row of log-probabilities over STOP and `count` candidates.
fn sample(row: &[f32], count: usize, rng: &mut ChaCha8Rng) -> usize {
    let probs: Vec<f64> = row
        .iter()
        .take(count + 1)
        .map(|&l| f64::from(l).exp())
        .collect();
    let total: f64 = probs.iter().sum();
    let mut x = rng.random::<f64>() * total;
    for (a, p) in probs.iter().enumerate() {
        if x < *p {
            return a;
        }
        x -= p;
    }
    probs.len().saturating_sub(1)
}

/// The greedy walks of `follower` on `episodes` and their metrics against the gold paths.
pub fn evaluate(
    follower: &Follower,
    episodes: &[LabeledEpisode<'_>],
    features: &FeatureFn<'_>,
    batch: usize,
) -> Result<(Vec<Vec<Node>>, Vec<EpisodeMetrics>, Summary)> {
    let starts: Vec<EpisodeStart<'_>> = episodes.iter().map(LabeledEpisode::start).collect();
    let walks = follower.greedy_all(
        &starts,
        &|i, path: &[Node]| {
            let node = path.last().copied().unwrap_or(0);
            match episodes.get(i) {
                Some(e) => features(e.graph, node),
                None => Features::from(Vec::new()),
            }
        },
        batch,
    )?;
    let metrics: Vec<EpisodeMetrics> = episodes
        .iter()
        .zip(&walks)
        .map(|(e, w)| score(e.graph, &e.gold, &r2r::metrics::collapse(w.iter().copied())))
        .collect();
    let summary = Summary::of(&metrics);
    Ok((walks, metrics, summary))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::follower::net::NetConfig;
    use crate::test_world::World;
    use r2r::metrics::success::SR;
    use r2r::Split;

    fn settings(seed: u64, epochs: usize) -> TrainSettings {
        TrainSettings {
            epochs,
            teacher_epochs: 1,
            batch_size: 4,
            seed,
            ..TrainSettings::default()
        }
    }

    fn trained(w: &World, seed: u64, epochs: usize) -> Trainer {
        let eps = w.episodes(Split::Train);
        let mut t = Trainer::new(
            Params::init(w.config(), seed).unwrap(),
            settings(seed, epochs),
        )
        .unwrap();
        for epoch in 0..epochs {
            t.train_epoch(epoch, &eps, &|g, n| w.features(g, n), &mut |_| {})
                .unwrap();
        }
        t
    }

    fn values(t: &Trainer) -> Vec<Vec<f32>> {
        t.params()
            .vars()
            .map(|(_, v)| {
                v.as_tensor()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap()
            })
            .collect()
    }

    #[test]
    fn the_teacher_walks_a_shortest_path_to_the_goal() {
        let w = World::get();
        for e in w.episodes(Split::Train) {
            let g = e.graph;
            let goal = *e.gold.last().unwrap();
            let mut node = e.gold[0];
            let mut length = 0.0;
            while let Some(next) = teacher_move(g, node, goal) {
                length += g.edge_length(node, next);
                node = next;
            }
            assert_eq!(node, goal);
            assert!((length - g.distance(goal, e.gold[0])).abs() < 1e-9);
        }
    }

    #[test]
    fn the_same_seed_trains_the_same_weights_and_resuming_changes_nothing() {
        let w = World::get();
        let a = trained(w, 3, 2);
        let b = trained(w, 3, 2);
        assert_eq!(values(&a), values(&b));
        assert_ne!(values(&a), values(&trained(w, 4, 2)));
        // One epoch, save, a fresh trainer resumes for the second.
        let eps = w.episodes(Split::Train);
        let first = trained(w, 3, 1);
        let tmp = tempfile::tempdir().unwrap();
        let state = tmp.path().join("state.safetensors");
        first.save_state(&state).unwrap();
        let mut resumed =
            Trainer::new(Params::init(w.config(), 99).unwrap(), settings(3, 2)).unwrap();
        resumed.load_state(&state).unwrap();
        resumed
            .train_epoch(1, &eps, &|g, n| w.features(g, n), &mut |_| {})
            .unwrap();
        assert_eq!(values(&a), values(&resumed));
        std::fs::write(&state, b"not a state").unwrap();
        let err = resumed.load_state(&state).unwrap_err().to_string();
        assert!(err.contains("state.safetensors"), "{err}");
    }

    fn v2_params(w: &World, seed: u64) -> Params {
        let cfg = NetConfig {
            lang_dim: 8,
            det_dim: 4,
            word_match: true,
            ..w.config()
        };
        Params::init(cfg, seed)
            .unwrap()
            .with_caption_words(w.tok.caption_word_map(w.gt.vocab()))
            .unwrap()
    }

    fn v2_features(w: &World, g: &NavGraph, n: Node) -> Features {
        Features::from(w.gt.layered_features(g.scan(), n).unwrap())
    }

    #[test]
    fn a_network_reading_every_layer_trains_reproducibly_and_round_trips() {
        let w = World::get();
        let map = w.tok.caption_word_map(w.gt.vocab());
        assert!(map.iter().any(|&x| x > 0), "no token is a caption word");
        let eps = w.episodes(Split::Train);
        let run = |seed: u64| {
            let mut t = Trainer::new(v2_params(w, seed), settings(seed, 2)).unwrap();
            for epoch in 0..2 {
                t.train_epoch(epoch, &eps, &|g, n| v2_features(w, g, n), &mut |_| {})
                    .unwrap();
            }
            t
        };
        let a = run(3);
        assert_eq!(values(&a), values(&run(3)));
        // The cue starts at 0; training moves its weights, so it reads the word match.
        let (_, cue) = a.params().vars().find(|(n, _)| *n == "word_match").unwrap();
        assert!(cue
            .as_tensor()
            .to_vec1::<f32>()
            .unwrap()
            .iter()
            .any(|&x| x != 0.0));
        // Saved and loaded (the caption-word map with the weights), it decodes the same.
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("v2.safetensors");
        a.params().save(&path).unwrap();
        let cfg = *a.params().config();
        let back = Follower::new(Params::load(cfg, &path).unwrap()).unwrap();
        let features = |g: &NavGraph, n| v2_features(w, g, n);
        let (wa, _, _) = evaluate(a.follower(), &eps, &features, 8).unwrap();
        let (wb, _, _) = evaluate(&back, &eps, &features, 8).unwrap();
        assert_eq!(wa, wb);
        // A structure-only network's file is not a word-matching one.
        let v1 = tmp.path().join("v1.safetensors");
        Params::init(w.config(), 1).unwrap().save(&v1).unwrap();
        let err = Params::load(cfg, &v1).unwrap_err().to_string();
        assert!(err.contains("v1.safetensors"), "{err}");
        // A configuration written before the layers existed reads as the v1 network.
        let mut old = serde_json::to_value(w.config()).unwrap();
        for k in ["lang_dim", "det_dim", "word_match"] {
            old.as_object_mut().unwrap().remove(k);
        }
        let old: NetConfig = serde_json::from_value(old).unwrap();
        assert_eq!(old, w.config());
        assert!(!old.layout().all_layers);
    }

    #[test]
    fn imitation_learns_the_training_paths() {
        let w = World::get();
        let eps = w.episodes(Split::Train);
        let mut t = Trainer::new(
            Params::init(w.config(), 1).unwrap(),
            TrainSettings {
                epochs: 40,
                teacher_epochs: 40,
                batch_size: 4,
                lr: 3e-3,
                ..TrainSettings::default()
            },
        )
        .unwrap();
        let features = |g: &NavGraph, n| w.features(g, n);
        let (_, _, before) = evaluate(t.follower(), &eps, &features, 8).unwrap();
        let mut losses = Vec::new();
        for epoch in 0..40 {
            losses.push(
                t.train_epoch(epoch, &eps, &features, &mut |_| {})
                    .unwrap()
                    .loss,
            );
        }
        let (_, _, after) = evaluate(t.follower(), &eps, &features, 8).unwrap();
        assert!(losses[39] < 0.5 * losses[0], "{losses:?}");
        assert!(after[&SR] > before[&SR].max(0.5), "{before:?} {after:?}");
    }
}
