//! Issue 57, "nothing silently wrong, round two": each outcome a second probe found silently
//! wrong or unclear, reproduced end to end on the real data with the shipped checkpoints.
//! The races between processes are in `concurrency_cli.rs`.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use common::on_real_data as vb_cmd;
use common::path_str as s;
use common::{
    assert_ok, assert_one_line_error, bin, json_file, real_data, shipped_models, stderr, stdout,
};
use serde_json::Value;

/// The binary on the real data, with an observation cache shared by one test's runs.
fn vb(cache: &Path, args: &[&str]) -> Output {
    vb_cmd(cache).args(args).output().expect("the binary runs")
}

/// `run` of the blank source at one plan step on the first `limit` episodes.
fn run_blank(cache: &Path, out: &Path, limit: &str, extra: &[&str]) -> Output {
    common::run_blank(cache, out, limit, extra)
        .output()
        .expect("the binary runs")
}

/// `agent eval` of the follower `model` with `tokenizer` on the first val_seen episode.
fn eval_follower(cache: &Path, model: &Path, tokenizer: &Path) -> Output {
    vb_cmd(cache)
        .args([
            "agent", "eval", "--agent", "follower", "--split", "val_seen",
        ])
        .args([
            "--limit",
            "1",
            "--model",
            s(model),
            "--tokenizer",
            s(tokenizer),
        ])
        .output()
        .expect("the binary runs")
}

/// `run` of Pathdreamer at one plan step on the first episode, with the models in `models`.
fn run_pathdreamer(cache: &Path, models: &Path, out: &Path) -> Output {
    vb_cmd(cache)
        .args([
            "run",
            "--obs",
            "pathdreamer",
            "--plan-steps",
            "1",
            "--limit",
            "1",
        ])
        .args(["--models", s(models), "--out", s(out)])
        .output()
        .expect("the binary runs")
}

/// A copy of the shipped models directory as links to its files, but for `replaced`, whose
/// bytes are given (`None`: the file is left out).
fn models_with(dir: &Path, replaced: &[(&str, Option<Vec<u8>>)]) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    for e in std::fs::read_dir(shipped_models()).unwrap() {
        let e = e.unwrap();
        let name = e.file_name().to_string_lossy().to_string();
        match replaced.iter().find(|(n, _)| *n == name) {
            Some((_, Some(bytes))) => std::fs::write(dir.join(&name), bytes).unwrap(),
            Some((_, None)) => {}
            None => std::os::unix::fs::symlink(e.path(), dir.join(&name)).unwrap(),
        }
    }
    dir.to_path_buf()
}

/// A copy of the real data directory as links to its files (no 200 MB copied), with the
/// files of `replaced` (paths relative to the data dir) written with the given bytes.
fn data_with(dir: &Path, replaced: &[(&str, Vec<u8>)]) -> PathBuf {
    let real = real_data();
    let manifest = std::fs::read_to_string(real.join("MANIFEST.sha256")).unwrap();
    for e in r2r::manifest::parse_manifest(&manifest).unwrap() {
        let to = dir.join(&e.path);
        std::fs::create_dir_all(to.parent().unwrap()).unwrap();
        match replaced.iter().find(|(p, _)| *p == e.path) {
            Some((_, bytes)) => std::fs::write(&to, bytes).unwrap(),
            None => std::os::unix::fs::symlink(real.join(&e.path), &to).unwrap(),
        }
    }
    std::os::unix::fs::symlink(real.join("MANIFEST.sha256"), dir.join("MANIFEST.sha256")).unwrap();
    dir.to_path_buf()
}

