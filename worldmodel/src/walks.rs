//! Self-avoiding random walks over a navigation graph: the training sequences of the
//! Structure Generator and the `--paths` files of `worldmodel walks`. (The random agent's
//! walk, which may revisit, is `r2r::navgraph::random_walk`.)

use r2r::{NavGraph, Node};
use rand::Rng;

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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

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
