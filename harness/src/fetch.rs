//! The engine of `vln-bench data fetch`: fills a data directory from the pinned upstream
//! URLs, from a mirror with the data-dir layout, or from a local copy.
//!
//! Every file is checked against a manifest: for `data fetch`, the source's own
//! `MANIFEST.sha256` where it has one, else the checksums compiled into `r2r`; for the
//! first run's fill of the per-user cache, always the compiled-in ones ([`Checksums`]).
//! One fetch at a time fills a directory ([`crate::lock`]). Files already present with the right
//! checksum are skipped; a download goes to `<file>.part` first and is renamed into place
//! only once its checksum matches, so an interrupted run leaves no half-written file behind
//! and the next run continues the `.part` with an HTTP `Range` request where the server
//! allows it.

use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use indicatif::{HumanBytes, ProgressBar, ProgressStyle};
use r2r::manifest::ManifestEntry;
use r2r::manifest::{format_manifest, parse_manifest, pinned, sha256_file, upstream_url};
use r2r::DataDir;
use rayon::prelude::*;

use crate::lock::Lock;

/// Downloads run on this many threads: the data is ~10,000 small files, so the time goes
/// into round trips rather than bandwidth.
const THREADS: usize = 8;
/// Tries per file before giving up (network errors, HTTP errors, checksum mismatches).
const ATTEMPTS: u32 = 3;
/// Pause before the n-th retry: n times this.
const RETRY_PAUSE: Duration = Duration::from_millis(300);
/// The name of the checksum list in a data directory or mirror.
const MANIFEST_NAME: &str = "MANIFEST.sha256";

/// Where the files come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Source {
    /// Each file from its pinned upstream URL (`r2r::manifest::upstream_url`).
    Upstream,
    /// A local directory with the data-dir layout.
    Dir(PathBuf),
    /// A base URL (ending in `/`) with the data-dir layout below it.
    Mirror(String),
}

impl Source {
    /// The source named by `--from`: an `http://` or `https://` URL is a mirror, anything
    /// else a local directory; no `--from` means the pinned upstream URLs.
    pub fn from_arg(from: Option<&str>) -> Source {
        match from {
            None => Source::Upstream,
            Some(s) if s.starts_with("http://") || s.starts_with("https://") => {
                let mut base = s.to_string();
                if !base.ends_with('/') {
                    base.push('/');
                }
                Source::Mirror(base)
            }
            Some(s) => Source::Dir(PathBuf::from(s)),
        }
    }
}

/// Environment variable naming where a first run fills the per-user data cache from: a
/// mirror's base URL or a local copy (as `data fetch --from` takes); unset, the pinned
/// upstream URLs.
pub const MIRROR_ENV: &str = "VLN_BENCH_MIRROR";

/// The per-user cache directory of the data, by the platform's convention:
/// `$XDG_CACHE_HOME/vln-bench/data` (else `~/.cache/vln-bench/data`) on Linux and other
/// Unix systems, `~/Library/Caches/vln-bench/data` on macOS, `%LOCALAPPDATA%\vln-bench\data`
/// on Windows. `None` when the platform names no home.
pub fn user_cache_data_dir() -> Option<PathBuf> {
    let var = |name: &str| {
        std::env::var_os(name)
            .map(PathBuf::from)
            .filter(|p| p.is_absolute())
    };
    let base = if cfg!(target_os = "windows") {
        var("LOCALAPPDATA")?
    } else if cfg!(target_os = "macos") {
        var("HOME")?.join("Library").join("Caches")
    } else {
        var("XDG_CACHE_HOME").or_else(|| Some(var("HOME")?.join(".cache")))?
    };
    Some(base.join("vln-bench").join("data"))
}

