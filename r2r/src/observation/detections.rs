//! DETR detections placed in 3D, so that the structure layer can paint them.
//!
//! A detection (at least [`DetectionSettings::min_confidence`] confident, of a COCO class
//! that maps to mpcat40) needs a depth before it can go into a panorama. In this order it
//! takes the depth of an annotated object it matches, of a mapped object on its box-centre
//! ray, or of its box's ground-contact point ([`DepthSource`]); anything else joins a placed
//! object of its class at the viewpoint whose centre lies near its ray, or is left out of the
//! structure (it stays in the detection layer). The detections of one object are then
//! merged into one, with one instance id across the scan's viewpoints. The painter
//! ([`super::painting`]) puts every box of every placed object through the panorama's
//! z-buffer after the annotations: nearer wins, so a detection in front of an annotation
//! covers it and one behind stays hidden; `obs stats` counts both.

use nalgebra::Vector3;
use rustc_hash::FxHashMap;
use serde::{Deserialize, Serialize};

use super::coco::{coco, CocoId, COCO};
use super::langnav::Detection;
use crate::boxes::ObjectBoxes;
use crate::categories::Class;
use crate::geometry::{Camera, VIEW_HEIGHT};
use crate::navgraph::{NavGraph, Node};
use crate::objects::{MapObject, ObjectMap, Placement};
use crate::stats::quantile;

/// Instance ids of detected objects that match no annotation start here (REVERIE's ids are
/// below 2,300 in every scan).
pub const DETECTED_ID_BASE: u16 = 0x8000;

/// A box bottom within this many pixels of the image's lower border is taken as cut by it.
const BOTTOM_CLIP_PX: f32 = 2.0;

/// The ray through a box bottom must point at least this steeply down (its z component over
/// its length) to meet the floor at a usable distance.
const MIN_DOWNWARD: f64 = 0.02;

/// IoU at which a detection counts as the same object as an annotated box when measuring
/// (depth errors, the convention test).
pub const EVAL_IOU: f32 = 0.5;

/// How detections become part of the structure layer.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DetectionSettings {
    /// Detections less confident than this are dropped from every layer. At 0.5 the share
    /// of the kept mapped detections that lie on an annotated box of their class stops
    /// rising while 23.5 of the 58 detections per viewpoint remain
    /// (`docs/decisions/detection-confidence.md`).
    pub min_confidence: f32,
    /// IoU with a same-class annotated box in the same view at which a detection takes that
    /// object's depth and id. Looser than [`EVAL_IOU`]: DETR's boxes and the annotations'
    /// differ in how much of a partly seen object they cover, and a loose match only
    /// borrows a depth that is better than any estimate.
    pub match_iou: f32,
    /// A detection without an annotated box of its own takes the depth and id of a mapped
    /// object of its class (annotated at any viewpoint of the scan) whose centroid lies
    /// this close to the ray through the detection's box centre (about three times the
    /// object map's median ray residual); 0 turns this off.
    pub ray_match_m: f32,
    /// Same-class detections of one viewpoint whose centres are this close are one object:
    /// about the half-width of a table or sofa, and above the median contact error of the
    /// placed classes (0.2-0.4 m), so that two views of one object merge.
    pub merge_radius_m: f32,
    /// Ground-contact depths beyond this are left out. A box bottom 10 px off (DETR's
    /// boxes are that loose) moves the contact of a camera 1.5 m high by about 0.2 m at 3 m
    /// and 0.6 m at 6 m.
    pub max_contact_depth_m: f32,
}

impl Default for DetectionSettings {
    /// See `vln-bench obs stats` for the measurements behind each value.
    fn default() -> Self {
        DetectionSettings {
            min_confidence: 0.5,
            match_iou: 0.3,
            ray_match_m: 0.3,
            merge_radius_m: 0.6,
            max_contact_depth_m: 6.0,
        }
    }
}

/// Where a placed detection's depth came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthSource {
    /// An annotated object it overlaps: a REVERIE object annotated at the viewpoint, of the
    /// same mpcat40 class, whose box in the same view overlaps the detection's at IoU ≥
    /// [`DetectionSettings::match_iou`]. The detection takes the object's depth (the distance
    /// to its triangulated centroid, as the annotation layer paints it) and instance id.
    Matched,
    /// A mapped object on the ray through its box centre: an object of the scan's object map
    /// (annotated at any viewpoint) of the same class whose centroid lies within
    /// [`DetectionSettings::ray_match_m`] of that ray; its depth and id. Of the detections that
    /// match an annotated box, the ray finds that very object 98% of the time (`obs stats`,
    /// "same object").
    Ray,
    /// Its box's ground-contact point ([`contact_point`]), for the classes that stand on the
    /// floor and whose contact depth is good enough ([`super::coco::CocoClass::floor`]);
    /// contact depths beyond [`DetectionSettings::max_contact_depth_m`] are left out.
    Contact,
}

