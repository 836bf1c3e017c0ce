//! The fixed-seed distractor sets of `vln-bench compat eval`.
//!
//! For each gold path of a split (its three instructions share them): the other gold paths
//! of the split that start at the same viewpoint of the same scan, then random walks from
//! the start with as many viewpoints as the gold path (never equal to it, distinct while a
//! few tries find a new one), to `count` distractors in all; and one overshoot step beyond
//! the goal. Path `i` draws from a generator seeded with `seed + i`, so a set depends only
//! on the seed and the data.
//!
//! The file is JSON lines: a header object, then one object per path with node indices of
//! the scan's [`NavGraph`] (viewpoint ids would make it ten times larger). Reading checks
//! every path against the data: its gold path, node ranges and that every move is an edge.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use r2r::{Dataset, NavGraph, Node, Split};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::negatives::overshoot_step;
use crate::CompatError;
use r2r::navgraph::random_walk;

/// The header's format tag.
pub const FORMAT: &str = "vln-bench compat distractors v1";
/// The default seed of the evaluation.
pub const DEFAULT_SEED: u64 = 2021;
/// Distractors per gold path.
pub const DEFAULT_COUNT: usize = 99;

/// The header line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Header {
    format: String,
    split: Split,
    seed: u64,
    count: usize,
    /// Viewpoints of each scan used, so that a file made on other graphs is refused.
    scans: BTreeMap<String, usize>,
    paths: usize,
}

/// The distractors of one gold path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PathDistractors {
    /// The R2R path id.
    pub path_id: u64,
    /// The scan.
    pub scan: String,
    /// The gold path's nodes.
    pub gold: Vec<Node>,
    /// The overshoot step beyond the goal.
    pub overshoot: Node,
    /// How many of the distractors (the first ones) are other gold paths from this start.
    pub other_gold: usize,
    /// The distractor trajectories, start first.
    pub distractors: Vec<Vec<Node>>,
}

/// The distractors of every gold path of a split.
#[derive(Debug, Clone, PartialEq)]
pub struct DistractorSet {
    /// The split.
    pub split: Split,
    /// The seed they were drawn with.
    pub seed: u64,
    /// Distractors asked for per path.
    pub count: usize,
    /// One entry per gold path, in the split's file order.
    pub paths: Vec<PathDistractors>,
    scans: BTreeMap<String, usize>,
}

fn gold_nodes(g: &NavGraph, p: &r2r::R2rPath) -> Result<Vec<Node>, CompatError> {
    p.path
        .iter()
        .map(|v| {
            g.node(v).ok_or_else(|| {
                CompatError::Input(format!(
                    "path {}: viewpoint {v} is not in the graph of {}",
                    p.path_id, p.scan
                ))
            })
        })
        .collect()
}

fn graph_of<'g>(
    graphs: &'g BTreeMap<String, NavGraph>,
    scan: &str,
) -> Result<&'g NavGraph, CompatError> {
    graphs
        .get(scan)
        .ok_or_else(|| CompatError::Input(format!("no navigation graph for scan {scan}")))
}

