//! `tanh` for every network's forward pass, bit for bit what glibc's `tanhf` gives, but in
//! a form the compiler vectorises: candle's `Tensor::tanh` calls the platform's scalar
//! `tanhf` once per element, and in the compatibility model's scoring that call (with the
//! `expm1f` inside it) took about a fifth of the time.
//!
//! This computes the same function — the algorithm of fdlibm's `tanhf`/`expm1f` (Sun
//! Microsystems, 1993), which glibc 2.36's `tanhf` is — with every branch evaluated and the
//! right one selected, so that a loop over a slice becomes SIMD code. The operations and
//! their order are the algorithm's, so every result is the same float: on glibc 2.36, x86-64
//! it was checked against the library over all 2³² inputs (the ignored test
//! `tanh_matches_the_platform_libm_on_every_float`); a golden digest of its values keeps it so
//! on any platform. The shipped checkpoints were trained and their tables made with these bits.

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};

use super::elementwise;

/// `tanh` of every element of `x`: what [`Tensor::tanh`] computes over glibc 2.36, to the
/// last bit, whatever the platform's library, with the same gradient (`1 − tanh²`, formed
/// as candle forms it).
pub fn tanh(x: &Tensor) -> Result<Tensor> {
    if x.device().is_cpu() {
        x.apply_op1(Tanh)
    } else {
        x.tanh()
    }
}

struct Tanh;

impl CustomOp1 for Tanh {
    fn name(&self) -> &'static str {
        "tanh (fdlibm, vectorised)"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        elementwise::map(self.name(), storage, layout, tanh_into, tanh_f32, f64::tanh)
    }

    /// candle's own backward of `tanh` subtracts `grad · (tanh² − 1)` from the argument's
    /// gradient; a custom op's is added, so this returns its negation: the same floats.
    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let minus_dtanh = (res.sqr()? - 1.)?;
        Ok(Some((grad_res * minus_dtanh)?.neg()?))
    }
}

/// `out[i] = tanh(x[i])`, in AVX2 where the CPU has it (eight lanes, and blends for the
/// selects: about four times the platform's `tanhf`, twice plain SSE2). The same floats
/// either way: the instructions differ, the operations do not (Rust never fuses a multiply
/// and an add on its own).
pub(super) fn tanh_into(out: &mut [f32], x: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, as just checked.
        unsafe { tanh_into_avx2(out, x) };
        return;
    }
    tanh_into_portable(out, x);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn tanh_into_avx2(out: &mut [f32], x: &[f32]) {
    tanh_into_portable(out, x);
}

/// The loop itself, inlined into each caller so that it is compiled for its features.
#[inline(always)]
fn tanh_into_portable(out: &mut [f32], x: &[f32]) {
    for (o, &v) in out.iter_mut().zip(x) {
        *o = tanh_f32(v);
    }
}

