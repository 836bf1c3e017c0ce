//! The Structure Generator network (candle): an encoder–decoder with skip connections over
//! the guidance panorama, a spatial latent `z` from a learned conditional prior
//! `p(z | guidance)` and, in training, a posterior `q(z | ground truth, guidance)`, and a
//! class softmax plus a sigmoid depth per pixel ([`Net`] gives the layout).
//!
//! Every 3×3 convolution pads circularly in x (the panorama wraps around) and with zeros in
//! y. The network works at half resolution and below, since a 3×3 convolution at full
//! resolution costs as much as the rest together on two cores; the full-resolution head
//! sees the guidance again through a 1×1 convolution so that guided pixels stay sharp.
//! Convolutions go through [`ValidConv`] (im2col + gemm forward and backward; see
//! [`super::conv`]), several times faster on two cores than candle's conv2d in training.

use candle_core::{DType, Device, Module, Shape, Tensor};
use candle_nn::VarBuilder;
use r2r::categories::NUM_CLASSES;
use serde::{Deserialize, Serialize};

pub use super::conv::ValidConv;

/// Input channels: one-hot of classes 1..=40 where guided, the guided depth, the mask, how
/// far the guidance was carried, its depth in its own panorama, whether it was observed.
pub const IN_CHANNELS: usize = NUM_CLASSES - 1 + 5;
/// Posterior input channels: one-hot of classes 0..=40, and the depth.
pub const TARGET_CHANNELS: usize = NUM_CLASSES + 1;
/// Output channels: class logits and the depth.
pub const OUT_CHANNELS: usize = NUM_CLASSES + 1;

/// The architecture of a Structure Generator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NetConfig {
    /// Panorama rows.
    pub height: usize,
    /// Panorama columns.
    pub width: usize,
    /// Channels at 1/2, 1/4 and 1/8 resolution.
    pub widths: [usize; 3],
    /// Channels of the prior network's hidden layers.
    pub prior_width: usize,
    /// Channels of the latent `z` (at 1/8 resolution).
    pub z_channels: usize,
    /// Hidden channels of the full-resolution head.
    pub head_width: usize,
    /// Depth at which the sigmoid saturates, and the scale of the depth input, in metres.
    pub max_depth_m: f32,
}

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig {
            height: 32,
            width: 64,
            widths: [32, 64, 128],
            prior_width: 64,
            z_channels: 32,
            head_width: 32,
            max_depth_m: 8.0,
        }
    }
}

impl NetConfig {
    /// Checks that the panorama divides into the three pooling levels.
    pub fn validate(&self) -> Result<(), String> {
        if self.height == 0
            || self.width == 0
            || !self.height.is_multiple_of(8)
            || !self.width.is_multiple_of(8)
        {
            return Err(format!(
                "panorama {}x{} must be a positive multiple of 8 in both directions",
                self.height, self.width
            ));
        }
        if self.widths.contains(&0) || self.prior_width == 0 || self.z_channels == 0 {
            return Err("every layer needs at least one channel".into());
        }
        if !(self.max_depth_m > 0.0 && self.max_depth_m.is_finite()) {
            return Err(format!("max_depth_m {} must be positive", self.max_depth_m));
        }
        Ok(())
    }
}

/// A convolution with bias: 3×3 with circular padding in x and zero padding in y, or 1×1.
#[derive(Debug, Clone)]
pub struct Conv {
    w: Tensor,
    b: Tensor,
    k: usize,
    c_in: usize,
    c_out: usize,
}

impl Conv {
    /// Reads or creates the weights; new weights are zero until
    /// [`super::train::new_net`] draws them from its seed (candle's CPU generator cannot be
    /// seeded).
    fn new(vb: VarBuilder, c_in: usize, c_out: usize, k: usize) -> candle_core::Result<Self> {
        let w = vb.get_with_hints((c_out, c_in, k, k), "weight", candle_nn::Init::Const(0.0))?;
        let b = vb.get_with_hints(c_out, "bias", candle_nn::Init::Const(0.0))?;
        Ok(Conv {
            w,
            b,
            k,
            c_in,
            c_out,
        })
    }

