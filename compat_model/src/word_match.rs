//! The word-match head: how many of the instruction's caption words the trajectory shows,
//! added to the dual encoder's score.
//!
//! Why: a dual encoder that reads a view's bag of caption words learns which words go with
//! which instructions in the train houses, and that does not carry over to new houses
//! (`docs/decisions/compat-structure-only.md`). Whether the words an instruction names are in
//! view along a path does not depend on the house. The head maps each instruction token to
//! its caption word (the follower's word-match map) and measures, over the instruction's
//! distinct caption words `W`, the shares of [`FEATURE_NAMES`]. The score adds `Σₖ wₖ · featureₖ`:
//! weights learned on the train split from the features alone, times one scale chosen on
//! val_seen beside the dual encoder ([`crate::word_match_fit`], `vln-bench train
//! compat-match`). With blank observations every feature is 0: the dual encoder's score.

use r2r::geometry::{nearest_view, NUM_VIEWS};
use r2r::observation::language::MAX_WORDS;
use r2r::observation::layered::language_view;
use r2r::NavGraph;

use crate::steps::travel_directions;
use crate::{CompatError, TrajectoryInput};

/// Features per instruction–trajectory pair.
pub const NUM_FEATURES: usize = 19;
/// Where the nine `aligned_<a><b>` features start: of the words in third `a` of the
/// instruction (by relative position), the share in the travel view at a step in third `b`
/// of the path (instructions describe the route in order).
const ALIGNED: usize = 4;
/// Where the three `goal_<a>` features start: of the words in third `a` of the instruction,
/// the share in some caption of the last viewpoint.
const GOAL_BY_THIRD: usize = 13;
/// `route_wide`: the share of `W` in the travel view or one of its two neighbours at the
/// same elevation, at some step.
const WIDE: usize = 16;
/// `precision` (then `goal_precision`): the other way round, the share of what the travel
/// views show that the instruction names, over every step's travel view (over the last
/// viewpoint's). A route through rooms the instruction never mentions scores low there.
const PRECISION: usize = 17;
/// The features' names, in order (as in the JSON record). The first four are shares of `W`,
/// the instruction's distinct caption words:
///
/// | feature | the share of `W` … |
/// |---|---|
/// | `route` | in the caption of the view in the direction of travel at some step |
/// | `goal` | in some caption of the last viewpoint (any of its 36 views) |
/// | `goal_late` | the same, each word weighted by the square of its relative position in the instruction (instructions name the goal last) |
/// | `seen` | in some caption of some viewpoint of the trajectory |
///
/// Then the nine `aligned_<a><b>`, the three `goal_<a>`, `route_wide`, `precision` and
/// `goal_precision` (each described at the constant of its offset in this file).
pub const FEATURE_NAMES: [&str; NUM_FEATURES] = [
    "route",
    "goal",
    "goal_late",
    "seen",
    "aligned_00",
    "aligned_01",
    "aligned_02",
    "aligned_10",
    "aligned_11",
    "aligned_12",
    "aligned_20",
    "aligned_21",
    "aligned_22",
    "goal_0",
    "goal_1",
    "goal_2",
    "route_wide",
    "precision",
    "goal_precision",
];

/// One caption word of an instruction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InstructionWord {
    /// The caption word.
    pub word: usize,
    /// The relative position (in (0, 1]) of its last occurrence.
    pub position: f32,
}

/// The instruction's distinct caption words.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct InstructionWords {
    words: Vec<InstructionWord>,
}

impl InstructionWords {
    /// The words, in order of first occurrence.
    pub fn words(&self) -> &[InstructionWord] {
        &self.words
    }
}

/// The head: the token → caption-word map and the feature weights.
#[derive(Debug, Clone, PartialEq)]
pub struct WordMatch {
    /// Per token id, its caption word plus one (0: no caption word), as
    /// `agents::tokenizer::InstructionTokenizer::caption_word_map` writes it.
    caption_words: Vec<u32>,
    weights: [f32; NUM_FEATURES],
}

impl WordMatch {
    /// A head over `caption_words` (per token id, caption word + 1 or 0) with the feature
    /// `weights`.
    pub fn new(caption_words: Vec<u32>, weights: [f32; NUM_FEATURES]) -> Result<Self, CompatError> {
        if let Some(bad) = caption_words.iter().find(|&&w| w as usize > MAX_WORDS) {
            return Err(CompatError::Input(format!(
                "caption word {} in the word-match map: the captions have {MAX_WORDS} words",
                bad - 1
            )));
        }
        if weights.iter().any(|w| !w.is_finite()) {
            return Err(CompatError::Input(format!(
                "word-match weights {weights:?} are not all finite"
            )));
        }
        Ok(WordMatch {
            caption_words,
            weights,
        })
    }

    /// The same map with other feature weights.
    pub fn with_weights(&self, weights: [f32; NUM_FEATURES]) -> Result<Self, CompatError> {
        Self::new(self.caption_words.clone(), weights)
    }

    /// The token → caption-word map.
    pub fn caption_words(&self) -> &[u32] {
        &self.caption_words
    }

