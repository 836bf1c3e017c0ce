//! Pictures of semantic panoramas: the classes in the mpcat40 palette, the depth below, a
//! legend of the classes present and heading ticks, one panorama or a strip along a path;
//! optionally each horizon view's caption under the depth, one line per heading.

use image::{Rgb, RgbImage};
use r2r::categories::{Categories, NUM_CLASSES};
use r2r::observation::pano::{PanoSize, SemanticPano};

use super::{fill, put, text};

/// Depth that maps to black in the depth image; nearer is brighter.
const FAR_M: f32 = 6.0;
const MARGIN: u32 = 8;
const TICKS_H: u32 = 14;
const LABEL_H: u32 = 14;
const BG: Rgb<u8> = Rgb([250, 250, 250]);
const INK: Rgb<u8> = Rgb([20, 20, 20]);
/// Void is drawn grey rather than the palette's white, so that it stands out from the page.
const VOID: Rgb<u8> = Rgb([205, 205, 205]);

/// One row of a picture: a panorama and its caption.
pub struct Row<'a> {
    /// Caption above the panorama.
    pub caption: String,
    /// The panorama.
    pub pano: &'a SemanticPano,
}

/// Draws the rows one under another (classes, then depth), with heading ticks over each
/// and one legend of all the classes present at the bottom.
pub fn strip(rows: &[Row<'_>], categories: &Categories) -> RgbImage {
    strip_with_captions(rows, &[], categories)
}

/// Lines of text under each panorama's depth image.
const CAPTION_LINE_H: u32 = 10;

/// Like [`strip`], with lines of text under each row's depth image (`captions[i]` for row
/// `i`; rows without an entry get none).
pub fn strip_with_captions(
    rows: &[Row<'_>],
    captions: &[Vec<String>],
    categories: &Categories,
) -> RgbImage {
    let w = rows.iter().map(|r| r.pano.size.width).max().unwrap_or(0) as u32;
    let h = rows.iter().map(|r| r.pano.size.height).max().unwrap_or(0) as u32;
    let mut counts = [0usize; NUM_CLASSES];
    for r in rows {
        for &c in &r.pano.class {
            if let Some(n) = counts.get_mut(c as usize) {
                *n += 1;
            }
        }
    }
    let present: Vec<usize> = (1..NUM_CLASSES).filter(|&c| counts[c] > 0).collect();
    let legend_cols = ((w + MARGIN) / 170).max(1);
    let legend_rows = (present.len() as u32 + 1).div_ceil(legend_cols);
    let row_h = LABEL_H + TICKS_H + 2 * h + 4;
    let lines = |i: usize| captions.get(i).map_or(0, Vec::len) as u32;
    let caption_h: u32 = (0..rows.len()).map(|i| lines(i) * CAPTION_LINE_H).sum();
    let width = w + 2 * MARGIN;
    let height =
        MARGIN + rows.len() as u32 * (row_h + MARGIN) + caption_h + legend_rows * 14 + MARGIN;
    let mut img = RgbImage::from_pixel(width, height.max(1), BG);
    let mut y = MARGIN;
    for (i, r) in rows.iter().enumerate() {
        text(&mut img, MARGIN, y, &r.caption, INK);
        y += LABEL_H;
        ticks(&mut img, MARGIN, y, w);
        y += TICKS_H;
        draw_pano(&mut img, MARGIN, y, r.pano, categories);
        y += 2 * h + 4;
        for line in captions.get(i).map(Vec::as_slice).unwrap_or(&[]) {
            y += 2;
            text(&mut img, MARGIN, y, line, INK);
            y += CAPTION_LINE_H - 2;
        }
        y += MARGIN;
    }
    let total: usize = counts[1..].iter().sum::<usize>().max(1);
    let mut entries: Vec<(Rgb<u8>, String)> = present
        .iter()
        .map(|&c| {
            (
                Rgb(categories.color(c as u8)),
                format!(
                    "{} {:.0}%",
                    categories.name(c as u8),
                    100.0 * counts[c] as f64 / total as f64
                ),
            )
        })
        .collect();
    entries.push((VOID, "void (nothing annotated)".to_string()));
    for (i, (color, label)) in entries.iter().enumerate() {
        let col = i as u32 % legend_cols;
        let row = i as u32 / legend_cols;
        let (x0, y0) = (MARGIN + col * 170, y + row * 14);
        fill(&mut img, x0, y0, 10, 10, *color);
        text(&mut img, x0 + 14, y0 + 1, label, INK);
    }
    img
}

/// One line per heading of the horizon views (12..24): the heading in degrees and the view's
/// caption, cut to `max_chars`.
pub fn horizon_lines<'c>(caption: impl Fn(usize) -> &'c str, max_chars: usize) -> Vec<String> {
    (12..24)
        .map(|ix| {
            let line = format!("{:>3} deg  {}", (ix % 12) * 30, caption(ix));
            line.chars().take(max_chars).collect()
        })
        .collect()
}

/// How many 8-pixel characters fit beside the margins of a `width`-pixel panorama.
pub fn chars_for(width: usize) -> usize {
    (width / 8).max(8)
}

fn draw_pano(img: &mut RgbImage, x0: u32, y0: u32, pano: &SemanticPano, cats: &Categories) {
    let (w, h) = (pano.size.width as u32, pano.size.height as u32);
    for (i, (&c, &d)) in pano.class.iter().zip(&pano.depth).enumerate() {
        let (x, y) = (i as u32 % w, i as u32 / w);
        let color = if c == 0 { VOID } else { Rgb(cats.color(c)) };
        put(img, x0 + x, y0 + y, color);
        let g = if c == 0 {
            0
        } else {
            (255.0 * (1.0 - (d / FAR_M).clamp(0.0, 1.0))) as u8
        };
        put(img, x0 + x, y0 + h + 4 + y, Rgb([g, g, g]));
    }
}

/// A tick every 30° of heading, labelled every 90° (heading clockwise from +y, so the
/// panorama's left edge looks along +y).
fn ticks(img: &mut RgbImage, x0: u32, y0: u32, w: u32) {
    for deg in (0..360).step_by(30) {
        let x = x0 + (deg as f64 / 360.0 * w as f64).round() as u32;
        let len = if deg % 90 == 0 { 5 } else { 3 };
        fill(img, x, y0 + TICKS_H - len, 1, len, INK);
        if deg % 90 == 0 {
            text(img, x + 2, y0, &format!("{deg}"), INK);
        }
    }
}

/// A panorama scaled up by pixel replication to about `width` pixels (at least its own).
pub fn upscale(p: &SemanticPano, width: usize) -> SemanticPano {
    let f = (width / p.size.width.max(1)).max(1);
    let size = PanoSize {
        height: p.size.height * f,
        width: p.size.width * f,
    };
    let mut out = SemanticPano::blank(size);
    for r in 0..size.height {
        for c in 0..size.width {
            let src = (r / f) * p.size.width + c / f;
            let dst = r * size.width + c;
            out.class[dst] = p.class.get(src).copied().unwrap_or(0);
            out.depth[dst] = p.depth.get(src).copied().unwrap_or(0.0);
            out.instance[dst] = p.instance.get(src).copied().unwrap_or(0);
        }
    }
    out
}
