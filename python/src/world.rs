//! `vln_bench.WorldModel`: what the world model imagines at unvisited viewpoints, with the
//! guidance its point cloud re-projects there, as the planner's world-model sources see it.

use std::path::PathBuf;
use std::sync::Arc;

use clap::ValueEnum;
use numpy::ndarray::{Array2, Array3};
use numpy::{PyArray1, PyArray2, PyArray3};
use pyo3::prelude::*;
use r2r::categories::NUM_CLASSES;
use r2r::observation::language::MAX_WORDS;
use worldmodel::WorldModel as Model;

use crate::convert::value_error;
use crate::errors::to_py;
use crate::observations::{Store, StoreHandle};
use harness::planner::sources::{imagine_along, shown_words, Imagination};
use harness::world_eval::world_models::{Checkpoints, WorldModelKind, MODELS};
use harness::world_eval::DEFAULT_VIEW_CHECKPOINT;

/// A world model loaded by name, over the observations of a data directory.
#[pyclass(module = "vln_bench", name = "WorldModel", frozen)]
pub struct WorldModel {
    model: Box<dyn Model + Send>,
    name: String,
    store: Arc<Store>,
}

/// The names `load` takes (`vln-bench worldmodel eval --model`'s), language-only ones left
/// out.
fn names() -> Vec<String> {
    MODELS
        .iter()
        .filter(|m| m.predicts_structure())
        .map(|m| m.name().to_string())
        .collect()
}

#[pymethods]
impl WorldModel {
    /// Loads the world model `name` (`"pathdreamer"`, both stages, the default; the
    /// baselines `"guidance"`, `"nn"`, `"boxes"`; the Structure Generator alone `"sg"`, …:
    /// `WorldModel.names()`) from `models_dir` (default: `VLN_BENCH_MODELS`, else the
    /// checkout's `models/`), over the observations of `data_dir`.
    #[staticmethod]
    #[pyo3(signature = (name = "pathdreamer", models_dir = None, data_dir = None))]
    fn load(
        py: Python<'_>,
        name: &str,
        models_dir: Option<PathBuf>,
        data_dir: Option<PathBuf>,
    ) -> PyResult<Self> {
        let choice = WorldModelKind::from_str(name, true)
            .ok()
            .filter(|m| m.predicts_structure())
            .ok_or_else(|| {
                value_error(format!(
                    "unknown world model {name:?} (expected one of {})",
                    names().join(", ")
                ))
            })?;
        let dir = crate::models_dir(models_dir)?;
        let store = StoreHandle::new(data_dir).get(py)?;
        let model = py
            .detach(|| {
                let views = dir.join(
                    std::path::Path::new(DEFAULT_VIEW_CHECKPOINT)
                        .file_name()
                        .unwrap_or_default(),
                );
                choice.load(&Checkpoints {
                    structure: &dir.join("structure_gen.safetensors"),
                    views: &views,
                })
            })
            .map_err(to_py)?;
        Ok(WorldModel {
            model,
            name: name.to_string(),
            store,
        })
    }

    /// The names `load` takes.
    #[staticmethod]
    #[pyo3(name = "names")]
    fn py_names() -> Vec<String> {
        names()
    }

    /// The model's name.
    #[getter]
    fn name(&self) -> &str {
        &self.name
    }

    /// What the model imagines at `target` of `scan` from the real observations of
    /// `visited` (viewpoint ids, start first): one `Imagination`; with a list of targets,
    /// one per target in turn, each built on the predictions before it (a rollout, as the
    /// planner imagines a candidate's steps).
    fn imagine(
        &self,
        py: Python<'_>,
        scan: &str,
        visited: Vec<String>,
        target: &Bound<'_, PyAny>,
    ) -> PyResult<Py<PyAny>> {
        let one = target.extract::<String>().ok();
        let targets: Vec<String> = match &one {
            Some(t) => vec![t.clone()],
            None => target.extract().map_err(|_| {
                value_error("target must be a viewpoint id or a list of viewpoint ids")
            })?,
        };
        let store = &self.store;
        let model = self.model.as_ref();
        let imagined = py
            .detach(|| -> anyhow::Result<Vec<Imagination>> {
                let (graph, _) = store.node(scan, visited.first().map_or("", String::as_str))?;
                let nodes = |ids: &[String]| -> anyhow::Result<Vec<r2r::Node>> {
                    ids.iter().map(|v| Ok(store.node(scan, v)?.1)).collect()
                };
                imagine_along(
                    model,
                    &store.truth,
                    graph,
                    &nodes(&visited)?,
                    &nodes(&targets)?,
                )
            })
            .map_err(to_py)?;
        let mut out = Vec::with_capacity(imagined.len());
        for (im, t) in imagined.into_iter().zip(targets) {
            out.push(Py::new(
                py,
                Imagined {
                    imagination: im,
                    viewpoint: t,
                    store: Arc::clone(&self.store),
                },
            )?);
        }
        match (one, out.len()) {
            (Some(_), 1) => Ok(out.remove(0).into_any()),
            _ => Ok(pyo3::types::PyList::new(py, out)?.into_any().unbind()),
        }
    }