    /// Multiply-adds ×2 of one application on an `h`×`w` map.
    pub fn flops(&self, h: usize, w: usize) -> f64 {
        2.0 * (self.c_in * self.c_out * self.k * self.k * h * w) as f64
    }
}

impl Module for Conv {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let x = if self.k == 3 {
            let w = x.dim(3)?;
            let wrapped = Tensor::cat(&[x.narrow(3, w - 1, 1)?, x.clone(), x.narrow(3, 0, 1)?], 3)?;
            wrapped.pad_with_zeros(2, 1, 1)?
        } else {
            x.contiguous()?
        };
        x.apply_op3(&self.w, &self.b, ValidConv)
    }
}

/// The encoder's outputs: the skips and the bottleneck features.
pub struct Encoded {
    /// The input guidance (full resolution).
    pub input: Tensor,
    /// Features at 1/2 resolution.
    pub e1: Tensor,
    /// Features at 1/4 resolution.
    pub e2: Tensor,
    /// Bottleneck features at 1/8 resolution.
    pub h: Tensor,
}

/// Mean and log-variance of a diagonal Gaussian over `z`.
pub struct Gaussian {
    /// Mean.
    pub mu: Tensor,
    /// Log-variance (clamped to ±8 for stability).
    pub logvar: Tensor,
}

/// The network's output.
pub struct Output {
    /// Class logits, batch × 41 × rows × columns.
    pub logits: Tensor,
    /// Depth in [0, 1] of `max_depth_m`, batch × 1 × rows × columns.
    pub depth: Tensor,
}

/// The Structure Generator network (channels × rows × columns at 32×64, widths 32/64/128):
/// ```text
/// guidance 45×32×64 ─avgpool─► enc1 2×conv3 32×16×32 ─avgpool─► enc2 2×conv3 64×8×16
///   ─avgpool─► enc3 2×conv3 128×4×8 = h
/// prior      h → conv3 → conv3 → conv3 → (μ, log σ²) 2×32×4×8
/// posterior  truth 42×32×64 → avgpool, conv3 16 → avgpool, conv3 32 → avgpool,
///            [·, h] → conv3 → (μ, log σ²)
/// decoder    [h, z] → conv3 128 ─up─► [·, enc2] → conv3 64 ─up─► [·, enc1] → conv3 32
///   ─up─► [·, guidance] → conv1 32 → conv1 42 = 41 class logits + 1 depth (sigmoid)
///   plus a copy path: a guided pixel of class c adds a learned gain g_c to logit c
/// ```
pub struct Net {
    cfg: NetConfig,
    enc: Vec<Conv>,
    prior: Vec<Conv>,
    post: Vec<Conv>,
    dec: Vec<Conv>,
    head: Vec<Conv>,
    /// Per-class gain of the copy path: a guided pixel's class adds `gain[c]` to logit `c`.
    copy_gain: Tensor,
}

