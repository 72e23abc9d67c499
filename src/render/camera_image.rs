//! Reading camera images: refused when they are not regular files, when a
//! JPEG is truncated (no end-of-image marker), or when their size differs
//! from what `sample_data` says (checked from the header, before decoding).
//! Optionally decoded at a reduced scale in the DCT domain (1/2, 1/4, 1/8)
//! and resized to an exact size for a VLM's input.

use std::path::Path;

use image::RgbImage;

/// Why a camera image could not be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}: {message}", path.display())]
pub struct CameraImageError {
    /// The image file.
    pub path: std::path::PathBuf,
    /// What is wrong with it.
    pub message: String,
}

fn fail(path: &Path, message: impl Into<String>) -> CameraImageError {
    CameraImageError {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// The bytes of a regular file (a FIFO or device would block or never end).
pub fn read_regular_file(path: &Path) -> Result<Vec<u8>, CameraImageError> {
    crate::files::regular_file(path).map_err(|p| fail(path, p.to_string()))?;
    std::fs::read(path).map_err(|e| fail(path, e.to_string()))
}

fn is_jpeg(bytes: &[u8]) -> bool {
    bytes.starts_with(&[0xFF, 0xD8])
}

/// Whether a JPEG ends with its end-of-image marker (trailing padding allowed).
fn has_eoi(bytes: &[u8]) -> bool {
    let end = bytes
        .iter()
        .rposition(|&b| b != 0x00 && b != 0xFF && b != b'\n' && b != b'\r')
        .map_or(0, |i| i + 1);
    // The marker is FF D9: D9 is the last byte that is not padding.
    end >= 2 && bytes[end - 1] == 0xD9 && bytes[..end - 1].ends_with(&[0xFF])
}

/// A camera image, checked against the `width` x `height` that
/// `sample_data` gives, decoded at full size.
pub fn read_camera_image(
    path: &Path,
    width: u32,
    height: u32,
) -> Result<RgbImage, CameraImageError> {
    let bytes = read_regular_file(path)?;
    check_camera_bytes(path, &bytes, width, height)?;
    let img = image::load_from_memory(&bytes).map_err(|e| fail(path, e.to_string()))?;
    Ok(img.to_rgb8())
}

/// [`read_camera_image`] into `out` (`width x height x 3` bytes, RGB rows):
/// a colour JPEG is decoded straight into it, anything else decoded and
/// copied.
pub fn read_camera_image_into(
    path: &Path,
    width: u32,
    height: u32,
    out: &mut [u8],
) -> Result<(), CameraImageError> {
    use image::ImageDecoder;
    let bytes = read_regular_file(path)?;
    check_camera_bytes(path, &bytes, width, height)?;
    if out.len() != width as usize * height as usize * 3 {
        return Err(fail(
            path,
            format!(
                "output buffer of {} bytes for a {width} x {height} image",
                out.len()
            ),
        ));
    }
    if is_jpeg(&bytes) {
        let decoder = image::codecs::jpeg::JpegDecoder::new(std::io::Cursor::new(&bytes))
            .map_err(|e| fail(path, e.to_string()))?;
        if decoder.color_type() == image::ColorType::Rgb8 {
            return decoder
                .read_image(out)
                .map_err(|e| fail(path, e.to_string()));
        }
    }
    let img = image::load_from_memory(&bytes).map_err(|e| fail(path, e.to_string()))?;
    out.copy_from_slice(img.to_rgb8().as_raw());
    Ok(())
}

/// The bytes of a camera image file (`path`, for messages) checked as
/// [`read_camera_image`] checks them, without decoding: an image whose header
/// gives `width` x `height`, and a JPEG whole (its end-of-image marker there).
pub fn check_camera_bytes(
    path: &Path,
    bytes: &[u8],
    width: u32,
    height: u32,
) -> Result<(), CameraImageError> {
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| fail(path, e.to_string()))?;
    let (w, h) = reader
        .into_dimensions()
        .map_err(|e| fail(path, format!("unreadable image header ({e})")))?;
    if (w, h) != (width, height) {
        return Err(fail(
            path,
            format!("is {w} x {h} pixels, but sample_data gives {width} x {height}"),
        ));
    }
    let named_jpeg = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("jpg") || e.eq_ignore_ascii_case("jpeg"));
    if named_jpeg && !is_jpeg(bytes) {
        return Err(fail(
            path,
            "is not a JPEG, though its name says so (another format under a .jpg name)",
        ));
    }
    if is_jpeg(bytes) && !has_eoi(bytes) {
        return Err(fail(
            path,
            "JPEG is truncated (no end-of-image marker at its end; or bytes follow it)",
        ));
    }
    Ok(())
}

