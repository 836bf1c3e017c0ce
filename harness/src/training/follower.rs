//! Imitation learning of the follower on R2R train (teacher forcing, then student forcing
//! toward the shortest path to the goal, `agents::train`), validated on val_seen and
//! val_unseen after every epoch with the exact metrics; the checkpoint with the best
//! val_seen SPL is kept (val_unseen is reported, never chosen on).
//!
//! After every epoch the trainer's full state (weights, optimiser moments, history) is
//! written beside the checkpoint, so a resumed run continues an interrupted one exactly.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use agents::follower::net::{NetConfig, Params};
use agents::follower::CheckpointConfig;
use agents::nn::Progress;
use agents::tokenizer::InstructionTokenizer;
use agents::train::{evaluate, LabeledEpisode, TrainSettings, Trainer};
use anyhow::{bail, Context, Result};
use r2r::connectivity::load_graphs;
use r2r::manifest::sha256_file;
use r2r::metrics::nav_error::NE;
use r2r::metrics::ndtw::NDTW;
use r2r::metrics::sdtw::SDTW;
use r2r::metrics::spl::SPL;
use r2r::metrics::success::SR;
use r2r::metrics::Summary;
use r2r::observation::features::Features;
use r2r::observation::fixed::{ObservationKind, Observations};
use r2r::observation::store::GroundTruth;
use r2r::{DataDir, Dataset, NavGraph, Split};
use serde::{Deserialize, Serialize};

use super::{open_log, sha256_of, with_facts, TrainingRun};
use crate::agent_eval::{keep_candle_elementwise_serial, with_gold};
use crate::progress::TrainingBar;
use crate::report::{pct, write_json};
use crate::runs::journal::describe_difference;

/// The shape of a new network (the rest of its [`NetConfig`] is the default).
#[derive(Debug, Clone, Copy)]
pub struct NetShape {
    /// Word embedding size.
    pub embed_dim: usize,
    /// Decoder hidden size (each encoder direction has half).
    pub hidden_dim: usize,
    /// Dropout in training.
    pub dropout: f32,
    /// Size of the embedding of each view's caption words (0: not embedded).
    pub lang_dim: usize,
    /// Size of the embedding of each view's detection scores (0: not embedded).
    pub det_dim: usize,
    /// Whether the candidates carry the instruction–caption word-match cue.
    pub word_match: bool,
}

impl NetShape {
    fn config(self, vocab_size: usize) -> NetConfig {
        NetConfig {
            embed_dim: self.embed_dim,
            hidden_dim: self.hidden_dim,
            dropout: self.dropout,
            lang_dim: self.lang_dim,
            det_dim: self.det_dim,
            word_match: self.word_match,
            ..NetConfig::new(vocab_size)
        }
    }
}

/// What a run trains and where it writes.
#[derive(Debug, Clone)]
pub struct Options {
    /// The best weights; the configuration goes beside them (.json), and the log (.log)
    /// unless `log` says otherwise.
    pub out: PathBuf,
    /// The per-epoch log.
    pub log: Option<PathBuf>,
    /// The instruction tokenizer.
    pub tokenizer: PathBuf,
    /// Weights to start from instead of a fresh initialisation.
    pub init: Option<PathBuf>,
    /// What the agent observes in training and validation.
    pub obs: ObservationKind,
    /// Train on the first this many training instructions only.
    pub train_limit: Option<usize>,
    /// Validate on the first this many instructions of each validation split only.
    pub val_limit: Option<usize>,
    /// Continue the interrupted run whose state lies beside `out`.
    pub resume: bool,
    /// The network.
    pub net: NetShape,
    /// The schedule, optimiser and seed.
    pub settings: TrainSettings,
}

/// One epoch's line of the log.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EpochLog {
    /// The epoch, from 1.
    pub epoch: usize,
    /// How the agent moved.
    pub forcing: String,
    /// The mean training loss.
    pub loss: f64,
    /// Seconds of training.
    pub train_s: f64,
    /// Seconds of validation.
    pub val_s: f64,
    /// The metrics on val_seen.
    pub val_seen: Summary,
    /// The metrics on val_unseen.
    pub val_unseen: Summary,
    /// Whether it is the best epoch so far (by val_seen SPL).
    pub best: bool,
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

/// The files of a run: the checkpoint (`out`), its configuration, the log and the resume
/// state beside it.
struct Files {
    out: PathBuf,
    json: PathBuf,
    log: PathBuf,
    state: PathBuf,
    info: PathBuf,
}

