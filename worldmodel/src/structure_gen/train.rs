//! Training the Structure Generator on random walks over the train scans' graphs.
//!
//! - Teacher forcing: each sample is a walk of 5–8 viewpoints, the ground truth of its
//!   first `k` viewpoints as context and one later viewpoint of the walk as the target;
//!   `k` decays linearly from `L − 1` (predict the last viewpoint from all the others) to
//!   1 (predict up to seven steps ahead from one observation) over the phase.
//! - Recurrent: a batch of walks is rolled out step by step from `k` ∈ 1..=3 ground-truth
//!   observations; the model's own prediction (prior mean, argmax class and depth) at each
//!   step is added to the walk's point cloud, so later guidance carries its own mistakes;
//!   every step of the rollout is one optimisation step on the batch's walks.
//! - Every sample is rotated and mirrored (`augment`); the loss is `batch_loss`'s. Everything
//!   random is drawn from a generator seeded by `(seed, step)`, so a run repeats exactly.

use std::collections::HashMap;
use std::time::Instant;

use agents::nn::{CosineSchedule, Init, Progress};
use candle_core::{Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use r2r::observation::pano::{PanoSize, SemanticPano};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cloud::{transform_columns, Guidance, PointCloud};
use crate::random_walks::{cumulative_sizes, draw_walk, TrainWorld, Walk};
use crate::structure::miou::Confusion;
use crate::structure_gen::net::{kl_mean, tensor, Net, NetConfig, DTYPE};
use crate::structure_gen::{
    forward, guidance_tensor, normal_noise, predict_net, target_tensor, Latent,
};
use crate::WorldModelError;

/// The training hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Seed of everything random (weights, walks, augmentation, noise).
    pub seed: u64,
    /// Walks per batch.
    pub batch: usize,
    /// Optimisation steps of teacher forcing.
    pub tf_steps: usize,
    /// Optimisation steps of recurrent training.
    pub rec_steps: usize,
    /// Peak learning rate of teacher forcing (cosine decay to a tenth).
    pub lr: f64,
    /// Learning rate at the start of recurrent training (cosine decay to a tenth).
    pub rec_lr: f64,
    /// Shortest walk.
    pub min_len: usize,
    /// Longest walk.
    pub max_len: usize,
    /// Most ground-truth context viewpoints in recurrent training.
    pub rec_max_context: usize,
    /// Weight of the depth L1 term.
    pub depth_weight: f64,
    /// Weight of the KL term.
    pub kl_weight: f64,
    /// The network.
    pub net: NetConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            seed: 2021,
            batch: 16,
            tf_steps: 1500,
            rec_steps: 400,
            lr: 2e-3,
            rec_lr: 5e-4,
            min_len: 5,
            max_len: 8,
            rec_max_context: 3,
            depth_weight: 100.0,
            kl_weight: 0.5,
            net: NetConfig::default(),
        }
    }
}

/// The two phases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Ground-truth context only.
    TeacherForcing,
    /// Own predictions as context.
    Recurrent,
}

/// One optimisation step's numbers.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StepLog {
    /// Which phase.
    pub phase: Phase,
    /// Step within the phase, from 0.
    pub step: usize,
    /// Steps of the phase.
    pub steps: usize,
    /// Samples in the batch.
    pub samples: usize,
    /// Learning rate used.
    pub lr: f64,
    /// Total loss.
    pub loss: f32,
    /// Class cross-entropy.
    pub ce: f32,
    /// Depth L1 (units of `max_depth_m`).
    pub l1: f32,
    /// KL(q ‖ p) per latent position.
    pub kl: f32,
    /// Seconds since training started.
    pub secs: f64,
}

/// What training produced.
pub struct Trained {
    /// The architecture.
    pub net: NetConfig,
    /// Weights after teacher forcing.
    pub teacher_forcing: HashMap<String, Tensor>,
    /// Weights after recurrent training.
    pub recurrent: HashMap<String, Tensor>,
    /// The void offset calibrated after teacher forcing (also used in the recurrent
    /// rollouts), with the calibration curve.
    pub tf_calibration: Calibration,
    /// The void offset calibrated after recurrent training.
    pub rec_calibration: Calibration,
}

