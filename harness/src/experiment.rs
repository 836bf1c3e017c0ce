//! Everything a planning run needs, loaded once, and the runner of one cell (an observation
//! source and a plan horizon) over a list of episodes, resumable through its journal.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use compat_model::Scorer;
use r2r::episode_file::{SplitArg, SplitSource};
use r2r::observation::store::{GroundTruth, ObsSettings};
use r2r::{DataDir, Dataset, Episode, NavGraph};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use worldmodel::{GuidanceOnly, WorldModel};

use crate::agent_eval::{follower_walks, Decoding};
use crate::models::Models;
use crate::planner::sources::registry::{Needs, SourceParts};
use crate::planner::sources::{ObservationSource, SHOWN_WORDS};
use crate::planner::{
    memo, plan_episode, MemoSource, Phase, PhaseClock, PlanSettings, SourceKind, Timed,
};
use crate::progress::episodes as progress;
use crate::runs::journal::Journal;
use crate::runs::record::EpisodeRecord;
use crate::runs::shard::Shard;
pub use crate::runs::summarize;

/// Bump when a change makes earlier journals incomparable.
pub const RUN_FORMAT_VERSION: u32 = 3;

/// The default beam width of the follower's proposals. Chosen on val_seen by the mean SR of
/// gt, repeated and blank at 1 and 3 plan steps, at [`DEFAULT_FOLLOWER_WEIGHT`]: wider beams
/// pay once the compatibility model weighs more. A wider beam costs time (each look-ahead
/// decision imagines and scores more candidates); `--beam 8` is the quicker setting. See
/// `docs/decisions/beam-width.md`.
pub const DEFAULT_BEAM: usize = 12;

/// R2R's usual move limit.
pub const MAX_MOVES: usize = 15;

/// The default weight of the follower's log-probability in the planner's ranking. Without it
/// a one-step look-ahead ranks single moves by the compatibility model alone and falls far
/// below the greedy follower. Chosen on val_seen by the mean SR of gt, repeated and blank at
/// 1 and 3 plan steps, for the shipped ensemble; see `docs/decisions/follower-weight.md`.
pub const DEFAULT_FOLLOWER_WEIGHT: f64 = 2.0;

/// The planner's default search for a horizon of `plan_steps`.
pub fn default_plan(plan_steps: usize) -> PlanSettings {
    PlanSettings {
        plan_steps,
        beam: DEFAULT_BEAM,
        max_moves: MAX_MOVES,
        follower_weight: DEFAULT_FOLLOWER_WEIGHT,
    }
}

/// What determines a run's results: a journal written with another config is not resumed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    /// Journal format version.
    pub version: u32,
    /// The episodes: a split's name, or an episode file's path and sha256 (so that a run
    /// over an edited file is not resumed).
    pub split: SplitSource,
    /// The sha256 of a built-in split's file in the data directory the run read (an
    /// episode file's is in `split`): a run is not resumed, nor merged, over other data.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split_sha256: Option<String>,
    /// The observation source of unvisited viewpoints: a shipped one, or none when a plug-in
    /// stands in (named in `plug_ins`).
    pub obs: Option<SourceKind>,
    /// The planner's search.
    pub plan: PlanSettings,
    /// Which part of the split.
    pub shard: Shard,
    /// Only the first this many episodes of the split (`--limit`, taken before sharding):
    /// shards of differently limited runs are not parts of one run.
    #[serde(default)]
    pub limit: Option<usize>,
    /// The ground-truth observation settings.
    pub observations: ObsSettings,
    /// The share of a predicted view's words the agents are shown (`SHOWN_WORDS`), for the
    /// sources that predict views only: a journal planned with another share is refused.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shown_words: Option<f32>,
    /// sha256 of every model file used.
    pub models: BTreeMap<String, String>,
    /// The plug-ins that stood in for a shipped part, by the names they were given.
    #[serde(default, skip_serializing_if = "PlugInNames::is_empty")]
    pub plug_ins: PlugInNames,
}

/// The names of the plug-ins of a run (a Python scorer or observation source, say), so that
/// its journal records them and is resumed only with the same ones.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlugInNames {
    /// The observation source's name, in place of `obs`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// The scorer's name, in place of the shipped compatibility ensemble.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scorer: Option<String>,
}

impl PlugInNames {
    /// Whether the run used the shipped parts only.
    pub fn is_empty(&self) -> bool {
        self.source.is_none() && self.scorer.is_none()
    }
}

