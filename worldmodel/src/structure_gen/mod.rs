//! The Structure Generator as a [`WorldModel`]: input encoding, inference with the prior
//! mean or prior samples, and checkpoints. The network itself is [`net`] (its convolutions
//! [`conv`]); its training is [`train`].
//!
//! A checkpoint is one safetensors file holding the weights of both training stages
//! (`teacher_forcing/…` after the teacher-forcing phase, `recurrent/…` after recurrent
//! training) and, in its metadata, the [`NetConfig`]; the JSON beside it (same stem) is the
//! human-readable record of how it was trained.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};
use candle_nn::VarBuilder;
use r2r::categories::NUM_CLASSES;
use r2r::observation::pano::{PanoSize, SemanticPano, SoftPano};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub mod conv;
pub mod net;
pub mod train;

use agents::nn::Init;

use self::net::{tensor, Net, NetConfig, DTYPE, IN_CHANNELS, TARGET_CHANNELS};
use crate::cloud::Guidance;
use crate::{WorldModel, WorldModelError};

/// Key of the network configuration in a checkpoint's metadata.
const CONFIG_KEY: &str = "structure_gen_config";
/// Key of the per-stage void offsets in a checkpoint's metadata.
const OFFSETS_KEY: &str = "structure_gen_void_offsets";
/// Largest batch sent through the network at once (bounds memory).
const MAX_BATCH: usize = 32;

/// Which training stage's weights to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// After the teacher-forcing phase.
    TeacherForcing,
    /// After recurrent training (the default).
    Recurrent,
}

impl Stage {
    /// Both stages, in training order.
    pub const ALL: [Stage; 2] = [Stage::TeacherForcing, Stage::Recurrent];

    /// The tensor-name prefix in a checkpoint.
    pub fn prefix(self) -> &'static str {
        match self {
            Stage::TeacherForcing => "teacher_forcing",
            Stage::Recurrent => "recurrent",
        }
    }
}

/// How the latent is chosen at inference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Latent {
    /// The prior mean (deterministic; used for the tables and the planner).
    Mean,
    /// A sample from the prior; guidance `i` of the batch uses the stream `(seed, i)`.
    Sample {
        /// Seed of the noise.
        seed: u64,
    },
}

/// Writes the network input of one guidance panorama into `out` (channel-major,
/// [`IN_CHANNELS`] × rows × columns): where guided, one-hot of classes 1..=40, the depth,
/// the mask, the distance the guidance was carried and its depth in its own panorama (the
/// distances divided by `max_depth`), and whether it was observed.
pub fn encode_guidance(g: &Guidance, max_depth: f32, out: &mut [f32]) {
    let n = g.size.pixels();
    out.iter_mut().for_each(|v| *v = 0.0);
    for p in 0..n {
        if !g.mask.get(p).copied().unwrap_or(false) {
            continue;
        }
        let c = g.class.get(p).copied().unwrap_or(0) as usize;
        if (1..NUM_CLASSES).contains(&c) {
            if let Some(v) = out.get_mut((c - 1) * n + p) {
                *v = 1.0;
            }
        }
        let d = g.depth.get(p).copied().unwrap_or(0.0) / max_depth;
        if let Some(v) = out.get_mut((NUM_CLASSES - 1) * n + p) {
            *v = d.clamp(0.0, 2.0);
        }
        if let Some(v) = out.get_mut(NUM_CLASSES * n + p) {
            *v = 1.0;
        }
        let carried = g.source_distance.get(p).copied().unwrap_or(0.0) / max_depth;
        if let Some(v) = out.get_mut((NUM_CLASSES + 1) * n + p) {
            *v = carried.clamp(0.0, 2.0);
        }
        let own = g.source_depth.get(p).copied().unwrap_or(0.0) / max_depth;
        if let Some(v) = out.get_mut((NUM_CLASSES + 2) * n + p) {
            *v = own.clamp(0.0, 2.0);
        }
        if g.observed.get(p).copied().unwrap_or(false) {
            if let Some(v) = out.get_mut((NUM_CLASSES + 3) * n + p) {
                *v = 1.0;
            }
        }
    }
}

/// Writes the posterior input of a ground-truth panorama (one-hot of classes 0..=40, depth
/// divided by `max_depth`) into `out`.
pub fn encode_target(p: &SemanticPano, max_depth: f32, out: &mut [f32]) {
    let n = p.size.pixels();
    out.iter_mut().for_each(|v| *v = 0.0);
    for i in 0..n {
        let c = (p.class.get(i).copied().unwrap_or(0) as usize).min(NUM_CLASSES - 1);
        if let Some(v) = out.get_mut(c * n + i) {
            *v = 1.0;
        }
        if let Some(v) = out.get_mut(NUM_CLASSES * n + i) {
            *v = (p.depth.get(i).copied().unwrap_or(0.0) / max_depth).clamp(0.0, 1.0);
        }
    }
}

