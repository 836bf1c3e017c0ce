//! R4R built from R2R: the rule checked pair by pair on the synthetic world, and the
//! published counts on the real data.

use std::collections::BTreeMap;
use std::path::PathBuf;

use r2r::connectivity::{load_graph, load_graphs};
use r2r::episode_file::{check_episodes, load_episode_file};
use r2r::metrics::cls::CLS;
use r2r::metrics::length::TL;
use r2r::metrics::ndtw::NDTW;
use r2r::metrics::spl::SPL;
use r2r::metrics::success::SR;
use r2r::metrics::{score, Summary};
use r2r::r4r::{self, R4rPath, MAX_JOIN_DISTANCE};
use r2r::{DataDir, Dataset, NavGraph, Node, Split};

fn synthetic() -> (tempfile::TempDir, DataDir) {
    let tmp = tempfile::tempdir().unwrap();
    r2r::synthetic::write(tmp.path(), 7).unwrap();
    let data = DataDir::open(tmp.path()).unwrap();
    (tmp, data)
}

fn nodes(g: &NavGraph, ids: &[String]) -> Vec<Node> {
    ids.iter().map(|v| g.node(v).unwrap()).collect()
}

#[test]
fn floor_graphs_lower_each_viewpoint_by_its_camera_height() {
    let (_tmp, data) = synthetic();
    for scan in ["synthA", "synthB"] {
        let camera = load_graph(&data, scan).unwrap();
        let floor = r4r::load_floor_graph(&data, scan).unwrap();
        assert_eq!(floor.ids(), camera.ids());
        for n in 0..camera.len() as Node {
            let (c, f) = (camera.position(n), floor.position(n));
            assert_eq!((c[0], c[1]), (f[0], f[1]));
            assert!((c[2] - camera.height(n) - f[2]).abs() < 1e-12);
            assert_eq!(floor.neighbors(n), camera.neighbors(n));
        }
    }
}

#[test]
fn every_close_pair_is_joined_in_order_and_no_other() {
    let (_tmp, data) = synthetic();
    for split in [Split::Train, Split::ValSeen, Split::ValUnseen] {
        let r2r = Dataset::load(&data, split).unwrap();
        let floor = r4r::load_floor_graphs(&data, &r2r.scans()).unwrap();
        let built = r4r::generate(&data, &r2r, MAX_JOIN_DISTANCE).unwrap();
        // The pairs to expect, enumerated independently: scans by first path, then pairs.
        let mut scans: Vec<&str> = Vec::new();
        for p in &r2r.paths {
            if !scans.contains(&p.scan.as_str()) {
                scans.push(&p.scan);
            }
        }
        let mut expected = Vec::new();
        let mut far = 0;
        for scan in &scans {
            let g = &floor[*scan];
            let of_scan: Vec<_> = r2r.paths.iter().filter(|p| p.scan == *scan).collect();
            for &a in &of_scan {
                for &b in &of_scan {
                    let gap = g.distance(
                        g.node(a.path.last().unwrap()).unwrap(),
                        g.node(&b.path[0]).unwrap(),
                    );
                    if gap <= MAX_JOIN_DISTANCE {
                        expected.push((a, b, gap));
                    } else {
                        far += 1;
                    }
                }
            }
        }
        assert!(
            !expected.is_empty() && far > 0,
            "{split}: a test of both cases"
        );
        assert_eq!(built.paths.len(), expected.len(), "{split}");
        assert_eq!(built.summary.distance_filtered, far);
        for (i, (out, (a, b, gap))) in built.paths.iter().zip(&expected).enumerate() {
            let g = &floor[&a.scan];
            assert_eq!(
                (out.first_path_id, out.second_path_id),
                (a.path_id, b.path_id)
            );
            assert_eq!(out.path.path_id, i as u64);
            assert_eq!(out.path.scan, a.scan);
            assert_eq!(out.path.heading, a.heading);
            let link = g.shortest_path(
                g.node(a.path.last().unwrap()).unwrap(),
                g.node(&b.path[0]).unwrap(),
            );
            let mut want = nodes(g, &a.path[..a.path.len() - 1]);
            want.extend(link);
            want.extend(nodes(g, &b.path[1..]));
            assert_eq!(nodes(g, &out.path.path), want);
            let (start, goal) = (want[0], *want.last().unwrap());
            assert_eq!(nodes(g, &out.shortest_path), g.shortest_path(start, goal));
            assert_eq!(out.shortest_path_distance, g.distance(start, goal));
            let sum = a.distance.unwrap() + gap + b.distance.unwrap();
            assert!((out.path.distance.unwrap() - sum).abs() < 1e-9);
            assert_eq!(
                out.path.instructions.len(),
                a.instructions.len() * b.instructions.len()
            );
            for (k, text) in out.path.instructions.iter().enumerate() {
                let (x, y) = (k / b.instructions.len(), k % b.instructions.len());
                assert_eq!(*text, format!("{}{}", a.instructions[x], b.instructions[y]));
            }
            assert_eq!(out.path.instr_id(4), format!("{i}_4"));
        }
        let s = built.summary;
        let n = built.paths.len() as f64;
        let mean = |f: &dyn Fn(&R4rPath) -> f64| built.paths.iter().map(f).sum::<f64>() / n;
        assert_eq!(s.paths, built.paths.len());
        assert_eq!(
            s.instructions,
            built
                .paths
                .iter()
                .map(|p| p.path.instructions.len())
                .sum::<usize>()
        );
        assert!((s.avg_steps - mean(&|p| p.path.path.len() as f64)).abs() < 1e-9);
        assert!((s.avg_distance - mean(&|p| p.path.distance.unwrap())).abs() < 1e-9);
        assert!((s.avg_shortest_path_steps - mean(&|p| p.shortest_path.len() as f64)).abs() < 1e-9);
        assert!((s.avg_shortest_path_distance - mean(&|p| p.shortest_path_distance)).abs() < 1e-9);
    }
}

