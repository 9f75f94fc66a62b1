//! `<bsdf>` -> `[[material]]`: `diffuse`, `dielectric`, `conductor` and `roughconductor`
//! (as mirrors), `twosided` around those, and `null` (no surface: a medium boundary).
//!
//! - `diffuse` (`reflectance`, default 0.5) is exact on its front side. Mitsuba's diffuse is
//!   one-sided (black behind its normal) unless wrapped in `twosided`; beamrad's reflects on
//!   both sides, so a bare `diffuse` gets a warning.
//! - `dielectric`: `ior = intIOR / extIOR` (Mitsuba's relative index; named indices such as
//!   `"bk7"` from Mitsuba's table, default bk7 inside and air outside).
//! - `thindielectric`: the same indices, as beamrad's thin dielectric (a slab's reflectance
//!   `2R / (1 + R)`, straight transmission): Mitsuba's model exactly.
//! - `conductor`, `roughconductor`: beamrad's conductor with `eta`, `k` relative to
//!   `extEta` (the exact Fresnel term), or a named metal (`material`: Ag, Al, Au and Cu from
//!   beamrad's RGB table; 0.6's default is Cu, Mitsuba 3's `none`, a perfect reflector; other
//!   names become `none` with a warning), times `specular_reflectance` (a colour or a
//!   texture); rough ones with `distribution` (beckmann, Mitsuba's default, or ggx) and
//!   `alpha` (default 0.1) or `alpha_u`, `alpha_v`.
//! - `roughdielectric`: beamrad's rough dielectric, `ior = intIOR / extIOR`, the same
//!   roughness parameters.
//! - `plastic`, `roughplastic`: beamrad's plastic, `ior = intIOR / extIOR` (default
//!   polypropylene in air), `diffuse_reflectance` (0.5, or a texture),
//!   `specular_reflectance` (1); `nonlinear` is refused.

use glam::DVec3;

use super::document::Element;
use super::plugin::{Plugin, Reader, Result};
use super::texture::Colour;

/// What a `<bsdf>` becomes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Kind {
    Diffuse(Colour),
    /// `roughdiffuse`: reflectance, alpha, the fast approximation.
    RoughDiffuse(Colour, f64, bool),
    Dielectric(f64, GlassTint),
    ThinDielectric(f64, GlassTint),
    Conductor {
        eta: DVec3,
        k: DVec3,
        specular: Colour,
        roughness: Option<Rough>,
    },
    RoughDielectric {
        ior: f64,
        roughness: Rough,
        tint: GlassTint,
    },
    Plastic {
        ior: f64,
        diffuse: Colour,
        specular: DVec3,
        roughness: Option<Rough>,
    },
    /// `null`: no surface at all.
    Null,
}

/// A dielectric's `specular_reflectance` and `specular_transmittance` (white: clear).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct GlassTint {
    pub reflectance: Colour,
    pub transmittance: Colour,
}

/// A microfacet roughness: the distribution's name as beamrad spells it, and alpha along
/// the two tangents.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Rough {
    pub distribution: &'static str,
    pub alpha_u: f64,
    pub alpha_v: f64,
}

#[derive(Clone, Copy, Debug)]
pub(super) struct Material<'d> {
    pub kind: Kind,
    /// The element the value (reflectance, ior) came from, for messages.
    pub value_el: &'d Element,
}

/// Named indices of refraction from Mitsuba's table (Hecht, *Optics*; ~589 nm, 0-20 C).
const IOR: &[(&str, f64)] = &[
    ("vacuum", 1.0),
    ("helium", 1.000036),
    ("hydrogen", 1.000132),
    ("air", 1.000277),
    ("carbon dioxide", 1.00045),
    ("water", 1.3330),
    ("acetone", 1.36),
    ("ethanol", 1.361),
    ("carbon tetrachloride", 1.461),
    ("glycerol", 1.4729),
    ("benzene", 1.501),
    ("silicone oil", 1.52045),
    ("bromine", 1.661),
    ("water ice", 1.31),
    ("fused quartz", 1.458),
    ("pyrex", 1.470),
    ("acrylic glass", 1.49),
    ("polypropylene", 1.49),
    ("bk7", 1.5046),
    ("sodium chloride", 1.544),
    ("amber", 1.55),
    ("pet", 1.5750),
    ("diamond", 2.419),
];

