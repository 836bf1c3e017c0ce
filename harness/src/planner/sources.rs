//! Where the observations of unvisited viewpoints come from: the [`ObservationSource`]
//! trait, what a source may know ([`Visited`]), the world-model sources' machinery
//! ([`WorldModelSource`]), one decision's observations ([`DecisionObservations`]), and the
//! shipped sources of `--obs`, one file each, listed in [`registry`].

pub mod blank;
pub mod gt;
pub mod guidance;
pub mod pathdreamer;
pub mod registry;
pub mod repeated;
#[cfg(test)]
pub mod start_pano;

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use anyhow::{anyhow, Result};
use r2r::observation::features::view_features;
use r2r::observation::features::Features;
use r2r::observation::language::MAX_WORDS;
use r2r::observation::layered::{features_with_structure, Language, Observation};
use r2r::observation::pano::SemanticPano;
use r2r::observation::store::GroundTruth;
use r2r::{NavGraph, Node};
use worldmodel::language::metrics::decode_share;
use worldmodel::language::{dense, VIEW_BAGS};
use worldmodel::{Guidance, PointCloud, Prediction, WorldModel};

/// What the planner may know of an episode at a decision: the real observations of the
/// viewpoints visited so far, and nothing else of the ground truth.
pub struct Visited<'a> {
    scan: &'a str,
    graph: &'a NavGraph,
    nodes: &'a [Node],
    truth: &'a GroundTruth,
    /// The point cloud of the visited viewpoints, built by the first candidate that needs
    /// it: a decision's candidates all start from the same one.
    cloud: Mutex<Option<PointCloud>>,
}

impl<'a> Visited<'a> {
    /// The visited viewpoints of `scan` (start first, current last).
    pub fn new(
        scan: &'a str,
        graph: &'a NavGraph,
        nodes: &'a [Node],
        truth: &'a GroundTruth,
    ) -> Self {
        Visited {
            scan,
            graph,
            nodes,
            truth,
            cloud: Mutex::new(None),
        }
    }

    /// The scan.
    pub fn scan(&self) -> &'a str {
        self.scan
    }

    /// The navigation graph.
    pub fn graph(&self) -> &'a NavGraph {
        self.graph
    }

    /// The visited viewpoints.
    pub fn nodes(&self) -> &'a [Node] {
        self.nodes
    }

    /// Whether `node` has been visited.
    pub fn contains(&self, node: Node) -> bool {
        self.nodes.contains(&node)
    }

    /// The real panorama of a visited viewpoint; an error for one not visited, so that no
    /// source can read ahead by accident.
    pub fn pano(&self, node: Node) -> Result<&'a SemanticPano> {
        if !self.contains(node) {
            return Err(anyhow!(
                "viewpoint {} has not been visited",
                self.graph.id(node)
            ));
        }
        self.truth
            .pano(self.scan, node)
            .ok_or_else(|| anyhow!("no panorama for {} in {}", self.graph.id(node), self.scan))
    }

    /// The real features of a visited viewpoint, every layer.
    pub fn features(&self, node: Node) -> Result<Features> {
        self.pano(node)?;
        self.truth
            .layered_features(self.scan, node)
            .map(Features::from)
            .ok_or_else(|| anyhow!("no features for {} in {}", self.graph.id(node), self.scan))
    }

    /// The real language layer (dense caption words per view) of a visited viewpoint.
    pub fn language(&self, node: Node) -> Result<Vec<f32>> {
        self.pano(node)?;
        self.truth
            .words(self.scan, node)
            .map(|w| dense(&w))
            .ok_or_else(|| anyhow!("no captions for {} in {}", self.graph.id(node), self.scan))
    }

    /// The point cloud of the visited viewpoints' real panoramas and captions (each
    /// viewpoint once, in the order first visited). It is built once per decision and cloned
    /// for each candidate (a clone shares its points).
    pub fn cloud(&self) -> Result<PointCloud> {
        let mut slot = self
            .cloud
            .lock()
            .map_err(|_| anyhow!("the visited point cloud is poisoned"))?;
        if let Some(cloud) = slot.as_ref() {
            return Ok(cloud.clone());
        }
        let mut cloud = PointCloud::new(self.truth.settings().size);
        let mut seen = Vec::new();
        for &n in self.nodes {
            if !seen.contains(&n) {
                let language: Arc<[f32]> = Arc::from(self.language(n)?);
                cloud.add_observed_with(self.graph.position(n), self.pano(n)?, Some(language));
                seen.push(n);
            }
        }
        *slot = Some(cloud.clone());
        Ok(cloud)
    }
}

/// What a source imagined at the end of a candidate's unvisited steps.
#[derive(Clone)]
pub struct Imagined {
    /// The observation features.
    pub features: Features,
    /// The prediction (panorama and language layer), for sources whose later predictions
    /// build on it.
    pub prediction: Option<Arc<Prediction>>,
}

