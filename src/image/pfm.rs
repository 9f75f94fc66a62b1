//! Portable float maps, read and written here. OpenImageIO 2.4's PNM plugin reads PFM but
//! cannot write it (for a `.pfm` path `ImageOutput::create` finds no writer, and the `pnm`
//! writer emits 8-bit P6); and reading it here too means a render, a tile or an assembly
//! in PFM never loads OpenImageIO (see `super::oiio`).

use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::Path;

use crate::math::Rgb;

/// Writes a colour PFM: header `PF\n<w> <h>\n-1\n` (negative scale = little-endian), then rows
/// of little-endian f32 RGB from the BOTTOM row up, as the format requires.
pub(super) fn write_pfm(path: &Path, width: u32, height: u32, pixels: &[Rgb]) -> io::Result<()> {
    let mut out = BufWriter::new(File::create(path)?);
    write!(out, "PF\n{width} {height}\n-1\n")?;
    let width = width as usize;
    for row in pixels.chunks_exact(width).rev() {
        for p in row {
            for c in p.to_array() {
                out.write_all(&c.to_le_bytes())?;
            }
        }
    }
    out.into_inner()
        .map_err(io::IntoInnerError::into_error)?
        .sync_all()
}

/// Reads a PFM as `(width, height, interleaved RGB floats from the top row)`: `PF` (colour)
/// or `Pf` (grey, replicated), the scale's sign giving the byte order (negative:
/// little-endian); the values are returned as stored (the scale's magnitude is not applied,
/// as OpenImageIO does not). `Err` is the reason a file is not a whole PFM.
pub(super) fn read_pfm(path: &Path) -> Result<(u32, u32, Vec<f32>), String> {
    let mut input = BufReader::new(File::open(path).map_err(|e| e.to_string())?);
    let mut token = || -> Result<String, String> {
        let mut t = Vec::new();
        for b in input.by_ref().bytes() {
            match b.map_err(|e| e.to_string())? {
                c if c.is_ascii_whitespace() && t.is_empty() => {}
                c if c.is_ascii_whitespace() => break,
                c if t.len() < 32 => t.push(c),
                _ => return Err("not a PFM header".into()),
            }
        }
        Ok(String::from_utf8_lossy(&t).into_owned())
    };
    let channels = match token()?.as_str() {
        "PF" => 3,
        "Pf" => 1,
        other => return Err(format!("not a PFM file (magic {other:?})")),
    };
    let number = |t: String, what: &str| -> Result<u32, String> {
        t.parse()
            .ok()
            .filter(|&n| n > 0)
            .ok_or_else(|| format!("PFM {what} {t:?} is not a positive integer"))
    };
    let width = number(token()?, "width")?;
    let height = number(token()?, "height")?;
    let scale: f32 = token()?
        .parse()
        .map_err(|_| "PFM scale is not a number".to_string())?;
    let little = scale < 0.0;
    let row = width as usize * channels;
    let count = row
        .checked_mul(height as usize)
        .filter(|n| n.checked_mul(4).is_some())
        .ok_or_else(|| format!("PFM of {width}x{height} is too large"))?;
    let mut bytes = Vec::new();
    bytes
        .try_reserve_exact(count * 4)
        .map_err(|_| format!("PFM of {width}x{height} does not fit in memory"))?;
    input
        .take(count as u64 * 4)
        .read_to_end(&mut bytes)
        .map_err(|e| e.to_string())?;
    if bytes.len() < count * 4 {
        return Err(format!(
            "truncated PFM: {} of its {} bytes of pixels",
            bytes.len(),
            count * 4
        ));
    }
    let value = |b: &[u8]| {
        let b = [b[0], b[1], b[2], b[3]];
        if little {
            f32::from_le_bytes(b)
        } else {
            f32::from_be_bytes(b)
        }
    };
    let mut rgb = Vec::new();
    rgb.try_reserve_exact(width as usize * height as usize * 3)
        .map_err(|_| format!("PFM of {width}x{height} does not fit in memory"))?;
    // Rows are stored from the bottom up.
    for stored in bytes.chunks_exact(row * 4).rev() {
        for px in stored.chunks_exact(channels * 4) {
            match channels {
                3 => rgb.extend(px.chunks_exact(4).map(value)),
                _ => rgb.extend([value(px); 3]),
            }
        }
    }
    Ok((width, height, rgb))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pfm_round_trips_and_reads_big_endian_grey_and_refuses_truncation() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.pfm");
        let pixels: Vec<Rgb> = (0..6)
            .map(|i| Rgb::new(i as f32, 0.5, -1.0 / (i + 1) as f32))
            .collect();
        write_pfm(&p, 3, 2, &pixels).unwrap();
        let (w, h, rgb) = read_pfm(&p).unwrap();
        assert_eq!((w, h), (3, 2));
        let want: Vec<f32> = pixels.iter().flat_map(|p| p.to_array()).collect();
        assert_eq!(rgb, want);
        // Grey, big-endian (positive scale), two rows: the bottom row comes first in the file.
        let mut grey = b"Pf\n1 2\n1.0\n".to_vec();
        grey.extend(2.0f32.to_be_bytes());
        grey.extend(3.0f32.to_be_bytes());
        std::fs::write(&p, &grey).unwrap();
        assert_eq!(
            read_pfm(&p).unwrap(),
            (1, 2, vec![3.0, 3.0, 3.0, 2.0, 2.0, 2.0])
        );
        std::fs::write(&p, &grey[..grey.len() - 1]).unwrap();
        assert!(read_pfm(&p).unwrap_err().contains("truncated"));
        std::fs::write(&p, b"P6\n1 1\n255\n000").unwrap();
        assert!(read_pfm(&p).unwrap_err().contains("not a PFM"));
    }
}
