//! End-to-end tests of `vln-bench data fetch|verify|stats` on the synthetic world: from a
//! local copy, from a loopback HTTP mirror (with and without `Range` support), and the
//! failures a user can run into.

mod common;

use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::{Arc, Mutex};

use common::{assert_ok, assert_one_line_error, bin, run, stderr, stdout};
use r2r::manifest::{parse_manifest, ManifestEntry};

const SEED: u64 = 11;

fn s(p: &Path) -> &str {
    p.to_str().expect("temp paths are UTF-8")
}

/// A fresh synthetic world in a temp dir.
fn world() -> (tempfile::TempDir, Vec<ManifestEntry>) {
    let dir = tempfile::tempdir().unwrap();
    r2r::synthetic::write(dir.path(), SEED).unwrap();
    let text = std::fs::read_to_string(dir.path().join("MANIFEST.sha256")).unwrap();
    let entries = parse_manifest(&text).unwrap();
    assert!(entries.len() > 10);
    (dir, entries)
}

/// Every manifest file of `b` has the same bytes as in `a`.
fn assert_same_files(a: &Path, b: &Path, entries: &[ManifestEntry]) {
    for e in entries {
        let x = std::fs::read(a.join(&e.path)).unwrap();
        let y = std::fs::read(b.join(&e.path))
            .unwrap_or_else(|err| panic!("{} in {}: {err}", e.path, b.display()));
        assert!(x == y, "{} differs", e.path);
        assert!(
            !b.join(format!("{}.part", e.path)).exists(),
            "{}.part left",
            e.path
        );
    }
}

/// `data verify` against the synthetic world's own checksums (the pinned ones are the
/// reference data's).
fn verify(dir: &Path) -> Output {
    let manifest = dir.join("MANIFEST.sha256");
    run(&[
        "--data-dir",
        s(dir),
        "data",
        "verify",
        "--manifest",
        s(&manifest),
    ])
}

/// The numbers of the summary line
/// `fetched N files (B bytes, ...), skipped M already present; ...`: (N, M, B).
fn summary_counts(out: &Output) -> (usize, usize, u64) {
    let text = stdout(out);
    let line = text
        .lines()
        .find(|l| l.starts_with("fetched "))
        .unwrap_or_else(|| panic!("no summary line in {text:?}"));
    let number_after = |key: &str| -> u64 {
        let at = line
            .find(key)
            .unwrap_or_else(|| panic!("no {key:?} in {line:?}"));
        line[at + key.len()..]
            .split(|c: char| !c.is_ascii_digit())
            .next()
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no number after {key:?} in {line:?}"))
    };
    (
        number_after("fetched ") as usize,
        number_after("skipped ") as usize,
        number_after(" files ("),
    )
}

fn total_size(dir: &Path, entries: &[ManifestEntry]) -> u64 {
    entries
        .iter()
        .map(|e| std::fs::metadata(dir.join(&e.path)).unwrap().len())
        .sum()
}

/// One request the mirror saw: the path below the root and the `Range` header, if any.
#[derive(Debug, Clone)]
struct Logged {
    path: String,
    range: Option<String>,
}

/// A loopback HTTP/1.1 server publishing `root`, logging every request.
///
/// It serves each connection on its own thread, keep-alive included. (tiny_http 0.12 was
/// tried first: its connection thread pool can leave a new connection unserved while its
/// threads wait on idle keep-alive connections, which stalled a download until the client's
/// read timeout.)
struct Mirror {
    url: String,
    log: Arc<Mutex<Vec<Logged>>>,
}

impl Mirror {
    fn start(root: PathBuf, ranges: bool) -> Mirror {
        Mirror::start_cutting(root, ranges, None)
    }