const SUPPORTED: &str =
    "diffuse, roughdiffuse, dielectric, thindielectric, roughdielectric, conductor, \
     roughconductor, plastic, roughplastic, twosided, null";

/// Reads the `<bsdf>` `el`.
pub(super) fn bsdf<'d>(r: &Reader<'d>, el: &'d Element) -> Result<Material<'d>> {
    read(r, el, false)
}

fn read<'d>(r: &Reader<'d>, el: &'d Element, two_sided: bool) -> Result<Material<'d>> {
    let p = Plugin::new(r, el)?;
    let m = match p.ty.as_str() {
        "diffuse" => {
            let (c, c_el) = p
                .colour("reflectance")?
                .unwrap_or((Colour::Rgb(DVec3::splat(0.5)), el));
            if !two_sided {
                p.warn(
                    "Mitsuba's diffuse is black seen from behind its normal; beamrad's \
                     reflects on both sides (the same wherever only the front is seen and lit)",
                );
            }
            match c {
                Colour::Rgb(c) => p.note(format!("-> diffuse, reflectance {c}")),
                Colour::Texture(_) => p.note("-> diffuse, reflectance textured"),
            }
            Material {
                kind: Kind::Diffuse(c),
                value_el: c_el,
            }
        }
        "roughdiffuse" => {
            let (c, c_el) = p
                .colour("reflectance")?
                .unwrap_or((Colour::Rgb(DVec3::splat(0.5)), el));
            let alpha = p.float_or("alpha", 0.2)?;
            let fast = p.boolean("use_fast_approx")?.is_some_and(|(b, _)| b);
            if !two_sided {
                p.warn(
                    "Mitsuba's roughdiffuse is black seen from behind its normal; beamrad's \
                     reflects on both sides",
                );
            }
            p.note(format!("-> rough diffuse (Oren-Nayar), alpha {alpha}"));
            Material {
                kind: Kind::RoughDiffuse(c, alpha, fast),
                value_el: c_el,
            }
        }
        "plastic" | "roughplastic" => {
            let (int, int_el) = ior(&p, "int_ior", "polypropylene")?;
            let (ext, _) = ior(&p, "ext_ior", "air")?;
            let (diffuse, _) = p
                .colour("diffuse_reflectance")?
                .unwrap_or((Colour::Rgb(DVec3::splat(0.5)), el));
            let specular = match p.colour("specular_reflectance")? {
                None => DVec3::ONE,
                Some((Colour::Rgb(c), _)) => c,
                Some((Colour::Texture(_), t_el)) => {
                    return Err(r.error(
                        t_el,
                        "a textured specular reflectance on a plastic is not supported (its \
                         diffuse reflectance may be textured)",
                    ))
                }
            };
            if let Some((true, n_el)) = p.boolean("nonlinear")? {
                return Err(r.error(
                    n_el,
                    "nonlinear plastic (internal scattering that shifts the colour) is not \
                     supported: beamrad's plastic is Mitsuba's default, nonlinear = false",
                ));
            }
            let roughness = if p.ty == "roughplastic" {
                Some(roughness(&p, false)?)
            } else {
                None
            };
            if !two_sided {
                p.warn(
                    "Mitsuba's plastic is black seen from behind its normal; beamrad's \
                     reflects on both sides",
                );
            }
            let eta = int / ext;
            p.note(format!("-> plastic, ior {int} / {ext} = {eta}"));
            Material {
                kind: Kind::Plastic {
                    ior: eta,
                    diffuse,
                    specular,
                    roughness,
                },
                value_el: int_el.unwrap_or(el),
            }
        }
        "roughdielectric" => {
            let (int, int_el) = ior(&p, "int_ior", "bk7")?;
            let (ext, _) = ior(&p, "ext_ior", "air")?;
            let tint = glass_tint(&p)?;
            let roughness = roughness(&p, true)?;
            let eta = int / ext;
            p.note(format!("-> rough dielectric, ior {int} / {ext} = {eta}"));
            Material {
                kind: Kind::RoughDielectric {
                    ior: eta,
                    roughness,
                    tint,
                },
                value_el: int_el.unwrap_or(el),
            }
        }
        "dielectric" | "thindielectric" => {
            let (int, int_el) = ior(&p, "int_ior", "bk7")?;
            let (ext, _) = ior(&p, "ext_ior", "air")?;
            let tint = glass_tint(&p)?;
            let eta = int / ext;
            let (kind, name) = if p.ty == "thindielectric" {
                (Kind::ThinDielectric(eta, tint), "thin dielectric")
            } else {
                (Kind::Dielectric(eta, tint), "dielectric")
            };
            p.note(format!("-> {name}, ior {int} / {ext} = {eta}"));
            Material {
                kind,
                value_el: int_el.unwrap_or(el),
            }
        }
        "conductor" | "roughconductor" => conductor(&p, two_sided)?,
        "twosided" => {
            if two_sided {
                return Err(p.error("a twosided inside a twosided"));
            }
            let inner = p.take("bsdf")?;
            let [child] = inner[..] else {
                return Err(p.error(
                    "a twosided with two BSDFs (front and back): beamrad surfaces have one \
                     BSDF for both sides",
                ));
            };
            let inner_ty = child
                .el
                .attr("type")
                .unwrap_or_default()
                .to_ascii_lowercase();
            if !matches!(
                inner_ty.as_str(),
                "diffuse"
                    | "roughdiffuse"
                    | "conductor"
                    | "roughconductor"
                    | "plastic"
                    | "roughplastic"
            ) {
                return Err(r.error(
                    child.written,
                    format!(
                        "twosided around \"{inner_ty}\": beamrad makes diffuse, conductor and \
                         plastic surfaces two-sided"
                    ),
                ));
            }
            p.finish()?;
            p.note("-> the inner BSDF on both sides (as beamrad's surfaces are)");
            return read(r, child.el, true);
        }
        "null" => {
            p.note("-> no surface (a medium boundary)");
            Material {
                kind: Kind::Null,
                value_el: el,
            }
        }
        other => {
            return Err(p.error(format!(
                "BSDF type \"{other}\" is not supported (beamrad renders {SUPPORTED})"
            )))
        }
    };
    p.finish()?;
    Ok(m)
}

