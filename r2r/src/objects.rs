//! The object map of every scan: a 3D centroid and an approximate extent for each annotated
//! object.
//!
//! REVERIE annotates, for each viewpoint, the objects within 3 m ([`ANNOTATION_RADIUS`]) with
//! one box per discretized view that sees them. The centre of the box of (viewpoint, view)
//! gives a ray from the viewpoint's position through that pixel, with the simulator's camera
//! conventions ([`crate::geometry::Camera`]). An object seen from two or more viewpoints is
//! triangulated ([`Triangulation`]), one seen from one viewpoint placed by a depth prior
//! ([`Placement::DepthPrior`]); [`MapObject`] holds its extent, residual and box hits.
//! Objects that box files list only without any view (about one id in five) have no ray and
//! are left out of the map ([`ObjectMap::objects_without_boxes`]). Raw names outside the
//! category mapping become void (class 0) with [`MapObject::mapped`] false.

use std::collections::BTreeMap;

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rayon::prelude::*;
use rustc_hash::{FxHashMap, FxHashSet};

use crate::boxes::{load_scan_boxes, ObjectBoxes, ObjectId, ViewBox};
use crate::categories::{Categories, Class, NUM_CLASSES};
use crate::data_dir::DataDir;
use crate::error::Result;
use crate::geometry::{
    focal_length, view_elevation, view_heading, Camera, NUM_VIEWS, VIEW_HEIGHT, VIEW_WIDTH,
};
use crate::navgraph::{NavGraph, Node};
use crate::stats::quantile;

/// REVERIE annotates the objects within this distance (metres) of a viewpoint.
pub const ANNOTATION_RADIUS: f64 = 3.0;

/// Bump when a change here moves centroids or extents: cached panoramas depend on them.
pub const OBJECT_MAP_VERSION: u32 = 1;

/// A box counts as hit when the centroid projects inside it grown by this fraction of its
/// width and height on each side.
pub const HIT_MARGIN: f64 = 0.1;

/// Scale of the Cauchy weights of [`Triangulation::Robust`], in metres: a ray this far from
/// the estimate keeps half its weight. About the median residual of plain least squares.
const CAUCHY_SCALE_M: f64 = 0.1;

/// Reweighting steps of [`Triangulation::Robust`]; the hit rate stops changing after four.
const REWEIGHTINGS: usize = 4;

/// Classes with fewer triangulated distances than this use the pooled depth prior.
const MIN_PRIOR_SAMPLES: usize = 5;

/// Smallest ratio of the smallest to the largest eigenvalue of the normal matrix for which
/// the rays are taken to meet in a point rather than to be (nearly) parallel.
const MIN_CONDITION: f64 = 1e-6;

/// A box edge within this many pixels of the image border is taken as clipped by it.
const CLIP_TOLERANCE_PX: f64 = 0.5;

/// How a box centre in a view becomes a ray.
///
/// Only [`Convention::Simulator`] is right; the others exist so that a test can show that
/// the real annotations tell them apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Convention {
    /// The Matterport3D simulator's ([`crate::geometry`]).
    #[default]
    Simulator,
    /// The image's u axis mirrored (u → 640 − u).
    MirroredU,
    /// The views' elevations negated (e → −e).
    FlippedElevation,
}

impl Convention {
    /// The camera of discretized view `view` under this convention.
    pub fn camera(self, view: usize) -> Camera {
        match self {
            Convention::Simulator => Camera::of_view(view),
            // Negating the right axis turns pixel u into 640 − u, both for rays and for
            // projections.
            Convention::MirroredU => {
                let cam = Camera::of_view(view);
                Camera {
                    right: -cam.right,
                    ..cam
                }
            }
            Convention::FlippedElevation => Camera::new(view_heading(view), -view_elevation(view)),
        }
    }
}

/// How the rays of an object seen from several viewpoints become its centroid: the point
/// nearest to all its rays in the weighted least-squares sense (a 3x3 solve).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Triangulation {
    /// Least squares with every ray weighted alike.
    LeastSquares,
    /// One unit of weight per viewpoint, because the views of one viewpoint overlap and their
    /// box centres err together; then the rays reweighed by the Cauchy function of their
    /// distance to the current estimate (iteratively reweighted least squares, scale 0.1 m),
    /// so that a few rays that disagree with the rest (box centres of thin slivers at the
    /// image border, partly hidden objects) no longer pull the point away. The default:
    /// `docs/decisions/object-triangulation.md`.
    #[default]
    Robust,
}

