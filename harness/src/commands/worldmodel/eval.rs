//! `vln-bench worldmodel eval`: mIOU per step along R2R paths (or any R2R-format file), for
//! one model and several context lengths.

use anyhow::Result;
use harness::timing::Timer;
use harness::world_eval::{
    checkpoint_path, evaluate_rows, markdown_table, parse_contexts, per_step_table, ModelChoice,
    Rows, World,
};

use crate::commands::args::{Globals, Json, Sequences, SgCheckpoint};

/// Arguments of `vln-bench worldmodel eval`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("json", |a| a.help("Print `{\"rows\": [...]}` instead of tables")))]
pub struct EvalArgs {
    #[command(flatten)]
    sequences: Sequences,
    /// The world model
    #[arg(long, value_enum)]
    model: ModelChoice,
    /// Ground-truth viewpoints given as context before predicting
    #[arg(long, value_delimiter = ',', default_value = "1,2,3")]
    context: Vec<usize>,
    #[command(flatten)]
    checkpoint: SgCheckpoint,
    #[command(flatten)]
    json: Json,
}

pub fn run(g: &Globals, args: EvalArgs) -> Result<()> {
    let mut timer = Timer::new(g.timing);
    let contexts = parse_contexts(&args.context)?;
    let checkpoint = match args.model {
        ModelChoice::Sg | ModelChoice::SgTf => checkpoint_path(&args.checkpoint.checkpoint)?,
        _ => args.checkpoint.checkpoint.clone(),
    };
    let model = args.model.load(&checkpoint)?;
    let world = World::load(&g.data()?)?;
    let (seqs, label) = world.sequences(args.sequences.split, args.sequences.paths.as_deref())?;
    timer.phase("load");
    let rows = evaluate_rows(&world, &*model, args.model, &seqs, &contexts)?;
    timer.phase("evaluate");
    if args.json.json {
        println!("{}", serde_json::to_string_pretty(&Rows { rows: &rows })?);
    } else {
        println!(
            "world model mIOU on {label} ({} paths; void excluded from the mean unless noted)",
            seqs.len()
        );
        println!();
        print!("{}", markdown_table(&rows, None));
        println!();
        print!("{}", per_step_table(&rows));
    }
    timer.total();
    Ok(())
}
