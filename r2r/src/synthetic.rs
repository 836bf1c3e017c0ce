//! A tiny synthetic world written in the real file formats, for fast tests.
//!
//! Two scans: `synthA`, a 4x3 grid of rooms 2 m apart with one excluded viewpoint and one
//! missing door, and `synthB`, a corridor of six viewpoints. Objects are cubes at known
//! positions; their REVERIE boxes are the projections of the cubes into the 36 views with
//! the simulator's camera conventions, for every viewpoint within 3 m. The R2R splits hold
//! shortest paths with template instructions naming the objects passed (train and val_seen
//! on `synthA`, val_unseen on `synthB`, test with start viewpoints only). LangNav's file of
//! each scan captions every view by the names of the cubes whose centres it sees ("a room
//! with a chair and a bed", "an empty room") and lists the boxes of the cubes with a COCO
//! class within 4.5 m as confident detections (so some lie beyond the annotation radius),
//! plus one unconfident false `tv` per viewpoint.

use std::io;
use std::path::Path;

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};

use crate::connectivity::RawViewpoint;
use crate::geometry::{Camera, NUM_VIEWS, VIEW_HEIGHT, VIEW_WIDTH};
use crate::manifest::{format_manifest, sha256_file, ManifestEntry};
use crate::navgraph::NavGraph;

/// A cube-shaped object of the synthetic world.
#[derive(Debug, Clone)]
pub struct SyntheticObject {
    /// Building-unique id.
    pub id: u32,
    /// Raw category name (with spaces).
    pub name: &'static str,
    /// Centre in world coordinates.
    pub centre: [f64; 3],
    /// Half the edge length.
    pub half_size: f64,
}

/// What [`write`] produced, for tests to compare against.
#[derive(Debug, Clone)]
pub struct SyntheticWorld {
    /// Scan ids.
    pub scans: Vec<String>,
    /// The objects of each scan, in the order of `scans`.
    pub objects: Vec<Vec<SyntheticObject>>,
}

/// Raw names used by the synthetic world and their mpcat40 class.
const NAMES: [(&str, u8); 8] = [
    ("chair", 3),
    ("door", 4),
    ("dining table", 5),
    ("picture", 6),
    ("kitchen cabinet", 7),
    ("sofa", 10),
    ("bed", 11),
    ("plant", 14),
];

/// The mpcat40 class names (0 void .. 40 misc, 41 unlabeled).
const MPCAT40: [&str; 42] = [
    "void",
    "wall",
    "floor",
    "chair",
    "door",
    "table",
    "picture",
    "cabinet",
    "cushion",
    "window",
    "sofa",
    "bed",
    "curtain",
    "chest_of_drawers",
    "plant",
    "sink",
    "stairs",
    "ceiling",
    "toilet",
    "stool",
    "towel",
    "mirror",
    "tv_monitor",
    "shower",
    "column",
    "bathtub",
    "counter",
    "fireplace",
    "lighting",
    "beam",
    "railing",
    "shelving",
    "blinds",
    "gym_equipment",
    "seating",
    "board_panel",
    "furniture",
    "appliances",
    "clothes",
    "objects",
    "misc",
    "unlabeled",
];

/// Where LangNav's files go.
const LANGNAV: &str = "LangNav/r2r_blip_DETR_vis2text";

/// The COCO class DETR would give a raw name of the synthetic world, where it has one.
const COCO_NAMES: [(&str, &str); 5] = [
    ("chair", "chair"),
    ("dining table", "dining table"),
    ("sofa", "couch"),
    ("bed", "bed"),
    ("plant", "potted plant"),
];

/// Captions see this far.
const CAPTION_RADIUS: f64 = 4.5;

/// The annotation radius of REVERIE's boxes.
const BOX_RADIUS: f64 = 3.0;
/// Camera height above the floor.
const CAMERA_HEIGHT: f64 = 1.5;

