//! Running agents on a split: the episodes with their gold paths, the fixed observations
//! (ground truth or blank) they see, and the follower's greedy and beam-search walks
//! (`agent eval`, `train agent`, and the no-look-ahead baselines of `reproduce vln`).

use std::collections::BTreeMap;
use std::path::Path;

use agents::follower::{BatchObserve, CheckpointConfig, EpisodeStart};
use agents::tokenizer::InstructionTokenizer;
use agents::{EpisodeState, Follower};
use anyhow::{Context, Result};
use r2r::metrics::{collapse, score, EpisodeMetrics};
use r2r::observation::fixed::{ObservationKind, Observations};
use r2r::observation::store::{GroundTruth, ObsSettings};
use r2r::{DataDir, Dataset, Episode, NavGraph, Node};
use rayon::prelude::*;

/// Keeps candle's elementwise operations on the calling thread unless `CANDLE_NUM_THREADS`
/// says otherwise (matrix products stay parallel: they go through rayon).
///
/// candle's CPU pool for elementwise operations spins while it waits for its workers. The
/// follower's tensors are small, and on a busy 2-core machine the spinning cost a training
/// run 4-5x its wall time (measured: 61 s → 11 s for the same 10 batches, identical
/// weights). Must run before the first tensor operation, while no other thread reads the
/// environment.
pub fn keep_candle_elementwise_serial() {
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        std::env::set_var("CANDLE_NUM_THREADS", "1");
    }
}

/// Loads the tokenizer and the follower, checking that they fit together.
pub fn load_follower(
    model: &Path,
    tokenizer: &Path,
) -> Result<(InstructionTokenizer, Follower, CheckpointConfig)> {
    let tok = InstructionTokenizer::load(tokenizer)?;
    let (follower, cfg) = Follower::load(model, Some(tok.vocab_size()))?;
    crate::models::check_tokenizer(tokenizer, model, &cfg.tokenizer_sha256())?;
    Ok((tok, follower, cfg))
}

/// The fixed observations of `kind` for every viewpoint of `graphs` (the ground truth is
/// built, or read from `$VLN_BENCH_CACHE`).
pub fn fixed_observations(
    data: &DataDir,
    kind: ObservationKind,
    graphs: &BTreeMap<String, NavGraph>,
) -> Result<Observations> {
    fixed_observations_with(data, kind, graphs, ObsSettings::default())
}

/// The same with the ground truth painted with `settings` (e.g.
/// `ObsSettings::default().annotations_only()`, the structure layer of before v2).
pub fn fixed_observations_with(
    data: &DataDir,
    kind: ObservationKind,
    graphs: &BTreeMap<String, NavGraph>,
    settings: ObsSettings,
) -> Result<Observations> {
    if !kind.needs_ground_truth() {
        return Ok(Observations::blank());
    }
    let gt = GroundTruth::load(data, settings)?;
    Ok(Observations::new(kind, Some(&gt), graphs)?)
}

/// The graph of an episode's scan and its gold path as nodes.
pub fn gold_path<'a>(
    graphs: &'a BTreeMap<String, NavGraph>,
    e: &Episode<'_>,
) -> Result<(&'a NavGraph, Vec<Node>)> {
    r2r::navgraph::resolve(graphs, &e.path.scan, &e.path.path)
        .with_context(|| format!("path {}", e.path.path_id))
}

/// The first `limit` episodes of a split (file order), each with its graph and gold path.
pub fn with_gold<'a>(
    dataset: &'a Dataset,
    graphs: &'a BTreeMap<String, NavGraph>,
    limit: Option<usize>,
) -> Result<Vec<(Episode<'a>, &'a NavGraph, Vec<Node>)>> {
    dataset
        .episodes()
        .take(limit.unwrap_or(usize::MAX))
        .map(|e| {
            let (graph, gold) = gold_path(graphs, &e)?;
            Ok((e, graph, gold))
        })
        .collect()
}

/// One episode of a split, resolved against its graph.
#[derive(Debug, Clone)]
pub struct EvalEpisode<'a> {
    /// `"<path_id>_<k>"`.
    pub instr_id: String,
    /// The scan's graph.
    pub graph: &'a NavGraph,
    /// The heading at the start.
    pub heading: f64,
    /// The start viewpoint.
    pub start: Node,
    /// The gold path (only the start on the test split).
    pub gold: Vec<Node>,
    /// The instruction.
    pub text: &'a str,
}

/// The first `limit` episodes of a split, with their start (and gold) as nodes.
pub fn eval_episodes<'a>(
    dataset: &'a Dataset,
    graphs: &'a BTreeMap<String, NavGraph>,
    limit: Option<usize>,
) -> Result<Vec<EvalEpisode<'a>>> {
    with_gold(dataset, graphs, limit)?
        .into_iter()
        .map(|(e, graph, gold)| {
            let start = *gold
                .first()
                .with_context(|| format!("path {} has no viewpoints", e.path.path_id))?;
            Ok(EvalEpisode {
                instr_id: e.instr_id(),
                graph,
                heading: e.path.heading,
                start,
                gold,
                text: e.instruction(),
            })
        })
        .collect()
}

/// How the follower decodes a whole episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decoding {
    /// The most likely action at every step, `batch` episodes through the network at once.
    Greedy {
        /// Episodes per batch.
        batch: usize,
    },
    /// Beam search of this width; the most likely trajectory is walked.
    Beam(usize),
}

/// The follower's walk (start first) on each of `starts`, of at most `max_moves` moves;
/// `done` is called as each beam-searched episode finishes.
pub fn follower_walks(
    follower: &Follower,
    starts: &[EpisodeStart<'_>],
    observe: &BatchObserve<'_>,
    decoding: Decoding,
    max_moves: usize,
    done: &(dyn Fn() + Sync),
) -> Result<Vec<Vec<Node>>> {
    match decoding {
        Decoding::Greedy { batch } => Ok(follower.greedy_all(starts, observe, batch)?),
        Decoding::Beam(beam) => starts
            .par_iter()
            .enumerate()
            .map(|(i, s)| -> Result<Vec<Node>> {
                let visited = [s.start];
                let state = EpisodeState {
                    graph: s.graph,
                    instruction: s.instruction,
                    start_heading: s.start_heading,
                    visited: &visited,
                };
                let cands =
                    follower.beam_search(&state, &|path| observe(i, path), max_moves, beam)?;
                done();
                let mut walk = vec![s.start];
                if let Some(best) = cands.first() {
                    walk.extend_from_slice(&best.steps);
                }
                Ok(walk)
            })
            .collect(),
    }
}

/// The metrics of each episode's walk against its gold path.
pub fn score_walks(eps: &[EvalEpisode<'_>], walks: &[Vec<Node>]) -> Vec<(String, EpisodeMetrics)> {
    eps.par_iter()
        .zip(walks)
        .map(|(e, w)| {
            (
                e.instr_id.clone(),
                score(e.graph, &e.gold, &collapse(w.iter().copied())),
            )
        })
        .collect()
}
