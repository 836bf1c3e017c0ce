//! The navigation graph of one scan: included viewpoints, navigable edges, all-pairs
//! shortest distances and paths.

use std::collections::VecDeque;

use rustc_hash::{FxHashMap as HashMap, FxHashSet as HashSet};
use std::sync::OnceLock;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use serde::{Deserialize, Serialize};

use crate::error::Error;

/// One entry of a connectivity file, in its upstream format.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RawViewpoint {
    /// The viewpoint id (the skybox prefix).
    pub image_id: String,
    /// Row-major 4x4 camera-to-world matrix; the translation column is the position.
    pub pose: Vec<f64>,
    /// Whether the simulator includes this viewpoint.
    pub included: bool,
    /// `visible[j]`: viewpoint j can be seen from this one.
    pub visible: Vec<bool>,
    /// `unobstructed[j]`: an agent can move from this viewpoint to j.
    pub unobstructed: Vec<bool>,
    /// Estimated camera height above the floor.
    #[serde(default)]
    pub height: Option<f64>,
}

/// Index of a viewpoint inside its [`NavGraph`].
pub type Node = u32;

/// The navigable graph of one scan.
///
/// Nodes are the `included` viewpoints in file order. Edge i–j exists when both are included
/// and either lists the other as `unobstructed` (the simulator's graph is undirected); its
/// weight is the Euclidean distance of the positions. Shortest distances and paths from a
/// source are computed the first time that source is asked for (one Dijkstra, cached), so
/// loading a scan stays cheap and a whole evaluation touches only the rows it needs.
#[derive(Debug, Clone)]
pub struct NavGraph {
    scan: String,
    ids: Vec<String>,
    index: HashMap<String, Node>,
    excluded: HashSet<String>,
    positions: Vec<[f64; 3]>,
    heights: Vec<f64>,
    neighbors: Vec<Vec<Node>>,
    weights: Vec<Vec<f64>>,
    visible: Vec<Vec<Node>>,
    rows: Vec<OnceLock<Row>>,
}

/// Shortest distances and predecessors from one source.
#[derive(Debug, Clone)]
struct Row {
    dist: Vec<f64>,
    pred: Vec<Node>,
}

thread_local! {
    /// The queue and its membership flags, reused across searches.
    static SCRATCH: std::cell::RefCell<(Vec<bool>, VecDeque<Node>)> =
        const { std::cell::RefCell::new((Vec::new(), VecDeque::new())) };
}

/// Marks "no predecessor" in the predecessor matrix.
const NO_PRED: Node = Node::MAX;

impl NavGraph {
    /// Builds the graph from the entries of a connectivity file.
    pub fn from_raw(scan: &str, raw: &[RawViewpoint]) -> Result<Self, String> {
        let n_all = raw.len();
        let mut file_to_node = vec![None; n_all];
        let mut ids = Vec::new();
        let mut positions = Vec::new();
        let mut heights = Vec::new();
        let mut excluded = HashSet::default();
        for (i, v) in raw.iter().enumerate() {
            if v.pose.len() != 16 {
                return Err(format!(
                    "viewpoint {} has a pose of {} numbers, expected 16",
                    v.image_id,
                    v.pose.len()
                ));
            }
            if v.visible.len() != n_all || v.unobstructed.len() != n_all {
                return Err(format!(
                    "viewpoint {} has visible/unobstructed lists of length {}/{}, expected {n_all}",
                    v.image_id,
                    v.visible.len(),
                    v.unobstructed.len()
                ));
            }
            if !v.included {
                excluded.insert(v.image_id.clone());
                continue;
            }
            file_to_node[i] = Some(ids.len() as Node);
            ids.push(v.image_id.clone());
            positions.push([v.pose[3], v.pose[7], v.pose[11]]);
            heights.push(v.height.unwrap_or(0.0));
        }
        let n = ids.len();
        let mut index = HashMap::default();
        for (i, id) in ids.iter().enumerate() {
            if index.insert(id.clone(), i as Node).is_some() {
                return Err(format!("viewpoint {id} appears twice"));
            }
        }
        let mut neighbors = vec![Vec::new(); n];
        let mut visible = vec![Vec::new(); n];
        for (i, v) in raw.iter().enumerate() {
            let Some(a) = file_to_node[i] else { continue };
            for (j, b) in file_to_node.iter().enumerate() {
                let Some(b) = *b else { continue };
                if a == b {
                    continue;
                }
                if v.unobstructed[j] {
                    neighbors[a as usize].push(b);
                    neighbors[b as usize].push(a);
                }
                if v.visible[j] {
                    visible[a as usize].push(b);
                }
            }
        }
        for list in neighbors.iter_mut().chain(visible.iter_mut()) {
            list.sort_unstable();
            list.dedup();
        }
        let weights = neighbors
            .iter()
            .enumerate()
            .map(|(a, list)| {
                list.iter()
                    .map(|&b| euclidean(positions[a], positions[b as usize]))
                    .collect()
            })
            .collect();
        Ok(NavGraph {
            scan: scan.to_string(),
            ids,
            index,
            excluded,
            positions,
            heights,
            neighbors,
            weights,
            visible,
            rows: (0..n).map(|_| OnceLock::new()).collect(),
        })
    }

