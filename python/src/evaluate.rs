//! `vln_bench.evaluate`: `vln-bench eval` from Python, through the same library function.

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString};
use r2r::episode_file::SplitArg;
use r2r::metrics::{EpisodeMetrics, METRICS};
use r2r::submission::{prediction_file_of, CheckOptions};
use serde_json::Value;

use crate::convert::{is_path, path, to_json};
use crate::errors::to_py as error;

/// Where the predictions come from: a file or run directory, or values given in Python.
enum Source {
    Path(PathBuf),
    Values(Vec<Value>),
}

/// The official R2R metrics of `predictions` on `split`, as `vln-bench eval --format json`
/// prints them.
#[pyfunction]
#[pyo3(signature = (predictions, split = None, data_dir = None, per_episode = false, allow_missing = false, skip_invalid = false))]
pub fn evaluate<'py>(
    py: Python<'py>,
    predictions: &Bound<'py, PyAny>,
    split: Option<&Bound<'py, PyAny>>,
    data_dir: Option<PathBuf>,
    per_episode: bool,
    allow_missing: bool,
    skip_invalid: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let split = match split {
        None => "val_unseen".to_string(),
        Some(s) if s.is_instance_of::<PyString>() => s.extract::<String>()?,
        Some(s) => path(s, "split")?.display().to_string(),
    };
    let source = if is_path(predictions)? {
        Source::Path(path(predictions, "predictions")?)
    } else {
        let items = to_json(predictions)?;
        match items {
            Value::Array(items) => Source::Values(items),
            other => {
                return Err(crate::convert::value_error(format!(
                    "predictions: expected a path or a list of {{\"instr_id\", \"trajectory\"}} dicts, found {}",
                    kind(&other)
                )))
            }
        }
    };
    let options = CheckOptions {
        allow_missing,
        skip_invalid,
    };
    let (summary, rows, note) = py
        .detach(|| run(&source, &split, data_dir.as_deref(), options, per_episode))
        .map_err(error)?;
    if let Some(note) = note {
        let category = py.get_type::<pyo3::exceptions::PyUserWarning>();
        let text = std::ffi::CString::new(note.replace('\0', " "))?;
        PyErr::warn(py, &category, &text, 1)?;
    }
    // Python's json keeps the keys in the printed order.
    let summary = py.import("json")?.call_method1("loads", (summary,))?;
    if !per_episode {
        return Ok(summary);
    }
    let list = PyList::empty(py);
    for (id, m) in rows {
        let row = PyDict::new(py);
        row.set_item("instr_id", id)?;
        for (metric, v) in METRICS.iter().zip(m.values()) {
            row.set_item(metric.key, v)?;
        }
        list.append(row)?;
    }
    Ok(pyo3::types::PyTuple::new(py, [summary, list.into_any()])?.into_any())
}

type Rows = Vec<(String, EpisodeMetrics)>;

/// The summary as `eval` prints it, the rows per episode (when asked for) and the note of
/// what was not scored.
type Scored = (String, Rows, Option<String>);

fn run(
    source: &Source,
    split: &str,
    data_dir: Option<&std::path::Path>,
    options: CheckOptions,
    per_episode: bool,
) -> anyhow::Result<Scored> {
    let data = harness::fetch::data_dir_or_fetch(data_dir)?;
    let split: SplitArg = split.parse()?;
    let (file, label) = match source {
        Source::Path(p) => (harness::evaluation::read_any(p)?, p.clone()),
        Source::Values(items) => (prediction_file_of(items), PathBuf::from("predictions")),
    };
    let (dataset, graphs) = harness::evaluation::load_gold(&data, &split)?;
    if let Source::Path(p) = source {
        // A run directory planned on other episodes is refused, as `eval` refuses it.
        harness::runs::check_run_episodes(p, &dataset)?;
    }
    let evaluation = harness::evaluation::evaluate(&label, &file, &dataset, &graphs, options)?;
    let rows = if per_episode {
        evaluation
            .scored
            .iter()
            .map(|(e, m)| (e.instr_id(), *m))
            .collect()
    } else {
        Vec::new()
    };
    let note = evaluation.note(&label, &dataset);
    let summary = evaluation.to_json(options)?;
    // The split's many small allocations are handed back on another thread, after the
    // caller has its numbers.
    drop(evaluation);
    std::thread::spawn(move || drop((file, dataset, graphs)));
    Ok((summary, rows, note))
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "None",
        Value::Bool(_) => "a bool",
        Value::Number(_) => "a number",
        Value::String(_) => "a str",
        Value::Array(_) => "a list",
        Value::Object(_) => "a dict",
    }
}
