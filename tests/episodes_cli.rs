//! Episode files as `--split`, end to end on the real data: a copy of a built-in split
//! scores exactly as the split does, R4R is built with the published counts, every command
//! that takes `--split` reads an R4R file, a run records the file's checksum (an edited file
//! is not resumed, a moved copy is), and every malformed file is a one-line error, exit 2.

mod common;

use std::path::{Path, PathBuf};

use common::{assert_ok, assert_one_line_error, bin, real_data, stdout};
use serde_json::Value;

fn path_str(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

/// Runs the binary on the real data from the repository's root, where the default
/// checkpoint paths (`models/…`) lead to the shipped models.
fn vb(args: &[&str]) -> std::process::Output {
    bin()
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
        .arg("--data-dir")
        .arg(real_data())
        .args(args)
        .output()
        .expect("the binary runs")
}

fn r2r_split(name: &str) -> Vec<Value> {
    let file = real_data().join("R2R").join(format!("R2R_{name}.json"));
    serde_json::from_str(&std::fs::read_to_string(file).unwrap()).unwrap()
}

fn write_json(path: &Path, v: &impl serde::Serialize) {
    std::fs::write(path, serde_json::to_string(v).unwrap()).unwrap();
}

/// Builds R4R from `split` into `dir` and returns the file and the printed summary.
fn r4r(dir: &Path, split: &str) -> (PathBuf, Value) {
    let out = dir.join(format!("R4R_{split}.json"));
    let o = vb(&[
        "data",
        "r4r",
        "--split",
        split,
        "--out",
        path_str(&out),
        "--json",
    ]);
    assert_ok(&o);
    (out, serde_json::from_str(&stdout(&o)).unwrap())
}

#[test]
fn a_copy_of_a_split_scores_exactly_as_the_split() {
    let tmp = tempfile::tempdir().unwrap();
    let copy = tmp.path().join("my_val_seen.json");
    std::fs::copy(real_data().join("R2R/R2R_val_seen.json"), &copy).unwrap();
    let preds = tmp.path().join("preds.json");
    let o = vb(&[
        "agent",
        "eval",
        "--split",
        "val_seen",
        "--agent",
        "random",
        "--seed",
        "7",
        "--submit",
        path_str(&preds),
        "--json",
    ]);
    assert_ok(&o);
    for format in ["json", "md"] {
        let by_name = vb(&[
            "eval",
            "--split",
            "val_seen",
            path_str(&preds),
            "--format",
            format,
        ]);
        let by_file = vb(&[
            "eval",
            "--split",
            path_str(&copy),
            path_str(&preds),
            "--format",
            format,
        ]);
        assert_ok(&by_name);
        assert_ok(&by_file);
        if format == "json" {
            assert_eq!(stdout(&by_name), stdout(&by_file));
        } else {
            // The table names its episodes: the split's name or the file's path.
            assert_eq!(
                stdout(&by_name).replace("| val_seen |", "| X |"),
                stdout(&by_file).replace(&format!("| {} |", path_str(&copy)), "| X |")
            );
        }
    }
    // The agent's own scores agree with eval's on the file.
    let agent = vb(&[
        "agent",
        "eval",
        "--split",
        path_str(&copy),
        "--agent",
        "random",
        "--seed",
        "7",
        "--json",
    ]);
    let eval = vb(&["eval", "--split", path_str(&copy), path_str(&preds)]);
    assert_eq!(stdout(&agent), stdout(&eval));
}

#[test]
fn r4r_has_the_published_counts() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, unseen) = r4r(tmp.path(), "val_unseen");
    assert_eq!(unseen["paths"], 5018);
    assert_eq!(unseen["instructions"], 45162);
    let (_, seen) = r4r(tmp.path(), "val_seen");
    assert_eq!(seen["paths"], 115);
    assert_eq!(seen["instructions"], 1035);
    let (_, train) = r4r(tmp.path(), "train");
    for (key, published) in [("paths", 25930.0), ("instructions", 233613.0)] {
        let ours = train[key].as_f64().unwrap();
        assert!((ours / published - 1.0).abs() < 1e-3, "train {key}: {ours}");
    }
    // The test split has no paths to join.
    let out = tmp.path().join("t.json");
    let e = assert_one_line_error(&vb(&[
        "data",
        "r4r",
        "--split",
        "test",
        "--out",
        path_str(&out),
    ]));
    assert!(e.contains("test") && e.contains("gold"), "{e}");
    assert!(!out.exists());
}

