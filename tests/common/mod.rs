//! Helpers shared by the end-to-end tests of the `vln-bench` binary.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The binary under test, with an environment that cannot leak into the test: no data
/// dir, cache or proxy from the caller.
pub fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_vln-bench"));
    for v in [
        "VLN_BENCH_DATA",
        "VLN_BENCH_CACHE",
        "http_proxy",
        "HTTP_PROXY",
        "https_proxy",
        "HTTPS_PROXY",
        "all_proxy",
        "ALL_PROXY",
    ] {
        c.env_remove(v);
    }
    // A run given no data dir fills the per-user cache from the network: in tests it is a
    // cache that does not exist, filled from a mirror that does not either, so such a run
    // fails at once instead of downloading (the fresh-machine test sets both itself).
    let nowhere = std::env::temp_dir().join("vln-bench-tests-nowhere");
    c.env("XDG_CACHE_HOME", nowhere.join("cache"));
    c.env("VLN_BENCH_MIRROR", nowhere.join("mirror"));
    c
}

/// The real data: `$VLN_BENCH_DATA`, else `../shared/data` beside the workspace.
pub fn real_data() -> PathBuf {
    match std::env::var_os("VLN_BENCH_DATA") {
        Some(d) if !d.is_empty() => PathBuf::from(d),
        _ => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"),
    }
}

/// Runs the binary with `args`.
pub fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("the binary runs")
}

/// Asserts the run succeeded, showing its output if not.
pub fn assert_ok(out: &Output) {
    assert!(
        out.status.success(),
        "exit {:?}\nstdout: {}\nstderr: {}",
        out.status.code(),
        stdout(out),
        stderr(out)
    );
}

/// Standard error as text.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).to_string()
}

/// Asserts the run failed the way every bad input must: exit code 2, exactly one line on
/// stderr starting with `error:`, no panic; returns that line.
pub fn assert_one_line_error(out: &Output) -> String {
    let stderr = stderr(out);
    assert_eq!(out.status.code(), Some(2), "exit code; stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "one line expected: {stderr}");
    assert!(lines[0].starts_with("error: "), "{stderr}");
    lines[0].to_string()
}

/// Standard output as text.
pub fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).to_string()
}

/// The checkpoints shipped in the repository (`models/`).
pub fn shipped_models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models")
}

/// A temp path as text (the tests' temp paths are UTF-8).
pub fn path_str(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

/// The binary on the real data, with an observation cache shared by one test's runs (the
/// first run builds it; the rest read it in a fraction of the time).
pub fn on_real_data(cache: &Path) -> Command {
    let mut c = bin();
    c.env("VLN_BENCH_CACHE", cache)
        .arg("--data-dir")
        .arg(real_data());
    c
}

/// `run --json` of the blank source at one plan step on the first `limit` episodes (of
/// val_unseen unless `extra` names a split), with the shipped models unless `extra` names
/// others.
pub fn run_blank(cache: &Path, out: &Path, limit: &str, extra: &[&str]) -> Command {
    let mut c = on_real_data(cache);
    c.args([
        "run",
        "--obs",
        "blank",
        "--plan-steps",
        "1",
        "--limit",
        limit,
    ])
    .args(["--out", path_str(out), "--json"]);
    if !extra.contains(&"--models") {
        c.arg("--models").arg(shipped_models());
    }
    c.args(extra);
    c
}

/// The text of a data directory's `MANIFEST.sha256` with the line of `path` giving the
/// checksum of `bytes` instead (a manifest that agrees with an edited file).
pub fn manifest_with(manifest: &str, path: &str, bytes: &[u8]) -> String {
    let sha = r2r::manifest::sha256_bytes(bytes);
    manifest
        .lines()
        .map(|l| {
            if l.ends_with(path) {
                format!("{sha}  ./{path}\n")
            } else {
                format!("{l}\n")
            }
        })
        .collect()
}

/// A JSON file, parsed.
pub fn json_file(p: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}
