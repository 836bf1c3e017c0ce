//! The per-step input of the trajectory encoder.
//!
//! Step `t` of a trajectory of `n` viewpoints describes viewpoint `t` and the move out of it.
//! The direction of travel is the heading/elevation toward viewpoint `t + 1`; at the last
//! viewpoint (where the agent stops) it is the direction it arrived in, and a trajectory of
//! one viewpoint looks along heading 0. The observation is read in the egocentric frame of
//! that direction, so that "the bed on your left" means the same thing whichever way the
//! building is laid out in world coordinates. A step is [`OBS_DIM`] observation numbers and
//! [`GEO_DIM`] geometry numbers, then, for a model that reads every layer ([`STEP_DIM_V2`]),
//! the language block (512) and the detection block (80) of the view nearest the direction of
//! travel, as in [`r2r::observation::layered`] (0 in features holding the structure alone). With
//! blank observations every observation number is zero and only the geometry remains.

use r2r::geometry::nearest_view;
use r2r::observation::coco::NUM_COCO;
use r2r::observation::features::{FEATURES_PER_VIEW, FEATURE_DIM};
use r2r::observation::language::MAX_WORDS;
use r2r::observation::layered::{detection_view, language_view};
use r2r::{NavGraph, Node};

use crate::{CompatError, TrajectoryInput};

/// Egocentric heading sectors.
pub const SECTORS: usize = 4;
/// Numbers of observation per step: at offset 0 the [`FEATURES_PER_VIEW`] (41) features of
/// the view nearest the direction of travel ([`r2r::geometry::nearest_view`]), then at 41 the
/// mean features of the 9 views (3 headings x 3 elevations) of each of the [`SECTORS`]
/// egocentric sectors: front (travel heading ±30°), right, back, left.
pub const OBS_DIM: usize = FEATURES_PER_VIEW * (1 + SECTORS);
/// Geometry numbers per step, after the observation's [`OBS_DIM`] (205):
///
/// | offset | meaning |
/// |---|---|
/// | `205` | sin of the heading change from the arriving direction (0 at the start, whose arriving direction is unknown) |
/// | `206` | cos of the heading change |
/// | `207` | sin of the elevation of travel |
/// | `208` | sin of the elevation change |
/// | `209` | step length in metres / [`LENGTH_SCALE`] (0 at the last viewpoint) |
/// | `210` | 1 at the start viewpoint |
/// | `211` | 1 at the last viewpoint (the stop) |
/// | `212` | the step's index / 10 |
pub const GEO_DIM: usize = 8;
/// Numbers per step of a model that reads the structure alone.
pub const STEP_DIM: usize = OBS_DIM + GEO_DIM;
/// Numbers per step of a model that reads every layer: the direction-of-travel view's
/// caption words and detections follow.
pub const STEP_DIM_V2: usize = STEP_DIM + MAX_WORDS + NUM_COCO;

/// Whether a model can read `step_dim` numbers per step.
pub fn is_step_dim(step_dim: usize) -> bool {
    step_dim == STEP_DIM || step_dim == STEP_DIM_V2
}
/// Step lengths are divided by this (R2R steps are about 2 m).
pub const LENGTH_SCALE: f64 = 2.0;

/// The direction (heading, elevation) out of each node of a trajectory, and into it.
fn directions(graph: &NavGraph, nodes: &[Node]) -> Vec<((f64, f64), (f64, f64))> {
    let n = nodes.len();
    let step = |i: usize| {
        (
            graph.heading(nodes[i], nodes[i + 1]),
            graph.elevation(nodes[i], nodes[i + 1]),
        )
    };
    (0..n)
        .map(|t| {
            let out = if t + 1 < n {
                step(t)
            } else if t > 0 {
                step(t - 1)
            } else {
                (0.0, 0.0)
            };
            let arrive = if t > 0 { step(t - 1) } else { out };
            (out, arrive)
        })
        .collect()
}

