//! Diverse futures along a path (`vln-bench dream`): from the ground truth of the first
//! viewpoints (panoramas and captions), the world model's prior-mean rollout and one rollout
//! per prior sample, each sample's own predictions (both stages) joining its own memory; and
//! the strip of pictures and captions drawn of each step.

use std::sync::Arc;

use anyhow::{anyhow, Result};
use r2r::categories::Categories;
use r2r::observation::language::{LanguageIndex, MAX_WORDS};
use r2r::observation::pano::{SemanticPano, SoftPano};
use r2r::{NavGraph, Node};
use worldmodel::language::{dense, VIEW_BAGS};
use worldmodel::structure_gen::Latent;
use worldmodel::{Guidance, Pathdreamer, PointCloud};

use super::{miou_against, World};
use crate::draw::{chars_for, horizon_lines, strip_with_captions, upscale, Row};
use crate::report::pct_or_dash as pct;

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
    /// Its language layer (empty without a View Generator).
    pub mean_language: Vec<f32>,
    /// Each sample rollout's prediction, most likely class per pixel.
    pub samples: Vec<SemanticPano>,
    /// Each sample's language layer.
    pub sample_languages: Vec<Vec<f32>>,
    /// The ground truth.
    pub truth: SemanticPano,
}

/// One prediction of both stages, with `latent` for each.
fn predict_both(
    model: &Pathdreamer,
    guidance: &Guidance,
    latent: Latent,
) -> Result<(SoftPano, Vec<f32>)> {
    let g = std::slice::from_ref(guidance);
    let structure = model
        .structure
        .predict_with(g, latent)?
        .pop()
        .ok_or_else(|| anyhow!("no prediction"))?;
    let language = match &model.views {
        Some(v) => v
            .predict_with(g, std::slice::from_ref(&structure), latent)?
            .pop()
            .unwrap_or_default(),
        None => Vec::new(),
    };
    Ok((structure, language))
}

fn shared(language: &[f32]) -> Option<Arc<[f32]>> {
    (language.len() == VIEW_BAGS).then(|| Arc::from(language))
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

/// Rolls `model` out along `nodes` of `graph` after the ground truth of the first `context`,
/// with `samples` prior samples (sample `s` at path index `j` drawn with seed
/// `seed + (s << 20 | j)`, by both stages); `on_step` sees each step as it is predicted.
pub fn dream(
    world: &World,
    model: &Pathdreamer,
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
        let words = world
            .gt()
            .words(scan, n)
            .ok_or_else(|| anyhow!("no captions for {} in {scan}", graph.id(n)))?;
        base.add_observed_with(graph.position(n), p, Some(Arc::from(dense(&words))));
    }
    let mut mean_cloud = base.clone();
    let mut sample_clouds = vec![base; samples];
    for (j, (&node, gt)) in nodes.iter().zip(truth).enumerate().skip(context) {
        let pos = graph.position(node);
        let guidance = mean_cloud.guidance(pos);
        let (mean, mean_language) = predict_both(model, &guidance, Latent::Mean)?;
        mean_cloud.add_predicted_with(pos, &mean, shared(&mean_language));
        let mut drawn = Vec::new();
        let mut languages = Vec::new();
        for (s, cloud) in sample_clouds.iter_mut().enumerate() {
            let gs = cloud.guidance(pos);
            let seed = seed.wrapping_add((s as u64) << 20 | j as u64);
            let (p, language) = predict_both(model, &gs, Latent::Sample { seed })?;
            cloud.add_predicted_with(pos, &p, shared(&language));
            drawn.push(p.argmax());
            languages.push(language);
        }
        on_step(DreamStep {
            step: j - context + 1,
            node,
            guidance,
            mean: mean.argmax(),
            mean_language,
            samples: drawn,
            sample_languages: languages,
            truth: gt,
        })?;
    }
    Ok(())
}

/// What turns a language layer back into text.
pub struct Captions<'a> {
    /// The world (its real captions).
    pub world: &'a World,
    /// The train scans' captions, to decode predicted bags into.
    pub index: &'a LanguageIndex,
    /// The scan of the path.
    pub scan: &'a str,
}

impl Captions<'_> {
    /// The horizon lines of a predicted layer (none for an empty one).
    fn predicted(&self, layer: &[f32], width: usize) -> Vec<String> {
        if layer.is_empty() {
            return Vec::new();
        }
        let texts: Vec<String> = (0..r2r::geometry::NUM_VIEWS)
            .map(|ix| {
                let bag = layer
                    .get(ix * MAX_WORDS..(ix + 1) * MAX_WORDS)
                    .unwrap_or(&[]);
                self.index
                    .nearest(bag)
                    .map_or("(nothing)".to_string(), |(c, _)| format!("~ {c}"))
            })
            .collect();
        horizon_lines(|ix| texts[ix].as_str(), chars_for(width))
    }

    /// The horizon lines of the real captions.
    fn real(&self, node: r2r::Node, width: usize) -> Vec<String> {
        horizon_lines(
            |ix| self.world.gt().caption(self.scan, node, ix).unwrap_or(""),
            chars_for(width),
        )
    }
}

/// The strip of a step: the guidance, the prior mean, the samples and the ground truth, each
/// panorama `width` pixels wide, after `context` real viewpoints; `guided` is the guidance's
/// share of pixels (percent).
pub fn draw_step(
    d: &DreamStep,
    graph: &NavGraph,
    (context, width): (usize, usize),
    guided: f64,
    categories: &Categories,
    captions: &Captions<'_>,
) -> image::RgbImage {
    let mut panos = vec![(
        format!(
            "step {} ({}): guidance from {} ground-truth + {} predicted views, {guided:.0}% of pixels",
            d.step,
            graph.id(d.node),
            context,
            d.step - 1,
        ),
        upscale(&d.guidance.to_pano(), width),
    )];
    panos.push((
        format!("prior mean (mIOU {})", pct(miou_against(&d.truth, &d.mean))),
        upscale(&d.mean, width),
    ));
    for (s, p) in d.samples.iter().enumerate() {
        panos.push((
            format!("sample {} (mIOU {})", s + 1, pct(miou_against(&d.truth, p))),
            upscale(p, width),
        ));
    }
    panos.push(("ground truth".to_string(), upscale(&d.truth, width)));
    let rows: Vec<Row<'_>> = panos
        .iter()
        .map(|(caption, pano)| Row {
            caption: caption.clone(),
            pano,
        })
        .collect();
    let mut lines = vec![Vec::new(), captions.predicted(&d.mean_language, width)];
    lines.extend(
        d.sample_languages
            .iter()
            .map(|l| captions.predicted(l, width)),
    );
    if !d.mean_language.is_empty() {
        lines.push(captions.real(d.node, width));
    }
    strip_with_captions(&rows, &lines, categories)
}
