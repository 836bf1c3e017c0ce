//! Fixed observations, re-exported from [`r2r::observation::fixed`], where the observation
//! vocabulary lives (kept here so that callers of `agents::observations` keep compiling).

pub use r2r::observation::fixed::{blank_features, ObservationKind, Observations};
