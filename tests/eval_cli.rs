//! `vln-bench eval`: agreement with an independent implementation on the real data, the
//! gold-path numbers, and a one-line error with exit code 2 for every kind of bad input.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use common::{assert_one_line_error, real_data, run, stdout};
use r2r::connectivity::load_graphs;
use r2r::{DataDir, Dataset, NavGraph, Split};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};

fn path_str(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

/// Trajectories of every kind the official evaluation sees: random walks, early stops,
/// gold prefixes, overshoots, turning in place, shortest paths elsewhere.
fn random_predictions(
    dataset: &Dataset,
    graphs: &BTreeMap<String, NavGraph>,
    seed: u64,
    every: usize,
) -> Vec<Value> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for (i, ep) in dataset.episodes().enumerate() {
        if i % every != 0 {
            continue;
        }
        let g = &graphs[&ep.path.scan];
        let gold: Vec<u32> = ep.path.path.iter().map(|v| g.node(v).unwrap()).collect();
        let mut nodes: Vec<u32> = match rng.random_range(0..6) {
            0 => vec![gold[0]],
            1 => gold[..rng.random_range(1..=gold.len())].to_vec(),
            2 => gold.clone(),
            3 => {
                let target = rng.random_range(0..g.len() as u32);
                g.shortest_path(gold[0], target)
            }
            _ => {
                let mut prefix = gold[..rng.random_range(1..=gold.len())].to_vec();
                for _ in 0..rng.random_range(0..8) {
                    let here = *prefix.last().unwrap();
                    let nb = g.neighbors(here);
                    if nb.is_empty() {
                        break;
                    }
                    prefix.push(nb[rng.random_range(0..nb.len())]);
                }
                prefix
            }
        };
        if nodes.is_empty() {
            nodes.push(gold[0]);
        }
        let mut traj = Vec::new();
        for n in nodes {
            // Sometimes turn in place: the same viewpoint twice with different headings.
            let repeats = if rng.random_bool(0.2) { 2 } else { 1 };
            for _ in 0..repeats {
                traj.push(json!([
                    g.id(n),
                    rng.random_range(0.0..std::f64::consts::TAU),
                    0.0
                ]));
            }
        }
        out.push(json!({"instr_id": ep.instr_id(), "trajectory": traj}));
    }
    out
}

fn parse_csv(text: &str) -> BTreeMap<String, Vec<f64>> {
    text.lines()
        .skip(1)
        .filter(|l| !l.is_empty() && !l.starts_with("summary "))
        .map(|l| {
            let mut cols = l.split(',');
            let id = cols.next().unwrap().to_string();
            (id, cols.map(|c| c.parse::<f64>().unwrap()).collect())
        })
        .collect()
}

