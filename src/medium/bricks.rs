//! A density grid's sparse storage: voxels in index space, stored in bricks of 8^3 (OpenVDB's
//! leaf size), only those with a non-background value, with a brick table of `u32` slots and
//! a majorant per brick (see `super::grid` for the medium that places and walks it). The
//! grid readers (`super::vdb`, `super::vol`) build these; `super::grid` reads them.

use glam::{DMat4, DVec3, IVec3};

use crate::math::Vec3;

/// Voxels per brick edge (OpenVDB's leaf nodes are 8^3).
pub const BRICK: i32 = 8;
pub const BRICK_VOXELS: usize = (BRICK * BRICK * BRICK) as usize;
/// The brick table's slot of a brick with no stored voxels (all background).
const EMPTY: u32 = u32::MAX;
/// Most bricks a grid's index box may span (a table of 4 GiB of slots beyond).
const MAX_BRICKS: u64 = 1 << 28;

/// How a grid is looked up between voxel centres.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interpolation {
    Trilinear,
    Nearest,
}

impl Interpolation {
    pub fn name(self) -> &'static str {
        match self {
            Interpolation::Trilinear => "trilinear",
            Interpolation::Nearest => "nearest",
        }
    }
}

/// A sparse grid of non-negative, finite densities in index space: voxel `origin + ijk` for
/// `ijk` in `[0, dims)`, stored in 8^3 bricks (see the module doc).
#[derive(Clone, Debug, PartialEq)]
pub struct DensityGrid {
    /// Index of the first voxel (a multiple of 8 for grids read from OpenVDB leaves).
    pub(super) origin: IVec3,
    dims: IVec3,
    /// The voxels that count, relative to `origin` (inclusive): the medium's extent and the
    /// range lookups clamp to (an OpenVDB grid's active voxels inside its leaves).
    pub(super) lo: IVec3,
    pub(super) hi: IVec3,
    bricks: IVec3,
    /// Per brick (x-major, `(bx * by + ...)`), its slot in `values` or [`EMPTY`].
    slots: Vec<u32>,
    /// 512 values per stored brick, x-major inside the brick (`(x * 8 + y) * 8 + z`).
    values: Vec<f32>,
    /// The value of every voxel of an [`EMPTY`] brick.
    background: f32,
    /// Per brick, the largest density of any point its lookups can reach.
    majorant: Vec<f32>,
    max_density: f32,
    /// Voxels whose value is not the background.
    nonzero_voxels: u64,
}

/// Why a grid's values cannot be used: the first offending voxel.
fn check_value(v: f32, at: IVec3) -> Result<(), String> {
    if !v.is_finite() {
        return Err(format!(
            "voxel [{}, {}, {}] is {v}: densities must be finite",
            at.x, at.y, at.z
        ));
    }
    if v < 0.0 {
        return Err(format!(
            "voxel [{}, {}, {}] is {v}: densities must not be negative",
            at.x, at.y, at.z
        ));
    }
    Ok(())
}

impl DensityGrid {
    /// A grid from a dense array of `dims` voxels, `values[(z * ny + y) * nx + x]` (the order of
    /// Mitsuba's `.vol` files and of the C API), voxel `[0, 0, 0]` at index `[0, 0, 0]`.
    /// Bricks whose voxels are all 0 are not stored.
    pub fn from_dense(dims: [u32; 3], values: &[f32]) -> Result<DensityGrid, String> {
        let n = dims.iter().map(|&d| d as u64).product::<u64>();
        if dims.contains(&0) {
            return Err(format!(
                "the grid is empty ({} x {} x {} voxels)",
                dims[0], dims[1], dims[2]
            ));
        }
        if dims.iter().any(|&d| d > i32::MAX as u32 / 2) || n != values.len() as u64 {
            return Err(format!(
                "{} x {} x {} voxels need {n} values, not {}",
                dims[0],
                dims[1],
                dims[2],
                values.len()
            ));
        }
        let d = IVec3::new(dims[0] as i32, dims[1] as i32, dims[2] as i32);
        let mut grid = DensityGrid::empty(IVec3::ZERO, d, 0.0)?;
        let index = |x: i32, y: i32, z: i32| {
            ((z as usize * d.y as usize) + y as usize) * d.x as usize + x as usize
        };
        let mut brick = vec![0.0f32; BRICK_VOXELS];
        for bz in 0..grid.bricks.z {
            for by in 0..grid.bricks.y {
                for bx in 0..grid.bricks.x {
                    let b = IVec3::new(bx, by, bz);
                    let mut any = false;
                    for (i, v) in brick.iter_mut().enumerate() {
                        let l = local(i);
                        let p = b * BRICK + l;
                        *v = if p.cmplt(d).all() {
                            let v = values[index(p.x, p.y, p.z)];
                            check_value(v, p)?;
                            any |= v != 0.0;
                            v
                        } else {
                            0.0
                        };
                    }
                    if any {
                        grid.store(b, &brick);
                    }
                }
            }
        }
        grid.finish();
        Ok(grid)
    }

