//! `vln-bench train structure-gen`: the Structure Generator on random walks over the train
//! scans' graphs (teacher forcing, then recurrent), written as one checkpoint holding both
//! stages plus a JSON record of the run.

use std::io::Write;
use std::path::PathBuf;

use agents::nn::Progress;
use anyhow::{Context, Result};
use harness::lock::Lock;
use harness::progress::TrainingBar;
use harness::report::write_json;
use harness::training::{open_log, structure_record, with_facts, TrainingRun};
use harness::world_eval::World;
use r2r::observation::store::ObsSettings;
use r2r::Split;
use serde_json::json;
use worldmodel::random_walks::TrainWorld;
use worldmodel::structure::eval::evaluate;
use worldmodel::structure_gen::net::NetConfig;
use worldmodel::structure_gen::train::{train, Event, Phase, StepLog, TrainConfig, Trained};
use worldmodel::structure_gen::write_checkpoint;
use worldmodel::{Stage, StructureGenerator};

use crate::commands::args::{at_least_one, positive, Globals};

/// The default `--widths` as the flag is written, comma-separated (clap would show a list
/// default separated by spaces, which the flag does not accept).
fn default_widths() -> &'static str {
    static WIDTHS: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    WIDTHS.get_or_init(|| NetConfig::default().widths.map(|w| w.to_string()).join(","))
}

/// Arguments of `vln-bench train structure-gen`.
#[derive(Debug, clap::Args)]
pub struct StructureGenArgs {
    /// Seed of weights, walks, augmentation and noise
    #[arg(long, default_value_t = 2021)]
    seed: u64,
    /// Optimisation steps of teacher forcing
    #[arg(long, default_value_t = TrainConfig::default().tf_steps)]
    tf_steps: usize,
    /// Optimisation steps of recurrent training
    #[arg(long, default_value_t = TrainConfig::default().rec_steps)]
    rec_steps: usize,
    /// Walks per batch
    #[arg(long, default_value_t = TrainConfig::default().batch, value_parser = at_least_one())]
    batch: usize,
    /// Peak learning rate of teacher forcing
    #[arg(long, default_value_t = TrainConfig::default().lr, value_parser = positive)]
    lr: f64,
    /// Learning rate at the start of recurrent training
    #[arg(long, default_value_t = TrainConfig::default().rec_lr, value_parser = positive)]
    rec_lr: f64,
    /// Channels at 1/2, 1/4 and 1/8 resolution (small values for quick trials)
    #[arg(long, value_delimiter = ',', default_value = default_widths(), value_parser = at_least_one())]
    widths: Vec<usize>,
    /// Where to write the checkpoint (the JSON record goes beside it)
    #[arg(long, default_value = "models/structure_gen.safetensors")]
    out: PathBuf,
    /// Also write every step's losses as JSON lines to FILE
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
    /// Print a loss line every N steps
    #[arg(long, default_value_t = 50, value_parser = at_least_one())]
    log_every: usize,
    /// Skip the headline evaluation on val_unseen after training
    #[arg(long)]
    no_eval: bool,
    /// Train on panoramas painted from the REVERIE annotations alone, without the
    /// detections (the structure layer before observations v2; the shipped checkpoint was
    /// trained so). The headline evaluation reads today's structure either way
    #[arg(long)]
    annotations_only: bool,
}

impl StructureGenArgs {
    fn config(&self) -> Result<TrainConfig> {
        let widths: [usize; 3] = self
            .widths
            .as_slice()
            .try_into()
            .map_err(|_| anyhow::anyhow!("--widths needs three numbers, e.g. 32,64,128"))?;
        let cfg = TrainConfig {
            seed: self.seed,
            batch: self.batch,
            tf_steps: self.tf_steps,
            rec_steps: self.rec_steps,
            lr: self.lr,
            rec_lr: self.rec_lr,
            net: NetConfig {
                widths,
                ..NetConfig::default()
            },
            ..TrainConfig::default()
        };
        cfg.net.validate().map_err(anyhow::Error::msg)?;
        Ok(cfg)
    }
}

/// The line printed for a step.
fn step_line(s: &StepLog) -> String {
    let phase = match s.phase {
        Phase::TeacherForcing => "teacher forcing",
        Phase::Recurrent => "recurrent",
    };
    format!(
        "{phase} step {}/{}: loss {:.4} (ce {:.4}, l1 {:.4}, kl {:.4}), {} samples, lr {:.2e}, {:.0} s",
        s.step + 1,
        s.steps,
        s.loss,
        s.ce,
        s.l1,
        s.kl,
        s.samples,
        s.lr,
        s.secs
    )
}

