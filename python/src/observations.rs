//! `vln_bench.Observations`: this project's observation of any viewpoint — the semantic
//! panorama, the 36 views' captions and detections, and the features the agents read — as
//! numpy arrays and Python lists, each array holding one viewpoint only.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

use numpy::ndarray::Array2;
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use r2r::connectivity::{load_graphs, read_scans};
use r2r::geometry::NUM_VIEWS;
use r2r::observation::coco::{COCO, NUM_COCO};
use r2r::observation::features::FEATURES_PER_VIEW;
use r2r::observation::language::MAX_WORDS;
use r2r::observation::layered::{DETECTION_OFFSET, LANGUAGE_OFFSET, STRUCTURE_OFFSET};
use r2r::observation::store::GroundTruth;
use r2r::{NavGraph, Node};

use crate::convert::value_error;
use crate::errors::to_py;

/// The ground truth of every viewpoint and the graphs that name them.
pub struct Store {
    /// Every layer of every included viewpoint.
    pub truth: GroundTruth,
    /// Every scan's graph, for viewpoint ids.
    pub graphs: BTreeMap<String, NavGraph>,
}

impl Store {
    /// Loads the store of the data directory `dir` (resolved as the command line resolves
    /// `--data-dir`), once per directory in a process.
    pub fn shared(dir: Option<&Path>) -> anyhow::Result<Arc<Store>> {
        static LOADED: OnceLock<Mutex<HashMap<PathBuf, Arc<Store>>>> = OnceLock::new();
        let data = harness::fetch::data_dir_or_fetch(dir)?;
        let key = std::fs::canonicalize(data.root()).unwrap_or_else(|_| data.root().into());
        let map = LOADED.get_or_init(|| Mutex::new(HashMap::new()));
        if let Some(s) = map.lock().ok().and_then(|m| m.get(&key).cloned()) {
            return Ok(s);
        }
        let (truth, graphs) = both(
            || GroundTruth::load_default(&data),
            || load_graphs(&data, &read_scans(&data)?),
        );
        let store = Arc::new(Store {
            truth: truth?,
            graphs: graphs?,
        });
        if let Ok(mut m) = map.lock() {
            m.insert(key, Arc::clone(&store));
        }
        Ok(store)
    }

    /// The node of `viewpoint` in `scan`, or an error naming both.
    pub fn node(&self, scan: &str, viewpoint: &str) -> anyhow::Result<(&NavGraph, Node)> {
        let graph = self
            .graphs
            .get(scan)
            .ok_or_else(|| anyhow::anyhow!("unknown scan {scan:?}"))?;
        let node = graph.node(viewpoint).ok_or_else(|| {
            anyhow::anyhow!("{viewpoint} is not an included viewpoint of scan {scan}")
        })?;
        Ok((graph, node))
    }
}

fn both<A: Send, B: Send>(a: impl FnOnce() -> A + Send, b: impl FnOnce() -> B + Send) -> (A, B) {
    std::thread::scope(|s| {
        let hb = s.spawn(b);
        let ra = a();
        (
            ra,
            hb.join().unwrap_or_else(|e| std::panic::resume_unwind(e)),
        )
    })
}

/// A store loaded on first use, shared by the states of a simulator.
#[derive(Clone, Default)]
pub struct StoreHandle {
    dir: Option<PathBuf>,
    cell: Arc<OnceLock<Arc<Store>>>,
}

impl StoreHandle {
    /// A handle on the data directory `dir` (the default resolution when `None`).
    pub fn new(dir: Option<PathBuf>) -> Self {
        StoreHandle {
            dir,
            cell: Arc::default(),
        }
    }

    /// The store, loaded without the GIL the first time.
    pub fn get(&self, py: Python<'_>) -> PyResult<Arc<Store>> {
        if let Some(s) = self.cell.get() {
            return Ok(Arc::clone(s));
        }
        let dir = self.dir.clone();
        let store = py.detach(|| Store::shared(dir.as_deref())).map_err(to_py)?;
        Ok(Arc::clone(self.cell.get_or_init(|| store)))
    }

    /// The observation at `viewpoint` of `scan`.
    pub fn observation(
        &self,
        py: Python<'_>,
        scan: &str,
        viewpoint: &str,
    ) -> PyResult<Observation> {
        let store = self.get(py)?;
        let node = store.node(scan, viewpoint).map_err(to_py)?.1;
        Ok(Observation {
            store,
            scan: scan.to_string(),
            viewpoint: viewpoint.to_string(),
            node,
        })
    }
}

