//! The R2R metrics of one episode and their means, for trajectories that are node sequences
//! with consecutive repeats already collapsed. Every distance is a shortest-path distance
//! over the [`NavGraph`].
//!
//! The metrics are a registry ([`METRICS`]): each is one file holding a [`Metric`] — its JSON
//! keys, its name in tables, its unit and how it is computed from an episode ([`Scoring`],
//! where it may read the metrics it builds on). A new metric is a new file and one line in
//! [`METRICS`]; the JSON of an episode and of a summary, the per-episode CSV, the summary
//! table and the paired comparison follow it.

pub mod cls;
pub mod length;
pub mod nav_error;
pub mod ndtw;
pub mod oracle_error;
pub mod oracle_success;
pub mod sdtw;
pub mod spl;
pub mod success;

use std::cell::OnceCell;
use std::fmt;
use std::ops::Index;

use serde::de::{self, MapAccess, Visitor};
use serde::ser::SerializeMap;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::navgraph::{NavGraph, Node};

/// Every metric, in the order of the JSON keys and the per-episode CSV's columns.
pub const METRICS: &[&Metric] = &[
    &nav_error::NE,
    &oracle_error::OE,
    &success::SR,
    &oracle_success::OSR,
    &spl::SPL,
    &length::TL,
    &ndtw::NDTW,
    &sdtw::SDTW,
    &cls::CLS,
];

/// How many metrics there are.
pub const COUNT: usize = METRICS.len();

/// The R2R success radius in metres.
pub const SUCCESS_RADIUS: f64 = 3.0;

/// What a metric's numbers are, for tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    /// A distance in metres (two decimals).
    Metres,
    /// A rate in 0..1 (shown in percent).
    Fraction,
}

/// One metric: its names and how it is computed.
#[derive(Debug)]
pub struct Metric {
    /// Its key in an episode's JSON and its column in the per-episode CSV.
    pub key: &'static str,
    /// The key of its mean in a summary's JSON (`vln-bench eval`).
    pub mean_key: &'static str,
    /// Its name in tables (the paper's abbreviation).
    pub name: &'static str,
    /// Metres or a fraction.
    pub unit: Unit,
    /// Its place among the columns of the summary table ([`summary_columns`]), if it has one.
    pub summary_column: Option<u8>,
    /// Its value for an episode with nothing to score (an empty reference or trajectory).
    pub unscored: f64,
    /// Its value for one episode.
    pub compute: fn(&Scoring<'_>) -> f64,
}

impl Metric {
    /// Its column header in the summary table: the name, with the unit for distances.
    pub fn header(&self) -> String {
        match self.unit {
            Unit::Metres => format!("{} (m)", self.name),
            Unit::Fraction => self.name.to_string(),
        }
    }
}

/// The metrics of the summary table, in its order (the leaderboard's).
pub fn summary_columns() -> Vec<&'static Metric> {
    let mut columns: Vec<(u8, &'static Metric)> = METRICS
        .iter()
        .filter_map(|&m| m.summary_column.map(|c| (c, m)))
        .collect();
    columns.sort_by_key(|&(c, _)| c);
    columns.into_iter().map(|(_, m)| m).collect()
}

/// The position of `metric` in [`METRICS`].
fn position(metric: &Metric) -> usize {
    METRICS
        .iter()
        .position(|&m| std::ptr::eq(m, metric) || m.key == metric.key)
        .unwrap_or_else(|| panic!("metric {} is not in METRICS", metric.key))
}

/// One episode being scored: what every metric reads, and the metrics computed so far.
pub struct Scoring<'a> {
    /// The scan's graph.
    pub graph: &'a NavGraph,
    /// The reference path.
    pub reference: &'a [Node],
    /// The trajectory.
    pub trajectory: &'a [Node],
    /// The reference's first viewpoint.
    pub start: Node,
    /// The reference's last viewpoint.
    pub goal: Node,
    /// The trajectory's last viewpoint.
    pub last: Node,
    values: [OnceCell<f64>; COUNT],
}

impl Scoring<'_> {
    /// The value of `metric` for this episode, computed once.
    pub fn value(&self, metric: &Metric) -> f64 {
        let i = position(metric);
        *self.values[i].get_or_init(|| (METRICS[i].compute)(self))
    }
}

/// The metrics of one episode, in the order of [`METRICS`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeMetrics {
    values: [f64; COUNT],
}

/// Scores a trajectory against the reference path. Both must be non-empty node sequences
/// of `graph`; the trajectory's consecutive repeats must be collapsed.
pub fn score(graph: &NavGraph, reference: &[Node], trajectory: &[Node]) -> EpisodeMetrics {
    let (Some(&start), Some(&goal), Some(&last)) =
        (reference.first(), reference.last(), trajectory.last())
    else {
        return EpisodeMetrics {
            values: std::array::from_fn(|i| METRICS[i].unscored),
        };
    };
    let scoring = Scoring {
        graph,
        reference,
        trajectory,
        start,
        goal,
        last,
        values: [const { OnceCell::new() }; COUNT],
    };
    EpisodeMetrics {
        values: std::array::from_fn(|i| scoring.value(METRICS[i])),
    }
}