    /// The shortest-path row of `source`, computed on first use.
    fn row(&self, source: Node) -> &Row {
        self.rows[source as usize].get_or_init(|| self.shortest_from(source))
    }

    /// Shortest paths from `source` by label correction (a FIFO Bellman-Ford, "SPFA"). On
    /// these small sparse graphs it is about three times faster than a binary-heap Dijkstra
    /// and reaches the same fixed point: every distance is the smallest sum of edge lengths
    /// along a path from the source.
    fn shortest_from(&self, source: Node) -> Row {
        let n = self.len();
        let mut dist = vec![f64::INFINITY; n];
        let mut pred = vec![NO_PRED; n];
        SCRATCH.with_borrow_mut(|(queued, queue)| {
            queued.clear();
            queued.resize(n, false);
            queue.clear();
            dist[source as usize] = 0.0;
            queue.push_back(source);
            while let Some(u) = queue.pop_front() {
                let u = u as usize;
                queued[u] = false;
                let du = dist[u];
                for (&v, &w) in self.neighbors[u].iter().zip(&self.weights[u]) {
                    let vi = v as usize;
                    let nd = du + w;
                    // Ties keep the earlier predecessor, so paths do not depend on queue order
                    // beyond the fixed visiting order of neighbours.
                    if nd < dist[vi] {
                        dist[vi] = nd;
                        pred[vi] = u as Node;
                        if !queued[vi] {
                            queued[vi] = true;
                            queue.push_back(v);
                        }
                    }
                }
            }
        });
        Row { dist, pred }
    }

    /// The scan id.
    pub fn scan(&self) -> &str {
        &self.scan
    }

    /// Number of included viewpoints.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether the graph has no viewpoints.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// All viewpoint ids, indexed by [`Node`].
    pub fn ids(&self) -> &[String] {
        &self.ids
    }

    /// The id of a node.
    pub fn id(&self, node: Node) -> &str {
        &self.ids[node as usize]
    }

    /// The node of a viewpoint id, if it is an included viewpoint of this scan.
    pub fn node(&self, id: &str) -> Option<Node> {
        self.index.get(id).copied()
    }

    /// Whether `id` is a viewpoint of the scan that the simulator excludes.
    pub fn is_excluded(&self, id: &str) -> bool {
        self.excluded.contains(id)
    }

    /// Position of a node in metres (z up).
    pub fn position(&self, node: Node) -> [f64; 3] {
        self.positions[node as usize]
    }

    /// Estimated camera height above the floor.
    pub fn height(&self, node: Node) -> f64 {
        self.heights[node as usize]
    }

    /// Navigable neighbours, sorted by node index.
    pub fn neighbors(&self, node: Node) -> &[Node] {
        &self.neighbors[node as usize]
    }

