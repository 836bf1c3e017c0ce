//! Rust errors as Python exceptions: the same one-line message, the exception a Python
//! programmer expects for it (`FileNotFoundError` for a missing file or directory,
//! `ValueError` for bad input, …), and a plug-in's own exception passed through unchanged.

use std::sync::Mutex;

use pyo3::exceptions::{
    PyFileNotFoundError, PyIndexError, PyOSError, PyRuntimeError, PyValueError,
};
use pyo3::PyErr;
use r2r::simulator::SimError;

/// The Python exception for an error of the libraries.
pub fn to_py(e: anyhow::Error) -> PyErr {
    let line = harness::error_line(&e);
    for cause in e.chain() {
        if let Some(err) = cause.downcast_ref::<r2r::Error>() {
            return match err {
                r2r::Error::MissingDataDir { .. }
                | r2r::Error::MissingDataFile { .. }
                | r2r::Error::NotFound { .. } => PyFileNotFoundError::new_err(line),
                r2r::Error::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
                    PyFileNotFoundError::new_err(line)
                }
                r2r::Error::Io { .. } => PyOSError::new_err(line),
                _ => PyValueError::new_err(line),
            };
        }
        if let Some(err) = cause.downcast_ref::<SimError>() {
            return sim_kind(err, line);
        }
        if let Some(err) = cause.downcast_ref::<std::io::Error>() {
            return match err.kind() {
                std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(line),
                _ => PyOSError::new_err(line),
            };
        }
        if let Some(worldmodel::WorldModelError::Candle(_)) = cause.downcast_ref() {
            return PyRuntimeError::new_err(line);
        }
    }
    PyValueError::new_err(line)
}

/// The exception upstream MatterSim's binding raises for each of its errors.
pub fn sim_to_py(e: SimError) -> PyErr {
    let line = e.to_string();
    sim_kind(&e, line)
}

fn sim_kind(e: &SimError, line: String) -> PyErr {
    match e {
        SimError::UnknownScan(_) | SimError::TooFewEntries { .. } => PyIndexError::new_err(line),
        SimError::UnknownViewpoint { .. }
        | SimError::ExcludedViewpoint { .. }
        | SimError::InvalidAction { .. } => PyValueError::new_err(line),
        // Upstream raises ValueError (std::invalid_argument) for a graph it cannot open.
        SimError::NavGraph { .. } => PyValueError::new_err(line),
        SimError::NotInitialized | SimError::NoIncludedViewpoint(_) | SimError::Poisoned => {
            PyRuntimeError::new_err(line)
        }
    }
}

/// Where a Python plug-in's exception waits while the Rust caller unwinds with an error of
/// its own; the run then raises the original (its type and traceback intact).
#[derive(Default)]
pub struct Raised(Mutex<Option<PyErr>>);

impl Raised {
    /// Keeps `e` (the first one raised) and returns the error the Rust side sees.
    pub fn keep(&self, what: &str, e: PyErr) -> anyhow::Error {
        let text = e.to_string();
        if let Ok(mut slot) = self.0.lock() {
            slot.get_or_insert(e);
        }
        anyhow::anyhow!("{what} raised {text}")
    }

    /// The kept exception, if a plug-in raised one.
    pub fn take(&self) -> Option<PyErr> {
        self.0.lock().ok().and_then(|mut slot| slot.take())
    }
}
