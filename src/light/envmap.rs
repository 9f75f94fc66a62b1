//! Environment maps: a lat-long image of the radiance arriving from every direction, looked up
//! bilinearly and importance-sampled by a 2D piecewise-constant distribution.
//!
//! Directions map to the image as in Mitsuba 3 (y up, in the map's own frame): `u =
//! atan2(x, -z) / (2 pi)` wrapped to [0, 1), `v = acos(y) / pi`, pixel `(i, j)` centred at
//! `((i + 1/2) / W, (j + 1/2) / H)`; `u` wraps, `v` clamps. The map's `to_world` is a rotation.
//!
//! Sampling: texel `(i, j)` is drawn with probability proportional to `w_ij sin(theta_j)`,
//! `w_ij` the largest channel of the largest of the texel and its eight neighbours (so that
//! every direction the bilinear lookup lights has a positive density: photons, which are
//! emitted by this distribution alone, then reach all of it), and uniformly inside the texel;
//! the solid-angle pdf is `p(u, v) / (2 pi^2 sin(theta))` (pbrt's `ImageInfiniteLight`, with the
//! conservative weights). The distribution's sums are taken in f64.

use std::f64::consts::PI as PI64;
use std::path::PathBuf;

use glam::DMat3;

use crate::image::Image;
use crate::math::{atan2, sin_cos, Rgb, Vec3};

/// A lat-long environment image with its sampling distribution.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvMap {
    pub file: PathBuf,
    /// The factor the image's values were multiplied by.
    pub scale: f32,
    width: usize,
    height: usize,
    /// Radiance per texel (the image times `scale`), rows from the top (`v = 0`: +y).
    texels: Vec<Rgb>,
    /// Per row, the inclusive cdf over its columns (normalised to 1; all 0 for a dark row).
    conditional: Vec<f32>,
    /// Per row, its weight's share (the marginal pdf's steps), and its cdf.
    marginal: Vec<f32>,
    marginal_cdf: Vec<f32>,
    /// Per texel, its probability (for the pdf).
    probability: Vec<f32>,
    /// From world to the map's frame (the inverse rotation) and back.
    to_local: DMat3,
    to_world: DMat3,
    /// `integral L dw` per channel (texel sums times their solid angles), for the power.
    integral: Rgb,
}

/// Largest channel.
fn weight(c: Rgb) -> f64 {
    c.max_element().max(0.0) as f64
}

impl EnvMap {
    /// The map of `image` times `scale`, turned by `rotation` (orthonormal: the caller checks).
    pub fn new(
        file: PathBuf,
        image: &Image,
        scale: f32,
        rotation: DMat3,
    ) -> Result<EnvMap, String> {
        let (width, height) = (image.width as usize, image.height as usize);
        if width == 0 || height == 0 {
            return Err("the image is empty".into());
        }
        let mut texels = Vec::with_capacity(width * height);
        for (k, p) in image.pixels.iter().enumerate() {
            let v = *p * scale;
            if !(v.is_finite() && v.min_element() >= 0.0) {
                return Err(format!(
                    "pixel ({}, {}) is {p}: radiance must be finite and not negative",
                    k % width,
                    k / width
                ));
            }
            texels.push(v);
        }
        let at = |i: isize, j: isize| -> Rgb {
            let i = i.rem_euclid(width as isize) as usize;
            let j = j.clamp(0, height as isize - 1) as usize;
            texels[j * width + i]
        };
        let mut weights = vec![0.0f64; width * height];
        let mut integral = glam::DVec3::ZERO;
        for j in 0..height {
            let theta = (j as f64 + 0.5) / height as f64 * PI64;
            let sin = crate::math::sin(theta);
            // Solid angle of one texel of this row.
            let d_omega = (2.0 * PI64 / width as f64) * (PI64 / height as f64) * sin;
            for i in 0..width {
                let mut m = 0.0f64;
                for dj in -1..=1 {
                    for di in -1..=1 {
                        m = m.max(weight(at(i as isize + di, j as isize + dj)));
                    }
                }
                weights[j * width + i] = m * sin;
                integral += texels[j * width + i].as_dvec3() * d_omega;
            }
        }
        let total: f64 = weights.iter().sum();
        if !(total > 0.0) {
            return Err("the image is black: an environment map must emit somewhere".into());
        }
        let mut conditional = vec![0.0f32; width * height];
        let mut marginal = vec![0.0f32; height];
        let mut marginal_cdf = vec![0.0f32; height];
        let mut probability = vec![0.0f32; width * height];
        let mut running = 0.0f64;
        for j in 0..height {
            let row = &weights[j * width..(j + 1) * width];
            let row_sum: f64 = row.iter().sum();
            let mut acc = 0.0f64;
            for i in 0..width {
                acc += row[i];
                conditional[j * width + i] = if row_sum > 0.0 {
                    (acc / row_sum) as f32
                } else {
                    0.0
                };
                probability[j * width + i] = (row[i] / total) as f32;
            }
            running += row_sum;
            marginal[j] = (row_sum / total) as f32;
            marginal_cdf[j] = (running / total) as f32;
        }
        Ok(EnvMap {
            file,
            scale,
            width,
            height,
            texels,
            conditional,
            marginal,
            marginal_cdf,
            probability,
            to_local: rotation.transpose(),
            to_world: rotation,
            integral: integral.as_vec3(),
        })
    }

