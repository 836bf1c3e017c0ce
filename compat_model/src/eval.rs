//! The evaluation of a model on a split: every instruction's gold path against its path's
//! distractors, the truncated gold paths and the overshoot (see [`crate::metrics`]).

use std::collections::BTreeMap;

use agents::tokenizer::InstructionTokenizer;
use r2r::{Dataset, NavGraph, Node};
use rayon::prelude::*;

use crate::distractors::{DistractorSet, PathDistractors};
use crate::ensemble::{dot, Ensemble};
use crate::metrics::{InstructionScores, Summary};
use crate::word_match::{combine, WordMatch, NUM_FEATURES};
use crate::{CompatError, TrajectoryInput};
use r2r::observation::features::Features;
use r2r::observation::fixed::Observations;

/// Trajectories embedded together (a few paths' worth).
const CHUNK_TRAJECTORIES: usize = 1024;

/// One instruction's scores.
#[derive(Debug, Clone)]
pub struct EpisodeScores {
    /// `"<path_id>_<k>"`.
    pub instr_id: String,
    /// Its scores.
    pub scores: InstructionScores,
}

/// One instruction's scores in parts: per trajectory (gold, minus one, minus two,
/// overshoot, then the distractors) the members' score and the word-match features.
#[derive(Debug, Clone)]
pub struct ScoreParts {
    /// `"<path_id>_<k>"`.
    pub instr_id: String,
    /// The members' score of each trajectory.
    pub members: Vec<f32>,
    /// The word-match features of each trajectory (empty without a head).
    pub features: Vec<[f32; NUM_FEATURES]>,
}

impl ScoreParts {
    /// The scores with the word-match `weights` (none: the members' alone), added as the
    /// planner adds them.
    pub fn scores(&self, weights: Option<&[f32; NUM_FEATURES]>) -> InstructionScores {
        let at = |i: usize| {
            let m = self.members.get(i).copied().unwrap_or(f32::NEG_INFINITY);
            match (weights, self.features.get(i)) {
                (Some(w), Some(f)) => m + combine(f, w),
                _ => m,
            }
        };
        InstructionScores {
            gold: at(0),
            minus_one: at(1),
            minus_two: at(2),
            overshoot: at(3),
            distractors: (4..self.members.len()).map(at).collect(),
        }
    }
}

/// The evaluation's result.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// The summary.
    pub summary: Summary,
    /// Per instruction, in split order.
    pub episodes: Vec<EpisodeScores>,
}

/// The trajectories scored for one path: gold, minus one, minus two, overshoot, then the
/// distractors.
fn trajectories_of(d: &PathDistractors) -> Vec<Vec<Node>> {
    let n = d.gold.len();
    let mut out = vec![
        d.gold.clone(),
        d.gold[..n.saturating_sub(1).max(1)].to_vec(),
        d.gold[..n.saturating_sub(2).max(1)].to_vec(),
        d.gold.iter().copied().chain([d.overshoot]).collect(),
    ];
    out.extend(d.distractors.iter().cloned());
    out
}

/// What an evaluation scores: a split's instructions, their distractors and the
/// observations along every trajectory.
#[derive(Clone, Copy)]
pub struct EvalData<'a> {
    /// Turns the instructions into tokens.
    pub tokenizer: &'a InstructionTokenizer,
    /// The split (the one of `set`).
    pub dataset: &'a Dataset,
    /// The graphs of its scans.
    pub graphs: &'a BTreeMap<String, NavGraph>,
    /// The observations along the trajectories.
    pub obs: &'a Observations,
    /// The distractors of every gold path.
    pub set: &'a DistractorSet,
}

impl EvalData<'_> {
    /// One distractor entry per path of the split.
    fn check(&self) -> Result<(), CompatError> {
        if self.set.paths.len() == self.dataset.paths.len() {
            return Ok(());
        }
        Err(CompatError::Input(format!(
            "the distractor set has {} paths, the split {}",
            self.set.paths.len(),
            self.dataset.paths.len()
        )))
    }
}

/// Scores every instruction of `data`, the word-match head included when the model has
/// one.
pub fn evaluate(
    model: &Ensemble,
    data: EvalData<'_>,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Evaluation, CompatError> {
    let head = model.word_match();
    let parts = evaluate_parts(model, head, data, progress)?;
    let weights = head.map(WordMatch::weights);
    let episodes: Vec<EpisodeScores> = parts
        .into_iter()
        .map(|p| EpisodeScores {
            scores: p.scores(weights.as_ref()),
            instr_id: p.instr_id,
        })
        .collect();
    let scores: Vec<InstructionScores> = episodes.iter().map(|e| e.scores.clone()).collect();
    Ok(Evaluation {
        summary: Summary::of(&scores),
        episodes,
    })
}

