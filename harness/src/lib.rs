//! The look-ahead planning harness as a library; the `vln-bench` binary (`src/main.rs`,
//! `src/commands/`) is a thin command line over it (ARCHITECTURE.md maps it all).
//!
//! - The planner: [`planner`] (one episode's loop, the [`planner::ObservationSource`]s, with
//!   [`planner::sources::Visited`] the only door to real panoramas), [`models`] (the
//!   checkpoints a run loads), [`experiment`] (a split loaded once, one cell run through its
//!   journal) and [`runs`] (the journals: resumable, sharded, merged).
//! - Scoring predictions: [`evaluation`]; the models on their own: [`agent_eval`],
//!   [`compat_eval`], [`world_eval`], [`training`].
//! - Results: [`report`], [`markdown`], [`table3`] (the paper's Table 3 beside ours),
//!   [`bootstrap`], [`paired`] (`eval --baseline`), [`draw`] (PNGs), [`progress`], [`timing`]
//!   (`--timing`); and [`fetch`] (filling a data directory).

pub mod agent_eval;
pub mod bootstrap;
pub mod compat_eval;
pub mod draw;
pub mod evaluation;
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

/// The error and its causes on one line. A cause that the message before it already quotes
/// (a context that formats its source, like `cannot read X: {e}`) is not repeated, so an
/// error such as "No such file or directory (os error 2)" appears once. An error that lists
/// items (every invalid entry of a predictions file) keeps them on indented lines below.
pub fn error_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    let mut out = String::with_capacity(line.len());
    for (i, piece) in line.split('\n').enumerate() {
        if i > 0 {
            out.push(if piece.starts_with("  ") { '\n' } else { ' ' });
        }
        out.push_str(piece);
    }
    out
}
