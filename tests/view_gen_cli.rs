//! End-to-end tests of the world model's language layer: `train view-gen`, `worldmodel eval
//! --layer language` (rows schema, baselines, errors), `worldmodel diversity --layer
//! language` and `dream` with captions, on the synthetic world and on the real data.

mod common;

use std::path::{Path, PathBuf};

use common::{assert_ok, assert_one_line_error, real_data, run, stdout};
use serde_json::Value;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models")
        .join(name)
}

fn rows(out: &std::process::Output) -> Vec<Value> {
    let v: Value = serde_json::from_str(&stdout(out)).expect("JSON");
    v["rows"].as_array().expect("rows").clone()
}

fn check_rows(rows: &[Value]) {
    for r in rows {
        for key in [
            "model",
            "context",
            "metric",
            "step1",
            "steps1to6",
            "per_step",
            "sequences",
        ] {
            assert!(r.get(key).is_some(), "{key} missing in {r}");
        }
        let metric = r["metric"].as_str().unwrap();
        assert!(["caption_f1", "view_r_at_1"].contains(&metric), "{metric}");
        for step in r["per_step"].as_array().unwrap() {
            for key in ["step", "value", "sequences"] {
                assert!(step.get(key).is_some(), "{key} missing in {step}");
            }
            if let Some(v) = step["value"].as_f64() {
                assert!((0.0..=1.0).contains(&v), "{step}");
            }
        }
    }
}

/// The synthetic world, a tiny Structure Generator and a tiny View Generator on it.
fn synthetic_with_models(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let data = dir.join("data");
    r2r::synthetic::write(&data, 11).unwrap();
    let sg = dir.join("sg.safetensors");
    assert_ok(&run(&[
        "--data-dir",
        s(&data),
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
        s(&sg),
        "--no-eval",
    ]));
    let vg = dir.join("vg.safetensors");
    let train = |out: &Path| {
        run(&[
            "--data-dir",
            s(&data),
            "train",
            "view-gen",
            "--tf-walks",
            "6",
            "--rec-walks",
            "4",
            "--tf-epochs",
            "2",
            "--rec-epochs",
            "1",
            "--batch",
            "32",
            "--hidden",
            "8",
            "--checkpoint",
            s(&sg),
            "--out",
            s(out),
            "--no-eval",
        ])
    };
    assert_ok(&train(&vg));
    // The same command gives the same bytes.
    let again = dir.join("vg2.safetensors");
    assert_ok(&train(&again));
    assert_eq!(std::fs::read(&vg).unwrap(), std::fs::read(&again).unwrap());
    let record: Value =
        serde_json::from_str(&std::fs::read_to_string(vg.with_extension("json")).unwrap()).unwrap();
    assert_eq!(record["model"], "view_gen");
    assert!(
        record["checkpoint_sha256"]
            .as_str()
            .is_some_and(|h| h.len() == 64),
        "{record}"
    );
    (data, sg, vg)
}

