//! Trivial agents, for sanity: they bracket what a learned agent should do.

use r2r::{NavGraph, Node};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Stops at the start.
pub fn stop(start: Node) -> Vec<Node> {
    vec![start]
}

/// The random agent: a walk of 3 to 6 moves (the length range of R2R's gold paths) from
/// `start`, avoiding the viewpoint it just left where it can (`r2r::navgraph::random_walk`);
/// the same `seed` gives the same walk.
pub fn random(graph: &NavGraph, start: Node, seed: u64) -> Vec<Node> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let moves = rng.random_range(3..=6);
    r2r::navgraph::random_walk(graph, start, moves + 1, &mut rng)
}

/// The shortest path from `start` to `goal` (the oracle; it reads the goal). Just the start
/// when the goal cannot be reached.
pub fn shortest(graph: &NavGraph, start: Node, goal: Node) -> Vec<Node> {
    // The goal's row: it is the node that recurs across an evaluation.
    let mut path = graph.shortest_path(goal, start);
    path.reverse();
    if path.is_empty() {
        vec![start]
    } else {
        path
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_world::World;
    use r2r::Split;

    #[test]
    fn trivial_agents_walk_the_graph() {
        let w = World::get();
        for (i, e) in w.episodes(Split::Train).iter().enumerate() {
            let g = e.graph;
            let (start, goal) = (e.gold[0], *e.gold.last().unwrap());
            assert_eq!(stop(start), vec![start]);
            let s = shortest(g, start, goal);
            assert_eq!((s[0], *s.last().unwrap()), (start, goal));
            let len = r2r::metrics::path_length(g, &s);
            assert!((len - g.distance(goal, start)).abs() < 1e-9);
            let r = random(g, start, i as u64);
            assert_eq!(r, random(g, start, i as u64));
            assert!((4..=7).contains(&r.len()));
            assert!(r[0] == start && r.windows(2).all(|p| g.is_adjacent(p[0], p[1])));
        }
    }
}
