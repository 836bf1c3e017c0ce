//! The navigation graphs as the simulator reads them: every entry of a connectivity file
//! (excluded ones too, so that a viewpoint's `ix` is its position in the file), positions in
//! single precision, and the directed reachability of each viewpoint.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

use super::SimError;
use crate::connectivity::parse_connectivity;

/// One scan's graph.
#[derive(Debug)]
pub struct SimScan {
    id: String,
    viewpoints: Vec<String>,
    index: HashMap<String, u32>,
    included: Vec<bool>,
    positions: Vec<[f32; 3]>,
    reachable: Vec<Vec<u32>>,
}

impl SimScan {
    /// Reads `<dir>/<scan>_connectivity.json`.
    pub fn load(dir: &Path, scan: &str) -> Result<Self, SimError> {
        let file = dir.join(format!("{scan}_connectivity.json"));
        let bytes = std::fs::read(&file).map_err(|e| SimError::NavGraph {
            path: file.clone(),
            msg: format!("could not open navigation graph file ({e}), is path valid?"),
            missing: e.kind() == std::io::ErrorKind::NotFound,
        })?;
        let bad = |msg: String| SimError::NavGraph {
            path: file.clone(),
            msg,
            missing: false,
        };
        let raw = parse_connectivity(&bytes).map_err(bad)?;
        let n = raw.len();
        let mut scan_graph = SimScan {
            id: scan.to_string(),
            viewpoints: Vec::with_capacity(n),
            index: HashMap::with_capacity(n),
            included: Vec::with_capacity(n),
            positions: Vec::with_capacity(n),
            reachable: Vec::with_capacity(n),
        };
        for (i, v) in raw.iter().enumerate() {
            let [x, y, z] = match v.pose.as_slice() {
                [_, _, _, x, _, _, _, y, _, _, _, z, ..] if v.pose.len() == 16 => [*x, *y, *z],
                _ => {
                    return Err(bad(format!(
                        "viewpoint {} has a pose of {} numbers, expected 16",
                        v.image_id,
                        v.pose.len()
                    )))
                }
            };
            if v.unobstructed.len() != n {
                return Err(bad(format!(
                    "viewpoint {} has an unobstructed list of {} entries, expected {n}",
                    v.image_id,
                    v.unobstructed.len()
                )));
            }
            // The first of two entries with one id is the one found, as upstream's search
            // from the front finds it.
            let ix = u32::try_from(i).map_err(|_| bad("too many viewpoints".into()))?;
            scan_graph.index.entry(v.image_id.clone()).or_insert(ix);
            scan_graph.viewpoints.push(v.image_id.clone());
            scan_graph.included.push(v.included);
            // Upstream reads the pose as single-precision floats.
            scan_graph.positions.push([x as f32, y as f32, z as f32]);
        }
        for (i, v) in raw.iter().enumerate() {
            let reach = v
                .unobstructed
                .iter()
                .enumerate()
                .filter(|&(j, &u)| j != i && u && scan_graph.included[j])
                .map(|(j, _)| j as u32)
                .collect();
            scan_graph.reachable.push(reach);
        }
        Ok(scan_graph)
    }

    /// The scan id.
    pub fn id(&self) -> &str {
        &self.id
    }

    /// How many entries the connectivity file holds (excluded viewpoints included).
    pub fn len(&self) -> usize {
        self.viewpoints.len()
    }

    /// Whether the file holds no viewpoint.
    pub fn is_empty(&self) -> bool {
        self.viewpoints.is_empty()
    }

    /// The viewpoint id of entry `ix`.
    pub fn viewpoint(&self, ix: u32) -> &str {
        self.viewpoints.get(ix as usize).map_or("", String::as_str)
    }

    /// Whether entry `ix` is an included viewpoint.
    pub fn is_included(&self, ix: u32) -> bool {
        self.included.get(ix as usize).copied().unwrap_or(false)
    }

    /// The entry of a viewpoint id, whether included or not.
    pub fn entry(&self, viewpoint: &str) -> Option<u32> {
        self.index.get(viewpoint).copied()
    }

    /// The position of entry `ix` (metres, single precision as upstream keeps it).
    pub fn position(&self, ix: u32) -> [f32; 3] {
        self.positions.get(ix as usize).copied().unwrap_or([0.0; 3])
    }

    /// The included viewpoints reachable from entry `ix`, in file order.
    pub fn reachable(&self, ix: u32) -> &[u32] {
        self.reachable.get(ix as usize).map_or(&[], Vec::as_slice)
    }
}

/// The graphs of a navigation-graph directory (`scans.txt` and one connectivity file per
/// scan), each scan read the first time it is asked for.
#[derive(Debug)]
pub struct NavGraphs {
    dir: PathBuf,
    scans: Vec<String>,
    loaded: Mutex<HashMap<String, Arc<OnceLock<Arc<SimScan>>>>>,
}

impl NavGraphs {
    /// Opens `dir`, reading its `scans.txt`.
    pub fn open(dir: &Path) -> Result<Self, SimError> {
        let list = dir.join("scans.txt");
        let text = std::fs::read_to_string(&list).map_err(|e| SimError::NavGraph {
            path: list.clone(),
            msg: format!("could not open list of scans ({e}), is path valid?"),
            missing: e.kind() == std::io::ErrorKind::NotFound,
        })?;
        Ok(NavGraphs {
            dir: dir.to_path_buf(),
            scans: text.split_whitespace().map(str::to_string).collect(),
            loaded: Mutex::new(HashMap::new()),
        })
    }

    /// The shared graphs of `dir`: one copy per directory in a process, as every simulator of
    /// a process reads the same files.
    pub fn shared(dir: &Path) -> Result<Arc<Self>, SimError> {
        static OPEN: OnceLock<Mutex<HashMap<PathBuf, Arc<NavGraphs>>>> = OnceLock::new();
        let key = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
        let map = OPEN.get_or_init(|| Mutex::new(HashMap::new()));
        let mut map = map.lock().map_err(|_| SimError::Poisoned)?;
        if let Some(g) = map.get(&key) {
            return Ok(Arc::clone(g));
        }
        let g = Arc::new(NavGraphs::open(dir)?);
        map.insert(key, Arc::clone(&g));
        Ok(g)
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The scans `scans.txt` lists.
    pub fn scans(&self) -> &[String] {
        &self.scans
    }

    /// The graph of `scan`; an error for a scan that `scans.txt` does not list.
    pub fn scan(&self, scan: &str) -> Result<Arc<SimScan>, SimError> {
        if !self.scans.iter().any(|s| s == scan) {
            return Err(SimError::UnknownScan(scan.to_string()));
        }
        let cell = {
            let mut loaded = self.loaded.lock().map_err(|_| SimError::Poisoned)?;
            Arc::clone(loaded.entry(scan.to_string()).or_default())
        };
        if let Some(g) = cell.get() {
            return Ok(Arc::clone(g));
        }
        let g = Arc::new(SimScan::load(&self.dir, scan)?);
        Ok(Arc::clone(cell.get_or_init(|| g)))
    }
}
