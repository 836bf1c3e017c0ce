//! Mean intersection-over-union from a confusion matrix, as in the paper's Table 1.
//!
//! The matrix counts every pixel (ground truth × prediction, void included). The IoU of a
//! class is `tp / (tp + fp + fn)`; the mean runs over the classes present in the ground
//! truth or the prediction. "Void excluded" (the headline) leaves class 0 out of the mean
//! but keeps its pixels: a chair predicted where nothing is annotated is a chair false
//! positive, and void predicted over a chair is a chair false negative. (Dropping the
//! void pixels instead would reward painting every unknown pixel with some object, since
//! most of a panorama here is void.) "Void included" adds void's own IoU to the mean.

use r2r::categories::NUM_CLASSES;
use serde::{Deserialize, Serialize};

/// Pixel counts by (ground-truth class, predicted class).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Confusion {
    counts: Vec<u64>,
}

impl Default for Confusion {
    fn default() -> Self {
        Confusion {
            counts: vec![0; NUM_CLASSES * NUM_CLASSES],
        }
    }
}

impl Confusion {
    /// An empty matrix.
    pub fn new() -> Self {
        Self::default()
    }

    /// Counts one pixel; classes outside 0..NUM_CLASSES are counted as void.
    pub fn add(&mut self, gt: u8, pred: u8) {
        let clamp = |c: u8| {
            if (c as usize) < NUM_CLASSES {
                c as usize
            } else {
                0
            }
        };
        let (g, p) = (clamp(gt), clamp(pred));
        self.counts[g * NUM_CLASSES + p] += 1;
    }

    /// Counts every pixel of a panorama pair.
    pub fn add_all(&mut self, gt: &[u8], pred: &[u8]) {
        for (&g, &p) in gt.iter().zip(pred) {
            self.add(g, p);
        }
    }

    /// Adds another matrix.
    pub fn merge(&mut self, other: &Confusion) {
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            *a += b;
        }
    }

    /// The count of (ground truth `gt`, prediction `pred`).
    pub fn get(&self, gt: usize, pred: usize) -> u64 {
        self.counts
            .get(gt * NUM_CLASSES + pred)
            .copied()
            .unwrap_or(0)
    }

    /// Total pixels counted.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// The IoU of each class present in the ground truth or the prediction (`None` for
    /// absent classes).
    pub fn ious(&self) -> Vec<Option<f64>> {
        (0..NUM_CLASSES)
            .map(|c| {
                let tp = self.get(c, c);
                let gt: u64 = (0..NUM_CLASSES).map(|p| self.get(c, p)).sum();
                let pred: u64 = (0..NUM_CLASSES).map(|g| self.get(g, c)).sum();
                let union = gt + pred - tp;
                (union > 0).then(|| tp as f64 / union as f64)
            })
            .collect()
    }

    /// Mean IoU in percent over the present classes, void left out of the mean unless
    /// `include_void`; `None` when no class is present.
    pub fn miou(&self, include_void: bool) -> Option<f64> {
        let ious = self.ious();
        let start = usize::from(!include_void);
        let present: Vec<f64> = ious[start..].iter().flatten().copied().collect();
        (!present.is_empty()).then(|| 100.0 * present.iter().sum::<f64>() / present.len() as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn miou_of_hand_made_matrices() {
        // gt:   0 0 0 1 1 2 2 2
        // pred: 0 0 1 1 1 2 0 3
        let mut m = Confusion::new();
        m.add_all(&[0, 0, 0, 1, 1, 2, 2, 2], &[0, 0, 1, 1, 1, 2, 0, 3]);
        // class 0: tp 2, gt 3, pred 3 → 2/4; class 1: tp 2, gt 2, pred 3 → 2/3;
        // class 2: tp 1, gt 3, pred 1 → 1/3; class 3: tp 0, gt 0, pred 1 → 0.
        let ex = 100.0 * (2.0 / 3.0 + 1.0 / 3.0 + 0.0) / 3.0;
        let inc = 100.0 * (0.5 + 2.0 / 3.0 + 1.0 / 3.0 + 0.0) / 4.0;
        assert!((m.miou(false).unwrap() - ex).abs() < 1e-9);
        assert!((m.miou(true).unwrap() - inc).abs() < 1e-9);
        // Classes absent from both are not averaged.
        assert_eq!(m.ious()[4], None);
        assert_eq!(m.total(), 8);
        // All void: nothing to average without void; void alone is perfect.
        let mut v = Confusion::new();
        v.add_all(&[0, 0], &[0, 0]);
        assert_eq!(v.miou(false), None);
        assert_eq!(v.miou(true), Some(100.0));
        // Merging adds counts.
        let mut both = m.clone();
        both.merge(&v);
        assert_eq!(both.get(0, 0), 4);
        // A perfect prediction scores 100 both ways.
        let mut p = Confusion::new();
        p.add_all(&[0, 5, 5, 9], &[0, 5, 5, 9]);
        assert_eq!(p.miou(false), Some(100.0));
        assert_eq!(p.miou(true), Some(100.0));
        // Out-of-range classes count as void.
        let mut o = Confusion::new();
        o.add(200, 0);
        assert_eq!(o.get(0, 0), 1);
    }
}
