//! The one error type of the environment crate.

use std::path::PathBuf;

/// How a user gets the data; appended to every "data not found" message.
pub const DATA_HINT: &str = "point --data-dir or VLN_BENCH_DATA at a copy of the R2R data \
(e.g. ../shared/data), or fill one with `vln-bench data fetch --data-dir DIR`";

/// Everything that can go wrong while loading or checking R2R data and predictions.
///
/// Every variant names the thing that was wrong (a file, an id, an entry) so that the binary
/// can print it on one line.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The data directory does not exist.
    #[error("data directory {} does not exist; {DATA_HINT}", path.display())]
    MissingDataDir {
        /// The directory that was looked for.
        path: PathBuf,
    },
    /// A file the data directory should hold is missing.
    #[error("missing data file {}; {DATA_HINT}", path.display())]
    MissingDataFile {
        /// The file that was looked for.
        path: PathBuf,
    },
    /// A file named by the user (not a data file) does not exist.
    #[error("{}: {what} does not exist", path.display())]
    NotFound {
        /// The file.
        path: PathBuf,
        /// What it was to be ("predictions file").
        what: &'static str,
    },
    /// A file could not be read or written.
    #[error("cannot access {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// A file exists but its content is not what its format requires.
    #[error("{}: {msg}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What was wrong, naming the offending item.
        msg: String,
    },
    /// A split name that is not one of R2R's.
    #[error("unknown split {0:?} (expected train, val_seen, val_unseen or test)")]
    UnknownSplit(String),
    /// A `--split` value that is neither a split name nor an existing file.
    #[error("unknown split {0:?}: neither train, val_seen, val_unseen, test nor an existing R2R-format episode file")]
    UnknownSplitOrFile(String),
    /// A scan id that is not in the data.
    #[error("unknown scan {0:?}")]
    UnknownScan(String),
    /// A viewpoint id that is not an included viewpoint of its scan.
    #[error("unknown viewpoint {viewpoint:?} in scan {scan}")]
    UnknownViewpoint {
        /// The scan.
        scan: String,
        /// The viewpoint id.
        viewpoint: String,
    },
    /// A predictions file that breaks the leaderboard rules.
    #[error("{}: {msg}", path.display())]
    Submission {
        /// The predictions file.
        path: PathBuf,
        /// What was wrong, naming the entry.
        msg: String,
    },
    /// A predictions file some of whose entries cannot be scored: every one of them, with
    /// what is wrong ([`crate::submission::describe_invalid`] says how they are listed).
    #[error("{}", crate::submission::describe_invalid(path, *entries, invalid))]
    InvalidEntries {
        /// The predictions file (or run journal).
        path: PathBuf,
        /// How many entries it holds.
        entries: usize,
        /// The invalid ones, in file order.
        invalid: Vec<crate::submission::InvalidEntry>,
    },
    /// A request that cannot be answered with the data (e.g. scoring the test split).
    #[error("{0}")]
    Invalid(String),
}

impl Error {
    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// A format error in `path`.
    pub fn format(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        Error::Format {
            path: path.into(),
            msg: msg.into(),
        }
    }
}

/// Result with the crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
