//! Images in memory and on disk (OpenImageIO through the C++ shim in `ffi/`).

mod error;
mod format;
mod header;
mod io;
mod oiio;
mod pfm;
mod srgb;

use crate::math::Rgb;
use crate::memory::{try_filled, AllocError};

pub use error::ImageError;
pub use format::ImageFormat;
pub use header::ImageHeader;
pub use oiio::oiio_version;
pub use srgb::{srgb_decode, srgb_encode};

/// A window of an image's pixels: columns `x0..x1` and rows `y0..y1` (`[x0, x1) x [y0, y1)`,
/// pbrt's pixel bounds), for comparing part of an image or rendering a tile of it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Crop {
    pub x0: u32,
    pub y0: u32,
    pub x1: u32,
    pub y1: u32,
}

impl Crop {
    /// Every pixel of a `width` x `height` image.
    pub fn full(width: u32, height: u32) -> Crop {
        Crop {
            x0: 0,
            y0: 0,
            x1: width,
            y1: height,
        }
    }

    pub fn width(&self) -> u32 {
        self.x1.saturating_sub(self.x0)
    }

    pub fn height(&self) -> u32 {
        self.y1.saturating_sub(self.y0)
    }

    /// Whether the window holds at least one pixel and lies inside a `width` x `height` image.
    pub fn fits(&self, width: u32, height: u32) -> bool {
        self.x0 < self.x1 && self.y0 < self.y1 && self.x1 <= width && self.y1 <= height
    }
}

impl std::fmt::Display for Crop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{},{},{},{}", self.x0, self.y0, self.x1, self.y1)
    }
}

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
    ///
    /// # Panics
    /// When the pixels do not fit in memory (see [`try_new`](Self::try_new)).
    pub fn new(width: u32, height: u32) -> Image {
        Self::try_new(width, height).unwrap_or_else(|e| panic!("{e}"))
    }

    /// A black image, or an error when its pixels (12 bytes each) cannot be allocated.
    pub fn try_new(width: u32, height: u32) -> Result<Image, AllocError> {
        Ok(Image {
            width,
            height,
            pixels: try_filled(width as usize * height as usize, Rgb::ZERO, "the image")?,
        })
    }
}
