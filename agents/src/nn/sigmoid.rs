//! The logistic sigmoid for every network's forward pass, bit for bit what
//! `candle_nn::ops::sigmoid` gives, vectorised where the CPU allows it.
//!
//! candle computes `1 / (1 + expf(−x))` with one call of the platform's scalar `expf` per
//! element. On x86-64 with AVX2 and FMA, glibc's `expf` is its FMA build of Szabolcs Nagy's
//! algorithm (2017): `x · 32/ln 2` split into an integer `k` and a remainder `r`, `2^(k/32)`
//! from a 32-entry table, and a degree-3 polynomial in `r`, evaluated in double precision
//! with fused multiply-adds. This module evaluates exactly those operations eight lanes at
//! a time, so the results are the same floats — checked on the reference platform (glibc
//! 2.36) over all 2³² inputs by the ignored test
//! `sigmoid_matches_candles_on_every_float`. On any other CPU glibc takes another build,
//! and this module then simply calls the platform's `expf`, as candle does.

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};

use super::elementwise;

/// The sigmoid of every element of `x`: what `candle_nn::ops::sigmoid` computes, to the
/// last bit, with the same gradient (`σ · (1 − σ)`, formed as candle forms it).
pub fn sigmoid(x: &Tensor) -> Result<Tensor> {
    if x.device().is_cpu() {
        x.apply_op1(Sigmoid)
    } else {
        candle_nn::ops::sigmoid(x)
    }
}

struct Sigmoid;

impl CustomOp1 for Sigmoid {
    fn name(&self) -> &'static str {
        "sigmoid (vectorised)"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        elementwise::map(
            self.name(),
            storage,
            layout,
            sigmoid_into,
            sigmoid_libm,
            |v| 1.0 / ((-v).exp() + 1.0),
        )
    }

    /// candle's backward of its sigmoid, operation for operation.
    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let d_dx_sigmoid = res.ones_like()?.sub(res)?.mul(res)?;
        Ok(Some(grad_res.mul(&d_dx_sigmoid)?))
    }
}

/// candle's formula over the platform's `expf`.
fn sigmoid_libm(v: f32) -> f32 {
    1.0 / ((-v).exp() + 1.0)
}

/// `out[i] = σ(x[i])`: glibc's FMA `expf` in eight lanes where the CPU has AVX2 and FMA
/// (the CPUs on which glibc itself picks that build), the platform's `expf` elsewhere.
pub(super) fn sigmoid_into(out: &mut [f32], x: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports AVX2 and FMA, as just checked.
        unsafe { sigmoid_into_fma(out, x) };
        return;
    }
    for (o, &v) in out.iter_mut().zip(x) {
        *o = sigmoid_libm(v);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn sigmoid_into_fma(out: &mut [f32], x: &[f32]) {
    for (o, &v) in out.iter_mut().zip(x) {
        *o = 1.0 / (expf_fma(-v) + 1.0);
    }
}

/// `2^(i/32)` for i in 0..32, each with `i << 47` taken from its bits, so that adding
/// `k << 47` for any `k ≡ i (mod 32)` gives `2^(k/32)`.
const EXP2_TABLE: [u64; 32] = [
    0x3ff0000000000000,
    0x3fefd9b0d3158574,
    0x3fefb5586cf9890f,
    0x3fef9301d0125b51,
    0x3fef72b83c7d517b,
    0x3fef54873168b9aa,
    0x3fef387a6e756238,
    0x3fef1e9df51fdee1,
    0x3fef06fe0a31b715,
    0x3feef1a7373aa9cb,
    0x3feedea64c123422,
    0x3feece086061892d,
    0x3feebfdad5362a27,
    0x3feeb42b569d4f82,
    0x3feeab07dd485429,
    0x3feea47eb03a5585,
    0x3feea09e667f3bcd,
    0x3fee9f75e8ec5f74,
    0x3feea11473eb0187,
    0x3feea589994cce13,
    0x3feeace5422aa0db,
    0x3feeb737b0cdc5e5,
    0x3feec49182a3f090,
    0x3feed503b23e255d,
    0x3feee89f995ad3ad,
    0x3feeff76f2fb5e47,
    0x3fef199bdd85529c,
    0x3fef3720dcef9069,
    0x3fef5818dcfba487,
    0x3fef7c97337b9b5f,
    0x3fefa4afa2a490da,
    0x3fefd0765b6e4540,
];

/// `expf(x)` as glibc's FMA build computes it, the special cases selected rather than
/// branched to. Only called with FMA enabled (`mul_add` is then one instruction).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn expf_fma(x: f32) -> f32 {
    const N: f64 = 32.0;
    let inv_ln2_n = f64::from_bits(0x3ff7_1547_652b_82fe) * N;
    // 1.5 · 2⁵²: adding it rounds to an integer held in the low bits.
    let shift = f64::from_bits(0x4338_0000_0000_0000);
    let c0 = f64::from_bits(0x3fac_6af8_4b91_2394) / N / N / N;
    let c1 = f64::from_bits(0x3fce_bfce_50fa_c4f3) / N / N;
    let c2 = f64::from_bits(0x3fe6_2e42_ff0c_52d6) / N;

    let xd = f64::from(x);
    let z = inv_ln2_n * xd;
    let kd = z + shift;
    let ki = kd.to_bits();
    let kd = kd - shift;
    // The FMA build contracts z − kd with the product that made z.
    let r = inv_ln2_n.mul_add(xd, -kd);
    let t = EXP2_TABLE[(ki & 31) as usize].wrapping_add(ki.wrapping_shl(52 - 5));
    let s = f64::from_bits(t);
    let p = c0.mul_add(r, c1);
    let r2 = r * r;
    let y = c2.mul_add(r, 1.0);
    let y = p.mul_add(r2, y);
    let normal = (y * s) as f32;

    // |x| >= 88 or NaN: -inf gives 0, NaN and +inf themselves, overflow inf, underflow 0.
    let bits = x.to_bits();
    let abstop = (bits >> 20) & 0x7ff;
    if abstop < 0x42b {
        normal
    } else if bits == f32::NEG_INFINITY.to_bits() {
        0.0
    } else if abstop >= 0x7f8 {
        x + x
    } else if x > f32::from_bits(0x42b1_7217) {
        f32::INFINITY
    } else if x < f32::from_bits(0xc2cf_f1b4) {
        0.0
    } else {
        normal
    }
}

#[cfg(test)]
mod tests {
    use super::super::elementwise::testing::{self, canonical};
    use super::*;

    #[test]
    fn sigmoid_of_sampled_floats_is_candles() {
        let x: Vec<f32> = (0..=u32::MAX).step_by(4099).map(f32::from_bits).collect();
        let mut out = vec![0f32; x.len()];
        sigmoid_into(&mut out, &x);
        for (&v, &o) in x.iter().zip(&out) {
            assert_eq!(canonical(o), canonical(sigmoid_libm(v)), "sigmoid({v:e})");
        }
    }

    #[test]
    #[ignore = "2³² evaluations: run with --release -- --ignored"]
    fn sigmoid_matches_candles_on_every_float() {
        let bad = testing::mismatches_on_every_float(sigmoid_into, sigmoid_libm);
        assert_eq!(bad, 0, "floats where the sigmoid and candle's differ");
    }

    #[test]
    fn the_op_and_its_gradient_are_candles_to_the_bit() {
        testing::assert_same_op_and_gradient(sigmoid, candle_nn::ops::sigmoid, 20.0);
    }
}
