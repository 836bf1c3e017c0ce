//! Contrastive training of the compatibility model on R2R train (`compat_model::train`),
//! evaluated on val_seen after every epoch; the best epoch by `auc + r_at_1 +
//! progress_consistency` is kept. val_unseen, where the model is judged, takes no part in
//! training or in the choice of the epoch.

use std::io::Write;
use std::path::{Path, PathBuf};

use agents::nn::Progress;
use agents::tokenizer::InstructionTokenizer;
use anyhow::{Context, Result};
use compat_model::distractors::{DistractorSet, DEFAULT_COUNT, DEFAULT_SEED};
use compat_model::model::{save_checkpoint, CheckpointMeta, FORMAT};
use compat_model::steps::{STEP_DIM, STEP_DIM_V2};
use compat_model::train::{train as train_model, EpochReport, Event, TrainConfig, TrainData};
use compat_model::ModelConfig;
use r2r::connectivity::load_graphs;
use r2r::observation::fixed::ObservationKind;
use r2r::observation::store::ObsSettings;
use r2r::{DataDir, Dataset, Split};

use super::{open_log, sha256_of, structure_record, with_facts, TrainingRun};
use crate::agent_eval::fixed_observations_with;
use crate::progress::TrainingBar;
use crate::report::{create_parent, write_json};

/// What a run trains and where it writes.
#[derive(Debug, Clone)]
pub struct Options {
    /// The best checkpoint (its .json beside it).
    pub out: PathBuf,
    /// The per-epoch log.
    pub log: PathBuf,
    /// The instruction tokenizer.
    pub tokenizer: PathBuf,
    /// The observations to train with.
    pub obs: ObservationKind,
    /// Read the structure layer alone at every step (the v1 model).
    pub structure_only: bool,
    /// Train on the structure of the annotations alone (with `structure_only`).
    pub annotations_only: bool,
    /// The schedule, batches, negatives and seed.
    pub config: TrainConfig,
}

/// What the checkpoint's record says of the run, besides the best epoch.
struct Record {
    run: TrainingRun,
    cfg: TrainConfig,
    obs: ObservationKind,
    annotations_only: bool,
    tokenizer_sha: Option<String>,
}

impl Record {
    /// The training record of a checkpoint saved at the end of epoch `best`.
    fn json(&self, best: &EpochReport) -> serde_json::Value {
        let record = serde_json::json!({
            "data": "R2R train instructions with their gold paths; val_seen for the choice of epoch",
            "obs": self.obs.name(),
            "structure": structure_record(self.annotations_only),
            "seed": self.cfg.seed,
            "train_config": self.cfg,
            "tokenizer_sha256": self.tokenizer_sha,
            "best_epoch": best.epoch,
            "selection": format!("auc + r_at_1 + progress_consistency on val_seen (every train_config.val_every-th path; distractor seed {DEFAULT_SEED})"),
            "val_seen": best.val,
            "wall_time_s": self.run.elapsed_s(),
        });
        with_facts(record, self.run.facts())
    }
}

/// The line of the log for an epoch; `prep_s` is the time before training started.
fn epoch_line(report: &EpochReport, prep_s: f64) -> String {
    let v = &report.val;
    format!(
        "epoch {:>2}: train loss {:.4} | val_seen auc {:.3} r_at_1 {:.3} r_at_5 {:.3} mean_rank {:.2} progress_consistency {:.3} (gold>-1 {:.3}, -1>-2 {:.3}, gold>over {:.3}){} | train {:.0} s, eval {:.0} s, total {:.0} s",
        report.epoch,
        report.train_loss,
        v.auc,
        v.r_at_1,
        v.r_at_5,
        v.mean_rank,
        v.progress_consistency,
        v.gold_over_minus_one,
        v.minus_one_over_minus_two,
        v.gold_over_overshoot,
        if report.best { " best" } else { "" },
        report.train_s,
        report.eval_s,
        report.elapsed_s + prep_s
    )
}