    /// `(u, v)` of the world direction `w` (unit).
    fn uv(&self, w: Vec3) -> (f32, f32) {
        let d = (self.to_local * w.as_dvec3()).normalize_or_zero();
        let u = atan2(d.x, -d.z) / (2.0 * PI64);
        let u = if u < 0.0 { u + 1.0 } else { u };
        let v = crate::math::acos(d.y.clamp(-1.0, 1.0)) / PI64;
        (u as f32, v as f32)
    }

    /// The world direction of `(u, v)` and `sin(theta)`.
    fn direction(&self, u: f32, v: f32) -> (Vec3, f32) {
        let (sin_t, cos_t) = sin_cos(f64::from(v) * PI64);
        let (sin_p, cos_p) = sin_cos(f64::from(u) * 2.0 * PI64);
        let local = glam::DVec3::new(sin_t * sin_p, cos_t, -sin_t * cos_p);
        ((self.to_world * local).as_vec3().normalize(), sin_t as f32)
    }

    /// The radiance arriving from direction `w` (bilinear between texel centres).
    pub fn le(&self, w: Vec3) -> Rgb {
        let (u, v) = self.uv(w);
        let x = u * self.width as f32 - 0.5;
        let y = (v * self.height as f32 - 0.5).clamp(0.0, (self.height - 1) as f32);
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let texel = |i: f32, j: f32| {
            let i = (i as i64).rem_euclid(self.width as i64) as usize;
            let j = (j as usize).min(self.height - 1);
            self.texels[j * self.width + i]
        };
        let top = texel(x0, y0) * (1.0 - fx) + texel(x0 + 1.0, y0) * fx;
        let bottom = texel(x0, y0 + 1.0) * (1.0 - fx) + texel(x0 + 1.0, y0 + 1.0) * fx;
        (top * (1.0 - fy) + bottom * fy).max(Rgb::ZERO)
    }

    /// A direction drawn from the distribution, and its solid-angle pdf; `None` at a pole
    /// (`sin(theta) = 0`, a set of measure zero).
    pub fn sample(&self, u: (f32, f32)) -> Option<(Vec3, f32)> {
        let j = self
            .marginal_cdf
            .partition_point(|&c| c <= u.1)
            .min(self.height - 1);
        let j = (j..self.height).find(|&r| self.marginal[r] > 0.0)?;
        let start = if j == 0 {
            0.0
        } else {
            self.marginal_cdf[j - 1]
        };
        let fv = ((u.1 - start) / self.marginal[j]).clamp(0.0, 1.0);
        let row = &self.conditional[j * self.width..(j + 1) * self.width];
        let i = row.partition_point(|&c| c <= u.0).min(self.width - 1);
        let i = (i..self.width)
            .find(|&c| self.probability[j * self.width + c] > 0.0)
            .unwrap_or(i);
        let lo = if i == 0 { 0.0 } else { row[i - 1] };
        let step = row[i] - lo;
        let fu = if step > 0.0 {
            ((u.0 - lo) / step).clamp(0.0, 1.0)
        } else {
            0.5
        };
        let uu = ((i as f32 + fu) / self.width as f32).min(1.0 - f32::EPSILON);
        let vv = (j as f32 + fv) / self.height as f32;
        let (w, sin) = self.direction(uu, vv);
        let pdf = self.pdf_texel(i, j, sin);
        (pdf > 0.0).then_some((w, pdf))
    }

    /// The solid-angle pdf of `w` under [`EnvMap::sample`].
    pub fn pdf(&self, w: Vec3) -> f32 {
        let (u, v) = self.uv(w);
        let i = ((u * self.width as f32) as usize).min(self.width - 1);
        let j = ((v * self.height as f32) as usize).min(self.height - 1);
        let sin = crate::math::sin(f64::from(v) * PI64) as f32;
        self.pdf_texel(i, j, sin)
    }

    fn pdf_texel(&self, i: usize, j: usize, sin: f32) -> f32 {
        if !(sin > 0.0) {
            return 0.0;
        }
        // p(u, v) = P(texel) W H; dw = 2 pi^2 sin(theta) du dv.
        let p_uv = self.probability[j * self.width + i] * (self.width * self.height) as f32;
        p_uv / (2.0 * std::f32::consts::PI * std::f32::consts::PI * sin)
    }

    /// `integral L dw` per channel.
    pub fn integral(&self) -> Rgb {
        self.integral
    }