/// The direction of travel (heading, elevation) out of each node of a trajectory, as the
/// trajectory encoder reads it; checks the nodes against the graph.
pub(crate) fn travel_directions(
    graph: &NavGraph,
    nodes: &[Node],
) -> Result<Vec<(f64, f64)>, CompatError> {
    check_nodes(graph, nodes)?;
    Ok(directions(graph, nodes)
        .into_iter()
        .map(|(out, _)| out)
        .collect())
}

fn check_nodes(graph: &NavGraph, nodes: &[Node]) -> Result<(), CompatError> {
    match nodes.iter().find(|&&v| v as usize >= graph.len()) {
        Some(&bad) => Err(CompatError::Input(format!(
            "node {bad} is not a viewpoint of scan {} ({} viewpoints)",
            graph.scan(),
            graph.len()
        ))),
        None => Ok(()),
    }
}

/// Writes the `step_dim` numbers ([`STEP_DIM`] or [`STEP_DIM_V2`]) of every step of `traj`
/// into `out` (`nodes.len() * step_dim` numbers). Checks the nodes against the graph and the
/// feature sizes.
pub fn write_steps(
    graph: &NavGraph,
    traj: &TrajectoryInput<'_>,
    step_dim: usize,
    out: &mut [f32],
) -> Result<(), CompatError> {
    if !is_step_dim(step_dim) {
        return Err(CompatError::Input(format!(
            "{step_dim} numbers per step: expected {STEP_DIM} or {STEP_DIM_V2}"
        )));
    }
    let n = traj.nodes.len();
    if n == 0 {
        return Err(CompatError::Input("a trajectory has no viewpoints".into()));
    }
    if traj.features.len() != n {
        return Err(CompatError::Input(format!(
            "a trajectory has {n} viewpoints but {} feature vectors",
            traj.features.len()
        )));
    }
    check_nodes(graph, traj.nodes)?;
    if out.len() != n * step_dim {
        return Err(CompatError::Input(format!(
            "step buffer of {} numbers for {n} steps",
            out.len()
        )));
    }
    let dirs = directions(graph, traj.nodes);
    for (t, (row, ((h, e), (h0, e0)))) in out.chunks_exact_mut(step_dim).zip(dirs).enumerate() {
        let f = &traj.features[t];
        check_features(f)?;
        let view = |ix: usize| &f[ix * FEATURES_PER_VIEW..(ix + 1) * FEATURES_PER_VIEW];
        let travel = nearest_view(h, e);
        row[..FEATURES_PER_VIEW].copy_from_slice(view(travel));
        if step_dim == STEP_DIM_V2 {
            let (lang, det) = row[STEP_DIM..].split_at_mut(MAX_WORDS);
            for (dst, src) in [
                (lang, language_view(f, travel)),
                (det, detection_view(f, travel)),
            ] {
                if src.len() == dst.len() {
                    dst.copy_from_slice(src);
                } else {
                    dst.fill(0.0);
                }
            }
        }
        let h_ix = (h.to_degrees() / 30.0).round().rem_euclid(12.0) as usize;
        for s in 0..SECTORS {
            let dst = &mut row[FEATURES_PER_VIEW * (1 + s)..FEATURES_PER_VIEW * (2 + s)];
            dst.fill(0.0);
            for k in 0..3 {
                // Sector s covers relative headings 3s-1, 3s, 3s+1 (in 30° steps, clockwise).
                let rel = (3 * s + 12 + k - 1) % 12;
                let hi = (h_ix + rel) % 12;
                for elev in 0..3 {
                    for (d, &x) in dst.iter_mut().zip(view(elev * 12 + hi)) {
                        *d += x / 9.0;
                    }
                }
            }
        }
        let g = &mut row[OBS_DIM..];
        let (s, c) = (h - h0).sin_cos();
        g[0] = s as f32;
        g[1] = c as f32;
        g[2] = e.sin() as f32;
        g[3] = (e - e0).sin() as f32;
        g[4] = if t + 1 < n {
            (graph.edge_length(traj.nodes[t], traj.nodes[t + 1]) / LENGTH_SCALE) as f32
        } else {
            0.0
        };
        g[5] = f32::from(u8::from(t == 0));
        g[6] = f32::from(u8::from(t + 1 == n));
        g[7] = t as f32 / 10.0;
    }
    Ok(())
}

