//! Reference-counted opaque handles: an `Arc<T>` whose raw pointer is the C handle.
//!
//! `Arc::into_raw` gives the pointer with a strong count of 1; `*_retain` increments and
//! `*_release` decrements that count atomically, and the value drops when it reaches 0. A NULL
//! handle is an error; a handle already released to zero cannot be detected (as with
//! Embree's and OSPRay's handles) and must not be used.

use std::sync::Arc;

use super::error::{ApiError, ApiResult, ErrorCode};

/// A new handle with a reference count of 1.
pub fn new_handle<T>(value: T) -> *mut T {
    Arc::into_raw(Arc::new(value)).cast_mut()
}

fn null_handle(what: &str) -> ApiError {
    ApiError::new(
        ErrorCode::InvalidHandle,
        format!("the {what} handle is NULL"),
    )
}

/// Borrows the value behind a handle for the duration of a call.
///
/// # Safety
/// A non-NULL `handle` came from [`new_handle`] with `T` and has a reference count above 0 for
/// `'a` (the caller holds a reference during the call).
pub unsafe fn borrow<'a, T>(handle: *const T, what: &str) -> ApiResult<&'a T> {
    if handle.is_null() {
        return Err(null_handle(what));
    }
    // SAFETY: a live `Arc<T>` allocation by the caller's contract.
    Ok(unsafe { &*handle })
}

/// `*_retain`: one more reference.
///
/// # Safety
/// As [`borrow`].
pub unsafe fn retain<T>(handle: *const T, what: &str) -> ApiResult {
    if handle.is_null() {
        return Err(null_handle(what));
    }
    // SAFETY: `handle` is an `Arc::into_raw` pointer with a count above 0 (caller's contract).
    unsafe { Arc::increment_strong_count(handle) };
    Ok(())
}

/// `*_release`: one reference less; the last one drops the value.
///
/// # Safety
/// As [`borrow`]; the caller gives up the reference it releases.
pub unsafe fn release<T>(handle: *const T, what: &str) -> ApiResult {
    if handle.is_null() {
        return Err(null_handle(what));
    }
    // SAFETY: `handle` is an `Arc::into_raw` pointer with a count above 0 (caller's contract),
    // and the caller no longer uses the reference it gives back.
    unsafe { Arc::decrement_strong_count(handle) };
    Ok(())
}

/// The current reference count (for tests; racy by nature when other threads retain).
///
/// # Safety
/// As [`borrow`].
pub unsafe fn ref_count<T>(handle: *const T) -> usize {
    // SAFETY: a live `Arc::into_raw` pointer (caller's contract); ManuallyDrop keeps the
    // count unchanged when the temporary `Arc` goes out of scope.
    let arc = std::mem::ManuallyDrop::new(unsafe { Arc::from_raw(handle) });
    Arc::strong_count(&arc)
}