impl Net {
    /// Creates (or, with a loaded `VarBuilder`, reads) the weights.
    pub fn new(vb: VarBuilder, cfg: &NetConfig) -> candle_core::Result<Self> {
        let [w1, w2, w3] = cfg.widths;
        let (wp, z, hw) = (cfg.prior_width, cfg.z_channels, cfg.head_width);
        let e = vb.pp("encoder");
        let enc = vec![
            Conv::new(e.pp("0"), IN_CHANNELS, w1, 3)?,
            Conv::new(e.pp("1"), w1, w1, 3)?,
            Conv::new(e.pp("2"), w1, w2, 3)?,
            Conv::new(e.pp("3"), w2, w2, 3)?,
            Conv::new(e.pp("4"), w2, w3, 3)?,
            Conv::new(e.pp("5"), w3, w3, 3)?,
        ];
        let p = vb.pp("prior");
        let prior = vec![
            Conv::new(p.pp("0"), w3, wp, 3)?,
            Conv::new(p.pp("1"), wp, wp, 3)?,
            Conv::new(p.pp("2"), wp, 2 * z, 3)?,
        ];
        let q = vb.pp("posterior");
        let post = vec![
            Conv::new(q.pp("0"), TARGET_CHANNELS, 16, 3)?,
            Conv::new(q.pp("1"), 16, 32, 3)?,
            Conv::new(q.pp("2"), 32 + w3, 2 * z, 3)?,
        ];
        let d = vb.pp("decoder");
        let dec = vec![
            Conv::new(d.pp("0"), w3 + z, w3, 3)?,
            Conv::new(d.pp("1"), w3 + w2, w2, 3)?,
            Conv::new(d.pp("2"), w2 + w1, w1, 3)?,
        ];
        let hd = vb.pp("head");
        let head = vec![
            Conv::new(hd.pp("0"), w1 + IN_CHANNELS, hw, 1)?,
            Conv::new(hd.pp("1"), hw, OUT_CHANNELS, 1)?,
        ];
        let copy_gain = hd.get_with_hints(
            (1, NUM_CLASSES - 1, 1, 1),
            "copy_gain",
            candle_nn::Init::Const(0.0),
        )?;
        Ok(Net {
            cfg: cfg.clone(),
            enc,
            prior,
            post,
            dec,
            head,
            copy_gain,
        })
    }

    /// The architecture.
    pub fn config(&self) -> &NetConfig {
        &self.cfg
    }

    /// Encodes a batch of guidance (batch × [`IN_CHANNELS`] × rows × columns).
    pub fn encode(&self, input: &Tensor) -> candle_core::Result<Encoded> {
        let e = &self.enc;
        let x = input.avg_pool2d(2)?;
        let e1 = e[1].forward(&e[0].forward(&x)?.relu()?)?.relu()?;
        let x = e1.avg_pool2d(2)?;
        let e2 = e[3].forward(&e[2].forward(&x)?.relu()?)?.relu()?;
        let x = e2.avg_pool2d(2)?;
        let h = e[5].forward(&e[4].forward(&x)?.relu()?)?.relu()?;
        Ok(Encoded {
            input: input.clone(),
            e1,
            e2,
            h,
        })
    }

    fn gaussian(&self, out: &Tensor) -> candle_core::Result<Gaussian> {
        let z = self.cfg.z_channels;
        Ok(Gaussian {
            mu: out.narrow(1, 0, z)?,
            logvar: out.narrow(1, z, z)?.clamp(-8.0, 8.0)?,
        })
    }

    /// The conditional prior `p(z | guidance)`.
    pub fn prior(&self, enc: &Encoded) -> candle_core::Result<Gaussian> {
        let p = &self.prior;
        let x = p[1].forward(&p[0].forward(&enc.h)?.relu()?)?.relu()?;
        self.gaussian(&p[2].forward(&x)?)
    }

    /// The training-time posterior `q(z | ground truth, guidance)`; `target` is batch ×
    /// [`TARGET_CHANNELS`] × rows × columns.
    pub fn posterior(&self, target: &Tensor, enc: &Encoded) -> candle_core::Result<Gaussian> {
        let q = &self.post;
        let x = q[0].forward(&target.avg_pool2d(2)?)?.relu()?;
        let x = q[1].forward(&x.avg_pool2d(2)?)?.relu()?.avg_pool2d(2)?;
        self.gaussian(&q[2].forward(&Tensor::cat(&[x, enc.h.clone()], 1)?)?)
    }

