//! Where the data lives and how its files are named.
//!
//! The layout is that of `../shared/data` (see its README): `connectivity/`, `R2R/`,
//! `REVERIE/BBox/`, `LangNav/`, `matterport/`. A data directory is chosen by `--data-dir`, else
//! `$VLN_BENCH_DATA`, else `./data`.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

use crate::error::{Error, Result};

/// Environment variable naming the data directory.
pub const DATA_ENV: &str = "VLN_BENCH_DATA";

/// A data directory with the layout of `../shared/data`.
#[derive(Debug, Clone)]
pub struct DataDir {
    root: PathBuf,
}

impl DataDir {
    /// Picks the data directory: `explicit` (from `--data-dir`), else `$VLN_BENCH_DATA`,
    /// else `./data`; it must exist.
    pub fn resolve(explicit: Option<&Path>) -> Result<Self> {
        Self::open(Self::locate(explicit))
    }

    /// The directory [`DataDir::resolve`] would choose, whether or not it exists (the target
    /// of `data fetch`).
    pub fn locate(explicit: Option<&Path>) -> PathBuf {
        match explicit {
            Some(p) => p.to_path_buf(),
            None => match std::env::var_os(DATA_ENV) {
                Some(v) if !v.is_empty() => PathBuf::from(v),
                _ => PathBuf::from("data"),
            },
        }
    }

    /// Opens `root` as a data directory; it must exist.
    pub fn open(root: impl Into<PathBuf>) -> Result<Self> {
        let root = root.into();
        if root.exists() && !root.is_dir() {
            return Err(Error::format(
                root,
                "is a file, not a data directory (--data-dir and $VLN_BENCH_DATA name the folder that holds connectivity/, R2R/, ...)",
            ));
        }
        if !root.is_dir() {
            return Err(Error::MissingDataDir { path: root });
        }
        Ok(DataDir { root })
    }

    /// A data directory that may not exist yet (the target of `data fetch`).
    pub fn unchecked(root: impl Into<PathBuf>) -> Self {
        DataDir { root: root.into() }
    }

    /// The directory itself.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `connectivity/scans.txt`: the ids of all scans.
    pub fn scans_file(&self) -> PathBuf {
        self.root.join("connectivity").join("scans.txt")
    }

    /// The navigation graph of `scan`.
    pub fn connectivity_file(&self, scan: &str) -> PathBuf {
        self.root
            .join("connectivity")
            .join(format!("{scan}_connectivity.json"))
    }

    /// The R2R instructions of the split named `split` (`Split::name`); by name, so that
    /// the data directory does not import the splits that read it.
    pub fn split_file(&self, split: &str) -> PathBuf {
        self.root.join("R2R").join(format!("R2R_{split}.json"))
    }

    /// The REVERIE object boxes seen from one viewpoint.
    pub fn boxes_file(&self, scan: &str, viewpoint: &str) -> PathBuf {
        self.root
            .join("REVERIE")
            .join("BBox")
            .join(format!("{scan}_{viewpoint}.json"))
    }

    /// LangNav's captions and detections of every view of every viewpoint of `scan`.
    pub fn langnav_file(&self, scan: &str) -> PathBuf {
        self.root
            .join("LangNav")
            .join("r2r_blip_DETR_vis2text")
            .join(format!("{scan}.json"))
    }

    /// Raw Matterport category name -> mpcat40.
    pub fn category_mapping_file(&self) -> PathBuf {
        self.root.join("matterport").join("category_mapping.tsv")
    }

    /// The mpcat40 classes, names and colours.
    pub fn mpcat40_file(&self) -> PathBuf {
        self.root.join("matterport").join("mpcat40.tsv")
    }

    /// The checksum list, where the directory has one.
    pub fn manifest_file(&self) -> PathBuf {
        self.root.join("MANIFEST.sha256")
    }

    /// Reads a whole file; a missing one is reported as missing data.
    pub fn read(&self, path: &Path) -> Result<Vec<u8>> {
        std::fs::read(path).map_err(|e| missing_or_io(path, e))
    }

    /// Appends a whole file to `buf`; a missing one is reported as missing data.
    pub fn read_into(&self, path: &Path, buf: &mut Vec<u8>) -> Result<()> {
        use std::io::Read;
        let mut f = std::fs::File::open(path).map_err(|e| missing_or_io(path, e))?;
        f.read_to_end(buf).map_err(|e| Error::io(path, e))?;
        Ok(())
    }

    /// Reads a whole text file; a missing one is reported as missing data.
    pub fn read_text(&self, path: &Path) -> Result<String> {
        std::fs::read_to_string(path).map_err(|e| missing_or_io(path, e))
    }

    /// Reads and parses a JSON file into `T`.
    pub fn read_json<T: DeserializeOwned>(&self, path: &Path) -> Result<T> {
        let bytes = self.read(path)?;
        serde_json::from_slice(&bytes)
            .map_err(|e| Error::format(path, format!("not valid for its format: {e}")))
    }
}

fn missing_or_io(path: &Path, e: std::io::Error) -> Error {
    if e.kind() == std::io::ErrorKind::NotFound {
        Error::MissingDataFile {
            path: path.to_path_buf(),
        }
    } else {
        Error::io(path, e)
    }
}
