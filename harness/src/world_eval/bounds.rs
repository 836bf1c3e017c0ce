//! `vln-bench worldmodel bounds`: how much of each target panorama the context determines
//! (oracle upper bounds beside the guidance; see [`worldmodel::bounds`]).

use std::path::PathBuf;

use anyhow::Result;
use serde::Serialize;
use worldmodel::eval::{Row, Sequence};

use super::{bar, markdown_table, parse_contexts, pct, per_step_table, World};
use crate::commands::Globals;
use crate::timing::Timer;

/// Arguments of `vln-bench worldmodel bounds`.
#[derive(Debug, clap::Args)]
pub struct BoundsArgs {
    /// The R2R split whose gold paths are rolled out along: val_seen, val_unseen (or train)
    #[arg(long, conflicts_with = "paths", required_unless_present = "paths")]
    split: Option<String>,
    /// Any R2R-format JSON file (a list of objects with `scan` and `path`), on any scan
    #[arg(long, value_name = "FILE")]
    paths: Option<PathBuf>,
    /// Ground-truth viewpoints given as context
    #[arg(long, value_delimiter = ',', default_value = "1")]
    context: Vec<usize>,
    /// Print JSON (`rows` in the schema of `worldmodel eval --json`, and `seen_share`)
    #[arg(long)]
    json: bool,
}

/// The share of the targets' annotated pixels that belong to objects the context saw.
#[derive(Debug, Clone, Serialize)]
pub struct SeenShare {
    /// Ground-truth context viewpoints.
    pub context: usize,
    /// Per step (index 0 = step 1), a fraction in [0, 1].
    pub per_step: Vec<Option<f64>>,
}

/// The bounds of every context length.
#[derive(Debug, Clone, Serialize)]
pub struct BoundsReport {
    /// One row per bound and context.
    pub rows: Vec<Row>,
    /// One entry per context.
    pub seen_share: Vec<SeenShare>,
}

pub fn run(g: &Globals, args: BoundsArgs) -> Result<()> {
    let mut timer = Timer::new(g.timing);
    let contexts = parse_contexts(&args.context)?;
    let world = World::load(g)?;
    let (seqs, label) = world.sequences(args.split.as_deref(), args.paths.as_deref())?;
    timer.phase("load");
    let report = measure(&world, &seqs, &contexts)?;
    timer.phase("measure");
    if args.json {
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

/// Measures the bounds at each context length, with a progress bar.
pub fn measure(world: &World, seqs: &[Sequence], contexts: &[usize]) -> Result<BoundsReport> {
    let ew = world.eval_world();
    let mut rows = Vec::new();
    let mut seen_share = Vec::new();
    for &k in contexts {
        let n = seqs.iter().filter(|s| s.nodes.len() > k).count();
        if n == 0 {
            anyhow::bail!(
                "no path is longer than the context of {k} viewpoints: nothing to measure"
            );
        }
        let pb = bar(n, &format!("bounds, context {k}"));
        let b = worldmodel::bounds::bounds(&ew, seqs, k, &|d| pb.inc(d as u64))?;
        pb.finish_and_clear();
        rows.extend(b.evaluations.iter().map(|(bound, e)| e.row(bound.name())));
        seen_share.push(SeenShare {
            context: k,
            per_step: b.seen_share,
        });
    }
    Ok(BoundsReport { rows, seen_share })
}

/// The tables of a report, with what each row means.
pub fn markdown(report: &BoundsReport) -> String {
    let mut s = markdown_table(&report.rows, None);
    s.push_str("\nPer step (void excluded; sequences reaching the step in brackets):\n\n");
    s.push_str(&per_step_table(&report.rows));
    s.push_str(
        "\nShare of the targets' annotated pixels that belong to an object a context panorama saw:\n\n",
    );
    let steps = report
        .seen_share
        .iter()
        .map(|x| x.per_step.len())
        .max()
        .unwrap_or(0);
    s.push_str("| Context |");
    for k in 1..=steps {
        s.push_str(&format!(" step {k} |"));
    }
    s.push_str("\n|---:|");
    s.push_str(&"---:|".repeat(steps));
    s.push('\n');
    for x in &report.seen_share {
        s.push_str(&format!("| {} |", x.context));
        for v in &x.per_step {
            s.push_str(&format!(" {} |", pct(v.map(|f| 100.0 * f))));
        }
        s.push('\n');
    }
    s.push_str(
        "\nThe cloud holds the context's ground truth only. \"Vanished\" objects are seen in the context but absent from the target's annotations. The oracle rows read the target's ground truth (its instance ids): they are not models but ceilings, saying which error of the guidance costs what. \"Seen objects only, exact shapes\" is the most a world model can reach from the context without placing objects it never saw.\n",
    );
    s
}
