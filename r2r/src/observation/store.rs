//! The ground-truth observations of every included viewpoint — structure panoramas and
//! their features, caption words and detections — built in parallel and cached on disk.
//!
//! The cache file is named by a hash of everything that determines its content — the
//! settings, the versions of the object-map and painting code, and a fingerprint of the data
//! — so a change of any of them builds a new file instead of serving a stale one.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rayon::prelude::*;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};

use super::annotations::Annotations;
use super::detections::PlacementCounts;
use super::features::{view_features, FEATURE_DIM};
// Defined beside the layers it holds, so that the annotations can paint with it without
// importing this store (which builds on them).
use super::langnav::{Detection, ScanLangNav};
use super::language::{CaptionVocab, LanguageIndex, ScanWords, ViewWords};
use super::layered::{self, Detections, Language, Observation, Structure};
pub use super::painting::ObsSettings;
use super::painting::{ScanPainter, ZStats};
use super::pano::{Frusta, SemanticPano};
use crate::categories::Categories;
use crate::data_dir::DataDir;
use crate::error::{Error, Result};
use crate::geometry::NUM_VIEWS;
use crate::manifest::sha256_bytes;
use crate::navgraph::Node;

/// Bump when the painting or the object map changes what a panorama holds.
///
/// 2: the structure layer paints the DETR detections too; the language and detection
/// layers.
pub const GROUND_TRUTH_VERSION: u32 = 2;

/// What building the ground truth did, for `vln-bench obs stats`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct BuildReport {
    /// What became of the detections.
    pub placement: PlacementCounts,
    /// What the z-buffer did with their pixels.
    pub zbuffer: ZStats,
    /// Share of all panorama pixels that are not void.
    pub non_void_share: f64,
}

/// Ground truth of one scan.
#[derive(Debug, Clone)]
struct ScanTruth {
    panos: Vec<SemanticPano>,
    features: Vec<f32>,
    /// Captions and the detections of the detection layer.
    langnav: Arc<ScanLangNav>,
    words: Arc<ScanWords>,
    train: bool,
}

/// Ground-truth observations of every included viewpoint of every scan: the structure
/// panoramas and their (v1) features, the caption words and the detections.
#[derive(Debug)]
pub struct GroundTruth {
    settings: ObsSettings,
    frusta: Frusta,
    scans: BTreeMap<String, ScanTruth>,
    vocab: Arc<CaptionVocab>,
    report: BuildReport,
}

/// Where the ground truth came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Origin {
    /// Built now (and written to the cache file, if any).
    Built(Option<PathBuf>),
    /// Read from this cache file.
    Cached(PathBuf),
}

impl GroundTruth {
    /// Builds the ground truth of all scans of the data directory.
    pub fn build(data: &DataDir, categories: &Categories, settings: ObsSettings) -> Result<Self> {
        Ok(Self::from_annotations(
            &Annotations::load(data, categories)?,
            settings,
        ))
    }

    /// Paints every viewpoint of the annotations, computes its features, builds the
    /// caption vocabulary from the train scans and encodes every caption.
    pub fn from_annotations(annotations: &Annotations, settings: ObsSettings) -> Self {
        let frusta = Frusta::new(settings.size);
        let vocab = Arc::new(CaptionVocab::build(
            annotations
                .scans()
                .filter(|s| s.train)
                .flat_map_iter(|s| s.langnav.all_captions()),
        ));
        let min_confidence = settings.min_confidence();
        let built: Vec<(String, ScanTruth, PlacementCounts, ZStats)> = annotations
            .scans()
            .map(|s| {
                let (placed, counts) = match &settings.detections {
                    Some(d) => s.place_detections(d),
                    None => (Vec::new(), PlacementCounts::default()),
                };
                let painter =
                    ScanPainter::new(&frusta, s.graph, s.boxes, s.map).with_detections(&placed);
                let painted: Vec<(SemanticPano, ZStats)> = (0..s.graph.len() as Node)
                    .into_par_iter()
                    .map(|n| painter.paint_counted(n, settings.layers))
                    .collect();
                let mut z = ZStats::default();
                painted.iter().for_each(|(_, zs)| z.add(zs));
                let panos: Vec<SemanticPano> = painted.into_iter().map(|(p, _)| p).collect();
                let features = features_of(&panos, &frusta);
                let words = ScanWords::encode(&vocab, s.langnav.all_captions());
                let truth = ScanTruth {
                    panos,
                    features,
                    langnav: Arc::new(s.langnav.confident(min_confidence)),
                    words: Arc::new(words),
                    train: s.train,
                };
                (s.graph.scan().to_string(), truth, counts, z)
            })
            .collect();
        let mut report = BuildReport::default();
        let mut scans = BTreeMap::new();
        for (scan, truth, counts, z) in built {
            report.placement.add(&counts);
            report.zbuffer.add(&z);
            scans.insert(scan, truth);
        }
        report.non_void_share = non_void_share(&scans);
        GroundTruth {
            settings,
            frusta,
            scans,
            vocab,
            report,
        }
    }