/// Writes the synthetic world into `dir` (created if needed) and returns its description.
pub fn write(dir: &Path, seed: u64) -> io::Result<SyntheticWorld> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for sub in ["connectivity", "R2R", "REVERIE/BBox", LANGNAV, "matterport"] {
        std::fs::create_dir_all(dir.join(sub))?;
    }
    let scans = vec!["synthA".to_string(), "synthB".to_string()];
    let layouts = [grid_layout(&mut rng), corridor_layout(&mut rng)];
    let mut objects = Vec::new();
    let mut graphs = Vec::new();
    for (scan, layout) in scans.iter().zip(&layouts) {
        let raw = layout.raw_viewpoints(scan);
        write_json(
            &dir.join("connectivity")
                .join(format!("{scan}_connectivity.json")),
            &serde_json::to_value(&raw).map_err(io::Error::other)?,
        )?;
        let graph = NavGraph::from_raw(scan, &raw).map_err(io::Error::other)?;
        let objs = place_objects(&mut rng, layout);
        let mut langnav = serde_json::Map::new();
        for node in 0..graph.len() as u32 {
            let boxes = boxes_seen_from(graph.position(node), &objs);
            let vp = graph.id(node).to_string();
            write_json(
                &dir.join("REVERIE/BBox").join(format!("{scan}_{vp}.json")),
                &json!({ vp.clone(): boxes }),
            )?;
            langnav.insert(vp, langnav_views(graph.position(node), &objs));
        }
        write_json(
            &dir.join(LANGNAV).join(format!("{scan}.json")),
            &Value::Object(langnav),
        )?;
        objects.push(objs);
        graphs.push(graph);
    }
    std::fs::write(dir.join("connectivity/scans.txt"), scans.join("\n") + "\n")?;
    let splits: [(&str, usize, usize, bool); 4] = [
        ("train", 0, 12, true),
        ("val_seen", 0, 4, true),
        ("val_unseen", 1, 5, true),
        ("test", 0, 3, false),
    ];
    let mut next_id = 100;
    for (name, g, count, gold) in splits {
        let paths = sample_paths(&mut rng, &graphs[g], &objects[g], count, &mut next_id, gold);
        write_json(
            &dir.join(format!("R2R/R2R_{name}.json")),
            &Value::Array(paths),
        )?;
    }
    write_categories(dir)?;
    write_own_manifest(dir)?;
    Ok(SyntheticWorld { scans, objects })
}

struct Layout {
    positions: Vec<[f64; 3]>,
    included: Vec<bool>,
    edges: Vec<(usize, usize)>,
}

fn grid_layout(rng: &mut ChaCha8Rng) -> Layout {
    let (w, h) = (4usize, 3usize);
    let mut positions = Vec::new();
    for y in 0..h {
        for x in 0..w {
            positions.push([
                x as f64 * 2.0 + rng.random_range(-0.2..0.2),
                y as f64 * 2.0 + rng.random_range(-0.2..0.2),
                CAMERA_HEIGHT + rng.random_range(-0.05..0.05),
            ]);
        }
    }
    let mut edges = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if x + 1 < w {
                edges.push((i, i + 1));
            }
            // One missing door, so that shortest paths are not always straight.
            if y + 1 < h && !(x == 1 && y == 0) {
                edges.push((i, i + w));
            }
        }
    }
    // An excluded viewpoint next to room 0, connected only to it.
    positions.push([0.7, 0.6, CAMERA_HEIGHT]);
    edges.push((0, positions.len() - 1));
    let mut included = vec![true; positions.len()];
    included[positions.len() - 1] = false;
    Layout {
        positions,
        included,
        edges,
    }
}

fn corridor_layout(rng: &mut ChaCha8Rng) -> Layout {
    let positions: Vec<[f64; 3]> = (0..6)
        .map(|i| {
            [
                rng.random_range(-0.1..0.1),
                i as f64 * 1.8,
                CAMERA_HEIGHT + i as f64 * 0.1,
            ]
        })
        .collect();
    let edges = (0..5).map(|i| (i, i + 1)).collect();
    Layout {
        included: vec![true; positions.len()],
        positions,
        edges,
    }
}

impl Layout {
    fn raw_viewpoints(&self, scan: &str) -> Vec<RawViewpoint> {
        let n = self.positions.len();
        (0..n)
            .map(|i| {
                let p = self.positions[i];
                let mut unobstructed = vec![false; n];
                for &(a, b) in &self.edges {
                    if a == i {
                        unobstructed[b] = true;
                    }
                    if b == i {
                        unobstructed[a] = true;
                    }
                }
                let visible = (0..n)
                    .map(|j| j != i && dist(p, self.positions[j]) < 4.5)
                    .collect();
                RawViewpoint {
                    image_id: viewpoint_id(scan, i),
                    pose: vec![
                        1.0, 0.0, 0.0, p[0], 0.0, 1.0, 0.0, p[1], 0.0, 0.0, 1.0, p[2], 0.0, 0.0,
                        0.0, 1.0,
                    ],
                    included: self.included[i],
                    visible,
                    unobstructed,
                    height: Some(CAMERA_HEIGHT),
                }
            })
            .collect()
    }
}