#[test]
fn the_language_layer_on_the_synthetic_world() {
    let dir = tempfile::tempdir().unwrap();
    let (data, sg, vg) = synthetic_with_models(dir.path());
    // `worldmodel eval` of one layer and model, with the View Generator at `views`.
    let eval_with = |layer: &str, model: &str, views: &Path, extra: &[&str]| {
        let mut args = vec![
            "--data-dir",
            s(&data),
            "worldmodel",
            "eval",
            "--layer",
            layer,
            "--model",
            model,
            "--checkpoint",
            s(&sg),
            "--view-checkpoint",
            s(views),
            "--json",
        ];
        args.extend_from_slice(extra);
        run(&args)
    };
    let eval = |model: &str, extra: &[&str]| eval_with("language", model, &vg, extra);
    for model in [
        "repeated",
        "guidance",
        "nn",
        "pathdreamer",
        "pathdreamer-tf",
    ] {
        let out = eval(model, &["--split", "val_unseen", "--context", "1,2"]);
        assert_ok(&out);
        let rows = rows(&out);
        assert_eq!(rows.len(), 4, "two metrics at two contexts");
        check_rows(&rows);
    }
    // Standing still, the repeated view is the real one: F1 and retrieval are perfect.
    let graph =
        r2r::connectivity::load_graph(&r2r::DataDir::open(&data).unwrap(), "synthA").unwrap();
    let a = graph.id(0).to_string();
    let paths = dir.path().join("paths.json");
    std::fs::write(
        &paths,
        serde_json::json!([{"scan": "synthA", "path": [a, a]}]).to_string(),
    )
    .unwrap();
    let out = eval("repeated", &["--paths", s(&paths), "--context", "1"]);
    assert_ok(&out);
    for r in rows(&out) {
        assert_eq!(r["step1"].as_f64(), Some(1.0), "{r}");
    }
    // The structure stage alone predicts no language; a missing View Generator is named.
    let out = eval("sg", &["--split", "val_unseen"]);
    let e = assert_one_line_error(&out);
    assert!(e.contains("predicts no language"), "{e}");
    let missing = dir.path().join("none.safetensors");
    let val_unseen = ["--split", "val_unseen"];
    let out = eval_with("language", "pathdreamer", &missing, &val_unseen);
    let e = assert_one_line_error(&out);
    assert!(
        e.contains("none.safetensors") && e.contains("train view-gen"),
        "{e}"
    );
    // The structure layer reads no View Generator: Pathdreamer's structure rows are the
    // Structure Generator's, with or without one.
    let structure = |model: &str| {
        let out = eval_with("structure", model, &missing, &val_unseen);
        assert_ok(&out);
        rows(&out)
    };
    assert_eq!(structure("pathdreamer"), structure("sg"));
    // A truncated View Generator is named too.
    let bytes = std::fs::read(&vg).unwrap();
    let cut = dir.path().join("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    let out = eval_with("language", "pathdreamer", &cut, &val_unseen);
    let e = assert_one_line_error(&out);
    assert!(e.contains("cut.safetensors"), "{e}");

    // Best-of-k of the View Generator's samples, and dream strips with captions.
    let out = run(&[
        "--data-dir",
        s(&data),
        "worldmodel",
        "diversity",
        "--layer",
        "language",
        "--split",
        "val_unseen",
        "--samples",
        "1,4",
        "--checkpoint",
        s(&sg),
        "--view-checkpoint",
        s(&vg),
        "--json",
    ]);
    assert_ok(&out);
    let d: Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(d["metric"], "caption_f1");
    let b1 = d["best_of"][0][1].as_f64().unwrap();
    let b4 = d["best_of"][1][1].as_f64().unwrap();
    assert!(b4 >= b1, "best of 4 {b4} below best of 1 {b1}");
    let b = graph.id(graph.neighbors(0)[0]).to_string();
    let strips = dir.path().join("dream");
    let out = run(&[
        "--data-dir",
        s(&data),
        "dream",
        "--scan",
        "synthA",
        "--path",
        &format!("{a},{b}"),
        "--samples",
        "2",
        "--out",
        s(&strips),
        "--checkpoint",
        s(&sg),
        "--view-checkpoint",
        s(&vg),
        "--width",
        "128",
    ]);
    assert_ok(&out);
    assert!(strips.join("step1.png").is_file());
}

/// The shipped View Generator on the real data: along val_unseen paths and along walks over
/// the test scans (which no model trained on), it predicts the words of the real captions one
/// step ahead better than every language baseline (the first 150 paths of each, to keep the
/// test quick; the committed tables hold all of them).
#[test]
fn shipped_view_generator_beats_the_language_baselines_on_unseen_houses() {
    let (sg, vg) = (
        shipped("structure_gen.safetensors"),
        shipped("view_gen.safetensors"),
    );
    if !vg.is_file() {
        return;
    }
    let data = real_data();
    let dir = tempfile::tempdir().unwrap();
    let subset = |file: &Path, name: &str| {
        let all: Vec<Value> =
            serde_json::from_str(&std::fs::read_to_string(file).unwrap()).unwrap();
        let out = dir.path().join(name);
        std::fs::write(
            &out,
            serde_json::to_string(&all[..150.min(all.len())]).unwrap(),
        )
        .unwrap();
        out
    };
    let unseen = subset(&data.join("R2R/R2R_val_unseen.json"), "unseen.json");
    let walks = subset(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../results/worldmodel_test_walks_paths.json"),
        "walks.json",
    );
    let f1 = |model: &str, paths: &Path| {
        let out = run(&[
            "--data-dir",
            s(&data),
            "worldmodel",
            "eval",
            "--layer",
            "language",
            "--model",
            model,
            "--context",
            "1",
            "--paths",
            s(paths),
            "--checkpoint",
            s(&sg),
            "--view-checkpoint",
            s(&vg),
            "--json",
        ]);
        assert_ok(&out);
        let rows = rows(&out);
        check_rows(&rows);
        rows.iter().find(|r| r["metric"] == "caption_f1").unwrap()["step1"]
            .as_f64()
            .unwrap()
    };
    for paths in [&unseen, &walks] {
        let pd = f1("pathdreamer", paths);
        for model in ["repeated", "guidance", "nn"] {
            let base = f1(model, paths);
            assert!(
                pd > base,
                "caption F1 on {}: View Generator {pd} vs {model} {base}",
                paths.display()
            );
        }
    }
}
