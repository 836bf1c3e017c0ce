//! The dual encoder.
//!
//! - Text: token embeddings + learned embeddings of the position from the start and from
//!   the end (instructions name the goal last) → self-attention blocks (padding masked out
//!   of the keys) → [masked mean, masked max] over tokens → linear → unit vector.
//! - Trajectory: each step's [`STEP_DIM`](crate::steps::STEP_DIM) numbers → two ReLU layers
//!   → a forward LSTM over the steps → [its state at the last step, the last step's own
//!   encoding (the view where the agent stops)] → linear → unit vector.
//! - Score: `exp(log_scale) · cos`, `log_scale` learned.
//! - Weights: a safetensors file beside a JSON file holding the [`ModelConfig`] and the
//!   training record, drawn by the seeded initialisation of `agents::nn` in a fixed order;
//!   the linear and LSTM layers and dropout are `agents::nn`'s.

use std::collections::HashMap;
use std::path::Path;

use agents::nn::{dropout, Init, Linear, Lstm};
use candle_core::{DType, Device, Tensor, Var, D};
use candle_nn::VarMap;
use r2r::NavGraph;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::steps::{is_step_dim, write_steps, STEP_DIM, STEP_DIM_V2};
use crate::{CompatError, TrajectoryInput};

/// The format tag of the JSON file beside a checkpoint.
pub const FORMAT: &str = "vln-bench compat v1";

/// The architecture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Tokenizer vocabulary size (the embedding table's rows).
    pub vocab_size: usize,
    /// Instructions are cut to this many tokens.
    pub max_tokens: usize,
    /// Token embedding size.
    pub embed_dim: usize,
    /// Width of the feed-forward layer of each text block.
    pub text_hidden: usize,
    /// Self-attention blocks of the text encoder.
    pub text_layers: usize,
    /// Numbers per trajectory step: [`STEP_DIM`] (the structure alone) or [`STEP_DIM_V2`]
    /// (every layer of the direction-of-travel view).
    pub step_dim: usize,
    /// Width of the per-step layers.
    pub step_hidden: usize,
    /// Hidden size of the trajectory LSTM.
    pub traj_hidden: usize,
    /// Size of the joint space.
    pub out_dim: usize,
    /// Dropout on token embeddings and step encodings during training.
    pub dropout: f32,
}

impl ModelConfig {
    /// The shipped architecture for a vocabulary of `vocab_size` tokens.
    pub fn new(vocab_size: usize) -> Self {
        ModelConfig {
            vocab_size,
            max_tokens: 80,
            embed_dim: 128,
            text_hidden: 256,
            text_layers: 1,
            step_dim: STEP_DIM,
            step_hidden: 128,
            traj_hidden: 128,
            out_dim: 128,
            // Chosen on val_seen by the selection score auc + r_at_1 + progress_consistency
            // (`docs/decisions/compat-dropout.md`).
            dropout: 0.3,
        }
    }
}

/// The JSON file beside the weights: the architecture and how the weights were trained.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// [`FORMAT`].
    pub format: String,
    /// The architecture.
    pub config: ModelConfig,
    /// How it was trained (free-form record written by the trainer).
    #[serde(default)]
    pub training: serde_json::Value,
}

/// Where parameters come from: drawn from a seeded generator into a [`VarMap`], or taken
/// from a checkpoint's tensors.
enum Source<'a> {
    Init {
        rng: Box<ChaCha8Rng>,
        map: &'a VarMap,
    },
    Load {
        tensors: HashMap<String, Tensor>,
        file: &'a Path,
    },
}