    /// The ground truth with the default settings, through the cache in
    /// `$VLN_BENCH_CACHE` when it is set: what every command that observes uses.
    pub fn load_default(data: &DataDir) -> Result<Self> {
        Self::load(data, ObsSettings::default())
    }

    /// The ground truth with `settings` (e.g. the annotation-only structure of before v2),
    /// through the same cache.
    pub fn load(data: &DataDir, settings: ObsSettings) -> Result<Self> {
        let categories = Categories::load(data)?;
        let cache = default_cache_dir();
        let (gt, _) = Self::load_or_build(data, &categories, settings, cache.as_deref())?;
        Ok(gt)
    }

    /// Reads the cache file for these settings and data from `cache_dir`, or builds the
    /// ground truth and writes it there.
    pub fn load_or_build(
        data: &DataDir,
        categories: &Categories,
        settings: ObsSettings,
        cache_dir: Option<&Path>,
    ) -> Result<(Self, Origin)> {
        let Some(dir) = cache_dir else {
            return Ok((
                Self::build(data, categories, settings)?,
                Origin::Built(None),
            ));
        };
        let file = dir.join(format!(
            "ground-truth-{}.safetensors",
            cache_key(data, settings)?
        ));
        if file.is_file() {
            // A damaged or foreign file is rebuilt rather than trusted.
            if let Ok(gt) = Self::read(&file, settings) {
                return Ok((gt, Origin::Cached(file)));
            }
        }
        let gt = Self::build(data, categories, settings)?;
        gt.write(&file)?;
        Ok((gt, Origin::Built(Some(file))))
    }

    /// A copy in which every viewpoint `n` for which `replace(scan, n)` names another
    /// viewpoint of the scan shows that one's panorama (its features recomputed) and
    /// captions: for tests that change what an agent must not see. The detections stay.
    pub fn with_replaced(&self, replace: impl Fn(&str, Node) -> Option<Node> + Sync) -> Self {
        let scans = self
            .scans
            .iter()
            .map(|(scan, t)| {
                let source = |n: usize| -> usize {
                    Node::try_from(n)
                        .ok()
                        .and_then(|node| replace(scan, node))
                        .map(|m| m as usize)
                        .filter(|&m| m < t.panos.len())
                        .unwrap_or(n)
                };
                let panos: Vec<SemanticPano> = (0..t.panos.len())
                    .into_par_iter()
                    .filter_map(|n| t.panos.get(source(n)).cloned())
                    .collect();
                let features = features_of(&panos, &self.frusta);
                let truth = ScanTruth {
                    panos,
                    features,
                    words: Arc::new(t.words.remapped(source)),
                    ..t.clone_layers()
                };
                (scan.clone(), truth)
            })
            .collect();
        GroundTruth {
            settings: self.settings,
            frusta: self.frusta.clone(),
            scans,
            vocab: self.vocab.clone(),
            report: self.report,
        }
    }

    /// The settings the panoramas were built with.
    pub fn settings(&self) -> ObsSettings {
        self.settings
    }

    /// The frustum tables of the panorama size.
    pub fn frusta(&self) -> &Frusta {
        &self.frusta
    }

    /// The scans covered.
    pub fn scans(&self) -> impl Iterator<Item = &str> {
        self.scans.keys().map(String::as_str)
    }