impl DistractorSet {
    /// Draws the distractors of every gold path of `dataset`.
    pub fn generate(
        dataset: &Dataset,
        graphs: &BTreeMap<String, NavGraph>,
        seed: u64,
        count: usize,
    ) -> Result<Self, CompatError> {
        if !dataset.split.has_gold() {
            return Err(CompatError::Input(format!(
                "the {} split has no gold paths",
                dataset.split
            )));
        }
        let golds: Vec<Vec<Node>> = dataset
            .paths
            .iter()
            .map(|p| gold_nodes(graph_of(graphs, &p.scan)?, p))
            .collect::<Result<_, _>>()?;
        let mut by_start: HashMap<(&str, Node), Vec<usize>> = HashMap::new();
        for (i, (p, g)) in dataset.paths.iter().zip(&golds).enumerate() {
            if let Some(&s) = g.first() {
                by_start.entry((p.scan.as_str(), s)).or_default().push(i);
            }
        }
        let paths = dataset
            .paths
            .par_iter()
            .zip(&golds)
            .enumerate()
            .map(|(i, (p, gold))| {
                let g = graph_of(graphs, &p.scan)?;
                let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_add(i as u64));
                let overshoot = overshoot_step(g, gold, &mut rng).ok_or_else(|| {
                    CompatError::Input(format!(
                        "path {}: the goal has no neighbour to overshoot to",
                        p.path_id
                    ))
                })?;
                let mut distractors: Vec<Vec<Node>> = Vec::new();
                for &j in by_start
                    .get(&(p.scan.as_str(), gold[0]))
                    .into_iter()
                    .flatten()
                {
                    let other = &golds[j];
                    if j != i && other != gold && !distractors.contains(other) {
                        distractors.push(other.clone());
                    }
                }
                distractors.truncate(count);
                let other_gold = distractors.len();
                'fill: while distractors.len() < count {
                    // A new walk if a few tries find one, else any walk unlike gold.
                    let mut fallback = None;
                    for _ in 0..50 {
                        let w = random_walk(g, gold[0], gold.len(), &mut rng);
                        if w == *gold {
                            continue;
                        }
                        if !distractors.contains(&w) {
                            distractors.push(w);
                            continue 'fill;
                        }
                        fallback.get_or_insert(w);
                    }
                    match fallback {
                        Some(w) => distractors.push(w),
                        None => break,
                    }
                }
                Ok(PathDistractors {
                    path_id: p.path_id,
                    scan: p.scan.clone(),
                    gold: gold.clone(),
                    overshoot,
                    other_gold,
                    distractors,
                })
            })
            .collect::<Result<Vec<_>, CompatError>>()?;
        let scans = dataset
            .scans()
            .into_iter()
            .map(|s| Ok((s.clone(), graph_of(graphs, &s)?.len())))
            .collect::<Result<_, CompatError>>()?;
        Ok(DistractorSet {
            split: dataset.split,
            seed,
            count,
            paths,
            scans,
        })
    }

    /// Every `step`-th path of the set and of `dataset` (the split it was drawn for), for a
    /// quicker evaluation.
    pub fn every_nth(
        &self,
        dataset: &Dataset,
        step: usize,
    ) -> Result<(Self, Dataset), CompatError> {
        let step = step.max(1);
        let paths: Vec<PathDistractors> = (0..self.paths.len())
            .step_by(step)
            .map(|i| self.paths[i].clone())
            .collect();
        let ds_paths = (0..dataset.paths.len())
            .step_by(step)
            .map(|i| dataset.paths[i].clone())
            .collect();
        let ds = Dataset::from_paths(dataset.split, ds_paths).map_err(CompatError::Input)?;
        Ok((
            DistractorSet {
                paths,
                ..self.clone()
            },
            ds,
        ))
    }

    /// Writes the set as JSON lines.
    pub fn write(&self, file: &Path) -> Result<(), CompatError> {
        let header = Header {
            format: FORMAT.to_string(),
            split: self.split,
            seed: self.seed,
            count: self.count,
            scans: self.scans.clone(),
            paths: self.paths.len(),
        };
        let io = |e: &dyn std::fmt::Display| CompatError::io(file, e);
        let mut out = Vec::new();
        let mut line = |v: &dyn erased::Json| -> Result<(), CompatError> {
            out.extend(v.to_json().map_err(|e| io(&e))?.into_bytes());
            out.push(b'\n');
            Ok(())
        };
        line(&header)?;
        for p in &self.paths {
            line(p)?;
        }
        if let Some(dir) = file.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| CompatError::io(dir, e))?;
        }
        r2r::fs::write_atomic(file, &out).map_err(|e| io(&e))
    }

    /// Reads a set written by [`DistractorSet::write`] and checks it against the split and
    /// its graphs.
    pub fn read(
        file: &Path,
        dataset: &Dataset,
        graphs: &BTreeMap<String, NavGraph>,
    ) -> Result<Self, CompatError> {
        let bad = |msg: String| CompatError::Distractors {
            path: file.display().to_string(),
            msg,
        };
        let text = std::fs::read_to_string(file).map_err(|e| bad(e.to_string()))?;
        let mut lines = text.lines().enumerate();
        let (_, first) = lines
            .next()
            .ok_or_else(|| bad("the file is empty".into()))?;
        let header: Header =
            serde_json::from_str(first).map_err(|e| bad(format!("line 1: not a header: {e}")))?;
        if header.format != FORMAT {
            return Err(bad(format!(
                "format {:?}, expected {FORMAT:?}",
                header.format
            )));
        }
        if header.count == 0 {
            // Ranking gold against nothing puts it first every time: AUC and R@1 of 1.
            return Err(bad(
                "made with --count 0: there are no distractors to rank".into()
            ));
        }
        if header.split != dataset.split {
            return Err(bad(format!(
                "made for the {} split, not {}",
                header.split, dataset.split
            )));
        }
        for (scan, &n) in &header.scans {
            let have = graphs.get(scan).map(NavGraph::len);
            if have != Some(n) {
                return Err(bad(format!(
                    "made on a graph of scan {scan} with {n} viewpoints, this data has {}",
                    have.map_or("none".to_string(), |h| h.to_string())
                )));
            }
        }
        let mut paths = Vec::new();
        for (ix, line) in lines {
            if line.trim().is_empty() {
                continue;
            }
            let p: PathDistractors =
                serde_json::from_str(line).map_err(|e| bad(format!("line {}: {e}", ix + 1)))?;
            paths.push(p);
        }
        if paths.len() != header.paths || paths.len() != dataset.paths.len() {
            return Err(bad(format!(
                "{} paths (header says {}), the {} split has {}; the file may be truncated",
                paths.len(),
                header.paths,
                dataset.split,
                dataset.paths.len()
            )));
        }
        for (p, d) in dataset.paths.iter().zip(&paths) {
            let at = |msg: String| bad(format!("path {}: {msg}", d.path_id));
            if p.path_id != d.path_id || p.scan != d.scan {
                return Err(at(format!(
                    "expected path {} of scan {} in this place",
                    p.path_id, p.scan
                )));
            }
            let g = graph_of(graphs, &p.scan).map_err(|e| at(e.to_string()))?;
            if gold_nodes(g, p).map_err(|e| at(e.to_string()))? != d.gold {
                return Err(at("its gold path differs from the split's".into()));
            }
            let walk_ok = |w: &[Node]| {
                !w.is_empty()
                    && w.iter().all(|&n| (n as usize) < g.len())
                    && w.windows(2).all(|e| g.is_adjacent(e[0], e[1]))
            };
            let goal = d.gold.last().copied().unwrap_or(0);
            if !walk_ok(&[goal, d.overshoot]) {
                return Err(at("the overshoot is not a neighbour of the goal".into()));
            }
            if d.other_gold > d.distractors.len() {
                return Err(at("counts more other gold paths than distractors".into()));
            }
            if let Some(w) = d
                .distractors
                .iter()
                .find(|w| !walk_ok(w) || w.first() != d.gold.first())
            {
                return Err(at(format!("distractor {w:?} is not a walk from the start")));
            }
        }
        Ok(DistractorSet {
            split: header.split,
            seed: header.seed,
            count: header.count,
            paths,
            scans: header.scans,
        })
    }
}

