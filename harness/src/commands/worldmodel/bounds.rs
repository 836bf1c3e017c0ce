//! `vln-bench worldmodel bounds`: how much of each target panorama the context determines
//! (oracle upper bounds beside the guidance; see [`worldmodel::bounds`]).

use anyhow::Result;
use harness::timing::Timer;
use harness::world_eval::bounds::{markdown, measure};
use harness::world_eval::{parse_contexts, World};

use crate::commands::args::{Globals, Json, Sequences};

/// Arguments of `vln-bench worldmodel bounds`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("json", |a| a.help("Print JSON (`rows` in the schema of `worldmodel eval --json`, and `seen_share`)")))]
pub struct BoundsArgs {
    #[command(flatten)]
    sequences: Sequences,
    /// Ground-truth viewpoints given as context
    #[arg(long, value_delimiter = ',', default_value = "1")]
    context: Vec<usize>,
    #[command(flatten)]
    json: Json,
}

pub fn run(g: &Globals, args: BoundsArgs) -> Result<()> {
    let mut timer = Timer::new(g.timing);
    let contexts = parse_contexts(&args.context)?;
    let world = World::load(&g.data()?)?;
    let (seqs, label) = world.sequences(args.sequences.split, args.sequences.paths.as_deref())?;
    timer.phase("load");
    let report = measure(&world, &seqs, &contexts)?;
    timer.phase("measure");
    if args.json.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "what the context determines on {label} ({} paths; mIOU, void excluded from the mean unless noted)",
            seqs.len()
        );
        println!();
        print!("{}", markdown(&report));
    }
    timer.total();
    Ok(())
}
