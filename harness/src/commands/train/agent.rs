//! `vln-bench train agent`: imitation learning of the follower on R2R train (teacher forcing,
//! then student forcing toward the shortest path to the goal), validated on val_seen and
//! val_unseen after every epoch with the exact metrics; the checkpoint with the best
//! val_unseen SPL is kept.
//!
//! After every epoch the trainer's full state (weights, optimiser moments, history) is
//! written beside the checkpoint, so `--resume` continues an interrupted run exactly.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use agents::follower::net::{NetConfig, Params};
use agents::follower::CheckpointConfig;
use agents::tokenizer::InstructionTokenizer;
use agents::train::{evaluate, Forcing, LabeledEpisode, TrainSettings, Trainer};
use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use r2r::connectivity::load_graphs;
use r2r::manifest::sha256_file;
use r2r::metrics::Summary;
use r2r::{Dataset, NavGraph, Split};
use serde::{Deserialize, Serialize};

use crate::commands::agent::{gold_path, keep_candle_elementwise_serial, ObsKind, Observations};
use crate::commands::Globals;

/// How the agent moves after the teacher-forcing epochs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Student {
    /// Actions sampled from its policy
    Sample,
    /// Its most likely actions
    Argmax,
}

/// Arguments of `vln-bench train agent`.
#[derive(Debug, clap::Args)]
pub struct AgentArgs {
    /// Where to write the best weights; the configuration goes beside them (.json), the log
    /// too (.log) unless --log says otherwise
    #[arg(long, default_value = "models/follower.safetensors")]
    out: PathBuf,
    /// The instruction tokenizer
    #[arg(long, default_value = "models/tokenizer.json")]
    tokenizer: PathBuf,
    /// The per-epoch log
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
    /// The seed of the initialisation, the batch order, dropout and sampled actions
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Passes over the training instructions
    #[arg(long, default_value_t = 12)]
    epochs: usize,
    /// The first this many epochs use teacher forcing
    #[arg(long, default_value_t = 3)]
    teacher_epochs: usize,
    /// How the agent moves in the later epochs
    #[arg(long, value_enum, default_value = "argmax")]
    student: Student,
    /// In the student epochs, the probability that a step follows the agent's own action
    /// rather than the teacher's (1: pure student forcing)
    #[arg(long, default_value_t = 0.25)]
    student_prob: f64,
    /// Episodes per batch
    #[arg(long, default_value_t = 64)]
    batch_size: usize,
    /// Adam learning rate
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    /// Decoupled weight decay
    #[arg(long, default_value_t = 0.0)]
    weight_decay: f64,
    /// Word embedding size
    #[arg(long, default_value_t = 128)]
    embed_dim: usize,
    /// Decoder hidden size (each encoder direction has half)
    #[arg(long, default_value_t = 256)]
    hidden_dim: usize,
    /// Dropout in training
    #[arg(long, default_value_t = 0.3)]
    dropout: f32,
    /// What the agent observes in training and validation (blank: the ablation)
    #[arg(long, value_enum, default_value = "gt")]
    obs: ObsKind,
    /// Train on the first N training instructions only (for quick runs)
    #[arg(long, value_name = "N")]
    train_limit: Option<usize>,
    /// Validate on the first N instructions of each validation split only
    #[arg(long, value_name = "N")]
    val_limit: Option<usize>,
    /// Continue the interrupted run whose state lies beside --out (with the same settings;
    /// --epochs may be larger)
    #[arg(long)]
    resume: bool,
    /// Start from these weights (a checkpoint of the same architecture) instead of a fresh
    /// initialisation, e.g. to fine-tune
    #[arg(long, value_name = "FILE")]
    init: Option<PathBuf>,
}

/// One epoch's line of the log.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct EpochLog {
    epoch: usize,
    forcing: String,
    loss: f64,
    train_s: f64,
    val_s: f64,
    val_seen: Summary,
    val_unseen: Summary,
    best: bool,
}

/// What `--resume` needs besides the tensors.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct ResumeInfo {
    settings: TrainSettings,
    net: NetConfig,
    obs: String,
    epochs_done: usize,
    elapsed_s: f64,
    history: Vec<EpochLog>,
}

fn labeled<'a>(
    dataset: &'a Dataset,
    graphs: &'a std::collections::BTreeMap<String, NavGraph>,
    tok: &InstructionTokenizer,
    max_tokens: usize,
    limit: Option<usize>,
) -> Result<Vec<LabeledEpisode<'a>>> {
    dataset
        .episodes()
        .take(limit.unwrap_or(usize::MAX))
        .map(|e| {
            let (graph, gold) = gold_path(graphs, &e)?;
            Ok(LabeledEpisode {
                instr_id: e.instr_id(),
                graph,
                tokens: tok.encode(e.instruction(), max_tokens)?,
                heading: e.path.heading,
                gold,
            })
        })
        .collect()
}

fn pct(x: f64) -> String {
    format!("{:.1}", 100.0 * x)
}

