//! `vln-bench train compat`: contrastive training of the compatibility model on R2R train
//! (see `compat_model::train`), evaluated on val_seen after every epoch; the best epoch
//! by `auc + r_at_1 + progress_consistency` is kept. val_unseen, where the model is judged,
//! takes no part in training or in the choice of the epoch.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use agents::tokenizer::InstructionTokenizer;
use anyhow::{Context, Result};
use compat_model::distractors::{DistractorSet, DEFAULT_COUNT, DEFAULT_SEED};
use compat_model::model::{save_checkpoint, CheckpointMeta, FORMAT};
use compat_model::train::{train, EpochReport, Event, TrainConfig, TrainData};
use compat_model::{ModelConfig, ObsKind};
use r2r::connectivity::load_graphs;
use r2r::{Dataset, Split};

use crate::commands::compat::{observations, sha256_or_note, DEFAULT_TOKENIZER};
use crate::commands::Globals;

/// Arguments of `vln-bench train compat`.
#[derive(Debug, clap::Args)]
pub struct CompatArgs {
    /// Where to write the best checkpoint (and its .json beside it) [default:
    /// runs/compat/seed<SEED>.safetensors]; `vln-bench compat ensemble` packs several seeds
    /// into the shipped models/compat.safetensors
    #[arg(long, value_name = "FILE.safetensors")]
    out: Option<PathBuf>,
    /// The tokenizer
    #[arg(long, default_value = DEFAULT_TOKENIZER, value_name = "FILE")]
    tokenizer: PathBuf,
    /// Observations to train with: gt, or blank for a geometry-only model
    #[arg(long, default_value = "gt")]
    obs: String,
    /// Seed of the initialisation, batches and negatives
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Passes over the train instructions
    #[arg(long, default_value_t = TrainConfig::default().epochs)]
    epochs: usize,
    /// Instructions per batch
    #[arg(long, default_value_t = TrainConfig::default().batch_size)]
    batch_size: usize,
    /// Peak learning rate
    #[arg(long, default_value_t = TrainConfig::default().lr)]
    lr: f64,
    /// Weight of the ranking loss over truncated and overshooting paths
    #[arg(long, default_value_t = TrainConfig::default().rank_weight)]
    rank_weight: f64,
    /// Train on the first N instructions only (for quick checks)
    #[arg(long, value_name = "N")]
    limit: Option<usize>,
    /// The per-epoch log [default: <out>.log]
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
}

