//! The look-ahead planning harness as a library; the `vln-bench` binary (`src/main.rs`,
//! `src/commands/`) is a thin command line over it. ARCHITECTURE.md at the repository root
//! maps the crates, the plug points and how an episode flows.
//!
//! The planner and what it runs on:
//! - [`planner`]: one episode's planning loop ([`planner::plan_episode`]) and the
//!   observation sources of unvisited viewpoints — the [`planner::ObservationSource`] plug
//!   point and its implementations, with [`planner::sources::Visited`] the only door
//!   to real panoramas.
//! - [`models`]: the shipped checkpoints a run loads (tokenizer, follower, compatibility
//!   model, Structure Generator).
//! - [`experiment`]: a split's data, ground truth and models loaded once, and the runner of
//!   one planning cell through its journal; [`runs`]: the journals (resumable, sharded,
//!   merged); [`lock`]: one writer at a time per run directory, training output and data
//!   directory.
//!
//! The models on their own, for the commands that evaluate, time and train them:
//! [`agent_eval`], [`compat_eval`], [`world_eval`], and [`training`] (what every `train`
//! command records).
//!
//! Results: [`report`] (metric summaries), [`markdown`] (tables), [`table3`] (the paper's
//! Table 3 beside ours), [`bootstrap`] (paired intervals), [`paired`] (two agents compared
//! on the same instructions), [`draw`] (panoramas and plots as PNGs), [`progress`] (bars),
//! [`timing`] (`--timing`), and [`fetch`] (filling a data directory).

pub mod agent_eval;
pub mod bootstrap;
pub mod compat_eval;
pub mod draw;
pub mod experiment;
pub mod fetch;
pub mod lock;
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
