//! The follower's network (candle): a bidirectional LSTM over the instruction, an LSTM
//! decoder over steps with soft attention over the 36 views and over the words, and logits
//! over STOP and the navigable neighbours ([`Net::step`] gives one decoder step).
//!
//! A network that reads every observation layer ([`NetConfig::layout`]) first embeds each
//! view's (and candidate's) caption bag of words and detection scores linearly into
//! [`NetConfig::lang_dim`] and [`NetConfig::det_dim`] numbers, beside the structure block and
//! the geometry. With [`NetConfig::word_match`], the words the decoder attends to are matched
//! against the caption of each candidate's view (the map from tokens to caption words is
//! stored with the weights), a cue that the linear embedding would have to learn word by
//! word. Parameters are plain candle `Var`s in a name-sorted map, drawn by the seeded
//! initialisation of [`crate::nn::init`]; the layers are [`crate::nn`]'s.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use candle_core::{DType, Device, Tensor, Var, D};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::inputs::{Layout, CAND_GEOMETRY, VIEW_GEOMETRY};
use crate::error::{AgentError, Result};
use crate::nn::{dropout, tanh, Init, Linear, Lstm};
use r2r::geometry::NUM_VIEWS;
use r2r::observation::coco::NUM_COCO;
use r2r::observation::features::FEATURES_PER_VIEW;
use r2r::observation::language::MAX_WORDS;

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
    /// Size of the linear embedding of each view's caption bag of words (0: the language
    /// layer is not embedded).
    #[serde(default)]
    pub lang_dim: usize,
    /// Size of the linear embedding of each view's detection scores (0: not embedded).
    #[serde(default)]
    pub det_dim: usize,
    /// Whether the candidates' logits get the instruction–caption word-match cue.
    #[serde(default)]
    pub word_match: bool,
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
            lang_dim: 0,
            det_dim: 0,
            word_match: false,
        }
    }

    /// The layers it reads: every one when it embeds the language or the detections or
    /// matches words, else the structure alone (the v1 network, whose checkpoints have no
    /// such fields).
    pub fn layout(&self) -> Layout {
        Layout {
            all_layers: self.lang_dim > 0 || self.det_dim > 0 || self.word_match,
        }
    }

    /// Numbers of an embedded view input and of an embedded candidate input.
    fn embedded_dims(&self) -> (usize, usize) {
        let seen = if self.layout().all_layers {
            FEATURES_PER_VIEW + self.lang_dim + self.det_dim
        } else {
            FEATURES_PER_VIEW
        };
        (seen + VIEW_GEOMETRY, seen + CAND_GEOMETRY)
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
    let (view_dim, cand_dim) = cfg.embedded_dims();
    let mut s: Vec<(String, Vec<usize>, Init)> = Vec::new();
    let mut lin = |name: &str, out: usize, inp: usize, bias: bool| {
        s.push((format!("{name}.weight"), vec![out, inp], Init::fan_in(inp)));
        if bias {
            s.push((format!("{name}.bias"), vec![out], Init::Const(0.0)));
        }
    };
    lin("init_h", h, h, true);
    lin("init_c", h, h, true);
    lin("view_key", h, view_dim, true);
    lin("view_query", h, h, false);
    lin("word_query", h, h, false);
    lin("out", h, 2 * h, false);
    lin("cand", h, cand_dim, true);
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
    lstm("dec", cand_dim + view_dim, h);
    s.push(("embedding".into(), vec![v, e], Init::Normal { std: 0.1 }));
    s.push(("stop".into(), vec![h], Init::Normal { std: 0.1 }));
    // Drawn after the v1 parameters, so that a v1 network draws exactly what it always did.
    for (name, out, inp) in [
        ("lang_proj", cfg.lang_dim, MAX_WORDS),
        ("det_proj", cfg.det_dim, NUM_COCO),
    ] {
        if out > 0 {
            s.push((format!("{name}.weight"), vec![out, inp], Init::fan_in(inp)));
            s.push((format!("{name}.bias"), vec![out], Init::Const(0.0)));
        }
    }
    if cfg.word_match {
        // Starts without the cue; training finds its weight.
        s.push(("word_match".into(), vec![2], Init::Const(0.0)));
    }
    s
}

/// The name of the map from token ids to caption words stored with the weights of a
/// network with the word-match cue (`u32`; 0: no caption word, `w + 1`: caption word `w`).
const CAPTION_WORDS: &str = "caption_words";

