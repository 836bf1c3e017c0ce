//! What the language and detection layers hold and how well the detections are placed:
//! the measurements behind `vln-bench obs stats` and the detection settings.

use rayon::prelude::*;
use serde::Serialize;

use super::annotations::{Annotations, ScanAnnotations};
use super::coco::{coco, NUM_COCO};
use super::detections::{
    best_annotation, depth_errors, depth_estimate_errors, overlap_share, BoxConvention,
    ClassErrors, DepthError, PlacementCounts, EVAL_IOU,
};
use super::painting::ZStats;
use super::store::{GroundTruth, ObsSettings};
use crate::geometry::NUM_VIEWS;
use crate::navgraph::Node;

/// Confidence thresholds compared in [`LayerStats::confidence`].
pub const THRESHOLDS: [f32; 5] = [0.3, 0.4, 0.5, 0.6, 0.7];

/// What one confidence threshold keeps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ThresholdRow {
    /// The threshold.
    pub min_confidence: f32,
    /// Detections kept per viewpoint.
    pub kept_per_viewpoint: f64,
    /// Of the kept detections with a mapped class, the share overlapping a same-class
    /// annotated box of the view at IoU ≥ 0.5 (annotations reach 3 m only, so this is a
    /// lower bound of the precision).
    pub annotated_share: f64,
}

/// Share of the annotated boxes (of classes some COCO class maps to) that a same-class
/// detection overlaps at IoU ≥ 0.5 in the same view, under three conventions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ConventionCheck {
    /// Annotated boxes of mapped classes.
    pub annotated_boxes: usize,
    /// As written.
    pub as_written: f64,
    /// Against the view one heading step clockwise.
    pub heading_shifted: f64,
    /// With x mirrored.
    pub mirrored: f64,
}

/// The language and detection layers of every viewpoint, and the structure before and after
/// the detections are painted.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LayerStats {
    /// Views of all viewpoints (36 each).
    pub views: usize,
    /// Of those, the views with a non-empty caption.
    pub views_with_caption: usize,
    /// Words in the caption vocabulary.
    pub caption_vocabulary: usize,
    /// Mean distinct vocabulary words per view.
    pub words_per_view: f64,
    /// DETR detections per viewpoint, before any threshold.
    pub detections_per_viewpoint: f64,
    /// Detections per viewpoint at or above the confidence threshold (the detection layer).
    pub detections_kept_per_viewpoint: f64,
    /// Of the kept detections, the share whose COCO class maps to mpcat40.
    pub mapped_class_coverage: f64,
    /// Of the kept, mapped detections, the share placed (by a match, a ray match, the
    /// ground contact, or joined to another view of a placed object).
    pub placed_share: f64,
    /// Objects per viewpoint painted into the structure, after merging.
    pub structure_objects_per_viewpoint: f64,
    /// What became of the detections.
    pub placement: PlacementCounts,
    /// What the z-buffer did with the detection pixels.
    pub zbuffer: ZStats,
    /// Share of panorama pixels that are not void without the detections.
    pub non_void_share_before: f64,
    /// The same with them.
    pub non_void_share_after: f64,
    /// Ground-contact depth against matched triangulated annotations, per COCO class.
    pub depth_errors: Vec<DepthError>,
    /// What each confidence threshold keeps.
    pub confidence: Vec<ThresholdRow>,
    /// The convention check of the boxes.
    pub convention: ConventionCheck,
    /// The confidence threshold of the settings.
    pub min_confidence: f32,
}

#[derive(Default)]
struct ScanSums {
    views: usize,
    captioned: usize,
    detections: usize,
    kept: Vec<(usize, usize, usize)>,
    errors: Vec<ClassErrors>,
    conventions: [(usize, usize); 3],
}

