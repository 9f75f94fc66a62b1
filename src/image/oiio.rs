//! Safe wrappers over the C shim in `ffi/oiio_shim.{h,cpp}`. The only `unsafe` in `image/`.
//!
//! Errors come back as the shim's message text; `super::io` attaches the path.

use std::ffi::{c_char, c_int, CStr};
use std::ptr;

/// Opaque `BeamradImageInput` from the shim.
#[repr(C)]
struct RawInput {
    _private: [u8; 0],
}

const OK: c_int = 0;
const PIXEL_FLOAT: c_int = 0;
const PIXEL_HALF: c_int = 1;
/// Room for any OIIO message we care to show; longer ones are truncated by the shim.
const ERR_LEN: usize = 1024;

extern "C" {
    fn beamrad_oiio_write_rgb_f32(
        path: *const c_char,
        width: u32,
        height: u32,
        rgb: *const f32,
        pixel_type: c_int,
        err: *mut c_char,
        err_len: usize,
    ) -> c_int;
    fn beamrad_oiio_write_rgb_u8(
        path: *const c_char,
        width: u32,
        height: u32,
        rgb: *const u8,
        err: *mut c_char,
        err_len: usize,
    ) -> c_int;
    fn beamrad_oiio_open(
        path: *const c_char,
        out: *mut *mut RawInput,
        width: *mut u32,
        height: *mut u32,
        channels: *mut u32,
        err: *mut c_char,
        err_len: usize,
    ) -> c_int;
    fn beamrad_oiio_read_rgb(
        input: *mut RawInput,
        rgb: *mut f32,
        capacity: usize,
        err: *mut c_char,
        err_len: usize,
    ) -> c_int;
    fn beamrad_oiio_close(input: *mut RawInput);
    fn beamrad_oiio_version(buf: *mut c_char, buf_len: usize) -> c_int;
}

/// A zeroed error buffer and its conversion to text.
struct ErrorBuffer([u8; ERR_LEN]);

impl ErrorBuffer {
    fn new() -> ErrorBuffer {
        ErrorBuffer([0; ERR_LEN])
    }

    fn ptr(&mut self) -> *mut c_char {
        self.0.as_mut_ptr().cast()
    }

    fn message(&self, status: c_int) -> String {
        let text = CStr::from_bytes_until_nul(&self.0)
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        if text.is_empty() {
            format!("OpenImageIO shim failed with status {status}")
        } else {
            text
        }
    }
}

/// Pixel type stored on disk by [`write_f32`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum FloatPixel {
    /// 32-bit float.
    Float,
    /// 16-bit float (EXR only).
    Half,
}

/// Writes `width * height` interleaved RGB floats; the format follows the path's extension.
pub(super) fn write_f32(
    path: &CStr,
    width: u32,
    height: u32,
    rgb: &[f32],
    pixel: FloatPixel,
) -> Result<(), String> {
    if rgb.len() as u64 != 3 * u64::from(width) * u64::from(height) {
        return Err(String::from(
            "pixel buffer size does not match the image size",
        ));
    }
    let pixel_type = match pixel {
        FloatPixel::Float => PIXEL_FLOAT,
        FloatPixel::Half => PIXEL_HALF,
    };
    let mut err = ErrorBuffer::new();
    // SAFETY: `path` is NUL-terminated; `rgb` holds exactly 3 * width * height floats (checked
    // above) and outlives the call; `err` is a writable ERR_LEN-byte buffer. The shim catches
    // every C++ exception.
    let status = unsafe {
        beamrad_oiio_write_rgb_f32(
            path.as_ptr(),
            width,
            height,
            rgb.as_ptr(),
            pixel_type,
            err.ptr(),
            ERR_LEN,
        )
    };
    if status == OK {
        Ok(())
    } else {
        Err(err.message(status))
    }
}

/// Writes `width * height` interleaved RGB bytes, stored as given (already display-encoded).
pub(super) fn write_u8(path: &CStr, width: u32, height: u32, rgb: &[u8]) -> Result<(), String> {
    if rgb.len() as u64 != 3 * u64::from(width) * u64::from(height) {
        return Err(String::from(
            "pixel buffer size does not match the image size",
        ));
    }
    let mut err = ErrorBuffer::new();
    // SAFETY: as in `write_f32`, with `rgb` holding exactly 3 * width * height bytes.
    let status = unsafe {
        beamrad_oiio_write_rgb_u8(
            path.as_ptr(),
            width,
            height,
            rgb.as_ptr(),
            err.ptr(),
            ERR_LEN,
        )
    };
    if status == OK {
        Ok(())
    } else {
        Err(err.message(status))
    }
}

/// An image file opened for reading; closed in `Drop`.
pub(super) struct ImageInput {
    raw: *mut RawInput,
    /// Width in pixels.
    pub(super) width: u32,
    /// Height in pixels.
    pub(super) height: u32,
}

impl ImageInput {
    /// Opens `path` and reads its header.
    pub(super) fn open(path: &CStr) -> Result<ImageInput, String> {
        let mut raw = ptr::null_mut();
        // The channel count is not needed: the shim always converts to RGB.
        let (mut width, mut height, mut channels) = (0u32, 0u32, 0u32);
        let mut err = ErrorBuffer::new();
        // SAFETY: `path` is NUL-terminated; the out-pointers are valid locals; `err` is a
        // writable ERR_LEN-byte buffer. On success the shim hands us ownership of `raw`.
        let status = unsafe {
            beamrad_oiio_open(
                path.as_ptr(),
                &mut raw,
                &mut width,
                &mut height,
                &mut channels,
                err.ptr(),
                ERR_LEN,
            )
        };
        if status != OK || raw.is_null() {
            return Err(err.message(status));
        }
        Ok(ImageInput { raw, width, height })
    }

    /// Reads the image as interleaved RGB floats into `rgb` (exactly 3 * width * height).
    pub(super) fn read_rgb(&mut self, rgb: &mut [f32]) -> Result<(), String> {
        if rgb.len() as u64 != 3 * u64::from(self.width) * u64::from(self.height) {
            return Err(String::from(
                "pixel buffer size does not match the image size",
            ));
        }
        let mut err = ErrorBuffer::new();
        // SAFETY: `self.raw` is the live handle from `open`; `rgb` is writable for its length,
        // which is passed as the capacity; `err` is a writable ERR_LEN-byte buffer.
        let status = unsafe {
            beamrad_oiio_read_rgb(self.raw, rgb.as_mut_ptr(), rgb.len(), err.ptr(), ERR_LEN)
        };
        if status == OK {
            Ok(())
        } else {
            Err(err.message(status))
        }
    }
}

impl Drop for ImageInput {
    fn drop(&mut self) {
        // SAFETY: `self.raw` came from `beamrad_oiio_open` and is closed exactly once, here.
        unsafe { beamrad_oiio_close(self.raw) };
    }
}

/// The OpenImageIO version linked at run time, e.g. "2.4.7".
pub fn oiio_version() -> String {
    let mut buf = ErrorBuffer::new();
    // SAFETY: `buf` is a writable ERR_LEN-byte buffer.
    let status = unsafe { beamrad_oiio_version(buf.ptr(), ERR_LEN) };
    buf.message(status)
}
