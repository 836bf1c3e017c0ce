//! The View Generator network (candle): per target view, a conditional VAE over its bag of
//! caption words ([`Net`] gives the equations; `r` is the last real viewpoint's view in the
//! same direction). The copy gains let the generator start from, and sharpen, what the point
//! cloud carried before learning what to add for views it did not reach. The pointer can
//! copy one real caption whole: a view two metres on often shows what one of the last real
//! viewpoint's views showed (on val_seen the target view's caption words equal some view of
//! the previous viewpoint's about three times as often as the view in the same direction),
//! and a whole real caption is what view retrieval and caption F1 reward. The pair features
//! `f(v, c)` say how well view `c`'s bag matches what the guidance carried into `v`, and
//! where `c` looks relative to `v`.
//!
//! Loss: per-word binary cross-entropy of `p` summed over the vocabulary, plus β · KL(q ‖ p).

use std::collections::HashMap;

use agents::nn::{Init, Linear};
use candle_core::{Result, Tensor, D};
use r2r::observation::features::FEATURES_PER_VIEW;
use r2r::observation::language::MAX_WORDS;
use serde::{Deserialize, Serialize};

/// Inputs per view read by the encoder: four bags, the coverage, the repeated view's
/// distance, the structure features and the elevation.
pub const BASE_INPUT: usize = 4 * MAX_WORDS + 2 + FEATURES_PER_VIEW + 3;
/// Features of one (target view, candidate view) pair: the candidate bag's cosine with the
/// view's guidance and with its nearest-guided-view bag, the relative heading (one-hot of
/// 12), both elevations (one-hot of 9 pairs), the coverage, the distance, and whether the
/// candidate is empty.
pub const PAIR: usize = 2 + 12 + 9 + 3;
/// Index of the "candidate is empty" flag in a pair's features.
pub const PAIR_EMPTY: usize = PAIR - 1;
/// Candidates of the pointer: the last real viewpoint's views.
pub const CANDIDATES: usize = 36;
/// All inputs per view: the encoder's, then the pair features of every candidate.
pub const INPUT: usize = BASE_INPUT + CANDIDATES * PAIR;
/// Hidden units of the pair scorer.
const PAIR_HIDDEN: usize = 32;

/// The architecture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NetConfig {
    /// Width of the shared encoding and of the decoder's hidden layer.
    pub hidden: usize,
    /// Width of the posterior's hidden layer.
    pub posterior_hidden: usize,
    /// Dimensions of the latent `z`.
    pub latent: usize,
}

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig {
            hidden: 256,
            posterior_hidden: 128,
            latent: 8,
        }
    }
}

impl NetConfig {
    /// Every parameter: name, shape and initialisation, in the order they are drawn.
    pub fn params(&self) -> Vec<(String, Vec<usize>, Init)> {
        let (h, p, l) = (self.hidden, self.posterior_hidden, self.latent);
        let lin = |name: &str, inp: usize, out: usize| {
            [
                (format!("{name}.weight"), vec![out, inp], Init::fan_in(inp)),
                (format!("{name}.bias"), vec![out], Init::Const(0.0)),
            ]
        };
        let mut v = Vec::new();
        v.extend(lin("enc", BASE_INPUT, h));
        v.extend(lin("prior", h, 2 * l));
        v.extend(lin("post1", h + MAX_WORDS, p));
        v.extend(lin("post2", p, 2 * l));
        v.extend(lin("dec", h + l, h));
        v.extend(lin("out", h, MAX_WORDS));
        v.extend(lin("pair1", PAIR, PAIR_HIDDEN));
        v.extend(lin("pair2", PAIR_HIDDEN, 1));
        v.extend(lin("gate", h, 1));
        // Start by trusting the guidance: a carried word gets a head start.
        v.push(("copy".to_string(), vec![3, MAX_WORDS], Init::Const(2.0)));
        v
    }

    /// Checks the sizes.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.hidden == 0 || self.posterior_hidden == 0 || self.latent == 0 {
            return Err(format!("every width must be positive: {self:?}"));
        }
        Ok(())
    }
}

