//! A new observation source in one file, driving the planner without the command line
//! (the worked example of ARCHITECTURE.md).
//!
//! `NearestVisited` observes an unvisited viewpoint as the real panorama of the visited
//! viewpoint nearest to it: the repeated-panorama baseline, but remembering the whole
//! episode rather than only its last step.
//!
//! ```sh
//! cargo run --release -p harness --example nearest_visited -- 30   # the first 30 val_unseen episodes
//! ```

use anyhow::{anyhow, Context, Result};
use harness::experiment::{default_plan, Experiment};
use harness::planner::{target, Imagined, ObservationSource, Visited};
use harness::runs::shard::Shard;
use harness::runs::summarize;
use r2r::metrics::spl::SPL;
use r2r::metrics::success::SR;
use r2r::{DataDir, Node, Split};

/// The real observation of the visited viewpoint nearest to the one imagined.
struct NearestVisited;

impl ObservationSource for NearestVisited {
    fn imagine(
        &self,
        visited: &Visited<'_>,
        imagined: &[Node],
        _earlier: &dyn Fn(usize) -> Result<Imagined>,
    ) -> Result<Imagined> {
        let graph = visited.graph();
        let target = graph.position(target(imagined)?);
        let distance = |n: Node| {
            let p = graph.position(n);
            (0..3).map(|k| (p[k] - target[k]).powi(2)).sum::<f64>()
        };
        let nearest = visited
            .nodes()
            .iter()
            .copied()
            .min_by(|&a, &b| distance(a).total_cmp(&distance(b)))
            .ok_or_else(|| anyhow!("no visited viewpoint"))?;
        Ok(Imagined {
            // `Visited` is the only door to real panoramas: it refuses unvisited viewpoints.
            features: visited.features(nearest)?,
            prediction: None,
        })
    }
}

fn main() -> Result<()> {
    let limit: usize = match std::env::args().nth(1) {
        Some(n) => n.parse().context("the argument is a number of episodes")?,
        None => 30,
    };
    let data = DataDir::resolve(None)?;
    let exp = Experiment::load(&data, &Split::ValUnseen.into(), "models".as_ref(), false)?;
    let episodes = exp.episodes(Shard::ALL, Some(limit));
    let records = episodes
        .iter()
        .map(|ep| exp.plan(ep, &NearestVisited, default_plan(3), true))
        .collect::<Result<Vec<_>>>()?;
    let s = summarize(&records);
    println!(
        "nearest visited, 3 plan steps, first {} val_unseen episodes: SR {:.1}, SPL {:.1}",
        s.episodes,
        100.0 * s[&SR],
        100.0 * s[&SPL]
    );
    Ok(())
}
