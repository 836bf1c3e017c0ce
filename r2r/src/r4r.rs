//! R4R ("Room-for-Room"; Jain et al., "Stay on the Path: Instruction Fidelity in
//! Vision-and-Language Navigation", ACL 2019) built from R2R.
//!
//! The rule, as the README of google-research's `r4r` directory states it: path P1 is joined
//! to path P2 of the same scan when the shortest-path distance from P1's last viewpoint to
//! P2's first is at most 3.0 m; the joined path is P1, the shortest path from its end to P2's
//! start, then P2, and every instruction of P1 is paired with every instruction of P2.
//! Distances and shortest paths are measured with each viewpoint at the floor point under its
//! camera ([`load_floor_graph`]); [`build`] says the other details that fix the output, chosen
//! to match the published data.
//!
//! The output is an R2R-format file: [`crate::episode_file`] reads it as a split.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::connectivity::parse_connectivity;
use crate::data_dir::DataDir;
use crate::error::{Error, Result};
use crate::metrics::path_length;
use crate::navgraph::{NavGraph, Node};
use crate::splits::{Dataset, R2rPath};

/// The published join threshold: P1's end within this shortest-path distance of P2's start.
pub const MAX_JOIN_DISTANCE: f64 = 3.0;

/// One joined path: an R2R-format entry plus the published script's extra fields.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct R4rPath {
    /// The R2R fields: scan, index as `path_id`, viewpoints, P1's heading, distance, and the
    /// paired instructions.
    #[serde(flatten)]
    pub path: R2rPath,
    /// The shortest path from P1's start to P2's end.
    pub shortest_path: Vec<String>,
    /// Its length in metres (0 where the joined path ends where it starts).
    pub shortest_path_distance: f64,
    /// The R2R `path_id` of P1.
    pub first_path_id: u64,
    /// The R2R `path_id` of P2.
    pub second_path_id: u64,
}

/// What the published script prints after building a split.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// The join threshold used (m).
    pub max_join_distance: f64,
    /// Instructions over all joined paths.
    pub instructions: usize,
    /// Joined paths.
    pub paths: usize,
    /// Mean `distance` of the joined paths (m).
    pub avg_distance: f64,
    /// Mean shortest-path distance from start to goal (m).
    pub avg_shortest_path_distance: f64,
    /// Mean number of viewpoints of a joined path.
    pub avg_steps: f64,
    /// Mean number of viewpoints of the shortest path from start to goal.
    pub avg_shortest_path_steps: f64,
    /// Ordered pairs not joined because P1's end is too far from P2's start.
    pub distance_filtered: usize,
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "  Distance threshold:              {} meters",
            self.max_join_distance
        )?;
        writeln!(
            f,
            "  Total instructions generated:    {}",
            self.instructions
        )?;
        writeln!(
            f,
            "  Average path distance (meters):  {}",
            self.avg_distance
        )?;
        writeln!(
            f,
            "  Average shortest path distance:  {}",
            self.avg_shortest_path_distance
        )?;
        writeln!(f, "  Average path length (steps):     {}", self.avg_steps)?;
        writeln!(
            f,
            "  Average shortest path length:    {}",
            self.avg_shortest_path_steps
        )?;
        writeln!(f, "  Total paths generated:           {}", self.paths)?;
        write!(
            f,
            "  Total distance filtered paths:   {}",
            self.distance_filtered
        )
    }
}

/// A built R4R split.
#[derive(Debug, Clone)]
pub struct R4r {
    /// The joined paths in order.
    pub paths: Vec<R4rPath>,
    /// Their summary.
    pub summary: Summary,
}

/// The navigation graph of `scan` with every viewpoint at the floor point under its camera:
/// the same viewpoints and edges as [`crate::connectivity::load_graph`], positions lowered by
/// the connectivity `height`. The published script read positions from the Matterport scans;
/// the floor point reproduces its val_seen and val_unseen counts exactly, the camera position
/// itself does not (`docs/decisions/r4r-floor-point.md`).
pub fn load_floor_graph(data: &DataDir, scan: &str) -> Result<NavGraph> {
    let file = data.connectivity_file(scan);
    let bytes = data.read(&file)?;
    let mut raw = parse_connectivity(&bytes).map_err(|msg| Error::format(&file, msg))?;
    for v in raw.iter_mut().filter(|v| v.included) {
        let height = v.height.ok_or_else(|| {
            Error::format(
                &file,
                format!("viewpoint {} has no camera height", v.image_id),
            )
        })?;
        // Row-major 4x4: element 11 is the z translation; from_raw refuses short poses.
        if let Some(z) = v.pose.get_mut(11) {
            *z -= height;
        }
    }
    NavGraph::from_raw(scan, &raw).map_err(|msg| Error::format(&file, msg))
}

