//! Heterogeneous media: a density grid placed in the scene, its sparse storage, and the three
//! walks along a ray that every estimator needs from it.
//!
//! A grid medium's coefficients are `sigma_x(p) = sigma_x * rho(p)` for a scalar density `rho`
//! and the medium's RGB `sigma_a`, `sigma_s` (so the albedo is constant and only the density
//! varies). `rho` is given at voxel centres `ijk` of the grid's index space (OpenVDB's
//! convention); voxel `ijk` is the cube `[ijk - 1/2, ijk + 1/2]`, and the medium fills the box of
//! all voxels. Inside it, `rho` is the nearest voxel's value or the trilinear interpolation of
//! the eight around `p`, with the lookup point clamped to the outermost voxel centres (so a
//! constant grid is exactly a homogeneous box). An affine `to_world` maps index space to the
//! scene; rays are mapped into index space with the same parameter `t` (an affine map keeps
//! the line's parametrisation), so no length is rescaled anywhere.
//!
//! Storage: bricks of 8^3 voxels (OpenVDB's leaf size), only those with a non-background value
//! stored; a brick table of `u32` slots; and a majorant per brick, the largest density any point
//! of the brick can have (its own and its neighbours' maxima: a trilinear lookup reaches one
//! voxel beyond). A 512^3 grid whose smoke fills a tenth of its bricks costs ~54 MiB, not 512 MiB.
//!
//! The walks (all in f64 along the ray, densities in f32):
//! - [`GridMedium::majorant_segments`]: a DDA over bricks, the piecewise-constant majorant for
//!   delta and ratio tracking.
//! - [`GridMedium::density_integral`]: the exact `integral rho dt` by a DDA over the cells
//!   between voxel centres (trilinear) or over voxels (nearest), skipping empty bricks. Along a
//!   line a trilinear interpolant is a cubic in `t` inside each cell, so Simpson's 3/8 rule on the
//!   cell is exact (up to rounding).
//! - [`GridMedium::depth_table`]: the same walk tabulated: per cell the cubic's antiderivative
//!   and the cumulative integral at its start, so that the optical depth at any `t` on the ray
//!   is a binary search and a quartic polynomial ([`DepthTable::at`]): the beam estimate's
//!   per-disc transmittance, exact, without marching per disc.

use glam::{DMat4, DVec3};

use crate::math::{Aabb, Ray, Vec3};

pub use super::bricks::{box_transform, DensityGrid, Interpolation, BRICK, BRICK_VOXELS};

/// Visits the pieces of `[ta, tb]` of the line `o + t d` between consecutive crossings of the
/// planes `x_a = offset + k size` (every axis `a`, integer `k`), in increasing `t`; `f`
/// returns false to stop. Plane parameters are computed afresh for each `k` (no accumulated
/// step), so long walks do not drift.
fn for_each_cell(
    o: DVec3,
    d: DVec3,
    offset: f64,
    size: f64,
    ta: f64,
    tb: f64,
    mut f: impl FnMut(f64, f64) -> bool,
) {
    let plane = |a: usize, k: i64| (offset + k as f64 * size - o[a]) / d[a];
    let mut k = [0i64; 3];
    let mut step = [0i64; 3];
    let mut next = [f64::INFINITY; 3];
    for a in 0..3 {
        if d[a] == 0.0 {
            continue;
        }
        step[a] = if d[a] > 0.0 { 1 } else { -1 };
        let c = ((o[a] + ta * d[a] - offset) / size).floor() as i64;
        let mut kk = if d[a] > 0.0 { c + 1 } else { c };
        while plane(a, kk) <= ta {
            kk += step[a];
        }
        k[a] = kk;
        next[a] = plane(a, kk);
    }
    let mut t = ta;
    while t < tb {
        let a = if next[0] <= next[1] && next[0] <= next[2] {
            0
        } else if next[1] <= next[2] {
            1
        } else {
            2
        };
        let t1 = next[a].min(tb);
        if t1 > t && !f(t, t1) {
            return;
        }
        t = t.max(t1);
        k[a] += step[a];
        next[a] = plane(a, k[a]);
    }
}

