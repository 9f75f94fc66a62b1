//! `<texture>` -> a beamrad texture table (`reflectance = { bitmap = ... }` or
//! `{ checkerboard = ... }`, see the scene format's texture keys).
//!
//! - `bitmap`: `filename` (found by the file resolver), `filter_type` (`bilinear`, Mitsuba
//!   3's default, or `nearest`; 0.6's `ewa` and `trilinear` become bilinear, a warning: no
//!   mip-mapping), `wrap_mode` (`repeat`, `clamp`, `mirror`), `raw` (8-bit values used as
//!   stored), `to_uv` (Mitsuba 3) or 0.6's `uoffset`, `voffset`, `uscale`, `vscale`.
//! - `checkerboard`: `color0` (default 0.4), `color1` (default 0.2), `to_uv` or the 0.6
//!   offsets and scales.

use glam::DVec3;

pub(super) use super::colour::{Colour, TextureSpec};
use super::document::Element;
use super::plugin::{canonical, Plugin, Reader, Result};

const IDENTITY: [f64; 6] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0];

/// The `(u, v)` map of a texture: Mitsuba 3's `to_uv` (the 2D affine part of the 4x4 the
/// `<transform>` builds) or 0.6's `uoffset`, `voffset`, `uscale`, `vscale`.
fn to_uv(p: &Plugin<'_, '_>) -> Result<[f64; 6]> {
    if let Some((t, _)) = p.transform("to_uv")? {
        let m = t.matrix;
        return Ok([
            m.x_axis.x, m.y_axis.x, m.w_axis.x, m.x_axis.y, m.y_axis.y, m.w_axis.y,
        ]);
    }
    let su = p.float_or("uscale", 1.0)?;
    let sv = p.float_or("vscale", 1.0)?;
    let ou = p.float_or("uoffset", 0.0)?;
    let ov = p.float_or("voffset", 0.0)?;
    // Mitsuba 0.6: uv' = uv * scale + offset.
    Ok(if (su, sv, ou, ov) == (1.0, 1.0, 0.0, 0.0) {
        IDENTITY
    } else {
        [su, 0.0, ou, 0.0, sv, ov]
    })
}

/// Reads the `<texture>` `el`.
pub(super) fn texture<'d>(r: &Reader<'d>, el: &'d Element) -> Result<TextureSpec> {
    let p = Plugin::new(r, el)?;
    let spec = match p.ty.as_str() {
        "bitmap" => {
            let (name, _) = p
                .string("filename")?
                .ok_or_else(|| p.error("a bitmap needs a `filename`"))?;
            let filter = match p.string("filter_type")? {
                None | Some(("bilinear", _)) => "bilinear",
                Some(("nearest", _)) => "nearest",
                Some((f @ ("ewa" | "trilinear"), f_el)) => {
                    r.warn(
                        f_el,
                        format!("filter_type \"{f}\": beamrad filters bilinearly (no mip-maps)"),
                    );
                    "bilinear"
                }
                Some((other, f_el)) => {
                    return Err(r.error(
                        f_el,
                        format!("unknown filter_type \"{other}\" (bilinear, nearest)"),
                    ))
                }
            };
            let wrap = match p.string("wrap_mode")? {
                None | Some(("repeat", _)) => "repeat",
                Some(("clamp", _)) => "clamp",
                Some(("mirror", _)) => "mirror",
                Some((other, w_el)) => {
                    return Err(r.error(
                        w_el,
                        format!("wrap_mode \"{other}\" is not supported (repeat, clamp, mirror)"),
                    ))
                }
            };
            for uv in ["wrap_mode_u", "wrap_mode_v"] {
                if let Some((_, w_el)) = p.string(uv)? {
                    return Err(r.error(
                        w_el,
                        "separate wrap modes along u and v are not supported: give `wrapMode`",
                    ));
                }
            }
            let raw = p.boolean("raw")?.is_some_and(|(b, _)| b);
            if let Some((g, g_el)) = p.float("gamma")? {
                if g != 0.0 {
                    return Err(r.error(
                        g_el,
                        "a bitmap's gamma override is not supported: 8-bit images are sRGB \
                         (or `raw`), float images linear",
                    ));
                }
            }
            p.ignore(
                &["max_anisotropy", "cache", "format", "accel", "channel"],
                "not used by beamrad's bilinear lookup",
            );
            let to_uv = to_uv(&p)?;
            let file = r.doc.resolve(name);
            p.note(format!("-> bitmap texture `{file}`, {filter}, {wrap}"));
            TextureSpec::Bitmap {
                file,
                filter,
                wrap,
                raw,
                to_uv,
            }
        }
        "checkerboard" => {
            let colour = |name: &str, default: f64| -> Result<DVec3> {
                Ok(p.spectrum(name)?.map_or(DVec3::splat(default), |(c, _)| c))
            };
            let color0 = colour("color0", 0.4)?;
            let color1 = colour("color1", 0.2)?;
            let to_uv = to_uv(&p)?;
            p.note(format!("-> checkerboard {color0} / {color1}"));
            TextureSpec::Checkerboard {
                color0,
                color1,
                to_uv,
            }
        }
        other => {
            return Err(p.error(format!(
                "texture type \"{other}\" is not supported (beamrad reads bitmap and checkerboard)"
            )))
        }
    };
    p.finish()?;
    Ok(spec)
}

/// The reader's textures: each `<texture>` element read once, by its index.
impl<'d> Reader<'d> {
    /// The texture of `el`, read once: its index in [`Reader::textures`].
    pub(super) fn texture(&self, el: &'d Element) -> Result<usize> {
        if let Some(i) = self
            .textures
            .borrow()
            .iter()
            .position(|(_, e)| std::ptr::eq(*e, el))
        {
            return Ok(i);
        }
        let spec = texture(self, el)?;
        let mut all = self.textures.borrow_mut();
        all.push((spec, el));
        Ok(all.len() - 1)
    }

    /// The textures read, in the order their indices give, with their elements.
    pub fn textures(&self) -> Vec<(TextureSpec, &'d Element)> {
        self.textures.borrow().clone()
    }
}

impl<'d> Plugin<'_, 'd> {
    /// A colour or a texture: a `<texture>` (or a `<ref>` to one) named `name`, else
    /// [`spectrum`](Self::spectrum).
    pub fn colour(&self, name: &str) -> Result<Option<(Colour, &'d Element)>> {
        let named = self
            .children()?
            .into_iter()
            .find(|(_, c)| c.name.is_some_and(|n| canonical(c.written, n) == name));
        if let Some((i, c)) = named {
            if c.el.name == "texture" {
                self.used.borrow_mut()[i] = true;
                let index = self.r.texture(c.el)?;
                return Ok(Some((Colour::Texture(index), c.written)));
            }
        }
        Ok(self.spectrum(name)?.map(|(c, el)| (Colour::Rgb(c), el)))
    }
}
