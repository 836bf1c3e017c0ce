//! The building blocks that the networks of every crate share (see ARCHITECTURE.md,
//! "Shared network parts"): seeded initialisation ([`init`]), layers and dropout
//! ([`layers`]), `tanh` and the sigmoid vectorised with candle's bits ([`tanh`](mod@tanh),
//! [`sigmoid`](mod@sigmoid)), and the training plumbing that has no tensors in it — the
//! learning-rate schedule and the progress events every trainer reports ([`train`]).
//!
//! The follower (here), the compatibility model (`compat_model`) and the Structure
//! Generator's training (`worldmodel`) use them, so a change here changes all three; the
//! shipped checkpoints are reproduced by their `train` commands only while the numbers
//! these produce stay the same to the last bit.

mod elementwise;
pub mod init;
pub mod layers;
mod lstm_cell;
pub mod sigmoid;
pub mod tanh;
pub mod train;

pub use init::{standard_normal, Init};
pub use layers::{dropout, Linear, Lstm};
pub use sigmoid::sigmoid;
pub use tanh::tanh;
pub use train::{CosineSchedule, Progress};

/// Checks that every floating-point tensor of a checkpoint holds only finite numbers: a NaN
/// or infinite weight (a diverged training, a corrupted file) would otherwise run, score
/// nothing and write NaNs (as JSON nulls) into every record. Every checkpoint loader calls
/// this; the error names the first bad tensor by name, for the loader's one-line message.
pub fn check_finite<'a>(
    tensors: impl IntoIterator<Item = (&'a String, &'a candle_core::Tensor)>,
) -> Result<(), String> {
    let mut tensors: Vec<_> = tensors.into_iter().collect();
    tensors.sort_by(|a, b| a.0.cmp(b.0));
    for (name, t) in tensors {
        if !t.dtype().is_float() {
            continue;
        }
        let values = t
            .flatten_all()
            .and_then(|t| t.to_dtype(candle_core::DType::F64))
            .and_then(|t| t.to_vec1::<f64>())
            .map_err(|e| format!("tensor {name} cannot be read: {e}"))?;
        if let Some(bad) = values.iter().find(|v| !v.is_finite()) {
            return Err(format!(
                "tensor {name} holds {bad} (not a finite number): the checkpoint is corrupt or its training diverged"
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Tensor};

    #[test]
    fn non_finite_tensors_are_named() {
        let ok = Tensor::new(&[1.0f32, -2.0], &Device::Cpu).unwrap();
        let nan = Tensor::new(&[1.0f32, f32::NAN], &Device::Cpu).unwrap();
        let inf = Tensor::new(&[f32::INFINITY], &Device::Cpu).unwrap();
        let ints = Tensor::new(&[3u32], &Device::Cpu).unwrap();
        let (a, b, c, d) = (
            "a".to_string(),
            "b".to_string(),
            "c".to_string(),
            "d".to_string(),
        );
        assert!(check_finite([(&a, &ok), (&d, &ints)]).is_ok());
        let e = check_finite([(&c, &inf), (&b, &nan), (&a, &ok)]).unwrap_err();
        assert!(e.starts_with("tensor b holds NaN"), "{e}");
    }
}
