//! Images in memory and on disk (OpenImageIO through the C++ shim in `ffi/`).

mod error;
mod format;
mod io;
mod oiio;
mod pfm;
mod srgb;

use crate::math::Rgb;

pub use error::ImageError;
pub use format::ImageFormat;
pub use oiio::oiio_version;
pub use srgb::{srgb_decode, srgb_encode};

/// A linear RGB image, row-major with (0, 0) the top-left pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height` linear RGB values, row by row from the top.
    pub pixels: Vec<Rgb>,
}

impl Image {
    /// A black image.
    pub fn new(width: u32, height: u32) -> Image {
        Image {
            width,
            height,
            pixels: vec![Rgb::ZERO; width as usize * height as usize],
        }
    }
}
