//! `<emitter>` -> `[[light]]` (point, spot, directional) or a shape's `emission` (area).
//!
//! Units agree: a point or spot `intensity` is W/sr in both renderers (a spot's is its
//! peak, on its axis), an area light's `radiance` is W/(m^2 sr), emitted on the side its
//! normal faces. A single-valued `<spectrum>` is grey (Mitsuba 0.6 multiplies an emitter's by
//! its D65 white, which in RGB is grey of luminance 1 up to rounding).
//!
//! A spot light points along its local +z: `position = M 0`, `to = position + M z`;
//! `cutoffAngle` (default 20) is beamrad's `cone` and `beamWidth` (default 3/4 of it) its
//! `falloff_start`. Between them Mitsuba ramps linearly in angle, beamrad by a smoothstep in
//! the cosine: the same hard-edged spot when `beamWidth = cutoffAngle`, else a warning.
//!
//! A `directional` emitter (both versions) is beamrad's directional light: `irradiance`
//! (default 1) in W/m^2 on a surface facing it, along `direction` or its `to_world`'s +z; it
//! enters the scene through a disc about the scene's bounds (docs/scenes.md, Distant lights). A
//! `constant` emitter is beamrad's constant environment (`radiance`, default 1).

use glam::DVec3;

use super::document::Element;
use super::plugin::{Child, Plugin, Reader, Result};

/// A point, spot or directional light.
pub(super) struct Light<'d> {
    pub spot: Option<Spot>,
    /// A directional light's direction of travel (then `position` means nothing and
    /// `intensity` is its irradiance).
    pub direction: Option<DVec3>,
    /// A `constant` environment (then `intensity` is its radiance).
    pub environment: bool,
    /// An `envmap`: its `filename` (as written) and element, `scale` and rotation.
    pub envmap: Option<Envmap<'d>>,
    pub position: DVec3,
    pub intensity: DVec3,
    /// The medium Mitsuba says the light sits in.
    pub medium: Option<Child<'d>>,
    pub el: &'d Element,
    pub intensity_el: &'d Element,
    pub position_el: &'d Element,
    pub cone_el: &'d Element,
}

pub(super) struct Envmap<'d> {
    pub file: &'d str,
    pub file_el: &'d Element,
    pub scale: f64,
    pub to_world: Option<glam::DMat4>,
}

pub(super) struct Spot {
    pub to: DVec3,
    pub cone_deg: f64,
    pub falloff_start_deg: f64,
}

fn ignore_common(p: &Plugin<'_, '_>) {
    p.ignore(
        &["sampling_weight"],
        "light sampling only (the estimate is the same)",
    );
}

/// A top-level `<emitter>`: point, spot or directional.
pub(super) fn light<'d>(r: &Reader<'d>, el: &'d Element) -> Result<Light<'d>> {
    let p = Plugin::new(r, el)?;
    let spot = match p.ty.as_str() {
        "point" => false,
        "spot" => true,
        "directional" => return directional(r, el, &p),
        "constant" => return constant(el, &p),
        "envmap" => return envmap(el, &p),
        "area" => {
            return Err(p.error(
                "an area emitter belongs inside the <shape> that emits (Mitsuba requires it too)",
            ))
        }
        other => {
            return Err(p.error(format!(
                "emitter type \"{other}\" is not supported (beamrad's lights are point, spot, \
                 directional and area emitters){}",
                match other {
                    "sky" => ": no sky model (a `constant` or `envmap` environment is read)",
                    "sun" | "sunsky" => {
                        ": no sky model (a `directional` emitter, or beamrad's TOML `sun` light \
                         of a given irradiance and angular radius, lights the scene from a direction)"
                    }
                    "collimated" => ": no collimated beam",
                    _ => "",
                }
            )))
        }
    };
    let (intensity, intensity_el) = p.spectrum("intensity")?.unwrap_or((DVec3::ONE, el));
    let position = p.point("position")?;
    let transform = p.transform("to_world")?;
    let (position, position_el, dir) = match (position, transform) {
        (Some(_), Some((_, t_el))) => {
            return Err(r.error(t_el, "give `position` or `toWorld`, not both"));
        }
        (Some((pos, pos_el)), None) => (pos, pos_el, DVec3::Z),
        (None, Some((t, t_el))) => (
            t.matrix.transform_point3(DVec3::ZERO),
            t_el,
            t.matrix.transform_vector3(DVec3::Z),
        ),
        (None, None) => (DVec3::ZERO, el, DVec3::Z),
    };
    let mut cone_el = el;
    let spot = if spot {
        if let Some(t_el) = p.prop("texture") {
            return Err(r.error(t_el, "a projected texture is not supported"));
        }
        if p.take_one("texture")?.is_some() {
            return Err(p.error("a projected texture is not supported"));
        }
        let (cutoff, c_el) = p.float("cutoff_angle")?.unwrap_or((20.0, el));
        cone_el = c_el;
        let beam = p.float_or("beam_width", cutoff * 0.75)?;
        if beam > cutoff {
            return Err(p.error(format!(
                "beamWidth ({beam}) exceeds cutoffAngle ({cutoff}) (Mitsuba asserts it does not)"
            )));
        }
        if beam < cutoff {
            p.warn(format!(
                "between beamWidth {beam} and cutoffAngle {cutoff} deg Mitsuba's spot falls off \
                 linearly in angle, beamrad's by a smoothstep in the cosine"
            ));
        }
        let dir = dir
            .try_normalize()
            .ok_or_else(|| p.error("the spot's direction is zero"))?;
        Some(Spot {
            to: position + dir,
            cone_deg: cutoff,
            falloff_start_deg: beam,
        })
    } else {
        None
    };
    ignore_common(&p);
    let medium = p.take_one("medium")?;
    p.finish()?;
    p.note(match &spot {
        None => format!("-> point light at {position}, intensity {intensity} W/sr"),
        Some(s) => format!(
            "-> spot light at {position} towards {}, intensity {intensity} W/sr, cone {} deg, \
             falloff from {} deg",
            s.to, s.cone_deg, s.falloff_start_deg
        ),
    });
    Ok(Light {
        spot,
        direction: None,
        environment: false,
        envmap: None,
        position,
        intensity,
        medium,
        el,
        intensity_el,
        position_el,
        cone_el,
    })
}

