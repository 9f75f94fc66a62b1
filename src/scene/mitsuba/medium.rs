//! `<medium type="homogeneous">` and its `<phase>` -> the coefficients of a `[[medium]]`.
//!
//! Units are the same (per scene unit). Mitsuba 0.6 takes `sigmaA` and `sigmaS`, or `sigmaT`
//! and `albedo` (`sigmaS = albedo sigmaT`, `sigmaA = sigmaT - sigmaS`), both times `scale`;
//! with only one of a pair it fills the other from its default preset (`Skin1`), which
//! beamrad does not tabulate, so a pair must be complete (as must a 0.6 medium: no preset).
//! A `g` on a 0.6 medium (not its phase function) makes Mitsuba scale `sigmaS` by `1 - g`
//! (the reduced coefficient): done here too. Mitsuba 3 takes `sigma_t` (default 1) and
//! `albedo` (default 0.75) times `scale`. Phase functions: `isotropic` (the default) and
//! `hg` (`g`, default 0.8 in both versions).

use glam::DVec3;

use super::document::{Dialect, Element};
use super::plugin::{Plugin, Reader, Result};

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
}

pub(super) fn medium<'d>(r: &Reader<'d>, el: &'d Element) -> Result<Medium<'d>> {
    let p = Plugin::new(r, el)?;
    match p.ty.as_str() {
        "homogeneous" => {}
        "heterogeneous" => {
            return Err(p.error(
                "heterogeneous media are not supported yet: beamrad's media are homogeneous",
            ))
        }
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
    let a = p.spectrum("sigma_a")?;
    let s = p.spectrum("sigma_s")?;
    let t = p.spectrum("sigma_t")?;
    let albedo = p.spectrum("albedo")?;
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
