//! Any R2R-format episode file as a dataset, and what a `--split` flag names.
//!
//! A `--split` value that is one of R2R's split names (`train`, `val_seen`, `val_unseen`,
//! `test`) is that split; any other value is the path of an episode file in R2R's format (a
//! JSON list of `{"scan", "path_id", "path", "heading", "instructions"}` objects, `distance`
//! optional, other keys ignored, so R4R files and re-annotated variants read as they are). A
//! file named like a split is given with a directory: `--split ./train`. [`SplitArg`] is that
//! value; [`SplitArg::load`] turns it into a [`Dataset`] and the graphs of its scans. The
//! built-in splits are pinned by the data manifest; a file is anyone's, so it is checked entry
//! by entry before anything uses it ([`load_episode_file`]: the first failing entry is a
//! one-line error naming its index and `path_id`), and its sha256 ([`EpisodeFile`]) is what a
//! run records, through [`SplitSource`], so that resuming with a changed file can be refused.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use rustc_hash::{FxHashMap as HashMap, FxHashSet as HashSet};
use serde::{Deserialize, Serialize};

use crate::connectivity::{load_graphs, read_scans};
use crate::data_dir::DataDir;
use crate::error::{Error, Result};
use crate::manifest::sha256_bytes;
use crate::navgraph::NavGraph;
use crate::splits::{Dataset, R2rPath, Split};

/// What a `--split` flag names: one of R2R's splits or an R2R-format episode file.
///
/// Parsing never guesses between the two: a split name is the split, anything else must be
/// an existing file (so a mistyped split name is an error, not a missing file later).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SplitArg {
    /// A built-in split.
    Split(Split),
    /// An episode file in R2R's format.
    File(PathBuf),
}

impl FromStr for SplitArg {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        if let Ok(split) = s.parse::<Split>() {
            return Ok(SplitArg::Split(split));
        }
        let path = PathBuf::from(s);
        if path.is_file() {
            Ok(SplitArg::File(path))
        } else {
            Err(Error::UnknownSplitOrFile(s.to_string()))
        }
    }
}

impl fmt::Display for SplitArg {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SplitArg::Split(split) => write!(f, "{split}"),
            SplitArg::File(path) => write!(f, "{}", path.display()),
        }
    }
}

impl From<Split> for SplitArg {
    fn from(split: Split) -> Self {
        SplitArg::Split(split)
    }
}

impl SplitArg {
    /// Whether the episodes hold gold paths: every split but test, and every file (each is
    /// checked to hold whole paths when it is loaded).
    pub fn has_gold(&self) -> bool {
        match self {
            SplitArg::Split(split) => split.has_gold(),
            SplitArg::File(_) => true,
        }
    }

    /// Loads the episodes and the navigation graphs of their scans: a split as
    /// [`Dataset::load`] does, a file through [`load_episode_file`].
    pub fn load(&self, data: &DataDir) -> Result<(Dataset, BTreeMap<String, NavGraph>)> {
        match self {
            SplitArg::Split(split) => {
                let dataset = Dataset::load(data, *split)?;
                let graphs = load_graphs(data, &dataset.scans())?;
                Ok((dataset, graphs))
            }
            SplitArg::File(path) => load_episode_file(data, path),
        }
    }
}

/// An episode file as it was read.
///
/// Two are equal when their contents are (the same sha256), wherever they were read from:
/// a run over a file that was moved or copied resumes, one over an edited file does not.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EpisodeFile {
    /// The path it was read from, as given.
    pub path: PathBuf,
    /// Hex sha256 of its bytes.
    pub sha256: String,
}

impl PartialEq for EpisodeFile {
    fn eq(&self, other: &Self) -> bool {
        self.sha256 == other.sha256
    }
}

impl Eq for EpisodeFile {}

/// Where a dataset's episodes come from, as a run config records it (equal when they hold
/// the same episodes: the same split, or files of the same content): a built-in split
/// serialises as its name (`"val_unseen"`, as configs have always held), a file as
/// `{"path": ..., "sha256": ...}`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum SplitSource {
    /// A built-in split.
    Split(Split),
    /// An episode file.
    File(EpisodeFile),
}

impl SplitSource {
    /// The split's name or the file's path, for tables and messages.
    pub fn label(&self) -> String {
        match self {
            SplitSource::Split(split) => split.name().to_string(),
            SplitSource::File(file) => file.path.display().to_string(),
        }
    }

