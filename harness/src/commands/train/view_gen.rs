//! `vln-bench train view-gen`: the View Generator on random walks over the train scans
//! (teacher forcing, then recurrent), over the fixed shipped Structure Generator; one
//! checkpoint holding both stages plus a JSON record of the run.

use std::path::PathBuf;

use agents::nn::Progress;
use anyhow::Result;
use harness::lock::Lock;
use harness::progress::TrainingBar;
use harness::report::write_json;
use harness::training::{with_facts, TrainingRun};
use harness::world_eval::{load_stage, World};
use r2r::Split;
use serde_json::json;
use worldmodel::language::eval::{evaluate_language, LanguageModel};
use worldmodel::random_walks::TrainWorld;
use worldmodel::view_gen::net::NetConfig;
use worldmodel::view_gen::train::{train, Event, StepLog, TrainConfig};
use worldmodel::view_gen::{write_checkpoint, ViewGenerator};
use worldmodel::{Pathdreamer, Stage};

use crate::commands::args::{at_least_one, positive, Globals, SgCheckpoint};

/// Arguments of `vln-bench train view-gen`.
#[derive(Debug, clap::Args)]
pub struct ViewGenArgs {
    /// Seed of weights, walks and noise
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Walks rolled out with real context (teacher forcing)
    #[arg(long, default_value_t = TrainConfig::default().tf_walks, value_parser = at_least_one())]
    tf_walks: usize,
    /// Walks rolled out on the model's own predictions (recurrent)
    #[arg(long, default_value_t = TrainConfig::default().rec_walks)]
    rec_walks: usize,
    /// Epochs of teacher forcing
    #[arg(long, default_value_t = TrainConfig::default().tf_epochs, value_parser = at_least_one())]
    tf_epochs: usize,
    /// Epochs of recurrent training (over both phases' rows)
    #[arg(long, default_value_t = TrainConfig::default().rec_epochs)]
    rec_epochs: usize,
    /// Views per optimisation step
    #[arg(long, default_value_t = TrainConfig::default().batch, value_parser = at_least_one())]
    batch: usize,
    /// Peak learning rate
    #[arg(long, default_value_t = TrainConfig::default().lr, value_parser = positive)]
    lr: f64,
    /// Weight of KL(q ‖ p)
    #[arg(long, default_value_t = TrainConfig::default().beta)]
    beta: f64,
    /// Width of the hidden layers
    #[arg(long, default_value_t = NetConfig::default().hidden, value_parser = at_least_one())]
    hidden: usize,
    #[command(flatten)]
    structure: SgCheckpoint,
    /// Where to write the checkpoint (the JSON record goes beside it)
    #[arg(long, default_value = "models/view_gen.safetensors")]
    out: PathBuf,
    /// Print a loss line every N steps
    #[arg(long, default_value_t = 100, value_parser = at_least_one())]
    log_every: usize,
    /// Skip the headline evaluation on val_seen after training
    #[arg(long)]
    no_eval: bool,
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
fn headline(world: &World, args: &ViewGenArgs) -> Result<serde_json::Value> {
    let (seqs, _) = world.sequences(Some(Split::ValSeen), None)?;
    let mut out = serde_json::Map::new();
    for stage in Stage::ALL {
        let model = Pathdreamer {
            structure: load_stage(&args.structure.checkpoint, Stage::Recurrent)?,
            views: Some(ViewGenerator::load_stage(
                &args.out,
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
        out.insert(
            stage.prefix().to_string(),
            json!({"split": "val_seen", "context": 1, "metrics": m}),
        );
    }
    Ok(serde_json::Value::Object(out))
}

pub fn run(g: &Globals, args: ViewGenArgs) -> Result<()> {
    let cfg = TrainConfig {
        seed: args.seed,
        tf_walks: args.tf_walks,
        rec_walks: args.rec_walks,
        tf_epochs: args.tf_epochs,
        rec_epochs: args.rec_epochs,
        batch: args.batch,
        lr: args.lr,
        beta: args.beta,
        net: NetConfig {
            hidden: args.hidden,
            ..NetConfig::default()
        },
        ..TrainConfig::default()
    };
    let _lock = Lock::file(&args.out)?;
    let data = g.data()?;
    let run = TrainingRun::start(&data);
    let sg = load_stage(&args.structure.checkpoint, Stage::Recurrent)?;
    let world = World::load(&data)?;
    // Only the train scans are walked: val_unseen (and test) stay unseen.
    let graphs = world.split_graphs(Split::Train)?;
    let train_scans = graphs.len();
    let tw = TrainWorld {
        graphs,
        gt: world.gt(),
    };
    let bar = TrainingBar::new("training {bar:40} {pos}/{len}, eta {eta}");
    bar.println("rolling out the teacher-forcing walks (the first phase starts after them)");
    let every = args.log_every;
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
    let trained = train(&tw, &sg, &cfg, &mut on_event)?;
    bar.finish();
    let train_secs = run.elapsed_s();
    write_checkpoint(
        &args.out,
        &trained.net,
        &[
            (Stage::TeacherForcing, &trained.teacher_forcing),
            (Stage::Recurrent, &trained.recurrent),
        ],
    )?;
    let headline = if args.no_eval {
        serde_json::Value::Null
    } else {
        headline(&world, &args)?
    };
    let sha = harness::training::sha256_of(&args.out).unwrap_or_default();
    let bytes = std::fs::metadata(&args.out).map(|m| m.len()).unwrap_or(0);
    let record = json!({
        "model": "view_gen",
        "seed": cfg.seed,
        "train": cfg,
        "train_scans": train_scans,
        "structure_gen": args.structure.checkpoint.display().to_string(),
        "structure_gen_sha256": harness::training::sha256_of(&args.structure.checkpoint),
        "rows": {"teacher_forcing": trained.tf_rows, "recurrent": trained.rec_rows},
        "wall_time_s": run.elapsed_s(),
        "train_time_s": train_secs,
        "final_step": last,
        "headline": headline,
        "checkpoint": args.out.file_name().map(|f| f.to_string_lossy().to_string()),
        "checkpoint_bytes": bytes,
        "checkpoint_sha256": sha,
    });
    let json_path = args.out.with_extension("json");
    write_json(&json_path, &with_facts(record, run.facts()))?;
    println!(
        "view-gen: {} + {} rows in {train_secs:.0} s; wrote {} ({bytes} bytes, sha256 {sha}) and {}",
        trained.tf_rows,
        trained.rec_rows,
        args.out.display(),
        json_path.display()
    );
    if !headline.is_null() {
        println!("val_seen context 1: {headline}");
    }
    Ok(())
}
