//! Caption text on an indexed frame, in the embedded DejaVu Sans (no system font).

use ab_glyph::{Font, FontRef, PxScale, ScaleFont, point};
use std::sync::OnceLock;

fn font() -> &'static FontRef<'static> {
    static FONT: OnceLock<FontRef<'static>> = OnceLock::new();
    // The bytes are a TrueType font compiled in; failing to parse them is a build defect.
    FONT.get_or_init(|| FontRef::try_from_slice(dejavu::sans::bold()).expect("embedded DejaVu Sans Bold"))
}

/// Width in pixels of `text` at `size` px.
pub fn width(text: &str, size: f32) -> f32 {
    let f = font().as_scaled(PxScale::from(size));
    let mut x = 0.0;
    let mut prev = None;
    for c in text.chars() {
        let id = f.glyph_id(c);
        if let Some(p) = prev {
            x += f.kern(p, id);
        }
        x += f.h_advance(id);
        prev = Some(id);
    }
    x
}

/// Draws `text` with its baseline at `y` from `x`, setting covered pixels of a
/// `width`-wide indexed image to `color`.
pub fn draw(pixels: &mut [u8], width: usize, x: f32, y: f32, size: f32, text: &str, color: u8) {
    let height = pixels.len() / width;
    let f = font().as_scaled(PxScale::from(size));
    let mut pen = x;
    let mut prev = None;
    for c in text.chars() {
        let id = f.glyph_id(c);
        if let Some(p) = prev {
            pen += f.kern(p, id);
        }
        let glyph = id.with_scale_and_position(size, point(pen, y));
        pen += f.h_advance(id);
        prev = Some(id);
        let Some(outline) = font().outline_glyph(glyph) else { continue };
        let b = outline.px_bounds();
        outline.draw(|gx, gy, coverage| {
            let (px, py) = (b.min.x as i64 + i64::from(gx), b.min.y as i64 + i64::from(gy));
            if coverage >= 0.5 && (0..width as i64).contains(&px) && (0..height as i64).contains(&py) {
                pixels[py as usize * width + px as usize] = color;
            }
        });
    }
}
