//! What an agent sees: the observation of a viewpoint in three layers, and the features
//! models read ([`features`]: [`features::Features`] and the structure block; [`layered`]:
//! one [`layered::Observation`] for every source, all layers; [`fixed`]: fixed observations;
//! [`store`]: every viewpoint's ground truth, cached). RGB and depth images of Matterport3D
//! are licensed, so an observation is what public derivatives say a camera at (scan,
//! viewpoint) sees, never built from an instruction or a path:
//! - **structure**: a semantic panorama (per pixel an mpcat40 class, a depth and an object
//!   instance) from the annotated objects around a viewpoint and the DETR detections whose
//!   class maps to mpcat40 ([`pano`], [`annotations`], [`painting`], [`detections`], [`coco`]);
//! - **language**: the 36 view captions, as text and bags of words ([`langnav`], [`language`]);
//! - **detections**: per view, the DETR detections (class, box, confidence); [`layer_stats`],
//!   [`lexicon`], [`grounding`], [`word_grounding`]: what the layers hold, what instructions name.

pub mod annotations;
pub mod coco;
pub mod detections;
pub mod features;
pub mod fixed;
pub mod grounding;
pub mod langnav;
pub mod language;
pub mod layer_stats;
pub mod layered;
pub mod lexicon;
pub mod painting;
pub mod pano;
pub mod store;
pub mod word_grounding;
