//! `vln-bench train agent`: imitation learning of the follower on R2R train (teacher forcing,
//! then student forcing toward the shortest path to the goal), validated on val_seen and
//! val_unseen after every epoch with the exact metrics; the checkpoint with the best
//! val_seen SPL is kept (val_unseen is reported, never chosen on).
//!
//! After every epoch the trainer's full state (weights, optimiser moments, history) is
//! written beside the checkpoint, so `--resume` continues an interrupted run exactly.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use agents::follower::net::{NetConfig, Params};
use agents::follower::CheckpointConfig;
use agents::nn::Progress;
use agents::tokenizer::InstructionTokenizer;
use agents::train::{evaluate, Forcing, LabeledEpisode, TrainSettings, Trainer};
use anyhow::{bail, Context, Result};
use harness::agent_eval::{keep_candle_elementwise_serial, with_gold};
use harness::lock::Lock;
use harness::progress::TrainingBar;
use harness::report::{pct, write_json};
use harness::runs::journal::describe_difference;
use harness::training::{open_log, sha256_of, with_facts, TrainingRun};
use r2r::connectivity::load_graphs;
use r2r::manifest::sha256_file;
use r2r::metrics::nav_error::NE;
use r2r::metrics::ndtw::NDTW;
use r2r::metrics::sdtw::SDTW;
use r2r::metrics::spl::SPL;
use r2r::metrics::success::SR;
use r2r::metrics::Summary;
use r2r::observation::fixed::{ObservationKind, Observations};
use r2r::observation::store::GroundTruth;
use r2r::{Dataset, NavGraph, Split};
use serde::{Deserialize, Serialize};

use crate::commands::args::{
    at_least_one, dropout, non_negative, observation_kind, positive, probability, Globals,
    Tokenizer,
};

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
    #[command(flatten)]
    tokenizer: Tokenizer,
    /// The per-epoch log
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
    /// The seed of the initialisation, the batch order, dropout and sampled actions
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Passes over the training instructions
    #[arg(long, default_value_t = 12, value_parser = at_least_one())]
    epochs: usize,
    /// The first this many epochs use teacher forcing
    #[arg(long, default_value_t = 3)]
    teacher_epochs: usize,
    /// How the agent moves in the later epochs
    #[arg(long, value_enum, default_value = "argmax")]
    student: Student,
    /// In the student epochs, the probability that a step follows the agent's own action
    /// rather than the teacher's (1: pure student forcing)
    #[arg(long, default_value_t = 0.25, value_parser = probability)]
    student_prob: f64,
    /// Episodes per batch
    #[arg(long, default_value_t = 64, value_parser = at_least_one())]
    batch_size: usize,
    /// Adam learning rate
    #[arg(long, default_value_t = 1e-3, value_parser = positive)]
    lr: f64,
    /// Decoupled weight decay
    #[arg(long, default_value_t = 0.0, value_parser = non_negative)]
    weight_decay: f64,
    /// Word embedding size
    #[arg(long, default_value_t = 128, value_parser = at_least_one())]
    embed_dim: usize,
    /// Decoder hidden size (each encoder direction has half)
    #[arg(long, default_value_t = 256, value_parser = at_least_one())]
    hidden_dim: usize,
    /// Dropout in training
    #[arg(long, default_value_t = 0.3, value_parser = dropout)]
    dropout: f32,
    /// Size of the embedding of each view's caption words (0: the language layer is not
    /// embedded)
    #[arg(long, default_value_t = 32)]
    lang_dim: usize,
    /// Size of the embedding of each view's detection scores (0: not embedded)
    #[arg(long, default_value_t = 16)]
    det_dim: usize,
    /// Leave out the instruction–caption word-match cue of the candidates (with
    /// --lang-dim 0 --det-dim 0: the v1 network, which reads the structure alone)
    #[arg(long)]
    no_word_match: bool,
    /// What the agent observes in training and validation (blank: the ablation)
    #[arg(long, default_value = "gt", value_parser = observation_kind())]
    obs: ObservationKind,
    /// Train on the first N training instructions only (for quick runs)
    #[arg(long, value_name = "N", value_parser = at_least_one())]
    train_limit: Option<usize>,
    /// Validate on the first N instructions of each validation split only
    #[arg(long, value_name = "N", value_parser = at_least_one())]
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
    /// The file name (beside --out) of the optimiser state after `epochs_done` epochs. Each
    /// epoch's state goes to a file of its own before this record names it, so a kill
    /// between the two writes leaves a record and a state that belong together (absent in
    /// records written before: the one fixed state file).
    #[serde(default)]
    state: Option<String>,
    /// What else the result depends on (absent in records written before: such a run is
    /// not resumed, since what it trained on cannot be told).
    #[serde(default)]
    inputs: Option<Inputs>,
}