/// A camera image at exactly `target` = (w, h): a JPEG is decoded at the
/// smallest DCT scale (1/8 .. 1) that is still at least `target`, then
/// resized (bilinear, SIMD) to it.
pub fn read_camera_image_resized(
    path: &Path,
    width: u32,
    height: u32,
    target: (u32, u32),
) -> Result<RgbImage, CameraImageError> {
    let bytes = read_regular_file(path)?;
    check_camera_bytes(path, &bytes, width, height)?;
    let src = if is_jpeg(&bytes) {
        let mut decoder = jpeg_decoder::Decoder::new(std::io::Cursor::new(&bytes));
        let clamp = |v: u32| u16::try_from(v).unwrap_or(u16::MAX);
        let (w, h) = decoder
            .scale(clamp(target.0), clamp(target.1))
            .map_err(|e| fail(path, e.to_string()))?;
        let pixels = decoder.decode().map_err(|e| fail(path, e.to_string()))?;
        let info = decoder
            .info()
            .ok_or_else(|| fail(path, "JPEG without a frame header"))?;
        let rgb = match info.pixel_format {
            jpeg_decoder::PixelFormat::RGB24 => pixels,
            jpeg_decoder::PixelFormat::L8 => pixels.iter().flat_map(|&v| [v, v, v]).collect(),
            other => {
                return Err(fail(
                    path,
                    format!("JPEG pixel format {other:?} is not RGB or grey"),
                ));
            }
        };
        RgbImage::from_raw(u32::from(w), u32::from(h), rgb)
            .ok_or_else(|| fail(path, "JPEG decoded to fewer pixels than its size"))?
    } else {
        image::load_from_memory(&bytes)
            .map_err(|e| fail(path, e.to_string()))?
            .to_rgb8()
    };
    if (src.width(), src.height()) == target {
        return Ok(src);
    }
    resize(&src, target).map_err(|m| fail(path, m))
}

/// `src` resized to exactly `target` (bilinear).
pub fn resize(src: &RgbImage, target: (u32, u32)) -> Result<RgbImage, String> {
    use fast_image_resize as fr;
    let from =
        fr::images::ImageRef::new(src.width(), src.height(), src.as_raw(), fr::PixelType::U8x3)
            .map_err(|e| e.to_string())?;
    let mut to = fr::images::Image::new(target.0, target.1, fr::PixelType::U8x3);
    let options =
        fr::ResizeOptions::new().resize_alg(fr::ResizeAlg::Convolution(fr::FilterType::Bilinear));
    fr::Resizer::new()
        .resize(&from, &mut to, &options)
        .map_err(|e| e.to_string())?;
    RgbImage::from_raw(target.0, target.1, to.into_vec())
        .ok_or_else(|| "resized buffer has the wrong size".to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eoi_marker_is_found_through_padding() {
        assert!(has_eoi(&[0xFF, 0xD8, 1, 2, 0xFF, 0xD9]));
        assert!(has_eoi(&[0xFF, 0xD8, 1, 2, 0xFF, 0xD9, 0, 0, b'\n']));
        assert!(!has_eoi(&[0xFF, 0xD8, 1, 2, 3, 4]));
        assert!(!has_eoi(&[0xFF, 0xD8, 1, 0xD9]));
    }
}
