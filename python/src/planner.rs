//! `vln_bench.Experiment`: the paper's look-ahead planner from Python, writing the same
//! journal as `vln-bench run`, with Python objects as plug points for the scorer and the
//! observation source; `vln_bench.CompatScorer`, the shipped compatibility ensemble as such
//! an object.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use compat_model::{CompatError, Scorer, TextEmbedding, TrajectoryInput};
use numpy::ndarray::Array2;
use numpy::{PyArray2, PyArrayMethods};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyList, PyString};
use r2r::episode_file::SplitArg;
use r2r::observation::features::Features;
use r2r::observation::layered::{is_feature_len, LAYERED_FEATURE_DIM};
use r2r::{NavGraph, Node};

use harness::experiment::{
    default_dir, Experiment as Core, PlugInNames, PlugIns, RunConfig, DEFAULT_BEAM,
    DEFAULT_FOLLOWER_WEIGHT, MAX_MOVES,
};
use harness::models::Models;
use harness::planner::sources::registry::SOURCES;
use harness::planner::sources::{Imagined, ObservationSource, Visited};
use harness::planner::{PhaseClock, PlanSettings, SourceKind};
use harness::runs::shard::Shard;

use crate::convert::{to_py, value_error};
use crate::errors::{to_py as error, Raised};

/// The experiment whose graphs a candidate's viewpoints belong to.
type Graphs = Arc<Core>;

/// One candidate future the planner asks a scorer about: the visited viewpoints, then the
/// candidate's, with the observation features at each.
#[pyclass(module = "vln_bench", name = "Candidate", frozen)]
pub struct Candidate {
    graphs: Graphs,
    scan: String,
    nodes: Vec<Node>,
    features: Vec<Features>,
}

impl Candidate {
    fn graph(&self) -> PyResult<&NavGraph> {
        self.graphs
            .graphs
            .get(&self.scan)
            .ok_or_else(|| value_error(format!("no graph for scan {}", self.scan)))
    }
}

#[pymethods]
impl Candidate {
    /// The scan.
    #[getter]
    fn scan(&self) -> &str {
        &self.scan
    }

    /// The viewpoints: those visited (start first), then the candidate's moves.
    #[getter]
    fn viewpoints(&self) -> PyResult<Vec<String>> {
        let g = self.graph()?;
        Ok(self.nodes.iter().map(|&n| g.id(n).to_string()).collect())
    }

    /// The features at each viewpoint, shape (len, FEATURE_DIM), float32: real ones where
    /// visited, the observation source's elsewhere (a structure-only source's rows are
    /// zero past the structure block).
    #[getter]
    fn features<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let mut flat = Vec::with_capacity(self.features.len() * LAYERED_FEATURE_DIM);
        for f in &self.features {
            flat.extend_from_slice(f);
            flat.resize(
                flat.len() + LAYERED_FEATURE_DIM.saturating_sub(f.len()),
                0.0,
            );
        }
        let a = Array2::from_shape_vec((self.features.len(), LAYERED_FEATURE_DIM), flat)
            .map_err(|e| value_error(format!("features of the wrong size: {e}")))?;
        Ok(PyArray2::from_owned_array(py, a))
    }

    fn __len__(&self) -> usize {
        self.nodes.len()
    }

    fn __repr__(&self) -> String {
        format!("Candidate(scan={:?}, len={})", self.scan, self.nodes.len())
    }
}

/// A Python object with `score(instruction, candidates) -> list[float]` as the planner's
/// scorer.
struct PyScorer {
    object: Py<PyAny>,
    graphs: Graphs,
    raised: Arc<Raised>,
}

impl Scorer for PyScorer {
    fn embed_instruction(&self, _: &[u32]) -> Result<TextEmbedding, CompatError> {
        Err(CompatError::Input(
            "a Python scorer reads the instruction's text, not its tokens".into(),
        ))
    }

    fn embed_text(&self, text: &str, _: &[u32]) -> Result<TextEmbedding, CompatError> {
        Ok(TextEmbedding::of_text(text))
    }

