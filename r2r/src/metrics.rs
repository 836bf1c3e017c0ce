//! The R2R metrics of one episode and their averages, for trajectories that are node
//! sequences with consecutive repeats already collapsed.
//!
//! Definitions (all distances are shortest-path distances over the [`NavGraph`]):
//! - NE: distance from the final node to the goal; SR: NE < 3 m.
//! - Oracle error: the smallest distance of any trajectory node to the goal; OSR: < 3 m.
//! - TL: the sum of the distances of the moves.
//! - SPL: SR · d(start, goal) / max(TL, d(start, goal)), and SR where the optimal path has
//!   length 0 (`docs/decisions/spl-zero-length-paths.md`).
//! - nDTW: exp(−DTW / (3 · |reference|)), DTW with distances as cost; sDTW: nDTW when
//!   the final node is within 3 m of the goal (inclusive, as in Ilharco et al. 2019).
//! - CLS (Jain et al. 2019): PC · LS, as defined at `cls`.

use serde::{Deserialize, Serialize};

use crate::navgraph::{NavGraph, Node};

/// The R2R success radius in metres.
pub const SUCCESS_RADIUS: f64 = 3.0;

/// The metrics of one episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// Distance of the final node to the goal.
    pub nav_error: f64,
    /// Smallest distance of any visited node to the goal.
    pub oracle_error: f64,
    /// 1 when `nav_error` < 3 m.
    pub success: f64,
    /// 1 when `oracle_error` < 3 m.
    pub oracle_success: f64,
    /// Success weighted by path length.
    pub spl: f64,
    /// Trajectory length in metres.
    pub length: f64,
    /// Normalised dynamic time warping.
    pub ndtw: f64,
    /// Success-weighted nDTW.
    pub sdtw: f64,
    /// Coverage weighted by length score.
    pub cls: f64,
}

/// Scores a trajectory against the reference path. Both must be non-empty node sequences
/// of `graph`; the trajectory's consecutive repeats must be collapsed.
pub fn score(graph: &NavGraph, reference: &[Node], trajectory: &[Node]) -> EpisodeMetrics {
    let (Some(&start), Some(&goal), Some(&last)) =
        (reference.first(), reference.last(), trajectory.last())
    else {
        return EpisodeMetrics::zero();
    };
    let d = |a: Node, b: Node| graph.distance(a, b);
    // The goal and reference nodes come first: their rows are the ones reused.
    let nav_error = d(goal, last);
    let oracle_error = trajectory
        .iter()
        .map(|&n| d(goal, n))
        .fold(f64::INFINITY, f64::min);
    let length = path_length(graph, trajectory);
    let success = indicator(nav_error < SUCCESS_RADIUS);
    let shortest = d(start, goal);
    let spl = if shortest == 0.0 {
        // No optimal path to measure efficiency against (module docs).
        success
    } else if shortest.is_finite() {
        success * shortest / length.max(shortest)
    } else {
        0.0
    };
    let ndtw =
        (-dtw(graph, reference, trajectory) / (SUCCESS_RADIUS * reference.len() as f64)).exp();
    let sdtw = if nav_error <= SUCCESS_RADIUS {
        ndtw
    } else {
        0.0
    };
    EpisodeMetrics {
        nav_error,
        oracle_error,
        success,
        oracle_success: indicator(oracle_error < SUCCESS_RADIUS),
        spl,
        length,
        ndtw,
        sdtw,
        cls: cls(graph, reference, trajectory, length),
    }
}

impl EpisodeMetrics {
    fn zero() -> Self {
        EpisodeMetrics {
            nav_error: f64::INFINITY,
            oracle_error: f64::INFINITY,
            success: 0.0,
            oracle_success: 0.0,
            spl: 0.0,
            length: 0.0,
            ndtw: 0.0,
            sdtw: 0.0,
            cls: 0.0,
        }
    }
}

fn indicator(b: bool) -> f64 {
    if b {
        1.0
    } else {
        0.0
    }
}

/// Sum of the distances between consecutive nodes. A single move's shortest distance is its
/// edge length (weights are Euclidean), which needs no shortest-path search.
pub fn path_length(graph: &NavGraph, nodes: &[Node]) -> f64 {
    nodes
        .windows(2)
        .map(|w| {
            if graph.is_adjacent(w[0], w[1]) {
                graph.edge_length(w[0], w[1])
            } else {
                graph.distance(w[0], w[1])
            }
        })
        .sum()
}

