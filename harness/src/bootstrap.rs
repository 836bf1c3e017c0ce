//! Paired bootstrap intervals over R2R paths.
//!
//! The three instructions of an R2R path share its start, goal and scan, so their outcomes are
//! not independent: a resample draws paths (with replacement) and keeps all of a path's
//! instructions together. Every cell is scored on the same resampled paths, so differences
//! and ratios between cells get paired intervals.

use std::collections::BTreeMap;

use r2r::stats::quantile_of_sorted;
use r2r::Episode;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Paired-bootstrap resamples, wherever the project reports an interval.
pub const RESAMPLES: usize = 2000;
/// Their seed (fixed, so that the same runs give the same intervals).
pub const SEED: u64 = 2021;

/// Per-path index of each episode (paths numbered in order of first appearance) and the
/// number of paths, so that the three instructions of a path are resampled together.
pub fn path_indices(episodes: &[Episode<'_>]) -> (Vec<usize>, usize) {
    let mut path_index = BTreeMap::new();
    let path_of: Vec<usize> = episodes
        .iter()
        .map(|e| {
            let n = path_index.len();
            *path_index.entry(e.path.path_id).or_insert(n)
        })
        .collect();
    (path_of, path_index.len())
}

/// Per-path sums of a per-episode quantity for several cells.
#[derive(Debug, Clone)]
pub struct PathSums {
    /// Episodes per path.
    counts: Vec<f64>,
    /// `sums[cell][path]`: the quantity summed over the path's episodes.
    sums: Vec<Vec<f64>>,
}

impl PathSums {
    /// `values[cell][episode]` for episodes grouped by `path_of[episode]` (path indices in
    /// `0..paths`).
    pub fn new(values: &[Vec<f64>], path_of: &[usize], paths: usize) -> Self {
        let mut counts = vec![0.0; paths];
        for &p in path_of {
            if let Some(c) = counts.get_mut(p) {
                *c += 1.0;
            }
        }
        let sums = values
            .iter()
            .map(|cell| {
                let mut s = vec![0.0; paths];
                for (&p, &v) in path_of.iter().zip(cell) {
                    if let Some(x) = s.get_mut(p) {
                        *x += v;
                    }
                }
                s
            })
            .collect();
        PathSums { counts, sums }
    }

    /// `resamples` draws of the paths; for each, the mean of every cell over the drawn
    /// paths' episodes. `out[draw][cell]`.
    pub fn resample(&self, resamples: usize, seed: u64) -> Vec<Vec<f64>> {
        let n = self.counts.len();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..resamples)
            .map(|_| {
                let mut total = 0.0;
                let mut acc = vec![0.0; self.sums.len()];
                for _ in 0..n {
                    let p = rng.random_range(0..n);
                    total += self.counts[p];
                    for (a, s) in acc.iter_mut().zip(&self.sums) {
                        *a += s[p];
                    }
                }
                acc.iter()
                    .map(|a| if total > 0.0 { a / total } else { 0.0 })
                    .collect()
            })
            .collect()
    }
}

/// The 2.5th and 97.5th percentiles of the finite samples (linear interpolation); `None`
/// for none.
pub fn interval95(samples: &[f64]) -> Option<[f64; 2]> {
    let mut v: Vec<f64> = samples.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    Some([
        quantile_of_sorted(&v, 0.025)?,
        quantile_of_sorted(&v, 0.975)?,
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resampled_means_centre_on_the_mean_and_pair_cells() {
        // 100 paths of 3 episodes; cell 1 is cell 0 plus one success per path.
        let path_of: Vec<usize> = (0..300).map(|e| e / 3).collect();
        let a: Vec<f64> = (0..300).map(|e| f64::from(e % 2 == 0)).collect();
        let b: Vec<f64> = (0..300)
            .map(|e| if e % 3 == 1 { 1.0 } else { a[e] })
            .collect();
        let sums = PathSums::new(&[a.clone(), b.clone()], &path_of, 100);
        let draws = sums.resample(500, 7);
        assert_eq!(draws, sums.resample(500, 7), "seeded");
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let m0: Vec<f64> = draws.iter().map(|d| d[0]).collect();
        assert!((mean(&m0) - mean(&a)).abs() < 0.01);
        let diff: Vec<f64> = draws.iter().map(|d| d[1] - d[0]).collect();
        let [lo, hi] = interval95(&diff).unwrap();
        assert!(lo > 0.0 && hi > lo, "paired: b is never below a");
    }

    #[test]
    fn interval_of_a_known_sample() {
        let v: Vec<f64> = (0..=100).map(f64::from).collect();
        assert_eq!(interval95(&v), Some([2.5, 97.5]));
        assert_eq!(interval95(&[]), None);
    }
}
