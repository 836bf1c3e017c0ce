//! How fast the world model runs on this machine (`worldmodel bench`): predictions per
//! second at batch 1 and 16 beside a matmul peak, the time of the point cloud's
//! re-projection, and whether batching changes a prediction's bits.

use std::time::Instant;

use anyhow::{bail, Result};
use r2r::stats::quantile;
use r2r::Split;
use serde::Serialize;
use std::sync::Arc;
use worldmodel::structure_gen::net::matmul_peak_gflops;

use worldmodel::language::dense;
use worldmodel::structure_gen::Latent;
use worldmodel::{
    BoxFill, Guidance, GuidanceOnly, NearestNeighbor, Pathdreamer, PointCloud, WorldModel,
};

use super::World;
use crate::markdown::Table;

/// The throughput of one model at one batch size.
#[derive(Debug, Serialize)]
pub struct Throughput {
    /// The model.
    pub model: &'static str,
    /// Predictions per call.
    pub batch: usize,
    /// Predictions per second (median call).
    pub predictions_per_s: f64,
    /// Achieved GFLOP/s (the generators only).
    pub gflops: Option<f64>,
}

/// Whether a batch predicts what each of its targets alone predicts, bit for bit.
///
/// Why: the planner's memo hands one prediction to every episode that asks for the same
/// future, so a planner that batched its requests would keep its records only if a
/// prediction did not depend on the batch it was made in.
#[derive(Debug, Serialize)]
pub struct BatchInvariance {
    /// Predictions per call.
    pub batch: usize,
    /// Of them, those bit-identical (structure and language) to the same target at batch 1.
    pub identical: usize,
    /// The largest absolute difference of any predicted number (class probability, depth,
    /// word probability).
    pub max_abs_diff: f32,
}

/// The measurements.
#[derive(Debug, Serialize)]
pub struct Report {
    /// rayon's threads.
    pub threads: usize,
    /// The best 1024×1024 f32 matmul rate.
    pub matmul_peak_gflops: f64,
    /// The Structure Generator's work per prediction.
    pub sg_gflop_per_prediction: f64,
    /// The View Generator's work per prediction (none without one).
    pub vg_gflop_per_prediction: Option<f64>,
    /// Views in the re-projected history.
    pub reprojection_history_views: usize,
    /// Points in the history's cloud, on average.
    pub reprojection_points: usize,
    /// Median re-projection time.
    pub reprojection_ms_median: f64,
    /// 90th percentile of the re-projection time.
    pub reprojection_ms_p90: f64,
    /// Median time to clone a cloud, add a predicted panorama and re-project.
    pub clone_and_add_predicted_ms_median: f64,
    /// Every model at batch 1 and 16.
    pub throughput: Vec<Throughput>,
    /// Both stages at batch 2, 4, 8 and 16 against batch 1.
    pub batch_invariance: Vec<BatchInvariance>,
}

/// Compares `model`'s predictions for the first 2, 4, 8 and 16 of `guidance` (as many as
/// there are) with its predictions one target at a time.
fn batch_invariance(model: &dyn WorldModel, guidance: &[Guidance]) -> Result<Vec<BatchInvariance>> {
    let single = guidance
        .iter()
        .map(|g| {
            model
                .imagine(std::slice::from_ref(g))?
                .pop()
                .ok_or_else(|| anyhow::anyhow!("the world model returned no prediction"))
        })
        .collect::<Result<Vec<_>>>()?;
    [2usize, 4, 8, 16]
        .into_iter()
        .filter(|&b| b <= guidance.len())
        .map(|batch| {
            let batched = model.imagine(&guidance[..batch])?;
            let mut identical = 0;
            let mut max_abs_diff = 0f32;
            for (a, o) in batched.iter().zip(&single) {
                if a.structure == o.structure && a.language == o.language {
                    identical += 1;
                }
                let pairs = a
                    .structure
                    .probs
                    .iter()
                    .zip(&o.structure.probs)
                    .chain(a.structure.depth.iter().zip(&o.structure.depth))
                    .chain(a.language.iter().zip(&o.language));
                for (x, y) in pairs {
                    max_abs_diff = max_abs_diff.max((x - y).abs());
                }
            }
            Ok(BatchInvariance {
                batch,
                identical,
                max_abs_diff,
            })
        })
        .collect()
}

/// Repeats `f` for about `seconds` (at least `min` times) and returns the per-call times.
fn repeat(seconds: f64, min: usize, mut f: impl FnMut() -> Result<()>) -> Result<Vec<f64>> {
    let start = Instant::now();
    let mut times = Vec::new();
    while times.len() < min || start.elapsed().as_secs_f64() < seconds {
        let t = Instant::now();
        f()?;
        times.push(t.elapsed().as_secs_f64());
        if times.len() > 100_000 {
            break;
        }
    }
    Ok(times)
}

