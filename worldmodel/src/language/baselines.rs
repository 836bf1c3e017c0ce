//! The language layer's baselines (the counterparts of the structure's guidance-only and
//! nearest-neighbour rows, plus the planner's "repeated" observation):
//!
//! - **repeated**: each target view takes the last real viewpoint's view at the same world
//!   heading and elevation (views are world-aligned, so: the same view index);
//! - **guidance only**: the re-projected language guidance; views it does not reach stay
//!   blank;
//! - **nearest guided view**: each view the guidance does not reach takes the bag of the
//!   nearest view it does reach.

use r2r::observation::language::MAX_WORDS;

use super::{view_bag, views_by_distance, VIEW_BAGS};
use crate::cloud::Guidance;

/// The guidance's language layer; blank (all zero) where nothing reached a view.
pub fn guidance_only(g: &Guidance) -> Vec<f32> {
    if g.language.len() == VIEW_BAGS {
        g.language.clone()
    } else {
        vec![0.0; VIEW_BAGS]
    }
}

/// The guidance's language layer with every unguided view filled from its nearest guided
/// view ([`views_by_distance`]); blank when nothing is guided.
pub fn nearest_view_fill(g: &Guidance) -> Vec<f32> {
    let mut out = guidance_only(g);
    let guided = |ix: usize| g.language_coverage.get(ix).is_some_and(|&c| c > 0.0);
    for (ix, others) in views_by_distance().iter().enumerate() {
        if guided(ix) {
            continue;
        }
        if let Some(&src) = others.iter().find(|&&o| guided(o)) {
            let bag = view_bag(&g.language, src);
            if let Some(slot) = out.get_mut(ix * MAX_WORDS..(ix + 1) * MAX_WORDS) {
                if bag.len() == slot.len() {
                    slot.copy_from_slice(bag);
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use r2r::geometry::NUM_VIEWS;
    use r2r::observation::pano::PanoSize;

    #[test]
    fn unguided_views_take_the_nearest_guided_one() {
        let mut g = Guidance::empty(PanoSize::DEFAULT);
        assert!(guidance_only(&g).iter().all(|&x| x == 0.0));
        assert!(nearest_view_fill(&g).iter().all(|&x| x == 0.0));
        g.language = vec![0.0; VIEW_BAGS];
        g.language_coverage = vec![0.0; NUM_VIEWS];
        // View 13 says word 7, view 20 says word 9.
        g.language[13 * MAX_WORDS + 7] = 1.0;
        g.language_coverage[13] = 0.5;
        g.language[20 * MAX_WORDS + 9] = 0.4;
        g.language_coverage[20] = 0.2;
        let only = guidance_only(&g);
        assert_eq!(only[14 * MAX_WORDS + 7], 0.0);
        let nn = nearest_view_fill(&g);
        // 14 is next to 13; 21 next to 20; the guided views keep their own bags.
        assert_eq!(nn[14 * MAX_WORDS + 7], 1.0);
        assert_eq!(nn[21 * MAX_WORDS + 9], 0.4);
        assert_eq!(nn[13 * MAX_WORDS + 9], 0.0);
        assert_eq!(nn[20 * MAX_WORDS + 7], 0.0);
        // Every view is filled.
        for ix in 0..NUM_VIEWS {
            assert!(nn[ix * MAX_WORDS..(ix + 1) * MAX_WORDS]
                .iter()
                .any(|&x| x > 0.0));
        }
    }
}