impl Source<'_> {
    fn param(&mut self, name: &str, shape: &[usize], init: Init) -> Result<Tensor, CompatError> {
        match self {
            Source::Init { rng, map } => {
                let values = init.draw(shape.iter().product(), rng.as_mut());
                let var = Var::from_tensor(&Tensor::from_vec(values, shape, &Device::Cpu)?)?;
                let t = var.as_tensor().clone();
                map.data()
                    .lock()
                    .map_err(|_| CompatError::Input("the parameter store is poisoned".into()))?
                    .insert(name.to_string(), var);
                Ok(t)
            }
            Source::Load { tensors, file } => {
                let bad = |msg: String| CompatError::Checkpoint {
                    path: file.display().to_string(),
                    msg,
                };
                let t = tensors
                    .remove(name)
                    .ok_or_else(|| bad(format!("tensor {name} is missing")))?;
                if t.dims() != shape {
                    return Err(bad(format!(
                        "tensor {name} has shape {:?}, the config says {shape:?}",
                        t.dims()
                    )));
                }
                if t.dtype() != DType::F32 {
                    return Err(bad(format!("tensor {name} is {:?}, not f32", t.dtype())));
                }
                Ok(t)
            }
        }
    }
}

/// A linear layer with a bias, both drawn uniformly in ±1/√`inp`.
fn linear(src: &mut Source<'_>, name: &str, inp: usize, out: usize) -> Result<Linear, CompatError> {
    let init = Init::fan_in(inp);
    let w = src.param(&format!("{name}.weight"), &[out, inp], init)?;
    let b = src.param(&format!("{name}.bias"), &[out], init)?;
    Ok(Linear::new(&w, Some(b))?)
}

/// An LSTM layer, its weights drawn uniformly in ±1/√`hidden` and its forget gate open.
fn lstm(src: &mut Source<'_>, name: &str, inp: usize, hidden: usize) -> Result<Lstm, CompatError> {
    let init = Init::fan_in(hidden);
    let w_ih = src.param(&format!("{name}.w_ih"), &[4 * hidden, inp], init)?;
    let w_hh = src.param(&format!("{name}.w_hh"), &[4 * hidden, hidden], init)?;
    let b = src.param(
        &format!("{name}.bias"),
        &[4 * hidden],
        Init::ForgetGate { hidden },
    )?;
    Ok(Lstm::new(&w_ih, &w_hh, b)?)
}

/// Runs `lstm` forward over the steps whose [input projections](Lstm::project) are
/// `gates_in` (each `[batch, 4 · hidden]`) with `mask` (`[batch, time]`, 1 = real step),
/// and returns the final state `[batch, hidden]`.
///
/// The steps come as separate tensors: in training, slices of one `[batch, time, inp]`
/// tensor would make the backward pass write a gradient the size of the whole tensor,
/// once per step, which made training ten times slower.
fn run_lstm(lstm: &Lstm, gates_in: &[Tensor], mask: &Tensor) -> candle_core::Result<Tensor> {
    let b = mask.dim(0)?;
    let mut h = Tensor::zeros((b, lstm.hidden()), DType::F32, mask.device())?;
    let mut c = h.clone();
    for (k, xp) in gates_in.iter().enumerate() {
        (h, c) = lstm.masked_step(xp, &h, &c, &mask.narrow(1, k, 1)?)?;
    }
    Ok(h)
}

/// A self-attention block (one head, post-norm): attention, then a ReLU feed-forward
/// layer, each with a residual connection and layer normalisation. Its cost in tensor
/// operations does not grow with the instruction's length, unlike a recurrent encoder's.
#[derive(Debug, Clone)]
struct Block {
    qkv: Linear,
    out: Linear,
    ff1: Linear,
    ff2: Linear,
    norm1: (Tensor, Tensor),
    norm2: (Tensor, Tensor),
    dim: usize,
}

