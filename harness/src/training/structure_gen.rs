//! The Structure Generator on random walks over the train scans' graphs (teacher forcing,
//! then recurrent, `worldmodel::structure_gen::train`), written as one checkpoint holding
//! both stages plus a JSON record of the run, and its headline on val_unseen.

use std::io::Write;
use std::path::PathBuf;

use agents::nn::Progress;
use anyhow::{Context, Result};
use r2r::observation::store::ObsSettings;
use r2r::{DataDir, Split};
use serde_json::json;
use worldmodel::random_walks::TrainWorld;
use worldmodel::structure::eval::evaluate;
use worldmodel::structure_gen::train::{train as train_net, Event, Phase, StepLog, TrainConfig};
use worldmodel::structure_gen::write_checkpoint;
use worldmodel::{Stage, StructureGenerator};

use super::{open_log, structure_record, with_facts, TrainingRun};
use crate::progress::TrainingBar;
use crate::report::write_json;
use crate::world_eval::World;

/// What a run trains and where it writes.
#[derive(Debug, Clone)]
pub struct Options {
    /// The checkpoint (the JSON record goes beside it).
    pub out: PathBuf,
    /// Also write every step's losses as JSON lines here.
    pub log: Option<PathBuf>,
    /// Print a loss line every this many steps.
    pub log_every: usize,
    /// Skip the headline evaluation on val_unseen.
    pub no_eval: bool,
    /// Train on panoramas painted from the annotations alone (the headline reads today's
    /// structure either way).
    pub annotations_only: bool,
    /// The network, schedule and seed.
    pub config: TrainConfig,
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

/// Trains, writing every step's losses to the log and a line every `log_every` steps;
/// returns the result and the last step's losses.
fn run_training(
    options: &Options,
    tw: &TrainWorld,
) -> Result<(worldmodel::structure_gen::train::Trained, Option<StepLog>)> {
    let mut log_file = match &options.log {
        Some(p) => Some(std::io::BufWriter::new(open_log(p, false)?)),
        None => None,
    };
    let bar = TrainingBar::new("training {bar:40} {pos}/{len}, eta {eta}");
    let every = options.log_every.max(1);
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
    let trained = train_net(tw, &options.config, &mut on_event)?;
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
    options: &Options,
) -> Result<serde_json::Map<String, serde_json::Value>> {
    let mut headline = serde_json::Map::new();
    let (seqs, _) = world.sequences(Some(Split::ValUnseen), None)?;
    for stage in Stage::ALL {
        let sg = StructureGenerator::load_stage(&options.out, stage)?;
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

/// Trains as `options` say on `data`, writes the checkpoint and its record; returns the
/// lines that say what was written (and the headline).
pub fn train(data: &DataDir, options: &Options) -> Result<Vec<String>> {
    let cfg = &options.config;
    let run = TrainingRun::start(data);
    let world = World::load(data)?;
    // Only the train scans' graphs are walked: val_unseen (and test) stay unseen.
    let graphs = world.split_graphs(Split::Train)?;
    let train_scans = graphs.len();
    let annotations_only = options
        .annotations_only
        .then(|| world.gt_with(ObsSettings::default().annotations_only()));
    let tw = TrainWorld {
        graphs,
        gt: annotations_only.as_ref().unwrap_or(world.gt()),
    };
    let (trained, last) = run_training(options, &tw)?;
    let train_secs = run.elapsed_s();
    write_checkpoint(
        &options.out,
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
    let headline = if options.no_eval {
        serde_json::Map::new()
    } else {
        headline(&world, options)?
    };
    let out = &options.out;
    let bytes = std::fs::read(out).with_context(|| format!("cannot read {}", out.display()))?;
    let sha = r2r::manifest::sha256_bytes(&bytes);
    let record = json!({
        "model": "structure_gen",
        "seed": cfg.seed,
        "train": cfg,
        "train_scans": train_scans,
        "structure": structure_record(options.annotations_only),
        "wall_time_s": run.elapsed_s(),
        "train_time_s": train_secs,
        "final_step": last,
        "void_offset_calibration": {
            "teacher_forcing": trained.tf_calibration,
            "recurrent": trained.rec_calibration,
        },
        "headline": headline,
        "checkpoint": out.file_name().map(|f| f.to_string_lossy().to_string()),
        "checkpoint_bytes": bytes.len(),
        "checkpoint_sha256": sha,
    });
    let json_path = out.with_extension("json");
    write_json(&json_path, &with_facts(record, run.facts()))?;
    let mut lines = vec![format!(
        "structure-gen: {} + {} steps in {:.0} s; wrote {} ({} bytes, sha256 {sha}) and {}",
        cfg.tf_steps,
        cfg.rec_steps,
        train_secs,
        out.display(),
        bytes.len(),
        json_path.display()
    )];
    if !options.no_eval {
        let fmt = |stage: &str, key: &str| {
            headline
                .get(stage)
                .and_then(|h| h.get(key))
                .and_then(|v| v.as_f64())
                .map_or("—".to_string(), |v| format!("{v:.1}"))
        };
        lines.push(format!(
            "val_unseen context 1 mIOU (void excluded): recurrent {} at 1 step, {} over 1-6 steps; teacher forcing {} / {}",
            fmt("recurrent", "step1"),
            fmt("recurrent", "steps1to6"),
            fmt("teacher_forcing", "step1"),
            fmt("teacher_forcing", "steps1to6")
        ));
    }
    Ok(lines)
}