/// The data directory of a command: `explicit` (`--data-dir`), else `$VLN_BENCH_DATA`, else
/// `./data`; when none of these was given or exists, the per-user cache
/// ([`user_cache_data_dir`]), which the first run fills from the pinned sources (or
/// `$VLN_BENCH_MIRROR`) with a progress bar, checksummed and resumable, before the command
/// goes on. A directory named explicitly is never filled behind the user's back.
pub fn data_dir_or_fetch(explicit: Option<&Path>) -> Result<DataDir> {
    let named = explicit.is_some()
        || std::env::var_os(r2r::data_dir::DATA_ENV).is_some_and(|v| !v.is_empty());
    let local = DataDir::locate(explicit);
    if named || local.is_dir() {
        return Ok(DataDir::resolve(explicit)?);
    }
    let Some(cache) = user_cache_data_dir() else {
        return Ok(DataDir::resolve(explicit)?);
    };
    // The manifest is written last, once every file is in place and checked: a cache
    // without the pinned one is new, an interrupted fill, or one filled by an older version
    // from a partial list, and the fetch completes it.
    if !holds_every_pinned_file(&cache) {
        let from = std::env::var(MIRROR_ENV).ok().filter(|s| !s.is_empty());
        eprintln!(
            "no data directory given (--data-dir, ${}) and no ./data: filling {} from {} (once; interrupted, the next run resumes)",
            r2r::data_dir::DATA_ENV,
            cache.display(),
            from.as_deref().unwrap_or("the pinned upstream sources")
        );
        let named_by = from
            .as_deref()
            .map(|f| format!("${MIRROR_ENV}={f}"))
            .unwrap_or_default();
        let report = fetch_with(
            &cache,
            &Source::from_arg(from.as_deref()),
            Checksums::Pinned,
            &named_by,
        )?;
        eprintln!("{}", report.summary(&cache));
    }
    Ok(DataDir::open(cache)?)
}

/// Whether the manifest a fetch left in `dir` lists exactly the pinned files.
fn holds_every_pinned_file(dir: &Path) -> bool {
    let Ok(text) = std::fs::read_to_string(dir.join(MANIFEST_NAME)) else {
        return false;
    };
    let mut listed = parse_manifest(&text).unwrap_or_default();
    let mut wanted = pinned();
    let order =
        |a: &ManifestEntry, b: &ManifestEntry| (&a.path, &a.sha256).cmp(&(&b.path, &b.sha256));
    listed.sort_by(order);
    wanted.sort_by(order);
    listed == wanted
}

/// What a fetch checks every file against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Checksums {
    /// The source's own `MANIFEST.sha256` where it has one (another data set, or a
    /// mirror's own list, named by the user), else the pinned checksums.
    SourceManifest,
    /// The checksums compiled into `r2r`, whatever the source lists: what the per-user
    /// cache is filled against, so that it holds the reference data or nothing.
    Pinned,
}

/// What a completed fetch did.
#[derive(Debug, Clone)]
pub struct FetchReport {
    /// Files copied or downloaded in this run.
    pub fetched: usize,
    /// Files that were already present with the right checksum.
    pub skipped: usize,
    /// Bytes transferred in this run (for a resumed download, only the missing part).
    pub bytes: u64,
    /// Where the checksums came from, in words.
    pub manifest_from: String,
}

impl FetchReport {
    /// The one-line summary printed at the end of a fetch.
    pub fn summary(&self, target: &Path) -> String {
        format!(
            "fetched {} files ({} bytes, {}), skipped {} already present; {} matches {}",
            self.fetched,
            self.bytes,
            HumanBytes(self.bytes),
            self.skipped,
            target.display(),
            self.manifest_from
        )
    }
}

/// Fills `target` (created if needed) with every file of the manifest from `source` (named
/// by `--from`), and writes the manifest used into `target` once every file is in place.
pub fn fetch(target: &Path, source: &Source) -> Result<FetchReport> {
    let named_by = match source {
        Source::Upstream => String::new(),
        Source::Dir(d) => format!("--from {}", d.display()),
        Source::Mirror(u) => format!("--from {u}"),
    };
    fetch_with(target, source, Checksums::SourceManifest, &named_by)
}

