//! The two baselines of the paper's Table 1, the guidance alone and the guidance with every
//! hole filled by its nearest guided pixel, and a third that fits how our panoramas are
//! painted: every guided object's bounding box filled. Each has a language-layer
//! counterpart ([`crate::language::baselines`]) as its second stage.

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

/// A rule for panoramas painted from object boxes, as REVERIE's and the detector's are:
/// each guided object (a 4-connected component of guided pixels of one class, wrapping in
/// x) has the void pixels of its bounding box filled with its class at its mean depth.
/// The re-projection of a box seen from elsewhere is a sheared patch with holes, while the
/// target's own annotation is again a box; this rule undoes that much with no learning, so
/// it is what a learned Structure Generator must beat on our data. Its language stage is
/// the guidance's ([`language::guidance_only`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct BoxFill;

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

/// One-hot panoramas of a rule that fills the guidance.
fn one_hot_fills(
    guidance: &[Guidance],
    fill: fn(&Guidance) -> (Vec<u8>, Vec<f32>),
) -> Vec<SoftPano> {
    guidance
        .par_iter()
        .map(|g| {
            let (class, depth) = fill(g);
            one_hot(g.size, &class, &depth)
        })
        .collect()
}

impl WorldModel for NearestNeighbor {
    fn predict(&self, guidance: &[Guidance]) -> Result<Vec<SoftPano>, WorldModelError> {
        Ok(one_hot_fills(guidance, nearest_fill))
    }

    fn predict_views(
        &self,
        guidance: &[Guidance],
        _structure: &[SoftPano],
    ) -> Result<Vec<Vec<f32>>, WorldModelError> {
        Ok(guidance.iter().map(language::nearest_view_fill).collect())
    }
}

impl WorldModel for BoxFill {
    fn predict(&self, guidance: &[Guidance]) -> Result<Vec<SoftPano>, WorldModelError> {
        Ok(one_hot_fills(guidance, box_fill))
    }

    fn predict_views(
        &self,
        guidance: &[Guidance],
        _structure: &[SoftPano],
    ) -> Result<Vec<Vec<f32>>, WorldModelError> {
        Ok(guidance.iter().map(language::guidance_only).collect())
    }
}