/// The input tensor of a batch of guidance panoramas.
pub fn guidance_tensor(gs: &[&Guidance], cfg: &NetConfig) -> candle_core::Result<Tensor> {
    let n = cfg.height * cfg.width;
    let mut data = vec![0f32; gs.len() * IN_CHANNELS * n];
    data.par_chunks_mut(IN_CHANNELS * n)
        .zip(gs)
        .for_each(|(out, g)| encode_guidance(g, cfg.max_depth_m, out));
    tensor(data, (gs.len(), IN_CHANNELS, cfg.height, cfg.width))
}

/// The posterior input tensor of a batch of ground-truth panoramas.
pub fn target_tensor(ps: &[&SemanticPano], cfg: &NetConfig) -> candle_core::Result<Tensor> {
    let n = cfg.height * cfg.width;
    let mut data = vec![0f32; ps.len() * TARGET_CHANNELS * n];
    data.par_chunks_mut(TARGET_CHANNELS * n)
        .zip(ps)
        .for_each(|(out, p)| encode_target(p, cfg.max_depth_m, out));
    tensor(data, (ps.len(), TARGET_CHANNELS, cfg.height, cfg.width))
}

/// `n` standard normal draws from a seeded stream (the noise of `z`).
pub fn normal_noise(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    Init::Normal { std: 1.0 }.draw(n, rng)
}

/// Lowers the void logit by `void_offset` (see [`StructureGenerator`]).
pub fn offset_void(logits: &Tensor, void_offset: f32) -> candle_core::Result<Tensor> {
    if void_offset == 0.0 {
        return Ok(logits.clone());
    }
    let mut v = vec![0f32; NUM_CLASSES];
    v[0] = -void_offset;
    logits.broadcast_add(&tensor(v, (1, NUM_CLASSES, 1, 1))?)
}

/// Turns network outputs into predicted panoramas, the void logit lowered by `void_offset`.
pub fn to_soft_panos(
    logits: &Tensor,
    depth: &Tensor,
    cfg: &NetConfig,
    void_offset: f32,
) -> candle_core::Result<Vec<SoftPano>> {
    let logits = &offset_void(logits, void_offset)?;
    let b = logits.dim(0)?;
    let size = PanoSize {
        height: cfg.height,
        width: cfg.width,
    };
    let n = size.pixels();
    let (classes, pixels) = (logits.dim(1)?, logits.dim(2)? * logits.dim(3)?);
    if classes != NUM_CLASSES || pixels != n || depth.elem_count() != b * n {
        candle_core::bail!(
            "structure output {:?} and depth {:?} do not fit {NUM_CLASSES} classes at {}x{}",
            logits.dims(),
            depth.dims(),
            cfg.height,
            cfg.width
        );
    }
    let logits = logits.flatten_all()?.to_vec1::<f32>()?;
    let depth = (depth * f64::from(cfg.max_depth_m))?
        .flatten_all()?
        .to_vec1::<f32>()?;
    Ok(logits
        .chunks_exact(NUM_CLASSES * n)
        .zip(depth.chunks_exact(n))
        .map(|(x, d)| SoftPano {
            size,
            probs: softmax_pixel_major(x, NUM_CLASSES),
            depth: d.to_vec(),
        })
        .collect())
}

/// The softmax over the classes of one panorama's `[classes, pixels]` logits, written
/// pixel-major (`[pixels, classes]`, as [`SoftPano`] keeps them). The arithmetic is that of
/// candle's `softmax` over dimension 1 followed by a permute, to the last bit: the maximum,
/// `exp(x - max)`, their sum in class order from zero, one division. On tensors this was a
/// tenth of a Pathdreamer planning run, mostly strided reductions and the permuting copy.
fn softmax_pixel_major(x: &[f32], classes: usize) -> Vec<f32> {
    let pixels = x.len() / classes;
    let mut out = vec![0f32; x.len()];
    for (p, row) in out.chunks_exact_mut(classes).enumerate() {
        let column = x.iter().skip(p).step_by(pixels);
        let max = column
            .clone()
            .fold(f32::NEG_INFINITY, |m, &v| if v > m { v } else { m });
        let mut sum = 0f32;
        for (o, &v) in row.iter_mut().zip(column) {
            *o = (v - max).exp();
            sum += *o;
        }
        for o in row.iter_mut() {
            *o /= sum;
        }
    }
    out
}

