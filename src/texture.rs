//! Surface textures: a colour looked up at a hit's `(u, v)`, for a material's reflectance.
//!
//! Conventions are Mitsuba 3's, so ported scenes look the same: `v = 0` is the image's top
//! row (an OBJ file's `vt` are flipped on loading, as Mitsuba's `flip_tex_coords` does by
//! default), texel centres sit at `(i + 0.5) / width`, lookups repeat outside `[0, 1)`,
//! and a `to_uv` transform maps the hit's `(u, v)` before the lookup. 8-bit images (PNG,
//! JPEG) are sRGB-decoded to linear values on reading ([`crate::image::Image::read`]).

use std::path::PathBuf;

use crate::image::Image;
use crate::math::Rgb;

/// An affine map of texture coordinates, `(u', v') = (a u + b v + c, d u + e v + f)`: the
/// top two rows of Mitsuba's 3x3 `to_uv` matrix.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UvTransform(pub [f32; 6]);

impl UvTransform {
    pub const IDENTITY: UvTransform = UvTransform([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);

    /// Scale then offset: `(s_u u + o_u, s_v v + o_v)`.
    pub fn scale_offset(scale: [f32; 2], offset: [f32; 2]) -> UvTransform {
        UvTransform([scale[0], 0.0, offset[0], 0.0, scale[1], offset[1]])
    }

    pub fn apply(&self, uv: [f32; 2]) -> [f32; 2] {
        let [a, b, c, d, e, f] = self.0;
        [a * uv[0] + b * uv[1] + c, d * uv[0] + e * uv[1] + f]
    }
}

impl Default for UvTransform {
    fn default() -> Self {
        UvTransform::IDENTITY
    }
}

/// How a bitmap is read between texel centres.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Filter {
    /// Bilinear interpolation of the four nearest texels (Mitsuba's default).
    Bilinear,
    /// The texel the point falls in.
    Nearest,
}

/// How a bitmap continues outside `[0, 1)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wrap {
    /// Tiled (Mitsuba's default).
    Repeat,
    /// The edge texels extended.
    Clamp,
    /// Tiled with every other copy mirrored.
    Mirror,
}

impl Wrap {
    /// The texel index `i` lands on in a row or column of `n`.
    fn index(self, i: i64, n: i64) -> i64 {
        match self {
            Wrap::Repeat => i.rem_euclid(n),
            Wrap::Clamp => i.clamp(0, n - 1),
            Wrap::Mirror => {
                let j = i.rem_euclid(2 * n);
                if j < n {
                    j
                } else {
                    2 * n - 1 - j
                }
            }
        }
    }
}

/// A colour over a surface's texture coordinates.
#[derive(Clone, Debug, PartialEq)]
pub enum Texture {
    /// An image (`type = "bitmap"`), linear RGB, repeated outside `[0, 1)`.
    Bitmap {
        file: PathBuf,
        width: usize,
        height: usize,
        /// Row-major from the top row, linear RGB.
        texels: Vec<Rgb>,
        filter: Filter,
        wrap: Wrap,
        to_uv: UvTransform,
    },
    /// Mitsuba's `checkerboard`: `color0` where the fractional parts of `u` and `v` are on
    /// the same side of 1/2, `color1` elsewhere (two squares per unit along each axis).
    Checkerboard {
        color0: Rgb,
        color1: Rgb,
        to_uv: UvTransform,
    },
}

impl Texture {
    /// A bitmap texture of `image` (already linear).
    pub fn bitmap(
        file: PathBuf,
        image: &Image,
        filter: Filter,
        wrap: Wrap,
        to_uv: UvTransform,
    ) -> Texture {
        Texture::Bitmap {
            file,
            width: image.width as usize,
            height: image.height as usize,
            texels: image.pixels.clone(),
            filter,
            wrap,
            to_uv,
        }
    }

