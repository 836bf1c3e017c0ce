//! Issue 16, "nothing silently wrong": each defect found by probing the commands with bad
//! inputs, reproduced end to end on the real data with the shipped checkpoints. Every one
//! of these exited 0 with wrong or misleading output (or lost data) before it was fixed.

mod common;

use std::path::Path;
use std::process::Output;

use common::{assert_ok, assert_one_line_error, bin, real_data, shipped_models as models, stderr};
use serde_json::Value;

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

/// The binary on the real data with the observation cache `cache`.
fn vb(cache: &Path, args: &[&str]) -> Output {
    common::on_real_data(cache)
        .args(args)
        .output()
        .expect("the binary runs")
}

/// `run` of the blank source at one plan step on the first `limit` val_unseen episodes.
fn run_blank(cache: &Path, out: &Path, limit: &str, extra: &[&str]) -> Output {
    common::run_blank(cache, out, limit, extra)
        .output()
        .expect("the binary runs")
}

/// The lines of a run directory's journal as JSON.
fn records(dir: &Path) -> Vec<Value> {
    std::fs::read_to_string(dir.join("episodes.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn write_records(dir: &Path, records: &[Value]) {
    let text: String = records.iter().map(|r| format!("{r}\n")).collect();
    std::fs::write(dir.join("episodes.jsonl"), text).unwrap();
}

fn summary(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}

/// Defects 1, 4, 5, 6, 7 and 10 (test split): run journals and merging.
#[test]
fn journals_and_merges_refuse_what_does_not_belong_and_recompute_metrics() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let whole = tmp.path().join("whole");
    assert_ok(&run_blank(&cache, &whole, "4", &[]));
    let a = tmp.path().join("a");
    let b = tmp.path().join("b");
    let timed = run_blank(&cache, &a, "4", &["--shard", "1/2", "--timing"]);
    assert_ok(&timed);
    // --timing splits the planning time by plug point, on stderr (stdout stays JSON).
    let err = stderr(&timed);
    assert!(
        err.contains("timing: planning 3 episodes took") && err.contains("compatibility scoring"),
        "{err}"
    );
    serde_json::from_slice::<Value>(&timed.stdout).expect("--json output is JSON");
    assert_ok(&run_blank(&cache, &b, "4", &["--shard", "2/2"]));
    let merge = |dirs: &[&Path], out: &Path| {
        let mut args = vec!["merge"];
        args.extend(dirs.iter().map(|d| s(d)));
        args.extend(["--out", s(out), "--json"]);
        vb(&cache, &args)
    };

    // 1: a run dir whose config.json was removed is not resumed with other settings.
    let lost = tmp.path().join("lost");
    copy_dir(&whole, &lost);
    std::fs::remove_file(lost.join("config.json")).unwrap();
    let line = assert_one_line_error(&vb(
        &cache,
        &[
            "run",
            "--obs",
            "blank",
            "--plan-steps",
            "2",
            "--limit",
            "4",
            "--models",
            s(&models()),
            "--out",
            s(&lost),
        ],
    ));
    assert!(line.contains("no config.json"), "{line}");

    // 4: merging into a dir that holds a merge replaces it, episodes and summary alike.
    let merged = tmp.path().join("merged");
    assert_ok(&merge(&[&a, &b], &merged));
    assert_eq!(records(&merged).len(), 4);
    // A command without phases of its own still honours the global --timing.
    let timed = vb(
        &cache,
        &["merge", s(&a), "--out", s(&merged), "--json", "--timing"],
    );
    assert_ok(&timed);
    assert!(
        stderr(&timed).contains("timing: total: "),
        "{}",
        stderr(&timed)
    );
    assert_eq!(records(&merged).len(), records(&a).len());
    assert_eq!(summary(&merged)["episodes"], records(&a).len());
    // ... and a shard is never its own output.
    let line = assert_one_line_error(&merge(&[&a, &b], &a));
    assert!(line.contains("one of the shards"), "{line}");

    // 5: shards of runs with different --limit are not parts of one run.
    let c = tmp.path().join("c");
    assert_ok(&run_blank(&cache, &c, "2", &["--shard", "1/2"]));
    let line = assert_one_line_error(&merge(&[&a, &c], &tmp.path().join("m5")));
    assert!(line.contains("limit"), "{line}");

    // 6: a torn last line is reported, not dropped silently.
    let torn = tmp.path().join("torn");
    copy_dir(&b, &torn);
    let mut text = std::fs::read_to_string(torn.join("episodes.jsonl")).unwrap();
    text.push_str("{\"instr_id\": \"12_0\", \"traj");
    std::fs::write(torn.join("episodes.jsonl"), text).unwrap();
    let out = merge(&[&a, &torn], &tmp.path().join("m6"));
    assert_ok(&out);
    assert!(stderr(&out).contains("partial line"), "{}", stderr(&out));

    // 7: a foreign instr_id is refused ...
    let foreign = tmp.path().join("foreign");
    copy_dir(&b, &foreign);
    let mut recs = records(&foreign);
    recs[0]["instr_id"] = Value::from("999999999_0");
    write_records(&foreign, &recs);
    let line = assert_one_line_error(&merge(&[&a, &foreign], &tmp.path().join("m7a")));
    assert!(line.contains("999999999_0"), "{line}");
    // ... so is an episode of the split outside the run's shard ...
    let mut recs = records(&b);
    recs[0]["instr_id"] = records(&a)[0]["instr_id"].clone();
    write_records(&foreign, &recs);
    let line = assert_one_line_error(&merge(&[&foreign], &tmp.path().join("m7b")));
    assert!(line.contains("shard"), "{line}");
    // ... and an episode recorded differently twice.
    let twin = tmp.path().join("twin");
    copy_dir(&b, &twin);
    let mut recs = records(&twin);
    recs[0]["decisions"] = Value::Array(vec![]);
    write_records(&twin, &recs);
    let line = assert_one_line_error(&merge(&[&b, &twin], &tmp.path().join("m7c")));
    assert!(line.contains("differently"), "{line}");
    // A trajectory cut to its start is scored as what it is, whatever its record says.
    let cut = tmp.path().join("cut");
    copy_dir(&whole, &cut);
    let mut recs = records(&cut);
    let victim = recs
        .iter()
        .position(|r| r["trajectory"].as_array().unwrap().len() > 1)
        .expect("an episode that moves");
    let first = recs[victim]["trajectory"][0].clone();
    recs[victim]["trajectory"] = Value::Array(vec![first]);
    recs[victim]["metrics"]["success"] = Value::from(1.0);
    recs[victim]["metrics"]["length"] = Value::from(5.0);
    write_records(&cut, &recs);
    let out_dir = tmp.path().join("m7d");
    assert_ok(&merge(&[&cut], &out_dir));
    let id = recs[victim]["instr_id"].clone();
    let rescored = records(&out_dir)
        .into_iter()
        .find(|r| r["instr_id"] == id)
        .unwrap();
    assert_eq!(rescored["metrics"]["length"], 0.0, "{rescored}");
    // The untouched run merges into exactly its own numbers.
    let again = tmp.path().join("again");
    assert_ok(&merge(&[&whole], &again));
    assert_eq!(summary(&again), summary(&whole));

    // 10: the test split has no gold paths: no summary of zeros.
    let test = tmp.path().join("test");
    assert_ok(&run_blank(&cache, &test, "2", &["--split", "test"]));
    assert!(test.join("submit_test.json").is_file());
    assert!(!test.join("summary.json").exists());
}

/// Overwrites every tensor byte of a safetensors file with 0xFF (NaN as f32), keeping the
/// header, as a corrupted or diverged checkpoint would be.
fn nan_weights(from: &Path, to: &Path) {
    let mut bytes = std::fs::read(from).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    for b in &mut bytes[8 + n..] {
        *b = 0xFF;
    }
    std::fs::write(to, bytes).unwrap();
}

/// Defect 2: NaN weights are refused by every loader, naming the file and a tensor.
#[test]
fn checkpoints_with_nan_weights_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let m = tmp.path().join("models");
    copy_dir(&models(), &m);
    nan_weights(
        &models().join("follower.safetensors"),
        &m.join("follower.safetensors"),
    );
    let out = run_blank(&cache, &tmp.path().join("r"), "2", &["--models", s(&m)]);
    let line = assert_one_line_error(&out);
    assert!(
        line.contains("follower.safetensors") && line.contains("tensor"),
        "{line}"
    );
    let tok = m.join("tokenizer.json");
    let fol = m.join("follower.safetensors");
    let line = assert_one_line_error(&vb(
        &cache,
        &[
            "agent",
            "eval",
            "--agent",
            "follower",
            "--split",
            "val_seen",
            "--limit",
            "2",
            "--model",
            s(&fol),
            "--tokenizer",
            s(&tok),
        ],
    ));
    assert!(line.contains("NaN"), "{line}");
    for file in ["compat.safetensors", "structure_gen.safetensors"] {
        let bad = tmp.path().join(file);
        nan_weights(&models().join(file), &bad);
        let json = models().join(file).with_extension("json");
        if json.is_file() {
            std::fs::copy(&json, bad.with_extension("json")).unwrap();
        }
        let out = if file.starts_with("compat") {
            vb(
                &cache,
                &[
                    "compat",
                    "bench",
                    "--model",
                    s(&bad),
                    "--tokenizer",
                    s(&models().join("tokenizer.json")),
                    "--iters",
                    "1",
                ],
            )
        } else {
            vb(
                &cache,
                &[
                    "worldmodel",
                    "bench",
                    "--checkpoint",
                    s(&bad),
                    "--seconds",
                    "0.1",
                ],
            )
        };
        let line = assert_one_line_error(&out);
        assert!(line.contains(file) && line.contains("NaN"), "{line}");
    }
}

