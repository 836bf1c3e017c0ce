//! The two baselines of the paper's Table 1: the guidance alone, and the guidance with
//! every hole filled by its nearest guided pixel. Each has its language-layer counterpart
//! ([`crate::language::baselines`]) as its second stage.

use r2r::categories::NUM_CLASSES;
use r2r::observation::pano::{PanoSize, SoftPano};
use rayon::prelude::*;

use crate::cloud::Guidance;
use crate::language::baselines as language;
use crate::{WorldModel, WorldModelError};

/// The guidance as the prediction: guided pixels keep their class and depth, every other
/// pixel is void.
#[derive(Debug, Clone, Copy, Default)]
pub struct GuidanceOnly;

/// The paper's nearest-neighbour baseline: each unguided pixel takes the class and depth of
/// the nearest guided pixel (Euclidean distance on the pixel grid, wrapping in x; ties go to
/// the lower pixel index). With no guidance at all the prediction is void.
#[derive(Debug, Clone, Copy, Default)]
pub struct NearestNeighbor;

/// A one-hot panorama of `class` and `depth`.
pub fn one_hot(size: PanoSize, class: &[u8], depth: &[f32]) -> SoftPano {
    let mut probs = vec![0.0f32; size.pixels() * NUM_CLASSES];
    for (p, &c) in class.iter().enumerate() {
        if let Some(slot) = probs.get_mut(p * NUM_CLASSES + (c as usize).min(NUM_CLASSES - 1)) {
            *slot = 1.0;
        }
    }
    let depth = class
        .iter()
        .zip(depth)
        .map(|(&c, &d)| if c == 0 { 0.0 } else { d })
        .collect();
    SoftPano { size, probs, depth }
}

impl WorldModel for GuidanceOnly {
    fn predict(&self, guidance: &[Guidance]) -> Result<Vec<SoftPano>, WorldModelError> {
        Ok(guidance
            .par_iter()
            .map(|g| one_hot(g.size, &g.class, &g.depth))
            .collect())
    }

    fn predict_views(
        &self,
        guidance: &[Guidance],
        _structure: &[SoftPano],
    ) -> Result<Vec<Vec<f32>>, WorldModelError> {
        Ok(guidance.iter().map(language::guidance_only).collect())
    }
}

impl WorldModel for NearestNeighbor {
    fn predict(&self, guidance: &[Guidance]) -> Result<Vec<SoftPano>, WorldModelError> {
        Ok(guidance
            .par_iter()
            .map(|g| {
                let (class, depth) = nearest_fill(g);
                one_hot(g.size, &class, &depth)
            })
            .collect())
    }

    fn predict_views(
        &self,
        guidance: &[Guidance],
        _structure: &[SoftPano],
    ) -> Result<Vec<Vec<f32>>, WorldModelError> {
        Ok(guidance.iter().map(language::nearest_view_fill).collect())
    }
}

/// Fills every unguided pixel with the class and depth of its nearest guided pixel.
pub fn nearest_fill(g: &Guidance) -> (Vec<u8>, Vec<f32>) {
    let (h, w) = (g.size.height, g.size.width);
    let mut class = g.class.clone();
    let mut depth = g.depth.clone();
    let guided: Vec<(usize, usize, usize)> = (0..g.size.pixels())
        .filter(|&p| g.mask.get(p).copied().unwrap_or(false))
        .map(|p| (p, p / w, p % w))
        .collect();
    if guided.is_empty() || w == 0 {
        return (class, depth);
    }
    for p in 0..h * w {
        if g.mask.get(p).copied().unwrap_or(false) {
            continue;
        }
        let (r, c) = (p / w, p % w);
        let mut best = (usize::MAX, 0usize);
        for &(q, qr, qc) in &guided {
            let dr = r.abs_diff(qr);
            let dc = c.abs_diff(qc);
            let dc = dc.min(w - dc);
            let d2 = dr * dr + dc * dc;
            if d2 < best.0 {
                best = (d2, q);
            }
        }
        class[p] = g.class[best.1];
        depth[p] = g.depth[best.1];
    }
    (class, depth)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_fill_wraps_in_x_and_not_in_y() {
        let size = PanoSize {
            height: 4,
            width: 8,
        };
        let mut g = Guidance::empty(size);
        // Class 3 at the right edge of row 1, class 5 at column 3 of row 1.
        for (p, c, d) in [(8 + 7, 3u8, 1.0f32), (8 + 3, 5, 2.0)] {
            g.class[p] = c;
            g.depth[p] = d;
            g.mask[p] = true;
        }
        let (class, depth) = nearest_fill(&g);
        // Column 0 is next to column 7 across the seam.
        assert_eq!(class[8], 3);
        assert_eq!(depth[8], 1.0);
        // Column 1 is 2 from column 7 across the seam and 2 from column 3: a tie, which goes
        // to the lower pixel index (column 3).
        assert_eq!(class[9], 5);
        assert_eq!(class[8 + 4], 5);
        assert_eq!(class[8 + 6], 3);
        // The bottom row's column 0 is nearest to (1, 7) across the seam.
        assert_eq!(class[3 * 8], 3);
        // Guided pixels keep their own class.
        assert_eq!(class[8 + 3], 5);
        // A one-hot prediction of the fill, depth kept.
        let pred = NearestNeighbor.predict(&[g.clone()]).unwrap();
        assert_eq!(pred[0].argmax().class, class);
        // No guidance: all void.
        let empty = NearestNeighbor.predict(&[Guidance::empty(size)]).unwrap();
        assert!(empty[0].argmax().class.iter().all(|&c| c == 0));
        let only = GuidanceOnly.predict(&[g.clone()]).unwrap();
        assert_eq!(only[0].argmax().class, g.class);
    }
}