/// A 32-hex-digit id like Matterport's, derived from the scan and index.
fn viewpoint_id(scan: &str, i: usize) -> String {
    let tag = scan
        .bytes()
        .fold(0u64, |h, b| h.wrapping_mul(31).wrapping_add(b as u64));
    format!("{:016x}{:016x}", tag, i as u64 + 1)
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Two objects per included room, offset from the viewpoint, at varied heights.
fn place_objects(rng: &mut ChaCha8Rng, layout: &Layout) -> Vec<SyntheticObject> {
    let mut objects = Vec::new();
    for (i, p) in layout.positions.iter().enumerate() {
        if !layout.included[i] {
            continue;
        }
        for _ in 0..2 {
            let (name, _) = NAMES[rng.random_range(0..NAMES.len())];
            let angle: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let r: f64 = rng.random_range(0.8..1.6);
            objects.push(SyntheticObject {
                id: objects.len() as u32 + 1,
                name,
                centre: [
                    p[0] + r * angle.cos(),
                    p[1] + r * angle.sin(),
                    p[2] - CAMERA_HEIGHT + rng.random_range(0.3..1.8),
                ],
                half_size: rng.random_range(0.15..0.4),
            });
        }
    }
    objects
}

/// The REVERIE entries of every object within 3 m of `eye`: the box of its projected
/// cube corners in each view where the cube is in front of the camera and on the image.
fn boxes_seen_from(eye: [f64; 3], objects: &[SyntheticObject]) -> Value {
    let eye = Vector3::from(eye);
    let mut out = serde_json::Map::new();
    for o in objects {
        let c = Vector3::from(o.centre);
        if (c - eye).norm() > BOX_RADIUS {
            continue;
        }
        let mut views = Vec::new();
        let mut boxes = Vec::new();
        for ix in 0..NUM_VIEWS {
            if let Some(b) = cube_box(&Camera::of_view(ix), &(c - eye), o.half_size) {
                views.push(ix);
                boxes.push(b);
            }
        }
        if !views.is_empty() {
            out.insert(
                o.id.to_string(),
                json!({"name": o.name.replace(' ', "#"), "visible_pos": views, "bbox2d": boxes}),
            );
        }
    }
    Value::Object(out)
}

/// LangNav's 36 views of a viewpoint: captions naming the cubes whose centres each view
/// sees (nearest first), and detections of those with a COCO class.
fn langnav_views(eye: [f64; 3], objects: &[SyntheticObject]) -> Value {
    let eye = Vector3::from(eye);
    let mut views = serde_json::Map::new();
    for ix in 0..NUM_VIEWS {
        let cam = Camera::of_view(ix);
        let mut seen: Vec<(f64, &SyntheticObject)> = objects
            .iter()
            .filter_map(|o| {
                let c = Vector3::from(o.centre) - eye;
                let (u, v) = cam.project(&c)?;
                let on_image = (0.0..VIEW_WIDTH).contains(&u) && (0.0..VIEW_HEIGHT).contains(&v);
                (on_image && c.norm() <= CAPTION_RADIUS).then_some((c.norm(), o))
            })
            .collect();
        seen.sort_by(|a, b| a.0.total_cmp(&b.0));
        let names: Vec<&str> = seen.iter().map(|(_, o)| o.name).take(2).collect();
        let caption = match names.as_slice() {
            [] => "an empty room with a white wall".to_string(),
            [a] => format!("a room with a {a}"),
            [a, b, ..] => format!("a room with a {a} and a {b}"),
        };
        let mut dets = Vec::new();
        for (d, o) in &seen {
            let Some(&(_, coco)) = COCO_NAMES.iter().find(|(n, _)| *n == o.name) else {
                continue;
            };
            if let Some([x, y, w, h]) =
                cube_box(&cam, &(Vector3::from(o.centre) - eye), o.half_size)
            {
                dets.push(json!({
                    "obj_class": coco,
                    "coordinates": format!("{x} {y} {} {}", x + w, y + h),
                    "confidence": format!("{:.2}", 0.95 - 0.1 * d),
                    "caption": format!("a {}", o.name),
                }));
            }
        }
        if ix == 13 {
            dets.push(json!({
                "obj_class": "tv",
                "coordinates": "100 100 200 180",
                "confidence": "0.35",
                "caption": "a television",
            }));
        }
        views.insert(
            ix.to_string(),
            json!({"global_cap": caption, "dense_cap": dets}),
        );
    }
    Value::Object(views)
}

fn cube_box(cam: &Camera, centre: &Vector3<f64>, half: f64) -> Option<[i64; 4]> {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for corner in 0..8 {
        let offset = Vector3::new(
            if corner & 1 == 0 { -half } else { half },
            if corner & 2 == 0 { -half } else { half },
            if corner & 4 == 0 { -half } else { half },
        );
        let (u, v) = cam.project(&(centre + offset))?;
        lo = [lo[0].min(u), lo[1].min(v)];
        hi = [hi[0].max(u), hi[1].max(v)];
    }
    let x0 = lo[0].clamp(0.0, VIEW_WIDTH);
    let y0 = lo[1].clamp(0.0, VIEW_HEIGHT);
    let x1 = hi[0].clamp(0.0, VIEW_WIDTH);
    let y1 = hi[1].clamp(0.0, VIEW_HEIGHT);
    // The centre must be on the image, as REVERIE lists views that see the object.
    let (cu, cv) = cam.project(centre)?;
    let on_image = (0.0..VIEW_WIDTH).contains(&cu) && (0.0..VIEW_HEIGHT).contains(&cv);
    if !on_image || x1 - x0 < 1.0 || y1 - y0 < 1.0 {
        return None;
    }
    Some([
        x0.round() as i64,
        y0.round() as i64,
        (x1 - x0).round() as i64,
        (y1 - y0).round() as i64,
    ])
}

fn sample_paths(
    rng: &mut ChaCha8Rng,
    graph: &NavGraph,
    objects: &[SyntheticObject],
    count: usize,
    next_id: &mut u64,
    gold: bool,
) -> Vec<Value> {
    let n = graph.len() as u32;
    let mut out = Vec::new();
    while out.len() < count {
        let a = rng.random_range(0..n);
        let b = rng.random_range(0..n);
        let path = graph.shortest_path(a, b);
        if path.len() < 3 || path.len() > 7 {
            continue;
        }
        let ids: Vec<&str> = path.iter().map(|&x| graph.id(x)).collect();
        let near = |node: u32| {
            let p = graph.position(node);
            objects
                .iter()
                .min_by(|x, y| dist(x.centre, p).total_cmp(&dist(y.centre, p)))
                .map(|o| o.name)
                .unwrap_or("wall")
        };
        let (first, last) = (near(path[0]), near(path[path.len() - 1]));
        let instructions: Vec<String> = vec![
            format!("Walk past the {first} and stop next to the {last}."),
            format!("Go forward, turn at the {first}, wait by the {last}."),
            format!("Leave the {first} behind you and find the {last}."),
        ];
        let heading = rng.random_range(0.0..std::f64::consts::TAU);
        let distance = crate::metrics::path_length(graph, &path);
        let path_json: Vec<&str> = if gold { ids } else { vec![ids[0]] };
        let mut entry = json!({
            "scan": graph.scan(),
            "path_id": *next_id,
            "path": path_json,
            "heading": (heading * 1000.0).round() / 1000.0,
            "instructions": instructions,
        });
        if gold {
            entry["distance"] = json!((distance * 100.0).round() / 100.0);
        }
        *next_id += 1;
        out.push(entry);
    }
    out
}

fn write_categories(dir: &Path) -> io::Result<()> {
    let header = "index\traw_category\tcategory\tcount\tnyuId\tnyu40id\teigen13id\tnyuClass\tnyu40class\teigen13class\tModelNet40\tModelNet10\tShapeNetCore55\tsynsetoffset\twnsynsetid\twnsynsetkey\tmpcat40index\tmpcat40";
    let mut map = vec![header.to_string()];
    for (i, (name, class)) in NAMES.iter().enumerate() {
        map.push(format!(
            "{}\t{name}\t{name}\t1\t\t\t\t\t\t\t\t\t\t\t\t\t{class}\t{}",
            i + 1,
            MPCAT40[*class as usize]
        ));
    }
    map.push(format!(
        "{}\tunknown\tunknown\t1\t\t\t\t\t\t\t\t\t\t\t\t\t41\tunlabeled",
        NAMES.len() + 1
    ));
    std::fs::write(
        dir.join("matterport/category_mapping.tsv"),
        map.join("\n") + "\n",
    )?;
    let mut cats = vec!["mpcat40index\tmpcat40\thex\twnsynsetkey\tnyu40\tskip\tlabels".to_string()];
    for (i, name) in MPCAT40.iter().enumerate() {
        let c = (i * 53 % 256) as u8;
        cats.push(format!(
            "{i}\t{name}\t#{:02x}{:02x}{:02x}\t\t\t\t",
            c,
            255 - c,
            (i * 97 % 256) as u8
        ));
    }
    std::fs::write(dir.join("matterport/mpcat40.tsv"), cats.join("\n") + "\n")
}

fn write_json(path: &Path, v: &Value) -> io::Result<()> {
    std::fs::write(path, serde_json::to_vec(v).map_err(io::Error::other)?)
}

/// Writes `MANIFEST.sha256` over every file written so far.
fn write_own_manifest(dir: &Path) -> io::Result<()> {
    let mut entries = Vec::new();
    for sub in ["R2R", "connectivity", "REVERIE/BBox", LANGNAV, "matterport"] {
        let mut files: Vec<_> = std::fs::read_dir(dir.join(sub))?
            .filter_map(|e| e.ok())
            .filter(|e| e.path().is_file())
            .collect();
        files.sort_by_key(|e| e.file_name());
        for f in files {
            entries.push(ManifestEntry {
                path: format!("{sub}/{}", f.file_name().to_string_lossy()),
                sha256: sha256_file(&f.path())?,
            });
        }
    }
    std::fs::write(dir.join("MANIFEST.sha256"), format_manifest(&entries))
}
