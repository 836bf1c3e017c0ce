//! Fixed observations: the ground-truth features of every viewpoint, or a blank panorama's
//! features everywhere (the ablation: geometry only). What the follower and the
//! compatibility model observe when no observation source imagines anything (agent
//! evaluation, training, the compatibility model's evaluation).

use std::collections::BTreeMap;
use std::str::FromStr;

use r2r::observation::features::view_features;
use r2r::observation::pano::{Frusta, PanoSize, SemanticPano};
use r2r::observation::store::GroundTruth;
use r2r::{NavGraph, Node};

use crate::{AgentError, Features};

/// Which fixed observations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObservationKind {
    /// The ground-truth semantic panoramas' features.
    Gt,
    /// The features of a blank panorama at every viewpoint.
    Blank,
}

impl ObservationKind {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ObservationKind::Gt => "gt",
            ObservationKind::Blank => "blank",
        }
    }
}

impl FromStr for ObservationKind {
    type Err = AgentError;
    fn from_str(s: &str) -> Result<Self, AgentError> {
        match s {
            "gt" => Ok(ObservationKind::Gt),
            "blank" => Ok(ObservationKind::Blank),
            _ => Err(AgentError::Other(format!(
                "unknown observations {s:?}: expected gt or blank"
            ))),
        }
    }
}

impl std::fmt::Display for ObservationKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The features of a blank panorama (all void), through the same function as every other
/// observation source.
pub fn blank_features() -> Features {
    let size = PanoSize::DEFAULT;
    view_features(&SemanticPano::blank(size), &Frusta::new(size)).into()
}

/// Features of every included viewpoint of every scan.
#[derive(Debug, Clone)]
pub struct Observations {
    kind: ObservationKind,
    per_scan: BTreeMap<String, Vec<Features>>,
    blank: Features,
}

impl Observations {
    /// Ground-truth features of every viewpoint of `graphs` (each must be in `gt`).
    pub fn ground_truth(
        gt: &GroundTruth,
        graphs: &BTreeMap<String, NavGraph>,
    ) -> Result<Self, AgentError> {
        let mut per_scan = BTreeMap::new();
        for (scan, g) in graphs {
            let feats = (0..g.len() as Node)
                .map(|n| {
                    gt.features(scan, n).map(Features::from).ok_or_else(|| {
                        AgentError::Other(format!(
                            "no ground-truth observation of viewpoint {} of scan {scan}",
                            g.id(n)
                        ))
                    })
                })
                .collect::<Result<Vec<_>, _>>()?;
            per_scan.insert(scan.clone(), feats);
        }
        Ok(Observations {
            kind: ObservationKind::Gt,
            per_scan,
            blank: blank_features(),
        })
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
