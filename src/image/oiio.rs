//! Safe wrappers over the C shim in `ffi/oiio_shim.{h,cpp}`. The only `unsafe` in `image/`.
//!
//! Errors come back as the shim's message text; `super::io` attaches the path.

use std::ffi::{c_char, c_int, CStr, CString};
use std::ptr;

/// Opaque `BeamradImageInput` from the shim.
#[repr(C)]
struct RawInput {
    _private: [u8; 0],
}

/// `BeamradImageWindow` from the shim: a data window inside a display window.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct Window {
    pub(super) x: i32,
    pub(super) y: i32,
    pub(super) width: u32,
    pub(super) height: u32,
    pub(super) full_x: i32,
    pub(super) full_y: i32,
    pub(super) full_width: u32,
    pub(super) full_height: u32,
}

impl Window {
    /// A whole `width` x `height` image at the origin.
    pub(super) fn whole(width: u32, height: u32) -> Window {
        Window {
            width,
            height,
            full_width: width,
            full_height: height,
            ..Window::default()
        }
    }
}

const OK: c_int = 0;
const PIXEL_FLOAT: c_int = 0;
const PIXEL_HALF: c_int = 1;
/// Room for any OIIO message we care to show; longer ones are truncated by the shim.
const ERR_LEN: usize = 1024;

/// The shim's entry points, resolved once from the shim library (see [`shim`]).
struct Shim {
    write_rgb_f32: unsafe extern "C" fn(
        *const c_char,
        *const Window,
        *const f32,
        c_int,
        *const *const c_char,
        *const *const c_char,
        usize,
        *mut c_char,
        usize,
    ) -> c_int,
    write_rgb_u8:
        unsafe extern "C" fn(*const c_char, u32, u32, *const u8, *mut c_char, usize) -> c_int,
    open: unsafe extern "C" fn(
        *const c_char,
        *mut *mut RawInput,
        *mut u32,
        *mut u32,
        *mut u32,
        *mut c_char,
        usize,
    ) -> c_int,
    read_rgb: unsafe extern "C" fn(*mut RawInput, *mut f32, usize, *mut c_char, usize) -> c_int,
    window: unsafe extern "C" fn(*mut RawInput, *mut Window, *mut c_char, usize) -> c_int,
    string_attribute: unsafe extern "C" fn(
        *mut RawInput,
        *const c_char,
        *mut c_char,
        usize,
        *mut c_int,
        *mut c_char,
        usize,
    ) -> c_int,
    close: unsafe extern "C" fn(*mut RawInput),
    version: unsafe extern "C" fn(*mut c_char, usize) -> c_int,
    /// Keeps the functions above mapped for the life of the process.
    _library: libloading::Library,
}

/// The shim, built by `build.rs` as a shared library linked against OpenImageIO and embedded
/// here, is loaded at the first image read or written through OpenImageIO rather than by the
/// dynamic loader at start-up: OpenImageIO pulls in some 260 shared libraries, whose
/// relocation was most of every process's start (0.25 s of CPU; a render farm's tile pays
/// it per process, `beamrad info` and PFM-only renders need none of it).
static SHIM_LIBRARY: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/libbeamrad_oiio.so"));

/// The loaded shim, or why it could not be loaded (the message of every later call).
fn shim() -> Result<&'static Shim, String> {
    static SHIM: std::sync::OnceLock<Result<Shim, String>> = std::sync::OnceLock::new();
    SHIM.get_or_init(load_shim).as_ref().map_err(Clone::clone)
}

