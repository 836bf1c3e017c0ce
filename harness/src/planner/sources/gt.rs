//! `--obs gt`: the real panorama of each future viewpoint, the one source that reads the
//! ground truth of viewpoints not yet visited (an upper bound, not an agent).

use anyhow::{anyhow, Result};
use r2r::observation::features::Features;
use r2r::observation::store::GroundTruth;
use r2r::Node;

use super::registry::{Needs, SourceInfo, SourceKind, Tier};
use super::{target, Imagined, ObservationSource, Visited};

/// The registry's entry.
pub const SOURCE: SourceKind = SourceKind::new(&SourceInfo {
    name: "gt",
    paper_name: "Ground truth",
    help: "The real panorama of each future viewpoint (an upper bound: it peeks)",
    tier: Tier::UpperBound,
    needs: Needs::FutureGroundTruth,
    paper: Some([
        [5.80, 44.6, 42.7, 58.9, 39.4],
        [4.95, 54.3, 51.3, 64.9, 48.3],
        [4.44, 59.3, 55.8, 67.9, 52.7],
    ]),
    build: |parts| Ok(Box::new(GroundTruthSource { truth: parts.truth })),
});

/// The real panorama of each future viewpoint.
pub struct GroundTruthSource<'a> {
    /// The ground truth of every viewpoint.
    pub truth: &'a GroundTruth,
}

impl ObservationSource for GroundTruthSource<'_> {
    fn imagine(
        &self,
        visited: &Visited<'_>,
        imagined: &[Node],
        _: &dyn Fn(usize) -> Result<Imagined>,
    ) -> Result<Imagined> {
        let node = target(imagined)?;
        let scan = visited.scan();
        let features = self
            .truth
            .layered_features(scan, node)
            .ok_or_else(|| anyhow!("no features for node {node} of {scan}"))?;
        Ok(Imagined {
            features: Features::from(features),
            prediction: None,
        })
    }
}