/// The grids of the file at `path` (by extension): an OpenVDB `.vdb` (the float grid
/// `grid_name`: one channel) or a Mitsuba `.vol` (one channel, or three when `rgb`), with the
/// file's index-to-world transform and a description of the source for `beamrad info`.
pub(super) fn read_grids(
    path: &std::path::Path,
    grid_name: &str,
    rgb: bool,
) -> Result<(Vec<DensityGrid>, DMat4, String), GridLoadError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let file = |e: String| GridLoadError::File(e);
    match ext.as_str() {
        "vdb" => {
            if !path.is_file() {
                return Err(file(format!(
                    "cannot read `{}`: no such file",
                    path.display()
                )));
            }
            let (grid, m) = super::vdb::read_float_grid(path, grid_name).map_err(|e| {
                if e.starts_with("no grid named") || e.contains("not float") {
                    GridLoadError::Grid(format!("`{}`: {e}", path.display()))
                } else {
                    file(format!("`{}`: {e}", path.display()))
                }
            })?;
            Ok((
                vec![grid],
                m,
                format!("{} (grid \"{grid_name}\")", path.display()),
            ))
        }
        "vol" => {
            let (grids, m) = super::vol::read_vol(path, rgb).map_err(file)?;
            Ok((grids, m, path.display().to_string()))
        }
        _ => Err(file(format!(
            "`{}`: unknown grid format (expected a `.vdb` or `.vol` file)",
            path.display()
        ))),
    }
}

/// Why a grid file cannot be used: the file itself (missing, unreadable, bad voxels), or the
/// grid asked for (absent, not float).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum GridLoadError {
    File(String),
    Grid(String),
}

/// A density grid placed in the scene: the sigma of its medium at world point `p` is
/// `sigma * rho(to_index(p))`.
#[derive(Clone, Debug, PartialEq)]
pub struct GridMedium {
    pub grid: DensityGrid,
    pub interpolation: Interpolation,
    /// Index space to world (the file's transform, then the scene's).
    pub to_world: DMat4,
    to_index: DMat4,
    /// World-space box of the voxels (the medium's bounds).
    pub world_bounds: Aabb,
    /// The file and grid it came from, for `beamrad info` (empty for an in-memory grid).
    pub source: String,
}

impl GridMedium {
    /// Places `grid` by `to_world` (index space to world, affine, invertible).
    pub fn new(
        grid: DensityGrid,
        interpolation: Interpolation,
        to_world: DMat4,
        source: String,
    ) -> Result<GridMedium, String> {
        let det = to_world.determinant();
        if !(det.is_finite() && det.abs() > 1e-300) || to_world.row(3) != glam::DVec4::W {
            return Err(
                "the grid's index-to-world transform is not an invertible affine map".into(),
            );
        }
        let to_index = to_world.inverse();
        let (lo, hi) = Self::extent(&grid);
        let mut bounds = Aabb::EMPTY;
        for c in 0..8 {
            let corner = DVec3::new(
                if c & 1 == 0 { lo.x } else { hi.x },
                if c & 2 == 0 { lo.y } else { hi.y },
                if c & 4 == 0 { lo.z } else { hi.z },
            ) + grid.origin.as_dvec3();
            bounds.grow_point(to_world.transform_point3(corner).as_vec3());
        }
        if !(bounds.min.is_finite() && bounds.max.is_finite() && bounds.min.cmplt(bounds.max).all())
        {
            return Err(format!(
                "the grid's box in the scene is degenerate or not finite ({} to {})",
                bounds.min, bounds.max
            ));
        }
        // f32 rounding of the corners must not cut voxels off: grow by a relative hair.
        let pad = (bounds.max - bounds.min).max_element() * 1e-6;
        let world_bounds = Aabb::new(bounds.min - pad, bounds.max + pad);
        Ok(GridMedium {
            grid,
            interpolation,
            to_world,
            to_index,
            world_bounds,
            source,
        })
    }

