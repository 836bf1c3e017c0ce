//! `vln-bench agent eval`: run an agent (the follower, or a trivial one) on a split, score it
//! with the exact R2R metrics and optionally write its trajectories in the leaderboard
//! format.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use agents::follower::EpisodeStart;
use agents::tokenizer::InstructionTokenizer;
use agents::trajectory::to_prediction;
use agents::{trivial, EpisodeState, Features, Follower};
use anyhow::{bail, Context, Result};
use r2r::connectivity::load_graphs;
use r2r::metrics::{collapse, score, EpisodeMetrics, Summary};
use r2r::observation::features::view_features;
use r2r::observation::pano::{Frusta, PanoSize, SemanticPano};
use r2r::observation::store::GroundTruth;
use r2r::submission::write_predictions;
use r2r::{DataDir, Dataset, NavGraph, Node, Split};
use rayon::prelude::*;

use super::Globals;
use crate::report::{print_summary, write_per_episode, Format};
use crate::timing::Timer;

/// Subcommands of `vln-bench agent`.
#[derive(Debug, clap::Subcommand)]
pub enum AgentCommand {
    /// Run an agent on a split and score it with the R2R metrics
    Eval(EvalArgs),
}

/// Which agent walks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AgentKind {
    /// The trained follower (models/follower.safetensors)
    Follower,
    /// Stops at the start
    Stop,
    /// A random walk of 3-6 moves (seeded per episode)
    Random,
    /// The shortest path to the goal (an oracle: it reads the goal)
    Shortest,
}

/// How the follower decodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Decode {
    /// The most likely action at every step (episodes batched through the network)
    Greedy,
    /// Beam search over whole episodes; the most likely finished trajectory is taken
    Beam,
}

/// What the agent observes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ObsKind {
    /// The ground-truth semantic panoramas
    Gt,
    /// Blank panoramas everywhere (the ablation: what the agent does without seeing)
    Blank,
}

impl ObsKind {
    /// The name in logs and metadata.
    pub fn name(self) -> &'static str {
        match self {
            ObsKind::Gt => "gt",
            ObsKind::Blank => "blank",
        }
    }
}

/// Arguments of `vln-bench agent eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// The split: train, val_seen, val_unseen, or test (no metrics; needs --submit)
    #[arg(long)]
    split: String,
    /// The agent
    #[arg(long, value_enum)]
    agent: AgentKind,
    /// How the follower decodes
    #[arg(long, value_enum, default_value = "greedy")]
    decode: Decode,
    /// Beam width of --decode beam
    #[arg(long, default_value_t = 5)]
    beam: usize,
    /// What the follower observes
    #[arg(long, value_enum, default_value = "gt")]
    obs: ObsKind,
    /// Write the trajectories in the leaderboard format
    #[arg(long, value_name = "FILE")]
    submit: Option<PathBuf>,
    /// Print the summary as one JSON object with the keys of `vln-bench eval`
    #[arg(long)]
    json: bool,
    /// Also write one CSV row of metrics per episode
    #[arg(long, value_name = "OUT.csv")]
    per_episode: Option<PathBuf>,
    /// Only the first N episodes of the split (file order)
    #[arg(long, value_name = "N")]
    limit: Option<usize>,
    /// The follower's weights (its configuration is the .json beside them)
    #[arg(long, default_value = "models/follower.safetensors")]
    model: PathBuf,
    /// The instruction tokenizer
    #[arg(long, default_value = "models/tokenizer.json")]
    tokenizer: PathBuf,
    /// Seed of the random agent (episode i walks with seed + i)
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Episodes per batch of greedy decoding
    #[arg(long, default_value_t = 64)]
    batch: usize,
}

/// Keeps candle's elementwise operations on the calling thread unless `CANDLE_NUM_THREADS`
/// says otherwise (matrix products stay parallel: they go through rayon).
///
/// candle's CPU pool for elementwise operations spins while it waits for its workers. The
/// follower's tensors are small, and on a busy 2-core machine the spinning cost a training
/// run 4-5x its wall time (measured: 61 s → 11 s for the same 10 batches, identical
/// weights). Must run before the first tensor operation, while no other thread reads the
/// environment.
pub fn keep_candle_elementwise_serial() {
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        std::env::set_var("CANDLE_NUM_THREADS", "1");
    }
}

/// The features of a blank panorama, computed through the same function as every other
/// observation source.
pub fn blank_features() -> Features {
    let size = PanoSize::DEFAULT;
    Features::from(view_features(
        &SemanticPano::blank(size),
        &Frusta::new(size),
    ))
}

