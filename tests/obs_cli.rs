//! End-to-end tests of `vln-bench obs stats`: the object map of the real data meets the
//! acceptance thresholds, the output formats, and failures.

mod common;

use common::{assert_one_line_error, real_data, run, stdout};
use serde_json::Value;

/// `obs stats --json` on the real data with extra arguments: the text and its parse.
fn stats_text(extra: &[&str]) -> (String, Value) {
    let data = real_data();
    let mut args = vec![
        "--data-dir",
        data.to_str().unwrap(),
        "obs",
        "stats",
        "--json",
    ];
    args.extend_from_slice(extra);
    let out = run(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = stdout(&out);
    let v = serde_json::from_str(&text).expect("one JSON object");
    (text, v)
}

fn stats_json(extra: &[&str]) -> Value {
    stats_text(extra).1
}

fn number(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number: {v}"))
}

#[test]
fn json_keys_come_in_order_and_meet_the_acceptance_thresholds() {
    let (text, v) = stats_text(&[]);
    // serde_json's map sorts its keys, so the order is read from the text.
    let mut keys: Vec<(usize, &str)> = v
        .as_object()
        .unwrap()
        .keys()
        .map(|k| (text.find(&format!("\"{k}\":")).unwrap(), k.as_str()))
        .collect();
    keys.sort_unstable();
    let keys: Vec<&str> = keys.into_iter().map(|(_, k)| k).collect();
    assert_eq!(
        keys[..6],
        [
            "viewpoints",
            "objects",
            "multiview_objects",
            "median_residual_m",
            "p90_residual_m",
            "bbox_hit_rate"
        ]
    );
    assert_eq!(v["viewpoints"], 10_567);
    assert_eq!(v["multiview_objects"], 7_515);
    assert_eq!(v["scans"], 90);
    // Every annotated id (`data stats` counts 21,863) is in the map or counted as boxless.
    let objects = v["objects"].as_u64().unwrap();
    assert_eq!(
        objects + v["objects_without_boxes"].as_u64().unwrap(),
        21_863
    );
    assert_eq!(
        objects,
        v["multiview_objects"].as_u64().unwrap() + v["singleview_objects"].as_u64().unwrap()
    );
    let median = number(&v, "median_residual_m");
    let p90 = number(&v, "p90_residual_m");
    assert!(median <= 0.14, "median residual {median}");
    assert!(p90 > median, "p90 {p90} vs median {median}");
    let hit = number(&v, "bbox_hit_rate");
    assert!(hit >= 0.56, "bbox hit rate {hit}");
    assert_eq!(v["triangulation"], "robust");
}

#[test]
fn robust_triangulation_hits_more_boxes_than_plain_least_squares() {
    let plain = stats_json(&["--triangulation", "least-squares"]);
    let robust = stats_json(&["--triangulation", "robust"]);
    assert_eq!(plain["triangulation"], "least-squares");
    assert_eq!(plain["bbox_annotations"], robust["bbox_annotations"]);
    let (p, r) = (
        number(&plain, "bbox_hit_rate"),
        number(&robust, "bbox_hit_rate"),
    );
    // Plain least squares hits 0.568 of the boxes; the robust fit about two points more.
    assert!((0.56..0.58).contains(&p), "least squares {p}");
    assert!(r >= p + 0.01, "robust {r} vs least squares {p}");
    assert!(number(&plain, "median_residual_m") <= 0.14);
}

#[test]
fn summary_is_readable_and_timing_goes_to_stderr() {
    let data = real_data();
    let out = run(&[
        "--data-dir",
        data.to_str().unwrap(),
        "--timing",
        "obs",
        "stats",
    ]);
    assert!(out.status.success());
    let text = stdout(&out);
    for needle in [
        "viewpoints: 10567",
        "7515 triangulated",
        "median residual",
        "box hits",
    ] {
        assert!(text.contains(needle), "{needle:?} missing from:\n{text}");
    }
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("timing: load boxes and build object maps"),
        "{stderr}"
    );
    assert!(stderr.contains("timing: total"), "{stderr}");
}

