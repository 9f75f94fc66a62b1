//! Reading and atomically writing [`Image`]s through OpenImageIO.

use std::ffi::CString;
use std::fs;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::math::Rgb;
use crate::memory::{try_collect, try_filled, try_with_capacity};

use super::error::ImageError;
use super::format::ImageFormat;
use super::header::ImageHeader;
use super::oiio::{self, FloatPixel, Window};
use super::pfm::{read_pfm, write_pfm};
use super::srgb::{srgb_decode, srgb_quantize};
use super::Image;

/// Distinguishes temporary files of concurrent writes within one process.
static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A temporary file next to the target, removed on drop unless renamed into place.
struct TempFile {
    path: PathBuf,
    persisted: bool,
}

impl TempFile {
    /// `dir/.name.tmp-<pid>-<n>.ext`: same directory (so the rename is atomic), hidden, and
    /// with the real extension last, because OpenImageIO picks the format by extension.
    fn beside(target: &Path) -> TempFile {
        let dir = target.parent().unwrap_or(Path::new(""));
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let extension = target
            .extension()
            .map(|e| e.to_string_lossy().into_owned())
            .unwrap_or_default();
        let n = TEMP_COUNTER.fetch_add(1, Ordering::Relaxed);
        let file = format!(".{name}.tmp-{}-{n}.{extension}", std::process::id());
        TempFile {
            path: dir.join(file),
            persisted: false,
        }
    }

    fn persist(mut self, target: &Path) -> io::Result<()> {
        fs::rename(&self.path, target)?;
        self.persisted = true;
        Ok(())
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        if !self.persisted {
            // The write may have failed before creating the file; nothing to report then.
            let _ = fs::remove_file(&self.path);
        }
    }
}

fn c_path(path: &Path) -> Result<CString, ImageError> {
    let bad = || ImageError::BadPath {
        path: path.to_path_buf(),
    };
    #[cfg(unix)]
    let bytes = {
        use std::os::unix::ffi::OsStrExt;
        path.as_os_str().as_bytes().to_vec()
    };
    #[cfg(not(unix))]
    let bytes = path.to_str().ok_or_else(bad)?.as_bytes().to_vec();
    CString::new(bytes).map_err(|_| bad())
}

/// Makes sure the temporary file `temp` holds the whole image before it replaces `target`:
/// flushes it to the device (`fsync`, which surfaces a full disk that buffered writes hid) and
/// decodes it back. Some encoders behind OpenImageIO (PNG, HDR) do not report failed writes,
/// so on a full disk they leave an empty or truncated file and say nothing; renaming that over
/// the previous image would lose it.
fn verify_written(temp: &Path, target: &Path, width: u32, height: u32) -> Result<(), ImageError> {
    let io_error = |operation, source| ImageError::Io {
        path: target.to_path_buf(),
        operation,
        source,
    };
    fs::File::open(temp)
        .and_then(|f| f.sync_all())
        .map_err(|e| io_error("flushing the temporary file", e))?;
    let incomplete = |reason: String| ImageError::Oiio {
        path: target.to_path_buf(),
        reason: format!(
            "the written file is incomplete ({reason}); is the disk full? The previous file, \
             if any, was kept"
        ),
    };
    match Image::read(temp) {
        Ok(back) if back.width == width && back.height == height => Ok(()),
        Ok(back) => Err(incomplete(format!(
            "it reads back as {}x{}, not {width}x{height}",
            back.width, back.height
        ))),
        Err(e) => Err(incomplete(e.to_string())),
    }
}

impl Image {
    /// Writes the image in the format its extension selects (see [`ImageFormat::from_path`]);
    /// `.exr` is written as 32-bit float. See [`Image::write_as`].
    pub fn write(&self, path: &Path) -> Result<(), ImageError> {
        self.write_as(path, ImageFormat::from_path(path)?)
    }

    /// Writes the image as `format`, which must fit the path's extension (`ExrHalf` for
    /// `.exr`). Float formats store the linear values; PNG and JPEG store the exact sRGB
    /// encoding of each channel ([`super::srgb_encode`], exposure 1) clamped to [0, 1] and
    /// rounded to 8 bits.
    ///
    /// The write is atomic: the pixels go to a temporary file in the same directory, renamed
    /// over `path` only once complete. On any failure the temporary file is removed and an
    /// existing `path` is left untouched. Non-finite pixels are refused before anything is
    /// written.
    pub fn write_as(&self, path: &Path, format: ImageFormat) -> Result<(), ImageError> {
        self.write_as_with(path, format, None)
    }

