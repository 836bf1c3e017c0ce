//! Ground-truth panoramas on the synthetic world, whose objects are cubes at known places.

use nalgebra::Vector3;
use r2r::categories::Categories;
use r2r::connectivity::load_graph;
use r2r::observation::detections::{DetectionSettings, DETECTED_ID_BASE};
use r2r::observation::features::{view_features, FEATURE_DIM};
use r2r::observation::layered::{self, LAYERED_FEATURE_DIM};
use r2r::observation::painting::Layers;
use r2r::observation::pano::PanoSize;
use r2r::observation::store::{GroundTruth, ObsSettings, Origin};
use r2r::DataDir;

fn world() -> (tempfile::TempDir, r2r::synthetic::SyntheticWorld) {
    let tmp = tempfile::tempdir().unwrap();
    let w = r2r::synthetic::write(tmp.path(), 3).unwrap();
    (tmp, w)
}

/// The own annotations only, without detections.
fn own() -> ObsSettings {
    ObsSettings {
        size: PanoSize::DEFAULT,
        layers: Layers::Own,
        detections: None,
    }
}

#[test]
fn objects_appear_in_their_direction_at_their_distance() {
    let (tmp, w) = world();
    let data = DataDir::open(tmp.path()).unwrap();
    let cats = Categories::load(&data).unwrap();
    let gt = GroundTruth::build(&data, &cats, own()).unwrap();
    assert_eq!(gt.num_viewpoints(), 18);
    let g = load_graph(&data, "synthA").unwrap();
    let mut checked = 0;
    for node in 0..g.len() as u32 {
        let eye = Vector3::from(g.position(node));
        let pano = gt.pano("synthA", node).unwrap();
        // The nearest object within the annotation radius is never hidden by another.
        let Some(o) = w.objects[0]
            .iter()
            .filter(|o| (Vector3::from(o.centre) - eye).norm() < 2.5)
            .min_by(|a, b| {
                let da = (Vector3::from(a.centre) - eye).norm();
                let db = (Vector3::from(b.centre) - eye).norm();
                da.total_cmp(&db)
            })
        else {
            continue;
        };
        let dir = Vector3::from(o.centre) - eye;
        let p = pano.size.pixel_of_direction(&dir);
        let class = cats.class_of(o.name).unwrap();
        assert_eq!(pano.class[p], class, "node {node}, object {}", o.id);
        assert_eq!(u32::from(pano.instance[p]), o.id);
        assert!((f64::from(pano.depth[p]) - dir.norm()).abs() < 0.3);
        checked += 1;
    }
    assert!(checked >= 6, "only {checked} viewpoints checked");
    let f = gt.features("synthA", 0).unwrap();
    assert_eq!(f.len(), FEATURE_DIM);
    assert!(f.iter().any(|&x| x > 0.0));
    let again = view_features(gt.pano("synthA", 0).unwrap(), gt.frusta());
    assert_eq!(f, again.as_slice());
}

#[test]
fn the_far_layer_adds_objects_of_visible_viewpoints() {
    let (tmp, _) = world();
    let data = DataDir::open(tmp.path()).unwrap();
    let cats = Categories::load(&data).unwrap();
    let near = GroundTruth::build(&data, &cats, own()).unwrap();
    let far = GroundTruth::build(
        &data,
        &cats,
        ObsSettings {
            layers: Layers::OwnAndFar { radius_m: 4.5 },
            ..own()
        },
    )
    .unwrap();
    let painted = |gt: &GroundTruth| -> usize {
        (0..12)
            .map(|n| {
                gt.pano("synthA", n)
                    .unwrap()
                    .class
                    .iter()
                    .filter(|&&c| c != 0)
                    .count()
            })
            .sum()
    };
    assert!(painted(&far) > painted(&near));
    // Own objects keep their pixels: the far layer only paints behind them or into void.
    for n in 0..12 {
        let (a, b) = (
            near.pano("synthA", n).unwrap(),
            far.pano("synthA", n).unwrap(),
        );
        for p in 0..a.class.len() {
            if a.class[p] != 0 {
                assert!(b.depth[p] <= a.depth[p]);
            }
        }
    }
}

