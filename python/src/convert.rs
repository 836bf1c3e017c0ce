//! Python objects to and from JSON values, and the paths and arrays the package takes.

use std::path::PathBuf;

use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use serde_json::{Map, Number, Value};

/// A Python value (dicts, lists, tuples, strings, numbers — numpy's scalars included —,
/// booleans, None) as JSON; anything else is a `TypeError` naming its type. A float that is
/// not finite becomes the string the JSON readers of predictions recognise and report.
pub fn to_json(v: &Bound<'_, PyAny>) -> PyResult<Value> {
    if v.is_none() {
        return Ok(Value::Null);
    }
    if v.is_instance_of::<PyBool>() {
        return Ok(Value::Bool(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(Value::String(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        if let Ok(i) = v.extract::<i64>() {
            return Ok(Value::Number(i.into()));
        }
        return Ok(float(v.extract::<f64>()?));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(float(v.extract()?));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut map = Map::with_capacity(d.len());
        for (k, item) in d.iter() {
            let key: String = k
                .extract()
                .map_err(|_| PyTypeError::new_err("dictionary keys must be strings"))?;
            map.insert(key, to_json(&item)?);
        }
        return Ok(Value::Object(map));
    }
    if let Ok(l) = v.cast::<PyList>() {
        return l
            .iter()
            .map(|x| to_json(&x))
            .collect::<PyResult<_>>()
            .map(Value::Array);
    }
    if let Ok(t) = v.cast::<PyTuple>() {
        return t
            .iter()
            .map(|x| to_json(&x))
            .collect::<PyResult<_>>()
            .map(Value::Array);
    }
    // numpy scalars and arrays: a scalar has `item()`, an array `tolist()`.
    if v.hasattr("tolist")? {
        return to_json(&v.call_method0("tolist")?);
    }
    if v.hasattr("item")? {
        return to_json(&v.call_method0("item")?);
    }
    Err(PyTypeError::new_err(format!(
        "cannot read a {} as JSON",
        v.get_type().name()?
    )))
}

fn float(x: f64) -> Value {
    Number::from_f64(x).map_or_else(|| r2r::submission::nonfinite_value(x), Value::Number)
}

/// A JSON value as Python objects.
pub fn to_py<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        Value::Number(n) => match (n.as_i64(), n.as_u64()) {
            (Some(i), _) => i.into_pyobject(py)?.into_any(),
            (None, Some(u)) => u.into_pyobject(py)?.into_any(),
            _ => n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any(),
        },
        Value::String(s) => PyString::new(py, s).into_any(),
        Value::Array(a) => {
            let items = a
                .iter()
                .map(|x| to_py(py, x))
                .collect::<PyResult<Vec<_>>>()?;
            PyList::new(py, items)?.into_any()
        }
        Value::Object(m) => {
            let d = PyDict::new(py);
            for (k, x) in m {
                d.set_item(k, to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// A `str` or `os.PathLike` as a path.
pub fn path(v: &Bound<'_, PyAny>, what: &str) -> PyResult<PathBuf> {
    v.extract::<PathBuf>()
        .map_err(|_| PyTypeError::new_err(format!("{what} must be a str or os.PathLike")))
}

/// Whether `v` names a file (a `str` or `os.PathLike`) rather than holding values.
pub fn is_path(v: &Bound<'_, PyAny>) -> PyResult<bool> {
    if v.is_instance_of::<PyString>() {
        return Ok(true);
    }
    let os = v.py().import("os")?;
    v.is_instance(&os.getattr("PathLike")?)
}

/// A sequence argument of the simulator's batched API: a list, tuple or numpy array (not a
/// string) of items of type `T`.
pub fn batch<'py, T: pyo3::conversion::FromPyObjectOwned<'py>>(
    v: &Bound<'py, PyAny>,
    what: &str,
) -> PyResult<Vec<T>> {
    if v.is_instance_of::<PyString>() {
        return Err(PyTypeError::new_err(format!(
            "{what} must be a sequence with one entry per agent, not a string"
        )));
    }
    let seq = if v.hasattr("tolist")? && !v.is_instance_of::<PyList>() {
        v.call_method0("tolist")?
    } else {
        v.clone()
    };
    let mut out = Vec::new();
    for item in seq.try_iter().map_err(|_| {
        PyTypeError::new_err(format!(
            "{what} must be a sequence with one entry per agent"
        ))
    })? {
        let item = item?;
        out.push(item.extract::<T>().map_err(|_| {
            PyTypeError::new_err(format!(
                "{what}: cannot read {} as the expected type",
                item.repr()
                    .map_or_else(|_| "an entry".to_string(), |r| r.to_string())
            ))
        })?);
    }
    Ok(out)
}

/// A value error with `msg`.
pub fn value_error(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}