/// One object found by the detector at a viewpoint, after merging.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectedObject {
    /// mpcat40 class.
    pub class: Class,
    /// COCO class of its most confident member.
    pub coco: CocoId,
    /// Distance from the camera in metres.
    pub depth: f32,
    /// Instance id: the annotation's, or one from [`DETECTED_ID_BASE`] up.
    pub instance: u16,
    /// Where the depth came from.
    pub source: DepthSource,
    /// Highest member confidence.
    pub confidence: f32,
    /// Estimated centre in world coordinates.
    pub centre: Vector3<f64>,
    /// The members' boxes: view and left, top, right, bottom.
    pub boxes: Vec<(u8, [f32; 4])>,
}

/// Counts of what happened to a set of detections.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlacementCounts {
    /// All detections.
    pub detections: usize,
    /// At or above the confidence threshold.
    pub confident: usize,
    /// Of those, with a COCO class that maps to mpcat40.
    pub mapped: usize,
    /// Of those, placed by an annotation they match.
    pub matched: usize,
    /// Placed by a mapped object on their ray.
    pub ray: usize,
    /// Placed by their ground-contact point.
    pub contact: usize,
    /// Without a depth of their own, joined to a placed object of their viewpoint whose
    /// centre is on their ray.
    pub joined: usize,
    /// Mapped but without a depth (left out of the structure).
    pub no_depth: usize,
    /// Objects after merging.
    pub objects: usize,
}

impl PlacementCounts {
    /// Adds another set's counts.
    pub fn add(&mut self, o: &PlacementCounts) {
        self.detections += o.detections;
        self.confident += o.confident;
        self.mapped += o.mapped;
        self.matched += o.matched;
        self.ray += o.ray;
        self.contact += o.contact;
        self.joined += o.joined;
        self.no_depth += o.no_depth;
        self.objects += o.objects;
    }
}

/// Intersection over union of two `[x1, y1, x2, y2]` boxes.
pub fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    let area = |r: &[f32; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// A REVERIE `[x, y, w, h]` box as `[x1, y1, x2, y2]`.
pub fn corners(xywh: [f32; 4]) -> [f32; 4] {
    let [x, y, w, h] = xywh;
    [x, y, x + w, y + h]
}

/// The ground-contact estimate of a box in a view: the object's depth and centre, or `None`
/// when the box does not show where it meets the floor. The bottom-centre pixel of the box
/// is where the object meets the floor, `height` (the connectivity file's camera height above
/// the floor) below the camera; the ray through it meets the floor plane at a horizontal
/// distance, and the depth is the distance along the box-centre ray at that horizontal
/// distance. A box whose bottom touches the image border does not show its contact point,
/// and one whose bottom is at or above the horizon has none.
pub fn contact_point(
    cam: &Camera,
    eye: &Vector3<f64>,
    height: f64,
    bbox: &[f32; 4],
) -> Option<(f64, Vector3<f64>)> {
    let [x1, y1, x2, y2] = bbox.map(f64::from);
    if y2 >= VIEW_HEIGHT - f64::from(BOTTOM_CLIP_PX) || height <= 0.0 {
        return None;
    }
    let u = (x1 + x2) / 2.0;
    let bottom = cam.ray(u, y2);
    if bottom.z >= -MIN_DOWNWARD * bottom.norm() {
        return None;
    }
    let foot = bottom * (height / -bottom.z);
    let horizontal = foot.x.hypot(foot.y);
    let centre_ray = cam.ray(u, (y1 + y2) / 2.0);
    let ch = centre_ray.x.hypot(centre_ray.y);
    if ch < 1e-9 {
        return None;
    }
    let offset = centre_ray * (horizontal / ch);
    Some((offset.norm(), eye + offset))
}

/// A detection with a depth, before merging.
struct Candidate {
    det: Detection,
    class: Class,
    depth: f64,
    centre: Vector3<f64>,
    source: DepthSource,
    /// The annotated object whose depth it took.
    matched: Option<u32>,
}

/// The annotated object of `class` whose box in `view` overlaps `bbox` most, with the IoU.
pub(crate) fn best_annotation(
    own: &[ObjectBoxes],
    map: &ObjectMap,
    class: Class,
    view: u8,
    bbox: &[f32; 4],
) -> Option<(u32, f32)> {
    own.iter()
        .filter(|o| map.get(o.id).is_some_and(|m| m.class == class))
        .flat_map(|o| {
            o.views
                .iter()
                .filter(move |vb| vb.view == view)
                .map(move |vb| (o.id, iou(bbox, &corners(vb.bbox))))
        })
        .fold(None, |best: Option<(u32, f32)>, (id, v)| match best {
            Some((_, b)) if b >= v => best,
            _ => Some((id, v)),
        })
}

/// The unit ray from the camera through the centre of a box.
fn centre_ray(d: &Detection) -> Option<Vector3<f64>> {
    let [x1, y1, x2, y2] = d.bbox.map(f64::from);
    Camera::of_view(usize::from(d.view))
        .ray((x1 + x2) / 2.0, (y1 + y2) / 2.0)
        .try_normalize(1e-12)
}

/// Distance along `ray` from `eye` and distance from the ray of a point.
fn along_and_off(eye: &Vector3<f64>, ray: &Vector3<f64>, p: &Vector3<f64>) -> (f64, f64) {
    let v = p - eye;
    let t = v.dot(ray);
    (t, (v - ray * t).norm())
}

/// Nearer than this along a ray, a point is taken as behind or inside the camera.
const MIN_RAY_DEPTH_M: f64 = 0.3;

/// The scan's mapped objects, by class.
pub struct MapIndex<'m> {
    by_class: FxHashMap<Class, Vec<&'m MapObject>>,
}

