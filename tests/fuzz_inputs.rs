//! Malformed inputs, generated: every parser a user feeds — leaderboard files, run journals
//! and configs, path files, the data files (connectivity, splits, LangNav, REVERIE boxes) —
//! gets thousands of mutations of a valid file (cut, bytes flipped, spans deleted, copied or
//! replaced by JSON that means something else: huge, negative or non-finite numbers, other
//! types, deep nesting). Each must be an error or a result that holds up, never a panic.
//!
//! The mutations come from a seeded ChaCha stream, so a failure is reproduced by the same
//! test; the first offending input is written next to the test's temporary files and its
//! target and case number are printed.

use std::collections::BTreeMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

use harness::experiment::RunConfig;
use harness::runs::journal::scan_records;
use r2r::metrics::length::TL;
use r2r::metrics::nav_error::NE;
use r2r::{DataDir, Dataset, NavGraph, Split};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Cases per target; 9 targets.
const CASES: usize = 400;

/// JSON fragments that a careless or hostile file might hold where something else belongs.
const SPLICES: [&str; 24] = [
    "null",
    "-1",
    "0",
    "1e309",
    "-1e309",
    "NaN",
    "Infinity",
    "18446744073709551616",
    "-9223372036854775809",
    "4294967296",
    "\"\"",
    "\"\\u0000\"",
    "\"\\ud800\"",
    "[]",
    "{}",
    "[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]",
    "true",
    "\"x\"",
    ",",
    ":",
    "\"17DRP5sb8fy\"",
    "1.5",
    "[0,0,0]",
    "\u{FEFF}",
];

/// One mutation of `base`.
fn mutate(base: &[u8], rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut b = base.to_vec();
    for _ in 0..rng.random_range(1..=3) {
        let len = b.len();
        let at = if len == 0 {
            0
        } else {
            rng.random_range(0..len)
        };
        match rng.random_range(0..7) {
            0 => b.truncate(at),
            1 => {
                if let Some(x) = b.get_mut(at) {
                    *x = rng.random();
                }
            }
            2 => {
                let end = (at + rng.random_range(1..64)).min(len);
                b.drain(at..end);
            }
            3 => {
                let end = (at + rng.random_range(1..64)).min(len);
                let span: Vec<u8> = b[at..end].to_vec();
                let to = rng.random_range(0..=b.len());
                b.splice(to..to, span);
            }
            4 | 5 => {
                // Replace a token (a run of non-structural bytes) by a splice.
                let is_token = |c: u8| !b"{}[],:\" \n".contains(&c);
                let mut s = at;
                while s > 0 && b.get(s - 1).is_some_and(|&c| is_token(c)) {
                    s -= 1;
                }
                let mut e = at;
                while b.get(e).is_some_and(|&c| is_token(c)) {
                    e += 1;
                }
                let with = SPLICES[rng.random_range(0..SPLICES.len())];
                b.splice(s..e, with.bytes());
            }
            _ => {
                let with = SPLICES[rng.random_range(0..SPLICES.len())];
                b.splice(at..at, with.bytes());
            }
        }
    }
    b
}

/// Runs `check` on `CASES` mutations of `base`; a panic fails the test, naming the target
/// and writing the input beside `dir`.
fn fuzz(name: &str, base: &[u8], seed: u64, dir: &Path, check: &dyn Fn(&[u8])) {
    check(base);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for case in 0..CASES {
        let input = mutate(base, &mut rng);
        if catch_unwind(AssertUnwindSafe(|| check(&input))).is_err() {
            let file = dir.join(format!("panic-{name}-{case}.bin"));
            let _ = std::fs::write(&file, &input);
            panic!("{name}: case {case} panicked; input in {}", file.display());
        }
    }
}