    /// Decodes the guidance features and a latent into logits and depth.
    pub fn decode(&self, enc: &Encoded, z: &Tensor) -> candle_core::Result<Output> {
        let d = &self.dec;
        let up = |t: &Tensor| -> candle_core::Result<Tensor> {
            let (_, _, h, w) = t.dims4()?;
            t.upsample_nearest2d(2 * h, 2 * w)
        };
        let x = d[0]
            .forward(&Tensor::cat(&[enc.h.clone(), z.clone()], 1)?)?
            .relu()?;
        let x = d[1]
            .forward(&Tensor::cat(&[up(&x)?, enc.e2.clone()], 1)?)?
            .relu()?;
        let x = d[2]
            .forward(&Tensor::cat(&[up(&x)?, enc.e1.clone()], 1)?)?
            .relu()?;
        let x = Tensor::cat(&[up(&x)?, enc.input.clone()], 1)?;
        let x = self.head[0].forward(&x)?.relu()?;
        let out = self.head[1].forward(&x)?;
        // The copy path: the guided class votes for itself directly, so that keeping the
        // guidance is easy and the network learns where to overrule it.
        let guided = enc
            .input
            .narrow(1, 0, NUM_CLASSES - 1)?
            .broadcast_mul(&self.copy_gain)?;
        let (b, _, h, w) = guided.dims4()?;
        let copy = Tensor::cat(
            &[Tensor::zeros((b, 1, h, w), DTYPE, guided.device())?, guided],
            1,
        )?;
        Ok(Output {
            logits: (out.narrow(1, 0, NUM_CLASSES)? + copy)?,
            depth: agents::nn::sigmoid(&out.narrow(1, NUM_CLASSES, 1)?)?,
        })
    }

    /// FLOPs (2 × multiply-adds of the convolutions) of one prediction: encoder, prior and
    /// decoder at the configured size.
    pub fn flops_per_prediction(&self) -> f64 {
        let (h, w) = (self.cfg.height, self.cfg.width);
        let at = |convs: &[Conv], levels: &[usize]| -> f64 {
            convs
                .iter()
                .zip(levels)
                .map(|(c, &l)| c.flops(h >> l, w >> l))
                .sum()
        };
        at(&self.enc, &[1, 1, 2, 2, 3, 3])
            + at(&self.prior, &[3, 3, 3])
            + at(&self.dec, &[3, 2, 1])
            + at(&self.head, &[0, 0])
    }
}

/// KL(q ‖ p) of two diagonal Gaussians, averaged over every element.
pub fn kl_mean(q: &Gaussian, p: &Gaussian) -> candle_core::Result<Tensor> {
    let diff = (&q.mu - &p.mu)?;
    let ratio = (q.logvar.exp()? + diff.sqr()?)?;
    let term = ((&p.logvar - &q.logvar)? + (ratio / p.logvar.exp()?)?)?;
    ((term - 1.0)? * 0.5)?.mean_all()
}

/// Allocates an f32 CPU tensor.
pub fn tensor(data: Vec<f32>, shape: impl Into<Shape>) -> candle_core::Result<Tensor> {
    Tensor::from_vec(data, shape, &Device::Cpu)
}

/// The data type every weight uses.
pub const DTYPE: DType = DType::F32;

