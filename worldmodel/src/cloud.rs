//! The point-cloud memory of an episode and its re-projection into guidance panoramas.
//!
//! Every annotated pixel of an observed (or predicted) panorama becomes a world point: the
//! viewpoint's position plus the pixel's depth along the pixel's direction. To see the
//! episode from another viewpoint, every point is projected into that viewpoint's
//! equirectangular panorama with a z-buffer (nearest point wins), splatted over the pixels
//! that its source pixel's patch of surface covers from the target, which keeps the guidance
//! free of the cracks a one-pixel splat leaves when the camera moves toward a surface. Every
//! point also remembers which of its panorama's 36 views saw it most centrally, so the
//! re-projection carries the language layer too: each target view gets the mix of the source
//! views whose points land in its frustum, weighted by the pixels each covers (the **language
//! guidance**). Clones share per-panorama chunks: a clone per candidate prefix is cheap.

use std::sync::{Arc, OnceLock};

use r2r::categories::Class;
use r2r::geometry::{self, NUM_VIEWS};
use r2r::observation::language::MAX_WORDS;
use r2r::observation::pano::{Frusta, PanoSize, SemanticPano, SoftPano};

use crate::language::VIEW_BAGS;

/// How much larger than its source pixel a point's footprint is drawn: slightly more than
/// half a pixel on each side, so that neighbouring points overlap instead of leaving cracks.
const FOOTPRINT: f32 = 0.6;
/// The largest splat half-size in rows; a point nearer than this many times its source
/// distance is drawn no bigger (it would be a wall of one class over the panorama).
const MAX_HALF_ROWS: f32 = 3.0;
/// The largest splat half-size in columns (near the poles columns are narrow).
const MAX_HALF_COLS: f32 = 6.0;
/// Points nearer than this to the target are not drawn (they would cover everything).
const MIN_DEPTH: f32 = 0.05;

/// The points that one panorama contributed.
#[derive(Debug, Clone, Default)]
struct Chunk {
    /// Where the panorama was taken.
    origin: [f32; 3],
    /// Whether it was observed (ground truth) rather than predicted.
    observed: bool,
    /// World positions.
    xyz: Vec<[f32; 3]>,
    /// Classes (never void).
    class: Vec<Class>,
    /// Half the physical height of the patch the point stands for, in metres.
    half_v: Vec<f32>,
    /// Half its physical width.
    half_h: Vec<f32>,
    /// The point's depth in its source panorama.
    src_depth: Vec<f32>,
    /// The view of its source panorama that saw it most centrally.
    view: Vec<u8>,
    /// The panorama's language layer ([`VIEW_BAGS`] numbers, view-major), if it came with
    /// one.
    language: Option<Arc<[f32]>>,
}

/// Directions of the pixel centres of one panorama size, the cosine of each row's
/// elevation, the view nearest to each pixel and the 36 views' frusta.
#[derive(Debug)]
struct PixelTable {
    dirs: Vec<[f32; 3]>,
    row_cos: Vec<f32>,
    nearest_view: Vec<u8>,
    frusta: Frusta,
}

impl PixelTable {
    fn new(size: PanoSize) -> Self {
        let dirs = (0..size.pixels())
            .map(|p| {
                let d = size.direction(p);
                [d.x as f32, d.y as f32, d.z as f32]
            })
            .collect();
        let row_cos = (0..size.height)
            .map(|r| size.elevation(r).cos() as f32)
            .collect();
        let nearest_view = (0..size.pixels())
            .map(|p| {
                let (h, e) = geometry::heading_elevation(&size.direction(p));
                geometry::nearest_view(h, e) as u8
            })
            .collect();
        PixelTable {
            dirs,
            row_cos,
            nearest_view,
            frusta: Frusta::new(size),
        }
    }

    /// The table of `size`; the default size's is built once per process, because every
    /// planner decision starts a cloud.
    fn of(size: PanoSize) -> Arc<PixelTable> {
        static DEFAULT: OnceLock<Arc<PixelTable>> = OnceLock::new();
        if size == PanoSize::DEFAULT {
            DEFAULT
                .get_or_init(|| Arc::new(PixelTable::new(size)))
                .clone()
        } else {
            Arc::new(PixelTable::new(size))
        }
    }
}

