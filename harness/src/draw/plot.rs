//! Small line plots drawn straight into a PNG (no font files needed: the 8x8 bitmap font of
//! [`super`]).

use image::{Rgb, RgbImage};

use super::{fill, put, text};

/// One line of a plot.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// Line colour.
    pub color: [u8; 3],
    /// (x, y) points, drawn in order.
    pub points: Vec<(f64, f64)>,
    /// Optional (low, high) interval at each point, drawn as an error bar.
    pub intervals: Option<Vec<(f64, f64)>>,
    /// Drawn dashed (a variant of another series of the same colour).
    pub dashed: bool,
}

/// A distinct colour for series `i`.
pub fn color(i: usize) -> [u8; 3] {
    const PALETTE: [[u8; 3]; 8] = [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [127, 127, 127],
    ];
    PALETTE[i % PALETTE.len()]
}

const W: u32 = 640;
const H: u32 = 420;
const LEFT: u32 = 56;
const RIGHT: u32 = 170;
const TOP: u32 = 30;
const BOTTOM: u32 = 44;
const INK: Rgb<u8> = Rgb([30, 30, 30]);
const GRID: Rgb<u8> = Rgb([225, 225, 225]);

/// Draws `series` against integer-labelled x ticks, with the y range covering every point
/// and interval.
pub fn line_plot(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    x_ticks: &[f64],
) -> RgbImage {
    let mut img = RgbImage::from_pixel(W, H, Rgb([255, 255, 255]));
    let frame = Frame::new(series, x_ticks);
    text(&mut img, LEFT, 8, title, INK);
    frame.draw_axes(&mut img, x_ticks, x_label, y_label);
    for (i, s) in series.iter().enumerate() {
        frame.draw_series(&mut img, i, s);
    }
    img
}

/// The plotting area: the data ranges and the y grid step.
struct Frame {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    step: f64,
}

impl Frame {
    /// Ranges covering every point, interval and tick.
    fn new(series: &[Series], x_ticks: &[f64]) -> Self {
        let ys = series.iter().flat_map(|s| {
            s.points
                .iter()
                .map(|p| p.1)
                .chain(s.intervals.iter().flatten().flat_map(|iv| [iv.0, iv.1]))
        });
        let (mut y0, mut y1) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| {
            (a.min(y), b.max(y))
        });
        if !y0.is_finite() || !y1.is_finite() {
            (y0, y1) = (0.0, 1.0);
        }
        let step = nice_step((y1 - y0).max(1e-9) / 5.0);
        y0 = (y0 / step).floor() * step;
        y1 = ((y1 / step).ceil() * step).max(y0 + step);
        let xs = x_ticks
            .iter()
            .chain(series.iter().flat_map(|s| s.points.iter().map(|p| &p.0)));
        let (x0, x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
        let (x0, x1) = if x0.is_finite() && x1 > x0 {
            (x0, x1)
        } else {
            (0.0, 1.0)
        };
        Frame {
            x0,
            x1,
            y0,
            y1,
            step,
        }
    }

    /// The plotting area's width and height in pixels.
    fn size() -> (f64, f64) {
        ((W - LEFT - RIGHT) as f64, (H - TOP - BOTTOM) as f64)
    }

    fn px(&self, x: f64) -> f64 {
        LEFT as f64 + (x - self.x0) / (self.x1 - self.x0) * Self::size().0
    }

    fn py(&self, y: f64) -> f64 {
        TOP as f64 + (1.0 - (y - self.y0) / (self.y1 - self.y0)) * Self::size().1
    }

    /// The y grid with its labels, the axes, the x ticks and the axis labels.
    fn draw_axes(&self, img: &mut RgbImage, x_ticks: &[f64], x_label: &str, y_label: &str) {
        let mut y = self.y0;
        while y <= self.y1 + self.step / 2.0 {
            let yy = self.py(y).round() as u32;
            fill(img, LEFT, yy, W - LEFT - RIGHT, 1, GRID);
            let label = format!("{y:.1}");
            text(
                img,
                LEFT.saturating_sub(8 * label.len() as u32 + 4),
                yy.saturating_sub(4),
                &label,
                INK,
            );
            y += self.step;
        }
        fill(img, LEFT, TOP, 1, H - TOP - BOTTOM, INK);
        fill(img, LEFT, H - BOTTOM, W - LEFT - RIGHT, 1, INK);
        for &t in x_ticks {
            let xx = self.px(t).round() as u32;
            fill(img, xx, H - BOTTOM, 1, 5, INK);
            let label = format!("{t}");
            text(
                img,
                xx.saturating_sub(4 * label.len() as u32),
                H - BOTTOM + 8,
                &label,
                INK,
            );
        }
        let pw = Self::size().0;
        text(
            img,
            LEFT + (pw as u32) / 2 - 4 * x_label.len() as u32,
            H - 16,
            x_label,
            INK,
        );
        text(img, 4, 8 + 12, y_label, INK);
    }

    /// Series `i`: its lines, its points with their error bars, and its legend entry.
    fn draw_series(&self, img: &mut RgbImage, i: usize, s: &Series) {
        let c = Rgb(s.color);
        for w in s.points.windows(2) {
            line(
                img,
                (self.px(w[0].0), self.py(w[0].1)),
                (self.px(w[1].0), self.py(w[1].1)),
                c,
                s.dashed,
            );
        }
        for (k, &(x, y)) in s.points.iter().enumerate() {
            let (cx, cy) = (self.px(x).round() as u32, self.py(y).round() as u32);
            fill(img, cx.saturating_sub(2), cy.saturating_sub(2), 5, 5, c);
            if let Some((lo, hi)) = s.intervals.as_ref().and_then(|iv| iv.get(k)) {
                let (px, lo, hi) = (self.px(x), self.py(*lo), self.py(*hi));
                line(img, (px, lo), (px, hi), c, false);
                line(img, (px - 3.0, lo), (px + 3.0, lo), c, false);
                line(img, (px - 3.0, hi), (px + 3.0, hi), c, false);
            }
        }
        let ly = TOP + 6 + 14 * i as u32;
        if s.dashed {
            for k in 0..3 {
                fill(img, W - RIGHT + 10 + 5 * k, ly, 3, 3, c);
            }
        } else {
            fill(img, W - RIGHT + 10, ly, 12, 3, c);
        }
        text(img, W - RIGHT + 26, ly.saturating_sub(3), &s.name, INK);
    }
}

/// 1, 2 or 5 times a power of ten, at least `raw`.
fn nice_step(raw: f64) -> f64 {
    let p = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * p)
}

fn line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), c: Rgb<u8>, dashed: bool) {
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
    for i in 0..=n {
        if dashed && (i / 3) % 2 == 1 {
            continue;
        }
        let t = i as f64 / n as f64;
        let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
        if x >= 0.0 && y >= 0.0 {
            put(img, x.round() as u32, y.round() as u32, c);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plots_draw_their_series() {
        let s = vec![Series {
            name: "gt".into(),
            color: color(0),
            points: vec![(1.0, 40.0), (2.0, 50.0), (3.0, 55.0)],
            intervals: Some(vec![(38.0, 42.0), (48.0, 52.0), (53.0, 57.0)]),
            dashed: false,
        }];
        let img = line_plot("SR", "plan steps", "SR (%)", &s, &[1.0, 2.0, 3.0]);
        let coloured = img.pixels().filter(|p| p.0 == color(0)).count();
        assert!(coloured > 100);
        assert_eq!(nice_step(0.3), 0.5);
        assert_eq!(nice_step(7.0), 10.0);
    }
}