    pub fn dims(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The map's rotation (its frame to the world).
    pub fn rotation(&self) -> DMat3 {
        self.to_world
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Domain, Rng};
    use crate::sampler::Sampler;

    fn map(width: u32, height: u32, f: impl Fn(u32, u32) -> Rgb, rotation: DMat3) -> EnvMap {
        let mut image = Image::new(width, height);
        for j in 0..height {
            for i in 0..width {
                image.pixels[(j * width + i) as usize] = f(i, j);
            }
        }
        EnvMap::new(PathBuf::new(), &image, 1.0, rotation).unwrap()
    }

    /// A chi-square test of the sampling against its pdf over a grid of direction cells (as
    /// pbrt-v4 and Mitsuba 3 test theirs), and `E[L / pdf]` against the map's integral.
    #[test]
    fn sampling_matches_its_pdf_by_chi_square() {
        let m = map(
            16,
            8,
            |i, j| Rgb::splat(if (i / 4 + j / 2) % 2 == 0 { 4.0 } else { 0.25 } + i as f32 * 0.1),
            DMat3::from_mat4(crate::math::rotation_degrees(glam::DVec3::Y, 40.0)),
        );
        let (nu, nv) = (24usize, 12usize);
        let n = 400_000;
        let mut counts = vec![0u32; nu * nv];
        let mut s = Sampler::independent(Rng::new(3, Domain::Test, 0));
        let mut estimate = glam::DVec3::ZERO;
        for _ in 0..n {
            let (w, pdf) = m.sample(s.next_2d()).unwrap();
            assert!((pdf / m.pdf(w) - 1.0).abs() < 1e-3, "{pdf} vs {}", m.pdf(w));
            estimate += (m.le(w) / pdf).as_dvec3() / n as f64;
            // Cells in the world's own lat-long frame.
            let (cu, cv) = (
                ((atan2(w.x as f64, -w.z as f64) / (2.0 * PI64)).rem_euclid(1.0) * nu as f64)
                    as usize,
                ((crate::math::acos(w.y.clamp(-1.0, 1.0) as f64) / PI64) * nv as f64) as usize,
            );
            counts[cv.min(nv - 1) * nu + cu.min(nu - 1)] += 1;
        }
        // Expected counts: the pdf integrated over each cell (midpoint rule on a fine grid).
        let mut chi2 = 0.0f64;
        let mut cells = 0;
        let sub = 16;
        for cv in 0..nv {
            for cu in 0..nu {
                let mut p = 0.0f64;
                for b in 0..sub {
                    for a in 0..sub {
                        let u = (cu as f64 + (a as f64 + 0.5) / sub as f64) / nu as f64;
                        let v = (cv as f64 + (b as f64 + 0.5) / sub as f64) / nv as f64;
                        let (st, ct) = sin_cos(v * PI64);
                        let (sp, cp) = sin_cos(u * 2.0 * PI64);
                        let w = Vec3::new((st * sp) as f32, ct as f32, (-st * cp) as f32);
                        let d_omega = 2.0 * PI64 * PI64 * st / (nu * nv * sub * sub) as f64;
                        p += m.pdf(w) as f64 * d_omega;
                    }
                }
                let expected = p * n as f64;
                if expected > 5.0 {
                    let d = counts[cv * nu + cu] as f64 - expected;
                    chi2 += d * d / expected;
                    cells += 1;
                }
            }
        }
        // 99.9% quantile of chi^2 with ~cells degrees of freedom: cells + 3.1 sqrt(2 cells) + 10.
        let bound = cells as f64 + 3.1 * (2.0 * cells as f64).sqrt() + 10.0;
        assert!(
            chi2 < bound,
            "chi2 {chi2} over {cells} cells (bound {bound})"
        );
        let integral = m.integral().as_dvec3();
        // The bilinear radiance's integral differs from the texel sum by the interpolation.
        assert!(
            ((estimate - integral) / integral).abs().max_element() < 0.02,
            "{estimate} vs {integral}"
        );
    }

    /// The lookup follows Mitsuba 3's convention: +y is the top row, -z the centre column.
    #[test]
    fn directions_land_on_their_texels() {
        let m = map(
            4,
            2,
            |i, j| Rgb::new(i as f32, j as f32, 1.0),
            DMat3::IDENTITY,
        );
        // Straight up: the top row (j = 0), v clamped to its centre.
        assert_eq!(m.le(Vec3::Y).y, 0.0);
        assert_eq!(m.le(-Vec3::Y).y, 1.0);
        // u = atan2(x, -z) / 2 pi: along -z u = 0, the seam between columns 3 and 0.
        let seam = m.le(Vec3::new(0.0, 0.0, -1.0));
        assert!((seam.x - 1.5).abs() < 1e-5, "{seam}");
        // Along +x u = 1/4: the boundary of columns 0 and 1 (centres at 1/8 and 3/8).
        let east = m.le(Vec3::X);
        assert!((east.x - 0.5).abs() < 1e-5, "{east}");
    }
}