#[test]
fn eval_agrees_with_an_independent_implementation_on_real_data() {
    let data_root = real_data();
    let data = DataDir::open(&data_root).expect("real data (set VLN_BENCH_DATA)");
    let tmp = tempfile::tempdir().unwrap();
    for (split, every) in [
        (Split::Train, 7),
        (Split::ValSeen, 1),
        (Split::ValUnseen, 1),
    ] {
        let dataset = Dataset::load(&data, split).unwrap();
        let graphs = load_graphs(&data, &dataset.scans()).unwrap();
        let preds = random_predictions(&dataset, &graphs, 17 + split as u64, every);
        let pred_file = tmp.path().join(format!("{split}.json"));
        std::fs::write(&pred_file, serde_json::to_vec(&preds).unwrap()).unwrap();
        let csv_file = tmp.path().join(format!("{split}.csv"));
        let mut args = vec![
            "--data-dir",
            path_str(&data_root),
            "eval",
            "--split",
            split.name(),
            path_str(&pred_file),
            "--per-episode",
            path_str(&csv_file),
        ];
        if every > 1 {
            args.push("--allow-missing");
        }
        let out = run(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let ours: Value = serde_json::from_str(&stdout(&out)).unwrap();
        let reference = std::process::Command::new("python3")
            .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/reference_eval.py"))
            .args([path_str(&data_root), split.name(), path_str(&pred_file)])
            .output()
            .expect("python3 runs the reference implementation");
        assert!(reference.status.success());
        let ref_text = stdout(&reference);
        let ref_rows = parse_csv(&ref_text);
        let our_rows = parse_csv(&std::fs::read_to_string(&csv_file).unwrap());
        assert_eq!(ref_rows.len(), preds.len());
        assert_eq!(our_rows.len(), preds.len());
        for (id, r) in &ref_rows {
            let o = &our_rows[id];
            for (k, (a, b)) in o.iter().zip(r).enumerate() {
                assert!((a - b).abs() <= 1e-9, "{split} {id} column {k}: {a} vs {b}");
            }
        }
        let ref_summary: Value = serde_json::from_str(
            ref_text
                .lines()
                .find_map(|l| l.strip_prefix("summary "))
                .unwrap(),
        )
        .unwrap();
        // The keys, in the order printed.
        let printed = stdout(&out);
        let mut keys: Vec<&String> = ours.as_object().unwrap().keys().collect();
        keys.sort_by_key(|k| printed.find(&format!("\"{k}\"")).unwrap());
        assert_eq!(
            keys,
            [
                "episodes",
                "nav_error",
                "oracle_error",
                "success_rate",
                "oracle_success_rate",
                "spl",
                "length",
                "ndtw",
                "sdtw",
                "cls"
            ]
        );
        for k in keys {
            let (a, b) = (ours[k].as_f64().unwrap(), ref_summary[k].as_f64().unwrap());
            assert!((a - b).abs() <= 1e-9, "{split} {k}: {a} vs {b}");
        }
    }
}

fn gold_predictions(dataset: &Dataset) -> Vec<Value> {
    dataset
        .episodes()
        .map(|ep| {
            let traj: Vec<Value> = ep
                .path
                .path
                .iter()
                .map(|v| json!([v, ep.path.heading, 0.0]))
                .collect();
            json!({"instr_id": ep.instr_id(), "trajectory": traj})
        })
        .collect()
}

/// Writes the predictions of a split.
type Maker = fn(&Dataset) -> Vec<Value>;

/// The real data's root and, in a temporary folder, one predictions file of val_unseen per
/// `(name, maker)`.
fn val_unseen_files(
    makers: &[(&str, Maker)],
) -> (
    std::path::PathBuf,
    tempfile::TempDir,
    Vec<std::path::PathBuf>,
) {
    let data_root = real_data();
    let data = DataDir::open(&data_root).unwrap();
    let dataset = Dataset::load(&data, Split::ValUnseen).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let files = makers
        .iter()
        .map(|(name, make)| {
            let f = tmp.path().join(name);
            std::fs::write(&f, serde_json::to_vec(&make(&dataset)).unwrap()).unwrap();
            f
        })
        .collect();
    (data_root, tmp, files)
}

#[test]
fn gold_paths_on_val_unseen_score_perfectly() {
    let (data_root, _tmp, files) = val_unseen_files(&[("gold.json", gold_predictions)]);
    let f = files[0].as_path();
    let out = run(&[
        "--data-dir",
        path_str(&data_root),
        "eval",
        "--split",
        "val_unseen",
        path_str(f),
    ]);
    assert!(out.status.success());
    let v: Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(v["episodes"], 2349);
    assert_eq!(v["success_rate"], 1.0);
    assert_eq!(v["ndtw"], 1.0);
    assert_eq!(v["cls"], 1.0);
    assert!(
        (v["spl"].as_f64().unwrap() - 0.99843646).abs() < 1e-8,
        "{v}"
    );
    let md = run(&[
        "--data-dir",
        path_str(&data_root),
        "eval",
        "--split",
        "val_unseen",
        path_str(f),
        "--format",
        "md",
    ]);
    let text = stdout(&md);
    assert!(
        text.contains("| gold | 2349 |") && text.contains("| 99.8 |"),
        "{text}"
    );
}

/// A synthetic world and a valid gold submission for its val_seen split.
struct World {
    dir: tempfile::TempDir,
    preds: Vec<Value>,
}

impl World {
    fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        r2r::synthetic::write(dir.path(), 5).unwrap();
        let data = DataDir::open(dir.path()).unwrap();
        let preds = gold_predictions(&Dataset::load(&data, Split::ValSeen).unwrap());
        World { dir, preds }
    }

    fn data(&self) -> &str {
        path_str(self.dir.path())
    }

    /// Runs eval on `text` as the predictions file.
    fn eval_text(&self, text: &str, extra: &[&str]) -> std::process::Output {
        let f = self.dir.path().join("preds.json");
        std::fs::write(&f, text).unwrap();
        let mut args = vec!["--data-dir", self.data(), "eval", "--split", "val_seen"];
        args.push(path_str(&f));
        args.extend(extra);
        run(&args)
    }

    /// Runs eval on val_seen with the predictions file `f`.
    fn eval_file(&self, f: &Path) -> std::process::Output {
        run(&[
            "--data-dir",
            self.data(),
            "eval",
            "--split",
            "val_seen",
            path_str(f),
        ])
    }

    /// Runs eval on val_seen with `f` and `--baseline baseline`.
    fn eval_against(&self, f: &Path, baseline: &Path, extra: &[&str]) -> std::process::Output {
        let mut args = vec!["--data-dir", self.data(), "eval", "--split", "val_seen"];
        args.extend([path_str(f), "--baseline", path_str(baseline)]);
        args.extend(extra);
        run(&args)
    }

    fn eval(&self, preds: &[Value]) -> std::process::Output {
        self.eval_text(&serde_json::to_string(preds).unwrap(), &[])
    }

    fn graph(&self) -> NavGraph {
        let data = DataDir::open(self.dir.path()).unwrap();
        r2r::connectivity::load_graph(&data, "synthA").unwrap()
    }
}

