//! The compatibility model on its own (`compat eval|bench`, `train compat`): loading it with
//! its tokenizer, its evaluation against fixed-seed distractors, and a scoring benchmark.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use agents::tokenizer::InstructionTokenizer;
use anyhow::{bail, Context, Result};
use compat_model::distractors::{DistractorSet, DEFAULT_COUNT, DEFAULT_SEED};
use compat_model::eval::{evaluate, evaluate_parts, feature_parts, EvalData};
use compat_model::word_match::{WordMatch, NUM_FEATURES};
use compat_model::word_match_fit::{self, FitResult, FitSettings};
use compat_model::{Ensemble, Scorer, TrajectoryInput};
use r2r::connectivity::load_graphs;
use r2r::observation::features::Features;
use r2r::observation::fixed::ObservationKind;
use r2r::stats::quantile_of_sorted;
use r2r::{DataDir, Dataset, NavGraph, Split};
use rayon::prelude::*;
use serde::Serialize;

use crate::agent_eval::fixed_observations;
use crate::markdown::{Align, Table};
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
    crate::models::check_tokenizer(tokenizer, model, ensemble.tokenizer_sha256())?;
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

impl EvalReport {
    /// The report for people: what was ranked, a table of the metrics, and the parts of
    /// progress consistency.
    pub fn text(&self) -> String {
        let s = &self.summary;
        let mut t = Table::new(
            &[
                "split",
                "obs",
                "auc",
                "R@1",
                "R@5",
                "mean rank",
                "progress consistency",
            ],
            &[
                Align::Left,
                Align::Left,
                Align::Right,
                Align::Right,
                Align::Right,
                Align::Right,
                Align::Right,
            ],
        );
        t.row(&[
            self.split.clone(),
            self.obs.to_string(),
            format!("{:.3}", s.auc),
            format!("{:.3}", s.r_at_1),
            format!("{:.3}", s.r_at_5),
            format!("{:.2}", s.mean_rank),
            format!("{:.3}", s.progress_consistency),
        ]);
        format!(
            "compat eval on {}, {} observations, {} instructions, {:.1} distractors each ({})\n{t}progress parts: gold > minus one {:.3}, minus one > minus two {:.3}, gold > overshoot {:.3}\n",
            self.split,
            self.obs,
            s.instructions,
            s.distractors,
            self.distractors_from,
            s.gold_over_minus_one,
            s.minus_one_over_minus_two,
            s.gold_over_overshoot
        )
    }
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

impl BenchReport {
    /// The timings for people, on one line.
    pub fn text(&self) -> String {
        format!(
            "score {} trajectories of {} viewpoints against one instruction ({} timed calls, {} threads): mean {:.2} ms, median {:.2} ms, p90 {:.2} ms, min {:.2} ms; embedding the instruction once: {:.2} ms",
            self.trajectories,
            self.steps,
            self.iters,
            self.threads,
            self.mean_ms,
            self.median_ms,
            self.p90_ms,
            self.min_ms,
            self.embed_instruction_ms
        )
    }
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
    let walks =
        compat_model::negatives::seeded_walks(graph, start, steps, trajectories, DEFAULT_SEED);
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

/// The scales `train compat-match` tries for the head learned on the train split, beside
/// the members' score.
pub const WORD_MATCH_SCALES: [f32; 31] = [
    0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8,
    1.9, 2.0, 2.2, 2.4, 2.6, 2.8, 3.0, 3.5, 4.0, 5.0, 6.0, 8.0,
];

/// One setting of the word-match weights and its validation summary.
#[derive(Debug, Clone, Serialize)]
pub struct WordMatchTrial {
    /// The scale of the learned weights.
    pub scale: f32,
    /// The weights, in [`compat_model::word_match::FEATURE_NAMES`] order.
    pub weights: [f32; NUM_FEATURES],
    /// The metrics with them.
    pub summary: compat_model::metrics::Summary,
}

/// What `train compat-match` found.
#[derive(Debug, Clone, Serialize)]
pub struct WordMatchFit {
    /// The fit on the train split (the features alone).
    pub learned: FitResult,
    /// The members alone (scale 0).
    pub without: WordMatchTrial,
    /// The best scale by `auc + r_at_1 + progress_consistency` on the validation split.
    pub best: WordMatchTrial,
    /// Every scale tried, in [`WORD_MATCH_SCALES`] order.
    pub trials: Vec<WordMatchTrial>,
}

/// Learns the word-match weights of `head`'s map on `train` (the features alone, see
/// [`compat_model::word_match_fit`]), then chooses their scale beside `model`'s members on
/// `val` among [`WORD_MATCH_SCALES`] by the selection score of the members' epochs
/// (`auc + r_at_1 + progress_consistency`; of equal scores the smaller scale). Both splits
/// come with their distractors and ground-truth observations.
pub fn fit_word_match(
    model: &Ensemble,
    head: &WordMatch,
    train: EvalData<'_>,
    val: EvalData<'_>,
    settings: FitSettings,
) -> Result<WordMatchFit> {
    let pb = bar(train.set.paths.len(), "train features");
    let parts = feature_parts(head, train, model.max_tokens(), &|n| pb.inc(n as u64))?;
    pb.finish_and_clear();
    let pb = bar(settings.steps, "fitting");
    let learned = word_match_fit::fit(&parts, settings, &|n| pb.inc(n as u64));
    pb.finish_and_clear();
    drop(parts);
    let pb = bar(val.set.paths.len(), "scoring paths");
    let parts = evaluate_parts(model, Some(head), val, &|n| pb.inc(n as u64))?;
    pb.finish_and_clear();
    let trials: Vec<WordMatchTrial> = WORD_MATCH_SCALES
        .par_iter()
        .map(|&scale| {
            let weights = learned.weights.map(|w| w * scale);
            let scores: Vec<_> = parts.iter().map(|p| p.scores(Some(&weights))).collect();
            WordMatchTrial {
                scale,
                weights,
                summary: compat_model::metrics::Summary::of(&scores),
            }
        })
        .collect();
    let without = trials
        .first()
        .cloned()
        .context("the word-match scales are empty")?;
    let mut best = without.clone();
    for t in &trials {
        if t.summary.selection_score() > best.summary.selection_score() {
            best = t.clone();
        }
    }
    Ok(WordMatchFit {
        learned,
        without,
        best,
        trials,
    })
}
