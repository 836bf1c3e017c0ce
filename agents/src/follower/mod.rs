//! The follower (ARCHITECTURE.md, "Plug points"): a seq2seq agent in the panoramic action
//! space (a navigable neighbour or STOP), with attention over the words and over the 36
//! view features.
//!
//! - [`net`]: the candle network and its parameters.
//! - [`inputs`]: what the network reads at a step.
//! - Decoding here: [`Follower::greedy_batch`] (many episodes through the network at once),
//!   [`Follower::greedy`], and [`Follower::beam_search`] from any episode state, which is
//!   also the planner's [`Proposer`].
//!
//! Every viewpoint's features reach the network through an observation callback — the
//! visited ones and the imagined ones alike — so whoever calls decides what the agent sees.

pub mod inputs;
pub mod net;

use std::path::Path;

use candle_core::{Device, Tensor};
use r2r::{NavGraph, Node};
use serde::{Deserialize, Serialize};

use crate::error::{AgentError, Result};
use crate::{Candidate, EpisodeState, Observe, Proposer};
use inputs::{candidate_input, check_features, push_candidate_input, push_view_inputs, Layout};
use net::{Encoded, Net, NetConfig, Params, StepInputs};
use r2r::observation::features::Features;

/// The start of an episode, for the greedy decoders.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeStart<'a> {
    /// The scan's graph.
    pub graph: &'a NavGraph,
    /// Token ids of the instruction (cut to the model's `max_tokens`).
    pub instruction: &'a [u32],
    /// The agent's heading at the start.
    pub start_heading: f64,
    /// The start viewpoint.
    pub start: Node,
}

/// Observes viewpoint `path.last()` of episode `index` of a batch, `path` being the walk so
/// far.
pub type BatchObserve<'a> = dyn Fn(usize, &[Node]) -> Features + Sync + 'a;

/// What is stored beside the weights: the architecture and how they were trained.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CheckpointConfig {
    /// The architecture.
    pub net: NetConfig,
    /// The sha256 of `net` as training wrote it ([`net_sha256`]). Some of its settings are
    /// no tensor's shape (`max_tokens`, `max_steps`, ...), so weights load under any value
    /// of them: an edited one is told by this checksum and refused.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub net_sha256: Option<String>,
    /// Training metadata (command line, seed, data checksum, wall time, metrics).
    #[serde(default)]
    pub training: serde_json::Value,
}

impl CheckpointConfig {
    /// The record of a follower of architecture `net` trained as `training` says, with the
    /// checksum of `net`.
    pub fn new(net: NetConfig, training: serde_json::Value) -> Result<Self> {
        let text = serde_json::to_string(&net)
            .map_err(|e| AgentError::Other(format!("cannot write the configuration: {e}")))?;
        // The checksum is of the settings as they will be read back from the file.
        let value: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| AgentError::Other(format!("cannot write the configuration: {e}")))?;
        Ok(CheckpointConfig {
            net,
            net_sha256: Some(net_sha256(&value)),
            training,
        })
    }

    /// The sha256 of the tokenizer the weights were trained with, as the training record
    /// holds it (none in records without one).
    pub fn tokenizer_sha256(&self) -> Vec<String> {
        self.training
            .get("tokenizer_sha256")
            .and_then(|v| v.as_str())
            .map(String::from)
            .into_iter()
            .collect()
    }
}

/// The first 12 hex digits of a sha256, as messages show it.
fn short(sha: &str) -> &str {
    sha.get(..12).unwrap_or(sha)
}

/// The sha256 of a record's `net` object written compactly with its keys in order, so that
/// the same settings always give the same checksum.
pub fn net_sha256(net: &serde_json::Value) -> String {
    r2r::manifest::sha256_bytes(net.to_string().as_bytes())
}

/// A trained follower, ready to decode.
pub struct Follower {
    params: Params,
    net: Net,
}

impl std::fmt::Debug for Follower {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Follower")
            .field("config", self.net.config())
            .finish()
    }
}

