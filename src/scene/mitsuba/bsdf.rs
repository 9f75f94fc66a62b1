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
//! - `conductor`: a mirror of reflectance `specularReflectance` times the normal-incidence
//!   Fresnel reflectance `((n-1)^2 + k^2) / ((n+1)^2 + k^2)` of `eta`/`k` when given (the
//!   angular falloff is dropped, a warning); a named metal (`material`, 0.6's default `Cu`) is
//!   not tabulated: its colour is dropped, a warning; `material="none"` is exact.
//!   `roughconductor` is the same mirror, its roughness dropped (a warning).

use glam::DVec3;

use super::document::Element;
use super::plugin::{Plugin, Reader, Result};

/// What a `<bsdf>` becomes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Kind {
    Diffuse(DVec3),
    Mirror(DVec3),
    Dielectric(f64),
    ThinDielectric(f64),
    /// `null`: no surface at all.
    Null,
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
    "diffuse, dielectric, thindielectric, conductor, roughconductor, twosided, null";

/// Reads the `<bsdf>` `el`.
pub(super) fn bsdf<'d>(r: &Reader<'d>, el: &'d Element) -> Result<Material<'d>> {
    read(r, el, false)
}

fn read<'d>(r: &Reader<'d>, el: &'d Element, two_sided: bool) -> Result<Material<'d>> {
    let p = Plugin::new(r, el)?;
    let m = match p.ty.as_str() {
        "diffuse" => {
            let (c, c_el) = p
                .spectrum("reflectance")?
                .unwrap_or((DVec3::splat(0.5), el));
            if !two_sided {
                p.warn(
                    "Mitsuba's diffuse is black seen from behind its normal; beamrad's \
                     reflects on both sides (the same wherever only the front is seen and lit)",
                );
            }
            p.note(format!("-> diffuse, reflectance {c}"));
            Material {
                kind: Kind::Diffuse(c),
                value_el: c_el,
            }
        }
        "dielectric" | "thindielectric" => {
            let (int, int_el) = ior(&p, "int_ior", "bk7")?;
            let (ext, _) = ior(&p, "ext_ior", "air")?;
            for key in ["specular_reflectance", "specular_transmittance"] {
                if let Some((c, c_el)) = p.spectrum(key)? {
                    if c != DVec3::ONE {
                        return Err(r.error(
                            c_el,
                            "a tinted dielectric is not supported: beamrad's glass is clear",
                        ));
                    }
                }
            }
            let eta = int / ext;
            let (kind, name) = if p.ty == "thindielectric" {
                (Kind::ThinDielectric(eta), "thin dielectric")
            } else {
                (Kind::Dielectric(eta), "dielectric")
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
                "diffuse" | "conductor" | "roughconductor"
            ) {
                return Err(r.error(
                    child.written,
                    format!(
                        "twosided around \"{inner_ty}\": beamrad makes diffuse and conductor \
                         surfaces two-sided"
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

fn conductor<'d>(p: &Plugin<'_, 'd>, two_sided: bool) -> Result<Material<'d>> {
    let (scale, scale_el) = p
        .spectrum("specular_reflectance")?
        .unwrap_or((DVec3::ONE, p.el));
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
    let reflectance = match (eta, k) {
        (Some((n, _)), Some((k, _))) => {
            let (n, k) = (n / ext, k / ext);
            let f0 = ((n - 1.0) * (n - 1.0) + k * k) / ((n + 1.0) * (n + 1.0) + k * k);
            p.warn(
                "a conductor as a mirror of its normal-incidence Fresnel reflectance: the \
                 angular falloff is dropped",
            );
            scale * f0
        }
        (None, None) if material.eq_ignore_ascii_case("none") => scale,
        (None, None) => {
            p.warn(format!(
                "the metal \"{material}\" is not tabulated in beamrad: a mirror of reflectance \
                 specularReflectance ({scale}), its colour dropped"
            ));
            scale
        }
        _ => return Err(p.error("a conductor needs both `eta` and `k`, or neither")),
    };
    if p.ty == "roughconductor" {
        p.warn("a rough conductor as a smooth mirror: its roughness is dropped");
        p.ignore(
            &[
                "distribution",
                "alpha",
                "alpha_u",
                "alpha_v",
                "sample_visible",
            ],
            "beamrad's mirror is smooth",
        );
    }
    if !two_sided {
        p.warn("Mitsuba's conductor is black from behind; beamrad's mirror reflects on both sides");
    }
    p.note(format!("-> mirror, reflectance {reflectance}"));
    Ok(Material {
        kind: Kind::Mirror(reflectance),
        value_el: scale_el,
    })
}
