//! `vln-bench`: the R2R benchmark and look-ahead planning harness.
//!
//! Every error ends the program with one line on stderr and exit code 2.

// glibc's per-thread arenas grow by mprotect calls that serialise the threads on the
// address-space lock; with mimalloc `eval --split train` runs in ~75 ms instead of ~110 ms.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

mod commands;
mod fetch;
mod render;
mod report;
mod timing;

use clap::Parser;

fn main() {
    let cli = commands::Cli::parse();
    if let Err(e) = commands::run(cli) {
        eprintln!("error: {}", one_line(&e));
        std::process::exit(2);
    }
}

/// The error and its causes on one line.
fn one_line(e: &anyhow::Error) -> String {
    format!("{e:#}").replace('\n', " ")
}
