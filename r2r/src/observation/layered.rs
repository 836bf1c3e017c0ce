//! One observation of a viewpoint in all its layers, and the layered features models read.
//!
//! An [`Observation`] is what a camera at a viewpoint sees, whatever produced it: the
//! ground truth, a world model's prediction, the last real observation repeated, or a blank.
//! Each layer may be hard (ground truth), soft (predicted) or blank, and [`features`] turns
//! any mix into the same numbers, so that every observation source is interchangeable.
//!
//! The [`LAYERED_FEATURE_DIM`] numbers are three blocks, each view-major (view `ix` = 12 ·
//! elevation index + heading index, as in the simulator): the structure block at
//! [`STRUCTURE_OFFSET`], the language block at [`LANGUAGE_OFFSET`] and the detection block at
//! [`DETECTION_OFFSET`]. A blank layer gives zeros, so a blank observation has all-zero
//! features.

use super::coco::NUM_COCO;
use super::features::{view_features, FEATURES_PER_VIEW, FEATURE_DIM};
use super::langnav::Detection;
use super::language::{ViewWords, MAX_WORDS};
use super::pano::{Frusta, SemanticPano, SoftPano};
use crate::geometry::NUM_VIEWS;

/// Offset of the structure block (0): per view, [`FEATURES_PER_VIEW`] = 41 numbers, exactly
/// the v1 features of [`super::features`] (class coverage of mpcat40 1..=40, mean depth /
/// 3 m) of the structure layer: models trained on v1 features read this block unchanged.
pub const STRUCTURE_OFFSET: usize = 0;
/// Offset of the language block (1,476): per view, [`MAX_WORDS`] = 512 numbers, word `w` of
/// the caption vocabulary ([`super::language`]): 1 when the view's caption has it (a
/// probability for a prediction); words beyond the vocabulary's size stay 0.
pub const LANGUAGE_OFFSET: usize = STRUCTURE_OFFSET + FEATURE_DIM;
/// Numbers of the language block.
pub const LANGUAGE_DIM: usize = NUM_VIEWS * MAX_WORDS;
/// Offset of the detection block (19,908): per view, [`NUM_COCO`] = 80 numbers, COCO class
/// `k` ([`super::coco::COCO`]): the highest confidence of a detection of that class in the
/// view (a probability for a prediction); 0 when none.
pub const DETECTION_OFFSET: usize = LANGUAGE_OFFSET + LANGUAGE_DIM;
/// Numbers of the detection block.
pub const DETECTION_DIM: usize = NUM_VIEWS * NUM_COCO;
/// Numbers per viewpoint.
pub const LAYERED_FEATURE_DIM: usize = DETECTION_OFFSET + DETECTION_DIM;

/// Whether `n` numbers are one viewpoint's features: the layered features of all layers, or the
/// structure block alone (from sources that predict only the structure; the other layers
/// are then blank).
pub fn is_feature_len(n: usize) -> bool {
    n == LAYERED_FEATURE_DIM || n == FEATURE_DIM
}

/// The structure layer: a semantic panorama.
#[derive(Debug, Clone, Copy)]
pub enum Structure<'a> {
    /// Ground truth (or a repeated one).
    Hard(&'a SemanticPano),
    /// A prediction.
    Soft(&'a SoftPano),
    /// Nothing seen.
    Blank,
}

/// The language layer: per view, a bag of caption words.
#[derive(Debug, Clone, Copy)]
pub enum Language<'a> {
    /// Ground truth: the word ids of each view's caption.
    Words(ViewWords<'a>),
    /// A prediction: `36 x MAX_WORDS` word probabilities, view-major.
    Probs(&'a [f32]),
    /// Nothing seen.
    Blank,
}

/// The detection layer: per view, classes, boxes and confidences.
#[derive(Debug, Clone, Copy)]
pub enum Detections<'a> {
    /// Ground truth: the detections (each names its view).
    Boxes(&'a [Detection]),
    /// A prediction: `36 x NUM_COCO` class probabilities, view-major.
    Probs(&'a [f32]),
    /// Nothing seen.
    Blank,
}

/// An observation of one viewpoint, layer by layer.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// What is where, and how far.
    pub structure: Structure<'a>,
    /// What the views' captions say.
    pub language: Language<'a>,
    /// What the detector found.
    pub detections: Detections<'a>,
}

impl Observation<'_> {
    /// The observation of nothing.
    pub const BLANK: Observation<'static> = Observation {
        structure: Structure::Blank,
        language: Language::Blank,
        detections: Detections::Blank,
    };
}

