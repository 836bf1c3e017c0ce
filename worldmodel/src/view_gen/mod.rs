//! The View Generator: Pathdreamer's second stage, the counterpart of its Image Generator.
//! For each of the 36 views of a target viewpoint it predicts the language layer (a bag of
//! caption-word probabilities), conditioned on the Structure Generator's prediction there
//! and on the language guidance the point cloud carries ([`net`] has the network,
//! [`train`] its training).
//!
//! A checkpoint is one safetensors file holding each training stage's weights under the
//! stage's prefix (`teacher_forcing/…`, `recurrent/…`, as for the Structure Generator) and
//! the [`NetConfig`] as JSON in its metadata; the `train view-gen` record sits beside it.

pub mod net;
pub mod train;

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use r2r::geometry::NUM_VIEWS;
use r2r::observation::features::{view_features, FEATURES_PER_VIEW};
use r2r::observation::language::MAX_WORDS;
use r2r::observation::pano::{Frusta, PanoSize, SoftPano};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

pub use net::{Net, NetConfig, BASE_INPUT, CANDIDATES, INPUT, PAIR};

use crate::checkpoint::{read_staged, setting, write_staged, Weights};
use crate::cloud::Guidance;
use crate::language::baselines::{guidance_only, nearest_view_fill};
use crate::language::{view_bag, VIEW_BAGS};
use crate::structure_gen::{normal_noise, Latent, Stage};
use crate::WorldModelError;

/// The metadata key of the network configuration.
const CONFIG_KEY: &str = "view_gen_config";
/// Metres per unit of the distance input.
pub const DISTANCE_SCALE: f32 = 5.0;
/// Targets sent through the network at once (36 rows each).
const MAX_BATCH: usize = 64;

/// The network inputs of one target's 36 views (`36 × INPUT`, view-major): its language
/// guidance, the nearest guided view's bag, the coverage-weighted mean bag of the guided
/// views, the repeated bag, the coverage, the repeated viewpoint's distance (in units of
/// [`DISTANCE_SCALE`]), the predicted structure's view features and the view's elevation.
pub fn encode_inputs(g: &Guidance, structure: &SoftPano, frusta: &Frusta) -> Vec<f32> {
    let guided = guidance_only(g);
    let filled = nearest_view_fill(g);
    let coverage: Vec<f32> = (0..NUM_VIEWS)
        .map(|ix| g.language_coverage.get(ix).copied().unwrap_or(0.0))
        .collect();
    let total: f32 = coverage.iter().sum();
    let mut mean = vec![0.0f32; MAX_WORDS];
    if total > 0.0 {
        for (ix, &c) in coverage.iter().enumerate() {
            for (m, &v) in mean
                .iter_mut()
                .zip(&guided[ix * MAX_WORDS..(ix + 1) * MAX_WORDS])
            {
                *m += c / total * v;
            }
        }
    }
    let feats = view_features(structure, frusta);
    let candidates = candidates(g);
    let pointer = Candidates::new(&candidates);
    let norms = |layer: &[f32]| -> Vec<f32> {
        (0..NUM_VIEWS).map(|ix| norm(view_bag(layer, ix))).collect()
    };
    let (guided_norms, filled_norms) = (norms(&guided), norms(&filled));
    let mut out = vec![0.0f32; NUM_VIEWS * INPUT];
    for (ix, row) in out.chunks_exact_mut(INPUT).enumerate() {
        let bag = ix * MAX_WORDS..(ix + 1) * MAX_WORDS;
        row[..MAX_WORDS].copy_from_slice(&guided[bag.clone()]);
        row[MAX_WORDS..2 * MAX_WORDS].copy_from_slice(&filled[bag]);
        row[2 * MAX_WORDS..3 * MAX_WORDS].copy_from_slice(&mean);
        if let Some(r) = g
            .language_repeated
            .get(ix * MAX_WORDS..(ix + 1) * MAX_WORDS)
        {
            row[3 * MAX_WORDS..4 * MAX_WORDS].copy_from_slice(r);
        }
        row[4 * MAX_WORDS] = coverage[ix];
        row[4 * MAX_WORDS + 1] = g.repeated_distance / DISTANCE_SCALE;
        let s = 4 * MAX_WORDS + 2;
        if let Some(f) = feats.get(ix * FEATURES_PER_VIEW..(ix + 1) * FEATURES_PER_VIEW) {
            row[s..s + FEATURES_PER_VIEW].copy_from_slice(f);
        }
        row[s + FEATURES_PER_VIEW + ix / 12] = 1.0;
        let target = [
            (view_bag(&guided, ix), guided_norms[ix]),
            (view_bag(&filled, ix), filled_norms[ix]),
        ];
        pair_features(
            ix,
            target,
            &pointer,
            coverage[ix],
            g.repeated_distance,
            &mut row[BASE_INPUT..],
        );
    }
    out
}