/// Dynamic time warping between reference and trajectory with graph distances as cost.
fn dtw(graph: &NavGraph, reference: &[Node], trajectory: &[Node]) -> f64 {
    let m = trajectory.len();
    // One row of the (|R|+1) x (|P|+1) table at a time.
    let mut prev = vec![f64::INFINITY; m + 1];
    let mut cur = vec![f64::INFINITY; m + 1];
    prev[0] = 0.0;
    for &r in reference {
        cur[0] = f64::INFINITY;
        for (j, &p) in trajectory.iter().enumerate() {
            let best = prev[j].min(prev[j + 1]).min(cur[j]);
            cur[j + 1] = graph.distance(r, p) + best;
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[m]
}

/// CLS (Jain et al. 2019): PC · LS, PC = mean over reference nodes of exp(−d(r, P)/3),
/// LS = EPL / (EPL + |EPL − TL|), EPL = PC · PL, PL the reference length; 0 when EPL and TL
/// are both 0.
fn cls(graph: &NavGraph, reference: &[Node], trajectory: &[Node], length: f64) -> f64 {
    let pc = reference
        .iter()
        .map(|&r| {
            let near = trajectory
                .iter()
                .map(|&p| graph.distance(r, p))
                .fold(f64::INFINITY, f64::min);
            (-near / SUCCESS_RADIUS).exp()
        })
        .sum::<f64>()
        / reference.len() as f64;
    let epl = pc * path_length(graph, reference);
    let denom = epl + (epl - length).abs();
    if denom == 0.0 {
        0.0
    } else {
        pc * epl / denom
    }
}

/// Drops consecutive repeats (turning in place does not move the agent).
pub fn collapse(nodes: impl IntoIterator<Item = Node>) -> Vec<Node> {
    let mut out: Vec<Node> = Vec::new();
    for n in nodes {
        if out.last() != Some(&n) {
            out.push(n);
        }
    }
    out
}

/// Averages over episodes, with the key names of the official evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Number of episodes averaged.
    pub episodes: usize,
    /// Mean NE (m).
    pub nav_error: f64,
    /// Mean oracle error (m).
    pub oracle_error: f64,
    /// SR as a fraction.
    pub success_rate: f64,
    /// OSR as a fraction.
    pub oracle_success_rate: f64,
    /// Mean SPL.
    pub spl: f64,
    /// Mean TL (m).
    pub length: f64,
    /// Mean nDTW.
    pub ndtw: f64,
    /// Mean sDTW.
    pub sdtw: f64,
    /// Mean CLS.
    pub cls: f64,
}

impl Summary {
    /// The mean of each metric over `episodes` (zeros for none).
    pub fn of<'a>(episodes: impl IntoIterator<Item = &'a EpisodeMetrics>) -> Summary {
        let mut n = 0usize;
        let mut s = [0.0f64; 9];
        for m in episodes {
            n += 1;
            for (acc, v) in s.iter_mut().zip(m.values()) {
                *acc += v;
            }
        }
        let mean = |v: f64| if n == 0 { 0.0 } else { v / n as f64 };
        Summary {
            episodes: n,
            nav_error: mean(s[0]),
            oracle_error: mean(s[1]),
            success_rate: mean(s[2]),
            oracle_success_rate: mean(s[3]),
            spl: mean(s[4]),
            length: mean(s[5]),
            ndtw: mean(s[6]),
            sdtw: mean(s[7]),
            cls: mean(s[8]),
        }
    }

    /// The names of [`Summary::values`], as the summary's JSON keys.
    pub const NAMES: [&'static str; 9] = [
        "nav_error",
        "oracle_error",
        "success_rate",
        "oracle_success_rate",
        "spl",
        "length",
        "ndtw",
        "sdtw",
        "cls",
    ];

    /// The means in the order of [`EpisodeMetrics::values`].
    pub fn values(&self) -> [f64; 9] {
        [
            self.nav_error,
            self.oracle_error,
            self.success_rate,
            self.oracle_success_rate,
            self.spl,
            self.length,
            self.ndtw,
            self.sdtw,
            self.cls,
        ]
    }
}

impl EpisodeMetrics {
    /// The values in the order of [`EpisodeMetrics::NAMES`].
    pub fn values(&self) -> [f64; 9] {
        [
            self.nav_error,
            self.oracle_error,
            self.success,
            self.oracle_success,
            self.spl,
            self.length,
            self.ndtw,
            self.sdtw,
            self.cls,
        ]
    }

    /// Column names of the per-episode CSV (after `instr_id`).
    pub const NAMES: [&'static str; 9] = [
        "nav_error",
        "oracle_error",
        "success",
        "oracle_success",
        "spl",
        "length",
        "ndtw",
        "sdtw",
        "cls",
    ];
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::connectivity::RawViewpoint;

