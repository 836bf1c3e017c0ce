//! `vln-bench agent eval` and `vln-bench train agent`: the trivial agents' numbers, the
//! shipped follower's trajectories (leaderboard format, accepted by `vln-bench eval` with the
//! same metrics), beam search of width 1 against greedy decoding, the blank-observation
//! ablation, one-line errors for bad checkpoints, and training on the synthetic world.

mod common;

use std::path::{Path, PathBuf};

use common::{assert_ok, assert_one_line_error, real_data, run, stdout};
use r2r::{DataDir, Dataset, Split};
use serde_json::Value;

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models")
}

fn model() -> PathBuf {
    models().join("follower.safetensors")
}

fn tokenizer() -> PathBuf {
    models().join("tokenizer.json")
}

/// `agent eval` on the real data with the shipped checkpoint.
fn agent_eval(extra: &[&str]) -> std::process::Output {
    let data = real_data();
    let (m, t) = (model(), tokenizer());
    let mut args = vec!["--data-dir", s(&data), "agent", "eval"];
    // The shipped files unless the test names its own.
    for (flag, default) in [("--model", s(&m)), ("--tokenizer", s(&t))] {
        if !extra.contains(&flag) {
            args.extend([flag, default]);
        }
    }
    args.extend(extra);
    run(&args)
}

fn json(out: &std::process::Output) -> Value {
    assert_ok(out);
    serde_json::from_str(stdout(out).trim()).expect("one JSON object")
}

fn num(v: &Value, k: &str) -> f64 {
    v[k].as_f64()
        .unwrap_or_else(|| panic!("{k} missing from {v}"))
}

fn read_json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn the_shortest_path_agent_succeeds_on_every_val_unseen_episode() {
    let v = json(&agent_eval(&[
        "--split",
        "val_unseen",
        "--agent",
        "shortest",
        "--json",
    ]));
    assert_eq!(v["episodes"], 2349);
    assert_eq!(num(&v, "success_rate"), 1.0);
    assert_eq!(num(&v, "spl"), 1.0);
    assert_eq!(num(&v, "nav_error"), 0.0);
}

#[test]
fn stop_and_random_agents_run_and_random_walks_follow_the_seed() {
    let stop = json(&agent_eval(&[
        "--split",
        "val_unseen",
        "--agent",
        "stop",
        "--json",
    ]));
    assert_eq!(stop["episodes"], 2349);
    assert_eq!(num(&stop, "length"), 0.0);
    assert!(num(&stop, "success_rate") < 0.05, "{stop}");
    let random = |seed: &str| {
        json(&agent_eval(&[
            "--split",
            "val_unseen",
            "--agent",
            "random",
            "--seed",
            seed,
            "--json",
        ]))
    };
    let (a, b, c) = (random("3"), random("3"), random("4"));
    assert_eq!(a, b);
    assert_ne!(a, c);
    let sr = num(&a, "success_rate");
    assert!(sr > 0.02 && sr < 0.2, "{a}");
    let md = agent_eval(&["--split", "val_unseen", "--agent", "stop"]);
    assert_ok(&md);
    assert!(
        stdout(&md).contains("| stop on val_unseen | 2349 |"),
        "{}",
        stdout(&md)
    );
}

#[test]
fn the_followers_submission_is_scored_the_same_by_eval() {
    let tmp = tempfile::tempdir().unwrap();
    let sub = tmp.path().join("follower.json");
    let ours = json(&agent_eval(&[
        "--split",
        "val_unseen",
        "--agent",
        "follower",
        "--submit",
        s(&sub),
        "--json",
    ]));
    let data = real_data();
    let theirs = json(&run(&[
        "--data-dir",
        s(&data),
        "eval",
        "--split",
        "val_unseen",
        s(&sub),
    ]));
    assert_eq!(ours, theirs);
    // Acceptance: the shipped follower's greedy success rate on val_unseen.
    assert!(num(&ours, "success_rate") >= 0.18, "{ours}");
    // Headings: the episode's first, then the direction of travel.
    let dataset = Dataset::load(&DataDir::open(&data).unwrap(), Split::ValUnseen).unwrap();
    let graphs =
        r2r::connectivity::load_graphs(&DataDir::open(&data).unwrap(), &dataset.scans()).unwrap();
    let preds = read_json(&sub);
    let preds = preds.as_array().unwrap();
    assert_eq!(preds.len(), 2349);
    for p in preds.iter().step_by(7) {
        let ep = dataset.episode(p["instr_id"].as_str().unwrap()).unwrap();
        let g = &graphs[&ep.path.scan];
        let traj = p["trajectory"].as_array().unwrap();
        assert_eq!(traj[0][0].as_str(), ep.path.start());
        assert_eq!(traj[0][1].as_f64(), Some(ep.path.heading));
        for w in traj.windows(2) {
            let a = g.node(w[0][0].as_str().unwrap()).unwrap();
            let b = g.node(w[1][0].as_str().unwrap()).unwrap();
            let h = w[1][1].as_f64().unwrap();
            assert!((h - g.heading(a, b)).abs() < 1e-9);
        }
    }
}