/// The void offset chosen on train-scan walks and the mIOU of every candidate.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Calibration {
    /// The chosen offset.
    pub void_offset: f32,
    /// (offset, mean mIOU of steps 1–3 from one ground-truth view) for every candidate.
    pub curve: Vec<(f32, f64)>,
}

/// The candidate void offsets.
const OFFSETS: [f32; 13] = [
    0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.5, 3.0, 3.5, 4.0,
];
/// Walks of the calibration set.
const CALIBRATION_WALKS: usize = 256;

/// Chooses the void offset that maximises the mean mIOU (void excluded) of predictions 1,
/// 2 and 3 steps ahead of one ground-truth view, on a fixed seeded set of train-scan walks
/// (guidance from the ground truth alone; ties go to the smaller offset).
pub fn calibrate_void_offset(
    net: &Net,
    world: &TrainWorld,
    seed: u64,
) -> Result<Calibration, WorldModelError> {
    let cfg = net.config();
    let size = PanoSize {
        height: cfg.height,
        width: cfg.width,
    };
    let cumulative = cumulative_sizes(world);
    let walk_cfg = TrainConfig {
        min_len: 4,
        max_len: 4,
        ..TrainConfig::default()
    };
    let mut rng = step_rng(seed, 3, 0);
    let walks: Vec<Walk> = (0..CALIBRATION_WALKS)
        .map(|_| {
            draw_walk(
                world,
                &cumulative,
                (walk_cfg.min_len, walk_cfg.max_len),
                &mut rng,
            )
        })
        .collect();
    let mut confusions = vec![vec![Confusion::new(); 3]; OFFSETS.len()];
    for chunk in walks.chunks(32) {
        for step in 1..=3usize {
            let mut guidance = Vec::new();
            let mut truth = Vec::new();
            for w in chunk {
                let g = world.graphs[w.graph];
                let cloud = context_cloud(world, w, 1, size)?;
                guidance.push(cloud.guidance(g.position(w.nodes[step])));
                truth.push(world.pano(w.graph, w.nodes[step])?);
            }
            let out = forward(net, &guidance, Latent::Mean, 0)?;
            let logits = out.logits.flatten_all()?.to_vec1::<f32>()?;
            let n = size.pixels();
            let per = r2r::categories::NUM_CLASSES * n;
            for (i, gt) in truth.iter().enumerate() {
                let l = &logits[i * per..(i + 1) * per];
                for p in 0..n {
                    let void = l[p];
                    let (best, best_logit) = (1..r2r::categories::NUM_CLASSES).fold(
                        (0usize, f32::NEG_INFINITY),
                        |acc, c| {
                            if l[c * n + p] > acc.1 {
                                (c, l[c * n + p])
                            } else {
                                acc
                            }
                        },
                    );
                    for (o, conf) in OFFSETS.iter().zip(confusions.iter_mut()) {
                        let pred = if best_logit > void - o { best } else { 0 };
                        conf[step - 1].add(gt.class[p], pred as u8);
                    }
                }
            }
        }
    }
    let curve: Vec<(f32, f64)> = OFFSETS
        .iter()
        .zip(&confusions)
        .map(|(&o, per_step)| {
            let m: f64 = per_step
                .iter()
                .map(|c| c.miou(false).unwrap_or(0.0))
                .sum::<f64>()
                / 3.0;
            (o, m)
        })
        .collect();
    let best = curve
        .iter()
        .fold((0.0f32, f64::NEG_INFINITY), |acc, &(o, m)| {
            if m > acc.1 {
                (o, m)
            } else {
                acc
            }
        });
    Ok(Calibration {
        void_offset: best.0,
        curve,
    })
}

/// Initial gain of the copy path.
const COPY_GAIN_INIT: f64 = 6.0;
/// Initial void logit (the others start at 0): about the void share of the pixels.
const VOID_LOGIT_INIT: f32 = 6.0;

