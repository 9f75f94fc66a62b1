//! Image error metrics, as `../shared/cli.md` defines them for `beamrad compare`.
//!
//! Every channel of every pixel counts as one sample; sums are f64.

use serde::Serialize;

pub use crate::image::Crop;
use crate::image::Image;

/// Error of a test image against a reference.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ErrorMetrics {
    /// `sqrt(mean (t - r)^2)`.
    pub rmse: f64,
    /// `mean (t - r)^2 / (r^2 + 1e-2)`.
    pub relmse: f64,
    /// `mean |t - r|`.
    pub mae: f64,
    /// `max |t - r|`.
    pub max_abs: f64,
    /// `mean (t - r)`: the signed bias (useful over several seeds).
    pub mean_signed: f64,
    /// `mean t / mean r - 1` over the region (0 when the reference is black).
    pub relative_bias: f64,
    /// Samples (pixels x 3 channels) compared.
    pub samples: u64,
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum CompareError {
    #[error("images differ in size: {0}x{1} against {2}x{3}")]
    SizeMismatch(u32, u32, u32, u32),
    #[error("crop {0:?} is empty or outside the {1}x{2} image")]
    BadCrop(Crop, u32, u32),
}

/// Compares `test` against `reference`, optionally inside `crop`.
pub fn compare(
    test: &Image,
    reference: &Image,
    crop: Option<Crop>,
) -> Result<ErrorMetrics, CompareError> {
    if (test.width, test.height) != (reference.width, reference.height) {
        return Err(CompareError::SizeMismatch(
            test.width,
            test.height,
            reference.width,
            reference.height,
        ));
    }
    let c = crop.unwrap_or(Crop::full(test.width, test.height));
    if !c.fits(test.width, test.height) {
        return Err(CompareError::BadCrop(c, test.width, test.height));
    }
    let (mut se, mut rel, mut ae, mut max, mut signed, mut sum_t, mut sum_r) =
        (0.0f64, 0.0, 0.0, 0.0f64, 0.0, 0.0, 0.0);
    let mut n = 0u64;
    for y in c.y0..c.y1 {
        for x in c.x0..c.x1 {
            let i = (y * test.width + x) as usize;
            let (t, r) = (test.pixels[i].as_dvec3(), reference.pixels[i].as_dvec3());
            for ch in 0..3 {
                let d = t[ch] - r[ch];
                se += d * d;
                rel += d * d / (r[ch] * r[ch] + 1e-2);
                ae += d.abs();
                max = max.max(d.abs());
                signed += d;
                sum_t += t[ch];
                sum_r += r[ch];
                n += 1;
            }
        }
    }
    let nf = n as f64;
    Ok(ErrorMetrics {
        rmse: (se / nf).sqrt(),
        relmse: rel / nf,
        mae: ae / nf,
        max_abs: max,
        mean_signed: signed / nf,
        relative_bias: if sum_r > 0.0 {
            sum_t / sum_r - 1.0
        } else {
            0.0
        },
        samples: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Rgb;

    #[test]
    fn known_errors() {
        let mut a = Image::new(2, 1);
        let mut b = Image::new(2, 1);
        a.pixels = vec![Rgb::splat(1.0), Rgb::splat(0.0)];
        b.pixels = vec![Rgb::splat(0.5), Rgb::splat(0.0)];
        let e = compare(&a, &b, None).unwrap();
        assert!((e.rmse - (0.125f64).sqrt()).abs() < 1e-12);
        assert!((e.relmse - 0.5 * 0.25 / 0.26).abs() < 1e-12);
        assert!((e.mae - 0.25).abs() < 1e-12);
        assert_eq!(e.max_abs, 0.5);
        assert!((e.relative_bias - 1.0).abs() < 1e-12);
        let same = compare(&a, &a, None).unwrap();
        assert_eq!(
            (same.rmse, same.relmse, same.mae, same.max_abs),
            (0.0, 0.0, 0.0, 0.0)
        );
        let crop = compare(
            &a,
            &b,
            Some(Crop {
                x0: 1,
                y0: 0,
                x1: 2,
                y1: 1,
            }),
        )
        .unwrap();
        assert_eq!(crop.rmse, 0.0);
        assert!(compare(&a, &Image::new(1, 2), None).is_err());
        assert!(compare(
            &a,
            &b,
            Some(Crop {
                x0: 1,
                y0: 0,
                x1: 3,
                y1: 1
            })
        )
        .is_err());
    }
}
