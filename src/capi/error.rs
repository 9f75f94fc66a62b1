//! The error channel of the C API: the code every export returns, the per-thread last error
//! (code and message) and the guard that turns panics into `BEAMRAD_ERROR_INTERNAL`.

use std::cell::RefCell;
use std::ffi::{c_char, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

use crate::image::ImageError;
use crate::render::RenderError;
use crate::scene::SceneError;

use super::log::{payload_text, CallScope};

/// `beamrad_error`: the result of every call. The values are part of the ABI (never renumber).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ErrorCode {
    Ok = 0,
    /// A bad pointer, size, count, enum value, string or number.
    InvalidArgument = 1,
    /// A NULL handle.
    InvalidHandle = 2,
    /// A call in the wrong order (editing a committed scene, preparing an uncommitted one,
    /// beam radiance from a scene without photon discs).
    WrongState = 3,
    /// A file that cannot be read or written.
    Io = 4,
    /// A scene that fails validation (the message names the key and why).
    Scene = 5,
    /// The planned photon maps or a buffer do not fit in memory.
    OutOfMemory = 6,
    /// The progress callback asked to stop.
    Cancelled = 7,
    /// Embree or the thread pool failed.
    Runtime = 8,
    /// A bug in beamrad (a caught panic); the message says where.
    Internal = 9,
}

/// A failed call: its code and the message the caller reads back.
#[derive(Debug)]
pub struct ApiError {
    pub code: ErrorCode,
    pub message: String,
}

impl ApiError {
    pub fn new(code: ErrorCode, message: impl Into<String>) -> ApiError {
        ApiError {
            code,
            message: message.into(),
        }
    }

    pub fn invalid(message: impl Into<String>) -> ApiError {
        ApiError::new(ErrorCode::InvalidArgument, message)
    }

    pub fn wrong_state(message: impl Into<String>) -> ApiError {
        ApiError::new(ErrorCode::WrongState, message)
    }
}

pub type ApiResult<T = ()> = Result<T, ApiError>;

impl From<SceneError> for ApiError {
    fn from(e: SceneError) -> ApiError {
        ApiError::new(ErrorCode::Scene, e.to_string())
    }
}

impl From<RenderError> for ApiError {
    fn from(e: RenderError) -> ApiError {
        let code = match e {
            _ if e.is_out_of_memory() => ErrorCode::OutOfMemory,
            RenderError::Cancelled => ErrorCode::Cancelled,
            RenderError::Settings(_) => ErrorCode::Scene,
            RenderError::MapsFile(ref m) if m.is_bad_input() => ErrorCode::InvalidArgument,
            RenderError::MapsFile(_) => ErrorCode::Runtime,
            RenderError::TooLarge(_)
            | RenderError::OutOfMemory { .. }
            | RenderError::Embree(_)
            | RenderError::Threads(..) => ErrorCode::Runtime,
        };
        ApiError::new(code, e.to_string())
    }
}

impl From<ImageError> for ApiError {
    fn from(e: ImageError) -> ApiError {
        let code = match e {
            ImageError::UnknownExtension { .. }
            | ImageError::FormatMismatch { .. }
            | ImageError::BadSize { .. }
            | ImageError::NonFinitePixel { .. }
            | ImageError::BadPath { .. } => ErrorCode::InvalidArgument,
            ImageError::OutOfMemory { .. } => ErrorCode::OutOfMemory,
            _ => ErrorCode::Io,
        };
        ApiError::new(code, e.to_string())
    }
}

struct LastError {
    code: ErrorCode,
    message: CString,
}

thread_local! {
    static LAST_ERROR: RefCell<LastError> = RefCell::new(LastError {
        code: ErrorCode::Ok,
        message: CString::default(),
    });
}

/// Records the outcome of a call on this thread (the message replaces the previous one, which
/// is what makes "valid until the next call on this thread" true).
fn set_last_error(code: ErrorCode, message: &str) {
    // Interior NULs would truncate the C string silently; show them instead.
    let message = CString::new(message.replace('\0', "\\0")).unwrap_or_default();
    // `try_with`: during thread teardown the slot may be gone; losing the message then is fine.
    let _ = LAST_ERROR.try_with(|slot| *slot.borrow_mut() = LastError { code, message });
}

/// The code of the last call on this thread.
pub fn last_error_code() -> ErrorCode {
    LAST_ERROR
        .try_with(|slot| slot.borrow().code)
        .unwrap_or(ErrorCode::Ok)
}

/// The message of the last call on this thread; points into the thread-local slot, so it stays
/// valid until the next call that sets the slot on this thread.
pub fn last_error_message() -> *const c_char {
    LAST_ERROR
        .try_with(|slot| slot.borrow().message.as_ptr())
        .unwrap_or(c"".as_ptr())
}

/// Runs the body of an export: no panic crosses the boundary (it becomes
/// [`ErrorCode::Internal`], its message and location the last-error message; nothing is
/// printed, see [`super::log`]), and the outcome is recorded as this thread's last error.
///
/// `AssertUnwindSafe` is sound here because a panic abandons the call: the handles' shared
/// state is behind `Mutex`es (poisoning is recovered from by `lock`) or immutable `Arc`s, so a
/// half-done call leaves nothing a later call could observe broken.
pub fn guard(body: impl FnOnce() -> ApiResult) -> ErrorCode {
    let call = CallScope::enter();
    let (code, message) = match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => (ErrorCode::Ok, String::new()),
        Ok(Err(e)) => (e.code, e.message),
        Err(payload) => (
            ErrorCode::Internal,
            format!(
                "internal error (a bug in beamrad, please report it): {}",
                call.panic_text(payload_text(payload.as_ref()))
            ),
        ),
    };
    set_last_error(code, &message);
    code
}