    /// Like [`Mirror::start`], but the first answer for `cut` breaks off half-way: the
    /// connection closes after half of the announced body.
    fn start_cutting(root: PathBuf, ranges: bool, cut: Option<&str>) -> Mirror {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let log = Arc::new(Mutex::new(Vec::new()));
        let seen = Arc::clone(&log);
        let root = Arc::new(root);
        let cut = Arc::new(Mutex::new(cut.map(str::to_string)));
        std::thread::spawn(move || {
            for conn in listener.incoming() {
                let Ok(conn) = conn else { continue };
                let (root, seen, cut) = (Arc::clone(&root), Arc::clone(&seen), Arc::clone(&cut));
                std::thread::spawn(move || {
                    let _ = serve_connection(conn, &root, &seen, ranges, &cut);
                });
            }
        });
        Mirror {
            url: format!("http://{addr}/"),
            log,
        }
    }

    fn take_log(&self) -> Vec<Logged> {
        std::mem::take(&mut *self.log.lock().unwrap())
    }
}

/// Answers the GET requests of one connection until the client closes it.
fn serve_connection(
    conn: TcpStream,
    root: &Path,
    log: &Mutex<Vec<Logged>>,
    ranges: bool,
    cut: &Mutex<Option<String>>,
) -> std::io::Result<()> {
    let mut reader = BufReader::new(conn.try_clone()?);
    let mut writer = conn;
    loop {
        let mut request_line = String::new();
        if reader.read_line(&mut request_line)? == 0 {
            return Ok(());
        }
        let mut range = None;
        loop {
            let mut header = String::new();
            if reader.read_line(&mut header)? == 0 {
                return Ok(());
            }
            let header = header.trim_end();
            if header.is_empty() {
                break;
            }
            if let Some((name, value)) = header.split_once(':') {
                if name.trim().eq_ignore_ascii_case("range") {
                    range = Some(value.trim().to_string());
                }
            }
        }
        let target = request_line.split_whitespace().nth(1).unwrap_or("/");
        let path = target.trim_start_matches('/').to_string();
        log.lock().unwrap().push(Logged {
            path: path.clone(),
            range: range.clone(),
        });
        let (status, extra, body) = respond(root, &path, if ranges { range } else { None });
        write!(
            writer,
            "HTTP/1.1 {status}\r\nContent-Length: {}\r\n{extra}\r\n",
            body.len()
        )?;
        let cut_now = {
            let mut cut = cut.lock().unwrap();
            let hit = cut.as_deref() == Some(path.as_str());
            if hit {
                *cut = None;
            }
            hit
        };
        if cut_now {
            writer.write_all(&body[..body.len() / 2])?;
            writer.flush()?;
            return Ok(());
        }
        writer.write_all(&body)?;
        writer.flush()?;
    }
}

/// Status line tail, extra header lines and body for a request of `path`.
fn respond(root: &Path, path: &str, range: Option<String>) -> (&'static str, String, Vec<u8>) {
    let not_found = || ("404 Not Found", String::new(), b"not found".to_vec());
    if path.split('/').any(|c| c == ".." || c.is_empty()) {
        return not_found();
    }
    let Ok(data) = std::fs::read(root.join(path)) else {
        return not_found();
    };
    let start = range
        .as_deref()
        .and_then(|r| r.strip_prefix("bytes="))
        .and_then(|r| r.strip_suffix('-'))
        .and_then(|n| n.parse::<usize>().ok());
    match start {
        None => ("200 OK", String::new(), data),
        Some(n) if n >= data.len() => (
            "416 Range Not Satisfiable",
            format!("Content-Range: bytes */{}\r\n", data.len()),
            Vec::new(),
        ),
        Some(n) => (
            "206 Partial Content",
            format!(
                "Content-Range: bytes {n}-{}/{}\r\n",
                data.len() - 1,
                data.len()
            ),
            data[n..].to_vec(),
        ),
    }
}

