//! The compatibility model on its own (`compat eval|bench`, `train compat`): loading it with
//! its tokenizer, its evaluation against fixed-seed distractors, and a scoring benchmark.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use agents::observations::ObservationKind;
use agents::tokenizer::InstructionTokenizer;
use anyhow::{bail, Context, Result};
use compat_model::distractors::{DistractorSet, DEFAULT_COUNT, DEFAULT_SEED};
use compat_model::eval::{evaluate, evaluate_parts, EvalData};
use compat_model::word_match::{WordMatch, NUM_FEATURES};
use compat_model::{Ensemble, Features, Scorer, TrajectoryInput};
use r2r::connectivity::load_graphs;
use r2r::stats::quantile_of_sorted;
use r2r::{DataDir, Dataset, NavGraph, Split};
use rayon::prelude::*;
use serde::Serialize;

use crate::agent_eval::fixed_observations;
use crate::progress::bar;
use crate::timing::Timer;

/// The shipped checkpoint.
pub const DEFAULT_MODEL: &str = "models/compat.safetensors";
/// The shipped tokenizer.
pub const DEFAULT_TOKENIZER: &str = "models/tokenizer.json";

/// Loads the model and the tokenizer and checks that they fit each other.
pub fn load_model(model: &Path, tokenizer: &Path) -> Result<(Ensemble, InstructionTokenizer)> {
    let tok = InstructionTokenizer::load(tokenizer)?;
    let ensemble = Ensemble::load(model)?;
    if ensemble.vocab_size() != tok.vocab_size() {
        bail!(
            "checkpoint {} was trained with a vocabulary of {} tokens, tokenizer {} has {}",
            model.display(),
            ensemble.vocab_size(),
            tokenizer.display(),
            tok.vocab_size()
        );
    }
    Ok((ensemble, tok))
}

/// The result of `compat eval` (its JSON).
#[derive(Debug, Serialize)]
pub struct EvalReport {
    /// The split.
    pub split: String,
    /// The observations along the trajectories.
    pub obs: &'static str,
    /// The checkpoint.
    pub model: String,
    /// The distractor file, or how the distractors were drawn.
    pub distractors_from: String,
    /// The distractors' seed.
    pub seed: u64,
    /// The metrics.
    #[serde(flatten)]
    pub summary: compat_model::metrics::Summary,
}

/// What `compat eval` evaluates.
#[derive(Debug, Clone, Copy)]
pub struct EvalSetup<'a> {
    /// The episodes (with gold paths).
    pub dataset: &'a Dataset,
    /// The graphs of their scans.
    pub graphs: &'a BTreeMap<String, NavGraph>,
    /// The observations along the trajectories.
    pub obs: ObservationKind,
    /// The checkpoint.
    pub model: &'a Path,
    /// Its tokenizer.
    pub tokenizer: &'a Path,
    /// Distractors to read (else drawn with `seed`).
    pub distractors: Option<&'a Path>,
    /// The seed of drawn distractors.
    pub seed: u64,
}

/// Ranks every instruction's gold path of the split among its distractors.
pub fn eval(data: &DataDir, setup: EvalSetup<'_>, timer: &mut Timer) -> Result<EvalReport> {
    let (model, tokenizer) = load_model(setup.model, setup.tokenizer)?;
    let (dataset, graphs) = (setup.dataset, setup.graphs);
    timer.phase("load model");
    let (set, from) = match setup.distractors {
        Some(file) => (
            DistractorSet::read(file, dataset, graphs)?,
            file.display().to_string(),
        ),
        None => (
            DistractorSet::generate(dataset, graphs, setup.seed, DEFAULT_COUNT)?,
            format!("drawn with seed {}", setup.seed),
        ),
    };
    timer.phase("distractors");
    let obs = fixed_observations(data, setup.obs, graphs)?;
    timer.phase("observations");
    let pb = bar(set.paths.len(), "scoring paths");
    let eval_data = EvalData {
        tokenizer: &tokenizer,
        dataset,
        graphs,
        obs: &obs,
        set: &set,
    };
    let result = evaluate(&model, eval_data, &|n| pb.inc(n as u64))?;
    pb.finish_and_clear();
    timer.phase("score");
    Ok(EvalReport {
        split: dataset.label(),
        obs: setup.obs.name(),
        model: setup.model.display().to_string(),
        distractors_from: from,
        seed: set.seed,
        summary: result.summary,
    })
}

/// The timings of `compat bench`.
#[derive(Debug, Serialize)]
pub struct BenchReport {
    /// Trajectories per scoring call.
    pub trajectories: usize,
    /// Viewpoints of the longest trajectory.
    pub steps: usize,
    /// Timed calls.
    pub iters: usize,
    /// rayon's threads.
    pub threads: usize,
    /// Embedding the instruction once.
    pub embed_instruction_ms: f64,
    /// Mean call.
    pub mean_ms: f64,
    /// Median call.
    pub median_ms: f64,
    /// 90th percentile.
    pub p90_ms: f64,
    /// Fastest call.
    pub min_ms: f64,
}