#[test]
fn synthetic_gold_submission_scores_perfectly() {
    let w = World::new();
    let out = w.eval(&w.preds);
    let v = ok_json(&out);
    assert_eq!(v["success_rate"], 1.0);
    assert_eq!(v["spl"], 1.0);
    assert_eq!(v["episodes"], 12);
}

/// The JSON a successful run printed.
fn ok_json(out: &std::process::Output) -> Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(&stdout(out)).unwrap()
}

fn expect_error(out: &std::process::Output, needles: &[&str]) {
    let line = assert_one_line_error(out);
    for n in needles {
        assert!(line.contains(n), "{line:?} should mention {n:?}");
    }
}

#[test]
fn not_json_is_an_error() {
    let w = World::new();
    expect_error(
        &w.eval_text("[{\"instr_id\": ", &[]),
        &["preds.json", "not JSON"],
    );
}

#[test]
fn not_a_list_is_an_error() {
    let w = World::new();
    expect_error(
        &w.eval_text("{\"instr_id\": \"1_0\"}", &[]),
        &["expected a JSON list", "an object"],
    );
}

#[test]
fn unknown_instr_id_is_an_error() {
    let w = World::new();
    let mut p = w.preds.clone();
    p[3]["instr_id"] = json!("999999_0");
    expect_error(&w.eval(&p), &["entry 3", "unknown instr_id 999999_0"]);
}

#[test]
fn duplicate_instr_id_is_an_error() {
    let w = World::new();
    let mut p = w.preds.clone();
    let dup = p[2].clone();
    p.push(dup);
    let id = p[2]["instr_id"].as_str().unwrap().to_string();
    expect_error(&w.eval(&p), &["duplicate instr_id", &id]);
}

#[test]
fn missing_instr_ids_are_an_error_unless_allowed() {
    let w = World::new();
    let p = &w.preds[1..];
    let first = w.preds[0]["instr_id"].as_str().unwrap().to_string();
    expect_error(&w.eval(p), &["1 of the 12", &first, "--allow-missing"]);
    let out = w.eval_text(&serde_json::to_string(p).unwrap(), &["--allow-missing"]);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("1 of 12 instructions"));
    let v: Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(v["episodes"], 11);
    // A subset of none is not a table of zeros.
    let out = w.eval_text("[]", &["--allow-missing"]);
    let line = assert_one_line_error(&out);
    assert!(line.contains("no trajectory to score"), "{line}");
}

#[test]
fn empty_trajectory_is_an_error() {
    let w = World::new();
    let mut p = w.preds.clone();
    p[0]["trajectory"] = json!([]);
    expect_error(&w.eval(&p), &["entry 0", "trajectory is empty"]);
}

#[test]
fn wrong_start_is_an_error() {
    let w = World::new();
    let mut p = w.preds.clone();
    let second = p[0]["trajectory"][1].clone();
    p[0]["trajectory"] = json!([second]);
    expect_error(
        &w.eval(&p),
        &["entry 0", "starts at", "the episode starts at"],
    );
}

