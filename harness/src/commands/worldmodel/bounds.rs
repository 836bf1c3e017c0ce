//! `vln-bench worldmodel bounds`: how much of each target the context determines — oracle
//! upper bounds beside the guidance for the structure ([`worldmodel::structure::bounds`]), copy
//! oracles for the captions ([`worldmodel::language::bounds`]).

use anyhow::Result;
use harness::timing::Timer;
use harness::world_eval::bounds::{language_markdown, markdown, measure, measure_language};
use harness::world_eval::{parse_contexts, World};

use crate::commands::args::{Globals, Json, Layer, Sequences};

/// Arguments of `vln-bench worldmodel bounds`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("json", |a| a.help("Print JSON (`rows` in the schema of `worldmodel eval --json` for the layer, and for the structure `seen_share`)")))]
pub struct BoundsArgs {
    #[command(flatten)]
    sequences: Sequences,
    /// Ground-truth viewpoints given as context
    #[arg(long, value_delimiter = ',', default_value = "1")]
    context: Vec<usize>,
    /// The layer whose bounds are measured
    #[arg(long, value_enum, default_value = "structure")]
    layer: Layer,
    #[command(flatten)]
    json: Json,
}

pub fn run(g: &Globals, args: BoundsArgs) -> Result<()> {
    let mut timer = Timer::new(g.timing);
    let contexts = parse_contexts(&args.context)?;
    let world = World::load(&g.data()?)?;
    let (seqs, label) = world.sequences(args.sequences.split, args.sequences.paths.as_deref())?;
    timer.phase("load");
    if args.layer == Layer::Language {
        let rows = measure_language(&world, &seqs, &contexts)?;
        timer.phase("measure");
        args.json.print(
            &serde_json::json!({ "rows": rows }),
            || format!(
                "what the context determines of the captions on {label} ({} paths; caption-word F1 and view retrieval R@1 over every view)",
                seqs.len()
            ),
            || language_markdown(&rows),
        )?;
    } else {
        let report = measure(&world, &seqs, &contexts)?;
        timer.phase("measure");
        args.json.print(
            &report,
            || format!(
                "what the context determines on {label} ({} paths; mIOU, void excluded from the mean unless noted)",
                seqs.len()
            ),
            || markdown(&report),
        )?;
    }
    Ok(())
}