    /// Number of viewpoints covered.
    pub fn num_viewpoints(&self) -> usize {
        self.scans.values().map(|s| s.panos.len()).sum()
    }

    /// Number of viewpoints of a scan.
    pub fn num_viewpoints_of(&self, scan: &str) -> Option<usize> {
        Some(self.scans.get(scan)?.panos.len())
    }

    /// The panorama of a viewpoint.
    pub fn pano(&self, scan: &str, node: Node) -> Option<&SemanticPano> {
        self.scans.get(scan)?.panos.get(node as usize)
    }

    /// The (v1) features of a viewpoint's structure (`FEATURE_DIM` numbers).
    pub fn features(&self, scan: &str, node: Node) -> Option<&[f32]> {
        let s = node as usize * FEATURE_DIM;
        self.scans.get(scan)?.features.get(s..s + FEATURE_DIM)
    }

    /// The caption vocabulary.
    pub fn vocab(&self) -> &CaptionVocab {
        &self.vocab
    }

    /// What building did (for a ground truth read from the cache: what building it did).
    pub fn report(&self) -> &BuildReport {
        &self.report
    }

    /// The caption of one view of a viewpoint.
    pub fn caption(&self, scan: &str, node: Node, view: usize) -> Option<&str> {
        let t = self.scans.get(scan)?;
        ((node as usize) < t.panos.len() && view < NUM_VIEWS).then(|| t.langnav.caption(node, view))
    }