/// The `q` quantile of `times` (0 for none).
fn at(times: &mut [f64], q: f64) -> f64 {
    quantile(times, q).unwrap_or(0.0)
}

/// Point clouds of histories, each with the position of the viewpoint after it.
type Histories = Vec<(PointCloud, [f64; 3])>;

/// Point clouds of a 5-view history (shorter only where no path is long enough, e.g. in the
/// synthetic test world) of up to 50 val_unseen paths, with the position of the next
/// viewpoint; and the history's length.
fn histories(world: &World) -> Result<(Histories, usize)> {
    let (seqs, _) = world.sequences(Some(Split::ValUnseen), None)?;
    let size = world.gt().settings().size;
    let longest = seqs.iter().map(|s| s.nodes.len()).max().unwrap_or(0);
    let history = longest.saturating_sub(1).min(5);
    if history == 0 {
        bail!("no val_unseen path of two viewpoints to time the re-projection on");
    }
    let mut clouds = Vec::new();
    for s in seqs.iter().filter(|s| s.nodes.len() > history).take(50) {
        let graph = world
            .graphs()
            .get(&s.scan)
            .ok_or_else(|| anyhow::anyhow!("no graph for {}", s.scan))?;
        let mut cloud = PointCloud::new(size);
        for &node in &s.nodes[..history] {
            let pano = world
                .gt()
                .pano(&s.scan, node)
                .ok_or_else(|| anyhow::anyhow!("no ground truth for {}", graph.id(node)))?;
            let words = world
                .gt()
                .words(&s.scan, node)
                .ok_or_else(|| anyhow::anyhow!("no captions for {}", graph.id(node)))?;
            cloud.add_observed_with(graph.position(node), pano, Some(Arc::from(dense(&words))));
        }
        clouds.push((cloud, graph.position(s.nodes[history])));
    }
    Ok((clouds, history))
}

/// Measures for about `seconds` (positive) each: the Structure Generator of `model`, its
/// View Generator alone (over the Structure Generator's predictions) and both stages
/// together when it has one, and the baselines.
pub fn measure(world: &World, model: &Pathdreamer, seconds: f64) -> Result<Report> {
    let sg = &model.structure;
    // Matmul peak, same process, same threads.
    let reps = (seconds * 20.0).ceil() as usize;
    let peak = matmul_peak_gflops(1024, reps)?;
    let (clouds, history) = histories(world)?;
    let points = clouds.iter().map(|c| c.0.len()).sum::<usize>() / clouds.len();
    let mut i = 0;
    let mut rp = repeat(seconds, clouds.len(), || {
        let (c, p) = &clouds[i % clouds.len()];
        i += 1;
        std::hint::black_box(c.guidance(*p));
        Ok(())
    })?;

    // Guidance batches of real targets.
    let guidance: Vec<Guidance> = clouds
        .iter()
        .cycle()
        .take(16)
        .map(|(c, p)| c.guidance(*p))
        .collect();
    let pred = sg.predict(&guidance[..1])?;
    let mut j = 0;
    let mut ca = repeat(seconds, 10, || {
        let (c, p) = &clouds[j % clouds.len()];
        j += 1;
        let mut c2 = c.clone();
        c2.add_predicted(*p, &pred[0]);
        std::hint::black_box(c2.guidance(*p));
        Ok(())
    })?;
    let invariance = batch_invariance(model, &guidance)?;
    let flops = sg.net().flops_per_prediction();
    let vg_flops = model.views.as_ref().map(|v| v.net().flops_per_prediction());
    let mut throughput = Vec::new();
    let mut time = |name: &'static str, gflop: Option<f64>, f: &dyn Fn(usize) -> Result<()>| {
        for batch in [1usize, 16] {
            let mut t = repeat(seconds, 2, || f(batch))?;
            let per_s = batch as f64 / at(&mut t, 0.5);
            throughput.push(Throughput {
                model: name,
                batch,
                predictions_per_s: per_s,
                gflops: gflop.map(|g| per_s * g / 1e9),
            });
        }
        anyhow::Ok(())
    };
    time("Structure Generator", Some(flops), &|b| {
        sg.predict(&guidance[..b])?;
        Ok(())
    })?;
    if let Some(views) = &model.views {
        let structure = sg.predict(&guidance)?;
        time("View Generator (stage 2 alone)", vg_flops, &|b| {
            views.predict_with(&guidance[..b], &structure[..b], Latent::Mean)?;
            Ok(())
        })?;
        time(
            "Pathdreamer (both stages)",
            vg_flops.map(|v| v + flops),
            &|b| {
                model.imagine(&guidance[..b])?;
                Ok(())
            },
        )?;
    }
    time("Nearest Neighbor", None, &|b| {
        NearestNeighbor.imagine(&guidance[..b])?;
        Ok(())
    })?;
    time("Boxes filled", None, &|b| {
        BoxFill.imagine(&guidance[..b])?;
        Ok(())
    })?;
    time("Guidance only", None, &|b| {
        GuidanceOnly.imagine(&guidance[..b])?;
        Ok(())
    })?;
    Ok(Report {
        threads: rayon::current_num_threads(),
        matmul_peak_gflops: peak,
        sg_gflop_per_prediction: flops / 1e9,
        vg_gflop_per_prediction: vg_flops.map(|f| f / 1e9),
        reprojection_history_views: history,
        reprojection_points: points,
        reprojection_ms_median: 1e3 * at(&mut rp, 0.5),
        reprojection_ms_p90: 1e3 * at(&mut rp, 0.9),
        clone_and_add_predicted_ms_median: 1e3 * at(&mut ca, 0.5),
        throughput,
        batch_invariance: invariance,
    })
}

