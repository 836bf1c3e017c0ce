//! Self-avoiding random walks over a navigation graph: what both generators train on (walks
//! over the train scans, [`TrainWorld`]) and the `--paths` files of `worldmodel walks`. (The
//! random agent's walk, which may revisit, is `r2r::navgraph::random_walk`.)

use r2r::observation::pano::SemanticPano;
use r2r::observation::store::GroundTruth;
use r2r::{NavGraph, Node};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::WorldModelError;

/// How many start viewpoints a walk tries before giving up.
const TRIES: usize = 64;

/// A walk of exactly `len` distinct viewpoints, each a navigable neighbour of the one
/// before, from a random start; `None` if none was found in a bounded number of tries (e.g.
/// a graph too small for the length).
pub fn self_avoiding_walk<R: Rng>(graph: &NavGraph, rng: &mut R, len: usize) -> Option<Vec<Node>> {
    let n = graph.len();
    if n == 0 || len == 0 {
        return None;
    }
    'tries: for _ in 0..TRIES {
        let mut walk = vec![rng.random_range(0..n) as Node];
        while walk.len() < len {
            let last = *walk.last()?;
            let options: Vec<Node> = graph
                .neighbors(last)
                .iter()
                .copied()
                .filter(|v| !walk.contains(v))
                .collect();
            if options.is_empty() {
                continue 'tries;
            }
            walk.push(options[rng.random_range(0..options.len())]);
        }
        return Some(walk);
    }
    None
}

/// A walk with the index of its graph.
pub(crate) struct Walk {
    pub(crate) graph: usize,
    pub(crate) nodes: Vec<Node>,
}

/// Draws a walk: a train scan with probability proportional to its viewpoints, a length in
/// `min_len..=max_len`.
pub(crate) fn draw_walk(
    world: &TrainWorld,
    cumulative: &[usize],
    (min_len, max_len): (usize, usize),
    rng: &mut ChaCha8Rng,
) -> Walk {
    let total = cumulative.last().copied().unwrap_or(0).max(1);
    loop {
        let pick = rng.random_range(0..total);
        let graph = cumulative.partition_point(|&c| c <= pick);
        let len = rng.random_range(min_len..=max_len);
        if let Some(nodes) = world
            .graphs
            .get(graph)
            .and_then(|g| self_avoiding_walk(g, rng, len))
        {
            return Walk { graph, nodes };
        }
    }
}

/// The running totals of the train scans' viewpoint counts, for [`draw_walk`].
pub(crate) fn cumulative_sizes(world: &TrainWorld) -> Vec<usize> {
    world
        .graphs
        .iter()
        .scan(0, |acc, g| {
            *acc += g.len();
            Some(*acc)
        })
        .collect()
}

/// The train scans: their graphs and ground truth.
pub struct TrainWorld<'a> {
    /// The navigation graphs of the train scans (only those).
    pub graphs: Vec<&'a NavGraph>,
    /// Ground truth of (at least) those scans.
    pub gt: &'a GroundTruth,
}

impl TrainWorld<'_> {
    pub(crate) fn pano(&self, g: usize, node: Node) -> Result<&SemanticPano, WorldModelError> {
        let graph = self.graphs[g];
        self.gt.pano(graph.scan(), node).ok_or_else(|| {
            WorldModelError::Invalid(format!(
                "no ground truth for viewpoint {} of {}",
                graph.id(node),
                graph.scan()
            ))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn walks_are_connected_distinct_and_seeded() {
        let dir = tempfile::tempdir().unwrap();
        r2r::synthetic::write(dir.path(), 3).unwrap();
        let data = r2r::DataDir::open(dir.path()).unwrap();
        let g = r2r::connectivity::load_graph(&data, "synthA").unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for len in 1..=8 {
            let w = self_avoiding_walk(&g, &mut rng, len).unwrap();
            assert_eq!(w.len(), len);
            for pair in w.windows(2) {
                assert!(g.is_adjacent(pair[0], pair[1]));
            }
            let mut d = w.clone();
            d.sort();
            d.dedup();
            assert_eq!(d.len(), len);
        }
        let a = self_avoiding_walk(&g, &mut ChaCha8Rng::seed_from_u64(9), 6);
        let b = self_avoiding_walk(&g, &mut ChaCha8Rng::seed_from_u64(9), 6);
        assert_eq!(a, b);
        // The corridor of six cannot hold a walk of seven distinct viewpoints.
        let c = r2r::connectivity::load_graph(&data, "synthB").unwrap();
        assert_eq!(self_avoiding_walk(&c, &mut rng, 7), None);
    }
}
