//! Fixed observations: what the follower and the compatibility model observe when no
//! observation source imagines anything (agent evaluation, training, the compatibility
//! model's evaluation) — the ground truth of every viewpoint in all its layers, one layer of
//! it with the others blanked (the per-layer ablations), or a blank everywhere (geometry
//! only).
//!
//! Every kind gives the layered features of [`super::layered`] ([`LAYERED_FEATURE_DIM`] numbers), so that a
//! model reads the same layout whatever it is shown; a model trained on the structure alone
//! reads the structure block, which is the v1 layout.

use std::collections::BTreeMap;
use std::str::FromStr;

use rayon::prelude::*;

use super::features::Features;
use super::layered::{self, Observation, DETECTION_OFFSET, LANGUAGE_OFFSET, LAYERED_FEATURE_DIM};
use super::store::GroundTruth;
use crate::error::{Error, Result};
use crate::navgraph::{NavGraph, Node};

/// Which fixed observations (`--obs` of the commands that read them).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObservationKind {
    /// The ground truth, all layers.
    Gt,
    /// Nothing seen anywhere: all layers blank.
    Blank,
    /// The ground-truth structure layer; language and detections blank.
    Structure,
    /// The ground-truth language layer (captions); structure and detections blank.
    Language,
    /// The ground-truth detection layer; structure and language blank.
    Detections,
}

impl ObservationKind {
    /// Every kind, in the order of an ablation table.
    pub const ALL: [ObservationKind; 5] = [
        ObservationKind::Gt,
        ObservationKind::Blank,
        ObservationKind::Structure,
        ObservationKind::Language,
        ObservationKind::Detections,
    ];

    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ObservationKind::Gt => "gt",
            ObservationKind::Blank => "blank",
            ObservationKind::Structure => "structure",
            ObservationKind::Language => "language",
            ObservationKind::Detections => "detections",
        }
    }

    /// What the kind shows, for help texts.
    pub fn help(self) -> &'static str {
        match self {
            ObservationKind::Gt => "The ground truth, every layer",
            ObservationKind::Blank => {
                "Blank everywhere (the ablation: what the model does without seeing)"
            }
            ObservationKind::Structure => {
                "The ground-truth structure layer only (language and detections blank)"
            }
            ObservationKind::Language => {
                "The ground-truth captions only (structure and detections blank)"
            }
            ObservationKind::Detections => {
                "The ground-truth detections only (structure and language blank)"
            }
        }
    }

    /// Which blocks of the layered features it keeps: structure, language, detections.
    pub fn keeps(self) -> [bool; 3] {
        match self {
            ObservationKind::Gt => [true, true, true],
            ObservationKind::Blank => [false, false, false],
            ObservationKind::Structure => [true, false, false],
            ObservationKind::Language => [false, true, false],
            ObservationKind::Detections => [false, false, true],
        }
    }

    /// Whether it reads the ground truth at all.
    pub fn needs_ground_truth(self) -> bool {
        self != ObservationKind::Blank
    }

    /// Blanks (zeroes) the blocks of `features` that this kind does not keep; a structure-only
    /// vector loses nothing but what it holds.
    pub fn mask(self, features: &mut [f32]) {
        let blocks = [
            0..LANGUAGE_OFFSET,
            LANGUAGE_OFFSET..DETECTION_OFFSET,
            DETECTION_OFFSET..LAYERED_FEATURE_DIM,
        ];
        for (keep, range) in self.keeps().into_iter().zip(blocks) {
            if !keep {
                let end = range.end.min(features.len());
                if let Some(block) = features.get_mut(range.start.min(end)..end) {
                    block.fill(0.0);
                }
            }
        }
    }
}

impl FromStr for ObservationKind {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        ObservationKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                Error::Invalid(format!(
                    "unknown observations {s:?}: expected gt, blank, structure, language or detections"
                ))
            })
    }
}

impl std::fmt::Display for ObservationKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The features of a blank observation (all zeros), through the same function as every
/// other observation.
pub fn blank_features() -> Features {
    let size = super::pano::PanoSize::DEFAULT;
    layered::features(&Observation::BLANK, &super::pano::Frusta::new(size)).into()
}

/// Features of every viewpoint of every scan, of one [`ObservationKind`].
#[derive(Debug, Clone)]
pub struct Observations {
    kind: ObservationKind,
    per_scan: BTreeMap<String, Vec<Features>>,
    blank: Features,
}

