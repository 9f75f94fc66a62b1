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
    #[error("the pixels to compare are empty, outside the {0}x{1} image or weighted <= 0")]
    BadPixels(u32, u32),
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
    let w = test.width as usize;
    let pixels = (c.y0..c.y1)
        .flat_map(move |y| (c.x0..c.x1).map(move |x| (y as usize * w + x as usize, 1.0)));
    Ok(accumulate(test, reference, pixels))
}

/// Compares `test` against `reference` over a weighted set of pixels: every metric is the
/// weighted mean `sum_p w_p e_p / sum_p w_p` (per channel), the estimate of the whole image's
/// mean that a stratified sample of pixels gives when `w_p` is its stratum's area over the
/// sample's (see [`crate::sweep::Subset`]); `max_abs` is the largest over the set.
pub fn compare_weighted(
    test: &Image,
    reference: &Image,
    pixels: &[(usize, f64)],
) -> Result<ErrorMetrics, CompareError> {
    if (test.width, test.height) != (reference.width, reference.height) {
        return Err(CompareError::SizeMismatch(
            test.width,
            test.height,
            reference.width,
            reference.height,
        ));
    }
    let n = test.pixels.len();
    if pixels.is_empty() || pixels.iter().any(|&(i, w)| i >= n || !(w > 0.0)) {
        return Err(CompareError::BadPixels(test.width, test.height));
    }
    Ok(accumulate(test, reference, pixels.iter().copied()))
}

/// The metrics' weighted sums over `pixels` (index, weight), all in f64.
fn accumulate(
    test: &Image,
    reference: &Image,
    pixels: impl Iterator<Item = (usize, f64)>,
) -> ErrorMetrics {
    let (mut se, mut rel, mut ae, mut max, mut signed, mut sum_t, mut sum_r) =
        (0.0f64, 0.0, 0.0, 0.0f64, 0.0, 0.0, 0.0);
    let (mut n, mut weight) = (0u64, 0.0f64);
    for (i, wt) in pixels {
        let (t, r) = (test.pixels[i].as_dvec3(), reference.pixels[i].as_dvec3());
        for ch in 0..3 {
            let d = t[ch] - r[ch];
            se += wt * d * d;
            rel += wt * d * d / (r[ch] * r[ch] + 1e-2);
            ae += wt * d.abs();
            max = max.max(d.abs());
            signed += wt * d;
            sum_t += wt * t[ch];
            sum_r += wt * r[ch];
            n += 1;
            weight += wt;
        }
    }
    ErrorMetrics {
        rmse: (se / weight).sqrt(),
        relmse: rel / weight,
        mae: ae / weight,
        max_abs: max,
        mean_signed: signed / weight,
        relative_bias: if sum_r > 0.0 {
            sum_t / sum_r - 1.0
        } else {
            0.0
        },
        samples: n,
    }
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

    #[test]
    fn weighted_pixels_make_a_weighted_mean() {
        let mut a = Image::new(3, 1);
        let b = Image::new(3, 1);
        a.pixels = vec![Rgb::splat(1.0), Rgb::splat(2.0), Rgb::splat(4.0)];
        // Pixel 0 standing for three pixels and pixel 2 for one: mean |d| = (3 + 4) / 4.
        let e = compare_weighted(&a, &b, &[(0, 3.0), (2, 1.0)]).unwrap();
        assert!((e.mae - 1.75).abs() < 1e-12);
        assert!((e.rmse - ((3.0 + 16.0) / 4.0f64).sqrt()).abs() < 1e-12);
        assert_eq!((e.max_abs, e.samples), (4.0, 6));
        // Unit weights over every pixel are `compare` itself.
        let all: Vec<(usize, f64)> = (0..3).map(|i| (i, 1.0)).collect();
        assert_eq!(compare_weighted(&a, &b, &all), compare(&a, &b, None));
        assert!(compare_weighted(&a, &b, &[]).is_err());
        assert!(compare_weighted(&a, &b, &[(3, 1.0)]).is_err());
        assert!(compare_weighted(&a, &b, &[(0, 0.0)]).is_err());
        assert!(compare_weighted(&a, &b, &[(0, f64::NAN)]).is_err());
    }
}
