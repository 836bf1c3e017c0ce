//! The R2R environment: everything a VLN agent's world consists of, without any learning.
//!
//! - [`data_dir`]: where the data lives; [`manifest`]: its files, checksums and upstream URLs.
//! - [`connectivity`] and [`navgraph`]: the Matterport3D navigation graphs.
//! - [`splits`]: the R2R instructions and gold paths; [`episode_file`]: any R2R-format
//!   episode file as a dataset, and what a `--split` flag names; [`r4r`]: R4R built from R2R.
//! - [`boxes`] and [`categories`]: REVERIE's annotated objects and their mpcat40 classes.
//! - [`geometry`]: the simulator's camera conventions.
//! - [`metrics`], [`submission`], [`stats`]: the official metrics, the leaderboard format,
//!   quantiles; [`simulator`]: upstream MatterSim's navigation API, rendering off.
//! - `synthetic` (with the `test-support` feature, or in this crate's tests): a tiny world in
//!   the real file formats, for tests.

pub mod boxes;
pub mod categories;
pub mod connectivity;
pub mod data_dir;
pub mod episode_file;
pub mod error;
pub mod fs;
pub mod geometry;
pub mod manifest;
pub mod metrics;
pub mod navgraph;
pub mod objects;
pub mod observation;
pub mod r4r;
pub mod simulator;
pub mod splits;
pub mod stats;
pub mod submission;
#[cfg(any(test, feature = "test-support"))]
pub mod synthetic;

pub use data_dir::DataDir;
pub use error::{Error, Result};
pub use navgraph::{NavGraph, Node};
pub use splits::{Dataset, Episode, R2rPath, Split};
