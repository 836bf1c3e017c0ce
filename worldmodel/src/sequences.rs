//! The paths a world model is rolled out along, for both layers' evaluations: an R2R
//! split's gold paths, any R2R-format file of paths, or random walks; and the world they are
//! read in (every scan's graph and ground truth).

use std::collections::BTreeMap;
use std::path::Path;

use r2r::observation::pano::SemanticPano;
use r2r::observation::store::GroundTruth;
use r2r::{NavGraph, Node};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

use crate::random_walks::self_avoiding_walk;
use crate::WorldModelError;

/// The last step of the "1–6 steps" mean.
pub const MAX_REPORTED_STEP: usize = 6;

/// A path to roll out along.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Sequence {
    /// The scan.
    pub scan: String,
    /// Viewpoints in order.
    pub nodes: Vec<Node>,
}

/// The scans' graphs and ground truth.
pub struct EvalWorld<'a> {
    /// Navigation graphs by scan.
    pub graphs: &'a BTreeMap<String, NavGraph>,
    /// Ground truth of every viewpoint.
    pub gt: &'a GroundTruth,
}

impl EvalWorld<'_> {
    pub(crate) fn graph(&self, scan: &str) -> Result<&NavGraph, WorldModelError> {
        self.graphs
            .get(scan)
            .ok_or_else(|| WorldModelError::Data(r2r::Error::UnknownScan(scan.to_string())))
    }

    pub(crate) fn pano(&self, scan: &str, node: Node) -> Result<&SemanticPano, WorldModelError> {
        self.gt.pano(scan, node).ok_or_else(|| {
            WorldModelError::Invalid(format!("no ground truth for node {node} of {scan}"))
        })
    }
}

/// An entry of an R2R-format file: only the scan and the path are read.
#[derive(Debug, Deserialize)]
struct PathEntry {
    scan: String,
    path: Vec<String>,
}

/// Reads the paths of any R2R-format JSON file (a list of objects with `scan` and `path`),
/// resolving viewpoint ids against the graphs.
pub fn read_paths(
    file: &Path,
    graphs: &BTreeMap<String, NavGraph>,
) -> Result<Vec<Sequence>, WorldModelError> {
    let bad = |msg: String| WorldModelError::Data(r2r::Error::format(file, msg));
    let bytes = std::fs::read(file).map_err(|e| WorldModelError::Data(r2r::Error::io(file, e)))?;
    let entries: Vec<PathEntry> = serde_json::from_slice(&bytes)
        .map_err(|e| bad(format!("not an R2R-format list of {{scan, path}}: {e}")))?;
    if entries.is_empty() {
        return Err(bad("holds no paths".into()));
    }
    entries
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let g = graphs
                .get(&e.scan)
                .ok_or_else(|| bad(format!("entry {i}: unknown scan {:?}", e.scan)))?;
            let nodes = e
                .path
                .iter()
                .map(|v| {
                    g.node(v).ok_or_else(|| {
                        bad(format!(
                            "entry {i}: unknown viewpoint {v:?} in scan {}",
                            e.scan
                        ))
                    })
                })
                .collect::<Result<Vec<_>, _>>()?;
            // A rollout predicts each viewpoint after the first from the ones before it,
            // moving along the graph's edges (or staying put); anything else is no sequence of
            // the task.
            if nodes.len() < 2 {
                return Err(bad(format!(
                    "entry {i}: a path of {} viewpoint(s) has nothing to predict (at least 2 are needed)",
                    nodes.len()
                )));
            }
            if let Some(w) = nodes.windows(2).find(|w| w[0] != w[1] && !g.is_adjacent(w[0], w[1])) {
                return Err(bad(format!(
                    "entry {i}: {} and {} are not neighbours in scan {} (a path moves along the navigation graph)",
                    g.id(w[0]),
                    g.id(w[1]),
                    e.scan
                )));
            }
            Ok(Sequence {
                scan: e.scan.clone(),
                nodes,
            })
        })
        .collect()
}

/// The sequences of an R2R split's gold paths.
pub fn split_sequences(
    dataset: &r2r::Dataset,
    graphs: &BTreeMap<String, NavGraph>,
) -> Result<Vec<Sequence>, WorldModelError> {
    dataset
        .paths
        .iter()
        .map(|p| {
            let (_, nodes) = r2r::navgraph::resolve(graphs, &p.scan, &p.path)?;
            Ok(Sequence {
                scan: p.scan.clone(),
                nodes,
            })
        })
        .collect()
}

/// `count` random walks of `min_len..=max_len` viewpoints over the given scans (round
/// robin), seeded per walk; in R2R format for `--paths`.
pub fn random_walk_paths(
    graphs: &[&NavGraph],
    count: usize,
    min_len: usize,
    max_len: usize,
    seed: u64,
) -> Vec<serde_json::Value> {
    (0..count)
        .filter_map(|i| {
            let g = graphs.get(i % graphs.len().max(1))?;
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(i as u64);
            let len = rand::Rng::random_range(&mut rng, min_len..=max_len.max(min_len));
            let walk = self_avoiding_walk(g, &mut rng, len)?;
            Some(serde_json::json!({
                "scan": g.scan(),
                "path_id": i,
                "path": walk.iter().map(|&n| g.id(n)).collect::<Vec<_>>(),
            }))
        })
        .collect()
}

/// The sequences longer than `context` (those with a step to predict) and the most steps
/// any of them has; a context of no viewpoint is an error.
pub(crate) fn usable_sequences(
    sequences: &[Sequence],
    context: usize,
) -> Result<(Vec<&Sequence>, usize), WorldModelError> {
    if context == 0 {
        return Err(WorldModelError::Invalid(
            "the context must hold at least one viewpoint".into(),
        ));
    }
    let usable: Vec<&Sequence> = sequences
        .iter()
        .filter(|s| s.nodes.len() > context)
        .collect();
    let steps = usable
        .iter()
        .map(|s| s.nodes.len() - context)
        .max()
        .unwrap_or(0);
    Ok((usable, steps))
}