/// Trains as `options` say on the data `data` gives (asked for once the log is open and the
/// tokenizer read), writing the best epoch's checkpoint and the log; returns the closing
/// line, when an epoch was kept.
pub fn train(options: &Options, data: impl FnOnce() -> Result<DataDir>) -> Result<Option<String>> {
    let (out, log_file) = (&options.out, &options.log);
    create_parent(log_file)?;
    let mut log = open_log(log_file, false)?;
    let tokenizer = InstructionTokenizer::load(&options.tokenizer)?;
    let data = data()?;
    let record = Record {
        run: TrainingRun::start(&data),
        cfg: options.config.clone(),
        obs: options.obs,
        annotations_only: options.annotations_only,
        tokenizer_sha: sha256_of(&options.tokenizer),
    };
    let train_set = Dataset::load(&data, Split::Train)?;
    let val = Dataset::load(&data, Split::ValSeen)?;
    let mut scans = train_set.scans();
    scans.extend(val.scans());
    scans.sort();
    scans.dedup();
    let graphs = load_graphs(&data, &scans)?;
    let settings = if options.annotations_only {
        ObsSettings::default().annotations_only()
    } else {
        ObsSettings::default()
    };
    let obs = fixed_observations_with(&data, options.obs, &graphs, settings)?;
    let val_set = DistractorSet::generate(&val, &graphs, DEFAULT_SEED, DEFAULT_COUNT)?;
    let model_config = ModelConfig {
        step_dim: if options.structure_only {
            STEP_DIM
        } else {
            STEP_DIM_V2
        },
        ..ModelConfig::new(tokenizer.vocab_size())
    };
    writeln!(log, "# {}", record.run.command())
        .with_context(|| format!("cannot write {}", log_file.display()))?;
    let prep_s = record.run.elapsed_s();
    let bar = TrainingBar::new("{prefix} {bar:40} {pos}/{len} batches, loss {msg}, eta {eta}");
    let mut epoch_losses = (0.0f64, 0usize);
    let mut epoch = 0;
    let mut best: Option<EpochReport> = None;
    let mut on_event = |e: Event<'_, '_>| -> Result<(), compat_model::CompatError> {
        bar.on(&e);
        match e {
            Progress::Begin { .. } => {
                epoch += 1;
                bar.bar().set_prefix(format!("epoch {epoch}"));
                epoch_losses = (0.0, 0);
            }
            Progress::Step(loss) => {
                epoch_losses.0 += loss;
                epoch_losses.1 += 1;
                bar.bar()
                    .set_message(format!("{:.3}", epoch_losses.0 / epoch_losses.1 as f64));
            }
            Progress::End(end) => {
                let line = epoch_line(end.report, prep_s);
                bar.println(&line);
                let _ = writeln!(log, "{line}");
                if end.report.best {
                    let meta = CheckpointMeta {
                        format: FORMAT.to_string(),
                        config: model_config.clone(),
                        training: record.json(end.report),
                    };
                    save_checkpoint(end.map, &meta, out)?;
                    best = Some(end.report.clone());
                }
            }
        }
        Ok(())
    };
    let data_in = TrainData {
        train: &train_set,
        val: &val,
        val_set: &val_set,
        graphs: &graphs,
        obs: &obs,
        tokenizer: &tokenizer,
    };
    train_model(&record.cfg, &model_config, &data_in, &mut on_event)?;
    bar.finish();
    best.map(|b| finish(out, &b, &record, log_file, &mut log))
        .transpose()
}

/// Gives the best epoch's record the whole run's wall time; returns what was written.
fn finish(
    out: &Path,
    b: &EpochReport,
    record: &Record,
    log_file: &Path,
    log: &mut std::fs::File,
) -> Result<String> {
    let wall = record.run.elapsed_s();
    let json = out.with_extension("json");
    let text = std::fs::read_to_string(&json)
        .with_context(|| format!("cannot read {}", json.display()))?;
    let mut meta: CheckpointMeta =
        serde_json::from_str(&text).with_context(|| format!("cannot parse {}", json.display()))?;
    if let Some(obj) = meta.training.as_object_mut() {
        obj.insert("wall_time_s".into(), serde_json::json!(wall));
        obj.insert("epochs_run".into(), serde_json::json!(record.cfg.epochs));
    }
    write_json(&json, &meta)?;
    let line = format!(
        "best epoch {}: val_seen auc {:.3} r_at_1 {:.3} progress_consistency {:.3}; wrote {} in {:.0} s",
        b.epoch,
        b.val.auc,
        b.val.r_at_1,
        b.val.progress_consistency,
        out.display(),
        wall
    );
    writeln!(log, "{line}").with_context(|| format!("cannot write {}", log_file.display()))?;
    Ok(line)
}
