//! Diverse futures along a path (`vln-bench dream`): from the ground truth of the first
//! viewpoints, the Structure Generator's prior-mean rollout and one rollout per prior
//! sample, each sample's own predictions joining its own memory.

use anyhow::{anyhow, Result};
use r2r::observation::pano::SemanticPano;
use r2r::{NavGraph, Node};
use worldmodel::structure_gen::Latent;
use worldmodel::{Guidance, PointCloud, StructureGenerator, WorldModel};

use super::World;

/// One predicted step of a path.
pub struct DreamStep {
    /// Steps after the context, from 1.
    pub step: usize,
    /// The viewpoint predicted.
    pub node: Node,
    /// What the prior-mean rollout's point cloud re-projects there.
    pub guidance: Guidance,
    /// The prior-mean prediction, most likely class per pixel.
    pub mean: SemanticPano,
    /// Each sample rollout's prediction, most likely class per pixel.
    pub samples: Vec<SemanticPano>,
    /// The ground truth.
    pub truth: SemanticPano,
}

/// The graph of `scan` and the viewpoints `path` as its nodes.
pub fn path_nodes<'w>(
    world: &'w World,
    scan: &str,
    path: &[String],
) -> Result<(&'w NavGraph, Vec<Node>)> {
    let (graph, nodes) = r2r::navgraph::resolve(world.graphs(), scan, path)?;
    // Dreaming between viewpoints that are not neighbours would draw a rollout that no agent
    // can take.
    if let Some(w) = nodes
        .windows(2)
        .find(|w| w[0] != w[1] && !graph.is_adjacent(w[0], w[1]))
    {
        anyhow::bail!(
            "--path: {} and {} are not neighbours in scan {scan}",
            graph.id(w[0]),
            graph.id(w[1])
        );
    }
    Ok((graph, nodes))
}

/// Rolls `sg` out along `nodes` of `graph` after the ground truth of the first `context`,
/// with `samples` prior samples (sample `s` at path index `j` drawn with seed
/// `seed + (s << 20 | j)`); `on_step` sees each step as it is predicted.
pub fn dream(
    world: &World,
    sg: &StructureGenerator,
    (graph, nodes): (&NavGraph, &[Node]),
    (context, samples, seed): (usize, usize, u64),
    on_step: &mut dyn FnMut(DreamStep) -> Result<()>,
) -> Result<()> {
    let scan = graph.scan();
    let truth = nodes
        .iter()
        .map(|&n| {
            world
                .gt()
                .pano(scan, n)
                .cloned()
                .ok_or_else(|| anyhow!("no ground truth for {} in {scan}", graph.id(n)))
        })
        .collect::<Result<Vec<_>>>()?;
    let mut base = PointCloud::new(world.gt().settings().size);
    for (&n, p) in nodes.iter().zip(&truth).take(context) {
        base.add_observed(graph.position(n), p);
    }
    let mut mean_cloud = base.clone();
    let mut sample_clouds = vec![base; samples];
    for (j, (&node, gt)) in nodes.iter().zip(truth).enumerate().skip(context) {
        let pos = graph.position(node);
        let guidance = mean_cloud.guidance(pos);
        let mean = sg
            .predict(std::slice::from_ref(&guidance))?
            .pop()
            .ok_or_else(|| anyhow!("no prediction"))?;
        mean_cloud.add_predicted(pos, &mean);
        let mut drawn = Vec::new();
        for (s, cloud) in sample_clouds.iter_mut().enumerate() {
            let gs = cloud.guidance(pos);
            let seed = seed.wrapping_add((s as u64) << 20 | j as u64);
            let p = sg
                .predict_with(std::slice::from_ref(&gs), Latent::Sample { seed })?
                .pop()
                .ok_or_else(|| anyhow!("no prediction"))?;
            cloud.add_predicted(pos, &p);
            drawn.push(p.argmax());
        }
        on_step(DreamStep {
            step: j - context + 1,
            node,
            guidance,
            mean: mean.argmax(),
            samples: drawn,
            truth: gt,
        })?;
    }
    Ok(())
}
