//! `<transform>`: `translate`, `rotate`, `scale`, `matrix` and `lookat` in file order, each
//! applied after the ones before it (`M = op * M`), as in Mitsuba.
//!
//! Computed in f64 (Mitsuba 0.6 uses f32) and rounded once when the scene is built. Rotations
//! by whole multiples of 90 degrees use exact sines and cosines, so `<rotate y="1"
//! angle="90"/>` maps axes onto axes without a 6e-17 residue.

use glam::{DMat4, DVec3};

use super::document::Element;
use super::plugin::{numbers, Plugin, Reader, Result};
use crate::math::rotation_degrees as rotation;

/// A parsed `<transform>`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Transform {
    /// Object to world, column vectors.
    pub matrix: DMat4,
    /// The whole transform is one `<lookat>`: its `origin`, `target` and `up` as written
    /// (`up` is `None` when the lookat omits it and Mitsuba picks an arbitrary one).
    pub lookat: Option<(DVec3, DVec3, Option<DVec3>)>,
}

/// Mitsuba's `lookAt`: columns `left = normalize(up x dir)`, `up' = dir x left`, `dir`,
/// `origin`, so that local +z looks at `target` and +y is up.
pub(super) fn look_at(origin: DVec3, target: DVec3, up: DVec3) -> Option<DMat4> {
    let dir = (target - origin).try_normalize()?;
    let left = up.cross(dir).try_normalize()?;
    let new_up = dir.cross(left);
    Some(DMat4::from_cols(
        left.extend(0.0),
        new_up.extend(0.0),
        dir.extend(0.0),
        origin.extend(1.0),
    ))
}

/// Some unit vector perpendicular to `d` (for a lookat without `up`).
fn any_perpendicular(d: DVec3) -> DVec3 {
    let helper = if d.x.abs() > 0.9 { DVec3::Y } else { DVec3::X };
    d.cross(helper).normalize()
}

fn check_attrs(r: &Reader<'_>, op: &Element, allowed: &[&str]) -> Result<()> {
    if let Some((a, _)) = op
        .attrs
        .iter()
        .find(|(a, _)| !allowed.contains(&a.as_str()))
    {
        return Err(r.error(
            op,
            format!("unknown attribute `{a}` (expected {})", allowed.join(", ")),
        ));
    }
    if !op.children.is_empty() {
        return Err(r.error(op, format!("<{}> has no children", op.name)));
    }
    Ok(())
}

/// `value="x, y, z"` (or one number for all three) or `x`, `y`, `z` attributes, each
/// defaulting to `default`.
fn xyz(r: &Reader<'_>, op: &Element, default: f64) -> Result<DVec3> {
    if let Some(v) = op.attr("value") {
        if ["x", "y", "z"].iter().any(|a| op.attr(a).is_some()) {
            return Err(r.error(op, "give `value` or `x`, `y`, `z`, not both"));
        }
        return match numbers(v).map_err(|e| r.error(op, e))?[..] {
            [s] => Ok(DVec3::splat(s)),
            [x, y, z] => Ok(DVec3::new(x, y, z)),
            _ => Err(r.error(op, "`value` needs 1 or 3 numbers")),
        };
    }
    let c = |a: &str| -> Result<f64> {
        match op.attr(a) {
            Some(t) => numbers(t)
                .ok()
                .filter(|n| n.len() == 1)
                .map(|n| n[0])
                .ok_or_else(|| r.error(op, format!("`{a}`: `{t}` is not a finite number"))),
            None => Ok(default),
        }
    };
    Ok(DVec3::new(c("x")?, c("y")?, c("z")?))
}

/// Three numbers of the attribute `name`.
fn vector_attr(r: &Reader<'_>, op: &Element, name: &str) -> Result<Option<DVec3>> {
    let Some(t) = op.attr(name) else {
        return Ok(None);
    };
    match numbers(t).map_err(|e| r.error(op, format!("`{name}`: {e}")))?[..] {
        [x, y, z] => Ok(Some(DVec3::new(x, y, z))),
        _ => Err(r.error(op, format!("`{name}` needs 3 numbers, found `{t}`"))),
    }
}

