//! Elementary functions (exp, log, pow, trigonometry) with the same bits on every CPU.
//!
//! Rust's `f32::exp`, `f64::ln`, `powf`, `sin` and the rest call the system's libm, and
//! glibc's picks an implementation when the program starts: FMA/AVX2 variants where the CPU
//! has them, SSE2 code elsewhere, which round differently in rare cases (measured on glibc
//! 2.36: 3631 of 5 million `exp` results, 3385 `pow`, 3372 `sin`, 132 `log` and 3 `cosf`
//! differ between the two; see docs/determinism.md). One photon path that takes another turn
//! changes its neighbours' adaptive radii, so such a difference is visible in the image.
//! These functions are the pure-Rust `libm` crate's (a port of musl's), whose only run-time
//! choice is between a hardware and a software fused multiply-add, both exact. They are
//! generic over f32 and f64, so `exp(x)` reads like the method it replaces; clippy's
//! `disallowed-methods` (clippy.toml) keeps the std methods out of the crate.
//!
//! The beam estimate's per-disc transmittance does not come through here: it has its own
//! branch-free `exp` ([`crate::estimate::beam::transmittance_f32`]), plain arithmetic and just
//! as deterministic.

/// The floating-point types the functions of this module take.
pub trait Real: Copy + private::Sealed {
    #[doc(hidden)]
    fn exp(self) -> Self;
    #[doc(hidden)]
    fn exp2(self) -> Self;
    #[doc(hidden)]
    fn ln(self) -> Self;
    #[doc(hidden)]
    fn log2(self) -> Self;
    #[doc(hidden)]
    fn log10(self) -> Self;
    #[doc(hidden)]
    fn powf(self, e: Self) -> Self;
    #[doc(hidden)]
    fn cbrt(self) -> Self;
    #[doc(hidden)]
    fn hypot(self, y: Self) -> Self;
    #[doc(hidden)]
    fn sin(self) -> Self;
    #[doc(hidden)]
    fn cos(self) -> Self;
    #[doc(hidden)]
    fn sin_cos(self) -> (Self, Self);
    #[doc(hidden)]
    fn tan(self) -> Self;
    #[doc(hidden)]
    fn acos(self) -> Self;
    #[doc(hidden)]
    fn asin(self) -> Self;
    #[doc(hidden)]
    fn atan(self) -> Self;
    #[doc(hidden)]
    fn atan2(self, x: Self) -> Self;
}

mod private {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for f64 {}
}

macro_rules! real {
    ($t:ty, $exp:ident, $exp2:ident, $ln:ident, $log2:ident, $log10:ident, $pow:ident,
     $cbrt:ident, $hypot:ident, $sin:ident, $cos:ident, $sincos:ident, $tan:ident,
     $acos:ident, $asin:ident, $atan:ident, $atan2:ident) => {
        impl Real for $t {
            #[inline]
            fn exp(self) -> $t {
                libm::$exp(self)
            }
            #[inline]
            fn exp2(self) -> $t {
                libm::$exp2(self)
            }
            #[inline]
            fn ln(self) -> $t {
                libm::$ln(self)
            }
            #[inline]
            fn log2(self) -> $t {
                libm::$log2(self)
            }
            #[inline]
            fn log10(self) -> $t {
                libm::$log10(self)
            }
            #[inline]
            fn powf(self, e: $t) -> $t {
                libm::$pow(self, e)
            }
            #[inline]
            fn cbrt(self) -> $t {
                libm::$cbrt(self)
            }
            #[inline]
            fn hypot(self, y: $t) -> $t {
                libm::$hypot(self, y)
            }
            #[inline]
            fn sin(self) -> $t {
                libm::$sin(self)
            }
            #[inline]
            fn cos(self) -> $t {
                libm::$cos(self)
            }
            #[inline]
            fn sin_cos(self) -> ($t, $t) {
                libm::$sincos(self)
            }
            #[inline]
            fn tan(self) -> $t {
                libm::$tan(self)
            }
            #[inline]
            fn acos(self) -> $t {
                libm::$acos(self)
            }
            #[inline]
            fn asin(self) -> $t {
                libm::$asin(self)
            }
            #[inline]
            fn atan(self) -> $t {
                libm::$atan(self)
            }
            #[inline]
            fn atan2(self, x: $t) -> $t {
                libm::$atan2(self, x)
            }
        }
    };
}

real!(
    f32, expf, exp2f, logf, log2f, log10f, powf, cbrtf, hypotf, sinf, cosf, sincosf, tanf, acosf,
    asinf, atanf, atan2f
);
real!(
    f64, exp, exp2, log, log2, log10, pow, cbrt, hypot, sin, cos, sincos, tan, acos, asin, atan,
    atan2
);

