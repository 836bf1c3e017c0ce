//! The language layer in the world model: what the View Generator predicts, the baselines it
//! is measured against, and how predictions are scored.
//!
//! A viewpoint's language layer is one bag of caption words per view
//! (`r2r::observation::language`): [`VIEW_BAGS`] numbers, view-major, 1 where a view's
//! caption has the word (ground truth) or a probability (prediction) — the same layout as
//! the language block of the observation features, so a prediction is an observation.
//!
//! - [`baselines`]: repeated, guidance only, nearest guided view; [`bounds`]: what copying a
//!   whole real caption of the context can reach at most.
//! - [`metrics`]: caption-word F1 against the real caption, and retrieval of the real view
//!   among every view of the scan; [`eval`]: rollouts along paths with both stages, per step.

pub mod baselines;
pub mod bounds;
pub mod eval;
pub mod metrics;

use r2r::geometry::{self, NUM_VIEWS};
use r2r::observation::language::{ViewWords, MAX_WORDS};

/// Numbers in a viewpoint's language layer: one bag of [`MAX_WORDS`] per view.
pub const VIEW_BAGS: usize = NUM_VIEWS * MAX_WORDS;

/// The dense language layer of a viewpoint's caption words.
pub fn dense(words: &ViewWords<'_>) -> Vec<f32> {
    let mut out = vec![0.0f32; VIEW_BAGS];
    for ix in 0..NUM_VIEWS {
        for &w in words.view(ix) {
            if let Some(slot) = out.get_mut(ix * MAX_WORDS + usize::from(w)) {
                *slot = 1.0;
            }
        }
    }
    out
}

/// The bag of view `ix` of a language layer (empty outside it).
pub fn view_bag(layer: &[f32], ix: usize) -> &[f32] {
    layer
        .get(ix * MAX_WORDS..(ix + 1) * MAX_WORDS)
        .unwrap_or(&[])
}

/// For each view, the other views from the nearest to the farthest (angle between the
/// views' centres; ties to the lower index).
/// Computed once: the planner asks for it at every imagined viewpoint.
pub fn views_by_distance() -> &'static [Vec<usize>] {
    static ORDER: std::sync::OnceLock<Vec<Vec<usize>>> = std::sync::OnceLock::new();
    ORDER.get_or_init(|| {
        let dirs: Vec<_> = (0..NUM_VIEWS)
            .map(|ix| geometry::direction(geometry::view_heading(ix), geometry::view_elevation(ix)))
            .collect();
        (0..NUM_VIEWS)
            .map(|a| {
                let mut others: Vec<usize> = (0..NUM_VIEWS).filter(|&b| b != a).collect();
                // Larger dot product = smaller angle; the sort is stable, so ties keep index
                // order.
                others.sort_by(|&x, &y| dirs[a].dot(&dirs[y]).total_cmp(&dirs[a].dot(&dirs[x])));
                others
            })
            .collect()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nearest_views_are_the_horizontal_and_vertical_neighbours() {
        let order = views_by_distance();
        // View 13 (heading 30°, horizon): 12 and 14 at 30°, then 1 and 25 straight below
        // and above (30° too, but higher indices come after 12 and 14 only by angle ties).
        let first4: Vec<usize> = order[13][..4].to_vec();
        for v in [12, 14, 1, 25] {
            assert!(first4.contains(&v), "{first4:?}");
        }
        // The wrap: view 12 (heading 0) is next to view 23 (heading 330°).
        assert!(order[12][..4].contains(&23), "{:?}", &order[12][..4]);
        assert_eq!(order.len(), NUM_VIEWS);
        assert!(order.iter().all(|o| o.len() == NUM_VIEWS - 1));
    }
}