/// The floor graphs of `scans`, loaded in parallel.
pub fn load_floor_graphs(data: &DataDir, scans: &[String]) -> Result<BTreeMap<String, NavGraph>> {
    scans
        .par_iter()
        .map(|s| load_floor_graph(data, s).map(|g| (s.clone(), g)))
        .collect()
}

/// Builds R4R from an R2R split with gold paths, on the floor graphs of its scans.
pub fn generate(data: &DataDir, r2r: &Dataset, max_join: f64) -> Result<R4r> {
    let floor = load_floor_graphs(data, &r2r.scans())?;
    build(r2r, &floor, max_join)
}

/// Builds R4R from `r2r`'s paths: the published rule with `max_join` as the threshold
/// (module docs). `graphs` must hold every scan, with floor positions for the published
/// numbers. Scans come in the order of their first path in the R2R file; within a scan every
/// ordered pair (P1, P2) of its paths in file order, P2 = P1 included, is tried. `path_id` is
/// the joined path's index in that order, so instruction `k` is `"<index>_<k>"` with
/// `k = i · |P2's instructions| + j` for P1's instruction `i` and P2's `j`. An instruction is
/// P1's text followed directly by P2's (R2R's texts end in a space or punctuation, so the
/// words stay apart); the heading is P1's. `distance` is P1's R2R `distance` + the
/// connection's length + P2's, as published (where an R2R path lacks `distance`, its length
/// on the floor graph stands in). Beside the R2R fields each entry keeps `shortest_path` and
/// `shortest_path_distance` (from P1's start to P2's end) and `first_path_id`/`second_path_id`.
pub fn build(r2r: &Dataset, graphs: &BTreeMap<String, NavGraph>, max_join: f64) -> Result<R4r> {
    if !r2r.source().has_gold() {
        return Err(Error::Invalid(format!(
            "{} has no gold paths to join into R4R",
            r2r.describe()
        )));
    }
    // Scans in the order of their first path; paths of a scan in file order.
    let mut order: Vec<(&str, Vec<&R2rPath>)> = Vec::new();
    let mut slot: BTreeMap<&str, usize> = BTreeMap::new();
    for p in &r2r.paths {
        let i = *slot.entry(p.scan.as_str()).or_insert_with(|| {
            order.push((p.scan.as_str(), Vec::new()));
            order.len() - 1
        });
        if let Some((_, list)) = order.get_mut(i) {
            list.push(p);
        }
    }
    let per_scan: Vec<(Vec<R4rPath>, usize)> = order
        .par_iter()
        .map(|(scan, paths)| {
            let graph = graphs
                .get(*scan)
                .ok_or_else(|| Error::UnknownScan(scan.to_string()))?;
            join_scan(graph, paths, max_join)
        })
        .collect::<Result<_>>()?;
    let mut out = Vec::new();
    let mut distance_filtered = 0;
    for (joined, filtered) in per_scan {
        out.extend(joined);
        distance_filtered += filtered;
    }
    for (i, p) in out.iter_mut().enumerate() {
        p.path.path_id = i as u64;
    }
    let summary = summarize(&out, max_join, distance_filtered);
    Ok(R4r {
        paths: out,
        summary,
    })
}

/// A path resolved against its scan's graph.
struct Resolved<'a> {
    path: &'a R2rPath,
    /// Its viewpoints, at least one.
    nodes: Vec<Node>,
    start: Node,
    end: Node,
    distance: f64,
}

