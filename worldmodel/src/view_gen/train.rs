//! Training the View Generator on random walks over the train scans, like the Structure
//! Generator: teacher forcing first (every target's context is the ground truth of the
//! walk's earlier viewpoints), then recurrent (the walk's first viewpoint is real, every
//! later one is the model's own prediction — the Structure Generator's panorama and this
//! model's language — as at inference).
//!
//! The Structure Generator is fixed (the shipped one): its prediction at each target is an
//! input, as it will be when the two run together. Each phase first rolls its walks out
//! into a table of (inputs, real bag) rows — one per view whose caption has a vocabulary
//! word — then runs epochs of shuffled mini-batches over it; the recurrent phase trains on
//! its own rows and the teacher-forcing rows together.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use agents::nn::{CosineSchedule, Progress};
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use r2r::geometry::NUM_VIEWS;
use r2r::observation::language::MAX_WORDS;
use r2r::observation::pano::{Frusta, PanoSize};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::net::{bce_sum, kl, Net, NetConfig, INPUT};
use super::{candidates, encode_inputs, ViewGenerator, CANDIDATES};
use crate::cloud::{Guidance, PointCloud};
use crate::language::dense;
use crate::random_walks::{cumulative_sizes, draw_walk, TrainWorld, Walk};
use crate::structure_gen::{normal_noise, Latent, Stage, StructureGenerator};
use crate::{WorldModel, WorldModelError};

/// Walks rolled out together (one batch through both networks per step).
const ROLLOUT_BATCH: usize = 64;

/// Hyperparameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// The architecture.
    pub net: NetConfig,
    /// Seed of everything random.
    pub seed: u64,
    /// Walks of the teacher-forcing phase (each of its viewpoints after the first is a
    /// target).
    pub tf_walks: usize,
    /// Walks of the recurrent phase.
    pub rec_walks: usize,
    /// Epochs over the teacher-forcing rows.
    pub tf_epochs: usize,
    /// Epochs over all rows in the recurrent phase.
    pub rec_epochs: usize,
    /// Rows (views) per optimisation step.
    pub batch: usize,
    /// Peak learning rate (warm-up, then cosine to a tenth, per phase).
    pub lr: f64,
    /// Weight of KL(q ‖ p).
    pub beta: f64,

    /// Shortest walk.
    pub min_len: usize,
    /// Longest walk.
    pub max_len: usize,
}

impl Default for TrainConfig {
    /// The shipped file's settings. β rises with the walks because with more walks at β 1
    /// the latent carries more and the prior mean predicts worse; at β 4 it stays nearly
    /// silent and caption F1 on val_seen keeps rising with the walks
    /// (`docs/decisions/view-gen-walks-and-beta.md`).
    fn default() -> Self {
        TrainConfig {
            net: NetConfig::default(),
            seed: 1,
            tf_walks: 2400,
            rec_walks: 1200,
            tf_epochs: 3,
            rec_epochs: 2,
            batch: 256,
            lr: 1e-3,
            beta: 4.0,
            min_len: 5,
            max_len: 8,
        }
    }
}

/// One optimisation step's numbers.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StepLog {
    /// Which phase.
    pub phase: Stage,
    /// Step within the phase, from 0.
    pub step: usize,
    /// Steps of the phase.
    pub steps: usize,
    /// Learning rate used.
    pub lr: f64,
    /// Loss per view.
    pub loss: f32,
    /// Binary cross-entropy per view (summed over words).
    pub bce: f32,
    /// KL(q ‖ p) per view.
    pub kl: f32,
    /// Seconds since training started.
    pub secs: f64,
}

/// What a trainer reports.
pub type Event<'a> = Progress<'a, StepLog, Stage>;

/// What training produced: each stage's weights, and the rows each phase trained on.
pub struct Trained {
    /// The architecture.
    pub net: NetConfig,
    /// Weights after teacher forcing.
    pub teacher_forcing: HashMap<String, Tensor>,
    /// Weights after recurrent training.
    pub recurrent: HashMap<String, Tensor>,
    /// Rows (views) of the teacher-forcing phase.
    pub tf_rows: usize,
    /// Rows of the recurrent phase's own rollouts.
    pub rec_rows: usize,
}