/// One walker of a batch decode.
/// A walk being decoded (or rolled out in training): where it has been, its heading, and
/// the candidate input of its last move.
pub(crate) struct Walk<'a> {
    pub(crate) layout: Layout,
    pub(crate) graph: &'a NavGraph,
    pub(crate) path: Vec<Node>,
    pub(crate) heading: f64,
    pub(crate) prev: Vec<f32>,
}

impl<'a> Walk<'a> {
    /// A walk standing at `start` with `heading`, for a network reading `layout`.
    pub(crate) fn new(layout: Layout, graph: &'a NavGraph, start: Node, heading: f64) -> Self {
        Walk {
            layout,
            graph,
            path: vec![start],
            heading,
            prev: vec![0.0; layout.cand_dim()],
        }
    }

    /// The current viewpoint.
    pub(crate) fn node(&self) -> Node {
        // A walk always holds its start.
        self.path.last().copied().unwrap_or(0)
    }

    /// Moves to `next`, a neighbour of the current viewpoint, which was observed as
    /// `features`.
    pub(crate) fn step_to(&mut self, next: Node, features: &[f32]) {
        let node = self.node();
        self.prev = candidate_input(self.layout, self.graph, node, next, features, self.heading);
        self.heading = self.graph.heading(node, next);
        self.path.push(next);
    }
}

/// What holds a [`Walk`] (the walk itself, or a training rollout's walker).
pub(crate) trait HasWalk<'a> {
    /// The walk.
    fn walk_mut(&mut self) -> &mut Walk<'a>;
}

impl<'a> HasWalk<'a> for Walk<'a> {
    fn walk_mut(&mut self) -> &mut Walk<'a> {
        self
    }
}

/// After a decoder step over the walks `active` (row `r` observed as `feats[r]`), moves
/// each by its action `actions[r]` (0, or none of its moves: it stops there) and returns
/// the walks that go on, with the new decoder state `h`, `c` narrowed to their rows.
pub(crate) fn advance<'a, W: HasWalk<'a>>(
    walks: &mut [W],
    active: &[usize],
    actions: &[usize],
    feats: &[Features],
    (state, h, c): (Encoded, Tensor, Tensor),
) -> Result<(Encoded, Vec<usize>)> {
    let mut keep = Vec::with_capacity(active.len());
    let mut still = Vec::with_capacity(active.len());
    for (r, (&i, &a)) in active.iter().zip(actions).enumerate() {
        let w = walks[i].walk_mut();
        let nbs = w.graph.neighbors(w.node());
        if a == 0 || a > nbs.len() {
            continue;
        }
        w.step_to(nbs[a - 1], &feats[r]);
        keep.push(r);
        still.push(i);
    }
    let state = Encoded { h, c, ..state };
    if keep.len() < active.len() && !keep.is_empty() {
        return Ok((state.select(&row_index(&keep)?)?, still));
    }
    Ok((state, still))
}

/// Appends one row of step inputs: the views and candidates of `node` seen with `features`.
pub(crate) fn push_row(
    inputs: &mut StepInputs,
    graph: &NavGraph,
    node: Node,
    heading: f64,
    features: &[f32],
    prev: &[f32],
) {
    let layout = inputs.layout;
    push_view_inputs(layout, features, heading, &mut inputs.views);
    inputs.prev.extend_from_slice(prev);
    let nbs = graph.neighbors(node);
    for &n in nbs {
        push_candidate_input(layout, graph, node, n, features, heading, &mut inputs.cands);
    }
    let pad = inputs.max_cands.saturating_sub(nbs.len()) * layout.cand_dim();
    inputs.cands.extend(std::iter::repeat_n(0.0, pad));
    inputs.counts.push(nbs.len());
}

/// The most likely action of a row of log-probabilities over STOP and `count` candidates
/// (the first one on ties).
pub(crate) fn argmax(row: &[f32], count: usize) -> usize {
    let mut best = 0;
    for (a, &v) in row.iter().enumerate().take(count + 1) {
        if v > row[best] {
            best = a;
        }
    }
    best
}