impl<'m> MapIndex<'m> {
    /// Indexes a scan's object map.
    pub fn new(map: &'m ObjectMap) -> Self {
        let mut by_class: FxHashMap<Class, Vec<&MapObject>> = FxHashMap::default();
        for o in map.objects.iter().filter(|o| o.class != 0) {
            by_class.entry(o.class).or_default().push(o);
        }
        MapIndex { by_class }
    }

    /// The object of `class` whose centroid is nearest the ray through the box centre of
    /// `d` seen from `eye`, within `radius` of it and `max_depth` along it.
    pub fn on_ray(
        &self,
        eye: &Vector3<f64>,
        d: &Detection,
        class: Class,
        radius: f64,
        max_depth: f64,
    ) -> Option<&'m MapObject> {
        let ray = centre_ray(d)?;
        self.by_class
            .get(&class)?
            .iter()
            .filter_map(|o| {
                let (t, off) = along_and_off(eye, &ray, &o.centroid);
                (t >= MIN_RAY_DEPTH_M && t <= max_depth && off <= radius).then_some((off, *o))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, o)| o)
    }
}

/// Places the detections of one scan's viewpoints (`detections(node)`), merges them per
/// viewpoint and gives the unmatched objects scan-wide instance ids.
pub fn place_scan<'d>(
    graph: &NavGraph,
    boxes: &[Vec<ObjectBoxes>],
    map: &ObjectMap,
    detections: impl Fn(Node) -> &'d [Detection],
    settings: &DetectionSettings,
) -> (Vec<Vec<DetectedObject>>, PlacementCounts) {
    let index = MapIndex::new(map);
    let mut counts = PlacementCounts::default();
    let mut placed: Vec<Vec<DetectedObject>> = (0..graph.len() as Node)
        .map(|node| {
            let own = boxes.get(node as usize).map(Vec::as_slice).unwrap_or(&[]);
            let at = Viewpoint {
                eye: Vector3::from(graph.position(node)),
                height: graph.height(node),
                own,
            };
            let (objects, c) = place_viewpoint(&at, map, &index, detections(node), settings);
            counts.add(&c);
            objects
        })
        .collect();
    assign_detected_ids(&mut placed, f64::from(settings.merge_radius_m));
    (placed, counts)
}

/// Where the camera of a viewpoint is, and what is annotated there.
struct Viewpoint<'a> {
    eye: Vector3<f64>,
    height: f64,
    own: &'a [ObjectBoxes],
}

