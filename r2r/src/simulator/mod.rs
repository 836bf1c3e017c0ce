//! The Matterport3D simulator's navigation, rendering off: upstream `MatterSim.Simulator`'s
//! batched API (peteanderson80/Matterport3DSimulator), the same semantics to the float —
//! field of view, ordering of navigable locations, heading convention, discretised views,
//! elevation limits, and what an invalid action gives.
//!
//! Positions and directions are single precision, as upstream keeps them (its `glm::vec3`),
//! so relative headings and distances agree with upstream's, not only with the exact
//! geometry. The Python package `vln_bench.MatterSim` is a thin layer over [`Simulator`].

mod random;
mod scans;

use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

pub use random::MinStd;
pub use scans::{NavGraphs, SimScan};

/// Upstream's 12 headings of discretised views, 30° apart.
const HEADING_COUNT: i64 = 12;
/// Upstream's elevation step of discretised views, 30°.
const ELEVATION_STEP: f64 = PI / 6.0;

/// What the simulator refuses, each naming the offending thing; the Python layer raises
/// the exception upstream's binding raises for it.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A scan the navigation graph directory does not list (Python: `IndexError`).
    #[error("MatterSim: unknown scan {0:?} (not in the scans.txt of the navigation graphs)")]
    UnknownScan(String),
    /// A viewpoint id that is not in its scan (Python: `ValueError`).
    #[error(
        "MatterSim: Could not find viewpointId: {viewpoint}, is viewpoint id valid? (scan {scan})"
    )]
    UnknownViewpoint {
        /// The scan.
        scan: String,
        /// The viewpoint id.
        viewpoint: String,
    },
    /// A viewpoint the connectivity excludes (Python: `ValueError`).
    #[error("MatterSim: ViewpointId: {viewpoint}, is excluded from the connectivity graph. (scan {scan})")]
    ExcludedViewpoint {
        /// The scan.
        scan: String,
        /// The viewpoint id.
        viewpoint: String,
    },
    /// An action index past the agent's navigable locations (Python: `ValueError`).
    #[error("MatterSim: Invalid action index: {index} in environment {agent} of {batch}")]
    InvalidAction {
        /// The index given.
        index: u64,
        /// The agent.
        agent: usize,
        /// The batch size.
        batch: usize,
    },
    /// A batched argument with fewer entries than agents (Python: `IndexError`).
    #[error("MatterSim: {what} has {got} entries for a batch of {batch}")]
    TooFewEntries {
        /// The argument.
        what: &'static str,
        /// How many it has.
        got: usize,
        /// The batch size.
        batch: usize,
    },
    /// `makeAction` before any episode was started (Python: `RuntimeError`).
    #[error("MatterSim: newEpisode must be called before makeAction")]
    NotInitialized,
    /// A scan whose every viewpoint is excluded (Python: `RuntimeError`).
    #[error("MatterSim: ScanId: {0} has no included viewpoints!")]
    NoIncludedViewpoint(String),
    /// A navigation graph file that cannot be read or parsed (Python: `ValueError`, as
    /// upstream raises for it).
    #[error("MatterSim: {}: {msg}", path.display())]
    NavGraph {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
        /// Whether the file does not exist.
        missing: bool,
    },
    /// A lock was poisoned by a panic elsewhere.
    #[error("MatterSim: an internal lock was poisoned")]
    Poisoned,
}

/// A viewpoint as the simulator reports it: where, and how it lies from the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Location {
    /// Its position in the scan's connectivity file (excluded entries counted).
    pub ix: u32,
    /// Signed angle from the camera heading to its horizontal bearing, positive to the
    /// right, in [-π, π].
    pub rel_heading: f64,
    /// Its elevation angle from the camera minus the camera elevation.
    pub rel_elevation: f64,
    /// Straight-line distance in metres.
    pub rel_distance: f64,
}

