//! `--shard I/N`: the I-th of N interleaved parts of a split's paths, each path's
//! instructions together.
//!
//! Why whole paths: the three instructions of an R2R path start at the same viewpoint, and a
//! run's memo of imagined observations (`planner::memo`) lets them share the futures they
//! both imagine — with the world model, that is most of a run's work. Shards that split a
//! path's instructions would each imagine them again.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// Shard `index` of `count` (1-based in its text form, like `2/4`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// 0-based index.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
    /// Whether the parts are of whole paths. Every shard parsed from `I/N` with N > 1 is;
    /// the journals of older versions, which interleaved single episodes, lack the field,
    /// so their configs still say which episodes they hold (`merge` reads them right) and
    /// resuming one under today's partition is refused instead of mixing the two.
    #[serde(default)]
    pub whole_paths: bool,
}

impl Shard {
    /// The whole split.
    pub const ALL: Shard = Shard {
        index: 0,
        count: 1,
        whole_paths: false,
    };

    /// Whether the episode of index `episode` in split order, of the path of index `path`,
    /// belongs to this shard. Interleaving keeps the shards alike in scans and path lengths.
    pub fn contains(&self, episode: usize, path: usize) -> bool {
        let i = if self.whole_paths { path } else { episode };
        i % self.count == self.index
    }
}

/// The episodes of `shard` among the first `limit` of `dataset`, in split order: the
/// shards of a limited run together are exactly the unsharded run.
pub fn select<'a>(
    dataset: &'a r2r::Dataset,
    shard: Shard,
    limit: Option<usize>,
) -> Vec<r2r::Episode<'a>> {
    dataset
        .paths
        .iter()
        .enumerate()
        .flat_map(|(p, path)| (0..path.instructions.len()).map(move |k| (p, path, k)))
        .take(limit.unwrap_or(usize::MAX))
        .enumerate()
        .filter(|&(i, (p, _, _))| shard.contains(i, p))
        .map(|(_, (_, path, k))| r2r::Episode { path, k })
        .collect()
}

impl FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let err = || format!("bad shard {s:?}: expected I/N with 1 <= I <= N, e.g. 2/4");
        let (i, n) = s.split_once('/').ok_or_else(err)?;
        let (i, n): (usize, usize) = (
            i.trim().parse().map_err(|_| err())?,
            n.trim().parse().map_err(|_| err())?,
        );
        if n == 0 || i == 0 || i > n {
            return Err(err());
        }
        Ok(Shard {
            index: i - 1,
            count: n,
            whole_paths: n > 1,
        })
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index + 1, self.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_partition_whole_paths() {
        let s: Shard = "2/3".parse().unwrap();
        assert_eq!(
            s,
            Shard {
                index: 1,
                count: 3,
                whole_paths: true
            }
        );
        assert_eq!(s.to_string(), "2/3");
        assert_eq!("1/1".parse::<Shard>().unwrap(), Shard::ALL);
        for bad in ["0/3", "4/3", "1/0", "x/2", "3"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
        let shards: Vec<Shard> = (1..=3).map(|i| format!("{i}/3").parse().unwrap()).collect();
        for i in 0..10 {
            assert_eq!(shards.iter().filter(|s| s.contains(i, i / 3)).count(), 1);
        }
        // The three instructions of a path are in one shard.
        for p in 0..5 {
            let owner: Vec<usize> = (0..3)
                .map(|k| {
                    shards
                        .iter()
                        .position(|s| s.contains(3 * p + k, p))
                        .unwrap()
                })
                .collect();
            assert_eq!(owner, [p % 3; 3]);
        }
    }

    #[test]
    fn configs_of_older_shards_keep_their_episode_partition() {
        let old: Shard = serde_json::from_str(r#"{"index": 1, "count": 2}"#).unwrap();
        assert!(!old.whole_paths);
        assert_ne!(old, "2/2".parse().unwrap());
        assert!(old.contains(1, 0) && !old.contains(2, 0));
        let all: Shard = serde_json::from_str(r#"{"index": 0, "count": 1}"#).unwrap();
        assert_eq!(all, Shard::ALL, "unsharded journals resume as before");
    }
}
