//! Several compatibility models trained alike with different seeds, scored as one: the
//! mean of their scores. This is what evaluation and the planner load. Why: the seeds of one
//! training recipe differ by ±0.01 in every ranking number on val_seen, and those
//! differences do not carry over to unseen buildings; averaging seeds' scores removes much of
//! that variance (`docs/decisions/compat-ensemble-size.md`).
//!
//! An ensemble checkpoint is one safetensors file holding every member's tensors under
//! `member<i>.`, and a JSON file ([`EnsembleMeta`]) with each member's config, training
//! record and the sha256 of the checkpoint it was packed from; a single checkpoint written
//! by `vln-bench train compat` loads as an ensemble of one. A score is
//! `Σₘ (scaleₘ / M) · cos(textₘ, trajectoryₘ)`: one dot product of the members' concatenated
//! unit embeddings, the instruction's each weighted by its member's scale over M.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use candle_core::Tensor;
use r2r::NavGraph;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::model::{
    checkpoint_format, no_extra_tensors, read_checkpoint, CheckpointMeta, CompatModel, ModelConfig,
    PaddedSteps, FORMAT,
};
use crate::shards::{read_ensemble, shard_paths, write_ensemble, ShardMeta, MAX_FILE_BYTES};
use crate::word_match::{InstructionWords, WordMatch, NUM_FEATURES};
use crate::{CompatError, Scorer, TextEmbedding, TrajectoryInput};

/// The format tag of an ensemble's JSON file.
pub const ENSEMBLE_FORMAT: &str = "vln-bench compat ensemble v1";

/// The JSON file beside an ensemble's weights.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EnsembleMeta {
    /// [`ENSEMBLE_FORMAT`].
    pub format: String,
    /// The members, in the order of their `member<i>.` tensors.
    pub members: Vec<MemberMeta>,
    /// The files beside this one that hold the later members' tensors, when one file would
    /// pass [`MAX_FILE_BYTES`] ([`crate::shards`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub shards: Vec<ShardMeta>,
    /// How the [word-match head](crate::word_match) was chosen, when the weights hold one
    /// (its tensors are `word_match.caption_words` and `word_match.weights`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub word_match: Option<serde_json::Value>,
}

/// The tensor of the word-match head's token → caption-word map.
const WORD_MATCH_MAP: &str = "word_match.caption_words";
/// The tensor of the word-match head's feature weights.
const WORD_MATCH_WEIGHTS: &str = "word_match.weights";

/// One member of an ensemble: the checkpoint it was packed from.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MemberMeta {
    /// The member checkpoint's path when the ensemble was packed.
    pub packed_from: String,
    /// The sha256 of that safetensors file.
    pub sha256: String,
    /// Its config and training record.
    pub checkpoint: CheckpointMeta,
}

/// Candidates one member embeds in one task of [`Scorer::score`]: three members on two
/// threads take the time of two members, but the halves of 64 candidates (the planner's
/// largest beam, `compat bench`) take that of one and a half. Up to 32 candidates (the
/// planner's default beam of 8 among them) are one chunk, embedded as before the cut.
const SCORE_CHUNK: usize = 32;

static NEXT_ID: AtomicU64 = AtomicU64::new(1);

/// Compatibility models scored as one.
#[derive(Debug)]
pub struct Ensemble {
    members: Vec<CompatModel>,
    /// The members' common architecture.
    config: ModelConfig,
    /// Each member's scale over the number of members.
    weights: Vec<f32>,
    /// Added to the members' score when present.
    word_match: Option<WordMatch>,
    /// The shards the checkpoint was read from, beside its first file.
    shards: Vec<PathBuf>,
    /// The sha256 of each tokenizer its members and its head were trained with, as their
    /// records say (each once).
    tokenizers: Vec<String>,
    id: u64,
}

impl Ensemble {
    /// An ensemble of `members` (at least one; all of one architecture).
    pub fn new(members: Vec<CompatModel>) -> Result<Self, CompatError> {
        let Some(first) = members.first() else {
            return Err(CompatError::Input("an ensemble needs a member".into()));
        };
        if let Some(i) = members.iter().position(|m| m.config() != first.config()) {
            return Err(CompatError::Input(format!(
                "ensemble member {i} has another architecture than member 0"
            )));
        }
        let n = members.len() as f32;
        let weights = members
            .iter()
            .map(|m| Ok(m.scale()? / n))
            .collect::<Result<Vec<_>, CompatError>>()?;
        Ok(Ensemble {
            config: first.config().clone(),
            members,
            weights,
            word_match: None,
            shards: Vec::new(),
            tokenizers: Vec::new(),
            id: NEXT_ID.fetch_add(1, Ordering::Relaxed),
        })
    }

