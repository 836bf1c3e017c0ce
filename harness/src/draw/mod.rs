//! Pictures drawn straight into PNGs, with no font files: the 8x8 bitmap font and a few
//! primitives, semantic panoramas ([`pano`]) and line plots ([`plot`]).

use font8x8::{UnicodeFonts, BASIC_FONTS};
use image::{Rgb, RgbImage};

pub mod pano;
pub mod plot;

pub use pano::{chars_for, horizon_lines, strip, strip_with_captions, upscale, Row};

/// Fills the `w`×`h` rectangle at (`x0`, `y0`) with `c`, clipped to the image.
pub fn fill(img: &mut RgbImage, x0: u32, y0: u32, w: u32, h: u32, c: Rgb<u8>) {
    for y in y0..y0 + h {
        for x in x0..x0 + w {
            put(img, x, y, c);
        }
    }
}

/// Sets one pixel, if it lies inside the image.
pub fn put(img: &mut RgbImage, x: u32, y: u32, c: Rgb<u8>) {
    if x < img.width() && y < img.height() {
        img.put_pixel(x, y, c);
    }
}

/// Draws `s` in the 8x8 bitmap font; characters without a glyph are skipped.
pub fn text(img: &mut RgbImage, x0: u32, y0: u32, s: &str, c: Rgb<u8>) {
    for (i, ch) in s.chars().enumerate() {
        let Some(glyph) = BASIC_FONTS.get(ch) else {
            continue;
        };
        for (dy, bits) in glyph.iter().enumerate() {
            for dx in 0..8 {
                if bits & (1 << dx) != 0 {
                    put(img, x0 + i as u32 * 8 + dx, y0 + dy as u32, c);
                }
            }
        }
    }
}
