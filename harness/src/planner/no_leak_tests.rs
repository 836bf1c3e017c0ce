//! Proposals must not leak the future: under every source but an upper bound (`gt`), the
//! planner's decisions
//! are a function of the visited viewpoints' real panoramas only. The test runs real
//! val_unseen episodes with the shipped checkpoints, then reruns them after replacing the
//! ground-truth panorama of every viewpoint the episode did not visit, and compares every
//! decision: candidates, log-probabilities and scores.

use std::path::{Path, PathBuf};

use r2r::observation::store::GroundTruth;
use r2r::{DataDir, Node, Split};

use super::sources::registry::{Needs, SOURCES};
use super::sources::{guidance, pathdreamer};
use super::{plan_episode, MemoSource, ObservationSource, PlanSettings, SourceKind};
use crate::experiment::Experiment;
use crate::runs::record::EpisodeRecord;

fn data_dir() -> DataDir {
    let fallback = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data");
    let root = std::env::var_os("VLN_BENCH_DATA")
        .map(PathBuf::from)
        .unwrap_or(fallback);
    DataDir::open(root).expect("the real data (set VLN_BENCH_DATA)")
}

fn plan(exp: &Experiment, truth: &GroundTruth, kind: SourceKind, index: usize) -> EpisodeRecord {
    let src = exp.source(kind, truth).expect("the source");
    plan_with(exp, truth, src.as_ref(), index)
}

fn plan_with(
    exp: &Experiment,
    truth: &GroundTruth,
    src: &dyn ObservationSource,
    index: usize,
) -> EpisodeRecord {
    let episode = exp.dataset.episodes().nth(index).expect("episode");
    let graph = &exp.graphs[&episode.path.scan];
    let tokens = exp.models.tokens(episode.instruction()).expect("tokens");
    let settings = PlanSettings {
        plan_steps: 2,
        beam: 4,
        max_moves: 15,
        follower_weight: 1.0,
    };
    plan_episode(
        &episode,
        graph,
        &tokens,
        truth,
        exp.models.proposer(),
        exp.models.scorer(),
        src,
        settings,
        true,
    )
    .expect("planning")
}

#[test]
fn replacing_unvisited_panoramas_changes_no_decision_except_under_ground_truth() {
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    let exp =
        Experiment::load(&data_dir(), &Split::ValUnseen.into(), &models, true).expect("experiment");
    let mut gt_changed = 0;
    for index in [0, 1, 2] {
        let episode = exp.dataset.episodes().nth(index).expect("episode");
        let scan = episode.path.scan.clone();
        let graph = &exp.graphs[&scan];
        for &kind in SOURCES {
            let before = plan(&exp, &exp.truth, kind, index);
            let visited: Vec<Node> = before
                .trajectory
                .iter()
                .filter_map(|s| graph.node(&s.viewpoint))
                .collect();
            // Every unvisited viewpoint of the scan shows another viewpoint's real panorama
            // and captions.
            let count = graph.len() as Node;
            let replaced = exp.truth.with_replaced(|s, n| {
                (s == scan && !visited.contains(&n)).then_some((n + 1) % count)
            });
            let after = plan(&exp, &replaced, kind, index);
            if kind.needs() == Needs::FutureGroundTruth {
                gt_changed += usize::from(after.decisions != before.decisions);
            } else {
                assert_eq!(
                    after.decisions,
                    before.decisions,
                    "{} leaked unvisited panoramas in episode {}",
                    kind.name(),
                    before.instr_id
                );
            }
        }
    }
    // The test can fail: the one source that may look ahead does see the replacement.
    assert!(
        gt_changed > 0,
        "replacing panoramas changed nothing even under gt"
    );
}

/// The memo of imagined observations that a run's episodes share changes no record: the
/// first three val_unseen episodes are one path's three instructions, which imagine many of
/// the same futures.
#[test]
fn a_memo_shared_by_episodes_changes_no_record() {
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    let exp =
        Experiment::load(&data_dir(), &Split::ValUnseen.into(), &models, true).expect("experiment");
    for kind in [pathdreamer::SOURCE, guidance::SOURCE] {
        let src = exp.source(kind, &exp.truth).expect("the source");
        let memo = MemoSource::new(src.as_ref(), super::memo::CAPACITY);
        for index in [0, 1, 2] {
            assert_eq!(
                plan_with(&exp, &exp.truth, &memo, index),
                plan(&exp, &exp.truth, kind, index),
                "{} episode {index}",
                kind.name()
            );
        }
        // The test can fail: the episodes did take observations from the memo.
        assert!(
            memo.hits() > 0,
            "{}: no observation was remembered",
            kind.name()
        );
    }
}
