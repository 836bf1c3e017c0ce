//! End-to-end tests of `vln-bench train compat` and `vln-bench compat eval|distractors|bench`:
//! a short training on the synthetic world, the JSON keys, distractors that rerun exactly,
//! one-line errors, and the shipped checkpoint on the real data.

mod common;

use std::path::{Path, PathBuf};

use common::{assert_ok, assert_one_line_error, real_data, run, stdout};
use serde_json::Value;

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel)
}

fn tokenizer() -> String {
    repo("models/tokenizer.json").to_string_lossy().into_owned()
}

fn json(out: &std::process::Output) -> Value {
    assert_ok(out);
    serde_json::from_str(&stdout(out)).expect("one JSON object")
}

const EVAL_KEYS: [&str; 15] = [
    "split",
    "obs",
    "model",
    "distractors_from",
    "seed",
    "instructions",
    "distractors",
    "r_at_1",
    "r_at_5",
    "mean_rank",
    "auc",
    "progress_consistency",
    "gold_over_minus_one",
    "minus_one_over_minus_two",
    "gold_over_overshoot",
];

/// Trains a one-epoch model with `seed` on the synthetic world `w` into `model`.
fn train_member(w: &str, model: &Path, seed: u64) -> String {
    train_member_with(w, model, seed, &[])
}

/// [`train_member`] with `extra` options.
fn train_member_with(w: &str, model: &Path, seed: u64, extra: &[&str]) -> String {
    let (m, t) = (model.to_string_lossy().into_owned(), tokenizer());
    let seed = seed.to_string();
    let mut args = vec![
        "--data-dir",
        w,
        "train",
        "compat",
        "--out",
        &m,
        "--tokenizer",
        &t,
        "--epochs",
        "1",
        "--batch-size",
        "8",
        "--seed",
        &seed,
    ];
    args.extend_from_slice(extra);
    let out = run(&args);
    assert_ok(&out);
    assert!(stdout(&out).contains("best epoch 1"), "{}", stdout(&out));
    assert!(model.is_file() && model.with_extension("json").is_file());
    let log = std::fs::read_to_string(model.with_extension("log")).unwrap();
    assert!(log.contains("epoch  1: train loss"), "{log}");
    m
}

/// Writes the synthetic world of `seed` under `tmp`; returns its directory.
fn synthetic_world(tmp: &Path, seed: u64) -> String {
    let world = tmp.join("world");
    r2r::synthetic::write(&world, seed).unwrap();
    world.to_string_lossy().into_owned()
}

/// Trains a one-epoch model on the synthetic world; returns (world dir, checkpoint).
fn synthetic_model(tmp: &Path) -> (String, String) {
    let w = synthetic_world(tmp, 1);
    let m = train_member(&w, &tmp.join("m/compat.safetensors"), 1);
    (w, m)
}

#[test]
fn environment_dropout_is_recorded_and_changes_what_is_learned() {
    let tmp = tempfile::tempdir().unwrap();
    let (w, plain) = synthetic_model(tmp.path());
    let dropped = train_member_with(
        &w,
        &tmp.path().join("e/compat.safetensors"),
        1,
        &["--env-dropout", "0.5"],
    );
    let record = |m: &str| -> Value {
        let text = std::fs::read_to_string(Path::new(m).with_extension("json")).unwrap();
        serde_json::from_str(&text).unwrap()
    };
    let text = |v: &Value| v.to_string();
    assert!(
        text(&record(&dropped)).contains("\"env_dropout\":0.5"),
        "{}",
        record(&dropped)
    );
    assert!(
        !text(&record(&plain)).contains("env_dropout"),
        "the default leaves the record as it was: {}",
        record(&plain)
    );
    assert_ne!(
        std::fs::read(&plain).unwrap(),
        std::fs::read(&dropped).unwrap()
    );
    // A rate that would hide everything is refused.
    let line = train_refused(&w, &["--env-dropout", "1"], tmp.path());
    assert!(line.contains("[0, 1)"), "{line}");
}