impl Block {
    fn new(
        src: &mut Source<'_>,
        name: &str,
        dim: usize,
        hidden: usize,
    ) -> Result<Self, CompatError> {
        let norm = |src: &mut Source<'_>, n: &str| -> Result<(Tensor, Tensor), CompatError> {
            Ok((
                src.param(&format!("{name}.{n}.weight"), &[dim], Init::Const(1.0))?,
                src.param(&format!("{name}.{n}.bias"), &[dim], Init::Const(0.0))?,
            ))
        };
        Ok(Block {
            qkv: linear(src, &format!("{name}.qkv"), dim, 3 * dim)?,
            out: linear(src, &format!("{name}.out"), dim, dim)?,
            ff1: linear(src, &format!("{name}.ff1"), dim, hidden)?,
            ff2: linear(src, &format!("{name}.ff2"), hidden, dim)?,
            norm1: norm(src, "norm1")?,
            norm2: norm(src, "norm2")?,
            dim,
        })
    }

    /// `x` is `[batch · time, dim]`, `key_bias` `[batch, 1, time]`.
    fn forward(
        &self,
        x: &Tensor,
        key_bias: &Tensor,
        b: usize,
        t: usize,
    ) -> candle_core::Result<Tensor> {
        let d = self.dim;
        let qkv = self.qkv.forward(x)?.reshape((b, t, 3 * d))?;
        let q = qkv.narrow(2, 0, d)?.contiguous()?;
        let k = qkv.narrow(2, d, d)?.contiguous()?;
        let v = qkv.narrow(2, 2 * d, d)?.contiguous()?;
        let att = (q.matmul(&k.t()?)? / (d as f64).sqrt())?.broadcast_add(key_bias)?;
        let att = candle_nn::ops::softmax(&att, D::Minus1)?;
        let y = att.matmul(&v)?.reshape((b * t, d))?;
        let x = layer_norm(&(x + self.out.forward(&y)?)?, &self.norm1)?;
        let f = self.ff2.forward(&self.ff1.forward(&x)?.relu()?)?;
        layer_norm(&(x + f)?, &self.norm2)
    }
}

/// Layer normalisation over the last dimension.
fn layer_norm(x: &Tensor, (w, b): &(Tensor, Tensor)) -> candle_core::Result<Tensor> {
    let mean = x.mean_keepdim(D::Minus1)?;
    let c = x.broadcast_sub(&mean)?;
    let var = c.sqr()?.mean_keepdim(D::Minus1)?;
    c.broadcast_div(&(var + 1e-5)?.sqrt()?)?
        .broadcast_mul(w)?
        .broadcast_add(b)
}

/// Token ids, padded: `[batch, time]` ids, the mask and the lengths.
struct PaddedTokens {
    ids: Tensor,
    /// Position of each token from the start, and from the end (0 = last token).
    from_start: Tensor,
    from_end: Tensor,
    mask: Tensor,
    lengths: Vec<usize>,
    time: usize,
}

/// Trajectory steps, padded: `[batch, time, step_dim]`, the mask and a one-hot of the last
/// step.
pub(crate) struct PaddedSteps {
    steps: Tensor,
    mask: Tensor,
    last: Tensor,
}