/// The pointer's candidates of a target: the last real viewpoint's 36 bags
/// (`CANDIDATES × MAX_WORDS`; zeros without one).
pub fn candidates(g: &Guidance) -> Vec<f32> {
    if g.language_repeated.len() == CANDIDATES * MAX_WORDS {
        g.language_repeated.clone()
    } else {
        vec![0.0; CANDIDATES * MAX_WORDS]
    }
}

fn norm(a: &[f32]) -> f32 {
    a.iter().map(|x| x * x).sum::<f32>().sqrt()
}

/// The pointer's candidate bags as their non-zero entries, in index order. Caption bags are
/// sparse (a dozen words of 512), and a dot product over the non-zero entries of one side,
/// summed in the same order, is the same number as the dense one to the last bit: every
/// skipped term is an exact zero.
struct Candidates {
    entries: Vec<Vec<(usize, f32)>>,
    norms: Vec<f32>,
}

impl Candidates {
    fn new(bags: &[f32]) -> Self {
        let entries: Vec<Vec<(usize, f32)>> = bags
            .chunks_exact(MAX_WORDS)
            .take(CANDIDATES)
            .map(|bag| {
                bag.iter()
                    .enumerate()
                    .filter(|(_, &x)| x != 0.0)
                    .map(|(i, &x)| (i, x))
                    .collect()
            })
            .collect();
        let norms = entries
            .iter()
            .map(|e| e.iter().map(|(_, x)| x * x).sum::<f32>().sqrt())
            .collect();
        Candidates { entries, norms }
    }

    /// The cosine of `bag` (with its norm) and candidate `c`; 0 when either is all zero.
    fn cosine(&self, (bag, bag_norm): (&[f32], f32), c: usize) -> f32 {
        let (Some(entries), Some(&norm)) = (self.entries.get(c), self.norms.get(c)) else {
            return 0.0;
        };
        let dot: f32 = entries
            .iter()
            .map(|&(i, x)| bag.get(i).map_or(0.0, |&y| y * x))
            .sum();
        if bag_norm > 0.0 && norm > 0.0 {
            dot / (bag_norm * norm)
        } else {
            0.0
        }
    }

    fn is_empty(&self, c: usize) -> bool {
        self.entries.get(c).is_none_or(Vec::is_empty)
    }
}

/// The features of target view `v` (its guided and its filled bag, each with its norm)
/// against each candidate (`CANDIDATES × PAIR` into `out`).
fn pair_features(
    v: usize,
    [guided, filled]: [(&[f32], f32); 2],
    candidates: &Candidates,
    coverage: f32,
    distance: f32,
    out: &mut [f32],
) {
    for (c, f) in out.chunks_exact_mut(PAIR).take(CANDIDATES).enumerate() {
        f[0] = candidates.cosine(guided, c);
        f[1] = candidates.cosine(filled, c);
        f[2 + (c % 12 + 12 - v % 12) % 12] = 1.0;
        f[14 + 3 * (v / 12) + c / 12] = 1.0;
        f[23] = coverage;
        f[24] = distance / DISTANCE_SCALE;
        f[net::PAIR_EMPTY] = f32::from(u8::from(candidates.is_empty(c)));
    }
}