/// Defects 3, 9, 10 (limit 0), 14 and the unbounded sizes: refused as flags, before any
/// work, one line each.
#[test]
fn bad_numbers_are_refused_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let out = tmp.path().join("never");
    let o = s(&out);
    let cases: Vec<Vec<&str>> = vec![
        vec!["train", "structure-gen", "--lr=nan", "--out", o],
        vec!["train", "structure-gen", "--rec-lr=-1", "--out", o],
        vec!["train", "agent", "--lr=-1", "--out", o],
        vec!["train", "agent", "--lr", "NaN", "--out", o],
        vec!["train", "agent", "--weight-decay=-1", "--out", o],
        vec!["train", "agent", "--student-prob", "2", "--out", o],
        vec!["train", "agent", "--student-prob=-0.5", "--out", o],
        vec!["train", "agent", "--dropout", "1", "--out", o],
        vec!["train", "compat", "--lr=NaN", "--out", o],
        vec!["train", "compat", "--lr=-1", "--out", o],
        vec!["train", "compat", "--rank-weight=-1", "--out", o],
        vec!["train", "compat", "--rank-weight=NaN", "--out", o],
        vec![
            "compat",
            "distractors",
            "--split",
            "val_seen",
            "--count",
            "0",
            "--out",
            o,
        ],
        vec![
            "agent", "eval", "--agent", "stop", "--split", "val_seen", "--limit", "0",
        ],
        vec!["reproduce", "vln", "--limit", "0", "--out", o],
        vec![
            "agent", "eval", "--agent", "follower", "--split", "val_seen", "--decode", "beam",
            "--beam", "100000",
        ],
        vec!["worldmodel", "diversity", "--samples", "100000"],
        vec![
            "worldmodel",
            "walks",
            "--split",
            "test",
            "--count",
            "0",
            "--out",
            o,
        ],
        vec!["train", "tokenizer", "--min-count", "0", "--out", o],
    ];
    for args in &cases {
        let line = assert_one_line_error(&vb(&cache, args));
        assert!(line.contains("--"), "{args:?}: {line}");
        assert!(!out.exists(), "{args:?} wrote {o}");
    }
    // The caps are stated in the help.
    let help = vb(&cache, &["worldmodel", "diversity", "--help"]);
    assert!(String::from_utf8_lossy(&help.stdout).contains("64"));
    // A thread count no machine has is refused, not attempted.
    let out2 = bin()
        .env("RAYON_NUM_THREADS", "2000")
        .args(["--data-dir", s(&real_data()), "data", "stats"])
        .output()
        .unwrap();
    let line = assert_one_line_error(&out2);
    assert!(line.contains("RAYON_NUM_THREADS"), "{line}");
    // 14: a tokenizer of no words is refused and not written.
    let tok = tmp.path().join("tok.json");
    let line = assert_one_line_error(&vb(
        &cache,
        &[
            "train",
            "tokenizer",
            "--min-count",
            "99999999",
            "--out",
            s(&tok),
        ],
    ));
    assert!(line.contains("--min-count"), "{line}");
    assert!(!tok.exists());
    // 10: a limited Table 3 does not go over the committed tables.
    let line = assert_one_line_error(&vb(&cache, &["reproduce", "vln", "--limit", "3"]));
    assert!(line.contains("--out"), "{line}");
    // 3: --out where no folder can be made fails before training starts.
    let file = tmp.path().join("a_file");
    std::fs::write(&file, "").unwrap();
    let inside = file.join("x.safetensors");
    let line = assert_one_line_error(&vb(&cache, &["train", "compat", "--out", s(&inside)]));
    assert!(line.contains("a_file"), "{line}");
    // A training log that stdout is redirected to (`train compat … > seed1.log`, the log's
    // default path) is refused before training: the two used to overwrite each other.
    let member = tmp.path().join("seed1.safetensors");
    let log = tmp.path().join("seed1.log");
    let redirected = bin()
        .args([
            "--data-dir",
            s(&real_data()),
            "train",
            "compat",
            "--out",
            s(&member),
        ])
        .stdout(std::fs::File::create(&log).unwrap())
        .output()
        .unwrap();
    let line = assert_one_line_error(&redirected);
    assert!(
        line.contains("seed1.log") && line.contains("stdout"),
        "{line}"
    );
    assert!(!member.exists());
}

