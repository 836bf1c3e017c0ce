//! `vln-bench train structure-gen`: the Structure Generator on random walks over the train
//! scans' graphs (teacher forcing, then recurrent), written as one checkpoint holding both
//! stages plus a JSON record of the run.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use r2r::{Dataset, Split};
use serde_json::json;
use worldmodel::eval::evaluate;
use worldmodel::net::NetConfig;
use worldmodel::sg::write_checkpoint;
use worldmodel::train::{train, Phase, StepLog, TrainConfig, TrainWorld};
use worldmodel::{Stage, StructureGenerator};

use crate::commands::worldmodel::{bar, World};
use crate::commands::Globals;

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
    #[arg(long, default_value_t = TrainConfig::default().batch)]
    batch: usize,
    /// Peak learning rate of teacher forcing
    #[arg(long, default_value_t = TrainConfig::default().lr)]
    lr: f64,
    /// Learning rate at the start of recurrent training
    #[arg(long, default_value_t = TrainConfig::default().rec_lr)]
    rec_lr: f64,
    /// Channels at 1/2, 1/4 and 1/8 resolution (small values for quick trials)
    #[arg(long, value_delimiter = ',', default_values_t = NetConfig::default().widths)]
    widths: Vec<usize>,
    /// Where to write the checkpoint (the JSON record goes beside it)
    #[arg(long, default_value = "models/structure_gen.safetensors")]
    out: PathBuf,
    /// Also write every step's losses as JSON lines to FILE
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
    /// Print a loss line every N steps
    #[arg(long, default_value_t = 50)]
    log_every: usize,
    /// Skip the headline evaluation on val_unseen after training
    #[arg(long)]
    no_eval: bool,
}

pub fn run(g: &Globals, args: StructureGenArgs) -> Result<()> {
    let start = Instant::now();
    if args.tf_steps + args.rec_steps == 0 {
        anyhow::bail!("--tf-steps and --rec-steps are both 0: nothing to train");
    }
    let widths: [usize; 3] = args
        .widths
        .as_slice()
        .try_into()
        .map_err(|_| anyhow::anyhow!("--widths needs three numbers, e.g. 32,64,128"))?;
    let cfg = TrainConfig {
        seed: args.seed,
        batch: args.batch,
        tf_steps: args.tf_steps,
        rec_steps: args.rec_steps,
        lr: args.lr,
        rec_lr: args.rec_lr,
        net: NetConfig {
            widths,
            ..NetConfig::default()
        },
        ..TrainConfig::default()
    };
    cfg.net.validate().map_err(anyhow::Error::msg)?;
    let world = World::load(g)?;
    let data = world.data().clone();
    // Only the train scans' graphs are walked: val_unseen (and test) stay unseen.
    let train_scans = Dataset::load(&data, Split::Train)?.scans();
    let graphs: Vec<_> = train_scans
        .iter()
        .filter_map(|s| world.graphs().get(s))
        .collect();
    let tw = TrainWorld {
        graphs,
        gt: world.gt(),
    };
    let mut log_file = match &args.log {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("cannot create {}", p.display()))?,
        )),
        None => None,
    };
    let pb = bar(cfg.tf_steps + cfg.rec_steps, "training");
    let every = args.log_every.max(1);
    let mut log_err = None;
    let mut last: Option<StepLog> = None;
    let mut on_step = |s: &StepLog| {
        pb.inc(1);
        if let Some(f) = log_file.as_mut() {
            if let Err(e) = serde_json::to_writer(&mut *f, s)
                .map_err(std::io::Error::from)
                .and_then(|_| writeln!(f))
            {
                log_err.get_or_insert(e);
            }
        }
        if s.step.is_multiple_of(every) || s.step + 1 == s.steps {
            let phase = match s.phase {
                Phase::TeacherForcing => "teacher forcing",
                Phase::Recurrent => "recurrent",
            };
            let line = format!(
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
            );
            if pb.is_hidden() {
                eprintln!("{line}");
            } else {
                pb.println(line);
            }
        }
        last = Some(s.clone());
    };
    let trained = train(&tw, &cfg, &mut on_step)?;
    pb.finish_and_clear();
    if let Some(e) = log_err {
        anyhow::bail!("cannot write the log: {e}");
    }
    if let Some(mut f) = log_file {
        f.flush().context("cannot write the log")?;
    }
    let train_secs = start.elapsed().as_secs_f64();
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
    let mut headline = serde_json::Map::new();
    if !args.no_eval {
        let (seqs, _) = world.sequences(Some("val_unseen"), None)?;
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
    }
    let bytes =
        std::fs::read(&args.out).with_context(|| format!("cannot read {}", args.out.display()))?;
    let sha = r2r::manifest::sha256_bytes(&bytes);
    let manifest = r2r::manifest::sha256_file(&data.manifest_file()).ok();
    let command: Vec<String> = std::env::args().skip(1).collect();
    let record = json!({
        "model": "structure_gen",
        "command": format!("vln-bench {}", command.join(" ")),
        "seed": cfg.seed,
        "train": cfg,
        "train_scans": train_scans.len(),
        "data_manifest_sha256": manifest,
        "wall_time_s": start.elapsed().as_secs_f64(),
        "train_time_s": train_secs,
        "threads": rayon::current_num_threads(),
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
    std::fs::write(&json_path, serde_json::to_string_pretty(&record)? + "\n")
        .with_context(|| format!("cannot write {}", json_path.display()))?;
    let fmt = |stage: &str, key: &str| {
        headline
            .get(stage)
            .and_then(|h| h.get(key))
            .and_then(|v| v.as_f64())
            .map_or("—".to_string(), |v| format!("{v:.1}"))
    };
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
