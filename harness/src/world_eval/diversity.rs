//! Best-of-k of prior samples at step 1: how much real alternatives the noise carries — the
//! Structure Generator's mIOU, or the View Generator's caption-word F1 (`worldmodel
//! diversity`, `reproduce worldmodel`).

use anyhow::Result;
use serde::Serialize;
use worldmodel::language::eval::best_of_k_language;
use worldmodel::sequences::Sequence;
use worldmodel::structure::eval::{best_of_k, BestOfK};
use worldmodel::{Pathdreamer, StructureGenerator};

use super::World;
use crate::markdown::{Align, Table};
use crate::progress::bar;
use crate::report::pct_or_dash;

/// Best-of-k results.
#[derive(Debug, Clone, Serialize)]
pub struct Diversity {
    /// Where the paths came from.
    pub paths: String,
    /// Ground-truth context viewpoints.
    pub context: usize,
    /// Sequences evaluated.
    pub sequences: usize,
    /// Seed of the samples.
    pub seed: u64,
    /// `miou` (percent, void excluded) or `caption_f1` (a fraction).
    pub metric: String,
    /// The metric of the prior mean.
    pub prior_mean: Option<f64>,
    /// (k, best-of-k metric).
    pub best_of: Vec<(usize, Option<f64>)>,
}

/// Measures best-of-k caption-word F1 of View Generator samples on `seqs`.
pub fn measure_language(
    world: &World,
    model: &Pathdreamer,
    seqs: &[Sequence],
    label: &str,
    context: usize,
    ks: &[usize],
    seed: u64,
) -> Result<Diversity> {
    let spec = Spec {
        seqs,
        label,
        context,
        seed,
        metric: "caption_f1",
    };
    spec.run(ks, |progress| {
        best_of_k_language(
            model,
            &world.eval_world(),
            seqs,
            context,
            ks,
            seed,
            progress,
        )
    })
}

/// Measures best-of-k on `seqs`.
pub fn measure(
    world: &World,
    sg: &StructureGenerator,
    seqs: &[Sequence],
    label: &str,
    context: usize,
    ks: &[usize],
    seed: u64,
) -> Result<Diversity> {
    let spec = Spec {
        seqs,
        label,
        context,
        seed,
        metric: "miou",
    };
    spec.run(ks, |progress| {
        best_of_k(sg, &world.eval_world(), seqs, context, ks, seed, progress)
    })
}

/// What both measurements share: the checks, the progress bar, the record.
struct Spec<'a> {
    seqs: &'a [Sequence],
    label: &'a str,
    context: usize,
    seed: u64,
    metric: &'static str,
}

impl Spec<'_> {
    fn run<E>(
        &self,
        ks: &[usize],
        evaluate: impl FnOnce(&(dyn Fn(usize) + Sync)) -> Result<BestOfK, E>,
    ) -> Result<Diversity>
    where
        anyhow::Error: From<E>,
    {
        if ks.is_empty() || ks.contains(&0) {
            anyhow::bail!("--samples needs positive values of k, e.g. 1,4,8");
        }
        if self.context == 0 {
            anyhow::bail!("--context must be at least 1");
        }
        let n = self
            .seqs
            .iter()
            .filter(|s| s.nodes.len() > self.context)
            .count();
        let pb = bar(n, "best-of-k");
        let (best_of, prior_mean) = evaluate(&|d| pb.inc(d as u64))?;
        pb.finish_and_clear();
        Ok(Diversity {
            paths: self.label.to_string(),
            context: self.context,
            sequences: n,
            seed: self.seed,
            metric: self.metric.to_string(),
            prior_mean,
            best_of,
        })
    }
}

/// The Markdown table of a measurement.
pub fn markdown(d: &Diversity) -> String {
    let language = d.metric == "caption_f1";
    let (label, what) = if language {
        ("best-of-k caption F1", "caption-word F1 of View Generator")
    } else {
        (
            "best-of-k mIOU",
            "mIOU (void excluded) of Structure Generator",
        )
    };
    let number = |v: Option<f64>| {
        if language {
            v.map_or("—".to_string(), |v| format!("{v:.3}"))
        } else {
            pct_or_dash(v)
        }
    };
    let mut t = Table::new(&["k", label], &[Align::Right, Align::Right]);
    for (k, v) in &d.best_of {
        t.row(&[k.to_string(), number(*v)]);
    }
    t.row(&["prior mean".to_string(), number(d.prior_mean)]);
    format!(
        "Best-of-k step-1 {what} prior samples on {}, context {}, {} sequences, seed {}:\n\n{t}",
        d.paths, d.context, d.sequences, d.seed
    )
}
