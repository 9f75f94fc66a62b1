//! The Embree device: an owned, reference-counted `RTCDevice` with an error log.

use std::ffi::{c_char, c_void, CStr};
use std::ptr;
use std::sync::{Arc, Mutex};

use super::error::{EmbreeError, ErrorCode};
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
/// configuration string by [`Device::new`].
pub const CONFIG_VAR: &str = "BEAMRAD_EMBREE_CONFIG";

/// An Embree device (`RTCDevice`). Cloning retains the same device (`rtcRetainDevice`);
/// dropping the last clone releases it. Scenes hold a clone, so a device outlives its scenes.
pub struct Device {
    raw: sys::RTCDevice,
    log: Arc<ErrorLog>,
}

// SAFETY: Embree's device API is thread-safe (`rtcNewScene`, `rtcNewGeometry`, retain/release
// may be called concurrently); the error log is behind a Mutex.
unsafe impl Send for Device {}
// SAFETY: as above; `&Device` only allows thread-safe Embree calls.
unsafe impl Sync for Device {}

impl Device {
    /// Creates a device with Embree's default configuration, or the configuration string in
    /// the environment variable [`CONFIG_VAR`] when it is set (e.g. `threads=4`), and installs
    /// the error callback (once, here).
    pub fn new() -> Result<Device, EmbreeError> {
        match std::env::var(CONFIG_VAR) {
            Ok(config) => Device::with_config(&config),
            Err(_) => Device::create(None),
        }
    }

    /// Creates a device with an Embree configuration string (`"threads=4,verbose=1"`); a
    /// string Embree refuses (`"threads=abc"`) is a [`EmbreeError::DeviceCreation`].
    pub fn with_config(config: &str) -> Result<Device, EmbreeError> {
        let c = std::ffi::CString::new(config).map_err(|_| EmbreeError::DeviceCreation {
            code: ErrorCode::InvalidArgument,
            message: format!("the configuration {config:?} contains a NUL byte"),
        })?;
        Device::create(Some(&c))
    }

    fn create(config: Option<&std::ffi::CStr>) -> Result<Device, EmbreeError> {
        // SAFETY: a null config string asks for the default configuration; otherwise a
        // NUL-terminated string that outlives the call.
        let raw = unsafe { sys::rtcNewDevice(config.map_or(ptr::null(), |c| c.as_ptr())) };
        if raw.is_null() {
            // SAFETY: with a null device Embree reports the thread-local creation error.
            let code = unsafe { sys::rtcGetDeviceError(ptr::null_mut()) };
            return Err(EmbreeError::DeviceCreation {
                code: ErrorCode::from_raw(code).unwrap_or(ErrorCode::Unknown),
                message: match config {
                    Some(c) => format!(
                        "rtcNewDevice refused the configuration {:?} (from {CONFIG_VAR} or \
                         the caller)",
                        c.to_string_lossy()
                    ),
                    None => String::from("rtcNewDevice returned null"),
                },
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
        Ok(Device { raw, log })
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
        f.debug_struct("Device").finish_non_exhaustive()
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