/// Numbers per view of [`by_view`].
const PER_VIEW: usize = FEATURES_PER_VIEW + MAX_WORDS + NUM_COCO;

/// The block-major features (structure, language and detection blocks, each view-major)
/// regrouped view by view.
fn by_view(f: &[f32]) -> Vec<f32> {
    let blocks = [
        (STRUCTURE_OFFSET, FEATURES_PER_VIEW),
        (LANGUAGE_OFFSET, MAX_WORDS),
        (DETECTION_OFFSET, NUM_COCO),
    ];
    let mut out = Vec::with_capacity(NUM_VIEWS * PER_VIEW);
    for v in 0..NUM_VIEWS {
        for (offset, n) in blocks {
            let start = offset + v * n;
            out.extend_from_slice(f.get(start..start + n).unwrap_or(&[0.0; MAX_WORDS][..n]));
        }
    }
    out
}

/// Every viewpoint's observation, from a data directory.
#[pyclass(module = "vln_bench", name = "Observations", frozen)]
pub struct Observations {
    handle: StoreHandle,
}

#[pymethods]
impl Observations {
    /// Loads (once per process and directory) the observations of `data_dir` (default:
    /// `VLN_BENCH_DATA`, `./data`, the per-user cache).
    #[new]
    #[pyo3(signature = (data_dir = None))]
    fn new(py: Python<'_>, data_dir: Option<PathBuf>) -> PyResult<Self> {
        let handle = StoreHandle::new(data_dir);
        handle.get(py)?;
        Ok(Observations { handle })
    }

    /// The observation at `viewpoint` of `scan`.
    fn at(&self, py: Python<'_>, scan: &str, viewpoint: &str) -> PyResult<Observation> {
        self.handle.observation(py, scan, viewpoint)
    }

    /// The scans, sorted.
    fn scans(&self, py: Python<'_>) -> PyResult<Vec<String>> {
        Ok(self.handle.get(py)?.graphs.keys().cloned().collect())
    }

    /// The included viewpoints of `scan`, in the connectivity file's order.
    fn viewpoints(&self, py: Python<'_>, scan: &str) -> PyResult<Vec<String>> {
        let store = self.handle.get(py)?;
        let g = store
            .graphs
            .get(scan)
            .ok_or_else(|| value_error(format!("unknown scan {scan:?}")))?;
        Ok(g.ids().to_vec())
    }

    /// The mpcat40 class names, index 0 "void".
    #[staticmethod]
    fn class_names(py: Python<'_>, data_dir: Option<PathBuf>) -> PyResult<Vec<String>> {
        let data = py
            .detach(|| harness::fetch::data_dir_or_fetch(data_dir.as_deref()))
            .map_err(to_py)?;
        let cats = r2r::categories::Categories::load(&data).map_err(|e| to_py(e.into()))?;
        Ok((0..=40u8).map(|c| cats.name(c).to_string()).collect())
    }
}

/// What a camera at one viewpoint sees, in this project's layers.
#[pyclass(module = "vln_bench", name = "Observation", frozen)]
pub struct Observation {
    store: Arc<Store>,
    scan: String,
    viewpoint: String,
    node: Node,
}

impl Observation {
    fn pano(&self) -> PyResult<&r2r::observation::pano::SemanticPano> {
        self.store.truth.pano(&self.scan, self.node).ok_or_else(|| {
            value_error(format!(
                "no panorama for {} in {}",
                self.viewpoint, self.scan
            ))
        })
    }
}

fn grid<'py, T: numpy::Element + Copy>(
    py: Python<'py>,
    size: r2r::observation::pano::PanoSize,
    values: &[T],
) -> PyResult<Bound<'py, PyArray2<T>>> {
    let a = Array2::from_shape_vec((size.height, size.width), values.to_vec())
        .map_err(|e| value_error(format!("panorama of the wrong size: {e}")))?;
    Ok(PyArray2::from_owned_array(py, a))
}

#[pymethods]
impl Observation {
    /// The scan.
    #[getter]
    fn scan(&self) -> &str {
        &self.scan
    }

