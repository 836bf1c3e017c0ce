//! A source added the way every source is: this file and one line in
//! [`super::registry::SOURCES`] (there for test builds only, so that `--obs` stays the
//! shipped five). It observes every unvisited viewpoint as the episode's first real
//! panorama; `crate::option_tests` finds it in `--obs`'s help and in Table 3.

use anyhow::{anyhow, Result};
use r2r::Node;

use super::registry::{Needs, SourceInfo, SourceKind, Tier};
use super::{Imagined, ObservationSource, Visited};

/// The registry's entry.
pub const SOURCE: SourceKind = SourceKind::new(&SourceInfo {
    name: "start",
    paper_name: "Start pano",
    help: "The real panorama of the episode's start, wherever the candidate goes",
    tier: Tier::Baseline,
    needs: Needs::Nothing,
    paper: None,
    build: |_| Ok(Box::new(StartSource)),
});

/// The episode's first real panorama.
pub struct StartSource;

impl ObservationSource for StartSource {
    fn imagine(
        &self,
        visited: &Visited<'_>,
        _: &[Node],
        _: &dyn Fn(usize) -> Result<Imagined>,
    ) -> Result<Imagined> {
        let start = *visited
            .nodes()
            .first()
            .ok_or_else(|| anyhow!("no visited viewpoint"))?;
        let features = visited.features(start)?;
        Ok(Imagined {
            features,
            prediction: None,
        })
    }
}
