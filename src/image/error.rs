//! Typed errors of image reading and writing; every message names the file.

use std::path::PathBuf;

use thiserror::Error;

/// A failure reading or writing an image file.
#[derive(Debug, Error)]
pub enum ImageError {
    /// The path has an extension beamrad does not write or read.
    #[error("{}: unknown image extension \"{extension}\" (expected exr, pfm, hdr, png, jpg or jpeg)", path.display())]
    UnknownExtension {
        /// The file.
        path: PathBuf,
        /// The extension as found (empty when there is none).
        extension: String,
    },
    /// `Image::write_as` was given a format the extension does not select (OIIO picks the
    /// file format by extension, so the two must agree).
    #[error("{}: format {format:?} cannot be written to a file with this extension", path.display())]
    FormatMismatch {
        /// The file.
        path: PathBuf,
        /// The requested format.
        format: super::ImageFormat,
    },
    /// The file does not exist.
    #[error("{}: no such file", path.display())]
    NotFound {
        /// The file.
        path: PathBuf,
    },
    /// A pixel is NaN or infinite; nothing was written.
    #[error("{}: pixel ({x}, {y}) is not finite; refusing to write", path.display())]
    NonFinitePixel {
        /// The file that was not written.
        path: PathBuf,
        /// Column of the first bad pixel.
        x: u32,
        /// Row of the first bad pixel.
        y: u32,
    },
    /// `pixels.len()` disagrees with `width * height`, or the image is empty.
    #[error("{}: image is {width}x{height} but holds {pixels} pixels", path.display())]
    BadSize {
        /// The file.
        path: PathBuf,
        /// Claimed width.
        width: u32,
        /// Claimed height.
        height: u32,
        /// Actual number of pixels.
        pixels: usize,
    },
    /// `Image::write_with_header` was given a header whose data window is not the image's size.
    #[error("{}: the header's window is {window_width}x{window_height} but the image is {width}x{height}", path.display())]
    WindowMismatch {
        /// The file.
        path: PathBuf,
        /// Width of the header's data window.
        window_width: u32,
        /// Height of the header's data window.
        window_height: u32,
        /// Width of the image.
        width: u32,
        /// Height of the image.
        height: u32,
    },
    /// The path cannot be passed to C (it contains a NUL byte or is not valid Unicode on
    /// platforms that need it).
    #[error("{}: path cannot be passed to OpenImageIO", path.display())]
    BadPath {
        /// The file.
        path: PathBuf,
    },
    /// OpenImageIO refused to read or write the file.
    #[error("{}: {reason}", path.display())]
    Oiio {
        /// The file.
        path: PathBuf,
        /// OpenImageIO's message.
        reason: String,
    },
    /// The pixels, or their copy for the encoder, do not fit in memory.
    #[error("{}: out of memory: {source}", path.display())]
    OutOfMemory {
        /// The file.
        path: PathBuf,
        /// The buffer that could not be allocated.
        source: crate::memory::AllocError,
    },
    /// A file-system operation (stat, rename, ...) failed.
    #[error("{}: {operation}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What was being done, e.g. "renaming the temporary file into place".
        operation: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}
