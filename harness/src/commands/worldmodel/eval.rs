//! `vln-bench worldmodel eval`: mIOU per step along R2R paths (or any R2R-format file), for
//! one model and several context lengths.

use std::path::PathBuf;

use anyhow::Result;
use serde::Serialize;
use worldmodel::eval::{evaluate, Row, Sequence};

use super::{
    bar, checkpoint_path, markdown_table, parse_contexts, per_step_table, ModelChoice, World,
    DEFAULT_CHECKPOINT,
};
use crate::commands::Globals;
use crate::timing::Timer;

/// Arguments of `vln-bench worldmodel eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// The R2R split whose gold paths are rolled out along: val_seen, val_unseen (or train)
    #[arg(long, conflicts_with = "paths", required_unless_present = "paths")]
    split: Option<String>,
    /// Any R2R-format JSON file (a list of objects with `scan` and `path`), on any scan
    #[arg(long, value_name = "FILE")]
    paths: Option<PathBuf>,
    /// The world model
    #[arg(long, value_enum)]
    model: ModelChoice,
    /// Ground-truth viewpoints given as context before predicting
    #[arg(long, value_delimiter = ',', default_value = "1,2,3")]
    context: Vec<usize>,
    /// The Structure Generator checkpoint
    #[arg(long, default_value = DEFAULT_CHECKPOINT)]
    checkpoint: PathBuf,
    /// Print `{"rows": [...]}` instead of tables
    #[arg(long)]
    json: bool,
}

/// The JSON of `worldmodel eval --json` (and of the reproduction files).
#[derive(Serialize)]
pub struct Rows<'a> {
    /// One row per model and context.
    pub rows: &'a [Row],
}

pub fn run(g: &Globals, args: EvalArgs) -> Result<()> {
    let mut timer = Timer::new(g.timing);
    let contexts = parse_contexts(&args.context)?;
    let checkpoint = match args.model {
        ModelChoice::Sg | ModelChoice::SgTf => checkpoint_path(&args.checkpoint)?,
        _ => args.checkpoint.clone(),
    };
    let model = args.model.load(&checkpoint)?;
    let world = World::load(g)?;
    let (seqs, label) = world.sequences(args.split.as_deref(), args.paths.as_deref())?;
    timer.phase("load");
    let rows = evaluate_rows(&world, &*model, args.model, &seqs, &contexts)?;
    timer.phase("evaluate");
    if args.json {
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

/// Evaluates one model at each context length, with a progress bar.
pub fn evaluate_rows(
    world: &World,
    model: &dyn worldmodel::WorldModel,
    choice: ModelChoice,
    seqs: &[Sequence],
    contexts: &[usize],
) -> Result<Vec<Row>> {
    let ew = world.eval_world();
    let mut rows = Vec::new();
    for &k in contexts {
        let n = seqs.iter().filter(|s| s.nodes.len() > k).count();
        let pb = bar(n, &format!("{} context {k}", choice.display()));
        let e = evaluate(model, &ew, seqs, k, &|d| pb.inc(d as u64))?;
        pb.finish_and_clear();
        rows.push(e.row(choice.display()));
    }
    Ok(rows)
}