/// The inputs of a run besides its settings: a resumed run must have the same, or its
/// kept epoch would be chosen among epochs trained or validated on something else.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Inputs {
    train_limit: Option<usize>,
    val_limit: Option<usize>,
    tokenizer_sha256: Option<String>,
    init_sha256: Option<String>,
    data_manifest_sha256: Option<String>,
}

/// The files of a run: the checkpoint (`--out`), its configuration, the log and the resume
/// state beside it.
struct Files {
    out: PathBuf,
    json: PathBuf,
    log: PathBuf,
    state: PathBuf,
    info: PathBuf,
}

impl Files {
    fn new(args: &AgentArgs) -> Self {
        let out = args.out.clone();
        Files {
            json: out.with_extension("json"),
            log: args
                .log
                .clone()
                .unwrap_or_else(|| out.with_extension("log")),
            state: out.with_extension("resume.safetensors"),
            info: out.with_extension("resume.json"),
            out,
        }
    }

    /// The optimiser state after `epochs` epochs.
    fn state_after(&self, epochs: usize) -> PathBuf {
        self.out
            .with_extension(format!("resume-epoch{epochs}.safetensors"))
    }
}

/// The training and validation episodes.
struct Episodes<'a> {
    train: Vec<LabeledEpisode<'a>>,
    seen: Vec<LabeledEpisode<'a>>,
    unseen: Vec<LabeledEpisode<'a>>,
}

/// The first `limit` episodes of a split with their gold paths and tokens.
fn labeled<'a>(
    dataset: &'a Dataset,
    graphs: &'a BTreeMap<String, NavGraph>,
    tok: &InstructionTokenizer,
    max_tokens: usize,
    limit: Option<usize>,
) -> Result<Vec<LabeledEpisode<'a>>> {
    with_gold(dataset, graphs, limit)?
        .into_iter()
        .map(|(e, graph, gold)| {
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

fn epoch_line(l: &EpochLog) -> String {
    format!(
        "epoch {:>2} {:<16} loss {:.4}  val_seen SR {} SPL {} | val_unseen SR {} SPL {} nDTW {} sDTW {} NE {:.2}  ({:.0} s train, {:.0} s val){}",
        l.epoch,
        l.forcing,
        l.loss,
        pct(l.val_seen[&SR]),
        pct(l.val_seen[&SPL]),
        pct(l.val_unseen[&SR]),
        pct(l.val_unseen[&SPL]),
        pct(l.val_unseen[&NDTW]),
        pct(l.val_unseen[&SDTW]),
        l.val_unseen[&NE],
        l.train_s,
        l.val_s,
        if l.best { "  * best" } else { "" }
    )
}

impl AgentArgs {
    fn net_config(&self, vocab_size: usize) -> NetConfig {
        NetConfig {
            embed_dim: self.embed_dim,
            hidden_dim: self.hidden_dim,
            dropout: self.dropout,
            lang_dim: self.lang_dim,
            det_dim: self.det_dim,
            word_match: !self.no_word_match,
            ..NetConfig::new(vocab_size)
        }
    }

    fn settings(&self) -> TrainSettings {
        TrainSettings {
            epochs: self.epochs,
            teacher_epochs: self.teacher_epochs,
            student: match self.student {
                Student::Sample => Forcing::Sample,
                Student::Argmax => Forcing::Argmax,
            },
            student_prob: self.student_prob,
            batch_size: self.batch_size,
            lr: self.lr,
            weight_decay: self.weight_decay,
            seed: self.seed,
            ..TrainSettings::default()
        }
    }
}

/// The record of a run, written as the checkpoint's configuration.
struct Record<'a> {
    args: &'a AgentArgs,
    settings: TrainSettings,
    net: NetConfig,
    inputs: Inputs,
    run: TrainingRun,
}

impl Record<'_> {
    /// Writes the configuration: the architecture and the training record so far.
    fn write(&self, path: &Path, history: &[EpochLog], elapsed: f64, finished: bool) -> Result<()> {
        let best = history.iter().rev().find(|h| h.best);
        let args = self.args;
        let training = serde_json::json!({
            "seed": self.settings.seed,
            "settings": self.settings,
            "obs": args.obs.name(),
            "init": args.init.as_ref().map(|p| p.display().to_string()),
            "train_limit": args.train_limit,
            "val_limit": args.val_limit,
            "tokenizer_sha256": self.inputs.tokenizer_sha256,
            "wall_time_s": (elapsed * 10.0).round() / 10.0,
            "finished": finished,
            "best_epoch": best.map(|b| b.epoch),
            "selection": "the epoch with the best val_seen SPL",
            "headline": best.map(|b| serde_json::json!({
                "val_unseen": b.val_unseen,
                "val_seen": b.val_seen,
            })),
            "history": history,
        });
        let cfg = CheckpointConfig::new(self.net, with_facts(training, self.run.facts()))?;
        write_json(path, &cfg)
    }
}

