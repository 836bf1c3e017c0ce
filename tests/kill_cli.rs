//! `kill -9` at random moments of `run`, `merge`, `train agent` and `reproduce worldmodel`
//! (tiny settings), 20 kills and more in all: whatever a kill leaves, the rerun of the same
//! command neither refuses it nor trusts it wrongly — it finishes with exactly the result
//! of a run that was never interrupted, and no file it wrote is a part of one.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{assert_ok, shipped_models as models};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

/// The binary on the real data with a shared observation cache.
fn vb(cache: &Path, args: &[String]) -> Command {
    let mut c = common::on_real_data(cache);
    c.args(args);
    c
}

/// Starts `cmd`, waits a random moment of at most `max`, and kills it with SIGKILL unless
/// it ended by itself first — which it must have done successfully: a rerun that refuses
/// what an earlier kill left is the failure this test looks for.
fn kill_at_random(mut cmd: Command, max: Duration, rng: &mut ChaCha8Rng) -> bool {
    let mut child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Within the first 90% of a whole run, so that nearly every kill lands.
    let wait = Duration::from_millis(rng.random_range(0..=max.as_millis() as u64 * 9 / 10));
    let t0 = Instant::now();
    while t0.elapsed() < wait {
        if let Some(status) = child.try_wait().unwrap() {
            let out = child.wait_with_output().unwrap();
            assert!(
                status.success(),
                "a rerun after a kill failed: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            return false;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();
    true
}

fn text(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// A run dir's records (sorted by instr_id) and summary.
fn run_result(dir: &Path) -> (Vec<Value>, Value) {
    let mut records: Vec<Value> = text(&dir.join("episodes.jsonl"))
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    records.sort_by(|a, b| a["instr_id"].as_str().cmp(&b["instr_id"].as_str()));
    let summary = serde_json::from_str(&text(&dir.join("summary.json"))).unwrap();
    (records, summary)
}

/// No temporary file of an atomic write is left but those of killed processes, and every
/// file that is there parses.
fn whole_files(dir: &Path) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().to_string();
        if name.contains(".tmp") {
            continue; // a kill can strand a temporary file; nothing reads it
        }
        if name.ends_with(".json") {
            let t = text(&p);
            assert!(
                serde_json::from_str::<Value>(&t).is_ok(),
                "{name} is cut: {t:?}"
            );
        }
        if name.ends_with(".png") {
            let b = std::fs::read(&p).unwrap();
            assert!(b.ends_with(&[0xAE, 0x42, 0x60, 0x82]), "{name} is cut");
        }
    }
}

#[test]
fn kill_9_at_random_moments_never_leaves_what_a_rerun_refuses_or_trusts_wrongly() {
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let m = models();
    let mut kills = 0;
    let run_args = |out: &Path, shard: &str| -> Vec<String> {
        [
            "run",
            "--obs",
            "blank",
            "--plan-steps",
            "1",
            "--limit",
            "6",
            "--shard",
            shard,
            "--models",
            s(&m),
            "--out",
            s(out),
        ]
        .map(String::from)
        .to_vec()
    };

    // run: the reference (which also builds the observation cache), then one killed again
    // and again, then finished.
    let whole = tmp.path().join("whole");
    let t0 = Instant::now();
    assert_ok(&vb(&cache, &run_args(&whole, "1/1")).output().unwrap());
    let cold = t0.elapsed();
    let t0 = Instant::now();
    let warm_dir = tmp.path().join("warm");
    assert_ok(&vb(&cache, &run_args(&warm_dir, "1/1")).output().unwrap());
    let warm = t0.elapsed();
    assert_eq!(run_result(&warm_dir), run_result(&whole));
    eprintln!("run: {cold:?} cold, {warm:?} warm");
    let killed = tmp.path().join("killed");
    // Some kills miss (the run ended first): each phase tries until its share lands, so the
    // total does not hang on the machine's timing.
    let (mut landed, mut tries) = (0, 0);
    while landed < 7 && tries < 24 {
        tries += 1;
        if kill_at_random(vb(&cache, &run_args(&killed, "1/1")), warm, &mut rng) {
            landed += 1;
        } else {
            // The rerun finished before its kill: it must hold the reference's records, and
            // the next one starts from nothing, so that it has work left to be killed in (a
            // finished run's rerun ends at once, and every later kill would miss).
            assert_eq!(run_result(&killed), run_result(&whole));
            std::fs::remove_dir_all(&killed).unwrap();
        }
        if killed.is_dir() {
            whole_files(&killed);
        }
    }
    kills += landed;
    assert_ok(&vb(&cache, &run_args(&killed, "1/1")).output().unwrap());
    assert_eq!(run_result(&killed), run_result(&whole));

    // merge of two shards, killed, then rerun.
    let a = tmp.path().join("a");
    let b = tmp.path().join("b");
    assert_ok(&vb(&cache, &run_args(&a, "1/2")).output().unwrap());
    assert_ok(&vb(&cache, &run_args(&b, "2/2")).output().unwrap());
    let merged = tmp.path().join("merged");
    let merge_args: Vec<String> = ["merge", s(&a), s(&b), "--out", s(&merged)]
        .map(String::from)
        .to_vec();
    let t0 = Instant::now();
    assert_ok(&vb(&cache, &merge_args).output().unwrap());
    let took = t0.elapsed();
    assert_eq!(run_result(&merged), run_result(&whole));
    let (mut landed, mut tries) = (0, 0);
    while landed < 3 && tries < 18 {
        tries += 1;
        if kill_at_random(vb(&cache, &merge_args), took, &mut rng) {
            landed += 1;
        }
        whole_files(&merged);
    }
    kills += landed;
    eprintln!("{kills} kills landed in run and merge");
    assert_ok(&vb(&cache, &merge_args).output().unwrap());
    assert_eq!(run_result(&merged), run_result(&whole));

    // train agent, tiny: killed, resumed (--resume once a resume record exists), finished
    // with the very checkpoint of an uninterrupted run.
    let train = |out: &Path, resume: bool| -> Vec<String> {
        let tok = m.join("tokenizer.json");
        let mut v: Vec<String> = [
            "train",
            "agent",
            "--tokenizer",
            s(&tok),
            "--train-limit",
            "16",
            "--val-limit",
            "4",
            "--epochs",
            "4",
            "--teacher-epochs",
            "1",
            "--batch-size",
            "8",
            "--embed-dim",
            "8",
            "--hidden-dim",
            "16",
            "--out",
            s(out),
        ]
        .map(String::from)
        .to_vec();
        if resume {
            v.push("--resume".into());
        }
        v
    };
    let clean = tmp.path().join("clean/f.safetensors");
    let t0 = Instant::now();
    assert_ok(&vb(&cache, &train(&clean, false)).output().unwrap());
    let took = t0.elapsed();
    let trained = tmp.path().join("trained/f.safetensors");
    let info = trained.with_extension("resume.json");
    // A resumed training has less left to do than `took`, so some kills miss: try until six
    // land (at most 18 tries).
    let (mut train_kills, mut tries) = (0, 0);
    while train_kills < 6 && tries < 18 {
        tries += 1;
        if kill_at_random(vb(&cache, &train(&trained, info.is_file())), took, &mut rng) {
            train_kills += 1;
        } else if trained.is_file() {
            // Finished before its kill (as for the run above): the uninterrupted run's
            // checkpoint, and the next training starts from nothing.
            assert_eq!(
                std::fs::read(&trained).unwrap(),
                std::fs::read(&clean).unwrap()
            );
            std::fs::remove_dir_all(trained.parent().unwrap()).unwrap();
        }
        let dir = trained.parent().unwrap_or(tmp.path());
        if dir.is_dir() {
            whole_files(dir);
        }
    }
    kills += train_kills;
    eprintln!("{kills} kills landed in run, merge and training ({tries} tries of training)");
    let finished = trained.with_extension("json");
    let done = finished.is_file()
        && serde_json::from_str::<Value>(&text(&finished)).unwrap()["finished"] == true;
    if !done {
        assert_ok(
            &vb(&cache, &train(&trained, info.is_file()))
                .output()
                .unwrap(),
        );
    }
    assert_eq!(
        std::fs::read(&trained).unwrap(),
        std::fs::read(&clean).unwrap(),
        "the resumed training's checkpoint differs from the uninterrupted one"
    );

    // reproduce worldmodel, its cheapest real configuration (3 paths of a split, 3 walks):
    // every table it leaves is
    // whole, and the finished rerun writes the uninterrupted run's tables.
    let wm = |out: &Path| -> Vec<String> {
        let sg = m.join("structure_gen.safetensors");
        [
            "reproduce",
            "worldmodel",
            "--checkpoint",
            s(&sg),
            "--splits",
            "val_seen",
            "--limit",
            "3",
            "--test-walks",
            "3",
            "--skip-diversity",
            "--out-dir",
            s(out),
        ]
        .map(String::from)
        .to_vec()
    };
    let wm_clean = tmp.path().join("wm_clean");
    let t0 = Instant::now();
    assert_ok(&vb(&cache, &wm(&wm_clean)).output().unwrap());
    let took = t0.elapsed();
    let wm_killed = tmp.path().join("wm_killed");
    let (mut landed, mut tries) = (0, 0);
    while landed < 4 && tries < 12 {
        tries += 1;
        if kill_at_random(vb(&cache, &wm(&wm_killed)), took, &mut rng) {
            landed += 1;
        }
        if wm_killed.is_dir() {
            whole_files(&wm_killed);
        }
    }
    kills += landed;
    assert_ok(&vb(&cache, &wm(&wm_killed)).output().unwrap());
    for e in std::fs::read_dir(&wm_clean).unwrap() {
        let name = e.unwrap().file_name();
        if name.to_string_lossy().ends_with(".json") {
            let a: Value = serde_json::from_str(&text(&wm_clean.join(&name))).unwrap();
            let b: Value = serde_json::from_str(&text(&wm_killed.join(&name))).unwrap();
            assert_eq!(a, b, "{name:?}");
        }
    }
    eprintln!("{kills} kills landed");
    assert!(kills >= 20, "only {kills} kills landed");
}
