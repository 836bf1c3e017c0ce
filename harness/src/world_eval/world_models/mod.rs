//! The world models of `--model` (`worldmodel eval`; `reproduce worldmodel`'s tables;
//! Python's `WorldModel.load`), one descriptor each, listed in [`MODELS`].
//!
//! A model is one file in this folder: a [`WorldModelKind`] constant saying what it is
//! called, which layers it predicts and under which row names, whether it is a row of Table 1
//! or of the language table (and the paper's numbers), what it reads and how it is loaded.
//! One line in [`MODELS`] then offers it as `--model <name>`, with its help, its JSON rows
//! and its rows in the tables.

pub mod boxes;
pub mod guidance;
pub mod nn;
pub mod pathdreamer;
pub mod pathdreamer_tf;
pub mod repeated;
pub mod sg;
pub mod sg_tf;

#[cfg(test)]
pub mod all_void;

use std::fmt;
use std::path::Path;

use anyhow::{bail, Result};
use clap::builder::PossibleValue;
use worldmodel::WorldModel;

/// Every model of `--model`, in the order of its help (the tables order them by [`Tier`]).
pub const MODELS: &[WorldModelKind] = &[
    guidance::MODEL,
    nn::MODEL,
    boxes::MODEL,
    sg::MODEL,
    sg_tf::MODEL,
    pathdreamer::MODEL,
    pathdreamer_tf::MODEL,
    repeated::MODEL,
    #[cfg(test)]
    all_void::MODEL,
];

/// The checkpoints a model may read.
#[derive(Debug, Clone, Copy)]
pub struct Checkpoints<'a> {
    /// The Structure Generator (both stages).
    pub structure: &'a Path,
    /// The View Generator (both stages).
    pub views: &'a Path,
}

/// What loads a world model from the checkpoints.
pub type Loader = fn(&Checkpoints<'_>) -> Result<Box<dyn WorldModel + Send>>;

/// What predicts a model's layers.
#[derive(Clone, Copy)]
pub enum Predictor {
    /// A world model.
    Model(Loader),
    /// No model: each view is the last real viewpoint's view in the same direction (the
    /// language layer only).
    RepeatedViews,
}

/// Where a model's rows go in the tables: copies first, then rules, then the learned
/// generators in the order they are trained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Tier {
    /// Copies a real observation.
    Copy,
    /// A rule over the re-projection, no learning.
    Rule,
    /// A generator's weights after teacher forcing.
    TeacherForcing,
    /// A generator's weights after recurrent training.
    Recurrent,
}

/// The paper's Table 1 for one model: (1 step, 1–6 steps) mIOU at context 1, 2 and 3.
#[derive(Debug, Clone, Copy)]
pub struct PaperTable1 {
    /// On val_seen.
    pub val_seen: [(f64, f64); 3],
    /// On val_unseen.
    pub val_unseen: [(f64, f64); 3],
}

/// A model's structure layer, as `--layer structure` and Table 1 report it.
#[derive(Clone, Copy)]
pub struct StructureRow {
    /// The row's model name (tables and JSON).
    pub name: &'static str,
    /// Whether it is a row of Table 1 (not where another model's row holds the same numbers).
    pub in_table: bool,
    /// The paper's numbers, for a row the paper has.
    pub paper: Option<PaperTable1>,
    /// What predicts the structure when less than the whole model does (Pathdreamer's is
    /// its Structure Generator's, loaded without the View Generator).
    pub via: Option<Loader>,
}

/// A model's language layer, as `--layer language` and the language table report it.
#[derive(Clone, Copy)]
pub struct LanguageRow {
    /// The row's model name (tables and JSON).
    pub name: &'static str,
    /// Whether it is a row of the language table (not where another model's holds the same
    /// numbers).
    pub in_table: bool,
}

/// One model of `--model`.
pub struct WorldModelInfo {
    /// The `--model` value.
    pub name: &'static str,
    /// Its line in the help of `--model`.
    pub help: &'static str,
    /// Where its rows go in the tables.
    pub tier: Tier,
    /// Whether it reads the Structure Generator's checkpoint (which must then exist).
    pub needs_structure_gen: bool,
    /// What predicts it.
    pub predictor: Predictor,
    /// Its structure layer; `None`: it predicts none.
    pub structure: Option<StructureRow>,
    /// Its language layer; `None`: it predicts none.
    pub language: Option<LanguageRow>,
}