#[test]
fn the_threshold_decides_which_pairs_join() {
    let (_tmp, data) = synthetic();
    let r2r = Dataset::load(&data, Split::Train).unwrap();
    let pairs = r2r.paths.len() * r2r.paths.len();
    let all = r4r::generate(&data, &r2r, f64::INFINITY).unwrap();
    assert_eq!((all.paths.len(), all.summary.distance_filtered), (pairs, 0));
    let none = r4r::generate(&data, &r2r, -1.0).unwrap();
    assert_eq!(
        (none.paths.len(), none.summary.distance_filtered),
        (0, pairs)
    );
    assert_eq!(none.summary.avg_distance, 0.0, "no NaN for an empty result");
    let printed = none.summary.to_string();
    assert!(
        printed.contains("Total paths generated:           0"),
        "{printed}"
    );
    let test = Dataset::load(&data, Split::Test).unwrap();
    let err = r4r::generate(&data, &test, MAX_JOIN_DISTANCE).unwrap_err();
    assert!(
        err.to_string().contains("the test split has no gold paths"),
        "{err}"
    );
}

#[test]
fn the_written_file_reads_back_as_a_split() {
    let (tmp, data) = synthetic();
    let mut paths = Dataset::load(&data, Split::ValUnseen).unwrap().paths;
    // A path walked back makes joined paths that end where they start.
    let mut back = paths[0].clone();
    back.path.reverse();
    back.path_id = 999;
    paths.push(back);
    let r2r = Dataset::from_paths(Split::ValUnseen, paths).unwrap();
    let built = r4r::generate(&data, &r2r, MAX_JOIN_DISTANCE).unwrap();
    let file = tmp.path().join("R4R_val_unseen.json");
    r4r::write(&file, &built.paths).unwrap();
    let back: Vec<R4rPath> = serde_json::from_slice(&std::fs::read(&file).unwrap()).unwrap();
    assert_eq!(back, built.paths);
    let (dataset, graphs) = load_episode_file(&data, &file).unwrap();
    assert_eq!(dataset.num_instructions(), built.summary.instructions);
    assert_eq!(dataset.split, Split::ValUnseen);
    // Following the gold path succeeds with perfect fidelity; SPL compares its length with
    // the shortest path's, and is SR where the path ends where it starts.
    let mut loops = 0;
    let metrics: Vec<_> = dataset
        .episodes()
        .map(|e| {
            let g = &graphs[&e.path.scan];
            let gold = nodes(g, &e.path.path);
            let m = score(g, &gold, &gold);
            let (start, goal) = (gold[0], *gold.last().unwrap());
            if start == goal {
                loops += 1;
                assert_eq!(m[&SPL], 1.0);
            } else {
                assert!((m[&SPL] - g.distance(start, goal) / m[&TL]).abs() < 1e-12);
            }
            m
        })
        .collect();
    let s = Summary::of(&metrics);
    assert_eq!((s[&SR], s[&NDTW], s[&CLS]), (1.0, 1.0, 1.0));
    assert!(s[&SPL] > 0.0 && s[&SPL] < 1.0, "{s:?}");
    assert!(loops > 0, "the synthetic R4R has loops");
}