#[test]
fn every_split_taking_command_reads_an_r4r_file() {
    let tmp = tempfile::tempdir().unwrap();
    let (file, _) = r4r(tmp.path(), "val_unseen");
    let f = path_str(&file);
    // Gold predictions of the file score perfectly: its paths are what eval reads.
    let episodes: Vec<Value> =
        serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    let preds: Vec<Value> = episodes
        .iter()
        .take(200)
        .flat_map(|e| {
            let n = e["instructions"].as_array().unwrap().len();
            (0..n).map(move |k| {
                serde_json::json!({
                    "instr_id": format!("{}_{k}", e["path_id"]),
                    "trajectory": e["path"].as_array().unwrap().iter()
                        .map(|v| serde_json::json!([v, 0.0, 0.0])).collect::<Vec<_>>(),
                })
            })
        })
        .collect();
    let pf = tmp.path().join("gold.json");
    write_json(&pf, &preds);
    let o = vb(&["eval", "--split", f, path_str(&pf), "--allow-missing"]);
    assert_ok(&o);
    let s: Value = serde_json::from_str(&stdout(&o)).unwrap();
    // SPL is below 1: an R4R path is not the shortest path to its goal.
    assert_eq!(s["success_rate"], 1.0);
    assert_eq!(s["ndtw"], 1.0);
    assert_eq!(s["sdtw"], 1.0);
    // Paths that end where they start: SPL of staying put is SR (1), never NaN.
    let stay: Vec<Value> = episodes
        .iter()
        .filter(|e| e["path"].as_array().unwrap().first() == e["path"].as_array().unwrap().last())
        .take(5)
        .map(|e| {
            serde_json::json!({
                "instr_id": format!("{}_0", e["path_id"]),
                "trajectory": [[e["path"][0], 0.0, 0.0]],
            })
        })
        .collect();
    assert!(!stay.is_empty());
    let sf = tmp.path().join("stay.json");
    write_json(&sf, &stay);
    let o = vb(&["eval", "--split", f, path_str(&sf), "--allow-missing"]);
    assert_ok(&o);
    let s: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(s["spl"], 1.0, "{s}");

    let o = vb(&[
        "agent", "eval", "--split", f, "--agent", "follower", "--limit", "20", "--json",
    ]);
    assert_ok(&o);
    let s: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(s["episodes"], 20);

    let o = vb(&[
        "compat",
        "distractors",
        "--split",
        f,
        "--count",
        "3",
        "--out",
        path_str(&tmp.path().join("d.jsonl")),
    ]);
    assert_ok(&o);
}

#[test]
fn a_run_records_the_file_and_refuses_an_edited_one() {
    let tmp = tempfile::tempdir().unwrap();
    let (file, _) = r4r(tmp.path(), "val_seen");
    let run_dir = tmp.path().join("run");
    let run = |split: &Path| {
        vb(&[
            "run",
            "--split",
            path_str(split),
            "--obs",
            "blank",
            "--plan-steps",
            "1",
            "--limit",
            "2",
            "--out",
            path_str(&run_dir),
            "--json",
        ])
    };
    let first = run(&file);
    assert_ok(&first);
    let config: Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("config.json")).unwrap())
            .unwrap();
    assert_eq!(config["split"]["path"], path_str(&file));
    assert_eq!(config["split"]["sha256"].as_str().unwrap().len(), 64);
    // Its records merge like any run's, the file's record kept.
    let merged = tmp.path().join("merged");
    let m = vb(&[
        "merge",
        path_str(&run_dir),
        "--out",
        path_str(&merged),
        "--json",
    ]);
    assert_ok(&m);
    assert_eq!(stdout(&m), stdout(&first));
    let merged_config: Value =
        serde_json::from_str(&std::fs::read_to_string(merged.join("config.json")).unwrap())
            .unwrap();
    assert_eq!(merged_config["split"], config["split"]);
    // A moved copy holds the same episodes: the run resumes (nothing to do) with the same numbers.
    let moved = tmp.path().join("moved.json");
    std::fs::copy(&file, &moved).unwrap();
    let again = run(&moved);
    assert_ok(&again);
    assert_eq!(stdout(&first), stdout(&again));
    // An edited file is another set of episodes.
    let mut episodes: Vec<Value> =
        serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    episodes[0]["instructions"][0] = Value::from("Walk to the kitchen and stop.");
    write_json(&moved, &episodes);
    let e = assert_one_line_error(&run(&moved));
    assert!(e.contains("other settings") && e.contains("sha256"), "{e}");
}

