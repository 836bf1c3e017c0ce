//! How much of a target's captions the context determines: copy oracles for the language
//! layer, the counterpart of the structure's [`crate::structure::bounds`].
//!
//! A caption of a view two metres on is often word for word a caption the context already
//! holds, but not the one in the same world direction that the repeated baseline copies.
//! Each bound ([`CopyBound`]: repeated, nearest three, any context view) predicts every
//! target view as one real caption of the context, chosen by an oracle that reads the
//! target's real caption (the candidate with the best caption-word F1, ties to the earlier
//! candidate): not a model but a ceiling for any predictor that copies a whole caption. A
//! copied bag is a real bag, so the view R@1 of a bound is the share of target views whose
//! caption is word for word one of its candidates. The context is real at every step (no
//! prediction joins it), and the scores are those of [`super::eval`].

use r2r::geometry::NUM_VIEWS;
use r2r::observation::language::{ViewWords, WordId, MAX_WORDS};
use r2r::Node;

use super::eval::{scan_bags, score_layer, words, LanguageEvaluation, StepSums};
use super::metrics::f1;
use super::VIEW_BAGS;
use crate::sequences::{usable_sequences, EvalWorld, Sequence};
use crate::WorldModelError;

/// One copy oracle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CopyBound {
    /// The last context viewpoint's view in the same world direction.
    Repeated,
    /// The best of that view and its two neighbours at the same elevation.
    NearestThree,
    /// The best of every view of every context viewpoint.
    AnyContextView,
}

impl CopyBound {
    /// Every bound, in table order.
    pub const ALL: [CopyBound; 3] = [
        CopyBound::Repeated,
        CopyBound::NearestThree,
        CopyBound::AnyContextView,
    ];

    /// The row name.
    pub fn name(self) -> &'static str {
        match self {
            CopyBound::Repeated => "Repeated (same direction)",
            CopyBound::NearestThree => "Oracle copy, same direction or one view aside",
            CopyBound::AnyContextView => "Oracle copy, any view of the context",
        }
    }

    /// The candidates of target view `v` as (context viewpoint index, view), the preferred
    /// first; `context` viewpoints, the last one last.
    fn candidates(self, v: usize, context: usize) -> Vec<(usize, usize)> {
        let last = context - 1;
        let (row, col) = (v / 12 * 12, v % 12);
        match self {
            CopyBound::Repeated => vec![(last, v)],
            CopyBound::NearestThree => [0, 11, 1]
                .iter()
                .map(|d| (last, row + (col + d) % 12))
                .collect(),
            CopyBound::AnyContextView => {
                let mut out: Vec<(usize, usize)> = CopyBound::NearestThree.candidates(v, context);
                for c in (0..context).rev() {
                    for ix in 0..NUM_VIEWS {
                        if !out.contains(&(c, ix)) {
                            out.push((c, ix));
                        }
                    }
                }
                out
            }
        }
    }
}

/// The predicted layer of one target under `bound`: each view the candidate caption with
/// the best F1 against the target's (views without a real caption stay blank).
fn copied_layer(bound: CopyBound, ctx: &[ViewWords<'_>], truth: &ViewWords<'_>) -> Vec<f32> {
    let mut out = vec![0.0f32; VIEW_BAGS];
    for v in 0..NUM_VIEWS {
        let real = truth.view(v);
        if real.is_empty() {
            continue;
        }
        let mut best: Option<(&[WordId], f64)> = None;
        for (c, ix) in bound.candidates(v, ctx.len()) {
            let Some(bag) = ctx.get(c).map(|w| w.view(ix)) else {
                continue;
            };
            let score = f1(bag, real);
            if best.is_none_or(|(_, s)| score > s) {
                best = Some((bag, score));
            }
        }
        if let Some((bag, _)) = best {
            for &w in bag {
                if let Some(slot) = out.get_mut(v * MAX_WORDS + usize::from(w)) {
                    *slot = 1.0;
                }
            }
        }
    }
    out
}

/// The copy bounds of every sequence longer than `context`, per step, scored as
/// [`super::eval::evaluate_language`] scores a model; `progress` is told how many sequences
/// are done.
pub fn copy_bounds(
    world: &EvalWorld,
    sequences: &[Sequence],
    context: usize,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Vec<(CopyBound, LanguageEvaluation)>, WorldModelError> {
    let (usable, steps) = usable_sequences(sequences, context)?;
    let bags = scan_bags(world, &usable)?;
    // One pass in sequence order, adding view by view as the evaluation of a model does,
    // so that the repeated bound is the repeated baseline's evaluation to the last bit.
    let mut totals = vec![vec![StepSums::default(); steps]; CopyBound::ALL.len()];
    for s in &usable {
        let scan_bags = bags
            .get(&s.scan)
            .ok_or_else(|| WorldModelError::Data(r2r::Error::UnknownScan(s.scan.clone())))?;
        let ctx: Vec<ViewWords<'_>> = s.nodes[..context]
            .iter()
            .map(|&n: &Node| words(world, &s.scan, n))
            .collect::<Result<_, _>>()?;
        for (step, &n) in s.nodes[context..].iter().enumerate() {
            let truth = words(world, &s.scan, n)?;
            for (bound, total) in CopyBound::ALL.iter().zip(&mut totals) {
                let pred = copied_layer(*bound, &ctx, &truth);
                if let Some(at) = total.get_mut(step) {
                    score_layer(&pred, &truth, scan_bags, at);
                    at.sequences += 1;
                }
            }
        }
        progress(1);
    }
    Ok(CopyBound::ALL
        .into_iter()
        .zip(totals)
        .map(|(bound, per_step)| {
            (
                bound,
                LanguageEvaluation {
                    context,
                    sequences: usable.len(),
                    per_step,
                },
            )
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn candidates_start_with_the_same_direction_and_wrap_at_the_seam() {
        assert_eq!(CopyBound::Repeated.candidates(5, 2), vec![(1, 5)]);
        // View 12 is heading 0 at the horizon: its neighbours are 23 and 13.
        assert_eq!(
            CopyBound::NearestThree.candidates(12, 1),
            vec![(0, 12), (0, 23), (0, 13)]
        );
        let any = CopyBound::AnyContextView.candidates(12, 2);
        assert_eq!(any.len(), 2 * NUM_VIEWS);
        assert_eq!(any[..3], [(1, 12), (1, 23), (1, 13)]);
        let mut sorted = any.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), any.len(), "no candidate twice");
    }
}
