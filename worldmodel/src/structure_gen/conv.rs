//! A "valid" 2-D convolution with bias (stride 1, no padding, NCHW, f32, CPU) as a candle
//! custom op: im2col into a (C·k·k) × (B·H·W) matrix, one gemm, and a backward pass that is
//! two more gemms, a col2im and a row sum for the bias. candle's own conv2d copies its im2col tiles element by element and
//! its backward runs a direct transposed convolution, which on two cores made a training
//! step about three times slower.

use candle_core::{CpuStorage, CustomOp3, Device, Layout, Shape, Storage, Tensor};
use rayon::prelude::*;

/// The convolution op; see the module documentation.
pub struct ValidConv;

/// Dimensions of one application.
#[derive(Clone, Copy)]
struct Dims {
    b: usize,
    c_in: usize,
    hp: usize,
    wp: usize,
    c_out: usize,
    kh: usize,
    kw: usize,
    ho: usize,
    wo: usize,
}

impl Dims {
    fn new(x: &[usize], w: &[usize]) -> candle_core::Result<Self> {
        let (&[b, c_in, hp, wp], &[c_out, c_in2, kh, kw]) = (x, w) else {
            candle_core::bail!("valid-conv expects 4-d input and kernel, got {x:?} and {w:?}");
        };
        if c_in != c_in2 || kh == 0 || kw == 0 || kh > hp || kw > wp {
            candle_core::bail!("valid-conv: input {x:?} does not fit kernel {w:?}");
        }
        Ok(Dims {
            b,
            c_in,
            hp,
            wp,
            c_out,
            kh,
            kw,
            ho: hp + 1 - kh,
            wo: wp + 1 - kw,
        })
    }

    /// Rows of the im2col matrix.
    fn k(&self) -> usize {
        self.c_in * self.kh * self.kw
    }

    /// Columns of the im2col matrix.
    fn n(&self) -> usize {
        self.b * self.ho * self.wo
    }
}

/// The contiguous f32 data of a CPU tensor.
fn with_data<R>(
    t: &Tensor,
    f: impl FnOnce(&[f32]) -> candle_core::Result<R>,
) -> candle_core::Result<R> {
    let t = if t.is_contiguous() {
        t.clone()
    } else {
        t.contiguous()?
    };
    let (storage, layout) = t.storage_and_layout();
    let Storage::Cpu(CpuStorage::F32(v)) = &*storage else {
        candle_core::bail!("valid-conv runs on f32 CPU tensors only");
    };
    let (o, n) = (layout.start_offset(), layout.shape().elem_count());
    let Some(data) = v.get(o..o + n) else {
        candle_core::bail!("valid-conv: storage shorter than its layout");
    };
    f(data)
}

fn slice_of<'a>(s: &'a CpuStorage, l: &Layout) -> candle_core::Result<&'a [f32]> {
    let v = s.as_slice::<f32>()?;
    if !l.is_contiguous() {
        candle_core::bail!("valid-conv expects contiguous inputs");
    }
    let (o, n) = (l.start_offset(), l.shape().elem_count());
    v.get(o..o + n).ok_or_else(|| {
        candle_core::Error::Msg("valid-conv: storage shorter than its layout".into())
    })
}

/// The im2col matrix, row `(c, dy, dx)`, column `(b, y, x)`.
fn im2col(x: &[f32], d: Dims) -> Vec<f32> {
    let (n, plane) = (d.n(), d.hp * d.wp);
    let mut col = vec![0f32; d.k() * n];
    col.par_chunks_mut(n).enumerate().for_each(|(k, row)| {
        let c = k / (d.kh * d.kw);
        let (dy, dx) = ((k / d.kw) % d.kh, k % d.kw);
        for b in 0..d.b {
            let src = &x[(b * d.c_in + c) * plane..(b * d.c_in + c + 1) * plane];
            for y in 0..d.ho {
                let s = (y + dy) * d.wp + dx;
                let t = (b * d.ho + y) * d.wo;
                row[t..t + d.wo].copy_from_slice(&src[s..s + d.wo]);
            }
        }
    });
    col
}

