//! `--obs blank`: a blank panorama, nothing annotated anywhere (the paper's "Blank pano").

use anyhow::Result;
use r2r::observation::features::{view_features, Features};
use r2r::observation::pano::SemanticPano;
use r2r::observation::store::GroundTruth;
use r2r::Node;

use super::registry::{Needs, SourceInfo, SourceKind, Tier};
use super::{Imagined, ObservationSource, Visited};

/// The registry's entry.
pub const SOURCE: SourceKind = SourceKind::new(&SourceInfo {
    name: "blank",
    paper_name: "Blank pano",
    help: "A blank panorama",
    tier: Tier::Baseline,
    needs: Needs::Nothing,
    paper: Some([
        [7.29, 35.9, 33.7, 50.9, 31.5],
        [6.65, 40.0, 37.2, 53.3, 34.8],
        [6.48, 41.9, 38.8, 54.2, 36.1],
    ]),
    build: |parts| Ok(Box::new(BlankSource::new(parts.truth))),
});

/// A blank panorama: nothing annotated anywhere.
pub struct BlankSource {
    features: Features,
}

impl BlankSource {
    /// The blank features of `truth`'s panorama size.
    pub fn new(truth: &GroundTruth) -> Self {
        let blank = SemanticPano::blank(truth.settings().size);
        BlankSource {
            features: Features::from(view_features(&blank, truth.frusta())),
        }
    }
}

impl ObservationSource for BlankSource {
    fn imagine(
        &self,
        _: &Visited<'_>,
        _: &[Node],
        _: &dyn Fn(usize) -> Result<Imagined>,
    ) -> Result<Imagined> {
        Ok(Imagined {
            features: self.features.clone(),
            prediction: None,
        })
    }
}
