//! REVERIE's per-viewpoint object boxes (`REVERIE/BBox/<scan>_<viewpoint>.json`).
//!
//! Each file holds the annotated Matterport3D objects within 3 m of one viewpoint. For each
//! object: its raw category name (`#` for spaces), the discretized views it is visible in
//! (`visible_pos`, 0..36) and one `[x, y, w, h]` box per view in the 640x480 image.

use std::collections::BTreeMap;

use rayon::prelude::*;
use serde::Deserialize;

use crate::data_dir::DataDir;
use crate::error::{Error, Result};
use crate::navgraph::NavGraph;

/// Object id, unique within a building.
pub type ObjectId = u32;

/// An object box in one discretized view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewBox {
    /// Discretized view index 0..36 (12 · elevation index + heading index).
    pub view: u8,
    /// Left, top, width, height in pixels of the 640x480 view.
    pub bbox: [f32; 4],
}

/// One annotated object as seen from one viewpoint.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectBoxes {
    /// The building-unique object id.
    pub id: ObjectId,
    /// Raw Matterport category name with spaces restored (REVERIE writes `#`).
    pub name: String,
    /// The views that see the object, with their boxes.
    pub views: Vec<ViewBox>,
}

#[derive(Deserialize)]
struct RawObject {
    name: String,
    visible_pos: Vec<i64>,
    bbox2d: Vec<Vec<f64>>,
}

/// Parses the content of one box file; `viewpoint` must be its only key.
pub fn parse_boxes(bytes: &[u8], viewpoint: &str) -> std::result::Result<Vec<ObjectBoxes>, String> {
    let raw: BTreeMap<String, BTreeMap<String, RawObject>> =
        serde_json::from_slice(bytes).map_err(|e| format!("not valid JSON for a box file: {e}"))?;
    let mut objects = Vec::new();
    for (vp, objs) in raw {
        if vp != viewpoint {
            return Err(format!("holds viewpoint {vp}, expected {viewpoint}"));
        }
        for (key, o) in objs {
            let id: ObjectId = key
                .parse()
                .map_err(|_| format!("object id {key:?} is not a number"))?;
            if o.visible_pos.len() != o.bbox2d.len() {
                return Err(format!(
                    "object {id}: {} views but {} boxes",
                    o.visible_pos.len(),
                    o.bbox2d.len()
                ));
            }
            let views = o
                .visible_pos
                .iter()
                .zip(&o.bbox2d)
                .map(|(&v, b)| match (u8::try_from(v), b.as_slice()) {
                    (Ok(view), &[x, y, w, h]) if view < 36 => Ok(ViewBox {
                        view,
                        bbox: [x as f32, y as f32, w as f32, h as f32],
                    }),
                    _ => Err(format!(
                        "object {id}: view {v} with box {b:?} (expected a view 0..36 and [x, y, w, h])"
                    )),
                })
                .collect::<std::result::Result<Vec<_>, _>>()?;
            objects.push(ObjectBoxes {
                id,
                name: o.name.replace('#', " "),
                views,
            });
        }
    }
    objects.sort_by_key(|o| o.id);
    Ok(objects)
}

/// Loads the boxes seen from one viewpoint.
pub fn load_boxes(data: &DataDir, scan: &str, viewpoint: &str) -> Result<Vec<ObjectBoxes>> {
    let file = data.boxes_file(scan, viewpoint);
    let bytes = data.read(&file)?;
    parse_boxes(&bytes, viewpoint).map_err(|m| Error::format(&file, m))
}

/// Loads the boxes of every viewpoint of a graph, indexed by node.
pub fn load_scan_boxes(data: &DataDir, graph: &NavGraph) -> Result<Vec<Vec<ObjectBoxes>>> {
    graph
        .ids()
        .par_iter()
        .map(|vp| load_boxes(data, graph.scan(), vp))
        .collect()
}
