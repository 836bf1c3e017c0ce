//! The look-ahead planning harness as a library; the `vln-bench` binary (`src/main.rs`,
//! `src/commands/`) is a thin command line over it (ARCHITECTURE.md maps it all).
//!
//! - The planner: [`planner`] (one episode's loop, the registered observation sources, with
//!   [`planner::sources::Visited`] the only door to real panoramas), [`models`] (checkpoints),
//!   [`experiment`] (a split loaded once, one cell run through its journal), [`runs`]
//!   (journals, shards, regression tables) and [`lock`] (one writer per output).
//! - Scoring predictions: [`evaluation`]; the models on their own: [`agent_eval`],
//!   [`compat_eval`], [`world_eval`] (with its registry of world models); training every
//!   model: [`training`].
//! - Results: [`table3`], [`report`], [`markdown`], [`bootstrap`], [`paired`], [`grounding`],
//!   [`draw`], [`progress`], [`timing`]; and [`fetch`] (filling a data directory).

pub mod agent_eval;
pub mod bootstrap;
pub mod compat_eval;
pub mod draw;
pub mod evaluation;
pub mod experiment;
pub mod fetch;
pub mod grounding;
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

#[cfg(test)]
mod option_tests;

/// The error and its causes on one line. A cause that the message before it already quotes
/// (a context that formats its source, like `cannot read X: {e}`) is not repeated, so an
/// error such as "No such file or directory (os error 2)" appears once. An error that lists
/// items (every invalid entry of a predictions file) keeps them on indented lines below.
pub fn error_line(e: &anyhow::Error) -> String {
    error_report(e).0
}

/// [`error_line`], and the backtraces some causes carry (candle's errors do under
/// `RUST_BACKTRACE=1`), to print below it.
pub fn error_report(e: &anyhow::Error) -> (String, Vec<String>) {
    let mut line = String::new();
    let mut backtraces = Vec::new();
    for cause in e.chain() {
        let (text, backtrace) = without_backtrace(&cause.to_string());
        if let Some(b) = backtrace {
            backtraces.push(b);
        }
        if line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    (line, backtraces)
}

/// A message's own lines joined with spaces (an indented line, an item of a list, keeps its
/// line), and the backtrace that follows them (from its first frame line, `   0: …`), if any.
fn without_backtrace(text: &str) -> (String, Option<String>) {
    let is_frame = |l: &str| {
        l.trim_start()
            .split_once(':')
            .is_some_and(|(n, _)| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
    };
    let lines: Vec<&str> = text.lines().collect();
    let frame = lines
        .iter()
        .position(|l| l.starts_with(' ') && is_frame(l))
        .filter(|&i| i > 0)
        .unwrap_or(lines.len());
    let (own, backtrace) = lines.split_at(frame);
    let mut joined = String::with_capacity(text.len());
    for (i, l) in own.iter().enumerate() {
        if i > 0 {
            joined.push(if l.starts_with("  ") { '\n' } else { ' ' });
        }
        joined.push_str(l);
    }
    let backtrace = (!backtrace.is_empty()).then(|| backtrace.join("\n"));
    (joined, backtrace)
}
