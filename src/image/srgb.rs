//! The sRGB transfer function (IEC 61966-2-1), for 8-bit display images.

use crate::math::powf;

/// Encodes a linear value with the exact sRGB curve:
/// `12.92 x` for `x <= 0.0031308`, else `1.055 x^(1/2.4) - 0.055`.
/// Not clamped: 1 maps to 1, larger values exceed 1; the 8-bit writer clamps.
pub fn srgb_encode(linear: f32) -> f32 {
    let x = f64::from(linear);
    let encoded = if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * powf(x, 1.0 / 2.4) - 0.055
    };
    encoded as f32
}

/// Inverse of [`srgb_encode`]: `c / 12.92` for `c <= 0.04045`, else `((c + 0.055) / 1.055)^2.4`.
pub fn srgb_decode(encoded: f32) -> f32 {
    let c = f64::from(encoded);
    let linear = if c <= 0.040_45 {
        c / 12.92
    } else {
        powf((c + 0.055) / 1.055, 2.4)
    };
    linear as f32
}

/// Linear value to an 8-bit sRGB code: encode, clamp to [0, 1], round to nearest.
pub(super) fn srgb_quantize(linear: f32) -> u8 {
    // NaN never gets here (the writer refuses it); `as u8` would map it to 0 anyway.
    (srgb_encode(linear).clamp(0.0, 1.0) * 255.0).round() as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encode_at_known_values() {
        assert_eq!(srgb_encode(0.0), 0.0);
        assert!((srgb_encode(0.003_130_8) - 0.040_45).abs() < 1e-5);
        assert!(
            (srgb_encode(0.5) - 0.735_4).abs() < 1e-4,
            "{}",
            srgb_encode(0.5)
        );
        assert!((srgb_encode(1.0) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn curve_is_continuous_and_decode_inverts_it() {
        let below = srgb_encode(0.003_130_8);
        let above = srgb_encode(0.003_130_9);
        assert!((above - below).abs() < 1e-5);
        for i in 0..=1000 {
            let x = i as f32 / 1000.0;
            assert!((srgb_decode(srgb_encode(x)) - x).abs() < 1e-6, "{x}");
        }
    }

    #[test]
    fn quantize_clamps_and_rounds() {
        assert_eq!(srgb_quantize(-1.0), 0);
        assert_eq!(srgb_quantize(0.0), 0);
        assert_eq!(srgb_quantize(1.0), 255);
        assert_eq!(srgb_quantize(7.0), 255);
        assert_eq!(srgb_quantize(0.5), 188); // 0.7354 * 255 = 187.5 -> 188
    }
}