    fn score(
        &self,
        text: &TextEmbedding,
        graph: &NavGraph,
        trajectories: &[TrajectoryInput<'_>],
    ) -> Result<Vec<f32>, CompatError> {
        let instruction = text.text().unwrap_or_default();
        Python::attach(|py| -> PyResult<Vec<f32>> {
            let candidates = trajectories
                .iter()
                .map(|t| Candidate {
                    graphs: Arc::clone(&self.graphs),
                    scan: graph.scan().to_string(),
                    nodes: t.nodes.to_vec(),
                    features: t.features.to_vec(),
                })
                .collect::<Vec<_>>();
            let list = PyList::new(py, candidates)?;
            let out = self.object.call_method1(py, "score", (instruction, list))?;
            let scores: Vec<f64> = out.extract(py).map_err(|_| {
                PyTypeError::new_err("score() must return a sequence of floats, one per candidate")
            })?;
            if scores.len() != trajectories.len() {
                return Err(value_error(format!(
                    "score() returned {} scores for {} candidates",
                    scores.len(),
                    trajectories.len()
                )));
            }
            Ok(scores.into_iter().map(|s| s as f32).collect())
        })
        .map_err(|e| CompatError::Input(self.raised.keep("the Python scorer", e).to_string()))
    }
}

/// A Python object with `observe(scan, visited, target[, imagined]) -> features` as the
/// observation source of unvisited viewpoints.
struct PySource {
    object: Py<PyAny>,
    with_path: bool,
    raised: Arc<Raised>,
}

impl ObservationSource for PySource {
    fn imagine(
        &self,
        visited: &Visited<'_>,
        imagined: &[Node],
        _: &dyn Fn(usize) -> anyhow::Result<Imagined>,
    ) -> anyhow::Result<Imagined> {
        let graph = visited.graph();
        let ids = |nodes: &[Node]| -> Vec<String> {
            nodes.iter().map(|&n| graph.id(n).to_string()).collect()
        };
        let target = harness::planner::target(imagined)?;
        let before = ids(imagined.get(..imagined.len() - 1).unwrap_or(&[]));
        Python::attach(|py| -> PyResult<Features> {
            let args = (visited.scan(), ids(visited.nodes()), graph.id(target));
            let out = if self.with_path {
                let (s, v, t) = args;
                self.object.call_method1(py, "observe", (s, v, t, before))?
            } else {
                self.object.call_method1(py, "observe", args)?
            };
            features_of(out.bind(py))
        })
        .map_err(|e| self.raised.keep("the Python observation source", e))
        .map(|features| Imagined {
            features,
            prediction: None,
        })
    }
}

/// Features returned by Python: a numpy array or sequence of `FEATURE_DIM` numbers (all
/// layers) or of the structure block alone, in any shape.
fn features_of(v: &Bound<'_, PyAny>) -> PyResult<Features> {
    let values: Vec<f32> = if let Ok(a) = v.cast::<numpy::PyArrayDyn<f32>>() {
        a.readonly()
            .as_slice()
            .map(<[f32]>::to_vec)
            .unwrap_or_else(|_| a.readonly().as_array().iter().copied().collect())
    } else if let Ok(a) = v.cast::<numpy::PyArrayDyn<f64>>() {
        a.readonly().as_array().iter().map(|&x| x as f32).collect()
    } else if v.hasattr("tolist")? {
        flatten(&v.call_method0("tolist")?)?
    } else {
        flatten(v)?
    };
    if !is_feature_len(values.len()) {
        return Err(value_error(format!(
            "observe() returned {} numbers; expected {LAYERED_FEATURE_DIM} (every layer, \
             vln_bench.FEATURE_DIM) or {} (the structure block alone)",
            values.len(),
            r2r::observation::features::FEATURE_DIM
        )));
    }
    if values.iter().any(|x| !x.is_finite()) {
        return Err(value_error(
            "observe() returned a number that is not finite",
        ));
    }
    Ok(Features::from(values))
}

fn flatten(v: &Bound<'_, PyAny>) -> PyResult<Vec<f32>> {
    if let Ok(x) = v.extract::<f32>() {
        return Ok(vec![x]);
    }
    if v.is_instance_of::<PyString>() {
        return Err(PyTypeError::new_err("observe() must return numbers"));
    }
    let mut out = Vec::new();
    for item in v
        .try_iter()
        .map_err(|_| PyTypeError::new_err("observe() must return an array of numbers"))?
    {
        out.extend(flatten(&item?)?);
    }
    Ok(out)
}

/// The name a plug-in is recorded under: its `name` attribute, else its class name.
fn plug_in_name(object: &Bound<'_, PyAny>) -> PyResult<String> {
    let name = match object.getattr("name") {
        Ok(n) if n.is_instance_of::<PyString>() => n.extract::<String>()?,
        _ => object.get_type().name()?.to_string(),
    };
    Ok(name)
}

/// How many positional parameters `observe` takes beyond `self` (3, or 4 with the path).
fn wants_path(object: &Bound<'_, PyAny>) -> PyResult<bool> {
    let observe = object.getattr("observe").map_err(|_| {
        PyTypeError::new_err("an observation source needs a method observe(scan, visited, target)")
    })?;
    let inspect = object.py().import("inspect")?;
    let params = inspect
        .call_method1("signature", (observe,))?
        .getattr("parameters")?
        .len()?;
    Ok(params >= 4)
}

/// The registered sources' names, as a sentence lists them ("a, b or c").
fn source_names() -> String {
    let names: Vec<&str> = SOURCES.iter().map(|s| s.name()).collect();
    match names.split_last() {
        Some((last, [])) => last.to_string(),
        Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
        None => String::new(),
    }
}

/// The look-ahead planner over a split, as `vln-bench run` runs it.
#[pyclass(module = "vln_bench", name = "Experiment", frozen)]
pub struct Experiment {
    core: Arc<Core>,
    obs: Option<SourceKind>,
    plan: PlanSettings,
    scorer: Option<(String, Py<PyAny>)>,
    source: Option<(String, Py<PyAny>, bool)>,
}

#[pymethods]
impl Experiment {
    /// Loads the split's episodes, the observations and the models.
    ///
    /// `obs` is a shipped source (`"gt"`, `"pathdreamer"`, `"guidance"`, `"repeated"`,
    /// `"blank"`; `"pathdreamer"` unless `source` is given); `source` an object with
    /// `observe(scan, visited, target[, imagined])` returning the features of the target
    /// (`imagined`: the candidate's unvisited viewpoints before it); `scorer` an object
    /// with `score(instruction, candidates)` returning one float per candidate.
    #[new]
    #[pyo3(signature = (split = None, obs = None, plan_steps = 3, beam = DEFAULT_BEAM, follower_weight = DEFAULT_FOLLOWER_WEIGHT, scorer = None, source = None, models_dir = None, data_dir = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        split: Option<&Bound<'_, PyAny>>,
        obs: Option<&str>,
        plan_steps: usize,
        beam: usize,
        follower_weight: f64,
        scorer: Option<&Bound<'_, PyAny>>,
        source: Option<&Bound<'_, PyAny>>,
        models_dir: Option<PathBuf>,
        data_dir: Option<PathBuf>,
    ) -> PyResult<Self> {
        let split = match split {
            None => "val_unseen".to_string(),
            Some(s) if s.is_instance_of::<PyString>() => s.extract()?,
            Some(s) => crate::convert::path(s, "split")?.display().to_string(),
        };
        if !(1..=5).contains(&plan_steps) {
            return Err(value_error(format!(
                "plan_steps {plan_steps}: expected 1 to 5"
            )));
        }
        if !(1..=64).contains(&beam) {
            return Err(value_error(format!("beam {beam}: expected 1 to 64")));
        }
        if !(follower_weight.is_finite() && follower_weight >= 0.0) {
            return Err(value_error(format!(
                "follower_weight {follower_weight}: expected a finite number ≥ 0"
            )));
        }
        let obs = match (obs, source) {
            (Some(_), Some(_)) => {
                return Err(value_error(
                    "give obs (a shipped source) or source, not both",
                ))
            }
            (_, Some(_)) => None,
            (name, None) => {
                let name = name.unwrap_or("pathdreamer");
                Some(
                    <SourceKind as clap::ValueEnum>::from_str(name, true).map_err(|_| {
                        value_error(format!(
                            "unknown observation source {name:?} (expected {})",
                            source_names()
                        ))
                    })?,
                )
            }
        };
        let scorer = scorer
            .map(|s| -> PyResult<_> {
                if !s.hasattr("score")? {
                    return Err(PyTypeError::new_err(
                        "a scorer needs a method score(instruction, candidates)",
                    ));
                }
                Ok((plug_in_name(s)?, s.clone().unbind()))
            })
            .transpose()?;
        let source = source
            .map(|s| -> PyResult<_> {
                let path = wants_path(s)?;
                Ok((plug_in_name(s)?, s.clone().unbind(), path))
            })
            .transpose()?;
        let models = crate::models_dir(models_dir)?;
        let world = obs.is_some_and(SourceKind::needs_world_model);
        let core = py
            .detach(|| -> anyhow::Result<Core> {
                let data = harness::fetch::data_dir_or_fetch(data_dir.as_deref())?;
                let split: SplitArg = split.parse()?;
                Core::load(&data, &split, &models, world)
            })
            .map_err(error)?;
        Ok(Experiment {
            core: Arc::new(core),
            obs,
            plan: PlanSettings {
                plan_steps,
                beam,
                max_moves: MAX_MOVES,
                follower_weight,
            },
            scorer,
            source,
        })
    }

