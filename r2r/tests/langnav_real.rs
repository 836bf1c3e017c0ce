//! LangNav's captions and DETR detections on the real data: complete, in the simulator's
//! view conventions, and placed in depth only where their ground contact is good enough.

use std::path::PathBuf;

use r2r::categories::Categories;
use r2r::observation::annotations::Annotations;
use r2r::observation::coco::{COCO, NUM_COCO};
use r2r::observation::detections::{
    depth_errors, depth_estimate_errors, overlap_share, BoxConvention, ClassErrors,
    DetectionSettings,
};
use r2r::DataDir;

/// The real data: `$VLN_BENCH_DATA`, else `../shared/data` beside the workspace.
fn real_data() -> DataDir {
    let root = match std::env::var_os(r2r::data_dir::DATA_ENV) {
        Some(d) if !d.is_empty() => PathBuf::from(d),
        _ => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"),
    };
    DataDir::open(root).expect("the real data (set VLN_BENCH_DATA)")
}

fn annotations() -> Annotations {
    let data = real_data();
    let categories = Categories::load(&data).unwrap();
    Annotations::load(&data, &categories).unwrap()
}

#[test]
fn every_included_viewpoint_has_36_captions_and_its_detections() {
    let ann = annotations();
    let (mut viewpoints, mut captions, mut detections) = (0, 0, 0);
    for (scan, graph) in ann.graphs() {
        let s = ann.scan(scan).unwrap();
        assert_eq!(s.langnav.len(), graph.len(), "{scan}");
        viewpoints += graph.len();
        for node in 0..graph.len() as u32 {
            let n = s.langnav.captions(node).filter(|c| !c.is_empty()).count();
            assert_eq!(n, 36, "{scan} {}", graph.id(node));
            captions += n;
            detections += s.langnav.detections(node).len();
        }
    }
    assert_eq!(viewpoints, 10_567);
    assert_eq!(captions, 36 * 10_567);
    // The data's README: about 58 detections per viewpoint.
    let per = detections as f64 / viewpoints as f64;
    assert!(
        (55.0..61.0).contains(&per),
        "{per} detections per viewpoint"
    );
}

#[test]
fn detr_boxes_share_the_annotations_view_conventions() {
    let ann = annotations();
    let mut totals = [(0usize, 0usize); 3];
    let conventions = [
        BoxConvention::AsWritten,
        BoxConvention::HeadingShifted,
        BoxConvention::Mirrored,
    ];
    for scan in ann.graphs().keys() {
        let s = ann.scan(scan).unwrap();
        let dets = |n| s.langnav.detections(n);
        for (t, c) in totals.iter_mut().zip(conventions) {
            let (all, hit) = overlap_share(s.boxes, s.map, &dets, 0.0, c);
            t.0 += all;
            t.1 += hit;
        }
    }
    let share = |i: usize| totals[i].1 as f64 / totals[i].0 as f64;
    let (right, shifted, mirrored) = (share(0), share(1), share(2));
    assert!(totals[0].0 > 50_000, "{totals:?}");
    assert!(
        right >= 5.0 * shifted,
        "{right} vs heading-shifted {shifted}"
    );
    assert!(right >= 5.0 * mirrored, "{right} vs mirrored {mirrored}");
}

#[test]
fn ground_contact_places_only_the_classes_it_measures_well() {
    let ann = annotations();
    let settings = DetectionSettings::default();
    let mut errors = vec![ClassErrors::default(); NUM_COCO];
    for scan in ann.graphs().keys() {
        let s = ann.scan(scan).unwrap();
        let dets = |n| s.langnav.detections(n);
        depth_estimate_errors(s.graph, s.boxes, s.map, &dets, &settings, &mut errors);
    }
    let table = depth_errors(&errors);
    // The rule of the COCO table's `floor` flags: median at most 0.5 m, p90 at most 2 m.
    for row in table.iter().filter(|r| r.pairs > 0) {
        let (median, p90) = (row.median_m.unwrap(), row.p90_m.unwrap());
        if row.floor {
            assert!(row.pairs >= 20, "{row:?}");
            assert!(median <= 0.5 && p90 <= 2.0, "{row:?}");
        } else if row.pairs >= 100 {
            assert!(
                median > 0.5 || p90 > 2.0,
                "{row:?} passes the rule but is not placed"
            );
        }
    }
    // Chairs are most of the detections and stand on the floor.
    let chair = table.iter().find(|r| r.class == "chair").unwrap();
    assert!(chair.floor && chair.pairs > 1_000, "{chair:?}");
    assert!(COCO.iter().filter(|c| c.floor).count() >= 5);
}

#[test]
fn the_pinned_checksums_are_the_reference_datas_langnav_included() {
    let data = real_data();
    let text = std::fs::read_to_string(data.manifest_file()).unwrap();
    let mut reference = r2r::manifest::parse_manifest(&text).unwrap();
    let mut pinned = r2r::manifest::pinned();
    reference.sort_by(|a, b| a.path.cmp(&b.path));
    pinned.sort_by(|a, b| a.path.cmp(&b.path));
    assert_eq!(pinned, reference);
    assert!(pinned.iter().any(|e| e.path == "LangNav/LICENSE"));
    assert!(r2r::manifest::verify(&data).unwrap().ok());
}