#[test]
fn fetch_from_a_local_copy_fills_an_empty_dir() {
    let (src, entries) = world();
    let tmp = tempfile::tempdir().unwrap();
    let target = tmp.path().join("new").join("data");

    let out = run(&[
        "--data-dir",
        s(&target),
        "data",
        "fetch",
        "--from",
        s(src.path()),
    ]);
    assert_ok(&out);
    assert_eq!(
        summary_counts(&out),
        (entries.len(), 0, total_size(src.path(), &entries))
    );
    assert_same_files(src.path(), &target, &entries);
    assert_eq!(
        std::fs::read_to_string(target.join("MANIFEST.sha256")).unwrap(),
        std::fs::read_to_string(src.path().join("MANIFEST.sha256")).unwrap()
    );
    let v = verify(&target);
    assert_ok(&v);
    assert!(stdout(&v).starts_with("ok: "), "{}", stdout(&v));

    // A second run has nothing to do.
    let again = run(&[
        "--data-dir",
        s(&target),
        "data",
        "fetch",
        "--from",
        s(src.path()),
    ]);
    assert_ok(&again);
    assert_eq!(summary_counts(&again), (0, entries.len(), 0));
}

#[test]
fn fetch_target_follows_the_environment_then_the_working_dir() {
    let (src, entries) = world();
    let tmp = tempfile::tempdir().unwrap();

    let via_env = tmp.path().join("env-data");
    let out = bin()
        .env("VLN_BENCH_DATA", &via_env)
        .args(["data", "fetch", "--from", s(src.path())])
        .output()
        .unwrap();
    assert_ok(&out);
    assert_same_files(src.path(), &via_env, &entries);

    let cwd = tmp.path().join("cwd");
    std::fs::create_dir(&cwd).unwrap();
    let out = bin()
        .current_dir(&cwd)
        .args(["data", "fetch", "--from", s(src.path())])
        .output()
        .unwrap();
    assert_ok(&out);
    assert_same_files(src.path(), &cwd.join("data"), &entries);
}

fn http_fetch_repairs_what_is_broken(ranges: bool) {
    let (src, entries) = world();
    let mirror = Mirror::start(src.path().to_path_buf(), ranges);
    let tmp = tempfile::tempdir().unwrap();
    let target = tmp.path().join("data");
    let fetch = || {
        run(&[
            "--data-dir",
            s(&target),
            "data",
            "fetch",
            "--from",
            &mirror.url,
        ])
    };

    let out = fetch();
    assert_ok(&out);
    assert_eq!(
        summary_counts(&out),
        (entries.len(), 0, total_size(src.path(), &entries))
    );
    assert_same_files(src.path(), &target, &entries);
    assert_ok(&verify(&target));
    let first = mirror.take_log();
    assert_eq!(first.len(), entries.len() + 1, "{first:?}");
    assert!(first.iter().all(|r| r.range.is_none()), "{first:?}");

    // Break three files: one corrupted, one deleted, one interrupted half-way.
    let corrupt = "connectivity/scans.txt";
    let deleted = "matterport/mpcat40.tsv";
    let resumed = "R2R/R2R_train.json";
    std::fs::write(target.join(corrupt), "not the scans\n").unwrap();
    std::fs::remove_file(target.join(deleted)).unwrap();
    let full = std::fs::read(src.path().join(resumed)).unwrap();
    let half = full.len() / 2;
    assert!(half > 0);
    std::fs::remove_file(target.join(resumed)).unwrap();
    std::fs::write(target.join(format!("{resumed}.part")), &full[..half]).unwrap();
    let v = verify(&target);
    assert_eq!(v.status.code(), Some(2));
    assert!(stderr(&v).contains(corrupt), "{}", stderr(&v));

    let out = fetch();
    assert_ok(&out);
    let size = |p: &str| std::fs::metadata(src.path().join(p)).unwrap().len();
    // With ranges only the missing half of the interrupted file travels; without, all of it.
    let resumed_bytes = if ranges {
        size(resumed) - half as u64
    } else {
        size(resumed)
    };
    assert_eq!(
        summary_counts(&out),
        (
            3,
            entries.len() - 3,
            size(corrupt) + size(deleted) + resumed_bytes
        )
    );
    assert_same_files(src.path(), &target, &entries);
    assert_ok(&verify(&target));

    // Only the manifest and the three broken files were asked for; the interrupted one with
    // a range starting where its `.part` ended (a server without range support answers
    // that request with the whole file).
    let mut asked: Vec<String> = mirror
        .take_log()
        .into_iter()
        .map(|r| format!("{} {:?}", r.path, r.range))
        .collect();
    asked.sort();
    let mut expected = vec![
        "MANIFEST.sha256 None".to_string(),
        format!("{corrupt} None"),
        format!("{deleted} None"),
        format!("{resumed} Some(\"bytes={half}-\")"),
    ];
    expected.sort();
    assert_eq!(asked, expected);
}

