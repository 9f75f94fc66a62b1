//! `beamrad_image_write`: a host's RGB float buffer written as an image file.

use std::ffi::c_char;
use std::path::Path;

use crate::image::Image;
use crate::math::Vec3;

use super::error::{guard, ApiError, ErrorCode};
use super::{c_str, slice};

/// `beamrad_image_write`: writes `width * height` linear RGB pixels (row-major from the top,
/// exactly `width * height * 3` floats) to `path`, the format chosen by the extension
/// (`.exr`, `.pfm`, `.hdr`, `.png`, `.jpg`); written whole to a temporary name, then renamed.
///
/// # Safety
/// `path` is a C string; `rgb` holds `rgb_count` floats.
#[no_mangle]
pub unsafe extern "C" fn beamrad_image_write(
    path: *const c_char,
    rgb: *const f32,
    rgb_count: usize,
    width: u32,
    height: u32,
) -> ErrorCode {
    guard(|| {
        // SAFETY: the header's contract for `path`.
        let path = Path::new(unsafe { c_str(path, "path") }?);
        if width == 0 || height == 0 {
            return Err(ApiError::invalid(format!(
                "the image is {width}x{height}: both sides must be at least 1"
            )));
        }
        let need = (width as usize)
            .checked_mul(height as usize)
            .and_then(|n| n.checked_mul(3));
        if need != Some(rgb_count) {
            return Err(ApiError::invalid(format!(
                "`rgb` holds {rgb_count} floats but a {width}x{height} image needs {}",
                width as u64 * height as u64 * 3
            )));
        }
        // SAFETY: the header's contract for `rgb`.
        let rgb = unsafe { slice(rgb, rgb_count, "rgb") }?;
        let mut pixels = Vec::new();
        pixels.try_reserve_exact(rgb_count / 3).map_err(|_| {
            ApiError::new(ErrorCode::OutOfMemory, "cannot allocate the image to write")
        })?;
        pixels.extend(rgb.chunks_exact(3).map(|c| Vec3::new(c[0], c[1], c[2])));
        let image = Image {
            width,
            height,
            pixels,
        };
        image.write(path)?;
        Ok(())
    })
}
