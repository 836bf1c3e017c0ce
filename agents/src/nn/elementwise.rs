//! Running a vectorised elementwise function over a candle CPU tensor, for the custom ops
//! [`tanh`](super::tanh()) and [`sigmoid`](super::sigmoid()).

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, Layout, Result, Shape};

/// The forward pass of an elementwise op: `rows` over each contiguous row of an `f32`
/// tensor, `scalar` per element when rows are not contiguous, `double` for `f64`.
pub(super) fn map(
    name: &'static str,
    storage: &CpuStorage,
    layout: &Layout,
    rows: fn(&mut [f32], &[f32]),
    scalar: fn(f32) -> f32,
    double: fn(f64) -> f64,
) -> Result<(CpuStorage, Shape)> {
    let out = match storage {
        CpuStorage::F32(v) => {
            CpuStorage::F32(map_rows(v, layout, rows, scalar).ok_or_else(|| {
                candle_core::Error::Msg(format!("{name}: a layout outside its storage"))
            })?)
        }
        CpuStorage::F64(v) => {
            CpuStorage::F64(candle_core::cpu_backend::unary_map(v, layout, double))
        }
        s => return Err(candle_core::Error::UnsupportedDTypeForOp(s.dtype(), name)),
    };
    Ok((out, layout.shape().clone()))
}

/// The elements `layout` selects from `v`, in its order, mapped one contiguous row at a
/// time when rows are contiguous (the LSTM's gates are column slices of one tensor), so
/// that each row is one vectorised loop; `None` if the layout reaches outside `v`.
fn map_rows(
    v: &[f32],
    layout: &Layout,
    rows: fn(&mut [f32], &[f32]),
    scalar: fn(f32) -> f32,
) -> Option<Vec<f32>> {
    let (dims, strides) = (layout.dims(), layout.stride());
    let Some((&row, outer)) = dims.split_last().filter(|_| strides.last() == Some(&1)) else {
        return Some(candle_core::cpu_backend::unary_map(v, layout, scalar));
    };
    let count: usize = outer.iter().product();
    let mut out = Vec::with_capacity(count * row);
    for r in 0..count {
        // The offset of row r: its index in every outer dimension times that stride.
        let (mut rest, mut start) = (r, layout.start_offset());
        for (&d, &s) in outer.iter().zip(strides).rev() {
            start += (rest % d) * s;
            rest /= d;
        }
        let block = v.get(start..start.checked_add(row)?)?;
        let done = out.len();
        out.resize(done + row, 0.0);
        rows(out.get_mut(done..)?, block);
    }
    Some(out)
}

/// What the ops' tests share: comparing a slice function with its reference on every
/// float, and an op with candle's own, forward and backward.
#[cfg(test)]
pub(super) mod testing {
    use candle_core::{Device, Result, Tensor, Var};

    /// A float's bits, every NaN made one.
    pub fn canonical(f: f32) -> u32 {
        if f.is_nan() {
            0x7fc0_0000
        } else {
            f.to_bits()
        }
    }

    /// How many of the 2³² floats `rows` maps to other bits than `reference`, run a
    /// million at a time through the slice function, as the op runs it.
    pub fn mismatches_on_every_float(
        rows: fn(&mut [f32], &[f32]),
        reference: fn(f32) -> f32,
    ) -> usize {
        let mut bad = 0;
        let mut out = vec![0f32; 1 << 20];
        for chunk in 0..(1u64 << 12) {
            let x: Vec<f32> = (0..1u64 << 20)
                .map(|i| f32::from_bits(((chunk << 20) | i) as u32))
                .collect();
            rows(&mut out, &x);
            bad += x
                .iter()
                .zip(&out)
                .filter(|&(&v, &o)| canonical(o) != canonical(reference(v)))
                .count();
        }
        bad
    }

    /// `ours` and `theirs` give the same bits, and so do their gradients, on a spread of
    /// values `scale` wide with the special ones added; also on a strided view.
    pub fn assert_same_op_and_gradient(
        ours: fn(&Tensor) -> Result<Tensor>,
        theirs: fn(&Tensor) -> Result<Tensor>,
        scale: f32,
    ) {
        let dev = Device::Cpu;
        let values: Vec<f32> = (0..999)
            .map(|i| ((i as f32) * 0.37).sin() * (1.0 + (i % 7) as f32 * scale))
            .chain([0.0, -0.0, 1e-30, 30.0, -30.0, 100.0, -100.0])
            .chain([f32::NAN, f32::INFINITY])
            .collect();
        let x = Var::from_vec(values, (2, 504), &dev).unwrap();
        let w = Tensor::arange(0f32, 1008., &dev)
            .unwrap()
            .reshape((2, 504))
            .unwrap();
        let flat = |t: &Tensor| {
            let v: Vec<Vec<f32>> = t.to_vec2().unwrap();
            v.into_iter().flatten().map(canonical).collect::<Vec<u32>>()
        };
        let grad = |y: &Tensor| {
            let g = (y * &w).unwrap().sum_all().unwrap().backward().unwrap();
            flat(g.get(x.as_tensor()).unwrap())
        };
        let (a, b) = (ours(x.as_tensor()).unwrap(), theirs(x.as_tensor()).unwrap());
        assert_eq!(flat(&a), flat(&b), "forward");
        assert_eq!(grad(&a), grad(&b), "backward");
        // A strided view takes the general path.
        let view = x.as_tensor().t().unwrap();
        assert_eq!(
            flat(&ours(&view).unwrap().t().unwrap()),
            flat(&b),
            "strided"
        );
    }
}