/// The real split file `name` as JSON.
fn split_json(name: &str) -> Vec<Value> {
    let text = std::fs::read_to_string(real_data().join(format!("R2R/R2R_{name}.json"))).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// Case 1: `reproduce vln --limit` never writes over the committed tables, however the
/// folder is named, and a table says how many episodes each cell holds.
#[test]
fn a_limited_table3_never_replaces_the_committed_one_and_counts_its_episodes() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let work = tmp.path().join("work");
    let results = work.join("results");
    std::fs::create_dir_all(&results).unwrap();
    let committed = results.join("vln_val_unseen.md");
    std::fs::write(&committed, "the committed table\n").unwrap();
    let models = shipped_models();
    let reproduce = |out: &str| {
        vb_cmd(&cache)
            .current_dir(&work)
            .args(["reproduce", "vln", "--limit", "3", "--models", s(&models)])
            .args(["--out", out])
            .output()
            .unwrap()
    };
    for out in [s(&results), "./results", "../work/results", "results/"] {
        let line = assert_one_line_error(&reproduce(out));
        assert!(
            line.contains("--limit 3") && line.contains("--out"),
            "{out}: {line}"
        );
        assert_eq!(
            std::fs::read_to_string(&committed).unwrap(),
            "the committed table\n"
        );
    }
    // Table 1's guard is the same.
    let wm = vb_cmd(&cache)
        .current_dir(&work)
        .args([
            "reproduce",
            "worldmodel",
            "--limit",
            "1",
            "--out-dir",
            "./results",
        ])
        .output()
        .unwrap();
    let line = assert_one_line_error(&wm);
    assert!(line.contains("--limit 1"), "{line}");

    // Elsewhere it is written, and says what it holds.
    assert_ok(&reproduce("quick"));
    let md = std::fs::read_to_string(work.join("quick/vln_val_unseen.md")).unwrap();
    assert!(
        md.starts_with("# Look-ahead planning on the first 3 episodes of R2R val_unseen"),
        "{md}"
    );
    assert!(md.contains("--limit 3"), "{md}");
    let header = md
        .lines()
        .find(|l| l.starts_with("| Observations | Plan steps |"))
        .unwrap();
    let column = header
        .split('|')
        .map(str::trim)
        .position(|c| c == "Episodes")
        .unwrap_or_else(|| panic!("no Episodes column: {header}"));
    let rows: Vec<&str> = md
        .lines()
        .skip_while(|l| *l != header)
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .collect();
    assert_eq!(rows.len(), 17, "{md}");
    for row in rows {
        assert_eq!(
            row.split('|').map(str::trim).nth(column),
            Some("3"),
            "{row}"
        );
    }
}

/// The shipped tokenizer with the ids of "left" and "right" swapped: the same vocabulary
/// size, another tokenizer.
fn swapped_tokenizer() -> Vec<u8> {
    let mut tok = json_file(&shipped_models().join("tokenizer.json"));
    let vocab = &mut tok["model"]["vocab"];
    let (left, right) = (vocab["left"].clone(), vocab["right"].clone());
    assert!(left.is_u64() && right.is_u64() && left != right);
    vocab["left"] = right;
    vocab["right"] = left;
    serde_json::to_vec_pretty(&tok).unwrap()
}

/// Case 2: a tokenizer other than the one the models were trained with is refused.
#[test]
fn a_tokenizer_the_models_were_not_trained_with_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let m = models_with(
        &tmp.path().join("models"),
        &[("tokenizer.json", Some(swapped_tokenizer()))],
    );
    let line = assert_one_line_error(&run_blank(
        &cache,
        &tmp.path().join("r"),
        "1",
        &["--models", s(&m)],
    ));
    assert!(
        line.contains(s(&m.join("tokenizer.json"))) && line.contains("follower.json"),
        "{line}"
    );
    let tok = m.join("tokenizer.json");
    let line = assert_one_line_error(&eval_follower(
        &cache,
        &shipped_models().join("follower.safetensors"),
        &tok,
    ));
    assert!(
        line.contains("tokenizer.json") && line.contains("follower"),
        "{line}"
    );
    let line = assert_one_line_error(&vb(
        &cache,
        &[
            "compat",
            "bench",
            "--model",
            s(&shipped_models().join("compat.safetensors")),
            "--tokenizer",
            s(&tok),
            "--iters",
            "1",
        ],
    ));
    assert!(
        line.contains("tokenizer.json") && line.contains("compat"),
        "{line}"
    );
}