/// The depth of one confident, mapped detection, if it gets one.
fn depth_of(
    at: &Viewpoint<'_>,
    map: &ObjectMap,
    index: &MapIndex<'_>,
    d: &Detection,
    class: Class,
    floor: bool,
    s: &DetectionSettings,
) -> Option<Candidate> {
    let max_depth = f64::from(s.max_contact_depth_m);
    let annotated = |obj: &MapObject, source| Candidate {
        det: *d,
        class,
        depth: (obj.centroid - at.eye).norm(),
        centre: obj.centroid,
        source,
        matched: Some(obj.id),
    };
    if let Some(obj) = best_annotation(at.own, map, class, d.view, &d.bbox)
        .filter(|&(_, v)| v >= s.match_iou)
        .and_then(|(id, _)| map.get(id))
    {
        return Some(annotated(obj, DepthSource::Matched));
    }
    if s.ray_match_m > 0.0 {
        if let Some(obj) = index.on_ray(&at.eye, d, class, f64::from(s.ray_match_m), max_depth) {
            return Some(annotated(obj, DepthSource::Ray));
        }
    }
    if !floor {
        return None;
    }
    let cam = Camera::of_view(usize::from(d.view));
    let (depth, centre) = contact_point(&cam, &at.eye, at.height, &d.bbox)?;
    (depth <= max_depth).then_some(Candidate {
        det: *d,
        class,
        depth,
        centre,
        source: DepthSource::Contact,
        matched: None,
    })
}

/// Places and merges the detections of one viewpoint. Neighbouring views overlap (a view is
/// 75° wide, the headings 30° apart), so one object is usually detected in two or three
/// views, and DETR sometimes boxes one object twice in a view. The placed detections are
/// merged greedily, most confident first: a detection joins an earlier object of its class
/// when both took the depth of the same annotated object, or when their 3D centres are
/// within [`DetectionSettings::merge_radius_m`]. The object keeps the depth of its most
/// confident member (an annotation's, when any member has one) and paints every member's
/// box. A detection without a depth of its own then joins a placed object of its class
/// whose centre lies within the merge radius of its box-centre ray (another view of the
/// same object, e.g. one whose bottom the image cuts).
fn place_viewpoint(
    at: &Viewpoint<'_>,
    map: &ObjectMap,
    index: &MapIndex<'_>,
    dets: &[Detection],
    s: &DetectionSettings,
) -> (Vec<DetectedObject>, PlacementCounts) {
    let mut counts = PlacementCounts {
        detections: dets.len(),
        ..PlacementCounts::default()
    };
    let mut candidates = Vec::new();
    let mut depthless = Vec::new();
    for d in dets {
        if d.confidence < s.min_confidence {
            continue;
        }
        counts.confident += 1;
        let Some(cc) = coco(d.class).filter(|c| c.mpcat40 != 0) else {
            continue;
        };
        counts.mapped += 1;
        match depth_of(at, map, index, d, cc.mpcat40, cc.floor, s) {
            Some(c) => {
                match c.source {
                    DepthSource::Matched => counts.matched += 1,
                    DepthSource::Ray => counts.ray += 1,
                    DepthSource::Contact => counts.contact += 1,
                }
                candidates.push(c);
            }
            None => depthless.push((*d, cc.mpcat40)),
        }
    }
    // Most confident first; the sort is stable, so ties keep the file's order.
    candidates.sort_by(|a, b| b.det.confidence.total_cmp(&a.det.confidence));
    let radius = f64::from(s.merge_radius_m);
    let mut objects: Vec<DetectedObject> = Vec::new();
    let mut seeds: Vec<Option<u32>> = Vec::new();
    for c in candidates {
        let same = objects.iter().zip(&seeds).position(|(o, &m)| {
            o.class == c.class
                && match (m, c.matched) {
                    (Some(a), Some(b)) => a == b,
                    _ => (o.centre - c.centre).norm() <= radius,
                }
        });
        match same.and_then(|i| Some((objects.get_mut(i)?, seeds.get_mut(i)?))) {
            Some((o, seed)) => {
                o.boxes.push((c.det.view, c.det.bbox));
                // An annotation's depth beats a ground-contact estimate.
                if seed.is_none() {
                    if let Some(id) = c.matched {
                        *seed = Some(id);
                        o.depth = c.depth as f32;
                        o.centre = c.centre;
                        o.instance = u16::try_from(id).unwrap_or(u16::MAX);
                        o.source = c.source;
                    }
                }
            }
            None => {
                objects.push(DetectedObject {
                    class: c.class,
                    coco: c.det.class,
                    depth: c.depth as f32,
                    instance: c
                        .matched
                        .map_or(0, |id| u16::try_from(id).unwrap_or(u16::MAX)),
                    source: c.source,
                    confidence: c.det.confidence,
                    centre: c.centre,
                    boxes: vec![(c.det.view, c.det.bbox)],
                });
                seeds.push(c.matched);
            }
        }
    }
    // A detection without a depth of its own (its bottom cut by the image, say) is another
    // view of a placed object of its class when its ray passes that object's centre.
    for (d, class) in depthless {
        let joined = centre_ray(&d).and_then(|ray| {
            objects
                .iter_mut()
                .filter(|o| o.class == class)
                .map(|o| {
                    let (t, off) = along_and_off(&at.eye, &ray, &o.centre);
                    (off, t, o)
                })
                .filter(|(off, t, _)| *t >= MIN_RAY_DEPTH_M && *off <= radius)
                .min_by(|a, b| a.0.total_cmp(&b.0))
        });
        match joined {
            Some((_, _, o)) => {
                o.boxes.push((d.view, d.bbox));
                counts.joined += 1;
            }
            None => counts.no_depth += 1,
        }
    }
    counts.objects = objects.len();
    (objects, counts)
}