#[test]
fn malformed_entries_are_errors() {
    let w = World::new();
    for (bad, needle) in [
        (json!(["abc", 0.0]), "list of 2 items"),
        (json!("abc"), "found a string"),
        (json!([1, 0.0, 0.0]), "viewpoint must be a string"),
        (json!(["abc", "north", 0.0]), "heading must be a number"),
        (json!({"viewpoint": "abc"}), "found an object"),
    ] {
        let mut p = w.preds.clone();
        p[1]["trajectory"][0] = bad;
        expect_error(&w.eval(&p), &["entry 1", "step 0", needle]);
    }
    let mut p = w.preds.clone();
    p[1] = json!({"instr_id": p[1]["instr_id"].clone()});
    expect_error(&w.eval(&p), &["entry 1", "has no trajectory"]);
    let mut p = w.preds.clone();
    p[1] = json!({"instr_id": 7, "trajectory": []});
    expect_error(&w.eval(&p), &["entry 1", "instr_id must be a string"]);
}

#[test]
fn a_move_between_non_adjacent_viewpoints_is_an_error() {
    let w = World::new();
    let g = w.graph();
    let mut p = w.preds.clone();
    let start = p[0]["trajectory"][0][0].as_str().unwrap().to_string();
    let s = g.node(&start).unwrap();
    let far = (0..g.len() as u32)
        .find(|&n| n != s && !g.is_adjacent(s, n))
        .unwrap();
    p[0]["trajectory"] = json!([[start, 0.0, 0.0], [g.id(far), 0.0, 0.0]]);
    expect_error(&w.eval(&p), &["entry 0", "not adjacent", g.id(far)]);
}

#[test]
fn unknown_viewpoints_are_errors() {
    let w = World::new();
    let mut p = w.preds.clone();
    p[0]["trajectory"][1][0] = json!("0123456789abcdef0123456789abcdef");
    expect_error(
        &w.eval(&p),
        &[
            "entry 0",
            "step 1",
            "0123456789abcdef0123456789abcdef",
            "not a viewpoint",
        ],
    );
}

#[test]
fn non_finite_headings_are_errors() {
    let w = World::new();
    let mut p = w.preds.clone();
    p[2]["trajectory"][1][1] = json!("MARK");
    let text = serde_json::to_string(&p).unwrap();
    let id = w.preds[2]["instr_id"].as_str().unwrap();
    // Python's json module writes NaN and Infinity as bare words.
    for word in ["NaN", "Infinity", "-Infinity"] {
        let out = w.eval_text(&text.replace("\"MARK\"", word), &[]);
        expect_error(
            &out,
            &["entry 2", id, "step 1", "heading is", word, "finite"],
        );
    }
    // A number too large for a double is infinite too.
    let out = w.eval_text(&text.replace("\"MARK\"", "1e999"), &[]);
    expect_error(&out, &["entry 2", "step 1"]);
}

#[test]
fn unknown_split_is_an_error() {
    let w = World::new();
    let f = w.dir.path().join("p.json");
    std::fs::write(&f, "[]").unwrap();
    let out = run(&[
        "--data-dir",
        w.data(),
        "eval",
        "--split",
        "val_unknown",
        path_str(&f),
    ]);
    expect_error(&out, &["unknown split \"val_unknown\"", "val_unseen"]);
}

#[test]
fn test_split_cannot_be_scored() {
    let w = World::new();
    let f = w.dir.path().join("p.json");
    std::fs::write(&f, "[]").unwrap();
    let out = run(&[
        "--data-dir",
        w.data(),
        "eval",
        "--split",
        "test",
        path_str(&f),
    ]);
    expect_error(&out, &["test split has no gold paths", "leaderboard"]);
}

#[test]
fn missing_or_unreadable_predictions_file_is_an_error() {
    let w = World::new();
    let out = run(&[
        "--data-dir",
        w.data(),
        "eval",
        "--split",
        "val_seen",
        "/nonexistent/p.json",
    ]);
    expect_error(&out, &["/nonexistent/p.json", "does not exist"]);
    // A directory is read as a run directory, which needs a journal.
    let out = run(&[
        "--data-dir",
        w.data(),
        "eval",
        "--split",
        "val_seen",
        w.data(),
    ]);
    expect_error(
        &out,
        &[w.data(), "without episodes.jsonl", "not a run directory"],
    );
}