/// The layered features of an observation ([`LAYERED_FEATURE_DIM`] numbers; layout in the module
/// docs). `frusta` should be for the structure panorama's size (other sizes are handled at
/// some cost).
pub fn features(obs: &Observation<'_>, frusta: &Frusta) -> Vec<f32> {
    let mut out = vec![0.0f32; LAYERED_FEATURE_DIM];
    let structure = match obs.structure {
        Structure::Hard(p) => Some(view_features(p, frusta)),
        Structure::Soft(p) => Some(view_features(p, frusta)),
        Structure::Blank => None,
    };
    if let (Some(s), Some(dst)) = (structure, out.get_mut(STRUCTURE_OFFSET..LANGUAGE_OFFSET)) {
        dst.copy_from_slice(&s);
    }
    fill_language(&obs.language, &mut out[LANGUAGE_OFFSET..DETECTION_OFFSET]);
    fill_detections(&obs.detections, &mut out[DETECTION_OFFSET..]);
    out
}

/// The layered features of an observation whose structure features are already known (`FEATURE_DIM`
/// numbers, e.g. the ground truth's stored ones).
pub fn features_with_structure(structure: &[f32], obs: &Observation<'_>) -> Vec<f32> {
    let mut out = vec![0.0f32; LAYERED_FEATURE_DIM];
    if let Some(dst) =
        out.get_mut(STRUCTURE_OFFSET..STRUCTURE_OFFSET + structure.len().min(FEATURE_DIM))
    {
        let n = dst.len();
        dst.copy_from_slice(&structure[..n]);
    }
    fill_language(&obs.language, &mut out[LANGUAGE_OFFSET..DETECTION_OFFSET]);
    fill_detections(&obs.detections, &mut out[DETECTION_OFFSET..]);
    out
}

fn fill_language(language: &Language<'_>, block: &mut [f32]) {
    match language {
        Language::Words(words) => {
            for (ix, view) in block.chunks_exact_mut(MAX_WORDS).enumerate() {
                for &w in words.view(ix) {
                    if let Some(slot) = view.get_mut(usize::from(w)) {
                        *slot = 1.0;
                    }
                }
            }
        }
        Language::Probs(p) => copy_prefix(p, block),
        Language::Blank => {}
    }
}

fn fill_detections(detections: &Detections<'_>, block: &mut [f32]) {
    match detections {
        Detections::Boxes(boxes) => {
            for d in *boxes {
                let i = usize::from(d.view) * NUM_COCO + usize::from(d.class);
                if let (true, Some(slot)) = (usize::from(d.class) < NUM_COCO, block.get_mut(i)) {
                    *slot = slot.max(d.confidence);
                }
            }
        }
        Detections::Probs(p) => copy_prefix(p, block),
        Detections::Blank => {}
    }
}

/// Copies what fits; a shorter prediction leaves the rest 0.
fn copy_prefix(src: &[f32], dst: &mut [f32]) {
    let n = src.len().min(dst.len());
    dst[..n].copy_from_slice(&src[..n]);
}

/// The structure block of a feature vector, view by view (for models that read v1 layout).
pub fn structure_view(features: &[f32], ix: usize) -> &[f32] {
    let s = STRUCTURE_OFFSET + ix * FEATURES_PER_VIEW;
    features.get(s..s + FEATURES_PER_VIEW).unwrap_or(&[])
}

