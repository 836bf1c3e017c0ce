//! Advisory locks that keep two vln-bench processes from writing the same place at once: a
//! run directory (`run`, `merge`, `reproduce`), a training's `--out` and a data directory
//! being filled (`data fetch`, the first run's cache fill).
//!
//! The lock of a directory `D` is the file `D/.vln-bench.lock`; that of an output file
//! `dir/F` is `dir/.F.lock`. It is held with [`std::fs::File::try_lock`] (an OS lock, gone
//! when the process ends however it ends), and holds the holder's pid and command line so
//! that a refused writer can say who holds it. The holder removes the file when it lets go;
//! a file left by a killed process holds no lock and is taken over.
//!
//! Within one process a lock is taken once and shared: a command that holds its run
//! directory can call code that takes the same lock again (opening the journal, say).

use std::collections::HashMap;
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, LazyLock, Mutex, Weak};

use anyhow::{bail, Context, Result};

/// The lock file's name inside a locked directory.
pub const DIR_LOCK: &str = ".vln-bench.lock";

/// A held lock; dropping the last handle of this process lets it go.
#[derive(Clone)]
pub struct Lock {
    _held: Arc<Held>,
}

/// The open, locked file.
struct Held {
    _file: File,
    path: PathBuf,
}

impl Drop for Held {
    fn drop(&mut self) {
        // Removed while still locked, so no other process can have taken this file; one
        // that opened it before and tries now finds it held, or (once closed) a file no
        // longer at its path, which `Lock::take` checks for.
        let _ = std::fs::remove_file(&self.path);
    }
}

/// The locks this process holds, by lock file.
static HELD: LazyLock<Mutex<HashMap<PathBuf, Weak<Held>>>> =
    LazyLock::new(|| Mutex::new(HashMap::new()));

/// The lock file of `target`: inside it when it is a directory, beside it otherwise.
pub fn lock_path(target: &Path, is_dir: bool) -> PathBuf {
    if is_dir {
        return target.join(DIR_LOCK);
    }
    let name = target
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    target.with_file_name(format!(".{name}.lock"))
}

impl Lock {
    /// Takes the lock of the directory `dir` (created if needed), or fails naming `dir` and
    /// the process holding it.
    pub fn dir(dir: &Path) -> Result<Lock> {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        Self::take(dir, &lock_path(dir, true))
    }

    /// Takes the lock of the output file `file` (its folder created if needed), or fails
    /// naming `file` and the process holding it. Taking it also shows that the folder can
    /// be written.
    pub fn file(file: &Path) -> Result<Lock> {
        if let Some(dir) = file.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
        }
        Self::take(file, &lock_path(file, false))
    }

    fn take(target: &Path, path: &Path) -> Result<Lock> {
        let key = canonical_key(path);
        let mut registry = HELD
            .lock()
            .map_err(|_| anyhow::anyhow!("the lock registry was poisoned"))?;
        if let Some(held) = registry.get(&key).and_then(Weak::upgrade) {
            return Ok(Lock { _held: held });
        }
        // A holder removes its file before closing it: a file opened just before that may
        // be locked here but no longer be the one at `path`, so that is checked and retried.
        for _ in 0..8 {
            let mut file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(path)
                .with_context(|| {
                    format!(
                        "cannot write in {} (to lock {})",
                        path.parent().unwrap_or(Path::new(".")).display(),
                        target.display()
                    )
                })?;
            match file.try_lock() {
                Ok(()) => {}
                Err(TryLockError::WouldBlock) => bail!(
                    "{} is in use by another vln-bench process ({}); wait for it to finish",
                    target.display(),
                    describe_holder(&mut file)
                ),
                Err(TryLockError::Error(e)) => {
                    return Err(e).with_context(|| format!("cannot lock {}", path.display()))
                }
            }
            if !still_named(&file, path) {
                continue;
            }
            let me = format!(
                "{} {}\n",
                std::process::id(),
                crate::training::command_line()
            );
            file.set_len(0)
                .and_then(|()| file.write_all(me.as_bytes()))
                .and_then(|()| file.flush())
                .with_context(|| format!("cannot write {}", path.display()))?;
            let held = Arc::new(Held {
                _file: file,
                path: path.to_path_buf(),
            });
            registry.insert(key, Arc::downgrade(&held));
            return Ok(Lock { _held: held });
        }
        bail!("cannot lock {}: it keeps being replaced", path.display())
    }

    /// Who holds the lock of `target` (a directory when `is_dir`), if anyone does: the
    /// holder's pid and command line. Probing takes the lock for an instant when it is free.
    pub fn holder(target: &Path, is_dir: bool) -> Option<String> {
        let path = lock_path(target, is_dir);
        let mut file = OpenOptions::new().read(true).open(&path).ok()?;
        match file.try_lock() {
            Err(TryLockError::WouldBlock) => Some(describe_holder(&mut file)),
            _ => None,
        }
    }
}

/// "pid N: COMMAND" from a lock file's contents.
fn describe_holder(file: &mut File) -> String {
    let mut text = String::new();
    let _ = file.rewind().and_then(|()| file.read_to_string(&mut text));
    let line = text.lines().next().unwrap_or("").trim();
    match line.split_once(' ') {
        Some((pid, command)) => format!("pid {pid}: {command}"),
        None if !line.is_empty() => format!("pid {line}"),
        None => "a process that has not written its pid yet".to_string(),
    }
}

/// The registry's key of a lock file: its folder made absolute, so that two spellings of
/// one directory are one lock.
fn canonical_key(path: &Path) -> PathBuf {
    let name = path.file_name().map(PathBuf::from).unwrap_or_default();
    path.parent()
        .and_then(|d| {
            std::fs::canonicalize(if d.as_os_str().is_empty() {
                Path::new(".")
            } else {
                d
            })
            .ok()
        })
        .map_or_else(|| path.to_path_buf(), |d| d.join(name))
}

/// Whether `path` still names the open `file`.
#[cfg(unix)]
fn still_named(file: &File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (file.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

#[cfg(not(unix))]
fn still_named(_file: &File, path: &Path) -> bool {
    path.is_file()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lock_is_shared_within_a_process_and_gone_with_its_last_handle() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("run");
        let a = Lock::dir(&dir).unwrap();
        let b = Lock::dir(&tmp.path().join("run/../run")).unwrap();
        let file = dir.join(DIR_LOCK);
        let text = std::fs::read_to_string(&file).unwrap();
        assert!(
            text.starts_with(&format!("{} ", std::process::id())),
            "{text}"
        );
        drop(a);
        assert!(file.is_file(), "still held by b");
        drop(b);
        assert!(!file.exists());
        // A stale file (a killed holder) is taken over.
        std::fs::write(&file, "1 vln-bench run\n").unwrap();
        let c = Lock::file(&dir.join("x.safetensors")).unwrap();
        assert!(dir.join(".x.safetensors.lock").is_file());
        let d = Lock::dir(&dir).unwrap();
        let holder = Lock::holder(&dir, true).unwrap();
        assert!(
            holder.starts_with(&format!("pid {}: ", std::process::id())),
            "{holder}"
        );
        drop((c, d));
        assert!(Lock::holder(&dir, true).is_none());
    }
}