impl Observations {
    /// The observations of `kind` of every viewpoint of `graphs` (each must be in `gt`;
    /// `gt` may be `None` only for [`ObservationKind::Blank`]).
    pub fn new(
        kind: ObservationKind,
        gt: Option<&GroundTruth>,
        graphs: &BTreeMap<String, NavGraph>,
    ) -> Result<Self> {
        let blank = blank_features();
        let Some(gt) = gt.filter(|_| kind.needs_ground_truth()) else {
            if kind.needs_ground_truth() {
                return Err(Error::Invalid(format!(
                    "observations {kind} need the ground truth"
                )));
            }
            return Ok(Observations {
                kind,
                per_scan: BTreeMap::new(),
                blank,
            });
        };
        let per_scan = graphs
            .par_iter()
            .map(|(scan, g)| {
                let feats = (0..g.len() as Node)
                    .map(|n| {
                        let mut f = gt.layered_features(scan, n).ok_or_else(|| {
                            Error::Invalid(format!(
                                "no ground-truth observation of viewpoint {} of scan {scan}",
                                g.id(n)
                            ))
                        })?;
                        kind.mask(&mut f);
                        Ok(Features::from(f))
                    })
                    .collect::<Result<Vec<_>>>()?;
                Ok((scan.clone(), feats))
            })
            .collect::<Result<BTreeMap<_, _>>>()?;
        Ok(Observations {
            kind,
            per_scan,
            blank,
        })
    }

    /// Ground-truth features, all layers, of every viewpoint of `graphs`.
    pub fn ground_truth(gt: &GroundTruth, graphs: &BTreeMap<String, NavGraph>) -> Result<Self> {
        Self::new(ObservationKind::Gt, Some(gt), graphs)
    }

    /// Blank features everywhere.
    pub fn blank() -> Self {
        Observations {
            kind: ObservationKind::Blank,
            per_scan: BTreeMap::new(),
            blank: blank_features(),
        }
    }

    /// Which observations these are.
    pub fn kind(&self) -> ObservationKind {
        self.kind
    }

    /// The features of a viewpoint (blank ones where there is no ground truth).
    pub fn get(&self, scan: &str, node: Node) -> Features {
        self.per_scan
            .get(scan)
            .and_then(|v| v.get(node as usize))
            .cloned()
            .unwrap_or_else(|| self.blank.clone())
    }

    /// The features of each node of a trajectory.
    pub fn along(&self, scan: &str, nodes: &[Node]) -> Vec<Features> {
        nodes.iter().map(|&n| self.get(scan, n)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observation::features::{view_features, FEATURE_DIM};
    use crate::observation::pano::{Frusta, PanoSize, SemanticPano};

    #[test]
    fn names_round_trip_and_unknown_names_are_refused() {
        for k in ObservationKind::ALL {
            assert_eq!(k.name().parse::<ObservationKind>().unwrap(), k);
        }
        let err = "pathdreamer".parse::<ObservationKind>().unwrap_err();
        assert!(err.to_string().contains("pathdreamer"), "{err}");
    }

    #[test]
    fn each_layer_kind_keeps_its_block_only() {
        let all: Vec<f32> = (0..LAYERED_FEATURE_DIM).map(|i| 1.0 + i as f32).collect();
        let kept = |k: ObservationKind| {
            let mut f = all.clone();
            k.mask(&mut f);
            [
                f[..LANGUAGE_OFFSET].iter().all(|&x| x != 0.0),
                f[LANGUAGE_OFFSET..DETECTION_OFFSET]
                    .iter()
                    .all(|&x| x != 0.0),
                f[DETECTION_OFFSET..].iter().all(|&x| x != 0.0),
            ]
        };
        for k in ObservationKind::ALL {
            assert_eq!(kept(k), k.keeps(), "{k}");
        }
        // A structure-only vector is left as it is by the kinds that keep the structure.
        let mut s = vec![2.0; FEATURE_DIM];
        ObservationKind::Structure.mask(&mut s);
        assert!(s.iter().all(|&x| x == 2.0));
        ObservationKind::Language.mask(&mut s);
        assert!(s.iter().all(|&x| x == 0.0));
    }

    #[test]
    fn blank_features_are_a_blank_panoramas_structure_and_nothing_else() {
        let b = blank_features();
        assert_eq!(b.len(), LAYERED_FEATURE_DIM);
        let size = PanoSize::DEFAULT;
        let v1 = view_features(&SemanticPano::blank(size), &Frusta::new(size));
        assert_eq!(&b[..FEATURE_DIM], v1.as_slice());
        assert!(b.iter().all(|&x| x == 0.0));
        assert_eq!(Observations::blank().get("any", 3), b);
        assert!(Observations::new(ObservationKind::Gt, None, &BTreeMap::new()).is_err());
    }
}