    /// The colour at texture coordinates `uv` (the hit's, before `to_uv`).
    pub fn eval(&self, uv: [f32; 2]) -> Rgb {
        match self {
            Texture::Checkerboard {
                color0,
                color1,
                to_uv,
            } => {
                let [u, v] = to_uv.apply(uv);
                let upper = |x: f32| x - x.floor() > 0.5;
                if upper(u) == upper(v) {
                    *color0
                } else {
                    *color1
                }
            }
            Texture::Bitmap {
                width,
                height,
                texels,
                filter,
                wrap,
                to_uv,
                ..
            } => {
                let [u, v] = to_uv.apply(uv);
                if !(u.is_finite() && v.is_finite()) {
                    return Rgb::ZERO;
                }
                let (w, h) = (*width as i64, *height as i64);
                let texel =
                    |x: i64, y: i64| texels[(wrap.index(y, h) * w + wrap.index(x, w)) as usize];
                // In f64: `u * width` of a far-repeated coordinate keeps its fraction.
                let (x, y) = (u as f64 * w as f64, v as f64 * h as f64);
                match filter {
                    Filter::Nearest => texel(x.floor() as i64, y.floor() as i64),
                    Filter::Bilinear => {
                        let (x, y) = (x - 0.5, y - 0.5);
                        let (x0, y0) = (x.floor(), y.floor());
                        let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
                        let (x0, y0) = (x0 as i64, y0 as i64);
                        let top = texel(x0, y0) * (1.0 - fx) + texel(x0 + 1, y0) * fx;
                        let bottom = texel(x0, y0 + 1) * (1.0 - fx) + texel(x0 + 1, y0 + 1) * fx;
                        top * (1.0 - fy) + bottom * fy
                    }
                }
            }
        }
    }

    /// The largest value of each channel anywhere on the texture (bilinear lookups are
    /// convex combinations of texels, so this bounds every [`eval`](Self::eval)).
    pub fn max(&self) -> Rgb {
        match self {
            Texture::Checkerboard { color0, color1, .. } => color0.max(*color1),
            Texture::Bitmap { texels, .. } => texels.iter().fold(Rgb::ZERO, |m, t| m.max(*t)),
        }
    }

    /// The smallest value of each channel (see [`max`](Self::max)).
    pub fn min(&self) -> Rgb {
        match self {
            Texture::Checkerboard { color0, color1, .. } => color0.min(*color1),
            Texture::Bitmap { texels, .. } => texels
                .iter()
                .fold(Rgb::splat(f32::INFINITY), |m, t| m.min(*t)),
        }
    }

    /// The mean colour over one period of the texture.
    pub fn mean(&self) -> Rgb {
        match self {
            Texture::Checkerboard { color0, color1, .. } => (*color0 + *color1) * 0.5,
            Texture::Bitmap { texels, .. } => {
                let sum = texels
                    .iter()
                    .fold(glam::DVec3::ZERO, |s, t| s + t.as_dvec3());
                (sum / texels.len().max(1) as f64).as_vec3()
            }
        }
    }
}

/// A material's colour: a constant or a texture.
#[derive(Clone, Debug, PartialEq)]
pub enum SurfaceColour {
    Constant(Rgb),
    Texture(std::sync::Arc<Texture>),
}

impl SurfaceColour {
    /// The colour at `uv`.
    pub fn eval(&self, uv: [f32; 2]) -> Rgb {
        match self {
            SurfaceColour::Constant(c) => *c,
            SurfaceColour::Texture(t) => t.eval(uv),
        }
    }

    /// The largest value of each channel anywhere.
    pub fn max(&self) -> Rgb {
        match self {
            SurfaceColour::Constant(c) => *c,
            SurfaceColour::Texture(t) => t.max(),
        }
    }

    /// The constant, or the texture's mean (what a renderer that cannot look it up uses).
    pub fn mean(&self) -> Rgb {
        match self {
            SurfaceColour::Constant(c) => *c,
            SurfaceColour::Texture(t) => t.mean(),
        }
    }

    pub fn is_textured(&self) -> bool {
        matches!(self, SurfaceColour::Texture(_))
    }
}