/// The one-line error of `train compat` with `extra` options on the world `w`.
fn train_refused(w: &str, extra: &[&str], tmp: &Path) -> String {
    let out = tmp.join("refused/compat.safetensors");
    let out = out.to_string_lossy();
    let mut args = vec!["--data-dir", w, "train", "compat", "--out", &out];
    args.extend_from_slice(extra);
    assert_one_line_error(&run(&args))
}

#[test]
fn structure_and_matmul_cache_are_recorded() {
    let tmp = tempfile::tempdir().unwrap();
    let w = synthetic_world(tmp.path(), 1);
    let record = |extra: &[&str], name: &str| -> Value {
        let m = train_member_with(&w, &tmp.path().join(name), 1, extra);
        let text = std::fs::read_to_string(Path::new(&m).with_extension("json")).unwrap();
        serde_json::from_str(&text).unwrap()
    };
    let v2 = record(&["--structure-only"], "v2/compat.safetensors");
    let before = record(
        &["--structure-only", "--annotations-only"],
        "a/compat.safetensors",
    );
    assert_eq!(
        v2["training"]["structure"],
        "annotations and detections (observations v2)"
    );
    assert_eq!(
        before["training"]["structure"],
        "annotations only (before observations v2)"
    );
    // The v2 layout's other layers have no "before v2": the flag needs --structure-only.
    let line = train_refused(&w, &["--annotations-only"], tmp.path());
    assert!(line.contains("--structure-only"), "{line}");
    // Whether a rerun elsewhere should give the same bytes depends on the L1 data cache
    // the matrix products block for; the record says what it was.
    let l1 = v2["training"]["matmul_l1d"].as_str().unwrap_or_default();
    assert!(l1.ends_with("-way") && l1.contains(" KiB, "), "{v2}");
}