    /// Five viewpoints on a line, 1 m apart, each connected to the next.
    fn line() -> NavGraph {
        let n = 5;
        let raw: Vec<RawViewpoint> = (0..n)
            .map(|i| RawViewpoint {
                image_id: format!("v{i}"),
                pose: vec![
                    1.0, 0.0, 0.0, i as f64, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.5, 0.0, 0.0, 0.0,
                    1.0,
                ],
                included: true,
                visible: vec![false; n],
                // Only the forward direction is listed: the graph is still undirected.
                unobstructed: (0..n).map(|j| j == i + 1).collect(),
                height: None,
            })
            .collect();
        NavGraph::from_raw("line", &raw).unwrap()
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn summary_names_are_its_json_keys_in_the_order_of_its_values() {
        let s = Summary {
            episodes: 3,
            nav_error: 1.0,
            oracle_error: 2.0,
            success_rate: 3.0,
            oracle_success_rate: 4.0,
            spl: 5.0,
            length: 6.0,
            ndtw: 7.0,
            sdtw: 8.0,
            cls: 9.0,
        };
        let json = serde_json::to_value(s).unwrap();
        let object = json.as_object().unwrap();
        // Every key but the episode count is a metric, named once.
        assert_eq!(object.len(), Summary::NAMES.len() + 1);
        for (name, value) in Summary::NAMES.iter().zip(s.values()) {
            assert_eq!(object[*name].as_f64(), Some(value), "{name}");
        }
    }

    #[test]
    fn following_the_reference_is_perfect() {
        let g = line();
        let m = score(&g, &[0, 1, 2], &[0, 1, 2]);
        assert_eq!(m.nav_error, 0.0);
        assert_eq!(
            (m.success, m.spl, m.ndtw, m.sdtw, m.cls),
            (1.0, 1.0, 1.0, 1.0, 1.0)
        );
        assert!(close(m.length, 2.0));
    }

    #[test]
    fn stopping_at_the_start_within_three_metres_succeeds() {
        let g = line();
        let m = score(&g, &[0, 1, 2], &[0]);
        assert!(close(m.nav_error, 2.0) && close(m.oracle_error, 2.0));
        assert_eq!((m.success, m.length), (1.0, 0.0));
        assert!(close(m.spl, 1.0));
        // DTW aligns all three reference nodes with the start: 0 + 1 + 2.
        assert!(close(m.ndtw, (-3.0f64 / 9.0).exp()));
        let pc = (1.0 + (-1.0f64 / 3.0).exp() + (-2.0f64 / 3.0).exp()) / 3.0;
        // EPL = 2 PC, TL = 0, so LS = 1/2.
        assert!(close(m.cls, pc * 0.5));
    }

    #[test]
    fn overshooting_costs_spl_and_dtw() {
        let g = line();
        let m = score(&g, &[0, 1, 2], &[0, 1, 2, 3, 4]);
        assert!(close(m.nav_error, 2.0) && close(m.oracle_error, 0.0));
        assert!(close(m.length, 4.0) && close(m.spl, 0.5));
        assert!(close(m.ndtw, (-3.0f64 / 9.0).exp()) && close(m.sdtw, m.ndtw));
        // Ending exactly 3 m from the goal: SR is strict, sDTW's threshold inclusive.
        let edge = score(&g, &[0, 1], &[0, 1, 2, 3, 4]);
        assert!(close(edge.nav_error, 3.0));
        assert_eq!(
            (edge.success, edge.spl, edge.oracle_success),
            (0.0, 0.0, 1.0)
        );
        assert!(edge.sdtw > 0.0 && close(edge.sdtw, edge.ndtw));
        let far = score(&g, &[0], &[0, 1, 2, 3, 4]);
        assert_eq!((far.success, far.sdtw), (0.0, 0.0));
    }

    #[test]
    fn spl_is_sr_where_the_goal_is_the_start() {
        let g = line();
        // An R4R-style loop: out to node 2 and back.
        let reference = [0, 1, 2, 1, 0];
        let stay = score(&g, &reference, &[0]);
        let follow = score(&g, &reference, &reference);
        let wander = score(&g, &reference, &[0, 1, 2, 3, 4]);
        assert_eq!((stay.success, stay.spl), (1.0, 1.0));
        assert_eq!((follow.success, follow.spl, follow.ndtw), (1.0, 1.0, 1.0));
        assert!(close(follow.length, 4.0) && close(follow.cls, 1.0));
        assert_eq!((wander.success, wander.spl), (0.0, 0.0));
        // Staying put scores worse on the path-fidelity metrics, as it should.
        assert!(stay.ndtw < 1.0 && stay.cls < 1.0);
        for m in [stay, follow, wander] {
            assert!(m.values().iter().all(|v| v.is_finite()), "{m:?}");
        }
    }

    #[test]
    fn repeats_collapse_and_paths_are_shortest() {
        assert_eq!(collapse([1, 1, 2, 2, 2, 1, 3]), vec![1, 2, 1, 3]);
        let g = line();
        assert_eq!(g.shortest_path(4, 1), vec![4, 3, 2, 1]);
        assert!(g.is_adjacent(1, 0) && !g.is_adjacent(0, 2));
        assert!(close(g.distance(0, 4), 4.0));
        assert_eq!(g.num_edges(), 4);
    }

    #[test]
    fn summary_averages_in_order() {
        let g = line();
        let a = score(&g, &[0, 1, 2], &[0, 1, 2]);
        let b = score(&g, &[0, 1], &[0, 1, 2, 3, 4]);
        let s = Summary::of([&a, &b]);
        assert_eq!(s.episodes, 2);
        assert!(close(s.success_rate, 0.5) && close(s.length, 3.0));
        assert_eq!(Summary::of([]).episodes, 0);
    }
}
