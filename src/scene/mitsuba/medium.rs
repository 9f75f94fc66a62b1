//! `<medium type="homogeneous">` and its `<phase>` -> the coefficients of a `[[medium]]`.
//!
//! Units are the same (per scene unit). Mitsuba 0.6 takes `sigmaA` and `sigmaS`, or `sigmaT`
//! and `albedo` (`sigmaS = albedo sigmaT`, `sigmaA = sigmaT - sigmaS`), both times `scale`;
//! with only one of a pair it fills the other from its default preset (`Skin1`), which
//! beamrad does not tabulate, so a pair must be complete (as must a 0.6 medium: no preset).
//! A `g` on a 0.6 medium (not its phase function) makes Mitsuba scale `sigmaS` by `1 - g`
//! (the reduced coefficient): done here too. Mitsuba 3 takes `sigma_t` (default 1) and
//! `albedo` (default 0.75) times `scale`, each a spectrum or a `constvolume` (Mitsuba 3's
//! volumes: `<volume type="constvolume" name="sigma_t">`). Phase functions: `isotropic` (the default) and
//! `hg` (`g`, default 0.8 in both versions).
//!
//! `<medium type="heterogeneous">` with a `gridvolume` density from a `.vol` file becomes a
//! grid medium (`density = { file }`, the grid's own box): Mitsuba 0.6's `density` volume
//! (times `scale`) with a constant `albedo` (a `constvolume`, a spectrum, default 1), Mitsuba
//! 3's `sigma_t` volume (times `scale`) with a constant `albedo` (default 0.75). Per unit
//! density `sigma_s = albedo scale` and `sigma_a = (1 - albedo) scale`. The grid's
//! `to_world` places it as Mitsuba does: in Mitsuba 3 the grid fills the unit cube mapped by
//! `to_world` (`density.box = [0, 1]^3` and `density.transform`), or with `use_grid_bbox` the
//! file's box mapped by it; in 0.6 the file's box mapped by `toWorld`. An `albedo`
//! gridvolume (one or three channels) is placed the same way and becomes an albedo grid
//! (`sigma_t = scale` per unit density, `albedo = { file, box, transform }`).

use glam::DVec3;

use super::document::{Dialect, Element};
use super::plugin::{Plugin, Reader, Result};

/// A `gridvolume`'s placement ([`Medium::placement`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct GridPlacement {
    pub to_world: Option<glam::DMat4>,
    pub unit_cube: bool,
}

/// A homogeneous medium's coefficients.
#[derive(Clone, Copy, Debug)]
pub(super) struct Medium<'d> {
    pub sigma_a: DVec3,
    pub sigma_s: DVec3,
    pub g: f64,
    pub el: &'d Element,
    /// Where each value came from, for messages.
    pub sigma_a_el: &'d Element,
    pub sigma_s_el: &'d Element,
    pub g_el: &'d Element,
    /// A heterogeneous medium's `.vol` file (as written: the translation resolves it) and
    /// its `<string name="filename">`.
    pub density: Option<(&'d str, &'d Element)>,
    /// Where the grid goes: its `to_world`, and whether it first fills the unit cube
    /// (Mitsuba 3 without `use_grid_bbox`) instead of the file's box.
    pub placement: GridPlacement,
    /// A heterogeneous medium's `albedo` gridvolume (file, element, placement): then
    /// `sigma_s` holds the extinction per unit density (`scale`) and `sigma_a` is 0.
    pub albedo_grid: Option<((&'d str, &'d Element), GridPlacement)>,
}