impl PaddedSteps {
    /// Builds the step features of every trajectory (each with its own graph).
    pub(crate) fn build(
        batch: &[(&NavGraph, TrajectoryInput<'_>)],
        step_dim: usize,
    ) -> Result<Self, CompatError> {
        let n = batch.len();
        let time = batch
            .iter()
            .map(|(_, t)| t.nodes.len())
            .max()
            .unwrap_or(1)
            .max(1);
        let mut steps = vec![0.0f32; n * time * step_dim];
        let mut mask = vec![0.0f32; n * time];
        let mut last = vec![0.0f32; n * time];
        for (i, (g, traj)) in batch.iter().enumerate() {
            let len = traj.nodes.len();
            let start = i * time * step_dim;
            write_steps(g, traj, step_dim, &mut steps[start..start + len * step_dim])?;
            mask[i * time..i * time + len].fill(1.0);
            last[i * time + len - 1] = 1.0;
        }
        let dev = Device::Cpu;
        Ok(PaddedSteps {
            steps: Tensor::from_vec(steps, (n, time, step_dim), &dev)?,
            mask: Tensor::from_vec(mask, (n, time), &dev)?,
            last: Tensor::from_vec(last, (n, time, 1), &dev)?,
        })
    }

    /// Multiplies every step of trajectory `i` by `scale[i]` (`step_dim` numbers each):
    /// training's environment dropout.
    pub(crate) fn scale_steps(&mut self, scale: &[Vec<f32>]) -> Result<(), CompatError> {
        let (n, _, dim) = self.steps.dims3()?;
        if scale.len() != n || scale.iter().any(|s| s.len() != dim) {
            return Err(CompatError::Input(format!(
                "{} step scales for {n} trajectories of {dim} numbers per step",
                scale.len()
            )));
        }
        let flat: Vec<f32> = scale.iter().flatten().copied().collect();
        let s = Tensor::from_vec(flat, (n, 1, dim), &Device::Cpu)?;
        self.steps = self.steps.broadcast_mul(&s)?;
        Ok(())
    }
}

fn l2_normalize(x: &Tensor) -> candle_core::Result<Tensor> {
    let norm = (x.sqr()?.sum_keepdim(D::Minus1)? + 1e-12)?.sqrt()?;
    x.broadcast_div(&norm)
}

/// The `format` field every checkpoint config starts with.
#[derive(Deserialize)]
struct FormatOnly {
    format: String,
}

/// The format tag of the JSON beside `weights` (which must exist).
pub(crate) fn checkpoint_format(weights: &Path) -> Result<String, CompatError> {
    let (_, text) = read_config_text(weights)?;
    let f: FormatOnly = serde_json::from_str(&text).map_err(|e| CompatError::Checkpoint {
        path: weights.with_extension("json").display().to_string(),
        msg: format!("not a compat config: {e}"),
    })?;
    Ok(f.format)
}

/// The JSON file's path and text beside `weights`; the weights must exist.
fn read_config_text(weights: &Path) -> Result<(std::path::PathBuf, String), CompatError> {
    if !weights.is_file() {
        return Err(CompatError::Checkpoint {
            path: weights.display().to_string(),
            msg: "no such file; train one with `vln-bench train compat`".into(),
        });
    }
    let config_file = weights.with_extension("json");
    let text = std::fs::read_to_string(&config_file).map_err(|e| CompatError::Checkpoint {
        path: config_file.display().to_string(),
        msg: e.to_string(),
    })?;
    Ok((config_file, text))
}

/// Reads a checkpoint: its JSON config (of type `M`, whose `format` must be `format`) and
/// its tensors. Every problem is an error naming the file.
pub(crate) fn read_checkpoint<M: serde::de::DeserializeOwned>(
    weights: &Path,
    format: &str,
) -> Result<(M, HashMap<String, Tensor>), CompatError> {
    let (config_file, text) = read_config_text(weights)?;
    let meta_err = |msg: String| CompatError::Checkpoint {
        path: config_file.display().to_string(),
        msg,
    };
    let tag: FormatOnly =
        serde_json::from_str(&text).map_err(|e| meta_err(format!("not a compat config: {e}")))?;
    if tag.format != format {
        return Err(meta_err(format!(
            "format {:?}, expected {format:?}",
            tag.format
        )));
    }
    let meta: M =
        serde_json::from_str(&text).map_err(|e| meta_err(format!("not a compat config: {e}")))?;
    let tensors = candle_core::safetensors::load(weights, &Device::Cpu).map_err(|e| {
        CompatError::Checkpoint {
            path: weights.display().to_string(),
            msg: format!("unreadable ({e})"),
        }
    })?;
    agents::nn::check_finite(&tensors).map_err(|msg| CompatError::Checkpoint {
        path: weights.display().to_string(),
        msg,
    })?;
    Ok((meta, tensors))
}

/// An error naming a tensor of `file` that no model took.
pub(crate) fn no_extra_tensors(
    rest: &HashMap<String, Tensor>,
    file: &Path,
) -> Result<(), CompatError> {
    match rest.keys().min() {
        Some(extra) => Err(CompatError::Checkpoint {
            path: file.display().to_string(),
            msg: format!("holds tensor {extra}, which the config does not have"),
        }),
        None => Ok(()),
    }
}

/// The compatibility model (one network; see [`crate::Ensemble`] for what scores).
#[derive(Clone)]
pub struct CompatModel {
    config: ModelConfig,
    embedding: Tensor,
    pos_start: Tensor,
    pos_end: Tensor,
    text_blocks: Vec<Block>,
    text_proj: Linear,
    step1: Linear,
    step2: Linear,
    traj: Lstm,
    traj_proj: Linear,
    log_scale: Tensor,
}

impl std::fmt::Debug for CompatModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CompatModel")
            .field("config", &self.config)
            .finish()
    }
}