    /// Reads the grid of `path`: an OpenVDB `.vdb` (float grid `grid_name`) or a Mitsuba
    /// `.vol` (one channel; `grid_name` unused), placed by the file's index-to-world transform
    /// followed by `transform`.
    pub fn load(
        path: &std::path::Path,
        grid_name: &str,
        interpolation: Interpolation,
        transform: DMat4,
    ) -> Result<GridMedium, GridLoadError> {
        Self::load_fitted(path, grid_name, interpolation, None, transform)
    }

    /// [`GridMedium::load`], with the file's own box (its voxels' box under the file's
    /// transform) first scaled and moved onto `fit` when given: Mitsuba 3's `gridvolume`,
    /// which fills the unit cube `[0, 1]^3` (then its `to_world`) unless `use_grid_bbox`.
    pub fn load_fitted(
        path: &std::path::Path,
        grid_name: &str,
        interpolation: Interpolation,
        fit: Option<Aabb>,
        transform: DMat4,
    ) -> Result<GridMedium, GridLoadError> {
        let (mut grids, index_to_world, source) = read_grids(path, grid_name, false)?;
        let grid = grids.pop().expect("one channel");
        Self::placed(
            grid,
            interpolation,
            fit,
            transform,
            index_to_world,
            source,
            path,
        )
    }

    /// `grid` placed as [`GridMedium::load_fitted`] places a file's grid whose own
    /// index-to-world transform is `index_to_world`.
    pub(super) fn placed(
        grid: DensityGrid,
        interpolation: Interpolation,
        fit: Option<Aabb>,
        transform: DMat4,
        index_to_world: DMat4,
        source: String,
        path: &std::path::Path,
    ) -> Result<GridMedium, GridLoadError> {
        let index_to_world = match fit {
            None => index_to_world,
            Some(to) => {
                let (lo, hi) = Self::extent(&grid);
                let (lo, hi) = (lo + grid.origin.as_dvec3(), hi + grid.origin.as_dvec3());
                let mut from = (DVec3::INFINITY, DVec3::NEG_INFINITY);
                for c in 0..8 {
                    let corner = DVec3::new(
                        if c & 1 == 0 { lo.x } else { hi.x },
                        if c & 2 == 0 { lo.y } else { hi.y },
                        if c & 4 == 0 { lo.z } else { hi.z },
                    );
                    let p = index_to_world.transform_point3(corner);
                    from = (from.0.min(p), from.1.max(p));
                }
                let (a, b) = (to.min.as_dvec3(), to.max.as_dvec3());
                let onto = DMat4::from_translation(a)
                    * DMat4::from_scale((b - a) / (from.1 - from.0))
                    * DMat4::from_translation(-from.0);
                onto * index_to_world
            }
        };
        GridMedium::new(grid, interpolation, transform * index_to_world, source)
            .map_err(|e| GridLoadError::File(format!("`{}`: {e}", path.display())))
    }

    /// The voxels' box in index space relative to the grid's origin: `[lo - 1/2, hi + 1/2]`.
    fn extent(grid: &DensityGrid) -> (DVec3, DVec3) {
        (grid.lo.as_dvec3() - 0.5, grid.hi.as_dvec3() + 0.5)
    }

    /// `ray` in relative index space: origin and direction, same `t`.
    #[inline]
    fn local_ray(&self, ray: &Ray) -> (DVec3, DVec3) {
        let o = self.to_index.transform_point3(ray.origin.as_dvec3()) - self.grid.origin.as_dvec3();
        let d = self.to_index.transform_vector3(ray.dir.as_dvec3());
        (o, d)
    }

