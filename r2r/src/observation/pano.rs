//! World-aligned equirectangular panoramas.
//!
//! Column `c` of a `W`-wide panorama covers heading `((c + 0.5) / W) · 2π` (clockwise from
//! +y), row `r` of an `H`-high one elevation `π/2 − ((r + 0.5) / H) · π`. Pixels are stored
//! row-major. The x axis wraps around.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::categories::{Class, NUM_CLASSES};
use crate::geometry::{self, Camera, NUM_VIEWS, VIEW_HEIGHT, VIEW_WIDTH};

/// The size of a panorama.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct PanoSize {
    /// Rows (elevation).
    pub height: usize,
    /// Columns (heading).
    pub width: usize,
}

impl PanoSize {
    /// The default observation size, 32x64: one pixel is 5.6°. REVERIE's boxes are coarse
    /// (a box often spans a whole 60° view), each of the 36 views still covers about 12x11
    /// pixels for its features, and the world model trains at this size on 2 cores.
    pub const DEFAULT: PanoSize = PanoSize {
        height: 32,
        width: 64,
    };

    /// Number of pixels.
    pub fn pixels(&self) -> usize {
        self.height * self.width
    }

    /// Heading of the centre of column `col`.
    pub fn heading(&self, col: usize) -> f64 {
        (col as f64 + 0.5) / self.width as f64 * std::f64::consts::TAU
    }

    /// Elevation of the centre of row `row`.
    pub fn elevation(&self, row: usize) -> f64 {
        std::f64::consts::FRAC_PI_2 - (row as f64 + 0.5) / self.height as f64 * std::f64::consts::PI
    }

    /// Unit world direction of the centre of a pixel.
    pub fn direction(&self, pixel: usize) -> Vector3<f64> {
        geometry::direction(
            self.heading(pixel % self.width),
            self.elevation(pixel / self.width),
        )
    }

    /// The pixel seeing a direction of `heading` and `elevation`.
    pub fn pixel_of(&self, heading: f64, elevation: f64) -> usize {
        let col = (heading.rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU
            * self.width as f64)
            .floor() as usize;
        let row = ((std::f64::consts::FRAC_PI_2 - elevation) / std::f64::consts::PI
            * self.height as f64)
            .floor()
            .clamp(0.0, (self.height - 1) as f64) as usize;
        row * self.width + col.min(self.width - 1)
    }

    /// The pixel seeing a world direction.
    pub fn pixel_of_direction(&self, dir: &Vector3<f64>) -> usize {
        let (h, e) = geometry::heading_elevation(dir);
        self.pixel_of(h, e)
    }
}

/// A ground-truth semantic panorama: per pixel a class, a depth and an object instance.
#[derive(Debug, Clone, PartialEq)]
pub struct SemanticPano {
    /// Size.
    pub size: PanoSize,
    /// mpcat40 class per pixel (0 void: nothing annotated).
    pub class: Vec<Class>,
    /// Distance in metres to the object seen (0 where void).
    pub depth: Vec<f32>,
    /// Building-unique object id (0 where void; REVERIE's ids start at 1).
    pub instance: Vec<u16>,
}

impl SemanticPano {
    /// An all-void panorama.
    pub fn blank(size: PanoSize) -> Self {
        let n = size.pixels();
        SemanticPano {
            size,
            class: vec![0; n],
            depth: vec![0.0; n],
            instance: vec![0; n],
        }
    }

    /// The classes that cover at least one pixel, sorted, void excluded.
    pub fn classes_present(&self) -> Vec<Class> {
        let mut seen = [false; NUM_CLASSES];
        for &c in &self.class {
            if let Some(s) = seen.get_mut(c as usize) {
                *s = true;
            }
        }
        (1..NUM_CLASSES as Class)
            .filter(|&c| seen[c as usize])
            .collect()
    }
}

/// A predicted panorama: per pixel a distribution over the classes and a depth.
#[derive(Debug, Clone, PartialEq)]
pub struct SoftPano {
    /// Size.
    pub size: PanoSize,
    /// `NUM_CLASSES` probabilities per pixel, pixel-major.
    pub probs: Vec<f32>,
    /// Predicted depth in metres per pixel.
    pub depth: Vec<f32>,
}

impl SoftPano {
    /// The class distribution of a pixel.
    pub fn probs_at(&self, pixel: usize) -> &[f32] {
        let s = pixel * NUM_CLASSES;
        self.probs.get(s..s + NUM_CLASSES).unwrap_or(&[])
    }

    /// The most likely class of every pixel, as a semantic panorama (instances unknown).
    pub fn argmax(&self) -> SemanticPano {
        let n = self.size.pixels();
        let class = (0..n)
            .map(|p| {
                self.probs_at(p)
                    .iter()
                    .enumerate()
                    .fold((0usize, f32::NEG_INFINITY), |best, (c, &v)| {
                        if v > best.1 {
                            (c, v)
                        } else {
                            best
                        }
                    })
                    .0 as Class
            })
            .collect::<Vec<_>>();
        let depth = class
            .iter()
            .zip(&self.depth)
            .map(|(&c, &d)| if c == 0 { 0.0 } else { d })
            .collect();
        SemanticPano {
            size: self.size,
            class,
            depth,
            instance: vec![0; n],
        }
    }
}