    /// Loads an ensemble checkpoint, or a single model's as an ensemble of one (`weights`
    /// is the safetensors file, its JSON beside it). Every problem is an error naming the
    /// file.
    pub fn load(weights: &Path) -> Result<Self, CompatError> {
        if checkpoint_format(weights)? == FORMAT {
            let (model, meta) = CompatModel::load(weights)?;
            let mut one = Self::new(vec![model])?;
            one.tokenizers = tokenizers_of([&meta.training]);
            return Ok(one);
        }
        let (meta, mut tensors) = read_ensemble(weights)?;
        let records = meta.members.iter().map(|m| &m.checkpoint.training);
        let tokenizers = tokenizers_of(records.chain(meta.word_match.as_ref()));
        let word_match = take_word_match(&mut tensors, meta.word_match.is_some(), weights)?;
        let mut members = Vec::with_capacity(meta.members.len());
        for (i, (m, tensors)) in meta
            .members
            .iter()
            .zip(split_members(meta.members.len(), tensors, weights)?)
            .enumerate()
        {
            members.push(member_model(i, &m.checkpoint.config, tensors, weights)?);
        }
        let mut ensemble = Self::new(members)?.with_word_match(word_match);
        ensemble.shards = shard_paths(weights, &meta);
        ensemble.tokenizers = tokenizers;
        Ok(ensemble)
    }

    /// The sha256 of each tokenizer the checkpoint's members and head were trained with, as
    /// their records hold them (none for records without one).
    pub fn tokenizer_sha256(&self) -> &[String] {
        &self.tokenizers
    }

    /// The shards of the checkpoint this ensemble was loaded from (none for one file).
    pub fn shard_files(&self) -> &[PathBuf] {
        &self.shards
    }

    /// The same members with `head` (or none) added to their score. The ensemble gets a
    /// new identity: embeddings of the old one are refused.
    pub fn with_word_match(mut self, head: Option<WordMatch>) -> Self {
        self.word_match = head;
        self.id = NEXT_ID.fetch_add(1, Ordering::Relaxed);
        self
    }

    /// The word-match head, if the checkpoint has one.
    pub fn word_match(&self) -> Option<&WordMatch> {
        self.word_match.as_ref()
    }

    /// Writes the ensemble checkpoint `source` again at `out` with `head` as its word-match
    /// head (replacing any it had) and `record` (how the head was chosen) in its JSON. The
    /// members' tensors are copied as they are.
    pub fn save_with_word_match(
        source: &Path,
        head: &WordMatch,
        record: serde_json::Value,
        out: &Path,
    ) -> Result<EnsembleMeta, CompatError> {
        if checkpoint_format(source)? == FORMAT {
            return Err(CompatError::Input(format!(
                "{} is a single model: pack it with `vln-bench compat ensemble` first",
                source.display()
            )));
        }
        let (mut meta, mut tensors) = read_ensemble(source)?;
        let dev = candle_core::Device::Cpu;
        let map = head.caption_words().to_vec();
        let n = map.len();
        tensors.insert(WORD_MATCH_MAP.into(), Tensor::from_vec(map, n, &dev)?);
        tensors.insert(
            WORD_MATCH_WEIGHTS.into(),
            Tensor::from_vec(head.weights().to_vec(), NUM_FEATURES, &dev)?,
        );
        // A null record would read back as no record at all.
        meta.word_match = Some(if record.is_null() {
            serde_json::json!({})
        } else {
            record
        });
        write_ensemble(out, meta, tensors, MAX_FILE_BYTES)
    }

    /// Packs the checkpoints `inputs` into one ensemble checkpoint at `out` (and its JSON
    /// beside it), both written whole, then renamed. An input is a single model's checkpoint
    /// or an ensemble's; an ensemble's members join with the records they were packed with,
    /// and its word-match head is left behind (a head is fitted to its members:
    /// `vln-bench train compat-match` fits one for the new ensemble).
    pub fn pack(inputs: &[&Path], out: &Path) -> Result<EnsembleMeta, CompatError> {
        let mut tensors: HashMap<String, Tensor> = HashMap::new();
        let mut metas: Vec<MemberMeta> = Vec::new();
        for file in inputs {
            for (source, member, ts) in read_members(file)? {
                if let Some(j) = metas.iter().position(|m| m.sha256 == member.sha256) {
                    return Err(CompatError::Input(format!(
                        "{source} is member {j} already ({})",
                        metas[j].packed_from
                    )));
                }
                if let Some(first) = metas.first() {
                    if first.checkpoint.config != member.checkpoint.config {
                        return Err(CompatError::Input(format!(
                            "{source} has another architecture than {}",
                            first.packed_from
                        )));
                    }
                }
                let i = metas.len();
                tensors.extend(ts.into_iter().map(|(k, t)| (format!("member{i}.{k}"), t)));
                metas.push(member);
            }
        }
        if metas.is_empty() {
            return Err(CompatError::Input("an ensemble needs a member".into()));
        }
        let meta = EnsembleMeta {
            format: ENSEMBLE_FORMAT.into(),
            members: metas,
            shards: Vec::new(),
            word_match: None,
        };
        write_ensemble(out, meta, tensors, MAX_FILE_BYTES)
    }

