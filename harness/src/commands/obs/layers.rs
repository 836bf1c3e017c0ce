//! The language and detection layers in `vln-bench obs stats`: what they hold, how the
//! detections are placed, and the structure before and after them.

use anyhow::Result;
use r2r::categories::Categories;
use r2r::observation::annotations::Annotations;
use r2r::observation::layer_stats::{measure, LayerStats};
use r2r::observation::store::{GroundTruth, ObsSettings};
use r2r::DataDir;

use harness::timing::Timer;

/// Builds the ground truth with and without the detections and measures the layers.
pub fn stats(data: &DataDir, categories: &Categories, timer: &mut Timer) -> Result<LayerStats> {
    let annotations = Annotations::load(data, categories)?;
    timer.phase("load annotations, captions and detections");
    let settings = ObsSettings::default();
    let before = GroundTruth::from_annotations(&annotations, settings.annotations_only());
    let after = GroundTruth::from_annotations(&annotations, settings);
    timer.phase("build the ground truth without and with detections");
    let s = measure(&annotations, &settings, &before, &after);
    timer.phase("measure the layers");
    Ok(s)
}

/// The layers as lines of text.
pub fn print(s: &LayerStats) {
    let pct = |x: f64| format!("{:.1}%", 100.0 * x);
    println!(
        "language: {} of {} views have a caption; {} caption words, {:.1} per view",
        s.views_with_caption, s.views, s.caption_vocabulary, s.words_per_view
    );
    println!(
        "detections: {:.1} per viewpoint, {:.1} kept (confidence >= {}), {} of them of a class that maps to mpcat40, {} of those placed; {:.1} objects per viewpoint after merging",
        s.detections_per_viewpoint,
        s.detections_kept_per_viewpoint,
        s.min_confidence,
        pct(s.mapped_class_coverage),
        pct(s.placed_share),
        s.structure_objects_per_viewpoint
    );
    let p = &s.placement;
    println!(
        "placement: {} matched to an annotated box, {} to a mapped object on their ray, {} by ground contact, {} joined to another view of a placed object, {} without a depth; {} detections merged into {} objects",
        p.matched, p.ray, p.contact, p.joined, p.no_depth, p.matched + p.ray + p.contact, p.objects
    );
    println!(
        "z-buffer: {} detection pixels onto void, {} in front of farther objects, {} hidden behind nearer or as near ones",
        s.zbuffer.onto_void, s.zbuffer.in_front, s.zbuffer.hidden
    );
    println!(
        "structure: {} of the panorama pixels non-void without detections, {} with",
        pct(s.non_void_share_before),
        pct(s.non_void_share_after)
    );
    let c = &s.convention;
    println!(
        "box convention: {} of {} annotated boxes have a same-class detection at IoU >= 0.5 as written, {} a heading step off, {} mirrored",
        pct(c.as_written),
        c.annotated_boxes,
        pct(c.heading_shifted),
        pct(c.mirrored)
    );
    println!("depth error against the triangulated annotations that detections match (IoU >= 0.5): ground contact, and the mapped object on the ray");
    println!("| COCO class | mpcat40 | floor | contact pairs | median m | p90 m | median signed m | ray pairs | same object |");
    println!("|---|---:|---|---:|---:|---:|---:|---:|---:|");
    let m = |v: Option<f64>| v.map_or("n/a".to_string(), |x| format!("{x:.2}"));
    for r in &s.depth_errors {
        println!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            r.class,
            r.mpcat40,
            if r.floor { "yes" } else { "no" },
            r.pairs,
            m(r.median_m),
            m(r.p90_m),
            m(r.median_signed_m),
            r.ray_pairs,
            r.ray_same_object.map_or("n/a".to_string(), pct),
        );
    }
    println!("confidence thresholds:");
    for r in &s.confidence {
        println!(
            "  >= {}: {:.1} kept per viewpoint, {} of the mapped ones on an annotated box",
            r.min_confidence,
            r.kept_per_viewpoint,
            pct(r.annotated_share)
        );
    }
}
