//! Images in memory and on disk (OpenImageIO through the C++ shim in `ffi/`).

use crate::math::Rgb;

/// A linear RGB image, row-major with (0, 0) the top-left pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<Rgb>,
}

impl Image {
    pub fn new(width: u32, height: u32) -> Image {
        Image {
            width,
            height,
            pixels: vec![Rgb::ZERO; width as usize * height as usize],
        }
    }
}
