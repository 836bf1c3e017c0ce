//! The follower's network (candle): a bidirectional LSTM over the instruction, an LSTM
//! decoder over steps with soft attention over the 36 views and over the words, and logits
//! over STOP and the navigable neighbours.
//!
//! One decoder step, for a batch of `B` episodes with at most `K` candidates each:
//!
//! ```text
//! α = softmax(tanh(W_k v_i + b) · W_q h)      over the 36 view inputs v_i
//! x = [previous move's candidate input; Σ α_i v_i]
//! h, c = LSTM(x, h, c)
//! β = softmax(ctx_j · W_w h)                  over the words
//! h̃ = tanh(W_o [Σ β_j ctx_j; h])
//! logit_0 = s · W_l h̃                         (s: the learned STOP embedding)
//! logit_k = tanh(W_c u_k + b) · W_l h̃         over the candidate inputs u_k
//! ```
//!
//! Parameters are plain candle `Var`s in a name-sorted map, drawn by the seeded
//! initialisation of [`crate::nn::init`]; the layers are [`crate::nn`]'s.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use candle_core::{DType, Device, Tensor, Var, D};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::inputs::{CAND_DIM, VIEW_DIM};
use crate::error::{AgentError, Result};
use crate::nn::{dropout, Init, Linear, Lstm};
use r2r::geometry::NUM_VIEWS;

/// Added to the logits of padding entries: far below any real logit, still finite so that
/// `0 · bias` stays 0 in the backward pass.
const MASKED: f32 = -1e9;

/// The architecture of a follower.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NetConfig {
    /// Vocabulary size of the tokenizer it reads.
    pub vocab_size: usize,
    /// Word embedding size.
    pub embed_dim: usize,
    /// Decoder hidden size; each direction of the encoder has half of it.
    pub hidden_dim: usize,
    /// Instructions are cut to this many tokens.
    pub max_tokens: usize,
    /// At most this many moves per episode.
    pub max_steps: usize,
    /// Dropout on word embeddings and on the attended hidden state, in training.
    pub dropout: f32,
}

impl NetConfig {
    /// The default architecture for a vocabulary of `vocab_size` tokens.
    pub fn new(vocab_size: usize) -> Self {
        NetConfig {
            vocab_size,
            embed_dim: 128,
            hidden_dim: 256,
            max_tokens: 80,
            max_steps: 15,
            dropout: 0.3,
        }
    }

    fn check(&self) -> std::result::Result<(), String> {
        if self.vocab_size < 2
            || self.embed_dim == 0
            || self.hidden_dim < 2
            || self.hidden_dim & 1 != 0
            || self.max_tokens == 0
            || self.max_steps == 0
            || !(0.0..1.0).contains(&self.dropout)
        {
            return Err(format!("unusable architecture {self:?}"));
        }
        Ok(())
    }
}

/// The names, shapes and initialisations of every parameter.
fn specs(cfg: &NetConfig) -> Vec<(String, Vec<usize>, Init)> {
    let (v, e, h) = (cfg.vocab_size, cfg.embed_dim, cfg.hidden_dim);
    let he = h / 2;
    let mut s: Vec<(String, Vec<usize>, Init)> = Vec::new();
    let mut lin = |name: &str, out: usize, inp: usize, bias: bool| {
        s.push((format!("{name}.weight"), vec![out, inp], Init::fan_in(inp)));
        if bias {
            s.push((format!("{name}.bias"), vec![out], Init::Const(0.0)));
        }
    };
    lin("init_h", h, h, true);
    lin("init_c", h, h, true);
    lin("view_key", h, VIEW_DIM, true);
    lin("view_query", h, h, false);
    lin("word_query", h, h, false);
    lin("out", h, 2 * h, false);
    lin("cand", h, CAND_DIM, true);
    lin("logit_query", h, h, false);
    let mut lstm = |name: &str, inp: usize, hid: usize| {
        s.push((
            format!("{name}.weight_ih"),
            vec![4 * hid, inp],
            Init::fan_in(hid),
        ));
        s.push((
            format!("{name}.weight_hh"),
            vec![4 * hid, hid],
            Init::fan_in(hid),
        ));
        s.push((
            format!("{name}.bias"),
            vec![4 * hid],
            Init::ForgetGate { hidden: hid },
        ));
    };
    lstm("enc_fw", e, he);
    lstm("enc_bw", e, he);
    lstm("dec", CAND_DIM + VIEW_DIM, h);
    s.push(("embedding".into(), vec![v, e], Init::Normal { std: 0.1 }));
    s.push(("stop".into(), vec![h], Init::Normal { std: 0.1 }));
    s
}

