//! Drawing prompts into camera images: the SP-03 / SR-03 arrow and the SP-04
//! mask laid out for a task's prompts ([`layout_prompts`]) and drawn
//! ([`draw_prompts`]), reading camera images, and JPEG encoding of the
//! result. Above `tasks` and `scene`, below everything that writes records.

mod arrow;
mod camera_image;
pub mod font;
mod mask;
mod prompts;

pub use arrow::{Arrow, ArrowStyle, draw_arrow, layout_arrow};
pub use camera_image::{
    CameraImageError, check_camera_bytes, read_camera_image, read_camera_image_into,
    read_camera_image_resized, read_regular_file, resize,
};
pub use mask::{MASK_RGB, PixelRect, fill_box, pixel_rect};

/// The colour of every pixel of a blind item's camera images before its
/// prompts (the loaders' `blind`, `generate --blind`): a dark grey, apart
/// from the grey [`MASK_RGB`] that SP-04 fills its box with.
pub const BLIND_GREY: [u8; 3] = [64, 64, 64];

/// A blind camera image: `w` x `h` pixels of [`BLIND_GREY`].
pub fn blank_image(w: u32, h: u32) -> image::RgbImage {
    image::RgbImage::from_pixel(w, h, image::Rgb(BLIND_GREY))
}
pub use prompts::{PromptGeometry, draw_at_own_size, draw_geometry, draw_prompts, layout_prompts};

use image::RgbImage;

/// Encode an RGB image as a baseline JPEG (4:2:0). `jpeg-encoder` is ~3x
/// faster than the `image` crate's encoder and gives smaller files.
pub fn encode_jpeg(img: &RgbImage, quality: u8) -> Result<Vec<u8>, String> {
    encode_jpeg_rgb(img.as_raw(), img.width(), img.height(), quality)
}

/// [`encode_jpeg`] of `width x height` RGB bytes, row-major.
pub fn encode_jpeg_rgb(
    rgb: &[u8],
    width: u32,
    height: u32,
    quality: u8,
) -> Result<Vec<u8>, String> {
    let (w16, h16) = (
        u16::try_from(width).map_err(|_| "image too wide")?,
        u16::try_from(height).map_err(|_| "image too tall")?,
    );
    let mut out = Vec::with_capacity((width * height / 8) as usize);
    let mut enc = jpeg_encoder::Encoder::new(&mut out, quality);
    enc.set_sampling_factor(jpeg_encoder::SamplingFactor::F_2_2);
    enc.encode(rgb, w16, h16, jpeg_encoder::ColorType::Rgb)
        .map_err(|e| e.to_string())?;
    Ok(out)
}
