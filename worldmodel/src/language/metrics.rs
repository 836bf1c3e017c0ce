//! Scores of a predicted language layer against the real captions (the counterpart of the
//! paper's Table 2, which scores RGB by FID):
//!
//! - **caption-word F1** of a view: the predicted bag decoded to words — its
//!   `round(Σ p)` most probable words, i.e. as many as it expects (a real bag decodes to
//!   itself) — against the words of the real caption;
//! - **view retrieval R@1**: the real view's bag ranked among the distinct bags of every view
//!   of the same scan by cosine similarity to the prediction; a hit when it ranks strictly
//!   first (identical captions of other views are one bag, so they do not count against it).
//!
//! Views whose real caption has no vocabulary word are left out of both.

use std::collections::HashMap;

use r2r::observation::language::WordId;

/// The words a predicted bag stands for: its `round(Σ p)` most probable words (ties to the
/// lower id), sorted by id; none for an all-zero bag.
pub fn decode(bag: &[f32]) -> Vec<WordId> {
    decode_share(bag, 1.0)
}

/// The bag's `round(share · Σ p)` most probable words (ties to the lower id), sorted by id:
/// [`decode`] with fewer words (`share` below 1) or more. A real bag decodes to itself only
/// at a share of 1.
pub fn decode_share(bag: &[f32], share: f32) -> Vec<WordId> {
    let mut ranked = candidates(bag);
    let total: f32 = ranked.iter().map(|(_, p)| p).sum();
    let k = (share * total).round() as usize;
    if k == 0 {
        return Vec::new();
    }
    // The order is total (ties go to the lower id), so the first `k` are the same set
    // whichever way they are found; selecting them instead of sorting all 512 entries took
    // a twentieth of a Pathdreamer planning run out of this function.
    if k < ranked.len() {
        ranked.select_nth_unstable_by(k - 1, |a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        ranked.truncate(k);
    }
    let mut words: Vec<WordId> = ranked
        .into_iter()
        .filter_map(|(w, _)| WordId::try_from(w).ok())
        .collect();
    words.sort_unstable();
    words
}

/// The bag's words that may be decoded (finite and positive), with their probabilities.
fn candidates(bag: &[f32]) -> Vec<(usize, f32)> {
    bag.iter()
        .copied()
        .enumerate()
        .filter(|(_, p)| p.is_finite() && *p > 0.0)
        .collect()
}

/// F1 of two sorted sets of word ids (0 when either is empty).
pub fn f1(pred: &[WordId], truth: &[WordId]) -> f64 {
    if pred.is_empty() || truth.is_empty() {
        return 0.0;
    }
    let common = pred
        .iter()
        .filter(|w| truth.binary_search(w).is_ok())
        .count() as f64;
    if common == 0.0 {
        return 0.0;
    }
    let (p, r) = (common / pred.len() as f64, common / truth.len() as f64);
    2.0 * p * r / (p + r)
}

/// The distinct bags of one scan's views, for view retrieval.
#[derive(Debug, Clone, Default)]
pub struct ScanBags {
    bags: Vec<Vec<WordId>>,
    index: HashMap<Vec<WordId>, usize>,
}

impl ScanBags {
    /// The distinct non-empty bags among `views`.
    pub fn new<'a>(views: impl Iterator<Item = &'a [WordId]>) -> Self {
        let mut out = ScanBags::default();
        for bag in views {
            if bag.is_empty() || out.index.contains_key(bag) {
                continue;
            }
            out.index.insert(bag.to_vec(), out.bags.len());
            out.bags.push(bag.to_vec());
        }
        out
    }

    /// Number of distinct bags.
    pub fn len(&self) -> usize {
        self.bags.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.bags.is_empty()
    }

    /// Whether the real bag `truth` is strictly the most similar to the prediction `pred`
    /// (per-word probabilities) among the scan's distinct bags.
    pub fn hit(&self, pred: &[f32], truth: &[WordId]) -> bool {
        // Cosine similarity up to the prediction's norm, the same for every bag.
        let score = |bag: &[WordId]| {
            let dot: f32 = bag.iter().filter_map(|&w| pred.get(usize::from(w))).sum();
            dot / (bag.len() as f32).sqrt()
        };
        if truth.is_empty() {
            return false;
        }
        let own = score(truth);
        if own.is_nan() || own <= 0.0 {
            return false;
        }
        let me = self.index.get(truth).copied();
        self.bags
            .iter()
            .enumerate()
            .all(|(i, b)| Some(i) == me || score(b) < own)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_real_bag_decodes_to_itself_and_scores_one() {
        let mut bag = vec![0.0f32; 16];
        for w in [2, 5, 11] {
            bag[w] = 1.0;
        }
        assert_eq!(decode(&bag), vec![2, 5, 11]);
        assert_eq!(f1(&decode(&bag), &[2, 5, 11]), 1.0);
        // A soft bag expecting two words decodes to its two most likely ones.
        let soft = [0.1, 0.9, 0.0, 0.6, 0.4];
        assert_eq!(decode(&soft), vec![1, 3]);
        assert!(decode(&[0.0; 8]).is_empty());
        // Half its expected words: the most likely one.
        assert_eq!(decode_share(&soft, 0.5), vec![1]);
        assert_eq!(decode_share(&soft, 1.0), decode(&soft));
        assert!(decode_share(&soft, 0.0).is_empty());
        // Precision 1/2, recall 1/3.
        assert!((f1(&[1, 3], &[3, 4, 7]) - 0.4).abs() < 1e-12);
        assert_eq!(f1(&[], &[1]), 0.0);
    }

    #[test]
    fn decoding_selects_what_a_full_sort_would() {
        let by_sorting = |bag: &[f32]| -> Vec<WordId> {
            let mut ranked = candidates(bag);
            let total: f32 = ranked.iter().map(|(_, p)| p).sum();
            ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
            let mut w: Vec<WordId> = ranked
                .into_iter()
                .take(total.round() as usize)
                .map(|(w, _)| w as WordId)
                .collect();
            w.sort_unstable();
            w
        };
        // Coarse values make ties common; some bags sum past their number of words.
        let mut state = 7u64;
        for _ in 0..300 {
            let bag: Vec<f32> = (0..40)
                .map(|_| {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    let r = (state >> 33) % 12;
                    if r < 5 {
                        0.0
                    } else {
                        (r - 4) as f32 * 0.125 * if r == 11 { 12.0 } else { 1.0 }
                    }
                })
                .collect();
            assert_eq!(decode(&bag), by_sorting(&bag), "{bag:?}");
        }
    }

    #[test]
    fn retrieval_needs_the_real_bag_strictly_first() {
        let views: Vec<Vec<WordId>> = vec![vec![1, 2], vec![1, 2], vec![3], vec![1, 2, 3], vec![]];
        let bags = ScanBags::new(views.iter().map(Vec::as_slice));
        assert_eq!(bags.len(), 3);
        let mut pred = vec![0.0f32; 8];
        pred[1] = 1.0;
        pred[2] = 1.0;
        // {1,2} scores 2/√2 = 1.41 against {1,2,3}'s 2/√3: a hit, the duplicate not held
        // against it.
        assert!(bags.hit(&pred, &[1, 2]));
        assert!(!bags.hit(&pred, &[1, 2, 3]));
        assert!(!bags.hit(&pred, &[3]));
        assert!(!bags.hit(&[0.0; 8], &[1, 2]));
        // A tie is no hit.
        let tie = [0.0f32, 0.0, 0.0, 1.0, 1.0];
        let two = ScanBags::new([&[3u16][..], &[4][..]].into_iter());
        assert!(!two.hit(&tie, &[3]) && !two.hit(&tie, &[4]));
    }
}