/// The trainable parameters, by name. Cloning shares the storage (the clone sees every
/// update).
#[derive(Clone)]
pub struct Params {
    cfg: NetConfig,
    vars: BTreeMap<String, Var>,
}

impl std::fmt::Debug for Params {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Params")
            .field("cfg", &self.cfg)
            .field("tensors", &self.vars.len())
            .finish()
    }
}

impl Params {
    /// Fresh parameters drawn from `seed`.
    pub fn init(cfg: NetConfig, seed: u64) -> Result<Self> {
        cfg.check().map_err(AgentError::Other)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut vars = BTreeMap::new();
        for (name, shape, init) in specs(&cfg) {
            let data = init.draw(shape.iter().product(), &mut rng);
            let var = Var::from_vec(data, shape, &Device::Cpu)?;
            vars.insert(name, var);
        }
        Ok(Params { cfg, vars })
    }

    /// The architecture.
    pub fn config(&self) -> &NetConfig {
        &self.cfg
    }

    /// Number of trainable numbers.
    pub fn num_parameters(&self) -> usize {
        self.vars.values().map(|v| v.elem_count()).sum()
    }

    /// The variables in name order.
    pub fn vars(&self) -> impl Iterator<Item = (&str, &Var)> {
        self.vars.iter().map(|(k, v)| (k.as_str(), v))
    }

    /// The network over these parameters; `tracked` records operations for gradients.
    pub fn net(&self, tracked: bool) -> Result<Net> {
        let get = |name: &str| -> Result<Tensor> {
            let v = self
                .vars
                .get(name)
                .ok_or_else(|| AgentError::Model(format!("no parameter {name}")))?;
            Ok(if tracked {
                v.as_tensor().clone()
            } else {
                v.as_detached_tensor()
            })
        };
        let lin = |name: &str, bias: bool| -> Result<Linear> {
            let b = if bias {
                Some(get(&format!("{name}.bias"))?)
            } else {
                None
            };
            Ok(Linear::new(&get(&format!("{name}.weight"))?, b)?)
        };
        let lstm = |name: &str| -> Result<Lstm> {
            Ok(Lstm::new(
                &get(&format!("{name}.weight_ih"))?,
                &get(&format!("{name}.weight_hh"))?,
                get(&format!("{name}.bias"))?,
            )?)
        };
        Ok(Net {
            cfg: self.cfg,
            embedding: get("embedding")?,
            enc_fw: lstm("enc_fw")?,
            enc_bw: lstm("enc_bw")?,
            init_h: lin("init_h", true)?,
            init_c: lin("init_c", true)?,
            view_key: lin("view_key", true)?,
            view_query: lin("view_query", false)?,
            dec: lstm("dec")?,
            word_query: lin("word_query", false)?,
            out: lin("out", false)?,
            cand: lin("cand", true)?,
            logit_query: lin("logit_query", false)?,
            stop: get("stop")?,
        })
    }

    /// The tensors by name, for saving.
    pub fn tensors(&self) -> HashMap<String, Tensor> {
        self.vars
            .iter()
            .map(|(k, v)| (k.clone(), v.as_detached_tensor()))
            .collect()
    }

