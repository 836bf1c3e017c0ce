//! End-to-end tests of `vln-bench obs`: the object map and the observation layers of the
//! real data meet the acceptance thresholds, the output formats, renders, and failures.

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
    // The language and detection layers.
    assert_eq!(v["views_with_caption"], 36 * 10_567);
    let vocab = number(&v, "caption_vocabulary");
    assert!((300.0..=512.0).contains(&vocab), "{vocab} caption words");
    let kept = number(&v, "detections_kept_per_viewpoint");
    assert!(
        kept > 5.0 && kept < number(&v, "detections_per_viewpoint"),
        "{kept}"
    );
    let mapped = number(&v, "mapped_class_coverage");
    assert!(mapped > 0.5 && mapped <= 1.0, "{mapped}");
    let (before, after) = (
        number(&v, "non_void_share_before"),
        number(&v, "non_void_share_after"),
    );
    assert!(after > before && before > 0.0, "{before} -> {after}");
    let table = v["depth_errors"].as_array().expect("a depth error table");
    let chair = table
        .iter()
        .find(|r| r["class"] == "chair")
        .expect("chairs");
    assert_eq!(chair["floor"], true);
    assert!(number(chair, "median_m") <= 0.5, "{chair}");
    let c = &v["convention"];
    assert!(
        number(c, "as_written") >= 5.0 * number(c, "mirrored"),
        "{c}"
    );
    assert!(
        number(c, "as_written") >= 5.0 * number(c, "heading_shifted"),
        "{c}"
    );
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
        "language: 380412 of 380412 views have a caption",
        "| chair | 3 | yes |",
        "non-void without detections",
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

/// `obs grounding --split val_unseen --json` on the real data with extra arguments.
fn grounding_json(extra: &[&str]) -> Value {
    let data = real_data();
    let mut args = vec![
        "--data-dir",
        data.to_str().unwrap(),
        "obs",
        "grounding",
        "--split",
        "val_unseen",
        "--json",
    ];
    args.extend_from_slice(extra);
    let out = run(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(&stdout(&out)).unwrap()
}

#[test]
fn the_default_layers_have_the_largest_grounding_gap_on_val_unseen() {
    let rows: Vec<Value> = serde_json::from_value(grounding_json(&["--settings"])).unwrap();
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
fn captions_pick_the_gold_next_step_and_all_layers_together_no_worse() {
    let v = grounding_json(&[]);
    let rows = v["layers"].as_array().expect("{\"layers\": [...]}");
    let names: Vec<&str> = rows.iter().map(|r| r["layer"].as_str().unwrap()).collect();
    assert_eq!(names, ["structure", "language", "detections", "all"]);
    for r in rows {
        let mut keys: Vec<&str> = r.as_object().unwrap().keys().map(String::as_str).collect();
        keys.sort_unstable();
        assert_eq!(
            keys,
            ["chance", "gold", "layer", "next_step_pick", "random"]
        );
        assert!(number(r, "gold") > number(r, "random"), "{r}");
        // Every row scores the same steps.
        assert_eq!(r["chance"], rows[0]["chance"]);
    }
    let row = |name: &str| rows.iter().find(|r| r["layer"] == name).unwrap();
    let (language, all) = (row("language"), row("all"));
    let lift = number(language, "next_step_pick") - number(language, "chance");
    assert!(lift >= 0.04, "language picks {lift} above chance");
    assert!(
        number(all, "next_step_pick") >= number(language, "next_step_pick") - 0.005,
        "{all} vs {language}"
    );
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
    // Twelve caption lines, one per horizon heading, under each panorama of the strip.
    let one_img = image_size(&a);
    let strip_img = image_size(&b);
    assert_eq!(one_img.0, 512 + 16);
    assert!(one_img.1 >= 16 + 512 + 12 * 10, "{one_img:?}");
    assert!(strip_img.1 >= 3 * (256 + 12 * 10), "{strip_img:?}");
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

/// Width and height of a PNG, from its header.
fn image_size(png: &[u8]) -> (u32, u32) {
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    (be(&png[16..20]), be(&png[20..24]))
}
