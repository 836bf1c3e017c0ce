//! Layers stepped by hand over candle tensors, and seeded dropout.

use candle_core::{DType, Result, Tensor};
use rand::Rng;

/// A linear layer `x · wᵀ + b`, the weight kept transposed so that a forward pass is one
/// matmul.
#[derive(Debug, Clone)]
pub struct Linear {
    w_t: Tensor,
    b: Option<Tensor>,
}

impl Linear {
    /// The layer of weight `w` (`[out, in]`) and, optionally, bias `b` (`[out]`).
    pub fn new(w: &Tensor, b: Option<Tensor>) -> Result<Self> {
        Ok(Linear { w_t: w.t()?, b })
    }

    /// `x` of shape `[rows, in]` to `[rows, out]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = x.matmul(&self.w_t)?;
        match &self.b {
            Some(b) => y.broadcast_add(b),
            None => Ok(y),
        }
    }
}

/// One LSTM layer (gates input, forget, cell, output, as in PyTorch), stepped by hand so
/// that the input projection of a whole sequence is one matmul.
#[derive(Debug, Clone)]
pub struct Lstm {
    hidden: usize,
    w_ih_t: Tensor,
    w_hh_t: Tensor,
    b: Tensor,
}

impl Lstm {
    /// The layer of input weights `w_ih` (`[4H, in]`), recurrent weights `w_hh`
    /// (`[4H, H]`) and bias `b` (`[4H]`).
    pub fn new(w_ih: &Tensor, w_hh: &Tensor, b: Tensor) -> Result<Self> {
        Ok(Lstm {
            hidden: w_hh.dim(1)?,
            w_ih_t: w_ih.t()?,
            w_hh_t: w_hh.t()?,
            b,
        })
    }

    /// Units per gate (the state's width).
    pub fn hidden(&self) -> usize {
        self.hidden
    }

    /// The input projection plus bias of `x` (`[rows, in]` → `[rows, 4H]`).
    pub fn project(&self, x: &Tensor) -> Result<Tensor> {
        x.matmul(&self.w_ih_t)?.broadcast_add(&self.b)
    }

    /// One step from projected inputs `xp` (`[rows, 4H]`) and the state `h`, `c`.
    pub fn step(&self, xp: &Tensor, h: &Tensor, c: &Tensor) -> Result<(Tensor, Tensor)> {
        if let Some(state) = self.fused_step(xp, h, c, None)? {
            return Ok(state);
        }
        let hd = self.hidden;
        let gates = (xp + h.matmul(&self.w_hh_t)?)?;
        let sig = super::sigmoid(&gates)?;
        let i = sig.narrow(1, 0, hd)?;
        let f = sig.narrow(1, hd, hd)?;
        let o = sig.narrow(1, 3 * hd, hd)?;
        let g = super::tanh(&gates.narrow(1, 2 * hd, hd)?)?;
        let c = ((f * c)? + (i * g)?)?;
        let h = (o * super::tanh(&c)?)?;
        Ok((h, c))
    }

    /// [`step`](Self::step), keeping the state of the rows where `mask` (`[rows, 1]`) is 0:
    /// padding leaves a sequence's state as its last real step left it.
    pub fn masked_step(
        &self,
        xp: &Tensor,
        h: &Tensor,
        c: &Tensor,
        mask: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        if let Some(state) = self.fused_step(xp, h, c, Some(mask))? {
            return Ok(state);
        }
        let (hn, cn) = self.step(xp, h, c)?;
        let h = (h + (hn - h)?.broadcast_mul(mask)?)?;
        let c = (c + (cn - c)?.broadcast_mul(mask)?)?;
        Ok((h, c))
    }

    /// The step in one pass ([`super::lstm_cell`]) when no gradient is wanted (nothing
    /// tracked, as in decoding and scoring) and the tensors are `f32` on the CPU; `None`
    /// otherwise, for the tensor operations. The same floats either way.
    fn fused_step(
        &self,
        xp: &Tensor,
        h: &Tensor,
        c: &Tensor,
        mask: Option<&Tensor>,
    ) -> Result<Option<(Tensor, Tensor)>> {
        let plain = |t: &Tensor| !t.track_op() && t.dtype() == DType::F32 && t.device().is_cpu();
        if ![xp, h, c, &self.w_hh_t].into_iter().chain(mask).all(plain) {
            return Ok(None);
        }
        let gates = (xp + h.matmul(&self.w_hh_t)?)?;
        let values = |t: &Tensor| t.flatten_all()?.to_vec1::<f32>();
        let mask = mask.map(values).transpose()?;
        let Some((h_new, c_new)) = super::lstm_cell::cell(
            &values(&gates)?,
            &values(h)?,
            &values(c)?,
            mask.as_deref(),
            self.hidden,
        ) else {
            return Ok(None);
        };
        let shape = h.shape();
        Ok(Some((
            Tensor::from_vec(h_new, shape, h.device())?,
            Tensor::from_vec(c_new, shape, c.device())?,
        )))
    }
}