/// A source of observations for unvisited viewpoints.
pub trait ObservationSource: Sync {
    /// The observation at the end of `imagined` (unvisited viewpoints following the visited
    /// ones, the last one observed). `earlier(k)` gives what was imagined at the end of
    /// `imagined[..k]`, for sources that build on their own predictions.
    fn imagine(
        &self,
        visited: &Visited<'_>,
        imagined: &[Node],
        earlier: &dyn Fn(usize) -> Result<Imagined>,
    ) -> Result<Imagined>;
}

/// The viewpoint a source is asked to observe: the last of the candidate's imagined ones.
pub fn target(imagined: &[Node]) -> Result<Node> {
    imagined
        .last()
        .copied()
        .ok_or_else(|| anyhow!("nothing to imagine"))
}

/// The share of a predicted view's expected word count that the agents are shown of it,
/// its most likely words first, under both world-model sources (`pathdreamer` and
/// `guidance` read predictions the same way, so that they differ only in the generators):
/// a word the view does not hold matches the instruction as readily as one it does. At 1
/// the agents would see a predicted view decoded as the language metrics decode it.
///
/// The share belongs to the View Generator it was chosen with: chosen on val_seen for the
/// shipped one, by the mean SR of Pathdreamer and re-projection only at 1 and 3 plan steps.
/// See `docs/decisions/shown-words.md`.
pub const SHOWN_WORDS: f32 = 0.7;

/// A world model's prediction from the real panoramas (and captions) of the visited
/// viewpoints and its own earlier predictions along the candidate: both stages when the
/// model has a language stage, the structure alone otherwise. With Pathdreamer this is the
/// `pathdreamer` source, with [`worldmodel::GuidanceOnly`] the `guidance` one.
pub struct WorldModelSource<'a> {
    /// The world model.
    pub model: &'a dyn WorldModel,
    /// The frustum tables of the panorama size, for the features of predictions.
    pub truth: &'a GroundTruth,
}

impl ObservationSource for WorldModelSource<'_> {
    fn imagine(
        &self,
        visited: &Visited<'_>,
        imagined: &[Node],
        earlier: &dyn Fn(usize) -> Result<Imagined>,
    ) -> Result<Imagined> {
        let graph = visited.graph();
        let target = target(imagined)?;
        let mut cloud = visited.cloud()?;
        for (k, &n) in imagined.iter().enumerate().take(imagined.len() - 1) {
            if let Some(p) = earlier(k + 1)?.prediction {
                add_prediction(&mut cloud, graph.position(n), &p);
            }
        }
        let guidance = cloud.guidance(graph.position(target));
        let prediction = predict_one(self.model, guidance)?;
        Ok(Imagined {
            features: prediction_features(&prediction, self.truth),
            prediction: Some(Arc::new(prediction)),
        })
    }
}

/// The model's prediction from one guidance.
fn predict_one(model: &dyn WorldModel, guidance: Guidance) -> Result<Prediction> {
    model
        .imagine(std::slice::from_ref(&guidance))?
        .into_iter()
        .next()
        .ok_or_else(|| anyhow!("the world model returned no prediction"))
}

/// A prediction into the point cloud at `position`, for the later steps of a candidate: the
/// soft panorama, and its language layer when the model predicts one.
fn add_prediction(cloud: &mut PointCloud, position: [f64; 3], p: &Prediction) {
    let language = (p.language.len() == VIEW_BAGS).then(|| Arc::from(p.language.as_slice()));
    cloud.add_predicted_with(position, &p.structure, language);
}

/// The features the agents and the scorer see of a prediction.
///
/// They were trained on ground truth: one-hot panoramas and 0/1 caption bags. So they see
/// the most likely panorama and each view's predicted bag decoded to words (its most likely
/// words, [`SHOWN_WORDS`] of as many as it expects); the soft prediction goes into the point
/// cloud for later steps. Features of the soft panorama (each class's expected coverage)
/// plan worse on val_seen: the agents never saw such spread-out coverage
/// (`docs/decisions/planner-argmax-panorama.md`). Detections are not predicted: that block
/// stays blank.
pub fn prediction_features(prediction: &Prediction, truth: &GroundTruth) -> Features {
    let structure = view_features(&prediction.structure.argmax(), truth.frusta());
    let features = if prediction.language.len() == VIEW_BAGS {
        let mut hard = vec![0.0f32; VIEW_BAGS];
        for (ix, w) in shown_words(&prediction.language) {
            if let Some(slot) = hard.get_mut(ix * MAX_WORDS + usize::from(w)) {
                *slot = 1.0;
            }
        }
        let obs = Observation {
            language: Language::Probs(&hard),
            ..Observation::BLANK
        };
        features_with_structure(&structure, &obs)
    } else {
        structure
    };
    Features::from(features)
}