/// An interrupted run's record and the optimiser state it names, checked before any work is
/// done: a run with other settings, or a record whose state is gone, is refused at once.
struct Resumed {
    info: ResumeInfo,
    state: PathBuf,
}

/// Reads and checks the resume record beside `--out`.
fn read_resume(
    files: &Files,
    args: &AgentArgs,
    settings: TrainSettings,
    net: NetConfig,
    inputs: &Inputs,
) -> Result<Resumed> {
    let info_path = &files.info;
    let text = std::fs::read_to_string(info_path)
        .with_context(|| format!("cannot resume: cannot read {}", info_path.display()))?;
    let info: ResumeInfo = serde_json::from_str(&text).with_context(|| {
        format!(
            "cannot resume: {} is not a resume file",
            info_path.display()
        )
    })?;
    // More epochs than the interrupted run planned are fine: the schedule of an epoch does
    // not depend on how many follow it.
    let same = TrainSettings {
        epochs: settings.epochs,
        ..info.settings
    } == settings;
    if !same || info.epochs_done > settings.epochs || info.net != net || info.obs != args.obs.name()
    {
        bail!(
            "cannot resume: {} was written by a run with other settings",
            info_path.display()
        );
    }
    let state = match &info.state {
        Some(name) => files.out.with_file_name(name),
        None => files.state.clone(),
    };
    if !state.is_file() {
        bail!(
            "cannot resume: {} names the optimiser state {}, which is missing (rerun without --resume to start over)",
            info_path.display(),
            state.display()
        );
    }
    match &info.inputs {
        None => bail!(
            "cannot resume: {} does not record what the run trained on (written by an older version); rerun without --resume",
            info_path.display()
        ),
        Some(old) if old != inputs => bail!(
            "cannot resume: {} was written by a run with other inputs ({}); rerun with those or without --resume",
            info_path.display(),
            describe_difference(old, inputs)
        ),
        Some(_) => {}
    }
    Ok(Resumed { info, state })
}