/// Gives every unmatched object an id from [`DETECTED_ID_BASE`] up, one per cluster of
/// same-class centres within `radius` over the scan (greedy, in node order), so that the same
/// detected sofa seen from two viewpoints is one instance.
fn assign_detected_ids(placed: &mut [Vec<DetectedObject>], radius: f64) {
    let cell = |p: &Vector3<f64>| [p.x, p.y, p.z].map(|v| (v / radius.max(1e-3)).floor() as i64);
    /// Centres and ids of the detected objects of a class in a grid cell.
    type Cells = FxHashMap<(Class, [i64; 3]), Vec<(Vector3<f64>, u16)>>;
    let mut grid: Cells = FxHashMap::default();
    let mut next: u32 = u32::from(DETECTED_ID_BASE);
    for o in placed.iter_mut().flatten() {
        if o.source != DepthSource::Contact {
            continue;
        }
        let c = cell(&o.centre);
        let mut found = None;
        'search: for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let key = (o.class, [c[0] + dx, c[1] + dy, c[2] + dz]);
                    if let Some(members) = grid.get(&key) {
                        if let Some(&(_, id)) = members
                            .iter()
                            .find(|(p, _)| (p - o.centre).norm() <= radius)
                        {
                            found = Some(id);
                            break 'search;
                        }
                    }
                }
            }
        }
        let id = found.unwrap_or_else(|| {
            let id = u16::try_from(next).unwrap_or(u16::MAX);
            next += 1;
            id
        });
        o.instance = id;
        grid.entry((o.class, c)).or_default().push((o.centre, id));
    }
}

/// The depth errors of one COCO class against the triangulated annotations its detections
/// match: of the ground-contact estimate, and of the mapped object on the ray.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DepthError {
    /// COCO class name.
    pub class: &'static str,
    /// mpcat40 class it maps to.
    pub mpcat40: Class,
    /// Whether the class's depth may come from its ground contact.
    pub floor: bool,
    /// Detections with a contact depth that match a triangulated annotation.
    pub pairs: usize,
    /// Median absolute error of the contact depth, metres.
    pub median_m: Option<f64>,
    /// 90th percentile of the absolute error of the contact depth, metres.
    pub p90_m: Option<f64>,
    /// Median of contact depth minus annotation depth (negative: nearer), metres.
    pub median_signed_m: Option<f64>,
    /// Matched detections for which the ray finds a mapped object.
    pub ray_pairs: usize,
    /// Of those, the share where it is the matched annotation itself.
    pub ray_same_object: Option<f64>,
    /// Median absolute error of the ray-matched object's depth, metres.
    pub ray_median_m: Option<f64>,
    /// 90th percentile of it, metres.
    pub ray_p90_m: Option<f64>,
}

/// The signed depth errors of one COCO class (estimate minus annotation depth).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ClassErrors {
    /// Of the ground-contact estimates.
    pub contact: Vec<f64>,
    /// Of the ray matches.
    pub ray: Vec<f64>,
    /// Ray matches that found the annotation itself.
    pub ray_same: usize,
}