    /// The caption words of each view of a viewpoint.
    pub fn words(&self, scan: &str, node: Node) -> Option<ViewWords<'_>> {
        self.scans.get(scan)?.words.viewpoint(node as usize)
    }

    /// The detections of a viewpoint at least [`ObsSettings::min_confidence`] confident.
    pub fn detections(&self, scan: &str, node: Node) -> Option<&[Detection]> {
        let t = self.scans.get(scan)?;
        ((node as usize) < t.panos.len()).then(|| t.langnav.detections(node))
    }

    /// The whole observation of a viewpoint.
    pub fn observation(&self, scan: &str, node: Node) -> Option<Observation<'_>> {
        Some(Observation {
            structure: Structure::Hard(self.pano(scan, node)?),
            language: Language::Words(self.words(scan, node)?),
            detections: Detections::Boxes(self.detections(scan, node)?),
        })
    }

    /// The layered features of a viewpoint ([`layered::LAYERED_FEATURE_DIM`] numbers), computed on demand:
    /// all viewpoints' would take 0.9 GB.
    pub fn layered_features(&self, scan: &str, node: Node) -> Option<Vec<f32>> {
        let obs = self.observation(scan, node)?;
        Some(layered::features_with_structure(
            self.features(scan, node)?,
            &obs,
        ))
    }

    /// Whether a scan is one of the train scans.
    pub fn is_train_scan(&self, scan: &str) -> bool {
        self.scans.get(scan).is_some_and(|t| t.train)
    }

    /// The distinct caption bags of the train scans' views, for decoding a predicted bag
    /// into the nearest real caption.
    pub fn train_language_index(&self) -> LanguageIndex {
        LanguageIndex::new(
            self.scans
                .values()
                .filter(|t| t.train)
                .flat_map(|t| {
                    (0..t.panos.len()).filter_map(move |n| {
                        let w = t.words.viewpoint(n)?;
                        Some(
                            (0..NUM_VIEWS)
                                .map(move |v| (w.view(v), t.langnav.caption(n as Node, v))),
                        )
                    })
                })
                .flatten(),
        )
    }

    fn write(&self, file: &Path) -> Result<()> {
        let size = self.settings.size;
        let mut class = Vec::new();
        let mut depth = Vec::new();
        let mut instance = Vec::new();
        let (mut text, mut caption_starts) = (Vec::new(), Vec::new());
        let (mut word_ids, mut word_starts) = (Vec::new(), Vec::new());
        let (mut dets, mut det_starts) = (Vec::new(), Vec::new());
        let mut scans = Vec::new();
        for (scan, t) in &self.scans {
            for p in &t.panos {
                class.extend_from_slice(&p.class);
                depth.extend(p.depth.iter().flat_map(|d| d.to_le_bytes()));
                instance.extend(p.instance.iter().flat_map(|i| i.to_le_bytes()));
            }
            let (txt, cs, ds, dss) = t.langnav.parts();
            text.extend_from_slice(txt.as_bytes());
            caption_starts.extend(cs.iter().flat_map(|x| x.to_le_bytes()));
            for d in ds {
                let row = [
                    f32::from(d.view),
                    f32::from(d.class),
                    d.bbox[0],
                    d.bbox[1],
                    d.bbox[2],
                    d.bbox[3],
                    d.confidence,
                ];
                dets.extend(row.iter().flat_map(|x| x.to_le_bytes()));
            }
            det_starts.extend(dss.iter().flat_map(|x| x.to_le_bytes()));
            let (ids, ws) = t.words.parts();
            word_ids.extend(ids.iter().flat_map(|x| x.to_le_bytes()));
            word_starts.extend(ws.iter().flat_map(|x| x.to_le_bytes()));
            scans.push(ScanMeta {
                scan: scan.clone(),
                viewpoints: t.panos.len(),
                text_bytes: txt.len(),
                detections: ds.len(),
                words: ids.len(),
                train: t.train,
            });
        }
        let n = scans.iter().map(|c| c.viewpoints).sum::<usize>();
        let shape = vec![n, size.height, size.width];
        fn view<'b>(dtype: Dtype, shape: Vec<usize>, bytes: &'b [u8]) -> Result<TensorView<'b>> {
            TensorView::new(dtype, shape, bytes)
                .map_err(|e| Error::Invalid(format!("cannot pack the cache: {e}")))
        }
        let tensors = vec![
            ("class", view(Dtype::U8, shape.clone(), &class)?),
            ("depth", view(Dtype::F32, shape.clone(), &depth)?),
            ("instance", view(Dtype::U16, shape, &instance)?),
            ("caption_text", view(Dtype::U8, vec![text.len()], &text)?),
            (
                "caption_starts",
                view(Dtype::U32, vec![caption_starts.len() / 4], &caption_starts)?,
            ),
            (
                "word_ids",
                view(Dtype::U16, vec![word_ids.len() / 2], &word_ids)?,
            ),
            (
                "word_starts",
                view(Dtype::U32, vec![word_starts.len() / 4], &word_starts)?,
            ),
            (
                "detections",
                view(Dtype::F32, vec![dets.len() / 28, 7], &dets)?,
            ),
            (
                "detection_starts",
                view(Dtype::U32, vec![det_starts.len() / 4], &det_starts)?,
            ),
        ];
        let meta = CacheMeta {
            settings: self.settings,
            scans,
            vocab: self.vocab.parts(),
            report: self.report,
        };
        let mut info = std::collections::HashMap::new();
        info.insert(
            "vln_bench".to_string(),
            serde_json::to_string(&meta).map_err(|e| Error::Invalid(e.to_string()))?,
        );
        let bytes = safetensors::tensor::serialize(tensors, Some(info))
            .map_err(|e| Error::Invalid(format!("cannot write the cache: {e}")))?;
        if let Some(parent) = file.parent() {
            std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
        }
        // Written whole, then renamed, so a reader never sees half a file.
        crate::fs::write_atomic(file, &bytes).map_err(|e| Error::io(file, e))
    }

    fn read(file: &Path, settings: ObsSettings) -> Result<Self> {
        let bad = |m: String| Error::format(file, m);
        let bytes = std::fs::read(file).map_err(|e| Error::io(file, e))?;
        let (_, header) = SafeTensors::read_metadata(&bytes).map_err(|e| bad(e.to_string()))?;
        let meta: CacheMeta = header
            .metadata()
            .as_ref()
            .and_then(|m| m.get("vln_bench"))
            .and_then(|s| serde_json::from_str(s).ok())
            .ok_or_else(|| bad("no vln_bench metadata".into()))?;
        if meta.settings != settings {
            return Err(bad("built with other settings".into()));
        }
        let st = SafeTensors::deserialize(&bytes).map_err(|e| bad(e.to_string()))?;
        let get = |name: &str, dtype: Dtype| -> Result<&[u8]> {
            let t = st.tensor(name).map_err(|e| bad(e.to_string()))?;
            if t.dtype() != dtype {
                return Err(bad(format!("{name} has dtype {:?}", t.dtype())));
            }
            Ok(t.data())
        };
        let size = settings.size;
        let px = size.pixels();
        let total: usize = meta.scans.iter().map(|c| c.viewpoints).sum();
        let (class, depth, instance) = (
            get("class", Dtype::U8)?,
            get("depth", Dtype::F32)?,
            get("instance", Dtype::U16)?,
        );
        if class.len() != total * px
            || depth.len() != 4 * total * px
            || instance.len() != 2 * total * px
        {
            return Err(bad("tensor sizes do not match the metadata".into()));
        }
        let mut text = Cursor::new(get("caption_text", Dtype::U8)?, 1);
        let mut caption_starts = Cursor::new(get("caption_starts", Dtype::U32)?, 4);
        let mut word_ids = Cursor::new(get("word_ids", Dtype::U16)?, 2);
        let mut word_starts = Cursor::new(get("word_starts", Dtype::U32)?, 4);
        let mut dets = Cursor::new(get("detections", Dtype::F32)?, 28);
        let mut det_starts = Cursor::new(get("detection_starts", Dtype::U32)?, 4);
        let frusta = Frusta::new(size);
        let mut scans = BTreeMap::new();
        let mismatch = || bad("the layers do not match the metadata".into());
        let mut at = 0;
        for m in meta.scans {
            let count = m.viewpoints;
            let panos: Vec<SemanticPano> = (at..at + count)
                .map(|i| SemanticPano {
                    size,
                    class: class[i * px..(i + 1) * px].to_vec(),
                    depth: depth[4 * i * px..4 * (i + 1) * px]
                        .chunks_exact(4)
                        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                        .collect(),
                    instance: instance[2 * i * px..2 * (i + 1) * px]
                        .chunks_exact(2)
                        .map(|b| u16::from_le_bytes([b[0], b[1]]))
                        .collect(),
                })
                .collect();
            at += count;
            let features = features_of(&panos, &frusta);
            let txt = String::from_utf8(text.take(m.text_bytes).ok_or_else(mismatch)?.to_vec())
                .map_err(|_| mismatch())?;
            let starts = caption_starts
                .u32s(count * NUM_VIEWS + 1)
                .ok_or_else(mismatch)?;
            let detections = dets
                .take(m.detections)
                .ok_or_else(mismatch)?
                .chunks_exact(28)
                .map(|b| {
                    let f: Vec<f32> = b
                        .chunks_exact(4)
                        .map(|x| f32::from_le_bytes([x[0], x[1], x[2], x[3]]))
                        .collect();
                    Detection {
                        view: f[0] as u8,
                        class: f[1] as u8,
                        bbox: [f[2], f[3], f[4], f[5]],
                        confidence: f[6],
                    }
                })
                .collect();
            let dstarts = det_starts.u32s(count + 1).ok_or_else(mismatch)?;
            let langnav =
                ScanLangNav::from_parts(txt, starts, detections, dstarts).ok_or_else(mismatch)?;
            let ids: Vec<u16> = word_ids
                .take(m.words)
                .ok_or_else(mismatch)?
                .chunks_exact(2)
                .map(|b| u16::from_le_bytes([b[0], b[1]]))
                .collect();
            let wstarts = word_starts
                .u32s(count * NUM_VIEWS + 1)
                .ok_or_else(mismatch)?;
            let words = ScanWords::from_parts(ids, wstarts).ok_or_else(mismatch)?;
            let truth = ScanTruth {
                panos,
                features,
                langnav: Arc::new(langnav),
                words: Arc::new(words),
                train: m.train,
            };
            scans.insert(m.scan, truth);
        }
        Ok(GroundTruth {
            settings,
            frusta,
            scans,
            vocab: Arc::new(
                CaptionVocab::from_parts(meta.vocab.0, meta.vocab.1).ok_or_else(mismatch)?,
            ),
            report: meta.report,
        })
    }
}