/// Runs `cmd` with umask 022 (through `sh`), keeping its environment.
fn with_umask_022(cmd: &Command) -> Command {
    let mut sh = Command::new("sh");
    sh.arg("-c")
        .arg("umask 022; exec \"$@\"")
        .arg("sh")
        .arg(cmd.get_program())
        .args(cmd.get_args());
    for (k, v) in cmd.get_envs() {
        match v {
            Some(v) => sh.env(k, v),
            None => sh.env_remove(k),
        };
    }
    sh
}

fn mode(p: &Path) -> u32 {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(p)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .permissions()
        .mode()
        & 0o777
}

/// Case 3 and the modes of what training writes: `train agent --resume` refuses a run with
/// another train or validation limit or another tokenizer; every file it writes gets the
/// mode of the umask (0644 under 022), as every other file of the project does.
#[test]
fn a_resumed_training_must_have_every_setting_of_the_interrupted_one() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let out = tmp.path().join("t").join("f.safetensors");
    let tok = tmp.path().join("swapped.json");
    std::fs::write(&tok, swapped_tokenizer()).unwrap();
    let shipped_tok = s(&shipped_models().join("tokenizer.json")).to_string();
    // The interrupted run's flags, with `changed` (flag, value) in place of its own.
    let train = |changed: Option<(&str, &str)>, extra: &[&str]| {
        let mut c = vb_cmd(&cache);
        c.args(["train", "agent", "--batch-size", "2", "--out", s(&out)]);
        let mut flags = vec![
            ("--train-limit", "4"),
            ("--val-limit", "2"),
            ("--tokenizer", shipped_tok.as_str()),
        ];
        if let Some((flag, value)) = changed {
            flags.retain(|(f, _)| *f != flag);
            flags.push((flag, value));
        }
        for (flag, value) in flags {
            c.args([flag, value]);
        }
        c.args(extra);
        c
    };
    // Interrupted once an epoch's resume state is written.
    let mut child = with_umask_022(&train(None, &["--epochs", "50"]))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let info = out.with_extension("resume.json");
    let start = Instant::now();
    while !info.is_file() {
        assert!(child.try_wait().unwrap().is_none(), "training ended early");
        assert!(start.elapsed() < Duration::from_secs(600), "no epoch ended");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let done = json_file(&info)["epochs_done"].as_u64().unwrap();
    let state = out.with_extension(format!("resume-epoch{done}.safetensors"));

    let done = done.to_string();
    let resume = ["--resume", "--epochs", done.as_str()];
    for (changed, named) in [
        (("--train-limit", "5"), "train_limit"),
        (("--val-limit", "3"), "val_limit"),
        (("--tokenizer", s(&tok)), "tokenizer"),
    ] {
        let line = assert_one_line_error(&train(Some(changed), &resume).output().unwrap());
        assert!(
            line.contains("cannot resume") && line.contains(named),
            "{line}"
        );
    }
    for file in [&out, &out.with_extension("json"), &info, &state] {
        assert_eq!(mode(file), 0o644, "{}", file.display());
    }
    // The same settings resume (nothing is left to train at --epochs done).
    assert_ok(&train(None, &resume).output().unwrap());
    assert!(!info.exists());
}

