//! The look-ahead planning harness as a library; the `vln-bench` binary (`src/main.rs`,
//! `src/commands/`) is a thin command line over it. ARCHITECTURE.md at the repository root
//! maps the crates, the plug points and how an episode flows.
//!
//! - The planner: [`planner`] (one episode's loop, the [`planner::ObservationSource`]s, with
//!   [`planner::sources::Visited`] the only door to real panoramas), [`models`] (the
//!   checkpoints a run loads), [`experiment`] (a split loaded once, one cell run through its
//!   journal) and [`runs`] (the journals: resumable, sharded, merged).
//! - The models on their own: [`agent_eval`], [`compat_eval`], [`world_eval`], [`training`].
//! - Results: [`report`], [`markdown`], [`table3`] (the paper's Table 3 beside ours),
//!   [`bootstrap`], [`paired`] (`eval --baseline`), [`draw`] (PNGs), [`progress`], [`timing`]
//!   (`--timing`); and [`fetch`] (filling a data directory).

pub mod agent_eval;
pub mod bootstrap;
pub mod compat_eval;
pub mod draw;
pub mod experiment;
pub mod fetch;
pub mod markdown;
pub mod models;
pub mod paired;
pub mod planner;
pub mod progress;
pub mod report;
pub mod runs;
pub mod table3;
pub mod timing;
pub mod training;
pub mod world_eval;