#[test]
fn missing_data_is_an_error_that_says_how_to_get_it() {
    let out = run(&[
        "--data-dir",
        "/nonexistent/data",
        "eval",
        "--split",
        "val_seen",
        "p.json",
    ]);
    expect_error(&out, &["/nonexistent/data", "does not exist", "data fetch"]);
    let w = World::new();
    std::fs::remove_file(w.dir.path().join("R2R/R2R_val_seen.json")).unwrap();
    let f = w.dir.path().join("p.json");
    std::fs::write(&f, "[]").unwrap();
    let out = w.eval_file(&f);
    expect_error(
        &out,
        &["missing data file", "R2R_val_seen.json", "data fetch"],
    );
    let w = World::new();
    std::fs::remove_file(w.dir.path().join("connectivity/synthA_connectivity.json")).unwrap();
    let out = w.eval_file(&f);
    expect_error(&out, &["missing data file", "synthA_connectivity.json"]);
    let w = World::new();
    std::fs::write(
        w.dir.path().join("connectivity/synthA_connectivity.json"),
        "[{",
    )
    .unwrap();
    let out = w.eval_file(&f);
    expect_error(&out, &["synthA_connectivity.json", "not valid"]);
}

#[test]
fn per_episode_csv_has_the_documented_header() {
    let w = World::new();
    let f = w.dir.path().join("preds.json");
    std::fs::write(&f, serde_json::to_string(&w.preds).unwrap()).unwrap();
    let csv = w.dir.path().join("out.csv");
    let out = run(&[
        "--data-dir",
        w.data(),
        "eval",
        "--split",
        "val_seen",
        path_str(&f),
        "--per-episode",
        path_str(&csv),
    ]);
    assert!(out.status.success());
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(
        text.lines().next().unwrap(),
        "instr_id,nav_error,oracle_error,success,oracle_success,spl,length,ndtw,sdtw,cls"
    );
    assert_eq!(text.lines().count(), 13);
}

#[test]
fn nonsense_flags_are_one_line_errors() {
    for (args, needle) in [
        (vec!["eval", "--split", "val_seen"], "<PREDICTIONS|RUN_DIR>"),
        (
            vec!["eval", "--split", "val_seen", "p.json", "--format", "xml"],
            "'xml'",
        ),
        (vec!["frobnicate"], "'frobnicate'"),
        (vec!["eval", "--bogus"], "'--bogus'"),
    ] {
        let line = assert_one_line_error(&run(&args));
        assert!(line.contains(needle), "{line:?} should name {needle}");
    }
    let help = run(&["eval", "--help"]);
    assert!(help.status.success() && stdout(&help).contains("--per-episode"));
}

/// Every trajectory stops where it starts: the gold trajectories' first steps.
fn stop_predictions(dataset: &Dataset) -> Vec<Value> {
    gold_predictions(dataset)
        .into_iter()
        .map(|mut p| {
            p["trajectory"] = json!([p["trajectory"][0].clone()]);
            p
        })
        .collect()
}

#[test]
fn a_baseline_gets_paired_differences_on_real_data() {
    let (data_root, _tmp, files) = val_unseen_files(&[
        ("gold.json", gold_predictions),
        ("stop.json", stop_predictions),
    ]);
    let (gold, stop) = (&files[0], &files[1]);
    let eval = |extra: &[&str]| {
        let mut args = vec![
            "--data-dir",
            path_str(&data_root),
            "eval",
            "--split",
            "val_unseen",
            path_str(gold),
            "--baseline",
            path_str(stop),
        ];
        args.extend(extra);
        run(&args)
    };
    let out = eval(&[]);
    let v = ok_json(&out);
    // The plain summary's keys stay where they were.
    assert_eq!(v["success_rate"], 1.0);
    let p = &v["paired"];
    assert_eq!(p["instructions"], 2349);
    assert_eq!(p["paths"], 783);
    let base_sr = p["baseline"]["success_rate"].as_f64().unwrap();
    assert!(base_sr < 0.05, "stopping at the start rarely succeeds: {p}");
    let d = &p["difference"]["success_rate"];
    let value = d["value"].as_f64().unwrap();
    assert!((value - (1.0 - base_sr)).abs() < 1e-12, "{d}");
    let (lo, hi) = (d["ci"][0].as_f64().unwrap(), d["ci"][1].as_f64().unwrap());
    assert!(lo <= value && value <= hi && hi - lo < 0.05, "{d}");
    // Gold paths are never longer than the path walked to the goal: SPL rises as much.
    assert!(
        p["difference"]["spl"]["value"].as_f64().unwrap() > 0.9,
        "{p}"
    );
    let md = stdout(&eval(&["--format", "md"]));
    assert!(md.contains("| success_rate | 100.0 |"), "{md}");
    // The columns are headed by the files' stems, as the summary's row is.
    assert!(md.contains("| gold | 2349 |"), "{md}");
    assert!(
        md.contains("| Metric | gold | stop | Difference | 95% CI |"),
        "{md}"
    );
}