    /// A grid from OpenVDB-style leaves: `count` of them, `leaf(i, values)` filling leaf `i`'s
    /// 512 values (x-major) and returning its origin (a multiple of 8); every voxel of no leaf
    /// holds `background`. The medium is the box of voxels `active.0..=active.1` (absolute
    /// indices). Leaves are read twice (bounds first), so none is held twice.
    pub fn from_leaves(
        count: usize,
        mut leaf: impl FnMut(usize, &mut [f32; BRICK_VOXELS]) -> Result<IVec3, String>,
        background: f32,
        active: (IVec3, IVec3),
    ) -> Result<DensityGrid, String> {
        check_value(background, IVec3::ZERO).map_err(|_| {
            format!("the background value is {background}: it must be finite and not negative")
        })?;
        if count == 0 {
            return Err("the grid has no voxels (no leaf nodes)".into());
        }
        let mut values = [0.0f32; BRICK_VOXELS];
        let (mut lo, mut hi) = (IVec3::MAX, IVec3::MIN);
        for i in 0..count {
            let o = leaf(i, &mut values)?;
            if o % BRICK != IVec3::ZERO {
                return Err(format!("leaf origin {o} is not a multiple of 8"));
            }
            lo = lo.min(o);
            hi = hi.max(o + BRICK);
        }
        if !(active.0.cmpge(lo).all() && active.1.cmplt(hi).all() && active.0.cmple(active.1).all())
        {
            return Err(format!(
                "the active voxels {} to {} are not inside the leaves {lo} to {}",
                active.0,
                active.1,
                hi - 1
            ));
        }
        let mut grid = DensityGrid::empty(lo, hi - lo, background)?;
        (grid.lo, grid.hi) = (active.0 - lo, active.1 - lo);
        // The largest buffer of a grid: refused as an error, not an abort, when it cannot fit.
        crate::memory::try_reserve_exact(
            &mut grid.values,
            count * BRICK_VOXELS,
            "the grid's bricks",
        )
        .map_err(|e| e.to_string())?;
        for i in 0..count {
            let o = leaf(i, &mut values)?;
            for (j, &v) in values.iter().enumerate() {
                check_value(v, o + local(j))?;
            }
            if values.iter().any(|&v| v != background) {
                grid.store((o - lo) / BRICK, &values);
            }
        }
        grid.finish();
        Ok(grid)
    }

    fn empty(origin: IVec3, dims: IVec3, background: f32) -> Result<DensityGrid, String> {
        let bricks = (dims + BRICK - 1) / BRICK;
        let count = bricks.as_i64vec3().element_product() as u64;
        if count > MAX_BRICKS {
            return Err(format!(
                "the grid spans {} x {} x {} voxels ({count} bricks of 8^3, at most {MAX_BRICKS})",
                dims.x, dims.y, dims.z
            ));
        }
        Ok(DensityGrid {
            origin,
            dims,
            lo: IVec3::ZERO,
            hi: dims - 1,
            bricks,
            slots: crate::memory::try_filled(count as usize, EMPTY, "the grid's brick table")
                .map_err(|e| e.to_string())?,
            values: Vec::new(),
            background,
            majorant: Vec::new(),
            max_density: background,
            nonzero_voxels: 0,
        })
    }

    fn brick_index(&self, b: IVec3) -> usize {
        ((b.x as usize * self.bricks.y as usize) + b.y as usize) * self.bricks.z as usize
            + b.z as usize
    }

    fn store(&mut self, b: IVec3, values: &[f32]) {
        let i = self.brick_index(b);
        self.slots[i] = (self.values.len() / BRICK_VOXELS) as u32;
        self.values.extend_from_slice(values);
    }

    /// The majorants: per brick its own maximum, then the maximum over the 3^3 bricks around
    /// it (a lookup in a brick reaches at most one voxel into its neighbours).
    fn finish(&mut self) {
        let own: Vec<f32> = self
            .slots
            .iter()
            .map(|&s| match s {
                EMPTY => self.background,
                s => self.values[s as usize * BRICK_VOXELS..][..BRICK_VOXELS]
                    .iter()
                    .fold(0.0f32, |a, &v| a.max(v)),
            })
            .collect();
        self.nonzero_voxels = self
            .values
            .iter()
            .filter(|&&v| v != self.background)
            .count() as u64;
        let mut majorant = vec![0.0f32; own.len()];
        for bx in 0..self.bricks.x {
            for by in 0..self.bricks.y {
                for bz in 0..self.bricks.z {
                    let b = IVec3::new(bx, by, bz);
                    let lo = (b - 1).max(IVec3::ZERO);
                    let hi = (b + 1).min(self.bricks - 1);
                    let mut m = 0.0f32;
                    for x in lo.x..=hi.x {
                        for y in lo.y..=hi.y {
                            for z in lo.z..=hi.z {
                                m = m.max(own[self.brick_index(IVec3::new(x, y, z))]);
                            }
                        }
                    }
                    majorant[self.brick_index(b)] = m;
                }
            }
        }
        self.max_density = own.iter().fold(0.0f32, |a, &v| a.max(v));
        self.majorant = majorant;
    }

