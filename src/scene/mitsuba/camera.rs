//! `<sensor type="perspective">` with its `<film>` and `<sampler>` -> `[render]` and `[camera]`.
//!
//! Mitsuba's camera looks along its local +z with +y up and +x to the image's *left*
//! (`cameraToSample` scales x by -0.5); `lookat` puts `left = up x dir`. beamrad's right
//! axis is `f x up = -left`, so a lookat camera is the same camera: `from = origin`,
//! `to = target`, `up = up`. A general `toWorld` gives `from = M 0`, `to = from + M z`,
//! `up = M y`; it must be a rotation and translation (Mitsuba refuses scales too, with the
//! same 1e-3 tolerance) and must not mirror (beamrad cannot flip its image).
//!
//! The field of view: Mitsuba gives it along `fovAxis` (`x` by default) or as a 35 mm
//! `focalLength` (50 mm by default: the diagonal of a 36 x 24 mm frame); beamrad's `fov` is
//! vertical. With `a = width / height` and `t = tan(fov / 2)`:
//! `x`: `tan(v/2) = t / a`; `y`: `v = fov`; `diagonal`: `tan(v/2) = t / (a sqrt(1 + 1/a^2))`;
//! `smaller`/`larger` pick `x` or `y` as Mitsuba does (`a > 1`: smaller is `y`); a focal
//! length `f` is the diagonal with `t = sqrt(36^2 + 24^2) / (2 f)`. Computed in f64.

use glam::DVec3;

use super::document::Element;
use super::plugin::{Child, Plugin, Reader, Result};
use crate::math::{atan, tan};

/// What the sensor gives.
pub(super) struct Camera<'d> {
    pub width: i64,
    pub height: i64,
    pub spp: i64,
    pub from: DVec3,
    pub to: DVec3,
    pub up: DVec3,
    pub fov_deg: f64,
    /// The medium the camera sits in, as Mitsuba declares it.
    pub medium: Option<Child<'d>>,
    /// `exr`, `hdr` or `pfm`: the film's file format.
    pub output_extension: &'static str,
    /// Origins: the sensor, the film's width and height, the sample count, the transform,
    /// the field of view.
    pub el: &'d Element,
    pub width_el: &'d Element,
    pub height_el: &'d Element,
    pub spp_el: &'d Element,
    pub transform_el: &'d Element,
    pub fov_el: &'d Element,
}

/// Mitsuba's default film size (hdrfilm) and sample count (an independent sampler).
const DEFAULT_WIDTH: i64 = 768;
const DEFAULT_HEIGHT: i64 = 576;
const DEFAULT_SPP: i64 = 4;

const SAMPLERS: &[&str] = &[
    "independent",
    "stratified",
    "multijitter",
    "orthogonal",
    "ldsampler",
    "halton",
    "hammersley",
    "sobol",
];