/// Parses the operations of the `<transform>` element `el`.
pub(super) fn parse_transform(r: &Reader<'_>, el: &Element) -> Result<Transform> {
    let mut m = DMat4::IDENTITY;
    let mut lookat = None;
    for op in &el.children {
        let step = match op.name.as_str() {
            "translate" => {
                check_attrs(r, op, &["x", "y", "z", "value"])?;
                DMat4::from_translation(xyz(r, op, 0.0)?)
            }
            "scale" => {
                check_attrs(r, op, &["x", "y", "z", "value"])?;
                let s = xyz(r, op, 1.0)?;
                if s.cmpeq(DVec3::ZERO).any() {
                    return Err(r.error(op, "a scale factor is zero: the object would collapse"));
                }
                DMat4::from_scale(s)
            }
            "rotate" => {
                check_attrs(r, op, &["x", "y", "z", "value", "angle"])?;
                let axis = xyz(r, op, 0.0)?;
                let angle = op
                    .attr("angle")
                    .ok_or_else(|| r.error(op, "<rotate> needs an `angle` (degrees)"))?;
                let angle = match numbers(angle).map_err(|e| r.error(op, e))?[..] {
                    [a] => a,
                    _ => return Err(r.error(op, "`angle` is one number")),
                };
                if axis.length_squared() == 0.0 {
                    return Err(r.error(op, "the rotation axis is zero"));
                }
                rotation(axis, angle)
            }
            "matrix" => {
                check_attrs(r, op, &["value"])?;
                let v = op
                    .attr("value")
                    .ok_or_else(|| r.error(op, "<matrix> needs a `value`"))?;
                let n = numbers(v).map_err(|e| r.error(op, e))?;
                let rows: [[f64; 4]; 4] = match n.len() {
                    16 => std::array::from_fn(|i| std::array::from_fn(|j| n[4 * i + j])),
                    9 => std::array::from_fn(|i| {
                        std::array::from_fn(|j| match (i, j) {
                            (3, 3) => 1.0,
                            (3, _) | (_, 3) => 0.0,
                            _ => n[3 * i + j],
                        })
                    }),
                    k => {
                        return Err(
                            r.error(op, format!("a matrix has 16 numbers (or 9), found {k}"))
                        )
                    }
                };
                if rows[3] != [0.0, 0.0, 0.0, 1.0] {
                    return Err(r.error(
                        op,
                        "a projective matrix (last row not 0 0 0 1): beamrad transforms are affine",
                    ));
                }
                DMat4::from_cols_array_2d(&rows).transpose()
            }
            "lookat" | "lookAt" => {
                check_attrs(r, op, &["origin", "target", "up"])?;
                let origin = vector_attr(r, op, "origin")?
                    .ok_or_else(|| r.error(op, "<lookat> needs an `origin`"))?;
                let target = vector_attr(r, op, "target")?
                    .ok_or_else(|| r.error(op, "<lookat> needs a `target`"))?;
                let up = vector_attr(r, op, "up")?.filter(|u| u.length_squared() > 0.0);
                let dir = (target - origin)
                    .try_normalize()
                    .ok_or_else(|| r.error(op, "`target` equals `origin`: no view direction"))?;
                let up_used = up.unwrap_or_else(|| any_perpendicular(dir));
                let l = look_at(origin, target, up_used).ok_or_else(|| {
                    r.error(
                        op,
                        "`up` is parallel to `target - origin`: the frame is undefined",
                    )
                })?;
                lookat = Some((origin, target, up));
                l
            }
            other => {
                return Err(r.error(
                    op,
                    format!(
                        "<{other}> is not a transform operation (translate, rotate, scale, \
                         matrix, lookat)"
                    ),
                ))
            }
        };
        m = step * m;
    }
    if !m.is_finite() {
        return Err(r.error(el, "the transform is not finite"));
    }
    let single_lookat = el.children.len() == 1 && lookat.is_some();
    Ok(Transform {
        matrix: m,
        lookat: lookat.filter(|_| single_lookat),
    })
}

impl<'d> Plugin<'_, 'd> {
    /// A `<transform>` (an `<animation>` is refused: beamrad renders one instant).
    pub fn transform(&self, name: &str) -> Result<Option<(Transform, &'d Element)>> {
        let Some(p) = self.prop(name) else {
            return Ok(None);
        };
        if p.name == "animation" {
            return Err(self.r.error(
                p,
                "animated transforms (motion blur) are not supported: beamrad renders one instant",
            ));
        }
        self.expect(p, &["transform"])?;
        if let Some((a, _)) = p.attrs.iter().find(|(a, _)| a != "name") {
            return Err(self.r.error(p, format!("unknown attribute `{a}`")));
        }
        Ok(Some((parse_transform(self.r, p)?, p)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    // glam's quaternion (through the system libm) is the independent check of the formula.
    #[allow(clippy::disallowed_methods)]
    fn quarter_turns_are_exact() {
        let r = rotation(DVec3::Y, 90.0);
        assert_eq!(r.transform_vector3(DVec3::X), DVec3::new(0.0, 0.0, -1.0));
        assert_eq!(r.transform_vector3(DVec3::Z), DVec3::X);
        let r = rotation(DVec3::Z, -270.0);
        assert_eq!(r.transform_vector3(DVec3::X), DVec3::Y);
        let r = rotation(DVec3::new(1.0, 1.0, 0.0), 30.0);
        let q =
            glam::DQuat::from_axis_angle(DVec3::new(1.0, 1.0, 0.0).normalize(), 30f64.to_radians());
        assert!((r.transform_vector3(DVec3::Z) - q * DVec3::Z).length() < 1e-15);
    }

    #[test]
    fn look_at_maps_z_to_the_target_and_y_up() {
        let m = look_at(
            DVec3::new(0.0, 1.0, -4.0),
            DVec3::new(0.0, 1.0, 0.0),
            DVec3::Y,
        )
        .unwrap();
        assert_eq!(m.transform_vector3(DVec3::Z), DVec3::Z);
        assert_eq!(m.transform_vector3(DVec3::Y), DVec3::Y);
        // Local +x is the image's left: up x dir.
        assert_eq!(m.transform_vector3(DVec3::X), DVec3::X);
        assert_eq!(m.transform_point3(DVec3::ZERO), DVec3::new(0.0, 1.0, -4.0));
        assert!(look_at(DVec3::ZERO, DVec3::Y, DVec3::Y).is_none());
    }
}
