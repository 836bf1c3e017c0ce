//! `--obs pathdreamer`: the shipped world model's prediction from the episode's real
//! observations so far plus its own earlier predictions along the candidate, both stages
//! ([`super::WorldModelSource`] over [`worldmodel::Pathdreamer`]).

use anyhow::anyhow;

use super::registry::{Needs, SourceInfo, SourceKind, Tier};
use super::WorldModelSource;

/// The registry's entry.
pub const SOURCE: SourceKind = SourceKind::new(&SourceInfo {
    name: "pathdreamer",
    paper_name: "Pathdreamer",
    help: "The world model's prediction from the episode's real observations so far plus its own earlier predictions along the candidate",
    tier: Tier::WorldModel,
    needs: Needs::ShippedWorldModel,
    paper: Some([
        [6.55, 39.9, 38.3, 54.6, 35.2],
        [5.8, 46.5, 43.9, 59.1, 41.2],
        [5.32, 50.4, 47.3, 61.8, 44.4],
    ]),
    build: |parts| {
        let model = parts
            .world_model
            .ok_or_else(|| anyhow!("the pathdreamer source needs the world model"))?;
        Ok(Box::new(WorldModelSource {
            model,
            truth: parts.truth,
        }))
    },
});
