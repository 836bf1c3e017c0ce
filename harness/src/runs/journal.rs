//! The episode journal of a run directory: `config.json` (what the run is) and
//! `episodes.jsonl` (one line per finished episode, appended and flushed as each finishes).
//!
//! Rerunning the same command reopens the journal and skips the finished episodes. A run
//! killed mid-write leaves at most one partial last line; it is cut off on reopening. A
//! journal written with other settings is refused rather than mixed, and an open journal
//! holds its directory's lock ([`crate::lock`]), so that no second process writes it.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::{bail, Context, Result};
use serde::de::DeserializeOwned;
use serde::Serialize;

use super::record::EpisodeRecord;
use crate::lock::Lock;

/// The journal's file in a run directory: one JSON line per finished episode.
pub const JOURNAL_FILE: &str = "episodes.jsonl";

/// The journal of one run directory, open for appending.
pub struct Journal {
    dir: PathBuf,
    done: BTreeMap<String, EpisodeRecord>,
    file: Mutex<File>,
    _lock: Lock,
}

impl Journal {
    /// Opens (or starts) the journal in `dir` for a run described by `config`, taking the
    /// directory's lock. An existing journal must have been written with an equal config.
    pub fn open<C: Serialize + DeserializeOwned + PartialEq + std::fmt::Debug>(
        dir: &Path,
        config: &C,
    ) -> Result<Self> {
        let lock = Lock::dir(dir)?;
        let config_file = dir.join("config.json");
        let path = dir.join(JOURNAL_FILE);
        if !config_file.is_file() && !read_records(&path)?.is_empty() {
            // config.json is written (atomically) before the first episode, so episodes
            // without it were written with settings nobody can tell any more: resuming them
            // under this run's config would mix two runs.
            bail!(
                "{} holds episodes but no config.json, so its settings are unknown; use another --out or remove it",
                dir.display()
            );
        }
        if config_file.is_file() {
            let text = std::fs::read_to_string(&config_file)
                .with_context(|| format!("cannot read {}", config_file.display()))?;
            let old: C = serde_json::from_str(&text).with_context(|| {
                format!(
                    "{} is not a run config of this version",
                    config_file.display()
                )
            })?;
            if &old != config {
                bail!(
                    "{} holds a run with other settings ({}); use another --out or remove it",
                    dir.display(),
                    describe_difference(&old, config)
                );
            }
        } else {
            let text = serde_json::to_string_pretty(config)?;
            r2r::fs::write_atomic(&config_file, (text + "\n").as_bytes())
                .with_context(|| format!("cannot write {}", config_file.display()))?;
        }
        let done = read_records(&path)?;
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        Ok(Journal {
            dir: dir.to_path_buf(),
            done,
            file: Mutex::new(file),
            _lock: lock,
        })
    }

    /// Whether an episode is already finished.
    pub fn is_done(&self, instr_id: &str) -> bool {
        self.done.contains_key(instr_id)
    }

    /// Episodes finished before this process started, by instr_id.
    pub fn done(&self) -> &BTreeMap<String, EpisodeRecord> {
        &self.done
    }

    /// Appends one finished episode and flushes it to the file.
    pub fn append(&self, record: &EpisodeRecord) -> Result<()> {
        let mut line = serde_json::to_string(record)?;
        line.push('\n');
        let mut f = self
            .file
            .lock()
            .map_err(|_| anyhow::anyhow!("the journal writer panicked"))?;
        // One write call per line, so a kill leaves whole lines and at most one partial one.
        f.write_all(line.as_bytes())
            .and_then(|_| f.flush())
            .with_context(|| format!("cannot append to {}", self.dir.join(JOURNAL_FILE).display()))
    }
}

/// A journal's lines as read, without changing the file.
#[derive(Debug, Default)]
pub struct JournalLines {
    /// Every complete record, in file order (duplicates included).
    pub records: Vec<EpisodeRecord>,
    /// Bytes of the complete lines.
    pub good_len: u64,
    /// Whether the file ends with a partial line (a kill during a write).
    pub torn: bool,
}