#[test]
fn a_run_directory_is_read_like_a_leaderboard_file_and_pairs_must_match() {
    let w = World::new();
    // A run directory whose journal holds the gold trajectories, one record per line.
    let dir = w.dir.path().join("run");
    std::fs::create_dir(&dir).unwrap();
    let lines: String = w
        .preds
        .iter()
        .map(|p| {
            let mut r = p.clone();
            r["decisions"] = json!([]);
            format!("{r}\n")
        })
        .collect();
    // A journal can hold an instruction twice (two processes planning into one directory at
    // once); the first record counts, as when a run resumes.
    let again = format!(
        "{}\n",
        json!({"instr_id": w.preds[0]["instr_id"], "trajectory": [], "decisions": []})
    );
    std::fs::write(dir.join("episodes.jsonl"), lines + &again).unwrap();
    let out = w.eval_file(&dir);
    let v = ok_json(&out);
    assert_eq!(
        (v["episodes"].clone(), v["success_rate"].clone()),
        (json!(12), json!(1.0))
    );
    // Its journal named instead of the directory reads the same run (it is JSON Lines, not
    // a leaderboard file).
    let out = w.eval_file(&dir.join("episodes.jsonl"));
    assert_eq!(ok_json(&out), v);
    // Compared with itself: every difference is 0, its interval too.
    let out = w.eval_against(&dir, &dir, &[]);
    let v: Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(
        v["paired"]["difference"]["success_rate"],
        json!({"value": 0.0, "ci": [0.0, 0.0]})
    );
    // A baseline without one of the instructions is refused, naming it.
    let fewer = w.dir.path().join("fewer.json");
    std::fs::write(&fewer, serde_json::to_vec(&w.preds[1..]).unwrap()).unwrap();
    let first = w.preds[0]["instr_id"].as_str().unwrap();
    let out = w.eval_against(&dir, &fewer, &["--allow-missing"]);
    expect_error(
        &out,
        &[
            "fewer.json has no trajectory for",
            first,
            "same instructions",
        ],
    );
}

/// Runs `eval --split val_unseen` on the real data with `args` after the split.
fn eval_val_unseen(data_root: &Path, args: &[&str]) -> std::process::Output {
    let mut all = vec![
        "--data-dir",
        path_str(data_root),
        "eval",
        "--split",
        "val_unseen",
    ];
    all.extend(args);
    run(&all)
}

/// Random val_unseen predictions of the real data, with three entries broken in three
/// different ways: a start elsewhere (the NaviLLM val_seen case), an unknown viewpoint, and a
/// step that is not a step. Returns the file, the same file without those three, and their
/// instr_ids.
fn three_invalid(tmp: &Path) -> (std::path::PathBuf, std::path::PathBuf, Vec<String>) {
    let data = DataDir::open(real_data()).unwrap();
    let dataset = Dataset::load(&data, Split::ValUnseen).unwrap();
    let graphs = load_graphs(&data, &dataset.scans()).unwrap();
    let mut preds = random_predictions(&dataset, &graphs, 54, 1);
    let (a, b, c) = (17, 400, 2000);
    let id = |p: &Value| p["instr_id"].as_str().unwrap().to_string();
    let ids = vec![id(&preds[a]), id(&preds[b]), id(&preds[c])];
    // Starts at a neighbour of the episode's start.
    let ep = dataset.episode(&ids[0]).unwrap();
    let g = &graphs[&ep.path.scan];
    let start = g.node(&ep.path.path[0]).unwrap();
    let elsewhere = g.id(g.neighbors(start)[0]).to_string();
    preds[a]["trajectory"] = json!([[elsewhere, 0.0, 0.0]]);
    preds[b]["trajectory"].as_array_mut().unwrap().push(json!([
        "0123456789abcdef0123456789abcdef",
        0.0,
        0.0
    ]));
    preds[c]["trajectory"][0] = json!({"viewpoint": "x"});
    let bad = tmp.join("three_invalid.json");
    std::fs::write(&bad, serde_json::to_vec(&preds).unwrap()).unwrap();
    let kept: Vec<&Value> = preds
        .iter()
        .enumerate()
        .filter(|(i, _)| ![a, b, c].contains(i))
        .map(|(_, p)| p)
        .collect();
    let removed = tmp.join("three_removed.json");
    std::fs::write(&removed, serde_json::to_vec(&kept).unwrap()).unwrap();
    (bad, removed, ids)
}

