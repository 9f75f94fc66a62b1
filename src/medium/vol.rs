//! Mitsuba's `.vol` grid files (the `gridvolume` plugin's format, version 3): a 48-byte header
//! (`VOL`, version 3, encoding, `xres yres zres`, channels, bounding box as six f32) and the
//! values, little-endian, `data[((z * yres + y) * xres + x) * channels + c]`. Density grids
//! have one channel, albedo grids one (grey) or three (RGB); encodings 1 (f32) and 3 (u8, read
//! as `v / 255`) are read.
//!
//! Placement: the values are voxel centres, voxel `i` centred at `min + (i + 1/2) (max - min) /
//! res` (Mitsuba 3's convention; Mitsuba 0.6 puts the first and last samples on the box's
//! faces, half a voxel apart from this), so the box is exactly the medium's extent.

use std::path::Path;

use glam::DMat4;

use crate::math::Vec3;

use super::bricks::{box_transform, DensityGrid};

const HEADER: usize = 48;

/// Reads the `.vol` file at `path`: its grid per channel (one; or three when `rgb`) and the
/// transform of its box.
pub fn read_vol(path: &Path, rgb: bool) -> Result<(Vec<DensityGrid>, DMat4), String> {
    let bytes =
        std::fs::read(path).map_err(|e| format!("cannot read `{}`: {e}", path.display()))?;
    parse_vol(&bytes, rgb).map_err(|e| format!("`{}`: {e}", path.display()))
}