/// Parts from outside the shipped models that a cell runs with in place of the shipped ones:
/// an observation source (for the config's `plug_ins.source`) and a scorer.
#[derive(Clone, Copy, Default)]
pub struct PlugIns<'a> {
    /// The observation source of unvisited viewpoints.
    pub source: Option<&'a dyn ObservationSource>,
    /// The scorer of candidates.
    pub scorer: Option<&'a dyn Scorer>,
    /// Asked before each episode whether to go on (an interrupt from Python, say): an
    /// error stops the run there, with every finished episode in the journal.
    pub proceed: Option<&'a (dyn Fn() -> Result<()> + Sync)>,
}

impl RunConfig {
    /// Checks that `data` holds the episodes the run was planned on: for a built-in split,
    /// the split file it read (an episode file is checked as it loads).
    pub fn check_data(&self, data: &DataDir, dir: &Path) -> Result<()> {
        let now = split_file_sha256(data, &self.split)?;
        if self.split_sha256.is_some() && now != self.split_sha256 {
            bail!(
                "{} was planned on a {} file other than {} (its split_sha256 differs)",
                dir.display(),
                self.split,
                split_file_name(data, &self.split)
            );
        }
        Ok(())
    }
}

/// The sha256 of a built-in split's file in `data` (`None` for an episode file, whose
/// checksum its source holds).
pub fn split_file_sha256(data: &DataDir, split: &SplitSource) -> Result<Option<String>> {
    match split {
        SplitSource::Split(s) => {
            let file = data.split_file(s.name());
            let sha = r2r::manifest::sha256_file(&file)
                .with_context(|| format!("cannot read {}", file.display()))?;
            Ok(Some(sha))
        }
        SplitSource::File(_) => Ok(None),
    }
}

/// The file a split is read from, for messages.
fn split_file_name(data: &DataDir, split: &SplitSource) -> String {
    match split {
        SplitSource::Split(s) => data.split_file(s.name()).display().to_string(),
        SplitSource::File(f) => f.path.display().to_string(),
    }
}

/// The data, ground truth and models of a split, loaded once for any number of cells.
pub struct Experiment {
    /// The split's instructions.
    pub dataset: Dataset,
    /// Graphs of the split's scans.
    pub graphs: BTreeMap<String, NavGraph>,
    /// Ground-truth panoramas and features of every viewpoint.
    pub truth: GroundTruth,
    /// Tokenizer, follower, scorer and (when loaded) world model.
    pub models: Models,
    /// The sha256 of the split's file, for a built-in split ([`RunConfig::split_sha256`]).
    pub split_sha256: Option<String>,
}

impl Experiment {
    /// Loads the split, the ground truth and the models in `models_dir` (the world model only
    /// when `world_model`).
    pub fn load(
        data: &DataDir,
        split: &SplitArg,
        models_dir: &Path,
        world_model: bool,
    ) -> Result<Self> {
        let (dataset, graphs) = split.load(data)?;
        let split_sha256 = split_file_sha256(data, &dataset.source())?;
        let truth = GroundTruth::load_default(data)?;
        let models = Models::load(models_dir, world_model)?;
        Ok(Experiment {
            dataset,
            graphs,
            truth,
            models,
            split_sha256,
        })
    }

