//! The building blocks that the networks of every crate share (see ARCHITECTURE.md,
//! "Shared network parts"): seeded initialisation ([`init`]), layers and dropout
//! ([`layers`]), and the training plumbing that has no tensors in it — the learning-rate
//! schedule and the progress events every trainer reports ([`train`]).
//!
//! The follower (here), the compatibility model (`compat_model`) and the Structure
//! Generator's training (`worldmodel`) use them, so a change here changes all three; the
//! shipped checkpoints are reproduced by their `train` commands only while the numbers
//! these produce stay the same to the last bit.

pub mod init;
pub mod layers;
pub mod train;

pub use init::{standard_normal, Init};
pub use layers::{dropout, Linear, Lstm};
pub use train::{CosineSchedule, Progress};
