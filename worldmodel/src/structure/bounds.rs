//! How much of a target panorama the context determines: upper bounds for any world model
//! that predicts the target from what the context viewpoints observed.
//!
//! A target's ground truth holds the objects annotated around it; some were seen in the
//! context panoramas (the same instance id), the rest were not. The guidance is the
//! context's seen objects re-projected; it errs in two ways: a seen object may be absent from
//! the target's annotations (it "vanishes"), and a seen object that is there may be drawn in
//! another shape than the target's own annotation paints it. Each bound removes one error
//! with an oracle that looks at the target's ground truth, so that the table says which error
//! costs what; none of them is a model: they read the answer. The cloud holds the context's
//! ground truth only (no predictions are added), and every step is compared against the
//! ground truth with one confusion matrix per step, as in [`super::eval::evaluate`].

use std::collections::HashSet;

use rayon::prelude::*;

use r2r::observation::pano::SemanticPano;

use super::eval::Evaluation;
use super::miou::Confusion;
use crate::cloud::PointCloud;
use crate::sequences::{usable_sequences, EvalWorld, Sequence};
use crate::WorldModelError;

/// One oracle of the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bound {
    /// The guidance of the context alone (no oracle): the reference.
    Guidance,
    /// The guidance re-projected from the seen objects that the target's annotations
    /// hold: the oracle knows which seen objects vanish.
    VanishedRemoved,
    /// Every seen object that the target holds drawn exactly as the target paints it; the
    /// vanished ones still re-projected: the oracle knows the target's shapes.
    ExactShapes,
    /// Only the seen objects that the target holds, exactly as the target paints them: the
    /// most any model can reach without inventing objects the context did not see.
    SeenObjects,
}

impl Bound {
    /// The rows of the table, in order.
    pub const ALL: [Bound; 4] = [
        Bound::Guidance,
        Bound::VanishedRemoved,
        Bound::ExactShapes,
        Bound::SeenObjects,
    ];

    /// The name used in tables and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Bound::Guidance => "Guidance of the context",
            Bound::VanishedRemoved => "Oracle: vanished objects removed",
            Bound::ExactShapes => "Oracle: exact target shapes, vanished kept",
            Bound::SeenObjects => "Oracle: seen objects only, exact shapes",
        }
    }
}

/// The bounds of one context length.
#[derive(Debug, Clone)]
pub struct Bounds {
    /// One evaluation per bound, in the order of [`Bound::ALL`].
    pub evaluations: Vec<(Bound, Evaluation)>,
    /// Per step: the share of the target's annotated pixels whose object a context
    /// panorama saw (`None` where no target pixel is annotated).
    pub seen_share: Vec<Option<f64>>,
}

/// Per-step sums over sequences.
#[derive(Clone)]
struct Acc {
    confusions: Vec<[Confusion; 4]>,
    sequences: Vec<usize>,
    /// (annotated target pixels of seen objects, annotated target pixels).
    seen: Vec<(u64, u64)>,
}

impl Acc {
    fn new(steps: usize) -> Self {
        Acc {
            confusions: vec![std::array::from_fn(|_| Confusion::new()); steps],
            sequences: vec![0; steps],
            seen: vec![(0, 0); steps],
        }
    }

    fn merge(mut self, other: Acc) -> Acc {
        for (a, b) in self.confusions.iter_mut().zip(&other.confusions) {
            for (x, y) in a.iter_mut().zip(b) {
                x.merge(y);
            }
        }
        for (a, b) in self.sequences.iter_mut().zip(&other.sequences) {
            *a += b;
        }
        for (a, b) in self.seen.iter_mut().zip(&other.seen) {
            a.0 += b.0;
            a.1 += b.1;
        }
        self
    }
}

/// The instance ids of a panorama's annotated pixels.
fn instances(p: &SemanticPano) -> HashSet<u16> {
    p.class
        .iter()
        .zip(&p.instance)
        .filter(|(&c, _)| c != 0)
        .map(|(_, &i)| i)
        .collect()
}

/// A copy of `p` with only the annotated pixels whose instance passes `keep`.
fn filtered(p: &SemanticPano, keep: impl Fn(u16) -> bool) -> SemanticPano {
    let mut out = p.clone();
    for (c, &i) in out.class.iter_mut().zip(&p.instance) {
        if !keep(i) {
            *c = 0;
        }
    }
    out
}

