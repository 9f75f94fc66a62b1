//! Portable float map writer. OpenImageIO 2.4's PNM plugin reads PFM but cannot write it (for
//! a `.pfm` path `ImageOutput::create` finds no writer, and the `pnm` writer emits 8-bit P6),
//! so beamrad writes PFM itself; reading still goes through OpenImageIO.

use std::fs::File;
use std::io::{self, BufWriter, Write};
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