impl CompatModel {
    fn build(config: &ModelConfig, src: &mut Source<'_>) -> Result<Self, CompatError> {
        if !is_step_dim(config.step_dim) {
            return Err(CompatError::Input(format!(
                "the model reads {} numbers per step, this build writes {STEP_DIM} or {STEP_DIM_V2}",
                config.step_dim
            )));
        }
        let c = config;
        let embedding = src.param(
            "text.embedding",
            &[c.vocab_size, c.embed_dim],
            Init::Normal { std: 0.1 },
        )?;
        let pos_start = src.param(
            "text.pos_start",
            &[c.max_tokens, c.embed_dim],
            Init::Normal { std: 0.1 },
        )?;
        let pos_end = src.param(
            "text.pos_end",
            &[c.max_tokens, c.embed_dim],
            Init::Normal { std: 0.1 },
        )?;
        let text_blocks = (0..c.text_layers)
            .map(|i| Block::new(src, &format!("text.block{i}"), c.embed_dim, c.text_hidden))
            .collect::<Result<Vec<_>, _>>()?;
        let text_proj = linear(src, "text.proj", 2 * c.embed_dim, c.out_dim)?;
        let step1 = linear(src, "traj.step1", c.step_dim, c.step_hidden)?;
        let step2 = linear(src, "traj.step2", c.step_hidden, c.step_hidden)?;
        let traj = lstm(src, "traj.lstm", c.step_hidden, c.traj_hidden)?;
        let traj_proj = linear(src, "traj.proj", c.traj_hidden + c.step_hidden, c.out_dim)?;
        let log_scale = src.param("log_scale", &[1], Init::Const(10f64.ln()))?;
        Ok(CompatModel {
            config: config.clone(),
            embedding,
            pos_start,
            pos_end,
            text_blocks,
            text_proj,
            step1,
            step2,
            traj,
            traj_proj,
            log_scale,
        })
    }

    /// A freshly initialised model whose parameters are variables of `map`, drawn from a
    /// generator seeded with `seed`.
    pub fn init(config: &ModelConfig, map: &VarMap, seed: u64) -> Result<Self, CompatError> {
        let mut src = Source::Init {
            rng: Box::new(ChaCha8Rng::seed_from_u64(seed)),
            map,
        };
        Self::build(config, &mut src)
    }

    /// Loads `<stem>.safetensors` with its `<stem>.json` beside it (`weights` is the
    /// safetensors file). Every problem is an error naming the file.
    pub fn load(weights: &Path) -> Result<(Self, CheckpointMeta), CompatError> {
        let (meta, tensors) = read_checkpoint::<CheckpointMeta>(weights, FORMAT)?;
        let (model, rest) = Self::from_tensors(&meta.config, tensors, weights)?;
        no_extra_tensors(&rest, weights)?;
        Ok((model, meta))
    }

    /// A model of `config` whose parameters are taken out of `tensors` (read from `file`);
    /// returns the tensors left over.
    pub(crate) fn from_tensors(
        config: &ModelConfig,
        tensors: HashMap<String, Tensor>,
        file: &Path,
    ) -> Result<(Self, HashMap<String, Tensor>), CompatError> {
        let mut src = Source::Load { tensors, file };
        let model = Self::build(config, &mut src)?;
        let rest = match src {
            Source::Load { tensors, .. } => tensors,
            Source::Init { .. } => HashMap::new(),
        };
        Ok((model, rest))
    }

    /// The architecture.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// The current score scale.
    pub fn scale(&self) -> Result<f32, CompatError> {
        Ok(self.log_scale.exp()?.reshape(())?.to_scalar::<f32>()?)
    }