/// The trained Structure Generator.
///
/// Its class probabilities are the network's softmax with the void logit lowered by a
/// per-checkpoint `void_offset`, calibrated after each training stage on random walks over
/// the train scans to maximise mIOU. Cross-entropy makes the network calibrated for
/// accuracy, and since nine pixels in ten are void, a guided pixel that is right about half
/// the time stays void under the argmax; IoU counts a missed object and a false one alike,
/// so it is best served by predicting an object from a lower probability than one half
/// (`docs/decisions/structure-gen-void-offset.md`).
pub struct StructureGenerator {
    net: Net,
    stage: Stage,
    void_offset: f32,
}

/// One batch of predictions of `net` (see [`StructureGenerator::predict_with`]).
pub fn predict_net(
    net: &Net,
    guidance: &[Guidance],
    latent: Latent,
    void_offset: f32,
) -> Result<Vec<SoftPano>, WorldModelError> {
    let cfg = net.config();
    let size = PanoSize {
        height: cfg.height,
        width: cfg.width,
    };
    if let Some(g) = guidance.iter().find(|g| g.size != size) {
        return Err(WorldModelError::Invalid(format!(
            "guidance of {}x{} pixels, the Structure Generator takes {}x{}",
            g.size.height, g.size.width, size.height, size.width
        )));
    }
    let mut out = Vec::with_capacity(guidance.len());
    for (chunk_ix, chunk) in guidance.chunks(MAX_BATCH).enumerate() {
        let o = forward(net, chunk, latent, chunk_ix * MAX_BATCH)?;
        out.extend(to_soft_panos(&o.logits, &o.depth, cfg, void_offset)?);
    }
    Ok(out)
}

/// The network's raw outputs for a chunk of guidance whose first item is item `first` of
/// the whole batch (for the sample streams).
pub fn forward(
    net: &Net,
    chunk: &[Guidance],
    latent: Latent,
    first: usize,
) -> Result<net::Output, WorldModelError> {
    let refs: Vec<&Guidance> = chunk.iter().collect();
    let x = guidance_tensor(&refs, net.config())?;
    let enc = net.encode(&x)?;
    let prior = net.prior(&enc)?;
    let z = match latent {
        Latent::Mean => prior.mu.clone(),
        Latent::Sample { seed } => {
            let (b, c, h, w) = prior.mu.dims4()?;
            let per = c * h * w;
            let mut eps = Vec::with_capacity(b * per);
            for i in 0..b {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream((first + i) as u64);
                eps.extend(normal_noise(&mut rng, per));
            }
            let eps = tensor(eps, (b, c, h, w))?;
            (&prior.mu + (prior.logvar * 0.5)?.exp()?.mul(&eps)?)?
        }
    };
    let o = net.decode(&enc, &z)?;
    Ok(net::Output {
        logits: o.logits.detach(),
        depth: o.depth.detach(),
    })
}

impl StructureGenerator {
    /// Wraps a network (e.g. during training).
    pub fn from_net(net: Net, stage: Stage, void_offset: f32) -> Self {
        StructureGenerator {
            net,
            stage,
            void_offset,
        }
    }

    /// How much the void logit is lowered before the softmax.
    pub fn void_offset(&self) -> f32 {
        self.void_offset
    }

    /// The same network with another void offset (the checkpoint's is calibrated on
    /// train-scan walks by mIOU; diagnostics ask what another one would change).
    pub fn with_void_offset(self, void_offset: f32) -> Self {
        StructureGenerator {
            void_offset,
            ..self
        }
    }

    /// Loads the recurrent-stage weights of a checkpoint.
    pub fn load(path: &Path) -> Result<Self, WorldModelError> {
        Self::load_stage(path, Stage::Recurrent)
    }

    /// Loads one stage's weights of a checkpoint.
    pub fn load_stage(path: &Path, stage: Stage) -> Result<Self, WorldModelError> {
        let (cfg, mut stages, offsets) = read_checkpoint(path)?;
        let bad = |msg: String| WorldModelError::Checkpoint {
            path: path.to_path_buf(),
            msg,
        };
        let weights = stages
            .remove(&stage)
            .ok_or_else(|| bad(format!("no {} weights", stage.prefix())))?;
        let void_offset = offsets.get(&stage).copied().ok_or_else(|| {
            bad(format!(
                "has no void offset of its {} stage",
                stage.prefix()
            ))
        })?;
        let vb = VarBuilder::from_tensors(weights, DTYPE, &Device::Cpu);
        let net = Net::new(vb, &cfg).map_err(|e| bad(format!("does not fit the network: {e}")))?;
        Ok(StructureGenerator {
            net,
            stage,
            void_offset,
        })
    }

