//! Pictures drawn straight into PNGs, with no font files: the 8x8 bitmap font and a few
//! primitives, semantic panoramas ([`pano`]) and line plots ([`plot`]).

use font8x8::{UnicodeFonts, BASIC_FONTS};
use image::{Rgb, RgbImage};
use std::path::Path;

pub mod pano;
pub mod plot;

pub use pano::{chars_for, horizon_lines, strip, strip_with_captions, upscale, Row};

/// Checks that `path` names a PNG file, the one image format this program writes; a
/// command asks before it starts work.
pub fn check_png_name(path: &Path) -> anyhow::Result<()> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase());
    if path.file_name().is_none() || path.as_os_str().to_string_lossy().ends_with('/') {
        anyhow::bail!("{} names a directory, not a .png file", path.display());
    }
    if ext.as_deref() != Some("png") {
        anyhow::bail!(
            "{}: only PNG images are written (the file name must end in .png)",
            path.display()
        );
    }
    Ok(())
}

/// Writes `img` as a PNG file atomically (nothing, not even an empty file, is left behind
/// when it fails).
pub fn save_png(img: &RgbImage, path: &Path) -> anyhow::Result<()> {
    check_png_name(path)?;
    r2r::fs::write_atomic_with(path, |tmp| {
        img.save_with_format(tmp, image::ImageFormat::Png)
            .map_err(std::io::Error::other)
    })
    .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))
}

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