    /// The feature weights.
    pub fn weights(&self) -> [f32; NUM_FEATURES] {
        self.weights
    }

    /// The caption words of an instruction's tokens (tokens outside the map are no words;
    /// the dual encoder refuses them).
    pub fn instruction_words(&self, tokens: &[u32]) -> InstructionWords {
        let n = tokens.len().max(1) as f32;
        let mut words: Vec<InstructionWord> = Vec::new();
        for (j, &t) in tokens.iter().enumerate() {
            let w = self.caption_words.get(t as usize).copied().unwrap_or(0);
            if w == 0 {
                continue;
            }
            let word = (w - 1) as usize;
            let position = (j + 1) as f32 / n;
            match words.iter_mut().find(|v| v.word == word) {
                Some(entry) => entry.position = position,
                None => words.push(InstructionWord { word, position }),
            }
        }
        InstructionWords { words }
    }

    /// The weighted sum of the [features](Self::features).
    pub fn score(
        &self,
        words: &InstructionWords,
        graph: &NavGraph,
        traj: &TrajectoryInput<'_>,
    ) -> Result<f32, CompatError> {
        Ok(combine(&Self::features(words, graph, traj)?, &self.weights))
    }

    /// The [`NUM_FEATURES`] features of one instruction–trajectory pair (all 0 for an
    /// instruction without caption words, or features without a language layer).
    pub fn features(
        words: &InstructionWords,
        graph: &NavGraph,
        traj: &TrajectoryInput<'_>,
    ) -> Result<[f32; NUM_FEATURES], CompatError> {
        if traj.features.len() != traj.nodes.len() {
            return Err(CompatError::Input(format!(
                "a trajectory has {} viewpoints but {} feature vectors",
                traj.nodes.len(),
                traj.features.len()
            )));
        }
        let mut out = [0.0; NUM_FEATURES];
        let Some(last) = traj.features.len().checked_sub(1) else {
            return Ok(out);
        };
        if words.words.is_empty() {
            return Ok(out);
        }
        let dirs = travel_directions(graph, traj.nodes)?;
        let word_in = |bag: &[f32], w: usize| bag.get(w).map_or(0.0, |&x| x.clamp(0.0, 1.0));
        let travel_view = |t: usize| {
            let (h, e) = dirs.get(t).copied().unwrap_or((0.0, 0.0));
            nearest_view(h, e)
        };
        let bag = |t: usize, v: usize| language_view(&traj.features[t], v);
        let anywhere = |t: usize, w: usize| {
            (0..NUM_VIEWS)
                .map(|v| word_in(bag(t, v), w))
                .fold(0.0f32, f32::max)
        };
        let views: Vec<usize> = (0..=last).map(travel_view).collect();
        // The travel view and its neighbours at the same elevation.
        let wide = |t: usize, w: usize| {
            let v = views[t];
            let (row, col) = (v / 12 * 12, v % 12);
            [11, 0, 1]
                .iter()
                .map(|d| word_in(bag(t, row + (col + d) % 12), w))
                .fold(0.0f32, f32::max)
        };
        // A single viewpoint is all goal: the last third.
        let third_of_step = |t: usize| (3 * t).checked_div(last).map_or(2, |x| x.min(2));
        let third_of_word = |p: f32| ((p * 3.0).ceil() as usize).clamp(1, 3) - 1;
        let mut late_norm = 0.0;
        let mut per_third = [0.0f32; 3];
        for &InstructionWord { word: w, position } in &words.words {
            let late = position * position;
            let goal = anywhere(last, w);
            let a = third_of_word(position);
            per_third[a] += 1.0;
            let mut route = 0.0f32;
            let mut wide_route = 0.0f32;
            let mut aligned = [0.0f32; 3];
            for (t, &v) in views.iter().enumerate() {
                let x = word_in(bag(t, v), w);
                route = route.max(x);
                let b = third_of_step(t);
                aligned[b] = aligned[b].max(x);
                wide_route = wide_route.max(wide(t, w));
            }
            out[0] += route;
            out[1] += goal;
            out[2] += late * goal;
            out[3] += (0..last).map(|t| anywhere(t, w)).fold(goal, f32::max);
            for (b, x) in aligned.iter().enumerate() {
                out[ALIGNED + 3 * a + b] += x;
            }
            out[GOAL_BY_THIRD + a] += goal;
            out[WIDE] += wide_route;
            late_norm += late;
        }
        let n = words.words.len() as f32;
        let share = |x: f32, d: f32| if d > 0.0 { x / d } else { 0.0 };
        for (k, x) in out.iter_mut().enumerate() {
            let d = match k {
                2 => late_norm,
                k if (ALIGNED..ALIGNED + 9).contains(&k) => per_third[(k - ALIGNED) / 3],
                k if (GOAL_BY_THIRD..GOAL_BY_THIRD + 3).contains(&k) => {
                    per_third[k - GOAL_BY_THIRD]
                }
                _ => n,
            };
            *x = share(*x, d);
        }
        // Precision: how much of what the travel views show the instruction names.
        let mut named = 0.0f32;
        let mut shown = 0.0f32;
        for (t, &v) in views.iter().enumerate() {
            let b = bag(t, v);
            shown += b.iter().map(|x| x.clamp(0.0, 1.0)).sum::<f32>();
            named += words
                .words
                .iter()
                .map(|iw| word_in(b, iw.word))
                .sum::<f32>();
        }
        out[PRECISION] = share(named, shown);
        let b = bag(last, views[last]);
        out[PRECISION + 1] = share(
            words
                .words
                .iter()
                .map(|iw| word_in(b, iw.word))
                .sum::<f32>(),
            b.iter().map(|x| x.clamp(0.0, 1.0)).sum::<f32>(),
        );
        Ok(out)
    }
}