    /// Voxels per axis (of the box that counts).
    pub fn dims(&self) -> [u32; 3] {
        (self.hi - self.lo + 1).to_array().map(|d| d as u32)
    }

    /// Index of the first voxel (of the box that counts).
    pub fn origin(&self) -> IVec3 {
        self.origin + self.lo
    }

    /// The largest density in the grid.
    pub fn max_density(&self) -> f32 {
        self.max_density
    }

    /// Voxels whose value is not the background (the "active" ones that matter).
    pub fn nonzero_voxels(&self) -> u64 {
        self.nonzero_voxels
    }

    /// Stored bricks.
    pub fn stored_bricks(&self) -> usize {
        self.values.len() / BRICK_VOXELS
    }

    /// Heap bytes: stored bricks, the brick table and the majorants.
    pub fn memory_bytes(&self) -> u64 {
        (self.values.len() * 4 + self.slots.len() * 4 + self.majorant.len() * 4) as u64
    }

    /// The value of voxel `origin + v`, `v` clamped into the box that counts.
    #[inline]
    pub(super) fn voxel(&self, v: IVec3) -> f32 {
        let v = v.clamp(self.lo, self.hi);
        let b = v / BRICK;
        match self.slots[self.brick_index(b)] {
            EMPTY => self.background,
            s => {
                let l = v - b * BRICK;
                self.values
                    [s as usize * BRICK_VOXELS + ((l.x * BRICK + l.y) * BRICK + l.z) as usize]
            }
        }
    }

    /// The density at `q` (index space relative to `origin`), the lookup point clamped to the
    /// outermost voxel centres; no test of the grid's extent.
    #[inline]
    pub(super) fn lookup(&self, q: DVec3, interpolation: Interpolation) -> f32 {
        let (lo, hi) = (self.lo.as_dvec3(), self.hi.as_dvec3());
        let q = q.clamp(lo, hi);
        match interpolation {
            Interpolation::Nearest => self.voxel(q.round().as_ivec3()),
            Interpolation::Trilinear => {
                let i0 = q.floor().min((hi - 1.0).max(lo));
                let f = (q - i0).as_vec3();
                let i = i0.as_ivec3();
                let v = |dx, dy, dz| self.voxel(i + IVec3::new(dx, dy, dz));
                let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
                let x00 = lerp(v(0, 0, 0), v(1, 0, 0), f.x);
                let x10 = lerp(v(0, 1, 0), v(1, 1, 0), f.x);
                let x01 = lerp(v(0, 0, 1), v(1, 0, 1), f.x);
                let x11 = lerp(v(0, 1, 1), v(1, 1, 1), f.x);
                let y0 = lerp(x00, x10, f.y);
                let y1 = lerp(x01, x11, f.y);
                // Non-negative values interpolate to non-negative ones; the max guards rounding.
                lerp(y0, y1, f.z).max(0.0)
            }
        }
    }

    /// The majorant of the brick that holds `q` (relative index space).
    #[inline]
    pub(super) fn majorant_at(&self, q: DVec3) -> f32 {
        let b = ((q + 0.5) / BRICK as f64)
            .floor()
            .as_ivec3()
            .clamp(IVec3::ZERO, self.bricks - 1);
        self.majorant[self.brick_index(b)]
    }
}

/// Voxel offset inside a brick of the `i`-th value (x-major).
fn local(i: usize) -> IVec3 {
    let i = i as i32;
    IVec3::new(i / (BRICK * BRICK), (i / BRICK) % BRICK, i % BRICK)
}

/// The affine map of a grid's index space into a `lo`..`hi` world box (voxel centres at
/// `lo + (i + 1/2) (hi - lo) / n`): how Mitsuba `.vol` files and dense arrays are placed.
pub fn box_transform(dims: [u32; 3], lo: Vec3, hi: Vec3) -> DMat4 {
    let n = DVec3::new(dims[0] as f64, dims[1] as f64, dims[2] as f64);
    let scale = (hi.as_dvec3() - lo.as_dvec3()) / n;
    DMat4::from_translation(lo.as_dvec3() + scale * 0.5) * DMat4::from_scale(scale)
}