pub(super) fn medium<'d>(r: &Reader<'d>, el: &'d Element) -> Result<Medium<'d>> {
    let p = Plugin::new(r, el)?;
    match p.ty.as_str() {
        "homogeneous" => {}
        "heterogeneous" => return heterogeneous(r, el, &p),
        other => {
            return Err(p.error(format!(
                "medium type \"{other}\" is not supported (beamrad renders homogeneous media)"
            )))
        }
    }
    if let Some((m, m_el)) = p.string("material")? {
        return Err(r.error(
            m_el,
            format!(
                "the preset medium \"{m}\" is not tabulated in beamrad: give sigmaA and sigmaS \
                 (or sigmaT and albedo)"
            ),
        ));
    }
    for old in ["density_multiplier", "size_multiplier"] {
        if p.has(old) {
            return Err(
                p.error("`densityMultiplier` was renamed `scale` (Mitsuba 0.6 refuses it too)")
            );
        }
    }
    // Mitsuba 3's coefficients are volumes: a spectrum property, or a `constvolume` child.
    let mut constant = constant_volumes(r, &p)?;
    let mut coefficient = |name: &str| -> Result<Option<(DVec3, &'d Element)>> {
        match constant.iter().position(|(n, ..)| n == name) {
            Some(i) => {
                if let Some(g_el) = p.prop(name) {
                    return Err(r.error(
                        g_el,
                        format!("`{name}` is given twice (a property and a volume)"),
                    ));
                }
                let (_, v, v_el) = constant.swap_remove(i);
                Ok(Some((v, v_el)))
            }
            None => p.spectrum(name),
        }
    };
    let a = coefficient("sigma_a")?;
    let s = coefficient("sigma_s")?;
    let t = coefficient("sigma_t")?;
    let albedo = coefficient("albedo")?;
    if let Some((name, _, v_el)) = constant.first() {
        return Err(r.error(
            v_el,
            format!("a volume named `{name}` is not read (sigma_a, sigma_s, sigma_t or albedo)"),
        ));
    }
    let scale = p.float_or("scale", 1.0)?;
    if (a.is_some() || s.is_some()) && (t.is_some() || albedo.is_some()) {
        return Err(p.error(
            "give sigmaA and sigmaS, or sigmaT and albedo, not both (Mitsuba refuses it too)",
        ));
    }
    let (mut sigma_a, mut sigma_s, sigma_a_el, sigma_s_el) =
        match (a, s, t, albedo) {
            (Some((a, a_el)), Some((s, s_el)), _, _) => (a, s, a_el, s_el),
            (None, None, t, albedo) => {
                let (t, t_el, albedo, albedo_el) =
                    match (t, albedo, el.dialect) {
                        (Some((t, t_el)), Some((al, al_el)), _) => (t, t_el, al, al_el),
                        (t, al, Dialect::V3) => {
                            let (t, t_el) = t.unwrap_or((DVec3::ONE, el));
                            let (al, al_el) = al.unwrap_or((DVec3::splat(0.75), el));
                            (t, t_el, al, al_el)
                        }
                        _ => return Err(p.error(
                            "a Mitsuba 0.6 medium needs sigmaA and sigmaS, or sigmaT and albedo \
                         (Mitsuba would fill what is missing from its Skin1 preset)",
                        )),
                    };
                if albedo.min_element() < 0.0 || albedo.max_element() > 1.0 {
                    return Err(r.error(
                        albedo_el,
                        format!("`albedo` must be in [0, 1] per channel, found {albedo}"),
                    ));
                }
                let s = albedo * t;
                (t - s, s, t_el, albedo_el)
            }
            _ => return Err(p.error(
                "give both sigmaA and sigmaS (Mitsuba would fill the other from its Skin1 preset)",
            )),
        };
    sigma_a *= scale;
    sigma_s *= scale;
    if el.dialect == Dialect::V06 {
        if let Some((g, g_el)) = p.float("g")? {
            if !(g > -1.0 && g < 1.0) {
                return Err(r.error(g_el, format!("`g` must be in (-1, 1), found {g}")));
            }
            sigma_s *= 1.0 - g;
            r.note(
                g_el,
                format!(
                    "`g` on the medium: sigmaS scaled by 1 - g = {} (as Mitsuba 0.6)",
                    1.0 - g
                ),
            );
        }
    }
    p.ignore(
        &[
            "strategy",
            "medium_sampling_weight",
            "sampling_density",
            "channel",
            "sample_emitters",
            "has_spectral_extinction",
        ],
        "distance sampling only (the estimate is the same)",
    );
    if let Some((true, m_el)) = p.boolean("monochromatic")? {
        return Err(r.error(m_el, "a monochromatic medium is not supported"));
    }
    let (g, g_el) = match p.take_one("phase")? {
        None => (0.0, el),
        Some(c) => phase(r, c.el)?,
    };
    p.finish()?;
    p.note(format!(
        "-> homogeneous, sigma_a {sigma_a}, sigma_s {sigma_s}, g {g}"
    ));
    Ok(Medium {
        sigma_a,
        sigma_s,
        g,
        el,
        sigma_a_el,
        sigma_s_el,
        g_el,
        density: None,
        placement: GridPlacement::default(),
        albedo_grid: None,
    })
}