/// `Σₖ wₖ · featureₖ`, in one fixed order (so that evaluation and the planner add alike).
pub fn combine(features: &[f32; NUM_FEATURES], weights: &[f32; NUM_FEATURES]) -> f32 {
    features.iter().zip(weights).map(|(x, w)| x * w).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use r2r::observation::layered::{LANGUAGE_OFFSET, LAYERED_FEATURE_DIM};

    #[test]
    fn features_count_the_instruction_words_in_view() {
        let dir = tempfile::tempdir().unwrap();
        r2r::synthetic::write(dir.path(), 1).unwrap();
        let data = r2r::DataDir::open(dir.path()).unwrap();
        let g = r2r::connectivity::load_graph(&data, "synthB").unwrap();
        // Tokens 1, 2, 3 are caption words 10, 20, 30; token 4 is none.
        let mut weights = [0.0; NUM_FEATURES];
        weights[..4].copy_from_slice(&[1.0, 2.0, 0.0, 0.5]);
        let head = WordMatch::new(vec![0, 11, 21, 31, 0], weights).unwrap();
        let words = head.instruction_words(&[1, 4, 2, 3, 1]);
        // Word 10's last occurrence is the fifth token.
        let got: Vec<(usize, f32)> = words.words().iter().map(|w| (w.word, w.position)).collect();
        assert_eq!(got, [(10, 1.0), (20, 0.6), (30, 0.8)]);
        let nodes = [0u32, 1];
        // Node 0 shows word 10 in its travel view (heading 0 along the corridor: view 12),
        // node 1 shows word 20 in a side view (view 0).
        let mut f0 = vec![0.0f32; LAYERED_FEATURE_DIM];
        f0[LANGUAGE_OFFSET + 12 * MAX_WORDS + 10] = 1.0;
        let mut f1 = vec![0.0f32; LAYERED_FEATURE_DIM];
        f1[LANGUAGE_OFFSET + 20] = 1.0;
        let feats: Vec<r2r::observation::features::Features> = vec![f0.into(), f1.into()];
        let traj = TrajectoryInput {
            nodes: &nodes,
            features: &feats,
        };
        let f = WordMatch::features(&words, &g, &traj).unwrap();
        let third = 1.0 / 3.0;
        assert!((f[0] - third).abs() < 1e-6, "route {f:?}");
        assert!((f[1] - third).abs() < 1e-6, "goal {f:?}");
        let late = 0.36 / (1.0 + 0.36 + 0.64);
        assert!((f[2] - late).abs() < 1e-6, "goal_late {f:?}");
        assert!((f[3] - 2.0 * third).abs() < 1e-6, "seen {f:?}");
        // Word 10 is in the last third of the instruction (with word 30) and in view at the
        // first step, the first third of the path; word 20 (the middle third) is at the goal.
        let mut expected = [0.0; 9];
        expected[3 * 2] = 0.5;
        assert_eq!(f[ALIGNED..ALIGNED + 9], expected, "aligned {f:?}");
        assert_eq!(
            f[GOAL_BY_THIRD..GOAL_BY_THIRD + 3],
            [0.0, 1.0, 0.0],
            "{f:?}"
        );
        assert!((f[WIDE] - third).abs() < 1e-6, "route_wide {f:?}");
        assert_eq!(
            f[PRECISION], 1.0,
            "all the travel views show is named: {f:?}"
        );
        assert_eq!(
            f[PRECISION + 1],
            0.0,
            "the goal's travel view shows nothing: {f:?}"
        );
        let s = head.score(&words, &g, &traj).unwrap();
        assert!((s - (third + 2.0 * third + 0.5 * 2.0 * third)).abs() < 1e-6);
        // Blank observations and word-less instructions give 0.
        let blank: Vec<r2r::observation::features::Features> = vec![
            vec![0.0; LAYERED_FEATURE_DIM].into(),
            vec![0.0; LAYERED_FEATURE_DIM].into(),
        ];
        let traj = TrajectoryInput {
            nodes: &nodes,
            features: &blank,
        };
        assert_eq!(
            WordMatch::features(&words, &g, &traj).unwrap(),
            [0.0; NUM_FEATURES]
        );
        let none = head.instruction_words(&[4, 0, 99]);
        assert!(none.words().is_empty());
        let zero = [0.0; NUM_FEATURES];
        assert!(WordMatch::new(vec![MAX_WORDS as u32 + 1], zero).is_err());
        let mut nan = zero;
        nan[0] = f32::NAN;
        assert!(WordMatch::new(vec![], nan).is_err());
    }
}
