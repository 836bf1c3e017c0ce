//! `--obs repeated`: the last real panorama, wherever the candidate goes (the paper's
//! "Repeated pano").

use anyhow::{anyhow, Result};
use r2r::Node;

use super::registry::{Needs, SourceInfo, SourceKind, Tier};
use super::{Imagined, ObservationSource, Visited};

/// The registry's entry.
pub const SOURCE: SourceKind = SourceKind::new(&SourceInfo {
    name: "repeated",
    paper_name: "Repeated pano",
    help: "The last real panorama, repeated",
    tier: Tier::Baseline,
    needs: Needs::Nothing,
    paper: Some([
        [6.75, 35.7, 33.8, 52.0, 31.2],
        [6.76, 36.8, 34.0, 51.8, 31.7],
        [6.25, 40.6, 37.7, 55.6, 35.2],
    ]),
    build: |_| Ok(Box::new(RepeatedSource)),
});

/// The last real panorama, wherever the candidate goes.
pub struct RepeatedSource;

impl ObservationSource for RepeatedSource {
    fn imagine(
        &self,
        visited: &Visited<'_>,
        _: &[Node],
        _: &dyn Fn(usize) -> Result<Imagined>,
    ) -> Result<Imagined> {
        let last = *visited
            .nodes()
            .last()
            .ok_or_else(|| anyhow!("no visited viewpoint"))?;
        Ok(Imagined {
            features: visited.features(last)?,
            prediction: None,
        })
    }
}