/// Case 4: a follower's settings that are not tensor shapes travel with it: an edited one
/// is refused, and so is a record without their checksum.
#[test]
fn a_follower_with_edited_settings_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let mut cfg = json_file(&shipped_models().join("follower.json"));
    assert!(cfg["net"]["max_tokens"].as_u64().unwrap() > 6);
    cfg["net"]["max_tokens"] = Value::from(6);
    let edited = models_with(
        &tmp.path().join("edited"),
        &[(
            "follower.json",
            Some(serde_json::to_vec_pretty(&cfg).unwrap()),
        )],
    );
    let eval = |m: &Path| {
        eval_follower(
            &cache,
            &m.join("follower.safetensors"),
            &m.join("tokenizer.json"),
        )
    };
    let line = assert_one_line_error(&eval(&edited));
    assert!(
        line.contains("follower.json") && line.contains("net_sha256"),
        "{line}"
    );
    let line = assert_one_line_error(&run_blank(
        &cache,
        &tmp.path().join("r"),
        "1",
        &["--models", s(&edited)],
    ));
    assert!(line.contains("follower.json"), "{line}");

    let mut cfg = json_file(&shipped_models().join("follower.json"));
    assert!(cfg["net_sha256"].is_string(), "the shipped record has one");
    cfg.as_object_mut().unwrap().remove("net_sha256");
    let older = models_with(
        &tmp.path().join("older"),
        &[(
            "follower.json",
            Some(serde_json::to_vec_pretty(&cfg).unwrap()),
        )],
    );
    let line = assert_one_line_error(&eval(&older));
    assert!(
        line.contains("follower.json") && line.contains("no net_sha256"),
        "{line}"
    );
    // The shipped follower passes its own check.
    assert_ok(&eval(&shipped_models()));
}

/// A safetensors file's header as JSON, and its tensor bytes.
fn safetensors_parts(path: &Path) -> (serde_json::Map<String, Value>, Vec<u8>) {
    let bytes = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    (header.as_object().unwrap().clone(), bytes[8 + n..].to_vec())
}

fn safetensors_bytes(header: &serde_json::Map<String, Value>, data: &[u8]) -> Vec<u8> {
    let mut text = serde_json::to_vec(header).unwrap();
    while !text.len().is_multiple_of(8) {
        text.push(b' ');
    }
    let mut out = (text.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(&text);
    out.extend_from_slice(data);
    out
}

/// Case 5: a Structure Generator checkpoint without its void offsets (the older format) is
/// refused, naming the file, instead of predicting with offset 0.
#[test]
fn a_structure_generator_without_its_calibration_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let (mut header, data) = safetensors_parts(&shipped_models().join("structure_gen.safetensors"));
    let meta = header["__metadata__"].as_object_mut().unwrap();
    assert!(meta.remove("structure_gen_void_offsets").is_some());
    let m = models_with(
        &tmp.path().join("models"),
        &[(
            "structure_gen.safetensors",
            Some(safetensors_bytes(&header, &data)),
        )],
    );
    let sg = m.join("structure_gen.safetensors");
    let line = assert_one_line_error(&vb(
        &cache,
        &[
            "worldmodel",
            "bench",
            "--checkpoint",
            s(&sg),
            "--seconds",
            "0.1",
        ],
    ));
    assert!(
        line.contains(s(&sg)) && line.contains("void offset"),
        "{line}"
    );
    let line = assert_one_line_error(&run_pathdreamer(&cache, &m, &tmp.path().join("r")));
    assert!(line.contains(s(&sg)), "{line}");
}

/// The error of a command that said something before it failed: exit code 2, no panic, one
/// `error:` line, the last.
fn last_line_error(out: &Output) -> String {
    let err = stderr(out);
    assert_eq!(out.status.code(), Some(2), "exit code; stderr: {err}");
    assert!(!err.contains("panicked"), "panic: {err}");
    assert_eq!(err.matches("error: ").count(), 1, "{err}");
    let last = err.lines().last().unwrap_or_default();
    assert!(last.starts_with("error: "), "{err}");
    last.to_string()
}

/// `data stats` with no data directory: the per-user cache under `home`, filled from
/// `mirror` when it is not complete.
fn stats_from_cache(home: &Path, mirror: &str) -> Output {
    let work = home.join("work");
    std::fs::create_dir_all(&work).unwrap();
    bin()
        .current_dir(&work)
        .env("XDG_CACHE_HOME", home.join("cache"))
        .env("VLN_BENCH_MIRROR", mirror)
        .args(["data", "stats", "--json"])
        .output()
        .unwrap()
}