/// Trains, writing every step's losses to `--log` and a line every `--log-every` steps;
/// returns the result and the last step's losses.
fn run_training(
    args: &StructureGenArgs,
    tw: &TrainWorld,
    cfg: &TrainConfig,
) -> Result<(Trained, Option<StepLog>)> {
    let mut log_file = match &args.log {
        Some(p) => Some(std::io::BufWriter::new(open_log(p, false)?)),
        None => None,
    };
    let bar = TrainingBar::new("training {bar:40} {pos}/{len}, eta {eta}");
    let every = args.log_every.max(1);
    let mut log_err = None;
    let mut last: Option<StepLog> = None;
    let mut on_event = |e: Event<'_>| {
        bar.on(&e);
        let Progress::Step(s) = e else {
            return;
        };
        if let Some(f) = log_file.as_mut() {
            if let Err(e) = serde_json::to_writer(&mut *f, s)
                .map_err(std::io::Error::from)
                .and_then(|_| writeln!(f))
            {
                log_err.get_or_insert(e);
            }
        }
        if s.step.is_multiple_of(every) || s.step + 1 == s.steps {
            bar.println(&step_line(s));
        }
        last = Some(s.clone());
    };
    let trained = train(tw, cfg, &mut on_event)?;
    bar.finish();
    if let Some(e) = log_err {
        anyhow::bail!("cannot write the log: {e}");
    }
    if let Some(mut f) = log_file {
        f.flush().context("cannot write the log")?;
    }
    Ok((trained, last))
}

/// The headline evaluation of both stages: val_unseen, context 1.
fn headline(
    world: &World,
    args: &StructureGenArgs,
) -> Result<serde_json::Map<String, serde_json::Value>> {
    let mut headline = serde_json::Map::new();
    let (seqs, _) = world.sequences(Some(Split::ValUnseen), None)?;
    for stage in Stage::ALL {
        let sg = StructureGenerator::load_stage(&args.out, stage)?;
        let e = evaluate(&sg, &world.eval_world(), &seqs, 1, &|_| {})?;
        let row = e.row(stage.prefix());
        headline.insert(
            stage.prefix().to_string(),
            json!({"split": "val_unseen", "context": 1, "step1": row.step1, "steps1to6": row.steps1to6,
                   "step1_void": row.step1_void, "steps1to6_void": row.steps1to6_void}),
        );
    }
    Ok(headline)
}

pub fn run(g: &Globals, args: StructureGenArgs) -> Result<()> {
    if args.tf_steps + args.rec_steps == 0 {
        anyhow::bail!("--tf-steps and --rec-steps are both 0: nothing to train");
    }
    let cfg = args.config()?;
    let _lock = Lock::file(&args.out)?;
    let data = g.data()?;
    let run = TrainingRun::start(&data);
    let world = World::load(&data)?;
    // Only the train scans' graphs are walked: val_unseen (and test) stay unseen.
    let graphs = world.split_graphs(Split::Train)?;
    let train_scans = graphs.len();
    let annotations_only = args
        .annotations_only
        .then(|| world.gt_with(ObsSettings::default().annotations_only()));
    let tw = TrainWorld {
        graphs,
        gt: annotations_only.as_ref().unwrap_or(world.gt()),
    };
    let (trained, last) = run_training(&args, &tw, &cfg)?;
    let train_secs = run.elapsed_s();
    write_checkpoint(
        &args.out,
        &trained.net,
        &[
            (
                Stage::TeacherForcing,
                &trained.teacher_forcing,
                trained.tf_calibration.void_offset,
            ),
            (
                Stage::Recurrent,
                &trained.recurrent,
                trained.rec_calibration.void_offset,
            ),
        ],
    )?;
    let headline = if args.no_eval {
        serde_json::Map::new()
    } else {
        headline(&world, &args)?
    };
    let bytes =
        std::fs::read(&args.out).with_context(|| format!("cannot read {}", args.out.display()))?;
    let sha = r2r::manifest::sha256_bytes(&bytes);
    let record = json!({
        "model": "structure_gen",
        "seed": cfg.seed,
        "train": cfg,
        "train_scans": train_scans,
        "structure": structure_record(args.annotations_only),
        "wall_time_s": run.elapsed_s(),
        "train_time_s": train_secs,
        "final_step": last,
        "void_offset_calibration": {
            "teacher_forcing": trained.tf_calibration,
            "recurrent": trained.rec_calibration,
        },
        "headline": headline,
        "checkpoint": args.out.file_name().map(|f| f.to_string_lossy().to_string()),
        "checkpoint_bytes": bytes.len(),
        "checkpoint_sha256": sha,
    });
    let json_path = args.out.with_extension("json");
    write_json(&json_path, &with_facts(record, run.facts()))?;
    println!(
        "structure-gen: {} + {} steps in {:.0} s; wrote {} ({} bytes, sha256 {sha}) and {}",
        cfg.tf_steps,
        cfg.rec_steps,
        train_secs,
        args.out.display(),
        bytes.len(),
        json_path.display()
    );
    if !args.no_eval {
        let fmt = |stage: &str, key: &str| {
            headline
                .get(stage)
                .and_then(|h| h.get(key))
                .and_then(|v| v.as_f64())
                .map_or("—".to_string(), |v| format!("{v:.1}"))
        };
        println!(
            "val_unseen context 1 mIOU (void excluded): recurrent {} at 1 step, {} over 1-6 steps; teacher forcing {} / {}",
            fmt("recurrent", "step1"),
            fmt("recurrent", "steps1to6"),
            fmt("teacher_forcing", "step1"),
            fmt("teacher_forcing", "steps1to6")
        );
    }
    Ok(())
}