/// The members' scores of every instruction of `data` against its trajectories, and with
/// `head` (whose weights are not used) the word-match features of each pair.
pub fn evaluate_parts(
    model: &Ensemble,
    head: Option<&WordMatch>,
    data: EvalData<'_>,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Vec<ScoreParts>, CompatError> {
    data.check()?;
    let EvalData {
        tokenizer,
        dataset,
        graphs,
        obs,
        set,
    } = data;
    // Chunks of consecutive paths, cut where the trajectories would pass the chunk size.
    let mut chunks: Vec<std::ops::Range<usize>> = Vec::new();
    let mut start = 0;
    let mut size = 0;
    for (i, d) in set.paths.iter().enumerate() {
        let n = d.distractors.len() + 4;
        if size > 0 && size + n > CHUNK_TRAJECTORIES {
            chunks.push(start..i);
            start = i;
            size = 0;
        }
        size += n;
    }
    if start < set.paths.len() {
        chunks.push(start..set.paths.len());
    }
    let max_tokens = model.max_tokens();
    let per_chunk = chunks
        .par_iter()
        .map(|range| -> Result<Vec<ScoreParts>, CompatError> {
            let paths = &set.paths[range.clone()];
            let trajs: Vec<Vec<Vec<Node>>> = paths.iter().map(trajectories_of).collect();
            let feats: Vec<Vec<Vec<Features>>> = paths
                .iter()
                .zip(&trajs)
                .map(|(d, ts)| ts.iter().map(|t| obs.along(&d.scan, t)).collect())
                .collect();
            let mut batch: Vec<(&NavGraph, TrajectoryInput<'_>)> = Vec::new();
            let mut graph_of = Vec::with_capacity(paths.len());
            for ((d, ts), fs) in paths.iter().zip(&trajs).zip(&feats) {
                let g = graphs.get(&d.scan).ok_or_else(|| {
                    CompatError::Input(format!("no navigation graph for scan {}", d.scan))
                })?;
                graph_of.push(g);
                for (t, f) in ts.iter().zip(fs) {
                    batch.push((
                        g,
                        TrajectoryInput {
                            nodes: t,
                            features: f,
                        },
                    ));
                }
            }
            let emb = model.embed_trajectories(&batch)?;
            let mut ids = Vec::new();
            let mut tokens = Vec::new();
            let mut owner = Vec::new();
            for (k, r) in dataset.paths[range.clone()].iter().enumerate() {
                for (j, text) in r.instructions.iter().enumerate() {
                    ids.push(r.instr_id(j));
                    tokens.push(
                        tokenizer
                            .encode(text, max_tokens)
                            .map_err(|e| CompatError::Input(e.to_string()))?,
                    );
                    owner.push(k);
                }
            }
            let refs: Vec<&[u32]> = tokens.iter().map(Vec::as_slice).collect();
            let text = if refs.is_empty() {
                Vec::new()
            } else {
                model.embed_instructions(&refs)?
            };
            let mut offsets = Vec::with_capacity(trajs.len());
            let mut at = 0;
            for ts in &trajs {
                offsets.push(at);
                at += ts.len();
            }
            let out = ids
                .into_iter()
                .zip(&text)
                .zip(tokens.iter().zip(&owner))
                .map(|((instr_id, t), (toks, &k))| {
                    let n = trajs[k].len();
                    let members = (0..n).map(|i| dot(t, &emb[offsets[k] + i])).collect();
                    let features = match head {
                        Some(h) => {
                            let words = h.instruction_words(toks);
                            batch[offsets[k]..offsets[k] + n]
                                .iter()
                                .map(|(_, traj)| WordMatch::features(&words, graph_of[k], traj))
                                .collect::<Result<Vec<_>, _>>()?
                        }
                        None => Vec::new(),
                    };
                    Ok(ScoreParts {
                        instr_id,
                        members,
                        features,
                    })
                })
                .collect::<Result<Vec<_>, CompatError>>()?;
            progress(range.len());
            Ok(out)
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(per_chunk.into_iter().flatten().collect())
}

/// The word-match features alone (no dual encoder) of every instruction of `data` against
/// its trajectories, in the order of [`ScoreParts::features`]: what fitting the head's
/// weights on the train split needs, where the members' scores would be those of their own
/// training data.
pub fn feature_parts(
    head: &WordMatch,
    data: EvalData<'_>,
    max_tokens: usize,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Vec<Vec<[f32; NUM_FEATURES]>>, CompatError> {
    data.check()?;
    let per_path = data
        .set
        .paths
        .par_iter()
        .zip(&data.dataset.paths)
        .map(
            |(d, r)| -> Result<Vec<Vec<[f32; NUM_FEATURES]>>, CompatError> {
                let g = data.graphs.get(&d.scan).ok_or_else(|| {
                    CompatError::Input(format!("no navigation graph for scan {}", d.scan))
                })?;
                let trajs = trajectories_of(d);
                let feats: Vec<Vec<Features>> =
                    trajs.iter().map(|t| data.obs.along(&d.scan, t)).collect();
                let out = r
                    .instructions
                    .iter()
                    .map(|text| {
                        let tokens = data
                            .tokenizer
                            .encode(text, max_tokens)
                            .map_err(|e| CompatError::Input(e.to_string()))?;
                        let words = head.instruction_words(&tokens);
                        trajs
                            .iter()
                            .zip(&feats)
                            .map(|(t, f)| {
                                WordMatch::features(
                                    &words,
                                    g,
                                    &TrajectoryInput {
                                        nodes: t,
                                        features: f,
                                    },
                                )
                            })
                            .collect::<Result<Vec<_>, _>>()
                    })
                    .collect::<Result<Vec<_>, CompatError>>()?;
                progress(1);
                Ok(out)
            },
        )
        .collect::<Result<Vec<_>, _>>()?;
    Ok(per_path.into_iter().flatten().collect())
}