/// `<emitter type="directional">`: `irradiance` along `direction` or `to_world`'s +z.
fn directional<'d>(r: &Reader<'d>, el: &'d Element, p: &Plugin<'_, 'd>) -> Result<Light<'d>> {
    let (irradiance, irradiance_el) = p.spectrum("irradiance")?.unwrap_or((DVec3::ONE, el));
    let direction = p.point("direction")?;
    let transform = p.transform("to_world")?;
    let (direction, direction_el) = match (direction, transform) {
        (Some(_), Some((_, t_el))) => {
            return Err(r.error(t_el, "give `direction` or `toWorld`, not both"));
        }
        (Some((d, d_el)), None) => (d, d_el),
        (None, Some((t, t_el))) => (t.matrix.transform_vector3(DVec3::Z), t_el),
        (None, None) => (DVec3::Z, el),
    };
    let direction = direction
        .try_normalize()
        .ok_or_else(|| r.error(direction_el, "the directional light's direction is zero"))?;
    ignore_common(p);
    p.finish()?;
    p.note(format!(
        "-> directional light along {direction}, irradiance {irradiance} W/m^2"
    ));
    Ok(Light {
        spot: None,
        direction: Some(direction),
        environment: false,
        envmap: None,
        position: DVec3::ZERO,
        intensity: irradiance,
        medium: None,
        el,
        intensity_el: irradiance_el,
        position_el: direction_el,
        cone_el: el,
    })
}

/// `<emitter type="constant">`: a uniform environment of `radiance` (default 1).
fn constant<'d>(el: &'d Element, p: &Plugin<'_, 'd>) -> Result<Light<'d>> {
    let (radiance, radiance_el) = p.spectrum("radiance")?.unwrap_or((DVec3::ONE, el));
    ignore_common(p);
    p.finish()?;
    p.note(format!(
        "-> constant environment, radiance {radiance} W/(m^2 sr)"
    ));
    Ok(Light {
        spot: None,
        direction: None,
        environment: true,
        envmap: None,
        position: DVec3::ZERO,
        intensity: radiance,
        medium: None,
        el,
        intensity_el: radiance_el,
        position_el: el,
        cone_el: el,
    })
}

/// `<emitter type="envmap">`: a lat-long image `filename`, `scale` (default 1), `to_world` (a
/// rotation). beamrad maps directions to the image as Mitsuba 3 does (y up).
fn envmap<'d>(el: &'d Element, p: &Plugin<'_, 'd>) -> Result<Light<'d>> {
    let (file, file_el) = p
        .string("filename")?
        .ok_or_else(|| p.error("an envmap needs a `filename`"))?;
    let scale = p.float_or("scale", 1.0)?;
    let to_world = p.transform("to_world")?.map(|(t, _)| t.matrix);
    if el.dialect == super::document::Dialect::V06 {
        p.warn("Mitsuba 0.6's envmap: its image is read with Mitsuba 3's orientation (y up, -z at the image's centre column)");
    }
    p.ignore(
        &[
            "filter_type",
            "mis_compensation",
            "gamma",
            "cache",
            "sampling_weight",
        ],
        "bilinear lookup",
    );
    p.finish()?;
    p.note(format!("-> envmap {file}, scale {scale}"));
    Ok(Light {
        spot: None,
        direction: None,
        environment: false,
        envmap: Some(Envmap {
            file,
            file_el,
            scale,
            to_world,
        }),
        position: DVec3::ZERO,
        intensity: DVec3::ONE,
        medium: None,
        el,
        intensity_el: el,
        position_el: el,
        cone_el: el,
    })
}

/// A `<shape>`'s `<emitter type="area">`: its radiance (default 1) and the element.
pub(super) fn area<'d>(r: &Reader<'d>, el: &'d Element) -> Result<(DVec3, &'d Element)> {
    let p = Plugin::new(r, el)?;
    if p.ty != "area" {
        return Err(p.error(format!(
            "a <shape> emits only through an area emitter (type=\"area\"), found \"{}\"",
            p.ty
        )));
    }
    if p.has("to_world") {
        return Err(p.error(
            "an area emitter takes its shape's transform (Mitsuba refuses toWorld here too)",
        ));
    }
    let (radiance, radiance_el) = p.spectrum("radiance")?.unwrap_or((DVec3::ONE, el));
    ignore_common(&p);
    p.finish()?;
    p.note(format!(
        "-> the shape's emission, radiance {radiance} W/(m^2 sr)"
    ));
    Ok((radiance, radiance_el))
}