/// The network over a set of tensors (variables in training, loaded weights otherwise):
/// ```text
/// x = [bags: guidance g | nearest guided view n | panorama mean m | repeated r | coverage
///      | distance to r's viewpoint | Structure Generator view features | elevation] (INPUT)
/// h          = relu(enc · x)                                          (hidden)
/// prior      p(z | x)       = N(μ, σ²) from prior · h                  (latent)
/// posterior  q(z | x, y)    = N(μ, σ²) from post2 · relu(post1 · [h, y])
/// logits     = out · relu(dec · [h, z]) + copy_g ⊙ g + copy_n ⊙ n + copy_r ⊙ r  (MAX_WORDS)
/// pointer    α_c = softmax over the last real viewpoint's 36 views c of
///              pair2 · relu(pair1 · f(v, c))   (f: how view c relates to target view v)
/// p          = γ · Σ_c α_c R_c + (1 − γ) · sigmoid(logits),   γ = sigmoid(gate · h)
/// ```
#[derive(Debug, Clone)]
pub struct Net {
    cfg: NetConfig,
    enc: Linear,
    prior: Linear,
    post1: Linear,
    post2: Linear,
    dec: Linear,
    out: Linear,
    pair1: Linear,
    pair2: Linear,
    gate: Linear,
    copy: Tensor,
}

/// A Gaussian's mean and log-variance, `[rows, latent]` each.
pub struct Gaussian {
    /// Mean.
    pub mu: Tensor,
    /// Log-variance.
    pub logvar: Tensor,
}

impl Net {
    /// The network of `cfg` over `tensors` (by the names of [`NetConfig::params`]); an
    /// error names a missing or misshapen tensor.
    pub fn new(
        cfg: &NetConfig,
        tensors: &HashMap<String, Tensor>,
    ) -> std::result::Result<Self, String> {
        for (name, shape, _) in cfg.params() {
            match tensors.get(&name) {
                Some(t) if t.dims() == shape.as_slice() => {}
                Some(t) => {
                    return Err(format!(
                        "tensor {name} has shape {:?}, expected {shape:?}",
                        t.dims()
                    ))
                }
                None => return Err(format!("tensor {name} is missing")),
            }
        }
        let lin = |name: &str| -> std::result::Result<Linear, String> {
            let w = &tensors[&format!("{name}.weight")];
            let b = tensors[&format!("{name}.bias")].clone();
            Linear::new(w, Some(b)).map_err(|e| e.to_string())
        };
        Ok(Net {
            cfg: cfg.clone(),
            enc: lin("enc")?,
            prior: lin("prior")?,
            post1: lin("post1")?,
            post2: lin("post2")?,
            dec: lin("dec")?,
            out: lin("out")?,
            pair1: lin("pair1")?,
            pair2: lin("pair2")?,
            gate: lin("gate")?,
            copy: tensors["copy"].clone(),
        })
    }

    /// The architecture.
    pub fn config(&self) -> &NetConfig {
        &self.cfg
    }

    /// Floating-point operations of one target's prediction at inference (36 views through
    /// the encoder, the prior and the decoder; multiply-adds count two).
    pub fn flops_per_prediction(&self) -> f64 {
        let (h, l) = (self.cfg.hidden as f64, self.cfg.latent as f64);
        let pointer = CANDIDATES as f64 * (PAIR * PAIR_HIDDEN + PAIR_HIDDEN + MAX_WORDS) as f64;
        let per_view =
            BASE_INPUT as f64 * h + h * 2.0 * l + (h + l) * h + h * MAX_WORDS as f64 + pointer;
        2.0 * 36.0 * per_view
    }

    /// The shared encoding `[rows, hidden]` of inputs `x` (`[rows, INPUT]`).
    pub fn encode(&self, x: &Tensor) -> Result<Tensor> {
        self.enc.forward(&x.narrow(1, 0, BASE_INPUT)?)?.relu()
    }

    /// The conditional prior from the encoding.
    pub fn prior(&self, h: &Tensor) -> Result<Gaussian> {
        split(&self.prior.forward(h)?, self.cfg.latent)
    }

