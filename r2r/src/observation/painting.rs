//! Ground-truth semantic panoramas of a viewpoint, painted from the annotations.
//!
//! The own layer paints every object annotated at the viewpoint (REVERIE's boxes, within
//! 3 m) into the pixels whose centres fall inside its box in each view that sees it; depth
//! is the distance to the object's triangulated centroid and nearer objects win (z-buffer).
//! The optional far layer adds objects annotated at viewpoints that the connectivity file
//! marks visible from this one within a radius, drawn from the object map as the angular
//! footprint of their extent, behind anything nearer.
//! The detection layer, when given, paints every box of every placed detection
//! ([`super::detections`]) at the object's depth, through the same z-buffer: a detection in
//! front of an annotation covers it, one behind it stays hidden. [`ZStats`] counts which.

use std::fmt;
use std::str::FromStr;

use nalgebra::Vector3;
use rustc_hash::FxHashSet;
use serde::{Deserialize, Serialize};

use super::detections::{DetectedObject, DetectionSettings};
use super::pano::{Frusta, PanoSize, SemanticPano};
use crate::boxes::{ObjectBoxes, ObjectId};
use crate::categories::Class;
use crate::geometry::heading_elevation;
use crate::navgraph::{NavGraph, Node};
use crate::objects::{MapObject, ObjectMap};

/// What determines a ground-truth observation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObsSettings {
    /// Panorama size.
    pub size: PanoSize,
    /// Which annotations are drawn.
    pub layers: Layers,
    /// How detections are painted into the structure; `None` paints the annotations only
    /// (the structure before v2). The detection layer keeps the detections at least
    /// `min_confidence` confident either way (the default's when `None`).
    pub detections: Option<DetectionSettings>,
}

impl Default for ObsSettings {
    /// The default: 32x64 panoramas with the far layer within 4 m, the setting with the
    /// largest grounding gap in `vln-bench obs grounding --split val_unseen --settings`
    /// (`docs/decisions/far-layer-radius.md`), and the detections painted with their default
    /// settings.
    fn default() -> Self {
        ObsSettings {
            size: PanoSize::DEFAULT,
            layers: Layers::OwnAndFar { radius_m: 4.0 },
            detections: Some(DetectionSettings::default()),
        }
    }
}

impl ObsSettings {
    /// The same settings without the detections in the structure: the annotation-only
    /// panoramas of before v2.
    pub fn annotations_only(self) -> Self {
        ObsSettings {
            detections: None,
            ..self
        }
    }

    /// The confidence threshold of the detection layer.
    pub fn min_confidence(&self) -> f32 {
        self.detections.unwrap_or_default().min_confidence
    }
}

/// Which annotations a ground-truth panorama shows.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Layers {
    /// Only the objects annotated at the viewpoint itself.
    Own,
    /// Also the objects annotated at visible viewpoints within `radius_m`.
    OwnAndFar {
        /// Largest distance to a visible viewpoint whose objects are drawn.
        radius_m: f32,
    },
}

impl Layers {
    /// The settings `vln-bench obs grounding` compares.
    pub const CANDIDATES: [Layers; 6] = [
        Layers::Own,
        Layers::OwnAndFar { radius_m: 3.0 },
        Layers::OwnAndFar { radius_m: 4.0 },
        Layers::OwnAndFar { radius_m: 5.0 },
        Layers::OwnAndFar { radius_m: 7.0 },
        Layers::OwnAndFar { radius_m: 10.0 },
    ];
}

impl fmt::Display for Layers {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Layers::Own => f.write_str("own"),
            Layers::OwnAndFar { radius_m } => write!(f, "far:{radius_m}"),
        }
    }
}

impl FromStr for Layers {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "own" {
            return Ok(Layers::Own);
        }
        let radius = s
            .strip_prefix("far:")
            .and_then(|r| r.parse::<f32>().ok())
            .filter(|r| r.is_finite() && *r > 0.0);
        match radius {
            Some(radius_m) => Ok(Layers::OwnAndFar { radius_m }),
            None => Err(format!(
                "unknown layer setting {s:?} (expected `own` or `far:<metres>`, e.g. far:5)"
            )),
        }
    }
}

