//! End-to-end tests of the world-model commands: `worldmodel eval` (JSON schema, `--paths`,
//! bad checkpoints), `train structure-gen`, `dream`, `worldmodel bench|diversity|walks|bounds`
//! and `reproduce worldmodel`, on the synthetic world and on the real data.

mod common;

use std::path::{Path, PathBuf};

use common::{assert_ok, assert_one_line_error, real_data, run, stdout};
use serde_json::Value;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The shipped checkpoint.
fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/structure_gen.safetensors")
}

/// The arguments of a tiny `train structure-gen` run on `data` writing `out`, then `extra`.
fn tiny_training<'a>(data: &'a Path, out: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "--data-dir",
        s(data),
        "train",
        "structure-gen",
        "--tf-steps",
        "3",
        "--rec-steps",
        "2",
        "--batch",
        "2",
        "--widths",
        "4,4,4",
        "--out",
        s(out),
    ];
    args.extend_from_slice(extra);
    args
}

/// Writes the synthetic world and trains a tiny Structure Generator on it.
fn synthetic_with_model(dir: &Path) -> (PathBuf, PathBuf) {
    let data = dir.join("data");
    r2r::synthetic::write(&data, 11).unwrap();
    let ckpt = dir.join("sg.safetensors");
    let out = run(&tiny_training(&data, &ckpt, &[]));
    assert_ok(&out);
    (data, ckpt)
}

fn rows(out: &std::process::Output) -> Vec<Value> {
    let v: Value = serde_json::from_str(&stdout(out)).expect("JSON");
    v["rows"].as_array().expect("rows").clone()
}

fn check_row(r: &Value) {
    for key in [
        "model",
        "context",
        "step1",
        "steps1to6",
        "step1_void",
        "steps1to6_void",
        "per_step",
        "sequences",
    ] {
        assert!(r.get(key).is_some(), "{key} missing in {r}");
    }
    for step in r["per_step"].as_array().unwrap() {
        for key in ["step", "miou", "miou_void", "sequences"] {
            assert!(step.get(key).is_some(), "{key} missing in {step}");
        }
    }
}

