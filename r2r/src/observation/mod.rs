//! What an agent sees: the observation of a viewpoint in three layers, and the features
//! models read from it.
//!
//! RGB and depth images of Matterport3D are licensed, so an observation here is what public
//! derivatives say a camera at (scan, viewpoint) sees — never built from an instruction or a
//! path:
//! - **structure**: a semantic panorama (per pixel an mpcat40 class, a depth and an object
//!   instance) painted from the annotated objects around a viewpoint and the DETR
//!   detections whose class maps to mpcat40;
//! - **language**: the 36 view captions, as text and as bags of caption words;
//! - **detections**: per view, the DETR detections (class, box, confidence).
//!
//! Modules:
//! - [`pano`]: the equirectangular panorama types and their pixel geometry.
//! - [`annotations`] and [`painting`]: ground-truth panoramas from REVERIE's boxes, the
//!   object map and the placed detections.
//! - [`langnav`], [`coco`] and [`detections`]: LangNav's captions and detections, the COCO
//!   to mpcat40 table, and detections placed in 3D (depth, merging, measurements).
//! - [`language`]: the caption vocabulary and bags of words.
//! - [`layer_stats`]: what the language and detection layers hold, and how well detections
//!   are placed (`vln-bench obs stats`).
//! - [`features`]: the per-view class coverage and depth features (v1, the structure block).
//! - [`v2`]: one [`v2::Observation`] type for every source and the v2 features of all layers.
//! - [`fixed`]: fixed observations (ground truth, one layer of it, or blank) of every
//!   viewpoint, the vocabulary of `--obs` for models evaluated without a world model.
//! - [`store`]: every viewpoint's ground truth, built in parallel and cached on disk.
//! - [`lexicon`], [`grounding`] and [`word_grounding`]: which words and object classes
//!   instructions mention, and how much of that the observations along a path show.

pub mod annotations;
pub mod coco;
pub mod detections;
pub mod features;
pub mod fixed;
pub mod grounding;
pub mod langnav;
pub mod language;
pub mod layer_stats;
pub mod lexicon;
pub mod painting;
pub mod pano;
pub mod store;
pub mod v2;
pub mod word_grounding;
