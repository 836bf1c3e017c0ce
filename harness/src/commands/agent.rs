//! `vln-bench agent eval`: run an agent (the follower, or a trivial one) on a split, score it
//! with the exact R2R metrics and optionally write its trajectories in the leaderboard
//! format.

use std::path::PathBuf;

use agents::follower::EpisodeStart;
use agents::trajectory::to_prediction;
use agents::trivial;
use anyhow::{bail, Result};
use harness::agent_eval::{
    eval_episodes, fixed_observations, follower_walks, keep_candle_elementwise_serial,
    load_follower, score_walks, Decoding, EvalEpisode,
};
use harness::report::{print_summary, write_per_episode};
use harness::timing::Timer;
use r2r::metrics::Summary;
use r2r::observation::features::Features;
use r2r::observation::fixed::ObservationKind;
use r2r::submission::write_predictions;
use r2r::{DataDir, Node};

use super::args::{
    at_least_one, count_in, observation_kind, AnySplit, Globals, Limit, MetricsJson, Tokenizer,
    MAX_BEAM,
};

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

/// Arguments of `vln-bench agent eval`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("split", |a| a.help("The episodes: train, val_seen, val_unseen, test (no metrics; needs --submit), or an R2R-format episode file (a file named like a split is given with a directory: ./train)")))]
pub struct EvalArgs {
    #[command(flatten)]
    split: AnySplit,
    /// The agent
    #[arg(long, value_enum)]
    agent: AgentKind,
    /// How the follower decodes
    #[arg(long, value_enum, default_value = "greedy")]
    decode: Decode,
    /// Beam width of --decode beam (1 to 64)
    #[arg(long, default_value_t = 5, value_parser = count_in(1, MAX_BEAM))]
    beam: usize,
    /// What the follower observes
    #[arg(long, default_value = "gt", value_parser = observation_kind())]
    obs: ObservationKind,
    /// Write the trajectories in the leaderboard format
    #[arg(long, value_name = "FILE")]
    submit: Option<PathBuf>,
    #[command(flatten)]
    json: MetricsJson,
    /// Also write one CSV row of metrics per episode
    #[arg(long, value_name = "OUT.csv")]
    per_episode: Option<PathBuf>,
    #[command(flatten)]
    limit: Limit,
    /// The follower's weights (its configuration is the .json beside them)
    #[arg(long, default_value = "models/follower.safetensors")]
    model: PathBuf,
    #[command(flatten)]
    tokenizer: Tokenizer,
    /// Seed of the random agent (episode i walks with seed + i)
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Episodes per batch of greedy decoding
    #[arg(long, default_value_t = 64, value_parser = at_least_one())]
    batch: usize,
}

impl EvalArgs {
    /// How the follower decodes, as the library takes it.
    fn decoding(&self) -> Decoding {
        match self.decode {
            Decode::Greedy => Decoding::Greedy { batch: self.batch },
            Decode::Beam => Decoding::Beam(self.beam),
        }
    }

    /// The decoding as logs and labels name it.
    fn decode_name(&self) -> String {
        match self.decode {
            Decode::Greedy => "greedy".to_string(),
            Decode::Beam => format!("beam {}", self.beam),
        }
    }

    /// The label of the summary row.
    fn label(&self, split: &str) -> String {
        match self.agent {
            AgentKind::Follower => format!(
                "follower {} obs {} on {split}",
                self.decode_name(),
                self.obs.name()
            ),
            AgentKind::Stop => format!("stop on {split}"),
            AgentKind::Random => format!("random walk on {split}"),
            AgentKind::Shortest => format!("shortest path on {split}"),
        }
    }
}

pub fn run(g: &Globals, cmd: AgentCommand) -> Result<()> {
    match cmd {
        AgentCommand::Eval(args) => eval(g, args),
    }
}

fn eval(g: &Globals, args: EvalArgs) -> Result<()> {
    keep_candle_elementwise_serial();
    let mut timer = Timer::new(g.timing);
    let has_gold = args.split.split.has_gold();
    if !has_gold {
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
    let (dataset, graphs) = args.split.split.load(&data)?;
    let split = dataset.label();
    let eps = eval_episodes(&dataset, &graphs, args.limit.limit)?;
    timer.phase("load split and graphs");
    let walks = walks(&args, &data, &graphs, &eps, &mut timer)?;

    if let Some(path) = &args.submit {
        let predictions: Vec<_> = eps
            .iter()
            .zip(&walks)
            .map(|(e, w)| to_prediction(e.instr_id.clone(), e.graph, w, e.heading))
            .collect();
        write_predictions(path, &predictions)?;
        timer.phase("write submission");
    }
    if !has_gold {
        if let Some(path) = &args.submit {
            eprintln!(
                "wrote {} trajectories of the test split to {}; submit it to the R2R leaderboard",
                walks.len(),
                path.display()
            );
        }
        return Ok(());
    }
    let scored = score_walks(&eps, &walks);
    let summary = Summary::of(scored.iter().map(|(_, m)| m));
    timer.phase("score");
    if let Some(path) = &args.per_episode {
        write_per_episode(path, scored.iter().map(|(id, m)| (id.clone(), m)))?;
    }
    print_summary(&args.label(&split), &summary, args.json.format())?;
    Ok(())
}

/// Every episode's walk by the chosen agent.
fn walks(
    args: &EvalArgs,
    data: &DataDir,
    graphs: &std::collections::BTreeMap<String, r2r::NavGraph>,
    eps: &[EvalEpisode<'_>],
    timer: &mut Timer,
) -> Result<Vec<Vec<Node>>> {
    Ok(match args.agent {
        AgentKind::Stop => eps.iter().map(|e| trivial::stop(e.start)).collect(),
        AgentKind::Random => eps
            .iter()
            .enumerate()
            .map(|(i, e)| trivial::random(e.graph, e.start, args.seed.wrapping_add(i as u64)))
            .collect(),
        AgentKind::Shortest => eps
            .iter()
            .map(|e| trivial::shortest(e.graph, e.start, *e.gold.last().unwrap_or(&e.start)))
            .collect(),
        AgentKind::Follower => {
            let (tok, follower, _) = load_follower(&args.model, &args.tokenizer.tokenizer)?;
            let max_tokens = follower.config().max_tokens;
            let tokens: Vec<Vec<u32>> = eps
                .iter()
                .map(|e| tok.encode(e.text, max_tokens))
                .collect::<Result<_, _>>()?;
            timer.phase("load follower and tokenize");
            let obs = fixed_observations(data, args.obs, graphs)?;
            timer.phase(&format!("observations ({})", args.obs.name()));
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
            let observe = |i: usize, path: &[Node]| match (eps.get(i), path.last()) {
                (Some(e), Some(&n)) => obs.get(e.graph.scan(), n),
                _ => Features::from(Vec::new()),
            };
            let walks = follower_walks(
                &follower,
                &starts,
                &observe,
                args.decoding(),
                follower.config().max_steps,
                &|| {},
            )?;
            timer.phase(&format!(
                "decode {} episodes ({})",
                eps.len(),
                args.decode_name()
            ));
            walks
        }
    })
}