/// An episode's memory: the world points of every panorama added so far.
///
/// `Clone` is cheap (the chunks are shared), so a planner can clone the cloud of the visited
/// prefix for each candidate and add that candidate's predicted panoramas.
#[derive(Debug, Clone)]
pub struct PointCloud {
    size: PanoSize,
    table: Arc<PixelTable>,
    chunks: Vec<Arc<Chunk>>,
}

/// What a point cloud shows from one viewpoint: per pixel the class of the nearest point
/// (0 where no point lands), its distance and whether any point landed there.
#[derive(Debug, Clone, PartialEq)]
pub struct Guidance {
    /// Size of the panorama.
    pub size: PanoSize,
    /// Class of the nearest point per pixel; 0 where unguided.
    pub class: Vec<Class>,
    /// Distance in metres from the viewpoint to that point; 0 where unguided.
    pub depth: Vec<f32>,
    /// Whether a point landed on the pixel.
    pub mask: Vec<bool>,
    /// Distance in metres from the viewpoint to where the winning point's panorama was
    /// taken (how far the guidance was carried); 0 where unguided.
    pub source_distance: Vec<f32>,
    /// The winning point's depth in its own panorama; 0 where unguided.
    pub source_depth: Vec<f32>,
    /// Whether the winning point comes from an observed (not a predicted) panorama.
    pub observed: Vec<bool>,
    /// The language guidance: per target view, the bags of the source views whose points
    /// land in its frustum, weighted by the pixels each covers ([`VIEW_BAGS`] numbers,
    /// view-major); empty when no panorama of the cloud came with language.
    pub language: Vec<f32>,
    /// Per target view, the share of its frustum's pixels that language guidance covers
    /// (36 numbers, 0 where unguided; empty with `language`).
    pub language_coverage: Vec<f32>,
    /// The language layer of the last observed panorama that came with one, view by view
    /// in world directions (what the "repeated" observation shows; empty without one).
    pub language_repeated: Vec<f32>,
    /// Distance in metres from the viewpoint to where that panorama was taken (0 without
    /// one).
    pub repeated_distance: f32,
}

impl Guidance {
    /// An unguided panorama (nothing known).
    pub fn empty(size: PanoSize) -> Self {
        let n = size.pixels();
        Guidance {
            size,
            class: vec![0; n],
            depth: vec![0.0; n],
            mask: vec![false; n],
            source_distance: vec![0.0; n],
            source_depth: vec![0.0; n],
            observed: vec![false; n],
            language: Vec::new(),
            language_coverage: Vec::new(),
            language_repeated: Vec::new(),
            repeated_distance: 0.0,
        }
    }

    /// The language guidance of view `ix` (`MAX_WORDS` numbers) and its coverage, if the
    /// guidance carries language and covers any of the view.
    pub fn language_view(&self, ix: usize) -> Option<(&[f32], f32)> {
        let cov = self.language_coverage.get(ix).copied()?;
        let bag = self.language.get(ix * MAX_WORDS..(ix + 1) * MAX_WORDS)?;
        (cov > 0.0).then_some((bag, cov))
    }

    /// Number of guided pixels.
    pub fn guided(&self) -> usize {
        self.mask.iter().filter(|&&m| m).count()
    }

    /// The guidance as a semantic panorama (void where unguided), e.g. to draw it.
    pub fn to_pano(&self) -> SemanticPano {
        let mut p = SemanticPano::blank(self.size);
        p.class.clone_from(&self.class);
        p.depth.clone_from(&self.depth);
        p
    }

