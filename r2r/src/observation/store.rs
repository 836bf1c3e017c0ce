//! The ground-truth panoramas and features of every included viewpoint, built in parallel
//! and cached on disk.
//!
//! The cache file is named by a hash of everything that determines its content — the
//! settings, the versions of the object-map and painting code, and a fingerprint of the data
//! — so a change of any of them builds a new file instead of serving a stale one.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};

use super::annotations::Annotations;
use super::features::{view_features, FEATURE_DIM};
use super::painting::ScanPainter;
// Defined beside the layers it holds, so that the annotations can paint with it without
// importing this store (which builds on them).
pub use super::painting::ObsSettings;
use super::pano::{Frusta, SemanticPano};
use crate::categories::Categories;
use crate::data_dir::DataDir;
use crate::error::{Error, Result};
use crate::manifest::sha256_bytes;
use crate::navgraph::Node;

/// Bump when the painting or the object map changes what a panorama holds.
pub const GROUND_TRUTH_VERSION: u32 = 1;

/// Ground truth of one scan.
#[derive(Debug, Clone)]
struct ScanTruth {
    panos: Vec<SemanticPano>,
    features: Vec<f32>,
}

/// Ground-truth panoramas and features of every included viewpoint of every scan.
#[derive(Debug)]
pub struct GroundTruth {
    settings: ObsSettings,
    frusta: Frusta,
    scans: BTreeMap<String, ScanTruth>,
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

    /// Paints every viewpoint of the annotations and computes its features.
    pub fn from_annotations(annotations: &Annotations, settings: ObsSettings) -> Self {
        let frusta = Frusta::new(settings.size);
        let scans = annotations
            .scans()
            .map(|s| {
                let painter = ScanPainter::new(&frusta, s.graph, s.boxes, s.map);
                let panos: Vec<SemanticPano> = (0..s.graph.len() as Node)
                    .into_par_iter()
                    .map(|n| painter.paint(n, settings.layers))
                    .collect();
                let features = features_of(&panos, &frusta);
                (s.graph.scan().to_string(), ScanTruth { panos, features })
            })
            .collect::<BTreeMap<_, _>>();
        GroundTruth {
            settings,
            frusta,
            scans,
        }
    }

    /// The ground truth with the default settings, through the cache in
    /// `$VLN_BENCH_CACHE` when it is set: what every command that observes uses.
    pub fn load_default(data: &DataDir) -> Result<Self> {
        let categories = Categories::load(data)?;
        let cache = default_cache_dir();
        let (gt, _) =
            Self::load_or_build(data, &categories, ObsSettings::default(), cache.as_deref())?;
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

    /// A copy with the panorama of every viewpoint where `replace` says so swapped (and its
    /// features recomputed): for tests that change what an agent must not see.
    pub fn with_replaced(
        &self,
        replace: impl Fn(&str, Node, &SemanticPano) -> Option<SemanticPano> + Sync,
    ) -> Self {
        let scans = self
            .scans
            .iter()
            .map(|(scan, t)| {
                let panos: Vec<SemanticPano> = t
                    .panos
                    .par_iter()
                    .enumerate()
                    .map(|(n, p)| replace(scan, n as Node, p).unwrap_or_else(|| p.clone()))
                    .collect();
                let features = features_of(&panos, &self.frusta);
                (scan.clone(), ScanTruth { panos, features })
            })
            .collect();
        GroundTruth {
            settings: self.settings,
            frusta: self.frusta.clone(),
            scans,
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

    /// The panorama of a viewpoint.
    pub fn pano(&self, scan: &str, node: Node) -> Option<&SemanticPano> {
        self.scans.get(scan)?.panos.get(node as usize)
    }

    /// The features of a viewpoint (`FEATURE_DIM` numbers).
    pub fn features(&self, scan: &str, node: Node) -> Option<&[f32]> {
        let s = node as usize * FEATURE_DIM;
        self.scans.get(scan)?.features.get(s..s + FEATURE_DIM)
    }

    fn write(&self, file: &Path) -> Result<()> {
        let size = self.settings.size;
        let mut class = Vec::new();
        let mut depth = Vec::new();
        let mut instance = Vec::new();
        let mut counts = Vec::new();
        for (scan, t) in &self.scans {
            counts.push((scan.clone(), t.panos.len()));
            for p in &t.panos {
                class.extend_from_slice(&p.class);
                depth.extend(p.depth.iter().flat_map(|d| d.to_le_bytes()));
                instance.extend(p.instance.iter().flat_map(|i| i.to_le_bytes()));
            }
        }
        let n = counts.iter().map(|c| c.1).sum::<usize>();
        let shape = vec![n, size.height, size.width];
        fn view<'b>(dtype: Dtype, shape: &[usize], bytes: &'b [u8]) -> Result<TensorView<'b>> {
            TensorView::new(dtype, shape.to_vec(), bytes)
                .map_err(|e| Error::Invalid(format!("cannot pack the cache: {e}")))
        }
        let tensors = vec![
            ("class", view(Dtype::U8, &shape, &class)?),
            ("depth", view(Dtype::F32, &shape, &depth)?),
            ("instance", view(Dtype::U16, &shape, &instance)?),
        ];
        let meta = CacheMeta {
            settings: self.settings,
            scans: counts,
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
        let tmp = file.with_extension("part");
        std::fs::write(&tmp, bytes).map_err(|e| Error::io(&tmp, e))?;
        std::fs::rename(&tmp, file).map_err(|e| Error::io(file, e))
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
        let total: usize = meta.scans.iter().map(|c| c.1).sum();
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
        let frusta = Frusta::new(size);
        let mut scans = BTreeMap::new();
        let mut at = 0;
        for (scan, count) in meta.scans {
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
            scans.insert(scan, ScanTruth { panos, features });
        }
        Ok(GroundTruth {
            settings,
            frusta,
            scans,
        })
    }
}

#[derive(Serialize, Deserialize)]
struct CacheMeta {
    settings: ObsSettings,
    scans: Vec<(String, usize)>,
}

fn features_of(panos: &[SemanticPano], frusta: &Frusta) -> Vec<f32> {
    let per: Vec<Vec<f32>> = panos.par_iter().map(|p| view_features(p, frusta)).collect();
    per.concat()
}

/// The cache directory, `$VLN_BENCH_CACHE`; `None` (no caching) when it is not set.
///
/// Caching is opt-in: building all 10,567 viewpoints takes about 0.3 s in a release build,
/// about as long as reading the 150 MB cache file back.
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
    for dir in ["connectivity", "REVERIE/BBox", "matterport"] {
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