impl ClassErrors {
    /// Adds another set.
    pub fn extend(&mut self, o: &ClassErrors) {
        self.contact.extend_from_slice(&o.contact);
        self.ray.extend_from_slice(&o.ray);
        self.ray_same += o.ray_same;
    }
}

/// For every confident, mapped detection (any class, whatever its `floor` flag) that
/// matches a triangulated annotated object of its class at IoU ≥ [`EVAL_IOU`]: the
/// ground-contact depth minus the annotation's depth, where the box shows a contact, and
/// the depth of the mapped object its ray finds (within `settings.ray_match_m`) minus the
/// annotation's, appended to `out[coco id]`.
pub fn depth_estimate_errors<'d>(
    graph: &NavGraph,
    boxes: &[Vec<ObjectBoxes>],
    map: &ObjectMap,
    detections: &dyn Fn(Node) -> &'d [Detection],
    settings: &DetectionSettings,
    out: &mut [ClassErrors],
) {
    let index = MapIndex::new(map);
    let max_depth = f64::from(settings.max_contact_depth_m);
    for node in 0..graph.len() as Node {
        let eye = Vector3::from(graph.position(node));
        let own = boxes.get(node as usize).map(Vec::as_slice).unwrap_or(&[]);
        for d in detections(node) {
            let Some(cc) = coco(d.class).filter(|c| c.mpcat40 != 0) else {
                continue;
            };
            if d.confidence < settings.min_confidence {
                continue;
            }
            let Some((id, v)) = best_annotation(own, map, cc.mpcat40, d.view, &d.bbox) else {
                continue;
            };
            let Some(obj) = map
                .get(id)
                .filter(|o| v >= EVAL_IOU && o.placement == Placement::Triangulated)
            else {
                continue;
            };
            let Some(slot) = out.get_mut(usize::from(d.class)) else {
                continue;
            };
            let truth = (obj.centroid - eye).norm();
            let cam = Camera::of_view(usize::from(d.view));
            if let Some((depth, _)) = contact_point(&cam, &eye, graph.height(node), &d.bbox) {
                slot.contact.push(depth - truth);
            }
            let radius = f64::from(settings.ray_match_m);
            if let Some(o) = index.on_ray(&eye, d, cc.mpcat40, radius, max_depth) {
                slot.ray.push((o.centroid - eye).norm() - truth);
                if o.id == obj.id {
                    slot.ray_same += 1;
                }
            }
        }
    }
}

/// The depth error table from the errors per COCO class ([`depth_estimate_errors`]): the
/// mapped classes with at least one pair, most contact pairs first. `vln-bench obs stats`
/// prints it, and the `floor` flags of the COCO table follow it.
pub fn depth_errors(errors: &[ClassErrors]) -> Vec<DepthError> {
    let abs_quantiles = |e: &[f64]| {
        let mut abs: Vec<f64> = e.iter().map(|x| x.abs()).collect();
        (quantile(&mut abs, 0.5), quantile(&mut abs, 0.9))
    };
    let mut rows: Vec<DepthError> = COCO
        .iter()
        .zip(errors)
        .filter(|(c, e)| c.mpcat40 != 0 && !(e.contact.is_empty() && e.ray.is_empty()))
        .map(|(c, e)| {
            let (median_m, p90_m) = abs_quantiles(&e.contact);
            let (ray_median_m, ray_p90_m) = abs_quantiles(&e.ray);
            let mut signed = e.contact.clone();
            DepthError {
                class: c.name,
                mpcat40: c.mpcat40,
                floor: c.floor,
                pairs: e.contact.len(),
                median_m,
                p90_m,
                median_signed_m: quantile(&mut signed, 0.5),
                ray_pairs: e.ray.len(),
                ray_same_object: (!e.ray.is_empty())
                    .then(|| e.ray_same as f64 / e.ray.len() as f64),
                ray_median_m,
                ray_p90_m,
            }
        })
        .collect();
    rows.sort_by(|a, b| b.pairs.cmp(&a.pairs).then(a.class.cmp(b.class)));
    rows
}

/// How a detection box is transformed before it is compared with the annotations of a view:
/// the right convention, and two wrong ones that the convention test must tell apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BoxConvention {
    /// As written: the view index of the file, x to the right.
    AsWritten,
    /// Compared with the annotations of the view one heading step clockwise.
    HeadingShifted,
    /// x mirrored (x → 640 − x).
    Mirrored,
}