/// Measures the bounds along every sequence from `context` ground-truth viewpoints;
/// `progress` is told how many sequences are done.
pub fn bounds(
    world: &EvalWorld,
    sequences: &[Sequence],
    context: usize,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Bounds, WorldModelError> {
    let size = world.gt.settings().size;
    let (usable, steps) = usable_sequences(sequences, context)?;
    let acc = usable
        .par_iter()
        .map(|s| -> Result<Acc, WorldModelError> {
            let mut acc = Acc::new(steps);
            let g = world.graph(&s.scan)?;
            let ctx: Vec<(&SemanticPano, [f64; 3])> = s.nodes[..context]
                .iter()
                .map(|&n| Ok((world.pano(&s.scan, n)?, g.position(n))))
                .collect::<Result<_, WorldModelError>>()?;
            let seen: HashSet<u16> = ctx.iter().flat_map(|(p, _)| instances(p)).collect();
            let cloud_of = |keep: &dyn Fn(u16) -> bool| {
                let mut cloud = PointCloud::new(size);
                for (p, pos) in &ctx {
                    cloud.add_observed(*pos, &filtered(p, keep));
                }
                cloud
            };
            let all = cloud_of(&|_| true);
            for (step, &n) in s.nodes[context..].iter().enumerate() {
                let truth = world.pano(&s.scan, n)?;
                let here = instances(truth);
                let pos = g.position(n);
                let guidance = all.guidance(pos);
                let kept = cloud_of(&|i| here.contains(&i)).guidance(pos);
                let vanished = cloud_of(&|i| !here.contains(&i)).guidance(pos);
                // The target's own pixels of seen objects (void elsewhere).
                let only: Vec<u8> = truth
                    .class
                    .iter()
                    .zip(&truth.instance)
                    .map(|(&c, i)| if seen.contains(i) { c } else { 0 })
                    .collect();
                let exact: Vec<u8> = only
                    .iter()
                    .zip(&vanished.class)
                    .map(|(&o, &v)| if o != 0 { o } else { v })
                    .collect();
                let [c0, c1, c2, c3] = &mut acc.confusions[step];
                c0.add_all(&truth.class, &guidance.class);
                c1.add_all(&truth.class, &kept.class);
                c2.add_all(&truth.class, &exact);
                c3.add_all(&truth.class, &only);
                acc.sequences[step] += 1;
                acc.seen[step].0 += only.iter().filter(|&&c| c != 0).count() as u64;
                acc.seen[step].1 += truth.class.iter().filter(|&&c| c != 0).count() as u64;
            }
            progress(1);
            Ok(acc)
        })
        .try_reduce(|| Acc::new(steps), |a, b| Ok(a.merge(b)))?;
    let evaluations = Bound::ALL
        .iter()
        .enumerate()
        .map(|(k, &b)| {
            (
                b,
                Evaluation {
                    context,
                    sequences: usable.len(),
                    per_step: acc.confusions.iter().map(|c| c[k].clone()).collect(),
                    per_step_sequences: acc.sequences.clone(),
                },
            )
        })
        .collect();
    let seen_share = acc
        .seen
        .iter()
        .map(|&(s, a)| (a > 0).then(|| s as f64 / a as f64))
        .collect();
    Ok(Bounds {
        evaluations,
        seen_share,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use r2r::categories::Categories;
    use r2r::observation::annotations::Annotations;
    use r2r::observation::store::{GroundTruth, ObsSettings};

    #[test]
    fn oracles_are_exact_where_they_should_be() {
        let dir = tempfile::tempdir().unwrap();
        r2r::synthetic::write(dir.path(), 3).unwrap();
        let data = r2r::DataDir::open(dir.path()).unwrap();
        let cats = Categories::load(&data).unwrap();
        let ann = Annotations::load(&data, &cats).unwrap();
        let gt = GroundTruth::from_annotations(&ann, ObsSettings::default());
        let world = EvalWorld {
            graphs: ann.graphs(),
            gt: &gt,
        };
        let g = &ann.graphs()["synthA"];
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1);
        let walk = crate::random_walks::self_avoiding_walk(g, &mut rng, 5).unwrap();
        let a = walk[0];
        let seqs = [
            // The target is the context viewpoint itself: everything is seen and exact.
            Sequence {
                scan: "synthA".into(),
                nodes: vec![a, a],
            },
            Sequence {
                scan: "synthA".into(),
                nodes: walk.clone(),
            },
        ];
        let same = bounds(&world, &seqs[..1], 1, &|_| {}).unwrap();
        assert_eq!(same.seen_share, vec![Some(1.0)]);
        for (b, e) in &same.evaluations {
            assert_eq!(e.row(b.name()).step1, Some(100.0), "{b:?}");
        }
        let walked = bounds(&world, &seqs[1..], 1, &|_| {}).unwrap();
        assert_eq!(walked.seen_share.len(), 4);
        assert!(walked
            .seen_share
            .iter()
            .flatten()
            .all(|&s| (0.0..=1.0).contains(&s)));
        // The seen-objects oracle never paints a pixel with a wrong object.
        let (_, only) = &walked.evaluations[3];
        for m in &only.per_step {
            for gt_class in 0..r2r::categories::NUM_CLASSES {
                for pred in 1..r2r::categories::NUM_CLASSES {
                    if gt_class != pred {
                        assert_eq!(m.get(gt_class, pred), 0);
                    }
                }
            }
        }
        let names: Vec<&str> = walked.evaluations.iter().map(|(b, _)| b.name()).collect();
        assert_eq!(names, Bound::ALL.map(Bound::name).to_vec());
    }
}