/// Reads every complete line of a journal; a missing file has none. Only the last line may
/// be partial; a bad complete line is an error naming the file and line.
pub fn scan_records(path: &Path) -> Result<JournalLines> {
    let mut out = JournalLines::default();
    let file = match File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
    };
    let mut reader = BufReader::new(file);
    // Bytes, not text: a torn write can cut a character in two.
    let mut line = Vec::new();
    let mut line_no = 0;
    loop {
        line.clear();
        let n = reader
            .read_until(b'\n', &mut line)
            .with_context(|| format!("cannot read {}", path.display()))?;
        if n == 0 {
            break;
        }
        line_no += 1;
        if line.last() != Some(&b'\n') {
            out.torn = true;
            break;
        }
        match serde_json::from_slice::<EpisodeRecord>(&line) {
            Ok(r) => {
                out.good_len += n as u64;
                out.records.push(r);
            }
            Err(e) => bail!(
                "{} line {line_no} is not an episode record: {e}",
                path.display()
            ),
        }
    }
    Ok(out)
}

/// Reads the finished episodes of a journal, cutting off a partial last line.
pub fn read_records(path: &Path) -> Result<BTreeMap<String, EpisodeRecord>> {
    let lines = scan_records(path)?;
    let good_len = lines.good_len;
    let mut done = BTreeMap::new();
    for r in lines.records {
        done.entry(r.instr_id.clone()).or_insert(r);
    }
    if lines.torn {
        let f = OpenOptions::new()
            .write(true)
            .open(path)
            .with_context(|| format!("cannot repair {}", path.display()))?;
        f.set_len(good_len)
            .with_context(|| format!("cannot repair {}", path.display()))?;
    }
    Ok(done)
}

/// The first top-level key on which two configs differ, for the error message.
pub fn describe_difference<C: Serialize>(old: &C, new: &C) -> String {
    let (a, b) = (serde_json::to_value(old), serde_json::to_value(new));
    if let (Ok(serde_json::Value::Object(a)), Ok(serde_json::Value::Object(b))) = (a, b) {
        let shown =
            |x: Option<&serde_json::Value>| x.map_or("nothing".to_string(), |v| v.to_string());
        // A key on either side only (a setting a newer version records) differs too.
        for k in a.keys().chain(b.keys()) {
            if a.get(k) != b.get(k) {
                return format!("{k}: {} there, {} now", shown(a.get(k)), shown(b.get(k)));
            }
        }
    }
    "a different version".to_string()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Cfg {
        obs: String,
        steps: usize,
    }

    fn record(id: &str) -> EpisodeRecord {
        EpisodeRecord {
            instr_id: id.to_string(),
            trajectory: vec![],
            decisions: vec![],
            metrics: None,
        }
    }

    #[test]
    fn journal_resumes_cuts_a_partial_line_and_refuses_other_settings() {
        let tmp = tempfile::tempdir().unwrap();
        let cfg = Cfg {
            obs: "gt".into(),
            steps: 3,
        };
        {
            let j = Journal::open(tmp.path(), &cfg).unwrap();
            j.append(&record("1_0")).unwrap();
            j.append(&record("1_1")).unwrap();
        }
        // A kill in the middle of a write.
        let path = tmp.path().join("episodes.jsonl");
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(b"{\"instr_id\": \"1_2\", \"traj").unwrap();
        drop(f);
        let j = Journal::open(tmp.path(), &cfg).unwrap();
        assert!(j.is_done("1_0") && j.is_done("1_1") && !j.is_done("1_2"));
        j.append(&record("1_2")).unwrap();
        drop(j);
        let back = read_records(&path).unwrap();
        assert_eq!(back.len(), 3);
        let other = Cfg {
            obs: "blank".into(),
            steps: 3,
        };
        let err = Journal::open(tmp.path(), &other).err().unwrap().to_string();
        assert!(err.contains("obs") && err.contains("\"gt\" there"), "{err}");
    }

    #[test]
    fn a_setting_recorded_on_one_side_only_is_named() {
        #[derive(Serialize)]
        struct Newer {
            obs: String,
            #[serde(skip_serializing_if = "Option::is_none")]
            shown: Option<f32>,
        }
        let (old, new) = (
            Newer {
                obs: "pathdreamer".into(),
                shown: None,
            },
            Newer {
                obs: "pathdreamer".into(),
                shown: Some(1.0),
            },
        );
        assert_eq!(
            describe_difference(&old, &new),
            "shown: nothing there, 1.0 now"
        );
        assert_eq!(
            describe_difference(&new, &old),
            "shown: 1.0 there, nothing now"
        );
    }

    #[test]
    fn a_corrupt_line_in_the_middle_is_an_error() {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("episodes.jsonl");
        std::fs::write(&path, "garbage\n{}\n").unwrap();
        let err = read_records(&path).unwrap_err().to_string();
        assert!(err.contains("line 1"), "{err}");
    }
}