/// A `gridvolume` child: its `filename` and placement. Mitsuba 3's grid fills the unit cube
/// `[0, 1]^3` mapped by `to_world`, or with `use_grid_bbox` the file's box mapped by it;
/// Mitsuba 0.6's always the file's box, mapped by `toWorld`.
fn grid_volume<'d>(
    r: &Reader<'d>,
    el: &'d Element,
) -> Result<((&'d str, &'d Element), GridPlacement)> {
    let p = Plugin::new(r, el)?;
    if p.ty != "gridvolume" {
        return Err(p.error(format!(
            "a density from a \"{}\" volume is not supported (a `gridvolume` of a .vol file is)",
            p.ty
        )));
    }
    let to_world = match p.transform("to_world")? {
        Some((t, _)) if t.matrix != glam::DMat4::IDENTITY => Some(t.matrix),
        _ => None,
    };
    let use_grid_bbox = p.boolean("use_grid_bbox")?.is_some_and(|(b, _)| b);
    let placement = GridPlacement {
        to_world,
        unit_cube: el.dialect == Dialect::V3 && !use_grid_bbox,
    };
    if el.dialect == Dialect::V06 && use_grid_bbox {
        p.note("useGridBBox: Mitsuba 0.6 always uses the file's box");
    }
    let file = p
        .string("filename")?
        .ok_or_else(|| p.error("a gridvolume needs a `filename`"))?;
    p.ignore(
        &["send_data", "filter_type", "raw", "wrap_mode"],
        "trilinear lookup",
    );
    p.finish()?;
    Ok((file, placement))
}

/// The `<volume>` children of a homogeneous medium, each a `constvolume`: (snake_case name,
/// value, element). A grid there is refused with the fix.
fn constant_volumes<'d>(
    r: &Reader<'d>,
    p: &Plugin<'_, 'd>,
) -> Result<Vec<(String, DVec3, &'d Element)>> {
    let mut out = Vec::new();
    for c in p.take("volume")? {
        let name = c
            .name
            .map(super::plugin::snake_case)
            .ok_or_else(|| r.error(c.written, "a medium's <volume> needs a `name`"))?;
        let value = constant_volume(r, c.el, |ty| {
            format!(
                "a \"{ty}\" volume in a homogeneous medium: a grid makes the medium \
                 heterogeneous (type=\"heterogeneous\")"
            )
        })?;
        out.push((name, value, c.el));
    }
    Ok(out)
}

/// The `type` of a `<volume>` element as written (`None` for a reference or none given).
fn volume_type(el: &Element) -> Option<&str> {
    el.attr("type")
}

/// A constant albedo: a `constvolume` child's `value`.
fn constant_albedo<'d>(r: &Reader<'d>, el: &'d Element) -> Result<DVec3> {
    constant_volume(r, el, |ty| {
        format!(
            "an albedo from a \"{ty}\" volume is not supported (a constvolume or a gridvolume is)"
        )
    })
}