    /// `[ta, tb]` clipped to the voxels' box, in the local ray's parameter.
    fn clip(&self, o: DVec3, d: DVec3, ta: f64, tb: f64) -> Option<(f64, f64)> {
        let (lo, hi) = Self::extent(&self.grid);
        let (mut t0, mut t1) = (ta, tb);
        for a in 0..3 {
            if d[a] == 0.0 {
                if o[a] < lo[a] || o[a] > hi[a] {
                    return None;
                }
                continue;
            }
            let p = (lo[a] - o[a]) / d[a];
            let q = (hi[a] - o[a]) / d[a];
            t0 = t0.max(p.min(q));
            t1 = t1.min(p.max(q));
        }
        (t0 < t1).then_some((t0, t1))
    }

    /// The density `rho` at world point `p` (0 outside the voxels' box).
    #[inline]
    pub fn density(&self, p: Vec3) -> f32 {
        let q = self.to_index.transform_point3(p.as_dvec3()) - self.grid.origin.as_dvec3();
        let (lo, hi) = Self::extent(&self.grid);
        if q.cmplt(lo).any() || q.cmpgt(hi).any() {
            return 0.0;
        }
        self.grid.lookup(q, self.interpolation)
    }

    /// The value at world point `p`, the lookup point clamped to the outermost voxel centres
    /// (no test of the grid's extent: outside it, the nearest face's values).
    #[inline]
    pub fn clamped_value(&self, p: Vec3) -> f32 {
        let q = self.to_index.transform_point3(p.as_dvec3()) - self.grid.origin.as_dvec3();
        self.grid.lookup(q, self.interpolation)
    }

    /// The piecewise-constant majorant of `rho` along `[ta, tb]` of `ray`: `f(t0, t1, m)` for
    /// consecutive pieces (one per brick crossed, inside the voxels' box only) with
    /// `rho <= m` on each; `f` returns false to stop.
    pub fn majorant_segments(
        &self,
        ray: &Ray,
        ta: f32,
        tb: f32,
        mut f: impl FnMut(f32, f32, f32) -> bool,
    ) {
        let (o, d) = self.local_ray(ray);
        let Some((a, b)) = self.clip(o, d, ta as f64, tb as f64) else {
            return;
        };
        for_each_cell(o, d, -0.5, BRICK as f64, a, b, |t0, t1| {
            let m = self.grid.majorant_at(o + d * (0.5 * (t0 + t1)));
            f(t0 as f32, t1 as f32, m)
        });
    }

    /// Visits the cells along `[a, b]` of the local ray `(o, d)` inside which `rho` is one cubic
    /// polynomial of `t`, with `rho` at `t0 + (t1 - t0) {0, 1/3, 2/3, 1}`: the cells between voxel
    /// centres (trilinear) or the voxels (nearest, where the four values are equal), inside
    /// bricks whose majorant is not 0; empty bricks are one cell of zeros.
    fn cells(&self, o: DVec3, d: DVec3, a: f64, b: f64, mut f: impl FnMut(f64, f64, [f32; 4])) {
        let (offset, sample) = match self.interpolation {
            Interpolation::Trilinear => (0.0, true),
            Interpolation::Nearest => (0.5, false),
        };
        // The previous cell's last value: the interpolant is continuous, so it is this one's first.
        let mut last: Option<(f64, f32)> = None;
        for_each_cell(o, d, -0.5, BRICK as f64, a, b, |b0, b1| {
            if self.grid.majorant_at(o + d * (0.5 * (b0 + b1))) <= 0.0 {
                f(b0, b1, [0.0; 4]);
                last = None;
                return true;
            }
            for_each_cell(o, d, offset, 1.0, b0, b1, |t0, t1| {
                let rho = |t: f64| self.grid.lookup(o + d * t, self.interpolation);
                if sample {
                    let f0 = match last {
                        Some((t, v)) if t == t0 => v,
                        _ => rho(t0),
                    };
                    let h = (t1 - t0) / 3.0;
                    let v = [f0, rho(t0 + h), rho(t1 - h), rho(t1)];
                    last = Some((t1, v[3]));
                    f(t0, t1, v);
                } else {
                    f(t0, t1, [rho(0.5 * (t0 + t1)); 4]);
                }
                true
            });
            true
        });
    }

