//! `vln-bench run` and `vln-bench merge` end to end on the real data with the shipped
//! checkpoints: results as they go, resuming after a kill, shards, thread counts, the test
//! split's leaderboard file, and bad flags.

mod common;

use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use common::{assert_ok, assert_one_line_error, bin, real_data, run, stdout};
use serde_json::Value;

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

/// The models shipped in the repository.
fn models() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models")
        .to_str()
        .unwrap()
        .to_string()
}

fn run_args<'a>(data: &'a str, models: &'a str, out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec![
        "--data-dir",
        data,
        "run",
        "--obs",
        "repeated",
        "--plan-steps",
        "2",
        "--split",
        "val_unseen",
        "--limit",
        "10",
        "--models",
        models,
        "--out",
        out,
        "--json",
    ];
    v.extend_from_slice(extra);
    v
}

/// The episode records of a run directory, sorted by instr_id.
fn records(dir: &Path) -> Vec<Value> {
    let text = std::fs::read_to_string(dir.join("episodes.jsonl")).unwrap();
    let mut v: Vec<Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    v.sort_by(|a, b| a["instr_id"].as_str().cmp(&b["instr_id"].as_str()));
    v
}

fn summary(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn a_killed_run_resumes_to_the_same_result_and_threads_do_not_matter() {
    let data = real_data();
    let models = models();
    let tmp = tempfile::tempdir().unwrap();
    let whole = tmp.path().join("whole");
    let out = run(&run_args(s(&data), &models, s(&whole), &[]));
    assert_ok(&out);
    let printed: Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(printed["episodes"], 10);
    assert_eq!(printed, summary(&whole));

    // Kill -9 once a few episodes are written, then rerun the same command.
    let killed = tmp.path().join("killed");
    let mut child = bin()
        .args(run_args(s(&data), &models, s(&killed), &[]))
        .env("RAYON_NUM_THREADS", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    loop {
        let lines = std::fs::read_to_string(killed.join("episodes.jsonl"))
            .map(|t| t.lines().count())
            .unwrap_or(0);
        if lines >= 3 || t0.elapsed() > Duration::from_secs(300) {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let before = std::fs::read_to_string(killed.join("episodes.jsonl"))
        .unwrap()
        .lines()
        .count();
    assert!(before < 10, "the run finished before it could be killed");
    let out = run(&run_args(s(&data), &models, s(&killed), &[]));
    assert_ok(&out);
    assert_eq!(summary(&killed), summary(&whole));
    assert_eq!(records(&killed), records(&whole));

    // One thread or two: the same episodes, decisions and scores.
    let one = tmp.path().join("one");
    let out = bin()
        .args(run_args(s(&data), &models, s(&one), &[]))
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .unwrap();
    assert_ok(&out);
    assert_eq!(records(&one), records(&whole));
    assert_eq!(summary(&one), summary(&whole));

    // Shards merged equal the whole.
    let a = tmp.path().join("a");
    let b = tmp.path().join("b");
    assert_ok(&run(&run_args(
        s(&data),
        &models,
        s(&a),
        &["--shard", "1/2"],
    )));
    assert_ok(&run(&run_args(
        s(&data),
        &models,
        s(&b),
        &["--shard", "2/2"],
    )));
    let merged = tmp.path().join("merged");
    let out = run(&[
        "--data-dir",
        s(&data),
        "merge",
        s(&a),
        s(&b),
        "--out",
        s(&merged),
        "--json",
    ]);
    assert_ok(&out);
    assert_eq!(records(&merged), records(&whole));
    assert_eq!(summary(&merged), summary(&whole));
    // Each shard holds whole R2R paths (all their instructions): the first ten episodes are
    // paths of 3, 3, 3 and 1 instructions, and shard 1/2 takes the first and the third.
    let paths_of = |dir: &Path| -> std::collections::BTreeSet<String> {
        records(dir)
            .iter()
            .map(|r| {
                let id = r["instr_id"].as_str().unwrap();
                id.rsplit_once('_').unwrap().0.to_string()
            })
            .collect()
    };
    assert_eq!(records(&a).len(), 6);
    assert_eq!(paths_of(&a).len(), 2);
    assert!(paths_of(&a).is_disjoint(&paths_of(&b)));

    // A run directory with no finished episode merges into nothing: an error, not a table of
    // zeros.
    let empty = tmp.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    std::fs::copy(a.join("config.json"), empty.join("config.json")).unwrap();
    std::fs::write(empty.join("episodes.jsonl"), "").unwrap();
    let line = assert_one_line_error(&run(&[
        "--data-dir",
        s(&data),
        "merge",
        s(&empty),
        "--out",
        s(&tmp.path().join("merged_empty")),
    ]));
    assert!(line.contains("no finished episodes"), "{line}");

    // Another configuration in the same directory is refused, not mixed.
    let mut other = run_args(s(&data), &models, s(&whole), &[]);
    other[4] = "blank";
    let line = assert_one_line_error(&run(&other));
    assert!(
        line.contains("other settings") && line.contains("obs"),
        "{line}"
    );
}

#[test]
fn the_test_split_writes_a_leaderboard_file() {
    let data = real_data();
    let models = models();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("test");
    let out = run(&[
        "--data-dir",
        s(&data),
        "run",
        "--obs",
        "blank",
        "--plan-steps",
        "1",
        "--split",
        "test",
        "--limit",
        "3",
        "--models",
        &models,
        "--out",
        s(&dir),
    ]);
    assert_ok(&out);
    let sub: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("submit_test.json")).unwrap())
            .unwrap();
    let entries = sub.as_array().unwrap();
    assert_eq!(entries.len(), 3);
    for e in entries {
        assert!(e["instr_id"].is_string());
        assert!(e["trajectory"]
            .as_array()
            .unwrap()
            .iter()
            .all(|s| s.as_array().unwrap().len() == 3));
    }
}

#[test]
fn nonsense_flags_are_one_line_errors() {
    let data = real_data();
    let models = models();
    for args in [
        vec![
            "--data-dir",
            s(&data),
            "run",
            "--obs",
            "dreams",
            "--plan-steps",
            "1",
        ],
        vec![
            "--data-dir",
            s(&data),
            "run",
            "--obs",
            "gt",
            "--plan-steps",
            "0",
        ],
        vec![
            "--data-dir",
            s(&data),
            "run",
            "--obs",
            "gt",
            "--shard",
            "3/2",
        ],
        vec![
            "--data-dir",
            s(&data),
            "run",
            "--obs",
            "gt",
            "--follower-weight",
            "-1",
            "--models",
            &models,
        ],
        vec![
            "--data-dir",
            s(&data),
            "run",
            "--obs",
            "gt",
            "--follower-weight",
            "NaN",
            "--models",
            &models,
        ],
        vec![
            "--data-dir",
            s(&data),
            "run",
            "--obs",
            "gt",
            "--split",
            "val_nope",
            "--models",
            &models,
        ],
        vec![
            "--data-dir",
            s(&data),
            "run",
            "--obs",
            "gt",
            "--models",
            "/nonexistent/models",
        ],
        vec!["merge", "/nonexistent/run", "--out", "/tmp/x"],
        vec!["--data-dir", s(&data), "run", "--obs", "gt", "--limit", "0"],
        // One episode taken, and the second of two shards of it is empty.
        vec![
            "--data-dir",
            s(&data),
            "run",
            "--obs",
            "blank",
            "--limit",
            "1",
            "--shard",
            "2/2",
            "--models",
            &models,
            "--out",
            "/nonexistent/never-written",
        ],
    ] {
        let out = run(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(
            !String::from_utf8_lossy(&out.stderr).contains("panicked"),
            "{args:?}"
        );
    }
}

/// `reproduce vln` on a few episodes: all five sources at 1–3 plan steps, the re-projection
/// ablation's difference computed from its own cells, and every cell's wall time.
#[test]
fn reproduce_vln_has_fifteen_cells_and_pathdreamer_minus_guidance() {
    let data = real_data();
    let models = models();
    let tmp = tempfile::tempdir().unwrap();
    let out_dir = tmp.path().join("tables");
    // The journals go to runs/ under the working directory: a scratch one.
    let out = bin()
        .current_dir(tmp.path())
        .args([
            "--data-dir",
            s(&data),
            "reproduce",
            "vln",
            "--limit",
            "3",
            "--models",
            &models,
            "--out",
            s(&out_dir),
        ])
        .output()
        .unwrap();
    assert_ok(&out);
    let t: Value = serde_json::from_str(
        &std::fs::read_to_string(out_dir.join("vln_val_unseen.json")).unwrap(),
    )
    .unwrap();
    let cells = t["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 15);
    let sr = |obs: &str, h: u64| -> f64 {
        let c = cells
            .iter()
            .find(|c| c["obs"] == obs && c["plan_steps"] == h)
            .unwrap_or_else(|| panic!("no {obs} h{h} cell"));
        assert_eq!(c["episodes"], 3);
        assert!(c["wall_seconds"].as_f64().unwrap() > 0.0);
        c["success_rate"].as_f64().unwrap()
    };
    let learned = t["pathdreamer_minus_guidance"].as_array().unwrap();
    assert_eq!(learned.len(), 3);
    for (d, h) in learned.iter().zip(1u64..) {
        assert_eq!(d["plan_steps"], h);
        assert_eq!(d["minus"], "guidance");
        let value = d["value"].as_f64().unwrap();
        assert!((value - (sr("pathdreamer", h) - sr("guidance", h))).abs() < 1e-12);
        let ci = d["ci"].as_array().unwrap();
        assert!(ci[0].as_f64().unwrap() <= ci[1].as_f64().unwrap());
    }
    let md = std::fs::read_to_string(out_dir.join("vln_val_unseen.md")).unwrap();
    assert!(md.contains("Re-projection only"), "{md}");
    assert!(md.contains("Pathdreamer minus re-projection only"), "{md}");
}