impl Report {
    /// The measurements for people: a line each, and a table of the throughputs.
    pub fn text(&self) -> String {
        let mut lines = vec![
            format!("threads: {}", self.threads),
            format!(
                "matmul peak (1024x1024 f32, best run): {:.1} GFLOP/s",
                self.matmul_peak_gflops
            ),
            format!(
                "re-projection of a {}-view history ({} points on average) into one target: median {:.3} ms, p90 {:.3} ms",
                self.reprojection_history_views,
                self.reprojection_points,
                self.reprojection_ms_median,
                self.reprojection_ms_p90
            ),
            format!(
                "clone the cloud + add one predicted panorama + re-project: median {:.3} ms",
                self.clone_and_add_predicted_ms_median
            ),
            format!(
                "Structure Generator: {:.3} GFLOP per prediction (encoder, prior, decoder)",
                self.sg_gflop_per_prediction
            ),
        ];
        if let Some(v) = self.vg_gflop_per_prediction {
            lines.push(format!(
                "View Generator: {v:.3} GFLOP per prediction (36 views: encoder, prior, decoder)"
            ));
        }
        let mut t = Table::labelled(&[
            "model",
            "batch",
            "predictions/s",
            "GFLOP/s",
            "of matmul peak",
        ]);
        for r in &self.throughput {
            let (gf, frac) = match r.gflops {
                Some(g) => (
                    format!("{g:.1}"),
                    format!("{:.0}%", 100.0 * g / self.matmul_peak_gflops),
                ),
                None => ("—".into(), "—".into()),
            };
            t.row(&[
                r.model.to_string(),
                r.batch.to_string(),
                format!("{:.1}", r.predictions_per_s),
                gf,
                frac,
            ]);
        }
        let mut text = lines.join("\n") + "\n";
        text.push_str(&t.finish());
        for b in &self.batch_invariance {
            text.push_str(&format!(
                "both stages at batch {}: {} of {} predictions bit-identical to batch 1 (largest difference {:.1e})\n",
                b.batch, b.identical, b.batch, b.max_abs_diff
            ));
        }
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use r2r::observation::pano::{PanoSize, SoftPano};
    use worldmodel::WorldModelError;

    /// Predicts probabilities that depend on the batch's size, as a batched kernel's rounding
    /// can.
    struct BatchDependent;

    impl WorldModel for BatchDependent {
        fn predict(&self, guidance: &[Guidance]) -> Result<Vec<SoftPano>, WorldModelError> {
            let n = guidance.len() as f32;
            Ok(guidance
                .iter()
                .map(|g| {
                    let mut p = worldmodel::baselines::one_hot(g.size, &g.class, &g.depth);
                    if n > 2.0 {
                        p.probs.iter_mut().for_each(|x| *x += 1e-7 * n);
                    }
                    p
                })
                .collect())
        }
    }

    #[test]
    fn batch_invariance_tells_a_batch_dependent_model_apart() {
        let size = PanoSize {
            height: 4,
            width: 8,
        };
        let guidance: Vec<Guidance> = (0..16)
            .map(|i| PointCloud::new(size).guidance([i as f64, 0.0, 1.5]))
            .collect();
        let exact = batch_invariance(&GuidanceOnly, &guidance).unwrap();
        let rows: Vec<(usize, usize, f32)> = exact
            .iter()
            .map(|b| (b.batch, b.identical, b.max_abs_diff))
            .collect();
        assert_eq!(rows, [(2, 2, 0.0), (4, 4, 0.0), (8, 8, 0.0), (16, 16, 0.0)]);
        let off = batch_invariance(&BatchDependent, &guidance).unwrap();
        assert_eq!((off[0].identical, off[0].max_abs_diff), (2, 0.0));
        assert_eq!(off[1].identical, 0);
        assert!((off[3].max_abs_diff - 1.6e-6).abs() < 1e-7, "{:?}", off[3]);
        // Fewer targets than the largest batch: only the batches there are.
        assert_eq!(
            batch_invariance(&GuidanceOnly, &guidance[..5])
                .unwrap()
                .len(),
            2
        );
    }
}
