//! What an agent sees: semantic panoramas and the 36-view features built from them.
//!
//! RGB and depth images of Matterport3D are licensed, so an observation here is a semantic
//! panorama (per pixel an mpcat40 class, a depth and an object instance) built from the
//! annotated objects around a viewpoint — never from an instruction or a path.
//!
//! - [`pano`]: the equirectangular panorama types and their pixel geometry.
//! - [`annotations`] and [`painting`]: ground-truth panoramas from REVERIE's boxes and the
//!   object map.
//! - [`features`]: the per-view class coverage and depth features.
//! - [`store`]: every viewpoint's ground truth, built in parallel and cached on disk.
//! - [`lexicon`] and [`grounding`]: which object classes instructions mention, and how
//!   much of that the panoramas along a path show.

pub mod annotations;
pub mod features;
pub mod grounding;
pub mod lexicon;
pub mod painting;
pub mod pano;
pub mod store;