/// JSON of either line type behind one object-safe trait.
mod erased {
    pub trait Json {
        fn to_json(&self) -> serde_json::Result<String>;
    }
    impl<T: serde::Serialize> Json for T {
        fn to_json(&self) -> serde_json::Result<String> {
            serde_json::to_string(self)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distractors_are_deterministic_and_read_back_identically() {
        let dir = tempfile::tempdir().unwrap();
        r2r::synthetic::write(dir.path(), 4).unwrap();
        let data = r2r::DataDir::open(dir.path()).unwrap();
        let ds = Dataset::load(&data, Split::ValSeen).unwrap();
        let graphs = r2r::connectivity::load_graphs(&data, &ds.scans()).unwrap();
        let a = DistractorSet::generate(&ds, &graphs, 11, 20).unwrap();
        let b = DistractorSet::generate(&ds, &graphs, 11, 20).unwrap();
        assert_eq!(a, b);
        let c = DistractorSet::generate(&ds, &graphs, 12, 20).unwrap();
        assert_ne!(a, c, "another seed draws other walks");
        for p in &a.paths {
            assert_eq!(p.distractors.len(), 20);
            for w in &p.distractors[p.other_gold..] {
                assert_eq!(w.len(), p.gold.len());
                assert_eq!(w[0], p.gold[0]);
                assert_ne!(*w, p.gold);
            }
        }
        let f1 = dir.path().join("d1.jsonl");
        let f2 = dir.path().join("d2.jsonl");
        a.write(&f1).unwrap();
        b.write(&f2).unwrap();
        assert_eq!(std::fs::read(&f1).unwrap(), std::fs::read(&f2).unwrap());
        let back = DistractorSet::read(&f1, &ds, &graphs).unwrap();
        assert_eq!(back, a);
        // Another split, or a cut file: refused with the file named.
        let other = Dataset::load(&data, Split::Train).unwrap();
        let e = DistractorSet::read(&f1, &other, &graphs)
            .unwrap_err()
            .to_string();
        assert!(e.contains("d1.jsonl") && e.contains("split"), "{e}");
        let text = std::fs::read_to_string(&f1).unwrap();
        let cut: Vec<&str> = text.lines().take(2).collect();
        std::fs::write(&f1, cut.join("\n")).unwrap();
        let e = DistractorSet::read(&f1, &ds, &graphs)
            .unwrap_err()
            .to_string();
        assert!(e.contains("truncated"), "{e}");
    }
}
