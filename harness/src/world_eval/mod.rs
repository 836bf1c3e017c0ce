//! `vln-bench worldmodel …`: the Pathdreamer-style world model — Table 1 evaluation, the
//! diversity of its samples, its speed, random-walk path files for `--paths`, and the
//! upper bounds of what the context determines.

mod bench;
pub(crate) mod bounds;
pub(crate) mod diversity;
mod eval;
mod walks;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use r2r::categories::Categories;
use r2r::observation::annotations::Annotations;
use r2r::observation::store::{GroundTruth, ObsSettings};
use r2r::NavGraph;
use worldmodel::eval::{EvalWorld, Row};
use worldmodel::{GuidanceOnly, NearestNeighbor, Stage, StructureGenerator, WorldModel};

use super::Globals;

pub(crate) use eval::evaluate_rows;

/// Where the shipped Structure Generator lives, relative to the repository root.
pub const DEFAULT_CHECKPOINT: &str = "models/structure_gen.safetensors";

/// Subcommands of `vln-bench worldmodel`.
#[derive(Debug, clap::Subcommand)]
pub enum WorldmodelCommand {
    /// mIOU of predicted panoramas along R2R paths (the paper's Table 1)
    Eval(eval::EvalArgs),
    /// Best-of-k mIOU of prior samples at step 1: how much real alternatives the noise
    /// carries
    Diversity(diversity::DiversityArgs),
    /// Predictions per second at batch 1 and 16, achieved GFLOP/s beside a matmul peak, and
    /// the re-projection time
    Bench(bench::BenchArgs),
    /// Write random walks over a split's scans as an R2R-format file (for `eval --paths`)
    Walks(walks::WalksArgs),
    /// How much of each target the context determines: the guidance beside oracle upper
    /// bounds (vanished objects removed, exact target shapes, seen objects only)
    Bounds(bounds::BoundsArgs),
}

pub fn run(g: &Globals, cmd: WorldmodelCommand) -> Result<()> {
    match cmd {
        WorldmodelCommand::Eval(args) => eval::run(g, args),
        WorldmodelCommand::Diversity(args) => diversity::run(g, args),
        WorldmodelCommand::Bench(args) => bench::run(g, args),
        WorldmodelCommand::Walks(args) => walks::run(g, args),
        WorldmodelCommand::Bounds(args) => bounds::run(g, args),
    }
}

/// The world models the harness can evaluate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModelChoice {
    /// Guidance only: unguided pixels stay void
    Guidance,
    /// Nearest-neighbour fill of the guidance holes
    Nn,
    /// Structure Generator, recurrent-stage weights (the shipped model)
    Sg,
    /// Structure Generator, weights after teacher forcing only
    SgTf,
}

impl ModelChoice {
    /// The four rows of the paper's Table 1, in its order.
    pub const ALL: [ModelChoice; 4] = [
        ModelChoice::Guidance,
        ModelChoice::Nn,
        ModelChoice::SgTf,
        ModelChoice::Sg,
    ];

    /// The name used in tables and JSON.
    pub fn display(self) -> &'static str {
        match self {
            ModelChoice::Guidance => "Guidance only",
            ModelChoice::Nn => "Nearest Neighbor",
            ModelChoice::SgTf => "Structure Generator (teacher forcing)",
            ModelChoice::Sg => "Structure Generator (recurrent)",
        }
    }

    /// The paper's Table 1 numbers (1 step, 1–6 steps) for context 1, 2, 3 on a split.
    pub fn paper(self, split: &str) -> Option<[(f64, f64); 3]> {
        let unseen = split == "val_unseen";
        match (self, unseen) {
            (ModelChoice::Nn, true) => Some([(59.1, 30.6), (56.5, 33.8), (56.1, 37.7)]),
            (ModelChoice::SgTf, true) => Some([(78.3, 50.8), (77.4, 55.5), (77.3, 60.4)]),
            (ModelChoice::Sg, true) => Some([(77.5, 50.9), (76.6, 55.7), (76.8, 60.8)]),
            (ModelChoice::Nn, false) => Some([(59.5, 32.0), (57.4, 35.2), (57.4, 38.7)]),
            (ModelChoice::SgTf, false) => Some([(84.9, 59.2), (85.4, 64.6), (85.1, 68.5)]),
            (ModelChoice::Sg, false) => Some([(84.7, 65.9), (85.1, 70.2), (84.6, 72.7)]),
            (ModelChoice::Guidance, _) => None,
        }
    }

    /// Loads the model (the Structure Generator from `checkpoint`).
    pub fn load(self, checkpoint: &Path) -> Result<Box<dyn WorldModel + Send>> {
        Ok(match self {
            ModelChoice::Guidance => Box::new(GuidanceOnly),
            ModelChoice::Nn => Box::new(NearestNeighbor),
            ModelChoice::Sg => Box::new(StructureGenerator::load_stage(
                checkpoint,
                Stage::Recurrent,
            )?),
            ModelChoice::SgTf => Box::new(StructureGenerator::load_stage(
                checkpoint,
                Stage::TeacherForcing,
            )?),
        })
    }
}

/// Every scan's graph and ground truth.
pub struct World {
    data: r2r::DataDir,
    annotations: Annotations,
    gt: GroundTruth,
}

