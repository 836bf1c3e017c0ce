//! Writing files so that a reader (or a rerun after `kill -9`) sees either the old file or
//! the whole new one, never a part: every file the project writes goes through here.
//!
//! The bytes go to a temporary file in the same directory (same file system, so the rename
//! is atomic), which is synced and then renamed over the target; on any error the temporary
//! file is removed and the target is left as it was.
//!
//! For reading what other tools wrote: [`without_bom`].

use std::io::Write;
use std::path::{Path, PathBuf};

/// The bytes of a text file without a leading UTF-8 byte-order mark, which some editors
/// and Windows tools write and JSON parsers refuse as a stray character.
pub fn without_bom(bytes: &[u8]) -> &[u8] {
    bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes)
}

/// The temporary file [`write_atomic_with`] writes before renaming it to `path`: hidden, in
/// the same directory, unique to this process, and ending with `path`'s own extension so
/// that writers choosing a format by extension (images) still see it.
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    let tmp = format!(".{name}.tmp{}{ext}", std::process::id());
    path.with_file_name(tmp)
}

/// Writes `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_with(path, |tmp| {
        let mut f = std::fs::File::create(tmp)?;
        f.write_all(bytes)?;
        f.sync_all()
    })
}

/// Writes `path` atomically through `write`, which creates the file it is given (the
/// temporary file) by any means — a library's own `save(path)` included.
pub fn write_atomic_with<E>(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), E>,
) -> Result<(), E>
where
    E: From<std::io::Error>,
{
    if path.file_name().is_none() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("{} is not a file name", path.display()),
        )
        .into());
    }
    let tmp = temp_path(path);
    // The mode a file created here gets (the umask's): a writer that goes through a
    // temporary file of its own and renames it to `tmp` (safetensors does) leaves that
    // file's 0600, which is put right before the rename.
    let mode = std::fs::File::create(&tmp)
        .and_then(|f| f.metadata())
        .map(|m| m.permissions());
    let result = mode.map_err(E::from).and_then(|mode| {
        write(&tmp)?;
        std::fs::set_permissions(&tmp, mode).map_err(E::from)?;
        // Whatever wrote the file may not have synced it; the data must be on disk before
        // the rename makes it the file, or a crash could leave a named but empty file.
        std::fs::File::open(&tmp)
            .and_then(|f| f.sync_all())
            .map_err(E::from)?;
        std::fs::rename(&tmp, path).map_err(E::from)
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    } else if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        // The rename itself is durable once the directory is synced; failing to sync a
        // directory (some file systems refuse) does not undo the write.
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_whole_files_and_leaves_nothing_on_error() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("a.json");
        write_atomic(&f, b"one").unwrap();
        write_atomic(&f, b"two").unwrap();
        assert_eq!(std::fs::read(&f).unwrap(), b"two");
        let r: std::io::Result<()> = write_atomic_with(&f, |tmp| {
            std::fs::write(tmp, b"half")?;
            Err(std::io::Error::other("failed midway"))
        });
        assert!(r.is_err());
        assert_eq!(std::fs::read(&f).unwrap(), b"two");
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1, "the temporary file is gone");
        assert!(temp_path(&f).to_string_lossy().ends_with(".json"));
        assert!(write_atomic(&dir.path().join("missing/x"), b"x").is_err());
    }

    #[test]
    fn a_byte_order_mark_is_left_out() {
        assert_eq!(without_bom(b"\xEF\xBB\xBF[1]"), b"[1]");
        assert_eq!(without_bom(b"[1]"), b"[1]");
        assert_eq!(without_bom(b"\xEF\xBB"), b"\xEF\xBB");
    }

    #[cfg(unix)]
    #[test]
    fn a_writer_that_renames_its_own_private_file_still_gives_the_usual_mode() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let usual = dir.path().join("usual");
        write_atomic(&usual, b"x").unwrap();
        let f = dir.path().join("w.safetensors");
        write_atomic_with(&f, |tmp| -> std::io::Result<()> {
            let private = dir.path().join("private");
            std::fs::write(&private, b"y")?;
            std::fs::set_permissions(&private, std::fs::Permissions::from_mode(0o600))?;
            std::fs::rename(&private, tmp)
        })
        .unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&f), mode(&usual));
    }
}
