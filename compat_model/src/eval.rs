//! The evaluation of a model on a split: every instruction's gold path against its path's
//! distractors, the truncated gold paths and the overshoot (see [`crate::metrics`]).

use std::collections::BTreeMap;

use agents::tokenizer::InstructionTokenizer;
use r2r::{Dataset, NavGraph, Node};
use rayon::prelude::*;

use crate::distractors::{DistractorSet, PathDistractors};
use crate::ensemble::{dot, Ensemble};
use crate::metrics::{InstructionScores, Summary};
use crate::{CompatError, Features, TrajectoryInput};
use agents::observations::Observations;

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

/// Scores every instruction of `dataset` (the split of `set`).
pub fn evaluate(
    model: &Ensemble,
    tokenizer: &InstructionTokenizer,
    dataset: &Dataset,
    graphs: &BTreeMap<String, NavGraph>,
    obs: &Observations,
    set: &DistractorSet,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Evaluation, CompatError> {
    if set.paths.len() != dataset.paths.len() {
        return Err(CompatError::Input(format!(
            "the distractor set has {} paths, the split {}",
            set.paths.len(),
            dataset.paths.len()
        )));
    }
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
        .map(|range| -> Result<Vec<EpisodeScores>, CompatError> {
            let paths = &set.paths[range.clone()];
            let trajs: Vec<Vec<Vec<Node>>> = paths.iter().map(trajectories_of).collect();
            let feats: Vec<Vec<Vec<Features>>> = paths
                .iter()
                .zip(&trajs)
                .map(|(d, ts)| ts.iter().map(|t| obs.along(&d.scan, t)).collect())
                .collect();
            let mut batch: Vec<(&NavGraph, TrajectoryInput<'_>)> = Vec::new();
            for ((d, ts), fs) in paths.iter().zip(&trajs).zip(&feats) {
                let g = graphs.get(&d.scan).ok_or_else(|| {
                    CompatError::Input(format!("no navigation graph for scan {}", d.scan))
                })?;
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
                .zip(&owner)
                .map(|((instr_id, t), &k)| {
                    let score = |i: usize| dot(t, &emb[offsets[k] + i]);
                    EpisodeScores {
                        instr_id,
                        scores: InstructionScores {
                            gold: score(0),
                            minus_one: score(1),
                            minus_two: score(2),
                            overshoot: score(3),
                            distractors: (4..trajs[k].len()).map(score).collect(),
                        },
                    }
                })
                .collect();
            progress(range.len());
            Ok(out)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let episodes: Vec<EpisodeScores> = per_chunk.into_iter().flatten().collect();
    let scores: Vec<InstructionScores> = episodes.iter().map(|e| e.scores.clone()).collect();
    Ok(Evaluation {
        summary: Summary::of(&scores),
        episodes,
    })
}
