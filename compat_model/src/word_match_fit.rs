//! The word-match head's feature weights learned on the train split: a linear scorer over
//! the [features](crate::word_match) alone, fitted so that each gold path outscores its
//! distractors (a softmax over them) and its own truncations and overshoot (the
//! progress-consistency pairs, each a logistic term).
//!
//! Why the train split and the features alone: the features do not depend on the house, so
//! the train split's fourteen thousand instructions can teach their relative weights; the
//! dual encoder's scores on its own training data cannot say how much to trust the head
//! beside it, so that one scale is chosen on val_seen afterwards (`vln-bench train
//! compat-match`; `docs/decisions/compat-word-match-head.md`). The fit is full-batch Adam
//! from zero weights; the gradient is summed over fixed chunks of instructions in chunk
//! order, so the weights do not depend on the thread count.

use rayon::prelude::*;

use crate::word_match::NUM_FEATURES;

/// The settings of the fit.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FitSettings {
    /// Full-batch Adam steps.
    pub steps: usize,
    /// Adam's learning rate.
    pub learning_rate: f32,
    /// The weight of the progress-consistency terms beside the softmax over distractors.
    pub progress_weight: f32,
    /// L2 penalty on the weights.
    pub l2: f32,
}

impl Default for FitSettings {
    fn default() -> Self {
        FitSettings {
            steps: 400,
            learning_rate: 0.05,
            // Chosen on val_seen among 0.5, 1 and 2
            // (`docs/decisions/compat-word-match-head.md`).
            progress_weight: 0.5,
            l2: 1e-4,
        }
    }
}

/// What the fit found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FitResult {
    /// The weights, in [`crate::word_match::FEATURE_NAMES`] order.
    pub weights: [f32; NUM_FEATURES],
    /// The mean loss per instruction before the first step and after the last.
    pub loss_start: f64,
    /// See `loss_start`.
    pub loss_end: f64,
    /// Instructions fitted on.
    pub instructions: usize,
}

/// Instructions whose gradient is summed in one task.
const CHUNK: usize = 256;

type Vector = [f64; NUM_FEATURES];

fn dot(w: &Vector, f: &[f32; NUM_FEATURES]) -> f64 {
    w.iter().zip(f).map(|(a, &b)| a * f64::from(b)).sum()
}

fn add_scaled(acc: &mut Vector, f: &[f32; NUM_FEATURES], c: f64) {
    for (a, &x) in acc.iter_mut().zip(f) {
        *a += c * f64::from(x);
    }
}