/// The real data: `$VLN_BENCH_DATA`, else `../shared/data` beside the workspace; `None`
/// (and a note) when it is not there.
fn real_data() -> Option<DataDir> {
    let root = match std::env::var_os(r2r::data_dir::DATA_ENV) {
        Some(d) if !d.is_empty() => PathBuf::from(d),
        _ => std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"),
    };
    match DataDir::open(&root) {
        Ok(d) => Some(d),
        Err(e) => {
            eprintln!("skipping the real-data R4R test: {e}");
            None
        }
    }
}

/// `ours` within `rel` of `published`, relatively.
fn within(ours: f64, published: f64, rel: f64) -> bool {
    (ours - published).abs() <= rel * published
}

#[test]
fn real_r4r_has_the_published_counts() {
    let Some(data) = real_data() else { return };
    let mut built = BTreeMap::new();
    for split in [Split::ValSeen, Split::ValUnseen, Split::Train] {
        let r2r = Dataset::load(&data, split).unwrap();
        // R2R itself passes the checks every episode file gets.
        let camera = load_graphs(&data, &r2r.scans()).unwrap();
        check_episodes(&r2r.paths, &camera).unwrap();
        built.insert(
            split,
            r4r::generate(&data, &r2r, MAX_JOIN_DISTANCE).unwrap(),
        );
    }
    // Published in google-research/r4r's README.
    let s = built[&Split::ValUnseen].summary;
    assert_eq!((s.paths, s.instructions), (5_018, 45_162), "{s}");
    assert_eq!(s.distance_filtered, 63_401);
    assert!(within(s.avg_steps, 12.147070546, 1e-3), "{s}");
    assert!(within(s.avg_distance, 20.222094624, 1e-3), "{s}");
    let s = built[&Split::ValSeen].summary;
    assert_eq!((s.paths, s.instructions), (115, 1_035), "{s}");
    assert_eq!(s.distance_filtered, 2_269);
    let s = built[&Split::Train].summary;
    assert!(within(s.paths as f64, 25_930.0, 1e-3), "{s}");
    assert!(within(s.instructions as f64, 233_613.0, 1e-3), "{s}");
    // The issue counts about 290 val_unseen paths that end where they start.
    let loops = built[&Split::ValUnseen]
        .paths
        .iter()
        .filter(|p| p.path.path.first() == p.path.path.last())
        .count();
    assert!((280..=300).contains(&loops), "{loops}");

    // The file reads back as a split on the simulator's (camera) graphs, whose edges are the
    // floor graphs' edges.
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("R4R_val_unseen.json");
    r4r::write(&file, &built[&Split::ValUnseen].paths).unwrap();
    let (dataset, graphs) = load_episode_file(&data, &file).unwrap();
    assert_eq!(dataset.num_instructions(), 45_162);
    let camera = load_graphs(&data, &dataset.scans()).unwrap();
    assert_eq!(
        graphs.keys().collect::<Vec<_>>(),
        camera.keys().collect::<Vec<_>>()
    );
}