impl ScanTruth {
    /// A copy of the layers other than the structure (shared, not copied).
    fn clone_layers(&self) -> ScanTruth {
        ScanTruth {
            panos: Vec::new(),
            features: Vec::new(),
            langnav: self.langnav.clone(),
            words: self.words.clone(),
            train: self.train,
        }
    }
}

/// Reads consecutive records of `width` bytes from a cache tensor.
struct Cursor<'b> {
    bytes: &'b [u8],
    width: usize,
    at: usize,
}

impl<'b> Cursor<'b> {
    fn new(bytes: &'b [u8], width: usize) -> Self {
        Cursor {
            bytes,
            width,
            at: 0,
        }
    }

    /// The next `n` records' bytes.
    fn take(&mut self, n: usize) -> Option<&'b [u8]> {
        let end = self.at.checked_add(n.checked_mul(self.width)?)?;
        let out = self.bytes.get(self.at..end)?;
        self.at = end;
        Some(out)
    }

    /// The next `n` records as little-endian u32s.
    fn u32s(&mut self, n: usize) -> Option<Vec<u32>> {
        Some(
            self.take(n)?
                .chunks_exact(4)
                .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect(),
        )
    }
}

#[derive(Serialize, Deserialize)]
struct ScanMeta {
    scan: String,
    viewpoints: usize,
    text_bytes: usize,
    detections: usize,
    words: usize,
    train: bool,
}