/// [`fetch`] against `checksums`, the source named in messages as `named_by` (the flag or
/// variable and its value).
pub fn fetch_with(
    target: &Path,
    source: &Source,
    checksums: Checksums,
    named_by: &str,
) -> Result<FetchReport> {
    let agent = match source {
        Source::Dir(_) => None,
        Source::Upstream | Source::Mirror(_) => Some(new_agent()),
    };
    let (entries, manifest_from) = match checksums {
        Checksums::Pinned => {
            check_source_dir(source, named_by)?;
            (pinned(), PINNED.to_string())
        }
        Checksums::SourceManifest => load_manifest(source, agent.as_ref(), named_by)?,
    };
    let entries = distinct(entries, &manifest_from)?;
    if entries.is_empty() {
        bail!("{manifest_from} lists no files; nothing to fetch");
    }
    let _lock = Lock::dir(target)
        .with_context(|| format!("cannot fill the data directory {}", target.display()))?;

    let progress = progress_bar(entries.len());
    let bytes = AtomicU64::new(0);
    let fetched = AtomicUsize::new(0);
    // Once a file has failed for good no new file is started (offline, the wrong mirror
    // ...): the user hears about it in seconds, and a rerun resumes.
    let given_up = AtomicBool::new(false);
    let ctx = Ctx {
        target,
        source,
        manifest_from: &manifest_from,
        agent: agent.as_ref(),
        progress: &progress,
        bytes: &bytes,
        shown_bytes: Mutex::new(0),
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(THREADS)
        .build()
        .context("cannot start the download threads")?;
    let mut failures: Vec<String> = pool.install(|| {
        entries
            .par_iter()
            .filter_map(|e| {
                if given_up.load(Ordering::Relaxed) {
                    return None;
                }
                let outcome = ctx.fetch_one(e);
                progress.inc(1);
                match outcome {
                    Ok(true) => {
                        fetched.fetch_add(1, Ordering::Relaxed);
                        None
                    }
                    Ok(false) => None,
                    Err(msg) => {
                        given_up.store(true, Ordering::Relaxed);
                        Some(msg)
                    }
                }
            })
            .collect()
    });
    progress.finish_and_clear();

    if !failures.is_empty() {
        failures.sort();
        let more = match failures.len() {
            1 => String::new(),
            n => format!(" (and {} more failed)", n - 1),
        };
        let rerun = match checksums {
            Checksums::SourceManifest => "`vln-bench data fetch`",
            Checksums::Pinned => "the command",
        };
        bail!("{}{more}; rerun {rerun} to resume", failures.swap_remove(0));
    }

    let manifest_path = target.join(MANIFEST_NAME);
    write_atomically(&manifest_path, format_manifest(&entries).as_bytes())
        .with_context(|| format!("cannot write {}", manifest_path.display()))?;
    let fetched = fetched.into_inner();
    Ok(FetchReport {
        fetched,
        skipped: entries.len() - fetched,
        bytes: bytes.into_inner(),
        manifest_from,
    })
}

/// An HTTP agent for many small downloads: no compression (so that a `Range` continues the
/// very bytes the `.part` holds), HTTP errors handled by the caller, bounded waits.
fn new_agent() -> ureq::Agent {
    ureq::Agent::config_builder()
        .http_status_as_error(false)
        .accept_encoding("identity")
        .max_idle_connections(2 * THREADS)
        .max_idle_connections_per_host(2 * THREADS)
        .timeout_connect(Some(Duration::from_secs(30)))
        .timeout_recv_response(Some(Duration::from_secs(60)))
        .timeout_per_read(Some(Duration::from_secs(60)))
        .build()
        .new_agent()
}

fn progress_bar(files: usize) -> ProgressBar {
    let bar = ProgressBar::new(files as u64);
    if let Ok(style) =
        ProgressStyle::with_template("{bar:40} {pos}/{len} files, {msg} [{elapsed_precise}]")
    {
        bar.set_style(style);
    }
    bar.set_message(HumanBytes(0).to_string());
    bar
}

/// How messages name the compiled-in checksums.
const PINNED: &str = "the pinned checksums";

/// Refuses a local source directory that does not exist, naming it as the user did.
fn check_source_dir(source: &Source, named_by: &str) -> Result<()> {
    match source {
        Source::Dir(dir) if !dir.is_dir() => bail!(
            "{named_by}: no such directory (expected a copy of the data directory or an http(s):// mirror URL)"
        ),
        _ => Ok(()),
    }
}

/// The manifest to fetch by and a description of where it came from.
fn load_manifest(
    source: &Source,
    agent: Option<&ureq::Agent>,
    named_by: &str,
) -> Result<(Vec<ManifestEntry>, String)> {
    let pinned_from = || (pinned(), PINNED.to_string());
    check_source_dir(source, named_by)?;
    match source {
        Source::Upstream => Ok(pinned_from()),
        Source::Dir(dir) => {
            let path = dir.join(MANIFEST_NAME);
            if !path.is_file() {
                return Ok(pinned_from());
            }
            let text = std::fs::read_to_string(&path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            let entries =
                parse_manifest(&text).map_err(|m| anyhow::anyhow!("{}: {m}", path.display()))?;
            Ok((entries, format!("the MANIFEST.sha256 of {}", dir.display())))
        }
        Source::Mirror(base) => {
            let url = format!("{base}{MANIFEST_NAME}");
            let agent = agent.context("internal: no HTTP agent for a mirror")?;
            let Some(bytes) = get_optional(agent, &url)? else {
                return Ok(pinned_from());
            };
            let text = String::from_utf8(bytes)
                .map_err(|_| anyhow::anyhow!("{url}: the manifest is not UTF-8 text"))?;
            let entries = parse_manifest(&text).map_err(|m| anyhow::anyhow!("{url}: {m}"))?;
            Ok((entries, format!("the MANIFEST.sha256 of {base}")))
        }
    }
}

/// The entries with each path once, in their order (two workers must never write the same
/// file); a path listed twice with different checksums is an error.
fn distinct(entries: Vec<ManifestEntry>, manifest_from: &str) -> Result<Vec<ManifestEntry>> {
    let mut seen: HashMap<String, String> = HashMap::with_capacity(entries.len());
    let mut out = Vec::with_capacity(entries.len());
    for e in entries {
        match seen.get(&e.path) {
            Some(sum) if *sum == e.sha256 => continue,
            Some(_) => bail!(
                "{manifest_from} lists {} twice with different checksums",
                e.path
            ),
            None => {
                seen.insert(e.path.clone(), e.sha256.clone());
                out.push(e);
            }
        }
    }
    Ok(out)
}

/// The body of `url`, or `None` when the server answers 404; other failures are retried.
fn get_optional(agent: &ureq::Agent, url: &str) -> Result<Option<Vec<u8>>> {
    let mut last = String::new();
    for attempt in 1..=ATTEMPTS {
        if attempt > 1 {
            std::thread::sleep(RETRY_PAUSE * (attempt - 1));
        }
        match agent.get(url).call() {
            Ok(mut resp) => match resp.status().as_u16() {
                200 => match resp.body_mut().read_to_vec() {
                    Ok(bytes) => return Ok(Some(bytes)),
                    Err(e) => last = format!("reading the response failed: {e}"),
                },
                404 => return Ok(None),
                status => last = format!("HTTP status {status}"),
            },
            Err(e) => last = e.to_string(),
        }
    }
    bail!("cannot fetch {url}: {last} (after {ATTEMPTS} attempts)")
}

/// What every worker shares.
struct Ctx<'a> {
    target: &'a Path,
    source: &'a Source,
    /// Where the checksums come from, in words.
    manifest_from: &'a str,
    agent: Option<&'a ureq::Agent>,
    progress: &'a ProgressBar,
    bytes: &'a AtomicU64,
    shown_bytes: Mutex<u64>,
}

/// Why one download attempt failed; the message names neither the file nor the URL.
struct Failed(String);

impl<'a> Ctx<'a> {
    /// Puts one file in place: `Ok(true)` if it was fetched, `Ok(false)` if it was already
    /// there, `Err` a one-line message naming the file and where it came from.
    fn fetch_one(&self, entry: &ManifestEntry) -> std::result::Result<bool, String> {
        let dest = self.target.join(&entry.path);
        if dest.is_file() && sha256_file(&dest).ok().as_deref() == Some(entry.sha256.as_str()) {
            return Ok(false);
        }
        if let Some(parent) = dest.parent() {
            std::fs::create_dir_all(parent)
                .map_err(|e| format!("cannot create {}: {e}", parent.display()))?;
        }
        let part = part_path(&dest);
        match self.source {
            Source::Dir(dir) => {
                let from = dir.join(&entry.path);
                self.copy_local(&from, &part, &dest, entry)
                    .map_err(|Failed(m)| {
                        format!("cannot fetch {} from {}: {m}", entry.path, from.display())
                    })?;
            }
            Source::Upstream | Source::Mirror(_) => {
                let url = match self.source {
                    Source::Mirror(base) => format!("{base}{}", url_path(&entry.path)),
                    _ => upstream_url(&entry.path).ok_or_else(|| {
                        format!("{}: no upstream URL is known for it", entry.path)
                    })?,
                };
                self.download_with_retries(&url, &part, &dest, entry)
                    .map_err(|Failed(m)| format!("cannot fetch {} from {url}: {m}", entry.path))?;
            }
        }
        Ok(true)
    }

    fn copy_local(
        &self,
        from: &Path,
        part: &Path,
        dest: &Path,
        entry: &ManifestEntry,
    ) -> std::result::Result<(), Failed> {
        if !from.is_file() {
            return Err(Failed("no such file in the source directory".into()));
        }
        let n = std::fs::copy(from, part)
            .map_err(|e| Failed(format!("cannot copy to {}: {e}", part.display())))?;
        self.add_bytes(n);
        self.check_and_install(part, dest, entry)
    }

    fn download_with_retries(
        &self,
        url: &str,
        part: &Path,
        dest: &Path,
        entry: &ManifestEntry,
    ) -> std::result::Result<(), Failed> {
        let mut last = Failed(String::new());
        for attempt in 1..=ATTEMPTS {
            if attempt > 1 {
                std::thread::sleep(RETRY_PAUSE * (attempt - 1));
            }
            match self
                .download(url, part)
                .and_then(|()| self.check_and_install(part, dest, entry))
            {
                Ok(()) => return Ok(()),
                Err(e) => last = e,
            }
        }
        Err(Failed(format!("{} (after {ATTEMPTS} attempts)", last.0)))
    }

    /// Brings `part` up to the whole content of `url`, continuing what it already holds
    /// when the server honours a `Range` request. A failed transfer leaves `part` as far as
    /// it got, for the next attempt to continue.
    fn download(&self, url: &str, part: &Path) -> std::result::Result<(), Failed> {
        let have = std::fs::metadata(part).map(|m| m.len()).unwrap_or(0);
        let agent = self
            .agent
            .ok_or_else(|| Failed("internal: no HTTP agent".into()))?;
        let mut req = agent.get(url);
        if have > 0 {
            req = req.header("Range", format!("bytes={have}-"));
        }
        let resp = req.call().map_err(|e| Failed(e.to_string()))?;
        let status = resp.status().as_u16();
        let append = match status {
            200 => false,
            206 if have > 0 => {
                let start = resp
                    .headers()
                    .get("content-range")
                    .and_then(|v| v.to_str().ok())
                    .and_then(content_range_start);
                if start != Some(have) {
                    remove_part(part)?;
                    return Err(Failed(format!(
                        "the server answered a resume from byte {have} with Content-Range {:?}",
                        resp.headers().get("content-range")
                    )));
                }
                true
            }
            416 if have > 0 => {
                // The partial file is not a prefix of the current content: start over.
                remove_part(part)?;
                return Err(Failed(format!(
                    "the server cannot resume from byte {have} (HTTP 416); restarting"
                )));
            }
            status => return Err(Failed(format!("HTTP status {status}"))),
        };
        let file = if append {
            OpenOptions::new().append(true).open(part)
        } else {
            File::create(part)
        }
        .map_err(|e| Failed(format!("cannot write {}: {e}", part.display())))?;
        let mut sink = Counting { file, ctx: self };
        let mut body = resp.into_body().into_reader();
        io::copy(&mut body, &mut sink)
            .map_err(|e| Failed(format!("the transfer broke off: {e}")))?;
        sink.file
            .sync_all()
            .map_err(|e| Failed(format!("cannot write {}: {e}", part.display())))?;
        Ok(())
    }

    /// Renames `part` to `dest` if its checksum is the manifest's; otherwise removes it.
    fn check_and_install(
        &self,
        part: &Path,
        dest: &Path,
        entry: &ManifestEntry,
    ) -> std::result::Result<(), Failed> {
        let got = sha256_file(part)
            .map_err(|e| Failed(format!("cannot read {}: {e}", part.display())))?;
        if got != entry.sha256 {
            remove_part(part)?;
            return Err(Failed(format!(
                "checksum mismatch: the content has sha256 {got}, not {} ({})",
                entry.sha256, self.manifest_from
            )));
        }
        std::fs::rename(part, dest).map_err(|e| {
            Failed(format!(
                "cannot move {} to {}: {e}",
                part.display(),
                dest.display()
            ))
        })
    }

    fn add_bytes(&self, n: u64) {
        let total = self.bytes.fetch_add(n, Ordering::Relaxed) + n;
        if self.progress.is_hidden() {
            return;
        }
        // Threads finish their writes in any order: never show a smaller total than before.
        if let Ok(mut shown) = self.shown_bytes.lock() {
            if total > *shown {
                *shown = total;
                self.progress.set_message(HumanBytes(total).to_string());
            }
        }
    }
}

/// A file writer that counts what it writes into the shared byte total.
struct Counting<'a, 'b> {
    file: File,
    ctx: &'a Ctx<'b>,
}

impl Write for Counting<'_, '_> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.file.write(buf)?;
        self.ctx.add_bytes(n as u64);
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.file.flush()
    }
}