pub fn run(g: &Globals, args: CompatArgs) -> Result<()> {
    let start = Instant::now();
    let kind: ObsKind = args.obs.parse()?;
    if args.epochs == 0 || args.batch_size < 2 {
        anyhow::bail!("--epochs must be at least 1 and --batch-size at least 2");
    }
    let tokenizer = InstructionTokenizer::load(&args.tokenizer)?;
    let data = g.data()?;
    let train_set = Dataset::load(&data, Split::Train)?;
    let val = Dataset::load(&data, Split::ValSeen)?;
    let mut scans = train_set.scans();
    scans.extend(val.scans());
    scans.sort();
    scans.dedup();
    let graphs = load_graphs(&data, &scans)?;
    let obs = observations(&data, kind, &graphs)?;
    let val_set = DistractorSet::generate(&val, &graphs, DEFAULT_SEED, DEFAULT_COUNT)?;
    let cfg = TrainConfig {
        epochs: args.epochs,
        batch_size: args.batch_size,
        lr: args.lr,
        rank_weight: args.rank_weight,
        seed: args.seed,
        limit: args.limit,
        ..TrainConfig::default()
    };
    let model_config = ModelConfig::new(tokenizer.vocab_size());
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/compat/seed{}.safetensors", args.seed)));
    let log_file = args
        .log
        .clone()
        .unwrap_or_else(|| out.with_extension("log"));
    if let Some(dir) = log_file.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let mut log = std::fs::File::create(&log_file)
        .with_context(|| format!("cannot create {}", log_file.display()))?;
    let command: Vec<String> = std::env::args().collect();
    let command = command.join(" ");
    writeln!(log, "# {command}").with_context(|| format!("cannot write {}", log_file.display()))?;
    let manifest = sha256_or_note(&data.manifest_file());
    let tokenizer_sha = sha256_or_note(&args.tokenizer);
    let prep_s = start.elapsed().as_secs_f64();
    let mut pb = None;
    let mut epoch_losses = (0.0f64, 0usize);
    let mut best: Option<EpochReport> = None;
    let mut on_event = |e: Event<'_>| -> Result<(), compat_model::CompatError> {
        match e {
            Event::Start { batches } => {
                let p = indicatif::ProgressBar::new(batches as u64).with_style(
                    indicatif::ProgressStyle::with_template(
                        "{prefix} {bar:40} {pos}/{len} batches, loss {msg}, eta {eta}",
                    )
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
                );
                p.set_prefix("epoch 1");
                pb = Some((batches, p));
            }
            Event::Batch { loss } => {
                epoch_losses.0 += loss;
                epoch_losses.1 += 1;
                if let Some((_, p)) = &pb {
                    p.inc(1);
                    p.set_message(format!("{:.3}", epoch_losses.0 / epoch_losses.1 as f64));
                }
            }
            Event::Epoch { report, map } => {
                let v = &report.val;
                let line = format!(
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
                );
                if let Some((batches, p)) = &pb {
                    p.suspend(|| eprintln!("{line}"));
                    p.reset();
                    p.set_length(*batches as u64);
                    p.set_prefix(format!("epoch {}", report.epoch + 1));
                } else {
                    eprintln!("{line}");
                }
                let _ = writeln!(log, "{line}");
                epoch_losses = (0.0, 0);
                if report.best {
                    let meta = CheckpointMeta {
                        format: FORMAT.to_string(),
                        config: model_config.clone(),
                        training: training_record(
                            &command,
                            &cfg,
                            kind,
                            report,
                            start.elapsed().as_secs_f64(),
                            &manifest,
                            &tokenizer_sha,
                        ),
                    };
                    save_checkpoint(map, &meta, &out)?;
                    best = Some(report.clone());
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
    train(&cfg, &model_config, &data_in, &mut on_event)?;
    if let Some((_, p)) = &pb {
        p.finish_and_clear();
    }
    let wall = start.elapsed().as_secs_f64();
    // The record of the best epoch gets the whole run's wall time.
    if let Some(b) = &best {
        let json = out.with_extension("json");
        let text = std::fs::read_to_string(&json)
            .with_context(|| format!("cannot read {}", json.display()))?;
        let mut meta: CheckpointMeta = serde_json::from_str(&text)
            .with_context(|| format!("cannot parse {}", json.display()))?;
        if let Some(obj) = meta.training.as_object_mut() {
            obj.insert("wall_time_s".into(), serde_json::json!(wall));
            obj.insert("epochs_run".into(), serde_json::json!(cfg.epochs));
        }
        std::fs::write(&json, serde_json::to_string_pretty(&meta)? + "\n")
            .with_context(|| format!("cannot write {}", json.display()))?;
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
        println!("{line}");
    }
    Ok(())
}

fn training_record(
    command: &str,
    cfg: &TrainConfig,
    kind: ObsKind,
    best: &EpochReport,
    elapsed_s: f64,
    manifest: &str,
    tokenizer_sha: &str,
) -> serde_json::Value {
    serde_json::json!({
        "command": command,
        "data": "R2R train instructions with their gold paths; val_seen for the choice of epoch",
        "obs": kind.name(),
        "seed": cfg.seed,
        "train_config": cfg,
        "data_manifest_sha256": manifest,
        "tokenizer_sha256": tokenizer_sha,
        "best_epoch": best.epoch,
        "selection": format!("auc + r_at_1 + progress_consistency on val_seen (every train_config.val_every-th path; distractor seed {DEFAULT_SEED})"),
        "val_seen": best.val,
        "wall_time_s": elapsed_s,
    })
}