impl Location {
    /// Where the agent stands: all relative values 0.
    fn here(ix: u32) -> Self {
        Location {
            ix,
            rel_heading: 0.0,
            rel_elevation: 0.0,
            rel_distance: 0.0,
        }
    }

    /// The angular distance from the centre of the image that orders navigable locations.
    fn angle(&self) -> f64 {
        (self.rel_heading * self.rel_heading + self.rel_elevation * self.rel_elevation).sqrt()
    }
}

/// One agent of the batch.
#[derive(Debug, Clone, Default)]
pub struct AgentState {
    /// The scan's graph (none before the first episode).
    pub scan: Option<Arc<SimScan>>,
    /// Actions since the episode started.
    pub step: u32,
    /// Where it stands (none before the first episode).
    pub location: Option<Location>,
    /// Camera heading, radians clockwise from +y, in [0, 2π).
    pub heading: f64,
    /// Camera elevation, radians up from the horizon.
    pub elevation: f64,
    /// The discretised view, 0–35 (0–11 down, 12–23 horizon, 24–35 up); stays 0 with
    /// continuous angles.
    pub view_index: u32,
    /// Where it can move: first where it stands, then the reachable viewpoints (in the
    /// field of view when navigation is restricted), nearest the image centre first.
    pub navigable: Vec<Location>,
}

impl AgentState {
    /// The scan id ("" before the first episode).
    pub fn scan_id(&self) -> &str {
        self.scan.as_deref().map_or("", SimScan::id)
    }
}

/// The simulator's settings, with upstream's defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSettings {
    /// Image width in pixels (it enters the horizontal field of view).
    pub width: i64,
    /// Image height in pixels.
    pub height: i64,
    /// Vertical field of view, radians.
    pub vfov: f64,
    /// Lowest elevation with continuous angles.
    pub min_elevation: f64,
    /// Highest elevation with continuous angles.
    pub max_elevation: f64,
    /// 30° headings and elevations, moves by sign.
    pub discretized: bool,
    /// Only viewpoints in the horizontal field of view are navigable.
    pub restricted: bool,
    /// Agents in the batch.
    pub batch: usize,
    /// Seed of the random starting viewpoints.
    pub seed: i64,
    /// The directory holding `scans.txt` and the connectivity files.
    pub nav_graph_path: PathBuf,
    /// Whether images would be rendered (accepted; nothing is rendered here).
    pub rendering: bool,
}

impl Default for SimSettings {
    fn default() -> Self {
        SimSettings {
            width: 320,
            height: 240,
            vfov: 0.8,
            min_elevation: -0.94,
            max_elevation: 0.94,
            discretized: false,
            restricted: true,
            batch: 1,
            seed: 1,
            nav_graph_path: PathBuf::from("./connectivity"),
            rendering: true,
        }
    }
}

/// Upstream's `Simulator` with rendering off.
#[derive(Debug, Default)]
pub struct Simulator {
    settings: SimSettings,
    initialized: bool,
    graphs: Option<Arc<NavGraphs>>,
    states: Vec<AgentState>,
    rng: Option<MinStd>,
    process_time: Duration,
    frames: u64,
}

impl Simulator {
    /// A simulator with upstream's defaults, not yet initialised.
    pub fn new() -> Self {
        Simulator::default()
    }

    /// The settings.
    pub fn settings(&self) -> &SimSettings {
        &self.settings
    }

    /// Whether [`initialize`](Self::initialize) has run (and [`close`](Self::close) not).
    pub fn is_initialized(&self) -> bool {
        self.initialized
    }

    /// Changes the settings that upstream lets change only before initialisation; after it
    /// the change is ignored, as upstream ignores it.
    pub fn configure(&mut self, change: impl FnOnce(&mut SimSettings)) {
        if !self.initialized {
            change(&mut self.settings);
        }
    }

    /// Image size; takes effect at once (it enters the field of view).
    pub fn set_camera_resolution(&mut self, width: i64, height: i64) {
        self.settings.width = width;
        self.settings.height = height;
    }

