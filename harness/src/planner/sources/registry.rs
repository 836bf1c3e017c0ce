//! The observation sources of `--obs`, one descriptor each: the registry [`SOURCES`] that the
//! command line, the run journals, Table 3 and `vln-bench regress` read.
//!
//! A source is one file beside this one: its [`ObservationSource`] implementation (unless it
//! shares one, as the two world-model sources share [`super::WorldModelSource`]) and a
//! [`SourceKind`] constant saying what it is called, where it goes in Table 3, what it needs
//! and how it is built. One line in [`SOURCES`] then offers it as `--obs <name>`, with its
//! help, its journal name, its Table 3 row and its regression cells.

use std::fmt;
use std::hash::{Hash, Hasher};

use anyhow::Result;
use clap::builder::PossibleValue;
use r2r::observation::store::GroundTruth;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use worldmodel::WorldModel;

use super::ObservationSource;

/// Every source of `--obs`, in the order of its help (Table 3 orders them by [`Tier`]).
pub const SOURCES: &[SourceKind] = &[
    super::gt::SOURCE,
    super::pathdreamer::SOURCE,
    super::guidance::SOURCE,
    super::repeated::SOURCE,
    super::blank::SOURCE,
    #[cfg(test)]
    super::start_pano::SOURCE,
];

/// The names of [`SOURCES`], for messages.
const NAMES: [&str; SOURCES.len()] = {
    let mut names = [""; SOURCES.len()];
    let mut i = 0;
    while i < SOURCES.len() {
        names[i] = SOURCES[i].0.name;
        i += 1;
    }
    names
};

/// Where a source's rows go in Table 3: the paper's baselines, the ablations, the world
/// model, the upper bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Tier {
    /// Observes nothing of the future (the paper's repeated and blank panoramas).
    Baseline,
    /// Part of the world model, to tell what the rest adds (re-projection alone).
    Ablation,
    /// Imagines the future with the shipped world model.
    WorldModel,
    /// Reads the future's ground truth: not an agent, a ceiling.
    UpperBound,
}

/// What a source needs besides the visited viewpoints' real observations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Needs {
    /// Nothing.
    Nothing,
    /// The ground truth of viewpoints not yet visited (only an upper bound may).
    FutureGroundTruth,
    /// The point cloud's re-projection alone ([`worldmodel::GuidanceOnly`]): no checkpoint.
    GuidanceOnly,
    /// The shipped world model (the Structure and View Generators in the models folder).
    ShippedWorldModel,
}

/// What a source is built from: the ground truth (whose panorama size and frusta every
/// source's features follow; only an upper bound reads its unvisited viewpoints) and the
/// world model its [`Needs`] ask for.
#[derive(Clone, Copy)]
pub struct SourceParts<'a> {
    /// The ground truth of every viewpoint.
    pub truth: &'a GroundTruth,
    /// The world model, for a source that needs one.
    pub world_model: Option<&'a dyn WorldModel>,
}

/// What builds a source from its parts.
pub type Build = for<'a> fn(SourceParts<'a>) -> Result<Box<dyn ObservationSource + 'a>>;

/// One source of `--obs`.
pub struct SourceInfo {
    /// The `--obs` value; journals and run directories record the source by it.
    pub name: &'static str,
    /// Its row in Table 3.
    pub paper_name: &'static str,
    /// Its line in the help of `--obs`.
    pub help: &'static str,
    /// Where its rows go in Table 3.
    pub tier: Tier,
    /// What it needs.
    pub needs: Needs,
    /// The paper's Table 3 at 1, 2 and 3 plan steps: NE, SR, SPL, nDTW, sDTW (percent but
    /// NE, in metres), for a source the paper has.
    pub paper: Option<[[f64; 5]; 3]>,
    /// Builds it.
    pub build: Build,
}

/// A source of `--obs`: a descriptor of [`SOURCES`], compared by name.
#[derive(Clone, Copy)]
pub struct SourceKind(&'static SourceInfo);

impl SourceKind {
    /// The source that `info` describes.
    pub const fn new(info: &'static SourceInfo) -> Self {
        SourceKind(info)
    }

    /// The registered source called `name`.
    pub fn named(name: &str) -> Option<SourceKind> {
        SOURCES.iter().copied().find(|s| s.name() == name)
    }

    /// Every registered source in the order of Table 3 (by [`Tier`], then as registered).
    pub fn in_table_order() -> Vec<SourceKind> {
        let mut sources = SOURCES.to_vec();
        sources.sort_by_key(|s| s.0.tier);
        sources
    }

    /// The command-line name.
    pub fn name(self) -> &'static str {
        self.0.name
    }

    /// The name in the paper's table (an ablation, not in the paper, says what it is).
    pub fn paper_name(self) -> &'static str {
        self.0.paper_name
    }

    /// Where its rows go in Table 3.
    pub fn tier(self) -> Tier {
        self.0.tier
    }

    /// What it needs.
    pub fn needs(self) -> Needs {
        self.0.needs
    }

    /// Whether the source needs the shipped world model's checkpoints.
    pub fn needs_world_model(self) -> bool {
        self.0.needs == Needs::ShippedWorldModel
    }

    /// The paper's NE, SR, SPL, nDTW and sDTW at `plan_steps`, where the paper has them.
    pub fn paper(self, plan_steps: usize) -> Option<[f64; 5]> {
        self.0.paper?.get(plan_steps.checked_sub(1)?).copied()
    }

    /// Builds the source from `parts`.
    pub fn build<'a>(self, parts: SourceParts<'a>) -> Result<Box<dyn ObservationSource + 'a>> {
        (self.0.build)(parts)
    }
}

impl PartialEq for SourceKind {
    fn eq(&self, other: &Self) -> bool {
        self.name() == other.name()
    }
}

impl Eq for SourceKind {}

impl Hash for SourceKind {
    fn hash<H: Hasher>(&self, state: &mut H) {
        self.name().hash(state);
    }
}

impl fmt::Debug for SourceKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl clap::ValueEnum for SourceKind {
    fn value_variants<'a>() -> &'a [Self] {
        SOURCES
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(PossibleValue::new(self.0.name).help(self.0.help))
    }
}

impl Serialize for SourceKind {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for SourceKind {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let name = String::deserialize(deserializer)?;
        SourceKind::named(&name).ok_or_else(|| serde::de::Error::unknown_variant(&name, &NAMES))
    }
}
