//! `--shard I/N`: the I-th of N interleaved parts of a split's episodes.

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
}

impl Shard {
    /// The whole split.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Whether the `i`-th episode (in split order) belongs to this shard. Interleaving keeps
    /// the shards alike in scans and path lengths.
    pub fn contains(&self, i: usize) -> bool {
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
        .episodes()
        .take(limit.unwrap_or(usize::MAX))
        .enumerate()
        .filter(|(i, _)| shard.contains(*i))
        .map(|(_, e)| e)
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
    fn shards_parse_and_partition() {
        let s: Shard = "2/3".parse().unwrap();
        assert_eq!(s, Shard { index: 1, count: 3 });
        assert_eq!(s.to_string(), "2/3");
        for bad in ["0/3", "4/3", "1/0", "x/2", "3"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
        let shards: Vec<Shard> = (1..=3).map(|i| format!("{i}/3").parse().unwrap()).collect();
        for i in 0..10 {
            assert_eq!(shards.iter().filter(|s| s.contains(i)).count(), 1);
        }
    }
}