    /// `integral rho dt` over `[ta, tb]` of `ray` (per unit density; multiply by sigma_t for the
    /// optical depth), exact for the interpolant: Simpson's 3/8 rule per cell, summed in f64.
    pub fn density_integral(&self, ray: &Ray, ta: f32, tb: f32) -> f32 {
        let (o, d) = self.local_ray(ray);
        let Some((a, b)) = self.clip(o, d, ta as f64, tb as f64) else {
            return 0.0;
        };
        let mut sum = 0.0f64;
        self.cells(o, d, a, b, |t0, t1, v| {
            sum += (t1 - t0) / 8.0
                * (v[0] as f64 + 3.0 * v[1] as f64 + 3.0 * v[2] as f64 + v[3] as f64);
        });
        sum as f32
    }

    /// [`DepthTable`] of `[ta, tb]` of `ray`: `integral_ta^t rho dt` for every `t`.
    pub fn depth_table(&self, ray: &Ray, ta: f32, tb: f32) -> DepthTable {
        let mut table = DepthTable::default();
        let (o, d) = self.local_ray(ray);
        let Some((a, b)) = self.clip(o, d, ta as f64, tb as f64) else {
            return table;
        };
        let mut cum = 0.0f64;
        self.cells(o, d, a, b, |t0, t1, v| {
            let s = t1 - t0;
            let [f0, f1, f2, f3] = v.map(|x| x as f64);
            // The cubic through the four samples in v = (t - t0) / s, integrated:
            // D(v) = s (a0 v + a1 v^2 / 2 + a2 v^3 / 3 + a3 v^4 / 4).
            let a0 = f0;
            let a1 = (-11.0 * f0 + 18.0 * f1 - 9.0 * f2 + 2.0 * f3) / 2.0;
            let a2 = (18.0 * f0 - 45.0 * f1 + 36.0 * f2 - 9.0 * f3) / 2.0;
            let a3 = (-9.0 * f0 + 27.0 * f1 - 27.0 * f2 + 9.0 * f3) / 2.0;
            let zero = v == [0.0; 4];
            // Consecutive empty cells merge into one.
            if zero
                && table
                    .coefficients
                    .last()
                    .is_some_and(|c| c[1..] == [0.0; 4])
            {
                *table.knots.last_mut().expect("a cell has knots") = t1 as f32;
                return;
            }
            if table.knots.is_empty() {
                table.knots.push(t0 as f32);
                table.cumulative.push(0.0);
            }
            table.coefficients.push([
                (1.0 / s) as f32,
                (s * a0) as f32,
                (s * a1 / 2.0) as f32,
                (s * a2 / 3.0) as f32,
                (s * a3 / 4.0) as f32,
            ]);
            cum += s / 8.0 * (f0 + 3.0 * f1 + 3.0 * f2 + f3);
            table.knots.push(t1 as f32);
            table.cumulative.push(cum as f32);
        });
        table.index();
        table
    }

    /// Heap bytes of the grid.
    pub fn memory_bytes(&self) -> u64 {
        self.grid.memory_bytes()
    }
}