#[test]
fn malformed_inputs_are_errors_or_sound_results_never_panics() {
    let tmp = tempfile::tempdir().unwrap();
    let world_dir = tmp.path().join("world");
    let world = r2r::synthetic::write(&world_dir, 5).unwrap();
    let data = DataDir::open(&world_dir).unwrap();
    let graphs: BTreeMap<String, NavGraph> =
        r2r::connectivity::load_graphs(&data, &world.scans).unwrap();
    let dataset = Dataset::load(&data, Split::ValSeen).unwrap();
    let scan = world.scans[0].clone();
    let graph = &graphs[&scan];
    let scratch = tmp.path().join("scratch");
    std::fs::create_dir_all(&scratch).unwrap();
    let file = scratch.join("input.json");
    let put = |bytes: &[u8]| std::fs::write(&file, bytes).unwrap();

    // Connectivity: a graph that loads is a graph (every edge joins two of its nodes).
    let conn = std::fs::read(data.connectivity_file(&scan)).unwrap();
    fuzz("connectivity", &conn, 1, tmp.path(), &|b| {
        if let Ok(raw) = r2r::connectivity::parse_connectivity(b) {
            let _ = raw.len();
        }
        let dir = tmp.path().join("conn");
        let one = dir.join("connectivity");
        std::fs::create_dir_all(&one).unwrap();
        std::fs::write(one.join(format!("{scan}_connectivity.json")), b).unwrap();
        if let Ok(g) = r2r::connectivity::load_graph(&DataDir::open(&dir).unwrap(), &scan) {
            for n in 0..g.len() as u32 {
                for &m in g.neighbors(n) {
                    assert!((m as usize) < g.len());
                }
            }
        }
    });

    // A split file: every path has a start and unique instruction ids.
    let split = std::fs::read(data.split_file("val_seen")).unwrap();
    fuzz("split", &split, 2, tmp.path(), &|b| {
        if let Ok(paths) = serde_json::from_slice::<Vec<r2r::R2rPath>>(b) {
            if let Ok(d) = Dataset::from_paths(Split::ValSeen, paths) {
                for e in d.episodes() {
                    assert!(e.path.start().is_some());
                    assert!(d.episode(&e.instr_id()).is_some());
                }
            }
        }
    });

    // REVERIE boxes of one viewpoint.
    let vp = graph.id(0).to_string();
    let boxes = std::fs::read(data.boxes_file(&scan, &vp)).unwrap();
    fuzz("boxes", &boxes, 3, tmp.path(), &|b| {
        let _ = r2r::boxes::parse_boxes(b, &vp);
    });

    // LangNav captions and detections of a scan.
    let langnav = std::fs::read(data.langnav_file(&scan)).unwrap();
    fuzz("langnav", &langnav, 4, tmp.path(), &|b| {
        if let Ok(l) = r2r::observation::langnav::parse_scan(b, graph) {
            for n in 0..graph.len() as u32 {
                let _ = l.caption(n, 0);
                let _ = l.detections(n);
            }
        }
    });

    // A leaderboard file, then checked against the split.
    let gold: Vec<serde_json::Value> = dataset
        .episodes()
        .map(|e| {
            let traj: Vec<serde_json::Value> = e
                .path
                .path
                .iter()
                .map(|v| serde_json::json!([v, 0.5, 0.0]))
                .collect();
            serde_json::json!({"instr_id": e.instr_id(), "trajectory": traj})
        })
        .collect();
    let board = serde_json::to_vec(&gold).unwrap();
    fuzz("leaderboard", &board, 5, tmp.path(), &|b| {
        if let Ok(p) = r2r::submission::parse_predictions(&file, b) {
            if let Ok(r) = r2r::submission::resolve(&file, &p, &dataset, &graphs, true) {
                for e in &r.entries {
                    assert!(!e.nodes.is_empty());
                    let g = &graphs[&e.episode.path.scan];
                    let m = r2r::metrics::score(g, &e.reference, &e.nodes);
                    assert!(m[&NE].is_finite() && m[&TL].is_finite());
                }
            }
        }
    });

    // A run journal: complete lines are records, a torn one is flagged.
    let record = |id: String, vp: &str| {
        serde_json::json!({
            "instr_id": id,
            "trajectory": [[vp, 0.0, 0.0]],
            "decisions": [{"at": vp, "candidates": [{"path": [], "stops": true,
                "log_prob": -0.5, "score": 1.0, "rank_score": -1.0}], "chosen": 0}],
            "metrics": {"nav_error": 1.0, "oracle_error": 1.0, "success": 1.0,
                "oracle_success": 1.0, "spl": 1.0, "length": 0.0, "ndtw": 1.0,
                "sdtw": 1.0, "cls": 1.0}
        })
        .to_string()
    };
    let journal: String = dataset
        .episodes()
        .take(4)
        .map(|e| record(e.instr_id(), e.path.path.first().unwrap()) + "\n")
        .collect();
    assert_eq!(scan_records_of(journal.as_bytes(), &file).records.len(), 4);
    fuzz("journal", journal.as_bytes(), 6, tmp.path(), &|b| {
        put(b);
        if let Ok(lines) = scan_records(&file) {
            assert!(lines.good_len <= b.len() as u64);
            let records: Vec<(std::path::PathBuf, _)> = lines
                .records
                .into_iter()
                .map(|r| (file.clone(), r))
                .collect();
            let allowed: Vec<_> = dataset.episodes().collect();
            if let Ok((rescored, _)) =
                harness::runs::rescore(records, &allowed, &dataset, &graphs, false)
            {
                for r in rescored {
                    let m = r.metrics.expect("val_seen has gold paths");
                    assert!(m[&NE].is_finite());
                }
            }
        }
    });

    // A run config.
    let config = serde_json::json!({
        "version": 2, "split": "val_seen", "obs": "gt",
        "plan": {"plan_steps": 2, "beam": 8, "max_moves": 15, "follower_weight": 4.0},
        "shard": {"index": 0, "count": 1}, "limit": 5,
        "observations": serde_json::Value::Null, "models": {"a": "b"}
    });
    fuzz(
        "config",
        config.to_string().as_bytes(),
        7,
        tmp.path(),
        &|b| {
            let _ = serde_json::from_slice::<RunConfig>(b);
        },
    );

    // A path file for the world model.
    let paths: Vec<serde_json::Value> = dataset
        .paths
        .iter()
        .map(|p| serde_json::json!({"scan": p.scan, "path": p.path}))
        .collect();
    let paths = serde_json::to_vec(&paths).unwrap();
    fuzz("paths", &paths, 8, tmp.path(), &|b| {
        put(b);
        if let Ok(seqs) = worldmodel::sequences::read_paths(&file, &graphs) {
            for q in seqs {
                let g = &graphs[&q.scan];
                assert!(q.nodes.len() >= 2);
                assert!(q
                    .nodes
                    .windows(2)
                    .all(|w| w[0] == w[1] || g.is_adjacent(w[0], w[1])));
            }
        }
    });

    // The data directory's checksum list.
    let manifest = std::fs::read(world_dir.join("MANIFEST.sha256")).unwrap();
    fuzz("manifest", &manifest, 9, tmp.path(), &|b| {
        if let Ok(text) = std::str::from_utf8(b) {
            if let Ok(entries) = r2r::manifest::parse_manifest(text) {
                for e in entries {
                    assert_eq!(e.sha256.len(), 64);
                }
            }
        }
    });
}

/// [`scan_records`] of bytes, through `file`.
fn scan_records_of(bytes: &[u8], file: &Path) -> harness::runs::journal::JournalLines {
    std::fs::write(file, bytes).unwrap();
    scan_records(file).unwrap()
}