#[test]
fn http_fetch_resumes_with_range_requests() {
    http_fetch_repairs_what_is_broken(true);
}

#[test]
fn http_fetch_restarts_when_the_server_ignores_ranges() {
    http_fetch_repairs_what_is_broken(false);
}

#[test]
fn a_transfer_that_breaks_off_is_continued_in_the_same_run() {
    let (src, entries) = world();
    let name = "connectivity/synthA_connectivity.json";
    let mirror = Mirror::start_cutting(src.path().to_path_buf(), true, Some(name));
    let tmp = tempfile::tempdir().unwrap();
    let target = tmp.path().join("data");

    let out = run(&[
        "--data-dir",
        s(&target),
        "data",
        "fetch",
        "--from",
        &mirror.url,
    ]);
    assert_ok(&out);
    assert_same_files(src.path(), &target, &entries);
    // Each byte travelled once: the retry asked only for the second half.
    assert_eq!(
        summary_counts(&out),
        (entries.len(), 0, total_size(src.path(), &entries))
    );
    let half = std::fs::metadata(src.path().join(name)).unwrap().len() / 2;
    let asks: Vec<Option<String>> = mirror
        .take_log()
        .into_iter()
        .filter(|r| r.path == name)
        .map(|r| r.range)
        .collect();
    assert_eq!(asks, vec![None, Some(format!("bytes={half}-"))]);
}

#[test]
fn a_stale_part_file_is_discarded_and_the_file_fetched_whole() {
    let (src, entries) = world();
    let mirror = Mirror::start(src.path().to_path_buf(), true);
    let tmp = tempfile::tempdir().unwrap();
    let target = tmp.path().join("data");
    let name = "R2R/R2R_val_seen.json";
    std::fs::create_dir_all(target.join("R2R")).unwrap();
    // Not a prefix of the real content: resuming it gives a checksum mismatch, after which
    // the file is fetched from the start.
    std::fs::write(target.join(format!("{name}.part")), b"[{\"garbage\": 1").unwrap();

    let out = run(&[
        "--data-dir",
        s(&target),
        "data",
        "fetch",
        "--from",
        &mirror.url,
    ]);
    assert_ok(&out);
    assert_same_files(src.path(), &target, &entries);
    let asks: Vec<Logged> = mirror
        .take_log()
        .into_iter()
        .filter(|r| r.path == name)
        .collect();
    assert_eq!(asks.len(), 2, "{asks:?}");
    assert!(
        asks[0].range.is_some() && asks[1].range.is_none(),
        "{asks:?}"
    );
}

#[test]
fn a_mirror_with_a_wrong_file_fails_naming_it() {
    let (src, _) = world();
    let bad = "connectivity/scans.txt";
    // Changed after the manifest was written, so it no longer matches.
    std::fs::write(src.path().join(bad), "synthA\nsynthB\nsynthC\n").unwrap();
    let mirror = Mirror::start(src.path().to_path_buf(), true);
    let tmp = tempfile::tempdir().unwrap();
    let target = tmp.path().join("data");

    let out = run(&[
        "--data-dir",
        s(&target),
        "data",
        "fetch",
        "--from",
        &mirror.url,
    ]);
    let line = assert_one_line_error(&out);
    assert!(line.contains(bad), "{line}");
    assert!(line.contains(&format!("{}{bad}", mirror.url)), "{line}");
    assert!(line.contains("checksum"), "{line}");
    // It was retried, and the incomplete target has no manifest that would make it look whole.
    let tries = mirror.take_log().iter().filter(|r| r.path == bad).count();
    assert_eq!(tries, 3);
    assert!(!target.join("MANIFEST.sha256").exists());
    assert!(!target.join(bad).exists());
    assert!(!target.join(format!("{bad}.part")).exists());
}