#[derive(Serialize, Deserialize)]
struct CacheMeta {
    settings: ObsSettings,
    scans: Vec<ScanMeta>,
    vocab: (Vec<String>, Vec<(String, u16)>),
    report: BuildReport,
}

/// Share of non-void pixels over every panorama.
fn non_void_share(scans: &BTreeMap<String, ScanTruth>) -> f64 {
    let (mut filled, mut all) = (0usize, 0usize);
    for p in scans.values().flat_map(|t| &t.panos) {
        filled += p.class.iter().filter(|&&c| c != 0).count();
        all += p.class.len();
    }
    if all == 0 {
        0.0
    } else {
        filled as f64 / all as f64
    }
}

fn features_of(panos: &[SemanticPano], frusta: &Frusta) -> Vec<f32> {
    let per: Vec<Vec<f32>> = panos.par_iter().map(|p| view_features(p, frusta)).collect();
    per.concat()
}

/// The cache directory, `$VLN_BENCH_CACHE`; `None` (no caching) when it is not set.
///
/// Caching is opt-in: building all layers of all 10,567 viewpoints takes about 3 s in a
/// release build, reading the 180 MB cache file back about 0.3 s.
pub fn default_cache_dir() -> Option<PathBuf> {
    std::env::var_os("VLN_BENCH_CACHE")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
}

/// A hash of everything the cached ground truth depends on.
fn cache_key(data: &DataDir, settings: ObsSettings) -> Result<String> {
    let fingerprint = data_fingerprint(data)?;
    let key = serde_json::json!({
        "version": GROUND_TRUTH_VERSION,
        "objects": crate::objects::OBJECT_MAP_VERSION,
        "settings": settings,
        "data": fingerprint,
    });
    Ok(sha256_bytes(key.to_string().as_bytes())[..16].to_string())
}

/// The data's identity: the checksum of its manifest when it has one, else the sizes and
/// modification times of the files the ground truth reads.
fn data_fingerprint(data: &DataDir) -> Result<String> {
    let manifest = data.manifest_file();
    if manifest.is_file() {
        return Ok(sha256_bytes(&data.read(&manifest)?));
    }
    let mut parts = Vec::new();
    for dir in [
        "connectivity",
        "REVERIE/BBox",
        "LangNav/r2r_blip_DETR_vis2text",
        "matterport",
        "R2R",
    ] {
        let path = data.root().join(dir);
        let entries = std::fs::read_dir(&path).map_err(|e| Error::io(&path, e))?;
        for e in entries.flatten() {
            if let Ok(m) = e.metadata() {
                let modified = m
                    .modified()
                    .ok()
                    .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
                    .map_or(0, |d| d.as_nanos());
                parts.push(format!("{:?} {} {modified}", e.file_name(), m.len()));
            }
        }
    }
    parts.sort();
    Ok(sha256_bytes(parts.join("\n").as_bytes()))
}
