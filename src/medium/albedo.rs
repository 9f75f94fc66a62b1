//! Spatially varying single-scattering albedo: an RGB (or grey) grid placed in the scene like a
//! density grid, for Mitsuba 3's `heterogeneous` medium with an `albedo` grid volume.
//!
//! A medium with an albedo grid `a(p)` has `sigma_s(p) = a(p) sigma_t rho(p)` and
//! `sigma_a(p) = (1 - a(p)) sigma_t rho(p)`: the extinction, and so every transmittance,
//! majorant and free-flight distance, is that of the density alone; only what a collision
//! does changes. Every estimator reads the albedo through [`super::Medium::sigma_s_at`]:
//! photon tracing and `path` weight a scattering event by `sigma_s(x) / sigma_t(x)` and
//! next-event estimation by `sigma_s(x)`, and the photon estimators need nothing more, since a
//! photon stores the power it carries after that weight (the albedo-weighted power where it
//! scattered).
//!
//! Each channel is a [`GridMedium`] (the same sparse bricks, interpolation and placement);
//! outside the albedo grid's box a lookup takes the nearest face's values (Mitsuba's default
//! `wrap_mode = "clamp"`), so a density grid slightly larger than its albedo grid has no
//! black rim. Values are checked to lie in [0, 1]; lookups are computed in f32 (a convex
//! combination of values in [0, 1], clamped against rounding).

use glam::DMat4;

use super::grid::{read_grids, GridLoadError, GridMedium, Interpolation};
use crate::math::{Aabb, Rgb, Vec3};

/// An albedo grid: one channel (grey) or three (RGB), each in [0, 1].
#[derive(Clone, Debug, PartialEq)]
pub struct AlbedoGrid {
    channels: Vec<GridMedium>,
    /// The largest albedo per channel (a bound for tests that ask "can anything scatter").
    pub max: Rgb,
    /// The file it came from, for `beamrad info`.
    pub source: String,
}

impl AlbedoGrid {
    /// Reads the albedo grid of `path` (a `.vol` of one or three channels, or the float grid
    /// `grid_name` of a `.vdb`, grey) and places it as [`GridMedium::load_fitted`] does.
    pub fn load_fitted(
        path: &std::path::Path,
        grid_name: &str,
        interpolation: Interpolation,
        fit: Option<Aabb>,
        transform: DMat4,
    ) -> Result<AlbedoGrid, GridLoadError> {
        let (grids, index_to_world, source) = read_grids(path, grid_name, true)?;
        let channels = grids
            .into_iter()
            .map(|g| {
                GridMedium::placed(
                    g,
                    interpolation,
                    fit,
                    transform,
                    index_to_world,
                    source.clone(),
                    path,
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        AlbedoGrid::new(channels, source)
            .map_err(|e| GridLoadError::File(format!("`{}`: {e}", path.display())))
    }

    /// An albedo grid of one (grey) or three (RGB) placed grids whose values lie in [0, 1].
    pub fn new(channels: Vec<GridMedium>, source: String) -> Result<AlbedoGrid, String> {
        if !(channels.len() == 1 || channels.len() == 3) {
            return Err(format!(
                "an albedo grid has one (grey) or three (RGB) channels, not {}",
                channels.len()
            ));
        }
        let mut max = [0.0f32; 3];
        for (c, g) in channels.iter().enumerate() {
            let m = g.grid.max_density();
            if m > 1.0 {
                return Err(format!(
                    "{}the largest albedo is {m}: an albedo must lie in [0, 1] in every voxel",
                    if channels.len() == 3 {
                        format!("channel {c}: ")
                    } else {
                        String::new()
                    }
                ));
            }
            max[c] = m;
        }
        let max = if channels.len() == 1 {
            Rgb::splat(max[0])
        } else {
            Rgb::from_array(max)
        };
        Ok(AlbedoGrid {
            channels,
            max,
            source,
        })
    }

    /// The albedo at world point `p` (outside the grid's box, the nearest face's values).
    #[inline]
    pub fn at(&self, p: Vec3) -> Rgb {
        let v = |c: usize| self.channels[c].clamped_value(p).min(1.0);
        match self.channels.len() {
            1 => Rgb::splat(v(0)),
            _ => Rgb::new(v(0), v(1), v(2)),
        }
    }

    /// Whether the grid is grey (one channel).
    pub fn is_grey(&self) -> bool {
        self.channels.len() == 1
    }

    /// The world box of the albedo grid's voxels.
    pub fn world_bounds(&self) -> Aabb {
        self.channels[0].world_bounds
    }

    /// The voxels per axis.
    pub fn dims(&self) -> [u32; 3] {
        self.channels[0].grid.dims()
    }

    /// Bytes held by the channels' grids.
    pub fn memory_bytes(&self) -> u64 {
        self.channels.iter().map(GridMedium::memory_bytes).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::medium::grid::{box_transform, DensityGrid};

    fn channel(values: &[f32], interpolation: Interpolation) -> GridMedium {
        let to_world = box_transform([2, 1, 1], Vec3::ZERO, Vec3::new(2.0, 1.0, 1.0));
        GridMedium::new(
            DensityGrid::from_dense([2, 1, 1], values).unwrap(),
            interpolation,
            to_world,
            String::new(),
        )
        .unwrap()
    }

    #[test]
    fn looks_up_each_channel_and_clamps_outside_the_box() {
        let a = AlbedoGrid::new(
            vec![
                channel(&[0.2, 0.6], Interpolation::Trilinear),
                channel(&[1.0, 0.0], Interpolation::Trilinear),
                channel(&[0.5, 0.5], Interpolation::Trilinear),
            ],
            String::new(),
        )
        .unwrap();
        assert_eq!(a.max, Rgb::new(0.6, 1.0, 0.5));
        // Voxel centres at x = 0.5 and 1.5; halfway between them, the mean.
        let mid = a.at(Vec3::new(1.0, 0.5, 0.5));
        assert!((mid - Rgb::new(0.4, 0.5, 0.5)).abs().max_element() < 1e-6);
        assert_eq!(a.at(Vec3::new(0.5, 0.5, 0.5)), Rgb::new(0.2, 1.0, 0.5));
        // Beyond the box (and below the first centre), the outermost voxel's value.
        assert_eq!(a.at(Vec3::new(-3.0, 7.0, 0.5)), Rgb::new(0.2, 1.0, 0.5));
        assert_eq!(a.at(Vec3::new(9.0, 0.5, -2.0)), Rgb::new(0.6, 0.0, 0.5));
        let grey = AlbedoGrid::new(
            vec![channel(&[0.3, 0.9], Interpolation::Nearest)],
            String::new(),
        )
        .unwrap();
        assert!(grey.is_grey());
        assert_eq!(grey.at(Vec3::new(1.2, 0.5, 0.5)), Rgb::splat(0.9));
    }

    #[test]
    fn refuses_albedos_above_one_and_other_channel_counts() {
        let e = AlbedoGrid::new(
            vec![
                channel(&[0.2, 0.6], Interpolation::Trilinear),
                channel(&[1.5, 0.0], Interpolation::Trilinear),
                channel(&[0.5, 0.5], Interpolation::Trilinear),
            ],
            String::new(),
        )
        .unwrap_err();
        assert!(e.starts_with("channel 1: the largest albedo is 1.5"), "{e}");
        let two = vec![
            channel(&[0.2, 0.6], Interpolation::Trilinear),
            channel(&[0.2, 0.6], Interpolation::Trilinear),
        ];
        assert!(AlbedoGrid::new(two, String::new())
            .unwrap_err()
            .contains("not 2"));
    }
}