#[test]
fn the_cache_serves_only_matching_settings_and_data() {
    let (tmp, _) = world();
    let data = DataDir::open(tmp.path()).unwrap();
    let cats = Categories::load(&data).unwrap();
    let cache = tempfile::tempdir().unwrap();
    let (built, origin) =
        GroundTruth::load_or_build(&data, &cats, own(), Some(cache.path())).unwrap();
    let Origin::Built(Some(file)) = origin else {
        panic!("expected a new cache file, got {origin:?}");
    };
    let (read, origin) =
        GroundTruth::load_or_build(&data, &cats, own(), Some(cache.path())).unwrap();
    assert_eq!(origin, Origin::Cached(file.clone()));
    for n in 0..12 {
        assert_eq!(built.pano("synthA", n), read.pano("synthA", n));
        assert_eq!(built.features("synthA", n), read.features("synthA", n));
    }
    // Other settings: another file.
    let small = ObsSettings {
        size: PanoSize {
            height: 16,
            width: 32,
        },
        ..own()
    };
    let (_, origin) = GroundTruth::load_or_build(&data, &cats, small, Some(cache.path())).unwrap();
    assert!(matches!(origin, Origin::Built(Some(ref f)) if *f != file));
    // Changed data (here its manifest): another file.
    let manifest = tmp.path().join("MANIFEST.sha256");
    let mut text = std::fs::read_to_string(&manifest).unwrap();
    text.push('\n');
    std::fs::write(&manifest, text).unwrap();
    let (_, origin) = GroundTruth::load_or_build(&data, &cats, own(), Some(cache.path())).unwrap();
    assert!(matches!(origin, Origin::Built(Some(ref f)) if *f != file));
    // A damaged cache file is rebuilt, not trusted.
    std::fs::write(&file, b"garbage").unwrap();
    std::fs::write(
        &manifest,
        std::fs::read_to_string(&manifest)
            .unwrap()
            .trim_end()
            .to_string()
            + "\n",
    )
    .unwrap();
    let (again, _) = GroundTruth::load_or_build(&data, &cats, own(), Some(cache.path())).unwrap();
    assert_eq!(again.pano("synthA", 3), built.pano("synthA", 3));
}

/// Pixels the detections painted where the annotations left void, and pixels of detected
/// objects that match no annotation.
fn densified(before: &GroundTruth, after: &GroundTruth) -> (usize, usize) {
    let (mut added, mut detected) = (0, 0);
    for scan in ["synthA", "synthB"] {
        for n in 0..before.num_viewpoints_of(scan).unwrap() as u32 {
            let (a, b) = (before.pano(scan, n).unwrap(), after.pano(scan, n).unwrap());
            for p in 0..a.class.len() {
                if a.class[p] != 0 {
                    // Annotations stay where they are, unless a nearer detection covers them.
                    assert!(b.class[p] != 0 && b.depth[p] <= a.depth[p]);
                } else if b.class[p] != 0 {
                    added += 1;
                }
                if b.instance[p] >= DETECTED_ID_BASE {
                    detected += 1;
                }
            }
        }
    }
    (added, detected)
}