#[test]
fn synthetic_world_maps_its_cubes() {
    let dir = tempfile::tempdir().unwrap();
    let world = r2r::synthetic::write(dir.path(), 3).unwrap();
    let out = run(&[
        "--data-dir",
        dir.path().to_str().unwrap(),
        "obs",
        "stats",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_str(&stdout(&out)).unwrap();
    let cubes: usize = world.objects.iter().map(Vec::len).sum();
    assert_eq!(v["objects"].as_u64(), Some(cubes as u64));
    assert!(number(&v, "bbox_hit_rate") > 0.95, "{v}");
    assert!(number(&v, "median_residual_m") < 0.08, "{v}");
}

#[test]
fn missing_data_dir_is_one_line_error() {
    let out = run(&["--data-dir", "/nonexistent/vln-data", "obs", "stats"]);
    let line = assert_one_line_error(&out);
    assert!(line.contains("/nonexistent/vln-data"), "{line}");
}

#[test]
fn the_default_layers_have_the_largest_grounding_gap_on_val_unseen() {
    let data = real_data();
    let out = run(&[
        "--data-dir",
        data.to_str().unwrap(),
        "obs",
        "grounding",
        "--split",
        "val_unseen",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: Vec<Value> = serde_json::from_str(&stdout(&out)).unwrap();
    assert!(rows.len() >= 2);
    let best = rows
        .iter()
        .max_by(|a, b| number(a, "gap").total_cmp(&number(b, "gap")))
        .unwrap();
    assert_eq!(best["default"], true, "{rows:?}");
    for r in &rows {
        // The panoramas along the gold path show more of what the instruction mentions than
        // a random walk's.
        assert!(number(r, "gold") > number(r, "random") + 0.05, "{r}");
        assert!(number(r, "instructions") > 2000.0);
    }
}

#[test]
fn every_included_viewpoint_is_built_and_rendered() {
    let data = real_data();
    let tmp = tempfile::tempdir().unwrap();
    let out = run(&[
        "--data-dir",
        data.to_str().unwrap(),
        "obs",
        "build",
        "--render",
        tmp.path().to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = stdout(&out);
    assert!(
        text.contains("ground truth of 10567 viewpoints in 90 scans"),
        "{text}"
    );
    assert!(
        text.contains("rendered 10567 of 10567 viewpoints"),
        "{text}"
    );
    let pngs = std::fs::read_dir(tmp.path())
        .unwrap()
        .flatten()
        .flat_map(|scan| std::fs::read_dir(scan.path()).unwrap().flatten())
        .filter(|f| {
            let bytes = std::fs::read(f.path()).unwrap();
            bytes.starts_with(b"\x89PNG") && bytes.len() > 500
        })
        .count();
    assert_eq!(pngs, 10567);
}

#[test]
fn render_draws_a_viewpoint_and_a_path_and_names_bad_ids() {
    let data = real_data();
    let d = data.to_str().unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let one = tmp.path().join("one.png");
    let scan = "8194nk5LbLH";
    let path = "c9e8dc09263e4d0da77d16de0ecddd39,f33c718aaf2c41469389a87944442c62,ae91518ed77047b3bdeeca864cd04029";
    let out = run(&[
        "--data-dir",
        d,
        "render",
        "--scan",
        scan,
        "--viewpoint",
        "c9e8dc09263e4d0da77d16de0ecddd39",
        "--out",
        one.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let strip = tmp.path().join("strip.png");
    let out = run(&[
        "--data-dir",
        d,
        "render",
        "--scan",
        scan,
        "--path",
        path,
        "--out",
        strip.to_str().unwrap(),
        "--width",
        "256",
    ]);
    assert!(stdout(&out).contains("3 panoramas"));
    let (a, b) = (std::fs::read(&one).unwrap(), std::fs::read(&strip).unwrap());
    assert!(a.starts_with(b"\x89PNG") && b.starts_with(b"\x89PNG"));
    let bad = run(&[
        "--data-dir",
        d,
        "render",
        "--scan",
        scan,
        "--viewpoint",
        "nope",
        "--out",
        one.to_str().unwrap(),
    ]);
    let line = assert_one_line_error(&bad);
    assert!(
        line.contains("unknown viewpoint \"nope\"") && line.contains(scan),
        "{line}"
    );
    let bad = run(&[
        "--data-dir",
        d,
        "render",
        "--scan",
        "noScan",
        "--viewpoint",
        "x",
        "--out",
        one.to_str().unwrap(),
    ]);
    assert!(assert_one_line_error(&bad).contains("unknown scan \"noScan\""));
    let bad = run(&[
        "--data-dir",
        d,
        "render",
        "--scan",
        scan,
        "--viewpoint",
        "x",
        "--out",
        one.to_str().unwrap(),
        "--layers",
        "far:-1",
    ]);
    assert!(assert_one_line_error(&bad).contains("unknown layer setting"));
}