/// What `--layer language` evaluates.
pub enum LanguagePredictor {
    /// A world model's second stage.
    Model(Box<dyn WorldModel + Send>),
    /// The repeated rule.
    RepeatedViews,
}

/// A model of `--model`: a descriptor of [`MODELS`], compared by name.
#[derive(Clone, Copy)]
pub struct WorldModelKind(&'static WorldModelInfo);

impl WorldModelKind {
    /// The model that `info` describes.
    pub const fn new(info: &'static WorldModelInfo) -> Self {
        WorldModelKind(info)
    }

    /// The registered model called `name`.
    pub fn named(name: &str) -> Option<WorldModelKind> {
        MODELS.iter().copied().find(|m| m.name() == name)
    }

    /// The rows of Table 1, in order: the paper's, with two it does not have (guidance only
    /// first, filled boxes after its nearest neighbour).
    pub fn table1() -> Vec<WorldModelKind> {
        Self::table(|m| m.0.structure.is_some_and(|s| s.in_table))
    }

    /// The rows of the language table, in order.
    pub fn language_table() -> Vec<WorldModelKind> {
        Self::table(|m| m.0.language.is_some_and(|l| l.in_table))
    }

    fn table(keep: impl Fn(&WorldModelKind) -> bool) -> Vec<WorldModelKind> {
        let mut models: Vec<WorldModelKind> = MODELS.iter().copied().filter(keep).collect();
        models.sort_by_key(|m| m.0.tier);
        models
    }

    /// The command-line name.
    pub fn name(self) -> &'static str {
        self.0.name
    }

    /// Whether it reads the Structure Generator's checkpoint.
    pub fn needs_structure_gen(self) -> bool {
        self.0.needs_structure_gen
    }

    /// Whether it predicts the structure layer (every world model; not the repeated rule).
    pub fn predicts_structure(self) -> bool {
        self.0.structure.is_some()
    }

    /// The name of its rows of the structure layer.
    pub fn structure_name(self) -> Option<&'static str> {
        self.0.structure.map(|s| s.name)
    }

    /// The name of its rows of the language layer.
    pub fn language_name(self) -> Option<&'static str> {
        self.0.language.map(|l| l.name)
    }

    /// The whole model (both stages where it has two).
    pub fn load(self, checkpoints: &Checkpoints<'_>) -> Result<Box<dyn WorldModel + Send>> {
        match self.0.predictor {
            Predictor::Model(load) => load(checkpoints),
            Predictor::RepeatedViews => self.structure_refused(),
        }
    }

    /// What `--layer structure` evaluates: what predicts its structure, no more.
    pub fn load_structure(
        self,
        checkpoints: &Checkpoints<'_>,
    ) -> Result<Box<dyn WorldModel + Send>> {
        match self.0.structure.and_then(|s| s.via) {
            Some(load) => load(checkpoints),
            None if self.0.structure.is_some() => self.load(checkpoints),
            None => self.structure_refused(),
        }
    }

    /// What `--layer language` evaluates.
    pub fn load_language(self, checkpoints: &Checkpoints<'_>) -> Result<LanguagePredictor> {
        if self.0.language.is_none() {
            bail!(
                "--model {} is the structure stage alone and predicts no language; use pathdreamer (both stages)",
                self.name()
            );
        }
        Ok(match self.0.predictor {
            Predictor::Model(load) => LanguagePredictor::Model(load(checkpoints)?),
            Predictor::RepeatedViews => LanguagePredictor::RepeatedViews,
        })
    }

    fn structure_refused<T>(self) -> Result<T> {
        bail!(
            "`{}` predicts the language layer only (use --layer language)",
            self.name()
        )
    }

    /// The paper's Table 1 numbers (1 step, 1–6 steps) for context 1, 2, 3 on a split.
    pub fn paper(self, split: &str) -> Option<[(f64, f64); 3]> {
        let paper = self.0.structure?.paper?;
        Some(if split == "val_unseen" {
            paper.val_unseen
        } else {
            paper.val_seen
        })
    }
}

impl PartialEq for WorldModelKind {
    fn eq(&self, other: &Self) -> bool {
        self.name() == other.name()
    }
}

impl Eq for WorldModelKind {}

impl fmt::Debug for WorldModelKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl clap::ValueEnum for WorldModelKind {
    fn value_variants<'a>() -> &'a [Self] {
        MODELS
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(PossibleValue::new(self.0.name).help(self.0.help))
    }
}