    /// Loads the episodes again (a run's records are checked against them): a split by its
    /// name, a file from the recorded path, refused when its content is no longer what was
    /// recorded.
    pub fn load(&self, data: &DataDir) -> Result<(Dataset, BTreeMap<String, NavGraph>)> {
        match self {
            SplitSource::Split(split) => SplitArg::Split(*split).load(data),
            SplitSource::File(file) => {
                let (dataset, graphs) = load_episode_file(data, &file.path)?;
                if dataset.file().map(|f| f.sha256.as_str()) != Some(file.sha256.as_str()) {
                    return Err(Error::format(
                        &file.path,
                        "episode file changed since the run recorded it (its sha256 differs)",
                    ));
                }
                Ok((dataset, graphs))
            }
        }
    }

    /// Whether the episodes hold gold paths: every split but test, and every file (each
    /// is checked to hold whole paths).
    pub fn has_gold(&self) -> bool {
        match self {
            SplitSource::Split(split) => split.has_gold(),
            SplitSource::File(_) => true,
        }
    }
}

impl fmt::Display for SplitSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.label())
    }
}

impl Dataset {
    /// Other paths from the same source (a subset, say), checked as [`Dataset::from_paths`]
    /// checks them.
    pub fn with_paths(&self, paths: Vec<R2rPath>) -> std::result::Result<Dataset, String> {
        let mut dataset = Dataset::from_paths(self.split, paths)?;
        dataset.file = self.file.clone();
        Ok(dataset)
    }

    /// Where the episodes come from.
    pub fn source(&self) -> SplitSource {
        match &self.file {
            Some(file) => SplitSource::File(file.clone()),
            None => SplitSource::Split(self.split),
        }
    }

    /// The episode file, when the dataset is not a built-in split.
    pub fn file(&self) -> Option<&EpisodeFile> {
        self.file.as_ref()
    }

    /// The split's name or the file's path.
    pub fn label(&self) -> String {
        self.source().label()
    }

    /// The episodes as a messages names them: "the val_unseen split" or "episode file F".
    pub fn describe(&self) -> String {
        match &self.file {
            Some(file) => format!("episode file {}", file.path.display()),
            None => format!("the {} split", self.split),
        }
    }
}

/// Reads, checks and loads an R2R-format episode file, with the graphs of its scans: known
/// scans, known included viewpoints, each step a single move, at least one instruction and
/// none empty, unique `path_id`s.
///
/// The dataset's [`Dataset::split`] is the split of the file's environments, since agents
/// are judged on seen and unseen buildings apart: `val_seen` when every scan is a scan of
/// R2R train, `val_unseen` otherwise. Its episodes are named by [`Dataset::source`].
pub fn load_episode_file(
    data: &DataDir,
    path: &Path,
) -> Result<(Dataset, BTreeMap<String, NavGraph>)> {
    let bytes = std::fs::read(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            Error::format(path, "episode file does not exist")
        } else {
            Error::io(path, e)
        }
    })?;
    let paths: Vec<R2rPath> = serde_json::from_slice(crate::fs::without_bom(&bytes)).map_err(|e| {
        Error::format(
            path,
            format!("not an R2R-format episode file (a list of {{scan, path_id, path, heading, instructions}}): {e}"),
        )
    })?;
    if paths.is_empty() {
        return Err(Error::format(path, "holds no episodes"));
    }
    let all_scans: HashSet<String> = read_scans(data)?.into_iter().collect();
    let mut scans: Vec<String> = paths
        .iter()
        .filter(|p| all_scans.contains(&p.scan))
        .map(|p| p.scan.clone())
        .collect();
    scans.sort();
    scans.dedup();
    let graphs = load_graphs(data, &scans)?;
    check_episodes(&paths, &graphs).map_err(|msg| Error::format(path, msg))?;
    let split = environment_split(data, &scans)?;
    let mut dataset = Dataset::from_paths(split, paths).map_err(|msg| Error::format(path, msg))?;
    dataset.file = Some(EpisodeFile {
        path: path.to_path_buf(),
        sha256: sha256_bytes(&bytes),
    });
    Ok((dataset, graphs))
}

/// `val_seen` when every scan is one of R2R train's, else `val_unseen`.
fn environment_split(data: &DataDir, scans: &[String]) -> Result<Split> {
    /// Only the scan of each train path is read.
    #[derive(Deserialize)]
    struct ScanOf {
        scan: String,
    }
    let train: Vec<ScanOf> = data.read_json(&data.split_file(Split::Train.name()))?;
    let seen: HashSet<&str> = train.iter().map(|p| p.scan.as_str()).collect();
    Ok(if scans.iter().all(|s| seen.contains(s.as_str())) {
        Split::ValSeen
    } else {
        Split::ValUnseen
    })
}