    /// Vertical field of view; takes effect at once.
    pub fn set_camera_vfov(&mut self, vfov: f64) {
        self.settings.vfov = vfov;
    }

    /// Elevation limits of continuous angles: accepted only when −π/2 < min < 0 < max <
    /// π/2, otherwise nothing changes and `false` is returned.
    pub fn set_elevation_limits(&mut self, min: f64, max: f64) -> bool {
        if min < 0.0 && min > -FRAC_PI_2 && max > 0.0 && max < FRAC_PI_2 {
            self.settings.min_elevation = min;
            self.settings.max_elevation = max;
            true
        } else {
            false
        }
    }

    /// Creates the batch's agents. The navigation graphs are opened by the first episode,
    /// as upstream opens them (so a bad path fails there).
    pub fn initialize(&mut self) -> Result<(), SimError> {
        if self.initialized {
            return Ok(());
        }
        self.states = vec![AgentState::default(); self.settings.batch];
        self.rng = Some(MinStd::new(self.settings.seed));
        self.initialized = true;
        Ok(())
    }

    /// The navigation graphs, opened on first use.
    pub fn graphs(&mut self) -> Result<Arc<NavGraphs>, SimError> {
        if let Some(g) = &self.graphs {
            return Ok(Arc::clone(g));
        }
        let g = NavGraphs::shared(&self.settings.nav_graph_path)?;
        self.graphs = Some(Arc::clone(&g));
        Ok(g)
    }

    /// The directory of the navigation graphs.
    pub fn nav_graph_path(&self) -> &Path {
        &self.settings.nav_graph_path
    }

    /// Starts an episode for every agent: scan, viewpoint, and absolute heading and
    /// elevation (snapped when discretised, elevation clamped otherwise). Entries past the
    /// batch size are ignored.
    pub fn new_episode<S: AsRef<str>, V: AsRef<str>>(
        &mut self,
        scans: &[S],
        viewpoints: &[V],
        headings: &[f64],
        elevations: &[f64],
    ) -> Result<(), SimError> {
        let start = Instant::now();
        self.initialize()?;
        let batch = self.states.len();
        need("scanIds", scans.len(), batch)?;
        need("viewpointIds", viewpoints.len(), batch)?;
        need("headings", headings.len(), batch)?;
        need("elevations", elevations.len(), batch)?;
        let graphs = self.graphs()?;
        let mut placed = Vec::with_capacity(batch);
        for (scan, viewpoint) in scans.iter().zip(viewpoints).take(batch) {
            let (scan, viewpoint) = (scan.as_ref(), viewpoint.as_ref());
            let g = graphs.scan(scan)?;
            let ix = g
                .entry(viewpoint)
                .ok_or_else(|| SimError::UnknownViewpoint {
                    scan: scan.to_string(),
                    viewpoint: viewpoint.to_string(),
                })?;
            if !g.is_included(ix) {
                return Err(SimError::ExcludedViewpoint {
                    scan: scan.to_string(),
                    viewpoint: viewpoint.to_string(),
                });
            }
            placed.push((g, ix));
        }
        for (i, (state, (g, ix))) in self.states.iter_mut().zip(placed).enumerate() {
            state.scan = Some(g);
            state.step = 0;
            state.location = Some(Location::here(ix));
            set_angles(&self.settings, state, headings[i], elevations[i]);
            populate(&self.settings, state);
        }
        self.frames += batch as u64;
        self.process_time += start.elapsed();
        Ok(())
    }