/// The language block of view `ix` of a feature vector.
pub fn language_view(features: &[f32], ix: usize) -> &[f32] {
    let s = LANGUAGE_OFFSET + ix * MAX_WORDS;
    features.get(s..s + MAX_WORDS).unwrap_or(&[])
}

/// The detection block of view `ix` of a feature vector.
pub fn detection_view(features: &[f32], ix: usize) -> &[f32] {
    let s = DETECTION_OFFSET + ix * NUM_COCO;
    features.get(s..s + NUM_COCO).unwrap_or(&[])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::categories::NUM_CLASSES;
    use crate::observation::language::{CaptionVocab, ScanWords};
    use crate::observation::pano::PanoSize;
    use rayon::prelude::*;

    #[test]
    fn the_layout_constants_add_up() {
        assert_eq!(LANGUAGE_OFFSET, 1_476);
        assert_eq!(DETECTION_OFFSET, 1_476 + 36 * 512);
        assert_eq!(LAYERED_FEATURE_DIM, DETECTION_OFFSET + 36 * 80);
    }

    #[test]
    fn hard_soft_and_blank_layers_fill_their_blocks() {
        let size = PanoSize::DEFAULT;
        let frusta = Frusta::new(size);
        let mut pano = SemanticPano::blank(size);
        pano.class.fill(3);
        pano.depth.fill(1.5);
        let vocab = CaptionVocab::build(["a chair"; 5].par_iter().copied());
        let mut caps = vec![""; NUM_VIEWS];
        caps[4] = "a chair";
        let words = ScanWords::encode(&vocab, caps.iter().copied());
        let chair = crate::observation::coco::coco_id("chair").unwrap();
        let dets = [
            Detection {
                view: 7,
                class: chair,
                bbox: [0.0, 0.0, 10.0, 10.0],
                confidence: 0.6,
            },
            Detection {
                view: 7,
                class: chair,
                bbox: [5.0, 0.0, 10.0, 10.0],
                confidence: 0.8,
            },
        ];
        let gt = Observation {
            structure: Structure::Hard(&pano),
            language: Language::Words(words.viewpoint(0).unwrap()),
            detections: Detections::Boxes(&dets),
        };
        let f = features(&gt, &frusta);
        assert_eq!(f.len(), LAYERED_FEATURE_DIM);
        assert_eq!(&f[..FEATURE_DIM], view_features(&pano, &frusta).as_slice());
        assert_eq!(language_view(&f, 4)[0], 1.0);
        assert_eq!(language_view(&f, 5)[0], 0.0);
        assert_eq!(detection_view(&f, 7)[usize::from(chair)], 0.8);
        assert_eq!(detection_view(&f, 7).iter().sum::<f32>(), 0.8);
        // A soft copy of the same panorama and probabilities give the same numbers.
        let mut probs = vec![0.0; size.pixels() * NUM_CLASSES];
        for p in 0..size.pixels() {
            probs[p * NUM_CLASSES + 3] = 1.0;
        }
        let soft = SoftPano {
            size,
            probs,
            depth: pano.depth.clone(),
        };
        let (lang, det) = (
            f[LANGUAGE_OFFSET..DETECTION_OFFSET].to_vec(),
            f[DETECTION_OFFSET..].to_vec(),
        );
        let predicted = Observation {
            structure: Structure::Soft(&soft),
            language: Language::Probs(&lang),
            detections: Detections::Probs(&det),
        };
        let g = features(&predicted, &frusta);
        assert!(f.iter().zip(&g).all(|(a, b)| (a - b).abs() < 1e-6));
        assert_eq!(features_with_structure(&f[..FEATURE_DIM], &gt), f);
        assert!(features(&Observation::BLANK, &frusta)
            .iter()
            .all(|&x| x == 0.0));
        assert_eq!(structure_view(&f, 0)[2], 1.0);
    }
}