    /// How many instructions the split holds.
    #[getter]
    fn episodes(&self) -> usize {
        self.core.dataset.num_instructions()
    }

    /// Plans the episodes (the first `limit`; `shard` "I/N" takes every N-th R2R path),
    /// appending each to `out`'s journal as it finishes (default
    /// `runs/<split>/<source>-h<steps>`, as `vln-bench run`); a rerun resumes. Returns the
    /// summary (`vln-bench run --json`'s keys); an exception of a plug-in stops the run
    /// and is raised as it was, with every finished episode kept.
    #[pyo3(signature = (limit = None, out = None, shard = None))]
    fn run<'py>(
        &self,
        py: Python<'py>,
        limit: Option<usize>,
        out: Option<PathBuf>,
        shard: Option<&str>,
    ) -> PyResult<Bound<'py, PyAny>> {
        if limit == Some(0) {
            return Err(value_error("limit 0: expected at least 1 episode"));
        }
        let shard: Shard = shard
            .unwrap_or("1/1")
            .parse()
            .map_err(|e| value_error(format!("shard: {e}")))?;
        let names = PlugInNames {
            source: self.source.as_ref().map(|(n, _, _)| n.clone()),
            scorer: self.scorer.as_ref().map(|(n, _)| n.clone()),
        };
        let config = RunConfig {
            limit,
            ..self
                .core
                .config_with(self.obs, names.clone(), self.plan, shard)
        };
        let mut label = match (&self.obs, &names.source) {
            (Some(kind), _) => kind.name().to_string(),
            (None, Some(n)) => format!("py-{}", path_safe(n)),
            (None, None) => "source".to_string(),
        };
        if let Some(s) = &names.scorer {
            label.push_str(&format!("-scorer-{}", path_safe(s)));
        }
        let dir =
            out.unwrap_or_else(|| default_dir(&config.split, &label, self.plan.plan_steps, shard));
        let raised = Arc::new(Raised::default());
        let scorer = self.scorer.as_ref().map(|(_, o)| PyScorer {
            object: o.clone_ref(py),
            graphs: Arc::clone(&self.core),
            raised: Arc::clone(&raised),
        });
        let source = self.source.as_ref().map(|(_, o, path)| PySource {
            object: o.clone_ref(py),
            with_path: *path,
            raised: Arc::clone(&raised),
        });
        let core = Arc::clone(&self.core);
        let title = format!("{label} h={}", self.plan.plan_steps);
        let stop = AtomicBool::new(false);
        let plan = || -> anyhow::Result<r2r::metrics::Summary> {
            let episodes = core.episodes(shard, limit);
            if episodes.is_empty() {
                anyhow::bail!(
                    "shard {shard} selects none of the episodes of {}",
                    core.dataset.describe()
                );
            }
            let proceed = || -> anyhow::Result<()> {
                if stop.load(Ordering::Relaxed) {
                    anyhow::bail!("interrupted");
                }
                Ok(())
            };
            let plug_ins = PlugIns {
                source: source.as_ref().map(|s| s as &dyn ObservationSource),
                scorer: scorer.as_ref().map(|s| s as &dyn Scorer),
                proceed: Some(&proceed),
            };
            let records = core.run_cell_with(
                &config,
                &episodes,
                &dir,
                &title,
                &PhaseClock::default(),
                plug_ins,
            )?;
            harness::runs::write_summary(&dir, &config.split, &records)
        };
        // The run goes on in another thread while this one, Python's, looks for Ctrl-C (its
        // signal handlers run only here): an interrupt stops the run between episodes.
        let result = py.detach(|| {
            std::thread::scope(|scope| {
                let running = scope.spawn(plan);
                while !running.is_finished() {
                    if let Err(e) = Python::attach(|py| py.check_signals()) {
                        let _ = raised.keep("the run", e);
                        stop.store(true, Ordering::Relaxed);
                    }
                    std::thread::sleep(std::time::Duration::from_millis(50));
                }
                running
                    .join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("the run panicked")))
            })
        });
        match result {
            Ok(summary) => {
                let v = serde_json::to_value(summary).map_err(|e| value_error(e.to_string()))?;
                to_py(py, &v)
            }
            Err(e) => Err(raised.take().unwrap_or_else(|| error(e))),
        }
    }

    fn __repr__(&self) -> String {
        format!(
            "Experiment({}, obs={}, plan_steps={})",
            self.core.dataset.describe(),
            self.source
                .as_ref()
                .map(|(n, _, _)| n.clone())
                .or_else(|| self.obs.map(|k| k.name().to_string()))
                .unwrap_or_default(),
            self.plan.plan_steps
        )
    }
}