impl Files {
    fn new(options: &Options) -> Self {
        let out = options.out.clone();
        Files {
            json: out.with_extension("json"),
            log: options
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

/// An epoch's line of the log (and of stderr).
pub fn epoch_line(l: &EpochLog) -> String {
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

/// The record of a run, written as the checkpoint's configuration.
struct Record<'a> {
    options: &'a Options,
    net: NetConfig,
    inputs: Inputs,
    run: TrainingRun,
}

impl Record<'_> {
    /// Writes the configuration: the architecture and the training record so far.
    fn write(&self, path: &Path, history: &[EpochLog], elapsed: f64, finished: bool) -> Result<()> {
        let best = history.iter().rev().find(|h| h.best);
        let options = self.options;
        let training = serde_json::json!({
            "seed": options.settings.seed,
            "settings": options.settings,
            "obs": options.obs.name(),
            "init": options.init.as_ref().map(|p| p.display().to_string()),
            "train_limit": options.train_limit,
            "val_limit": options.val_limit,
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

/// Reads and checks the resume record beside `out`.
fn read_resume(
    files: &Files,
    options: &Options,
    net: NetConfig,
    inputs: &Inputs,
) -> Result<Resumed> {
    let settings = options.settings;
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
    if !same
        || info.epochs_done > settings.epochs
        || info.net != net
        || info.obs != options.obs.name()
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

/// What a finished run kept.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The best epoch, if any epoch ran.
    pub best: Option<EpochLog>,
    /// The epochs of the run.
    pub epochs: usize,
    /// The checkpoint written.
    pub out: PathBuf,
    /// Its configuration.
    pub json: PathBuf,
    /// Seconds of the run, resumed parts included.
    pub elapsed_s: f64,
}

impl Outcome {
    /// The closing line: the best epoch and what was written.
    pub fn summary(&self) -> Option<String> {
        let b = self.best.as_ref()?;
        Some(format!(
            "follower: best epoch {} of {}: val_unseen SR {} SPL {} nDTW {} sDTW {} NE {:.2}; val_seen SR {} SPL {}; wrote {} (sha256 {}) and {} in {:.0} s",
            b.epoch,
            self.epochs,
            pct(b.val_unseen[&SR]),
            pct(b.val_unseen[&SPL]),
            pct(b.val_unseen[&NDTW]),
            pct(b.val_unseen[&SDTW]),
            b.val_unseen[&NE],
            pct(b.val_seen[&SR]),
            pct(b.val_seen[&SPL]),
            self.out.display(),
            sha256_file(&self.out).unwrap_or_default(),
            self.json.display(),
            self.elapsed_s
        ))
    }
}

/// Trains (or resumes) a follower on `data` as `options` say, from `start` (when the
/// command began), writing the checkpoint, its record, the log and the resume state.
pub fn train(data: &DataDir, options: &Options, start: Instant) -> Result<Outcome> {
    keep_candle_elementwise_serial();
    let settings = options.settings;
    if settings.epochs == 0 || settings.batch_size == 0 {
        bail!("--epochs and --batch-size must be at least 1");
    }
    let tok = InstructionTokenizer::load(&options.tokenizer)?;
    let net_cfg = options.net.config(tok.vocab_size());
    let files = Files::new(options);
    let inputs = Inputs {
        train_limit: options.train_limit,
        val_limit: options.val_limit,
        tokenizer_sha256: sha256_of(&options.tokenizer),
        init_sha256: options.init.as_deref().and_then(sha256_of),
        data_manifest_sha256: sha256_of(&data.manifest_file()),
    };
    let resumed = options
        .resume
        .then(|| read_resume(&files, options, net_cfg, &inputs))
        .transpose()?;
    let splits = [Split::Train, Split::ValSeen, Split::ValUnseen]
        .map(|s| Dataset::load(data, s))
        .into_iter()
        .collect::<Result<Vec<_>, _>>()?;
    let mut scans: Vec<String> = splits.iter().flat_map(Dataset::scans).collect();
    scans.sort();
    scans.dedup();
    let graphs = load_graphs(data, &scans)?;
    let mt = net_cfg.max_tokens;
    let eps = Episodes {
        train: labeled(&splits[0], &graphs, &tok, mt, options.train_limit)?,
        seen: labeled(&splits[1], &graphs, &tok, mt, options.val_limit)?,
        unseen: labeled(&splits[2], &graphs, &tok, mt, options.val_limit)?,
    };
    // The ground truth is read for the observations and for the caption vocabulary of the
    // word-match cue (which --obs blank training still has: the map is the model's own).
    let gt = (options.obs.needs_ground_truth() || net_cfg.word_match)
        .then(|| GroundTruth::load_default(data))
        .transpose()?;
    let obs = match options.obs.needs_ground_truth() {
        true => Observations::new(options.obs, gt.as_ref(), &graphs)?,
        false => Observations::blank(),
    };
    let features = |g: &NavGraph, n| obs.get(g.scan(), n);

    let mut params = match &options.init {
        Some(path) => Params::load(net_cfg, path)?,
        None => Params::init(net_cfg, settings.seed)?,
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
        options.obs.name(),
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
        options,
        net: net_cfg,
        inputs,
        run: TrainingRun::start(data),
    };
    run_epochs(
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
fn run_epochs(
    trainer: &mut Trainer,
    record: &Record<'_>,
    files: &Files,
    resumed: Option<Resumed>,
    eps: &Episodes<'_>,
    features: &(dyn Fn(&NavGraph, r2r::Node) -> Features + Sync),
    start: Instant,
) -> Result<Outcome> {
    let (options, settings) = (record.options, record.options.settings);
    let (first_epoch, elapsed_before, mut history) = match resumed {
        Some(Resumed { info, state }) => {
            trainer.load_state(&state)?;
            eprintln!("resuming after epoch {}", info.epochs_done);
            (info.epochs_done, info.elapsed_s, info.history)
        }
        None => (0, 0.0, Vec::new()),
    };
    let mut log = open_log(&files.log, options.resume)?;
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
            obs: options.obs.name().to_string(),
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
    Ok(Outcome {
        best: history.iter().rev().find(|h| h.best).cloned(),
        epochs: settings.epochs,
        out: files.out.clone(),
        json: files.json.clone(),
        elapsed_s: elapsed,
    })
}

/// One epoch of training and its validation; `best` is the best val_seen SPL so far (the
/// selection is made on val_seen: val_unseen is what the model is reported on).
fn train_epoch(
    trainer: &mut Trainer,
    epoch: usize,
    eps: &Episodes<'_>,
    features: &(dyn Fn(&NavGraph, r2r::Node) -> Features + Sync),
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