    /// Rotates the world about z by `cols` pixel columns (heading increases by
    /// `cols · 2π / width`) and then, if `mirror`, mirrors it (x → −x, heading → −heading).
    /// Guidance is world-aligned, so rotating or mirroring the world only moves its columns.
    /// The language guidance is dropped: a rotation by pixel columns is not a whole number of
    /// views (the transform serves the Structure Generator's augmentation, which reads none).
    pub fn transformed(&self, cols: usize, mirror: bool) -> Self {
        Guidance {
            size: self.size,
            class: transform_columns(&self.class, self.size, cols, mirror),
            depth: transform_columns(&self.depth, self.size, cols, mirror),
            mask: transform_columns(&self.mask, self.size, cols, mirror),
            source_distance: transform_columns(&self.source_distance, self.size, cols, mirror),
            source_depth: transform_columns(&self.source_depth, self.size, cols, mirror),
            observed: transform_columns(&self.observed, self.size, cols, mirror),
            language: Vec::new(),
            language_coverage: Vec::new(),
            language_repeated: Vec::new(),
            repeated_distance: 0.0,
        }
    }
}

/// The column permutation of a world rotation by `cols` columns followed by an optional
/// mirror, applied to any per-pixel array of a panorama of `size`.
pub fn transform_columns<T: Copy>(v: &[T], size: PanoSize, cols: usize, mirror: bool) -> Vec<T> {
    let w = size.width;
    let mut out = v.to_vec();
    if w == 0 {
        return out;
    }
    for (r, row) in v.chunks_exact(w).enumerate() {
        for (c, &x) in row.iter().enumerate() {
            let rotated = (c + cols) % w;
            let dst = if mirror { w - 1 - rotated } else { rotated };
            out[r * w + dst] = x;
        }
    }
    out
}

impl PointCloud {
    /// An empty cloud for panoramas of `size`.
    pub fn new(size: PanoSize) -> Self {
        PointCloud {
            size,
            table: PixelTable::of(size),
            chunks: Vec::new(),
        }
    }

    /// The panorama size.
    pub fn size(&self) -> PanoSize {
        self.size
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.chunks.iter().map(|c| c.xyz.len()).sum()
    }

    /// Whether the cloud holds no point.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Number of panoramas added.
    pub fn num_panoramas(&self) -> usize {
        self.chunks.len()
    }

    /// Adds a real panorama observed at `position` (world coordinates of the viewpoint,
    /// `NavGraph::position`). Void pixels and pixels without a positive depth add nothing.
    /// A panorama of another size than the cloud's is ignored.
    pub fn add_observed(&mut self, position: [f64; 3], pano: &SemanticPano) {
        self.add_observed_with(position, pano, None);
    }

    /// [`add_observed`](Self::add_observed) with the panorama's language layer
    /// ([`VIEW_BAGS`] numbers, e.g. [`crate::language::dense`] of its caption words); a
    /// layer of another length is ignored.
    pub fn add_observed_with(
        &mut self,
        position: [f64; 3],
        pano: &SemanticPano,
        language: Option<Arc<[f32]>>,
    ) {
        if pano.size != self.size {
            return;
        }
        self.add_pixels(
            position,
            true,
            pano.class.iter().copied().zip(pano.depth.iter().copied()),
            language,
        );
    }

    /// Adds a predicted panorama (its argmax class and depth) so that a rollout stays
    /// consistent. Pixels whose most likely class is void add nothing.
    pub fn add_predicted(&mut self, position: [f64; 3], pano: &SoftPano) {
        self.add_predicted_with(position, pano, None);
    }

    /// [`add_predicted`](Self::add_predicted) with a predicted language layer
    /// ([`VIEW_BAGS`] word probabilities).
    pub fn add_predicted_with(
        &mut self,
        position: [f64; 3],
        pano: &SoftPano,
        language: Option<Arc<[f32]>>,
    ) {
        if pano.size != self.size {
            return;
        }
        let hard = pano.argmax();
        self.add_pixels(
            position,
            false,
            hard.class.iter().copied().zip(hard.depth.iter().copied()),
            language,
        );
    }