    /// [`write`](Self::write), storing `header`'s windows and attributes too where the format
    /// holds them ([`ImageFormat::holds_header`]: OpenEXR); other formats get the pixels alone.
    /// The header's data window must be the image's size.
    pub fn write_with_header(&self, path: &Path, header: &ImageHeader) -> Result<(), ImageError> {
        if (header.width, header.height) != (self.width, self.height) {
            return Err(ImageError::WindowMismatch {
                path: path.to_path_buf(),
                window_width: header.width,
                window_height: header.height,
                width: self.width,
                height: self.height,
            });
        }
        self.write_as_with(path, ImageFormat::from_path(path)?, Some(header))
    }

    fn write_as_with(
        &self,
        path: &Path,
        format: ImageFormat,
        header: Option<&ImageHeader>,
    ) -> Result<(), ImageError> {
        let by_extension = ImageFormat::from_path(path)?;
        if !format.fits_extension_of(by_extension) {
            return Err(ImageError::FormatMismatch {
                path: path.to_path_buf(),
                format,
            });
        }
        let bad_size = || ImageError::BadSize {
            path: path.to_path_buf(),
            width: self.width,
            height: self.height,
            pixels: self.pixels.len(),
        };
        let count = (self.width as usize)
            .checked_mul(self.height as usize)
            .ok_or_else(bad_size)?;
        if count == 0 || count != self.pixels.len() {
            return Err(bad_size());
        }
        if let Some(i) = self.pixels.iter().position(|p| !p.is_finite()) {
            let (x, y) = (
                (i % self.width as usize) as u32,
                (i / self.width as usize) as u32,
            );
            return Err(ImageError::NonFinitePixel {
                path: path.to_path_buf(),
                x,
                y,
            });
        }

        let temp = TempFile::beside(path);
        let temp_c = c_path(&temp.path)?;
        let oiio_error = |reason| ImageError::Oiio {
            path: path.to_path_buf(),
            reason,
        };
        let out_of_memory = |source| ImageError::OutOfMemory {
            path: path.to_path_buf(),
            source,
        };
        // Allocated at their final size, so `extend` (from a `flat_map`, whose length it does
        // not know) never grows them.
        let channels = || self.pixels.iter().flat_map(|p| p.to_array());
        match format {
            ImageFormat::Png | ImageFormat::Jpeg => {
                let mut bytes = try_with_capacity(3 * count, "the image's 8-bit copy")
                    .map_err(out_of_memory)?;
                bytes.extend(channels().map(srgb_quantize));
                oiio::write_u8(&temp_c, self.width, self.height, &bytes).map_err(oiio_error)?;
            }
            ImageFormat::Exr | ImageFormat::ExrHalf | ImageFormat::Hdr => {
                let mut floats = try_with_capacity(3 * count, "the image's interleaved copy")
                    .map_err(out_of_memory)?;
                floats.extend(channels());
                let pixel = if format == ImageFormat::ExrHalf {
                    FloatPixel::Half
                } else {
                    FloatPixel::Float
                };
                let (window, attributes) = match header.filter(|_| format.holds_header()) {
                    Some(h) => (
                        Window {
                            x: h.x,
                            y: h.y,
                            width: self.width,
                            height: self.height,
                            full_x: h.full_x,
                            full_y: h.full_y,
                            full_width: h.full_width,
                            full_height: h.full_height,
                        },
                        h.attributes.as_slice(),
                    ),
                    None => (Window::whole(self.width, self.height), &[][..]),
                };
                oiio::write_f32(&temp_c, &window, &floats, pixel, attributes)
                    .map_err(oiio_error)?;
            }
            ImageFormat::Pfm => {
                write_pfm(&temp.path, self.width, self.height, &self.pixels).map_err(|source| {
                    ImageError::Io {
                        path: path.to_path_buf(),
                        operation: "writing PFM",
                        source,
                    }
                })?;
            }
        }
        verify_written(&temp.path, path, self.width, self.height)?;
        temp.persist(path).map_err(|source| ImageError::Io {
            path: path.to_path_buf(),
            operation: "renaming the temporary file into place",
            source,
        })
    }