/// Checks that a feature vector is one viewpoint's (v2, or the structure block alone: this
/// model reads the structure block, which both begin with).
fn check_features(f: &[f32]) -> Result<(), CompatError> {
    if !r2r::observation::layered::is_feature_len(f.len()) {
        return Err(CompatError::Input(format!(
            "observation features have {} numbers, expected {} or {FEATURE_DIM}",
            f.len(),
            r2r::observation::layered::LAYERED_FEATURE_DIM
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use r2r::observation::features::FEATURE_DIM;

    #[test]
    fn sector_layout_is_egocentric() {
        // A corridor along +y: heading 0 everywhere.
        let dir = tempfile::tempdir().unwrap();
        r2r::synthetic::write(dir.path(), 1).unwrap();
        let data = r2r::DataDir::open(dir.path()).unwrap();
        let g = r2r::connectivity::load_graph(&data, "synthB").unwrap();
        let nodes = [0u32, 1, 2];
        // Mark view with heading index 3 (90°, to the right of +y) at elevation 0.
        let mut f = vec![0.0f32; FEATURE_DIM];
        f[(12 + 3) * FEATURES_PER_VIEW] = 9.0;
        let feats: Vec<r2r::observation::features::Features> =
            nodes.iter().map(|_| f.clone().into()).collect();
        let mut out = vec![0.0; nodes.len() * STEP_DIM];
        let traj = TrajectoryInput {
            nodes: &nodes,
            features: &feats,
        };
        write_steps(&g, &traj, STEP_DIM, &mut out).unwrap();
        // The layered layout begins with the same numbers; structure-only features leave the
        // language and detection blocks 0, layered features fill them from the travel view.
        let mut v2 = vec![1.0; nodes.len() * STEP_DIM_V2];
        write_steps(&g, &traj, STEP_DIM_V2, &mut v2).unwrap();
        assert_eq!(&v2[..STEP_DIM], &out[..STEP_DIM]);
        assert!(v2[STEP_DIM..STEP_DIM_V2].iter().all(|&x| x == 0.0));
        let mut f2 = vec![0.0f32; r2r::observation::layered::LAYERED_FEATURE_DIM];
        // Heading 0, elevation 0 is view 12; word 7 of its caption.
        f2[r2r::observation::layered::LANGUAGE_OFFSET + 12 * MAX_WORDS + 7] = 1.0;
        let feats2: Vec<r2r::observation::features::Features> =
            nodes.iter().map(|_| f2.clone().into()).collect();
        let traj2 = TrajectoryInput {
            nodes: &nodes,
            features: &feats2,
        };
        write_steps(&g, &traj2, STEP_DIM_V2, &mut v2).unwrap();
        assert_eq!(v2[STEP_DIM + 7], 1.0);
        assert_eq!(v2[STEP_DIM..STEP_DIM_V2].iter().sum::<f32>(), 1.0);
        assert!(write_steps(&g, &traj2, STEP_DIM + 1, &mut v2).is_err());
        let row = &out[..STEP_DIM];
        // The right sector (1) holds it, the others do not.
        assert!((row[FEATURES_PER_VIEW * 2] - 1.0).abs() < 1e-6);
        for s in [0usize, 2, 3] {
            assert_eq!(row[FEATURES_PER_VIEW * (1 + s)], 0.0);
        }
        // Start and stop flags, zero length at the stop.
        assert_eq!(row[OBS_DIM + 5], 1.0);
        let last = &out[2 * STEP_DIM..];
        assert_eq!(last[OBS_DIM + 6], 1.0);
        assert_eq!(last[OBS_DIM + 4], 0.0);
        assert!(out[STEP_DIM + OBS_DIM + 4] > 0.5);
    }
}