/// `e^x`.
#[inline]
pub fn exp<T: Real>(x: T) -> T {
    x.exp()
}

/// `2^x`.
#[inline]
pub fn exp2<T: Real>(x: T) -> T {
    x.exp2()
}

/// The natural logarithm.
#[inline]
pub fn ln<T: Real>(x: T) -> T {
    x.ln()
}

/// The base-2 logarithm.
#[inline]
pub fn log2<T: Real>(x: T) -> T {
    x.log2()
}

/// The base-10 logarithm.
#[inline]
pub fn log10<T: Real>(x: T) -> T {
    x.log10()
}

/// `x^e` (`powi` for integer exponents is compiler-rt's repeated multiplication, already the
/// same everywhere).
#[inline]
pub fn powf<T: Real>(x: T, e: T) -> T {
    x.powf(e)
}

/// The cube root.
#[inline]
pub fn cbrt<T: Real>(x: T) -> T {
    x.cbrt()
}

/// `sqrt(x^2 + y^2)` without overflow or underflow in between.
#[inline]
pub fn hypot<T: Real>(x: T, y: T) -> T {
    x.hypot(y)
}

/// The sine (radians).
#[inline]
pub fn sin<T: Real>(x: T) -> T {
    x.sin()
}

/// The cosine (radians).
#[inline]
pub fn cos<T: Real>(x: T) -> T {
    x.cos()
}

/// `(sin x, cos x)`.
#[inline]
pub fn sin_cos<T: Real>(x: T) -> (T, T) {
    x.sin_cos()
}

/// The tangent (radians).
#[inline]
pub fn tan<T: Real>(x: T) -> T {
    x.tan()
}

/// The arc cosine, in `[0, pi]` (NaN outside `[-1, 1]`).
#[inline]
pub fn acos<T: Real>(x: T) -> T {
    x.acos()
}

/// The arc sine, in `[-pi/2, pi/2]` (NaN outside `[-1, 1]`).
#[inline]
pub fn asin<T: Real>(x: T) -> T {
    x.asin()
}

/// The arc tangent, in `[-pi/2, pi/2]`.
#[inline]
pub fn atan<T: Real>(x: T) -> T {
    x.atan()
}

/// The angle of `(x, y)`, in `[-pi, pi]`.
#[inline]
pub fn atan2<T: Real>(y: T, x: T) -> T {
    y.atan2(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The libm crate's results are within an ulp or two of the correctly rounded value (f64
    /// reference for f32; spot values for f64), so swapping it in moved no answer.
    #[test]
    #[allow(clippy::disallowed_methods)] // the system's libm is the independent reference
    fn agrees_with_exact_values() {
        for i in -200..=200 {
            let x = i as f32 * 0.173;
            let e = (x as f64).exp() as f32;
            assert!((exp(x) - e).abs() <= 2.0 * f32::EPSILON * e, "exp({x})");
            let y = 1.0 + x.abs() * 3.0;
            let l = (y as f64).ln() as f32;
            assert!((ln(y) - l).abs() <= 2.0 * f32::EPSILON * l.abs(), "ln({y})");
            let (s, c) = sin_cos(x);
            assert!((s - (x as f64).sin() as f32).abs() <= 2.0 * f32::EPSILON);
            assert!((c - (x as f64).cos() as f32).abs() <= 2.0 * f32::EPSILON);
            assert_eq!((s, c), (sin(x), cos(x)));
        }
        assert_eq!(exp(0.0f64), 1.0);
        assert_eq!(exp2(-48.0f64), 2f64.powi(-48));
        assert_eq!(ln(1.0f32), 0.0);
        assert_eq!(log2(1024.0f64), 10.0);
        assert_eq!(log10(1e-3f64), -3.0);
        assert_eq!(powf(2.0f32, 10.0), 1024.0);
        assert_eq!(cbrt(27.0f64), 3.0);
        assert_eq!(hypot(3.0f32, 4.0), 5.0);
        assert_eq!(hypot(3e300f64, 4e300), 5e300);
        assert!((tan(std::f64::consts::FRAC_PI_4) - 1.0).abs() < 1e-15);
        assert!((acos(-1.0f64) - std::f64::consts::PI).abs() < 1e-15);
        assert!((asin(1.0f32) - std::f32::consts::FRAC_PI_2).abs() < 1e-7);
        assert!((4.0 * atan(1.0f64) - std::f64::consts::PI).abs() < 1e-15);
        assert!((atan2(1.0f64, -1.0) - 0.75 * std::f64::consts::PI).abs() < 1e-15);
        assert!(acos(1.5f32).is_nan() && ln(-1.0f64).is_nan());
    }
}