/// Defects 11, 12, 13 and the cosmetic ones.
#[test]
fn world_model_inputs_renders_and_messages() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    // Real viewpoints of one scan from the val_seen split.
    let split: Value = serde_json::from_str(
        &std::fs::read_to_string(real_data().join("R2R/R2R_val_seen.json")).unwrap(),
    )
    .unwrap();
    let p = &split[0];
    let scan = p["scan"].as_str().unwrap().to_string();
    let path: Vec<String> = p["path"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    assert!(path.len() >= 3);

    // 11: length-1 paths have nothing to predict; non-adjacent paths are no rollout.
    // `worldmodel eval --paths` of a file holding one path of these viewpoints: its error.
    let paths_error = |name: &str, viewpoints: &[&str]| {
        let file = tmp.path().join(name);
        std::fs::write(
            &file,
            serde_json::json!([{"scan": scan, "path": viewpoints}]).to_string(),
        )
        .unwrap();
        assert_one_line_error(&vb(
            &cache,
            &[
                "worldmodel",
                "eval",
                "--model",
                "guidance",
                "--paths",
                s(&file),
            ],
        ))
    };
    let line = paths_error("short.json", &[&path[0]]);
    assert!(line.contains("nothing to predict"), "{line}");
    let line = paths_error("jump.json", &[&path[0], &path[2]]);
    assert!(line.contains("not neighbours"), "{line}");
    let dream_out = tmp.path().join("dream");
    let sg = models().join("structure_gen.safetensors");
    let line = assert_one_line_error(&vb(
        &cache,
        &[
            "dream",
            "--scan",
            &scan,
            "--path",
            &format!("{},{}", path[0], path[2]),
            "--out",
            s(&dream_out),
            "--checkpoint",
            s(&sg),
        ],
    ));
    assert!(line.contains("not neighbours"), "{line}");

    // 12: no walk of the asked length is an error, and nothing is written.
    let walks = tmp.path().join("walks.json");
    let line = assert_one_line_error(&vb(
        &cache,
        &[
            "worldmodel",
            "walks",
            "--split",
            "val_seen",
            "--min-len",
            "1000",
            "--max-len",
            "1000",
            "--out",
            s(&walks),
        ],
    ));
    assert!(line.contains("no walk"), "{line}");
    assert!(!walks.exists());

    // 13: a render that cannot be written leaves no file; a folder is named as such.
    let jpg = tmp.path().join("x.jpg");
    let line = assert_one_line_error(&vb(
        &cache,
        &[
            "render",
            "--scan",
            &scan,
            "--viewpoint",
            &path[0],
            "--out",
            s(&jpg),
        ],
    ));
    assert!(line.contains(".png"), "{line}");
    assert!(!jpg.exists());
    let dir = format!("{}/", tmp.path().display());
    let line = assert_one_line_error(&vb(
        &cache,
        &[
            "render",
            "--scan",
            &scan,
            "--viewpoint",
            &path[0],
            "--out",
            &dir,
        ],
    ));
    assert!(line.contains("directory"), "{line}");
    let png = tmp.path().join("ok.png");
    assert_ok(&vb(
        &cache,
        &[
            "render",
            "--scan",
            &scan,
            "--viewpoint",
            &path[0],
            "--out",
            s(&png),
            "--width",
            "64",
        ],
    ));
    assert!(png.is_file());
    let leftovers: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");

    // Cosmetic: --context 0 names --context; --widths shows the form it accepts; an OS
    // error is quoted once.
    let line = assert_one_line_error(&vb(
        &cache,
        &[
            "dream",
            "--scan",
            &scan,
            "--path",
            &path.join(","),
            "--context",
            "0",
            "--out",
            s(&dream_out),
            "--checkpoint",
            s(&sg),
        ],
    ));
    assert!(line.contains("--context"), "{line}");
    let help = vb(&cache, &["train", "structure-gen", "--help"]);
    let help = String::from_utf8_lossy(&help.stdout).to_string();
    let widths = help
        .lines()
        .find(|l| l.contains("--widths"))
        .unwrap()
        .to_string();
    let default = widths.split("[default: ").nth(1).unwrap();
    assert!(default.contains(',') && !default.contains(' '), "{widths}");
    let line = assert_one_line_error(&vb(
        &cache,
        &[
            "agent",
            "eval",
            "--agent",
            "follower",
            "--split",
            "val_seen",
            "--model",
            "/nonexistent/follower.safetensors",
        ],
    ));
    assert!(line.matches("os error 2").count() <= 1, "{line}");
}