#[test]
fn train_eval_distractors_and_bench_on_the_synthetic_world() {
    let tmp = tempfile::tempdir().unwrap();
    let (w, m) = synthetic_model(tmp.path());
    let t = tokenizer();
    let eval = |model: &str, extra: &[&str]| {
        let mut args = vec![
            "--data-dir",
            &w,
            "compat",
            "eval",
            "--split",
            "val_unseen",
            "--json",
            "--model",
            model,
            "--tokenizer",
            &t,
        ];
        args.extend_from_slice(extra);
        json(&run(&args))
    };
    let v = eval(&m, &[]);
    let obj = v.as_object().unwrap();
    for k in EVAL_KEYS {
        assert!(obj.contains_key(k), "missing {k}: {v}");
    }
    assert_eq!(v["split"], "val_unseen");
    assert_eq!(v["obs"], "gt");
    assert_eq!(v["instructions"], 15);
    for k in ["r_at_1", "r_at_5", "auc", "progress_consistency"] {
        let x = v[k].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&x), "{k} = {x}");
    }
    assert!(v["mean_rank"].as_f64().unwrap() >= 1.0);

    // The distractors are written twice byte for byte, and scoring them read back gives the
    // numbers drawn in memory.
    let (d1, d2) = (tmp.path().join("d1.jsonl"), tmp.path().join("d2.jsonl"));
    for d in [&d1, &d2] {
        let d = d.to_string_lossy().into_owned();
        assert_ok(&run(&[
            "--data-dir",
            &w,
            "compat",
            "distractors",
            "--split",
            "val_unseen",
            "--out",
            &d,
        ]));
    }
    assert_eq!(std::fs::read(&d1).unwrap(), std::fs::read(&d2).unwrap());
    let from_file = eval(&m, &["--distractors", &d1.to_string_lossy()]);
    for k in &EVAL_KEYS[5..] {
        assert_eq!(from_file[k], v[k], "{k}");
    }
    let again = eval(&m, &[]);
    assert_eq!(again, v, "the evaluation reruns exactly");

    let blank = eval(&m, &["--obs", "blank"]);
    assert_eq!(blank["obs"], "blank");

    // A second seed, packed with the first into an ensemble that evaluates like a model;
    // packing one member, or writing over a member, is refused.
    let m2 = train_member(&w, &tmp.path().join("m2/compat.safetensors"), 2);
    let ens = tmp.path().join("ens/compat.safetensors");
    let e = ens.to_string_lossy().into_owned();
    let packed = run(&["compat", "ensemble", "--out", &e, &m, &m2]);
    assert_ok(&packed);
    assert!(
        stdout(&packed).contains("ensemble of 2 members"),
        "{}",
        stdout(&packed)
    );
    let together = eval(&e, &[]);
    assert_eq!(together["instructions"], 15);
    assert_eq!(together["model"], e.as_str());
    let line = assert_one_line_error(&run(&["compat", "ensemble", "--out", &e, &m]));
    assert!(line.contains("MEMBER"), "{line}");

    // The word-match head of the ensemble, learned on train and scaled on val_seen: its
    // record names the weights, the fit and the members' numbers beside the chosen ones,
    // and the result evaluates; a single model is refused.
    let with_head = tmp.path().join("ens/with_head.safetensors");
    let h = with_head.to_string_lossy().into_owned();
    let fit = run(&[
        "--data-dir",
        &w,
        "train",
        "compat-match",
        "--ensemble",
        &e,
        "--out",
        &h,
        "--tokenizer",
        &t,
    ]);
    assert_ok(&fit);
    assert!(
        stdout(&fit).contains("word-match weights (route "),
        "{}",
        stdout(&fit)
    );
    let meta: Value =
        serde_json::from_str(&std::fs::read_to_string(with_head.with_extension("json")).unwrap())
            .unwrap();
    let record = &meta["word_match"];
    let features = record["features"].as_array().unwrap().len();
    assert_eq!(
        record["weights"].as_array().unwrap().len(),
        features,
        "{record}"
    );
    assert!(
        record["learned"]["instructions"].as_u64().unwrap() > 0,
        "{record}"
    );
    assert!(
        record["learned"]["loss_end"].as_f64().unwrap()
            <= record["learned"]["loss_start"].as_f64().unwrap(),
        "{record}"
    );
    // The fit keeps scale 0 (the members alone) unless a scale scores higher on the
    // selection score, so the chosen one is never below them.
    let selection = |v: &Value| {
        ["auc", "r_at_1", "progress_consistency"]
            .iter()
            .map(|k| v[*k].as_f64().unwrap())
            .sum::<f64>()
    };
    assert!(
        selection(&record["val_seen"]) >= selection(&record["val_seen_members_alone"]),
        "{record}"
    );
    assert_eq!(
        record["scale"] == 0.0,
        record["val_seen"] == record["val_seen_members_alone"],
        "scale 0 exactly when nothing beat the members: {record}"
    );
    assert_eq!(eval(&h, &[])["instructions"], 15);
    let line = assert_one_line_error(&run(&[
        "--data-dir",
        &w,
        "train",
        "compat-match",
        "--ensemble",
        &m,
        "--out",
        &h,
        "--tokenizer",
        &t,
    ]));
    assert!(line.contains("single model"), "{line}");
    let line = assert_one_line_error(&run(&["compat", "ensemble", "--out", &m, &m, &m2]));
    assert!(line.contains("also a member"), "{line}");
    // A packed ensemble is an input whose members join: packing it with one of them again
    // is refused by name.
    let grown = tmp.path().join("ens/grown.safetensors");
    let g = grown.to_string_lossy().into_owned();
    let line = assert_one_line_error(&run(&["compat", "ensemble", "--out", &g, &h, &m2]));
    assert!(line.contains("is member 1 already"), "{line}");

    let bench = json(&run(&[
        "--data-dir",
        &w,
        "compat",
        "bench",
        "--model",
        &m,
        "--tokenizer",
        &t,
        "--iters",
        "3",
        "--trajectories",
        "8",
        "--steps",
        "4",
        "--json",
    ]));
    assert_eq!(bench["trajectories"], 8);
    assert!(bench["median_ms"].as_f64().unwrap() > 0.0);
}