/// Of the annotated boxes whose class some COCO class maps to, the share with a same-class
/// detection of at least `min_confidence` at IoU ≥ [`EVAL_IOU`] in the same view under
/// `convention`: (annotated boxes, of those overlapped).
pub fn overlap_share<'d>(
    boxes: &[Vec<ObjectBoxes>],
    map: &ObjectMap,
    detections: &dyn Fn(Node) -> &'d [Detection],
    min_confidence: f32,
    convention: BoxConvention,
) -> (usize, usize) {
    let mapped: Vec<bool> = (0..=40u8)
        .map(|c| COCO.iter().any(|cc| cc.mpcat40 == c && c != 0))
        .collect();
    let (mut total, mut hit) = (0, 0);
    for (node, own) in boxes.iter().enumerate() {
        let dets = detections(node as Node);
        for o in own {
            let Some(class) = map.get(o.id).map(|m| m.class) else {
                continue;
            };
            if !mapped.get(usize::from(class)).copied().unwrap_or(false) {
                continue;
            }
            for vb in &o.views {
                total += 1;
                let target = corners(vb.bbox);
                let view = match convention {
                    BoxConvention::HeadingShifted => (vb.view / 12) * 12 + (vb.view % 12 + 1) % 12,
                    _ => vb.view,
                };
                let found = dets.iter().any(|d| {
                    let b = match convention {
                        BoxConvention::Mirrored => {
                            [640.0 - d.bbox[2], d.bbox[1], 640.0 - d.bbox[0], d.bbox[3]]
                        }
                        _ => d.bbox,
                    };
                    d.view == view
                        && d.confidence >= min_confidence
                        && coco(d.class).is_some_and(|c| c.mpcat40 == class)
                        && iou(&b, &target) >= EVAL_IOU
                });
                if found {
                    hit += 1;
                }
            }
        }
    }
    (total, hit)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_of_boxes() {
        let a = [0.0, 0.0, 10.0, 10.0];
        assert_eq!(iou(&a, &a), 1.0);
        assert_eq!(iou(&a, &[10.0, 0.0, 20.0, 10.0]), 0.0);
        assert!((iou(&a, &[5.0, 0.0, 15.0, 10.0]) - 1.0 / 3.0).abs() < 1e-6);
        assert_eq!(iou(&[0.0; 4], &[0.0; 4]), 0.0);
        assert_eq!(corners([1.0, 2.0, 3.0, 4.0]), [1.0, 2.0, 4.0, 6.0]);
    }

    #[test]
    fn a_box_standing_on_the_floor_gets_the_depth_of_its_centre() {
        // A 0.8 m tall object 2 m ahead of a camera 1.5 m above the floor, seen in the
        // lower view that looks along +y.
        let cam = Camera::of_view(0);
        let eye = Vector3::new(0.0, 0.0, 1.5);
        let project = |p: Vector3<f64>| cam.project(&(p - eye)).unwrap();
        // A flat board facing the camera: its box is that of its four corners.
        let corners: Vec<(f64, f64)> = [(-0.3, 0.8), (0.3, 0.8), (-0.3, 0.0), (0.3, 0.0)]
            .iter()
            .map(|&(x, z)| project(Vector3::new(x, 2.0, z)))
            .collect();
        let lo = |f: fn(&(f64, f64)) -> f64| corners.iter().map(f).fold(f64::INFINITY, f64::min);
        let hi =
            |f: fn(&(f64, f64)) -> f64| corners.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
        let bbox = [lo(|c| c.0), lo(|c| c.1), hi(|c| c.0), hi(|c| c.1)].map(|x| x as f32);
        let (depth, centre) = contact_point(&cam, &eye, 1.5, &bbox).unwrap();
        let truth = Vector3::new(0.0, 2.0, 0.4);
        // The box centre is not quite the projection of the board's centre (perspective),
        // so the estimate misses by a few centimetres.
        assert!((centre - truth).norm() < 0.06, "{centre:?}");
        assert!((depth - (truth - eye).norm()).abs() < 0.06);
        // The bottom at the image border, or above the horizon, says nothing.
        let cut = [bbox[0], bbox[1], bbox[2], 479.0];
        assert!(contact_point(&cam, &eye, 1.5, &cut).is_none());
        let horizon = Camera::of_view(12);
        let high = [bbox[0], 0.0, bbox[2], 200.0];
        assert!(contact_point(&horizon, &eye, 1.5, &high).is_none());
    }
}