    fn __repr__(&self) -> String {
        format!("WorldModel({:?})", self.name)
    }
}

/// What a world model imagined at one viewpoint, and the guidance it started from.
#[pyclass(module = "vln_bench", name = "Imagination", frozen)]
pub struct Imagined {
    imagination: Imagination,
    viewpoint: String,
    store: Arc<Store>,
}

fn grid<T: numpy::Element + Copy>(
    py: Python<'_>,
    size: r2r::observation::pano::PanoSize,
    values: Vec<T>,
) -> PyResult<Py<PyArray2<T>>> {
    let a = Array2::from_shape_vec((size.height, size.width), values)
        .map_err(|e| value_error(format!("panorama of the wrong size: {e}")))?;
    Ok(PyArray2::from_owned_array(py, a).unbind())
}

#[pymethods]
impl Imagined {
    /// The viewpoint imagined.
    #[getter]
    fn viewpoint(&self) -> &str {
        &self.viewpoint
    }

    /// The most likely class of each pixel, shape (32, 64), uint8 (what the agents see).
    #[getter]
    fn semantics(&self, py: Python<'_>) -> PyResult<Py<PyArray2<u8>>> {
        let p = self.imagination.prediction.structure.argmax();
        grid(py, p.size, p.class)
    }

    /// Each pixel's class probabilities, shape (32, 64, 41), float32 (0 void, 1–40 mpcat40).
    #[getter]
    fn probs(&self, py: Python<'_>) -> PyResult<Py<PyArray3<f32>>> {
        let s = &self.imagination.prediction.structure;
        let a = Array3::from_shape_vec((s.size.height, s.size.width, NUM_CLASSES), s.probs.clone())
            .map_err(|e| value_error(format!("prediction of the wrong size: {e}")))?;
        Ok(PyArray3::from_owned_array(py, a).unbind())
    }

    /// The predicted depth of each pixel in metres, shape (32, 64), float32.
    #[getter]
    fn depth(&self, py: Python<'_>) -> PyResult<Py<PyArray2<f32>>> {
        let s = &self.imagination.prediction.structure;
        grid(py, s.size, s.depth.clone())
    }

    /// The words the agents are shown of each of the 36 predicted views (its most likely
    /// words); empty lists for a model without a language stage.
    #[getter]
    fn words(&self) -> Vec<Vec<String>> {
        let vocab = self.store.truth.vocab();
        let mut views = vec![Vec::new(); r2r::geometry::NUM_VIEWS];
        for (ix, w) in shown_words(&self.imagination.prediction.language) {
            if let (Some(list), Some(word)) = (views.get_mut(ix), vocab.word(w)) {
                list.push(word.to_string());
            }
        }
        views
    }

    /// Each view's predicted word probabilities over the caption vocabulary, shape
    /// (36, 512), float32; None for a model without a language stage.
    #[getter]
    fn word_probs(&self, py: Python<'_>) -> PyResult<Option<Py<PyArray2<f32>>>> {
        let l = &self.imagination.prediction.language;
        if l.is_empty() {
            return Ok(None);
        }
        let a = Array2::from_shape_vec((l.len() / MAX_WORDS, MAX_WORDS), l.clone())
            .map_err(|e| value_error(format!("language layer of the wrong size: {e}")))?;
        Ok(Some(PyArray2::from_owned_array(py, a).unbind()))
    }

    /// The features the agents and the scorer see of this prediction (as
    /// `Observation.features`, detections blank).
    #[getter]
    fn features<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        PyArray1::from_slice(py, &self.imagination.features)
    }

    /// The guidance the point cloud re-projected here: `semantics` (class per pixel, 0
    /// where nothing is guided), `depth` (metres), `mask` (whether a pixel is guided), and
    /// `word_probs` (36 × 512, what the seen views say of each view).
    #[getter]
    fn guidance<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let g = &self.imagination.guidance;
        let d = pyo3::types::PyDict::new(py);
        d.set_item("semantics", grid(py, g.size, g.class.clone())?)?;
        d.set_item("depth", grid(py, g.size, g.depth.clone())?)?;
        d.set_item("mask", grid(py, g.size, g.mask.clone())?)?;
        if !g.language.is_empty() {
            let a = Array2::from_shape_vec(
                (g.language.len() / MAX_WORDS, MAX_WORDS),
                g.language.clone(),
            )
            .map_err(|e| value_error(format!("guidance of the wrong size: {e}")))?;
            d.set_item("word_probs", PyArray2::from_owned_array(py, a))?;
        }
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!("Imagination(viewpoint={:?})", self.viewpoint)
    }
}