    fn pad_tokens(&self, batch: &[&[u32]]) -> Result<PaddedTokens, CompatError> {
        let max = self.config.max_tokens;
        let lengths: Vec<usize> = batch.iter().map(|t| t.len().min(max)).collect();
        let time = lengths.iter().copied().max().unwrap_or(0).max(1);
        let mut ids = vec![0u32; batch.len() * time];
        let mut mask = vec![0.0f32; batch.len() * time];
        let mut from_start = vec![0u32; batch.len() * time];
        let mut from_end = vec![0u32; batch.len() * time];
        for (i, toks) in batch.iter().enumerate() {
            let len = lengths[i];
            for j in 0..len {
                from_start[i * time + j] = j as u32;
                from_end[i * time + j] = (len - 1 - j) as u32;
            }
            for (j, &t) in toks.iter().take(max).enumerate() {
                if t as usize >= self.config.vocab_size {
                    return Err(CompatError::Input(format!(
                        "token id {t} is outside the model's vocabulary of {}",
                        self.config.vocab_size
                    )));
                }
                ids[i * time + j] = t;
                mask[i * time + j] = 1.0;
            }
        }
        let dev = Device::Cpu;
        Ok(PaddedTokens {
            ids: Tensor::from_vec(ids, (batch.len(), time), &dev)?,
            from_start: Tensor::from_vec(from_start, batch.len() * time, &dev)?,
            from_end: Tensor::from_vec(from_end, batch.len() * time, &dev)?,
            mask: Tensor::from_vec(mask, (batch.len(), time), &dev)?,
            lengths,
            time,
        })
    }

    /// Unit text embeddings `[batch, out_dim]`; `train` draws dropout masks.
    pub(crate) fn encode_text(
        &self,
        batch: &[&[u32]],
        train: Option<&mut ChaCha8Rng>,
    ) -> Result<Tensor, CompatError> {
        let p = self.pad_tokens(batch)?;
        let b = batch.len();
        let (t, e) = (p.time, self.config.embed_dim);
        let mut x = (self.embedding.index_select(&p.ids.flatten_all()?, 0)?
            + self.pos_start.index_select(&p.from_start, 0)?)?
        .add(&self.pos_end.index_select(&p.from_end, 0)?)?;
        if let Some(rng) = train {
            x = dropout(&x, self.config.dropout, rng)?;
        }
        // Padding is kept out of the attention by a large negative key bias.
        let key_bias = ((&p.mask - 1.0)? * 1e4)?.reshape((b, 1, t))?;
        for block in &self.text_blocks {
            x = block.forward(&x, &key_bias, b, t)?;
        }
        let x = x.reshape((b, t, e))?;
        let m = p.mask.reshape((b, t, 1))?;
        let inv: Vec<f32> = p.lengths.iter().map(|&l| 1.0 / l.max(1) as f32).collect();
        let inv = Tensor::from_vec(inv, (b, 1), &Device::Cpu)?;
        let mean = x.broadcast_mul(&m)?.sum(1)?.broadcast_mul(&inv)?;
        let max = x.broadcast_add(&((&m - 1.0)? * 1e4)?)?.max(1)?;
        let pooled = Tensor::cat(&[mean, max], 1)?;
        Ok(l2_normalize(&self.text_proj.forward(&pooled)?)?)
    }

    /// Unit trajectory embeddings `[batch, out_dim]` of padded steps; `train` draws dropout
    /// masks.
    pub(crate) fn encode_steps(
        &self,
        p: &PaddedSteps,
        train: Option<&mut ChaCha8Rng>,
    ) -> Result<Tensor, CompatError> {
        let Some(rng) = train else {
            return self.encode_padded(p);
        };
        let (n, time, _) = p.steps.dims3()?;
        let mut gates = Vec::with_capacity(time);
        let mut last = Tensor::zeros((n, self.config.step_hidden), DType::F32, &Device::Cpu)?;
        for k in 0..time {
            let x = self
                .step1
                .forward(&p.steps.narrow(1, k, 1)?.squeeze(1)?)?
                .relu()?;
            let x = dropout(&x, self.config.dropout, rng)?;
            let x = self.step2.forward(&x)?.relu()?;
            last = (last + x.broadcast_mul(&p.last.narrow(1, k, 1)?.squeeze(1)?)?)?;
            gates.push(self.traj.project(&x)?);
        }
        let h = run_lstm(&self.traj, &gates, &p.mask)?;
        let joint = Tensor::cat(&[h, last], 1)?;
        Ok(l2_normalize(&self.traj_proj.forward(&joint)?)?)
    }

