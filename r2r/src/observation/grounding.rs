//! The grounding-signal measurement that chooses the panorama layers: how many of the
//! object classes an instruction mentions appear along its gold path, against along a random
//! walk of the same length from the same start.
//!
//! A layer setting whose panoramas show what instructions talk about makes the gold fraction
//! high; one that shows everything everywhere raises the random fraction too. The setting
//! with the larger gap carries more signal for an agent.

use std::collections::BTreeMap;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::lexicon::{ClassSet, Lexicon};
use crate::navgraph::{random_walk, NavGraph, Node};
use crate::splits::{Dataset, R2rPath};

/// Gold and random fractions over the instructions that mention at least one class.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Grounding {
    /// Instructions that mention at least one class.
    pub instructions: usize,
    /// Mean fraction of mentioned classes seen along the gold path.
    pub gold: f64,
    /// Mean fraction seen along a random walk of the same length.
    pub random: f64,
}

impl Grounding {
    /// Gold minus random.
    pub fn gap(&self) -> f64 {
        self.gold - self.random
    }
}

/// The graph of a path, its gold viewpoints, and a random walk of the same length from
/// the same start, drawn from a generator seeded with `seed + index`; `None` when the path
/// is not on the graphs.
pub fn gold_and_walk<'g>(
    graphs: &'g BTreeMap<String, NavGraph>,
    path: &R2rPath,
    seed: u64,
    index: usize,
) -> Option<(&'g NavGraph, Vec<Node>, Vec<Node>)> {
    let g = graphs.get(&path.scan)?;
    let gold: Vec<Node> = path.path.iter().map(|v| g.node(v)).collect::<Option<_>>()?;
    let first = *gold.first()?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_add(index as u64));
    let walk = random_walk(g, first, gold.len(), &mut rng);
    Some((g, gold, walk))
}

/// Measures grounding for `dataset`; `seen(scan, node)` gives the classes of the panorama
/// at a viewpoint. The random walk of path `i` is drawn from a generator seeded with
/// `seed + i`, so results do not depend on the thread count.
pub fn measure(
    dataset: &Dataset,
    graphs: &BTreeMap<String, NavGraph>,
    lexicon: &Lexicon,
    seen: &(dyn Fn(&str, Node) -> ClassSet + Sync),
    seed: u64,
) -> Grounding {
    let per_path: Vec<(usize, f64, f64)> = dataset
        .paths
        .par_iter()
        .enumerate()
        .filter_map(|(i, p)| {
            let (_, gold, walk) = gold_and_walk(graphs, p, seed, i)?;
            let along = |nodes: &[Node]| {
                nodes
                    .iter()
                    .fold(ClassSet::default(), |s, &n| s.union(seen(&p.scan, n)))
            };
            let (gold_seen, walk_seen) = (along(&gold), along(&walk));
            let mut acc = (0usize, 0.0, 0.0);
            for text in &p.instructions {
                let m = lexicon.mentions(text);
                if m.is_empty() {
                    continue;
                }
                let n = f64::from(m.len());
                acc.0 += 1;
                acc.1 += f64::from(m.intersection(gold_seen).len()) / n;
                acc.2 += f64::from(m.intersection(walk_seen).len()) / n;
            }
            Some(acc)
        })
        .collect();
    let n: usize = per_path.iter().map(|a| a.0).sum();
    let mean = |f: fn(&(usize, f64, f64)) -> f64| {
        if n == 0 {
            0.0
        } else {
            per_path.iter().map(f).sum::<f64>() / n as f64
        }
    };
    Grounding {
        instructions: n,
        gold: mean(|a| a.1),
        random: mean(|a| a.2),
    }
}