fn epoch_line(l: &EpochLog) -> String {
    format!(
        "epoch {:>2} {:<16} loss {:.4}  val_seen SR {} SPL {} | val_unseen SR {} SPL {} nDTW {} sDTW {} NE {:.2}  ({:.0} s train, {:.0} s val){}",
        l.epoch,
        l.forcing,
        l.loss,
        pct(l.val_seen.success_rate),
        pct(l.val_seen.spl),
        pct(l.val_unseen.success_rate),
        pct(l.val_unseen.spl),
        pct(l.val_unseen.ndtw),
        pct(l.val_unseen.sdtw),
        l.val_unseen.nav_error,
        l.train_s,
        l.val_s,
        if l.best { "  * best" } else { "" }
    )
}

pub fn run(g: &Globals, args: AgentArgs) -> Result<()> {
    keep_candle_elementwise_serial();
    let start = Instant::now();
    if args.epochs == 0 || args.batch_size == 0 {
        bail!("--epochs and --batch-size must be at least 1");
    }
    let data = g.data()?;
    let tok = InstructionTokenizer::load(&args.tokenizer)?;
    let net_cfg = NetConfig {
        embed_dim: args.embed_dim,
        hidden_dim: args.hidden_dim,
        dropout: args.dropout,
        ..NetConfig::new(tok.vocab_size())
    };
    let settings = TrainSettings {
        epochs: args.epochs,
        teacher_epochs: args.teacher_epochs,
        student: match args.student {
            Student::Sample => Forcing::Sample,
            Student::Argmax => Forcing::Argmax,
        },
        student_prob: args.student_prob,
        batch_size: args.batch_size,
        lr: args.lr,
        weight_decay: args.weight_decay,
        seed: args.seed,
        ..TrainSettings::default()
    };
    let train = Dataset::load(&data, Split::Train)?;
    let seen = Dataset::load(&data, Split::ValSeen)?;
    let unseen = Dataset::load(&data, Split::ValUnseen)?;
    let mut scans = train.scans();
    scans.extend(seen.scans());
    scans.extend(unseen.scans());
    scans.sort();
    scans.dedup();
    let graphs = load_graphs(&data, &scans)?;
    let mt = net_cfg.max_tokens;
    let train_eps = labeled(&train, &graphs, &tok, mt, args.train_limit)?;
    let seen_eps = labeled(&seen, &graphs, &tok, mt, args.val_limit)?;
    let unseen_eps = labeled(&unseen, &graphs, &tok, mt, args.val_limit)?;
    let obs = Observations::load(&data, args.obs)?;
    let features = |g: &NavGraph, n| obs.features(g, n);

    let out = &args.out;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let json_path = out.with_extension("json");
    let log_path = args
        .log
        .clone()
        .unwrap_or_else(|| out.with_extension("log"));
    let state_path = out.with_extension("resume.safetensors");
    let info_path = out.with_extension("resume.json");

    let params = match &args.init {
        Some(path) => Params::load(net_cfg, path)?,
        None => Params::init(net_cfg, args.seed)?,
    };
    eprintln!(
        "follower: {} parameters; {} train / {} val_seen / {} val_unseen instructions; obs {}; {} epochs ({} teacher forcing, then {} on {:.0}% of the steps), batch {}, lr {}, seed {}",
        params.num_parameters(),
        train_eps.len(),
        seen_eps.len(),
        unseen_eps.len(),
        args.obs.name(),
        settings.epochs,
        settings.teacher_epochs.min(settings.epochs),
        settings.student.name(),
        100.0 * settings.student_prob,
        settings.batch_size,
        settings.lr,
        settings.seed
    );
    let mut trainer = Trainer::new(params, settings)?;
    let mut history: Vec<EpochLog> = Vec::new();
    let mut elapsed_before = 0.0;
    let mut first_epoch = 0;
    if args.resume {
        let text = std::fs::read_to_string(&info_path)
            .with_context(|| format!("cannot resume: cannot read {}", info_path.display()))?;
        let info: ResumeInfo = serde_json::from_str(&text).with_context(|| {
            format!(
                "cannot resume: {} is not a resume file",
                info_path.display()
            )
        })?;
        // More epochs than the interrupted run planned are fine: the schedule of an epoch
        // does not depend on how many follow it.
        let same = TrainSettings {
            epochs: settings.epochs,
            ..info.settings
        } == settings;
        if !same
            || info.epochs_done > settings.epochs
            || info.net != net_cfg
            || info.obs != args.obs.name()
        {
            bail!(
                "cannot resume: {} was written by a run with other settings",
                info_path.display()
            );
        }
        trainer.load_state(&state_path)?;
        first_epoch = info.epochs_done;
        elapsed_before = info.elapsed_s;
        history = info.history;
        eprintln!("resuming after epoch {first_epoch}");
    }
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(args.resume)
        .write(true)
        .truncate(!args.resume)
        .open(&log_path)
        .with_context(|| format!("cannot write {}", log_path.display()))?;
    // The program as users call it, whatever copy of the binary ran.
    let command: Vec<String> = std::iter::once("vln-bench".to_string())
        .chain(std::env::args().skip(1))
        .collect();
    let manifest = data.manifest_file();
    let data_sha = if manifest.is_file() {
        sha256_file(&manifest).ok()
    } else {
        None
    };
    let tokenizer_sha = sha256_file(&args.tokenizer).ok();

    let mut best = history
        .iter()
        .filter(|h| h.best)
        .map(|h| h.val_unseen.spl)
        .fold(f64::NEG_INFINITY, f64::max);
    for epoch in first_epoch..settings.epochs {
        let bar = ProgressBar::new(0).with_style(
            ProgressStyle::with_template(&format!(
                "epoch {}/{} {{bar:40}} {{pos}}/{{len}} batches, eta {{eta}}",
                epoch + 1,
                settings.epochs
            ))
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        let t0 = Instant::now();
        let stats = trainer.train_epoch(epoch, &train_eps, &features, &mut |done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        })?;
        bar.finish_and_clear();
        let train_s = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let (_, _, vs) = evaluate(trainer.follower(), &seen_eps, &features, 64)?;
        let (_, _, vu) = evaluate(trainer.follower(), &unseen_eps, &features, 64)?;
        let val_s = t1.elapsed().as_secs_f64();
        let is_best = vu.spl > best;
        let entry = EpochLog {
            epoch: epoch + 1,
            forcing: settings.forcing(epoch).name().to_string(),
            loss: stats.loss,
            train_s,
            val_s,
            val_seen: vs,
            val_unseen: vu,
            best: is_best,
        };
        let line = epoch_line(&entry);
        eprintln!("{line}");
        writeln!(log, "{line}").with_context(|| format!("cannot write {}", log_path.display()))?;
        history.push(entry);
        let elapsed = elapsed_before + start.elapsed().as_secs_f64();
        if is_best {
            best = vu.spl;
            trainer.params().save(out)?;
            write_config(
                &json_path,
                net_cfg,
                &settings,
                &args,
                &command,
                &data_sha,
                &tokenizer_sha,
                elapsed,
                &history,
                false,
            )?;
        }
        trainer.save_state(&state_path)?;
        let info = ResumeInfo {
            settings,
            net: net_cfg,
            obs: args.obs.name().to_string(),
            epochs_done: epoch + 1,
            elapsed_s: elapsed,
            history: history.clone(),
        };
        std::fs::write(&info_path, serde_json::to_string_pretty(&info)?)
            .with_context(|| format!("cannot write {}", info_path.display()))?;
    }
    let elapsed = elapsed_before + start.elapsed().as_secs_f64();
    write_config(
        &json_path,
        net_cfg,
        &settings,
        &args,
        &command,
        &data_sha,
        &tokenizer_sha,
        elapsed,
        &history,
        true,
    )?;
    // The run is complete: its resume state is no longer needed.
    let _ = std::fs::remove_file(&state_path);
    let _ = std::fs::remove_file(&info_path);
    let sha = sha256_file(out).unwrap_or_default();
    if let Some(b) = history.iter().rev().find(|h| h.best) {
        println!(
            "follower: best epoch {} of {}: val_unseen SR {} SPL {} nDTW {} sDTW {} NE {:.2}; val_seen SR {} SPL {}; wrote {} (sha256 {sha}) and {} in {:.0} s",
            b.epoch,
            settings.epochs,
            pct(b.val_unseen.success_rate),
            pct(b.val_unseen.spl),
            pct(b.val_unseen.ndtw),
            pct(b.val_unseen.sdtw),
            b.val_unseen.nav_error,
            pct(b.val_seen.success_rate),
            pct(b.val_seen.spl),
            out.display(),
            json_path.display(),
            elapsed
        );
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn write_config(
    path: &Path,
    net: NetConfig,
    settings: &TrainSettings,
    args: &AgentArgs,
    command: &[String],
    data_sha: &Option<String>,
    tokenizer_sha: &Option<String>,
    elapsed: f64,
    history: &[EpochLog],
    finished: bool,
) -> Result<()> {
    let best = history.iter().rev().find(|h| h.best);
    let cfg = CheckpointConfig {
        net,
        training: serde_json::json!({
            "command": command.join(" "),
            "seed": settings.seed,
            "settings": settings,
            "obs": args.obs.name(),
            "init": args.init.as_ref().map(|p| p.display().to_string()),
            "train_limit": args.train_limit,
            "val_limit": args.val_limit,
            "data_manifest_sha256": data_sha,
            "tokenizer_sha256": tokenizer_sha,
            "wall_time_s": (elapsed * 10.0).round() / 10.0,
            "finished": finished,
            "threads": rayon::current_num_threads(),
            "best_epoch": best.map(|b| b.epoch),
            "headline": best.map(|b| serde_json::json!({
                "val_unseen": b.val_unseen,
                "val_seen": b.val_seen,
            })),
            "history": history,
        }),
    };
    std::fs::write(path, serde_json::to_string_pretty(&cfg)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))
}