/// Checks a node index against its graph.
fn check_node(graph: &NavGraph, node: Node) -> Result<()> {
    if (node as usize) < graph.len() {
        Ok(())
    } else {
        Err(AgentError::State(format!(
            "node {node} is not a viewpoint of scan {} ({} viewpoints)",
            graph.scan(),
            graph.len()
        )))
    }
}

/// The rows `rows` as an index tensor.
pub(crate) fn row_index(rows: &[usize]) -> Result<Tensor> {
    let ids: Vec<u32> = rows.iter().map(|&r| r as u32).collect();
    Ok(Tensor::from_vec(ids, rows.len(), &Device::Cpu)?)
}

/// A live hypothesis of the beam search.
#[derive(Clone)]
struct Hyp {
    steps: Vec<Node>,
    node: Node,
    heading: f64,
    prev: Vec<f32>,
    log_prob: f64,
    /// Its row in the state tensors of the last step.
    row: usize,
}

impl Hyp {
    /// Appends the hypothesis's extensions to `next`: STOP (finished), then each move in
    /// neighbour order (finished as cut at `horizon` moves); `row` is its log-probabilities
    /// over STOP and the moves, `r` its row in the step's tensors, `features` its
    /// viewpoint's observation. Returns the STOP candidate.
    #[allow(clippy::too_many_arguments)]
    fn expand(
        &self,
        layout: Layout,
        g: &NavGraph,
        r: usize,
        row: &[f32],
        features: &Features,
        horizon: usize,
        next: &mut Vec<Entry>,
    ) -> Candidate {
        let stop = Candidate {
            steps: self.steps.clone(),
            stops: true,
            log_prob: self.log_prob + f64::from(row[0]),
        };
        next.push(Entry::Done(stop.clone()));
        if self.steps.len() >= horizon {
            return stop;
        }
        for (a, &n) in g.neighbors(self.node).iter().enumerate() {
            let log_prob = self.log_prob + f64::from(row[a + 1]);
            let mut steps = self.steps.clone();
            steps.push(n);
            if steps.len() == horizon {
                next.push(Entry::Done(Candidate {
                    steps,
                    stops: false,
                    log_prob,
                }));
            } else {
                next.push(Entry::Live(Hyp {
                    steps,
                    node: n,
                    heading: g.heading(self.node, n),
                    prev: candidate_input(layout, g, self.node, n, features, self.heading),
                    log_prob,
                    row: r,
                }));
            }
        }
        stop
    }
}

enum Entry {
    Live(Hyp),
    Done(Candidate),
}

impl Entry {
    fn log_prob(&self) -> f64 {
        match self {
            Entry::Live(h) => h.log_prob,
            Entry::Done(c) => c.log_prob,
        }
    }
}

impl Follower {
    /// A follower over trained (or fresh) parameters.
    pub fn new(params: Params) -> Result<Self> {
        let net = params.net(false)?;
        Ok(Follower { params, net })
    }