impl<'a> Resolved<'a> {
    fn new(graph: &NavGraph, path: &'a R2rPath) -> Result<Self> {
        let nodes = path
            .path
            .iter()
            .map(|v| {
                graph.node(v).ok_or_else(|| Error::UnknownViewpoint {
                    scan: path.scan.clone(),
                    viewpoint: v.clone(),
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let (Some(&start), Some(&end)) = (nodes.first(), nodes.last()) else {
            return Err(Error::Invalid(format!(
                "R2R path {} has no viewpoints",
                path.path_id
            )));
        };
        let distance = path.distance.unwrap_or_else(|| path_length(graph, &nodes));
        Ok(Resolved {
            path,
            nodes,
            start,
            end,
            distance,
        })
    }
}

/// Every joinable ordered pair of one scan's paths (with `path_id` still unset), and the
/// number of pairs too far apart.
fn join_scan(graph: &NavGraph, paths: &[&R2rPath], max_join: f64) -> Result<(Vec<R4rPath>, usize)> {
    let resolved = paths
        .iter()
        .map(|p| Resolved::new(graph, p))
        .collect::<Result<Vec<_>>>()?;
    let mut joined = Vec::new();
    let mut filtered = 0;
    for first in &resolved {
        for second in &resolved {
            // The end of P1 recurs over this loop: its row is the one reused.
            let gap = graph.distance(first.end, second.start);
            // Unreachable starts are never joined, whatever the threshold.
            if !gap.is_finite() || gap > max_join {
                filtered += 1;
                continue;
            }
            joined.push(join(graph, first, second, gap));
        }
    }
    Ok((joined, filtered))
}

/// P1, the shortest path from its end to P2's start (`gap` metres), then P2.
fn join(graph: &NavGraph, first: &Resolved<'_>, second: &Resolved<'_>, gap: f64) -> R4rPath {
    let ids = |nodes: &[Node]| -> Vec<String> {
        nodes.iter().map(|&n| graph.id(n).to_string()).collect()
    };
    // The connection starts at P1's last viewpoint and ends at P2's first.
    let before = first.nodes.split_last().map_or(&[][..], |(_, init)| init);
    let after = second.nodes.split_first().map_or(&[][..], |(_, rest)| rest);
    let mut nodes = before.to_vec();
    nodes.extend(graph.shortest_path(first.end, second.start));
    nodes.extend_from_slice(after);
    let instructions = first
        .path
        .instructions
        .iter()
        .flat_map(|x| {
            second
                .path
                .instructions
                .iter()
                .map(move |y| format!("{x}{y}"))
        })
        .collect();
    R4rPath {
        path: R2rPath {
            scan: first.path.scan.clone(),
            path_id: 0,
            path: ids(&nodes),
            heading: first.path.heading,
            distance: Some(first.distance + gap + second.distance),
            instructions,
        },
        shortest_path: ids(&graph.shortest_path(first.start, second.end)),
        shortest_path_distance: graph.distance(first.start, second.end),
        first_path_id: first.path.path_id,
        second_path_id: second.path.path_id,
    }
}

fn summarize(paths: &[R4rPath], max_join: f64, distance_filtered: usize) -> Summary {
    // Means of nothing are 0, so that an empty result prints numbers, not NaN.
    let mean = |f: &dyn Fn(&R4rPath) -> f64| {
        if paths.is_empty() {
            0.0
        } else {
            paths.iter().map(f).sum::<f64>() / paths.len() as f64
        }
    };
    Summary {
        max_join_distance: max_join,
        instructions: paths.iter().map(|p| p.path.instructions.len()).sum(),
        paths: paths.len(),
        avg_distance: mean(&|p| p.path.distance.unwrap_or(0.0)),
        avg_shortest_path_distance: mean(&|p| p.shortest_path_distance),
        avg_steps: mean(&|p| p.path.path.len() as f64),
        avg_shortest_path_steps: mean(&|p| p.shortest_path.len() as f64),
        distance_filtered,
    }
}

/// Writes joined paths as an R2R-format JSON file (one line, R2R fields first).
pub fn write(path: &Path, paths: &[R4rPath]) -> Result<()> {
    let bytes = serde_json::to_vec(paths)
        .map_err(|e| Error::Invalid(format!("cannot write {}: {e}", path.display())))?;
    crate::fs::write_atomic(path, &bytes).map_err(|e| Error::io(path, e))
}
