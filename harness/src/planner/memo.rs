//! What a source imagined, remembered across the episodes of a run.
//!
//! An imagined observation is a function of the scan, the visited viewpoints (in order) and
//! the imagined ones after them, and of nothing else: every source is deterministic and sees
//! the episode only through [`Visited`]. R2R gives each path three instructions, which the
//! run plans one after another, from the same start and, while the agents agree, along the
//! same viewpoints; their decisions imagine the same futures. [`MemoSource`] computes each
//! of them once. A remembered value is the value the source would compute again, so the
//! records do not change, and it is handed out only for the same visited viewpoints, so
//! nothing leaks from one episode's future into another's.

use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use anyhow::{anyhow, Result};
use r2r::Node;

use super::sources::{Imagined, ObservationSource, Visited};

/// What identifies an imagined observation: the scan, the visited viewpoints, the imagined
/// ones.
type Key = (String, Vec<Node>, Vec<Node>);

/// Imagined observations held at most. A world model's prediction (the soft panorama and
/// the language layer) costs about 0.55 MB here. The time and peak memory measured at each
/// size (records are identical at every size) are in `docs/decisions/memo-capacity.md`.
pub const CAPACITY: usize = 512;

/// A bounded memo of two generations: lookups promote to the young one, and when it is full
/// the old one is dropped and the young one becomes old. What was used least recently goes
/// first, as in an LRU cache, without its bookkeeping.
struct Generations {
    young: HashMap<Key, Imagined>,
    old: HashMap<Key, Imagined>,
    half: usize,
}

impl Generations {
    fn get(&mut self, key: &Key) -> Option<Imagined> {
        if let Some(v) = self.young.get(key) {
            return Some(v.clone());
        }
        let (key, value) = self.old.remove_entry(key)?;
        self.insert(key, value.clone());
        Some(value)
    }

    fn insert(&mut self, key: Key, value: Imagined) {
        if self.young.len() >= self.half {
            self.old = std::mem::take(&mut self.young);
        }
        self.young.insert(key, value);
    }
}

/// `inner`, each imagined observation computed once while the memo holds it.
pub struct MemoSource<'a> {
    inner: &'a dyn ObservationSource,
    memo: Mutex<Generations>,
    hits: AtomicUsize,
}

impl<'a> MemoSource<'a> {
    /// `inner` remembering at most `capacity` observations.
    pub fn new(inner: &'a dyn ObservationSource, capacity: usize) -> Self {
        MemoSource {
            inner,
            memo: Mutex::new(Generations {
                young: HashMap::new(),
                old: HashMap::new(),
                half: (capacity / 2).max(1),
            }),
            hits: AtomicUsize::new(0),
        }
    }

    /// How many observations were handed out from the memo instead of computed.
    pub fn hits(&self) -> usize {
        self.hits.load(Ordering::Relaxed)
    }

    fn lock(&self) -> Result<std::sync::MutexGuard<'_, Generations>> {
        self.memo
            .lock()
            .map_err(|_| anyhow!("the memo of imagined observations is poisoned"))
    }
}

impl ObservationSource for MemoSource<'_> {
    fn imagine(
        &self,
        visited: &Visited<'_>,
        imagined: &[Node],
        earlier: &dyn Fn(usize) -> Result<Imagined>,
    ) -> Result<Imagined> {
        let key = (
            visited.scan().to_string(),
            visited.nodes().to_vec(),
            imagined.to_vec(),
        );
        if let Some(hit) = self.lock()?.get(&key) {
            self.hits.fetch_add(1, Ordering::Relaxed);
            return Ok(hit);
        }
        // Two episodes in flight may both compute a key; they get the same value.
        let value = self.inner.imagine(visited, imagined, earlier)?;
        self.lock()?.insert(key, value.clone());
        Ok(value)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use r2r::observation::features::Features;

    fn key(k: u32) -> Key {
        ("scan".to_string(), vec![0], vec![k])
    }

    fn value(k: u32) -> Imagined {
        Imagined {
            features: Features::from(vec![k as f32]),
            prediction: None,
        }
    }

    #[test]
    fn the_generations_keep_what_was_used_lately_and_no_more_than_their_capacity() {
        let mut g = Generations {
            young: HashMap::new(),
            old: HashMap::new(),
            half: 2,
        };
        for k in 0..4 {
            g.insert(key(k), value(k));
        }
        // 0 and 1 went old when 2 came: 2 and 3 are young.
        assert_eq!((g.young.len(), g.old.len()), (2, 2));
        assert_eq!(g.get(&key(0)).map(|v| v.features[0]), Some(0.0));
        // Promoting 0 turned the generations over: 2 and 3 are old, 0 young, and 1, used
        // least recently, is gone.
        assert!(g.old.contains_key(&key(2)) && g.old.contains_key(&key(3)));
        assert!(g.young.contains_key(&key(0)) && g.young.len() == 1);
        assert!(g.get(&key(1)).is_none());
        for k in 4..10 {
            g.insert(key(k), value(k));
            assert!(g.young.len() + g.old.len() <= 4);
        }
        assert_eq!(g.get(&key(9)).map(|v| v.features[0]), Some(9.0));
        // A key differs in any of its parts.
        assert!(g.get(&("scan".to_string(), vec![1], vec![5])).is_none());
    }
}
