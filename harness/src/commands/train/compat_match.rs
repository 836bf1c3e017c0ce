//! `vln-bench train compat-match`: the weights of the compatibility ensemble's word-match
//! head (`compat_model::word_match`), chosen on val_seen from a fixed grid, written into a
//! copy of the ensemble. val_unseen takes no part.

use std::path::PathBuf;

use agents::observations::Observations;
use anyhow::Result;
use compat_model::distractors::{DistractorSet, DEFAULT_COUNT, DEFAULT_SEED};
use compat_model::eval::EvalData;
use compat_model::word_match::{WordMatch, FEATURE_NAMES, NUM_FEATURES};
use compat_model::Ensemble;
use harness::compat_eval::{fit_word_match, load_model, DEFAULT_MODEL, WORD_MATCH_GRID};
use harness::report::create_parent;
use harness::training::{sha256_of, with_facts, TrainingRun};
use r2r::connectivity::load_graphs;
use r2r::observation::store::GroundTruth;
use r2r::{Dataset, Split};

use crate::commands::args::{Globals, Tokenizer};

/// Arguments of `vln-bench train compat-match`.
#[derive(Debug, clap::Args)]
pub struct CompatMatchArgs {
    /// The ensemble whose head is fitted (written by `vln-bench compat ensemble`; a head it
    /// has already is replaced)
    #[arg(long, default_value = DEFAULT_MODEL, value_name = "FILE.safetensors")]
    ensemble: PathBuf,
    /// Where to write the ensemble with its head (and its .json beside it)
    #[arg(long, value_name = "FILE.safetensors")]
    out: PathBuf,
    #[command(flatten)]
    tokenizer: Tokenizer,
}

fn weights_text(w: &[f32; NUM_FEATURES]) -> String {
    FEATURE_NAMES
        .iter()
        .zip(w)
        .map(|(n, x)| format!("{n} {x}"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn summary_text(s: &compat_model::metrics::Summary) -> String {
    format!(
        "auc {:.3} r_at_1 {:.3} progress_consistency {:.3}",
        s.auc, s.r_at_1, s.progress_consistency
    )
}

pub fn run(g: &Globals, args: CompatMatchArgs) -> Result<()> {
    create_parent(&args.out)?;
    let data = g.data()?;
    let run = TrainingRun::start(&data);
    let (model, tokenizer) = load_model(&args.ensemble, &args.tokenizer.tokenizer)?;
    let val = Dataset::load(&data, Split::ValSeen)?;
    let graphs = load_graphs(&data, &val.scans())?;
    let gt = GroundTruth::load_default(&data)?;
    let obs = Observations::ground_truth(&gt, &graphs)?;
    let set = DistractorSet::generate(&val, &graphs, DEFAULT_SEED, DEFAULT_COUNT)?;
    let head = WordMatch::new(tokenizer.caption_word_map(gt.vocab()), [0.0; NUM_FEATURES])?;
    let eval_data = EvalData {
        tokenizer: &tokenizer,
        dataset: &val,
        graphs: &graphs,
        obs: &obs,
        set: &set,
    };
    let fit = fit_word_match(&model, &head, eval_data)?;
    let head = head.with_weights(fit.best.weights)?;
    let record = serde_json::json!({
        "data": "val_seen (all of it, ground-truth observations, distractor seed 2021) for the choice of the weights; the members as trained",
        "features": FEATURE_NAMES,
        "weights": fit.best.weights,
        "grid": WORD_MATCH_GRID,
        "trials": fit.trials,
        "selection": "every combination of the grid, by auc + r_at_1 + progress_consistency on val_seen; of equal scores the first in grid order",
        "val_seen": fit.best.summary,
        "val_seen_members_alone": fit.without.summary,
        "ensemble": args.ensemble.display().to_string(),
        "ensemble_sha256": sha256_of(&args.ensemble),
        "tokenizer_sha256": sha256_of(&args.tokenizer.tokenizer),
        "wall_time_s": run.elapsed_s(),
    });
    Ensemble::save_with_word_match(
        &args.ensemble,
        &head,
        with_facts(record, run.facts()),
        &args.out,
    )?;
    println!(
        "word-match weights ({}) chosen among {} on val_seen: {} (members alone: {}); written to {} in {:.0} s",
        weights_text(&fit.best.weights),
        fit.trials,
        summary_text(&fit.best.summary),
        summary_text(&fit.without.summary),
        args.out.display(),
        run.elapsed_s()
    );
    Ok(())
}
