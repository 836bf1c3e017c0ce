//! The evaluation metrics, from score lists: for one instruction, the gold path's score, the
//! scores of its distractors, and the scores of the gold path minus its last step, minus its
//! last two steps, and plus one overshoot step.
//!
//! - rank: 1 + the number of distractors scoring at least as high as gold (ties count
//!   against gold, so a constant scorer ranks last).
//! - `r_at_1`, `r_at_5`: the fraction of instructions ranked 1, ranked at most 5.
//! - `auc`: per instruction, the fraction of distractors that gold outscores (ties count a
//!   half), averaged over instructions.
//! - `progress_consistency`: the fraction of instructions with
//!   gold > minus-one > minus-two and gold > overshoot (all strict).

use serde::{Deserialize, Serialize};

/// The scores of one instruction.
#[derive(Debug, Clone, PartialEq)]
pub struct InstructionScores {
    /// The full gold path.
    pub gold: f32,
    /// The distractors.
    pub distractors: Vec<f32>,
    /// Gold without its last viewpoint.
    pub minus_one: f32,
    /// Gold without its last two viewpoints.
    pub minus_two: f32,
    /// Gold plus one step beyond the goal.
    pub overshoot: f32,
}

impl InstructionScores {
    /// 1 + the number of distractors scoring at least as high as gold.
    pub fn rank(&self) -> usize {
        1 + self.distractors.iter().filter(|&&d| d >= self.gold).count()
    }

    /// The fraction of distractors below gold, ties a half; 1 when there are none.
    pub fn auc(&self) -> f64 {
        if self.distractors.is_empty() {
            return 1.0;
        }
        let won: f64 = self
            .distractors
            .iter()
            .map(|&d| {
                if self.gold > d {
                    1.0
                } else if self.gold == d {
                    0.5
                } else {
                    0.0
                }
            })
            .sum();
        won / self.distractors.len() as f64
    }

    /// gold > minus-one > minus-two and gold > overshoot.
    pub fn progress_consistent(&self) -> bool {
        self.gold > self.minus_one && self.minus_one > self.minus_two && self.gold > self.overshoot
    }
}

/// The summary over instructions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Summary {
    /// Instructions evaluated.
    pub instructions: usize,
    /// Mean number of distractors per instruction.
    pub distractors: f64,
    /// Fraction ranked first.
    pub r_at_1: f64,
    /// Fraction ranked in the top five.
    pub r_at_5: f64,
    /// Mean rank of gold (1 = best).
    pub mean_rank: f64,
    /// Mean per-instruction AUC of gold against its distractors.
    pub auc: f64,
    /// Fraction with gold > minus-one > minus-two and gold > overshoot.
    pub progress_consistency: f64,
    /// Fraction with gold > minus-one.
    pub gold_over_minus_one: f64,
    /// Fraction with minus-one > minus-two.
    pub minus_one_over_minus_two: f64,
    /// Fraction with gold > overshoot.
    pub gold_over_overshoot: f64,
}

impl Summary {
    /// Summarises the instructions' scores (all zeros for none).
    pub fn of(all: &[InstructionScores]) -> Self {
        let n = all.len();
        if n == 0 {
            return Summary::default();
        }
        let frac = |f: &dyn Fn(&InstructionScores) -> bool| {
            all.iter().filter(|s| f(s)).count() as f64 / n as f64
        };
        let mean =
            |f: &dyn Fn(&InstructionScores) -> f64| all.iter().map(f).sum::<f64>() / n as f64;
        Summary {
            instructions: n,
            distractors: mean(&|s| s.distractors.len() as f64),
            r_at_1: frac(&|s| s.rank() == 1),
            r_at_5: frac(&|s| s.rank() <= 5),
            mean_rank: mean(&|s| s.rank() as f64),
            auc: mean(&|s| s.auc()),
            progress_consistency: frac(&|s| s.progress_consistent()),
            gold_over_minus_one: frac(&|s| s.gold > s.minus_one),
            minus_one_over_minus_two: frac(&|s| s.minus_one > s.minus_two),
            gold_over_overshoot: frac(&|s| s.gold > s.overshoot),
        }
    }

    /// The quantity the training keeps its best checkpoint by: `auc + r_at_1 +
    /// progress_consistency` on the validation split.
    pub fn selection_score(&self) -> f64 {
        self.auc + self.r_at_1 + self.progress_consistency
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(gold: f32, d: &[f32], m1: f32, m2: f32, o: f32) -> InstructionScores {
        InstructionScores {
            gold,
            distractors: d.to_vec(),
            minus_one: m1,
            minus_two: m2,
            overshoot: o,
        }
    }

    #[test]
    fn ranks_auc_and_consistency_on_hand_made_scores() {
        let a = s(0.9, &[0.1, 0.5, 0.95, 0.9], 0.8, 0.7, 0.85);
        assert_eq!(a.rank(), 3, "one higher and one tie count against gold");
        assert!((a.auc() - 2.5 / 4.0).abs() < 1e-12);
        assert!(a.progress_consistent());
        let b = s(1.0, &[0.0, 0.2], 0.5, 0.6, 0.1);
        assert_eq!(b.rank(), 1);
        assert_eq!(b.auc(), 1.0);
        assert!(!b.progress_consistent(), "minus-two above minus-one");
        let c = s(1.0, &[0.0; 6], 0.9, 0.8, 1.0);
        assert!(!c.progress_consistent(), "a tie with the overshoot fails");
        let constant = s(0.0, &[0.0; 99], 0.0, 0.0, 0.0);
        assert_eq!(constant.rank(), 100);
        assert_eq!(constant.auc(), 0.5);
        let sum = Summary::of(&[a, b, c, constant]);
        assert_eq!(sum.instructions, 4);
        assert!((sum.r_at_1 - 0.5).abs() < 1e-12);
        assert!((sum.r_at_5 - 0.75).abs() < 1e-12);
        assert!((sum.mean_rank - (3.0 + 1.0 + 1.0 + 100.0) / 4.0).abs() < 1e-12);
        assert!((sum.auc - (0.625 + 1.0 + 1.0 + 0.5) / 4.0).abs() < 1e-12);
        assert!((sum.progress_consistency - 0.25).abs() < 1e-12);
        assert!((sum.gold_over_overshoot - 0.5).abs() < 1e-12);
        assert!((sum.distractors - (4.0 + 2.0 + 6.0 + 99.0) / 4.0).abs() < 1e-12);
        assert_eq!(Summary::of(&[]).instructions, 0);
    }
}