/// Loads the embedded shim from an anonymous in-memory file (`memfd_create`), or, where
/// that is not allowed, from a temporary file removed once loaded.
fn load_shim() -> Result<Shim, String> {
    use std::io::Write as _;
    use std::os::fd::{FromRawFd as _, OwnedFd};
    let fail = |what: &str, e: &dyn std::fmt::Display| {
        format!("cannot load OpenImageIO (the image shim): {what}: {e}")
    };
    // SAFETY: `memfd_create` with a NUL-terminated name and a valid flag; it returns a new
    // descriptor or -1.
    let fd = unsafe { libc::memfd_create(c"beamrad-oiio-shim".as_ptr(), libc::MFD_CLOEXEC) };
    let (path, _file, temp) = if fd >= 0 {
        // SAFETY: `fd` is a fresh descriptor that nothing else owns.
        let mut file = std::fs::File::from(unsafe { OwnedFd::from_raw_fd(fd) });
        file.write_all(SHIM_LIBRARY)
            .map_err(|e| fail("writing it", &e))?;
        (
            std::path::PathBuf::from(format!("/proc/self/fd/{fd}")),
            Some(file),
            false,
        )
    } else {
        let path = std::env::temp_dir().join(format!("beamrad-oiio-{}.so", std::process::id()));
        std::fs::write(&path, SHIM_LIBRARY).map_err(|e| fail(&path.display().to_string(), &e))?;
        (path, None, true)
    };
    // SAFETY: the library is our own shim; loading it runs the static initialisers of
    // OpenImageIO and libstdc++, which have no preconditions.
    let library = unsafe { libloading::Library::new(&path) };
    if temp {
        let _ = std::fs::remove_file(&path);
    }
    let library = library.map_err(|e| fail("dlopen", &e))?;
    // SAFETY: the symbol is the shim's function of exactly this signature (ffi/oiio_shim.h).
    let write_rgb_f32 = *unsafe {
        library.get::<unsafe extern "C" fn(
            *const c_char,
            *const Window,
            *const f32,
            c_int,
            *const *const c_char,
            *const *const c_char,
            usize,
            *mut c_char,
            usize,
        ) -> c_int>(b"beamrad_oiio_write_rgb_f32\0")
    }
    .map_err(|e| fail("beamrad_oiio_write_rgb_f32", &e))?;
    // SAFETY: the symbol is the shim's function of exactly this signature (ffi/oiio_shim.h).
    let write_rgb_u8 = *unsafe {
        library.get::<unsafe extern "C" fn(
                *const c_char,
                u32,
                u32,
                *const u8,
                *mut c_char,
                usize,
            ) -> c_int>(b"beamrad_oiio_write_rgb_u8\0")
    }
    .map_err(|e| fail("beamrad_oiio_write_rgb_u8", &e))?;
    // SAFETY: the symbol is the shim's function of exactly this signature (ffi/oiio_shim.h).
    let open = *unsafe {
        library.get::<unsafe extern "C" fn(
            *const c_char,
            *mut *mut RawInput,
            *mut u32,
            *mut u32,
            *mut u32,
            *mut c_char,
            usize,
        ) -> c_int>(b"beamrad_oiio_open\0")
    }
    .map_err(|e| fail("beamrad_oiio_open", &e))?;
    // SAFETY: the symbol is the shim's function of exactly this signature (ffi/oiio_shim.h).
    let read_rgb = *unsafe { library.get::<unsafe extern "C" fn(*mut RawInput, *mut f32, usize, *mut c_char, usize) -> c_int>(b"beamrad_oiio_read_rgb\0") }
        .map_err(|e| fail("beamrad_oiio_read_rgb", &e))?;
    // SAFETY: the symbol is the shim's function of exactly this signature (ffi/oiio_shim.h).
    let window = *unsafe {
        library
            .get::<unsafe extern "C" fn(*mut RawInput, *mut Window, *mut c_char, usize) -> c_int>(
                b"beamrad_oiio_window\0",
            )
    }
    .map_err(|e| fail("beamrad_oiio_window", &e))?;
    // SAFETY: the symbol is the shim's function of exactly this signature (ffi/oiio_shim.h).
    let string_attribute = *unsafe {
        library.get::<unsafe extern "C" fn(
            *mut RawInput,
            *const c_char,
            *mut c_char,
            usize,
            *mut c_int,
            *mut c_char,
            usize,
        ) -> c_int>(b"beamrad_oiio_string_attribute\0")
    }
    .map_err(|e| fail("beamrad_oiio_string_attribute", &e))?;
    // SAFETY: the symbol is the shim's function of exactly this signature (ffi/oiio_shim.h).
    let close =
        *unsafe { library.get::<unsafe extern "C" fn(*mut RawInput)>(b"beamrad_oiio_close\0") }
            .map_err(|e| fail("beamrad_oiio_close", &e))?;
    // SAFETY: the symbol is the shim's function of exactly this signature (ffi/oiio_shim.h).
    let version = *unsafe {
        library.get::<unsafe extern "C" fn(*mut c_char, usize) -> c_int>(b"beamrad_oiio_version\0")
    }
    .map_err(|e| fail("beamrad_oiio_version", &e))?;
    Ok(Shim {
        write_rgb_f32,
        write_rgb_u8,
        open,
        read_rgb,
        window,
        string_attribute,
        close,
        version,
        _library: library,
    })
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

/// Writes the `window.width * window.height` interleaved RGB floats of `window`, with string
/// `attributes` (name, value) where the format holds them (EXR); the format follows the path's
/// extension.
pub(super) fn write_f32(
    path: &CStr,
    window: &Window,
    rgb: &[f32],
    pixel: FloatPixel,
    attributes: &[(String, String)],
) -> Result<(), String> {
    if rgb.len() as u64 != 3 * u64::from(window.width) * u64::from(window.height) {
        return Err(String::from(
            "pixel buffer size does not match the image size",
        ));
    }
    let c_text =
        |s: &str| CString::new(s).map_err(|_| format!("attribute text {s:?} holds a NUL byte"));
    let names = attributes
        .iter()
        .map(|(n, _)| c_text(n))
        .collect::<Result<Vec<_>, _>>()?;
    let values = attributes
        .iter()
        .map(|(_, v)| c_text(v))
        .collect::<Result<Vec<_>, _>>()?;
    let name_ptrs: Vec<*const c_char> = names.iter().map(|n| n.as_ptr()).collect();
    let value_ptrs: Vec<*const c_char> = values.iter().map(|v| v.as_ptr()).collect();
    let pixel_type = match pixel {
        FloatPixel::Float => PIXEL_FLOAT,
        FloatPixel::Half => PIXEL_HALF,
    };
    let mut err = ErrorBuffer::new();
    let shim = shim()?;
    // SAFETY: `path` is NUL-terminated; `window` is a valid struct of the shim's layout
    // (`repr(C)`); `rgb` holds exactly 3 * width * height floats of the window (checked above)
    // and outlives the call; `name_ptrs` and `value_ptrs` each hold `attributes.len()` pointers
    // to NUL-terminated strings owned by `names` and `values`, alive until the call returns;
    // `err` is a writable ERR_LEN-byte buffer. The shim catches every C++ exception.
    let status = unsafe {
        (shim.write_rgb_f32)(
            path.as_ptr(),
            window,
            rgb.as_ptr(),
            pixel_type,
            name_ptrs.as_ptr(),
            value_ptrs.as_ptr(),
            attributes.len(),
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
    let shim = shim()?;
    // SAFETY: as in `write_f32`, with `rgb` holding exactly 3 * width * height bytes.
    let status = unsafe {
        (shim.write_rgb_u8)(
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
        let shim = shim()?;
        // SAFETY: `path` is NUL-terminated; the out-pointers are valid locals; `err` is a
        // writable ERR_LEN-byte buffer. On success the shim hands us ownership of `raw`.
        let status = unsafe {
            (shim.open)(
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
        let shim = shim()?;
        // SAFETY: `self.raw` is the live handle from `open`; `rgb` is writable for its length,
        // which is passed as the capacity; `err` is a writable ERR_LEN-byte buffer.
        let status =
            unsafe { (shim.read_rgb)(self.raw, rgb.as_mut_ptr(), rgb.len(), err.ptr(), ERR_LEN) };
        if status == OK {
            Ok(())
        } else {
            Err(err.message(status))
        }
    }
}

impl ImageInput {
    /// The image's data window and display window.
    pub(super) fn window(&mut self) -> Result<Window, String> {
        let mut window = Window::default();
        let mut err = ErrorBuffer::new();
        let shim = shim()?;
        // SAFETY: `self.raw` is the live handle from `open`; `window` is a writable local of
        // the shim's layout; `err` is a writable ERR_LEN-byte buffer.
        let status = unsafe { (shim.window)(self.raw, &mut window, err.ptr(), ERR_LEN) };
        if status == OK {
            Ok(window)
        } else {
            Err(err.message(status))
        }
    }

    /// The image's string attribute `name`, if it has one.
    pub(super) fn string_attribute(&mut self, name: &str) -> Result<Option<String>, String> {
        let c_name =
            CString::new(name).map_err(|_| format!("attribute name {name:?} holds a NUL byte"))?;
        let mut value = ErrorBuffer::new();
        let mut found: c_int = 0;
        let mut err = ErrorBuffer::new();
        let shim = shim()?;
        // SAFETY: `self.raw` is the live handle from `open`; `c_name` is NUL-terminated;
        // `value` and `err` are writable ERR_LEN-byte buffers; `found` is a writable local.
        let status = unsafe {
            (shim.string_attribute)(
                self.raw,
                c_name.as_ptr(),
                value.ptr(),
                ERR_LEN,
                &mut found,
                err.ptr(),
                ERR_LEN,
            )
        };
        if status != OK {
            return Err(err.message(status));
        }
        Ok((found != 0).then(|| {
            CStr::from_bytes_until_nul(&value.0)
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default()
        }))
    }
}

impl Drop for ImageInput {
    fn drop(&mut self) {
        // An input exists only once the shim is loaded.
        if let Ok(shim) = shim() {
            // SAFETY: `self.raw` came from the shim's `open` and is closed exactly once, here.
            unsafe { (shim.close)(self.raw) };
        }
    }
}

/// The OpenImageIO version linked at run time, e.g. "2.4.7".
pub fn oiio_version() -> String {
    let shim = match shim() {
        Ok(s) => s,
        Err(e) => return e,
    };
    let mut buf = ErrorBuffer::new();
    // SAFETY: `buf` is a writable ERR_LEN-byte buffer.
    let status = unsafe { (shim.version)(buf.ptr(), ERR_LEN) };
    buf.message(status)
}
