//! The hard negatives of training: random walks unlike the gold path, truncated paths and
//! overshoots.

use r2r::navgraph::random_walk;
use r2r::{NavGraph, Node};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// One step beyond the end of `path`: a random neighbour of its last node other than the
/// node it came from (that one only when there is no other). `None` for an isolated node.
pub fn overshoot_step(g: &NavGraph, path: &[Node], rng: &mut ChaCha8Rng) -> Option<Node> {
    let last = *path.last()?;
    let back = path.len().checked_sub(2).map(|i| path[i]);
    let options: Vec<Node> = g
        .neighbors(last)
        .iter()
        .copied()
        .filter(|&n| Some(n) != back && !path.contains(&n))
        .collect();
    let options = if options.is_empty() {
        g.neighbors(last).to_vec()
    } else {
        options
    };
    if options.is_empty() {
        return None;
    }
    Some(options[rng.random_range(0..options.len())])
}

/// `path` followed by `extra` overshoot steps (fewer if the graph runs out).
pub fn overshoot(g: &NavGraph, path: &[Node], extra: usize, rng: &mut ChaCha8Rng) -> Vec<Node> {
    let mut out = path.to_vec();
    for _ in 0..extra {
        match overshoot_step(g, &out, rng) {
            Some(n) => out.push(n),
            None => break,
        }
    }
    out
}

/// A random walk of `len` viewpoints from `start` that differs from `avoid`, if one is
/// found in a few tries.
pub fn walk_unlike(
    g: &NavGraph,
    start: Node,
    len: usize,
    avoid: &[Node],
    rng: &mut ChaCha8Rng,
) -> Option<Vec<Node>> {
    (0..20)
        .map(|_| random_walk(g, start, len, rng))
        .find(|w| w.as_slice() != avoid)
}

/// The first `keep` viewpoints of `gold` followed by a random walk that leaves the gold path
/// right there, to `len` viewpoints in all: a correct start with a wrong ending.
pub fn wrong_ending(
    g: &NavGraph,
    gold: &[Node],
    keep: usize,
    len: usize,
    rng: &mut ChaCha8Rng,
) -> Option<Vec<Node>> {
    let keep = keep.clamp(1, gold.len());
    let prefix = &gold[..keep];
    let here = prefix[keep - 1];
    let on_gold = gold.get(keep).copied();
    let back = keep.checked_sub(2).map(|i| prefix[i]);
    let first: Vec<Node> = g
        .neighbors(here)
        .iter()
        .copied()
        .filter(|&n| Some(n) != on_gold && Some(n) != back)
        .collect();
    if first.is_empty() {
        return None;
    }
    let mut out = prefix.to_vec();
    out.push(first[rng.random_range(0..first.len())]);
    if out.len() < len {
        let tail = random_walk(g, out[out.len() - 1], len - out.len() + 1, rng);
        out.extend_from_slice(tail.get(1..).unwrap_or(&[]));
    }
    Some(out)
}

/// `count` random walks of `len` viewpoints from `start`, walk `i` drawn with seed
/// `seed + i`.
pub fn seeded_walks(
    g: &NavGraph,
    start: Node,
    len: usize,
    count: usize,
    seed: u64,
) -> Vec<Vec<Node>> {
    use rand::SeedableRng;
    (0..count)
        .map(|i| {
            random_walk(
                g,
                start,
                len,
                &mut ChaCha8Rng::seed_from_u64(seed.wrapping_add(i as u64)),
            )
        })
        .collect()
}