    /// The posterior from the encoding and the real bags `y` (`[rows, MAX_WORDS]`).
    pub fn posterior(&self, h: &Tensor, y: &Tensor) -> Result<Gaussian> {
        let a = self
            .post1
            .forward(&Tensor::cat(&[h, y], D::Minus1)?)?
            .relu()?;
        split(&self.post2.forward(&a)?, self.cfg.latent)
    }

    /// Word probabilities `[rows, MAX_WORDS]`: the gated mix of the pointer over the
    /// candidates' bags and the generator. `cands` is `[groups, CANDIDATES, MAX_WORDS]`,
    /// each group's candidates shared by `rows / groups` consecutive rows (one per row in
    /// training, the 36 views of one target at inference).
    pub fn probs(&self, x: &Tensor, h: &Tensor, z: &Tensor, cands: &Tensor) -> Result<Tensor> {
        let rows = x.dim(0)?;
        let groups = cands.dim(0)?.max(1);
        let pairs = x
            .narrow(1, BASE_INPUT, CANDIDATES * PAIR)?
            .reshape((rows * CANDIDATES, PAIR))?;
        let empty = pairs.narrow(1, PAIR_EMPTY, 1)?;
        let scores = (self.pair2.forward(&self.pair1.forward(&pairs)?.relu()?)? - (empty * 1e4)?)?
            .reshape((rows, CANDIDATES))?;
        let alpha = candle_nn::ops::softmax_last_dim(&scores)?;
        let pointer = alpha
            .reshape((groups, rows / groups, CANDIDATES))?
            .matmul(cands)?
            .reshape((rows, MAX_WORDS))?;
        let gate = agents::nn::sigmoid(&self.gate.forward(h)?)?;
        let generated = agents::nn::sigmoid(&self.logits(x, h, z)?)?;
        let one_minus = gate.affine(-1.0, 1.0)?;
        pointer.broadcast_mul(&gate)? + generated.broadcast_mul(&one_minus)?
    }

    /// The generator's word logits `[rows, MAX_WORDS]` from the inputs, their encoding and
    /// a latent.
    pub fn logits(&self, x: &Tensor, h: &Tensor, z: &Tensor) -> Result<Tensor> {
        let d = self
            .dec
            .forward(&Tensor::cat(&[h, z], D::Minus1)?)?
            .relu()?;
        let g = x.narrow(1, 0, MAX_WORDS)?;
        let n = x.narrow(1, MAX_WORDS, MAX_WORDS)?;
        let r = x.narrow(1, 3 * MAX_WORDS, MAX_WORDS)?;
        let copy_g = self.copy.narrow(0, 0, 1)?;
        let copy_n = self.copy.narrow(0, 1, 1)?;
        let copy_r = self.copy.narrow(0, 2, 1)?;
        ((self.out.forward(&d)? + g.broadcast_mul(&copy_g)?)? + n.broadcast_mul(&copy_n)?)?
            + r.broadcast_mul(&copy_r)?
    }
}

fn split(t: &Tensor, latent: usize) -> Result<Gaussian> {
    Ok(Gaussian {
        mu: t.narrow(1, 0, latent)?,
        // Bounded so that exp() stays finite early in training.
        logvar: t.narrow(1, latent, latent)?.clamp(-8.0, 8.0)?,
    })
}

/// Per-row binary cross-entropy of probabilities `p` against 0/1 targets `y`, summed over
/// words (`p` clamped away from 0 and 1).
pub fn bce_sum(p: &Tensor, y: &Tensor) -> Result<Tensor> {
    let p = p.clamp(1e-6, 1.0 - 1e-6)?;
    let pos = (y * p.log()?)?;
    let neg = (y.affine(-1.0, 1.0)? * p.affine(-1.0, 1.0)?.log()?)?;
    (pos + neg)?.neg()?.sum(D::Minus1)
}

/// Per-row KL(q ‖ p) of diagonal Gaussians, summed over the latent.
pub fn kl(q: &Gaussian, p: &Gaussian) -> Result<Tensor> {
    let var_q = q.logvar.exp()?;
    let var_p = p.logvar.exp()?;
    let diff2 = (&q.mu - &p.mu)?.sqr()?;
    let t = ((&p.logvar - &q.logvar)? + ((var_q + diff2)? / var_p)?)?;
    ((t - 1.0)? * 0.5)?.sum(D::Minus1)
}
