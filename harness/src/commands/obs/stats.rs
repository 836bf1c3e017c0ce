//! `vln-bench obs stats`: the object map behind the ground-truth observations, how well
//! its triangulated centroids fit the annotated boxes, and the language and detection
//! layers.

use anyhow::Result;
use r2r::categories::Categories;
use r2r::connectivity::{load_graphs, read_scans};
use r2r::objects::{build_object_maps, summarize, MapOptions, MapStats, Triangulation};
use r2r::observation::layer_stats::LayerStats;
use serde::Serialize;

use super::layers;
use crate::commands::Globals;
use harness::timing::Timer;

/// The command-line names of [`Triangulation`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Method {
    /// One unit of weight per viewpoint, then Cauchy-reweighted least squares
    Robust,
    /// Plain least squares, every ray weighted alike
    LeastSquares,
}

impl Method {
    fn triangulation(self) -> Triangulation {
        match self {
            Method::Robust => Triangulation::Robust,
            Method::LeastSquares => Triangulation::LeastSquares,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Method::Robust => "robust",
            Method::LeastSquares => "least-squares",
        }
    }
}

/// The JSON of `obs stats`: the six headline keys first, in this order.
#[derive(Debug, Serialize)]
struct StatsJson {
    viewpoints: usize,
    objects: usize,
    multiview_objects: usize,
    median_residual_m: Option<f64>,
    p90_residual_m: Option<f64>,
    bbox_hit_rate: Option<f64>,
    singleview_objects: usize,
    objects_without_boxes: usize,
    unmapped_objects: usize,
    median_mean_residual_m: Option<f64>,
    median_rms_residual_m: Option<f64>,
    bbox_annotations: usize,
    bbox_hits: usize,
    scans: usize,
    triangulation: &'static str,
    build_seconds: f64,
    #[serde(flatten)]
    layers: LayerStats,
}

impl StatsJson {
    fn new(s: &MapStats, method: Method, build_seconds: f64, layers: LayerStats) -> Self {
        StatsJson {
            viewpoints: s.viewpoints,
            objects: s.objects,
            multiview_objects: s.multiview_objects,
            median_residual_m: s.median_residual_m,
            p90_residual_m: s.p90_residual_m,
            bbox_hit_rate: s.bbox_hit_rate,
            singleview_objects: s.singleview_objects,
            objects_without_boxes: s.objects_without_boxes,
            unmapped_objects: s.unmapped_objects,
            median_mean_residual_m: s.median_mean_residual_m,
            median_rms_residual_m: s.median_rms_residual_m,
            bbox_annotations: s.bbox_annotations,
            bbox_hits: s.bbox_hits,
            scans: s.scans,
            triangulation: method.name(),
            build_seconds,
            layers,
        }
    }
}

pub fn run(g: &Globals, json: bool, method: Method) -> Result<()> {
    let mut timer = Timer::new(g.timing);
    let data = g.data()?;
    let scans = read_scans(&data)?;
    let graphs = load_graphs(&data, &scans)?;
    let categories = Categories::load(&data)?;
    timer.phase("load graphs and categories");
    let start = std::time::Instant::now();
    let options = MapOptions {
        triangulation: method.triangulation(),
        ..MapOptions::default()
    };
    let maps = build_object_maps(&data, &graphs, &categories, options)?;
    let build_seconds = start.elapsed().as_secs_f64();
    timer.phase("load boxes and build object maps");
    let s = summarize(&maps);
    let layer_stats = layers::stats(&data, &categories, &mut timer)?;
    if json {
        let out = StatsJson::new(&s, method, build_seconds, layer_stats);
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        let metres = |v: Option<f64>| v.map_or("n/a".to_string(), |m| format!("{m:.3} m"));
        println!("data dir: {}", data.root().display());
        println!("scans: {}, viewpoints: {}", s.scans, s.viewpoints);
        println!(
            "objects: {} ({} triangulated from several viewpoints, {} from one viewpoint by the depth prior)",
            s.objects, s.multiview_objects, s.singleview_objects
        );
        println!(
            "left out: {} objects listed without any box; {} objects with an unmapped name (void)",
            s.objects_without_boxes, s.unmapped_objects
        );
        println!(
            "triangulation ({}): median residual {} (p90 {}; median of the mean {}, of the RMS {})",
            method.name(),
            metres(s.median_residual_m),
            metres(s.p90_residual_m),
            metres(s.median_mean_residual_m),
            metres(s.median_rms_residual_m)
        );
        println!(
            "box hits: {} of {} boxes of triangulated objects ({})",
            s.bbox_hits,
            s.bbox_annotations,
            s.bbox_hit_rate
                .map_or("n/a".to_string(), |r| format!("{:.1}%", 100.0 * r))
        );
        println!("built in {build_seconds:.3} s");
        layers::print(&layer_stats);
    }
    Ok(())
}