/// Dropout with a mask drawn from `rng` (candle's own dropout is not seedable): each unit
/// is zeroed with probability `p`, the others scaled by `1 / (1 - p)`.
pub fn dropout(x: &Tensor, p: f32, rng: &mut impl Rng) -> Result<Tensor> {
    if p <= 0.0 {
        return Ok(x.clone());
    }
    let keep = 1.0 / (1.0 - p);
    let mask: Vec<f32> = (0..x.elem_count())
        .map(|_| if rng.random::<f32>() < p { 0.0 } else { keep })
        .collect();
    x * Tensor::from_vec(mask, x.shape(), x.device())?
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn t(v: &[f32], shape: (usize, usize)) -> Tensor {
        Tensor::from_slice(v, shape, &Device::Cpu).unwrap()
    }

    #[test]
    fn linear_and_lstm_compute_their_formulas() {
        let lin = Linear::new(
            &t(&[1.0, 2.0, 3.0, 4.0], (2, 2)),
            Some(t(&[1.0, -1.0], (1, 2))),
        )
        .unwrap();
        let y = lin.forward(&t(&[1.0, 1.0], (1, 2))).unwrap();
        assert_eq!(y.to_vec2::<f32>().unwrap(), [[4.0, 6.0]]);
        // One unit, every weight zero: gates are sigmoid(b) and tanh(b).
        let zeros = t(&[0.0; 4], (4, 1));
        let bias = Tensor::from_slice(&[0.0f32, 100.0, 1.0, 100.0], 4, &Device::Cpu).unwrap();
        let lstm = Lstm::new(&zeros, &zeros, bias).unwrap();
        let xp = lstm.project(&t(&[0.0], (1, 1))).unwrap();
        let (h0, c0) = (t(&[0.0], (1, 1)), t(&[2.0], (1, 1)));
        let (h, c) = lstm.step(&xp, &h0, &c0).unwrap();
        let c = c.to_vec2::<f32>().unwrap()[0][0];
        let want = 2.0 + 0.5 * 1f32.tanh();
        assert!((c - want).abs() < 1e-5, "{c} {want}");
        assert!((h.to_vec2::<f32>().unwrap()[0][0] - want.tanh()).abs() < 1e-5);
        let (hm, cm) = lstm.masked_step(&xp, &h0, &c0, &t(&[0.0], (1, 1))).unwrap();
        assert_eq!(hm.to_vec2::<f32>().unwrap(), [[0.0]]);
        assert_eq!(cm.to_vec2::<f32>().unwrap(), [[2.0]]);
    }

    #[test]
    fn the_fused_step_gives_the_tensor_operations_floats() {
        // Without a gradient the step runs in one pass; with one (the recurrent weights a
        // variable) as tensor operations. Both must give the same bits, over gates that
        // reach the sigmoid's and tanh's saturation, and rows both kept and masked.
        let (rows, inputs, hd) = (7, 5, 11);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut draw = |n: usize, scale: f32| -> Vec<f32> {
            (0..n)
                .map(|_| scale * (rng.random::<f32>() * 2.0 - 1.0))
                .collect()
        };
        let w_ih = t(&draw(4 * hd * inputs, 3.0), (4 * hd, inputs));
        let w_hh = t(&draw(4 * hd * hd, 3.0), (4 * hd, hd));
        let b = Tensor::from_vec(draw(4 * hd, 2.0), 4 * hd, &Device::Cpu).unwrap();
        let x = t(&draw(rows * inputs, 4.0), (rows, inputs));
        let (h, c) = (
            t(&draw(rows * hd, 1.0), (rows, hd)),
            t(&draw(rows * hd, 5.0), (rows, hd)),
        );
        let mask = t(&[1.0, 0.0, 1.0, 1.0, 0.0, 1.0, 1.0], (rows, 1));
        let fused = Lstm::new(&w_ih, &w_hh, b.clone()).unwrap();
        let var = candle_core::Var::from_tensor(&w_hh).unwrap();
        let tracked = Lstm::new(&w_ih, var.as_tensor(), b).unwrap();
        let xp = fused.project(&x).unwrap();
        let bits = |t: &Tensor| -> Vec<u32> {
            let v = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            v.iter().map(|x| x.to_bits()).collect()
        };
        let (hf, cf) = fused.step(&xp, &h, &c).unwrap();
        let (ht, ct) = tracked.step(&xp, &h, &c).unwrap();
        assert!(!hf.track_op() && ht.track_op());
        assert_eq!((bits(&hf), bits(&cf)), (bits(&ht), bits(&ct)));
        let (hf, cf) = fused.masked_step(&xp, &h, &c, &mask).unwrap();
        let (ht, ct) = tracked.masked_step(&xp, &h, &c, &mask).unwrap();
        assert!(!hf.track_op() && ht.track_op());
        assert_eq!((bits(&hf), bits(&cf)), (bits(&ht), bits(&ct)));
        // A masked row keeps its state exactly.
        assert_eq!(bits(&hf.get(1).unwrap()), bits(&h.get(1).unwrap()));
        assert_ne!(bits(&hf.get(0).unwrap()), bits(&h.get(0).unwrap()));
    }

    #[test]
    fn dropout_is_seeded_and_keeps_the_mean() {
        let x = Tensor::ones((100, 100), candle_core::DType::F32, &Device::Cpu).unwrap();
        let draw = |seed| {
            dropout(&x, 0.3, &mut ChaCha8Rng::seed_from_u64(seed))
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        };
        assert_eq!(draw(1), draw(1));
        assert_ne!(draw(1), draw(2));
        let mean = draw(1).iter().sum::<f32>() / 10_000.0;
        assert!((mean - 1.0).abs() < 0.05, "{mean}");
        assert_eq!(
            dropout(&x, 0.0, &mut ChaCha8Rng::seed_from_u64(1))
                .unwrap()
                .dims(),
            [100, 100]
        );
    }
}