    /// Loads `weights` (safetensors) and the architecture from the JSON beside it
    /// (`weights` with the extension `json`); checks the vocabulary against `vocab_size`.
    pub fn load(weights: &Path, vocab_size: Option<usize>) -> Result<(Self, CheckpointConfig)> {
        let json = weights.with_extension("json");
        let cfg_err = |msg: String| AgentError::Checkpoint {
            path: json.display().to_string(),
            msg,
        };
        let text = std::fs::read_to_string(&json).map_err(|e| {
            cfg_err(format!(
                "cannot read the configuration: {e}; train one with `vln-bench train agent`"
            ))
        })?;
        let value: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| cfg_err(format!("not a follower configuration: {e}")))?;
        let net_sha = net_sha256(value.get("net").unwrap_or(&serde_json::Value::Null));
        let cfg: CheckpointConfig = serde_json::from_value(value)
            .map_err(|e| cfg_err(format!("not a follower configuration: {e}")))?;
        match &cfg.net_sha256 {
            None => {
                return Err(cfg_err(format!(
                    "has no net_sha256, so its net settings cannot be told from edited ones (a record written before they were checksummed); if they are the ones its weights were trained with, add \"net_sha256\": \"{net_sha}\""
                )))
            }
            Some(recorded) if *recorded != net_sha => {
                return Err(cfg_err(format!(
                    "its net settings are not the ones its weights were trained with (they hash to {}, its net_sha256 is {}): restore them as training wrote them",
                    short(&net_sha),
                    short(recorded)
                )))
            }
            Some(_) => {}
        }
        if let Some(v) = vocab_size {
            if v != cfg.net.vocab_size {
                return Err(cfg_err(format!(
                    "trained with a vocabulary of {} tokens, but the tokenizer has {v}",
                    cfg.net.vocab_size
                )));
            }
        }
        if !weights.is_file() {
            return Err(AgentError::Checkpoint {
                path: weights.display().to_string(),
                msg: "does not exist; train one with `vln-bench train agent`".into(),
            });
        }
        let params = Params::load(cfg.net, weights)?;
        Ok((Self::new(params)?, cfg))
    }

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The architecture.
    pub fn config(&self) -> &NetConfig {
        self.net.config()
    }

    /// The layers of the observations it reads.
    pub fn layout(&self) -> Layout {
        self.config().layout()
    }

    fn tokens<'t>(&self, instruction: &'t [u32]) -> &'t [u32] {
        &instruction[..instruction.len().min(self.config().max_tokens)]
    }

    /// Decodes each episode greedily (the most likely action at every step, at most
    /// `max_steps` moves), all of them through the network together. Returns each walk,
    /// start first.
    pub fn greedy_batch(
        &self,
        episodes: &[EpisodeStart<'_>],
        observe: &BatchObserve<'_>,
    ) -> Result<Vec<Vec<Node>>> {
        for e in episodes {
            check_node(e.graph, e.start)?;
        }
        if episodes.is_empty() {
            return Ok(Vec::new());
        }
        let tokens: Vec<&[u32]> = episodes
            .iter()
            .map(|e| self.tokens(e.instruction))
            .collect();
        let mut state = self.net.encode(&tokens, None)?;
        let mut walks: Vec<Walk<'_>> = episodes
            .iter()
            .map(|e| Walk::new(self.layout(), e.graph, e.start, e.start_heading))
            .collect();
        let mut active: Vec<usize> = (0..episodes.len()).collect();
        for _ in 0..self.config().max_steps {
            if active.is_empty() {
                break;
            }
            let max_cands = active
                .iter()
                .map(|&i| walks[i].graph.neighbors(walks[i].node()).len())
                .max()
                .unwrap_or(0);
            let mut inputs = StepInputs::new(self.layout(), active.len(), max_cands);
            let mut feats = Vec::with_capacity(active.len());
            for &i in &active {
                let w = &walks[i];
                let f = observe(i, &w.path);
                check_features(w.graph, w.node(), &f)?;
                push_row(&mut inputs, w.graph, w.node(), w.heading, &f, &w.prev);
                feats.push(f);
            }
            let (logp, h, c) = self.net.step(&state, &state.h, &state.c, &inputs, None)?;
            let rows = logp.to_vec2::<f32>()?;
            let actions: Vec<usize> = active
                .iter()
                .zip(&rows)
                .map(|(&i, row)| argmax(row, walks[i].graph.neighbors(walks[i].node()).len()))
                .collect();
            (state, active) = advance(&mut walks, &active, &actions, &feats, (state, h, c))?;
        }
        Ok(walks.into_iter().map(|w| w.path).collect())
    }

    /// Greedy decoding of many episodes, `batch` at a time, the batches in parallel.
    pub fn greedy_all(
        &self,
        episodes: &[EpisodeStart<'_>],
        observe: &BatchObserve<'_>,
        batch: usize,
    ) -> Result<Vec<Vec<Node>>> {
        use rayon::prelude::*;
        let batch = batch.max(1);
        let parts: Vec<Result<Vec<Vec<Node>>>> = episodes
            .par_chunks(batch)
            .enumerate()
            .map(|(ci, chunk)| {
                let offset = ci * batch;
                self.greedy_batch(chunk, &|i, p| observe(offset + i, p))
            })
            .collect();
        let mut out = Vec::with_capacity(episodes.len());
        for p in parts {
            out.extend(p?);
        }
        Ok(out)
    }

    /// Greedy decoding of one episode (the same computation as [`Follower::greedy_batch`]
    /// with a batch of one).
    pub fn greedy(&self, episode: &EpisodeStart<'_>, observe: &Observe<'_>) -> Result<Vec<Node>> {
        let mut out = self.greedy_batch(std::slice::from_ref(episode), &|_, p| observe(p))?;
        out.pop()
            .ok_or_else(|| AgentError::Other("no trajectory decoded".into()))
    }

    /// Replays the decoder along `state.visited` (observing every visited viewpoint but the
    /// current one), returning the decoder state, heading and previous-move input at the
    /// current viewpoint.
    fn replay(
        &self,
        state: &EpisodeState<'_>,
        observe: &Observe<'_>,
    ) -> Result<(Encoded, f64, Vec<f32>)> {
        let g = state.graph;
        let visited = state.visited;
        let Some(&_current) = visited.last() else {
            return Err(AgentError::State("the visited path is empty".into()));
        };
        for &n in visited {
            check_node(g, n)?;
        }
        if let Some(w) = visited.windows(2).find(|w| !g.is_adjacent(w[0], w[1])) {
            return Err(AgentError::State(format!(
                "the visited path moves from {} to {}, which are not adjacent in scan {}",
                g.id(w[0]),
                g.id(w[1]),
                g.scan()
            )));
        }
        let mut enc = self.net.encode(&[self.tokens(state.instruction)], None)?;
        let mut heading = state.start_heading;
        let layout = self.layout();
        let mut prev = vec![0.0; layout.cand_dim()];
        for i in 0..visited.len() - 1 {
            let (node, next) = (visited[i], visited[i + 1]);
            let f = observe(&visited[..=i]);
            check_features(g, node, &f)?;
            let mut inputs = StepInputs::new(layout, 1, g.neighbors(node).len());
            push_row(&mut inputs, g, node, heading, &f, &prev);
            let (_, h, c) = self.net.step(&enc, &enc.h, &enc.c, &inputs, None)?;
            enc.h = h;
            enc.c = c;
            prev = candidate_input(layout, g, node, next, &f, heading);
            heading = g.heading(node, next);
        }
        Ok((enc, heading, prev))
    }

    /// Beam search from an episode state: ranked partial trajectories of at most `horizon`
    /// further moves, best (highest log-probability) first, at most `beam` of them.
    ///
    /// Standard beam search in which finished trajectories keep their slots: at each depth
    /// every live hypothesis is extended by STOP (finished, `stops = true`) and by each
    /// move; the `beam` best of the finished and new entries survive; a hypothesis that
    /// reaches `horizon` moves is finished as cut (`stops = false`). It ends when no live
    /// hypothesis survives. With `beam = 1` it is exactly greedy decoding. All live
    /// hypotheses of a depth go through the network as one batch; each one's viewpoint is
    /// observed through `observe` with the path visited ⊕ imagined.
    pub fn beam_search(
        &self,
        state: &EpisodeState<'_>,
        observe: &Observe<'_>,
        horizon: usize,
        beam: usize,
    ) -> Result<Vec<Candidate>> {
        Ok(self.search(state, observe, horizon, beam)?.0)
    }

    /// The beam search, and the "stop now" candidate of its first step.
    fn search(
        &self,
        state: &EpisodeState<'_>,
        observe: &Observe<'_>,
        horizon: usize,
        beam: usize,
    ) -> Result<(Vec<Candidate>, Candidate)> {
        let g = state.graph;
        let beam = beam.max(1);
        let (enc, heading, prev) = self.replay(state, observe)?;
        let current = *state.visited.last().unwrap_or(&0);
        let mut base = enc;
        let mut pool = vec![Entry::Live(Hyp {
            steps: Vec::new(),
            node: current,
            heading,
            prev,
            log_prob: 0.0,
            row: 0,
        })];
        let mut stop_now = None;
        let mut path = state.visited.to_vec();
        loop {
            let live: Vec<&Hyp> = pool
                .iter()
                .filter_map(|e| match e {
                    Entry::Live(h) => Some(h),
                    Entry::Done(_) => None,
                })
                .collect();
            if live.is_empty() {
                break;
            }
            let max_cands = live
                .iter()
                .map(|h| g.neighbors(h.node).len())
                .max()
                .unwrap_or(0);
            let mut inputs = StepInputs::new(self.layout(), live.len(), max_cands);
            let mut feats = Vec::with_capacity(live.len());
            for h in &live {
                path.truncate(state.visited.len());
                path.extend_from_slice(&h.steps);
                let f = observe(&path);
                check_features(g, h.node, &f)?;
                push_row(&mut inputs, g, h.node, h.heading, &f, &h.prev);
                feats.push(f);
            }
            let rows: Vec<usize> = live.iter().map(|h| h.row).collect();
            let st = base.select(&row_index(&rows)?)?;
            let (logp, hs, cs) = self.net.step(&st, &st.h, &st.c, &inputs, None)?;
            let lp = logp.to_vec2::<f32>()?;
            let mut next: Vec<Entry> = Vec::new();
            let mut expansions: Vec<Entry> = Vec::new();
            for e in pool.drain(..) {
                match e {
                    Entry::Done(c) => next.push(Entry::Done(c)),
                    Entry::Live(h) => expansions.push(Entry::Live(h)),
                }
            }
            for (r, e) in expansions.into_iter().enumerate() {
                let Entry::Live(h) = e else { continue };
                let stop = h.expand(self.layout(), g, r, &lp[r], &feats[r], horizon, &mut next);
                if h.steps.is_empty() && stop_now.is_none() {
                    stop_now = Some(stop);
                }
            }
            // Stable: ties keep the order of creation (earlier finished, then by
            // hypothesis and action), so beam 1 breaks ties as greedy decoding does.
            next.sort_by(|a, b| b.log_prob().total_cmp(&a.log_prob()));
            next.truncate(beam);
            pool = next;
            base = Encoded { h: hs, c: cs, ..st };
        }
        let cands: Vec<Candidate> = pool
            .into_iter()
            .filter_map(|e| match e {
                Entry::Done(c) => Some(c),
                Entry::Live(_) => None,
            })
            .collect();
        let stop_now =
            stop_now.ok_or_else(|| AgentError::Other("the beam search made no step".into()))?;
        Ok((cands, stop_now))
    }
}

impl Proposer for Follower {
    /// The beam search's candidates; when "stop now" did not survive it, it replaces the
    /// last one and takes its ranked place (so with `beam = 1` only "stop now" is returned
    /// unless it is the best).
    fn propose(
        &self,
        state: &EpisodeState<'_>,
        observe: &Observe<'_>,
        horizon: usize,
        beam: usize,
    ) -> Result<Vec<Candidate>> {
        let beam = beam.max(1);
        let (mut cands, stop_now) = self.search(state, observe, horizon, beam)?;
        if !cands.iter().any(|c| c.steps.is_empty() && c.stops) {
            cands.truncate(beam - 1);
            // Beam search can prune an entry that is likelier than later survivors (those
            // lose probability as they grow), so "stop now" goes to its ranked place.
            let at = cands.partition_point(|c| c.log_prob >= stop_now.log_prob);
            cands.insert(at, stop_now);
        }
        Ok(cands)
    }
}

#[cfg(test)]
mod tests;
