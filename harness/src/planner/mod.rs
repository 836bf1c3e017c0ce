//! Look-ahead planning (ARCHITECTURE.md, "How an episode flows"): at every step the
//! follower proposes candidate futures by beam search, the compatibility model ranks
//! "visited ⊕ candidate", and the agent takes the first step of the best candidate or stops.
//!
//! Visited viewpoints always use their real observations. The unvisited viewpoints of a
//! candidate — also the deeper steps the follower's beam search scores itself — are observed
//! only through an [`ObservationSource`]: the shipped ones are registered in
//! [`sources::registry`] (the ground truth, the world model's prediction, its re-projection
//! alone, the last real panorama repeated, a blank panorama). Only an upper bound (`gt`)
//! ever reads the ground truth of a viewpoint that has not been visited.

pub mod episode;
pub mod memo;
pub mod phase_clock;
pub mod sources;

#[cfg(test)]
mod no_leak_tests;

pub use episode::{plan_episode, PlanSettings};
pub use memo::MemoSource;
pub use phase_clock::{Phase, PhaseClock, Timed};
pub use sources::registry::SourceKind;
pub use sources::{target, Imagined, ObservationSource, Visited};
