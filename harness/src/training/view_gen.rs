//! The View Generator on random walks over the train scans (teacher forcing, then
//! recurrent, `worldmodel::view_gen::train`), over the fixed shipped Structure Generator;
//! one checkpoint holding both stages plus a JSON record of the run, and its headline on
//! val_seen (the selection split).

use std::path::{Path, PathBuf};

use agents::nn::Progress;
use anyhow::Result;
use r2r::{DataDir, Split};
use serde_json::json;
use worldmodel::language::eval::{evaluate_language, LanguageModel};
use worldmodel::random_walks::TrainWorld;
use worldmodel::view_gen::train::{train as train_net, Event, StepLog, TrainConfig};
use worldmodel::view_gen::{write_checkpoint, ViewGenerator};
use worldmodel::{Pathdreamer, Stage};

use super::{sha256_of, with_facts, TrainingRun};
use crate::progress::TrainingBar;
use crate::report::write_json;
use crate::world_eval::{load_stage, World};

/// What a run trains and where it writes.
#[derive(Debug, Clone)]
pub struct Options {
    /// The checkpoint (the JSON record goes beside it).
    pub out: PathBuf,
    /// The Structure Generator it trains over.
    pub structure: PathBuf,
    /// Print a loss line every this many steps.
    pub log_every: usize,
    /// Skip the headline evaluation on val_seen.
    pub no_eval: bool,
    /// The walks, network, schedule and seed.
    pub config: TrainConfig,
}

fn step_line(s: &StepLog) -> String {
    format!(
        "{} step {}/{}: loss {:.3} (bce {:.3}, kl {:.3}), lr {:.2e}, {:.0} s",
        s.phase.prefix().replace('_', " "),
        s.step + 1,
        s.steps,
        s.loss,
        s.bce,
        s.kl,
        s.lr,
        s.secs
    )
}

/// Both stages on val_seen (the selection split), context 1.
fn headline(world: &World, out: &Path, structure: &Path) -> Result<serde_json::Value> {
    let (seqs, _) = world.sequences(Some(Split::ValSeen), None)?;
    let mut headline = serde_json::Map::new();
    for stage in Stage::ALL {
        let model = Pathdreamer {
            structure: load_stage(structure, Stage::Recurrent)?,
            views: Some(ViewGenerator::load_stage(
                out,
                stage,
                world.gt().settings().size,
            )?),
        };
        let e = evaluate_language(
            LanguageModel::World(&model),
            &world.eval_world(),
            &seqs,
            1,
            &|_| {},
        )?;
        let rows = e.rows(stage.prefix());
        let mut m = serde_json::Map::new();
        for r in rows {
            m.insert(
                r.metric.clone(),
                json!({"step1": r.step1, "steps1to6": r.steps1to6}),
            );
        }
        headline.insert(
            stage.prefix().to_string(),
            json!({"split": "val_seen", "context": 1, "metrics": m}),
        );
    }
    Ok(serde_json::Value::Object(headline))
}

/// Trains as `options` say on `data`, writes the checkpoint and its record; returns the
/// lines that say what was written (and the headline).
pub fn train(data: &DataDir, options: &Options) -> Result<Vec<String>> {
    let cfg = &options.config;
    let run = TrainingRun::start(data);
    let sg = load_stage(&options.structure, Stage::Recurrent)?;
    let world = World::load(data)?;
    // Only the train scans are walked: val_unseen (and test) stay unseen.
    let graphs = world.split_graphs(Split::Train)?;
    let train_scans = graphs.len();
    let tw = TrainWorld {
        graphs,
        gt: world.gt(),
    };
    let bar = TrainingBar::new("training {bar:40} {pos}/{len}, eta {eta}");
    bar.println("rolling out the teacher-forcing walks (the first phase starts after them)");
    let every = options.log_every;
    let mut last: Option<StepLog> = None;
    let mut on_event = |e: Event<'_>| {
        bar.on(&e);
        match e {
            Progress::Step(s) => {
                if s.step.is_multiple_of(every) || s.step + 1 == s.steps {
                    bar.println(&step_line(s));
                }
                last = Some(s.clone());
            }
            Progress::End(Stage::TeacherForcing) if cfg.rec_walks > 0 => {
                bar.println("rolling out the recurrent walks on the model's own predictions");
            }
            _ => {}
        }
    };
    let trained = train_net(&tw, &sg, cfg, &mut on_event)?;
    bar.finish();
    let train_secs = run.elapsed_s();
    let out = &options.out;
    write_checkpoint(
        out,
        &trained.net,
        &[
            (Stage::TeacherForcing, &trained.teacher_forcing),
            (Stage::Recurrent, &trained.recurrent),
        ],
    )?;
    let headline = if options.no_eval {
        serde_json::Value::Null
    } else {
        headline(&world, out, &options.structure)?
    };
    let sha = sha256_of(out).unwrap_or_default();
    let bytes = std::fs::metadata(out).map(|m| m.len()).unwrap_or(0);
    let record = json!({
        "model": "view_gen",
        "seed": cfg.seed,
        "train": cfg,
        "train_scans": train_scans,
        "structure_gen": options.structure.display().to_string(),
        "structure_gen_sha256": sha256_of(&options.structure),
        "rows": {"teacher_forcing": trained.tf_rows, "recurrent": trained.rec_rows},
        "wall_time_s": run.elapsed_s(),
        "train_time_s": train_secs,
        "final_step": last,
        "headline": headline,
        "checkpoint": out.file_name().map(|f| f.to_string_lossy().to_string()),
        "checkpoint_bytes": bytes,
        "checkpoint_sha256": sha,
    });
    let json_path = out.with_extension("json");
    write_json(&json_path, &with_facts(record, run.facts()))?;
    let mut lines = vec![format!(
        "view-gen: {} + {} rows in {train_secs:.0} s; wrote {} ({bytes} bytes, sha256 {sha}) and {}",
        trained.tf_rows,
        trained.rec_rows,
        out.display(),
        json_path.display()
    )];
    if !headline.is_null() {
        lines.push(format!("val_seen context 1: {headline}"));
    }
    Ok(lines)
}