/// Choices of [`build_object_maps`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MapOptions {
    /// Camera convention of the rays.
    pub convention: Convention,
    /// How rays are combined.
    pub triangulation: Triangulation,
}

/// How an object's centroid was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placement {
    /// Intersection of the rays from two or more viewpoints.
    Triangulated,
    /// On the mean ray of one viewpoint at its class's typical distance: the object is seen
    /// from one viewpoint (its rays share their origin), or (rarely) its rays are too close to
    /// parallel to meet. The distance is the median distance between triangulated objects of
    /// its mpcat40 class and the viewpoints that see them, pooled over all the scans being
    /// mapped, capped at the annotation radius (classes with fewer than five such distances
    /// use the median over all classes).
    DepthPrior,
}

/// Perpendicular distances (metres) from a triangulated centroid to the object's rays (every
/// ray counts once, whatever its weight in the fit). The median is the headline because a
/// few sliver-box rays per object dominate the mean and the RMS; it measures how closely
/// the typical rays meet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Residual {
    /// Median distance.
    pub median: f64,
    /// Mean distance.
    pub mean: f64,
    /// Root mean square distance.
    pub rms: f64,
}

/// One object of a scan's map.
#[derive(Debug, Clone)]
pub struct MapObject {
    /// Building-unique id.
    pub id: ObjectId,
    /// Raw Matterport category name (spaces, not REVERIE's `#`).
    pub name: String,
    /// mpcat40 class; 0 (void) also for names outside the mapping.
    pub class: Class,
    /// Whether the raw name is in the category mapping.
    pub mapped: bool,
    /// Centre in world coordinates (metres, z up).
    pub centroid: Vector3<f64>,
    /// Half the size along x, y and z (x = y: the horizontal half-extent), from the angular
    /// size of the boxes times their depth (the distance from the viewpoint to the centroid
    /// along the view's axis), as the median over the boxes not clipped along that image
    /// axis, or, where every box is clipped, the largest (each clipped box is a lower bound).
    /// Box widths give the horizontal half-extent, heights the vertical one. A few headings
    /// cannot tell how an object is turned about z, so x and y get the same value: an upright
    /// box that contains the object from every heading, which a panorama painted from the map
    /// needs.
    pub half_extent: Vector3<f64>,
    /// How the centroid was found.
    pub placement: Placement,
    /// The viewpoints whose boxes show the object, in node order.
    pub seen_from: Vec<Node>,
    /// Number of boxes (viewpoint, view) of the object.
    pub views: usize,
    /// How closely the rays meet; only for triangulated objects.
    pub residual: Option<Residual>,
    /// Number of boxes whose view sees the centroid inside the box grown by [`HIT_MARGIN`].
    pub box_hits: usize,
}

impl MapObject {
    /// Number of viewpoints whose boxes show the object.
    pub fn viewpoints(&self) -> usize {
        self.seen_from.len()
    }
}

/// The objects of one scan.
#[derive(Debug, Clone)]
pub struct ObjectMap {
    /// Scan id.
    pub scan: String,
    /// Number of included viewpoints of the scan.
    pub viewpoints: usize,
    /// The objects with at least one box, sorted by id.
    pub objects: Vec<MapObject>,
    /// Objects that box files list without any view, left out of `objects`.
    pub objects_without_boxes: usize,
}

impl ObjectMap {
    /// The object with this id, if it has boxes.
    pub fn get(&self, id: ObjectId) -> Option<&MapObject> {
        self.objects
            .binary_search_by_key(&id, |o| o.id)
            .ok()
            .and_then(|i| self.objects.get(i))
    }

    /// Number of objects whose raw name is outside the category mapping.
    pub fn unmapped(&self) -> usize {
        self.objects.iter().filter(|o| !o.mapped).count()
    }
}