/// A name as a folder name: letters, digits, `-` and `_`, the rest `-`.
fn path_safe(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '-'
            }
        })
        .collect()
}

/// The shipped compatibility ensemble as a Python scorer: `score(instruction, candidates)`
/// gives exactly the scores the planner's own scorer gives.
#[pyclass(module = "vln_bench", name = "CompatScorer", frozen)]
pub struct CompatScorer {
    models: Arc<Models>,
}

#[pymethods]
impl CompatScorer {
    /// Loads the tokenizer and the ensemble from `models_dir` (default as `WorldModel.load`).
    #[new]
    #[pyo3(signature = (models_dir = None))]
    fn new(py: Python<'_>, models_dir: Option<PathBuf>) -> PyResult<Self> {
        let dir = crate::models_dir(models_dir)?;
        let models = py.detach(|| Models::load(&dir, false)).map_err(error)?;
        Ok(CompatScorer {
            models: Arc::new(models),
        })
    }

    /// One score per candidate (higher: more compatible with the instruction).
    fn score(
        &self,
        py: Python<'_>,
        instruction: &str,
        candidates: Vec<PyRef<'_, Candidate>>,
    ) -> PyResult<Vec<f64>> {
        let Some(first) = candidates.first() else {
            return Ok(Vec::new());
        };
        let graph = first.graph()?;
        if let Some(c) = candidates.iter().find(|c| c.scan != first.scan) {
            return Err(value_error(format!(
                "candidates of one call must share a scan ({} and {})",
                first.scan, c.scan
            )));
        }
        let inputs: Vec<TrajectoryInput<'_>> = candidates
            .iter()
            .map(|c| TrajectoryInput {
                nodes: &c.nodes,
                features: &c.features,
            })
            .collect();
        let models = &self.models;
        let scores = py
            .detach(|| -> anyhow::Result<Vec<f32>> {
                let tokens = models.tokens(instruction)?;
                let scorer = models.scorer();
                let text = scorer.embed_text(instruction, &tokens)?;
                Ok(scorer.score(&text, graph, &inputs)?)
            })
            .map_err(error)?;
        Ok(scores.into_iter().map(f64::from).collect())
    }

    fn __repr__(&self) -> String {
        "CompatScorer()".to_string()
    }
}