/// Times scoring `trajectories` seeded walks of `steps` viewpoints from the first val_unseen
/// start against its instruction, `iters` times after 5 untimed calls (all three positive).
pub fn bench(
    data: &DataDir,
    model: &Path,
    tokenizer: &Path,
    (trajectories, steps, iters): (usize, usize, usize),
) -> Result<BenchReport> {
    let (model, tokenizer) = load_model(model, tokenizer)?;
    let dataset = Dataset::load(data, Split::ValUnseen)?;
    let Some(first) = dataset.episodes().next() else {
        bail!("val_unseen has no instructions");
    };
    let graphs = load_graphs(data, std::slice::from_ref(&first.path.scan))?;
    let graph = graphs
        .get(&first.path.scan)
        .with_context(|| format!("no graph for {}", first.path.scan))?;
    let obs = fixed_observations(data, ObservationKind::Gt, &graphs)?;
    let start = first
        .path
        .start()
        .and_then(|v| graph.node(v))
        .context("the first val_unseen path does not start on its graph")?;
    let walks = compat_model::walks::seeded_walks(graph, start, steps, trajectories, DEFAULT_SEED);
    let feats: Vec<Vec<Features>> = walks.iter().map(|w| obs.along(graph.scan(), w)).collect();
    let inputs: Vec<TrajectoryInput<'_>> = walks
        .iter()
        .zip(&feats)
        .map(|(w, f)| TrajectoryInput {
            nodes: w,
            features: f,
        })
        .collect();
    let tokens = tokenizer.encode(first.instruction(), model.max_tokens())?;
    let t0 = Instant::now();
    let text = model.embed_instruction(&tokens)?;
    let embed_ms = t0.elapsed().as_secs_f64() * 1e3;
    for _ in 0..5 {
        model.score(&text, graph, &inputs)?;
    }
    let mut times = Vec::with_capacity(iters);
    for _ in 0..iters {
        let t = Instant::now();
        let s = model.score(&text, graph, &inputs)?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
        std::hint::black_box(s);
    }
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    times.sort_by(f64::total_cmp);
    let at = |q: f64| quantile_of_sorted(&times, q).unwrap_or(0.0);
    Ok(BenchReport {
        trajectories,
        steps: walks.iter().map(Vec::len).max().unwrap_or(0),
        iters,
        threads: rayon::current_num_threads(),
        embed_instruction_ms: embed_ms,
        mean_ms: mean,
        median_ms: at(0.5),
        p90_ms: at(0.9),
        min_ms: at(0.0),
    })
}

/// The weights `train compat-match` tries for each word-match feature.
pub const WORD_MATCH_GRID: [f32; 7] = [0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0];
/// One setting of the word-match weights and its validation summary.
#[derive(Debug, Clone, Serialize)]
pub struct WordMatchTrial {
    /// The weights, in [`compat_model::word_match::FEATURE_NAMES`] order.
    pub weights: [f32; NUM_FEATURES],
    /// The metrics with them.
    pub summary: compat_model::metrics::Summary,
}

/// What `train compat-match` found.
#[derive(Debug, Clone, Serialize)]
pub struct WordMatchFit {
    /// The members alone (every weight 0).
    pub without: WordMatchTrial,
    /// The best setting by `auc + r_at_1 + progress_consistency`.
    pub best: WordMatchTrial,
    /// Settings evaluated.
    pub trials: usize,
}

/// Chooses the word-match weights of `model` with `head`'s map on `data` (a split with its
/// distractors and ground-truth observations): every combination of
/// [`WORD_MATCH_GRID`], by the selection score of the members' epochs (`auc + r_at_1 +
/// progress_consistency`). Of equal scores the first in the grid's order wins (the first
/// feature's weight changing fastest, all zeros first), whatever the thread count.
pub fn fit_word_match(
    model: &Ensemble,
    head: &WordMatch,
    data: EvalData<'_>,
) -> Result<WordMatchFit> {
    let pb = bar(data.set.paths.len(), "scoring paths");
    let parts = evaluate_parts(model, Some(head), data, &|n| pb.inc(n as u64))?;
    pb.finish_and_clear();
    let g = WORD_MATCH_GRID.len();
    let settings: Vec<[f32; NUM_FEATURES]> = (0..g.pow(NUM_FEATURES as u32))
        .map(|mut i| {
            let mut w = [0.0; NUM_FEATURES];
            for x in &mut w {
                *x = WORD_MATCH_GRID[i % g];
                i /= g;
            }
            w
        })
        .collect();
    let pb = bar(settings.len(), "word-match weights");
    let trials: Vec<WordMatchTrial> = settings
        .par_iter()
        .map(|&weights| {
            let scores: Vec<_> = parts.iter().map(|p| p.scores(Some(&weights))).collect();
            pb.inc(1);
            WordMatchTrial {
                weights,
                summary: compat_model::metrics::Summary::of(&scores),
            }
        })
        .collect();
    pb.finish_and_clear();
    let without = trials
        .first()
        .cloned()
        .context("the word-match grid is empty")?;
    let mut best = without.clone();
    for t in &trials {
        if t.summary.selection_score() > best.summary.selection_score() {
            best = t.clone();
        }
    }
    Ok(WordMatchFit {
        without,
        best,
        trials: trials.len(),
    })
}