    /// Starts every agent at a random included viewpoint of its scan, elevation 0 and a
    /// random heading, drawn as upstream draws them: the viewpoints from the seeded engine
    /// (a uniform entry of the file, then the next included one), the headings from a fresh
    /// default engine on every call.
    pub fn new_random_episode<S: AsRef<str>>(&mut self, scans: &[S]) -> Result<(), SimError> {
        self.initialize()?;
        let batch = self.states.len();
        need("scanIds", scans.len(), batch)?;
        let graphs = self.graphs()?;
        let mut viewpoints = Vec::with_capacity(scans.len());
        let mut headings = Vec::with_capacity(scans.len());
        let mut heading_rng = MinStd::new(1);
        for scan in scans {
            let g = graphs.scan(scan.as_ref())?;
            let rng = self.rng.get_or_insert_with(|| MinStd::new(1));
            let start = rng.below(g.len() as u64) as u32;
            let mut ix = start;
            while !g.is_included(ix) {
                ix = if ix as usize + 1 >= g.len() {
                    0
                } else {
                    ix + 1
                };
                if ix == start {
                    return Err(SimError::NoIncludedViewpoint(g.id().to_string()));
                }
            }
            viewpoints.push(g.viewpoint(ix).to_string());
            headings.push(heading_rng.canonical() * TAU);
        }
        let elevations = vec![0.0; scans.len()];
        self.new_episode(scans, &viewpoints, &headings, &elevations)
    }

    /// Moves every agent to `index` of its navigable locations and turns it by the deltas
    /// (by their sign alone when discretised); `step` counts every call.
    pub fn make_action(
        &mut self,
        index: &[u64],
        heading_deltas: &[f64],
        elevation_deltas: &[f64],
    ) -> Result<(), SimError> {
        let start = Instant::now();
        if !self.initialized {
            return Err(SimError::NotInitialized);
        }
        let batch = self.states.len();
        need("index", index.len(), batch)?;
        need("heading", heading_deltas.len(), batch)?;
        need("elevation", elevation_deltas.len(), batch)?;
        // Every index is checked before any agent moves.
        for (agent, (state, &k)) in self.states.iter().zip(index).enumerate() {
            if k >= state.navigable.len() as u64 {
                return Err(SimError::InvalidAction {
                    index: k,
                    agent,
                    batch,
                });
            }
        }
        let step = |d: f64, by: f64| {
            if d > 0.0 {
                by
            } else if d < 0.0 {
                -by
            } else {
                0.0
            }
        };
        for (i, state) in self.states.iter_mut().enumerate() {
            if let Some(&target) = state.navigable.get(index[i] as usize) {
                state.location = Some(Location::here(target.ix));
            }
            state.step += 1;
            let (mut dh, mut de) = (heading_deltas[i], elevation_deltas[i]);
            if self.settings.discretized {
                dh = step(dh, TAU / HEADING_COUNT as f64);
                de = step(de, ELEVATION_STEP);
            }
            let (h, e) = (state.heading + dh, state.elevation + de);
            set_angles(&self.settings, state, h, e);
            populate(&self.settings, state);
        }
        self.frames += batch as u64;
        self.process_time += start.elapsed();
        Ok(())
    }

    /// The agents' states.
    pub fn states(&self) -> &[AgentState] {
        &self.states
    }

    /// Ends initialisation: settings can change again, a later episode initialises anew.
    pub fn close(&mut self) {
        self.initialized = false;
        self.states.clear();
        self.graphs = None;
    }

    /// Resets the timers of [`timing_info`](Self::timing_info).
    pub fn reset_timers(&mut self) {
        self.process_time = Duration::ZERO;
    }

    /// Upstream's timing report; nothing is rendered or loaded here, so those lines are 0.
    pub fn timing_info(&self) -> String {
        let ms = self.process_time.as_secs_f64() * 1e3;
        let f = self.frames as f64;
        let rate = |t: f64| if t > 0.0 { f / t * 1000.0 } else { 0.0 };
        format!(
            "Preloading images: 0 minutes\nRendered 0 frames\nWall time: {ms} ms, ({} fps)\n\
             Process time: {ms} ms, ({} fps)\n\tImage loading: 0 ms\n\tRendering: 0 ms\n\
             \tReading rendered image: 0 ms\n",
            rate(ms),
            rate(ms)
        )
    }
}