    fn add_pixels(
        &mut self,
        position: [f64; 3],
        observed: bool,
        pixels: impl Iterator<Item = (Class, f32)>,
        language: Option<Arc<[f32]>>,
    ) {
        let o = [position[0] as f32, position[1] as f32, position[2] as f32];
        let w = self.size.width;
        // Angular size of a pixel: the same in both directions for a 2:1 panorama.
        let dv = std::f32::consts::PI / self.size.height as f32;
        let dh = std::f32::consts::TAU / w as f32;
        let mut chunk = Chunk {
            origin: o,
            observed,
            language: language.filter(|l| l.len() == VIEW_BAGS),
            ..Chunk::default()
        };
        for (p, (c, d)) in pixels.enumerate() {
            if c == 0 || !(d > 0.0 && d.is_finite()) {
                continue;
            }
            let (Some(dir), Some(&cos)) = (self.table.dirs.get(p), self.table.row_cos.get(p / w))
            else {
                continue;
            };
            chunk
                .xyz
                .push([o[0] + d * dir[0], o[1] + d * dir[1], o[2] + d * dir[2]]);
            chunk.class.push(c);
            chunk.half_v.push(FOOTPRINT * d * dv);
            chunk.half_h.push(FOOTPRINT * d * dh * cos);
            chunk.src_depth.push(d);
            chunk
                .view
                .push(self.table.nearest_view.get(p).copied().unwrap_or(0));
        }
        self.chunks.push(Arc::new(chunk));
    }

    /// Re-projects every point into the viewpoint at `position` with a z-buffer.
    pub fn guidance(&self, position: [f64; 3]) -> Guidance {
        let size = self.size;
        let (h, w) = (size.height, size.width);
        let mut g = Guidance::empty(size);
        if h == 0 || w == 0 {
            return g;
        }
        let mut zbuf = vec![f32::INFINITY; size.pixels()];
        // Per pixel, the winning point's chunk and source view (for the language guidance).
        let mut winner: Vec<Option<(u32, u8)>> = vec![None; size.pixels()];
        let o = [position[0] as f32, position[1] as f32, position[2] as f32];
        let px = std::f32::consts::PI / h as f32; // radians per row (and per column)
        let (wf, hf) = (w as f32, h as f32);
        for (k, chunk) in self.chunks.iter().enumerate() {
            let carried = ((chunk.origin[0] - o[0]).powi(2)
                + (chunk.origin[1] - o[1]).powi(2)
                + (chunk.origin[2] - o[2]).powi(2))
            .sqrt();
            for i in 0..chunk.xyz.len() {
                let p = chunk.xyz[i];
                let (dx, dy, dz) = (p[0] - o[0], p[1] - o[1], p[2] - o[2]);
                let horiz = (dx * dx + dy * dy).sqrt();
                let dist = (horiz * horiz + dz * dz).sqrt();
                if dist < MIN_DEPTH {
                    continue;
                }
                let heading = dx.atan2(dy).rem_euclid(std::f32::consts::TAU);
                let elevation = dz.atan2(horiz);
                // Continuous pixel coordinates with pixel centres at integers.
                let col_f = heading / std::f32::consts::TAU * wf - 0.5;
                let row_f =
                    (std::f32::consts::FRAC_PI_2 - elevation) / std::f32::consts::PI * hf - 0.5;
                let half_rows = (chunk.half_v[i] / dist / px).min(MAX_HALF_ROWS);
                let cos = elevation.cos().max(1e-3);
                let half_cols = (chunk.half_h[i] / dist / (px * cos)).min(MAX_HALF_COLS);
                let r0 = ((row_f - half_rows).ceil() as i64).max(0);
                let r1 = ((row_f + half_rows).floor() as i64).min(h as i64 - 1);
                let c0 = (col_f - half_cols).ceil() as i64;
                let c1 = (col_f + half_cols).floor() as i64;
                // The pixel containing the point is always drawn, however small the splat.
                let own_r = (row_f.round() as i64).clamp(0, h as i64 - 1);
                let own_c = col_f.round() as i64;
                let (r0, r1) = (r0.min(own_r), r1.max(own_r));
                let (c0, c1) = (c0.min(own_c), c1.max(own_c));
                let class = chunk.class[i];
                let view = chunk.view.get(i).copied().unwrap_or(0);
                for r in r0..=r1 {
                    let base = r as usize * w;
                    for c in c0..=c1 {
                        let pix = base + c.rem_euclid(w as i64) as usize;
                        if dist < zbuf[pix] {
                            zbuf[pix] = dist;
                            g.class[pix] = class;
                            g.depth[pix] = dist;
                            g.mask[pix] = true;
                            g.source_distance[pix] = carried;
                            g.source_depth[pix] = chunk.src_depth[i];
                            g.observed[pix] = chunk.observed;
                            winner[pix] = Some((k as u32, view));
                        }
                    }
                }
            }
        }
        self.fill_language(&mut g, &winner);
        if let Some(last) = self
            .chunks
            .iter()
            .rev()
            .find(|c| c.observed && c.language.is_some())
        {
            g.language_repeated = last.language.as_deref().unwrap_or_default().to_vec();
            g.repeated_distance = (0..3)
                .map(|k| (last.origin[k] - o[k]).powi(2))
                .sum::<f32>()
                .sqrt();
        }
        g
    }

