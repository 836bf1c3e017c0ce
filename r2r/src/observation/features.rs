//! The 36-view observation features that agents and the compatibility model read.
//!
//! Layout: view-major, `FEATURES_PER_VIEW` numbers for each of the 36 discretized views
//! (view `ix` = 12 · elevation index + heading index, as in the simulator):
//!
//! | offset in a view | meaning |
//! |---|---|
//! | `0 .. 40` | coverage of mpcat40 classes 1..=40: the fraction of the view's panorama pixels of that class (for a predicted panorama, the mean probability) |
//! | `40` | mean depth of the annotated (non-void) mass in the view, divided by [`DEPTH_SCALE`]; 0 when the view shows nothing |
//!
//! The same function reads ground-truth, predicted, repeated and blank panoramas (through
//! [`PanoView`]), so every observation source yields features of one kind.

use super::pano::{Frusta, PanoView};
use crate::categories::NUM_CLASSES;
use crate::geometry::NUM_VIEWS;

/// Class-coverage features per view (void is left out: it is one minus the rest).
pub const CLASS_FEATURES: usize = NUM_CLASSES - 1;
/// Numbers per view.
pub const FEATURES_PER_VIEW: usize = CLASS_FEATURES + 1;
/// Numbers per viewpoint.
pub const FEATURE_DIM: usize = NUM_VIEWS * FEATURES_PER_VIEW;
/// Depths are divided by the annotation radius, so they are mostly in 0..1.
pub const DEPTH_SCALE: f32 = 3.0;

/// The observation features of one viewpoint, what every model reads:
/// [`LAYERED_FEATURE_DIM`](super::layered::LAYERED_FEATURE_DIM) numbers (every layer), or
/// [`FEATURE_DIM`] (the structure block alone, from sources that predict only the
/// structure). Shared, because the same viewpoint is read many times.
pub type Features = std::sync::Arc<[f32]>;

/// The features of a panorama; `frusta` must be for the panorama's size (they are rebuilt
/// when it is not).
pub fn view_features<P: PanoView + ?Sized>(pano: &P, frusta: &Frusta) -> Vec<f32> {
    let rebuilt;
    let frusta = if frusta.size() == pano.size() {
        frusta
    } else {
        rebuilt = Frusta::new(pano.size());
        &rebuilt
    };
    let mut out = vec![0.0f32; FEATURE_DIM];
    for (ix, chunk) in out.chunks_exact_mut(FEATURES_PER_VIEW).enumerate() {
        let pixels = frusta.view(ix);
        if pixels.is_empty() {
            continue;
        }
        let mut mass = [0.0f32; NUM_CLASSES];
        let (mut depth_sum, mut depth_mass) = (0.0f32, 0.0f32);
        for fp in pixels {
            let p = fp.pixel as usize;
            pano.add_class_mass(p, &mut mass);
            let (d, m) = pano.depth_and_mass(p);
            depth_sum += d * m;
            depth_mass += m;
        }
        let n = pixels.len() as f32;
        for (slot, m) in chunk.iter_mut().zip(&mass[1..]) {
            *slot = m / n;
        }
        chunk[CLASS_FEATURES] = if depth_mass > 0.0 {
            depth_sum / depth_mass / DEPTH_SCALE
        } else {
            0.0
        };
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observation::pano::{PanoSize, SemanticPano, SoftPano};

    fn one_hot(p: &SemanticPano) -> SoftPano {
        let mut probs = vec![0.0; p.size.pixels() * NUM_CLASSES];
        for (i, &c) in p.class.iter().enumerate() {
            probs[i * NUM_CLASSES + c as usize] = 1.0;
        }
        SoftPano {
            size: p.size,
            probs,
            depth: p.depth.clone(),
        }
    }

    #[test]
    fn hard_and_one_hot_soft_panoramas_give_the_same_features() {
        let size = PanoSize::DEFAULT;
        let frusta = Frusta::new(size);
        let mut p = SemanticPano::blank(size);
        for i in 0..size.pixels() {
            if i % 7 < 3 {
                p.class[i] = (i % 40 + 1) as u8;
                p.depth[i] = (i % 5) as f32 * 0.5 + 0.5;
            }
        }
        let hard = view_features(&p, &frusta);
        let soft = view_features(&one_hot(&p), &frusta);
        assert_eq!(hard.len(), FEATURE_DIM);
        for (a, b) in hard.iter().zip(&soft) {
            assert!((a - b).abs() < 1e-6);
        }
        assert!(hard.iter().any(|&x| x > 0.0));
    }

    #[test]
    fn blank_panorama_has_zero_features_and_a_full_view_has_coverage_one() {
        let size = PanoSize::DEFAULT;
        let frusta = Frusta::new(size);
        let blank = view_features(&SemanticPano::blank(size), &frusta);
        assert!(blank.iter().all(|&x| x == 0.0));
        let mut chairs = SemanticPano::blank(size);
        chairs.class.fill(3);
        chairs.depth.fill(1.5);
        let f = view_features(&chairs, &frusta);
        for view in f.chunks_exact(FEATURES_PER_VIEW) {
            assert!((view[2] - 1.0).abs() < 1e-6, "class 3 is at offset 2");
            assert!((view[CLASS_FEATURES] - 0.5).abs() < 1e-6);
        }
    }
}