/// Case 7: the first-run cache fill checks every file against the compiled-in checksums,
/// not against the mirror's own list.
#[test]
fn the_cache_fill_trusts_only_the_pinned_checksums() {
    let tmp = tempfile::tempdir().unwrap();
    let split = "R2R/R2R_val_unseen.json";
    let mut paths = split_json("val_unseen");
    paths[0]["instructions"][0] = Value::from("Walk out of the room and stop.");
    let edited = serde_json::to_vec(&paths).unwrap();
    let mirror = data_with(&tmp.path().join("mirror"), &[(split, edited.clone())]);
    // The mirror's manifest agrees with its edited file.
    std::fs::remove_file(mirror.join("MANIFEST.sha256")).unwrap();
    let manifest = std::fs::read_to_string(real_data().join("MANIFEST.sha256")).unwrap();
    let agreeing = common::manifest_with(&manifest, split, &edited);
    std::fs::write(mirror.join("MANIFEST.sha256"), agreeing).unwrap();
    let home = tmp.path().join("home1");
    let line = last_line_error(&stats_from_cache(&home, s(&mirror)));
    assert!(line.contains(split) && line.contains("pinned"), "{line}");
    let cache = home.join("cache/vln-bench/data");
    assert!(!cache.join("MANIFEST.sha256").exists());
}

/// Unclear: a cache is complete only when every pinned file is in it, whatever list the
/// mirror carried.
#[test]
fn a_cache_is_complete_only_with_every_pinned_file() {
    let tmp = tempfile::tempdir().unwrap();
    let manifest = std::fs::read_to_string(real_data().join("MANIFEST.sha256")).unwrap();
    // A mirror whose manifest lists one file does not make a complete cache of one file.
    let partial = tmp.path().join("partial");
    let first = manifest.lines().next().unwrap();
    let one = first
        .split_whitespace()
        .nth(1)
        .unwrap()
        .trim_start_matches("./");
    std::fs::create_dir_all(partial.join(one).parent().unwrap()).unwrap();
    std::fs::copy(real_data().join(one), partial.join(one)).unwrap();
    std::fs::write(partial.join("MANIFEST.sha256"), format!("{first}\n")).unwrap();
    let home = tmp.path().join("home2");
    for _ in 0..2 {
        let line = last_line_error(&stats_from_cache(&home, s(&partial)));
        assert!(
            !line.contains("missing data file") && line.contains(s(&partial)),
            "{line}"
        );
    }
    // A cache an older version marked complete after a partial manifest is filled up.
    let home = tmp.path().join("home3");
    let cache = home.join("cache/vln-bench/data");
    let victim = "R2R/R2R_val_seen.json";
    let data = data_with(&cache, &[]);
    std::fs::remove_file(data.join(victim)).unwrap();
    std::fs::remove_file(data.join("MANIFEST.sha256")).unwrap();
    std::fs::write(data.join("MANIFEST.sha256"), format!("{first}\n")).unwrap();
    let out = stats_from_cache(&home, s(&real_data()));
    assert_ok(&out);
    assert!(cache.join(victim).is_file());
    let stats: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(stats["scans"], 90, "{stats}");
}

/// Unclear: `$VLN_BENCH_MIRROR` naming nothing is named, not a `--from` nobody passed.
#[test]
fn a_missing_mirror_is_named_as_the_variable() {
    let tmp = tempfile::tempdir().unwrap();
    let line = last_line_error(&stats_from_cache(
        &tmp.path().join("home4"),
        "/nonexistent/mirror",
    ));
    assert!(
        line.contains("VLN_BENCH_MIRROR") && !line.contains("--from"),
        "{line}"
    );
}

