//! What each stage of the world model would need: the planner run on the observations of a
//! base source in which some layers of every imagined viewpoint are the ground truth's. With
//! `--base blank`, `s` (structure), `l` (language) and `d` (detections) say which layer of
//! the future carries look-ahead's gain; with `--base pathdreamer`, `l` is Pathdreamer with a
//! perfect View Generator over its own Structure Generator and `s` the other way round.
//! `l=Q` keeps the base's caption words and adds each real one with probability Q (a fixed
//! draw per scan, viewpoint and word slot): how much of the real captions a View Generator
//! would have to recover. Every other setting is the planner's default, so `--base blank
//! s,l,d` is the ground-truth cell of `vln-bench run`.
//! ```sh
//! cargo run --release -p harness --example layer_ceilings -- --split val_unseen --base pathdreamer l s l=0.5
//! ```

use std::hash::{Hash, Hasher};
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};
use clap::Parser;
use harness::experiment::{default_plan, Experiment};
use harness::planner::sources::gt::GroundTruthSource;
use harness::planner::{
    memo, target, Imagined, MemoSource, ObservationSource, SourceKind, Visited,
};
use harness::runs::shard::Shard;
use harness::runs::summarize;
use r2r::metrics::spl::SPL;
use r2r::metrics::success::SR;
use r2r::observation::features::Features;
use r2r::observation::layered::{DETECTION_OFFSET, LANGUAGE_OFFSET, LAYERED_FEATURE_DIM};
use r2r::observation::store::GroundTruth;
use r2r::{DataDir, Node, Split};
use rayon::prelude::*;

#[derive(Parser)]
struct Args {
    /// The split planned on.
    #[arg(long, default_value = "val_unseen")]
    split: Split,
    /// Look-ahead depth.
    #[arg(long, default_value_t = 3)]
    plan_steps: usize,
    /// The source whose other layers the agents see.
    #[arg(long, value_enum, default_value = "blank")]
    base: SourceKind,
    /// The mixes, one cell each: the layers taken from the ground truth, comma-separated
    /// (`s`, `l`, `d`; `none` for the base alone), or `l=Q`.
    #[arg(required = true)]
    mixes: Vec<String>,
}

/// Which layers of an imagined viewpoint come from the ground truth.
#[derive(Clone, Copy, Debug)]
struct Mix {
    /// Structure, language, detections replaced by the truth.
    replace: [bool; 3],
    /// The base's caption words plus each real word with this probability.
    add_words: Option<f64>,
}

impl std::str::FromStr for Mix {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        if let Some(q) = s.strip_prefix("l=") {
            let q: f64 = q.parse().with_context(|| format!("{s:?}: Q is a number"))?;
            if !(0.0..=1.0).contains(&q) {
                bail!("{s:?}: Q is a probability");
            }
            return Ok(Mix {
                replace: [false; 3],
                add_words: Some(q),
            });
        }
        let mut replace = [false; 3];
        for layer in s.split(',').filter(|l| *l != "none") {
            let i = ["s", "l", "d"]
                .iter()
                .position(|n| *n == layer)
                .ok_or_else(|| anyhow!("{s:?}: layers are s, l and d (or none), or l=Q"))?;
            if let Some(r) = replace.get_mut(i) {
                *r = true;
            }
        }
        Ok(Mix {
            replace,
            add_words: None,
        })
    }
}

impl Mix {
    /// Whether nothing comes from the ground truth.
    fn is_base(&self) -> bool {
        self.replace == [false; 3] && self.add_words.is_none()
    }
}

/// A uniform draw in [0, 1) fixed by the scan, the viewpoint and the feature slot, so that
/// every candidate through a viewpoint sees the same words of it.
fn draw(scan: &str, node: Node, slot: usize) -> f64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    (scan, node, slot).hash(&mut h);
    // SplitMix64's finaliser: the std hash's low bits alone are not uniform enough.
    let mut z = h.finish().wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

/// The base source's observation with the mix's layers from the ground truth.
struct Mixed<'a> {
    base: &'a dyn ObservationSource,
    truth: &'a GroundTruth,
    mix: Mix,
}

impl ObservationSource for Mixed<'_> {
    fn imagine(
        &self,
        visited: &Visited<'_>,
        imagined: &[Node],
        earlier: &dyn Fn(usize) -> Result<Imagined>,
    ) -> Result<Imagined> {
        let base = self.base.imagine(visited, imagined, earlier)?;
        if self.mix.is_base() {
            return Ok(base);
        }
        let node = target(imagined)?;
        let truth = GroundTruthSource { truth: self.truth }
            .imagine(visited, imagined, earlier)?
            .features;
        // A structure-only base (repeated before v2, say) leaves the other blocks blank.
        let mut features: Vec<f32> = base.features.to_vec();
        features.resize(LAYERED_FEATURE_DIM, 0.0);
        let blocks = [
            0..LANGUAGE_OFFSET,
            LANGUAGE_OFFSET..DETECTION_OFFSET,
            DETECTION_OFFSET..LAYERED_FEATURE_DIM,
        ];
        for (replace, block) in self.mix.replace.into_iter().zip(blocks) {
            if let (true, Some(to), Some(from)) =
                (replace, features.get_mut(block.clone()), truth.get(block))
            {
                to.copy_from_slice(from);
            }
        }
        if let Some(q) = self.mix.add_words {
            let language = LANGUAGE_OFFSET..DETECTION_OFFSET;
            for (slot, (to, from)) in features
                .iter_mut()
                .zip(truth.iter())
                .enumerate()
                .take(language.end)
                .skip(language.start)
            {
                if *from > 0.0 && draw(visited.scan(), node, slot) < q {
                    *to = 1.0;
                }
            }
        }
        Ok(Imagined {
            features: Features::from(features),
            prediction: base.prediction,
        })
    }
}

fn main() -> Result<()> {
    let args = Args::parse();
    let mixes = args
        .mixes
        .iter()
        .map(|m| m.parse::<Mix>())
        .collect::<Result<Vec<_>>>()?;
    let data = DataDir::resolve(None)?;
    let exp = Experiment::load(
        &data,
        &args.split.into(),
        "models".as_ref(),
        args.base.needs_world_model(),
    )?;
    let episodes = exp.episodes(Shard::ALL, None);
    let base = exp.source(args.base, &exp.truth)?;
    println!("| base | ground truth of | SR | SPL | seconds |\n|---|---|---:|---:|---:|");
    for (name, mix) in args.mixes.iter().zip(mixes) {
        let mixed = Mixed {
            base: base.as_ref(),
            truth: &exp.truth,
            mix,
        };
        // Instructions of one path, next to each other in split order, share their futures.
        let memo = MemoSource::new(&mixed, memo::CAPACITY);
        let start = Instant::now();
        let records = episodes
            .par_iter()
            .map(|ep| exp.plan(ep, &memo, default_plan(args.plan_steps), true))
            .collect::<Result<Vec<_>>>()?;
        let s = summarize(&records);
        println!(
            "| {} | {name} | {:.2} | {:.2} | {:.0} |",
            args.base.name(),
            100.0 * s[&SR],
            100.0 * s[&SPL],
            start.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
