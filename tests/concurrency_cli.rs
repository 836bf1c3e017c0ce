//! Issue 57, the races: two processes writing one run directory, one training output or one
//! data directory. Each test starts real processes; the first is frozen (SIGSTOP) once it
//! holds its lock, so that the second meets it there whatever the machine's speed, then let
//! go (SIGCONT) to finish. Nothing may be lost or doubled.

mod common;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::on_real_data as vb_cmd;
use common::path_str as s;
use common::{
    assert_ok, assert_one_line_error, bin, json_file, real_data, run_blank, shipped_models, stderr,
};
use serde_json::Value;

/// The lock file of a directory.
fn dir_lock(dir: &Path) -> PathBuf {
    dir.join(".vln-bench.lock")
}

/// The lock file of an output file.
fn file_lock(file: &Path) -> PathBuf {
    let name = file.file_name().unwrap().to_string_lossy();
    file.with_file_name(format!(".{name}.lock"))
}

/// A process started in the background, frozen once `lock` names it as the holder and each
/// of `written` exists.
struct Frozen {
    child: Child,
}

impl Frozen {
    fn start(cmd: Command, lock: &Path) -> Frozen {
        Self::start_after(cmd, lock, &[])
    }

    fn start_after(mut cmd: Command, lock: &Path, written: &[&Path]) -> Frozen {
        let mut child = cmd
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("the binary starts");
        let pid = child.id().to_string();
        let start = Instant::now();
        loop {
            let holder = std::fs::read_to_string(lock).unwrap_or_default();
            if holder.split_whitespace().next() == Some(pid.as_str())
                && written.iter().all(|p| p.exists())
            {
                break;
            }
            if let Some(status) = child.try_wait().unwrap() {
                let out = child.wait_with_output().unwrap();
                panic!(
                    "ended ({status}) before taking {}: {}",
                    lock.display(),
                    String::from_utf8_lossy(&out.stderr)
                );
            }
            assert!(start.elapsed() < Duration::from_secs(600), "never locked");
            std::thread::sleep(Duration::from_millis(10));
        }
        signal(&child, "STOP");
        // A holder removes its lock file before letting go: if it is still there, the
        // process was frozen holding the lock, not after.
        let holder = std::fs::read_to_string(lock).unwrap_or_default();
        assert!(
            holder.split_whitespace().next() == Some(pid.as_str()),
            "{} let go of {} before it was frozen; give it more to do",
            pid,
            lock.display()
        );
        Frozen { child }
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Lets it go on and waits for it to end.
    fn finish(self) -> Output {
        signal(&self.child, "CONT");
        self.child.wait_with_output().unwrap()
    }
}

fn signal(child: &Child, name: &str) {
    let ok = Command::new("kill")
        .args([&format!("-{name}"), &child.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill -{name}");
}

/// A refusal of the second writer: one line naming what is held and who holds it.
fn assert_refused(out: &Output, what: &Path, holder: u32) -> String {
    let line = assert_one_line_error(out);
    assert!(
        line.contains(s(what)) && line.contains(&format!("pid {holder}")),
        "{line}"
    );
    line
}

/// A run directory's episodes, each once.
fn episodes_once(dir: &Path) -> BTreeSet<String> {
    let text = std::fs::read_to_string(dir.join("episodes.jsonl")).unwrap();
    let ids: Vec<String> = text
        .lines()
        .map(|l| {
            let v: Value = serde_json::from_str(l).unwrap();
            v["instr_id"].as_str().unwrap().to_string()
        })
        .collect();
    let once: BTreeSet<String> = ids.iter().cloned().collect();
    assert_eq!(once.len(), ids.len(), "an episode recorded twice: {ids:?}");
    once
}

/// A run writing a directory holds it: a merge into it and a second run of it are refused,
/// naming the holder, and the run ends with every episode once and a summary of its own.
/// A merge of a shard still being written says so.
#[test]
fn a_run_directory_has_one_writer() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let done = tmp.path().join("done");
    assert_ok(&run_blank(&cache, &done, "6", &[]).output().unwrap());
    let live = tmp.path().join("live");
    let run = Frozen::start(run_blank(&cache, &live, "6", &[]), &dir_lock(&live));

    let merge = vb_cmd(&cache)
        .args(["merge", s(&done), "--out", s(&live)])
        .output()
        .unwrap();
    assert_refused(&merge, &live, run.pid());
    let second = run_blank(&cache, &live, "6", &[]).output().unwrap();
    assert_refused(&second, &live, run.pid());

    let out = run.finish();
    assert_ok(&out);
    assert!(stderr(&out).contains(&format!("6 episodes in {}", live.display())));
    assert_eq!(episodes_once(&live), episodes_once(&done));
    assert_eq!(json_file(&live.join("summary.json"))["episodes"], 6);
    assert_eq!(
        json_file(&live.join("config.json")),
        json_file(&done.join("config.json"))
    );
    assert!(!dir_lock(&live).exists());

    // A shard still being written is merged with a word about it.
    let one = tmp.path().join("one");
    let two = tmp.path().join("two");
    assert_ok(
        &run_blank(&cache, &two, "6", &["--shard", "2/2"])
            .output()
            .unwrap(),
    );
    let shard = Frozen::start_after(
        run_blank(&cache, &one, "6", &["--shard", "1/2"]),
        &dir_lock(&one),
        &[&one.join("config.json")],
    );
    let merged = tmp.path().join("merged");
    let out = vb_cmd(&cache)
        .args(["merge", s(&one), s(&two), "--out", s(&merged)])
        .output()
        .unwrap();
    let pid = shard.pid();
    assert_ok(&shard.finish());
    assert_ok(&out);
    let err = stderr(&out);
    assert!(
        err.contains(&format!("{} (shard 1/2) holds ", one.display()))
            && err.contains(&format!("still being written (pid {pid}")),
        "{err}"
    );
}

/// Two trainings into one `--out`: the second is refused, the first writes its files once.
#[test]
fn a_training_output_has_one_writer() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let out = tmp.path().join("t").join("f.safetensors");
    let train = || {
        let mut c = vb_cmd(&cache);
        c.args(["train", "agent", "--train-limit", "2", "--val-limit", "1"])
            .args(["--epochs", "1", "--batch-size", "2", "--out", s(&out)])
            .arg("--tokenizer")
            .arg(shipped_models().join("tokenizer.json"));
        c
    };
    let first = Frozen::start(train(), &file_lock(&out));
    assert_refused(&train().output().unwrap(), &out, first.pid());
    assert_ok(&first.finish());
    let record = json_file(&out.with_extension("json"));
    assert_eq!(record["training"]["history"].as_array().unwrap().len(), 1);
    assert!(out.is_file() && !file_lock(&out).exists());
}

/// Two fetches into one data directory: the second says another fetch holds it; the first
/// fills it whole.
#[test]
fn a_data_directory_has_one_fetch() {
    let tmp = tempfile::tempdir().unwrap();
    // A source of the real navigation graphs (some 90 files, enough to be frozen in the
    // middle of) with their own manifest.
    let src = tmp.path().join("src");
    let manifest = std::fs::read_to_string(real_data().join("MANIFEST.sha256")).unwrap();
    let lines: Vec<&str> = manifest
        .lines()
        .filter(|l| l.contains("connectivity/"))
        .collect();
    for l in &lines {
        let rel = l
            .split_whitespace()
            .nth(1)
            .unwrap()
            .trim_start_matches("./");
        std::fs::create_dir_all(src.join(rel).parent().unwrap()).unwrap();
        std::fs::copy(real_data().join(rel), src.join(rel)).unwrap();
    }
    std::fs::write(src.join("MANIFEST.sha256"), lines.join("\n") + "\n").unwrap();
    let target = tmp.path().join("data");
    let fetch = || {
        let mut c = bin();
        c.args(["--data-dir", s(&target), "data", "fetch", "--from", s(&src)]);
        c
    };
    let first = Frozen::start(fetch(), &dir_lock(&target));
    let line = assert_refused(&fetch().output().unwrap(), &target, first.pid());
    assert!(line.contains("fetch"), "{line}");
    assert_ok(&first.finish());
    let verify = bin()
        .args(["--data-dir", s(&target), "data", "verify", "--manifest"])
        .arg(src.join("MANIFEST.sha256"))
        .output()
        .unwrap();
    assert_ok(&verify);
    assert!(!dir_lock(&target).exists());
}