/// `log(1 + e^x)`, stable for large `|x|`.
fn softplus(x: f64) -> f64 {
    if x > 30.0 {
        x
    } else {
        x.exp().ln_1p()
    }
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// The loss of one instruction's trajectories (gold, minus one, minus two, overshoot, then
/// the distractors, as [`crate::eval::ScoreParts`] orders them) and its gradient added to
/// `grad`.
fn loss_and_grad(w: &Vector, traj: &[[f32; NUM_FEATURES]], mu: f64, grad: &mut Vector) -> f64 {
    let (Some(gold), Some(m1), Some(m2), Some(over)) =
        (traj.first(), traj.get(1), traj.get(2), traj.get(3))
    else {
        return 0.0;
    };
    let distractors = traj.get(4..).unwrap_or(&[]);
    let s_gold = dot(w, gold);
    let scores: Vec<f64> = distractors.iter().map(|f| dot(w, f)).collect();
    let max = scores.iter().copied().fold(s_gold, f64::max);
    let z: f64 = (s_gold - max).exp() + scores.iter().map(|s| (s - max).exp()).sum::<f64>();
    let mut loss = max + z.ln() - s_gold;
    add_scaled(grad, gold, (s_gold - max).exp() / z - 1.0);
    for (f, s) in distractors.iter().zip(&scores) {
        add_scaled(grad, f, (s - max).exp() / z);
    }
    for (a, b) in [(gold, m1), (m1, m2), (gold, over)] {
        // The logistic loss of `a` outscoring `b`.
        let margin = dot(w, a) - dot(w, b);
        loss += mu * softplus(-margin);
        let c = -mu * sigmoid(-margin);
        add_scaled(grad, a, c);
        add_scaled(grad, b, -c);
    }
    loss
}

/// Fits the weights on `parts` (per instruction, the features of its trajectories in
/// [`crate::eval::ScoreParts`] order).
pub fn fit(
    parts: &[Vec<[f32; NUM_FEATURES]>],
    settings: FitSettings,
    progress: &(dyn Fn(usize) + Sync),
) -> FitResult {
    let n = parts.len().max(1) as f64;
    let mu = f64::from(settings.progress_weight);
    let l2 = f64::from(settings.l2);
    let objective = |w: &Vector| -> (f64, Vector) {
        let chunks: Vec<(f64, Vector)> = parts
            .par_chunks(CHUNK)
            .map(|chunk| {
                let mut g = [0.0; NUM_FEATURES];
                let l = chunk.iter().map(|t| loss_and_grad(w, t, mu, &mut g)).sum();
                (l, g)
            })
            .collect();
        let mut loss = 0.0;
        let mut grad = [0.0; NUM_FEATURES];
        for (l, g) in &chunks {
            loss += l;
            for (a, b) in grad.iter_mut().zip(g) {
                *a += b;
            }
        }
        for (a, x) in grad.iter_mut().zip(w) {
            *a = *a / n + 2.0 * l2 * x;
        }
        (loss / n + l2 * w.iter().map(|x| x * x).sum::<f64>(), grad)
    };
    let (beta1, beta2, eps) = (0.9f64, 0.999f64, 1e-8);
    let lr = f64::from(settings.learning_rate);
    let mut w = [0.0; NUM_FEATURES];
    let mut m = [0.0; NUM_FEATURES];
    let mut v = [0.0; NUM_FEATURES];
    let loss_start = objective(&w).0;
    for step in 1..=settings.steps {
        let (_, g) = objective(&w);
        let t = step as i32;
        for k in 0..NUM_FEATURES {
            m[k] = beta1 * m[k] + (1.0 - beta1) * g[k];
            v[k] = beta2 * v[k] + (1.0 - beta2) * g[k] * g[k];
            let mh = m[k] / (1.0 - beta1.powi(t));
            let vh = v[k] / (1.0 - beta2.powi(t));
            w[k] -= lr * mh / (vh.sqrt() + eps);
        }
        progress(1);
    }
    let loss_end = objective(&w).0;
    let mut weights = [0.0f32; NUM_FEATURES];
    for (o, x) in weights.iter_mut().zip(&w) {
        *o = *x as f32;
    }
    FitResult {
        weights,
        loss_start,
        loss_end,
        instructions: parts.len(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feat(k: usize, x: f32) -> [f32; NUM_FEATURES] {
        let mut f = [0.0; NUM_FEATURES];
        f[k] = x;
        f
    }

    #[test]
    fn the_fit_weights_the_feature_that_tells_gold_from_distractors() {
        // Feature 0 is highest on gold; feature 1 differs between instructions only.
        let parts: Vec<Vec<[f32; NUM_FEATURES]>> = (0..50)
            .map(|i| {
                let noise = (i % 7) as f32 / 7.0;
                let mut t = vec![feat(0, 1.0), feat(0, 0.6), feat(0, 0.3), feat(0, 0.8)];
                t.extend((0..10).map(|_| feat(0, 0.2)));
                for f in &mut t {
                    f[1] = noise;
                }
                t
            })
            .collect();
        let r = fit(&parts, FitSettings::default(), &|_| {});
        assert!(r.loss_end < r.loss_start, "{r:?}");
        assert!(r.weights[0] > 1.0, "{r:?}");
        assert!(r.weights[0] > 10.0 * r.weights[1].abs(), "{r:?}");
        assert_eq!(r, fit(&parts, FitSettings::default(), &|_| {}));
    }
}