    /// [`encode_steps`](Self::encode_steps) without dropout and without gradients: every
    /// step's layers and the LSTM's input gates as one product over all steps, which halves
    /// the time of scoring (tensor operations on small matrices cost more in dispatch than
    /// in arithmetic).
    pub(crate) fn encode_padded(&self, p: &PaddedSteps) -> Result<Tensor, CompatError> {
        let (n, time, dim) = p.steps.dims3()?;
        let hidden = self.config.step_hidden;
        let x = self
            .step1
            .forward(&p.steps.reshape((n * time, dim))?)?
            .relu()?;
        let x = self.step2.forward(&x)?.relu()?;
        let last = x
            .reshape((n, time, hidden))?
            .broadcast_mul(&p.last)?
            .sum(1)?;
        let all = self
            .traj
            .project(&x)?
            .reshape((n, time, 4 * self.config.traj_hidden))?;
        let gates = (0..time)
            .map(|k| all.narrow(1, k, 1)?.squeeze(1)?.contiguous())
            .collect::<candle_core::Result<Vec<_>>>()?;
        let h = run_lstm(&self.traj, &gates, &p.mask)?;
        let joint = Tensor::cat(&[h, last], 1)?;
        Ok(l2_normalize(&self.traj_proj.forward(&joint)?)?)
    }

    /// Unit instruction embeddings of several instructions at once `[batch, out_dim]`.
    pub fn encode_instructions(&self, batch: &[&[u32]]) -> Result<Tensor, CompatError> {
        self.encode_text(batch, None)
    }

    /// The learned log scale (a `[1]` tensor).
    pub(crate) fn log_scale(&self) -> &Tensor {
        &self.log_scale
    }
}

/// Saves a model's variables and its JSON beside them; both written whole, then renamed.
pub fn save_checkpoint(
    map: &VarMap,
    meta: &CheckpointMeta,
    weights: &Path,
) -> Result<(), CompatError> {
    write_checkpoint_files(weights, meta, |tmp| map.save(tmp))
}