#[test]
fn every_invalid_entry_is_listed_and_skip_invalid_scores_the_rest() {
    let data_root = real_data();
    let tmp = tempfile::tempdir().unwrap();
    let (bad, removed, ids) = three_invalid(tmp.path());
    // Without the flag: exit 2, the count, then one line for each, in file order.
    let out = eval_val_unseen(&data_root, &[path_str(&bad)]);
    assert_eq!(out.status.code(), Some(2), "{}", common::stderr(&out));
    let err = common::stderr(&out);
    assert!(!err.contains("panicked"), "{err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 4, "{err}");
    assert!(
        lines[0].starts_with("error: ") && lines[0].contains("3 of 2349 entries are invalid"),
        "{err}"
    );
    for (line, (entry, (id, what))) in
        lines[1..]
            .iter()
            .zip(
                [17, 400, 2000].iter().zip(ids.iter().zip([
                    "starts at",
                    "not a viewpoint",
                    "found an object",
                ])),
            )
    {
        assert!(
            line.starts_with("  ")
                && line.contains(&format!("entry {entry} "))
                && line.contains(id.as_str())
                && line.contains(what),
            "{line}"
        );
    }
    // With it: the metrics of the file without the three, and the three named.
    let skipped = eval_val_unseen(&data_root, &[path_str(&bad), "--skip-invalid"]);
    let mut got = ok_json(&skipped);
    let err = common::stderr(&skipped);
    assert!(err.contains("skipped 3 invalid entries"), "{err}");
    for id in &ids {
        assert!(err.contains(id.as_str()), "{err}");
    }
    let listed: Vec<&str> = got["skipped"]["entries"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["instr_id"].as_str().unwrap())
        .collect();
    assert_eq!(listed, ids.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(got["skipped"]["count"], 3);
    got.as_object_mut().unwrap().remove("skipped");
    let want = ok_json(&eval_val_unseen(
        &data_root,
        &[path_str(&removed), "--allow-missing"],
    ));
    assert_eq!(got, want);
    assert_eq!(want["episodes"], 2346);
}

#[test]
fn more_than_ten_invalid_entries_end_with_how_many_more() {
    let w = World::new();
    let mut p = w.preds.clone();
    for e in p.iter_mut() {
        e["trajectory"] = json!([]);
    }
    let out = w.eval(&p);
    assert_eq!(out.status.code(), Some(2));
    let err = common::stderr(&out);
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 12, "{err}");
    assert!(lines[0].contains("12 of 12 entries are invalid"), "{err}");
    assert_eq!(lines[11], "  … and 2 more", "{err}");
    // Skipping all of them leaves nothing to score: an error, not a table of zeros.
    let out = w.eval_text(&serde_json::to_string(&p).unwrap(), &["--skip-invalid"]);
    let line = assert_one_line_error(&out);
    assert!(line.contains("no trajectory to score"), "{line}");
}

#[test]
fn one_element_steps_score_as_steps_with_angles() {
    let data_root = real_data();
    let data = DataDir::open(&data_root).unwrap();
    let dataset = Dataset::load(&data, Split::ValUnseen).unwrap();
    let graphs = load_graphs(&data, &dataset.scans()).unwrap();
    let preds = random_predictions(&dataset, &graphs, 55, 1);
    let tmp = tempfile::tempdir().unwrap();
    let reshaped = |step: fn(&Value) -> Value| -> Vec<Value> {
        preds
            .iter()
            .map(|p| {
                let steps: Vec<Value> = p["trajectory"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(step)
                    .collect();
                json!({"instr_id": p["instr_id"], "trajectory": steps})
            })
            .collect()
    };
    let with_angles = reshaped(|s| json!([s[0], 0.0, 0.0]));
    let one = reshaped(|s| json!([s[0]]));
    let (fa, fo) = (tmp.path().join("angles.json"), tmp.path().join("one.json"));
    std::fs::write(&fa, serde_json::to_vec(&with_angles).unwrap()).unwrap();
    std::fs::write(&fo, serde_json::to_vec(&one).unwrap()).unwrap();
    let (ca, co) = (tmp.path().join("a.csv"), tmp.path().join("o.csv"));
    let a = eval_val_unseen(&data_root, &[path_str(&fa), "--per-episode", path_str(&ca)]);
    let o = eval_val_unseen(&data_root, &[path_str(&fo), "--per-episode", path_str(&co)]);
    assert_eq!(ok_json(&a), ok_json(&o));
    assert_eq!(ok_json(&o)["episodes"], 2349);
    assert_eq!(
        std::fs::read_to_string(ca).unwrap(),
        std::fs::read_to_string(co).unwrap()
    );
    // Mixed shapes in one trajectory read too; two items are still an error.
    let w = World::new();
    let mut p = w.preds.clone();
    p[0]["trajectory"][0] = json!([p[0]["trajectory"][0][0]]);
    ok_json(&w.eval(&p));
    p[0]["trajectory"][0] = json!([p[0]["trajectory"][0][0], 0.0]);
    expect_error(&w.eval(&p), &["entry 0", "step 0", "list of 2 items"]);
}

#[test]
fn markdown_rows_are_labelled_by_the_predictions_file() {
    let w = World::new();
    let dir = w.dir.path();
    let mut rows = Vec::new();
    for name in ["agent_a.json", "agent_b.json"] {
        let f = dir.join(name);
        std::fs::write(&f, serde_json::to_vec(&w.preds).unwrap()).unwrap();
        let out = run(&[
            "--data-dir",
            w.data(),
            "eval",
            "--split",
            "val_seen",
            path_str(&f),
            "--format",
            "md",
        ]);
        assert!(out.status.success(), "{}", common::stderr(&out));
        let text = stdout(&out);
        let row = text
            .lines()
            .find(|l| l.starts_with("| agent_"))
            .unwrap_or_else(|| panic!("no labelled row: {text}"))
            .to_string();
        rows.push(row);
    }
    assert!(rows[0].starts_with("| agent_a | 12 |"), "{rows:?}");
    assert!(rows[1].starts_with("| agent_b | 12 |"), "{rows:?}");
}

#[test]
fn merge_lists_every_invalid_record_and_skips_them_on_request() {
    let data_root = real_data();
    let tmp = tempfile::tempdir().unwrap();
    let models = common::shipped_models();
    let shard = |i: &str| {
        let dir = tmp.path().join(format!("s{}", &i[..1]));
        let out = run(&[
            "--data-dir",
            path_str(&data_root),
            "run",
            "--obs",
            "blank",
            "--plan-steps",
            "1",
            "--limit",
            "6",
            "--shard",
            i,
            "--models",
            path_str(&models),
            "--out",
            path_str(&dir),
            "--json",
        ]);
        assert!(out.status.success(), "{}", common::stderr(&out));
        dir
    };
    let (a, b) = (shard("1/2"), shard("2/2"));
    // Two records of shard b broken in two ways: a foreign instruction, a jump.
    let journal = b.join("episodes.jsonl");
    let mut recs: Vec<Value> = std::fs::read_to_string(&journal)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(recs.len() >= 3);
    recs[0]["instr_id"] = json!("999999999_0");
    let far = json!(["0123456789abcdef0123456789abcdef", 0.0, 0.0]);
    recs[2]["trajectory"].as_array_mut().unwrap().push(far);
    let bad_id = recs[2]["instr_id"].as_str().unwrap().to_string();
    let text: String = recs.iter().map(|r| format!("{r}\n")).collect();
    std::fs::write(&journal, text).unwrap();
    let merge = |extra: &[&str]| {
        let out_dir = tmp.path().join("merged");
        let mut args = vec![
            "--data-dir",
            path_str(&data_root),
            "merge",
            path_str(&a),
            path_str(&b),
            "--out",
        ];
        args.push(path_str(&out_dir));
        args.push("--json");
        args.extend(extra);
        run(&args)
    };
    let out = merge(&[]);
    assert_eq!(out.status.code(), Some(2));
    let err = common::stderr(&out);
    assert!(err.contains("2 of"), "{err}");
    assert!(
        err.contains("999999999_0") && err.contains(&bad_id),
        "{err}"
    );
    let out = merge(&["--skip-invalid"]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    let err = common::stderr(&out);
    assert!(err.contains("skipped 2 invalid records"), "{err}");
    let merged = std::fs::read_to_string(tmp.path().join("merged/episodes.jsonl")).unwrap();
    assert_eq!(merged.lines().count(), 6 - 2);
    assert!(!merged.contains(&bad_id) && !merged.contains("999999999_0"));
}