#[test]
fn a_mirror_missing_a_file_fails_naming_it() {
    let (src, _) = world();
    let gone = "matterport/category_mapping.tsv";
    std::fs::remove_file(src.path().join(gone)).unwrap();
    let mirror = Mirror::start(src.path().to_path_buf(), true);
    let tmp = tempfile::tempdir().unwrap();
    let target = tmp.path().join("data");

    let out = run(&[
        "--data-dir",
        s(&target),
        "data",
        "fetch",
        "--from",
        &mirror.url,
    ]);
    let line = assert_one_line_error(&out);
    assert!(line.contains(gone) && line.contains("404"), "{line}");
}

#[test]
fn fetch_from_a_missing_dir_fails_naming_it() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("no-such-copy");
    let target = tmp.path().join("data");
    let out = run(&[
        "--data-dir",
        s(&target),
        "data",
        "fetch",
        "--from",
        s(&missing),
    ]);
    let line = assert_one_line_error(&out);
    assert!(line.contains(s(&missing)), "{line}");
    assert!(!target.exists());
}

#[test]
fn fetch_from_a_local_copy_missing_a_file_fails_naming_it() {
    let (src, _) = world();
    let gone = "R2R/R2R_test.json";
    std::fs::remove_file(src.path().join(gone)).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let target = tmp.path().join("data");
    let out = run(&[
        "--data-dir",
        s(&target),
        "data",
        "fetch",
        "--from",
        s(src.path()),
    ]);
    let line = assert_one_line_error(&out);
    assert!(line.contains(gone), "{line}");
    assert!(!target.join("MANIFEST.sha256").exists());
}

#[test]
fn verify_passes_on_the_synthetic_world_and_names_a_corrupted_file() {
    let (src, entries) = world();
    let out = verify(src.path());
    assert_ok(&out);
    assert!(
        stdout(&out).contains(&format!("{} files", entries.len())),
        "{}",
        stdout(&out)
    );

    let bad = "REVERIE/BBox";
    let victim = entries
        .iter()
        .find(|e| e.path.starts_with(bad))
        .unwrap()
        .path
        .clone();
    std::fs::write(src.path().join(&victim), "{}").unwrap();
    let out = verify(src.path());
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(err.contains(&victim), "{err}");
    assert!(err.lines().last().unwrap().starts_with("error: "), "{err}");
}

#[test]
fn stats_counts_the_synthetic_world() {
    let (src, _) = world();
    let out = run(&["--data-dir", s(src.path()), "data", "stats", "--json"]);
    assert_ok(&out);
    let stats: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(stats["scans"], 2, "{stats}");
    assert!(
        stats["included_viewpoints"].as_u64().unwrap() > 10,
        "{stats}"
    );
    assert_eq!(stats["unmapped_object_names"], 0, "{stats}");

    let table = run(&["--data-dir", s(src.path()), "data", "stats"]);
    assert_ok(&table);
    assert!(stdout(&table).contains("scans: 2"), "{}", stdout(&table));
}

#[test]
fn a_missing_data_dir_says_how_to_get_the_data() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("nonexistent");
    for args in [
        vec!["--data-dir", s(&missing), "data", "stats"],
        vec!["--data-dir", s(&missing), "data", "verify"],
        vec![
            "--data-dir",
            s(&missing),
            "eval",
            "--split",
            "val_unseen",
            "predictions.json",
        ],
    ] {
        let out = run(&args);
        let line = assert_one_line_error(&out);
        assert!(line.contains(s(&missing)), "{args:?}: {line}");
        assert!(line.contains("vln-bench data fetch"), "{args:?}: {line}");
    }
}

