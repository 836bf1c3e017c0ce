//! The data's provenance: the files a data directory holds, their pinned sha256 checksums,
//! and the upstream URL of each (repository at a pinned commit, per `../shared/data/README.md`).

use std::io::Read;
use std::path::Path;

use rayon::prelude::*;
use sha2::{Digest, Sha256};

use crate::data_dir::DataDir;
use crate::error::{Error, Result};

/// The checksum list of the reference data, as `sha256  ./relative/path` lines.
pub const PINNED_MANIFEST: &str = include_str!("pinned_manifest.sha256");

/// One file of a data directory and its checksum.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ManifestEntry {
    /// Path relative to the data directory, `/`-separated, without a leading `./`.
    pub path: String,
    /// Lower-case hex sha256.
    pub sha256: String,
}

/// Parses `sha256sum`-style lines.
pub fn parse_manifest(text: &str) -> std::result::Result<Vec<ManifestEntry>, String> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, line)| {
            let (sum, path) = line
                .split_once(char::is_whitespace)
                .ok_or_else(|| format!("line {}: expected `sha256  path`", i + 1))?;
            let path = path.trim_start().trim_start_matches('*');
            let path = path.strip_prefix("./").unwrap_or(path);
            if sum.len() != 64 || !sum.bytes().all(|b| b.is_ascii_hexdigit()) {
                return Err(format!("line {}: {sum:?} is not a sha256", i + 1));
            }
            if path.is_empty() || path.split('/').any(|c| c == ".." || c.is_empty()) {
                return Err(format!("line {}: bad path {path:?}", i + 1));
            }
            Ok(ManifestEntry {
                path: path.to_string(),
                sha256: sum.to_ascii_lowercase(),
            })
        })
        .collect()
}

/// The pinned list of every expected file.
pub fn pinned() -> Vec<ManifestEntry> {
    // The list is compiled in and covered by a test, so it always parses.
    parse_manifest(PINNED_MANIFEST).unwrap_or_default()
}

/// The manifest text for a list of entries, in `sha256sum` format.
pub fn format_manifest(entries: &[ManifestEntry]) -> String {
    entries
        .iter()
        .map(|e| format!("{}  ./{}\n", e.sha256, e.path))
        .collect()
}

/// Hex sha256 of a file's content.
pub fn sha256_file(path: &Path) -> std::io::Result<String> {
    let mut f = std::fs::File::open(path)?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(hex::encode(h.finalize()))
}

/// Hex sha256 of bytes.
pub fn sha256_bytes(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}

/// An upstream source: files under `local` in a data directory come from `remote` in
/// `repository` at `commit`.
#[derive(Debug, Clone, Copy)]
pub struct Upstream {
    /// Folder or file in the data directory (prefix of the relative path).
    pub local: &'static str,
    /// GitHub `owner/name`.
    pub repository: &'static str,
    /// Pinned commit.
    pub commit: &'static str,
    /// The same folder or file in the repository.
    pub remote: &'static str,
}

/// Where each part of the data comes from (see `../shared/data/README.md`).
pub const UPSTREAMS: [Upstream; 7] = [
    Upstream {
        local: "connectivity/",
        repository: "peteanderson80/Matterport3DSimulator",
        commit: "589d091b111333f9e9f9d6cfd021b2eb68435925",
        remote: "connectivity/",
    },
    Upstream {
        local: "R2R/",
        repository: "HLR/Object-Grounding-for-VLN",
        commit: "57e40de7b221fdc735e70b6f9cdcfdd296db0efb",
        remote: "tasks/R2R/data/",
    },
    Upstream {
        local: "REVERIE/BBox/",
        repository: "YuankaiQi/REVERIE",
        commit: "0fe0955705c4c998729c33f59b1a4e965ab86e27",
        remote: "tasks/REVERIE/data/BBox/",
    },
    Upstream {
        local: "LangNav/r2r_blip_DETR_vis2text/",
        repository: "pbw-Berwin/LangNav",
        commit: "f2536e620a05cfba33083b16bc6140eed7213731",
        remote: "img_features/r2r_blip_DETR_vis2text/",
    },
    Upstream {
        local: "LangNav/LICENSE",
        repository: "pbw-Berwin/LangNav",
        commit: "f2536e620a05cfba33083b16bc6140eed7213731",
        remote: "LICENSE",
    },
    Upstream {
        local: "matterport/region_classification/",
        repository: "niessner/Matterport",
        commit: "8cd7c81aff5824d578caa8cf5b79e2896bfe7f34",
        remote: "tasks/region_classification/data/",
    },
    Upstream {
        local: "matterport/",
        repository: "niessner/Matterport",
        commit: "8cd7c81aff5824d578caa8cf5b79e2896bfe7f34",
        remote: "metadata/",
    },
];

