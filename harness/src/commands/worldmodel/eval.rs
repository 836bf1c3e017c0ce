//! `vln-bench worldmodel eval`: a world model's predictions along R2R paths (or any
//! R2R-format file), per step, for one model and several context lengths — the structure
//! layer's mIOU (the paper's Table 1) or the language layer's caption-word F1 and view
//! retrieval R@1.

use std::path::PathBuf;

use anyhow::Result;
use harness::timing::Timer;
use harness::world_eval::language::{
    evaluate_language_rows, language_per_step_table, language_table,
};
use harness::world_eval::table1::{markdown_table, per_step_table};
use harness::world_eval::world_models::{Checkpoints, WorldModelKind};
use harness::world_eval::{
    checkpoint_path, evaluate_rows, parse_contexts, Rows, World, DEFAULT_VIEW_CHECKPOINT,
};

use crate::commands::args::{Globals, Json, Layer, Sequences, SgCheckpoint};

/// Arguments of `vln-bench worldmodel eval`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("json", |a| a.help("Print `{\"rows\": [...]}` instead of tables")))]
pub struct EvalArgs {
    #[command(flatten)]
    sequences: Sequences,
    /// The world model
    #[arg(long, value_enum)]
    model: WorldModelKind,
    /// The layer to score
    #[arg(long, value_enum, default_value = "structure")]
    layer: Layer,
    /// Ground-truth viewpoints given as context before predicting
    #[arg(long, value_delimiter = ',', default_value = "1,2,3")]
    context: Vec<usize>,
    #[command(flatten)]
    checkpoint: SgCheckpoint,
    /// The View Generator checkpoint (for pathdreamer and pathdreamer-tf)
    #[arg(long, default_value = DEFAULT_VIEW_CHECKPOINT)]
    view_checkpoint: PathBuf,
    #[command(flatten)]
    json: Json,
}

pub fn run(g: &Globals, args: EvalArgs) -> Result<()> {
    let mut timer = Timer::new(g.timing);
    let contexts = parse_contexts(&args.context)?;
    let checkpoint = if args.model.needs_structure_gen() {
        checkpoint_path(&args.checkpoint.checkpoint)?
    } else {
        args.checkpoint.checkpoint.clone()
    };
    let checkpoints = Checkpoints {
        structure: &checkpoint,
        views: &args.view_checkpoint,
    };
    if args.layer == Layer::Language {
        let world = World::load(&g.data()?)?;
        let (seqs, label) =
            world.sequences(args.sequences.split, args.sequences.paths.as_deref())?;
        timer.phase("load");
        let rows = evaluate_language_rows(&world, args.model, &checkpoints, &seqs, &contexts)?;
        timer.phase("evaluate");
        args.json.print(
            &serde_json::json!({ "rows": rows }),
            || format!(
                "world model language layer on {label} ({} paths; caption-word F1 and view retrieval R@1 over every view)",
                seqs.len()
            ),
            || format!("{}\n{}", language_table(&rows), language_per_step_table(&rows)),
        )?;
        return Ok(());
    }
    // The structure layer needs no View Generator, so none is read.
    let model = args.model.load_structure(&checkpoints)?;
    let world = World::load(&g.data()?)?;
    let (seqs, label) = world.sequences(args.sequences.split, args.sequences.paths.as_deref())?;
    timer.phase("load");
    let name = args.model.structure_name().unwrap_or(args.model.name());
    let rows = evaluate_rows(&world, &*model, name, &seqs, &contexts)?;
    timer.phase("evaluate");
    args.json.print(
        &Rows { rows: &rows },
        || {
            format!(
                "world model mIOU on {label} ({} paths; void excluded from the mean unless noted)",
                seqs.len()
            )
        },
        || format!("{}\n{}", markdown_table(&rows, None), per_step_table(&rows)),
    )?;
    Ok(())
}