fn need(what: &'static str, got: usize, batch: usize) -> Result<(), SimError> {
    if got < batch {
        return Err(SimError::TooFewEntries { what, got, batch });
    }
    Ok(())
}

/// Upstream's `setHeadingElevation` for one agent.
fn set_angles(settings: &SimSettings, state: &mut AgentState, heading: f64, elevation: f64) {
    let mut h = heading % TAU;
    while h < 0.0 {
        h += TAU;
    }
    if settings.discretized {
        let increment = TAU / HEADING_COUNT as f64;
        // C's lround: halves away from zero, as f64::round.
        let mut k = (h / increment).round() as i64;
        if k == HEADING_COUNT {
            k = 0;
        }
        state.heading = k as f64 * increment;
        let (e, level) = if elevation < -ELEVATION_STEP / 2.0 {
            (-ELEVATION_STEP, 0)
        } else if elevation > ELEVATION_STEP / 2.0 {
            (ELEVATION_STEP, 2)
        } else {
            (0.0, 1)
        };
        state.elevation = e;
        state.view_index = (k + level * HEADING_COUNT) as u32;
    } else {
        state.heading = h;
        // std::max(std::min(e, max), min), which keeps a NaN (f64::min would not).
        let e = if settings.max_elevation < elevation {
            settings.max_elevation
        } else {
            elevation
        };
        state.elevation = if e < settings.min_elevation {
            settings.min_elevation
        } else {
            e
        };
    }
}

/// Upstream's `populateNavigable` for one agent, in its single precision: the current
/// location, then each reachable viewpoint whose horizontal direction is within the
/// horizontal field of view (upstream's linear `vfov · width / height`, inclusive), sorted by
/// angular distance from the image centre (ties in file order).
fn populate(settings: &SimSettings, state: &mut AgentState) {
    let (Some(g), Some(here)) = (state.scan.as_deref(), state.location) else {
        state.navigable.clear();
        return;
    };
    let adjusted = FRAC_PI_2 - state.heading;
    let camera = [adjusted.cos() as f32, adjusted.sin() as f32];
    let cos_half_hfov =
        (settings.vfov * settings.width as f64 / settings.height as f64 / 2.0).cos();
    let origin = g.position(here.ix);
    state.navigable.clear();
    state.navigable.push(Location::here(here.ix));
    for &j in g.reachable(here.ix) {
        let p = g.position(j);
        let d = [p[0] - origin[0], p[1] - origin[1], p[2] - origin[2]];
        let rel_distance = f64::from(length3(d));
        let flat = [d[0], d[1], 0.0];
        let rel_elevation = f64::from(d[2]).atan2(f64::from(length3(flat))) - state.elevation;
        let n = normalize3(flat);
        let cos_angle = f64::from(n[0] * camera[0] + n[1] * camera[1] + n[2] * 0.0);
        // Upstream's inclusive test; NaN (no horizontal offset) never passes it.
        let in_view = cos_angle >= cos_half_hfov;
        if settings.restricted && !in_view {
            continue;
        }
        let cross = d[0] * camera[1] - d[1] * camera[0];
        let dot = d[0] * camera[0] + d[1] * camera[1];
        state.navigable.push(Location {
            ix: j,
            // Upstream's atan2 of two floats is the single-precision one.
            rel_heading: f64::from(cross.atan2(dot)),
            rel_elevation,
            rel_distance,
        });
    }
    // Stable: equal angles keep file order. The current location (angle 0) stays first.
    state.navigable[1..].sort_by(|a, b| a.angle().total_cmp(&b.angle()));
}

/// glm's `length` of a single-precision vector.
fn length3(v: [f32; 3]) -> f32 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// glm's `normalize`: the vector times the inverse of its length (NaN for a zero vector, so
/// that a neighbour straight above or below never passes the field-of-view test).
fn normalize3(v: [f32; 3]) -> [f32; 3] {
    let inv = 1.0 / length3(v);
    [v[0] * inv, v[1] * inv, v[2] * inv]
}

#[cfg(test)]
mod tests;
