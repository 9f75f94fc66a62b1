//! The Embree 3 wrapper: the only module that sees Embree (`RTC*`) types.
//!
//! Everything here owns its Embree handle and releases it in `Drop`. Scenes are committed on
//! construction and immutable afterwards, so they are `Send + Sync` and may be queried from
//! any number of threads. Every ray is validated before it reaches Embree, because Debian's
//! Embree is built with assertions and aborts the process on NaN, huge or inverted rays.

mod device;
mod discs;
mod error;
mod fpu;
mod kernels;
mod ray;
mod scene;
mod sys;

pub use device::{effective_config, environment_kernels, Device, CONFIG_VAR, PINNED_KERNELS};
pub use discs::{DiscScene, VisitStats};
pub use error::MAX_COORDINATE;
pub use error::{EmbreeError, ErrorCode, RayError};
pub use fpu::set_flush_denormals;
pub use kernels::Kernels;
pub use ray::validate as validate_ray;
pub use scene::{Hit, SurfaceScene, TriangleMesh};

/// The Embree version the bindings were generated from, e.g. "3.13.5".
pub fn embree_version() -> &'static str {
    // The header's RTC_VERSION_STRING, as bindgen emits it (a NUL-terminated byte string).
    std::str::from_utf8(sys::RTC_VERSION_STRING)
        .unwrap_or("unknown")
        .trim_end_matches('\0')
}
