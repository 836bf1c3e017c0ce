//! The per-step input of the trajectory encoder.
//!
//! Step `t` of a trajectory of `n` viewpoints describes viewpoint `t` and the move out of it.
//! The direction of travel is the heading/elevation toward viewpoint `t + 1`; at the last
//! viewpoint (where the agent stops) it is the direction it arrived in, and a trajectory of
//! one viewpoint looks along heading 0. The observation is read in the egocentric frame of
//! that direction, so that "the bed on your left" means the same thing whichever way the
//! building is laid out in world coordinates.
//!
//! | offset | numbers | meaning |
//! |---|---|---|
//! | `0` | 41 | the features of the view nearest the direction of travel ([`r2r::geometry::nearest_view`]) |
//! | `41` | 4 x 41 | the mean features of the 9 views (3 headings x 3 elevations) of each egocentric sector: front (travel heading ±30°), right, back, left |
//! | `205` | 1 | sin of the heading change from the arriving direction (0 at the start, whose arriving direction is unknown) |
//! | `206` | 1 | cos of the heading change |
//! | `207` | 1 | sin of the elevation of travel |
//! | `208` | 1 | sin of the elevation change |
//! | `209` | 1 | step length in metres / [`LENGTH_SCALE`] (0 at the last viewpoint) |
//! | `210` | 1 | 1 at the start viewpoint |
//! | `211` | 1 | 1 at the last viewpoint (the stop) |
//! | `212` | 1 | the step's index / 10 |
//!
//! With blank observations the first 205 numbers are zero and only the geometry remains.

use r2r::geometry::nearest_view;
use r2r::observation::features::{FEATURES_PER_VIEW, FEATURE_DIM};
use r2r::{NavGraph, Node};

use crate::{CompatError, TrajectoryInput};

/// Egocentric heading sectors.
pub const SECTORS: usize = 4;
/// Numbers of observation per step.
pub const OBS_DIM: usize = FEATURES_PER_VIEW * (1 + SECTORS);
/// Geometry numbers per step.
pub const GEO_DIM: usize = 8;
/// Numbers per step.
pub const STEP_DIM: usize = OBS_DIM + GEO_DIM;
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

/// Writes the `STEP_DIM` numbers of every step of `traj` into `out` (`nodes.len() *
/// STEP_DIM` numbers). Checks the nodes against the graph and the feature sizes.
pub fn write_steps(
    graph: &NavGraph,
    traj: &TrajectoryInput<'_>,
    out: &mut [f32],
) -> Result<(), CompatError> {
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
    if let Some(&bad) = traj.nodes.iter().find(|&&v| v as usize >= graph.len()) {
        return Err(CompatError::Input(format!(
            "node {bad} is not a viewpoint of scan {} ({} viewpoints)",
            graph.scan(),
            graph.len()
        )));
    }
    if out.len() != n * STEP_DIM {
        return Err(CompatError::Input(format!(
            "step buffer of {} numbers for {n} steps",
            out.len()
        )));
    }
    let dirs = directions(graph, traj.nodes);
    for (t, (row, ((h, e), (h0, e0)))) in out.chunks_exact_mut(STEP_DIM).zip(dirs).enumerate() {
        let f = &traj.features[t];
        check_features(f)?;
        let view = |ix: usize| &f[ix * FEATURES_PER_VIEW..(ix + 1) * FEATURES_PER_VIEW];
        row[..FEATURES_PER_VIEW].copy_from_slice(view(nearest_view(h, e)));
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
    if !r2r::observation::v2::is_feature_len(f.len()) {
        return Err(CompatError::Input(format!(
            "observation features have {} numbers, expected {} or {FEATURE_DIM}",
            f.len(),
            r2r::observation::v2::V2_FEATURE_DIM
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
        let feats: Vec<crate::Features> = nodes.iter().map(|_| f.clone().into()).collect();
        let mut out = vec![0.0; nodes.len() * STEP_DIM];
        write_steps(
            &g,
            &TrajectoryInput {
                nodes: &nodes,
                features: &feats,
            },
            &mut out,
        )
        .unwrap();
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