/// A new network with weights drawn from `seed` (uniform Kaiming, zero biases), in name
/// order so that the draw does not depend on hash-map order.
pub fn new_net(cfg: &NetConfig, seed: u64) -> Result<(VarMap, Net), WorldModelError> {
    cfg.validate().map_err(WorldModelError::Invalid)?;
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DTYPE, &Device::Cpu);
    let net = Net::new(vb, cfg)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_0f5e);
    let vars = sorted_vars(&vm);
    for (name, var) in vars {
        let t = var.as_tensor();
        if name == "head.copy_gain" {
            // Start by trusting the guidance: a guided class outvotes void's prior.
            var.set(&(t.ones_like()? * COPY_GAIN_INIT)?)?;
            continue;
        }
        if name == "head.1.bias" {
            // Start from the class prior: most pixels are void.
            let mut b = vec![0f32; t.elem_count()];
            if let Some(v) = b.first_mut() {
                *v = VOID_LOGIT_INIT;
            }
            var.set(&Tensor::from_vec(b, t.dims(), &Device::Cpu)?)?;
            continue;
        }
        if name.ends_with("bias") {
            var.set(&t.zeros_like()?)?;
            continue;
        }
        let dims = t.dims().to_vec();
        let fan_in: usize = dims.iter().skip(1).product();
        let bound = (6.0 / fan_in.max(1) as f64).sqrt();
        let data = Init::Uniform { bound }.draw(t.elem_count(), &mut rng);
        var.set(&Tensor::from_vec(data, dims, &Device::Cpu)?)?;
    }
    Ok((vm, net))
}

fn sorted_vars(vm: &VarMap) -> Vec<(String, Var)> {
    let data = vm.data().lock().map(|d| d.clone()).unwrap_or_default();
    let mut vars: Vec<(String, Var)> = data.into_iter().collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    vars
}

/// A copy of every weight, by name.
pub fn snapshot(vm: &VarMap) -> Result<HashMap<String, Tensor>, WorldModelError> {
    sorted_vars(vm)
        .into_iter()
        .map(|(n, v)| Ok((n, v.as_tensor().copy()?)))
        .collect()
}

/// One training sample: guidance and its ground-truth target.
struct Sample {
    guidance: Guidance,
    target: SemanticPano,
}

/// Rotates and mirrors a sample: its guidance and target are turned by a random multiple of
/// a pixel column about z and mirrored with probability ½, the same as rotating and
/// mirroring the whole world, since panoramas are world-aligned.
fn augment(guidance: &Guidance, target: &SemanticPano, rng: &mut ChaCha8Rng) -> Sample {
    let size = guidance.size;
    let cols = rng.random_range(0..size.width.max(1));
    let mirror = rng.random_bool(0.5);
    let t = SemanticPano {
        size,
        class: transform_columns(&target.class, size, cols, mirror),
        depth: transform_columns(&target.depth, size, cols, mirror),
        instance: transform_columns(&target.instance, size, cols, mirror),
    };
    Sample {
        guidance: guidance.transformed(cols, mirror),
        target: t,
    }
}