/// The trajectories of a submission file, by instruction id.
fn trajectories(p: &Path) -> Vec<(String, Vec<String>)> {
    read_json(p)
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e["instr_id"].as_str().unwrap().to_string(),
                e["trajectory"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|s| s[0].as_str().unwrap().to_string())
                    .collect(),
            )
        })
        .collect()
}

#[test]
fn beam_search_of_width_one_walks_exactly_as_greedy_decoding() {
    let tmp = tempfile::tempdir().unwrap();
    let (g, b) = (tmp.path().join("greedy.json"), tmp.path().join("beam.json"));
    let common = [
        "--split",
        "val_unseen",
        "--agent",
        "follower",
        "--limit",
        "400",
    ];
    let mut args = common.to_vec();
    args.extend(["--submit", s(&g)]);
    assert_ok(&agent_eval(&args));
    let mut args = common.to_vec();
    args.extend(["--decode", "beam", "--beam", "1", "--submit", s(&b)]);
    assert_ok(&agent_eval(&args));
    let (tg, tb) = (trajectories(&g), trajectories(&b));
    assert_eq!(tg.len(), 400);
    assert_eq!(tg, tb);
    assert!(
        tg.iter().any(|(_, t)| t.len() > 2),
        "the follower should move"
    );
    // A wider beam runs and walks somewhere.
    let wide = json(&agent_eval(&[
        "--split",
        "val_unseen",
        "--agent",
        "follower",
        "--limit",
        "60",
        "--decode",
        "beam",
        "--beam",
        "3",
        "--json",
    ]));
    assert_eq!(wide["episodes"], 60);
}

#[test]
fn blank_observations_are_the_ablation() {
    let gt = json(&agent_eval(&[
        "--split",
        "val_unseen",
        "--agent",
        "follower",
        "--limit",
        "300",
        "--json",
    ]));
    let blank = json(&agent_eval(&[
        "--split",
        "val_unseen",
        "--agent",
        "follower",
        "--limit",
        "300",
        "--obs",
        "blank",
        "--json",
    ]));
    assert_eq!(blank["episodes"], 300);
    assert_ne!(gt, blank);
}

#[test]
fn missing_or_damaged_checkpoints_and_bad_flags_are_one_line_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("none.safetensors");
    let out = agent_eval(&[
        "--split",
        "val_unseen",
        "--agent",
        "follower",
        "--model",
        s(&missing),
    ]);
    let line = assert_one_line_error(&out);
    assert!(line.contains("none.json"), "{line}");
    // A truncated copy of the weights beside a good configuration.
    let cut = tmp.path().join("cut.safetensors");
    let bytes = std::fs::read(model()).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    std::fs::copy(model().with_extension("json"), cut.with_extension("json")).unwrap();
    let out = agent_eval(&[
        "--split",
        "val_unseen",
        "--agent",
        "follower",
        "--model",
        s(&cut),
    ]);
    let line = assert_one_line_error(&out);
    assert!(line.contains("cut.safetensors"), "{line}");
    let no_tok = tmp.path().join("tok.json");
    let out = agent_eval(&[
        "--split",
        "val_unseen",
        "--agent",
        "follower",
        "--tokenizer",
        s(&no_tok),
    ]);
    let line = assert_one_line_error(&out);
    assert!(line.contains("tok.json"), "{line}");
    let out = agent_eval(&["--split", "test", "--agent", "stop"]);
    let line = assert_one_line_error(&out);
    assert!(line.contains("--submit"), "{line}");
    let out = agent_eval(&[
        "--split",
        "val_unseen",
        "--agent",
        "follower",
        "--decode",
        "beam",
        "--beam",
        "0",
    ]);
    assert_one_line_error(&out);
    let out = agent_eval(&["--split", "nope", "--agent", "stop"]);
    let line = assert_one_line_error(&out);
    assert!(line.contains("nope"), "{line}");
}