/// Measures the layers of `annotations`; `before` and `after` are their ground truth without
/// and with the detections painted (as [`GroundTruth::from_annotations`] builds them with
/// `settings.annotations_only()` and `settings`).
pub fn measure(
    annotations: &Annotations,
    settings: &ObsSettings,
    before: &GroundTruth,
    after: &GroundTruth,
) -> LayerStats {
    let min_confidence = settings.min_confidence();
    let sums: Vec<ScanSums> = annotations
        .scans()
        .map(|s| scan_sums(&s, settings))
        .collect();
    let viewpoints = after.num_viewpoints().max(1) as f64;
    let views: usize = sums.iter().map(|s| s.views).sum();
    let mut errors = vec![ClassErrors::default(); NUM_COCO];
    for s in &sums {
        for (all, e) in errors.iter_mut().zip(&s.errors) {
            all.extend(e);
        }
    }
    let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    let confidence = THRESHOLDS
        .iter()
        .enumerate()
        .map(|(i, &t)| {
            let (k, m, a) = sums
                .iter()
                .filter_map(|s| s.kept.get(i))
                .fold((0, 0, 0), |acc, &(k, m, a)| {
                    (acc.0 + k, acc.1 + m, acc.2 + a)
                });
            ThresholdRow {
                min_confidence: t,
                kept_per_viewpoint: k as f64 / viewpoints,
                annotated_share: ratio(a, m),
            }
        })
        .collect();
    let share = |i: usize| {
        let (t, h) = sums.iter().fold((0, 0), |acc, s| {
            let (t, h) = s.conventions.get(i).copied().unwrap_or_default();
            (acc.0 + t, acc.1 + h)
        });
        (t, ratio(h, t))
    };
    let words: usize = after
        .scans()
        .filter_map(|scan| {
            let n = after.num_viewpoints_of(scan)?;
            Some(
                (0..n as Node)
                    .filter_map(|node| after.words(scan, node))
                    .map(|w| (0..NUM_VIEWS).map(|v| w.view(v).len()).sum::<usize>())
                    .sum::<usize>(),
            )
        })
        .sum();
    let p = after.report().placement;
    LayerStats {
        views,
        views_with_caption: sums.iter().map(|s| s.captioned).sum(),
        caption_vocabulary: after.vocab().len(),
        words_per_view: ratio(words, views),
        detections_per_viewpoint: sums.iter().map(|s| s.detections).sum::<usize>() as f64
            / viewpoints,
        detections_kept_per_viewpoint: p.confident as f64 / viewpoints,
        mapped_class_coverage: ratio(p.mapped, p.confident),
        placed_share: ratio(p.matched + p.ray + p.contact + p.joined, p.mapped),
        structure_objects_per_viewpoint: p.objects as f64 / viewpoints,
        placement: p,
        zbuffer: after.report().zbuffer,
        non_void_share_before: before.report().non_void_share,
        non_void_share_after: after.report().non_void_share,
        depth_errors: depth_errors(&errors),
        confidence,
        convention: ConventionCheck {
            annotated_boxes: share(0).0,
            as_written: share(0).1,
            heading_shifted: share(1).1,
            mirrored: share(2).1,
        },
        min_confidence,
    }
}

/// One scan's counts behind [`measure`]: captions, detections, depth errors, the box
/// convention check and the detections kept at every confidence threshold.
fn scan_sums(s: &ScanAnnotations<'_>, settings: &ObsSettings) -> ScanSums {
    let dets = |n: Node| s.langnav.detections(n);
    let mut out = ScanSums {
        views: s.graph.len() * NUM_VIEWS,
        captioned: s.langnav.all_captions().filter(|c| !c.is_empty()).count(),
        detections: s.langnav.all_detections().len(),
        errors: vec![ClassErrors::default(); NUM_COCO],
        ..ScanSums::default()
    };
    let d = settings.detections.unwrap_or_default();
    depth_estimate_errors(s.graph, s.boxes, s.map, &dets, &d, &mut out.errors);
    for (slot, convention) in out.conventions.iter_mut().zip([
        BoxConvention::AsWritten,
        BoxConvention::HeadingShifted,
        BoxConvention::Mirrored,
    ]) {
        *slot = overlap_share(s.boxes, s.map, &dets, 0.0, convention);
    }
    out.kept = THRESHOLDS
        .iter()
        .map(|&t| {
            let (mut kept, mut mapped, mut annotated) = (0, 0, 0);
            for node in 0..s.graph.len() as Node {
                let own = s.boxes.get(node as usize).map(Vec::as_slice).unwrap_or(&[]);
                for d in dets(node).iter().filter(|d| d.confidence >= t) {
                    kept += 1;
                    let Some(c) = coco(d.class).filter(|c| c.mpcat40 != 0) else {
                        continue;
                    };
                    mapped += 1;
                    if best_annotation(own, s.map, c.mpcat40, d.view, &d.bbox)
                        .is_some_and(|(_, v)| v >= EVAL_IOU)
                    {
                        annotated += 1;
                    }
                }
            }
            (kept, mapped, annotated)
        })
        .collect();
    out
}
