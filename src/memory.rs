//! Fallible allocation of the large buffers: photon arrays, trees, the disc hierarchy, images.
//!
//! Rust's `Vec::with_capacity`, `collect` and `vec![x; n]` abort the process when the
//! allocator says no ("memory allocation of N bytes failed", SIGABRT), which a host process
//! cannot survive. [`crate::plan::Plan::check_memory`] refuses what its estimate says cannot
//! fit; these helpers make a buffer that fails anyway (the estimate is wrong, or the host
//! allocated meanwhile) an [`AllocError`] naming the buffer and its size, which the CLI turns
//! into exit code 2 and the C API into `BEAMRAD_ERROR_OUT_OF_MEMORY`. Small and per-thread
//! allocations stay infallible: when those fail, nothing can report it.

/// A large buffer that could not be allocated.
/// Bytes as GiB, for messages.
pub fn gib(bytes: u64) -> f64 {
    bytes as f64 / (1u64 << 30) as f64
}

#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("cannot allocate {bytes} bytes ({:.2} GiB) for {what}", gib(*bytes))]
pub struct AllocError {
    /// What the buffer was for, e.g. "the volume photons' kD-tree nodes".
    pub what: &'static str,
    /// Its size in bytes (saturated at `u64::MAX` when the count overflows).
    pub bytes: u64,
}

fn error<T>(count: usize, what: &'static str) -> AllocError {
    AllocError {
        what,
        bytes: (count as u64).saturating_mul(std::mem::size_of::<T>() as u64),
    }
}

/// Reserves room for exactly `additional` more elements in `v`.
pub fn try_reserve_exact<T>(
    v: &mut Vec<T>,
    additional: usize,
    what: &'static str,
) -> Result<(), AllocError> {
    v.try_reserve_exact(additional)
        .map_err(|_| error::<T>(v.len().saturating_add(additional), what))
}

/// An empty `Vec` with room for exactly `capacity` elements.
pub fn try_with_capacity<T>(capacity: usize, what: &'static str) -> Result<Vec<T>, AllocError> {
    let mut v = Vec::new();
    try_reserve_exact(&mut v, capacity, what)?;
    Ok(v)
}

/// `vec![value; len]`, fallibly.
pub fn try_filled<T: Clone>(
    len: usize,
    value: T,
    what: &'static str,
) -> Result<Vec<T>, AllocError> {
    let mut v = try_with_capacity(len, what)?;
    v.resize(len, value);
    Ok(v)
}

/// `iter.collect::<Vec<_>>()` of an iterator that knows its length, fallibly: the buffer is
/// allocated once, at its final size.
pub fn try_collect<T>(
    iter: impl ExactSizeIterator<Item = T>,
    what: &'static str,
) -> Result<Vec<T>, AllocError> {
    let mut v = try_with_capacity(iter.len(), what)?;
    v.extend(iter);
    Ok(v)
}

/// `v.push(value)`, fallibly: a full buffer grows by doubling, as `push` does.
pub fn try_push<T>(v: &mut Vec<T>, value: T, what: &'static str) -> Result<(), AllocError> {
    if v.len() == v.capacity() {
        v.try_reserve(v.len().max(4))
            .map_err(|_| error::<T>(v.len().saturating_mul(2).max(4), what))?;
    }
    v.push(value);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_that_fit_are_made_at_their_final_size() {
        let v = try_collect((0..1000u32).map(|i| i * 2), "test").unwrap();
        assert_eq!((v.len(), v.capacity(), v[999]), (1000, 1000, 1998));
        assert_eq!(try_filled(3, 7u8, "test").unwrap(), vec![7, 7, 7]);
        let mut v = Vec::new();
        for i in 0..100 {
            try_push(&mut v, i, "test").unwrap();
        }
        assert_eq!(v, (0..100).collect::<Vec<_>>());
    }

    #[test]
    fn a_buffer_that_cannot_fit_is_an_error_with_its_size() {
        // 2^44 f32s = 64 TiB: beyond any machine this runs on (and beyond the overcommit
        // heuristic, which refuses a single mapping larger than RAM plus swap).
        let n = 1usize << 44;
        let e = try_with_capacity::<f32>(n, "the test's radii").unwrap_err();
        assert_eq!(
            e,
            AllocError {
                what: "the test's radii",
                bytes: 1 << 46
            }
        );
        assert_eq!(
            e.to_string(),
            "cannot allocate 70368744177664 bytes (65536.00 GiB) for the test's radii"
        );
        // A count whose byte size overflows is refused the same way, saturated.
        let e = try_filled(usize::MAX, 0u64, "overflow").unwrap_err();
        assert_eq!(e.bytes, u64::MAX);
        let mut v = vec![0u8; 4];
        assert!(try_reserve_exact(&mut v, usize::MAX, "more").is_err());
        assert_eq!(v.len(), 4);
    }
}