/// Case 8: a run over a built-in split does not resume (or merge) under a data directory
/// whose split file differs.
#[test]
fn a_run_over_a_split_does_not_resume_across_different_data() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let out = tmp.path().join("r");
    assert_ok(&run_blank(&cache, &out, "2", &[]));
    let mut paths = split_json("val_unseen");
    let last = paths.len() - 1;
    paths[last]["instructions"][0] = Value::from("Turn around and stop.");
    let other = data_with(
        &tmp.path().join("data"),
        &[(
            "R2R/R2R_val_unseen.json",
            serde_json::to_vec(&paths).unwrap(),
        )],
    );
    let models = shipped_models();
    let rerun = bin()
        .env("VLN_BENCH_CACHE", &cache)
        .args(["--data-dir", s(&other)])
        .args(["run", "--obs", "blank", "--plan-steps", "1", "--limit", "2"])
        .args(["--models", s(&models), "--out", s(&out)])
        .output()
        .unwrap();
    let line = assert_one_line_error(&rerun);
    assert!(line.contains("split_sha256"), "{line}");
    let merged = bin()
        .args(["--data-dir", s(&other), "merge", s(&out), "--out"])
        .arg(tmp.path().join("m"))
        .output()
        .unwrap();
    let line = assert_one_line_error(&merged);
    assert!(
        line.contains("R2R_val_unseen.json") && line.contains(s(&out)),
        "{line}"
    );
}

/// Unclear: merging a shard that holds fewer episodes than its selection says so.
#[test]
fn merging_an_incomplete_shard_says_how_much_it_holds() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let a = tmp.path().join("a");
    assert_ok(&run_blank(&cache, &a, "6", &["--shard", "1/2"]));
    let journal = a.join("episodes.jsonl");
    let text = std::fs::read_to_string(&journal).unwrap();
    let all = text.lines().count();
    assert!(all >= 2);
    let first: String = text.lines().next().unwrap().to_string() + "\n";
    std::fs::write(&journal, first).unwrap();
    let out = vb(&cache, &["merge", s(&a), "--out", s(&tmp.path().join("m"))]);
    assert_ok(&out);
    let err = stderr(&out);
    assert!(
        err.contains(&format!(
            "{} (shard 1/2) holds 1 of its {all} episodes",
            a.display()
        )),
        "{err}"
    );
}

/// Unclear: a UTF-8 byte-order mark at the start of an episode file or a predictions file
/// is read past.
#[test]
fn a_byte_order_mark_is_read_past() {
    let tmp = tempfile::tempdir().unwrap();
    let paths: Vec<Value> = split_json("val_seen").into_iter().take(2).collect();
    let mut predictions = Vec::new();
    for p in &paths {
        for k in 0..p["instructions"].as_array().unwrap().len() {
            predictions.push(serde_json::json!({
                "instr_id": format!("{}_{k}", p["path_id"]),
                "trajectory": [[p["path"][0], p["heading"], 0.0]],
            }));
        }
    }
    let write = |name: &str, v: &Value, bom: bool| {
        let path = tmp.path().join(name);
        let mut bytes = if bom {
            b"\xEF\xBB\xBF".to_vec()
        } else {
            Vec::new()
        };
        bytes.extend(serde_json::to_vec(v).unwrap());
        std::fs::write(&path, bytes).unwrap();
        path
    };
    let eval = |episodes: &Path, preds: &Path| {
        bin()
            .args(["--data-dir", s(&real_data()), "eval", "--split"])
            .args([episodes, preds])
            .output()
            .unwrap()
    };
    let plain = eval(
        &write("episodes.json", &Value::from(paths.clone()), false),
        &write("preds.json", &Value::from(predictions.clone()), false),
    );
    assert_ok(&plain);
    let marked = eval(
        &write("episodes_bom.json", &Value::from(paths), true),
        &write("preds_bom.json", &Value::from(predictions), true),
    );
    assert_ok(&marked);
    assert_eq!(stdout(&marked), stdout(&plain));
}

/// Whether this process runs as root (which writes into read-only folders).
fn is_root(tmp: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    let probe = tmp.join("owner");
    std::fs::write(&probe, "").unwrap();
    std::fs::metadata(&probe).unwrap().uid() == 0
}