/// The guidance with each guided object's bounding box filled ([`BoxFill`]). Objects are
/// taken in pixel order, so where two boxes overlap the first one found keeps the void
/// pixels between them. An object whose columns go all the way round has no box and is
/// left as it is; one across the seam gets the narrower box that crosses it.
pub fn box_fill(g: &Guidance) -> (Vec<u8>, Vec<f32>) {
    let (h, w) = (g.size.height, g.size.width);
    let n = h * w;
    let mut class = g.class.clone();
    let mut depth = g.depth.clone();
    if w == 0 || g.class.len() != n || g.depth.len() != n {
        return (class, depth);
    }
    let mut seen = vec![false; n];
    let mut stack = Vec::new();
    let mut object = Vec::new();
    for start in 0..n {
        let c = g.class[start];
        if seen[start] || c == 0 {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        object.clear();
        while let Some(p) = stack.pop() {
            object.push(p);
            let (r, x) = (p / w, p % w);
            let left = r * w + (x + w - 1) % w;
            let right = r * w + (x + 1) % w;
            let up = (r > 0).then(|| p - w);
            let down = (r + 1 < h).then_some(p + w);
            for q in [Some(left), Some(right), up, down].into_iter().flatten() {
                if !seen[q] && g.class[q] == c {
                    seen[q] = true;
                    stack.push(q);
                }
            }
        }
        let Some((first, width)) = column_span(object.iter().map(|p| p % w), w) else {
            continue;
        };
        let top = object.iter().map(|p| p / w).min().unwrap_or(0);
        let bottom = object.iter().map(|p| p / w).max().unwrap_or(0);
        let mean_depth = object.iter().map(|&p| g.depth[p]).sum::<f32>() / object.len() as f32;
        for r in top..=bottom {
            for k in 0..width {
                let p = r * w + (first + k) % w;
                if class[p] == 0 {
                    class[p] = c;
                    depth[p] = mean_depth;
                }
            }
        }
    }
    (class, depth)
}

/// The narrowest run of columns (first column, count; wrapping in x) that holds every
/// column given: the complement of the widest run of columns not given. None when every
/// column is given (or none is).
fn column_span(columns: impl Iterator<Item = usize>, width: usize) -> Option<(usize, usize)> {
    let mut used = vec![false; width];
    for x in columns {
        if let Some(u) = used.get_mut(x) {
            *u = true;
        }
    }
    // The widest gap, scanning twice round so that a gap across the seam is seen whole.
    let (mut best_end, mut best_len, mut run) = (0, 0, 0);
    for i in 0..2 * width {
        if used[i % width] {
            run = 0;
        } else {
            run += 1;
            if run > best_len && run <= width {
                best_len = run;
                best_end = i % width;
            }
        }
    }
    if best_len == 0 || best_len == width {
        return None;
    }
    Some(((best_end + 1) % width, width - best_len))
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

    /// Guidance of `size` with `class` at each (row, column) and depth `depth`.
    fn guided(size: PanoSize, pixels: &[(usize, usize, u8, f32)]) -> Guidance {
        let mut g = Guidance::empty(size);
        for &(r, x, c, d) in pixels {
            let p = r * size.width + x;
            g.class[p] = c;
            g.depth[p] = d;
            g.mask[p] = true;
        }
        g
    }

    #[test]
    fn box_fill_fills_each_objects_box_and_nothing_else() {
        let size = PanoSize {
            height: 5,
            width: 8,
        };
        // A sheared patch of class 2: (1,1) (1,2) (2,2) (2,3) (3,3), depths 1 to 5; one
        // pixel of class 4 at (4,6); a guided void pixel at (1,3) inside the box.
        let mut g = guided(
            size,
            &[
                (1, 1, 2, 1.0),
                (1, 2, 2, 2.0),
                (2, 2, 2, 3.0),
                (2, 3, 2, 4.0),
                (3, 3, 2, 5.0),
                (4, 6, 4, 2.0),
            ],
        );
        g.mask[8 + 3] = true;
        let (class, depth) = box_fill(&g);
        for r in 0..5 {
            for x in 0..8 {
                let p = r * 8 + x;
                let want = if (1..=3).contains(&r) && (1..=3).contains(&x) {
                    2
                } else if (r, x) == (4, 6) {
                    4
                } else {
                    0
                };
                assert_eq!(class[p], want, "pixel ({r}, {x})");
            }
        }
        // Filled pixels take the object's mean depth; its own pixels keep theirs.
        assert_eq!(depth[3 * 8 + 1], 3.0);
        assert_eq!(depth[8 + 3], 3.0);
        assert_eq!(depth[2 * 8 + 3], 4.0);
        assert_eq!(depth[0], 0.0);
        let pred = BoxFill.predict(&[g]).unwrap();
        assert_eq!(pred[0].argmax().class, class);
    }

    #[test]
    fn box_fill_wraps_in_x_and_splits_objects_by_class() {
        let size = PanoSize {
            height: 3,
            width: 8,
        };
        // Class 3 across the seam: (0,7) joins (0,0) only through it. Class 5 beside it at
        // (2,1) is another object.
        let g = guided(
            size,
            &[
                (0, 7, 3, 1.0),
                (0, 0, 3, 1.0),
                (1, 0, 3, 1.0),
                (2, 0, 3, 1.0),
                (2, 1, 5, 1.0),
            ],
        );
        let (class, _) = box_fill(&g);
        // The box of class 3 is columns 7 and 0, rows 0–2: not the seven columns between.
        for r in 0..3 {
            assert_eq!(class[r * 8 + 7], 3, "row {r}, column 7");
            assert_eq!(class[r * 8], 3, "row {r}, column 0");
            for x in 2..7 {
                assert_eq!(class[r * 8 + x], 0, "row {r}, column {x}");
            }
        }
        assert_eq!(class[2 * 8 + 1], 5);
        assert_eq!(class[1], 0);
        // An object all the way round has no box.
        let ring: Vec<_> = (0..8).map(|x| (1, x, 6, 1.0)).collect();
        let mut pixels = ring.clone();
        pixels.push((0, 3, 6, 1.0));
        let (class, _) = box_fill(&guided(size, &pixels));
        assert_eq!(class.iter().filter(|&&c| c == 6).count(), 9);
        assert_eq!(column_span([1, 2, 5].into_iter(), 8), Some((1, 5)));
        assert_eq!(column_span([0, 7].into_iter(), 8), Some((7, 2)));
        assert_eq!(column_span([].into_iter(), 8), None);
    }
}