/// Fresh weights drawn from `seed` in [`NetConfig::params`] order.
pub fn new_weights(cfg: &NetConfig, seed: u64) -> HashMap<String, Tensor> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x71e3_6e4e);
    cfg.params()
        .into_iter()
        .filter_map(|(name, shape, init)| {
            let n = shape.iter().product();
            let t = Tensor::from_vec(init.draw(n, &mut rng), shape, &Device::Cpu).ok()?;
            Some((name, t))
        })
        .collect()
}

/// The training rows: inputs and real bags, row-major, and each row's target (whose
/// pointer candidates `cands` holds, one block per target).
#[derive(Default)]
struct Rows {
    x: Vec<f32>,
    y: Vec<f32>,
    target: Vec<u32>,
    cands: Vec<f32>,
}

impl Rows {
    fn len(&self) -> usize {
        self.y.len() / MAX_WORDS
    }

    fn extend(&mut self, other: Rows) {
        let offset = (self.cands.len() / (CANDIDATES * MAX_WORDS)) as u32;
        self.x.extend(other.x);
        self.y.extend(other.y);
        self.target.extend(other.target.iter().map(|t| t + offset));
        self.cands.extend(other.cands);
    }
}

/// Trains a View Generator over the fixed Structure Generator `sg`; `on_event` sees every
/// phase and optimisation step.
pub fn train(
    world: &TrainWorld,
    sg: &StructureGenerator,
    cfg: &TrainConfig,
    on_event: &mut dyn FnMut(Event<'_>),
) -> Result<Trained, WorldModelError> {
    cfg.net.validate().map_err(WorldModelError::Invalid)?;
    if world.graphs.is_empty() || cfg.min_len < 2 || cfg.max_len < cfg.min_len || cfg.batch == 0 {
        return Err(WorldModelError::Invalid(format!(
            "nothing to train on: {} scans, walks of {}..={} viewpoints, batch {}",
            world.graphs.len(),
            cfg.min_len,
            cfg.max_len,
            cfg.batch
        )));
    }
    let size = sg.size();
    let frusta = Frusta::new(size);
    let start = Instant::now();
    let vars: Vec<(String, Var)> = {
        let w = new_weights(&cfg.net, cfg.seed);
        let mut names: Vec<String> = w.keys().cloned().collect();
        names.sort();
        names
            .into_iter()
            .map(|n| Ok((n.clone(), Var::from_tensor(&w[&n])?)))
            .collect::<Result<_, WorldModelError>>()?
    };
    let tensors: HashMap<String, Tensor> = vars
        .iter()
        .map(|(n, v)| (n.clone(), v.as_tensor().clone()))
        .collect();
    let net = Net::new(&cfg.net, &tensors).map_err(WorldModelError::Invalid)?;
    let mut opt = AdamW::new(
        vars.iter().map(|(_, v)| v.clone()).collect(),
        ParamsAdamW {
            lr: cfg.lr,
            weight_decay: 1e-4,
            ..ParamsAdamW::default()
        },
    )?;
    let cumulative = cumulative_sizes(world);
    let lens = (cfg.min_len, cfg.max_len);

    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    rng.set_stream(1);
    let walks: Vec<Walk> = (0..cfg.tf_walks)
        .map(|_| draw_walk(world, &cumulative, lens, &mut rng))
        .collect();
    let tf_rows = rollout_rows(world, sg, None, &walks, &frusta, size)?;
    let n_tf = tf_rows.len();
    let mut trainer = Trainer {
        net: &net,
        opt: &mut opt,
        cfg,
        start,
    };
    trainer.epochs(&tf_rows, cfg.tf_epochs, Stage::TeacherForcing, on_event)?;
    let snapshot = |vars: &[(String, Var)]| -> Result<HashMap<String, Tensor>, WorldModelError> {
        vars.iter()
            .map(|(n, v)| Ok((n.clone(), v.as_tensor().copy()?)))
            .collect()
    };
    let teacher_forcing = snapshot(&vars)?;

    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    rng.set_stream(2);
    let walks: Vec<Walk> = (0..cfg.rec_walks)
        .map(|_| draw_walk(world, &cumulative, lens, &mut rng))
        .collect();
    let frozen = Net::new(&cfg.net, &teacher_forcing).map_err(WorldModelError::Invalid)?;
    let vg = ViewGenerator::from_net(frozen, Stage::TeacherForcing, size);
    let rec_rows = rollout_rows(world, sg, Some(&vg), &walks, &frusta, size)?;
    let n_rec = rec_rows.len();
    let mut all = tf_rows;
    all.extend(rec_rows);
    trainer.epochs(&all, cfg.rec_epochs, Stage::Recurrent, on_event)?;
    Ok(Trained {
        net: cfg.net.clone(),
        teacher_forcing,
        recurrent: snapshot(&vars)?,
        tf_rows: n_tf,
        rec_rows: n_rec,
    })
}

/// Rolls `walks` out and collects their rows. Without `vg`, teacher forcing: every target's
/// cloud holds the real panoramas and captions of the walk's earlier viewpoints. With it,
/// recurrent: only the first viewpoint is real; each prediction of both stages joins the
/// cloud before the next target.
fn rollout_rows(
    world: &TrainWorld,
    sg: &StructureGenerator,
    vg: Option<&ViewGenerator>,
    walks: &[Walk],
    frusta: &Frusta,
    size: PanoSize,
) -> Result<Rows, WorldModelError> {
    let mut rows = Rows::default();
    let language = |w: &Walk, n: r2r::Node| -> Result<Vec<f32>, WorldModelError> {
        let g = world.graphs[w.graph];
        let words = world.gt.words(g.scan(), n).ok_or_else(|| {
            WorldModelError::Invalid(format!(
                "no captions for viewpoint {} of {}",
                g.id(n),
                g.scan()
            ))
        })?;
        Ok(dense(&words))
    };
    for chunk in walks.chunks(ROLLOUT_BATCH) {
        let mut clouds = Vec::with_capacity(chunk.len());
        for w in chunk {
            let g = world.graphs[w.graph];
            let mut cloud = PointCloud::new(size);
            let n = w.nodes[0];
            cloud.add_observed_with(
                g.position(n),
                world.pano(w.graph, n)?,
                Some(Arc::from(language(w, n)?)),
            );
            clouds.push(cloud);
        }
        let longest = chunk.iter().map(|w| w.nodes.len()).max().unwrap_or(0);
        for j in 1..longest {
            let active: Vec<usize> = (0..chunk.len())
                .filter(|&i| j < chunk[i].nodes.len())
                .collect();
            let guidance: Vec<Guidance> = active
                .par_iter()
                .map(|&i| {
                    let w = &chunk[i];
                    clouds[i].guidance(world.graphs[w.graph].position(w.nodes[j]))
                })
                .collect();
            let structure = sg.predict(&guidance)?;
            let truth = active
                .iter()
                .map(|&i| language(&chunk[i], chunk[i].nodes[j]))
                .collect::<Result<Vec<_>, _>>()?;
            let inputs: Vec<Vec<f32>> = guidance
                .par_iter()
                .zip(&structure)
                .map(|(g, s)| encode_inputs(g, s, frusta))
                .collect();
            for ((x, y), g) in inputs.iter().zip(&truth).zip(&guidance) {
                let target = (rows.cands.len() / (CANDIDATES * MAX_WORDS)) as u32;
                rows.cands.extend(candidates(g));
                for ix in 0..NUM_VIEWS {
                    let bag = &y[ix * MAX_WORDS..(ix + 1) * MAX_WORDS];
                    if bag.iter().any(|&v| v > 0.0) {
                        rows.x.extend_from_slice(&x[ix * INPUT..(ix + 1) * INPUT]);
                        rows.y.extend_from_slice(bag);
                        rows.target.push(target);
                    }
                }
            }
            let predicted = match vg {
                Some(vg) => Some(vg.predict_with(&guidance, &structure, Latent::Mean)?),
                None => None,
            };
            for (k, &i) in active.iter().enumerate() {
                let w = &chunk[i];
                let g = world.graphs[w.graph];
                let n = w.nodes[j];
                match &predicted {
                    Some(p) => clouds[i].add_predicted_with(
                        g.position(n),
                        &structure[k],
                        Some(Arc::from(p[k].as_slice())),
                    ),
                    None => clouds[i].add_observed_with(
                        g.position(n),
                        world.pano(w.graph, n)?,
                        Some(Arc::from(truth[k].as_slice())),
                    ),
                }
            }
        }
    }
    Ok(rows)
}

/// Epochs of shuffled mini-batches.
struct Trainer<'a> {
    net: &'a Net,
    opt: &'a mut AdamW,
    cfg: &'a TrainConfig,
    start: Instant,
}