    /// The language guidance from the winning points: each target view's bag is the mean
    /// of the source views' bags over its frustum's pixels that a point with language won.
    fn fill_language(&self, g: &mut Guidance, winner: &[Option<(u32, u8)>]) {
        if self.chunks.iter().all(|c| c.language.is_none()) {
            return;
        }
        g.language = vec![0.0; VIEW_BAGS];
        g.language_coverage = vec![0.0; NUM_VIEWS];
        let mut counts: Vec<((u32, u8), u32)> = Vec::new();
        for ix in 0..NUM_VIEWS {
            let frustum = self.table.frusta.view(ix);
            counts.clear();
            for fp in frustum {
                let Some(Some(w)) = winner.get(fp.pixel as usize) else {
                    continue;
                };
                let has_language = self
                    .chunks
                    .get(w.0 as usize)
                    .is_some_and(|c| c.language.is_some());
                if !has_language {
                    continue;
                }
                match counts.iter_mut().find(|(key, _)| key == w) {
                    Some((_, n)) => *n += 1,
                    None => counts.push((*w, 1)),
                }
            }
            let total: u32 = counts.iter().map(|(_, n)| n).sum();
            if total == 0 || frustum.is_empty() {
                continue;
            }
            g.language_coverage[ix] = total as f32 / frustum.len() as f32;
            let dst = &mut g.language[ix * MAX_WORDS..(ix + 1) * MAX_WORDS];
            for &((k, view), n) in &counts {
                let src = self
                    .chunks
                    .get(k as usize)
                    .and_then(|c| c.language.as_deref())
                    .and_then(|l| {
                        l.get(usize::from(view) * MAX_WORDS..(usize::from(view) + 1) * MAX_WORDS)
                    });
                if let Some(src) = src {
                    let w = n as f32 / total as f32;
                    for (d, s) in dst.iter_mut().zip(src) {
                        *d += w * s;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn size() -> PanoSize {
        PanoSize::DEFAULT
    }

    /// A panorama with a few rectangular "objects" at known depths.
    fn hand_made() -> SemanticPano {
        let s = size();
        let mut p = SemanticPano::blank(s);
        let mut paint = |rows: std::ops::Range<usize>, cols: std::ops::Range<usize>, c, d| {
            for r in rows {
                for col in cols.clone() {
                    p.class[r * s.width + col] = c;
                    p.depth[r * s.width + col] = d;
                }
            }
        };
        paint(10..20, 5..12, 3, 2.0);
        paint(14..24, 30..40, 5, 1.5);
        paint(8..12, 60..64, 7, 2.5);
        paint(8..12, 0..3, 7, 2.5);
        p
    }

    #[test]
    fn a_panorama_reprojected_to_its_own_viewpoint_reproduces_itself() {
        let pano = hand_made();
        let pos = [1.0, -2.0, 1.5];
        let mut cloud = PointCloud::new(size());
        cloud.add_observed(pos, &pano);
        let g = cloud.guidance(pos);
        for p in 0..size().pixels() {
            assert_eq!(g.mask[p], pano.class[p] != 0, "pixel {p}");
            if g.mask[p] {
                assert_eq!(g.class[p], pano.class[p], "pixel {p}");
                assert!((g.depth[p] - pano.depth[p]).abs() < 1e-4, "pixel {p}");
            }
        }
    }

    #[test]
    fn moving_the_target_shifts_content_consistently() {
        let s = size();
        // One object straight east (+x, heading 90°) of the origin at 2 m, on the horizon.
        let mut pano = SemanticPano::blank(s);
        let east = s.pixel_of(std::f64::consts::FRAC_PI_2 + 0.01, 0.01);
        pano.class[east] = 9;
        pano.depth[east] = 2.0;
        let mut cloud = PointCloud::new(s);
        cloud.add_observed([0.0, 0.0, 0.0], &pano);
        let point = s.direction(east) * 2.0;
        // From 1 m east of the origin it is still east, now ~1 m away.
        let g = cloud.guidance([1.0, 0.0, 0.0]);
        let hit = s.pixel_of(std::f64::consts::FRAC_PI_2, 0.0);
        let hits: Vec<usize> = (0..s.pixels()).filter(|&p| g.mask[p]).collect();
        assert!(!hits.is_empty());
        for &p in &hits {
            assert_eq!(g.class[p], 9);
            assert!(
                (g.depth[p] - ((point.x - 1.0).hypot(point.y).hypot(point.z)) as f32).abs() < 1e-4
            );
            // Within a pixel or two of due east.
            assert!((p % s.width).abs_diff(hit % s.width) <= 2, "{p}");
        }
        // From 2 m north of the object it lies south (heading 180°): the columns move by a
        // quarter turn.
        let g = cloud.guidance([point.x, point.y + 2.0, point.z]);
        let south = s.pixel_of(std::f64::consts::PI, 0.0);
        let hits: Vec<usize> = (0..s.pixels()).filter(|&p| g.mask[p]).collect();
        assert!(
            hits.iter().any(|&p| p == south || p == south - 1),
            "{hits:?}"
        );
        assert!(hits
            .iter()
            .all(|&p| (p % s.width).abs_diff(south % s.width) <= 1));
        // Approaching the object makes it cover more pixels, receding fewer.
        let near = cloud.guidance([point.x - 0.5, point.y, point.z]).guided();
        assert!(near > 1, "{near}");
    }

    #[test]
    fn nearer_points_win_the_z_buffer_and_predictions_add_points() {
        let s = size();
        let mut far = SemanticPano::blank(s);
        let mut near = SemanticPano::blank(s);
        let p = s.pixel_of(1.0, 0.2);
        far.class[p] = 4;
        far.depth[p] = 3.0;
        near.class[p] = 6;
        near.depth[p] = 1.0;
        let mut cloud = PointCloud::new(s);
        cloud.add_observed([0.0; 3], &far);
        let base = cloud.clone();
        cloud.add_observed([0.0; 3], &near);
        assert_eq!(cloud.guidance([0.0; 3]).class[p], 6);
        // The clone did not see the second panorama.
        assert_eq!(base.guidance([0.0; 3]).class[p], 4);
        assert_eq!(base.num_panoramas(), 1);
        // A predicted panorama adds its argmax classes (not void).
        let mut probs = vec![0.0; s.pixels() * 41];
        for q in 0..s.pixels() {
            probs[q * 41] = 1.0;
        }
        probs[p * 41] = 0.2;
        probs[p * 41 + 11] = 0.8;
        let mut depth = vec![1.0; s.pixels()];
        depth[p] = 0.5;
        let soft = SoftPano {
            size: s,
            probs,
            depth,
        };
        let mut c2 = base.clone();
        c2.add_predicted([0.0; 3], &soft);
        assert_eq!(c2.len(), 2);
        let g = c2.guidance([0.0; 3]);
        assert_eq!(g.class[p], 11);
        assert!((g.depth[p] - 0.5).abs() < 1e-5);
        assert!(!g.observed[p]);
        assert_eq!(g.source_depth[p], 0.5);
        // Provenance of observed points: carried 2 m, seen at 3 m in their own panorama.
        let g = base.guidance([0.0, 0.0, 2.0]);
        let hit = (0..s.pixels()).find(|&q| g.mask[q]).unwrap();
        assert!(g.observed[hit]);
        assert!((g.source_distance[hit] - 2.0).abs() < 1e-5);
        assert!((g.source_depth[hit] - 3.0).abs() < 1e-5);
    }

    #[test]
    fn language_guidance_carries_each_views_bag_to_where_its_points_land() {
        use crate::language::VIEW_BAGS;
        let pano = hand_made();
        let pos = [1.0, -2.0, 1.5];
        // View ix says word ix.
        let mut language = vec![0.0f32; VIEW_BAGS];
        for ix in 0..NUM_VIEWS {
            language[ix * MAX_WORDS + ix] = 1.0;
        }
        let mut plain = PointCloud::new(size());
        plain.add_observed(pos, &pano);
        assert!(
            plain.guidance(pos).language.is_empty(),
            "no language, no language guidance"
        );
        let mut cloud = PointCloud::new(size());
        cloud.add_observed_with(pos, &pano, Some(Arc::from(language.clone())));
        let g = cloud.guidance(pos);
        assert_eq!(g.language.len(), VIEW_BAGS);
        assert_eq!(g.language_repeated, language);
        assert_eq!(g.repeated_distance, 0.0);
        let mut guided_views = 0;
        for ix in 0..NUM_VIEWS {
            let Some((bag, cov)) = g.language_view(ix) else {
                continue;
            };
            guided_views += 1;
            assert!(cov > 0.0 && cov <= 1.0);
            // A mix of bags: the weights sum to one, and the view's own word is among them
            // whenever one of its most central points landed in its frustum.
            let total: f32 = bag.iter().sum();
            assert!((total - 1.0).abs() < 1e-4, "view {ix}: {total}");
        }
        assert!(guided_views > 0);
        // The first object (rows 10..20, columns 5..12) is seen most centrally by one view;
        // from the same viewpoint that view's bag is carried into that view.
        let (h, e) = geometry::heading_elevation(&size().direction(15 * size().width + 8));
        let v = geometry::nearest_view(h, e);
        let (bag, _) = g.language_view(v).expect("the object's view is guided");
        assert!(bag[v] > 0.0, "view {v} carries its own word");
        // A transformed guidance drops the language.
        assert!(g.transformed(3, false).language.is_empty());
    }

    #[test]
    fn column_transforms_rotate_and_mirror() {
        let s = PanoSize {
            height: 2,
            width: 4,
        };
        let v: Vec<u8> = (0..8).collect();
        assert_eq!(
            transform_columns(&v, s, 1, false),
            vec![3, 0, 1, 2, 7, 4, 5, 6]
        );
        assert_eq!(
            transform_columns(&v, s, 0, true),
            vec![3, 2, 1, 0, 7, 6, 5, 4]
        );
        // Rotating the world and re-projecting agrees with rotating the guidance.
        let size = size();
        let pano = hand_made();
        let pos = [0.3, 0.2, 1.4];
        let target = [1.3, -0.4, 1.5];
        let mut cloud = PointCloud::new(size);
        cloud.add_observed(pos, &pano);
        let g = cloud.guidance(target).transformed(16, true);
        // The same world turned a quarter (16 columns: heading + 90°) and mirrored.
        // Heading h → h + 90° maps (x, y) to (y, −x); the mirror then negates x.
        let rot = |p: [f64; 3]| [-p[1], -p[0], p[2]];
        let rotated_pano = SemanticPano {
            class: transform_columns(&pano.class, size, 16, true),
            depth: transform_columns(&pano.depth, size, 16, true),
            ..pano.clone()
        };
        let mut cloud2 = PointCloud::new(size);
        cloud2.add_observed(rot(pos), &rotated_pano);
        let g2 = cloud2.guidance(rot(target));
        let same = (0..size.pixels())
            .filter(|&p| g.class[p] == g2.class[p])
            .count();
        assert!(same as f64 > 0.99 * size.pixels() as f64, "{same}");
    }
}