/// Defect 8: `data verify` checks the pinned checksums, not the data dir's own list.
#[test]
fn verify_trusts_only_the_pinned_checksums() {
    let real = real_data();
    let tmp = tempfile::tempdir().unwrap();
    let copy = tmp.path().join("data");
    // A tree of links to the real files: a copy without copying 200 MB.
    let manifest = std::fs::read_to_string(real.join("MANIFEST.sha256")).unwrap();
    let entries = r2r::manifest::parse_manifest(&manifest).unwrap();
    for e in &entries {
        let to = copy.join(&e.path);
        std::fs::create_dir_all(to.parent().unwrap()).unwrap();
        std::os::unix::fs::symlink(real.join(&e.path), &to).unwrap();
    }
    std::fs::write(copy.join("MANIFEST.sha256"), &manifest).unwrap();
    let verify = || {
        bin()
            .args(["--data-dir", s(&copy), "data", "verify"])
            .output()
            .unwrap()
    };
    assert_ok(&verify());

    // A connectivity file and its manifest line removed.
    let gone = entries
        .iter()
        .find(|e| e.path.starts_with("connectivity/") && e.path.ends_with("_connectivity.json"))
        .unwrap();
    std::fs::remove_file(copy.join(&gone.path)).unwrap();
    let kept: String = manifest
        .lines()
        .filter(|l| !l.contains(&gone.path))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(copy.join("MANIFEST.sha256"), &kept).unwrap();
    let out = verify();
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains(&gone.path), "{}", stderr(&out));
    std::os::unix::fs::symlink(real.join(&gone.path), copy.join(&gone.path)).unwrap();

    // val_unseen cut to 5 paths with the manifest updated to match.
    let split = "R2R/R2R_val_unseen.json";
    let paths: Vec<Value> =
        serde_json::from_str(&std::fs::read_to_string(real.join(split)).unwrap()).unwrap();
    std::fs::remove_file(copy.join(split)).unwrap();
    let cut = serde_json::to_string(&paths[..5]).unwrap();
    std::fs::write(copy.join(split), &cut).unwrap();
    let updated = common::manifest_with(&manifest, split, cut.as_bytes());
    std::fs::write(copy.join("MANIFEST.sha256"), updated).unwrap();
    let out = verify();
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains(split), "{}", stderr(&out));
}