pub(super) fn sensor<'d>(r: &Reader<'d>, el: &'d Element) -> Result<Camera<'d>> {
    let p = Plugin::new(r, el)?;
    if p.ty != "perspective" {
        return Err(p.error(format!(
            "sensor type \"{}\": beamrad's camera is a pinhole perspective camera \
             (type=\"perspective\"){}",
            p.ty,
            if p.ty == "thinlens" {
                " without depth of field"
            } else {
                ""
            }
        )));
    }
    let film = p.take_one("film")?;
    let (width, height, width_el, height_el, output_extension) = match film {
        Some(f) => film_size(r, f.el)?,
        None => {
            p.note(format!(
                "no <film>: Mitsuba's default hdrfilm, {DEFAULT_WIDTH}x{DEFAULT_HEIGHT}"
            ));
            (DEFAULT_WIDTH, DEFAULT_HEIGHT, el, el, "exr")
        }
    };
    let (spp, spp_el) = match p.take_one("sampler")? {
        Some(s) => sampler(r, s.el)?,
        None => {
            p.note(format!(
                "no <sampler>: Mitsuba's default, {DEFAULT_SPP} samples per pixel"
            ));
            (DEFAULT_SPP, el)
        }
    };

    let (from, to, up, transform_el) = match p.transform("to_world")? {
        None => {
            p.note("no toWorld: the camera sits at the origin looking along +z, +y up");
            (DVec3::ZERO, DVec3::Z, DVec3::Y, el)
        }
        Some((t, t_el)) => match t.lookat {
            Some((origin, target, up)) => {
                let up = up.ok_or_else(|| {
                    r.error(
                        t_el,
                        "a camera <lookat> without `up`: Mitsuba picks an arbitrary roll; \
                         give `up`",
                    )
                })?;
                (origin, target, up, t_el)
            }
            None => {
                let m = t.matrix;
                let (x, y, z) = (
                    m.transform_vector3(DVec3::X),
                    m.transform_vector3(DVec3::Y),
                    m.transform_vector3(DVec3::Z),
                );
                let unit = |v: DVec3| (v.length_squared() - 1.0).abs() <= 1e-3;
                let orthogonal =
                    x.dot(y).abs() <= 1e-3 && y.dot(z).abs() <= 1e-3 && x.dot(z).abs() <= 1e-3;
                if !(unit(x) && unit(y) && unit(z) && orthogonal) {
                    return Err(r.error(
                        t_el,
                        "the camera transform scales or shears (Mitsuba refuses scale factors \
                         in a camera transform too)",
                    ));
                }
                if m.determinant() < 0.0 {
                    return Err(r.error(
                        t_el,
                        "the camera transform mirrors the image (e.g. <scale x=\"-1\"/>): \
                         beamrad's camera cannot; mirror the scene instead",
                    ));
                }
                let from = m.transform_point3(DVec3::ZERO);
                (from, from + z, y, t_el)
            }
        },
    };

    let aspect = width as f64 / height.max(1) as f64;
    let (fov_deg, fov_el) = field_of_view(&p, aspect)?;
    p.ignore(
        &["near_clip", "far_clip"],
        "beamrad does not clip (nothing is closer than Mitsuba's default 0.01 in most scenes)",
    );
    p.ignore(
        &["focus_distance", "shutter_open", "shutter_close"],
        "a pinhole camera at one instant",
    );
    for axis in ["principal_point_offset_x", "principal_point_offset_y"] {
        if let Some((v, e)) = p.float(axis)? {
            if v != 0.0 {
                return Err(r.error(e, "an off-centre principal point is not supported"));
            }
        }
    }
    let medium = p.take_one("medium")?;
    p.finish()?;
    p.note(format!(
        "-> [camera] from {from} to {to} up {up}, vertical fov {fov_deg:.6} deg; [render] \
         {width}x{height}, spp {spp}"
    ));
    Ok(Camera {
        width,
        height,
        spp,
        from,
        to,
        up,
        fov_deg,
        medium,
        output_extension,
        el,
        width_el,
        height_el,
        spp_el,
        transform_el,
        fov_el,
    })
}

/// The vertical field of view in degrees, and the element it came from.
fn field_of_view<'d>(p: &Plugin<'_, 'd>, aspect: f64) -> Result<(f64, &'d Element)> {
    let (tan_half, axis, el) = if let Some((fov, el)) = p.float("fov")? {
        if p.has("focal_length") {
            return Err(p.error("give `fov` or `focalLength`, not both (Mitsuba refuses both)"));
        }
        if !(fov > 0.0 && fov < 180.0) {
            return Err(p.r.error(
                el,
                format!("`fov` must be in (0, 180) degrees, found {fov}"),
            ));
        }
        let axis = match p.string("fov_axis")? {
            Some((a, a_el)) => match a.to_ascii_lowercase().as_str() {
                "x" => "x",
                "y" => "y",
                "diagonal" => "diagonal",
                "smaller" if aspect > 1.0 => "y",
                "smaller" => "x",
                "larger" if aspect > 1.0 => "x",
                "larger" => "y",
                other => {
                    return Err(p.r.error(
                        a_el,
                        format!("fovAxis \"{other}\": expected x, y, diagonal, smaller or larger"),
                    ))
                }
            },
            None => "x",
        };
        if axis == "y" {
            return Ok((fov, el));
        }
        (tan((fov / 2.0).to_radians()), axis, el)
    } else {
        p.ignore(&["fov_axis"], "it applies only with `fov`");
        let (text, el) = match p.string("focal_length")? {
            Some((t, e)) => (t, e),
            None => ("50mm", p.el),
        };
        let mm = text.trim().strip_suffix("mm").unwrap_or(text.trim());
        let f = mm
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|f| f.is_finite() && *f > 0.0)
            .ok_or_else(|| {
                p.r.error(
                    el,
                    format!("focalLength `{text}` is not a length like \"50mm\""),
                )
            })?;
        if std::ptr::eq(p.el, el) {
            p.note("no fov: Mitsuba's default 50mm focal length (35 mm film diagonal)");
        }
        (
            (36.0f64 * 36.0 + 24.0 * 24.0).sqrt() / (2.0 * f),
            "diagonal",
            el,
        )
    };
    let tan_half_y = match axis {
        "x" => tan_half / aspect,
        _ => tan_half / (aspect * (1.0 + 1.0 / (aspect * aspect)).sqrt()),
    };
    Ok((2.0 * atan(tan_half_y).to_degrees(), el))
}

