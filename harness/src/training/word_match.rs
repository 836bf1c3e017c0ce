//! The weights of the compatibility ensemble's word-match head (`compat_model::word_match`),
//! learned on the train split from the features alone, then scaled beside the members on
//! val_seen, written into a copy of the ensemble. val_unseen takes no part.

use std::path::PathBuf;

use anyhow::Result;
use compat_model::distractors::{DistractorSet, DEFAULT_COUNT, DEFAULT_SEED};
use compat_model::eval::EvalData;
use compat_model::word_match::{WordMatch, FEATURE_NAMES, NUM_FEATURES};
use compat_model::word_match_fit::FitSettings;
use compat_model::Ensemble;
use r2r::connectivity::load_graphs;
use r2r::observation::fixed::Observations;
use r2r::observation::store::GroundTruth;
use r2r::{DataDir, Dataset, Split};

use super::{sha256_of, with_facts, TrainingRun};
use crate::compat_eval::{fit_word_match, load_model, WORD_MATCH_SCALES};

/// What a fit reads and where it writes.
#[derive(Debug, Clone)]
pub struct Options {
    /// The ensemble whose head is fitted (a head it has already is replaced).
    pub ensemble: PathBuf,
    /// The ensemble with its head (its .json beside it).
    pub out: PathBuf,
    /// The instruction tokenizer.
    pub tokenizer: PathBuf,
}

/// What a fit says: a line per scale tried, and the closing line.
#[derive(Debug, Clone)]
pub struct Fitted {
    /// Each scale's val_seen scores.
    pub trials: Vec<String>,
    /// The weights, the chosen scale and what was written.
    pub summary: String,
}

fn weights_text(w: &[f32; NUM_FEATURES]) -> String {
    FEATURE_NAMES
        .iter()
        .zip(w)
        .map(|(n, x)| format!("{n} {x:.3}"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn summary_text(s: &compat_model::metrics::Summary) -> String {
    format!(
        "auc {:.3} r_at_1 {:.3} progress_consistency {:.3}",
        s.auc, s.r_at_1, s.progress_consistency
    )
}

/// Fits the head as `options` say on `data` and writes the ensemble with it.
pub fn fit(data: &DataDir, options: &Options) -> Result<Fitted> {
    let run = TrainingRun::start(data);
    let (model, tokenizer) = load_model(&options.ensemble, &options.tokenizer)?;
    let train = Dataset::load(data, Split::Train)?;
    let val = Dataset::load(data, Split::ValSeen)?;
    let mut scans = train.scans();
    scans.extend(val.scans());
    scans.sort();
    scans.dedup();
    let graphs = load_graphs(data, &scans)?;
    let gt = GroundTruth::load_default(data)?;
    let obs = Observations::ground_truth(&gt, &graphs)?;
    let train_set = DistractorSet::generate(&train, &graphs, DEFAULT_SEED, DEFAULT_COUNT)?;
    let val_set = DistractorSet::generate(&val, &graphs, DEFAULT_SEED, DEFAULT_COUNT)?;
    let head = WordMatch::new(tokenizer.caption_word_map(gt.vocab()), [0.0; NUM_FEATURES])?;
    let data_of = |dataset, set| EvalData {
        tokenizer: &tokenizer,
        dataset,
        graphs: &graphs,
        obs: &obs,
        set,
    };
    let settings = FitSettings::default();
    let fit = fit_word_match(
        &model,
        &head,
        data_of(&train, &train_set),
        data_of(&val, &val_set),
        settings,
    )?;
    let head = head.with_weights(fit.best.weights)?;
    let record = serde_json::json!({
        "data": "the train split (ground-truth observations, distractor seed 2021) for the features' relative weights, the word-match features alone; val_seen (all of it, the same seed) for their scale beside the members; the members as trained",
        "features": FEATURE_NAMES,
        "weights": fit.best.weights,
        "learned": fit.learned,
        "fit": settings,
        "scale": fit.best.scale,
        "scales": WORD_MATCH_SCALES,
        "selection": "the scale by auc + r_at_1 + progress_consistency on val_seen; of equal scores the smaller",
        "val_seen": fit.best.summary,
        "val_seen_members_alone": fit.without.summary,
        "ensemble": options.ensemble.display().to_string(),
        "ensemble_sha256": sha256_of(&options.ensemble),
        "tokenizer_sha256": sha256_of(&options.tokenizer),
        "wall_time_s": run.elapsed_s(),
    });
    Ensemble::save_with_word_match(
        &options.ensemble,
        &head,
        with_facts(record, run.facts()),
        &options.out,
    )?;
    let trials = fit
        .trials
        .iter()
        .map(|t| format!("scale {:>4}: {}", t.scale, summary_text(&t.summary)))
        .collect();
    let summary = format!(
        "word-match weights ({}) learned on {} train instructions (loss {:.4} -> {:.4}), scale {} chosen on val_seen: {} (members alone: {}); written to {} in {:.0} s",
        weights_text(&fit.best.weights),
        fit.learned.instructions,
        fit.learned.loss_start,
        fit.learned.loss_end,
        fit.best.scale,
        summary_text(&fit.best.summary),
        summary_text(&fit.without.summary),
        options.out.display(),
        run.elapsed_s()
    );
    Ok(Fitted { trials, summary })
}
