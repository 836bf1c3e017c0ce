//! The synthetic world as an agent fixture (tests only): graphs, ground-truth features, a
//! tokenizer trained on its instructions, and its episodes.

use std::collections::BTreeMap;
use std::sync::{Arc, OnceLock};

use r2r::categories::Categories;
use r2r::connectivity::load_graphs;
use r2r::observation::store::{GroundTruth, ObsSettings};
use r2r::{DataDir, Dataset, NavGraph, Node, Split};

use crate::follower::net::{NetConfig, Params};
use crate::tokenizer::InstructionTokenizer;
use crate::train::LabeledEpisode;
use crate::Follower;
use r2r::observation::features::Features;

pub struct World {
    _dir: tempfile::TempDir,
    pub graphs: BTreeMap<String, NavGraph>,
    pub gt: GroundTruth,
    pub tok: InstructionTokenizer,
    pub splits: BTreeMap<Split, Dataset>,
}

impl World {
    pub fn get() -> &'static World {
        static W: OnceLock<World> = OnceLock::new();
        W.get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            r2r::synthetic::write(dir.path(), 7).unwrap();
            let data = DataDir::open(dir.path()).unwrap();
            let categories = Categories::load(&data).unwrap();
            let gt = GroundTruth::build(&data, &categories, ObsSettings::default()).unwrap();
            let mut splits = BTreeMap::new();
            for s in [Split::Train, Split::ValSeen, Split::ValUnseen] {
                splits.insert(s, Dataset::load(&data, s).unwrap());
            }
            let scans = r2r::connectivity::read_scans(&data).unwrap();
            let graphs = load_graphs(&data, &scans).unwrap();
            let texts: Vec<&str> = splits[&Split::Train]
                .episodes()
                .map(|e| e.instruction())
                .collect();
            let tok = InstructionTokenizer::train(texts.iter().copied(), 1).unwrap();
            World {
                _dir: dir,
                graphs,
                gt,
                tok,
                splits,
            }
        })
    }

    pub fn features(&self, graph: &NavGraph, node: Node) -> Features {
        Features::from(self.gt.features(graph.scan(), node).unwrap())
    }

    pub fn episodes(&self, split: Split) -> Vec<LabeledEpisode<'_>> {
        self.splits[&split]
            .episodes()
            .map(|e| {
                let graph = &self.graphs[&e.path.scan];
                LabeledEpisode {
                    instr_id: e.instr_id(),
                    graph,
                    tokens: self.tok.encode(e.instruction(), 80).unwrap(),
                    heading: e.path.heading,
                    gold: e.path.path.iter().map(|v| graph.node(v).unwrap()).collect(),
                }
            })
            .collect()
    }

    pub fn config(&self) -> NetConfig {
        NetConfig {
            embed_dim: 16,
            hidden_dim: 32,
            ..NetConfig::new(self.tok.vocab_size())
        }
    }

    /// A freshly initialised follower: its distributions are far from uniform, which is all
    /// the decoding tests need.
    pub fn follower(&self, seed: u64) -> Follower {
        Follower::new(Params::init(self.config(), seed).unwrap()).unwrap()
    }

    pub fn observe<'a>(&'a self, graph: &'a NavGraph) -> impl Fn(&[Node]) -> Features + Sync + 'a {
        move |path: &[Node]| self.features(graph, *path.last().unwrap())
    }
}

/// Blank features.
pub fn blank() -> Features {
    Arc::from(vec![0.0f32; r2r::observation::features::FEATURE_DIM])
}