/// `<film type="hdrfilm">`: width, height, file format.
#[allow(clippy::type_complexity)]
fn film_size<'d>(
    r: &Reader<'d>,
    el: &'d Element,
) -> Result<(i64, i64, &'d Element, &'d Element, &'static str)> {
    let p = Plugin::new(r, el)?;
    if p.ty != "hdrfilm" {
        return Err(p.error(format!(
            "film type \"{}\": beamrad writes linear images (type=\"hdrfilm\"); the output's \
             extension picks EXR, HDR, PFM or PNG",
            p.ty
        )));
    }
    let (width, width_el) = p.int("width")?.unwrap_or((DEFAULT_WIDTH, el));
    let (height, height_el) = p.int("height")?.unwrap_or((DEFAULT_HEIGHT, el));
    let ext = match p.string("file_format")? {
        None => "exr",
        Some((f, f_el)) => match f.to_ascii_lowercase().as_str() {
            "openexr" | "exr" => "exr",
            "rgbe" | "hdr" => "hdr",
            "pfm" => "pfm",
            other => {
                return Err(r.error(
                    f_el,
                    format!("fileFormat \"{other}\": expected openexr, rgbe or pfm"),
                ))
            }
        },
    };
    if let Some((f, f_el)) = p.string("pixel_format")? {
        match f.to_ascii_lowercase().as_str() {
            "rgb" => {}
            "rgba" => r.note(f_el, "beamrad writes RGB without alpha"),
            other => {
                return Err(r.error(
                    f_el,
                    format!("pixelFormat \"{other}\": beamrad writes RGB images"),
                ))
            }
        }
    }
    for (key, full) in [
        ("crop_offset_x", 0),
        ("crop_offset_y", 0),
        ("crop_width", width),
        ("crop_height", height),
    ] {
        if let Some((v, e)) = p.int(key)? {
            if v != full {
                return Err(r.error(
                    e,
                    "a crop window is not supported: beamrad renders the whole image",
                ));
            }
        }
    }
    p.ignore(
        &[
            "component_format",
            "banner",
            "attach_log",
            "high_quality_edges",
            "sample_border",
            "compensate",
        ],
        "beamrad's image writer decides this",
    );
    match p.take_one("rfilter")? {
        None => p.warn(
            "Mitsuba reconstructs pixels with a Gaussian filter (its default); beamrad averages \
             each pixel's samples (a box)",
        ),
        Some(f) => {
            let ty = f.el.attr("type").unwrap_or_default().to_ascii_lowercase();
            let radius =
                f.el.children
                    .iter()
                    .find(|c| c.attr("name") == Some("radius"))
                    .and_then(|c| c.attr("value"))
                    .and_then(|v| v.trim().parse::<f64>().ok());
            if ty == "box" && radius.map_or(true, |rad| rad == 0.5) {
                r.note(f.written, "a one-pixel box filter, as beamrad's");
            } else {
                r.warn(
                    f.written,
                    format!("reconstruction filter \"{ty}\": beamrad averages each pixel's samples (a box)"),
                );
            }
        }
    }
    p.finish()?;
    Ok((width, height, width_el, height_el, ext))
}

/// Any `<sampler>`: its sample count is beamrad's samples per pixel.
fn sampler<'d>(r: &Reader<'d>, el: &'d Element) -> Result<(i64, &'d Element)> {
    let p = Plugin::new(r, el)?;
    if !SAMPLERS.contains(&p.ty.as_str()) {
        return Err(p.error(format!(
            "sampler type \"{}\": expected one of {}",
            p.ty,
            SAMPLERS.join(", ")
        )));
    }
    let (spp, spp_el) = p.int("sample_count")?.unwrap_or((DEFAULT_SPP, el));
    p.ignore(
        &["dimension", "scramble", "seed", "jitter", "strength"],
        "beamrad's own sample sequences",
    );
    p.finish()?;
    p.note(format!(
        "-> {spp} samples per pixel (beamrad's own sequences, not the {} sampler's)",
        p.ty
    ));
    Ok((spp, spp_el))
}