#[test]
fn bad_checkpoints_tokenizers_and_flags_are_one_line_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let w = synthetic_world(tmp.path(), 2);
    let t = tokenizer();
    let eval = |model: &str, tok: &str, extra: &[&str]| {
        let mut args = vec![
            "--data-dir",
            &w,
            "compat",
            "eval",
            "--split",
            "val_unseen",
            "--model",
            model,
            "--tokenizer",
            tok,
        ];
        args.extend_from_slice(extra);
        run(&args)
    };
    // A checkpoint cut in half, beside a valid config.
    let shipped = repo("models/compat.safetensors");
    let cut = tmp.path().join("cut.safetensors");
    let bytes = std::fs::read(&shipped).unwrap_or_else(|_| vec![0u8; 64]);
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    if let Ok(cfg) = std::fs::read(shipped.with_extension("json")) {
        std::fs::write(cut.with_extension("json"), cfg).unwrap();
    }
    let c = cut.to_string_lossy().into_owned();
    let line = assert_one_line_error(&eval(&c, &t, &[]));
    assert!(line.contains("cut."), "{line}");
    // No such checkpoint.
    let none = tmp
        .path()
        .join("none.safetensors")
        .to_string_lossy()
        .into_owned();
    let line = assert_one_line_error(&eval(&none, &t, &[]));
    assert!(line.contains("none.safetensors"), "{line}");
    // No tokenizer.
    let notok = tmp
        .path()
        .join("no-tokenizer.json")
        .to_string_lossy()
        .into_owned();
    let line = assert_one_line_error(&eval(&shipped.to_string_lossy(), &notok, &[]));
    assert!(line.contains("no-tokenizer.json"), "{line}");
    // Bad flags.
    let s = shipped.to_string_lossy().into_owned();
    let line = assert_one_line_error(&eval(&s, &t, &["--obs", "imagined"]));
    assert!(line.contains("imagined"), "{line}");
    let line = assert_one_line_error(&run(&[
        "--data-dir",
        &w,
        "compat",
        "eval",
        "--split",
        "test",
        "--model",
        &s,
        "--tokenizer",
        &t,
    ]));
    assert!(line.contains("test"), "{line}");
    let junk = tmp.path().join("junk.jsonl");
    std::fs::write(&junk, "not json\n").unwrap();
    let line = assert_one_line_error(&eval(&s, &t, &["--distractors", &junk.to_string_lossy()]));
    assert!(line.contains("junk.jsonl"), "{line}");
    let line = assert_one_line_error(&run(&[
        "--data-dir",
        &w,
        "train",
        "compat",
        "--epochs",
        "0",
        "--tokenizer",
        &t,
        "--out",
        &tmp.path().join("never.safetensors").to_string_lossy(),
    ]));
    assert!(line.contains("--epochs"), "{line}");
}

/// The shipped checkpoint (an ensemble of three seeds) on the real data: acceptance 1 and 2.
#[test]
fn shipped_checkpoint_meets_the_val_unseen_thresholds_and_observations_help() {
    let data = real_data();
    let d = data.to_string_lossy().into_owned();
    let m = repo("models/compat.safetensors")
        .to_string_lossy()
        .into_owned();
    let t = tokenizer();
    let eval = |obs: &str| {
        json(&run(&[
            "--data-dir",
            &d,
            "compat",
            "eval",
            "--split",
            "val_unseen",
            "--json",
            "--obs",
            obs,
            "--model",
            &m,
            "--tokenizer",
            &t,
        ]))
    };
    let gt = eval("gt");
    let blank = eval("blank");
    let num = |v: &Value, k: &str| v[k].as_f64().unwrap();
    assert_eq!(gt["instructions"], 2349);
    assert!(num(&gt, "auc") >= 0.80, "{gt}");
    assert!(num(&gt, "r_at_1") >= 0.25, "{gt}");
    assert!(num(&gt, "progress_consistency") >= 0.65, "{gt}");
    assert!(
        num(&gt, "r_at_1") > num(&blank, "r_at_1"),
        "gt {gt} blank {blank}"
    );
    // The word-match head reads the captions: with them alone (structure blank) the model
    // ranks better than with nothing.
    let language = eval("language");
    assert!(
        num(&language, "r_at_1") > num(&blank, "r_at_1"),
        "language {language} blank {blank}"
    );
}