    /// The members.
    pub fn members(&self) -> &[CompatModel] {
        &self.members
    }

    /// The tokenizer vocabulary size the members were trained with.
    pub fn vocab_size(&self) -> usize {
        self.config.vocab_size
    }

    /// Instructions are cut to this many tokens.
    pub fn max_tokens(&self) -> usize {
        self.config.max_tokens
    }

    /// Instruction embeddings: per instruction the members' unit embeddings, each times its
    /// weight, concatenated.
    pub fn embed_instructions(&self, batch: &[&[u32]]) -> Result<Vec<Vec<f32>>, CompatError> {
        let parts = self
            .members
            .par_iter()
            .zip(&self.weights)
            .map(|(m, &w)| Ok((m.encode_instructions(batch)? * f64::from(w))?.to_vec2::<f32>()?))
            .collect::<Result<Vec<_>, CompatError>>()?;
        Ok(concat_rows(&parts, batch.len()))
    }

    /// Trajectory embeddings: per trajectory the members' unit embeddings, concatenated.
    /// The step features are built once for all members.
    pub fn embed_trajectories(
        &self,
        batch: &[(&NavGraph, TrajectoryInput<'_>)],
    ) -> Result<Vec<Vec<f32>>, CompatError> {
        self.embed_in_chunks(batch, batch.len())
    }

    /// [`embed_trajectories`](Self::embed_trajectories) with the batch cut into chunks of at
    /// most `chunk` trajectories, one task per member and chunk whatever the thread count
    /// (so that the numbers do not depend on it). The cut changes the last bits of an
    /// embedding (a product's kernel depends on its row count), so each caller keeps one.
    fn embed_in_chunks(
        &self,
        batch: &[(&NavGraph, TrajectoryInput<'_>)],
        chunk: usize,
    ) -> Result<Vec<Vec<f32>>, CompatError> {
        if batch.is_empty() {
            return Ok(Vec::new());
        }
        let chunk = chunk.max(1);
        let steps = batch
            .par_chunks(chunk)
            .map(|c| PaddedSteps::build(c, self.config.step_dim))
            .collect::<Result<Vec<_>, CompatError>>()?;
        let tasks: Vec<(&CompatModel, &PaddedSteps)> = steps
            .iter()
            .flat_map(|c| self.members.iter().map(move |m| (m, c)))
            .collect();
        let parts = tasks
            .par_iter()
            .map(|(m, c)| Ok(m.encode_padded(c)?.to_vec2::<f32>()?))
            .collect::<Result<Vec<_>, CompatError>>()?;
        let mut rows = Vec::with_capacity(batch.len());
        for (c, members) in batch.chunks(chunk).zip(parts.chunks(self.members.len())) {
            rows.extend(concat_rows(members, c.len()));
        }
        Ok(rows)
    }
}

/// A member on its way into an ensemble: a name for messages, its record, its tensors.
type PackedMember = (String, MemberMeta, HashMap<String, Tensor>);

/// The members a checkpoint holds, each with a name for messages, its record and its
/// tensors (without the `member<i>.` prefix), every one checked against its config. A
/// single model is one member packed from `file`.
fn read_members(file: &Path) -> Result<Vec<PackedMember>, CompatError> {
    if checkpoint_format(file)? == FORMAT {
        let (meta, ts) = read_checkpoint::<CheckpointMeta>(file, FORMAT)?;
        // Building the model checks the tensors against the config.
        let (_, extra) = CompatModel::from_tensors(&meta.config, ts.clone(), file)?;
        no_extra_tensors(&extra, file)?;
        let sha256 = r2r::manifest::sha256_file(file).map_err(|e| CompatError::io(file, e))?;
        let member = MemberMeta {
            packed_from: file.display().to_string(),
            sha256,
            checkpoint: meta,
        };
        return Ok(vec![(file.display().to_string(), member, ts)]);
    }
    let (meta, mut tensors) = read_ensemble(file)?;
    take_word_match(&mut tensors, meta.word_match.is_some(), file)?;
    let own = split_members(meta.members.len(), tensors, file)?;
    let mut out = Vec::with_capacity(own.len());
    for (i, (m, ts)) in meta.members.into_iter().zip(own).enumerate() {
        member_model(i, &m.checkpoint.config, ts.clone(), file)?;
        out.push((format!("{} (its member {i})", file.display()), m, ts));
    }
    Ok(out)
}

/// Each tensor of an ensemble checkpoint to the member its `member<i>.` prefix names (of
/// `members`); a tensor that names none is an error naming `file`.
fn split_members(
    members: usize,
    tensors: HashMap<String, Tensor>,
    file: &Path,
) -> Result<Vec<HashMap<String, Tensor>>, CompatError> {
    if members == 0 {
        return Err(CompatError::Checkpoint {
            path: file.with_extension("json").display().to_string(),
            msg: "lists no members".into(),
        });
    }
    let mut own: Vec<HashMap<String, Tensor>> = vec![HashMap::new(); members];
    let mut unclaimed = HashMap::new();
    for (name, t) in tensors {
        match member_of(&name).filter(|(i, _)| *i < members) {
            Some((i, rest)) => {
                let rest = rest.to_string();
                own[i].insert(rest, t);
            }
            None => {
                unclaimed.insert(name, t);
            }
        }
    }
    no_extra_tensors(&unclaimed, file)?;
    Ok(own)
}

/// Member `i` of the ensemble checkpoint `file` built from its tensors; a tensor its config
/// does not use is an error.
fn member_model(
    i: usize,
    config: &ModelConfig,
    tensors: HashMap<String, Tensor>,
    file: &Path,
) -> Result<CompatModel, CompatError> {
    let (model, rest) = CompatModel::from_tensors(config, tensors, file)?;
    let rest = rest
        .into_iter()
        .map(|(k, t)| (format!("member{i}.{k}"), t))
        .collect();
    no_extra_tensors(&rest, file)?;
    Ok(model)
}

/// Takes the word-match head's tensors out of `tensors`: both or neither, and present
/// exactly when the JSON records a head (`recorded`).
fn take_word_match(
    tensors: &mut HashMap<String, Tensor>,
    recorded: bool,
    file: &Path,
) -> Result<Option<WordMatch>, CompatError> {
    let bad = |msg: String| CompatError::Checkpoint {
        path: file.display().to_string(),
        msg,
    };
    match (
        tensors.remove(WORD_MATCH_MAP),
        tensors.remove(WORD_MATCH_WEIGHTS),
    ) {
        (None, None) if !recorded => Ok(None),
        (Some(map), Some(w)) if recorded => {
            let map = map
                .to_vec1::<u32>()
                .map_err(|e| bad(format!("tensor {WORD_MATCH_MAP}: {e}")))?;
            let w = w
                .to_vec1::<f32>()
                .map_err(|e| bad(format!("tensor {WORD_MATCH_WEIGHTS}: {e}")))?;
            let w: [f32; NUM_FEATURES] = w.try_into().map_err(|w: Vec<f32>| {
                bad(format!(
                    "tensor {WORD_MATCH_WEIGHTS} has {} numbers, expected {NUM_FEATURES}",
                    w.len()
                ))
            })?;
            WordMatch::new(map, w)
                .map(Some)
                .map_err(|e| bad(e.to_string()))
        }
        _ if recorded => Err(bad(format!(
            "the JSON records a word-match head but the tensors {WORD_MATCH_MAP} and {WORD_MATCH_WEIGHTS} are not both there"
        ))),
        _ => Err(bad(
            "word-match tensors without a word-match record in the JSON".into(),
        )),
    }
}

/// `member<i>.<rest>` as `(i, rest)`.
pub(crate) fn member_of(name: &str) -> Option<(usize, &str)> {
    let (head, rest) = name.strip_prefix("member")?.split_once('.')?;
    Some((head.parse().ok()?, rest))
}

/// Row `r` of the result is row `r` of every part, concatenated.
fn concat_rows(parts: &[Vec<Vec<f32>>], rows: usize) -> Vec<Vec<f32>> {
    (0..rows)
        .map(|r| {
            parts
                .iter()
                .flat_map(|p| p.get(r).into_iter().flatten().copied())
                .collect()
        })
        .collect()
}

impl Ensemble {
    /// The word-match head's term of a trajectory's score, if the ensemble has the head.
    fn head_score(
        &self,
        words: &InstructionWords,
        graph: &NavGraph,
        traj: &TrajectoryInput<'_>,
    ) -> Result<Option<f32>, CompatError> {
        self.word_match
            .as_ref()
            .map(|h| h.score(words, graph, traj))
            .transpose()
    }
}

/// The dot product of an instruction's and a trajectory's ensemble embeddings.
pub(crate) fn dot(text: &[f32], traj: &[f32]) -> f32 {
    text.iter().zip(traj).map(|(a, b)| a * b).sum()
}

impl Scorer for Ensemble {
    fn embed_instruction(&self, tokens: &[u32]) -> Result<TextEmbedding, CompatError> {
        let unit = self
            .embed_instructions(&[tokens])?
            .into_iter()
            .next()
            .unwrap_or_default();
        let words = self
            .word_match
            .as_ref()
            .map(|h| h.instruction_words(tokens))
            .unwrap_or_default();
        Ok(TextEmbedding {
            unit,
            words,
            model_id: self.id,
            text: None,
        })
    }

    fn score(
        &self,
        text: &TextEmbedding,
        graph: &NavGraph,
        trajectories: &[TrajectoryInput<'_>],
    ) -> Result<Vec<f32>, CompatError> {
        let width = self.members.len() * self.config.out_dim;
        if text.model_id != self.id || text.unit.len() != width {
            return Err(CompatError::Input(
                "the instruction was embedded by another model".into(),
            ));
        }
        let batch: Vec<(&NavGraph, TrajectoryInput<'_>)> =
            trajectories.iter().map(|t| (graph, *t)).collect();
        // The word-match head reads no embedding: it runs beside the members' networks.
        let (rows, head) = rayon::join(
            || self.embed_in_chunks(&batch, SCORE_CHUNK),
            || {
                trajectories
                    .par_iter()
                    .map(|traj| self.head_score(&text.words, graph, traj))
                    .collect::<Result<Vec<_>, CompatError>>()
            },
        );
        // The dot products are taken row by row, so that a trajectory's score cannot depend
        // on the shape of a batched product.
        Ok(rows?
            .iter()
            .zip(head?)
            .map(|(row, head)| match head {
                Some(h) => dot(&text.unit, row) + h,
                None => dot(&text.unit, row),
            })
            .collect())
    }
}

/// The distinct `tokenizer_sha256` values of training records, in order.
fn tokenizers_of<'a>(records: impl IntoIterator<Item = &'a serde_json::Value>) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for sha in records
        .into_iter()
        .filter_map(|r| r.get("tokenizer_sha256")?.as_str())
    {
        if !out.iter().any(|s| s == sha) {
            out.push(sha.to_string());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::tests::{feats, graph, small};
    use crate::model::{save_checkpoint, CheckpointMeta, FORMAT};
    use candle_nn::VarMap;
    use r2r::observation::features::Features;
    use r2r::Node;

    fn inputs<'a>(paths: &'a [Vec<Node>], fs: &'a [Vec<Features>]) -> Vec<TrajectoryInput<'a>> {
        paths
            .iter()
            .zip(fs)
            .map(|(p, f)| TrajectoryInput {
                nodes: p,
                features: f,
            })
            .collect()
    }

    fn paths_and_features() -> (Vec<Vec<Node>>, Vec<Vec<Features>>) {
        let paths: Vec<Vec<Node>> = vec![
            vec![0, 1, 2, 3],
            vec![0],
            vec![0, 4, 8, 9, 10, 6, 2],
            vec![5, 6],
        ];
        let fs = paths
            .iter()
            .enumerate()
            .map(|(i, p)| feats(p.len(), i))
            .collect();
        (paths, fs)
    }

    /// A checkpoint of a fresh model drawn with `seed`, in `dir`.
    fn member(dir: &Path, seed: u64) -> std::path::PathBuf {
        let map = VarMap::new();
        CompatModel::init(&small(), &map, seed).unwrap();
        let file = dir.join(format!("m{seed}.safetensors"));
        let meta = CheckpointMeta {
            format: FORMAT.into(),
            config: small(),
            training: serde_json::json!({ "seed": seed }),
        };
        save_checkpoint(&map, &meta, &file).unwrap();
        file
    }

    #[test]
    fn scores_are_batch_invariant_and_embeddings_belong_to_their_model() {
        let (_dir, g) = graph();
        let model = CompatModel::init(&small(), &VarMap::new(), 7).unwrap();
        let ens = Ensemble::new(vec![model.clone(), model]).unwrap();
        let text = ens.embed_instruction(&[3, 4, 5, 9, 2]).unwrap();
        let (paths, fs) = paths_and_features();
        let inputs = inputs(&paths, &fs);
        let together = ens.score(&text, &g, &inputs).unwrap();
        for (i, t) in inputs.iter().enumerate() {
            let alone = ens.score(&text, &g, std::slice::from_ref(t)).unwrap();
            assert!(
                (alone[0] - together[i]).abs() < 1e-5,
                "trajectory {i}: alone {} vs in a batch {}",
                alone[0],
                together[i]
            );
        }
        // Reversed order, duplicated: same scores.
        let mut rev = inputs.clone();
        rev.reverse();
        rev.extend(inputs.iter().copied());
        let again = ens.score(&text, &g, &rev).unwrap();
        for i in 0..inputs.len() {
            assert!((again[inputs.len() - 1 - i] - together[i]).abs() < 1e-5);
            assert!((again[inputs.len() + i] - together[i]).abs() < 1e-5);
        }
        // A batch of several chunks: the same scores, and a batch of one chunk the same
        // numbers as embedding it whole (what evaluation does).
        let long: Vec<TrajectoryInput<'_>> = (0..2 * SCORE_CHUNK + 3)
            .map(|i| inputs[(i * 3 + i / 5) % inputs.len()])
            .collect();
        let in_chunks = ens.score(&text, &g, &long).unwrap();
        for (k, t) in long.iter().enumerate() {
            let i = inputs.iter().position(|x| x.nodes == t.nodes).unwrap();
            assert!((in_chunks[k] - together[i]).abs() < 1e-5, "trajectory {k}");
        }
        let whole: Vec<(&NavGraph, TrajectoryInput<'_>)> =
            inputs.iter().map(|t| (&g, *t)).collect();
        let rows = ens.embed_trajectories(&whole).unwrap();
        for (row, s) in rows.iter().zip(&together) {
            assert_eq!(dot(&text.unit, row).to_bits(), s.to_bits());
        }
        // A batch of instructions embeds each as it is embedded alone.
        let batch = ens
            .embed_instructions(&[&[3, 4, 5, 9, 2], &[1, 2]])
            .unwrap();
        for (a, b) in batch[0].iter().zip(text.as_slice()) {
            assert!((a - b).abs() < 1e-5);
        }
        let other =
            Ensemble::new(vec![CompatModel::init(&small(), &VarMap::new(), 7).unwrap()]).unwrap();
        assert!(
            other.score(&text, &g, &inputs).is_err(),
            "another model's embedding"
        );
        assert!(
            ens.embed_instruction(&[99]).is_err(),
            "token outside the vocabulary"
        );
        assert!(ens.score(&text, &g, &[]).unwrap().is_empty());
        let bad = [0u32, 1];
        let short = feats(1, 0);
        let wrong = TrajectoryInput {
            nodes: &bad,
            features: &short,
        };
        assert!(ens.score(&text, &g, &[wrong]).is_err());
    }

    #[test]
    fn an_ensemble_scores_the_mean_of_its_members_and_survives_packing() {
        let (_dir, g) = graph();
        let tmp = tempfile::tempdir().unwrap();
        let files = [member(tmp.path(), 1), member(tmp.path(), 2)];
        let (paths, fs) = paths_and_features();
        let inputs = inputs(&paths, &fs);
        let tokens = [3u32, 4, 5, 9, 2];
        let scores = |e: &Ensemble| {
            e.score(&e.embed_instruction(&tokens).unwrap(), &g, &inputs)
                .unwrap()
        };
        let alone: Vec<Vec<f32>> = files
            .iter()
            .map(|f| scores(&Ensemble::load(f).unwrap()))
            .collect();
        assert_ne!(alone[0], alone[1], "two seeds, two models");
        let out = tmp.path().join("ens.safetensors");
        let meta = Ensemble::pack(&[&files[0], &files[1]], &out).unwrap();
        assert_eq!(meta.members.len(), 2);
        assert_eq!(meta.members[1].checkpoint.training["seed"], 2);
        let packed = Ensemble::load(&out).unwrap();
        assert_eq!(packed.members().len(), 2);
        for (i, s) in scores(&packed).iter().enumerate() {
            let mean = (alone[0][i] + alone[1][i]) / 2.0;
            assert!((s - mean).abs() < 1e-5, "trajectory {i}: {s} vs {mean}");
        }
        // Packing is deterministic.
        let again = tmp.path().join("again.safetensors");
        Ensemble::pack(&[&files[0], &files[1]], &again).unwrap();
        assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&again).unwrap());
    }

    /// Three members in `dir` and their ensemble, `all.safetensors`.
    fn three_packed(dir: &Path) -> ([std::path::PathBuf; 3], std::path::PathBuf) {
        let files = [member(dir, 1), member(dir, 2), member(dir, 3)];
        let all = dir.join("all.safetensors");
        Ensemble::pack(&[&files[0], &files[1], &files[2]], &all).unwrap();
        (files, all)
    }

    #[test]
    fn an_ensemble_packed_again_with_another_model_keeps_its_members() {
        let (_dir, g) = graph();
        let tmp = tempfile::tempdir().unwrap();
        let (files, all) = three_packed(tmp.path());
        let two = tmp.path().join("two.safetensors");
        Ensemble::pack(&[&files[0], &files[1]], &two).unwrap();
        // A head on the pair stays behind: it was fitted to two members.
        let head = crate::word_match::WordMatch::new(vec![0; 10], [1.0; NUM_FEATURES]).unwrap();
        let with_head = tmp.path().join("head.safetensors");
        Ensemble::save_with_word_match(&two, &head, serde_json::json!({}), &with_head).unwrap();
        let grown = tmp.path().join("grown.safetensors");
        let meta = Ensemble::pack(&[&with_head, &files[2]], &grown).unwrap();
        let shas: Vec<&str> = meta.members.iter().map(|m| m.sha256.as_str()).collect();
        let direct = Ensemble::pack(&[&files[0], &files[1], &files[2]], &all).unwrap();
        let expected: Vec<&str> = direct.members.iter().map(|m| m.sha256.as_str()).collect();
        assert_eq!(shas, expected);
        assert_eq!(meta.members[0].packed_from, files[0].display().to_string());
        assert!(meta.word_match.is_none());
        assert_eq!(
            std::fs::read(&grown).unwrap(),
            std::fs::read(&all).unwrap(),
            "the same members in the same order: the same tensors"
        );
        let loaded = Ensemble::load(&grown).unwrap();
        assert!(loaded.word_match().is_none());
        let (paths, fs) = paths_and_features();
        let inputs = inputs(&paths, &fs);
        let tokens = [3u32, 4, 5];
        let a = Ensemble::load(&all).unwrap();
        assert_eq!(
            loaded
                .score(&loaded.embed_instruction(&tokens).unwrap(), &g, &inputs)
                .unwrap(),
            a.score(&a.embed_instruction(&tokens).unwrap(), &g, &inputs)
                .unwrap()
        );
        // A member twice, once inside an ensemble, is refused by name.
        let e = Ensemble::pack(&[&two, &files[1]], &grown)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("m2.safetensors") && e.contains("member 1"),
            "{e}"
        );
        let e = Ensemble::pack(&[&files[0], &two], &grown)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("two.safetensors (its member 0)") && e.contains("member 0"),
            "{e}"
        );
    }

    #[test]
    fn an_ensemble_past_the_file_limit_is_cut_into_shards_that_load_as_one() {
        let (_dir, g) = graph();
        let tmp = tempfile::tempdir().unwrap();
        let (_, one) = three_packed(tmp.path());
        let (meta, tensors) = read_ensemble(&one).unwrap();
        assert!(meta.shards.is_empty());
        assert!(!std::fs::read_to_string(one.with_extension("json"))
            .unwrap()
            .contains("shards"));
        // A limit one member fits under, two do not: one member per file.
        let member_bytes: usize = tensors
            .iter()
            .filter(|(k, _)| k.starts_with("member0."))
            .map(|(_, t)| t.elem_count() * 4 + 256)
            .sum();
        let cut = tmp.path().join("cut.safetensors");
        let written = write_ensemble(&cut, meta, tensors, member_bytes * 3 / 2).unwrap();
        let names: Vec<&str> = written.shards.iter().map(|s| s.file.as_str()).collect();
        assert_eq!(names, ["cut.shard1.safetensors", "cut.shard2.safetensors"]);
        let loaded = Ensemble::load(&cut).unwrap();
        assert_eq!(loaded.shard_files().len(), 2);
        let (paths, fs) = paths_and_features();
        let inputs = inputs(&paths, &fs);
        let tokens = [3u32, 4, 5];
        let scores = |e: &Ensemble| {
            e.score(&e.embed_instruction(&tokens).unwrap(), &g, &inputs)
                .unwrap()
        };
        assert_eq!(scores(&loaded), scores(&Ensemble::load(&one).unwrap()));
        // Packed again under the real limit, the members are one file, as before the cut.
        let again = tmp.path().join("again.safetensors");
        Ensemble::pack(&[&cut], &again).unwrap();
        assert_eq!(std::fs::read(&again).unwrap(), std::fs::read(&one).unwrap());
        // A shard of another ensemble, a missing one: errors naming it.
        let shard = tmp.path().join("cut.shard2.safetensors");
        let bytes = std::fs::read(&shard).unwrap();
        std::fs::copy(tmp.path().join("cut.shard1.safetensors"), &shard).unwrap();
        let e = Ensemble::load(&cut).unwrap_err().to_string();
        assert!(
            e.contains("cut.shard2.safetensors") && e.contains("sha256"),
            "{e}"
        );
        std::fs::remove_file(&shard).unwrap();
        let e = Ensemble::load(&cut).unwrap_err().to_string();
        assert!(
            e.contains("cut.shard2.safetensors") && e.contains("no such file"),
            "{e}"
        );
        std::fs::write(&shard, bytes).unwrap();
        assert!(Ensemble::load(&cut).is_ok());
    }

    #[test]
    fn a_word_match_head_adds_its_score_and_survives_saving() {
        use crate::word_match::WordMatch;
        use r2r::observation::language::MAX_WORDS;
        use r2r::observation::layered::{LANGUAGE_OFFSET, LAYERED_FEATURE_DIM};
        let (_dir, g) = graph();
        let tmp = tempfile::tempdir().unwrap();
        let files = [member(tmp.path(), 1), member(tmp.path(), 2)];
        let packed = tmp.path().join("ens.safetensors");
        Ensemble::pack(&[&files[0], &files[1]], &packed).unwrap();
        // Token 3 is caption word 5; the second path's last viewpoint shows it.
        let mut map = vec![0u32; 10];
        map[3] = 6;
        let mut goal = [0.0; NUM_FEATURES];
        goal[1] = 2.0;
        let head = WordMatch::new(map, goal).unwrap();
        let out = tmp.path().join("head.safetensors");
        let record = serde_json::json!({"chosen_on": "test"});
        Ensemble::save_with_word_match(&packed, &head, record, &out).unwrap();
        let plain = Ensemble::load(&packed).unwrap();
        let with = Ensemble::load(&out).unwrap();
        assert_eq!(with.word_match(), Some(&head));
        let nodes = [[0u32, 1], [0, 4]];
        let mut shows = vec![0.0f32; LAYERED_FEATURE_DIM];
        shows[LANGUAGE_OFFSET + 7 * MAX_WORDS + 5] = 1.0;
        let f: Vec<Features> = vec![vec![0.0f32; LAYERED_FEATURE_DIM].into(), shows.into()];
        let blank: Vec<Features> = vec![f[0].clone(), f[0].clone()];
        let trajs = [
            TrajectoryInput {
                nodes: &nodes[0],
                features: &blank,
            },
            TrajectoryInput {
                nodes: &nodes[1],
                features: &f,
            },
        ];
        let tokens = [3u32, 4, 5];
        let a = plain
            .score(&plain.embed_instruction(&tokens).unwrap(), &g, &trajs)
            .unwrap();
        let b = with
            .score(&with.embed_instruction(&tokens).unwrap(), &g, &trajs)
            .unwrap();
        assert_eq!(a[0], b[0], "nothing in view, nothing added");
        assert!((b[1] - a[1] - 2.0).abs() < 1e-5, "{} vs {}", b[1], a[1]);
        // Saving again replaces the head; a single model cannot take one.
        let other = head.with_weights([1.0; NUM_FEATURES]).unwrap();
        Ensemble::save_with_word_match(&out, &other, serde_json::json!({}), &out).unwrap();
        assert_eq!(Ensemble::load(&out).unwrap().word_match(), Some(&other));
        let e = Ensemble::save_with_word_match(&files[0], &head, serde_json::json!({}), &out)
            .unwrap_err()
            .to_string();
        assert!(e.contains("single model"), "{e}");
        // The JSON and the tensors must agree on whether there is a head.
        let json = out.with_extension("json");
        let mut meta: EnsembleMeta =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        meta.word_match = None;
        std::fs::write(&json, serde_json::to_string(&meta).unwrap()).unwrap();
        let e = Ensemble::load(&out).unwrap_err().to_string();
        assert!(e.contains("word-match"), "{e}");
        let json = packed.with_extension("json");
        let mut meta: EnsembleMeta =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        meta.word_match = Some(serde_json::json!({}));
        std::fs::write(&json, serde_json::to_string(&meta).unwrap()).unwrap();
        let e = Ensemble::load(&packed).unwrap_err().to_string();
        assert!(e.contains("word-match"), "{e}");
    }

    #[test]
    fn bad_members_and_damaged_ensembles_are_errors_naming_the_file() {
        let tmp = tempfile::tempdir().unwrap();
        let a = member(tmp.path(), 1);
        let out = tmp.path().join("ens.safetensors");
        let e = Ensemble::pack(&[&a, &a], &out).unwrap_err().to_string();
        assert!(
            e.contains("m1.safetensors") && e.contains("member 0"),
            "{e}"
        );
        // A member of another architecture.
        let map = VarMap::new();
        let mut wide = small();
        wide.out_dim = 12;
        CompatModel::init(&wide, &map, 4).unwrap();
        let w = tmp.path().join("wide.safetensors");
        let meta = CheckpointMeta {
            format: FORMAT.into(),
            config: wide,
            training: serde_json::Value::Null,
        };
        save_checkpoint(&map, &meta, &w).unwrap();
        let e = Ensemble::pack(&[&a, &w], &out).unwrap_err().to_string();
        assert!(
            e.contains("wide.safetensors") && e.contains("architecture"),
            "{e}"
        );
        let missing = tmp.path().join("nothing.safetensors");
        let e = Ensemble::pack(&[&a, &missing], &out)
            .unwrap_err()
            .to_string();
        assert!(e.contains("nothing.safetensors"), "{e}");
        // Truncated ensemble weights; a JSON listing more members than the weights hold.
        let b = member(tmp.path(), 2);
        Ensemble::pack(&[&a, &b], &out).unwrap();
        let bytes = std::fs::read(&out).unwrap();
        std::fs::write(&out, &bytes[..bytes.len() / 2]).unwrap();
        let e = Ensemble::load(&out).unwrap_err().to_string();
        assert!(e.contains("ens.safetensors") && !e.contains('\n'), "{e}");
        std::fs::write(&out, &bytes).unwrap();
        let json = out.with_extension("json");
        let mut meta: EnsembleMeta =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let extra = meta.members[0].clone();
        meta.members.push(extra);
        std::fs::write(&json, serde_json::to_string(&meta).unwrap()).unwrap();
        let e = Ensemble::load(&out).unwrap_err().to_string();
        assert!(
            e.contains("ens.safetensors") && e.contains("missing"),
            "{e}"
        );
        // One member fewer in the JSON: the weights hold a tensor nobody takes.
        meta.members.truncate(1);
        std::fs::write(&json, serde_json::to_string(&meta).unwrap()).unwrap();
        let e = Ensemble::load(&out).unwrap_err().to_string();
        assert!(e.contains("member1."), "{e}");
        std::fs::write(&json, "{\"format\": \"something else\"}").unwrap();
        let e = Ensemble::load(&out).unwrap_err().to_string();
        assert!(e.contains("ens.json") && e.contains("format"), "{e}");
    }
}
