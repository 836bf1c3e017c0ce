//! The parsers of the flags' values: every command's numbers go through these, so a bad
//! value is refused (exit 2, one line naming the flag) before any data is read or any work
//! starts, and no NaN, infinity or negative rate reaches a trainer or a checkpoint.

use anyhow::Result;
use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use r2r::observation::fixed::ObservationKind;

/// The values of `--obs` where an agent observes fixed observations, with their help.
pub fn observation_kind() -> impl TypedValueParser<Value = ObservationKind> {
    PossibleValuesParser::new(
        ObservationKind::ALL.map(|k| PossibleValue::new(k.name()).help(k.help())),
    )
    .try_map(|s| s.parse::<ObservationKind>())
}

/// A parsed float, or clap's one-line complaint.
fn finite(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a number"))?;
    if !v.is_finite() {
        return Err(format!("{s} is not a finite number"));
    }
    Ok(v)
}

/// A finite number > 0 (learning rates, durations).
pub fn positive(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v <= 0.0 {
        return Err(format!("{s} must be > 0"));
    }
    Ok(v)
}

/// A finite number >= 0 (loss weights, weight decay, distances).
pub fn non_negative(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v < 0.0 {
        return Err(format!("{s} must be >= 0"));
    }
    Ok(v)
}

/// A probability: a number in [0, 1].
pub fn probability(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if !(0.0..=1.0).contains(&v) {
        return Err(format!("{s} must be in [0, 1]"));
    }
    Ok(v)
}

/// A probability below 1 (dropout: at 1 nothing is left).
pub fn dropout(s: &str) -> Result<f32, String> {
    let v = probability(s)?;
    if v >= 1.0 {
        return Err(format!("{s} must be in [0, 1)"));
    }
    Ok(v as f32)
}

/// A count in `min..=max`: sizes the user gives are capped where larger ones would run
/// unbounded, and the cap is stated in the flag's help.
pub fn count_in(min: u64, max: u64) -> impl TypedValueParser<Value = usize> {
    move |s: &str| -> Result<usize, String> {
        let v: u64 = s
            .trim()
            .parse()
            .map_err(|_| format!("{s:?} is not a whole number"))?;
        if v < min {
            return Err(format!("{v} is less than {min}"));
        }
        if v > max {
            return Err(format!("{v} is more than the cap of {max}"));
        }
        usize::try_from(v).map_err(|_| format!("{v} is too large"))
    }
}

/// A count of at least 1, with no cap beyond what the data holds.
pub fn at_least_one() -> impl TypedValueParser<Value = usize> {
    count_in(1, u64::MAX)
}

/// The most candidates a beam search keeps (`--beam`): each one is a decoder state per step.
pub const MAX_BEAM: u64 = 64;

/// The most samples a world model draws per viewpoint (`dream`, `worldmodel diversity`).
pub const MAX_SAMPLES: u64 = 64;

/// The most worker threads `RAYON_NUM_THREADS` may ask for.
pub const MAX_THREADS: usize = 256;

/// Refuses a `RAYON_NUM_THREADS` that is not a number or asks for more than
/// [`MAX_THREADS`] threads (rayon would try to start them all, each with its own stack).
pub fn check_threads() -> Result<()> {
    let Some(v) = std::env::var_os("RAYON_NUM_THREADS") else {
        return Ok(());
    };
    let text = v.to_string_lossy();
    match text.trim().parse::<usize>() {
        // 0 is rayon's own "one per core".
        Ok(n) if n <= MAX_THREADS => Ok(()),
        Ok(n) => anyhow::bail!("RAYON_NUM_THREADS={n} is more than {MAX_THREADS} threads"),
        Err(_) => anyhow::bail!("RAYON_NUM_THREADS={text:?} is not a number of threads"),
    }
}