/// The `value` of the `constvolume` `el`; another volume type is refused with `refusal(type)`.
fn constant_volume<'d>(
    r: &Reader<'d>,
    el: &'d Element,
    refusal: impl FnOnce(&str) -> String,
) -> Result<DVec3> {
    let p = Plugin::new(r, el)?;
    if p.ty != "constvolume" {
        return Err(p.error(refusal(&p.ty)));
    }
    let (v, _) = p
        .spectrum("value")?
        .ok_or_else(|| p.error("a constvolume needs a `value`"))?;
    p.finish()?;
    Ok(v)
}

fn heterogeneous<'d>(r: &Reader<'d>, el: &'d Element, p: &Plugin<'_, 'd>) -> Result<Medium<'d>> {
    let density_name = match el.dialect {
        Dialect::V06 => "density",
        Dialect::V3 => "sigma_t",
    };
    let mut density = None;
    let mut placement = GridPlacement::default();
    let mut albedo = None;
    let mut albedo_grid = None;
    for c in p.take("volume")? {
        match c.name.map(super::plugin::snake_case).as_deref() {
            Some(n) if n == density_name => {
                let (d, place) = grid_volume(r, c.el)?;
                density = Some(d);
                placement = place;
            }
            Some("albedo") if volume_type(c.el) == Some("gridvolume") => {
                albedo_grid = Some(grid_volume(r, c.el)?);
                albedo = Some((DVec3::ONE, c.el));
            }
            Some("albedo") => albedo = Some((constant_albedo(r, c.el)?, c.el)),
            other => {
                return Err(r.error(
                    c.written,
                    format!(
                    "a volume named {other:?} is not read (expected `{density_name}` or `albedo`)"
                ),
                ))
            }
        }
    }
    if albedo.is_none() {
        albedo = p.spectrum("albedo")?;
    }
    let (albedo, albedo_el) = albedo.unwrap_or(match el.dialect {
        Dialect::V06 => (DVec3::ONE, el),
        Dialect::V3 => (DVec3::splat(0.75), el),
    });
    if albedo.min_element() < 0.0 || albedo.max_element() > 1.0 {
        return Err(r.error(
            albedo_el,
            format!("`albedo` must be in [0, 1] per channel, found {albedo}"),
        ));
    }
    let density = density.ok_or_else(|| {
        p.error(format!(
            "a heterogeneous medium needs a `{density_name}` gridvolume"
        ))
    })?;
    let scale = p.float_or("scale", 1.0)?;
    p.ignore(
        &[
            "method",
            "step_size",
            "sample_emitters",
            "has_spectral_extinction",
        ],
        "delta tracking",
    );
    let (g, g_el) = match p.take_one("phase")? {
        None => (0.0, el),
        Some(c) => phase(r, c.el)?,
    };
    p.finish()?;
    let sigma_s = albedo * scale;
    let sigma_a = (DVec3::ONE - albedo) * scale;
    match albedo_grid {
        Some(((file, _), _)) => p.note(format!(
            "-> grid medium {}, sigma_t {sigma_s} per unit density, albedo grid {file}, g {g}",
            density.0
        )),
        None => p.note(format!(
            "-> grid medium {}, sigma_a {sigma_a}, sigma_s {sigma_s} per unit density, g {g}",
            density.0
        )),
    }
    Ok(Medium {
        sigma_a,
        sigma_s,
        g,
        el,
        sigma_a_el: albedo_el,
        sigma_s_el: albedo_el,
        g_el,
        density: Some(density),
        placement,
        albedo_grid,
    })
}

fn phase<'d>(r: &Reader<'d>, el: &'d Element) -> Result<(f64, &'d Element)> {
    let p = Plugin::new(r, el)?;
    let out = match p.ty.as_str() {
        "isotropic" => (0.0, el),
        "hg" => p.float("g")?.unwrap_or((0.8, el)),
        other => {
            return Err(p.error(format!(
                "phase function \"{other}\" is not supported (beamrad's is Henyey-Greenstein: \
                 hg or isotropic)"
            )))
        }
    };
    p.finish()?;
    Ok(out)
}
