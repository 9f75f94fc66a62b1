//! Floating-point environment of rendering threads.

/// Sets flush-to-zero and denormals-are-zero on the calling thread (MXCSR bits 15 and 6), as
/// Embree recommends for traversal speed; denormal radiance contributions are far below what
/// a pixel can show. A no-op on targets other than x86_64.
pub fn set_flush_denormals() {
    #[cfg(target_arch = "x86_64")]
    {
        // `_mm_setcsr` is deprecated because changing the FP environment behind the
        // compiler's back can change results of code it already constant-folded; FTZ/DAZ only
        // affect denormals, which is exactly the intent here.
        #[allow(deprecated)]
        use std::arch::x86_64::{_mm_getcsr, _mm_setcsr};
        const FTZ: u32 = 1 << 15;
        const DAZ: u32 = 1 << 6;
        // SAFETY: SSE is part of the x86_64 baseline; only the FTZ and DAZ bits change.
        #[allow(deprecated)]
        unsafe {
            _mm_setcsr(_mm_getcsr() | FTZ | DAZ)
        };
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn denormals_flush_to_zero_after_the_call() {
        std::thread::spawn(|| {
            super::set_flush_denormals();
            let tiny = std::hint::black_box(f32::MIN_POSITIVE);
            assert_eq!(std::hint::black_box(tiny / 4.0), 0.0);
        })
        .join()
        .unwrap();
    }
}
