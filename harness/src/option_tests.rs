//! Adding an option is one file and one registry line: test builds register an observation
//! source (`planner/sources/start_pano.rs`) and a world-model baseline
//! (`world_eval/world_models/all_void.rs`), and both appear in `--obs` / `--model`, in the
//! journals and in the tables, built by the registry.

use std::path::Path;

use clap::{CommandFactory, Parser};
use r2r::observation::store::GroundTruth;
use r2r::{DataDir, Split};

use crate::planner::sources::registry::SourceParts;
use crate::planner::sources::{DecisionObservations, Visited};
use crate::planner::SourceKind;
use crate::table3::files::markdown;
use crate::table3::{Cell, Table3};
use crate::world_eval::language::{evaluate_language_rows, language_table};
use crate::world_eval::table1::markdown_table;
use crate::world_eval::world_models::{Checkpoints, WorldModelKind};
use crate::world_eval::{evaluate_rows, World};

/// The two flags as the commands declare them.
#[derive(Debug, Parser)]
struct Flags {
    /// Where the observations of unvisited viewpoints come from
    #[arg(long, value_enum)]
    obs: SourceKind,
    /// The world model
    #[arg(long, value_enum)]
    model: WorldModelKind,
}

fn synthetic() -> (tempfile::TempDir, DataDir) {
    let dir = tempfile::tempdir().unwrap();
    r2r::synthetic::write(dir.path(), 3).unwrap();
    let data = DataDir::open(dir.path()).unwrap();
    (dir, data)
}

#[test]
fn both_options_are_values_of_their_flags_with_their_help() {
    let help = Flags::command().render_long_help().to_string();
    for line in [
        "start:",
        "The real panorama of the episode's start, wherever the candidate goes",
        "all-void:",
        "Void everywhere and blank views: the floor of every table",
    ] {
        assert!(help.contains(line), "{line:?} not in\n{help}");
    }
    let flags = Flags::try_parse_from(["t", "--obs", "start", "--model", "all-void"]).unwrap();
    assert_eq!(
        (flags.obs.name(), flags.model.name()),
        ("start", "all-void")
    );
    // Journals name a source by the registry's name, and read it back.
    let json = serde_json::to_string(&flags.obs).unwrap();
    assert_eq!(json, "\"start\"");
    assert_eq!(
        serde_json::from_str::<SourceKind>(&json).unwrap(),
        flags.obs
    );
    let unknown = serde_json::from_str::<SourceKind>("\"nowhere\"").unwrap_err();
    assert!(unknown.to_string().contains("`start`"), "{unknown}");
}

#[test]
fn the_source_is_built_by_the_registry_and_placed_in_table_3() {
    let order: Vec<&str> = SourceKind::in_table_order()
        .iter()
        .map(|s| s.name())
        .collect();
    assert_eq!(
        order,
        [
            "repeated",
            "blank",
            "start",
            "guidance",
            "pathdreamer",
            "gt"
        ]
    );
    let (_dir, data) = synthetic();
    let truth = GroundTruth::load_default(&data).unwrap();
    let graphs = r2r::connectivity::load_graphs(&data, &["synthA".to_string()]).unwrap();
    let graph = &graphs["synthA"];
    let kind = SourceKind::named("start").unwrap();
    let source = kind
        .build(SourceParts {
            truth: &truth,
            world_model: None,
        })
        .unwrap();
    let visited = [0, 1];
    let decision = DecisionObservations::new(
        source.as_ref(),
        Visited::new(graph.scan(), graph, &visited, &truth),
    );
    let unvisited = (0..graph.len() as r2r::Node)
        .find(|n| !visited.contains(n))
        .unwrap();
    let seen = decision.features(&[0, 1, unvisited]).unwrap();
    let start = truth.layered_features("synthA", 0).unwrap();
    assert_eq!(&*seen, start.as_slice());
    // Its cells are rows of Table 3 under its paper name, in its tier's place.
    let cell = |obs: &str, plan_steps: usize| Cell {
        obs: obs.to_string(),
        plan_steps,
        episodes: 3,
        nav_error: 5.0,
        success_rate: 0.5,
        spl: 0.4,
        ndtw: 0.6,
        sdtw: 0.3,
        sr_ci: [0.4, 0.6],
        wall_seconds: Some(1.0),
    };
    let table = Table3 {
        cells: SourceKind::in_table_order()
            .iter()
            .map(|s| cell(s.name(), 1))
            .collect(),
        gap_closed: Vec::new(),
        wall_seconds: 1.0,
        baselines: vec![cell("greedy", 0)],
        gt_minus_repeated: Vec::new(),
        pathdreamer_minus_guidance: Vec::new(),
        split: "val_unseen".to_string(),
        resamples: 10,
        beam: 12,
        max_moves: 15,
        follower_weight: 2.0,
        models: Default::default(),
    };
    let md = markdown(Split::ValUnseen, None, &table);
    let rows: Vec<&str> = md
        .lines()
        .filter(|l| l.contains("| 1 | 3 |"))
        .filter_map(|l| l.split('|').nth(1))
        .map(str::trim)
        .collect();
    assert_eq!(
        rows,
        [
            "Repeated pano",
            "Blank pano",
            "Start pano",
            "Re-projection only",
            "Pathdreamer",
            "Ground truth"
        ]
    );
}

#[test]
fn the_world_model_is_loaded_by_the_registry_and_a_row_of_both_tables() {
    let names = |models: Vec<WorldModelKind>| -> Vec<&'static str> {
        models.iter().map(|m| m.name()).collect()
    };
    assert_eq!(
        names(WorldModelKind::table1()),
        ["guidance", "nn", "boxes", "all-void", "sg-tf", "sg"]
    );
    assert_eq!(
        names(WorldModelKind::language_table()),
        [
            "repeated",
            "guidance",
            "nn",
            "all-void",
            "pathdreamer-tf",
            "pathdreamer"
        ]
    );
    let (_dir, data) = synthetic();
    let world = World::load(&data).unwrap();
    let (seqs, _) = world.sequences(Some(Split::ValSeen), None).unwrap();
    let kind = WorldModelKind::named("all-void").unwrap();
    let nothing = Path::new("no such checkpoint");
    let checkpoints = Checkpoints {
        structure: nothing,
        views: nothing,
    };
    let model = kind.load_structure(&checkpoints).unwrap();
    let name = kind.structure_name().unwrap();
    let rows = evaluate_rows(&world, &*model, name, &seqs, &[1]).unwrap();
    assert!(markdown_table(&rows, Some("val_seen")).contains("| All void "));
    let rows = evaluate_language_rows(&world, kind, &checkpoints, &seqs, &[1]).unwrap();
    assert!(language_table(&rows).contains("| All void "));
}
