//! The Embree device: an owned, reference-counted `RTCDevice` with an error log.

use std::ffi::{c_char, c_void, CStr};
use std::ptr;
use std::sync::{Arc, Mutex};

use super::error::{EmbreeError, ErrorCode};
use super::kernels::Kernels;
use super::sys;

/// The last message Embree gave the device's error callback. Shared (Arc) by all clones of one
/// device; its address is the callback's `userPtr`, so it lives as long as any clone.
#[derive(Default)]
struct ErrorLog {
    last: Mutex<Option<(sys::RTCError, String)>>,
}

impl ErrorLog {
    fn take(&self) -> Option<(sys::RTCError, String)> {
        // A poisoned lock only means a panic elsewhere while holding it; the data is still a
        // plain Option, so keep using it.
        self.last.lock().unwrap_or_else(|e| e.into_inner()).take()
    }
}

/// Embree's error callback. Runs on the thread of the failing API call; must never unwind into
/// Embree, hence the `catch_unwind` around the (allocating) body.
unsafe extern "C" fn record_error(user: *mut c_void, code: sys::RTCError, message: *const c_char) {
    let _ = std::panic::catch_unwind(|| {
        if user.is_null() {
            return;
        }
        // SAFETY: `user` is the `Arc<ErrorLog>` pointer installed in `Device::new`; the device
        // clones keep that Arc alive for as long as Embree can call back through the device.
        let log = unsafe { &*(user as *const ErrorLog) };
        let text = if message.is_null() {
            String::from("(no message)")
        } else {
            // SAFETY: Embree passes a NUL-terminated string valid for the call.
            unsafe { CStr::from_ptr(message) }
                .to_string_lossy()
                .into_owned()
        };
        *log.last.lock().unwrap_or_else(|e| e.into_inner()) = Some((code, text));
    });
}

/// The environment variable whose value, when set, is passed to `rtcNewDevice` as the Embree
/// configuration string by [`Device::new`] (with [`PINNED_KERNELS`] added unless it names
/// the kernels itself).
pub const CONFIG_VAR: &str = "BEAMRAD_EMBREE_CONFIG";

/// The widest kernels every device runs unless its configuration names others (`isa=` or
/// `max_isa=`): AVX, the widest without fused multiply-adds, so that an image has the same
/// bits on every machine (docs/determinism.md). A CPU without AVX runs the SSE4.2 or SSE2
/// kernels, which gave the same hits as AVX on every ray measured (rays aimed at edges and
/// vertices included); AVX2's and AVX-512's fused multiply-adds decide rays that pass
/// within rounding of a silhouette or a vertex differently, and were not faster here
/// (docs/determinism.md has the measurements).
pub const PINNED_KERNELS: Kernels = Kernels::Avx;

/// `config` as the device is created with: `max_isa=avx` ([`PINNED_KERNELS`]) added unless
/// an `isa=` or `max_isa=` entry already chooses the kernels. (`max_isa`, not `isa`: Embree
/// refuses an `isa` the CPU lacks, and caps at a `max_isa`, so a CPU without AVX runs the
/// SSE4.2 or SSE2 kernels, which give the same hits.)
pub fn effective_config(config: &str) -> String {
    if Kernels::is_chosen_by(config) {
        return config.to_string();
    }
    let pin = format!("max_isa={}", PINNED_KERNELS.name());
    if config.trim().is_empty() {
        pin
    } else {
        format!("{config},{pin}")
    }
}

/// The kernels [`Device::new`] runs on this machine: [`Kernels::for_config`] of the
/// [`effective_config`] of [`CONFIG_VAR`], without creating a device.
pub fn environment_kernels() -> Kernels {
    let config = std::env::var(CONFIG_VAR).unwrap_or_default();
    Kernels::for_config(Some(&effective_config(&config)))
}

/// An Embree device (`RTCDevice`). Cloning retains the same device (`rtcRetainDevice`);
/// dropping the last clone releases it. Scenes hold a clone, so a device outlives its scenes.
pub struct Device {
    raw: sys::RTCDevice,
    log: Arc<ErrorLog>,
    kernels: Kernels,
}

// SAFETY: Embree's device API is thread-safe (`rtcNewScene`, `rtcNewGeometry`, retain/release
// may be called concurrently); the error log is behind a Mutex.
unsafe impl Send for Device {}
// SAFETY: as above; `&Device` only allows thread-safe Embree calls.
unsafe impl Sync for Device {}

impl Device {
    /// Creates a device with the configuration string in the environment variable
    /// [`CONFIG_VAR`] when it is set (e.g. `threads=4`), see [`Device::with_config`].
    pub fn new() -> Result<Device, EmbreeError> {
        Device::with_config(&std::env::var(CONFIG_VAR).unwrap_or_default())
    }

    /// Creates a device with an Embree configuration string (`"threads=4,verbose=1"`, or `""`)
    /// and [`PINNED_KERNELS`] unless it names the kernels ([`effective_config`]), and
    /// installs the error callback (once, here). A string Embree refuses (`"threads=abc"`) is
    /// a [`EmbreeError::DeviceCreation`].
    pub fn with_config(config: &str) -> Result<Device, EmbreeError> {
        let config = effective_config(config);
        let c =
            std::ffi::CString::new(config.as_str()).map_err(|_| EmbreeError::DeviceCreation {
                code: ErrorCode::InvalidArgument,
                message: format!("the configuration {config:?} contains a NUL byte"),
            })?;
        Device::create(&c)
    }