/// Paints the ground-truth panoramas of one scan.
pub struct ScanPainter<'a> {
    frusta: &'a Frusta,
    graph: &'a NavGraph,
    boxes: &'a [Vec<ObjectBoxes>],
    map: &'a ObjectMap,
    detected: &'a [Vec<DetectedObject>],
}

/// What the z-buffer did with the pixels of detection boxes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ZStats {
    /// Pixels painted by a detection where nothing was before.
    pub onto_void: usize,
    /// Pixels where a detection covered a farther annotation (or a farther detection).
    pub in_front: usize,
    /// Pixels where a detection stayed hidden behind something nearer (or as near).
    pub hidden: usize,
}

impl ZStats {
    /// Adds another count.
    pub fn add(&mut self, o: &ZStats) {
        self.onto_void += o.onto_void;
        self.in_front += o.in_front;
        self.hidden += o.hidden;
    }
}

impl<'a> ScanPainter<'a> {
    /// A painter for the scan of `graph`; `boxes` are indexed by node, `map` is the scan's
    /// object map.
    pub fn new(
        frusta: &'a Frusta,
        graph: &'a NavGraph,
        boxes: &'a [Vec<ObjectBoxes>],
        map: &'a ObjectMap,
    ) -> Self {
        ScanPainter {
            frusta,
            graph,
            boxes,
            map,
            detected: &[],
        }
    }

    /// The same painter, painting also the placed detections (indexed by node).
    pub fn with_detections(self, detected: &'a [Vec<DetectedObject>]) -> Self {
        ScanPainter { detected, ..self }
    }

    /// The ground-truth panorama of `node`.
    pub fn paint(&self, node: Node, layers: Layers) -> SemanticPano {
        self.paint_counted(node, layers).0
    }

    /// The ground-truth panorama of `node` and what the z-buffer did with its detections.
    pub fn paint_counted(&self, node: Node, layers: Layers) -> (SemanticPano, ZStats) {
        let size = self.frusta.size();
        let mut canvas = Canvas::new(size);
        let eye = Vector3::from(self.graph.position(node));
        let own = self
            .boxes
            .get(node as usize)
            .map(Vec::as_slice)
            .unwrap_or(&[]);
        for o in own {
            let Some(obj) = self.map.get(o.id) else {
                continue;
            };
            if obj.class == 0 {
                continue;
            }
            let depth = (obj.centroid - eye).norm() as f32;
            for vb in &o.views {
                let [x, y, w, h] = vb.bbox;
                for fp in self.frusta.view(vb.view as usize) {
                    if fp.u >= x && fp.u < x + w && fp.v >= y && fp.v < y + h {
                        canvas.put(fp.pixel as usize, obj.class, depth, o.id);
                    }
                }
            }
        }
        if let Layers::OwnAndFar { radius_m } = layers {
            for obj in self.far_objects(node, own, f64::from(radius_m)) {
                paint_extent(&mut canvas, &eye, obj);
            }
        }
        let mut z = ZStats::default();
        for obj in self
            .detected
            .get(node as usize)
            .map(Vec::as_slice)
            .unwrap_or(&[])
        {
            for (view, [x1, y1, x2, y2]) in &obj.boxes {
                for fp in self.frusta.view(usize::from(*view)) {
                    if fp.u >= *x1 && fp.u < *x2 && fp.v >= *y1 && fp.v < *y2 {
                        let p = fp.pixel as usize;
                        let was_void = canvas.pano.class.get(p) == Some(&0);
                        if canvas.put_instance(p, obj.class, obj.depth, obj.instance) {
                            if was_void {
                                z.onto_void += 1;
                            } else {
                                z.in_front += 1;
                            }
                        } else {
                            z.hidden += 1;
                        }
                    }
                }
            }
        }
        (canvas.pano, z)
    }