    /// The viewpoint.
    #[getter]
    fn viewpoint(&self) -> &str {
        &self.viewpoint
    }

    /// The semantic panorama: the mpcat40 class of each pixel (0 void), shape (32, 64),
    /// uint8; equirectangular and world-aligned (column c covers heading (c + 0.5)/64 · 2π,
    /// row r elevation π/2 − (r + 0.5)/32 · π).
    #[getter]
    fn semantics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<u8>>> {
        let p = self.pano()?;
        grid(py, p.size, &p.class)
    }

    /// Distance in metres of each pixel's object (0 where void), shape (32, 64), float32.
    #[getter]
    fn depth<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let p = self.pano()?;
        grid(py, p.size, &p.depth)
    }

    /// The building-unique object id of each pixel (0 where void), shape (32, 64), uint16.
    #[getter]
    fn instances<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<u16>>> {
        let p = self.pano()?;
        grid(py, p.size, &p.instance)
    }

    /// The caption of each of the 36 views (view = 12 · elevation index + heading index).
    #[getter]
    fn captions(&self) -> PyResult<Vec<String>> {
        (0..NUM_VIEWS)
            .map(|v| {
                self.store
                    .truth
                    .caption(&self.scan, self.node, v)
                    .map(str::to_string)
                    .ok_or_else(|| value_error(format!("no caption for {}", self.viewpoint)))
            })
            .collect()
    }

    /// The detections of each of the 36 views: a list per view of dicts with the COCO
    /// `class`, the `box` (left, top, right, bottom in the 640×480 view) and `confidence`.
    #[getter]
    fn detections<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let all = self
            .store
            .truth
            .detections(&self.scan, self.node)
            .ok_or_else(|| value_error(format!("no detections for {}", self.viewpoint)))?;
        let views: Vec<Bound<'py, PyList>> = (0..NUM_VIEWS).map(|_| PyList::empty(py)).collect();
        for d in all {
            let Some(list) = views.get(usize::from(d.view)) else {
                continue;
            };
            let item = PyDict::new(py);
            let name = COCO.get(usize::from(d.class)).map_or("unknown", |c| c.name);
            item.set_item("class", name)?;
            item.set_item("box", d.bbox.to_vec())?;
            item.set_item("confidence", d.confidence)?;
            list.append(item)?;
        }
        PyList::new(py, views)
    }

    /// The caption words of each view, as the caption vocabulary reads them.
    #[getter]
    fn words(&self) -> PyResult<Vec<Vec<String>>> {
        let vocab = self.store.truth.vocab();
        let words = self
            .store
            .truth
            .words(&self.scan, self.node)
            .ok_or_else(|| value_error(format!("no captions for {}", self.viewpoint)))?;
        Ok((0..NUM_VIEWS)
            .map(|v| {
                words
                    .view(v)
                    .iter()
                    .filter_map(|&w| vocab.word(w).map(str::to_string))
                    .collect()
            })
            .collect())
    }

    /// The features the agents and the compatibility model read here: `FEATURE_DIM`
    /// float32 numbers, the structure, language and detection blocks
    /// (`vln_bench.FEATURE_LAYOUT`).
    #[getter]
    pub fn features<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let f = self
            .store
            .truth
            .layered_features(&self.scan, self.node)
            .ok_or_else(|| value_error(format!("no features for {}", self.viewpoint)))?;
        Ok(PyArray1::from_vec(py, f).into_any())
    }

    /// The same features view by view, shape (36, 633), float32: for view v, its 41
    /// structure numbers (class coverage of mpcat40 1–40, mean depth / 3 m), its 512 caption
    /// words, its 80 COCO detection confidences — the counterpart of the per-view image
    /// features agents load.
    #[getter]
    pub fn view_features<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let f = self
            .store
            .truth
            .layered_features(&self.scan, self.node)
            .ok_or_else(|| value_error(format!("no features for {}", self.viewpoint)))?;
        let a = Array2::from_shape_vec((NUM_VIEWS, PER_VIEW), by_view(&f))
            .map_err(|e| value_error(format!("features of the wrong size: {e}")))?;
        Ok(PyArray2::from_owned_array(py, a))
    }

    fn __repr__(&self) -> String {
        format!(
            "Observation(scan={:?}, viewpoint={:?})",
            self.scan, self.viewpoint
        )
    }
}