/// `D(t) = integral rho dt` from the start of a grid medium's piece of a ray, tabulated per cell
/// ([`GridMedium::depth_table`]): knots `t_k`, `D(t_k)`, and per cell `1 / (t_k+1 - t_k)` and
/// the coefficients of `D(t) - D(t_k)` as a quartic in `v = (t - t_k) / (t_k+1 - t_k)` (f32:
/// each cell's share is exact to f32 precision, the cumulative sums were taken in f64).
///
/// A uniform index over the table's range (one bucket per cell, holding the cell where the
/// bucket starts) finds a `t`'s cell in a step or two of linear scan instead of a binary
/// search: the beam estimate looks up every disc, in no particular order of `t`; with a binary
/// search the floor through a 64^3 grid was 116 ns per disc, with the index 94 (`beamrad bench
/// --photons 100000 --backend bbh`, 30-35 ns homogeneous).
#[derive(Clone, Debug, Default)]
pub struct DepthTable {
    knots: Vec<f32>,
    cumulative: Vec<f32>,
    coefficients: Vec<[f32; 5]>,
    buckets: Vec<u32>,
    /// Buckets per unit `t`.
    bucket_scale: f32,
}

impl DepthTable {
    /// `D(t)`: 0 before the piece, its total after it; non-decreasing in `t` (each cell's value
    /// is clamped between its ends, so rounding cannot make an optical depth fall).
    #[inline]
    pub fn at(&self, t: f32) -> f32 {
        let n = self.coefficients.len();
        if n == 0 || !(t > self.knots[0]) {
            return 0.0;
        }
        if t >= self.knots[n] {
            return self.cumulative[n];
        }
        let b = (((t - self.knots[0]) * self.bucket_scale) as usize).min(self.buckets.len() - 1);
        let mut k = self.buckets[b] as usize;
        // The bucket's first cell may end before `t` (rounding, or short cells in the bucket).
        while k + 1 < n && self.knots[k + 1] <= t {
            k += 1;
        }
        let [inv, c0, c1, c2, c3] = self.coefficients[k];
        let v = ((t - self.knots[k]) * inv).clamp(0.0, 1.0);
        let d = self.cumulative[k] + v * (c0 + v * (c1 + v * (c2 + v * c3)));
        d.clamp(self.cumulative[k], self.cumulative[k + 1])
    }

    /// Builds the bucket index (see the type's doc).
    fn index(&mut self) {
        let n = self.coefficients.len();
        if n == 0 {
            return;
        }
        let (start, end) = (self.knots[0], self.knots[n]);
        let span = end - start;
        self.bucket_scale = if span > 0.0 { n as f32 / span } else { 0.0 };
        self.buckets.clear();
        self.buckets.reserve(n);
        let mut k = 0usize;
        for b in 0..n {
            let t = start + b as f32 / self.bucket_scale.max(f32::MIN_POSITIVE);
            while k + 1 < n && self.knots[k + 1] <= t {
                k += 1;
            }
            self.buckets.push(k as u32);
        }
    }

    /// The total, `D` at the end of the piece.
    pub fn total(&self) -> f32 {
        self.cumulative.last().copied().unwrap_or(0.0)
    }

    /// The piece's end (where `D` reaches its total), or `-inf` for an empty table.
    pub fn end(&self) -> f32 {
        self.knots.last().copied().unwrap_or(f32::NEG_INFINITY)
    }

