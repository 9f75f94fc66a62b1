//! Typed errors of the Embree wrapper: building devices and scenes ([`EmbreeError`]) and
//! refusing rays Embree would abort on ([`RayError`]).

use thiserror::Error;

use super::sys;

/// Largest coordinate magnitude accepted for ray origins and directions, vertices and boxes.
/// Embree's `FLT_LARGE` is 1.844e18; above it its asserting build aborts.
pub const MAX_COORDINATE: f32 = 1e18;

/// Embree's `RTCError` codes, without the raw type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorCode {
    /// `RTC_ERROR_UNKNOWN`.
    Unknown,
    /// `RTC_ERROR_INVALID_ARGUMENT`.
    InvalidArgument,
    /// `RTC_ERROR_INVALID_OPERATION`.
    InvalidOperation,
    /// `RTC_ERROR_OUT_OF_MEMORY`.
    OutOfMemory,
    /// `RTC_ERROR_UNSUPPORTED_CPU`.
    UnsupportedCpu,
    /// `RTC_ERROR_CANCELLED`.
    Cancelled,
    /// A code this wrapper does not know (a newer Embree).
    Other(u32),
}

impl ErrorCode {
    /// Maps a raw code; `None` for `RTC_ERROR_NONE`.
    pub(super) fn from_raw(code: sys::RTCError) -> Option<ErrorCode> {
        Some(match code {
            sys::RTC_ERROR_NONE => return None,
            sys::RTC_ERROR_UNKNOWN => ErrorCode::Unknown,
            sys::RTC_ERROR_INVALID_ARGUMENT => ErrorCode::InvalidArgument,
            sys::RTC_ERROR_INVALID_OPERATION => ErrorCode::InvalidOperation,
            sys::RTC_ERROR_OUT_OF_MEMORY => ErrorCode::OutOfMemory,
            sys::RTC_ERROR_UNSUPPORTED_CPU => ErrorCode::UnsupportedCpu,
            sys::RTC_ERROR_CANCELLED => ErrorCode::Cancelled,
            other => ErrorCode::Other(other),
        })
    }
}

impl std::fmt::Display for ErrorCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ErrorCode::Unknown => f.write_str("RTC_ERROR_UNKNOWN"),
            ErrorCode::InvalidArgument => f.write_str("RTC_ERROR_INVALID_ARGUMENT"),
            ErrorCode::InvalidOperation => f.write_str("RTC_ERROR_INVALID_OPERATION"),
            ErrorCode::OutOfMemory => f.write_str("RTC_ERROR_OUT_OF_MEMORY"),
            ErrorCode::UnsupportedCpu => f.write_str("RTC_ERROR_UNSUPPORTED_CPU"),
            ErrorCode::Cancelled => f.write_str("RTC_ERROR_CANCELLED"),
            ErrorCode::Other(code) => write!(f, "Embree error code {code}"),
        }
    }
}

/// A failure while creating an Embree device or building a scene.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum EmbreeError {
    /// `rtcNewDevice` returned null.
    #[error("could not create an Embree device ({code}): {message}")]
    DeviceCreation {
        /// The code from `rtcGetDeviceError(NULL)`.
        code: ErrorCode,
        /// Embree's message, or a placeholder when it gave none.
        message: String,
    },
    /// An Embree call reported an error through the device.
    #[error("Embree failed in {operation} ({code}): {message}")]
    Call {
        /// The Embree function that failed, e.g. `rtcCommitScene`.
        operation: &'static str,
        /// The error code.
        code: ErrorCode,
        /// The message given to the device's error callback.
        message: String,
    },
    /// An `rtcNew*` function returned null without setting an error code.
    #[error("Embree returned null from {operation}")]
    Null {
        /// The Embree function that returned null.
        operation: &'static str,
    },
    /// More primitives or vertices than Embree's 32-bit ids can name.
    #[error("{what} has {count} elements; Embree supports at most {}", u32::MAX)]
    TooMany {
        /// What overflowed, e.g. "mesh 3 vertex buffer".
        what: String,
        /// The offending count.
        count: usize,
    },
    /// A triangle refers to a vertex that does not exist (Embree would read out of bounds).
    #[error(
        "mesh {mesh}, triangle {triangle}: vertex index {index} >= vertex count {vertex_count}"
    )]
    IndexOutOfRange {
        /// Index of the mesh in the list given to `SurfaceScene::new`.
        mesh: usize,
        /// Index of the triangle in that mesh.
        triangle: usize,
        /// The bad vertex index.
        index: u32,
        /// Number of vertices in the mesh.
        vertex_count: usize,
    },
    /// A vertex or box coordinate is NaN, infinite or beyond Embree's safe range.
    #[error(
        "{what}: coordinate {value} is not finite or exceeds {}",
        MAX_COORDINATE
    )]
    BadCoordinate {
        /// Which vertex or box, e.g. "mesh 0 vertex 7" or "disc bounds 12".
        what: String,
        /// The offending value.
        value: f32,
    },
    /// A box with `min > max` on some axis (including `Aabb::EMPTY`).
    #[error("disc bounds {index} are empty (min > max)")]
    EmptyBounds {
        /// Index of the box.
        index: usize,
    },
}

impl EmbreeError {
    /// Whether Embree ran out of memory (`RTC_ERROR_OUT_OF_MEMORY`): a scene too large for
    /// this process, not a bug.
    pub fn is_out_of_memory(&self) -> bool {
        matches!(
            self,
            EmbreeError::DeviceCreation {
                code: ErrorCode::OutOfMemory,
                ..
            } | EmbreeError::Call {
                code: ErrorCode::OutOfMemory,
                ..
            }
        )
    }
}

/// A ray refused before it reaches Embree. Debian's Embree is built with assertions, so these
/// rays would abort the whole process rather than miss.
#[derive(Clone, Copy, Debug, Error, PartialEq)]
pub enum RayError {
    /// The origin or direction has a NaN or infinite component.
    #[error("ray origin or direction is not finite")]
    NonFinite,
    /// A component of the origin or direction exceeds `MAX_COORDINATE` (1e18) in magnitude;
    /// Embree asserts at about 1.8e18.
    #[error("ray origin or direction component {value} exceeds 1e18 in magnitude")]
    HugeCoordinate {
        /// The offending component.
        value: f32,
    },
    /// The parameter interval is not `0 <= tmin <= tmax` with finite `tmin` and non-NaN `tmax`.
    #[error("bad ray interval [{tmin}, {tmax}]: need 0 <= tmin <= tmax, tmin finite")]
    BadInterval {
        /// The requested start of the segment.
        tmin: f32,
        /// The requested end of the segment.
        tmax: f32,
    },
    /// The direction is the zero vector.
    #[error("ray direction is zero")]
    ZeroDirection,
}