    /// Writes the parameters as safetensors.
    pub fn save(&self, path: &Path) -> Result<()> {
        let tensors = self.tensors();
        r2r::fs::write_atomic_with(path, |tmp| {
            candle_core::safetensors::save(&tensors, tmp).map_err(std::io::Error::other)
        })
        .map_err(|e| {
            AgentError::Other(format!(
                "cannot write {}: {}",
                path.display(),
                first_line(&e)
            ))
        })
    }

    /// Parameters of architecture `cfg` read from a safetensors file; a missing, truncated
    /// or mismatched file is an error naming it.
    pub fn load(cfg: NetConfig, path: &Path) -> Result<Self> {
        let err = |msg: String| AgentError::Checkpoint {
            path: path.display().to_string(),
            msg,
        };
        cfg.check().map_err(&err)?;
        let bytes = std::fs::read(path).map_err(|e| err(format!("cannot read: {e}")))?;
        let tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu).map_err(|e| {
            err(format!(
                "not a readable safetensors file ({})",
                first_line(&e)
            ))
        })?;
        Self::from_tensors(cfg, tensors).map_err(err)
    }

    /// Parameters from named tensors, checked against the architecture.
    pub fn from_tensors(
        cfg: NetConfig,
        mut tensors: HashMap<String, Tensor>,
    ) -> std::result::Result<Self, String> {
        crate::nn::check_finite(&tensors)?;
        let mut vars = BTreeMap::new();
        for (name, shape, _) in specs(&cfg) {
            let t = tensors
                .remove(&name)
                .ok_or_else(|| format!("has no tensor {name}"))?;
            if t.dims() != shape.as_slice() || t.dtype() != DType::F32 {
                return Err(format!(
                    "tensor {name} is {:?} {:?}, the architecture needs F32 {shape:?}",
                    t.dtype(),
                    t.dims()
                ));
            }
            let var = Var::from_tensor(&t).map_err(|e| first_line(&e))?;
            vars.insert(name, var);
        }
        if let Some(extra) = tensors.keys().min() {
            return Err(format!(
                "has the tensor {extra}, which the architecture does not"
            ));
        }
        Ok(Params { cfg, vars })
    }
}

fn first_line(e: &impl std::fmt::Display) -> String {
    e.to_string().lines().next().unwrap_or("").to_string()
}

/// The network over one set of parameter tensors (tracked for training or detached).
#[derive(Debug, Clone)]
pub struct Net {
    cfg: NetConfig,
    embedding: Tensor,
    enc_fw: Lstm,
    enc_bw: Lstm,
    init_h: Linear,
    init_c: Linear,
    view_key: Linear,
    view_query: Linear,
    dec: Lstm,
    word_query: Linear,
    out: Linear,
    cand: Linear,
    logit_query: Linear,
    stop: Tensor,
}

/// Dropout masks drawn from a seeded generator (candle's dropout is not seedable).
pub struct Dropout {
    /// Probability of dropping a unit.
    pub p: f32,
    /// The generator.
    pub rng: ChaCha8Rng,
}

impl Dropout {
    fn apply(&mut self, x: &Tensor) -> Result<Tensor> {
        Ok(dropout(x, self.p, &mut self.rng)?)
    }
}

/// The encoded instructions of a batch.
#[derive(Debug, Clone)]
pub struct Encoded {
    /// Per-token context (B, L, H).
    pub ctx: Tensor,
    /// 0 for tokens, a large negative number for padding (B, L).
    pub word_bias: Tensor,
    /// Initial decoder state (B, H).
    pub h: Tensor,
    /// Initial decoder cell (B, H).
    pub c: Tensor,
}

impl Encoded {
    /// The rows `rows` of every tensor (episodes still walking, or beam hypotheses).
    pub fn select(&self, rows: &Tensor) -> Result<Encoded> {
        Ok(Encoded {
            ctx: self.ctx.index_select(rows, 0)?,
            word_bias: self.word_bias.index_select(rows, 0)?,
            h: self.h.index_select(rows, 0)?,
            c: self.c.index_select(rows, 0)?,
        })
    }
}