impl From<Rgb> for SurfaceColour {
    fn from(c: Rgb) -> Self {
        SurfaceColour::Constant(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_by_two() -> Texture {
        // Top row: red, green; bottom row: blue, white.
        let texels = vec![Rgb::X, Rgb::Y, Rgb::Z, Rgb::ONE];
        Texture::Bitmap {
            file: PathBuf::new(),
            width: 2,
            height: 2,
            texels,
            filter: Filter::Bilinear,
            wrap: Wrap::Repeat,
            to_uv: UvTransform::IDENTITY,
        }
    }

    #[test]
    fn bilinear_lookup_hits_texel_centres_and_blends_between_them() {
        let t = two_by_two();
        assert_eq!(t.eval([0.25, 0.25]), Rgb::X, "v = 0 is the top row");
        assert_eq!(t.eval([0.75, 0.25]), Rgb::Y);
        assert_eq!(t.eval([0.25, 0.75]), Rgb::Z);
        assert_eq!(t.eval([0.75, 0.75]), Rgb::ONE);
        // Half way between the top two centres.
        assert!((t.eval([0.5, 0.25]) - Rgb::new(0.5, 0.5, 0.0)).length() < 1e-6);
        // The middle of the image: the mean of all four.
        assert!((t.eval([0.5, 0.5]) - Rgb::new(0.5, 0.5, 0.5)).length() < 1e-6);
        // Repeats: one period on, and across the seam (u = 0 blends the last column in).
        assert_eq!(t.eval([1.25, -0.75]), Rgb::X);
        assert!((t.eval([0.0, 0.25]) - Rgb::new(0.5, 0.5, 0.0)).length() < 1e-6);
        assert_eq!(t.mean(), Rgb::splat(0.5));
        assert_eq!(t.max(), Rgb::ONE);
        assert_eq!(t.min(), Rgb::ZERO);
        assert_eq!(t.eval([f32::NAN, 0.0]), Rgb::ZERO);
    }

    #[test]
    fn nearest_lookup_and_to_uv() {
        let Texture::Bitmap {
            file,
            width,
            height,
            texels,
            ..
        } = two_by_two()
        else {
            unreachable!()
        };
        let t = Texture::Bitmap {
            file,
            width,
            height,
            texels,
            filter: Filter::Nearest,
            wrap: Wrap::Repeat,
            // Twice the tiling, moved a quarter along u.
            to_uv: UvTransform::scale_offset([2.0, 2.0], [0.25, 0.0]),
        };
        // u' = 2 (0.1) + 0.25 = 0.45 -> left column; v' = 0.2 -> top row.
        assert_eq!(t.eval([0.1, 0.1]), Rgb::X);
        // u' = 0.85 -> right column.
        assert_eq!(t.eval([0.3, 0.1]), Rgb::Y);
    }

    #[test]
    fn clamp_and_mirror_wrap_as_named() {
        assert_eq!(Wrap::Clamp.index(-3, 4), 0);
        assert_eq!(Wrap::Clamp.index(9, 4), 3);
        assert_eq!(Wrap::Repeat.index(-1, 4), 3);
        // 0 1 2 3 | 3 2 1 0 | 0 1 ...
        let mirrored: Vec<i64> = (-2..10).map(|i| Wrap::Mirror.index(i, 4)).collect();
        assert_eq!(mirrored, vec![1, 0, 0, 1, 2, 3, 3, 2, 1, 0, 0, 1]);
    }

    #[test]
    fn checkerboard_alternates_by_halves_as_mitsuba() {
        let t = Texture::Checkerboard {
            color0: Rgb::splat(0.4),
            color1: Rgb::splat(0.2),
            to_uv: UvTransform::IDENTITY,
        };
        assert_eq!(t.eval([0.25, 0.25]), Rgb::splat(0.4));
        assert_eq!(t.eval([0.75, 0.25]), Rgb::splat(0.2));
        assert_eq!(t.eval([0.25, 0.75]), Rgb::splat(0.2));
        assert_eq!(t.eval([0.75, 0.75]), Rgb::splat(0.4));
        assert_eq!(t.eval([-0.25, 0.25]), Rgb::splat(0.2), "repeats below 0");
        assert!((t.mean() - Rgb::splat(0.3)).length() < 1e-7);
    }
}