/// The words the agents are shown of a predicted language layer: (view, word) pairs, each
/// view's most likely words, [`SHOWN_WORDS`] of as many as its bag expects.
pub fn shown_words(language: &[f32]) -> Vec<(usize, r2r::observation::language::WordId)> {
    language
        .chunks_exact(MAX_WORDS)
        .enumerate()
        .flat_map(|(ix, bag)| {
            decode_share(bag, SHOWN_WORDS)
                .into_iter()
                .map(move |w| (ix, w))
        })
        .collect()
}

/// What a world model imagines at one viewpoint of [`imagine_along`].
#[derive(Clone)]
pub struct Imagination {
    /// What the point cloud re-projects there: the context's structure and language.
    pub guidance: Guidance,
    /// The model's prediction (both stages; an empty language layer for a structure-only
    /// model).
    pub prediction: Prediction,
    /// The features the agents and the scorer see of it ([`prediction_features`]).
    pub features: Features,
}

/// What `model` imagines at each of `imagined` in turn from the real observations of
/// `visited` (in `graph`'s scan) and its own predictions at the earlier ones: what the
/// `pathdreamer` source (with [`Pathdreamer`](worldmodel::Pathdreamer)) or the `guidance`
/// one (with [`GuidanceOnly`](worldmodel::GuidanceOnly)) shows the planner along one
/// candidate, to the last bit.
pub fn imagine_along(
    model: &dyn WorldModel,
    truth: &GroundTruth,
    graph: &NavGraph,
    visited: &[Node],
    imagined: &[Node],
) -> Result<Vec<Imagination>> {
    if visited.is_empty() {
        return Err(anyhow!(
            "nothing visited: a world model needs a real observation"
        ));
    }
    let v = Visited::new(graph.scan(), graph, visited, truth);
    let mut cloud = v.cloud()?;
    let mut out = Vec::with_capacity(imagined.len());
    for &n in imagined {
        let guidance = cloud.guidance(graph.position(n));
        let prediction = predict_one(model, guidance.clone())?;
        add_prediction(&mut cloud, graph.position(n), &prediction);
        out.push(Imagination {
            guidance,
            features: prediction_features(&prediction, truth),
            prediction,
        });
    }
    Ok(out)
}

/// One decision's observations: real ones for visited viewpoints, the source's for the rest,
/// each imagined prefix computed once (candidates and beam steps share prefixes).
pub struct DecisionObservations<'a> {
    source: &'a dyn ObservationSource,
    visited: Visited<'a>,
    cache: Mutex<HashMap<Vec<Node>, Imagined>>,
    error: Mutex<Option<anyhow::Error>>,
}

impl<'a> DecisionObservations<'a> {
    /// Observations for a decision after `visited`.
    pub fn new(source: &'a dyn ObservationSource, visited: Visited<'a>) -> Self {
        DecisionObservations {
            source,
            visited,
            cache: Mutex::new(HashMap::new()),
            error: Mutex::new(None),
        }
    }

    /// The features at the end of `path` — the visited viewpoints, then imagined ones. A
    /// viewpoint that has been visited is observed for real, wherever it appears.
    pub fn features(&self, path: &[Node]) -> Result<Features> {
        let last = *path.last().ok_or_else(|| anyhow!("empty path"))?;
        if self.visited.contains(last) {
            return self.visited.features(last);
        }
        let v = self.visited.nodes().len();
        let imagined = path
            .get(v..)
            .filter(|s| !s.is_empty())
            .ok_or_else(|| anyhow!("the path does not extend the visited viewpoints"))?;
        Ok(self.imagined(imagined)?.features)
    }

    fn imagined(&self, imagined: &[Node]) -> Result<Imagined> {
        if let Some(hit) = self.lock_cache()?.get(imagined) {
            return Ok(hit.clone());
        }
        let earlier = |k: usize| -> Result<Imagined> {
            let prefix = &imagined[..k];
            match prefix.last() {
                Some(&n) if self.visited.contains(n) => Ok(Imagined {
                    features: self.visited.features(n)?,
                    prediction: None,
                }),
                _ => self.imagined(prefix),
            }
        };
        let value = self.source.imagine(&self.visited, imagined, &earlier)?;
        self.lock_cache()?.insert(imagined.to_vec(), value.clone());
        Ok(value)
    }

    fn lock_cache(&self) -> Result<std::sync::MutexGuard<'_, HashMap<Vec<Node>, Imagined>>> {
        self.cache
            .lock()
            .map_err(|_| anyhow!("the observation cache is poisoned"))
    }

    /// The proposer's callback: features, with any error kept for [`Self::take_error`]
    /// (the callback itself cannot fail) and blank features returned meanwhile.
    pub fn observe(&self, path: &[Node]) -> Features {
        match self.features(path) {
            Ok(f) => f,
            Err(e) => {
                if let Ok(mut slot) = self.error.lock() {
                    slot.get_or_insert(e);
                }
                Features::from(vec![0.0; r2r::observation::features::FEATURE_DIM])
            }
        }
    }

    /// The first error the callback met, if any.
    pub fn take_error(&self) -> Option<anyhow::Error> {
        self.error.lock().ok().and_then(|mut e| e.take())
    }
}