/// The observations of an agent: ground truth per viewpoint, or one blank panorama.
pub enum Observations {
    /// Ground-truth features of every viewpoint.
    Gt(Box<GroundTruth>),
    /// The same blank features everywhere.
    Blank(Features),
}

impl Observations {
    /// Builds (or reads from `$VLN_BENCH_CACHE`) what `kind` needs.
    pub fn load(data: &DataDir, kind: ObsKind) -> Result<Self> {
        Ok(match kind {
            ObsKind::Gt => Observations::Gt(Box::new(GroundTruth::load_default(data)?)),
            ObsKind::Blank => Observations::Blank(blank_features()),
        })
    }

    /// The features of `node` of `graph` (empty when the ground truth lacks it, which the
    /// agent reports as an error naming the viewpoint).
    pub fn features(&self, graph: &NavGraph, node: Node) -> Features {
        match self {
            Observations::Gt(gt) => gt
                .features(graph.scan(), node)
                .map(Features::from)
                .unwrap_or_else(|| Features::from(Vec::new())),
            Observations::Blank(f) => Arc::clone(f),
        }
    }
}

/// Loads the tokenizer and the follower, checking that they fit together.
pub fn load_follower(
    model: &Path,
    tokenizer: &Path,
) -> Result<(
    InstructionTokenizer,
    Follower,
    agents::follower::CheckpointConfig,
)> {
    let tok = InstructionTokenizer::load(tokenizer)?;
    let (follower, cfg) = Follower::load(model, Some(tok.vocab_size()))?;
    Ok((tok, follower, cfg))
}

/// One episode of the split, resolved against its graph.
struct Ep<'a> {
    instr_id: String,
    graph: &'a NavGraph,
    heading: f64,
    start: Node,
    gold: Vec<Node>,
    text: &'a str,
}

