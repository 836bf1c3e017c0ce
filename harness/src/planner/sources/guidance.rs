//! `--obs guidance`: the world model's re-projection alone, no learned generator — the
//! structure and language guidance of the real observations and of earlier guidance along
//! the candidate (unseen pixels void, unseen views blank). Not in the paper: it tells what
//! Pathdreamer's generators add to plain geometry.

use worldmodel::GuidanceOnly;

use super::registry::{Needs, SourceInfo, SourceKind, Tier};
use super::WorldModelSource;

/// The registry's entry.
pub const SOURCE: SourceKind = SourceKind::new(&SourceInfo {
    name: "guidance",
    paper_name: "Re-projection only",
    help: "The world model's re-projection alone, no learned generator: the structure and language guidance of the real observations and of earlier guidance along the candidate (unseen pixels void, unseen views blank)",
    tier: Tier::Ablation,
    needs: Needs::GuidanceOnly,
    paper: None,
    build: |parts| {
        Ok(Box::new(WorldModelSource {
            model: parts.world_model.unwrap_or(&GuidanceOnly),
            truth: parts.truth,
        }))
    },
});