/// Writes a checkpoint's weights (by `write`, into a temporary file) and its JSON `meta`
/// beside them; each is written whole, then renamed into place.
pub(crate) fn write_checkpoint_files<M: Serialize>(
    weights: &Path,
    meta: &M,
    write: impl FnOnce(&Path) -> candle_core::Result<()>,
) -> Result<(), CompatError> {
    if let Some(dir) = weights.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| CompatError::io(dir, e))?;
    }
    r2r::fs::write_atomic_with(weights, |tmp| write(tmp).map_err(std::io::Error::other))
        .map_err(|e| CompatError::io(weights, e))?;
    let json = weights.with_extension("json");
    let text = serde_json::to_string_pretty(meta).map_err(|e| CompatError::io(&json, e))?;
    r2r::fs::write_atomic(&json, (text + "\n").as_bytes()).map_err(|e| CompatError::io(&json, e))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::Scorer;
    use r2r::observation::features::Features;
    use r2r::observation::features::FEATURE_DIM;
    use r2r::Node;

    pub(crate) fn small() -> ModelConfig {
        ModelConfig {
            vocab_size: 30,
            max_tokens: 12,
            embed_dim: 8,
            text_hidden: 8,
            text_layers: 1,
            step_dim: STEP_DIM,
            step_hidden: 16,
            traj_hidden: 16,
            out_dim: 8,
            dropout: 0.1,
        }
    }

    pub(crate) fn graph() -> (tempfile::TempDir, NavGraph) {
        let dir = tempfile::tempdir().unwrap();
        r2r::synthetic::write(dir.path(), 3).unwrap();
        let data = r2r::DataDir::open(dir.path()).unwrap();
        let g = r2r::connectivity::load_graph(&data, "synthA").unwrap();
        (dir, g)
    }

    pub(crate) fn feats(n: usize, salt: usize) -> Vec<Features> {
        (0..n)
            .map(|i| {
                (0..FEATURE_DIM)
                    .map(|j| ((i * 31 + j * 7 + salt * 13) % 17) as f32 / 17.0)
                    .collect::<Vec<f32>>()
                    .into()
            })
            .collect()
    }

    #[test]
    fn the_scoring_path_computes_what_training_computes() {
        let (_dir, g) = graph();
        let config = ModelConfig {
            dropout: 0.0,
            ..small()
        };
        let model = CompatModel::init(&config, &VarMap::new(), 3).unwrap();
        let paths: [Vec<Node>; 3] = [vec![0, 1, 2, 3], vec![0], vec![5, 6, 2]];
        let fs: Vec<Vec<Features>> = paths.iter().map(|p| feats(p.len(), 2)).collect();
        let batch: Vec<(&NavGraph, TrajectoryInput<'_>)> = paths
            .iter()
            .zip(&fs)
            .map(|(p, f)| {
                (
                    &g,
                    TrajectoryInput {
                        nodes: p,
                        features: f,
                    },
                )
            })
            .collect();
        let steps = PaddedSteps::build(&batch, STEP_DIM).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let trained = model.encode_steps(&steps, Some(&mut rng)).unwrap();
        let scored = model.encode_padded(&steps).unwrap();
        let diff = (trained - scored)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(diff < 1e-5, "{diff}");
    }

    #[test]
    fn initialisation_is_seeded_and_checkpoints_round_trip() {
        let (_dir, g) = graph();
        let (m1, m2) = (VarMap::new(), VarMap::new());
        let a = CompatModel::init(&small(), &m1, 5).unwrap();
        let b = CompatModel::init(&small(), &m2, 5).unwrap();
        let nodes = [0u32, 1, 5];
        let f = feats(3, 1);
        let input = [TrajectoryInput {
            nodes: &nodes,
            features: &f,
        }];
        let score = |m: &CompatModel| {
            let e = crate::Ensemble::new(vec![m.clone()]).unwrap();
            e.score(&e.embed_instruction(&[1, 2, 3]).unwrap(), &g, &input)
                .unwrap()
        };
        let (sa, sb) = (score(&a), score(&b));
        assert_eq!(sa, sb);
        let tmp = tempfile::tempdir().unwrap();
        let file = tmp.path().join("m.safetensors");
        let meta = CheckpointMeta {
            format: FORMAT.into(),
            config: small(),
            training: serde_json::Value::Null,
        };
        save_checkpoint(&m1, &meta, &file).unwrap();
        let (c, _) = CompatModel::load(&file).unwrap();
        let sc = score(&c);
        assert!((sc[0] - sa[0]).abs() < 1e-6);
        // Truncated weights, a config of another shape, a missing config: errors naming the file.
        let bytes = std::fs::read(&file).unwrap();
        std::fs::write(&file, &bytes[..bytes.len() / 2]).unwrap();
        let e = CompatModel::load(&file).unwrap_err().to_string();
        assert!(e.contains("m.safetensors") && !e.contains('\n'), "{e}");
        std::fs::write(&file, &bytes).unwrap();
        let mut wrong = meta.clone();
        wrong.config.out_dim = 9;
        std::fs::write(
            file.with_extension("json"),
            serde_json::to_string(&wrong).unwrap(),
        )
        .unwrap();
        let e = CompatModel::load(&file).unwrap_err().to_string();
        assert!(e.contains("m.safetensors") && e.contains("shape"), "{e}");
        std::fs::remove_file(file.with_extension("json")).unwrap();
        let e = CompatModel::load(&file).unwrap_err().to_string();
        assert!(e.contains("m.json"), "{e}");
    }
}
