//! Reading (and, for tests and the shipped plume, writing) OpenVDB float grids through the C++
//! shim in `ffi/vdb_shim.{h,cpp}`. The only `unsafe` in `medium/`.
//!
//! Errors come back as the shim's message text; the scene parser attaches the file and key.

use std::ffi::{c_char, c_int, CStr, CString};
use std::path::Path;
use std::ptr;

use glam::{DMat4, IVec3};

use super::bricks::{DensityGrid, BRICK_VOXELS};

/// Opaque `BeamradVdbGrid` from the shim.
#[repr(C)]
struct RawGrid {
    _private: [u8; 0],
}

const OK: c_int = 0;
const ERR_LEN: usize = 1024;

extern "C" {
    fn beamrad_vdb_open(
        path: *const c_char,
        grid_name: *const c_char,
        out: *mut *mut RawGrid,
        leaf_count: *mut usize,
        active_min: *mut i32,
        active_max: *mut i32,
        index_to_world: *mut f64,
        background: *mut f32,
        err: *mut c_char,
        err_len: usize,
    ) -> c_int;
    fn beamrad_vdb_leaf(
        grid: *const RawGrid,
        index: usize,
        origin: *mut i32,
        values: *mut f32,
        err: *mut c_char,
        err_len: usize,
    ) -> c_int;
    fn beamrad_vdb_release(grid: *mut RawGrid);
    fn beamrad_vdb_write_dense(
        path: *const c_char,
        grid_name: *const c_char,
        value_type: c_int,
        nx: u32,
        ny: u32,
        nz: u32,
        values: *const f32,
        index_to_world: *const f64,
        err: *mut c_char,
        err_len: usize,
    ) -> c_int;
    fn beamrad_vdb_version(buf: *mut c_char, buf_len: usize) -> c_int;
}

fn message(buf: &[u8; ERR_LEN], status: c_int) -> String {
    let text = CStr::from_bytes_until_nul(buf)
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    if text.is_empty() {
        format!("OpenVDB shim failed with status {status}")
    } else {
        text
    }
}

fn c_string(s: &str, what: &str) -> Result<CString, String> {
    CString::new(s).map_err(|_| format!("the {what} contains a NUL byte"))
}

fn c_path(path: &Path) -> Result<CString, String> {
    let s = path
        .to_str()
        .ok_or_else(|| format!("`{}` is not valid UTF-8", path.display()))?;
    c_string(s, "path")
}

/// An open grid; released in `Drop`.
struct Handle(*mut RawGrid);

impl Drop for Handle {
    fn drop(&mut self) {
        // SAFETY: the pointer came from a successful `beamrad_vdb_open` and is released once.
        unsafe { beamrad_vdb_release(self.0) };
    }
}

/// Reads float grid `grid_name` of the `.vdb` file at `path`: its voxels (sparse, from the
/// tree's leaves) and its index-to-world transform (column vectors, voxel centres at integer
/// index coordinates).
pub fn read_float_grid(path: &Path, grid_name: &str) -> Result<(DensityGrid, DMat4), String> {
    let c_path = c_path(path)?;
    let c_name = c_string(grid_name, "grid name")?;
    let mut raw = ptr::null_mut();
    let mut leaves = 0usize;
    let (mut active_min, mut active_max) = ([0i32; 3], [0i32; 3]);
    let mut matrix = [0.0f64; 16];
    let mut background = 0.0f32;
    let mut err = [0u8; ERR_LEN];
    // SAFETY: both strings are NUL-terminated and outlive the call; the out-pointers are valid
    // locals (`matrix` holds 16 doubles, the active box 3 ints each); `err` is a writable ERR_LEN-byte buffer. The shim
    // catches every C++ exception; on success it hands us ownership of `raw`.
    let status = unsafe {
        beamrad_vdb_open(
            c_path.as_ptr(),
            c_name.as_ptr(),
            &mut raw,
            &mut leaves,
            active_min.as_mut_ptr(),
            active_max.as_mut_ptr(),
            matrix.as_mut_ptr(),
            &mut background,
            err.as_mut_ptr().cast(),
            ERR_LEN,
        )
    };
    if status != OK || raw.is_null() {
        return Err(message(&err, status));
    }
    let handle = Handle(raw);
    let grid = DensityGrid::from_leaves(
        leaves,
        |i, values: &mut [f32; BRICK_VOXELS]| {
            let mut origin = [0i32; 3];
            let mut err = [0u8; ERR_LEN];
            // SAFETY: `handle.0` is live; `i < leaves`; `origin` holds 3 ints and `values`
            // 512 floats; `err` is a writable ERR_LEN-byte buffer.
            let status = unsafe {
                beamrad_vdb_leaf(
                    handle.0,
                    i,
                    origin.as_mut_ptr(),
                    values.as_mut_ptr(),
                    err.as_mut_ptr().cast(),
                    ERR_LEN,
                )
            };
            if status != OK {
                return Err(message(&err, status));
            }
            Ok(IVec3::from_array(origin))
        },
        background,
        (IVec3::from_array(active_min), IVec3::from_array(active_max)),
    )
    .map_err(|e| format!("grid \"{grid_name}\": {e}"))?;
    Ok((grid, DMat4::from_cols_array(&matrix).transpose()))
}

/// What [`write_dense`] stores each value as: float, or (to test the refusals) int32 or vec3.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WriteType {
    Float = 0,
    Int32 = 1,
    Vec3 = 2,
}

/// Writes a dense array (`values[(z * ny + y) * nx + x]`) as the one grid `grid_name` of a new
/// `.vdb` file, zeros left out, with the index-to-world transform `index_to_world`.
pub fn write_dense(
    path: &Path,
    grid_name: &str,
    value_type: WriteType,
    dims: [u32; 3],
    values: &[f32],
    index_to_world: &DMat4,
) -> Result<(), String> {
    if values.len() as u64 != dims.iter().map(|&d| d as u64).product::<u64>() || dims.contains(&0) {
        return Err("the array's length does not match its dimensions".into());
    }
    let c_path = c_path(path)?;
    let c_name = c_string(grid_name, "grid name")?;
    let matrix = index_to_world.transpose().to_cols_array();
    let mut err = [0u8; ERR_LEN];
    // SAFETY: strings NUL-terminated; `values` holds nx * ny * nz floats (checked above);
    // `matrix` 16 doubles; `err` a writable ERR_LEN-byte buffer. No exception escapes.
    let status = unsafe {
        beamrad_vdb_write_dense(
            c_path.as_ptr(),
            c_name.as_ptr(),
            value_type as c_int,
            dims[0],
            dims[1],
            dims[2],
            values.as_ptr(),
            matrix.as_ptr(),
            err.as_mut_ptr().cast(),
            ERR_LEN,
        )
    };
    if status == OK {
        Ok(())
    } else {
        Err(message(&err, status))
    }
}

/// The OpenVDB version linked, e.g. "10.0.1".
pub fn vdb_version() -> String {
    let mut buf = [0u8; ERR_LEN];
    // SAFETY: `buf` is a writable ERR_LEN-byte buffer.
    let status = unsafe { beamrad_vdb_version(buf.as_mut_ptr().cast(), ERR_LEN) };
    message(&buf, status)
}