/// Builds the object maps of the scans in `graphs`, in their order, reading their boxes.
pub fn build_object_maps(
    data: &DataDir,
    graphs: &BTreeMap<String, NavGraph>,
    categories: &Categories,
    options: MapOptions,
) -> Result<Vec<ObjectMap>> {
    let gathered = graphs
        .par_iter()
        .map(|(_, graph)| -> Result<ScanRays> {
            let boxes = load_scan_boxes(data, graph)?;
            Ok(gather(graph, &boxes, categories, options.convention))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(finish_maps(gathered, options.triangulation))
}

/// Builds the object maps of scans whose boxes are already loaded (indexed by node, as
/// [`load_scan_boxes`] returns them).
pub fn build_object_maps_from_boxes(
    scans: &[(&NavGraph, &[Vec<ObjectBoxes>])],
    categories: &Categories,
    options: MapOptions,
) -> Vec<ObjectMap> {
    let gathered = scans
        .par_iter()
        .map(|(graph, boxes)| gather(graph, boxes, categories, options.convention))
        .collect();
    finish_maps(gathered, options.triangulation)
}

/// Totals over a set of object maps.
#[derive(Debug, Clone, PartialEq)]
pub struct MapStats {
    /// Number of maps.
    pub scans: usize,
    /// Included viewpoints.
    pub viewpoints: usize,
    /// Objects in the maps (those with at least one box).
    pub objects: usize,
    /// Triangulated objects.
    pub multiview_objects: usize,
    /// Objects placed by the depth prior.
    pub singleview_objects: usize,
    /// Objects listed without any box, not in the maps.
    pub objects_without_boxes: usize,
    /// Objects whose raw name is outside the category mapping (mapped to void).
    pub unmapped_objects: usize,
    /// Median over triangulated objects of their median residual.
    pub median_residual_m: Option<f64>,
    /// 90th percentile over triangulated objects of their median residual.
    pub p90_residual_m: Option<f64>,
    /// Median over triangulated objects of their mean residual.
    pub median_mean_residual_m: Option<f64>,
    /// Median over triangulated objects of their RMS residual.
    pub median_rms_residual_m: Option<f64>,
    /// Boxes of triangulated objects.
    pub bbox_annotations: usize,
    /// Of those, the boxes hit by the centroid.
    pub bbox_hits: usize,
    /// `bbox_hits / bbox_annotations`.
    pub bbox_hit_rate: Option<f64>,
}

/// Sums up a set of maps.
pub fn summarize(maps: &[ObjectMap]) -> MapStats {
    let all = || maps.iter().flat_map(|m| &m.objects);
    let triangulated: Vec<&MapObject> = all()
        .filter(|o| o.placement == Placement::Triangulated)
        .collect();
    let residuals = |pick: fn(&Residual) -> f64| -> Vec<f64> {
        triangulated
            .iter()
            .filter_map(|o| o.residual.as_ref().map(pick))
            .collect()
    };
    let mut median_res = residuals(|r| r.median);
    let bbox_annotations: usize = triangulated.iter().map(|o| o.views).sum();
    let bbox_hits: usize = triangulated.iter().map(|o| o.box_hits).sum();
    MapStats {
        scans: maps.len(),
        viewpoints: maps.iter().map(|m| m.viewpoints).sum(),
        objects: all().count(),
        multiview_objects: triangulated.len(),
        singleview_objects: all()
            .filter(|o| o.placement == Placement::DepthPrior)
            .count(),
        objects_without_boxes: maps.iter().map(|m| m.objects_without_boxes).sum(),
        unmapped_objects: maps.iter().map(ObjectMap::unmapped).sum(),
        median_residual_m: quantile(&mut median_res, 0.5),
        p90_residual_m: quantile(&mut median_res, 0.9),
        median_mean_residual_m: quantile(&mut residuals(|r| r.mean), 0.5),
        median_rms_residual_m: quantile(&mut residuals(|r| r.rms), 0.5),
        bbox_annotations,
        bbox_hits,
        bbox_hit_rate: (bbox_annotations > 0).then(|| bbox_hits as f64 / bbox_annotations as f64),
    }
}

/// The ray of one box.
struct Ray {
    node: Node,
    origin: Vector3<f64>,
    /// Unit direction through the box centre.
    dir: Vector3<f64>,
    cam: Camera,
    /// Left, top, width, height in pixels.
    bbox: [f64; 4],
}

impl Ray {
    fn new(node: Node, origin: Vector3<f64>, vb: &ViewBox, convention: Convention) -> Option<Self> {
        let view = usize::from(vb.view);
        if view >= NUM_VIEWS {
            return None;
        }
        let cam = convention.camera(view);
        let bbox = vb.bbox.map(f64::from);
        let [x, y, w, h] = bbox;
        let dir = cam.ray(x + w / 2.0, y + h / 2.0).try_normalize(1e-12)?;
        Some(Ray {
            node,
            origin,
            dir,
            cam,
            bbox,
        })
    }

    /// Distance from `p` to the ray's line.
    fn distance(&self, p: &Vector3<f64>) -> f64 {
        let q = p - self.origin;
        (q - self.dir * q.dot(&self.dir)).norm()
    }

    fn clipped_u(&self) -> bool {
        let [x, _, w, _] = self.bbox;
        x <= CLIP_TOLERANCE_PX || x + w >= VIEW_WIDTH - CLIP_TOLERANCE_PX
    }

    fn clipped_v(&self) -> bool {
        let [_, y, _, h] = self.bbox;
        y <= CLIP_TOLERANCE_PX || y + h >= VIEW_HEIGHT - CLIP_TOLERANCE_PX
    }

    /// Whether the view sees `p` inside the box grown by [`HIT_MARGIN`].
    fn hits(&self, p: &Vector3<f64>) -> bool {
        let Some((u, v)) = self.cam.project(&(p - self.origin)) else {
            return false;
        };
        let [x, y, w, h] = self.bbox;
        let (mu, mv) = (HIT_MARGIN * w, HIT_MARGIN * h);
        u >= x - mu && u <= x + w + mu && v >= y - mv && v <= y + h + mv
    }
}

/// An object's rays, grouped by viewpoint in node order.
struct ObjectRays {
    id: ObjectId,
    name: String,
    class: Option<Class>,
    rays: Vec<Ray>,
    seen_from: Vec<Node>,
}

impl ObjectRays {
    /// The rays of each viewpoint.
    fn by_viewpoint(&self) -> impl Iterator<Item = &[Ray]> {
        self.rays.chunk_by(|a, b| a.node == b.node)
    }
}

struct ScanRays {
    scan: String,
    viewpoints: usize,
    objects: Vec<ObjectRays>,
    objects_without_boxes: usize,
}

fn gather(
    graph: &NavGraph,
    boxes: &[Vec<ObjectBoxes>],
    categories: &Categories,
    convention: Convention,
) -> ScanRays {
    let mut index: FxHashMap<ObjectId, usize> = FxHashMap::default();
    let mut objects: Vec<ObjectRays> = Vec::new();
    let mut listed: FxHashSet<ObjectId> = FxHashSet::default();
    for (node, seen) in (0..graph.len() as Node).zip(boxes) {
        let origin = Vector3::from(graph.position(node));
        for o in seen {
            listed.insert(o.id);
            let rays: Vec<Ray> = o
                .views
                .iter()
                .filter_map(|vb| Ray::new(node, origin, vb, convention))
                .collect();
            if rays.is_empty() {
                continue;
            }
            let slot = *index.entry(o.id).or_insert_with(|| {
                objects.push(ObjectRays {
                    id: o.id,
                    name: o.name.clone(),
                    class: categories.class_of(&o.name),
                    rays: Vec::new(),
                    seen_from: Vec::new(),
                });
                objects.len() - 1
            });
            if let Some(obj) = objects.get_mut(slot) {
                obj.rays.extend(rays);
                obj.seen_from.push(node);
            }
        }
    }
    objects.sort_by_key(|o| o.id);
    ScanRays {
        scan: graph.scan().to_string(),
        viewpoints: graph.len(),
        objects_without_boxes: listed.len().saturating_sub(objects.len()),
        objects,
    }
}

fn finish_maps(scans: Vec<ScanRays>, method: Triangulation) -> Vec<ObjectMap> {
    let centroids: Vec<Vec<Option<Vector3<f64>>>> = scans
        .par_iter()
        .map(|s| {
            s.objects
                .iter()
                .map(|o| {
                    (o.seen_from.len() >= 2)
                        .then(|| triangulate(o, method))
                        .flatten()
                })
                .collect()
        })
        .collect();
    let prior = DepthPrior::new(&scans, &centroids);
    scans
        .into_par_iter()
        .zip(centroids)
        .map(|(s, cs)| ObjectMap {
            scan: s.scan,
            viewpoints: s.viewpoints,
            objects: s
                .objects
                .into_iter()
                .zip(cs)
                .map(|(o, c)| finish_object(o, c, &prior))
                .collect(),
            objects_without_boxes: s.objects_without_boxes,
        })
        .collect()
}

/// The centroid of an object seen from several viewpoints; `None` when its rays are
/// (nearly) parallel.
fn triangulate(o: &ObjectRays, method: Triangulation) -> Option<Vector3<f64>> {
    let base: Vec<f64> = match method {
        Triangulation::LeastSquares => vec![1.0; o.rays.len()],
        Triangulation::Robust => o
            .by_viewpoint()
            .flat_map(|rays| std::iter::repeat_n(1.0 / rays.len() as f64, rays.len()))
            .collect(),
    };
    let mut x = nearest_point(&o.rays, &base)?;
    if method == Triangulation::Robust {
        for _ in 0..REWEIGHTINGS {
            let weights: Vec<f64> = o
                .rays
                .iter()
                .zip(&base)
                .map(|(r, b)| b / (1.0 + (r.distance(&x) / CAUCHY_SCALE_M).powi(2)))
                .collect();
            match nearest_point(&o.rays, &weights) {
                Some(next) => x = next,
                None => break,
            }
        }
    }
    Some(x)
}

/// The point minimising the weighted sum of squared distances to the rays' lines.
fn nearest_point(rays: &[Ray], weights: &[f64]) -> Option<Vector3<f64>> {
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for (r, &w) in rays.iter().zip(weights) {
        let m = (Matrix3::identity() - r.dir * r.dir.transpose()) * w;
        a += m;
        b += m * r.origin;
    }
    let eig = SymmetricEigen::new(a);
    let (lo, hi) = (eig.eigenvalues.min(), eig.eigenvalues.max());
    if !(hi > 0.0 && lo >= hi * MIN_CONDITION) {
        return None;
    }
    let x = a.cholesky()?.solve(&b);
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Typical viewpoint-to-object distance per class, from the triangulated objects.
struct DepthPrior {
    by_class: Vec<f64>,
}

impl DepthPrior {
    fn new(scans: &[ScanRays], centroids: &[Vec<Option<Vector3<f64>>>]) -> Self {
        let mut samples: Vec<Vec<f64>> = vec![Vec::new(); NUM_CLASSES];
        for (s, cs) in scans.iter().zip(centroids) {
            for (o, c) in s.objects.iter().zip(cs) {
                let (Some(c), Some(list)) = (c, samples.get_mut(usize::from(o.class.unwrap_or(0))))
                else {
                    continue;
                };
                list.extend(
                    o.by_viewpoint()
                        .filter_map(|rays| rays.first())
                        .map(|r| (c - r.origin).norm()),
                );
            }
        }
        let mut pooled: Vec<f64> = samples.iter().flatten().copied().collect();
        // With nothing triangulated at all, half the annotation radius is as good a guess as
        // any.
        let overall = quantile(&mut pooled, 0.5)
            .unwrap_or(ANNOTATION_RADIUS / 2.0)
            .min(ANNOTATION_RADIUS);
        let by_class = samples
            .iter_mut()
            .map(|s| {
                if s.len() >= MIN_PRIOR_SAMPLES {
                    quantile(s, 0.5).map_or(overall, |d| d.min(ANNOTATION_RADIUS))
                } else {
                    overall
                }
            })
            .collect();
        DepthPrior { by_class }
    }

    fn distance(&self, class: Class) -> f64 {
        self.by_class
            .get(usize::from(class))
            .copied()
            .unwrap_or(ANNOTATION_RADIUS / 2.0)
    }
}

fn finish_object(
    o: ObjectRays,
    triangulated: Option<Vector3<f64>>,
    prior: &DepthPrior,
) -> MapObject {
    let class = o.class.unwrap_or(0);
    let (centroid, placement) = match triangulated {
        Some(c) => (c, Placement::Triangulated),
        None => (on_prior(&o, prior.distance(class)), Placement::DepthPrior),
    };
    let residual = triangulated.and_then(|c| residual(&o.rays, &c));
    MapObject {
        id: o.id,
        half_extent: half_extent(&o.rays, &centroid),
        box_hits: o.rays.iter().filter(|r| r.hits(&centroid)).count(),
        views: o.rays.len(),
        name: o.name,
        class,
        mapped: o.class.is_some(),
        centroid,
        placement,
        seen_from: o.seen_from,
        residual,
    }
}

/// The point `distance` along the mean ray of the viewpoint with the most boxes of `o`.
fn on_prior(o: &ObjectRays, distance: f64) -> Vector3<f64> {
    let Some(rays) = o.by_viewpoint().max_by_key(|rays| rays.len()) else {
        return Vector3::zeros();
    };
    let Some(first) = rays.first() else {
        return Vector3::zeros();
    };
    let sum: Vector3<f64> = rays.iter().map(|r| r.dir).sum();
    // Rays of one object in opposite views could cancel; then any of them will do.
    let dir = sum.try_normalize(1e-9).unwrap_or(first.dir);
    first.origin + dir * distance
}

fn residual(rays: &[Ray], c: &Vector3<f64>) -> Option<Residual> {
    let mut d: Vec<f64> = rays.iter().map(|r| r.distance(c)).collect();
    let n = d.len() as f64;
    let mean = d.iter().sum::<f64>() / n;
    let rms = (d.iter().map(|x| x * x).sum::<f64>() / n).sqrt();
    Some(Residual {
        median: quantile(&mut d, 0.5)?,
        mean,
        rms,
    })
}

/// Half-extent from the boxes' angular size times their depth (see the module docs).
fn half_extent(rays: &[Ray], c: &Vector3<f64>) -> Vector3<f64> {
    let f = focal_length();
    let (mut h_full, mut h_clipped, mut v_full, mut v_clipped) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for r in rays {
        let depth = (c - r.origin).dot(&r.cam.forward);
        // A centroid behind or at the camera says nothing about the size in this view.
        if depth <= 1e-3 {
            continue;
        }
        let [_, _, w, h] = r.bbox;
        let (half_w, half_h) = (w * depth / (2.0 * f), h * depth / (2.0 * f));
        if r.clipped_u() {
            h_clipped.push(half_w);
        } else {
            h_full.push(half_w);
        }
        if r.clipped_v() {
            v_clipped.push(half_h);
        } else {
            v_full.push(half_h);
        }
    }
    let pick = |full: &mut Vec<f64>, clipped: &[f64]| {
        quantile(full, 0.5)
            .or_else(|| clipped.iter().copied().reduce(f64::max))
            .unwrap_or(0.0)
    };
    let horizontal = pick(&mut h_full, &h_clipped);
    let vertical = pick(&mut v_full, &v_clipped);
    Vector3::new(horizontal, horizontal, vertical)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::connectivity::{load_graphs, read_scans};
    use crate::synthetic::{self, SyntheticWorld};

    struct World {
        _dir: tempfile::TempDir,
        data: DataDir,
        truth: SyntheticWorld,
        graphs: BTreeMap<String, NavGraph>,
        categories: Categories,
    }

    fn synthetic_world() -> World {
        let dir = tempfile::tempdir().unwrap();
        let truth = synthetic::write(dir.path(), 7).unwrap();
        let data = DataDir::open(dir.path()).unwrap();
        let graphs = load_graphs(&data, &read_scans(&data).unwrap()).unwrap();
        let categories = Categories::load(&data).unwrap();
        World {
            _dir: dir,
            data,
            truth,
            graphs,
            categories,
        }
    }

    fn maps(w: &World, options: MapOptions) -> Vec<ObjectMap> {
        build_object_maps(&w.data, &w.graphs, &w.categories, options).unwrap()
    }

    /// Every mapped object with its true centre and its scan's graph.
    fn with_truth<'a>(
        w: &'a World,
        maps: &'a [ObjectMap],
    ) -> Vec<(&'a MapObject, Vector3<f64>, &'a NavGraph)> {
        let mut out = Vec::new();
        for m in maps {
            let i = w.truth.scans.iter().position(|s| *s == m.scan).unwrap();
            for o in &m.objects {
                let t = w.truth.objects[i].iter().find(|t| t.id == o.id).unwrap();
                out.push((o, Vector3::from(t.centre), &w.graphs[&m.scan]));
            }
        }
        out
    }

    #[test]
    fn multiview_cubes_triangulate_near_their_centres() {
        let w = synthetic_world();
        for triangulation in [Triangulation::LeastSquares, Triangulation::Robust] {
            let maps = maps(
                &w,
                MapOptions {
                    triangulation,
                    ..MapOptions::default()
                },
            );
            let mut errors: Vec<f64> = with_truth(&w, &maps)
                .into_iter()
                .filter(|(o, _, _)| o.placement == Placement::Triangulated)
                .map(|(o, t, _)| (o.centroid - t).norm())
                .collect();
            assert!(errors.len() >= 10, "{triangulation:?}: {}", errors.len());
            let median = quantile(&mut errors, 0.5).unwrap();
            let worst = quantile(&mut errors, 1.0).unwrap();
            // The box centre of a cube a metre away is not quite the projection of its centre
            // (the near faces look bigger; boxes are clipped at the image border), so the
            // points miss by a few centimetres.
            assert!(median < 0.08, "{triangulation:?}: median error {median}");
            assert!(worst < 0.2, "{triangulation:?}: worst error {worst}");
            let stats = summarize(&maps);
            assert_eq!(stats.multiview_objects, errors.len());
            assert!(stats.bbox_hit_rate.unwrap() > 0.95, "{stats:?}");
            assert!(stats.median_residual_m.unwrap() < 0.08, "{stats:?}");
        }
    }

    #[test]
    fn single_view_objects_lie_on_their_ray_within_the_radius() {
        let w = synthetic_world();
        let (a, b) = (&w.graphs["synthA"], &w.graphs["synthB"]);
        let boxes_a = load_scan_boxes(&w.data, a).unwrap();
        // Every synthetic cube is within 3 m of several viewpoints; keeping only the boxes of
        // one viewpoint of synthB makes its objects single-view, while synthA's triangulated
        // cubes provide the depth prior.
        let mut boxes_b = load_scan_boxes(&w.data, b).unwrap();
        boxes_b.iter_mut().skip(1).for_each(Vec::clear);
        let maps = build_object_maps_from_boxes(
            &[(a, &boxes_a[..]), (b, &boxes_b[..])],
            &w.categories,
            MapOptions::default(),
        );
        let eye = Vector3::from(b.position(0));
        let mut n = 0;
        for (o, truth, graph) in with_truth(&w, &maps) {
            if graph.scan() != "synthB" {
                continue;
            }
            n += 1;
            assert_eq!(o.placement, Placement::DepthPrior);
            assert_eq!(o.seen_from, vec![0]);
            assert!(o.residual.is_none());
            let (got, want) = (o.centroid - eye, truth - eye);
            assert!(got.norm() <= ANNOTATION_RADIUS + 1e-9);
            // The chairs, doors, ... of synthA stand 0.8-2.2 m from the viewpoints that see them.
            assert!((0.8..2.5).contains(&got.norm()), "{}", got.norm());
            let angle = got.angle(&want).to_degrees();
            assert!(angle < 5.0, "object {} is {angle} degrees off", o.id);
            assert!(o.half_extent.x > 0.0 && o.half_extent.z > 0.0);
        }
        assert!(n > 0, "synthB's first viewpoint sees objects");
        let stats = summarize(&maps);
        assert_eq!(stats.singleview_objects, n);
        assert_eq!(stats.multiview_objects, w.truth.objects[0].len());
    }

    #[test]
    fn extents_match_the_cubes() {
        let w = synthetic_world();
        let maps = maps(&w, MapOptions::default());
        let synth = w.truth.objects.iter().flatten().collect::<Vec<_>>();
        let mut ratios: Vec<f64> = Vec::new();
        for (o, _, _) in with_truth(&w, &maps) {
            if o.placement != Placement::Triangulated {
                continue;
            }
            assert_eq!(o.half_extent.x, o.half_extent.y);
            let half = synth.iter().find(|s| s.id == o.id).unwrap().half_size;
            ratios.push(o.half_extent.x / half);
            ratios.push(o.half_extent.z / half);
        }
        // A cube's box spans its silhouette, a little wider than one face at the centre's
        // depth, so the extent comes out somewhat above the half edge.
        let median = quantile(&mut ratios, 0.5).unwrap();
        assert!(
            (0.8..1.6).contains(&median),
            "median extent / half edge {median}"
        );
    }

    #[test]
    fn wrong_conventions_do_not_meet_on_the_synthetic_world() {
        let w = synthetic_world();
        let residual = |convention| {
            summarize(&maps(
                &w,
                MapOptions {
                    convention,
                    ..MapOptions::default()
                },
            ))
            .median_residual_m
            .unwrap()
        };
        let right = residual(Convention::Simulator);
        for wrong in [Convention::MirroredU, Convention::FlippedElevation] {
            assert!(residual(wrong) > 3.0 * right, "{wrong:?}");
        }
    }

    #[test]
    fn unmapped_names_become_void_and_boxless_objects_are_counted() {
        let w = synthetic_world();
        let graph = &w.graphs["synthB"];
        let view = |view, x| ViewBox {
            view,
            bbox: [x, 200.0, 40.0, 40.0],
        };
        let mut boxes: Vec<Vec<ObjectBoxes>> = vec![Vec::new(); graph.len()];
        boxes[0] = vec![
            ObjectBoxes {
                id: 1,
                name: "no such category".into(),
                views: vec![view(13, 300.0)],
            },
            ObjectBoxes {
                id: 2,
                name: "chair".into(),
                views: vec![],
            },
            ObjectBoxes {
                id: 3,
                name: "unknown".into(),
                views: vec![view(12, 100.0), view(13, 500.0)],
            },
        ];
        boxes[1] = vec![ObjectBoxes {
            id: 2,
            name: "chair".into(),
            views: vec![],
        }];
        let maps = build_object_maps_from_boxes(
            &[(graph, &boxes[..])],
            &w.categories,
            MapOptions::default(),
        );
        let [map] = &maps[..] else { panic!() };
        assert_eq!(map.objects.len(), 2);
        assert_eq!(map.objects_without_boxes, 1);
        assert!(map.get(2).is_none());
        let unmapped = map.get(1).unwrap();
        assert_eq!((unmapped.class, unmapped.mapped), (0, false));
        // "unknown" is mpcat40 41, unlabeled, which the mapping folds into void.
        let unlabeled = map.get(3).unwrap();
        assert_eq!((unlabeled.class, unlabeled.mapped), (0, true));
        assert_eq!(unlabeled.views, 2);
        let stats = summarize(&maps);
        assert_eq!(
            (
                stats.objects,
                stats.unmapped_objects,
                stats.singleview_objects
            ),
            (2, 1, 2)
        );
        assert_eq!(stats.bbox_hit_rate, None);
        // Nothing was triangulated, so the prior is half the annotation radius.
        let eye = Vector3::from(graph.position(0));
        assert!(((unmapped.centroid - eye).norm() - ANNOTATION_RADIUS / 2.0).abs() < 1e-9);
    }

    /// The real data: `$VLN_BENCH_DATA`, else `../shared/data` beside the workspace.
    fn real_data() -> DataDir {
        let root = match std::env::var_os(crate::data_dir::DATA_ENV) {
            Some(d) if !d.is_empty() => std::path::PathBuf::from(d),
            _ => std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"),
        };
        DataDir::open(root).expect("the real data (set VLN_BENCH_DATA)")
    }

    #[test]
    fn real_annotations_pin_down_the_camera_conventions() {
        let data = real_data();
        let graphs = load_graphs(&data, &read_scans(&data).unwrap()).unwrap();
        let categories = Categories::load(&data).unwrap();
        for triangulation in [Triangulation::LeastSquares, Triangulation::Robust] {
            let residual = |convention| {
                let options = MapOptions {
                    convention,
                    triangulation,
                };
                let maps = build_object_maps(&data, &graphs, &categories, options).unwrap();
                let stats = summarize(&maps);
                assert_eq!(stats.viewpoints, 10_567);
                assert_eq!(stats.multiview_objects, 7_515);
                stats.median_residual_m.unwrap()
            };
            let right = residual(Convention::Simulator);
            assert!(right < 0.14, "{triangulation:?}: {right}");
            for wrong in [Convention::MirroredU, Convention::FlippedElevation] {
                let bad = residual(wrong);
                assert!(
                    bad >= 3.0 * right,
                    "{triangulation:?} {wrong:?}: {bad} vs {right}"
                );
            }
        }
    }
}