/// An index of refraction: a number or one of Mitsuba's names.
fn ior<'d>(p: &Plugin<'_, 'd>, key: &str, default: &str) -> Result<(f64, Option<&'d Element>)> {
    let Some(e) = p.prop(key) else {
        return Ok((named_ior(default).unwrap_or(1.0), None));
    };
    let v = match e.name.as_str() {
        "float" | "integer" => {
            let t = e.attr("value").unwrap_or_default();
            super::plugin::number(t).map_err(|m| p.r.error(e, m))?
        }
        "string" => {
            let name = e.attr("value").unwrap_or_default();
            named_ior(name).ok_or_else(|| {
                let names: Vec<&str> = IOR.iter().map(|(n, _)| *n).collect();
                p.r.error(
                    e,
                    format!(
                        "unknown index of refraction \"{name}\" (Mitsuba's names: {})",
                        names.join(", ")
                    ),
                )
            })?
        }
        _ => {
            return Err(p
                .r
                .error(e, "expected a <float> or a <string> naming a material"))
        }
    };
    if !(v > 0.0) {
        return Err(p
            .r
            .error(e, format!("an index of refraction must be > 0, found {v}")));
    }
    Ok((v, Some(e)))
}

fn named_ior(name: &str) -> Option<f64> {
    let lower = name.trim().to_ascii_lowercase();
    IOR.iter().find(|(n, _)| *n == lower).map(|&(_, v)| v)
}