/// The loss of a batch, with z sampled from the posterior; returns (total, ce, l1, kl).
/// Loss = `CE + 100 · L1(depth) + 0.5 · KL(q ‖ p)`. The class cross-entropy runs over every
/// pixel, void included (void is most pixels: REVERIE's annotations are sparse); the depth
/// L1 counts only pixels annotated in the ground truth (void has no depth) and is divided by
/// all pixels, depth in units of `max_depth_m`; the KL is summed over the channels of each
/// latent position and averaged over positions and batch.
fn batch_loss(
    net: &Net,
    samples: &[Sample],
    cfg: &TrainConfig,
    rng: &mut ChaCha8Rng,
) -> Result<(Tensor, [f32; 3]), WorldModelError> {
    let nc = &cfg.net;
    let gs: Vec<&Guidance> = samples.iter().map(|s| &s.guidance).collect();
    let ts: Vec<&SemanticPano> = samples.iter().map(|s| &s.target).collect();
    let x = guidance_tensor(&gs, nc)?;
    let t = target_tensor(&ts, nc)?;
    let enc = net.encode(&x)?;
    let prior = net.prior(&enc)?;
    let post = net.posterior(&t, &enc)?;
    let (b, c, h, w) = post.mu.dims4()?;
    let eps = tensor(normal_noise(rng, b * c * h * w), (b, c, h, w))?;
    let z = (&post.mu + (&post.logvar * 0.5)?.exp()?.mul(&eps)?)?;
    let out = net.decode(&enc, &z)?;
    let n = nc.height * nc.width;
    let classes: Vec<u32> = ts
        .iter()
        .flat_map(|p| p.class.iter().map(|&c| u32::from(c)))
        .collect();
    let classes = Tensor::from_vec(classes, b * n, &Device::Cpu)?;
    let logits = out
        .logits
        .permute((0, 2, 3, 1))?
        .reshape((b * n, r2r::categories::NUM_CLASSES))?;
    let ce = candle_nn::loss::cross_entropy(&logits, &classes)?;
    let depth: Vec<f32> = ts
        .iter()
        .flat_map(|p| {
            p.depth
                .iter()
                .map(|&d| (d / nc.max_depth_m).clamp(0.0, 1.0))
        })
        .collect();
    let mask: Vec<f32> = ts
        .iter()
        .flat_map(|p| p.class.iter().map(|&c| if c == 0 { 0.0 } else { 1.0 }))
        .collect();
    let depth = tensor(depth, (b, 1, nc.height, nc.width))?;
    let mask = tensor(mask, (b, 1, nc.height, nc.width))?;
    let l1 = ((&out.depth - depth)?.abs()? * mask)?.mean_all()?;
    // KL per latent position (summed over its channels), as SVG sums it over the latent
    // vector: averaged over every element it would be the ELBO's weight (β = 1) and the
    // decoder would lean on ~70 nats of posterior information that the prior mean used at
    // inference cannot supply.
    let kl = (kl_mean(&post, &prior)? * nc.z_channels as f64)?;
    let total = ((&ce + (&l1 * cfg.depth_weight)?)? + (&kl * cfg.kl_weight)?)?;
    let parts = [
        ce.to_scalar::<f32>()?,
        l1.to_scalar::<f32>()?,
        kl.to_scalar::<f32>()?,
    ];
    Ok((total, parts))
}

/// The cloud of a walk's first `k` ground-truth panoramas.
fn context_cloud(
    world: &TrainWorld,
    walk: &Walk,
    k: usize,
    size: PanoSize,
) -> Result<PointCloud, WorldModelError> {
    let g = world.graphs[walk.graph];
    let mut cloud = PointCloud::new(size);
    for &n in &walk.nodes[..k.min(walk.nodes.len())] {
        cloud.add_observed(g.position(n), world.pano(walk.graph, n)?);
    }
    Ok(cloud)
}

/// What a trainer reports: each phase's begin (its steps), every optimisation step, and
/// each phase's end.
pub type Event<'a> = Progress<'a, StepLog, Phase>;

