//! The Python package `vln_bench` (this crate is its native module `vln_bench._native`):
//! bindings only. Each function converts its arguments, calls the libraries — the same
//! functions the `vln-bench` binary calls — with the GIL released, and converts back; every
//! error becomes a Python exception with the binary's one-line message.
//!
//! - [`evaluate`]: `vln_bench.evaluate`, the official metrics (`vln-bench eval`).
//! - [`simulator`]: `vln_bench.MatterSim`, upstream MatterSim's navigation API.
//! - [`observations`]: `vln_bench.Observations`, every viewpoint's observation.
//! - [`world`]: `vln_bench.WorldModel`, what the world model imagines.
//! - [`planner`]: `vln_bench.Experiment`, the look-ahead planner with Python plug points,
//!   and `vln_bench.CompatScorer`.

mod convert;
mod errors;
mod evaluate;
mod observations;
mod planner;
mod simulator;
mod world;

use std::path::PathBuf;

use pyo3::prelude::*;

// As in the binary: glibc's per-thread arenas serialise the threads of a parallel
// evaluation on the address-space lock; mimalloc does not (Rust allocations only).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// The models directory: `models_dir`, else `$VLN_BENCH_MODELS`, else the checkout's
/// `models/` this package was built from, else `./models`.
pub fn models_dir(explicit: Option<PathBuf>) -> PyResult<PathBuf> {
    let named = explicit.or_else(|| {
        std::env::var_os("VLN_BENCH_MODELS")
            .filter(|d| !d.is_empty())
            .map(PathBuf::from)
    });
    let dir = named.unwrap_or_else(|| {
        let checkout = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../models"));
        if checkout.is_dir() {
            checkout
        } else {
            PathBuf::from("models")
        }
    });
    if !dir.is_dir() {
        return Err(pyo3::exceptions::PyFileNotFoundError::new_err(format!(
            "model directory {} does not exist (pass models_dir= or set VLN_BENCH_MODELS to the repository's models/)",
            dir.display()
        )));
    }
    Ok(dir)
}

/// The native module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(evaluate::evaluate, m)?)?;
    m.add_class::<simulator::Simulator>()?;
    m.add_class::<simulator::SimState>()?;
    m.add_class::<simulator::ViewPoint>()?;
    m.add_class::<observations::Observations>()?;
    m.add_class::<observations::Observation>()?;
    m.add_class::<world::WorldModel>()?;
    m.add_class::<world::Imagined>()?;
    m.add_class::<planner::Experiment>()?;
    m.add_class::<planner::Candidate>()?;
    m.add_class::<planner::CompatScorer>()?;
    m.add(
        "FEATURE_DIM",
        r2r::observation::layered::LAYERED_FEATURE_DIM,
    )?;
    m.add("STRUCTURE_DIM", r2r::observation::features::FEATURE_DIM)?;
    let layout = pyo3::types::PyDict::new(m.py());
    use r2r::observation::layered::{
        DETECTION_DIM, DETECTION_OFFSET, LANGUAGE_DIM, LANGUAGE_OFFSET, STRUCTURE_OFFSET,
    };
    layout.set_item(
        "structure",
        (STRUCTURE_OFFSET, r2r::observation::features::FEATURE_DIM),
    )?;
    layout.set_item("language", (LANGUAGE_OFFSET, LANGUAGE_DIM))?;
    layout.set_item("detections", (DETECTION_OFFSET, DETECTION_DIM))?;
    m.add("FEATURE_LAYOUT", layout)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
