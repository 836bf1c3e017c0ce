//! `vln_bench.MatterSim`: upstream MatterSim's Python API over [`r2r::simulator`], plus
//! this project's observations of where each agent stands.

use std::path::PathBuf;
use std::sync::Arc;

use numpy::{PyArray1, PyArrayMethods};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyList;
use r2r::simulator::{AgentState, Location, SimScan, Simulator as Core};

use crate::convert::batch;
use crate::errors::sim_to_py;
use crate::observations::{Observation, StoreHandle};

/// A drop-in for Matterport3DSimulator's `MatterSim.Simulator` with rendering off: the same
/// setters, `initialize`, `newEpisode`, `newRandomEpisode`, `makeAction`, `getState`, with
/// the same semantics to the float (field of view, ordering of `navigableLocations`,
/// heading convention, discretised views, elevation limits, errors).
///
/// Beyond upstream, each state carries this project's observation of where the agent
/// stands (`state.observation`, `state.features`): the semantic panorama, the 36 views'
/// captions and detections, and the features the agents here read. `setDataDir` names the
/// data directory they come from (default: `VLN_BENCH_DATA`, `./data`, the per-user cache).
/// Without `setNavGraphPath`, the graphs are read from `./connectivity` when it exists, and
/// from that data directory's `connectivity/` otherwise.
#[pyclass(module = "vln_bench.MatterSim", name = "Simulator")]
pub struct Simulator {
    core: Core,
    nav_graph_set: bool,
    dataset_path: String,
    data_dir: Option<PathBuf>,
    store: StoreHandle,
}

fn unsigned(v: i64, what: &str) -> PyResult<u64> {
    u64::try_from(v).map_err(|_| {
        PyTypeError::new_err(format!(
            "{what}: incompatible argument {v} (an unsigned integer is expected)"
        ))
    })
}

#[pymethods]
impl Simulator {
    #[new]
    fn new() -> Self {
        Simulator {
            core: Core::new(),
            nav_graph_set: false,
            dataset_path: String::new(),
            data_dir: None,
            store: StoreHandle::default(),
        }
    }

    /// Where upstream reads its skybox images; accepted and unused (nothing is rendered).
    #[pyo3(name = "setDatasetPath")]
    fn set_dataset_path(&mut self, path: PathBuf) {
        if !self.core.is_initialized() {
            self.dataset_path = path.display().to_string();
        }
    }

    /// The directory of `scans.txt` and the `<scan>_connectivity.json` files; ignored after
    /// `initialize`.
    #[pyo3(name = "setNavGraphPath")]
    fn set_nav_graph_path(&mut self, path: PathBuf) {
        if !self.core.is_initialized() {
            self.nav_graph_set = true;
            self.core.configure(|c| c.nav_graph_path = path);
        }
    }

    /// The vln-bench data directory the observations come from (not upstream's): before
    /// the first observation is read.
    #[pyo3(name = "setDataDir")]
    fn set_data_dir(&mut self, path: PathBuf) {
        self.store = StoreHandle::new(Some(path.clone()));
        self.data_dir = Some(path);
    }

    /// Accepted for compatibility; nothing is rendered either way.
    #[pyo3(name = "setRenderingEnabled")]
    fn set_rendering_enabled(&mut self, value: bool) {
        self.core.configure(|c| c.rendering = value);
    }

    /// Image width and height: they set the horizontal field of view (vfov × width /
    /// height) and the shape of the (zero) `rgb` and `depth` images; takes effect at once.
    #[pyo3(name = "setCameraResolution")]
    fn set_camera_resolution(&mut self, width: i64, height: i64) {
        self.core.set_camera_resolution(width, height);
    }

    /// Vertical field of view in radians; takes effect at once.
    #[pyo3(name = "setCameraVFOV")]
    fn set_camera_vfov(&mut self, vfov: f64) {
        self.core.set_camera_vfov(vfov);
    }

    /// Elevation limits of continuous motion; `False` (and no change) unless
    /// −π/2 < min < 0 < max < π/2.
    #[pyo3(name = "setElevationLimits")]
    fn set_elevation_limits(&mut self, min: f64, max: f64) -> bool {
        self.core.set_elevation_limits(min, max)
    }

