//! The shipped checkpoints a planning run uses, loaded once: the tokenizer, the follower
//! (proposer), the compatibility model (scorer) and, for the `pathdreamer` source, the
//! world model: the Structure Generator and, when the directory has one, the View
//! Generator.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use agents::tokenizer::InstructionTokenizer;
use agents::{Follower, Proposer};
use anyhow::{anyhow, Context, Result};
use compat_model::{Ensemble, Scorer};
use r2r::manifest::sha256_file;
use worldmodel::{Pathdreamer, StructureGenerator, ViewGenerator, WorldModel};

/// Longest instruction passed on; each model cuts it further to its own limit.
const MAX_TOKENS: usize = 200;

/// The checkpoints of a run.
pub struct Models {
    dir: PathBuf,
    tokenizer: InstructionTokenizer,
    follower: Follower,
    compat: Ensemble,
    world: Option<Pathdreamer>,
    files: BTreeMap<String, PathBuf>,
}

impl Models {
    /// Loads `tokenizer.json`, `follower.*`, `compat.*` and (when `world_model`)
    /// `structure_gen.*` and, if present, `view_gen.*` from `dir` (without it the world
    /// model predicts the structure alone).
    pub fn load(dir: &Path, world_model: bool) -> Result<Self> {
        if !dir.is_dir() {
            let what = if dir.exists() {
                "is a file, not a directory"
            } else {
                "does not exist"
            };
            return Err(anyhow!(
                "model directory {} {what} (the checkpoints ship in the repository's models/; pass --models DIR)",
                dir.display()
            ));
        }
        let mut files = BTreeMap::new();
        let mut file = |name: &str| {
            let p = dir.join(name);
            files.insert(name.to_string(), p.clone());
            p
        };
        let tokenizer_file = file("tokenizer.json");
        let tokenizer = InstructionTokenizer::load(&tokenizer_file)?;
        let follower_weights = file("follower.safetensors");
        file("follower.json");
        let (follower, cfg) = Follower::load(&follower_weights, Some(tokenizer.vocab_size()))?;
        check_tokenizer(&tokenizer_file, &follower_weights, &cfg.tokenizer_sha256())?;
        let compat_weights = file("compat.safetensors");
        file("compat.json");
        let compat = Ensemble::load(&compat_weights)?;
        check_tokenizer(&tokenizer_file, &compat_weights, compat.tokenizer_sha256())?;
        // A shard's name is its path beside `compat.safetensors`.
        for shard in compat.shard_files() {
            if let Some(name) = shard.file_name() {
                file(&name.to_string_lossy());
            }
        }
        let world = if world_model {
            let sg = file("structure_gen.safetensors");
            file("structure_gen.json");
            let structure = StructureGenerator::load(&sg)?;
            let vg = dir.join("view_gen.safetensors");
            let views = if vg.is_file() {
                file("view_gen.safetensors");
                file("view_gen.json");
                Some(ViewGenerator::load(&vg, structure.size())?)
            } else {
                None
            };
            Some(Pathdreamer { structure, views })
        } else {
            None
        };
        Ok(Models {
            dir: dir.to_path_buf(),
            tokenizer,
            follower,
            compat,
            world,
            files,
        })
    }

    /// The sha256 of every model file (the world model's only `with_world_model`), for run
    /// configs: a journal written with other checkpoints is not resumed.
    pub fn fingerprints(&self, with_world_model: bool) -> BTreeMap<String, String> {
        self.files
            .iter()
            .filter(|(name, _)| {
                with_world_model
                    || !(name.starts_with("structure_gen") || name.starts_with("view_gen"))
            })
            .map(|(name, path)| (name.clone(), sha256_or_note(path)))
            .collect()
    }

    /// Token ids of an instruction.
    pub fn tokens(&self, text: &str) -> Result<Vec<u32>> {
        self.tokenizer
            .encode(text, MAX_TOKENS)
            .context("tokenizing an instruction")
    }

    /// The follower.
    pub fn follower(&self) -> &Follower {
        &self.follower
    }

    /// The follower as the planner's proposer.
    pub fn proposer(&self) -> &dyn Proposer {
        &self.follower
    }

    /// The compatibility model as the planner's scorer.
    pub fn scorer(&self) -> &dyn Scorer {
        &self.compat
    }

    /// Whether the world model has its second stage (a View Generator).
    pub fn has_view_generator(&self) -> bool {
        self.world.as_ref().is_some_and(|w| w.views.is_some())
    }

    /// A note for a world model that predicts the structure alone (no View Generator in
    /// the directory): its imagined viewpoints have no caption words.
    pub fn structure_only_note(&self) -> Option<String> {
        let world = self.world.as_ref()?;
        world.views.is_none().then(|| {
            format!(
                "no View Generator in {} (view_gen.safetensors): Pathdreamer imagines the structure alone, without caption words",
                self.dir.display()
            )
        })
    }

    /// The world model (loaded only for the `pathdreamer` source).
    pub fn world_model(&self) -> Result<&dyn WorldModel> {
        self.world
            .as_ref()
            .map(|w| w as &dyn WorldModel)
            .ok_or_else(|| anyhow!("the world model was not loaded"))
    }
}

/// Checks that `tokenizer` is the tokenizer the checkpoint `model` was trained with, as the
/// sha256s its records hold (`recorded`; a record without one checks nothing): another
/// tokenizer of the same size would give the model other words under the same ids.
pub fn check_tokenizer(tokenizer: &Path, model: &Path, recorded: &[String]) -> Result<()> {
    if recorded.is_empty() {
        return Ok(());
    }
    let sha =
        sha256_file(tokenizer).with_context(|| format!("cannot read {}", tokenizer.display()))?;
    match recorded.iter().find(|r| **r != sha) {
        None => Ok(()),
        Some(r) => Err(anyhow!(
            "tokenizer {} (sha256 {}) is not the one {} was trained with ({} records sha256 {}); pass that tokenizer",
            tokenizer.display(),
            short(&sha),
            model.display(),
            model.with_extension("json").display(),
            short(r)
        )),
    }
}

/// The first 12 hex digits of a sha256, as tables show them.
fn short(sha: &str) -> &str {
    sha.get(..12).unwrap_or(sha)
}

/// The sha256 of a file, or a note why there is none.
pub fn sha256_or_note(path: &Path) -> String {
    sha256_file(path).unwrap_or_else(|e| format!("unreadable: {e}"))
}
