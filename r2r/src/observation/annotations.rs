//! Everything a ground-truth observation is made from: every scan's graph, REVERIE boxes,
//! object map and LangNav captions and detections, loaded once, and which scans are the
//! train scans (the caption vocabulary is built from theirs only).

use std::collections::{BTreeMap, BTreeSet};

use rayon::prelude::*;

use super::detections::{place_scan, DetectedObject, DetectionSettings, PlacementCounts};
use super::langnav::{load_scans, ScanLangNav};
use super::painting::{ObsSettings, ScanPainter};
use super::pano::{Frusta, SemanticPano};
use crate::boxes::{load_scan_boxes, ObjectBoxes};
use crate::categories::Categories;
use crate::connectivity::{load_graphs, read_scans};
use crate::data_dir::DataDir;
use crate::error::{Error, Result};
use crate::navgraph::NavGraph;
use crate::objects::{build_object_maps_from_boxes, MapOptions, ObjectMap};
use crate::splits::{Dataset, Split};

/// The annotations of every scan.
///
/// All scans are always mapped together: a single-view object's depth prior comes from the
/// multi-view objects of every scan, so a viewpoint's panorama does not depend on which
/// other scans were asked for.
#[derive(Debug)]
pub struct Annotations {
    graphs: BTreeMap<String, NavGraph>,
    boxes: Vec<Vec<Vec<ObjectBoxes>>>,
    maps: Vec<ObjectMap>,
    langnav: Vec<ScanLangNav>,
    train_scans: BTreeSet<String>,
}

/// One scan's annotations.
#[derive(Debug, Clone, Copy)]
pub struct ScanAnnotations<'a> {
    /// The navigation graph.
    pub graph: &'a NavGraph,
    /// The boxes seen from each viewpoint, indexed by node.
    pub boxes: &'a [Vec<ObjectBoxes>],
    /// The object map.
    pub map: &'a ObjectMap,
    /// The captions and detections of each viewpoint.
    pub langnav: &'a ScanLangNav,
    /// Whether this is one of the R2R train scans.
    pub train: bool,
}

impl ScanAnnotations<'_> {
    /// The scan's detections placed in 3D and merged, per node.
    pub fn place_detections(
        &self,
        settings: &DetectionSettings,
    ) -> (Vec<Vec<DetectedObject>>, PlacementCounts) {
        place_scan(
            self.graph,
            self.boxes,
            self.map,
            |n| self.langnav.detections(n),
            settings,
        )
    }
}

impl Annotations {
    /// Loads the graphs, boxes, captions and detections of every scan and builds the
    /// object maps.
    pub fn load(data: &DataDir, categories: &Categories) -> Result<Self> {
        let graphs = load_graphs(data, &read_scans(data)?)?;
        let langnav = load_scans(data, graphs.values().collect::<Vec<_>>())?;
        let train_scans = Dataset::load(data, Split::Train)?
            .scans()
            .into_iter()
            .collect();
        let boxes = graphs
            .par_iter()
            .map(|(_, g)| load_scan_boxes(data, g))
            .collect::<Result<Vec<_>>>()?;
        let pairs: Vec<(&NavGraph, &[Vec<ObjectBoxes>])> = graphs
            .values()
            .zip(&boxes)
            .map(|(g, b)| (g, b.as_slice()))
            .collect();
        let maps = build_object_maps_from_boxes(&pairs, categories, MapOptions::default());
        Ok(Annotations {
            graphs,
            boxes,
            maps,
            langnav,
            train_scans,
        })
    }

    /// The navigation graphs, by scan.
    pub fn graphs(&self) -> &BTreeMap<String, NavGraph> {
        &self.graphs
    }

    /// Every scan's annotations, in scan order.
    pub fn scans(&self) -> impl IndexedParallelIterator<Item = ScanAnnotations<'_>> + '_ {
        let graphs: Vec<&NavGraph> = self.graphs.values().collect();
        graphs
            .into_par_iter()
            .zip(self.boxes.par_iter())
            .zip(self.maps.par_iter())
            .zip(self.langnav.par_iter())
            .map(|(((graph, boxes), map), langnav)| ScanAnnotations {
                graph,
                boxes,
                map,
                langnav,
                train: self.train_scans.contains(graph.scan()),
            })
    }

    /// One scan's annotations.
    pub fn scan(&self, scan: &str) -> Result<ScanAnnotations<'_>> {
        let i = self
            .graphs
            .keys()
            .position(|s| s == scan)
            .ok_or_else(|| Error::UnknownScan(scan.to_string()))?;
        match (
            self.graphs.get(scan),
            self.boxes.get(i),
            self.maps.get(i),
            self.langnav.get(i),
        ) {
            (Some(graph), Some(boxes), Some(map), Some(langnav)) => Ok(ScanAnnotations {
                graph,
                boxes,
                map,
                langnav,
                train: self.train_scans.contains(scan),
            }),
            _ => Err(Error::UnknownScan(scan.to_string())),
        }
    }

    /// Paints chosen viewpoints of one scan with `settings` (e.g. at a larger size for a
    /// picture).
    pub fn paint(
        &self,
        scan: &str,
        viewpoints: &[String],
        settings: ObsSettings,
    ) -> Result<Vec<SemanticPano>> {
        let s = self.scan(scan)?;
        let nodes = viewpoints
            .iter()
            .map(|v| {
                s.graph.node(v).ok_or_else(|| Error::UnknownViewpoint {
                    scan: scan.to_string(),
                    viewpoint: v.clone(),
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let frusta = Frusta::new(settings.size);
        let placed = match settings.detections {
            Some(d) => s.place_detections(&d).0,
            None => Vec::new(),
        };
        let painter = ScanPainter::new(&frusta, s.graph, s.boxes, s.map).with_detections(&placed);
        Ok(nodes
            .par_iter()
            .map(|&n| painter.paint(n, settings.layers))
            .collect())
    }
}