    /// 30° headings and elevations, with moves by the sign of each delta; before
    /// `initialize`.
    #[pyo3(name = "setDiscretizedViewingAngles")]
    fn set_discretized_viewing_angles(&mut self, value: bool) {
        self.core.configure(|c| c.discretized = value);
    }

    /// Only viewpoints in the horizontal field of view are navigable (the default); before
    /// `initialize`.
    #[pyo3(name = "setRestrictedNavigation")]
    fn set_restricted_navigation(&mut self, value: bool) {
        self.core.configure(|c| c.restricted = value);
    }

    /// Accepted for compatibility (images are never loaded).
    #[pyo3(name = "setPreloadingEnabled")]
    fn set_preloading_enabled(&mut self, value: bool) {
        let _ = value;
    }

    /// Accepted for compatibility (no depth images are rendered).
    #[pyo3(name = "setDepthEnabled")]
    fn set_depth_enabled(&mut self, value: bool) {
        let _ = value;
    }

    /// Agents in the batch; before `initialize`.
    #[pyo3(name = "setBatchSize")]
    fn set_batch_size(&mut self, size: i64) -> PyResult<()> {
        let size = unsigned(size, "setBatchSize")?;
        self.core.configure(|c| c.batch = size as usize);
        Ok(())
    }

    /// Accepted for compatibility (there is no texture cache).
    #[pyo3(name = "setCacheSize")]
    fn set_cache_size(&mut self, size: i64) -> PyResult<()> {
        unsigned(size, "setCacheSize").map(|_| ())
    }

    /// Seed of `newRandomEpisode`'s viewpoints; before `initialize`.
    #[pyo3(name = "setSeed")]
    fn set_seed(&mut self, seed: i64) {
        self.core.configure(|c| c.seed = seed);
    }

    /// Creates the agents and opens the navigation graphs (`newEpisode` calls it when
    /// needed).
    fn initialize(&mut self, py: Python<'_>) -> PyResult<()> {
        self.resolve_nav_graphs(py)?;
        let core = &mut self.core;
        py.detach(|| core.initialize()).map_err(sim_to_py)
    }

    /// Starts an episode for every agent: `scanIds`, `viewpointIds`, and absolute
    /// `headings` and `elevations` in radians (sequences with an entry per agent).
    #[pyo3(name = "newEpisode")]
    fn new_episode(
        &mut self,
        py: Python<'_>,
        scan_ids: &Bound<'_, PyAny>,
        viewpoint_ids: &Bound<'_, PyAny>,
        headings: &Bound<'_, PyAny>,
        elevations: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        self.resolve_nav_graphs(py)?;
        let scans: Vec<String> = batch(scan_ids, "scanIds")?;
        let viewpoints: Vec<String> = batch(viewpoint_ids, "viewpointIds")?;
        let headings: Vec<f64> = batch(headings, "headings")?;
        let elevations: Vec<f64> = batch(elevations, "elevations")?;
        self.core
            .new_episode(&scans, &viewpoints, &headings, &elevations)
            .map_err(sim_to_py)
    }

    /// Starts every agent at a random included viewpoint of its scan (seeded by `setSeed`),
    /// elevation 0, a random heading.
    #[pyo3(name = "newRandomEpisode")]
    fn new_random_episode(&mut self, py: Python<'_>, scan_ids: &Bound<'_, PyAny>) -> PyResult<()> {
        self.resolve_nav_graphs(py)?;
        let scans: Vec<String> = batch(scan_ids, "scanIds")?;
        self.core.new_random_episode(&scans).map_err(sim_to_py)
    }

    /// Moves agent i to `navigableLocations[index[i]]` and turns it by `heading[i]` and
    /// `elevation[i]` radians (by their sign alone, 30°, when discretised).
    #[pyo3(name = "makeAction")]
    fn make_action(
        &mut self,
        index: &Bound<'_, PyAny>,
        heading: &Bound<'_, PyAny>,
        elevation: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        let index: Vec<i64> = batch(index, "index")?;
        let index = index
            .into_iter()
            .map(|i| unsigned(i, "makeAction index"))
            .collect::<PyResult<Vec<u64>>>()?;
        let heading: Vec<f64> = batch(heading, "heading")?;
        let elevation: Vec<f64> = batch(elevation, "elevation")?;
        self.core
            .make_action(&index, &heading, &elevation)
            .map_err(sim_to_py)
    }