/// The inputs of one decoder step for a batch of `B` rows with at most `K` candidates.
#[derive(Debug, Clone)]
pub struct StepInputs {
    /// Rows.
    pub batch: usize,
    /// Candidates per row (padded).
    pub max_cands: usize,
    /// View inputs, `B · 36 · VIEW_DIM`.
    pub views: Vec<f32>,
    /// The previous move's candidate input, `B · CAND_DIM` (zeros at the first step).
    pub prev: Vec<f32>,
    /// Candidate inputs, `B · K · CAND_DIM` (zeros for padding).
    pub cands: Vec<f32>,
    /// Number of real candidates of each row.
    pub counts: Vec<usize>,
}

impl StepInputs {
    /// Empty inputs for `batch` rows with at most `max_cands` candidates.
    pub fn new(batch: usize, max_cands: usize) -> Self {
        StepInputs {
            batch,
            max_cands,
            views: Vec::with_capacity(batch * NUM_VIEWS * VIEW_DIM),
            prev: Vec::with_capacity(batch * CAND_DIM),
            cands: Vec::with_capacity(batch * max_cands.max(1) * CAND_DIM),
            counts: Vec::with_capacity(batch),
        }
    }
}

impl Net {
    /// The architecture.
    pub fn config(&self) -> &NetConfig {
        &self.cfg
    }

    /// Encodes a batch of token sequences (each non-empty, at most `max_tokens`).
    pub fn encode(&self, tokens: &[&[u32]], drop: Option<&mut Dropout>) -> Result<Encoded> {
        let b = tokens.len();
        let len = tokens.iter().map(|t| t.len()).max().unwrap_or(0).max(1);
        let dev = &Device::Cpu;
        let mut ids = vec![0u32; b * len];
        let mut mask = vec![0f32; b * len];
        for (i, t) in tokens.iter().enumerate() {
            for (j, &id) in t.iter().enumerate() {
                ids[i * len + j] = id.min(self.cfg.vocab_size as u32 - 1);
                mask[i * len + j] = 1.0;
            }
        }
        // Time-major, so that step t is a contiguous block of B rows.
        let mut ids_tm = vec![0u32; b * len];
        let mut mask_tm = vec![0f32; b * len];
        for i in 0..b {
            for j in 0..len {
                ids_tm[j * b + i] = ids[i * len + j];
                mask_tm[j * b + i] = mask[i * len + j];
            }
        }
        let ids_tm = Tensor::from_vec(ids_tm, b * len, dev)?;
        let mut emb = self.embedding.index_select(&ids_tm, 0)?; // (L·B, E)
        if let Some(d) = drop {
            emb = d.apply(&emb)?;
        }
        let mask_tm = Tensor::from_vec(mask_tm, (len, b, 1), dev)?;
        let he = self.enc_fw.hidden();
        let run = |lstm: &Lstm, order: &mut dyn Iterator<Item = usize>| -> Result<_> {
            let xp = lstm.project(&emb)?; // (L·B, 4He)
            let mut h = Tensor::zeros((b, he), DType::F32, dev)?;
            let mut c = h.clone();
            let mut outs: Vec<Option<Tensor>> = vec![None; len];
            for t in order {
                let x = xp.narrow(0, t * b, b)?;
                // Padding keeps the state: the backward direction starts at each sequence's
                // own end, and the forward one ends there.
                (h, c) = lstm.masked_step(&x, &h, &c, &mask_tm.get(t)?)?;
                outs[t] = Some(h.clone());
            }
            let outs: Vec<Tensor> = outs.into_iter().flatten().collect();
            Ok((Tensor::stack(&outs, 1)?, h, c)) // (B, L, He)
        };
        let (out_f, hf, cf) = run(&self.enc_fw, &mut (0..len))?;
        let (out_b, hb, cb) = run(&self.enc_bw, &mut (0..len).rev())?;
        let ctx = Tensor::cat(&[out_f, out_b], 2)?;
        let h = self.init_h.forward(&Tensor::cat(&[hf, hb], 1)?)?.tanh()?;
        let c = self.init_c.forward(&Tensor::cat(&[cf, cb], 1)?)?;
        let word_bias: Vec<f32> = mask
            .iter()
            .map(|&m| if m > 0.0 { 0.0 } else { MASKED })
            .collect();
        Ok(Encoded {
            ctx,
            word_bias: Tensor::from_vec(word_bias, (b, len), dev)?,
            h,
            c,
        })
    }