fn parse_vol(bytes: &[u8], rgb: bool) -> Result<(Vec<DensityGrid>, DMat4), String> {
    if bytes.len() < HEADER || &bytes[..3] != b"VOL" {
        return Err("not a Mitsuba .vol file (no `VOL` header)".into());
    }
    if bytes[3] != 3 {
        return Err(format!(
            "version {} of the .vol format; only version 3 is read",
            bytes[3]
        ));
    }
    let int = |at: usize| i32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"));
    let float = |at: usize| f32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"));
    let encoding = int(4);
    let res = [int(8), int(12), int(16)];
    let channels = int(20);
    let lo = Vec3::new(float(24), float(28), float(32));
    let hi = Vec3::new(float(36), float(40), float(44));
    if res.iter().any(|&r| r <= 0) {
        return Err(format!(
            "resolution {} x {} x {} is empty",
            res[0], res[1], res[2]
        ));
    }
    if !(channels == 1 || rgb && channels == 3) {
        return Err(if rgb {
            format!("{channels} channels per voxel: an albedo grid has one (grey) or three (RGB)")
        } else {
            format!(
                "{channels} channels per voxel: a density grid has one (colours go in sigma_a \
                 and sigma_s, or in an albedo grid)"
            )
        });
    }
    if !(lo.is_finite() && hi.is_finite() && lo.cmplt(hi).all()) {
        return Err(format!(
            "bounding box {lo} to {hi}: `min` must be below `max` on every axis"
        ));
    }
    let bytes_per_value = match encoding {
        1 => 4,
        3 => 1,
        2 => return Err("encoding 2 (float16) is not supported: store f32 (encoding 1)".into()),
        e => {
            return Err(format!(
                "encoding {e} is not a density encoding (1: f32, 3: u8)"
            ))
        }
    };
    let n = res.iter().map(|&r| r as u64).product::<u64>() * channels as u64;
    let expected = HEADER as u64 + n * bytes_per_value;
    if bytes.len() as u64 != expected {
        return Err(format!(
            "{} x {} x {} voxels need {expected} bytes, the file has {}",
            res[0],
            res[1],
            res[2],
            bytes.len()
        ));
    }
    let data = &bytes[HEADER..];
    let values: Vec<f32> = match encoding {
        1 => data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect(),
        _ => data.iter().map(|&b| b as f32 / 255.0).collect(),
    };
    let dims = res.map(|r| r as u32);
    let channels = channels as usize;
    let grids = (0..channels)
        .map(|c| {
            let plane: Vec<f32> = values.iter().skip(c).step_by(channels).copied().collect();
            DensityGrid::from_dense(dims, &plane).map_err(|e| {
                if channels == 1 {
                    e
                } else {
                    format!("channel {c}: {e}")
                }
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok((grids, box_transform(dims, lo, hi)))
}

/// A version-3, f32, one-channel `.vol` file of `values` (`[(z * ny + y) * nx + x]`) filling
/// the box `lo`..`hi`.
pub fn vol_bytes(dims: [u32; 3], values: &[f32], lo: Vec3, hi: Vec3) -> Vec<u8> {
    vol_bytes_channels(dims, 1, values, lo, hi)
}

/// [`vol_bytes`] with `channels` values per voxel (`values[voxel * channels + c]`).
pub fn vol_bytes_channels(
    dims: [u32; 3],
    channels: u32,
    values: &[f32],
    lo: Vec3,
    hi: Vec3,
) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER + 4 * values.len());
    out.extend_from_slice(b"VOL\x03");
    out.extend_from_slice(&1i32.to_le_bytes());
    for d in dims {
        out.extend_from_slice(&(d as i32).to_le_bytes());
    }
    out.extend_from_slice(&(channels as i32).to_le_bytes());
    for v in [lo.x, lo.y, lo.z, hi.x, hi.y, hi.z] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_what_it_writes_and_refuses_the_rest() {
        let values: Vec<f32> = (0..24).map(|i| i as f32).collect();
        let bytes = vol_bytes([2, 3, 4], &values, Vec3::ZERO, Vec3::new(2.0, 3.0, 4.0));
        let (grids, m) = parse_vol(&bytes, false).unwrap();
        let grid = &grids[0];
        assert_eq!(grid.dims(), [2, 3, 4]);
        assert_eq!(grid.max_density(), 23.0);
        // Voxel centre [1, 2, 3] at (1.5, 2.5, 3.5).
        let c = m.transform_point3(glam::DVec3::new(1.0, 2.0, 3.0));
        assert!((c - glam::DVec3::new(1.5, 2.5, 3.5)).length() < 1e-6);
        assert!(parse_vol(&bytes[..60], false).unwrap_err().contains("need"));
        let mut three = bytes.clone();
        three[20] = 3;
        assert!(parse_vol(&three, false).unwrap_err().contains("channels"));
        let mut negative = bytes.clone();
        negative[HEADER..HEADER + 4].copy_from_slice(&(-1.0f32).to_le_bytes());
        assert!(parse_vol(&negative, false)
            .unwrap_err()
            .contains("negative"));
        assert!(parse_vol(b"nope", false).unwrap_err().contains("VOL"));
    }

    #[test]
    fn splits_three_channels_into_one_grid_each() {
        // Voxel i holds (i, 10 + i, 20 + i).
        let values: Vec<f32> = (0..8)
            .flat_map(|i| [i as f32, 10.0 + i as f32, 20.0 + i as f32])
            .collect();
        let bytes = vol_bytes_channels([2, 2, 2], 3, &values, Vec3::ZERO, Vec3::ONE);
        let (grids, _) = parse_vol(&bytes, true).unwrap();
        let maxima: Vec<f32> = grids.iter().map(|g| g.max_density()).collect();
        assert_eq!(maxima, [7.0, 17.0, 27.0]);
        assert!(parse_vol(&bytes, false).unwrap_err().contains("3 channels"));
        let mut two = bytes.clone();
        two[20] = 2;
        assert!(parse_vol(&two, true)
            .unwrap_err()
            .contains("one (grey) or three"));
        let mut negative = bytes;
        negative[HEADER + 4..HEADER + 8].copy_from_slice(&(-1.0f32).to_le_bytes());
        assert!(parse_vol(&negative, true)
            .unwrap_err()
            .starts_with("channel 1: voxel [0, 0, 0]"));
    }
}
