//! On-disk image formats, chosen by file extension (as OpenImageIO does).

use std::path::Path;

use super::error::ImageError;

/// The image formats beamrad reads and writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageFormat {
    /// OpenEXR, 32-bit float (`.exr`).
    Exr,
    /// OpenEXR, 16-bit half float (`.exr`, via `Image::write_as`).
    ExrHalf,
    /// Portable float map, 32-bit float (`.pfm`); written by beamrad, read by OpenImageIO.
    Pfm,
    /// Radiance RGBE (`.hdr`): 8-bit mantissas with a shared exponent.
    Hdr,
    /// PNG, 8-bit sRGB (`.png`).
    Png,
    /// JPEG, 8-bit sRGB (`.jpg`, `.jpeg`).
    Jpeg,
}

impl ImageFormat {
    /// The format an extension selects (case-insensitive); `.exr` means [`ImageFormat::Exr`].
    pub fn from_path(path: &Path) -> Result<ImageFormat, ImageError> {
        let extension = path
            .extension()
            .map(|e| e.to_string_lossy().into_owned())
            .unwrap_or_default();
        match extension.to_ascii_lowercase().as_str() {
            "exr" => Ok(ImageFormat::Exr),
            "pfm" => Ok(ImageFormat::Pfm),
            "hdr" => Ok(ImageFormat::Hdr),
            "png" => Ok(ImageFormat::Png),
            "jpg" | "jpeg" => Ok(ImageFormat::Jpeg),
            _ => Err(ImageError::UnknownExtension {
                path: path.to_path_buf(),
                extension,
            }),
        }
    }

    /// Whether pixels are stored display-encoded (sRGB, 8 bits) rather than linear floats.
    pub fn is_display_encoded(self) -> bool {
        matches!(self, ImageFormat::Png | ImageFormat::Jpeg)
    }

    /// Whether the format stores an [`super::ImageHeader`]'s windows and attributes (OpenEXR
    /// only); the others hold the pixels alone.
    pub fn holds_header(self) -> bool {
        matches!(self, ImageFormat::Exr | ImageFormat::ExrHalf)
    }

    /// Whether a file whose extension selects `by_extension` can hold this format.
    pub(super) fn fits_extension_of(self, by_extension: ImageFormat) -> bool {
        self == by_extension || (self == ImageFormat::ExrHalf && by_extension == ImageFormat::Exr)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extensions_are_case_insensitive() {
        assert_eq!(
            ImageFormat::from_path(Path::new("a/b.EXR")).unwrap(),
            ImageFormat::Exr
        );
        assert_eq!(
            ImageFormat::from_path(Path::new("b.Jpeg")).unwrap(),
            ImageFormat::Jpeg
        );
        assert_eq!(
            ImageFormat::from_path(Path::new("b.jpg")).unwrap(),
            ImageFormat::Jpeg
        );
        assert_eq!(
            ImageFormat::from_path(Path::new("x.pfm")).unwrap(),
            ImageFormat::Pfm
        );
        assert_eq!(
            ImageFormat::from_path(Path::new("x.hdr")).unwrap(),
            ImageFormat::Hdr
        );
        assert_eq!(
            ImageFormat::from_path(Path::new("x.png")).unwrap(),
            ImageFormat::Png
        );
    }

    #[test]
    fn unknown_extension_is_named() {
        let err = ImageFormat::from_path(Path::new("render.tiff")).unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("\"tiff\"") && text.contains("render.tiff"),
            "{text}"
        );
        assert!(ImageFormat::from_path(Path::new("noext")).is_err());
    }
}