/// A trained View Generator (one stage of a checkpoint).
#[derive(Debug, Clone)]
pub struct ViewGenerator {
    net: Net,
    stage: Stage,
    frusta: Frusta,
}

/// A checkpoint's contents: the configuration and each stage's weights.
pub struct Checkpoint {
    /// The architecture.
    pub config: NetConfig,
    /// Weights by stage.
    pub stages: HashMap<Stage, Weights>,
}

impl ViewGenerator {
    /// A View Generator of `net` for panoramas of `size`.
    pub fn from_net(net: Net, stage: Stage, size: PanoSize) -> Self {
        ViewGenerator {
            net,
            stage,
            frusta: Frusta::new(size),
        }
    }

    /// Loads the recurrent stage of a checkpoint.
    pub fn load(path: &Path, size: PanoSize) -> Result<Self, WorldModelError> {
        Self::load_stage(path, Stage::Recurrent, size)
    }

    /// Loads one stage of a checkpoint; every problem is an error naming the file.
    pub fn load_stage(path: &Path, stage: Stage, size: PanoSize) -> Result<Self, WorldModelError> {
        let mut ck = read_checkpoint(path)?;
        let weights = ck
            .stages
            .remove(&stage)
            .ok_or_else(|| WorldModelError::Checkpoint {
                path: path.to_path_buf(),
                msg: format!("holds no {} stage", stage.prefix()),
            })?;
        let net = Net::new(&ck.config, &weights).map_err(|msg| WorldModelError::Checkpoint {
            path: path.to_path_buf(),
            msg,
        })?;
        Ok(Self::from_net(net, stage, size))
    }

    /// The network.
    pub fn net(&self) -> &Net {
        &self.net
    }

    /// Which stage's weights these are.
    pub fn stage(&self) -> Stage {
        self.stage
    }

    /// The language layer of each target ([`VIEW_BAGS`] word probabilities) from its
    /// guidance and predicted structure; `latent` chooses the prior mean or samples
    /// (target `i` of the batch draws from the stream `(seed, i)`).
    pub fn predict_with(
        &self,
        guidance: &[Guidance],
        structure: &[SoftPano],
        latent: Latent,
    ) -> Result<Vec<Vec<f32>>, WorldModelError> {
        if guidance.len() != structure.len() {
            return Err(WorldModelError::Invalid(format!(
                "{} guidance panoramas but {} structures",
                guidance.len(),
                structure.len()
            )));
        }
        let mut out = Vec::with_capacity(guidance.len());
        for (b, (gs, ss)) in guidance
            .chunks(MAX_BATCH)
            .zip(structure.chunks(MAX_BATCH))
            .enumerate()
        {
            let inputs: Vec<f32> = gs
                .par_iter()
                .zip(ss)
                .flat_map_iter(|(g, s)| encode_inputs(g, s, &self.frusta))
                .collect();
            let cands: Vec<f32> = gs.iter().flat_map(candidates).collect();
            let rows = gs.len() * NUM_VIEWS;
            let x = Tensor::from_vec(inputs, (rows, INPUT), &Device::Cpu)?;
            let cands = Tensor::from_vec(cands, (gs.len(), CANDIDATES, MAX_WORDS), &Device::Cpu)?;
            let h = self.net.encode(&x)?;
            let prior = self.net.prior(&h)?;
            let z = match latent {
                Latent::Mean => prior.mu.clone(),
                Latent::Sample { seed } => {
                    let l = self.net.config().latent;
                    let noise: Vec<f32> = (0..gs.len())
                        .flat_map(|i| {
                            let mut rng = ChaCha8Rng::seed_from_u64(seed);
                            rng.set_stream((b * MAX_BATCH + i) as u64);
                            normal_noise(&mut rng, NUM_VIEWS * l)
                        })
                        .collect();
                    let eps = Tensor::from_vec(noise, (rows, l), &Device::Cpu)?;
                    (&prior.mu + (prior.logvar * 0.5)?.exp()?.mul(&eps)?)?
                }
            };
            let probs = self.net.probs(&x, &h, &z, &cands)?;
            let flat = probs
                .to_dtype(DType::F32)?
                .flatten_all()?
                .to_vec1::<f32>()?;
            out.extend(flat.chunks_exact(VIEW_BAGS).map(<[f32]>::to_vec));
        }
        Ok(out)
    }
}