impl Trainer<'_> {
    fn epochs(
        &mut self,
        rows: &Rows,
        epochs: usize,
        phase: Stage,
        on_event: &mut dyn FnMut(Event<'_>),
    ) -> Result<(), WorldModelError> {
        let cfg = self.cfg;
        let n = rows.len();
        let per_epoch = n.div_ceil(cfg.batch);
        let steps = per_epoch * epochs;
        let schedule = CosineSchedule {
            peak: cfg.lr,
            floor: cfg.lr / 10.0,
            warmup: if phase == Stage::TeacherForcing {
                100
            } else {
                0
            },
            steps,
        };
        on_event(Progress::Begin { steps });
        let stream = if phase == Stage::TeacherForcing { 3 } else { 4 };
        let mut step = 0;
        for epoch in 0..epochs {
            let mut rng = ChaCha8Rng::seed_from_u64(self.cfg.seed);
            rng.set_stream(stream << 32 | epoch as u64);
            let mut order: Vec<usize> = (0..n).collect();
            order.shuffle(&mut rng);
            for batch in order.chunks(cfg.batch) {
                let lr = schedule.at(step);
                self.opt.set_learning_rate(lr);
                let (loss, bce, kl) = self.step(rows, batch, &mut rng)?;
                let log = StepLog {
                    phase,
                    step,
                    steps,
                    lr,
                    loss,
                    bce,
                    kl,
                    secs: self.start.elapsed().as_secs_f64(),
                };
                on_event(Progress::Step(&log));
                step += 1;
            }
        }
        on_event(Progress::End(&phase));
        Ok(())
    }

    fn step(
        &mut self,
        rows: &Rows,
        batch: &[usize],
        rng: &mut ChaCha8Rng,
    ) -> Result<(f32, f32, f32), WorldModelError> {
        let b = batch.len();
        let mut x = Vec::with_capacity(b * INPUT);
        let mut y = Vec::with_capacity(b * MAX_WORDS);
        let mut cands = Vec::with_capacity(b * CANDIDATES * MAX_WORDS);
        let block = CANDIDATES * MAX_WORDS;
        for &r in batch {
            x.extend_from_slice(&rows.x[r * INPUT..(r + 1) * INPUT]);
            y.extend_from_slice(&rows.y[r * MAX_WORDS..(r + 1) * MAX_WORDS]);
            let t = rows.target[r] as usize;
            cands.extend_from_slice(&rows.cands[t * block..(t + 1) * block]);
        }
        let cands = Tensor::from_vec(cands, (b, CANDIDATES, MAX_WORDS), &Device::Cpu)?;
        let x = Tensor::from_vec(x, (b, INPUT), &Device::Cpu)?;
        let y = Tensor::from_vec(y, (b, MAX_WORDS), &Device::Cpu)?;
        let h = self.net.encode(&x)?;
        let prior = self.net.prior(&h)?;
        let post = self.net.posterior(&h, &y)?;
        let l = self.net.config().latent;
        let eps = Tensor::from_vec(normal_noise(rng, b * l), (b, l), &Device::Cpu)?;
        let z = (&post.mu + (&post.logvar * 0.5)?.exp()?.mul(&eps)?)?;
        let probs = &self.net.probs(&x, &h, &z, &cands)?;
        let bce = bce_sum(probs, &y)?.mean_all()?;
        let kl = kl(&post, &prior)?.mean_all()?;
        let loss = (&bce + (&kl * self.cfg.beta)?)?;
        self.opt.backward_step(&loss)?;
        let v = |t: &Tensor| -> Result<f32, WorldModelError> {
            Ok(t.to_dtype(DType::F32)?.to_scalar::<f32>()?)
        };
        let out = (v(&loss)?, v(&bce)?, v(&kl)?);
        if !out.0.is_finite() {
            return Err(WorldModelError::Invalid(format!(
                "the View Generator's loss is {} (training diverged; lower --lr)",
                out.0
            )));
        }
        Ok(out)
    }
}