/// The best GFLOP/s of an `n`×`n` by `n`×`n` f32 matmul over `reps` runs (after a warm-up):
/// the peak that the network's achieved rate is compared with.
pub fn matmul_peak_gflops(n: usize, reps: usize) -> candle_core::Result<f64> {
    let a = Tensor::randn(0f32, 1.0, (n, n), &Device::Cpu)?;
    let b = Tensor::randn(0f32, 1.0, (n, n), &Device::Cpu)?;
    a.matmul(&b)?;
    let mut best = f64::INFINITY;
    for _ in 0..reps.max(1) {
        let t = std::time::Instant::now();
        a.matmul(&b)?;
        best = best.min(t.elapsed().as_secs_f64());
    }
    Ok(2.0 * (n as f64).powi(3) / best / 1e9)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    use candle_nn::VarMap;

    /// A network small enough for tests.
    pub(crate) fn tiny() -> NetConfig {
        NetConfig {
            height: 16,
            width: 32,
            widths: [8, 8, 8],
            prior_width: 8,
            z_channels: 4,
            head_width: 8,
            max_depth_m: 8.0,
        }
    }

    #[test]
    fn valid_conv_gradients_match_candle() {
        let dev = Device::Cpu;
        let x0 = Tensor::randn(0f32, 1.0, (2, 3, 6, 8), &dev).unwrap();
        let s = candle_core::Var::new(&[1f32], &dev).unwrap();
        let x = x0.broadcast_mul(s.as_tensor()).unwrap();
        let w = candle_core::Var::randn(0f32, 1.0, (4, 3, 3, 3), &dev).unwrap();
        let bias = candle_core::Var::randn(0f32, 1.0, 4, &dev).unwrap();
        let ours = x
            .apply_op3(w.as_tensor(), bias.as_tensor(), ValidConv)
            .unwrap();
        let theirs = x
            .conv2d(w.as_tensor(), 0, 1, 1, 1)
            .unwrap()
            .broadcast_add(&bias.as_tensor().reshape((1, 4, 1, 1)).unwrap())
            .unwrap();
        let diff = |a: &Tensor, b: &Tensor| {
            (a - b)
                .unwrap()
                .abs()
                .unwrap()
                .flatten_all()
                .unwrap()
                .max(0)
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
        };
        assert!(diff(&ours, &theirs) < 1e-4);
        let g1 = ours.sqr().unwrap().sum_all().unwrap().backward().unwrap();
        let g2 = theirs.sqr().unwrap().sum_all().unwrap().backward().unwrap();
        for t in [w.as_tensor(), s.as_tensor(), bias.as_tensor()] {
            let (a, b) = (g1.get(t).unwrap(), g2.get(t).unwrap());
            let scale = b.abs().unwrap().flatten_all().unwrap().max(0).unwrap();
            let scale = scale.to_scalar::<f32>().unwrap().max(1.0);
            assert!(diff(a, b) / scale < 1e-4);
        }
    }

    #[test]
    fn convolutions_wrap_in_x() {
        // A 3×3 conv summing its window: a 1 at column 0 reaches column W−1 across the seam
        // but not row −1.
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DTYPE, &Device::Cpu);
        let conv = Conv::new(vb, 1, 1, 3).unwrap();
        for v in vm.all_vars() {
            let ones = v.as_tensor().ones_like().unwrap();
            let value = if v.as_tensor().rank() == 1 {
                ones.zeros_like().unwrap()
            } else {
                ones
            };
            v.set(&value).unwrap();
        }
        let mut data = vec![0f32; 4 * 8];
        data[8] = 1.0; // row 1, column 0
        let x = tensor(data, (1, 1, 4, 8)).unwrap();
        let y = conv
            .forward(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        for (r, c, expect) in [
            (0, 7, 1.0),
            (1, 7, 1.0),
            (2, 7, 1.0),
            (1, 1, 1.0),
            (3, 0, 0.0),
            (1, 6, 0.0),
        ] {
            assert_eq!(y[r * 8 + c], expect, "row {r} col {c}");
        }
    }

    #[test]
    fn the_network_runs_and_counts_its_flops() {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DTYPE, &Device::Cpu);
        let cfg = tiny();
        let net = Net::new(vb, &cfg).unwrap();
        let x = Tensor::zeros((2, IN_CHANNELS, 16, 32), DTYPE, &Device::Cpu).unwrap();
        let t = Tensor::zeros((2, TARGET_CHANNELS, 16, 32), DTYPE, &Device::Cpu).unwrap();
        let enc = net.encode(&x).unwrap();
        let p = net.prior(&enc).unwrap();
        let q = net.posterior(&t, &enc).unwrap();
        assert_eq!(p.mu.dims4().unwrap(), (2, 4, 2, 4));
        let out = net.decode(&enc, &q.mu).unwrap();
        assert_eq!(out.logits.dims4().unwrap(), (2, NUM_CLASSES, 16, 32));
        assert_eq!(out.depth.dims4().unwrap(), (2, 1, 16, 32));
        let kl = kl_mean(&q, &p).unwrap().to_scalar::<f32>().unwrap();
        assert!(kl >= 0.0);
        assert!(net.flops_per_prediction() > 0.0);
    }
}