/// The adjoint of [`im2col`]: adds each column entry back into the input pixel it came from.
fn col2im(col: &[f32], d: Dims) -> Vec<f32> {
    let (n, plane) = (d.n(), d.hp * d.wp);
    let mut x = vec![0f32; d.b * d.c_in * plane];
    x.par_chunks_mut(plane).enumerate().for_each(|(bc, dst)| {
        let (b, c) = (bc / d.c_in, bc % d.c_in);
        for dy in 0..d.kh {
            for dx in 0..d.kw {
                let k = (c * d.kh + dy) * d.kw + dx;
                let row = &col[k * n..(k + 1) * n];
                for y in 0..d.ho {
                    let s = (b * d.ho + y) * d.wo;
                    let t = (y + dy) * d.wp + dx;
                    for (o, i) in dst[t..t + d.wo].iter_mut().zip(&row[s..s + d.wo]) {
                        *o += i;
                    }
                }
            }
        }
    });
    x
}

/// Reorders a (C, B·N) matrix into (B, C, N).
fn to_batch_major(m: &[f32], c: usize, b: usize, n: usize) -> Vec<f32> {
    let mut out = vec![0f32; m.len()];
    out.par_chunks_mut(c * n).enumerate().for_each(|(bi, dst)| {
        for ci in 0..c {
            dst[ci * n..(ci + 1) * n]
                .copy_from_slice(&m[ci * b * n + bi * n..ci * b * n + (bi + 1) * n]);
        }
    });
    out
}

/// Reorders a (B, C, N) array into a (C, B·N) matrix.
fn to_channel_major(m: &[f32], c: usize, b: usize, n: usize) -> Vec<f32> {
    let mut out = vec![0f32; m.len()];
    out.par_chunks_mut(b * n).enumerate().for_each(|(ci, dst)| {
        for bi in 0..b {
            dst[bi * n..(bi + 1) * n]
                .copy_from_slice(&m[bi * c * n + ci * n..bi * c * n + (ci + 1) * n]);
        }
    });
    out
}

impl CustomOp3 for ValidConv {
    fn name(&self) -> &'static str {
        "valid-conv"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let d = Dims::new(l1.dims(), l2.dims())?;
        let x = slice_of(s1, l1)?;
        let bias = slice_of(s3, l3)?;
        if bias.len() != d.c_out {
            candle_core::bail!("valid-conv: {} biases for {} channels", bias.len(), d.c_out);
        }
        let w = Tensor::from_slice(slice_of(s2, l2)?, (d.c_out, d.k()), &Device::Cpu)?;
        let col = Tensor::from_vec(im2col(x, d), (d.k(), d.n()), &Device::Cpu)?;
        let y = w.matmul(&col)?;
        let hw = d.ho * d.wo;
        let mut y = with_data(&y, |v| Ok(to_batch_major(v, d.c_out, d.b, hw)))?;
        y.par_chunks_mut(hw).enumerate().for_each(|(i, plane)| {
            let b = bias[i % d.c_out];
            plane.iter_mut().for_each(|v| *v += b);
        });
        Ok((CpuStorage::F32(y), Shape::from((d.b, d.c_out, d.ho, d.wo))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _bias: &Tensor,
        _res: &Tensor,
        g: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let d = Dims::new(x.dims(), w.dims())?;
        let hw = d.ho * d.wo;
        let gm = with_data(g, |v| Ok(to_channel_major(v, d.c_out, d.b, hw)))?;
        let gb: Vec<f32> = gm
            .par_chunks(d.n())
            .map(|row| row.iter().map(|&v| f64::from(v)).sum::<f64>() as f32)
            .collect();
        let gb = Tensor::from_vec(gb, d.c_out, &Device::Cpu)?;
        let gm = Tensor::from_vec(gm, (d.c_out, d.n()), &Device::Cpu)?;
        let col = with_data(x, |v| Ok(im2col(v, d)))?;
        let col = Tensor::from_vec(col, (d.k(), d.n()), &Device::Cpu)?;
        let gw = gm
            .matmul(&col.t()?)?
            .reshape((d.c_out, d.c_in, d.kh, d.kw))?;
        let gx = if x.track_op() {
            let w2 = w.reshape((d.c_out, d.k()))?;
            let dcol = w2.t()?.matmul(&gm)?;
            let gx = with_data(&dcol, |v| Ok(col2im(v, d)))?;
            Some(Tensor::from_vec(
                gx,
                (d.b, d.c_in, d.hp, d.wp),
                &Device::Cpu,
            )?)
        } else {
            None
        };
        Ok((gx, Some(gw), Some(gb)))
    }
}