    /// Cells in the table (the per-segment work of building it).
    pub fn cells(&self) -> usize {
        self.coefficients.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::exp;
    use glam::IVec3;

    fn linear_grid(n: u32, interpolation: Interpolation) -> GridMedium {
        // rho = x (index) + 1 along x: linear, so the trilinear interpolant is exact.
        let values: Vec<f32> = (0..n * n * n).map(|i| (i % n) as f32 + 1.0).collect();
        let grid = DensityGrid::from_dense([n, n, n], &values).unwrap();
        GridMedium::new(grid, interpolation, DMat4::IDENTITY, String::new()).unwrap()
    }

    #[test]
    fn sparse_storage_keeps_only_occupied_bricks() {
        let n = 32u32;
        let mut values = vec![0.0f32; (n * n * n) as usize];
        values[((3 * n + 4) * n + 5) as usize] = 2.0;
        let grid = DensityGrid::from_dense([n, n, n], &values).unwrap();
        assert_eq!(grid.stored_bricks(), 1);
        assert_eq!(grid.nonzero_voxels(), 1);
        assert_eq!(grid.voxel(IVec3::new(5, 4, 3)), 2.0);
        assert_eq!(grid.voxel(IVec3::new(4, 4, 3)), 0.0);
        // Majorants: the voxel's brick and its neighbours, not the far ones.
        assert_eq!(grid.majorant_at(DVec3::new(9.0, 1.0, 1.0)), 2.0);
        assert_eq!(grid.majorant_at(DVec3::new(20.0, 20.0, 20.0)), 0.0);
        assert!(grid.memory_bytes() < 4 * 1024);
    }

    #[test]
    fn refuses_negative_and_non_finite_voxels() {
        let mut v = vec![1.0f32; 8];
        v[5] = -1.0;
        let e = DensityGrid::from_dense([2, 2, 2], &v).unwrap_err();
        assert!(
            e.contains("voxel [1, 0, 1]") && e.contains("negative"),
            "{e}"
        );
        v[5] = f32::NAN;
        assert!(DensityGrid::from_dense([2, 2, 2], &v)
            .unwrap_err()
            .contains("finite"));
        assert!(DensityGrid::from_dense([2, 2, 2], &v[..7]).is_err());
    }

    #[test]
    fn linear_density_has_the_closed_form_integral() {
        for interpolation in [Interpolation::Trilinear, Interpolation::Nearest] {
            let g = linear_grid(16, interpolation);
            // A slanted ray through the box; rho(x) = clamp(x, 0, 15) + 1 (trilinear) or
            // round(x) + 1 (nearest).
            let o = Vec3::new(-3.0, 2.2, 1.3);
            let d = Vec3::new(1.0, 0.31, 0.42).normalize();
            let ray = Ray::new(o, d);
            let exact = |t: f64| -> f64 {
                // integral of rho(x(t)) dt, numerically with many steps (the interpolant is
                // piecewise linear in x for trilinear, piecewise constant for nearest).
                let n = 200_000;
                let mut s = 0.0;
                for i in 0..n {
                    let tt = (i as f64 + 0.5) / n as f64 * t;
                    let p = o.as_dvec3() + d.as_dvec3() * tt;
                    let inside =
                        p.cmpge(DVec3::splat(-0.5)).all() && p.cmple(DVec3::splat(15.5)).all();
                    if inside {
                        let x = p.x.clamp(0.0, 15.0);
                        s += match interpolation {
                            Interpolation::Trilinear => x + 1.0,
                            Interpolation::Nearest => x.round() + 1.0,
                        };
                    }
                }
                s * t / n as f64
            };
            let table = g.depth_table(&ray, 0.0, 40.0);
            for t in [1.0f32, 3.5, 7.25, 12.0, 17.9, 30.0] {
                let e = exact(t as f64);
                let tol = 1e-5 * e.max(1.0)
                    + if interpolation == Interpolation::Nearest {
                        2e-3
                    } else {
                        0.0
                    };
                let di = g.density_integral(&ray, 0.0, t) as f64;
                let dt = table.at(t) as f64;
                assert!(
                    (di - e).abs() < tol,
                    "{interpolation:?} integral at {t}: {di} vs {e}"
                );
                assert!(
                    (dt - e).abs() < tol,
                    "{interpolation:?} table at {t}: {dt} vs {e}"
                );
            }
        }
    }

    #[test]
    fn linear_density_transmittance_within_1e_5_of_closed_form() {
        // Along the x axis through voxel centres: rho = x + 1 for x in [0, 15], constant 1 on
        // [-0.5, 0] and 16 on [15, 15.5]. Closed form: tau(x) = sigma (x + x^2/2 + 0.5).
        let g = linear_grid(16, Interpolation::Trilinear);
        let sigma = 0.02f64;
        let ray = Ray::new(Vec3::new(-2.0, 7.0, 7.0), Vec3::X);
        let table = g.depth_table(&ray, 0.0, 100.0);
        for x in [0.0f64, 0.37, 2.5, 9.99, 14.2] {
            let t = (x + 2.0) as f32;
            let closed = exp(-(sigma * (x + x * x / 2.0 + 0.5)));
            let tr_integral = exp(-(sigma * g.density_integral(&ray, 0.0, t) as f64));
            let tr_table = exp(-(sigma * table.at(t) as f64));
            assert!(
                (tr_integral - closed).abs() < 1e-5,
                "{x}: {tr_integral} vs {closed}"
            );
            assert!(
                (tr_table - closed).abs() < 1e-5,
                "{x}: {tr_table} vs {closed}"
            );
        }
        let total = 0.5 + 15.0 + 15.0 * 15.0 / 2.0 + 0.5 * 16.0;
        assert!((table.total() as f64 - total).abs() < 1e-4 * total);
    }

    #[test]
    fn transform_places_the_grid_and_keeps_t() {
        let values = vec![1.0f32; 8 * 8 * 8];
        let grid = DensityGrid::from_dense([8, 8, 8], &values).unwrap();
        let to_world = box_transform(
            [8, 8, 8],
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(3.0, 2.0, 2.0),
        );
        let g = GridMedium::new(grid, Interpolation::Trilinear, to_world, String::new()).unwrap();
        assert!(
            (g.world_bounds.min - Vec3::new(1.0, 0.0, 0.0))
                .abs()
                .max_element()
                < 1e-5
        );
        assert!(
            (g.world_bounds.max - Vec3::new(3.0, 2.0, 2.0))
                .abs()
                .max_element()
                < 1e-5
        );
        let ray = Ray::new(Vec3::new(0.0, 1.0, 1.0), Vec3::X);
        // The box is 2 units long along the ray, density 1: integral 2 in world units.
        assert!((g.density_integral(&ray, 0.0, 10.0) - 2.0).abs() < 1e-5);
        assert!((g.depth_table(&ray, 0.0, 10.0).at(2.0) - 1.0).abs() < 1e-5);
        assert_eq!(g.density(Vec3::new(0.5, 1.0, 1.0)), 0.0);
        assert_eq!(g.density(Vec3::new(2.0, 1.0, 1.0)), 1.0);
        let mut covered = 0.0;
        g.majorant_segments(&ray, 0.0, 10.0, |a, b, m| {
            assert_eq!(m, 1.0);
            covered += b - a;
            true
        });
        assert!((covered - 2.0).abs() < 1e-5);
    }

    #[test]
    fn huge_contrast_stays_finite_and_monotone() {
        let n = 8u32;
        let values: Vec<f32> = (0..n * n * n)
            .map(|i| {
                if (i + i / n + i / (n * n)) % 2 == 0 {
                    1e4
                } else {
                    1e-6
                }
            })
            .collect();
        let grid = DensityGrid::from_dense([n, n, n], &values).unwrap();
        let g = GridMedium::new(
            grid,
            Interpolation::Trilinear,
            DMat4::IDENTITY,
            String::new(),
        )
        .unwrap();
        let ray = Ray::new(
            Vec3::new(-1.0, 3.3, 2.7),
            Vec3::new(1.0, 0.2, 0.1).normalize(),
        );
        let table = g.depth_table(&ray, 0.0, 20.0);
        let mut prev = 0.0f32;
        for i in 0..=2000 {
            let d = table.at(i as f32 * 0.01);
            assert!(d.is_finite() && d >= prev, "{d} after {prev}");
            prev = d;
        }
        let total = g.density_integral(&ray, 0.0, 20.0);
        assert!((table.total() - total).abs() <= 1e-4 * total);
    }
}
