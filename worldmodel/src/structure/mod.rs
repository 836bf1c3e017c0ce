//! The structure layer of a prediction, scored: the paper's Table 1 protocol ([`eval`]:
//! rollouts along paths, mIOU per step, best-of-k), its metric ([`miou`]) and the upper bounds
//! of what a context determines ([`bounds`]) — the counterparts of [`crate::language`]'s.

pub mod bounds;
pub mod eval;
pub mod miou;
