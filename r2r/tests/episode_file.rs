//! Episode files as splits: a copy of a built-in split loads as that split's episodes, and
//! every malformed file is a one-line error naming the entry.

use std::path::{Path, PathBuf};

use r2r::episode_file::{load_episode_file, EpisodeFile, SplitArg, SplitSource};
use r2r::manifest::sha256_bytes;
use r2r::{DataDir, Dataset, R2rPath, Split};

struct World {
    _tmp: tempfile::TempDir,
    data: DataDir,
    dir: PathBuf,
}

fn world() -> World {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("data");
    r2r::synthetic::write(&root, 5).unwrap();
    let dir = tmp.path().join("files");
    std::fs::create_dir(&dir).unwrap();
    World {
        data: DataDir::open(&root).unwrap(),
        dir,
        _tmp: tmp,
    }
}

impl World {
    fn paths(&self, split: Split) -> Vec<R2rPath> {
        Dataset::load(&self.data, split).unwrap().paths
    }

    fn write(&self, name: &str, text: &str) -> PathBuf {
        let path = self.dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    fn write_paths(&self, name: &str, paths: &[R2rPath]) -> PathBuf {
        self.write(name, &serde_json::to_string(paths).unwrap())
    }

    /// The error of loading `file`, which must be one line naming the file.
    fn error(&self, file: &Path) -> String {
        let err = load_episode_file(&self.data, file).unwrap_err().to_string();
        assert!(!err.contains('\n'), "more than one line: {err}");
        assert!(err.starts_with(&file.display().to_string()), "{err}");
        err
    }
}

fn assert_names(err: &str, parts: &[&str]) {
    for p in parts {
        assert!(err.contains(p), "{err:?} does not name {p:?}");
    }
}

#[test]
fn a_copy_of_a_split_loads_as_its_episodes() {
    let w = world();
    for (split, environments) in [
        (Split::ValSeen, Split::ValSeen),
        (Split::ValUnseen, Split::ValUnseen),
    ] {
        let builtin = Dataset::load(&w.data, split).unwrap();
        let bytes = std::fs::read(w.data.split_file(split.name())).unwrap();
        let copy = w.dir.join(format!("copy_of_{split}.json"));
        std::fs::write(&copy, &bytes).unwrap();
        let (dataset, graphs) = load_episode_file(&w.data, &copy).unwrap();
        assert_eq!(dataset.paths, builtin.paths);
        let ids = |d: &Dataset| d.episodes().map(|e| e.instr_id()).collect::<Vec<_>>();
        assert_eq!(ids(&dataset), ids(&builtin));
        assert_eq!(
            graphs.keys().cloned().collect::<Vec<_>>(),
            builtin.scans(),
            "graphs of exactly its scans"
        );
        assert_eq!(dataset.split, environments);
        let file = EpisodeFile {
            path: copy.clone(),
            sha256: sha256_bytes(&bytes),
        };
        assert_eq!(dataset.source(), SplitSource::File(file.clone()));
        assert_eq!(dataset.file(), Some(&file));
        assert_eq!(dataset.label(), copy.display().to_string());
        assert_eq!(
            dataset.describe(),
            format!("episode file {}", copy.display())
        );
        assert_eq!(builtin.source(), SplitSource::Split(split));
        assert_eq!(builtin.describe(), format!("the {split} split"));
        // Through the --split value, both ways.
        let by_name: SplitArg = split.name().parse().unwrap();
        let by_file: SplitArg = copy.to_str().unwrap().parse().unwrap();
        let (a, ga) = by_name.load(&w.data).unwrap();
        let (b, gb) = by_file.load(&w.data).unwrap();
        assert_eq!(a.paths, b.paths);
        assert_eq!(ga.keys().collect::<Vec<_>>(), gb.keys().collect::<Vec<_>>());
        assert_eq!(a.source(), SplitSource::Split(split));
        assert_ne!(a.source(), b.source());
        let half = b.with_paths(b.paths[..2].to_vec()).unwrap();
        assert_eq!((half.source(), half.split), (b.source(), b.split));
        assert_eq!(half.paths.len(), 2);
    }
}

#[test]
fn files_with_paths_on_both_kinds_of_scans_are_unseen() {
    let w = world();
    let mut paths = w.paths(Split::ValSeen);
    paths.extend(w.paths(Split::ValUnseen));
    let file = w.write_paths("mixed.json", &paths);
    let (dataset, graphs) = load_episode_file(&w.data, &file).unwrap();
    assert_eq!(dataset.split, Split::ValUnseen);
    assert_eq!(graphs.len(), 2);
    assert_eq!(dataset.paths.len(), paths.len());
}

#[test]
fn an_edited_file_has_another_checksum() {
    let w = world();
    let mut paths = w.paths(Split::ValSeen);
    let a = w.write_paths("a.json", &paths);
    paths[0].instructions[0].push_str(" Then stop.");
    let b = w.write_paths("b.json", &paths);
    let (da, _) = load_episode_file(&w.data, &a).unwrap();
    let (db, _) = load_episode_file(&w.data, &b).unwrap();
    assert_ne!(da.source(), db.source());
    let moved = w.dir.join("moved.json");
    std::fs::copy(&a, &moved).unwrap();
    let (dm, _) = load_episode_file(&w.data, &moved).unwrap();
    // A moved copy holds the same episodes: a run over it resumes.
    assert_eq!(da.source(), dm.source());
    assert_ne!(da.source().label(), dm.source().label());
}

#[test]
fn unknown_scans_are_named() {
    let w = world();
    let mut paths = w.paths(Split::ValSeen);
    paths[2].scan = "noSuchScan".to_string();
    let id = paths[2].path_id.to_string();
    let err = w.error(&w.write_paths("scan.json", &paths));
    assert_names(&err, &["entry 2", &id, "unknown scan", "noSuchScan"]);
}

#[test]
fn unknown_and_excluded_viewpoints_are_named() {
    let w = world();
    let mut paths = w.paths(Split::ValSeen);
    paths[1].path[1] = "0123456789abcdef0123456789abcdef".to_string();
    let err = w.error(&w.write_paths("viewpoint.json", &paths));
    assert_names(
        &err,
        &[
            "entry 1",
            &paths[1].path_id.to_string(),
            "step 1",
            "0123456789abcdef0123456789abcdef",
            "not a viewpoint",
            &paths[1].scan,
        ],
    );
    // The grid's excluded viewpoint is in the connectivity file but not in the graph.
    let graph = r2r::connectivity::load_graph(&w.data, "synthA").unwrap();
    let raw = std::fs::read(w.data.connectivity_file("synthA")).unwrap();
    let raw = r2r::connectivity::parse_connectivity(&raw).unwrap();
    let excluded = raw.iter().find(|v| !v.included).unwrap().image_id.clone();
    assert!(graph.is_excluded(&excluded));
    let mut paths = w.paths(Split::ValSeen);
    let last = paths[0].path.len() - 1;
    paths[0].path[last] = excluded.clone();
    let err = w.error(&w.write_paths("excluded.json", &paths));
    assert_names(&err, &["entry 0", &excluded, "excludes"]);
}

#[test]
fn steps_that_are_not_single_moves_are_named() {
    let w = world();
    let graph = r2r::connectivity::load_graph(&w.data, "synthA").unwrap();
    let mut paths = w.paths(Split::ValSeen);
    let start = graph.node(&paths[3].path[0]).unwrap();
    let far = (0..graph.len() as u32)
        .find(|&n| n != start && !graph.is_adjacent(start, n))
        .unwrap();
    paths[3].path[1] = graph.id(far).to_string();
    let err = w.error(&w.write_paths("jump.json", &paths));
    assert_names(
        &err,
        &[
            "entry 3",
            &paths[3].path_id.to_string(),
            "steps 0 and 1",
            &paths[3].path[0],
            graph.id(far),
            "not adjacent",
        ],
    );
    let mut paths = w.paths(Split::ValSeen);
    let again = paths[0].path[0].clone();
    paths[0].path.insert(1, again.clone());
    let err = w.error(&w.write_paths("repeat.json", &paths));
    assert_names(&err, &["entry 0", "steps 0 and 1", &again]);
}

#[test]
fn empty_paths_and_instructions_are_named() {
    let w = world();
    type Edit = fn(&mut R2rPath);
    let cases: [(&str, Edit, &str); 4] = [
        ("no_viewpoints", |p| p.path.clear(), "no viewpoints"),
        (
            "no_instructions",
            |p| p.instructions.clear(),
            "no instructions",
        ),
        (
            "empty_instruction",
            |p| p.instructions[1] = String::new(),
            "instruction 1 is empty",
        ),
        (
            "blank_instruction",
            |p| p.instructions[0] = " \n\t".to_string(),
            "instruction 0 is empty",
        ),
    ];
    for (name, edit, says) in cases {
        let mut paths = w.paths(Split::ValSeen);
        edit(&mut paths[1]);
        let err = w.error(&w.write_paths(&format!("{name}.json"), &paths));
        assert_names(&err, &["entry 1", &paths[1].path_id.to_string(), says]);
    }
}

#[test]
fn duplicate_path_ids_name_both_entries() {
    let w = world();
    let mut paths = w.paths(Split::ValSeen);
    paths[3].path_id = paths[1].path_id;
    let err = w.error(&w.write_paths("dup.json", &paths));
    assert_names(
        &err,
        &[
            "entry 3",
            &format!("path_id {} appears twice", paths[1].path_id),
            "entry 1",
        ],
    );
}

#[test]
fn the_first_bad_entry_in_file_order_is_named() {
    let w = world();
    let mut paths = w.paths(Split::ValSeen);
    paths[3].scan = "noSuchScan".to_string();
    paths[2].instructions.clear();
    let err = w.error(&w.write_paths("two.json", &paths));
    assert_names(&err, &["entry 2", "no instructions"]);
}

#[test]
fn files_that_are_not_episode_lists_are_refused() {
    let w = world();
    for (name, text, says) in [
        ("empty.json", "[]", "holds no episodes"),
        (
            "not_json.json",
            "[{\"scan\": ",
            "not an R2R-format episode file",
        ),
        (
            "object.json",
            "{\"scan\": \"synthA\"}",
            "not an R2R-format episode file",
        ),
        (
            "no_path.json",
            r#"[{"scan": "synthA", "path_id": 1, "heading": 0.0, "instructions": ["go"]}]"#,
            "missing field `path`",
        ),
        (
            "negative_id.json",
            r#"[{"scan": "synthA", "path_id": -1, "path": [], "heading": 0.0, "instructions": ["go"]}]"#,
            "not an R2R-format episode file",
        ),
    ] {
        let err = w.error(&w.write(name, text));
        assert_names(&err, &[says]);
    }
    let missing = w.dir.join("missing.json");
    let err = w.error(&missing);
    assert_names(&err, &["does not exist"]);
}

#[test]
fn a_split_value_is_a_name_or_an_existing_file() {
    let w = world();
    let err = "val_sene".parse::<SplitArg>().unwrap_err().to_string();
    assert_names(
        &err,
        &["val_sene", "train, val_seen, val_unseen, test", "file"],
    );
    // A file named like a split is reached through its directory.
    let file = w.write_paths("test", &w.paths(Split::ValSeen));
    assert_eq!(
        "test".parse::<SplitArg>().unwrap(),
        SplitArg::Split(Split::Test)
    );
    let arg: SplitArg = file.to_str().unwrap().parse().unwrap();
    assert_eq!(arg, SplitArg::File(file));
}

#[test]
fn built_in_splits_pass_the_file_checks() {
    let w = world();
    for split in Split::ALL {
        let d = Dataset::load(&w.data, split).unwrap();
        let graphs = r2r::connectivity::load_graphs(&w.data, &d.scans()).unwrap();
        r2r::episode_file::check_episodes(&d.paths, &graphs).unwrap();
    }
}