/// A dielectric's `specular_reflectance` and `specular_transmittance` (colours or
/// textures; default white, clear glass).
fn glass_tint(p: &Plugin<'_, '_>) -> Result<GlassTint> {
    let white = Colour::Rgb(DVec3::ONE);
    Ok(GlassTint {
        reflectance: p.colour("specular_reflectance")?.map_or(white, |(c, _)| c),
        transmittance: p
            .colour("specular_transmittance")?
            .map_or(white, |(c, _)| c),
    })
}

/// A rough BSDF's `distribution` (default beckmann) and `alpha` (default 0.1) or `alpha_u`
/// and `alpha_v`; unless `anisotropic_ok`, unequal ones are refused (as Mitsuba's roughplastic does).
fn roughness(p: &Plugin<'_, '_>, anisotropic_ok: bool) -> Result<Rough> {
    let distribution = match p.string("distribution")? {
        None | Some(("beckmann", _)) => "beckmann",
        Some(("ggx", _)) => "ggx",
        Some((other, d_el)) => {
            return Err(p.r.error(
                d_el,
                format!("microfacet distribution \"{other}\" is not supported (beckmann, ggx)"),
            ))
        }
    };
    let (alpha_u, alpha_v) = match (p.float("alpha")?, p.float("alpha_u")?, p.float("alpha_v")?) {
        (Some((a, _)), None, None) => (a, a),
        (None, None, None) => (0.1, 0.1),
        (None, Some((u, u_el)), Some((v, _))) => {
            if !anisotropic_ok && u != v {
                return Err(p
                    .r
                    .error(u_el, "an anisotropic roughness is not supported here"));
            }
            (u, v)
        }
        _ => return Err(p.error("give `alpha`, or both `alpha_u` and `alpha_v`")),
    };
    p.ignore(
        &["sample_visible"],
        "beamrad always samples visible normals",
    );
    Ok(Rough {
        distribution,
        alpha_u,
        alpha_v,
    })
}

/// RGB fits of measured metals' complex indices, as `material` names them: beamrad's
/// table (the scene format's `metal`).
fn named_metal(name: &str) -> Option<(DVec3, DVec3)> {
    crate::scene::METALS
        .iter()
        .find(|(n, _, _)| n.eq_ignore_ascii_case(name))
        .map(|(_, e, k)| {
            (
                DVec3::from_array(e.map(f64::from)),
                DVec3::from_array(k.map(f64::from)),
            )
        })
}

fn conductor<'d>(p: &Plugin<'_, 'd>, two_sided: bool) -> Result<Material<'d>> {
    let (specular, specular_el) = p
        .colour("specular_reflectance")?
        .unwrap_or((Colour::Rgb(DVec3::ONE), p.el));
    let eta = p.spectrum("eta")?;
    let k = p.spectrum("k")?;
    let (ext, _) = ior(p, "ext_eta", "air")?;
    let default_material = match p.el.dialect {
        super::document::Dialect::V06 => "Cu",
        super::document::Dialect::V3 => "none",
    };
    let material = match p.string("material")? {
        Some((m, _)) => m.to_string(),
        None => default_material.to_string(),
    };
    let (eta, k) = match (eta, k) {
        (Some((n, _)), Some((k, _))) => (n / ext, k / ext),
        (None, None) if material.eq_ignore_ascii_case("none") => (DVec3::ZERO, DVec3::ZERO),
        (None, None) => match named_metal(&material) {
            Some((n, k)) => (n / ext, k / ext),
            None => {
                p.warn(format!(
                    "the metal \"{material}\" is not in beamrad's table (Ag, Al, Au, Cu): a \
                     perfect reflector times specularReflectance, its colour dropped"
                ));
                (DVec3::ZERO, DVec3::ZERO)
            }
        },
        _ => return Err(p.error("a conductor needs both `eta` and `k`, or neither")),
    };
    let roughness = if p.ty == "roughconductor" {
        Some(roughness(p, true)?)
    } else {
        None
    };
    if !two_sided {
        p.warn("Mitsuba's conductor is black from behind; beamrad's reflects on both sides");
    }
    p.note(format!("-> conductor, eta {eta}, k {k}"));
    Ok(Material {
        kind: Kind::Conductor {
            eta,
            k,
            specular,
            roughness,
        },
        value_el: specular_el,
    })
}