#[test]
fn synthetic_world_trains_evaluates_dreams_and_reproduces() {
    let dir = tempfile::tempdir().unwrap();
    let (data, ckpt) = synthetic_with_model(dir.path());
    // The JSON record beside the checkpoint.
    let record: Value =
        serde_json::from_str(&std::fs::read_to_string(ckpt.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(record["seed"], 2021);
    assert!(
        record["headline"]["recurrent"]["step1"].is_number()
            || record["headline"]["recurrent"]["step1"].is_null()
    );

    // Training is deterministic for a seed, whatever the thread count.
    let again = dir.path().join("again.safetensors");
    let out = common::bin()
        .env("RAYON_NUM_THREADS", "1")
        .args(tiny_training(&data, &again, &["--no-eval"]))
        .output()
        .unwrap();
    assert_ok(&out);
    assert_eq!(
        std::fs::read(&ckpt).unwrap(),
        std::fs::read(&again).unwrap()
    );
    assert_eq!(
        record["structure"],
        "annotations and detections (observations v2)"
    );

    // --annotations-only trains on the panoramas without the detections (what the shipped
    // checkpoint was trained on) and says so in its record. (The synthetic world's
    // detections are boxes of its annotated cubes, and this tiny run gives the same weights
    // either way; on the real data the flag is what reproduces the shipped checkpoint.)
    let before_v2 = dir.path().join("annotations_only.safetensors");
    let out = run(&tiny_training(
        &data,
        &before_v2,
        &["--no-eval", "--annotations-only"],
    ));
    assert_ok(&out);
    let record: Value =
        serde_json::from_str(&std::fs::read_to_string(before_v2.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(
        record["structure"],
        "annotations only (before observations v2)"
    );

    // eval --json for every model, two contexts.
    for model in ["guidance", "nn", "boxes", "sg", "sg-tf"] {
        let out = run(&[
            "--data-dir",
            s(&data),
            "worldmodel",
            "eval",
            "--split",
            "val_unseen",
            "--model",
            model,
            "--context",
            "1,2",
            "--checkpoint",
            s(&ckpt),
            "--json",
        ]);
        assert_ok(&out);
        let rows = rows(&out);
        assert_eq!(rows.len(), 2);
        for r in &rows {
            check_row(r);
        }
        assert_eq!(rows[1]["context"], 2);
    }
    // A panorama re-projected to its own viewpoint is its own guidance: along a path that
    // stays where it is, the guidance alone is perfect.
    let graph =
        r2r::connectivity::load_graph(&r2r::DataDir::open(&data).unwrap(), "synthA").unwrap();
    let (a, b) = (
        graph.id(0).to_string(),
        graph.id(graph.neighbors(0)[0]).to_string(),
    );
    let paths = dir.path().join("paths.json");
    std::fs::write(
        &paths,
        serde_json::json!([{"scan": "synthA", "path": [a, a]}]).to_string(),
    )
    .unwrap();
    let out = run(&[
        "--data-dir",
        s(&data),
        "worldmodel",
        "eval",
        "--paths",
        s(&paths),
        "--model",
        "guidance",
        "--context",
        "1",
        "--json",
    ]);
    assert_ok(&out);
    let r = &rows(&out)[0];
    assert_eq!(r["sequences"], 1);
    assert_eq!(r["step1"].as_f64(), Some(100.0), "{r}");
    assert_eq!(r["step1_void"].as_f64(), Some(100.0), "{r}");

    // dream writes one strip per predicted step.
    let strips = dir.path().join("dream");
    let out = run(&[
        "--data-dir",
        s(&data),
        "dream",
        "--scan",
        "synthA",
        "--path",
        &format!("{a},{b},{a}"),
        "--context",
        "1",
        "--samples",
        "2",
        "--out",
        s(&strips),
        "--checkpoint",
        s(&ckpt),
        "--width",
        "128",
    ]);
    assert_ok(&out);
    for k in [1, 2] {
        let img = image::open(strips.join(format!("step{k}.png"))).unwrap();
        assert!(img.width() >= 128 && img.height() > 5 * 64);
    }

    // diversity, bench and walks run.
    let out = run(&[
        "--data-dir",
        s(&data),
        "worldmodel",
        "diversity",
        "--checkpoint",
        s(&ckpt),
        "--samples",
        "1,2",
        "--json",
    ]);
    assert_ok(&out);
    let d: Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(d["best_of"].as_array().unwrap().len(), 2);
    let out = run(&[
        "--data-dir",
        s(&data),
        "worldmodel",
        "bench",
        "--checkpoint",
        s(&ckpt),
        "--seconds",
        "0.05",
        "--json",
    ]);
    assert_ok(&out);
    let b: Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert!(b["matmul_peak_gflops"].as_f64().unwrap() > 0.0);
    // Two batch sizes each of the Structure Generator and the three baselines (the
    // synthetic world has no View Generator).
    let names: Vec<&str> = b["throughput"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["model"].as_str().unwrap())
        .collect();
    assert_eq!(names.len(), 8, "{names:?}");
    assert_eq!(names.iter().filter(|n| **n == "Boxes filled").count(), 2);
    let inv = b["batch_invariance"].as_array().unwrap();
    assert_eq!(inv.len(), 4, "{inv:?}");
    for row in inv {
        assert!(row["identical"].as_u64().unwrap() <= row["batch"].as_u64().unwrap());
    }
    let walks = dir.path().join("walks.json");
    let out = run(&[
        "--data-dir",
        s(&data),
        "worldmodel",
        "walks",
        "--split",
        "test",
        "--count",
        "5",
        "--out",
        s(&walks),
    ]);
    assert_ok(&out);
    let out = run(&[
        "--data-dir",
        s(&data),
        "worldmodel",
        "eval",
        "--paths",
        s(&walks),
        "--model",
        "nn",
        "--context",
        "1",
        "--json",
    ]);
    assert_ok(&out);
    assert_eq!(rows(&out)[0]["sequences"], 5);

    // reproduce writes every table.
    let results = dir.path().join("results");
    let out = run(&[
        "--data-dir",
        s(&data),
        "reproduce",
        "worldmodel",
        "--checkpoint",
        s(&ckpt),
        "--out-dir",
        s(&results),
        "--test-walks",
        "4",
    ]);
    assert_ok(&out);
    for split in ["val_seen", "val_unseen", "test_walks"] {
        for ext in ["md", "csv", "json", "png"] {
            assert!(
                results.join(format!("worldmodel_{split}.{ext}")).is_file(),
                "{split}.{ext}"
            );
        }
    }
    let v: Value = serde_json::from_str(
        &std::fs::read_to_string(results.join("worldmodel_val_unseen.json")).unwrap(),
    )
    .unwrap();
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 15);
    let names: Vec<&str> = rows.iter().map(|r| r["model"].as_str().unwrap()).collect();
    for name in [
        "Guidance only",
        "Nearest Neighbor",
        "Boxes filled",
        "Structure Generator (teacher forcing)",
        "Structure Generator (recurrent)",
    ] {
        assert_eq!(names.iter().filter(|n| **n == name).count(), 3, "{name}");
    }
    rows.iter().for_each(check_row);
    let md = std::fs::read_to_string(results.join("worldmodel_val_unseen.md")).unwrap();
    assert!(
        md.contains("| Nearest Neighbor | 1 |") && md.contains("59.1"),
        "{md}"
    );
    assert!(results.join("worldmodel_diversity.json").is_file());
    for split in ["val_seen", "val_unseen"] {
        for ext in ["md", "json"] {
            assert!(
                results
                    .join(format!("worldmodel_bounds_{split}.{ext}"))
                    .is_file(),
                "bounds {split}.{ext}"
            );
        }
    }
}

#[test]
fn bad_checkpoints_and_paths_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    r2r::synthetic::write(&data, 3).unwrap();
    let eval = |extra: &[&str]| {
        let mut args = vec!["--data-dir", s(&data), "worldmodel", "eval"];
        args.extend_from_slice(extra);
        run(&args)
    };
    // A truncated checkpoint.
    let bad = dir.path().join("broken.safetensors");
    std::fs::write(&bad, b"\x10\x00\x00\x00\x00\x00\x00\x00{\"a\":").unwrap();
    let out = eval(&[
        "--split",
        "val_unseen",
        "--model",
        "sg",
        "--checkpoint",
        s(&bad),
    ]);
    let line = assert_one_line_error(&out);
    assert!(line.contains("broken.safetensors"), "{line}");
    // A missing one.
    let out = run(&[
        "--data-dir",
        s(&data),
        "dream",
        "--scan",
        "synthA",
        "--path",
        "a,b",
        "--out",
        s(dir.path()),
        "--checkpoint",
        s(&dir.path().join("none.safetensors")),
    ]);
    let line = assert_one_line_error(&out);
    assert!(line.contains("none.safetensors"), "{line}");
    // A checkpoint of something else (the ground-truth cache format is safetensors too).
    let other = dir.path().join("other.safetensors");
    std::fs::write(&other, b"\x02\x00\x00\x00\x00\x00\x00\x00{}").unwrap();
    let out = run(&[
        "--data-dir",
        s(&data),
        "worldmodel",
        "bench",
        "--checkpoint",
        s(&other),
    ]);
    let line = assert_one_line_error(&out);
    assert!(line.contains("other.safetensors"), "{line}");
    // Paths naming an unknown viewpoint, or not R2R format.
    let paths = dir.path().join("paths.json");
    std::fs::write(&paths, r#"[{"scan": "synthA", "path": ["nope"]}]"#).unwrap();
    let out = eval(&["--paths", s(&paths), "--model", "guidance"]);
    let line = assert_one_line_error(&out);
    assert!(
        line.contains("paths.json") && line.contains("nope"),
        "{line}"
    );
    std::fs::write(&paths, r#"{"scan": 1}"#).unwrap();
    let out = eval(&["--paths", s(&paths), "--model", "guidance"]);
    assert!(assert_one_line_error(&out).contains("paths.json"));
    // An empty list: no table of nothing.
    std::fs::write(&paths, "[]").unwrap();
    let out = eval(&["--paths", s(&paths), "--model", "guidance"]);
    assert!(assert_one_line_error(&out).contains("no paths"));
    // Nothing to train.
    let out = run(&[
        "--data-dir",
        s(&data),
        "train",
        "structure-gen",
        "--tf-steps",
        "0",
        "--rec-steps",
        "0",
        "--out",
        s(&dir.path().join("never.safetensors")),
    ]);
    assert!(assert_one_line_error(&out).contains("nothing to train"));
    let out = eval(&["--split", "test", "--model", "guidance"]);
    assert!(assert_one_line_error(&out).contains("--paths"));
    let out = eval(&[
        "--split",
        "val_seen",
        "--model",
        "guidance",
        "--context",
        "0",
    ]);
    assert_one_line_error(&out);
}

/// The real data: `--paths` with an R2R-format file holding only scan and path, the JSON
/// schema, and (with the shipped checkpoint) the Structure Generator ahead of the baselines
/// on those paths.
#[test]
fn real_data_paths_file_and_shipped_checkpoint() {
    let data = real_data();
    let dir = tempfile::tempdir().unwrap();
    let split: Value = serde_json::from_str(
        &std::fs::read_to_string(data.join("R2R/R2R_val_unseen.json")).unwrap(),
    )
    .unwrap();
    let subset: Vec<Value> = split
        .as_array()
        .unwrap()
        .iter()
        .step_by(8)
        .map(|p| serde_json::json!({"scan": p["scan"], "path": p["path"]}))
        .collect();
    let paths = dir.path().join("paths.json");
    std::fs::write(&paths, serde_json::to_string(&subset).unwrap()).unwrap();
    let eval = |model: &str| {
        let out = run(&[
            "--data-dir",
            s(&data),
            "worldmodel",
            "eval",
            "--paths",
            s(&paths),
            "--model",
            model,
            "--context",
            "1",
            "--checkpoint",
            s(&shipped()),
            "--json",
        ]);
        assert_ok(&out);
        let r = rows(&out).remove(0);
        check_row(&r);
        assert_eq!(r["sequences"].as_u64(), Some(subset.len() as u64));
        r
    };
    let guidance = eval("guidance");
    let nn = eval("nn");
    assert!(guidance["step1"].as_f64().unwrap() > 10.0, "{guidance}");
    // Our panoramas are painted from boxes, so filling each guided object's box recovers
    // part of what the shear of re-projection loses.
    let boxes = eval("boxes");
    for key in ["step1", "steps1to6"] {
        assert!(
            boxes[key].as_f64().unwrap() > guidance[key].as_f64().unwrap(),
            "{key}: {boxes} vs {guidance}"
        );
    }
    if shipped().is_file() {
        // One step ahead the shipped model fills guidance holes better than either baseline.
        // Over 1–6 steps it is level with guidance alone (results/worldmodel_val_unseen.md),
        // so the test holds it to the nearest-neighbour fill there.
        let sg = eval("sg");
        let best = guidance["step1"]
            .as_f64()
            .unwrap()
            .max(nn["step1"].as_f64().unwrap());
        assert!(
            sg["step1"].as_f64().unwrap() > best,
            "step1: {sg} vs {best}"
        );
        let nn6 = nn["steps1to6"].as_f64().unwrap();
        assert!(
            sg["steps1to6"].as_f64().unwrap() > nn6,
            "steps1to6: {sg} vs {nn6}"
        );
    }
}

/// The real data: the bounds' guidance row is the guidance-only model one step ahead (the
/// same cloud), every oracle is at least as good as the guidance, and the shares are
/// fractions; a context no path exceeds is a one-line error.
#[test]
fn real_data_bounds_agree_with_the_guidance_baseline() {
    let data = real_data();
    let bounds = |context: &str, json: bool| {
        let mut args = vec![
            "--data-dir",
            s(&data),
            "worldmodel",
            "bounds",
            "--split",
            "val_unseen",
            "--context",
            context,
        ];
        if json {
            args.push("--json");
        }
        run(&args)
    };
    let out = bounds("1,2", true);
    assert_ok(&out);
    let v: Value = serde_json::from_str(&stdout(&out)).expect("JSON");
    let rows = v["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 8);
    rows.iter().for_each(check_row);
    let out = run(&[
        "--data-dir",
        s(&data),
        "worldmodel",
        "eval",
        "--split",
        "val_unseen",
        "--model",
        "guidance",
        "--context",
        "1,2",
        "--json",
    ]);
    assert_ok(&out);
    let eval = self::rows(&out);
    for (k, e) in eval.iter().enumerate() {
        let b = &rows[4 * k];
        assert_eq!(b["model"], "Guidance of the context");
        assert_eq!(b["context"], e["context"]);
        assert_eq!(b["step1"], e["step1"], "{b} vs {e}");
        for oracle in &rows[4 * k + 1..4 * k + 4] {
            assert!(
                oracle["step1"].as_f64().unwrap() > b["step1"].as_f64().unwrap(),
                "{oracle}"
            );
        }
    }
    for share in v["seen_share"].as_array().unwrap() {
        for x in share["per_step"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(Value::as_f64)
        {
            assert!((0.0..=1.0).contains(&x), "{x}");
        }
    }
    let out = bounds("40", false);
    let e = assert_one_line_error(&out);
    assert!(e.contains("context of 40"), "{e}");
}

/// The real data: the captions' copy bounds start from the repeated baseline (its rows are
/// `worldmodel eval --layer language --model repeated`'s, number for number), and each
/// oracle with more candidates reaches at least as far as the one with fewer.
#[test]
fn real_data_caption_bounds_start_from_the_repeated_baseline() {
    let data = real_data();
    let run_json = |args: &[&str]| {
        let mut all = vec!["--data-dir", s(&data)];
        all.extend_from_slice(args);
        all.extend_from_slice(&["--split", "val_unseen", "--context", "1,2", "--json"]);
        let out = run(&all);
        assert_ok(&out);
        rows(&out)
    };
    let bounds = run_json(&["worldmodel", "bounds", "--layer", "language"]);
    assert_eq!(bounds.len(), 12, "three bounds, two metrics, two contexts");
    let repeated = run_json(&[
        "worldmodel",
        "eval",
        "--layer",
        "language",
        "--model",
        "repeated",
    ]);
    assert_eq!(repeated.len(), 4);
    let value = |r: &Value, key: &str| r[key].as_f64().unwrap_or(f64::NAN);
    for (k, context) in [1, 2].iter().enumerate() {
        let ours = &bounds[6 * k..6 * k + 6];
        let theirs = &repeated[2 * k..2 * k + 2];
        for (b, e) in ours[..2].iter().zip(theirs) {
            assert_eq!(b["model"], "Repeated (same direction)");
            assert_eq!(b["context"], *context);
            assert_eq!(b["metric"], e["metric"]);
            assert_eq!(b["step1"], e["step1"], "{b} vs {e}");
            assert_eq!(b["steps1to6"], e["steps1to6"], "{b} vs {e}");
        }
        for metric in 0..2 {
            let at = |bound: usize| value(&ours[2 * bound + metric], "step1");
            assert!(at(0) <= at(1) && at(1) <= at(2), "{ours:?}");
            assert!(at(2) > at(0), "copying from any view finds more: {ours:?}");
            assert!((0.0..=1.0).contains(&at(2)));
        }
    }
}