#[test]
fn stats_of_the_real_data_match_the_data_readme() {
    let data = common::real_data();
    let out = run(&[
        "--data-dir",
        s(&data),
        "data",
        "stats",
        "--json",
        "--timing",
    ]);
    assert_ok(&out);
    let v: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(v["scans"], 90);
    assert_eq!(v["included_viewpoints"], 10567);
    for (split, paths, instructions, scans) in [
        ("train", 4675, 14039, 61),
        ("val_seen", 340, 1021, 56),
        ("val_unseen", 783, 2349, 11),
        ("test", 1391, 4173, 18),
    ] {
        assert_eq!(v["splits"][split]["paths"], paths, "{split}");
        assert_eq!(v["splits"][split]["instructions"], instructions, "{split}");
        assert_eq!(v["splits"][split]["scans"], scans, "{split}");
    }
    assert_eq!(v["unmapped_object_names"], 0);
    assert!(stderr(&out).contains("timing: total:"));
}

/// A fresh machine: no --data-dir, no $VLN_BENCH_DATA, no ./data. The first command fills
/// the per-user cache ($XDG_CACHE_HOME/vln-bench/data on Linux) from the mirror, checked
/// against the pinned checksums, and goes on; the next one uses it as it is; an interrupted
/// fill is resumed. The mirror serves the real data: the cache takes nothing else (a
/// synthetic world's files do not match the pinned checksums, whatever list it carries).
#[cfg(target_os = "linux")]
#[test]
fn a_first_run_without_data_fills_the_user_cache_and_goes_on() {
    let real = common::real_data();
    let manifest = std::fs::read_to_string(real.join("MANIFEST.sha256")).unwrap();
    let entries = parse_manifest(&manifest).unwrap();
    let mirror = Mirror::start(real.clone(), true);
    let tmp = tempfile::tempdir().unwrap();
    let cwd = tmp.path().join("work");
    std::fs::create_dir(&cwd).unwrap();
    let cache = tmp.path().join("cache");
    let stats = || {
        bin()
            .current_dir(&cwd)
            .env("XDG_CACHE_HOME", &cache)
            .env("VLN_BENCH_MIRROR", &mirror.url)
            .args(["data", "stats", "--json"])
            .output()
            .unwrap()
    };
    let data = cache.join("vln-bench").join("data");

    let out = stats();
    assert_ok(&out);
    let printed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(printed["scans"], 90, "{printed}");
    assert!(stderr(&out).contains(s(&data)), "{}", stderr(&out));
    assert_same_files(&real, &data, &entries);
    // Every file was asked for, and no list of the mirror's: the checksums are pinned.
    let asked = mirror.take_log();
    assert_eq!(asked.len(), entries.len());
    assert!(asked.iter().all(|l| l.path != "MANIFEST.sha256"));
    assert!(!cwd.join("data").exists());

    // Filled once: the next command reads the cache without a request.
    assert_ok(&stats());
    assert!(mirror.take_log().is_empty());

    // An interrupted fill (no manifest yet, a file missing) is resumed: only what is
    // missing is fetched.
    let victim = &entries[entries.len() / 2].path;
    std::fs::remove_file(data.join(victim)).unwrap();
    std::fs::remove_file(data.join("MANIFEST.sha256")).unwrap();
    assert_ok(&stats());
    let fetched: Vec<String> = mirror.take_log().into_iter().map(|l| l.path).collect();
    assert_eq!(fetched, vec![victim.clone()]);
    assert_same_files(&real, &data, &entries);

    // A directory named explicitly is never filled behind the user's back.
    let named = tmp.path().join("named");
    let out = bin()
        .current_dir(&cwd)
        .env("XDG_CACHE_HOME", &cache)
        .env("VLN_BENCH_MIRROR", &mirror.url)
        .args(["--data-dir", s(&named), "data", "stats"])
        .output()
        .unwrap();
    assert_one_line_error(&out);
    assert!(!named.exists());
}