    /// The network.
    pub fn net(&self) -> &Net {
        &self.net
    }

    /// The stage the weights come from.
    pub fn stage(&self) -> Stage {
        self.stage
    }

    /// The panorama size the network takes.
    pub fn size(&self) -> PanoSize {
        let c = self.net.config();
        PanoSize {
            height: c.height,
            width: c.width,
        }
    }

    /// Predicts with the prior mean or prior samples.
    pub fn predict_with(
        &self,
        guidance: &[Guidance],
        latent: Latent,
    ) -> Result<Vec<SoftPano>, WorldModelError> {
        predict_net(&self.net, guidance, latent, self.void_offset)
    }
}

impl WorldModel for StructureGenerator {
    /// The prior mean's prediction (deterministic).
    fn predict(&self, guidance: &[Guidance]) -> Result<Vec<SoftPano>, WorldModelError> {
        self.predict_with(guidance, Latent::Mean)
    }
}

pub use crate::checkpoint::Weights;
use crate::checkpoint::{read_staged, setting, write_staged};

/// A checkpoint's configuration, weights and void offsets by stage.
pub type Checkpoint = (NetConfig, HashMap<Stage, Weights>, HashMap<Stage, f32>);

/// Writes a checkpoint: each stage's weights under its prefix, and the configuration and
/// the void offsets in the metadata ([`crate::checkpoint`]).
pub fn write_checkpoint(
    path: &Path,
    cfg: &NetConfig,
    stages: &[(Stage, &Weights, f32)],
) -> Result<(), WorldModelError> {
    let bad = |msg: String| WorldModelError::Checkpoint {
        path: path.to_path_buf(),
        msg,
    };
    let mut meta = HashMap::new();
    meta.insert(
        CONFIG_KEY.to_string(),
        serde_json::to_string(cfg).map_err(|e| bad(e.to_string()))?,
    );
    let offsets: HashMap<Stage, f32> = stages.iter().map(|(s, _, o)| (*s, *o)).collect();
    // Through a JSON value, whose objects keep their keys sorted: the same run writes the
    // same bytes.
    let offsets = serde_json::to_value(&offsets).map_err(|e| bad(e.to_string()))?;
    meta.insert(OFFSETS_KEY.to_string(), offsets.to_string());
    let weights: Vec<(Stage, &Weights)> = stages.iter().map(|(s, w, _)| (*s, *w)).collect();
    write_staged(path, meta, &weights)
}

/// Reads a checkpoint: its configuration, each stage's weights and void offset.
pub fn read_checkpoint(path: &Path) -> Result<Checkpoint, WorldModelError> {
    let bad = |msg: String| WorldModelError::Checkpoint {
        path: path.to_path_buf(),
        msg,
    };
    let staged = read_staged(path)?;
    let cfg: NetConfig = setting(
        path,
        &staged.metadata,
        CONFIG_KEY,
        "Structure Generator configuration",
    )?;
    cfg.validate().map_err(bad)?;
    // Without its calibration a network predicts with offset 0, which plans worse: a
    // checkpoint of the format before the offsets were calibrated is refused, not guessed.
    if !staged.metadata.contains_key(OFFSETS_KEY) {
        return Err(bad(format!(
            "has no void offsets in its metadata ({OFFSETS_KEY}; a checkpoint from before they were calibrated): retrain it with `vln-bench train structure-gen`"
        )));
    }
    let offsets: HashMap<Stage, f32> =
        setting(path, &staged.metadata, OFFSETS_KEY, "void offsets")?;
    if let Some((stage, o)) = offsets.iter().find(|(_, o)| !o.is_finite()) {
        return Err(bad(format!("the void offset of {} is {o}", stage.prefix())));
    }
    Ok((cfg, staged.stages, offsets))
}

#[cfg(test)]
mod tests {
    use super::net::tests::tiny;
    use super::train::new_net;
    use super::*;