/// Read access to a panorama's pixels, hard (ground truth) or soft (predicted): the one
/// interface the feature extractor reads, so every observation source goes through the same
/// function.
pub trait PanoView {
    /// Size.
    fn size(&self) -> PanoSize;
    /// Adds the pixel's class mass (summing to 1) to `out`.
    fn add_class_mass(&self, pixel: usize, out: &mut [f32; NUM_CLASSES]);
    /// The pixel's depth and the mass of its non-void classes.
    fn depth_and_mass(&self, pixel: usize) -> (f32, f32);
}

impl PanoView for SemanticPano {
    fn size(&self) -> PanoSize {
        self.size
    }
    fn add_class_mass(&self, pixel: usize, out: &mut [f32; NUM_CLASSES]) {
        if let Some(slot) = self.class.get(pixel).and_then(|&c| out.get_mut(c as usize)) {
            *slot += 1.0;
        }
    }
    fn depth_and_mass(&self, pixel: usize) -> (f32, f32) {
        match self.class.get(pixel) {
            Some(&c) if c != 0 => (self.depth.get(pixel).copied().unwrap_or(0.0), 1.0),
            _ => (0.0, 0.0),
        }
    }
}

impl PanoView for SoftPano {
    fn size(&self) -> PanoSize {
        self.size
    }
    fn add_class_mass(&self, pixel: usize, out: &mut [f32; NUM_CLASSES]) {
        for (o, p) in out.iter_mut().zip(self.probs_at(pixel)) {
            *o += p;
        }
    }
    fn depth_and_mass(&self, pixel: usize) -> (f32, f32) {
        let void = self.probs_at(pixel).first().copied().unwrap_or(1.0);
        (
            self.depth.get(pixel).copied().unwrap_or(0.0),
            (1.0 - void).max(0.0),
        )
    }
}

/// A pixel of a panorama inside the image of one of the 36 views, with where it lands.
#[derive(Debug, Clone, Copy)]
pub struct FrustumPixel {
    /// Pixel index in the panorama.
    pub pixel: u32,
    /// Image column in the 640x480 view.
    pub u: f32,
    /// Image row in the 640x480 view.
    pub v: f32,
}

/// For each of the 36 views, the panorama pixels whose centres fall inside its image.
#[derive(Debug, Clone)]
pub struct Frusta {
    size: PanoSize,
    views: Vec<Vec<FrustumPixel>>,
}

impl Frusta {
    /// The tables for panoramas of `size`.
    pub fn new(size: PanoSize) -> Self {
        let dirs: Vec<Vector3<f64>> = (0..size.pixels()).map(|p| size.direction(p)).collect();
        let views = (0..NUM_VIEWS)
            .map(|ix| {
                let cam = Camera::of_view(ix);
                dirs.iter()
                    .enumerate()
                    .filter_map(|(p, d)| {
                        let (u, v) = cam.project(d)?;
                        ((0.0..VIEW_WIDTH).contains(&u) && (0.0..VIEW_HEIGHT).contains(&v))
                            .then_some(FrustumPixel {
                                pixel: p as u32,
                                u: u as f32,
                                v: v as f32,
                            })
                    })
                    .collect()
            })
            .collect();
        Frusta { size, views }
    }

    /// The panorama size the tables are for.
    pub fn size(&self) -> PanoSize {
        self.size
    }

    /// The pixels of view `ix` (empty for an index outside 0..36).
    pub fn view(&self, ix: usize) -> &[FrustumPixel] {
        self.views.get(ix).map(Vec::as_slice).unwrap_or(&[])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_centres_round_trip() {
        let s = PanoSize::DEFAULT;
        for p in 0..s.pixels() {
            assert_eq!(s.pixel_of_direction(&s.direction(p)), p);
        }
        // Column 0 starts at heading 0 (+y); a quarter turn clockwise is +x.
        assert_eq!(s.pixel_of(0.01, 0.0) % s.width, 0);
        let east = s.pixel_of_direction(&Vector3::new(1.0, 0.0, 0.0));
        assert_eq!(east % s.width, s.width / 4);
        assert!(s.elevation(0) > 1.5 && s.elevation(s.height - 1) < -1.5);
    }

    #[test]
    fn every_pixel_near_the_horizon_is_in_some_view() {
        let s = PanoSize::DEFAULT;
        let f = Frusta::new(s);
        let mut covered = vec![0; s.pixels()];
        for ix in 0..NUM_VIEWS {
            for fp in f.view(ix) {
                covered[fp.pixel as usize] += 1;
            }
        }
        // Views reach ±(30° + 30°) elevation: rows within ±55° are all covered.
        for (p, &n) in covered.iter().enumerate() {
            if s.elevation(p / s.width).abs() < 55f64.to_radians() {
                assert!(n >= 1, "pixel {p}");
            }
        }
        // A view's centre pixel projects near the image centre.
        let centre = f
            .view(13)
            .iter()
            .min_by(|a, b| {
                let da = (a.u - 320.0).powi(2) + (a.v - 240.0).powi(2);
                let db = (b.u - 320.0).powi(2) + (b.v - 240.0).powi(2);
                da.total_cmp(&db)
            })
            .unwrap();
        let d = s.direction(centre.pixel as usize);
        let (h, e) = geometry::heading_elevation(&d);
        assert!((h - geometry::view_heading(13)).abs() < 0.1 && e.abs() < 0.1);
    }
}