/// Unclear: training into a folder where nothing can be written fails before any work.
#[test]
fn training_into_an_unwritable_folder_fails_before_training() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let dir = if is_root(tmp.path()) && Path::new("/sys/kernel").is_dir() {
        // Even root cannot create files in sysfs.
        PathBuf::from("/sys/kernel")
    } else {
        use std::os::unix::fs::PermissionsExt;
        let d = tmp.path().join("read-only");
        std::fs::create_dir(&d).unwrap();
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o555)).unwrap();
        d
    };
    let out = |name: &str| dir.join(name).to_str().unwrap().to_string();
    let sg = shipped_models().join("structure_gen.safetensors");
    let tok = shipped_models().join("tokenizer.json");
    let ensemble = shipped_models().join("compat.safetensors");
    let cases: Vec<Vec<String>> = vec![
        vec!["train", "tokenizer", "--out", &out("t.json")],
        vec![
            "train",
            "agent",
            "--train-limit",
            "2",
            "--val-limit",
            "1",
            "--epochs",
            "1",
            "--tokenizer",
            s(&tok),
            "--out",
            &out("f.safetensors"),
        ],
        vec![
            "train",
            "compat",
            "--limit",
            "2",
            "--epochs",
            "1",
            "--tokenizer",
            s(&tok),
            "--out",
            &out("c.safetensors"),
        ],
        vec![
            "train",
            "structure-gen",
            "--tf-steps",
            "1",
            "--rec-steps",
            "0",
            "--no-eval",
            "--out",
            &out("s.safetensors"),
        ],
        vec![
            "train",
            "view-gen",
            "--tf-walks",
            "1",
            "--rec-walks",
            "1",
            "--no-eval",
            "--checkpoint",
            s(&sg),
            "--out",
            &out("v.safetensors"),
        ],
        vec![
            "train",
            "compat-match",
            "--ensemble",
            s(&ensemble),
            "--tokenizer",
            s(&tok),
            "--out",
            &out("m.safetensors"),
        ],
    ]
    .into_iter()
    .map(|v| v.into_iter().map(String::from).collect())
    .collect();
    for args in &cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let line = assert_one_line_error(&vb(&cache, &args));
        assert!(line.contains(s(&dir)), "{args:?}: {line}");
    }
}

/// Unclear: with `RUST_BACKTRACE=1` an error stays one line, the backtrace below it.
#[test]
fn a_backtrace_goes_below_the_one_line_error() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let weights = shipped_models().join("structure_gen.safetensors");
    let (mut header, data) = safetensors_parts(&weights);
    // One weight's shape reversed: the same bytes, a shape the network does not take.
    let name = header
        .iter()
        .find(|(k, v)| {
            let shape: Vec<&Value> = v["shape"].as_array().into_iter().flatten().collect();
            *k != "__metadata__" && shape.len() > 1 && shape.iter().rev().ne(shape.iter())
        })
        .map(|(k, _)| k.clone())
        .unwrap();
    header[&name]["shape"].as_array_mut().unwrap().reverse();
    let bad = tmp.path().join("structure_gen.safetensors");
    std::fs::write(&bad, safetensors_bytes(&header, &data)).unwrap();
    std::fs::copy(weights.with_extension("json"), bad.with_extension("json")).unwrap();
    let bench = |backtrace: bool| {
        let mut c = vb_cmd(&cache);
        if backtrace {
            c.env("RUST_BACKTRACE", "1");
        } else {
            c.env_remove("RUST_BACKTRACE")
                .env_remove("RUST_LIB_BACKTRACE");
        }
        c.args([
            "worldmodel",
            "bench",
            "--checkpoint",
            s(&bad),
            "--seconds",
            "0.1",
        ])
        .output()
        .unwrap()
    };
    let line = assert_one_line_error(&bench(false));
    assert!(line.contains(s(&bad)) && line.contains("shape"), "{line}");
    let out = bench(true);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert_eq!(err.lines().next(), Some(line.as_str()), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

/// Unclear: `render --path` is capped.
#[test]
fn a_render_path_is_capped() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let p = &split_json("val_seen")[0];
    let scan = p["scan"].as_str().unwrap();
    let v = p["path"][0].as_str().unwrap();
    let long = vec![v; 1000].join(",");
    let png = tmp.path().join("long.png");
    let line = assert_one_line_error(&vb(
        &cache,
        &[
            "render",
            "--scan",
            scan,
            "--path",
            &long,
            "--width",
            "16",
            "--out",
            s(&png),
        ],
    ));
    assert!(line.contains("--path") && line.contains("1000"), "{line}");
    assert!(!png.exists());
}