/// Trains a Structure Generator; `on_event` sees every phase and optimisation step.
pub fn train(
    world: &TrainWorld,
    cfg: &TrainConfig,
    on_event: &mut dyn FnMut(Event<'_>),
) -> Result<Trained, WorldModelError> {
    let size = check(world, cfg)?;
    let (vm, net) = new_net(&cfg.net, cfg.seed)?;
    let mut optimiser = Optimiser {
        opt: AdamW::new(
            vm.all_vars(),
            ParamsAdamW {
                lr: cfg.lr,
                weight_decay: 1e-4,
                ..ParamsAdamW::default()
            },
        )?,
        start: Instant::now(),
    };
    let cumulative = cumulative_sizes(world);

    on_event(Progress::Begin {
        steps: cfg.tf_steps,
    });
    for step in 0..cfg.tf_steps {
        let mut rng = step_rng(cfg.seed, 1, step as u64);
        let samples = teacher_forcing_batch(world, &cumulative, cfg, size, step, &mut rng)?;
        let log = optimiser.step(&net, &samples, cfg, &mut rng, Phase::TeacherForcing, step)?;
        on_event(Progress::Step(&log));
    }
    on_event(Progress::End(&Phase::TeacherForcing));
    let teacher_forcing = snapshot(&vm)?;
    let tf_calibration = calibrate_void_offset(&net, world, cfg.seed)?;

    on_event(Progress::Begin {
        steps: cfg.rec_steps,
    });
    let mut step = 0;
    let mut round = 0u64;
    while step < cfg.rec_steps {
        let mut rng = step_rng(cfg.seed, 2, round);
        round += 1;
        let rollout = Rollout {
            world,
            cumulative: &cumulative,
            cfg,
            size,
            void_offset: tf_calibration.void_offset,
        };
        rollout.run(&net, &mut optimiser, &mut step, &mut rng, on_event)?;
    }
    on_event(Progress::End(&Phase::Recurrent));
    let rec_calibration = calibrate_void_offset(&net, world, cfg.seed)?;
    Ok(Trained {
        net: cfg.net.clone(),
        teacher_forcing,
        recurrent: snapshot(&vm)?,
        tf_calibration,
        rec_calibration,
    })
}

/// The panorama size of the network, after checking that `world` and `cfg` can be trained.
fn check(world: &TrainWorld, cfg: &TrainConfig) -> Result<PanoSize, WorldModelError> {
    if world.graphs.is_empty() {
        return Err(WorldModelError::Invalid("no train scans to walk".into()));
    }
    if cfg.min_len < 2 || cfg.max_len < cfg.min_len || cfg.batch == 0 {
        return Err(WorldModelError::Invalid(format!(
            "walks of {}..={} viewpoints in batches of {} cannot be trained on",
            cfg.min_len, cfg.max_len, cfg.batch
        )));
    }
    let size = PanoSize {
        height: cfg.net.height,
        width: cfg.net.width,
    };
    if world.gt.settings().size != size {
        return Err(WorldModelError::Invalid(format!(
            "ground truth is {}x{}, the network takes {}x{}",
            world.gt.settings().size.height,
            world.gt.settings().size.width,
            size.height,
            size.width
        )));
    }
    Ok(size)
}

/// One teacher-forcing batch: walks with ground-truth context and a later target each,
/// the context shrinking from all but the last viewpoint to one over the phase.
fn teacher_forcing_batch(
    world: &TrainWorld,
    cumulative: &[usize],
    cfg: &TrainConfig,
    size: PanoSize,
    step: usize,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Sample>, WorldModelError> {
    let progress = step as f64 / cfg.tf_steps.saturating_sub(1).max(1) as f64;
    let walks: Vec<Walk> = (0..cfg.batch)
        .map(|_| draw_walk(world, cumulative, (cfg.min_len, cfg.max_len), rng))
        .collect();
    let picks: Vec<(usize, usize, u64)> = walks
        .iter()
        .map(|w| {
            let l = w.nodes.len();
            let k = ((l - 1) as f64 - progress * (l - 2) as f64).round() as usize;
            let k = k.clamp(1, l - 1);
            (k, rng.random_range(k..l), rng.random())
        })
        .collect();
    walks
        .par_iter()
        .zip(&picks)
        .map(|(w, &(k, j, aug_seed))| {
            let g = world.graphs[w.graph];
            let cloud = context_cloud(world, w, k, size)?;
            let guidance = cloud.guidance(g.position(w.nodes[j]));
            let mut arng = ChaCha8Rng::seed_from_u64(aug_seed);
            Ok(augment(
                &guidance,
                world.pano(w.graph, w.nodes[j])?,
                &mut arng,
            ))
        })
        .collect()
}

/// The optimiser and the clock of a run.
struct Optimiser {
    opt: AdamW,
    start: Instant,
}

impl Optimiser {
    /// One optimisation step on `samples`, step `step` of `phase` and its schedule.
    fn step(
        &mut self,
        net: &Net,
        samples: &[Sample],
        cfg: &TrainConfig,
        rng: &mut ChaCha8Rng,
        phase: Phase,
        step: usize,
    ) -> Result<StepLog, WorldModelError> {
        let (steps, schedule) = schedule(cfg, phase);
        let lr = schedule.at(step);
        self.opt.set_learning_rate(lr);
        let (loss, parts) = batch_loss(net, samples, cfg, rng)?;
        self.opt.backward_step(&loss)?;
        Ok(StepLog {
            phase,
            step,
            steps,
            samples: samples.len(),
            lr,
            loss: loss.to_scalar::<f32>()?,
            ce: parts[0],
            l1: parts[1],
            kl: parts[2],
            secs: self.start.elapsed().as_secs_f64(),
        })
    }
}

/// A phase's steps and learning rate: cosine decay to a tenth of its peak, after 100
/// warm-up steps in teacher forcing (from `lr`) and none in recurrent training (from
/// `rec_lr`).
fn schedule(cfg: &TrainConfig, phase: Phase) -> (usize, CosineSchedule) {
    let (peak, warmup, steps) = match phase {
        Phase::TeacherForcing => (cfg.lr, 100, cfg.tf_steps),
        Phase::Recurrent => (cfg.rec_lr, 0, cfg.rec_steps),
    };
    let schedule = CosineSchedule {
        peak,
        floor: peak / 10.0,
        warmup,
        steps,
    };
    (steps, schedule)
}

/// One round of recurrent training: a batch of walks rolled out step by step, each step
/// of the rollout one optimisation step.
struct Rollout<'a> {
    world: &'a TrainWorld<'a>,
    cumulative: &'a [usize],
    cfg: &'a TrainConfig,
    size: PanoSize,
    void_offset: f32,
}

impl Rollout<'_> {
    /// Rolls a new batch of walks out, counting optimisation steps in `step` (and stopping
    /// at the phase's last).
    fn run(
        &self,
        net: &Net,
        optimiser: &mut Optimiser,
        step: &mut usize,
        rng: &mut ChaCha8Rng,
        on_event: &mut dyn FnMut(Event<'_>),
    ) -> Result<(), WorldModelError> {
        let (world, cfg) = (self.world, self.cfg);
        let walks: Vec<Walk> = (0..cfg.batch)
            .map(|_| draw_walk(world, self.cumulative, (cfg.min_len, cfg.max_len), rng))
            .collect();
        let contexts: Vec<usize> = walks
            .iter()
            .map(|w| rng.random_range(1..=cfg.rec_max_context.min(w.nodes.len() - 1).max(1)))
            .collect();
        let mut clouds = walks
            .iter()
            .zip(&contexts)
            .map(|(w, &k)| context_cloud(world, w, k, self.size))
            .collect::<Result<Vec<_>, _>>()?;
        let first = contexts.iter().copied().min().unwrap_or(1);
        let last = walks.iter().map(|w| w.nodes.len()).max().unwrap_or(0);
        for j in first..last {
            if *step >= cfg.rec_steps {
                break;
            }
            let active: Vec<usize> = (0..walks.len())
                .filter(|&i| contexts[i] <= j && j < walks[i].nodes.len())
                .collect();
            let guidance: Vec<Guidance> = active
                .par_iter()
                .map(|&i| {
                    let w = &walks[i];
                    clouds[i].guidance(world.graphs[w.graph].position(w.nodes[j]))
                })
                .collect();
            let aug_seeds: Vec<u64> = active.iter().map(|_| rng.random()).collect();
            let samples = active
                .iter()
                .zip(&guidance)
                .zip(&aug_seeds)
                .map(|((&i, g), &s)| {
                    let w = &walks[i];
                    let mut arng = ChaCha8Rng::seed_from_u64(s);
                    Ok(augment(g, world.pano(w.graph, w.nodes[j])?, &mut arng))
                })
                .collect::<Result<Vec<_>, WorldModelError>>()?;
            // The rollout: the model's own prediction (prior mean and void offset, as at
            // inference) joins each walk's memory before the weights move.
            let preds = predict_net(net, &guidance, Latent::Mean, self.void_offset)?;
            for (&i, p) in active.iter().zip(&preds) {
                let w = &walks[i];
                clouds[i].add_predicted(world.graphs[w.graph].position(w.nodes[j]), p);
            }
            let log = optimiser.step(net, &samples, cfg, rng, Phase::Recurrent, *step)?;
            on_event(Progress::Step(&log));
            *step += 1;
        }
        Ok(())
    }
}

/// The generator of one step of one phase.
fn step_rng(seed: u64, phase: u64, step: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(phase << 40 | step);
    rng
}