    fn create(config: &std::ffi::CStr) -> Result<Device, EmbreeError> {
        // SAFETY: a NUL-terminated string that outlives the call.
        let raw = unsafe { sys::rtcNewDevice(config.as_ptr()) };
        if raw.is_null() {
            // SAFETY: with a null device Embree reports the thread-local creation error.
            let code = unsafe { sys::rtcGetDeviceError(ptr::null_mut()) };
            return Err(EmbreeError::DeviceCreation {
                code: ErrorCode::from_raw(code).unwrap_or(ErrorCode::Unknown),
                message: format!(
                    "rtcNewDevice refused the configuration {:?} (from {CONFIG_VAR} or the \
                     caller)",
                    config.to_string_lossy()
                ),
            });
        }
        let log = Arc::new(ErrorLog::default());
        // SAFETY: `raw` is a live device; the callback never unwinds, and the Arc'd log it
        // points at outlives every call made through this device (see `Drop`).
        unsafe {
            sys::rtcSetDeviceErrorFunction(
                raw,
                Some(record_error),
                Arc::as_ptr(&log) as *mut c_void,
            )
        };
        let kernels = Kernels::for_config(config.to_str().ok());
        Ok(Device { raw, log, kernels })
    }

    /// The instruction set of the kernels Embree runs for this device (see [`Kernels`]).
    pub fn kernels(&self) -> Kernels {
        self.kernels
    }

    /// The raw handle, for the other files of this module.
    pub(super) fn raw(&self) -> sys::RTCDevice {
        self.raw
    }

    /// Turns the device's pending error (if any) into an `EmbreeError` for `operation`.
    /// `rtcGetDeviceError` is per thread in Embree, so the code is this thread's; the message
    /// is the last one the callback saw on any thread, which is the same one unless two threads
    /// fail at once.
    pub(super) fn check(&self, operation: &'static str) -> Result<(), EmbreeError> {
        // SAFETY: `self.raw` is a live device.
        let code = unsafe { sys::rtcGetDeviceError(self.raw) };
        let logged = self.log.take();
        match ErrorCode::from_raw(code) {
            None => Ok(()),
            Some(code) => Err(EmbreeError::Call {
                operation,
                code,
                message: logged.map_or_else(|| String::from("(no message)"), |(_, m)| m),
            }),
        }
    }

    /// `check`, and then a null test on what an `rtcNew*` call returned.
    pub(super) fn check_new<T>(
        &self,
        operation: &'static str,
        handle: *mut T,
    ) -> Result<(), EmbreeError> {
        self.check(operation)?;
        if handle.is_null() {
            return Err(EmbreeError::Null { operation });
        }
        Ok(())
    }
}

impl Clone for Device {
    fn clone(&self) -> Device {
        // SAFETY: `self.raw` is live; each clone owns one reference, released in its `Drop`.
        unsafe { sys::rtcRetainDevice(self.raw) };
        Device {
            raw: self.raw,
            log: Arc::clone(&self.log),
            kernels: self.kernels,
        }
    }
}

impl Drop for Device {
    fn drop(&mut self) {
        if Arc::strong_count(&self.log) == 1 {
            // The last Rust handle: nothing can call Embree through this device any more, but
            // detach the callback anyway so Embree never sees a dangling `userPtr`.
            // SAFETY: `self.raw` is live until the release below.
            unsafe { sys::rtcSetDeviceErrorFunction(self.raw, None, ptr::null_mut()) };
        }
        // SAFETY: releases the reference this value owns (from `rtcNewDevice` or `clone`).
        unsafe { sys::rtcReleaseDevice(self.raw) };
    }
}

impl std::fmt::Debug for Device {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Device")
            .field("kernels", &self.kernels)
            .finish_non_exhaustive()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn device_clones_and_drops_in_any_order() {
        let a = Device::new().unwrap();
        let b = a.clone();
        drop(a);
        assert!(b.check("nothing").is_ok());
        let c = b.clone();
        drop(b);
        drop(c);
    }

    #[test]
    fn devices_pin_avx_unless_the_configuration_chooses() {
        assert_eq!(effective_config(""), "max_isa=avx");
        assert_eq!(effective_config("threads=2"), "threads=2,max_isa=avx");
        assert_eq!(
            effective_config("threads=2, isa = avx2"),
            "threads=2, isa = avx2"
        );
        assert_eq!(effective_config("max_isa=avx"), "max_isa=avx");
        let best = Kernels::for_config(None);
        let pinned = PINNED_KERNELS.min(best);
        assert_eq!(Device::with_config("").unwrap().kernels(), pinned);
        assert_eq!(Device::with_config("threads=1").unwrap().kernels(), pinned);
        assert_eq!(
            Device::with_config("isa=sse2").unwrap().kernels(),
            Kernels::Sse2
        );
        assert_eq!(
            Device::with_config("max_isa=avx512").unwrap().kernels(),
            best
        );
    }

    #[test]
    fn errors_reach_the_callback() {
        let device = Device::new().unwrap();
        // An invalid geometry type makes Embree report RTC_ERROR_INVALID_ARGUMENT.
        // SAFETY: the device is live; Embree validates the type and returns null.
        let geometry = unsafe { sys::rtcNewGeometry(device.raw(), 12345) };
        let err = device.check_new("rtcNewGeometry", geometry).unwrap_err();
        match err {
            EmbreeError::Call { code, message, .. } => {
                assert_ne!(code, ErrorCode::Cancelled);
                assert!(!message.is_empty());
            }
            other => panic!("unexpected {other:?}"),
        }
        // The error was consumed.
        assert!(device.check("again").is_ok());
    }
}