/// Unclear: `--models FILE` and `--data-dir FILE` say it is a file, not that it is missing.
#[test]
fn a_file_given_for_a_folder_is_called_a_file() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let file = tmp.path().join("a_file");
    std::fs::write(&file, "").unwrap();
    let line = assert_one_line_error(&run_blank(
        &cache,
        &tmp.path().join("r"),
        "1",
        &["--models", s(&file)],
    ));
    assert!(
        line.contains(s(&file)) && line.contains("is a file"),
        "{line}"
    );
    let line = assert_one_line_error(
        &bin()
            .args(["--data-dir", s(&file), "data", "stats"])
            .output()
            .unwrap(),
    );
    assert!(
        line.contains(s(&file)) && line.contains("is a file"),
        "{line}"
    );
}

/// Unclear: `regress` checks for its tables before running anything, and leaves no
/// scratch directory behind.
#[test]
fn regress_without_its_tables_fails_at_once_and_leaves_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let scratch = tmp.path().join("tmp");
    std::fs::create_dir(&scratch).unwrap();
    let tables = tmp.path().join("tables");
    std::fs::create_dir(&tables).unwrap();
    let out = vb_cmd(&tmp.path().join("cache"))
        .env("TMPDIR", &scratch)
        .args([
            "regress",
            "--dir",
            s(&tables),
            "--models",
            s(&shipped_models()),
        ])
        .output()
        .unwrap();
    let line = assert_one_line_error(&out);
    assert!(
        line.contains(s(&tables.join("repeated-h1.csv"))) && line.contains("--update"),
        "{line}"
    );
    let left: Vec<_> = std::fs::read_dir(&scratch).unwrap().collect();
    assert!(left.is_empty(), "{left:?}");
}

/// Unclear: Pathdreamer without a View Generator says it imagines the structure alone.
#[test]
fn pathdreamer_without_a_view_generator_says_so() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let m = models_with(
        &tmp.path().join("models"),
        &[("view_gen.safetensors", None), ("view_gen.json", None)],
    );
    let out = run_pathdreamer(&cache, &m, &tmp.path().join("r"));
    assert_ok(&out);
    let err = stderr(&out);
    assert!(
        err.contains("note: no View Generator in") && err.contains("structure alone"),
        "{err}"
    );
}

/// Unclear: `eval --split S RUN_DIR` of a run made on other episodes is refused.
#[test]
fn eval_refuses_a_run_made_on_other_episodes() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    // A variant of val_unseen's first path: the same ids, a shorter gold path.
    let mut first = split_json("val_unseen").swap_remove(0);
    let gold = first["path"].as_array_mut().unwrap();
    gold.pop();
    let file = tmp.path().join("variant.json");
    std::fs::write(&file, serde_json::to_vec(&vec![first]).unwrap()).unwrap();
    let run = tmp.path().join("r");
    assert_ok(&run_blank(&cache, &run, "1", &["--split", s(&file)]));
    // --allow-missing: the run holds one path of the split's; scored as a subset.
    let eval = |split: &str| {
        bin()
            .args([
                "--data-dir",
                s(&real_data()),
                "eval",
                "--allow-missing",
                "--split",
                split,
            ])
            .arg(&run)
            .output()
            .unwrap()
    };
    let line = assert_one_line_error(&eval("val_unseen"));
    assert!(
        line.contains(s(&run)) && line.contains(s(&file)) && line.contains("val_unseen"),
        "{line}"
    );
    assert_ok(&eval(s(&file)));
}