/// `tanh(x)` as fdlibm computes it: `expm1f(±2|x|)` turned into `tanh`, every case of the
/// algorithm computed and the one for `x` selected (a select vectorises, a branch does not).
#[inline(always)]
pub fn tanh_f32(x: f32) -> f32 {
    // The constants of fdlibm's expm1f, by their bits.
    const LN2_HI: f32 = f32::from_bits(0x3f31_7180);
    const LN2_LO: f32 = f32::from_bits(0x3717_f7d1);
    const INV_LN2: f32 = f32::from_bits(0x3fb8_aa3b);
    const Q1: f32 = f32::from_bits(0xbd08_8889);
    const Q2: f32 = f32::from_bits(0x3ad0_0d01);
    const Q3: f32 = f32::from_bits(0xb8a6_70cd);
    const Q4: f32 = f32::from_bits(0x3686_7e54);
    const Q5: f32 = f32::from_bits(0xb457_edbb);
    // 1.5 · 2²³: a float in [-2²², 2²²] plus this is rounded to an integer that sits in the
    // low bits of the sum, which turns a float into an integer without a conversion
    // instruction (a saturating `as i32` does not vectorise).
    const ROUND: f32 = 12_582_912.0;
    const ROUND_BITS: i32 = 0x4b40_0000;

    let ix = (x.to_bits() & 0x7fff_ffff) as i32;
    let ax = f32::from_bits(ix as u32);
    // tanh uses expm1(2|x|) when |x| >= 1, else expm1(-2|x|).
    let big = ix >= 0x3f80_0000;
    let a = if big { 2.0 * ax } else { -2.0 * ax };
    let ha = (a.to_bits() & 0x7fff_ffff) as i32;

    // expm1f's argument reduction a = k ln2 + r, with k = ±1 given directly near ln2 and
    // otherwise trunc(a / ln2 ± 1/2).
    let near = ha < 0x3f85_1592;
    let v = INV_LN2 * a + if big { 0.5 } else { -0.5 };
    let rounded = v + ROUND;
    let r = rounded - ROUND;
    let truncated = (rounded.to_bits() as i32).wrapping_sub(ROUND_BITS)
        - i32::from(v >= 0.0 && r > v)
        + i32::from(v < 0.0 && r < v);
    let k_reduced = if near {
        if big {
            1
        } else {
            -1
        }
    } else {
        truncated
    };
    let t = k_reduced as f32;
    let (hi, lo) = if near {
        if big {
            (a - LN2_HI, LN2_LO)
        } else {
            (a + LN2_HI, -LN2_LO)
        }
    } else {
        (a - t * LN2_HI, t * LN2_LO)
    };
    let reduced = hi - lo;
    let reduce = ha > 0x3eb1_7218;
    let k = if reduce { k_reduced } else { 0 };
    let xr = if reduce { reduced } else { a };
    let c = if reduce { (hi - reduced) - lo } else { 0.0 };

    // The rational approximation on the reduced argument.
    let hfx = 0.5 * xr;
    let hxs = xr * hfx;
    let r1 = 1.0 + hxs * (Q1 + hxs * (Q2 + hxs * (Q3 + hxs * (Q4 + hxs * Q5))));
    let tt = 3.0 - r1 * hfx;
    let e0 = hxs * ((r1 - tt) / (6.0 - xr * tt));
    let e = (xr * (e0 - c) - c) - hxs;

    // Scaling back by 2^k, one way per range of k (k = 1 cannot occur: |a| is below
    // 1.5 ln2 only when a < 0).
    let exponent = k.wrapping_shl(23) as u32;
    let scaled = |y: f32| f32::from_bits(y.to_bits().wrapping_add(exponent));
    let two_minus_k = f32::from_bits(0x7f_i32.wrapping_sub(k).wrapping_shl(23) as u32);
    let expm1 = if k == 0 {
        xr - (xr * e0 - hxs)
    } else if k == -1 {
        0.5 * (xr - e) - 0.5
    } else if k <= -2 || k > 56 {
        scaled(1.0 - (e - xr)) - 1.0
    } else if k < 23 {
        scaled((1.0 - two_minus_k) - (e - xr))
    } else {
        scaled((xr - (e + two_minus_k)) + 1.0)
    };
    // expm1 of an argument below 2⁻²⁵ is the argument.
    let expm1 = if ha < 0x3300_0000 { a } else { expm1 };

    let q = if big { 2.0 } else { -expm1 } / (expm1 + 2.0);
    let z = if big { 1.0 - q } else { q };
    // |x| >= 22 gives 1, |x| < 2⁻⁵⁵ gives x, and NaN stays NaN.
    let z = if ix >= 0x41b0_0000 {
        1.0
    } else if ix < 0x2400_0000 {
        ax
    } else {
        z
    };
    let signed = f32::from_bits(z.to_bits() | (x.to_bits() & 0x8000_0000));
    if ix > 0x7f80_0000 {
        x + x
    } else {
        signed
    }
}

#[cfg(test)]
mod tests {
    use super::super::elementwise::testing;
    use super::*;

    /// The FNV-1a digest of `tanh` of every 4097th float (so every exponent and many
    /// mantissas), NaNs made one, computed by `eval` on the whole vector at once.
    fn sampled_digest(eval: impl Fn(&[f32]) -> Vec<f32>) -> u64 {
        let x: Vec<f32> = (0..=u32::MAX).step_by(4097).map(f32::from_bits).collect();
        let mut digest = 0xcbf2_9ce4_8422_2325_u64;
        for y in eval(&x) {
            for byte in testing::canonical(y).to_le_bytes() {
                digest = (digest ^ u64::from(byte)).wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
        digest
    }

    /// The digest of glibc 2.36's `tanhf` on those floats, which this function must keep
    /// giving on every platform: the shipped checkpoints were made with these bits.
    const GLIBC_2_36_DIGEST: u64 = 0xa5cd_321a_2a77_668d;

    #[test]
    fn tanh_gives_the_reference_bits() {
        let looped = |x: &[f32]| {
            let mut out = vec![0f32; x.len()];
            tanh_into(&mut out, x);
            out
        };
        let scalar = |x: &[f32]| x.iter().map(|&v| tanh_f32(v)).collect();
        assert_eq!(sampled_digest(looped), GLIBC_2_36_DIGEST);
        assert_eq!(sampled_digest(scalar), GLIBC_2_36_DIGEST);
    }

    /// glibc lists 2 ulps as `tanhf`'s largest known error on x86-64.
    #[test]
    fn tanh_is_within_two_ulps_of_the_exact_value() {
        for i in (0..=u32::MAX).step_by(997) {
            let x = f32::from_bits(i);
            let got = tanh_f32(x);
            if x.is_nan() {
                assert!(got.is_nan());
                continue;
            }
            let exact = (f64::from(x)).tanh() as f32;
            let ulps = (i64::from(got.to_bits()) - i64::from(exact.to_bits())).abs();
            assert!(ulps <= 2, "tanh({x:e}) = {got:e}, exactly {exact:e}");
        }
    }

    #[test]
    #[ignore = "2³² evaluations: run with --release -- --ignored"]
    fn tanh_matches_the_platform_libm_on_every_float() {
        let bad = testing::mismatches_on_every_float(tanh_into, f32::tanh);
        assert_eq!(bad, 0, "floats where tanh and the platform's tanhf differ");
    }

    /// Against candle's own op, which calls the platform's `tanhf`: on the reference
    /// platform the two agree to the bit, forward and backward.
    #[test]
    fn the_op_and_its_gradient_are_candles_to_the_bit() {
        testing::assert_same_op_and_gradient(tanh, Tensor::tanh, 3.0);
    }
}