#[test]
fn detections_densify_the_structure_behind_and_beside_the_annotations() {
    let (tmp, _) = world();
    let data = DataDir::open(tmp.path()).unwrap();
    let cats = Categories::load(&data).unwrap();
    let before = GroundTruth::build(&data, &cats, own()).unwrap();
    let with = |d: DetectionSettings| ObsSettings {
        detections: Some(d),
        ..own()
    };
    let after = GroundTruth::build(&data, &cats, with(DetectionSettings::default())).unwrap();
    // Cubes detected beyond the annotation radius of a viewpoint are annotated at others:
    // the ray through their box finds them in the object map, with their ids.
    let (added, detected) = densified(&before, &after);
    assert!(added > 0 && detected == 0, "{added} {detected}");
    let r = after.report();
    assert!(r.placement.ray > 0 && r.placement.matched > 0, "{r:?}");
    assert!(r.non_void_share > before.report().non_void_share);
    // The unconfident false tv of every viewpoint is in neither layer.
    assert_eq!(r.placement.confident, r.placement.detections - 18);
    assert!(after
        .detections("synthA", 0)
        .unwrap()
        .iter()
        .all(|d| d.confidence >= 0.5));
    // Without the ray match, their ground contact places them, as detected objects.
    let no_ray = DetectionSettings {
        ray_match_m: 0.0,
        ..DetectionSettings::default()
    };
    let contact = GroundTruth::build(&data, &cats, with(no_ray)).unwrap();
    let (added, detected) = densified(&before, &contact);
    assert!(added > 0 && detected > 0, "{added} {detected}");
    let r = contact.report();
    assert!(r.placement.contact > 0 && r.placement.ray == 0, "{r:?}");
}

#[test]
fn every_layer_is_in_the_v2_features_and_survives_the_cache() {
    let (tmp, _) = world();
    let data = DataDir::open(tmp.path()).unwrap();
    let cats = Categories::load(&data).unwrap();
    let cache = tempfile::tempdir().unwrap();
    let settings = ObsSettings::default();
    let (built, _) =
        GroundTruth::load_or_build(&data, &cats, settings, Some(cache.path())).unwrap();
    let (read, origin) =
        GroundTruth::load_or_build(&data, &cats, settings, Some(cache.path())).unwrap();
    assert!(matches!(origin, Origin::Cached(_)), "{origin:?}");
    assert_eq!(built.vocab().words(), read.vocab().words());
    assert_eq!(built.vocab().id("chairs"), read.vocab().id("chairs"));
    assert_eq!(built.report(), read.report());
    let mut words = 0;
    for scan in ["synthA", "synthB"] {
        assert_eq!(built.is_train_scan(scan), read.is_train_scan(scan));
        for n in 0..built.num_viewpoints_of(scan).unwrap() as u32 {
            let f = built.layered_features(scan, n).unwrap();
            assert_eq!(f.len(), LAYERED_FEATURE_DIM);
            assert_eq!(f, read.layered_features(scan, n).unwrap());
            assert_eq!(&f[..FEATURE_DIM], built.features(scan, n).unwrap());
            let obs = built.observation(scan, n).unwrap();
            assert_eq!(f, layered::features(&obs, built.frusta()));
            for v in 0..36 {
                assert_eq!(built.caption(scan, n, v), read.caption(scan, n, v));
                let bag = built.words(scan, n).unwrap().view(v).to_vec();
                words += bag.len();
                let lang = layered::language_view(&f, v);
                assert_eq!(lang.iter().filter(|&&x| x == 1.0).count(), bag.len());
            }
            assert_eq!(built.detections(scan, n), read.detections(scan, n));
        }
    }
    assert!(words > 0);
    assert!(built.caption("synthA", 0, 36).is_none() && built.caption("nope", 0, 0).is_none());
    // The train scan's captions decode back to a caption of theirs.
    let index = built.train_language_index();
    assert!(!index.is_empty());
    let words = built.words("synthA", 0).unwrap();
    let ix = (0..36).find(|&v| !words.view(v).is_empty()).unwrap();
    let mut probs = vec![0.0; 512];
    for &w in words.view(ix) {
        probs[usize::from(w)] = 1.0;
    }
    let (caption, similarity) = index.nearest(&probs).unwrap();
    assert!((similarity - 1.0).abs() < 1e-6, "{caption}");
    assert_eq!(built.vocab().encode(caption), words.view(ix));
}
