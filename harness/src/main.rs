//! `vln-bench`: the R2R benchmark and look-ahead planning harness — the command line over
//! the `harness` library (`src/lib.rs`). Each command's module in `commands/` parses and
//! checks its arguments, calls the library and prints; no command imports another.
//!
//! Every error ends the program with one line on stderr and exit code 2.

// glibc's per-thread arenas grow by mprotect calls that serialise the threads on the
// address-space lock; with mimalloc `eval --split train` runs in ~75 ms instead of ~110 ms.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

mod commands;

use clap::Parser as _;

fn main() {
    pin_thread_count();
    let cli = match commands::Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => e.exit(), // --help, --version
        Err(e) => {
            eprintln!("{}", clap_one_line(&e));
            std::process::exit(2);
        }
    };
    if let Err(e) = commands::run(cli) {
        let (line, backtraces) = harness::error_report(&e);
        eprintln!("error: {line}");
        for b in backtraces {
            eprintln!("{b}");
        }
        std::process::exit(2);
    }
}

/// Sets `RAYON_NUM_THREADS`, when unset, to the thread count rayon takes by default.
///
/// candle asks for its thread count on every matrix product, and without the variable that
/// means opening and parsing `/proc/cpuinfo` each time: about 2,500 reads per planning
/// episode, some 5% of a `run`. With it set, the answer comes from the environment. Rayon's
/// pool is the same size either way, and no result depends on the thread count.
fn pin_thread_count() {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        // Before any other thread exists, so nothing reads the environment meanwhile.
        std::env::set_var("RAYON_NUM_THREADS", threads.to_string());
    }
}

/// clap's message (which spreads over several lines, with a usage section) on one line:
/// the problem, then the possible values or the usage.
fn clap_one_line(e: &clap::Error) -> String {
    let text = e.render().to_string();
    let kept: Vec<&str> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with("For more information"))
        .collect();
    let line = kept.join(" ");
    if line.starts_with("error:") {
        line
    } else {
        format!("error: {line}")
    }
}
