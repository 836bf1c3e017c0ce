//! The R2R splits: paths, their instructions, and instruction ids.

use std::fmt;
use std::str::FromStr;

use rustc_hash::FxHashMap as HashMap;
use serde::{Deserialize, Serialize};

use crate::data_dir::DataDir;
use crate::episode_file::EpisodeFile;
use crate::error::{Error, Result};

/// One of R2R's four splits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// 61 training scans.
    Train,
    /// Validation on the training scans.
    ValSeen,
    /// Validation on 11 held-out scans.
    ValUnseen,
    /// The leaderboard split: start viewpoints only, no gold paths.
    Test,
}

impl Split {
    /// All splits in their usual order.
    pub const ALL: [Split; 4] = [Split::Train, Split::ValSeen, Split::ValUnseen, Split::Test];

    /// The name used in file names and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::ValSeen => "val_seen",
            Split::ValUnseen => "val_unseen",
            Split::Test => "test",
        }
    }

    /// Whether the split's paths hold the gold trajectory (all but test).
    pub fn has_gold(self) -> bool {
        self != Split::Test
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Split {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Split::ALL
            .into_iter()
            .find(|sp| sp.name() == s)
            .ok_or_else(|| Error::UnknownSplit(s.to_string()))
    }
}

/// One R2R path with its (usually three) instructions, as in `R2R_<split>.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct R2rPath {
    /// The building.
    pub scan: String,
    /// The path's id; instruction `k` of it is `"<path_id>_<k>"`.
    pub path_id: u64,
    /// Viewpoint ids from start to goal (only the start on the test split).
    pub path: Vec<String>,
    /// The agent's heading at the start, radians clockwise from +y.
    pub heading: f64,
    /// Length of the path in metres, where the file gives it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distance: Option<f64>,
    /// The natural-language instructions.
    pub instructions: Vec<String>,
}

impl R2rPath {
    /// The id of instruction `k`.
    pub fn instr_id(&self, k: usize) -> String {
        format!("{}_{}", self.path_id, k)
    }

    /// The start viewpoint.
    pub fn start(&self) -> Option<&str> {
        self.path.first().map(String::as_str)
    }
}

/// A reference to one instruction of a split: the R2R episode that agents are scored on.
#[derive(Debug, Clone, Copy)]
pub struct Episode<'a> {
    /// The path the instruction describes.
    pub path: &'a R2rPath,
    /// Which of its instructions.
    pub k: usize,
}

impl<'a> Episode<'a> {
    /// `"<path_id>_<k>"`.
    pub fn instr_id(&self) -> String {
        self.path.instr_id(self.k)
    }

    /// The instruction text.
    pub fn instruction(&self) -> &'a str {
        self.path
            .instructions
            .get(self.k)
            .map(String::as_str)
            .unwrap_or("")
    }
}

/// A loaded split, or the episodes of an R2R-format file (see [`crate::episode_file`]).
#[derive(Debug, Clone)]
pub struct Dataset {
    /// Which split; for an episode file, the split of its environments (see
    /// [`crate::episode_file::load_episode_file`]). [`Dataset::source`] names the episodes.
    pub split: Split,
    /// Its paths in file order.
    pub paths: Vec<R2rPath>,
    by_instr: HashMap<String, (usize, usize)>,
    /// The episode file the paths came from, if not a built-in split.
    pub(crate) file: Option<EpisodeFile>,
}

impl Dataset {
    /// Loads `R2R_<split>.json` from the data directory.
    pub fn load(data: &DataDir, split: Split) -> Result<Self> {
        let file = data.split_file(split.name());
        let paths: Vec<R2rPath> = data.read_json(&file)?;
        Self::from_paths(split, paths).map_err(|msg| Error::format(&file, msg))
    }

    /// Builds a dataset from paths, checking that every path has a start and instructions
    /// and that path ids are unique.
    pub fn from_paths(split: Split, paths: Vec<R2rPath>) -> std::result::Result<Self, String> {
        let mut by_instr = HashMap::default();
        for (i, p) in paths.iter().enumerate() {
            if p.path.is_empty() {
                return Err(format!("path {} has no viewpoints", p.path_id));
            }
            for k in 0..p.instructions.len() {
                if by_instr.insert(p.instr_id(k), (i, k)).is_some() {
                    return Err(format!("path id {} appears twice", p.path_id));
                }
            }
        }
        Ok(Dataset {
            split,
            paths,
            by_instr,
            file: None,
        })
    }

    /// Every instruction of the split, in file order.
    pub fn episodes(&self) -> impl Iterator<Item = Episode<'_>> {
        self.paths
            .iter()
            .flat_map(|p| (0..p.instructions.len()).map(move |k| Episode { path: p, k }))
    }

    /// Number of instructions.
    pub fn num_instructions(&self) -> usize {
        self.by_instr.len()
    }

    /// The episode with this instruction id.
    pub fn episode(&self, instr_id: &str) -> Option<Episode<'_>> {
        let &(i, k) = self.by_instr.get(instr_id)?;
        Some(Episode {
            path: self.paths.get(i)?,
            k,
        })
    }

    /// The distinct scans, sorted.
    pub fn scans(&self) -> Vec<String> {
        let mut s: Vec<String> = self.paths.iter().map(|p| p.scan.clone()).collect();
        s.sort();
        s.dedup();
        s
    }
}