    #[test]
    fn the_pixel_major_softmax_is_candles_to_the_last_bit() {
        let (classes, pixels) = (NUM_CLASSES, 37);
        let mut state = 11u64;
        let x: Vec<f32> = (0..2 * classes * pixels)
            .map(|_| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((state >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 30.0
            })
            .collect();
        let t = Tensor::from_slice(&x, (2, classes, 1, pixels), &Device::Cpu).unwrap();
        let want = candle_nn::ops::softmax(&t, 1)
            .unwrap()
            .permute((0, 2, 3, 1))
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let got: Vec<f32> = x
            .chunks_exact(classes * pixels)
            .flat_map(|one| softmax_pixel_major(one, classes))
            .collect();
        let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&got), bits(&want));
    }

    #[test]
    fn checkpoints_round_trip_and_bad_files_name_themselves() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("sg.safetensors");
        let (vm, _net) = new_net(&tiny(), 7).unwrap();
        let weights = super::train::snapshot(&vm).unwrap();
        write_checkpoint(
            &file,
            &tiny(),
            &[
                (Stage::TeacherForcing, &weights, 0.0),
                (Stage::Recurrent, &weights, 0.0),
            ],
        )
        .unwrap();
        let sg = StructureGenerator::load(&file).unwrap();
        let size = sg.size();
        let mut g = Guidance::empty(size);
        g.class[5] = 3;
        g.depth[5] = 1.0;
        g.mask[5] = true;
        let a = sg.predict(&[g.clone(), Guidance::empty(size)]).unwrap();
        let b = StructureGenerator::load_stage(&file, Stage::TeacherForcing)
            .unwrap()
            .predict(&[g.clone()])
            .unwrap();
        assert_eq!(a[0], b[0]);
        let sum: f32 = a[0].probs_at(5).iter().sum();
        assert!((sum - 1.0).abs() < 1e-4);
        // Samples differ from each other but repeat with the seed.
        let s1 = sg
            .predict_with(&[g.clone()], Latent::Sample { seed: 1 })
            .unwrap();
        let s1b = sg
            .predict_with(&[g.clone()], Latent::Sample { seed: 1 })
            .unwrap();
        let s2 = sg.predict_with(&[g], Latent::Sample { seed: 2 }).unwrap();
        assert_eq!(s1, s1b);
        assert_ne!(s1, s2);
        // Truncated file.
        let bytes = std::fs::read(&file).unwrap();
        let cut = dir.path().join("cut.safetensors");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let e = StructureGenerator::load(&cut).err().unwrap().to_string();
        assert!(e.contains("cut.safetensors") && !e.contains('\n'), "{e}");
        // A checkpoint of another architecture.
        let other = NetConfig {
            widths: [8, 16, 8],
            ..tiny()
        };
        let wrong = dir.path().join("wrong.safetensors");
        write_checkpoint(&wrong, &other, &[(Stage::Recurrent, &weights, 1.0)]).unwrap();
        let e = StructureGenerator::load(&wrong).err().unwrap().to_string();
        assert!(
            e.contains("wrong.safetensors") && e.contains("does not fit"),
            "{e}"
        );
        let e = StructureGenerator::load_stage(&wrong, Stage::TeacherForcing)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("no teacher_forcing weights"), "{e}");
        let missing = StructureGenerator::load(&dir.path().join("none.safetensors"))
            .err()
            .unwrap()
            .to_string();
        assert!(missing.contains("none.safetensors"), "{missing}");
    }

    #[test]
    fn encodings_put_classes_depth_and_mask_in_their_channels() {
        let size = PanoSize {
            height: 2,
            width: 4,
        };
        let mut g = Guidance::empty(size);
        g.class[3] = 5;
        g.depth[3] = 4.0;
        g.mask[3] = true;
        g.source_distance[3] = 2.0;
        g.source_depth[3] = 1.0;
        g.observed[3] = true;
        let mut out = vec![9.0; IN_CHANNELS * 8];
        encode_guidance(&g, 8.0, &mut out);
        assert_eq!(out[4 * 8 + 3], 1.0);
        assert_eq!(out[40 * 8 + 3], 0.5);
        assert_eq!(out[41 * 8 + 3], 1.0);
        assert_eq!(out[42 * 8 + 3], 0.25);
        assert_eq!(out[43 * 8 + 3], 0.125);
        assert_eq!(out[44 * 8 + 3], 1.0);
        assert_eq!(out.iter().sum::<f32>(), 3.875);
        let mut p = SemanticPano::blank(size);
        p.class[1] = 2;
        p.depth[1] = 2.0;
        let mut t = vec![0.0; TARGET_CHANNELS * 8];
        encode_target(&p, 8.0, &mut t);
        assert_eq!(t[2 * 8 + 1], 1.0);
        assert_eq!(t[0], 1.0);
        assert_eq!(t[41 * 8 + 1], 0.25);
    }
}