    /// One decoder step: log-probabilities (B, 1 + K) over STOP (column 0) and the
    /// candidates, padding at `-1e9`-ish, and the new state.
    pub fn step(
        &self,
        enc: &Encoded,
        h: &Tensor,
        c: &Tensor,
        inputs: &StepInputs,
        drop: Option<&mut Dropout>,
    ) -> Result<(Tensor, Tensor, Tensor)> {
        let dev = &Device::Cpu;
        let (b, k) = (inputs.batch, inputs.max_cands);
        let hd = self.cfg.hidden_dim;
        let views = Tensor::from_slice(&inputs.views, (b * NUM_VIEWS, VIEW_DIM), dev)?;
        // Attention over the views, queried by the previous state.
        let keys = self
            .view_key
            .forward(&views)?
            .tanh()?
            .reshape((b, NUM_VIEWS, hd))?;
        let q = self.view_query.forward(h)?.unsqueeze(2)?; // (B, H, 1)
        let scale = 1.0 / (hd as f64).sqrt();
        let alpha = (keys.matmul(&q)?.squeeze(2)? * scale)?;
        let alpha = candle_nn::ops::softmax(&alpha, D::Minus1)?.unsqueeze(1)?; // (B, 1, 36)
        let seen = alpha
            .matmul(&views.reshape((b, NUM_VIEWS, VIEW_DIM))?)?
            .squeeze(1)?; // (B, VIEW_DIM)
        let prev = Tensor::from_slice(&inputs.prev, (b, CAND_DIM), dev)?;
        let x = Tensor::cat(&[prev, seen], 1)?;
        let (h, c) = self.dec.step(&self.dec.project(&x)?, h, c)?;
        // Attention over the words, queried by the new state.
        let q = self.word_query.forward(&h)?.unsqueeze(2)?;
        let beta = enc
            .ctx
            .matmul(&q)?
            .squeeze(2)?
            .broadcast_add(&enc.word_bias)?;
        let beta = candle_nn::ops::softmax(&beta, D::Minus1)?.unsqueeze(1)?; // (B, 1, L)
        let attended = beta.matmul(&enc.ctx)?.squeeze(1)?; // (B, H)
        let mut ht = self
            .out
            .forward(&Tensor::cat(&[attended, h.clone()], 1)?)?
            .tanh()?;
        if let Some(d) = drop {
            ht = d.apply(&ht)?;
        }
        let q = self.logit_query.forward(&ht)?.unsqueeze(2)?; // (B, H, 1)
        let stop = self.stop.reshape((1, 1, hd))?.broadcast_as((b, 1, hd))?;
        let all = if k > 0 {
            let cands = Tensor::from_slice(&inputs.cands, (b * k, CAND_DIM), dev)?;
            let emb = self.cand.forward(&cands)?.tanh()?.reshape((b, k, hd))?;
            Tensor::cat(&[stop, emb], 1)?
        } else {
            stop.contiguous()?
        };
        let mut bias = vec![0f32; b * (k + 1)];
        for (row, &n) in inputs.counts.iter().enumerate() {
            for slot in &mut bias[row * (k + 1) + 1 + n..(row + 1) * (k + 1)] {
                *slot = MASKED;
            }
        }
        let logits = all
            .matmul(&q)?
            .squeeze(2)?
            .broadcast_add(&Tensor::from_vec(bias, (b, k + 1), dev)?)?;
        let logp = candle_nn::ops::log_softmax(&logits, D::Minus1)?;
        Ok((logp, h, c))
    }
}