/// Checks every entry against the graphs (which hold exactly the known scans): the first
/// failing entry in file order is named with its index and `path_id`.
pub fn check_episodes(
    paths: &[R2rPath],
    graphs: &BTreeMap<String, NavGraph>,
) -> std::result::Result<(), String> {
    let mut first_entry: HashMap<u64, usize> = HashMap::default();
    for (i, p) in paths.iter().enumerate() {
        let entry = format!("entry {i} (path_id {})", p.path_id);
        if let Some(first) = first_entry.insert(p.path_id, i) {
            return Err(format!(
                "{entry}: path_id {} appears twice (first at entry {first})",
                p.path_id
            ));
        }
        check_entry(p, graphs).map_err(|msg| format!("{entry}: {msg}"))?;
    }
    Ok(())
}

fn check_entry(
    p: &R2rPath,
    graphs: &BTreeMap<String, NavGraph>,
) -> std::result::Result<(), String> {
    let graph = graphs
        .get(&p.scan)
        .ok_or_else(|| format!("unknown scan {:?} (not in connectivity/scans.txt)", p.scan))?;
    if p.path.is_empty() {
        return Err("path has no viewpoints".to_string());
    }
    let mut prev = None;
    for (j, v) in p.path.iter().enumerate() {
        let node = graph.node(v).ok_or_else(|| {
            let why = if graph.is_excluded(v) {
                "is a viewpoint the simulator excludes in"
            } else {
                "is not a viewpoint of"
            };
            format!("path step {j}: {v} {why} scan {}", p.scan)
        })?;
        if let Some(before) = prev {
            if before == node {
                return Err(format!("path steps {} and {j} are both {v}", j - 1));
            }
            if !graph.is_adjacent(before, node) {
                return Err(format!(
                    "path steps {} and {j}: {} and {v} are not adjacent in scan {}",
                    j - 1,
                    graph.id(before),
                    p.scan
                ));
            }
        }
        prev = Some(node);
    }
    if p.instructions.is_empty() {
        return Err("has no instructions".to_string());
    }
    if let Some(k) = p.instructions.iter().position(|s| s.trim().is_empty()) {
        return Err(format!("instruction {k} is empty"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_names_are_splits_and_anything_else_must_be_a_file() {
        assert_eq!(
            "val_unseen".parse::<SplitArg>().unwrap(),
            SplitArg::Split(Split::ValUnseen)
        );
        let tmp = tempfile::tempdir().unwrap();
        let file = tmp.path().join("train");
        std::fs::write(&file, "[]").unwrap();
        let arg: SplitArg = file.to_str().unwrap().parse().unwrap();
        assert_eq!(arg, SplitArg::File(file.clone()));
        assert_eq!(arg.to_string(), file.display().to_string());
        let err = "val_unsen".parse::<SplitArg>().unwrap_err().to_string();
        assert!(
            err.contains("\"val_unsen\"") && err.contains("episode file"),
            "{err}"
        );
    }

    #[test]
    fn sources_serialise_as_split_names_or_file_records() {
        let split = SplitSource::Split(Split::ValUnseen);
        assert_eq!(serde_json::to_string(&split).unwrap(), "\"val_unseen\"");
        let file = SplitSource::File(EpisodeFile {
            path: "a/R4R.json".into(),
            sha256: "ab".into(),
        });
        let text = serde_json::to_string(&file).unwrap();
        assert_eq!(text, r#"{"path":"a/R4R.json","sha256":"ab"}"#);
        for s in [&split, &file] {
            let back: SplitSource =
                serde_json::from_str(&serde_json::to_string(s).unwrap()).unwrap();
            assert_eq!(&back, s);
        }
        let moved = SplitSource::File(EpisodeFile {
            path: "b/copy.json".into(),
            sha256: "ab".into(),
        });
        let edited = SplitSource::File(EpisodeFile {
            path: "a/R4R.json".into(),
            sha256: "cd".into(),
        });
        assert!(file == moved && file != edited);
        assert!(split != file && split == split.clone());
        assert!(file.has_gold() && !SplitSource::Split(Split::Test).has_gold());
        assert_eq!(file.label(), "a/R4R.json");
    }
}