fn remove_part(part: &Path) -> std::result::Result<(), Failed> {
    match std::fs::remove_file(part) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(Failed(format!("cannot remove {}: {e}", part.display()))),
    }
}

/// `dir/name` → `dir/name.part`.
fn part_path(dest: &Path) -> PathBuf {
    let mut name = dest
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(".part");
    dest.with_file_name(name)
}

/// The first byte of a `Content-Range: bytes START-END/TOTAL` header.
fn content_range_start(value: &str) -> Option<u64> {
    let rest = value.trim().strip_prefix("bytes")?.trim_start();
    let (start, _) = rest.split_once('-')?;
    start.trim().parse().ok()
}

/// A relative data-dir path as a URL path: every byte outside the unreserved set (and
/// `/`) percent-encoded.
fn url_path(rel: &str) -> String {
    let mut out = String::with_capacity(rel.len());
    for b in rel.bytes() {
        if b.is_ascii_alphanumeric() || matches!(b, b'-' | b'.' | b'_' | b'~' | b'/') {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

/// Writes `bytes` to `path` through a temporary file and a rename.
fn write_atomically(path: &Path, bytes: &[u8]) -> io::Result<()> {
    r2r::fs::write_atomic(path, bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sources_are_told_apart() {
        assert_eq!(Source::from_arg(None), Source::Upstream);
        assert_eq!(
            Source::from_arg(Some("http://h:1/data")),
            Source::Mirror("http://h:1/data/".into())
        );
        assert_eq!(
            Source::from_arg(Some("https://h/d/")),
            Source::Mirror("https://h/d/".into())
        );
        assert_eq!(
            Source::from_arg(Some("../shared/data")),
            Source::Dir(PathBuf::from("../shared/data"))
        );
    }

    #[test]
    fn repeated_manifest_paths_are_merged_or_refused() {
        let e = |p: &str, c: char| ManifestEntry {
            path: p.into(),
            sha256: c.to_string().repeat(64),
        };
        let merged = distinct(vec![e("b", '1'), e("a", '2'), e("b", '1')], "m").unwrap();
        assert_eq!(merged, vec![e("b", '1'), e("a", '2')]);
        let err = distinct(vec![e("b", '1'), e("b", '2')], "m").unwrap_err();
        assert!(err.to_string().contains("lists b twice"), "{err}");
    }

    #[test]
    fn content_range_and_url_paths() {
        assert_eq!(content_range_start("bytes 100-199/200"), Some(100));
        assert_eq!(content_range_start("bytes */200"), None);
        assert_eq!(content_range_start("garbage"), None);
        assert_eq!(url_path("R2R/R2R_train.json"), "R2R/R2R_train.json");
        assert_eq!(url_path("a b/c#d"), "a%20b/c%23d");
        assert_eq!(
            part_path(Path::new("x/y.json")),
            PathBuf::from("x/y.json.part")
        );
    }
}