impl World {
    /// Loads the annotations and paints the ground truth (default settings).
    pub fn load(g: &Globals) -> Result<Self> {
        let data = g.data()?;
        let categories = Categories::load(&data)?;
        let annotations = Annotations::load(&data, &categories)?;
        let gt = GroundTruth::from_annotations(&annotations, ObsSettings::default());
        Ok(World {
            data,
            annotations,
            gt,
        })
    }

    /// The data directory.
    pub fn data(&self) -> &r2r::DataDir {
        &self.data
    }

    /// The sequences of `--split` (its gold paths) or `--paths` (any R2R-format file), and
    /// a label for them.
    pub fn sequences(
        &self,
        split: Option<&str>,
        paths: Option<&Path>,
    ) -> Result<(Vec<worldmodel::eval::Sequence>, String)> {
        if let Some(file) = paths {
            return Ok((
                worldmodel::eval::read_paths(file, self.graphs())?,
                file.display().to_string(),
            ));
        }
        let Some(split) = split else {
            anyhow::bail!("give --split or --paths");
        };
        let split: r2r::Split = split.parse()?;
        if !split.has_gold() {
            anyhow::bail!(
                "the test split has no gold paths to roll out along; use --paths with a file of paths (e.g. from `vln-bench worldmodel walks --split test`)"
            );
        }
        let dataset = r2r::Dataset::load(&self.data, split)?;
        Ok((
            worldmodel::eval::split_sequences(&dataset, self.graphs())?,
            split.name().to_string(),
        ))
    }

    /// The navigation graphs.
    pub fn graphs(&self) -> &BTreeMap<String, NavGraph> {
        self.annotations.graphs()
    }

    /// The ground truth.
    pub fn gt(&self) -> &GroundTruth {
        &self.gt
    }

    /// The view the evaluation reads.
    pub fn eval_world(&self) -> EvalWorld<'_> {
        EvalWorld {
            graphs: self.graphs(),
            gt: &self.gt,
        }
    }
}

/// A progress bar over `len` items (hidden when stderr is not a terminal).
pub fn bar(len: usize, what: &str) -> ProgressBar {
    ProgressBar::new(len as u64).with_style(
        ProgressStyle::with_template(&format!("{what} {{bar:40}} {{pos}}/{{len}}, eta {{eta}}"))
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    )
}

/// A checkpoint path that exists, or a one-line error naming it.
pub fn checkpoint_path(path: &Path) -> Result<PathBuf> {
    if !path.is_file() {
        anyhow::bail!(
            "checkpoint {} not found (train one with `vln-bench train structure-gen`, or pass --checkpoint)",
            path.display()
        );
    }
    Ok(path.to_path_buf())
}

/// Formats an optional percentage.
pub fn pct(v: Option<f64>) -> String {
    v.map_or("—".to_string(), |x| format!("{x:.1}"))
}

/// The Markdown table of rows, with the paper's numbers beside when `split` is given.
pub fn markdown_table(rows: &[Row], split: Option<&str>) -> String {
    let mut s = String::new();
    let paper = split.is_some();
    s.push_str(
        "| Model | Context | 1 step | 1–6 steps | 1 step (void incl.) | 1–6 steps (void incl.) |",
    );
    if paper {
        s.push_str(" Paper 1 step | Paper 1–6 steps |");
    }
    s.push_str(" Sequences |\n|---|---:|---:|---:|---:|---:|");
    if paper {
        s.push_str("---:|---:|");
    }
    s.push_str("---:|\n");
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} |",
            r.model,
            r.context,
            pct(r.step1),
            pct(r.steps1to6),
            pct(r.step1_void),
            pct(r.steps1to6_void)
        ));
        if let Some(split) = split {
            let p = ModelChoice::ALL
                .iter()
                .find(|m| m.display() == r.model)
                .and_then(|m| m.paper(split))
                .and_then(|p| p.get(r.context.wrapping_sub(1)).copied());
            match p {
                Some((a, b)) => s.push_str(&format!(" {a:.1} | {b:.1} |")),
                None => s.push_str(" — | — |"),
            }
        }
        s.push_str(&format!(" {} |\n", r.sequences));
    }
    s
}

/// The per-step mIOU (void excluded) of each row as a Markdown table.
pub fn per_step_table(rows: &[Row]) -> String {
    let steps = rows.iter().map(|r| r.per_step.len()).max().unwrap_or(0);
    let mut s = String::from("| Model | Context |");
    for k in 1..=steps {
        s.push_str(&format!(" step {k} |"));
    }
    s.push_str("\n|---|---:|");
    for _ in 0..steps {
        s.push_str("---:|");
    }
    s.push('\n');
    for r in rows {
        s.push_str(&format!("| {} | {} |", r.model, r.context));
        for k in 0..steps {
            let cell = r
                .per_step
                .get(k)
                .map(|p| format!("{} ({})", pct(p.miou), p.sequences))
                .unwrap_or_else(|| "".into());
            s.push_str(&format!(" {cell} |"));
        }
        s.push('\n');
    }
    s
}

/// Parses `--context 1,2,3`.
pub fn parse_contexts(list: &[usize]) -> Result<Vec<usize>> {
    if list.is_empty() || list.contains(&0) {
        anyhow::bail!("--context needs positive numbers of ground-truth viewpoints, e.g. 1,2,3");
    }
    Ok(list.to_vec())
}

/// Writes `text` to `path`, creating its folder.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    std::fs::write(path, bytes).with_context(|| format!("cannot write {}", path.display()))
}