    /// Objects annotated at visible viewpoints within `radius` that are not annotated here,
    /// in id order.
    fn far_objects(&self, node: Node, own: &[ObjectBoxes], radius: f64) -> Vec<&'a MapObject> {
        let own_ids: FxHashSet<ObjectId> = own.iter().map(|o| o.id).collect();
        let mut ids: Vec<ObjectId> = self
            .graph
            .visible(node)
            .iter()
            .filter(|&&w| self.graph.edge_length(node, w) <= radius)
            .filter_map(|&w| self.boxes.get(w as usize))
            .flatten()
            .map(|o| o.id)
            .filter(|id| !own_ids.contains(id))
            .collect();
        ids.sort_unstable();
        ids.dedup();
        ids.iter()
            .filter_map(|&id| self.map.get(id))
            .filter(|o| o.class != 0)
            .collect()
    }
}

/// A panorama being painted, with its z-buffer.
struct Canvas {
    pano: SemanticPano,
    zbuf: Vec<f32>,
}

impl Canvas {
    fn new(size: PanoSize) -> Self {
        Canvas {
            pano: SemanticPano::blank(size),
            zbuf: vec![f32::INFINITY; size.pixels()],
        }
    }

    fn put(&mut self, pixel: usize, class: Class, depth: f32, id: ObjectId) {
        self.put_instance(pixel, class, depth, u16::try_from(id).unwrap_or(u16::MAX));
    }

    /// Paints the pixel when `depth` is nearer than what it shows; says whether it did.
    fn put_instance(&mut self, pixel: usize, class: Class, depth: f32, instance: u16) -> bool {
        let Some(z) = self.zbuf.get_mut(pixel) else {
            return false;
        };
        if depth >= *z {
            return false;
        }
        *z = depth;
        if let (Some(c), Some(d), Some(i)) = (
            self.pano.class.get_mut(pixel),
            self.pano.depth.get_mut(pixel),
            self.pano.instance.get_mut(pixel),
        ) {
            *c = class;
            *d = depth;
            *i = instance;
        }
        true
    }
}

/// Paints the angular footprint of an object's axis-aligned extent seen from `eye`.
fn paint_extent(canvas: &mut Canvas, eye: &Vector3<f64>, obj: &MapObject) {
    let size = canvas.pano.size;
    let to_centre = obj.centroid - eye;
    let depth = to_centre.norm();
    if depth < 1e-6 {
        return;
    }
    let (hc, _) = heading_elevation(&to_centre);
    let (mut dh_lo, mut dh_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut e_lo, mut e_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for corner in 0..8 {
        let sign = |bit: usize| if corner & bit == 0 { -1.0 } else { 1.0 };
        let offset = Vector3::new(
            sign(1) * obj.half_extent.x,
            sign(2) * obj.half_extent.y,
            sign(4) * obj.half_extent.z,
        );
        let (h, e) = heading_elevation(&(to_centre + offset));
        let dh = (h - hc + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        dh_lo = dh_lo.min(dh);
        dh_hi = dh_hi.max(dh);
        e_lo = e_lo.min(e);
        e_hi = e_hi.max(e);
    }
    let full_turn = dh_hi - dh_lo >= std::f64::consts::PI;
    let w = size.width as f64;
    let cols: Vec<usize> = if full_turn {
        (0..size.width).collect()
    } else {
        let first = ((hc + dh_lo) / std::f64::consts::TAU * w - 0.5).ceil() as i64;
        let last = ((hc + dh_hi) / std::f64::consts::TAU * w - 0.5).floor() as i64;
        (first..=last)
            .map(|c| c.rem_euclid(size.width as i64) as usize)
            .collect()
    };
    let d = depth as f32;
    for row in 0..size.height {
        let e = size.elevation(row);
        if e < e_lo || e > e_hi {
            continue;
        }
        for &col in &cols {
            canvas.put(row * size.width + col, obj.class, d, obj.id);
        }
    }
}
