//! `vln-bench train agent`: imitation learning of the follower on R2R train, validated on
//! val_seen and val_unseen after every epoch, keeping the best val_seen SPL; `--resume`
//! continues an interrupted run exactly (`harness::training::follower`).

use std::path::PathBuf;
use std::time::Instant;

use agents::train::{Forcing, TrainSettings};
use anyhow::Result;
use harness::lock::Lock;
use harness::training::follower::{self, NetShape, Options};
use r2r::observation::fixed::ObservationKind;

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

impl AgentArgs {
    fn options(&self) -> Options {
        Options {
            out: self.out.clone(),
            log: self.log.clone(),
            tokenizer: self.tokenizer.tokenizer.clone(),
            init: self.init.clone(),
            obs: self.obs,
            train_limit: self.train_limit,
            val_limit: self.val_limit,
            resume: self.resume,
            net: NetShape {
                embed_dim: self.embed_dim,
                hidden_dim: self.hidden_dim,
                dropout: self.dropout,
                lang_dim: self.lang_dim,
                det_dim: self.det_dim,
                word_match: !self.no_word_match,
            },
            settings: TrainSettings {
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
            },
        }
    }
}

pub fn run(g: &Globals, args: AgentArgs) -> Result<()> {
    let start = Instant::now();
    // The checkpoint, its record, log and resume state are this run's alone, and their
    // folder must take them: both settled before an hour of training.
    let _lock = Lock::file(&args.out)?;
    let data = g.data()?;
    let outcome = follower::train(&data, &args.options(), start)?;
    if let Some(line) = outcome.summary() {
        println!("{line}");
    }
    Ok(())
}