    /// Checks, before any rendering, that an image can be created beside `path` (where
    /// [`write`](Self::write) puts its temporary file): creates and removes an empty
    /// temporary file there. A read-only file system, a missing or unwritable folder, or a
    /// parent that is a file fail here with the system's reason; a full disk shows only when
    /// the pixels are written.
    pub fn check_writable(path: &Path) -> Result<(), ImageError> {
        let temp = TempFile::beside(path);
        fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&temp.path)
            .map(drop)
            .map_err(|source| ImageError::Io {
                path: path.to_path_buf(),
                operation: "creating a file in the output folder",
                source,
            })
    }

    /// Reads an image as linear RGB: the first three channels, grey replicated, alpha and
    /// extra channels dropped. PNG and JPEG values are sRGB-decoded ([`super::srgb_decode`]);
    /// float formats are returned as stored.
    pub fn read(path: &Path) -> Result<Image, ImageError> {
        let format = ImageFormat::from_path(path)?;
        let oiio_error = |reason| ImageError::Oiio {
            path: path.to_path_buf(),
            reason,
        };
        let out_of_memory = |source| ImageError::OutOfMemory {
            path: path.to_path_buf(),
            source,
        };
        let (width, height, floats) = if format == ImageFormat::Pfm {
            // Read here, without OpenImageIO (see `super::pfm`).
            check_exists(path)?;
            read_pfm(path).map_err(oiio_error)?
        } else {
            let mut input = open_input(path)?;
            let (width, height) = (input.width, input.height);
            let count = (width as usize)
                .checked_mul(height as usize)
                .and_then(|n| n.checked_mul(3))
                .ok_or_else(|| ImageError::BadSize {
                    path: path.to_path_buf(),
                    width,
                    height,
                    pixels: 0,
                })?;
            // The header's size decides these buffers: an absurd one is an error, not an abort.
            let mut floats = try_filled(count, 0.0f32, "the pixels read").map_err(out_of_memory)?;
            input.read_rgb(&mut floats).map_err(oiio_error)?;
            (width, height, floats)
        };
        let decode = |v: f32| {
            if format.is_display_encoded() {
                srgb_decode(v)
            } else {
                v
            }
        };
        let pixels = try_collect(
            floats
                .chunks_exact(3)
                .map(|c| Rgb::new(decode(c[0]), decode(c[1]), decode(c[2]))),
            "the image read",
        )
        .map_err(out_of_memory)?;
        Ok(Image {
            width,
            height,
            pixels,
        })
    }
}

/// Opens `path` for reading through OpenImageIO, after [`check_exists`].
fn open_input(path: &Path) -> Result<oiio::ImageInput, ImageError> {
    check_exists(path)?;
    oiio::ImageInput::open(&c_path(path)?).map_err(|reason| ImageError::Oiio {
        path: path.to_path_buf(),
        reason,
    })
}

/// Names a missing file as such (OpenImageIO's message for it is vaguer, and the PFM reader's
/// would be the system's).
fn check_exists(path: &Path) -> Result<(), ImageError> {
    if let Err(source) = fs::metadata(path) {
        return Err(if source.kind() == io::ErrorKind::NotFound {
            ImageError::NotFound {
                path: path.to_path_buf(),
            }
        } else {
            ImageError::Io {
                path: path.to_path_buf(),
                operation: "reading file metadata",
                source,
            }
        });
    }
    Ok(())
}