    /// Included viewpoints that the connectivity file marks visible from `node`.
    pub fn visible(&self, node: Node) -> &[Node] {
        &self.visible[node as usize]
    }

    /// Whether a single move goes from `a` to `b`.
    pub fn is_adjacent(&self, a: Node, b: Node) -> bool {
        self.neighbors[a as usize].binary_search(&b).is_ok()
    }

    /// Number of undirected navigable edges.
    pub fn num_edges(&self) -> usize {
        self.neighbors.iter().map(Vec::len).sum::<usize>() / 2
    }

    /// Euclidean distance between two viewpoints.
    pub fn edge_length(&self, a: Node, b: Node) -> f64 {
        euclidean(self.position(a), self.position(b))
    }

    /// Shortest-path distance (infinite when unreachable). The graph is undirected, so the
    /// row of `a` serves both orders; pass the node that recurs (e.g. the goal) first.
    pub fn distance(&self, a: Node, b: Node) -> f64 {
        self.row(a).dist[b as usize]
    }

    /// The shortest path from `a` to `b`, both included; empty when unreachable.
    pub fn shortest_path(&self, a: Node, b: Node) -> Vec<Node> {
        let row = self.row(a);
        if !row.dist[b as usize].is_finite() {
            return Vec::new();
        }
        let mut path = vec![b];
        let mut cur = b;
        while cur != a {
            cur = row.pred[cur as usize];
            path.push(cur);
        }
        path.reverse();
        path
    }

    /// The first move of a shortest path from `a` toward `b` (`None` if `a == b` or
    /// unreachable).
    pub fn next_hop(&self, a: Node, b: Node) -> Option<Node> {
        self.shortest_path(a, b).get(1).copied()
    }

    /// Heading from `a` toward `b`: radians clockwise from +y, in [0, 2π).
    pub fn heading(&self, a: Node, b: Node) -> f64 {
        let (p, q) = (self.position(a), self.position(b));
        (q[0] - p[0])
            .atan2(q[1] - p[1])
            .rem_euclid(std::f64::consts::TAU)
    }

    /// Elevation from `a` toward `b`: radians up from the horizon.
    pub fn elevation(&self, a: Node, b: Node) -> f64 {
        let (p, q) = (self.position(a), self.position(b));
        let horiz = (q[0] - p[0]).hypot(q[1] - p[1]);
        (q[2] - p[2]).atan2(horiz)
    }
}

fn euclidean(p: [f64; 3], q: [f64; 3]) -> f64 {
    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
}

/// A walk of `len` viewpoints from `start`, never stepping straight back when another move
/// exists.
pub fn random_walk(g: &NavGraph, start: Node, len: usize, rng: &mut ChaCha8Rng) -> Vec<Node> {
    let mut walk = vec![start];
    while walk.len() < len {
        let here = walk[walk.len() - 1];
        let back = walk.len().checked_sub(2).map(|i| walk[i]);
        let options: Vec<Node> = g
            .neighbors(here)
            .iter()
            .copied()
            .filter(|&n| Some(n) != back)
            .collect();
        let options = if options.is_empty() {
            g.neighbors(here).to_vec()
        } else {
            options
        };
        if options.is_empty() {
            break;
        }
        walk.push(options[rng.random_range(0..options.len())]);
    }
    walk
}

/// The graph of `scan` among `graphs` and `viewpoints` as its nodes (a path of an R2R
/// file); an unknown scan or viewpoint is an error naming it.
pub fn resolve<'g>(
    graphs: &'g std::collections::BTreeMap<String, NavGraph>,
    scan: &str,
    viewpoints: &[String],
) -> Result<(&'g NavGraph, Vec<Node>), Error> {
    let graph = graphs
        .get(scan)
        .ok_or_else(|| Error::UnknownScan(scan.to_string()))?;
    let nodes = viewpoints
        .iter()
        .map(|v| {
            graph.node(v).ok_or_else(|| Error::UnknownViewpoint {
                scan: scan.to_string(),
                viewpoint: v.clone(),
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok((graph, nodes))
}