/// Writes a checkpoint (each stage's weights under its prefix, the configuration in the
/// metadata; [`crate::checkpoint`]).
pub fn write_checkpoint(
    path: &Path,
    config: &NetConfig,
    stages: &[(Stage, &Weights)],
) -> Result<(), WorldModelError> {
    let text = serde_json::to_string(config).map_err(|e| WorldModelError::Checkpoint {
        path: path.to_path_buf(),
        msg: e.to_string(),
    })?;
    write_staged(
        path,
        HashMap::from([(CONFIG_KEY.to_string(), text)]),
        stages,
    )
}

/// Reads a checkpoint; every problem (missing, truncated, foreign, non-finite) is an
/// error naming the file.
pub fn read_checkpoint(path: &Path) -> Result<Checkpoint, WorldModelError> {
    let staged = read_staged(path)?;
    let config: NetConfig = setting(
        path,
        &staged.metadata,
        CONFIG_KEY,
        "View Generator configuration",
    )?;
    config
        .validate()
        .map_err(|msg| WorldModelError::Checkpoint {
            path: path.to_path_buf(),
            msg,
        })?;
    Ok(Checkpoint {
        config,
        stages: staged.stages,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::view_gen::train::new_weights;

    #[test]
    fn a_checkpoint_round_trips_and_bad_files_are_named() {
        let cfg = NetConfig {
            hidden: 8,
            posterior_hidden: 4,
            latent: 2,
        };
        let w = new_weights(&cfg, 3);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("vg.safetensors");
        write_checkpoint(
            &path,
            &cfg,
            &[(Stage::TeacherForcing, &w), (Stage::Recurrent, &w)],
        )
        .unwrap();
        let first = std::fs::read(&path).unwrap();
        write_checkpoint(
            &path,
            &cfg,
            &[(Stage::TeacherForcing, &w), (Stage::Recurrent, &w)],
        )
        .unwrap();
        assert_eq!(
            first,
            std::fs::read(&path).unwrap(),
            "the same weights, the same bytes"
        );
        let vg = ViewGenerator::load(&path, PanoSize::DEFAULT).unwrap();
        let g = Guidance::empty(PanoSize::DEFAULT);
        let s = crate::baselines::one_hot(PanoSize::DEFAULT, &g.class, &g.depth);
        let a = vg
            .predict_with(
                std::slice::from_ref(&g),
                std::slice::from_ref(&s),
                Latent::Mean,
            )
            .unwrap();
        assert_eq!(a.len(), 1);
        assert_eq!(a[0].len(), VIEW_BAGS);
        assert!(a[0].iter().all(|p| (0.0..=1.0).contains(p)));
        let b = vg
            .predict_with(
                std::slice::from_ref(&g),
                std::slice::from_ref(&s),
                Latent::Sample { seed: 1 },
            )
            .unwrap();
        let c = vg
            .predict_with(&[g], &[s], Latent::Sample { seed: 1 })
            .unwrap();
        assert_eq!(b, c);
        // Truncated.
        std::fs::write(&path, &first[..first.len() / 2]).unwrap();
        let e = ViewGenerator::load(&path, PanoSize::DEFAULT)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("vg.safetensors") && e.contains("truncated"),
            "{e}"
        );
        let e = ViewGenerator::load(&dir.path().join("none"), PanoSize::DEFAULT)
            .unwrap_err()
            .to_string();
        assert!(e.contains("cannot read"), "{e}");
    }
}