/// The trainable parameters, by name. Cloning shares the storage (the clone sees every
/// update).
#[derive(Clone)]
pub struct Params {
    cfg: NetConfig,
    vars: BTreeMap<String, Var>,
    /// Token id → caption word + 1 (0: none), for the word-match cue; not trained.
    caption_words: Option<Vec<u32>>,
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
        Ok(Params {
            cfg,
            vars,
            caption_words: None,
        })
    }

    /// The same parameters with the map from token ids to caption words that the word-match
    /// cue reads (one entry per token: 0 for none, `w + 1` for caption word `w`).
    pub fn with_caption_words(mut self, map: Vec<u32>) -> Result<Self> {
        if map.len() != self.cfg.vocab_size {
            return Err(AgentError::Other(format!(
                "the caption-word map has {} entries, the vocabulary {} tokens",
                map.len(),
                self.cfg.vocab_size
            )));
        }
        if let Some(&w) = map.iter().find(|&&w| w as usize > MAX_WORDS) {
            return Err(AgentError::Other(format!(
                "the caption-word map names word {w}, beyond the {MAX_WORDS} of the language block"
            )));
        }
        self.caption_words = Some(map);
        Ok(self)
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
        let opt_lin = |name: &str, used: bool| -> Result<Option<Linear>> {
            used.then(|| lin(name, true)).transpose()
        };
        let caption_words = match (&self.caption_words, self.cfg.word_match) {
            (Some(m), true) => Some(m.clone()),
            (None, true) => {
                return Err(AgentError::Model(
                    "the word-match cue needs the map from tokens to caption words".into(),
                ))
            }
            (_, false) => None,
        };
        Ok(Net {
            lang_proj: opt_lin("lang_proj", self.cfg.lang_dim > 0)?,
            det_proj: opt_lin("det_proj", self.cfg.det_dim > 0)?,
            word_match: self.cfg.word_match.then(|| get("word_match")).transpose()?,
            caption_words,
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
        let mut t: HashMap<String, Tensor> = self
            .vars
            .iter()
            .map(|(k, v)| (k.clone(), v.as_detached_tensor()))
            .collect();
        if let Some(m) = &self.caption_words {
            if let Ok(x) = Tensor::from_slice(m, m.len(), &Device::Cpu) {
                t.insert(CAPTION_WORDS.into(), x);
            }
        }
        t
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
        let caption_words = match tensors.remove(CAPTION_WORDS) {
            Some(t) if cfg.word_match => Some(
                t.to_dtype(DType::U32)
                    .and_then(|t| t.to_vec1::<u32>())
                    .map_err(|e| format!("tensor {CAPTION_WORDS}: {}", first_line(&e)))?,
            ),
            Some(_) => {
                return Err(format!(
                    "has the tensor {CAPTION_WORDS}, which the architecture does not"
                ))
            }
            None if cfg.word_match => return Err(format!("has no tensor {CAPTION_WORDS}")),
            None => None,
        };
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
        let params = Params {
            cfg,
            vars,
            caption_words: None,
        };
        match caption_words {
            Some(m) => params.with_caption_words(m).map_err(|e| e.to_string()),
            None => Ok(params),
        }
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
    lang_proj: Option<Linear>,
    det_proj: Option<Linear>,
    word_match: Option<Tensor>,
    caption_words: Option<Vec<u32>>,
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
    /// For the word-match cue: each token's caption word + 1, 0 for none (B, L, `u32`),
    /// and the number of tokens that are caption words, at least 1 (B, 1).
    pub words: Option<(Tensor, Tensor)>,
}

impl Encoded {
    /// The rows `rows` of every tensor (episodes still walking, or beam hypotheses).
    pub fn select(&self, rows: &Tensor) -> Result<Encoded> {
        Ok(Encoded {
            ctx: self.ctx.index_select(rows, 0)?,
            word_bias: self.word_bias.index_select(rows, 0)?,
            h: self.h.index_select(rows, 0)?,
            c: self.c.index_select(rows, 0)?,
            words: match &self.words {
                Some((w, n)) => Some((w.index_select(rows, 0)?, n.index_select(rows, 0)?)),
                None => None,
            },
        })
    }
}

/// The inputs of one decoder step for a batch of `B` rows with at most `K` candidates.
#[derive(Debug, Clone)]
pub struct StepInputs {
    /// What the rows' inputs hold.
    pub layout: Layout,
    /// Rows.
    pub batch: usize,
    /// Candidates per row (padded).
    pub max_cands: usize,
    /// View inputs, `B · 36 · layout.view_dim()`.
    pub views: Vec<f32>,
    /// The previous move's candidate input, `B · layout.cand_dim()` (zeros at the first
    /// step).
    pub prev: Vec<f32>,
    /// Candidate inputs, `B · K · layout.cand_dim()` (zeros for padding).
    pub cands: Vec<f32>,
    /// Number of real candidates of each row.
    pub counts: Vec<usize>,
}

impl StepInputs {
    /// Empty inputs of `layout` for `batch` rows with at most `max_cands` candidates.
    pub fn new(layout: Layout, batch: usize, max_cands: usize) -> Self {
        let cand_dim = layout.cand_dim();
        StepInputs {
            layout,
            batch,
            max_cands,
            views: Vec::with_capacity(batch * NUM_VIEWS * layout.view_dim()),
            prev: Vec::with_capacity(batch * cand_dim),
            cands: Vec::with_capacity(batch * max_cands.max(1) * cand_dim),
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
        let h = tanh(&self.init_h.forward(&Tensor::cat(&[hf, hb], 1)?)?)?;
        let c = self.init_c.forward(&Tensor::cat(&[cf, cb], 1)?)?;
        let word_bias: Vec<f32> = mask
            .iter()
            .map(|&m| if m > 0.0 { 0.0 } else { MASKED })
            .collect();
        let words = match &self.caption_words {
            Some(map) => {
                let w: Vec<u32> = ids
                    .iter()
                    .zip(&mask)
                    .map(|(&id, &m)| {
                        let w = map.get(id as usize).copied().unwrap_or(0);
                        if m > 0.0 {
                            w
                        } else {
                            0
                        }
                    })
                    .collect();
                let counts: Vec<f32> = w
                    .chunks(len)
                    .map(|r| r.iter().filter(|&&x| x > 0).count().max(1) as f32)
                    .collect();
                Some((
                    Tensor::from_vec(w, (b, len), dev)?,
                    Tensor::from_vec(counts, (b, 1), dev)?,
                ))
            }
            None => None,
        };
        Ok(Encoded {
            ctx,
            word_bias: Tensor::from_vec(word_bias, (b, len), dev)?,
            h,
            c,
            words,
        })
    }

    /// Embeds view (`geometry` = 4) or candidate (5) inputs, one per row: the structure
    /// block as it is, the caption words and detection scores projected, the geometry as it
    /// is. The v1 network reads its inputs unchanged.
    fn embed(&self, x: &Tensor, geometry: usize) -> Result<Tensor> {
        let layout = self.cfg.layout();
        if !layout.all_layers {
            return Ok(x.clone());
        }
        let mut parts = vec![x.narrow(1, 0, FEATURES_PER_VIEW)?];
        if let Some(p) = &self.lang_proj {
            parts.push(p.forward(&x.narrow(1, FEATURES_PER_VIEW, MAX_WORDS)?)?);
        }
        if let Some(p) = &self.det_proj {
            parts.push(p.forward(&x.narrow(1, FEATURES_PER_VIEW + MAX_WORDS, NUM_COCO)?)?);
        }
        parts.push(x.narrow(1, layout.obs_dim(), geometry)?);
        Ok(Tensor::cat(&parts, 1)?)
    }

    /// The word-match cue of each candidate (B, K): `w_1 Σ_j β_j m_jk + w_2 mean_j m_jk`
    /// where `m_jk` is the candidate view's caption entry of token `j`'s word, from the raw
    /// candidate inputs (B·K rows) and the word attention `beta` (B, 1, L).
    fn word_match_cue(
        &self,
        enc: &Encoded,
        cands: &Tensor,
        beta: &Tensor,
        (b, k): (usize, usize),
    ) -> Result<Option<Tensor>> {
        let (Some(weight), Some((words, counts))) = (&self.word_match, &enc.words) else {
            return Ok(None);
        };
        let dev = &Device::Cpu;
        let l = words.dim(1)?;
        let lang = cands
            .narrow(1, FEATURES_PER_VIEW, MAX_WORDS)?
            .reshape((b, k, MAX_WORDS))?;
        // Column 0 is "no caption word", so that index w + 1 is word w.
        let lang = Tensor::cat(&[Tensor::zeros((b, k, 1), DType::F32, dev)?, lang], 2)?;
        let idx = words.unsqueeze(1)?.broadcast_as((b, k, l))?.contiguous()?;
        let m = lang.gather(&idx, 2)?; // (B, K, L)
        let attended = m.matmul(&beta.transpose(1, 2)?.contiguous()?)?; // (B, K, 1)
        let share = m.sum_keepdim(2)?.broadcast_div(&counts.unsqueeze(2)?)?; // (B, K, 1)
        let cue = Tensor::cat(&[attended, share], 2)?
            .broadcast_mul(&weight.reshape((1, 1, 2))?)?
            .sum(2)?;
        Ok(Some(cue))
    }

    /// One decoder step: log-probabilities (B, 1 + K) over STOP (column 0) and the
    /// candidates, padding at `-1e9`-ish, and the new state (`v_i`, `u_k` embedded inputs):
    /// ```text
    /// α = softmax(tanh(W_k v_i + b) · W_q h)      over the 36 view inputs v_i
    /// x = [previous move's candidate input; Σ α_i v_i]
    /// h, c = LSTM(x, h, c)
    /// β = softmax(ctx_j · W_w h)                  over the words
    /// h̃ = tanh(W_o [Σ β_j ctx_j; h])
    /// logit_0 = s · W_l h̃                         (s: the learned STOP embedding)
    /// logit_k = tanh(W_c u_k + b) · W_l h̃         over the candidate inputs u_k
    ///           (+ w_1 Σ_j β_j m_jk + w_2 mean_j m_jk, with the word-match cue)
    /// ```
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
        let layout = self.cfg.layout();
        if inputs.layout != layout {
            return Err(AgentError::Model(format!(
                "step inputs of layout {:?}, the network reads {layout:?}",
                inputs.layout
            )));
        }
        let (view_dim, cand_dim) = (layout.view_dim(), layout.cand_dim());
        let views = Tensor::from_slice(&inputs.views, (b * NUM_VIEWS, view_dim), dev)?;
        let views = self.embed(&views, VIEW_GEOMETRY)?;
        let view_dim = views.dim(1)?;
        // Attention over the views, queried by the previous state.
        let keys = tanh(&self.view_key.forward(&views)?)?.reshape((b, NUM_VIEWS, hd))?;
        let q = self.view_query.forward(h)?.unsqueeze(2)?; // (B, H, 1)
        let scale = 1.0 / (hd as f64).sqrt();
        let alpha = (keys.matmul(&q)?.squeeze(2)? * scale)?;
        let alpha = candle_nn::ops::softmax(&alpha, D::Minus1)?.unsqueeze(1)?; // (B, 1, 36)
        let seen = alpha
            .matmul(&views.reshape((b, NUM_VIEWS, view_dim))?)?
            .squeeze(1)?; // (B, embedded view)
        let prev = Tensor::from_slice(&inputs.prev, (b, cand_dim), dev)?;
        let prev = self.embed(&prev, CAND_GEOMETRY)?;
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
        let mut ht = tanh(&self.out.forward(&Tensor::cat(&[attended, h.clone()], 1)?)?)?;
        if let Some(d) = drop {
            ht = d.apply(&ht)?;
        }
        let q = self.logit_query.forward(&ht)?.unsqueeze(2)?; // (B, H, 1)
        let stop = self.stop.reshape((1, 1, hd))?.broadcast_as((b, 1, hd))?;
        let mut cue = None;
        let all = if k > 0 {
            let raw = Tensor::from_slice(&inputs.cands, (b * k, cand_dim), dev)?;
            cue = self.word_match_cue(enc, &raw, &beta, (b, k))?;
            let cands = self.embed(&raw, CAND_GEOMETRY)?;
            let emb = tanh(&self.cand.forward(&cands)?)?.reshape((b, k, hd))?;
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
        let mut logits = all
            .matmul(&q)?
            .squeeze(2)?
            .broadcast_add(&Tensor::from_vec(bias, (b, k + 1), dev)?)?;
        if let Some(cue) = cue {
            let zero = Tensor::zeros((b, 1), DType::F32, dev)?;
            logits = (logits + Tensor::cat(&[zero, cue], 1)?)?;
        }
        let logp = candle_nn::ops::log_softmax(&logits, D::Minus1)?;
        Ok((logp, h, c))
    }
}