#[test]
fn the_test_split_gets_a_submission_without_metrics() {
    let tmp = tempfile::tempdir().unwrap();
    let sub = tmp.path().join("test.json");
    let out = agent_eval(&[
        "--split",
        "test",
        "--agent",
        "follower",
        "--limit",
        "50",
        "--submit",
        s(&sub),
    ]);
    assert_ok(&out);
    assert_eq!(trajectories(&sub).len(), 50);
}

/// Trains a tiny follower on the synthetic world.
fn train_synthetic(data: &Path, out: &Path, seed: &str, extra: &[&str]) -> std::process::Output {
    let tok = data.join("tok.json");
    let mut args = vec![
        "--data-dir",
        s(data),
        "train",
        "agent",
        "--tokenizer",
        s(&tok),
        "--out",
        s(out),
        "--epochs",
        "3",
        "--teacher-epochs",
        "1",
        "--batch-size",
        "4",
        "--embed-dim",
        "16",
        "--hidden-dim",
        "32",
        "--seed",
        seed,
    ];
    args.extend_from_slice(extra);
    run(&args)
}

#[test]
fn training_on_the_synthetic_world_is_reproducible_and_its_checkpoint_evaluates() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path();
    r2r::synthetic::write(data, 2).unwrap();
    assert_ok(&run(&[
        "--data-dir",
        s(data),
        "train",
        "tokenizer",
        "--out",
        s(&data.join("tok.json")),
        "--min-count",
        "1",
    ]));
    let (a, b) = (data.join("a/f.safetensors"), data.join("b/f.safetensors"));
    let out = train_synthetic(data, &a, "5", &[]);
    assert_ok(&out);
    assert!(stdout(&out).contains("best epoch"), "{}", stdout(&out));
    assert_ok(&train_synthetic(data, &b, "5", &[]));
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    let cfg = read_json(&a.with_extension("json"));
    assert_eq!(cfg["net"]["hidden_dim"], 32);
    assert_eq!(cfg["training"]["seed"], 5);
    assert_eq!(cfg["training"]["history"].as_array().unwrap().len(), 3);
    let log = std::fs::read_to_string(a.with_extension("log")).unwrap();
    assert_eq!(log.lines().count(), 3, "{log}");
    assert!(!a.with_extension("resume.json").exists());
    // A resume record whose optimiser state is gone (what a kill between the two removals
    // of an older binary's finish could leave) is refused by name, not read as a checkpoint.
    let info = serde_json::json!({
        "settings": cfg["training"]["settings"],
        "net": cfg["net"],
        "obs": "gt",
        "epochs_done": 1,
        "elapsed_s": 1.0,
        "history": [cfg["training"]["history"][0]],
        "state": "f.resume-epoch1.safetensors",
    });
    std::fs::write(a.with_extension("resume.json"), info.to_string()).unwrap();
    let line = assert_one_line_error(&train_synthetic(data, &a, "5", &["--resume"]));
    assert!(
        line.contains("f.resume-epoch1.safetensors") && line.contains("missing"),
        "{line}"
    );
    std::fs::remove_file(a.with_extension("resume.json")).unwrap();
    let out = run(&[
        "--data-dir",
        s(data),
        "agent",
        "eval",
        "--split",
        "val_unseen",
        "--agent",
        "follower",
        "--model",
        s(&a),
        "--tokenizer",
        s(&data.join("tok.json")),
        "--json",
    ]);
    let v = json(&out);
    assert_eq!(v["episodes"], 15);
    // A tokenizer of another vocabulary does not fit the checkpoint.
    let out = run(&[
        "--data-dir",
        s(data),
        "agent",
        "eval",
        "--split",
        "val_unseen",
        "--agent",
        "follower",
        "--model",
        s(&a),
        "--tokenizer",
        s(&tokenizer()),
    ]);
    let line = assert_one_line_error(&out);
    assert!(
        line.contains("f.json") && line.contains("vocabulary"),
        "{line}"
    );
}