    /// One state per agent (a snapshot: later actions do not change it).
    #[pyo3(name = "getState")]
    fn get_state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let settings = self.core.settings();
        let size = (
            settings.height.max(0) as usize,
            settings.width.max(0) as usize,
        );
        let states = self.core.states().iter().map(|s| SimState {
            state: s.clone(),
            image: size,
            store: self.store.clone(),
            location: PyOnceLock::new(),
            navigable: PyOnceLock::new(),
        });
        PyList::new(py, states)
    }

    /// Ends the simulator: settings may change again, the next episode initialises anew.
    fn close(&mut self) {
        self.core.close();
    }

    /// Resets the timers of `timingInfo`.
    #[pyo3(name = "resetTimers")]
    fn reset_timers(&mut self) {
        self.core.reset_timers();
    }

    /// Upstream's timing report (nothing is rendered: those lines are 0).
    #[pyo3(name = "timingInfo")]
    fn timing_info(&self) -> String {
        self.core.timing_info()
    }
}

impl Simulator {
    /// Upstream's default `./connectivity`, or the data directory's graphs when there is no
    /// such folder and no path was set.
    fn resolve_nav_graphs(&mut self, py: Python<'_>) -> PyResult<()> {
        if self.nav_graph_set || self.core.is_initialized() {
            return Ok(());
        }
        if !self.core.nav_graph_path().is_dir() {
            let explicit = self.data_dir.clone();
            let data = py
                .detach(|| harness::fetch::data_dir_or_fetch(explicit.as_deref()))
                .map_err(crate::errors::to_py)?;
            let dir = data.root().join("connectivity");
            self.core.configure(|c| c.nav_graph_path = dir);
        }
        self.nav_graph_set = true;
        Ok(())
    }
}

/// One agent's state: upstream's fields, and this project's observation of where it stands.
#[pyclass(module = "vln_bench.MatterSim", name = "SimState", frozen)]
pub struct SimState {
    state: AgentState,
    image: (usize, usize),
    store: StoreHandle,
    location: PyOnceLock<Option<Py<ViewPoint>>>,
    navigable: PyOnceLock<Py<PyList>>,
}

fn viewpoint(scan: &Arc<SimScan>, l: Location) -> ViewPoint {
    ViewPoint {
        scan: Arc::clone(scan),
        location: l,
    }
}

#[pymethods]
impl SimState {
    /// The scan ("" before the first episode).
    #[getter(scanId)]
    fn scan_id(&self) -> &str {
        self.state.scan_id()
    }

    /// Actions since the episode started.
    #[getter]
    fn step(&self) -> u32 {
        self.state.step
    }

    /// Camera heading, radians clockwise from +y, in [0, 2π).
    #[getter]
    fn heading(&self) -> f64 {
        self.state.heading
    }

    /// Camera elevation, radians up from the horizon.
    #[getter]
    fn elevation(&self) -> f64 {
        self.state.elevation
    }

    /// The discretised view 0–35 (0–11 down, 12–23 horizon, 24–35 up); 0 with continuous
    /// angles.
    #[getter(viewIndex)]
    fn view_index(&self) -> u32 {
        self.state.view_index
    }

    /// Where the agent stands (None before the first episode).
    #[getter]
    fn location(&self, py: Python<'_>) -> PyResult<Option<Py<ViewPoint>>> {
        let cell = self.location.get_or_try_init(py, || -> PyResult<_> {
            match (&self.state.scan, self.state.location) {
                (Some(scan), Some(l)) => Ok(Some(Py::new(py, viewpoint(scan, l))?)),
                _ => Ok(None),
            }
        })?;
        Ok(cell.as_ref().map(|v| v.clone_ref(py)))
    }