    /// The episodes of `shard` among the first `limit` of the split, in split order, so
    /// that the shards of a limited run together are exactly the unsharded run.
    pub fn episodes(&self, shard: Shard, limit: Option<usize>) -> Vec<Episode<'_>> {
        crate::runs::shard::select(&self.dataset, shard, limit)
    }

    /// The config of a planning cell.
    pub fn config(&self, obs: SourceKind, plan: PlanSettings, shard: Shard) -> RunConfig {
        self.config_with(Some(obs), PlugInNames::default(), plan, shard)
    }

    /// The config of a planning cell that may use plug-ins: `obs` is the shipped source, or
    /// none when `plug_ins` names the source.
    pub fn config_with(
        &self,
        obs: Option<SourceKind>,
        plug_ins: PlugInNames,
        plan: PlanSettings,
        shard: Shard,
    ) -> RunConfig {
        let world = obs.is_some_and(SourceKind::needs_world_model);
        RunConfig {
            version: RUN_FORMAT_VERSION,
            split: self.dataset.source(),
            split_sha256: self.split_sha256.clone(),
            obs,
            plan,
            shard,
            limit: None,
            observations: self.truth.settings(),
            shown_words: world.then_some(SHOWN_WORDS),
            models: self.models.fingerprints(world),
            plug_ins,
        }
    }

    /// Plans one episode with the experiment's models and `source` (`gold`: whether the
    /// split has gold paths to score against).
    pub fn plan(
        &self,
        ep: &Episode<'_>,
        source: &dyn ObservationSource,
        plan: PlanSettings,
        gold: bool,
    ) -> Result<EpisodeRecord> {
        let scorer = self.models.scorer();
        self.plan_timed(ep, source, scorer, plan, gold, &PhaseClock::default())
    }

    /// [`plan`](Self::plan) with `scorer`, its phases added to `clock`.
    fn plan_timed(
        &self,
        ep: &Episode<'_>,
        source: &dyn ObservationSource,
        scorer: &dyn Scorer,
        plan: PlanSettings,
        gold: bool,
        clock: &PhaseClock,
    ) -> Result<EpisodeRecord> {
        let graph = self
            .graphs
            .get(&ep.path.scan)
            .with_context(|| format!("no graph for scan {}", ep.path.scan))?;
        let tokens = self.models.tokens(ep.instruction())?;
        clock.time(Phase::Episode, || {
            plan_episode(
                ep,
                graph,
                &tokens,
                &self.truth,
                &Timed::new(self.models.proposer(), clock),
                &Timed::new(scorer, clock),
                &Timed::new(source, clock),
                plan,
                gold,
            )
        })
    }

    /// Plans every episode of `episodes` not yet in the journal at `dir`, appending each as
    /// it finishes, and returns the records of all of `episodes` in their order. The
    /// episodes planned now add their phases to `clock`.
    pub fn run_cell(
        &self,
        config: &RunConfig,
        episodes: &[Episode<'_>],
        dir: &Path,
        label: &str,
        clock: &PhaseClock,
    ) -> Result<Vec<EpisodeRecord>> {
        self.run_cell_with(config, episodes, dir, label, clock, PlugIns::default())
    }

    /// [`run_cell`](Self::run_cell) with `plug_ins` in place of the shipped parts the config
    /// names them for. An error of a plug-in stops the run; the episodes finished by then
    /// are in the journal, and a rerun resumes after them.
    pub fn run_cell_with(
        &self,
        config: &RunConfig,
        episodes: &[Episode<'_>],
        dir: &Path,
        label: &str,
        clock: &PhaseClock,
        plug_ins: PlugIns<'_>,
    ) -> Result<Vec<EpisodeRecord>> {
        let shipped;
        let source: &dyn ObservationSource = match (config.obs, plug_ins.source) {
            (Some(kind), None) => {
                shipped = self.source(kind, &self.truth)?;
                shipped.as_ref()
            }
            (None, Some(source)) if config.plug_ins.source.is_some() => source,
            _ => bail!(
                "a run needs exactly one observation source: a shipped one (obs) or a named plug-in"
            ),
        };
        let scorer = match (plug_ins.scorer, &config.plug_ins.scorer) {
            (Some(scorer), Some(_)) => scorer,
            (None, None) => self.models.scorer(),
            _ => bail!("a plug-in scorer needs its name in the run config, and a name its scorer"),
        };
        let journal = Journal::open(dir, config)?;
        let source = MemoSource::new(source, memo::CAPACITY);
        let todo: Vec<&Episode<'_>> = episodes
            .iter()
            .filter(|e| !journal.is_done(&e.instr_id()))
            .collect();
        let bar = progress(episodes.len(), episodes.len() - todo.len(), label);
        let gold = config.split.has_gold();
        let new: Vec<EpisodeRecord> = todo
            .par_iter()
            .map(|ep| -> Result<EpisodeRecord> {
                if let Some(proceed) = plug_ins.proceed {
                    proceed()?;
                }
                let record = self.plan_timed(ep, &source, scorer, config.plan, gold, clock)?;
                journal.append(&record)?;
                bar.inc(1);
                Ok(record)
            })
            .collect::<Result<_>>()?;
        bar.finish_and_clear();
        let mut all: BTreeMap<String, EpisodeRecord> = journal.done().clone();
        all.extend(new.into_iter().map(|r| (r.instr_id.clone(), r)));
        episodes
            .iter()
            .map(|e| {
                let id = e.instr_id();
                all.remove(&id)
                    .with_context(|| format!("episode {id} is missing from {}", dir.display()))
            })
            .collect()
    }

    /// The follower without look-ahead, on the same episodes: greedy decoding, and beam
    /// search (width `beam`) executing its best complete candidate. Observations are the
    /// ground truth of the viewpoints decoded through, as for any agent.
    pub fn baselines(
        &self,
        episodes: &[Episode<'_>],
        beam: usize,
    ) -> Result<Vec<(String, Vec<EpisodeRecord>)>> {
        let gold = self.dataset.split.has_gold();
        let follower = self.models.follower();
        let prepared = episodes
            .iter()
            .map(|e| -> Result<_> {
                let graph = self
                    .graphs
                    .get(&e.path.scan)
                    .with_context(|| format!("no graph for scan {}", e.path.scan))?;
                let start = e
                    .path
                    .start()
                    .and_then(|v| graph.node(v))
                    .with_context(|| format!("episode {} starts outside its scan", e.instr_id()))?;
                Ok((graph, start, self.models.tokens(e.instruction())?))
            })
            .collect::<Result<Vec<_>>>()?;
        let features =
            |graph: &NavGraph, path: &[r2r::Node]| -> r2r::observation::features::Features {
                path.last()
                    .and_then(|&n| self.truth.layered_features(graph.scan(), n))
                    .map(r2r::observation::features::Features::from)
                    .unwrap_or_else(|| r2r::observation::features::Features::from(Vec::new()))
            };
        let starts: Vec<agents::EpisodeStart<'_>> = episodes
            .iter()
            .zip(&prepared)
            .map(|(e, (graph, start, tokens))| agents::EpisodeStart {
                graph,
                instruction: tokens,
                start_heading: e.path.heading,
                start: *start,
            })
            .collect();
        let observe = |i: usize, path: &[r2r::Node]| match prepared.get(i) {
            Some((graph, _, _)) => features(graph, path),
            None => r2r::observation::features::Features::from(Vec::new()),
        };
        let bar = progress(episodes.len(), 0, "greedy");
        let greedy = follower_walks(
            follower,
            &starts,
            &observe,
            Decoding::Greedy { batch: 64 },
            MAX_MOVES,
            &|| {},
        )?;
        bar.finish_and_clear();
        let bar = progress(episodes.len(), 0, &format!("beam {beam}"));
        let beamed = follower_walks(
            follower,
            &starts,
            &observe,
            Decoding::Beam(beam),
            MAX_MOVES,
            &|| bar.inc(1),
        )?;
        bar.finish_and_clear();
        let records = |walks: &[Vec<r2r::Node>]| -> Vec<EpisodeRecord> {
            episodes
                .iter()
                .zip(walks)
                .zip(&prepared)
                .map(|((e, w), (graph, _, _))| {
                    crate::planner::episode::finish(e, graph, w, Vec::new(), gold)
                })
                .collect()
        };
        Ok(vec![
            ("greedy".to_string(), records(&greedy)),
            (format!("beam{beam}"), records(&beamed)),
        ])
    }

    /// The observation source `kind` over `truth` (the experiment's own, or — for the
    /// no-leak test — one with the unvisited viewpoints replaced), with the world model its
    /// needs ask for.
    pub fn source<'a>(
        &'a self,
        kind: SourceKind,
        truth: &'a GroundTruth,
    ) -> Result<Box<dyn ObservationSource + 'a>> {
        let world_model: Option<&dyn WorldModel> = match kind.needs() {
            Needs::GuidanceOnly => Some(&GuidanceOnly),
            Needs::ShippedWorldModel => Some(self.models.world_model()?),
            Needs::Nothing | Needs::FutureGroundTruth => None,
        };
        kind.build(SourceParts { truth, world_model })
    }
}

/// The default run directory of a cell: `runs/<split>/<obs>-h<steps>`, or for an episode
/// file `runs/<file stem>-<sha256 prefix>/…`; `obs` is the source's name (a registered one's
/// `SourceKind::name`, or a plug-in's).
pub fn default_dir(split: &SplitSource, obs: &str, plan_steps: usize, shard: Shard) -> PathBuf {
    let mut name = format!("{obs}-h{plan_steps}");
    if shard != Shard::ALL {
        name.push_str(&format!("-shard{}of{}", shard.index + 1, shard.count));
    }
    let episodes = match split {
        SplitSource::Split(split) => split.name().to_string(),
        // The file's name and the start of its checksum: two files of one name stay apart.
        SplitSource::File(file) => format!(
            "{}-{}",
            file.path
                .file_stem()
                .map_or("episodes".into(), |s| s.to_string_lossy()),
            file.sha256.get(..8).unwrap_or(&file.sha256)
        ),
    };
    PathBuf::from("runs").join(episodes).join(name)
}

/// Seconds since `start`, for wall-time reports.
pub fn seconds(start: Instant) -> f64 {
    start.elapsed().as_secs_f64()
}