/// Writes `episodes` to a file and checks that `eval`, `agent eval` and `run` all refuse it
/// with one line naming each of `needles`.
fn refused(name: &str, episodes: &Value, needles: &[&str]) {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join(name);
    std::fs::write(&file, serde_json::to_string(episodes).unwrap()).unwrap();
    let preds = tmp.path().join("p.json");
    std::fs::write(&preds, "[]").unwrap();
    let f = path_str(&file);
    for args in [
        vec!["eval", "--split", f, path_str(&preds)],
        vec!["agent", "eval", "--split", f, "--agent", "stop"],
        vec![
            "compat",
            "distractors",
            "--split",
            f,
            "--out",
            path_str(&tmp.path().join("d")),
        ],
        vec![
            "run",
            "--split",
            f,
            "--obs",
            "blank",
            "--out",
            path_str(&tmp.path().join("r")),
        ],
    ] {
        let e = assert_one_line_error(&vb(&args));
        for n in needles {
            assert!(e.contains(n), "{args:?}: {e:?} lacks {n:?}");
        }
    }
}

#[test]
fn malformed_episode_files_are_one_line_errors() {
    let good = r2r_split("val_seen");
    let edit = |f: &dyn Fn(&mut Vec<Value>)| {
        let mut v = good.clone();
        f(&mut v);
        Value::from(v)
    };
    let id = |i: usize| good[i]["path_id"].to_string();
    refused(
        "scan.json",
        &edit(&|v| v[3]["scan"] = "noSuchScan".into()),
        &["scan.json", "entry 3", &id(3), "noSuchScan"],
    );
    refused(
        "viewpoint.json",
        &edit(&|v| v[5]["path"][1] = "0123456789abcdef".into()),
        &["entry 5", &id(5), "0123456789abcdef"],
    );
    // The first viewpoint twice over: a move to itself is not a single move along an edge.
    refused(
        "jump.json",
        &edit(&|v| {
            let path = v[2]["path"].as_array().unwrap().clone();
            let mut skipped = path.clone();
            skipped.remove(1);
            v[2]["path"] = skipped.into();
        }),
        &["entry 2", &id(2), "adjacent"],
    );
    refused(
        "empty_instr.json",
        &edit(&|v| v[4]["instructions"][1] = "  ".into()),
        &["entry 4", &id(4), "instruction"],
    );
    refused(
        "no_instr.json",
        &edit(&|v| v[4]["instructions"] = Value::Array(vec![])),
        &["entry 4", "instruction"],
    );
    refused(
        "dup.json",
        &edit(&|v| v[7]["path_id"] = v[1]["path_id"].clone()),
        &["entry 7", "appears twice", "entry 1"],
    );
    refused(
        "empty.json",
        &Value::Array(vec![]),
        &["empty.json", "no episodes"],
    );
    refused(
        "object.json",
        &serde_json::json!({"scan": "x"}),
        &["object.json", "R2R-format"],
    );
    // Not JSON at all, and a file that does not exist.
    let tmp = tempfile::tempdir().unwrap();
    let cut = tmp.path().join("cut.json");
    let text = serde_json::to_string(&good).unwrap();
    std::fs::write(&cut, &text[..text.len() / 2]).unwrap();
    let e = assert_one_line_error(&vb(&[
        "agent",
        "eval",
        "--split",
        path_str(&cut),
        "--agent",
        "stop",
    ]));
    assert!(e.contains("cut.json"), "{e}");
    let e = assert_one_line_error(&vb(&[
        "agent",
        "eval",
        "--split",
        "val_unsen",
        "--agent",
        "stop",
    ]));
    assert!(e.contains("val_unsen") && e.contains("episode file"), "{e}");
}