/// The pinned upstream URL of a file of the data directory.
pub fn upstream_url(rel_path: &str) -> Option<String> {
    UPSTREAMS.iter().find_map(|u| {
        let rest = rel_path.strip_prefix(u.local)?;
        Some(format!(
            "https://raw.githubusercontent.com/{}/{}/{}{}",
            u.repository, u.commit, u.remote, rest
        ))
    })
}

/// Which checksums a verification used.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ChecksumSource {
    /// A checksum list given by the user (another data set: a mirror's, the synthetic world's).
    File(std::path::PathBuf),
    /// The checksums compiled into this program.
    Pinned,
}

/// The outcome of [`verify`].
#[derive(Debug, Clone)]
pub struct VerifyReport {
    /// Files checked.
    pub checked: usize,
    /// Expected files that are absent.
    pub missing: Vec<String>,
    /// Files whose checksum differs.
    pub mismatched: Vec<String>,
    /// Where the checksums came from.
    pub source: ChecksumSource,
}

impl VerifyReport {
    /// Whether every file is present and matches.
    pub fn ok(&self) -> bool {
        self.missing.is_empty() && self.mismatched.is_empty()
    }
}

/// Checks that every file of the reference data is present and unchanged, against the
/// checksums compiled into this program — never the data directory's own
/// `MANIFEST.sha256`, which whoever changed a file can change too.
pub fn verify(data: &DataDir) -> Result<VerifyReport> {
    verify_against(data, pinned(), ChecksumSource::Pinned)
}

/// Checks a data directory against the checksum list in `manifest` (for data sets other
/// than the reference one, e.g. a mirror's or the synthetic world's).
pub fn verify_with(data: &DataDir, manifest: &Path) -> Result<VerifyReport> {
    let text = data.read_text(manifest)?;
    let entries = parse_manifest(&text).map_err(|m| Error::format(manifest, m))?;
    if entries.is_empty() {
        return Err(Error::format(manifest, "lists no files"));
    }
    verify_against(data, entries, ChecksumSource::File(manifest.to_path_buf()))
}

fn verify_against(
    data: &DataDir,
    entries: Vec<ManifestEntry>,
    source: ChecksumSource,
) -> Result<VerifyReport> {
    let mut missing = Vec::new();
    let results: Vec<(String, Option<bool>)> = entries
        .par_iter()
        .map(|e| {
            let path = data.root().join(&e.path);
            let ok = sha256_file(&path).ok().map(|s| s == e.sha256);
            (e.path.clone(), ok)
        })
        .collect();
    let mut mismatched = Vec::new();
    for (path, ok) in results {
        match ok {
            None => missing.push(path),
            Some(false) => mismatched.push(path),
            Some(true) => {}
        }
    }
    missing.sort();
    Ok(VerifyReport {
        checked: entries.len(),
        missing,
        mismatched,
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pinned_manifest_parses_and_every_file_has_an_upstream() {
        let entries = parse_manifest(PINNED_MANIFEST).unwrap();
        // 10,668 files before LangNav's 90 caption files and its licence.
        assert_eq!(entries.len(), 10_759);
        let langnav = entries
            .iter()
            .filter(|e| e.path.starts_with("LangNav/r2r_blip_DETR_vis2text/"))
            .count();
        assert_eq!(langnav, 90);
        assert_eq!(
            upstream_url("LangNav/r2r_blip_DETR_vis2text/17DRP5sb8fy.json").unwrap(),
            "https://raw.githubusercontent.com/pbw-Berwin/LangNav/f2536e620a05cfba33083b16bc6140eed7213731/img_features/r2r_blip_DETR_vis2text/17DRP5sb8fy.json"
        );
        assert_eq!(
            upstream_url("LangNav/LICENSE").unwrap(),
            "https://raw.githubusercontent.com/pbw-Berwin/LangNav/f2536e620a05cfba33083b16bc6140eed7213731/LICENSE"
        );
        for e in &entries {
            assert!(upstream_url(&e.path).is_some(), "{}", e.path);
        }
        assert_eq!(
            upstream_url("matterport/mpcat40.tsv").unwrap(),
            "https://raw.githubusercontent.com/niessner/Matterport/8cd7c81aff5824d578caa8cf5b79e2896bfe7f34/metadata/mpcat40.tsv"
        );
        assert_eq!(
            upstream_url("matterport/region_classification/test_room_pano_label.txt").unwrap(),
            "https://raw.githubusercontent.com/niessner/Matterport/8cd7c81aff5824d578caa8cf5b79e2896bfe7f34/tasks/region_classification/data/test_room_pano_label.txt"
        );
    }

    #[test]
    fn bad_manifest_lines_are_named() {
        assert!(parse_manifest("abc  ./x").unwrap_err().contains("line 1"));
        let zero = "0".repeat(64);
        assert!(parse_manifest(&format!("{zero}  ../etc/passwd")).is_err());
        assert_eq!(
            parse_manifest(&format!("{zero}  ./R2R/a.json\n")).unwrap()[0].path,
            "R2R/a.json"
        );
    }
}