pub fn run(g: &Globals, args: AgentArgs) -> Result<()> {
    keep_candle_elementwise_serial();
    let start = Instant::now();
    if args.epochs == 0 || args.batch_size == 0 {
        bail!("--epochs and --batch-size must be at least 1");
    }
    // The checkpoint, its record, log and resume state are this run's alone, and their
    // folder must take them: both settled before an hour of training.
    let _lock = Lock::file(&args.out)?;
    let data = g.data()?;
    let tokenizer = &args.tokenizer.tokenizer;
    let tok = InstructionTokenizer::load(tokenizer)?;
    let net_cfg = args.net_config(tok.vocab_size());
    let settings = args.settings();
    let files = Files::new(&args);
    let inputs = Inputs {
        train_limit: args.train_limit,
        val_limit: args.val_limit,
        tokenizer_sha256: sha256_of(tokenizer),
        init_sha256: args.init.as_deref().and_then(sha256_of),
        data_manifest_sha256: sha256_of(&data.manifest_file()),
    };
    let resumed = args
        .resume
        .then(|| read_resume(&files, &args, settings, net_cfg, &inputs))
        .transpose()?;
    let splits = [Split::Train, Split::ValSeen, Split::ValUnseen]
        .map(|s| Dataset::load(&data, s))
        .into_iter()
        .collect::<Result<Vec<_>, _>>()?;
    let mut scans: Vec<String> = splits.iter().flat_map(Dataset::scans).collect();
    scans.sort();
    scans.dedup();
    let graphs = load_graphs(&data, &scans)?;
    let mt = net_cfg.max_tokens;
    let eps = Episodes {
        train: labeled(&splits[0], &graphs, &tok, mt, args.train_limit)?,
        seen: labeled(&splits[1], &graphs, &tok, mt, args.val_limit)?,
        unseen: labeled(&splits[2], &graphs, &tok, mt, args.val_limit)?,
    };
    // The ground truth is read for the observations and for the caption vocabulary of the
    // word-match cue (which --obs blank training still has: the map is the model's own).
    let gt = (args.obs.needs_ground_truth() || net_cfg.word_match)
        .then(|| GroundTruth::load_default(&data))
        .transpose()?;
    let obs = match args.obs.needs_ground_truth() {
        true => Observations::new(args.obs, gt.as_ref(), &graphs)?,
        false => Observations::blank(),
    };
    let features = |g: &NavGraph, n| obs.get(g.scan(), n);

    let mut params = match &args.init {
        Some(path) => Params::load(net_cfg, path)?,
        None => Params::init(net_cfg, args.seed)?,
    };
    if let (true, Some(gt)) = (net_cfg.word_match, &gt) {
        params = params.with_caption_words(tok.caption_word_map(gt.vocab()))?;
    }
    eprintln!(
        "follower: {} parameters; {} train / {} val_seen / {} val_unseen instructions; obs {}; {} epochs ({} teacher forcing, then {} on {:.0}% of the steps), batch {}, lr {}, seed {}",
        params.num_parameters(),
        eps.train.len(),
        eps.seen.len(),
        eps.unseen.len(),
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
    let record = Record {
        args: &args,
        settings,
        net: net_cfg,
        inputs,
        run: TrainingRun::start(&data),
    };
    train(
        &mut trainer,
        &record,
        &files,
        resumed,
        &eps,
        &features,
        start,
    )
}

/// Trains (or resumes) and writes the checkpoint, its record, the log and the resume state.
fn train(
    trainer: &mut Trainer,
    record: &Record<'_>,
    files: &Files,
    resumed: Option<Resumed>,
    eps: &Episodes<'_>,
    features: &(dyn Fn(&NavGraph, r2r::Node) -> r2r::observation::features::Features + Sync),
    start: Instant,
) -> Result<()> {
    let (args, settings) = (record.args, record.settings);
    let (first_epoch, elapsed_before, mut history) = match resumed {
        Some(Resumed { info, state }) => {
            trainer.load_state(&state)?;
            eprintln!("resuming after epoch {}", info.epochs_done);
            (info.epochs_done, info.elapsed_s, info.history)
        }
        None => (0, 0.0, Vec::new()),
    };
    let mut log = open_log(&files.log, args.resume)?;
    let mut best = history
        .iter()
        .filter(|h| h.best)
        .map(|h| h.val_seen[&SPL])
        .fold(f64::NEG_INFINITY, f64::max);
    for epoch in first_epoch..settings.epochs {
        let entry = train_epoch(trainer, epoch, eps, features, best)?;
        let line = epoch_line(&entry);
        eprintln!("{line}");
        writeln!(log, "{line}").with_context(|| format!("cannot write {}", files.log.display()))?;
        let is_best = entry.best;
        if is_best {
            best = entry.val_seen[&SPL];
        }
        history.push(entry);
        let elapsed = elapsed_before + start.elapsed().as_secs_f64();
        if is_best {
            trainer.params().save(&files.out)?;
            record.write(&files.json, &history, elapsed, false)?;
        }
        let state = files.state_after(epoch + 1);
        trainer.save_state(&state)?;
        let info = ResumeInfo {
            settings,
            net: record.net,
            obs: args.obs.name().to_string(),
            epochs_done: epoch + 1,
            elapsed_s: elapsed,
            history: history.clone(),
            state: state.file_name().map(|n| n.to_string_lossy().into_owned()),
            inputs: Some(record.inputs.clone()),
        };
        write_json(&files.info, &info)?;
        // Only now is the previous epoch's state unused.
        let _ = std::fs::remove_file(files.state_after(epoch));
        let _ = std::fs::remove_file(&files.state);
    }
    let elapsed = elapsed_before + start.elapsed().as_secs_f64();
    record.write(&files.json, &history, elapsed, true)?;
    // The run is complete: its resume state is no longer needed. The record goes first, so
    // that a kill between the removals never leaves a record naming a state that is gone
    // (which `--resume` would refuse); a stranded state file without its record is inert.
    let _ = std::fs::remove_file(&files.info);
    let _ = std::fs::remove_file(files.state_after(settings.epochs));
    let _ = std::fs::remove_file(&files.state);
    if let Some(b) = history.iter().rev().find(|h| h.best) {
        print_best(b, settings.epochs, files, elapsed);
    }
    Ok(())
}

/// The closing line: the best epoch and what was written.
fn print_best(b: &EpochLog, epochs: usize, files: &Files, elapsed: f64) {
    println!(
        "follower: best epoch {} of {}: val_unseen SR {} SPL {} nDTW {} sDTW {} NE {:.2}; val_seen SR {} SPL {}; wrote {} (sha256 {}) and {} in {:.0} s",
        b.epoch,
        epochs,
        pct(b.val_unseen[&SR]),
        pct(b.val_unseen[&SPL]),
        pct(b.val_unseen[&NDTW]),
        pct(b.val_unseen[&SDTW]),
        b.val_unseen[&NE],
        pct(b.val_seen[&SR]),
        pct(b.val_seen[&SPL]),
        files.out.display(),
        sha256_file(&files.out).unwrap_or_default(),
        files.json.display(),
        elapsed
    );
}

/// One epoch of training and its validation; `best` is the best val_seen SPL so far (the
/// selection is made on val_seen: val_unseen is what the model is reported on).
fn train_epoch(
    trainer: &mut Trainer,
    epoch: usize,
    eps: &Episodes<'_>,
    features: &(dyn Fn(&NavGraph, r2r::Node) -> r2r::observation::features::Features + Sync),
    best: f64,
) -> Result<EpochLog> {
    let epochs = trainer.settings().epochs;
    let bar = TrainingBar::new(&format!(
        "epoch {}/{epochs} {{bar:40}} {{pos}}/{{len}} batches, eta {{eta}}",
        epoch + 1
    ));
    let t0 = Instant::now();
    let stats =
        trainer.train_epoch(epoch, &eps.train, features, &mut |p: Progress<'_, _, _>| {
            bar.on(&p)
        })?;
    bar.finish();
    let train_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let (_, _, vs) = evaluate(trainer.follower(), &eps.seen, features, 64)?;
    let (_, _, vu) = evaluate(trainer.follower(), &eps.unseen, features, 64)?;
    Ok(EpochLog {
        epoch: epoch + 1,
        forcing: trainer.settings().forcing(epoch).name().to_string(),
        loss: stats.loss,
        train_s,
        val_s: t1.elapsed().as_secs_f64(),
        best: vs[&SPL] > best,
        val_seen: vs,
        val_unseen: vu,
    })
}
