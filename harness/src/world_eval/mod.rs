//! The world model seen from the harness: the world it is evaluated in (every scan's graph
//! and ground truth), the models that can be evaluated ([`world_models`], a registry, with
//! the paper's Table 1 numbers), their evaluation at several context lengths, and the tables
//! of the results — for `vln-bench worldmodel …`, `dream`, `reproduce worldmodel` and `train
//! structure-gen`.

pub mod bench;
pub mod bounds;
pub mod diversity;
pub mod dream;
pub mod language;
pub mod reproduce;
pub mod table1;
pub mod world_models;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Result;
use r2r::categories::Categories;
use r2r::observation::annotations::Annotations;
use r2r::observation::pano::SemanticPano;
use r2r::observation::store::{GroundTruth, ObsSettings};
use r2r::{DataDir, NavGraph, Split};
use serde::Serialize;
use worldmodel::sequences::{EvalWorld, Sequence};
use worldmodel::structure::eval::{evaluate, Row};
use worldmodel::structure::miou::Confusion;
use worldmodel::{Stage, StructureGenerator, ViewGenerator, WorldModel};

use crate::progress::bar;

/// Where the shipped Structure Generator lives, relative to the repository root.
pub const DEFAULT_CHECKPOINT: &str = "models/structure_gen.safetensors";
/// Where the shipped View Generator lives, relative to the repository root.
pub const DEFAULT_VIEW_CHECKPOINT: &str = "models/view_gen.safetensors";

/// One stage of a Structure Generator checkpoint, which must exist.
pub fn load_stage(checkpoint: &Path, stage: Stage) -> Result<StructureGenerator> {
    Ok(StructureGenerator::load_stage(
        &checkpoint_path(checkpoint)?,
        stage,
    )?)
}

/// One stage of a View Generator checkpoint, which must exist.
pub fn load_view_stage(
    checkpoint: &Path,
    stage: Stage,
    size: r2r::observation::pano::PanoSize,
) -> Result<ViewGenerator> {
    if !checkpoint.is_file() {
        anyhow::bail!(
            "checkpoint {} not found (train one with `vln-bench train view-gen`, or pass --view-checkpoint)",
            checkpoint.display()
        );
    }
    Ok(ViewGenerator::load_stage(checkpoint, stage, size)?)
}

/// The recurrent stage of the View Generator at `checkpoint` if the file exists (a tool
/// that can do without one, such as `dream` or `worldmodel bench`, then shows the structure
/// alone); a file that exists but cannot be read is an error.
pub fn optional_view_stage(
    checkpoint: &Path,
    size: r2r::observation::pano::PanoSize,
) -> Result<Option<ViewGenerator>> {
    if checkpoint.is_file() {
        Ok(Some(load_view_stage(checkpoint, Stage::Recurrent, size)?))
    } else {
        Ok(None)
    }
}

/// Every scan's graph and ground truth.
pub struct World {
    data: DataDir,
    annotations: Annotations,
    gt: GroundTruth,
}

impl World {
    /// Loads the annotations and paints the ground truth (default settings).
    pub fn load(data: &DataDir) -> Result<Self> {
        let categories = Categories::load(data)?;
        let annotations = Annotations::load(data, &categories)?;
        let gt = GroundTruth::from_annotations(&annotations, ObsSettings::default());
        Ok(World {
            data: data.clone(),
            annotations,
            gt,
        })
    }

    /// The data directory.
    pub fn data(&self) -> &DataDir {
        &self.data
    }

    /// The sequences of `split` (its gold paths) or of `paths` (any R2R-format file), and
    /// a label for them.
    pub fn sequences(
        &self,
        split: Option<Split>,
        paths: Option<&Path>,
    ) -> Result<(Vec<Sequence>, String)> {
        if let Some(file) = paths {
            return Ok((
                worldmodel::sequences::read_paths(file, self.graphs())?,
                file.display().to_string(),
            ));
        }
        let Some(split) = split else {
            anyhow::bail!("give --split or --paths");
        };
        if !split.has_gold() {
            anyhow::bail!(
                "the test split has no gold paths to roll out along; use --paths with a file of paths (e.g. from `vln-bench worldmodel walks --split test`)"
            );
        }
        let dataset = r2r::Dataset::load(&self.data, split)?;
        Ok((
            worldmodel::sequences::split_sequences(&dataset, self.graphs())?,
            split.name().to_string(),
        ))
    }

    /// The navigation graphs.
    pub fn graphs(&self) -> &BTreeMap<String, NavGraph> {
        self.annotations.graphs()
    }

    /// The graphs of the scans of `split`.
    pub fn split_graphs(&self, split: Split) -> Result<Vec<&NavGraph>> {
        let scans = r2r::Dataset::load(&self.data, split)?.scans();
        Ok(scans.iter().filter_map(|s| self.graphs().get(s)).collect())
    }

    /// The ground truth.
    pub fn gt(&self) -> &GroundTruth {
        &self.gt
    }

    /// The ground truth painted from the same annotations with other `settings` (what
    /// training on the panoramas of before observations v2 reads).
    pub fn gt_with(&self, settings: ObsSettings) -> GroundTruth {
        GroundTruth::from_annotations(&self.annotations, settings)
    }

    /// The view the evaluation reads.
    pub fn eval_world(&self) -> EvalWorld<'_> {
        EvalWorld {
            graphs: self.graphs(),
            gt: &self.gt,
        }
    }
}

/// The JSON of `worldmodel eval --json` (and of the reproduction files).
#[derive(Serialize)]
pub struct Rows<'a> {
    /// One row per model and context.
    pub rows: &'a [Row],
}

/// Evaluates one model at each context length, with a progress bar; the rows are named
/// `name`.
pub fn evaluate_rows(
    world: &World,
    model: &dyn WorldModel,
    name: &str,
    seqs: &[Sequence],
    contexts: &[usize],
) -> Result<Vec<Row>> {
    let ew = world.eval_world();
    let mut rows = Vec::new();
    for &k in contexts {
        let n = seqs.iter().filter(|s| s.nodes.len() > k).count();
        let pb = bar(n, &format!("{name} context {k}"));
        let e = evaluate(model, &ew, seqs, k, &|d| pb.inc(d as u64))?;
        pb.finish_and_clear();
        rows.push(e.row(name));
    }
    Ok(rows)
}

/// The mIOU (void excluded) of a predicted panorama against the ground truth.
pub fn miou_against(gt: &SemanticPano, pred: &SemanticPano) -> Option<f64> {
    let mut c = Confusion::new();
    c.add_all(&gt.class, &pred.class);
    c.miou(false)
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

/// Checks `--context 1,2,3`.
pub fn parse_contexts(list: &[usize]) -> Result<Vec<usize>> {
    if list.is_empty() || list.contains(&0) {
        anyhow::bail!("--context needs positive numbers of ground-truth viewpoints, e.g. 1,2,3");
    }
    Ok(list.to_vec())
}