/// The graph of an episode's scan and its gold path as nodes.
pub(crate) fn gold_path<'a>(
    graphs: &'a BTreeMap<String, NavGraph>,
    e: &r2r::Episode<'_>,
) -> Result<(&'a NavGraph, Vec<r2r::Node>)> {
    let scan = &e.path.scan;
    let graph = graphs
        .get(scan)
        .with_context(|| format!("no graph for scan {scan}"))?;
    let gold = e
        .path
        .path
        .iter()
        .map(|v| {
            graph.node(v).with_context(|| {
                format!(
                    "path {} names viewpoint {v}, which is not in scan {scan}",
                    e.path.path_id
                )
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((graph, gold))
}

/// The episodes of a split (the first `limit`), with their start (and gold) as nodes.
fn episodes<'a>(
    dataset: &'a Dataset,
    graphs: &'a BTreeMap<String, NavGraph>,
    limit: Option<usize>,
) -> Result<Vec<Ep<'a>>> {
    dataset
        .episodes()
        .take(limit.unwrap_or(usize::MAX))
        .map(|e| {
            let (graph, gold) = gold_path(graphs, &e)?;
            let start = *gold
                .first()
                .with_context(|| format!("path {} has no viewpoints", e.path.path_id))?;
            Ok(Ep {
                instr_id: e.instr_id(),
                graph,
                heading: e.path.heading,
                start,
                gold,
                text: e.instruction(),
            })
        })
        .collect()
}

pub fn run(g: &Globals, cmd: AgentCommand) -> Result<()> {
    match cmd {
        AgentCommand::Eval(args) => eval(g, args),
    }
}

fn eval(g: &Globals, args: EvalArgs) -> Result<()> {
    keep_candle_elementwise_serial();
    let mut timer = Timer::new(g.timing);
    let split: Split = args.split.parse()?;
    if !split.has_gold() {
        if args.submit.is_none() {
            bail!("the test split has no gold paths, so it cannot be scored here; pass --submit FILE to write a leaderboard submission");
        }
        if args.agent == AgentKind::Shortest {
            bail!("the shortest-path agent needs the goal, which the test split does not have");
        }
    }
    if args.decode == Decode::Beam && args.beam == 0 {
        bail!("--beam must be at least 1");
    }
    let data = g.data()?;
    let dataset = Dataset::load(&data, split)?;
    let graphs = load_graphs(&data, &dataset.scans())?;
    let eps = episodes(&dataset, &graphs, args.limit)?;
    timer.phase("load split and graphs");

    let walks: Vec<Vec<Node>> = match args.agent {
        AgentKind::Stop => eps.iter().map(|e| trivial::stop(e.start)).collect(),
        AgentKind::Random => eps
            .iter()
            .enumerate()
            .map(|(i, e)| trivial::random_walk(e.graph, e.start, args.seed.wrapping_add(i as u64)))
            .collect(),
        AgentKind::Shortest => eps
            .iter()
            .map(|e| trivial::shortest(e.graph, e.start, *e.gold.last().unwrap_or(&e.start)))
            .collect(),
        AgentKind::Follower => {
            let (tok, follower, _) = load_follower(&args.model, &args.tokenizer)?;
            let max_tokens = follower.config().max_tokens;
            let tokens: Vec<Vec<u32>> = eps
                .iter()
                .map(|e| tok.encode(e.text, max_tokens))
                .collect::<Result<_, _>>()?;
            timer.phase("load follower and tokenize");
            let obs = Observations::load(&data, args.obs)?;
            timer.phase(&format!("observations ({})", args.obs.name()));
            let walks = match args.decode {
                Decode::Greedy => {
                    let starts: Vec<EpisodeStart<'_>> = eps
                        .iter()
                        .zip(&tokens)
                        .map(|(e, t)| EpisodeStart {
                            graph: e.graph,
                            instruction: t,
                            start_heading: e.heading,
                            start: e.start,
                        })
                        .collect();
                    follower.greedy_all(
                        &starts,
                        &|i, path: &[Node]| match (eps.get(i), path.last()) {
                            (Some(e), Some(&n)) => obs.features(e.graph, n),
                            _ => Features::from(Vec::new()),
                        },
                        args.batch,
                    )?
                }
                Decode::Beam => eps
                    .par_iter()
                    .zip(&tokens)
                    .map(|(e, t)| -> Result<Vec<Node>> {
                        let visited = [e.start];
                        let state = EpisodeState {
                            graph: e.graph,
                            instruction: t,
                            start_heading: e.heading,
                            visited: &visited,
                        };
                        let observe = |path: &[Node]| match path.last() {
                            Some(&n) => obs.features(e.graph, n),
                            None => Features::from(Vec::new()),
                        };
                        let cands = follower.beam_search(
                            &state,
                            &observe,
                            follower.config().max_steps,
                            args.beam,
                        )?;
                        let mut walk = vec![e.start];
                        if let Some(best) = cands.first() {
                            walk.extend_from_slice(&best.steps);
                        }
                        Ok(walk)
                    })
                    .collect::<Result<_>>()?,
            };
            timer.phase(&format!(
                "decode {} episodes ({})",
                eps.len(),
                match args.decode {
                    Decode::Greedy => "greedy".to_string(),
                    Decode::Beam => format!("beam {}", args.beam),
                }
            ));
            walks
        }
    };

    if let Some(path) = &args.submit {
        let predictions: Vec<_> = eps
            .iter()
            .zip(&walks)
            .map(|(e, w)| to_prediction(e.instr_id.clone(), e.graph, w, e.heading))
            .collect();
        write_predictions(path, &predictions)?;
        timer.phase("write submission");
    }
    if !split.has_gold() {
        if let Some(path) = &args.submit {
            eprintln!(
                "wrote {} trajectories of the test split to {}; submit it to the R2R leaderboard",
                walks.len(),
                path.display()
            );
        }
        timer.total();
        return Ok(());
    }
    let scored: Vec<(String, EpisodeMetrics)> = eps
        .par_iter()
        .zip(&walks)
        .map(|(e, w)| {
            (
                e.instr_id.clone(),
                score(e.graph, &e.gold, &collapse(w.iter().copied())),
            )
        })
        .collect();
    let summary = Summary::of(scored.iter().map(|(_, m)| m));
    timer.phase("score");
    if let Some(path) = &args.per_episode {
        write_per_episode(path, scored.iter().map(|(id, m)| (id.clone(), m)))?;
    }
    let label = match args.agent {
        AgentKind::Follower => format!(
            "follower {} obs {} on {split}",
            match args.decode {
                Decode::Greedy => "greedy".to_string(),
                Decode::Beam => format!("beam {}", args.beam),
            },
            args.obs.name()
        ),
        AgentKind::Stop => format!("stop on {split}"),
        AgentKind::Random => format!("random walk on {split}"),
        AgentKind::Shortest => format!("shortest path on {split}"),
    };
    let format = if args.json { Format::Json } else { Format::Md };
    print_summary(&label, &summary, format)?;
    timer.total();
    Ok(())
}