impl ImageHeader {
    /// Reads the windows of the image at `path` and those of the string attributes `names` it
    /// has, without its pixels. Formats without windows read as a whole image at the origin.
    pub fn read(path: &Path, names: &[&str]) -> Result<ImageHeader, ImageError> {
        ImageFormat::from_path(path)?;
        let oiio_error = |reason| ImageError::Oiio {
            path: path.to_path_buf(),
            reason,
        };
        let mut input = open_input(path)?;
        let w = input.window().map_err(oiio_error)?;
        let mut attributes = Vec::new();
        for &name in names {
            if let Some(value) = input.string_attribute(name).map_err(oiio_error)? {
                attributes.push((name.to_string(), value));
            }
        }
        Ok(ImageHeader {
            x: w.x,
            y: w.y,
            width: w.width,
            height: w.height,
            full_x: w.full_x,
            full_y: w.full_y,
            full_width: w.full_width,
            full_height: w.full_height,
            attributes,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::{srgb_encode, Crop};
    use crate::math::sin;

    /// A fresh directory under the system temp dir, removed with its contents on drop.
    struct TestDir(PathBuf);

    impl TestDir {
        fn new(name: &str) -> TestDir {
            let n = TEMP_COUNTER.fetch_add(1, Ordering::Relaxed);
            let dir = std::env::temp_dir()
                .join(format!("beamrad-image-{name}-{}-{n}", std::process::id()));
            let _ = fs::remove_dir_all(&dir);
            fs::create_dir_all(&dir).unwrap();
            TestDir(dir)
        }

        fn file(&self, name: &str) -> PathBuf {
            self.0.join(name)
        }

        /// Every entry in the directory, to prove no temporary file was left behind.
        fn entries(&self) -> Vec<String> {
            let mut names: Vec<String> = fs::read_dir(&self.0)
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            names.sort();
            names
        }
    }

    impl Drop for TestDir {
        fn drop(&mut self) {
            let _ = fs::remove_dir_all(&self.0);
        }
    }

    /// A 7x5 image with distinct, awkward values (not representable in few bits).
    fn test_image(scale: f32) -> Image {
        let (width, height) = (7, 5);
        let pixels = (0..width * height)
            .map(|i| {
                let f = i as f32;
                Rgb::new(
                    0.013 + f * 0.0271,
                    sin(f * 0.377).abs() * 0.9 + 0.01,
                    1.0 / (1.0 + f),
                ) * scale
            })
            .collect();
        Image {
            width,
            height,
            pixels,
        }
    }

    fn max_relative_error(a: &Image, b: &Image) -> f32 {
        assert_eq!((a.width, a.height), (b.width, b.height));
        a.pixels
            .iter()
            .zip(&b.pixels)
            .flat_map(|(p, q)| (0..3).map(move |c| (p[c] - q[c]).abs() / p[c].abs().max(1e-6)))
            .fold(0.0, f32::max)
    }

    #[test]
    fn exr_float_round_trip_is_exact() {
        let dir = TestDir::new("exr");
        let image = test_image(3.0);
        let path = dir.file("out.exr");
        image.write(&path).unwrap();
        assert_eq!(Image::read(&path).unwrap(), image);
        assert_eq!(dir.entries(), ["out.exr"]);
    }

    #[test]
    fn exr_keeps_the_window_and_attributes_and_the_same_pixels() {
        let dir = TestDir::new("exrwindow");
        let image = test_image(3.0);
        let crop = Crop {
            x0: 2,
            y0: 9,
            x1: 9,
            y1: 14,
        };
        let mut header = ImageHeader::of_window(crop, 11, 20);
        header.attributes = vec![
            ("beamrad:render_id".into(), "0123456789abcdef".into()),
            ("beamrad:version".into(), "9.9.9".into()),
        ];
        let path = dir.file("tile.exr");
        image.write_with_header(&path, &header).unwrap();
        assert_eq!(Image::read(&path).unwrap(), image);
        let names = ["beamrad:render_id", "beamrad:version", "beamrad:absent"];
        let back = ImageHeader::read(&path, &names).unwrap();
        assert_eq!(back, header);
        assert_eq!(back.crop(), Some(crop));

        // A whole image reads back as its own full window, in every format.
        for name in ["whole.exr", "whole.pfm", "whole.png"] {
            let p = dir.file(name);
            image.write(&p).unwrap();
            let h = ImageHeader::read(&p, &names).unwrap();
            assert_eq!(h, ImageHeader::of_window(Crop::full(7, 5), 7, 5), "{name}");
        }
        // Formats without windows drop the header; a header of another size is refused.
        let p = dir.file("tile.pfm");
        image.write_with_header(&p, &header).unwrap();
        assert_eq!(
            ImageHeader::read(&p, &names).unwrap().crop(),
            Some(Crop::full(7, 5))
        );
        let wrong = ImageHeader::of_window(Crop::full(3, 3), 3, 3);
        assert!(matches!(
            image.write_with_header(&dir.file("w.exr"), &wrong),
            Err(ImageError::WindowMismatch { .. })
        ));
    }

    #[test]
    fn exr_half_round_trip_is_within_half_precision() {
        let dir = TestDir::new("exrhalf");
        let image = test_image(3.0);
        let path = dir.file("half.EXR");
        image.write_as(&path, ImageFormat::ExrHalf).unwrap();
        let back = Image::read(&path).unwrap();
        // Half has an 11-bit significand: relative rounding error at most 2^-11.
        let err = max_relative_error(&image, &back);
        assert!(err <= 1.0 / 2048.0 && err > 0.0, "{err}");
        let png = dir.file("x.png");
        assert!(matches!(
            image.write_as(&png, ImageFormat::ExrHalf),
            Err(ImageError::FormatMismatch { .. })
        ));
    }

    #[test]
    fn pfm_round_trip_is_exact() {
        let dir = TestDir::new("pfm");
        let image = test_image(10.0);
        let path = dir.file("out.pfm");
        image.write(&path).unwrap();
        assert_eq!(Image::read(&path).unwrap(), image);
    }

    #[test]
    fn hdr_round_trip_is_within_rgbe_precision() {
        let dir = TestDir::new("hdr");
        let image = test_image(5.0);
        let path = dir.file("out.hdr");
        image.write(&path).unwrap();
        let back = Image::read(&path).unwrap();
        // RGBE: 8-bit mantissas sharing the largest channel's exponent, so the error of every
        // channel is at most one step of 2^(e-8) relative to the pixel's largest channel.
        for (p, q) in image.pixels.iter().zip(&back.pixels) {
            let step = p.max_element() / 128.0;
            assert!((*p - *q).abs().max_element() <= step, "{p} vs {q}");
        }
    }

    #[test]
    fn png_round_trip_is_within_one_code() {
        let dir = TestDir::new("png");
        let mut image = test_image(1.0);
        image.pixels[0] = Rgb::new(-0.5, 2.0, 0.5); // clamped on write
        let path = dir.file("out.png");
        image.write(&path).unwrap();
        let back = Image::read(&path).unwrap();
        for (p, q) in image.pixels.iter().zip(&back.pixels) {
            for c in 0..3 {
                let want = srgb_encode(p[c]).clamp(0.0, 1.0);
                let got = srgb_encode(q[c]);
                assert!((want - got).abs() <= 1.0 / 255.0, "{p} vs {q}");
            }
        }
        assert_eq!(
            back.pixels[0],
            Rgb::new(0.0, 1.0, srgb_decode(188.0 / 255.0))
        );
    }

    #[test]
    fn jpeg_writes_and_reads_back_roughly() {
        let dir = TestDir::new("jpeg");
        let image = Image {
            width: 16,
            height: 16,
            pixels: vec![Rgb::new(0.2, 0.2, 0.2); 256],
        };
        let path = dir.file("out.jpg");
        image.write(&path).unwrap();
        let back = Image::read(&path).unwrap();
        assert!(back
            .pixels
            .iter()
            .all(|p| (srgb_encode(p.x) - srgb_encode(0.2)).abs() < 4.0 / 255.0));
    }

    #[test]
    fn failed_writes_leave_the_old_file_and_no_temporaries() {
        let dir = TestDir::new("atomic");
        let path = dir.file("keep.exr");
        let old = test_image(1.0);
        old.write(&path).unwrap();

        let mut bad = test_image(2.0);
        bad.pixels[9] = Rgb::new(0.0, f32::NAN, 0.0);
        let err = bad.write(&path).unwrap_err();
        assert!(
            matches!(err, ImageError::NonFinitePixel { x: 2, y: 1, .. }),
            "{err}"
        );
        assert!(err.to_string().contains("keep.exr"));

        let mut wrong_size = test_image(2.0);
        wrong_size.pixels.pop();
        assert!(matches!(
            wrong_size.write(&path),
            Err(ImageError::BadSize { .. })
        ));

        let missing_dir = dir.file("no/such/dir/keep.exr");
        let err = test_image(2.0).write(&missing_dir).unwrap_err();
        assert!(matches!(err, ImageError::Oiio { .. }), "{err}");

        // Renaming onto a directory fails after the pixels were written: the temporary file
        // must still disappear.
        fs::create_dir(dir.file("taken.exr")).unwrap();
        let err = test_image(2.0).write(&dir.file("taken.exr")).unwrap_err();
        assert!(matches!(err, ImageError::Io { .. }), "{err}");

        assert_eq!(Image::read(&path).unwrap(), old);
        assert_eq!(dir.entries(), ["keep.exr", "taken.exr"]);
    }

    #[test]
    fn reading_a_missing_file_names_it() {
        let dir = TestDir::new("missing");
        let err = Image::read(&dir.file("absent.exr")).unwrap_err();
        assert!(matches!(err, ImageError::NotFound { .. }));
        assert!(err.to_string().contains("absent.exr"), "{err}");
        let err = Image::read(&dir.file("absent.bmp")).unwrap_err();
        assert!(matches!(err, ImageError::UnknownExtension { .. }));
    }

    #[test]
    fn reading_garbage_is_an_error_not_a_crash() {
        let dir = TestDir::new("garbage");
        let path = dir.file("junk.exr");
        fs::write(&path, b"this is not an OpenEXR file").unwrap();
        let err = Image::read(&path).unwrap_err();
        assert!(matches!(err, ImageError::Oiio { .. }), "{err}");
        assert!(err.to_string().contains("junk.exr"));
    }

    #[test]
    fn version_is_reported() {
        let v = crate::image::oiio_version();
        assert!(v.starts_with("2."), "{v}");
    }
}