impl EpisodeMetrics {
    /// The metrics in the order of [`METRICS`].
    pub fn values(&self) -> [f64; COUNT] {
        self.values
    }

    /// Metrics from their values in the order of [`METRICS`].
    pub fn from_values(values: [f64; COUNT]) -> Self {
        EpisodeMetrics { values }
    }
}

impl Index<&Metric> for EpisodeMetrics {
    type Output = f64;

    /// The episode's value of `metric`.
    fn index(&self, metric: &Metric) -> &f64 {
        &self.values[position(metric)]
    }
}

pub(crate) fn indicator(b: bool) -> f64 {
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

/// The means over episodes, with the key names of the official evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// Number of episodes averaged.
    pub episodes: usize,
    means: [f64; COUNT],
}

impl Summary {
    /// The mean of each metric over `episodes` (zeros for none).
    pub fn of<'a>(episodes: impl IntoIterator<Item = &'a EpisodeMetrics>) -> Summary {
        let mut n = 0usize;
        let mut s = [0.0f64; COUNT];
        for m in episodes {
            n += 1;
            for (acc, v) in s.iter_mut().zip(m.values) {
                *acc += v;
            }
        }
        let mean = |v: f64| if n == 0 { 0.0 } else { v / n as f64 };
        Summary {
            episodes: n,
            means: s.map(mean),
        }
    }

    /// The means in the order of [`METRICS`].
    pub fn values(&self) -> [f64; COUNT] {
        self.means
    }
}

impl Index<&Metric> for Summary {
    type Output = f64;

    /// The mean of `metric`.
    fn index(&self, metric: &Metric) -> &f64 {
        &self.means[position(metric)]
    }
}

impl Serialize for EpisodeMetrics {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(COUNT))?;
        for (m, v) in METRICS.iter().zip(&self.values) {
            map.serialize_entry(m.key, v)?;
        }
        map.end()
    }
}

impl Serialize for Summary {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(COUNT + 1))?;
        map.serialize_entry("episodes", &self.episodes)?;
        for (m, v) in METRICS.iter().zip(&self.means) {
            map.serialize_entry(m.mean_key, v)?;
        }
        map.end()
    }
}

/// Reads a map of the metrics under `key` (and, for a summary, `episodes`), as serde's
/// derived structs do: every metric required, each once, other keys ignored.
struct MetricsVisitor {
    what: &'static str,
    key: fn(&Metric) -> &'static str,
    episodes: bool,
}

impl<'de> Visitor<'de> for MetricsVisitor {
    type Value = (Option<usize>, [f64; COUNT]);

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "struct {}", self.what)
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
        let mut values: [Option<f64>; COUNT] = [None; COUNT];
        let mut episodes = None;
        while let Some(k) = map.next_key::<String>()? {
            if self.episodes && k == "episodes" {
                if episodes.is_some() {
                    return Err(de::Error::duplicate_field("episodes"));
                }
                episodes = Some(map.next_value()?);
                continue;
            }
            match METRICS.iter().position(|m| (self.key)(m) == k) {
                Some(i) => {
                    if values[i].is_some() {
                        return Err(de::Error::duplicate_field((self.key)(METRICS[i])));
                    }
                    values[i] = Some(map.next_value()?);
                }
                None => {
                    map.next_value::<de::IgnoredAny>()?;
                }
            }
        }
        if self.episodes && episodes.is_none() {
            return Err(de::Error::missing_field("episodes"));
        }
        let mut out = [0.0; COUNT];
        for (i, v) in values.into_iter().enumerate() {
            out[i] = v.ok_or_else(|| de::Error::missing_field((self.key)(METRICS[i])))?;
        }
        Ok((episodes, out))
    }
}

impl<'de> Deserialize<'de> for EpisodeMetrics {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let visitor = MetricsVisitor {
            what: "EpisodeMetrics",
            key: |m| m.key,
            episodes: false,
        };
        let (_, values) = deserializer.deserialize_map(visitor)?;
        Ok(EpisodeMetrics { values })
    }
}

