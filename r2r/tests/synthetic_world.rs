//! The synthetic world loads through the same code as the real data.

use r2r::boxes::load_scan_boxes;
use r2r::categories::Categories;
use r2r::connectivity::{load_graphs, read_scans};
use r2r::manifest::{verify, verify_with};
use r2r::{DataDir, Dataset, Split};

#[test]
fn synthetic_world_loads_like_the_real_data() {
    let tmp = tempfile::tempdir().unwrap();
    let world = r2r::synthetic::write(tmp.path(), 1).unwrap();
    let data = DataDir::open(tmp.path()).unwrap();
    let scans = read_scans(&data).unwrap();
    assert_eq!(scans, world.scans);
    let graphs = load_graphs(&data, &scans).unwrap();
    // 12 rooms; the thirteenth viewpoint is excluded.
    let a = &graphs["synthA"];
    assert_eq!(a.len(), 12);
    assert_eq!(graphs["synthB"].len(), 6);
    for split in Split::ALL {
        let d = Dataset::load(&data, split).unwrap();
        assert!(d.num_instructions() >= 9, "{split}");
        for ep in d.episodes() {
            let g = &graphs[&ep.path.scan];
            let nodes: Vec<_> = ep.path.path.iter().map(|v| g.node(v).unwrap()).collect();
            assert!(nodes.windows(2).all(|w| g.is_adjacent(w[0], w[1])));
            if split.has_gold() {
                assert!(nodes.len() >= 3);
            } else {
                assert_eq!(nodes.len(), 1);
            }
        }
    }
    let categories = Categories::load(&data).unwrap();
    let boxes = load_scan_boxes(&data, a).unwrap();
    let annotations: usize = boxes.iter().map(Vec::len).sum();
    assert!(annotations > 12);
    for o in boxes.iter().flatten() {
        assert!(categories.class_of(&o.name).is_some(), "{}", o.name);
        assert!(!o.views.is_empty());
    }
    assert_eq!(categories.class_of("unknown"), Some(0));
    assert_eq!(categories.class_of("kitchen#cabinet"), Some(7));
    assert!(verify_with(&data, &data.manifest_file()).unwrap().ok());
    // The reference data's pinned checksums are not the synthetic world's.
    assert!(!verify(&data).unwrap().ok());
}
