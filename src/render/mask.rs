//! The mask prompt: the object's 2D box filled with one colour.

use image::Rgb;

use crate::geometry::Rect;

/// Mid grey: distinct from sky, road and the arrow.
pub const MASK_RGB: [u8; 3] = [127, 127, 127];

/// Pixel columns `x0..x1` and rows `y0..y1` (half-open).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelRect {
    /// First column.
    pub x0: u32,
    /// First row.
    pub y0: u32,
    /// One past the last column.
    pub x1: u32,
    /// One past the last row.
    pub y1: u32,
}

/// The pixels a box covers: every pixel that the box overlaps at all
/// (`floor(x1)..ceil(x2)`), clamped to the image.
pub fn pixel_rect(r: &Rect, width_px: u32, height_px: u32) -> PixelRect {
    let clamp = |v: f64, hi: u32| (v.max(0.0) as u32).min(hi);
    PixelRect {
        x0: clamp(r.x1.floor(), width_px),
        y0: clamp(r.y1.floor(), height_px),
        x1: clamp(r.x2.ceil(), width_px),
        y1: clamp(r.y2.ceil(), height_px),
    }
}

/// Fill the box; returns the pixels filled.
pub fn fill_box<C>(img: &mut image::ImageBuffer<Rgb<u8>, C>, r: &Rect, rgb: [u8; 3]) -> PixelRect
where
    C: std::ops::Deref<Target = [u8]> + std::ops::DerefMut,
{
    let p = pixel_rect(r, img.width(), img.height());
    for y in p.y0..p.y1 {
        for x in p.x0..p.x1 {
            img.put_pixel(x, y, Rgb(rgb));
        }
    }
    p
}