    /// Where the agent can move: entry 0 where it stands, then the reachable viewpoints
    /// (those in view when navigation is restricted), nearest the image centre first.
    #[getter(navigableLocations)]
    fn navigable_locations(&self, py: Python<'_>) -> PyResult<Py<PyList>> {
        let list = self.navigable.get_or_try_init(py, || -> PyResult<_> {
            let items: Vec<ViewPoint> = match &self.state.scan {
                Some(scan) => self
                    .state
                    .navigable
                    .iter()
                    .map(|&l| viewpoint(scan, l))
                    .collect(),
                None => Vec::new(),
            };
            Ok(PyList::new(py, items)?.unbind())
        })?;
        Ok(list.clone_ref(py))
    }

    /// A zero image of the camera's size (height, width, 3), uint8: nothing is rendered.
    #[getter]
    fn rgb<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let (h, w) = self.image;
        Ok(PyArray1::<u8>::zeros(py, h * w * 3, false)
            .reshape([h, w, 3])?
            .into_any())
    }

    /// A zero depth image (height, width, 1), uint16: nothing is rendered.
    #[getter]
    fn depth<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let (h, w) = self.image;
        Ok(PyArray1::<u16>::zeros(py, h * w, false)
            .reshape([h, w, 1])?
            .into_any())
    }

    /// This project's observation of where the agent stands (loaded on first use).
    #[getter]
    fn observation(&self, py: Python<'_>) -> PyResult<Observation> {
        let (Some(scan), Some(l)) = (&self.state.scan, self.state.location) else {
            return Err(crate::convert::value_error(
                "no observation before the first episode",
            ));
        };
        self.store.observation(py, scan.id(), scan.viewpoint(l.ix))
    }

    /// The features the agents here read at the agent's viewpoint (`observation.features`).
    #[getter]
    fn features<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.observation(py)?.features(py)
    }

    /// The features view by view, shape (36, 633) (`observation.view_features`).
    #[getter]
    fn view_features<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        Ok(self.observation(py)?.view_features(py)?.into_any())
    }

    fn __repr__(&self) -> String {
        let at = match (&self.state.scan, self.state.location) {
            (Some(scan), Some(l)) => scan.viewpoint(l.ix).to_string(),
            _ => "nowhere".to_string(),
        };
        format!(
            "SimState(scanId={:?}, step={}, location={at}, heading={:.4}, elevation={:.4}, viewIndex={})",
            self.state.scan_id(),
            self.state.step,
            self.state.heading,
            self.state.elevation,
            self.state.view_index
        )
    }
}

/// A viewpoint as the simulator reports it: id, position in the connectivity file, world
/// position and where it lies from the camera.
#[pyclass(module = "vln_bench.MatterSim", name = "ViewPoint", frozen)]
pub struct ViewPoint {
    scan: Arc<SimScan>,
    location: Location,
}

#[pymethods]
impl ViewPoint {
    /// The viewpoint id.
    #[getter(viewpointId)]
    fn viewpoint_id(&self) -> &str {
        self.scan.viewpoint(self.location.ix)
    }

    /// Its position in the scan's connectivity file (excluded entries counted).
    #[getter]
    fn ix(&self) -> u32 {
        self.location.ix
    }

    /// World x in metres (upstream's single precision).
    #[getter]
    fn x(&self) -> f64 {
        f64::from(self.scan.position(self.location.ix)[0])
    }

    /// World y in metres.
    #[getter]
    fn y(&self) -> f64 {
        f64::from(self.scan.position(self.location.ix)[1])
    }

    /// World z in metres.
    #[getter]
    fn z(&self) -> f64 {
        f64::from(self.scan.position(self.location.ix)[2])
    }

    /// Signed angle from the camera heading to the viewpoint, positive to the right.
    #[getter]
    fn rel_heading(&self) -> f64 {
        self.location.rel_heading
    }

    /// The viewpoint's elevation from the camera minus the camera elevation.
    #[getter]
    fn rel_elevation(&self) -> f64 {
        self.location.rel_elevation
    }

    /// Distance in metres.
    #[getter]
    fn rel_distance(&self) -> f64 {
        self.location.rel_distance
    }

    fn __repr__(&self) -> String {
        format!(
            "ViewPoint(viewpointId={:?}, ix={}, rel_heading={:.4}, rel_elevation={:.4}, rel_distance={:.4})",
            self.viewpoint_id(),
            self.location.ix,
            self.location.rel_heading,
            self.location.rel_elevation,
            self.location.rel_distance
        )
    }
}