impl<'de> Deserialize<'de> for Summary {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let visitor = MetricsVisitor {
            what: "Summary",
            key: |m| m.mean_key,
            episodes: true,
        };
        let (episodes, means) = deserializer.deserialize_map(visitor)?;
        Ok(Summary {
            episodes: episodes.unwrap_or(0),
            means,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::cls::CLS;
    use super::length::TL;
    use super::nav_error::NE;
    use super::ndtw::NDTW;
    use super::oracle_error::OE;
    use super::oracle_success::OSR;
    use super::sdtw::SDTW;
    use super::spl::SPL;
    use super::success::SR;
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
    fn keys_are_the_json_keys_in_registry_order_and_round_trip() {
        let s = Summary {
            episodes: 3,
            means: std::array::from_fn(|i| 1.0 + i as f64),
        };
        let text = serde_json::to_string(&s).unwrap();
        let keys: Vec<&str> = METRICS.iter().map(|m| m.mean_key).collect();
        assert_eq!(
            text,
            format!(
                "{{\"episodes\":3,{}}}",
                keys.iter()
                    .enumerate()
                    .map(|(i, k)| format!("\"{k}\":{}.0", i + 1))
                    .collect::<Vec<_>>()
                    .join(",")
            )
        );
        assert_eq!(serde_json::from_str::<Summary>(&text).unwrap(), s);
        let m = score(&line(), &[0, 1, 2], &[0, 1]);
        let json = serde_json::to_value(m).unwrap();
        let object = json.as_object().unwrap();
        assert_eq!(object.len(), COUNT);
        for metric in METRICS {
            assert_eq!(
                object[metric.key].as_f64(),
                Some(m[metric]),
                "{}",
                metric.key
            );
        }
        assert_eq!(serde_json::from_value::<EpisodeMetrics>(json).unwrap(), m);
        let missing = serde_json::from_str::<EpisodeMetrics>(r#"{"nav_error": 1.0}"#);
        assert!(missing
            .unwrap_err()
            .to_string()
            .contains("missing field `oracle_error`"));
        let columns: Vec<String> = summary_columns().iter().map(|m| m.header()).collect();
        assert_eq!(
            columns,
            ["TL (m)", "NE (m)", "OSR", "SR", "SPL", "nDTW", "sDTW", "CLS"]
        );
    }

    #[test]
    fn following_the_reference_is_perfect() {
        let g = line();
        let m = score(&g, &[0, 1, 2], &[0, 1, 2]);
        assert_eq!(m[&NE], 0.0);
        assert_eq!(
            (m[&SR], m[&SPL], m[&NDTW], m[&SDTW], m[&CLS]),
            (1.0, 1.0, 1.0, 1.0, 1.0)
        );
        assert!(close(m[&TL], 2.0));
    }

    #[test]
    fn stopping_at_the_start_within_three_metres_succeeds() {
        let g = line();
        let m = score(&g, &[0, 1, 2], &[0]);
        assert!(close(m[&NE], 2.0) && close(m[&OE], 2.0));
        assert_eq!((m[&SR], m[&TL]), (1.0, 0.0));
        assert!(close(m[&SPL], 1.0));
        // DTW aligns all three reference nodes with the start: 0 + 1 + 2.
        assert!(close(m[&NDTW], (-3.0f64 / 9.0).exp()));
        let pc = (1.0 + (-1.0f64 / 3.0).exp() + (-2.0f64 / 3.0).exp()) / 3.0;
        // EPL = 2 PC, TL = 0, so LS = 1/2.
        assert!(close(m[&CLS], pc * 0.5));
    }

    #[test]
    fn overshooting_costs_spl_and_dtw() {
        let g = line();
        let m = score(&g, &[0, 1, 2], &[0, 1, 2, 3, 4]);
        assert!(close(m[&NE], 2.0) && close(m[&OE], 0.0));
        assert!(close(m[&TL], 4.0) && close(m[&SPL], 0.5));
        assert!(close(m[&NDTW], (-3.0f64 / 9.0).exp()) && close(m[&SDTW], m[&NDTW]));
        // Ending exactly 3 m from the goal: SR is strict, sDTW's threshold inclusive.
        let edge = score(&g, &[0, 1], &[0, 1, 2, 3, 4]);
        assert!(close(edge[&NE], 3.0));
        assert_eq!((edge[&SR], edge[&SPL], edge[&OSR]), (0.0, 0.0, 1.0));
        assert!(edge[&SDTW] > 0.0 && close(edge[&SDTW], edge[&NDTW]));
        let far = score(&g, &[0], &[0, 1, 2, 3, 4]);
        assert_eq!((far[&SR], far[&SDTW]), (0.0, 0.0));
    }

    #[test]
    fn spl_is_sr_where_the_goal_is_the_start() {
        let g = line();
        // An R4R-style loop: out to node 2 and back.
        let reference = [0, 1, 2, 1, 0];
        let stay = score(&g, &reference, &[0]);
        let follow = score(&g, &reference, &reference);
        let wander = score(&g, &reference, &[0, 1, 2, 3, 4]);
        assert_eq!((stay[&SR], stay[&SPL]), (1.0, 1.0));
        assert_eq!((follow[&SR], follow[&SPL], follow[&NDTW]), (1.0, 1.0, 1.0));
        assert!(close(follow[&TL], 4.0) && close(follow[&CLS], 1.0));
        assert_eq!((wander[&SR], wander[&SPL]), (0.0, 0.0));
        // Staying put scores worse on the path-fidelity metrics, as it should.
        assert!(stay[&NDTW] < 1.0 && stay[&CLS] < 1.0);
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
        assert!(close(s[&SR], 0.5) && close(s[&TL], 3.0));
        assert_eq!(Summary::of([]).episodes, 0);
    }
}
