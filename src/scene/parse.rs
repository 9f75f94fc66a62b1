//! TOML -> [`Scene`], with every check of the contract (`shared/scene-format.md`, version 1).
//!
//! The document is parsed with `toml_edit`, which keeps the byte span of every key and value,
//! and walked by hand (one function per table) so that every failure is one [`SceneError`]
//! with the file, the 1-based line:column where known, the dotted key (`render.width`,
//! `medium.0.g`, `shape.2.material`, `light.1.cone`) and the reason. Unknown keys are errors
//! everywhere, with a "did you mean" hint. `--set` overrides ([`Override`]) edit the document
//! before validation and are checked exactly like the file; errors in their values say so.
//!
//! # Extension keys (beyond version 1; all optional, so version-1 files keep working)
//! - `integrator.kernel = "constant" | "biweight"`: the 2D kernel over a photon disc
//!   (default `"constant"`).
//! - `integrator.backend = "brute"`: besides `"bbh"` and `"embree"`, the O(n) oracle loop.
//! - A mesh `transform` may be `{ matrix = [[a, b, c, d], [e, f, g, h], [i, j, k, l],
//!   [0, 0, 0, 1]] }`: a general affine transform (row-major, `p' = M p`), instead of
//!   `scale`/`rotate`/`translate`; the form a Mitsuba `toWorld` takes.
//! - A `mesh` shape may give its triangles inline, `positions = [[x, y, z], ...]` and
//!   `triangles = [[i, j, k], ...]` (0-based), instead of a `file`; the same rules apply.
//!
//! # Defaults and choices the contract leaves open
//! - `[render]`: `spp = 1`, `seed = 0`, `max_depth = 16`; `[camera]`: `type = "perspective"`,
//!   `up = [0, 1, 0]`; `[integrator]`: [`IntegratorSettings::default`]; medium `g = 0`.
//! - A spot light's `falloff_start` is optional and defaults to `cone` (a hard edge); it must
//!   lie in `[0, cone]`, and `cone` in (0, 180).
//! - A shape's `material` is optional (none = black); `emission` defaults to `[0, 0, 0]`.
//! - `reflectance` must lie in [0, 1] per channel (more would create energy); `ior` > 0.
//! - Integer keys refuse floats (`spp = 2.0` is an error); float keys accept integers.
//!   `volume_photons`, `surface_photons` and `k` are at most 2^32 - 1.
//! - A mesh `transform`: `scale` is a number or `[sx, sy, sz]`, none of them zero (a negative
//!   factor mirrors the mesh and flips its winding, so its normals); the `rotate` axis is
//!   non-zero.
//! - Boxes (`bounds` of a medium, `box` shapes) need `min < max` on every axis.
//! - `[scene] medium` must name a medium without `bounds` (a bounded medium fills its box).
//! - The lights must emit: at least one `[[light]]` with a non-zero intensity or one shape with
//!   a non-zero emission.
//! - Tables may be written as `[name]` or inline (`name = { ... }`), arrays of tables as
//!   `[[name]]` or `name = [{ ... }]`.

mod access;
mod overrides;

use std::path::{Path, PathBuf};

use toml_edit::{ImDocument, Item};

use self::access::{suggestion, Context, Field, Result, Tbl};
use super::mesh::{affine_matrix, inline_mesh, load_mesh, MeshTransform};
use super::origins::Origins;
use super::{
    Backend, CameraDesc, DielectricTint, EstimatorKind, Geometry, IntegratorSettings, Kernel,
    LightDesc, MaterialDesc, MaterialKind, MediumDesc, MicrofacetKind, RadiusRule, RenderSettings,
    Roughness, SampleSequence, Scene, SceneError, ShapeDesc,
};
use crate::embree::MAX_COORDINATE;
use crate::image::srgb_encode;
use crate::math::{Aabb, Rgb, Vec3};
use crate::medium::albedo::AlbedoGrid;
use crate::medium::grid::{GridLoadError, GridMedium, Interpolation};
use crate::texture::{Filter, SurfaceColour, Texture, UvTransform, Wrap};
use std::sync::Arc;

/// One `--set KEY=VALUE` override, applied to the document before validation.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Override {
    /// Dotted key path, e.g. `medium.0.g`; numeric components index arrays of tables.
    pub key: String,
    /// A TOML value (`0.8`, `"embree"`, `[1, 2, 3]`); anything else is taken as a string.
    pub value: String,
}

impl std::str::FromStr for Override {
    type Err = String;

    /// Splits `KEY=VALUE` at the first `=` (for `--set`; usable as a clap value parser).
    fn from_str(text: &str) -> std::result::Result<Override, String> {
        match text.split_once('=') {
            Some((key, value)) if !key.trim().is_empty() => Ok(Override {
                key: key.trim().to_string(),
                value: value.trim().to_string(),
            }),
            _ => Err(format!(
                "`{text}` is not KEY=VALUE (e.g. `--set integrator.volume_photons=200000`)"
            )),
        }
    }
}

/// Largest image side, in pixels.
pub const MAX_IMAGE_SIZE: u32 = 32768;
/// Largest photon count or neighbour count.
pub const MAX_COUNT: usize = u32::MAX as usize;
/// Most gather rays per first diffuse hit (`integrator.final_gather`): beyond it a pixel
/// sample would trace thousands of rays, each with a volume estimate, for a gain hidden by
/// the surface map's own bias long before.
pub const MAX_FINAL_GATHER: u32 = 4096;
/// Most `[[medium]]` tables in a scene.
pub const MAX_MEDIA: usize = u16::MAX as usize + 1;

/// Validates TOML scene text; `path` names it in errors and anchors relative mesh paths.
pub(super) fn parse_toml(text: &str, path: &Path, overrides: &[Override]) -> Result<Scene> {
    if let Some(o) = overrides.iter().find(|o| o.key.starts_with('$')) {
        return Err(SceneError {
            file: path.to_path_buf(),
            location: None,
            key: o.key.clone(),
            reason: format!(
                "`{}={}` sets a Mitsuba scene parameter (`-D`), but this is a TOML scene",
                o.key, o.value
            ),
        });
    }
    let cx = Context {
        file: path,
        text,
        overridden: Vec::new(),
        origins: None,
    };
    let document = ImDocument::parse(text).map_err(|e| {
        let location = e.span().and_then(|s| cx.line_col(s.start));
        SceneError {
            file: path.to_path_buf(),
            location,
            key: String::new(),
            reason: format!(
                "TOML syntax error: {}",
                e.message().trim().lines().collect::<Vec<_>>().join("; ")
            ),
        }
    })?;
    build_with_overrides(cx, document.into_item(), overrides)
}

/// Validates a scene document that another reader made (a translated Mitsuba scene), with
/// `overrides` applied exactly as to a file. `origins` says where each key came from, so
/// that errors name the source file, line:column and element; `path` anchors relative mesh
/// paths.
pub(super) fn parse_document(
    root: Item,
    path: &Path,
    origins: &Origins,
    overrides: &[Override],
) -> Result<Scene> {
    let cx = Context {
        file: path,
        text: "",
        overridden: Vec::new(),
        origins: Some(origins),
    };
    build_with_overrides(cx, root, overrides)
}

fn build_with_overrides(
    mut cx: Context<'_>,
    mut root: Item,
    overrides: &[Override],
) -> Result<Scene> {
    let path = cx.file;
    for o in overrides {
        overrides::apply(&mut root, o).map_err(|reason| SceneError {
            file: path.to_path_buf(),
            location: None,
            key: o.key.clone(),
            reason: format!("bad `--set {}={}`: {reason}", o.key, o.value),
        })?;
        let key = o
            .key
            .split('.')
            .map(str::trim)
            .collect::<Vec<_>>()
            .join(".");
        cx.overridden.push((key, o.value.clone()));
    }
    build_scene(&cx, &root)
}

fn build_scene(cx: &Context<'_>, root: &Item) -> Result<Scene> {
    let root = Tbl {
        cx,
        path: String::new(),
        table: root
            .as_table_like()
            .ok_or_else(|| cx.error("", None, "the document is not a table"))?,
        span: None,
    };
    root.check_keys(&[
        "render",
        "camera",
        "integrator",
        "scene",
        "medium",
        "material",
        "shape",
        "light",
    ])?;
    let render = parse_render(&root.req("render")?.table()?)?;
    let camera = parse_camera(&root.req("camera")?.table()?)?;
    let integrator = match root.get("integrator") {
        Some(f) => parse_integrator(&f.table()?)?,
        None => IntegratorSettings::default(),
    };
    let base_dir = cx.file.parent().map(Path::to_path_buf).unwrap_or_default();
    let media = each_table(&root, "medium", |t| parse_medium(t, &base_dir))?;
    if media.len() > MAX_MEDIA {
        return Err(cx.error(
            "medium",
            None,
            format!(
                "{} media: at most {MAX_MEDIA} (photons record their medium in 16 bits)",
                media.len()
            ),
        ));
    }
    check_unique_names(&root, "medium", media.iter().map(|m| m.name.as_str()))?;
    let global_medium = match root.get("scene") {
        Some(f) => parse_scene_table(&f.table()?, &media)?,
        None => None,
    };
    let materials = each_table(&root, "material", |t| parse_material(t, &base_dir))?;
    check_unique_names(&root, "material", materials.iter().map(|m| m.name.as_str()))?;
    let mut shapes = each_table(&root, "shape", |t| {
        parse_shape(t, &materials, &media, &base_dir)
    })?;
    let mut media = media;
    place_interiors(&root, &mut media, &mut shapes, global_medium)?;
    if media.len() > MAX_MEDIA {
        return Err(cx.error(
            "shape",
            None,
            format!(
                "{} media with the copies for shapes sharing an interior: at most {MAX_MEDIA}",
                media.len()
            ),
        ));
    }
    check_media(cx, &media, &root)?;
    let lights = each_table(&root, "light", |t| parse_light(t, &base_dir))?;
    let mut environments = lights.iter().enumerate().filter(|(_, l)| {
        matches!(
            l,
            LightDesc::Environment { .. } | LightDesc::EnvironmentMap { .. }
        )
    });
    if let (Some(_), Some((second, _))) = (environments.next(), environments.next()) {
        let span = root
            .get("light")
            .and_then(|f| f.item.get(second)?.get("type")?.span());
        return Err(cx.error(
            &format!("light.{second}.type"),
            span,
            "a second environment light: a scene has at most one (add their radiances)",
        ));
    }

    let emits = lights.iter().any(|l| match l {
        LightDesc::Point { intensity, .. } | LightDesc::Spot { intensity, .. } => {
            intensity.max_element() > 0.0
        }
        LightDesc::Distant { irradiance, .. } => irradiance.max_element() > 0.0,
        LightDesc::Environment { radiance } => radiance.max_element() > 0.0,
        LightDesc::EnvironmentMap { .. } => true,
    }) || shapes.iter().any(|s| s.emission.max_element() > 0.0);
    if !emits {
        return Err(cx.error(
            "light",
            None,
            "the scene has no light: add a `[[light]]` with a non-zero `intensity` (`irradiance`) or a \
             `[[shape]]` with a non-zero `emission`",
        ));
    }

    Ok(Scene {
        source: cx.file.to_path_buf(),
        render,
        camera,
        integrator,
        media,
        global_medium,
        materials,
        shapes,
        lights,
    })
}

/// Parses every element of the array of tables `key` (none when absent).
fn each_table<T>(
    root: &Tbl<'_>,
    key: &str,
    mut parse: impl FnMut(&Tbl<'_>) -> Result<T>,
) -> Result<Vec<T>> {
    match root.get(key) {
        Some(field) => field.tables()?.iter().map(&mut parse).collect(),
        None => Ok(Vec::new()),
    }
}

fn parse_render(t: &Tbl<'_>) -> Result<RenderSettings> {
    t.check_keys(&["width", "height", "spp", "seed", "max_depth"])?;
    Ok(RenderSettings {
        width: t.req("width")?.u32_in(1, MAX_IMAGE_SIZE)?,
        height: t.req("height")?.u32_in(1, MAX_IMAGE_SIZE)?,
        spp: t.opt("spp", 1, |f| f.u32_in(1, u32::MAX))?,
        seed: t.opt("seed", 0, Field::u64)?,
        max_depth: t.opt("max_depth", 16, |f| f.u32_in(1, u32::MAX))?,
    })
}

fn parse_camera(t: &Tbl<'_>) -> Result<CameraDesc> {
    t.check_keys(&["type", "from", "to", "up", "fov"])?;
    t.opt("type", (), |f| {
        f.choice("camera type", &[("perspective", ())])
    })?;
    let from = t.req("from")?.vec3()?;
    let to = t.req("to")?.vec3()?;
    let up = t.opt("up", Vec3::Y, Field::vec3)?;
    let fov_deg = t
        .req("fov")?
        .f32_where(|x| x > 0.0 && x < 180.0, "must be in (0, 180) degrees")?;

    let forward = (to - from).normalize_or_zero();
    if forward == Vec3::ZERO {
        return Err(t.error("to", "`to` equals `from`: the camera has no view direction"));
    }
    // |f x up| is the sine of the angle between them: below this the right axis is noise.
    if forward.cross(up.normalize_or_zero()).length() < 1e-4 {
        return Err(t.error(
            "up",
            "`up` is zero or parallel to the view direction `to - from`: the camera's right \
             axis `f x up` is undefined",
        ));
    }
    Ok(CameraDesc {
        from,
        to,
        up,
        fov_deg,
    })
}

fn parse_integrator(t: &Tbl<'_>) -> Result<IntegratorSettings> {
    t.check_keys(&[
        "estimator",
        "volume_photons",
        "surface_photons",
        "k",
        "radius",
        "step",
        "backend",
        "path_spp",
        "kernel",
        "radius_rule",
        "sampler",
        "photon_sampler",
        "final_gather",
        "irradiance_cache",
        "alpha",
    ])?;
    let d = IntegratorSettings::default();
    let settings = IntegratorSettings {
        estimator: t.opt("estimator", d.estimator, |f| {
            f.choice(
                "estimator",
                &[
                    ("beam", EstimatorKind::Beam),
                    ("conventional", EstimatorKind::Conventional),
                    ("path", EstimatorKind::Path),
                    ("analytic", EstimatorKind::Analytic),
                ],
            )
        })?,
        volume_photons: t.opt("volume_photons", d.volume_photons, |f| {
            f.usize_in(0, MAX_COUNT)
        })?,
        surface_photons: t.opt("surface_photons", d.surface_photons, |f| {
            f.usize_in(0, MAX_COUNT)
        })?,
        k: t.opt("k", d.k, |f| f.usize_in(1, MAX_COUNT))?,
        radius: t.opt("radius", d.radius, |f| {
            f.f32_where(|x| x >= 0.0, "must be >= 0")
        })?,
        step: t.opt("step", d.step, |f| f.f32_where(|x| x > 0.0, "must be > 0"))?,
        backend: t.opt("backend", d.backend, |f| {
            f.choice(
                "backend",
                &[
                    ("bbh", Backend::Bbh),
                    ("embree", Backend::Embree),
                    ("brute", Backend::Brute),
                ],
            )
        })?,
        path_spp: t.opt("path_spp", d.path_spp, |f| f.u32_in(1, u32::MAX))?,
        final_gather: t.opt("final_gather", d.final_gather, |f| {
            f.u32_in(0, MAX_FINAL_GATHER)
        })?,
        irradiance_cache: t.opt("irradiance_cache", d.irradiance_cache, |f| {
            f.f32_where(
                |a| (0.0..=1.0).contains(&a),
                "must be in [0, 1] (0 = no cache)",
            )
        })?,
        kernel: t.opt("kernel", d.kernel, |f| {
            f.choice(
                "kernel",
                &[
                    ("constant", Kernel::Constant),
                    ("biweight", Kernel::Biweight),
                ],
            )
        })?,
        radius_rule: t.opt("radius_rule", d.radius_rule, |f| {
            f.choice(
                "radius_rule",
                &[
                    ("knn", RadiusRule::Knn),
                    ("knn-extrapolated", RadiusRule::KnnExtrapolated),
                    ("area-ratio", RadiusRule::AreaRatio),
                ],
            )
        })?,
        sampler: t.opt("sampler", d.sampler, |f| {
            f.choice(
                "sampler",
                &[
                    ("sobol", SampleSequence::QuasiRandom),
                    ("independent", SampleSequence::Independent),
                ],
            )
        })?,
        photon_sampler: t.opt("photon_sampler", d.photon_sampler, |f| {
            f.choice(
                "photon_sampler",
                &[
                    ("halton", SampleSequence::QuasiRandom),
                    ("independent", SampleSequence::Independent),
                ],
            )
        })?,
        alpha: t.opt("alpha", d.alpha, |f| {
            f.f32_where(|a| a > 0.0 && a < 1.0, "must be in (0, 1)")
        })?,
        pass_scale: d.pass_scale,
    };
    // `irradiance_cache` with `final_gather = 0` is no error: it caches gathers, and there
    // are none (the plan says so), so `--set integrator.final_gather=0` alone turns a scene's
    // gathering off.
    Ok(settings)
}

fn parse_scene_table(t: &Tbl<'_>, media: &[MediumDesc]) -> Result<Option<usize>> {
    t.check_keys(&["medium"])?;
    let Some(field) = t.get("medium") else {
        return Ok(None);
    };
    let index = medium_index(&field, media)?;
    let name = &media[index].name;
    if media[index].bounds.is_some() {
        return Err(field.error(format!(
            "medium \"{name}\" has `bounds`: the medium that fills all space must have none \
             (a bounded medium already fills its box)"
        )));
    }
    Ok(Some(index))
}

/// The index of the medium `field` names.
fn medium_index(field: &Field<'_>, media: &[MediumDesc]) -> Result<usize> {
    let name = field.name()?;
    resolve_name(field, name, "medium", media.iter().map(|m| m.name.as_str()))
}

/// `{ min = [..], max = [..] }` with `min < max` on every axis.
fn parse_box(t: &Tbl<'_>) -> Result<Aabb> {
    let min = t.req("min")?.vec3()?;
    let max = t.req("max")?.vec3()?;
    if !min.cmplt(max).all() {
        return Err(t.error(
            "max",
            format!("`min` must be below `max` on every axis (min = {min}, max = {max})"),
        ));
    }
    Ok(Aabb::new(min, max))
}

fn parse_medium(t: &Tbl<'_>, base_dir: &Path) -> Result<MediumDesc> {
    t.check_keys(&[
        "name", "sigma_a", "sigma_s", "sigma_t", "albedo", "g", "bounds", "density",
    ])?;
    let name = t.req("name")?.name()?.to_string();
    let g = t.opt("g", 0.0, |f| {
        f.f32_where(|g| g > -1.0 && g < 1.0, "must be in (-1, 1)")
    })?;
    let albedo_grid = t.get("albedo").is_some_and(|f| f.item.is_table_like());
    if albedo_grid && t.get("density").is_none() {
        return Err(t.error(
            "albedo",
            "an albedo grid varies the albedo of a grid medium: give the medium a `density` \
             (for a constant density, a grid of one voxel)",
        ));
    }
    let (sigma_a, sigma_s, albedo) = parse_coefficients(t, base_dir)?;
    if let Some(f) = t.get("density") {
        if t.get("bounds").is_some() {
            return Err(t.error(
                "bounds",
                "a medium with a `density` grid fills the grid's box: give `bounds` or `density`, not both",
            ));
        }
        let density = Arc::new(parse_density(&f.table()?, base_dir)?);
        return Ok(MediumDesc {
            name,
            sigma_a,
            sigma_s,
            g,
            bounds: Some(density.world_bounds),
            density: Some(density),
            albedo,
            interior_of: None,
        });
    }
    Ok(MediumDesc {
        name,
        sigma_a,
        sigma_s,
        g,
        bounds: match t.get("bounds") {
            Some(f) => {
                let b = f.table()?;
                b.check_keys(&["min", "max"])?;
                Some(parse_box(&b)?)
            }
            None => None,
        },
        density: None,
        albedo: None,
        interior_of: None,
    })
}

/// A medium's coefficients: `sigma_a` and `sigma_s`, or `sigma_t` and `albedo` (a colour:
/// `sigma_s = albedo sigma_t`, `sigma_a = sigma_t - sigma_s`; or a grid table, whose lookups
/// split `sigma_t` at each point: `sigma_s` is then `sigma_t` and `sigma_a` 0, see
/// [`MediumDesc::albedo`]).
fn parse_coefficients(t: &Tbl<'_>, base_dir: &Path) -> Result<(Rgb, Rgb, Option<Arc<AlbedoGrid>>)> {
    let Some(st) = t.get("sigma_t") else {
        if t.get("albedo").is_some() {
            return Err(t.error(
                "albedo",
                "`albedo` goes with `sigma_t` (give `sigma_t` and `albedo`, or `sigma_a` and `sigma_s`)",
            ));
        }
        return Ok((
            t.req("sigma_a")?.colour()?,
            t.req("sigma_s")?.colour()?,
            None,
        ));
    };
    for key in ["sigma_a", "sigma_s"] {
        if t.get(key).is_some() {
            return Err(t.error(
                key,
                "give `sigma_a` and `sigma_s`, or `sigma_t` and `albedo`, not both",
            ));
        }
    }
    let sigma_t = st.colour()?;
    let albedo = t.req("albedo")?;
    if albedo.item.is_table_like() {
        let grid = parse_albedo_grid(&albedo.table()?, base_dir)?;
        return Ok((Rgb::ZERO, sigma_t, Some(Arc::new(grid))));
    }
    let a = albedo.colour()?;
    if a.max_element() > 1.0 {
        return Err(albedo.error(format!(
            "an albedo must lie in [0, 1] per channel, found [{}, {}, {}]",
            a.x, a.y, a.z
        )));
    }
    let sigma_s = a * sigma_t;
    Ok(((sigma_t - sigma_s).max(Rgb::ZERO), sigma_s, None))
}

/// A grid table's keys (`file`, `grid`, `interpolation`, `box`, `transform`), read.
struct GridKeys<'a> {
    file_field: Field<'a>,
    file: std::path::PathBuf,
    grid_name: &'a str,
    interpolation: Interpolation,
    fit: Option<Aabb>,
    transform: glam::DMat4,
}

fn parse_grid_keys<'a>(
    t: &Tbl<'a>,
    base_dir: &Path,
    default_grid: &'a str,
) -> Result<GridKeys<'a>> {
    t.check_keys(&["file", "grid", "interpolation", "transform", "box"])?;
    let file_field = t.req("file")?;
    let file = base_dir.join(file_field.name()?);
    let grid_name = t.opt("grid", default_grid, |f| f.name())?;
    let interpolation = t.opt("interpolation", Interpolation::Trilinear, |f| {
        f.choice(
            "interpolation",
            &[
                ("trilinear", Interpolation::Trilinear),
                ("nearest", Interpolation::Nearest),
            ],
        )
    })?;
    let transform = match t.get("transform") {
        Some(f) => parse_transform(&f.table()?)?.to_dmat4(),
        None => glam::DMat4::IDENTITY,
    };
    let fit = match t.get("box") {
        Some(f) => {
            let b = f.table()?;
            b.check_keys(&["min", "max"])?;
            Some(parse_box(&b)?)
        }
        None => None,
    };
    Ok(GridKeys {
        file_field,
        file,
        grid_name,
        interpolation,
        fit,
        transform,
    })
}

/// A grid file's error placed at the key it is about.
fn grid_error(
    t: &Tbl<'_>,
    keys: &GridKeys<'_>,
    e: GridLoadError,
    default_grid: &str,
) -> SceneError {
    match e {
        GridLoadError::File(reason) => keys.file_field.error(reason),
        GridLoadError::Grid(reason) => match t.get("grid") {
            Some(g) => g.error(reason),
            None => t.error(
                "grid",
                format!("{reason} (`grid` defaults to \"{default_grid}\")"),
            ),
        },
    }
}

/// `density = { file, grid, interpolation, box, transform }` of a heterogeneous medium: the
/// grid read, validated and placed (the file's own index-to-world transform, then `transform`).
fn parse_density(t: &Tbl<'_>, base_dir: &Path) -> Result<GridMedium> {
    let k = parse_grid_keys(t, base_dir, "density")?;
    GridMedium::load_fitted(&k.file, k.grid_name, k.interpolation, k.fit, k.transform)
        .map_err(|e| grid_error(t, &k, e, "density"))
}

/// `albedo = { file, grid, interpolation, box, transform }`: an albedo grid (a `.vol` of one
/// or three channels, or a `.vdb` float grid, grey), placed as a density grid is.
fn parse_albedo_grid(t: &Tbl<'_>, base_dir: &Path) -> Result<AlbedoGrid> {
    let k = parse_grid_keys(t, base_dir, "albedo")?;
    AlbedoGrid::load_fitted(&k.file, k.grid_name, k.interpolation, k.fit, k.transform)
        .map_err(|e| grid_error(t, &k, e, "albedo"))
}

/// Unique names, and bounded media whose boxes do not overlap.
fn check_media(cx: &Context<'_>, media: &[MediumDesc], root: &Tbl<'_>) -> Result<()> {
    // One box strictly inside the other: a medium inside a medium (the inner one wins).
    let nests = |a: &Aabb, b: &Aabb| a != b && (a.holds(b) || b.holds(a));
    for (j, b) in media.iter().enumerate() {
        for (i, a) in media[..j].iter().enumerate() {
            if let (Some(ba), Some(bb)) = (a.bounds, b.bounds) {
                if ba.overlaps(&bb) && !nests(&ba, &bb) {
                    let (key, span) = match b.interior_of {
                        Some(s) => (
                            format!("shape.{s}.interior"),
                            root.get("shape")
                                .and_then(|f| f.item.get(s)?.get("interior")?.span()),
                        ),
                        None => (
                            format!("medium.{j}.bounds"),
                            root.get("medium")
                                .and_then(|f| f.item.get(j)?.get("bounds")?.span()),
                        ),
                    };
                    return Err(cx.error(
                        &key,
                        span,
                        format!(
                            "the bounds of medium \"{}\" overlap those of medium \"{}\" \
                             (`medium.{i}`): the boxes of bounded media (a shape's interior: \
                             its box) must not overlap unless one lies inside the other",
                            b.name, a.name
                        ),
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Refuses a name used twice in the array of tables `key`.
fn check_unique_names<'n>(
    root: &Tbl<'_>,
    key: &str,
    names: impl Iterator<Item = &'n str>,
) -> Result<()> {
    let names: Vec<&str> = names.collect();
    for (j, name) in names.iter().enumerate() {
        if let Some(i) = names[..j].iter().position(|n| n == name) {
            let span = root
                .get(key)
                .and_then(|f| f.item.get(j)?.get("name")?.span());
            return Err(root.cx.error(
                &format!("{key}.{j}.name"),
                span,
                format!("duplicate name \"{name}\" (also `{key}.{i}.name`)"),
            ));
        }
    }
    Ok(())
}

/// The index of `name` among `known`, or an error at `field` with a hint.
fn resolve_name<'n>(
    field: &Field<'_>,
    name: &str,
    what: &str,
    known: impl Iterator<Item = &'n str> + Clone,
) -> Result<usize> {
    known.clone().position(|n| n == name).ok_or_else(|| {
        let listed: Vec<String> = known.clone().map(|n| format!("\"{n}\"")).collect();
        let defined = if listed.is_empty() {
            format!("no `[[{what}]]` is defined")
        } else {
            format!("defined: {}", listed.join(", "))
        };
        field.error(format!(
            "unknown {what} \"{name}\"{} ({defined})",
            suggestion(name, known)
        ))
    })
}

/// A reflectance: `[r, g, b]`, or a texture table (see [`parse_texture`]); in [0, 1].
fn parse_reflectance(t: &Tbl<'_>, key: &str, base_dir: &Path) -> Result<SurfaceColour> {
    let field = t.req(key)?;
    let (colour, max) = if field.item.is_table_like() {
        let texture = parse_texture(&field.table()?, base_dir)?;
        let max = texture.max();
        (SurfaceColour::Texture(Arc::new(texture)), max)
    } else {
        let c = field.colour()?;
        (SurfaceColour::Constant(c), c)
    };
    if max.max_element() > 1.0 {
        return Err(field.error(format!(
            "must be in [0, 1] per channel (a surface cannot reflect more than it \
             receives), found{} [{}, {}, {}]",
            if colour.is_textured() {
                " texels up to"
            } else {
                ""
            },
            max.x,
            max.y,
            max.z
        )));
    }
    Ok(colour)
}

/// A texture table: `{ bitmap = "wood.png", filter = "bilinear" | "nearest" }` (an image
/// read through OpenImageIO, 8-bit formats sRGB-decoded) or `{ checkerboard = [[r, g, b],
/// [r, g, b]] }` (Mitsuba's `color0`, `color1`), either with `uv_scale = [su, sv]` (or one
/// number) or the full `to_uv = [[a, b, c], [d, e, f]]`: `(u', v') = (a u + b v + c,
/// d u + e v + f)`.
fn parse_texture(t: &Tbl<'_>, base_dir: &Path) -> Result<Texture> {
    let mut to_uv = UvTransform::IDENTITY;
    if let Some(f) = t.get("uv_scale") {
        let scale = match f.f32() {
            Ok(s) => [s, s],
            Err(_) => f.numbers::<2>("a number or an array of 2 numbers [su, sv]")?,
        };
        to_uv = UvTransform::scale_offset(scale, [0.0, 0.0]);
    }
    if let Some(f) = t.get("to_uv") {
        if t.get("uv_scale").is_some() {
            return Err(f.error("give `to_uv` or `uv_scale`, not both"));
        }
        let rows = f.vec3_list()?;
        let affine = rows.len() == 2 || (rows.len() == 3 && rows[2] == Vec3::new(0.0, 0.0, 1.0));
        if !affine {
            return Err(f.error(
                "expected 2 rows [[a, b, c], [d, e, f]] (or 3 with the last [0, 0, 1]): an affine map of (u, v)",
            ));
        }
        to_uv = UvTransform([
            rows[0].x, rows[0].y, rows[0].z, rows[1].x, rows[1].y, rows[1].z,
        ]);
    }
    match (t.get("bitmap"), t.get("checkerboard")) {
        (Some(file_field), None) => {
            t.check_keys(&["bitmap", "filter", "wrap", "raw", "uv_scale", "to_uv"])?;
            let filter = t.opt("filter", Filter::Bilinear, |f| {
                f.choice(
                    "texture filter",
                    &[("bilinear", Filter::Bilinear), ("nearest", Filter::Nearest)],
                )
            })?;
            let wrap = t.opt("wrap", Wrap::Repeat, |f| {
                f.choice(
                    "texture wrap mode",
                    &[
                        ("repeat", Wrap::Repeat),
                        ("clamp", Wrap::Clamp),
                        ("mirror", Wrap::Mirror),
                    ],
                )
            })?;
            let raw = t.opt("raw", false, |f| f.boolean())?;
            let file = base_dir.join(file_field.name()?);
            let mut image =
                crate::image::Image::read(&file).map_err(|e| file_field.error(e.to_string()))?;
            let encoded =
                crate::image::ImageFormat::from_path(&file).is_ok_and(|f| f.is_display_encoded());
            if raw && encoded {
                // The stored 8-bit values themselves (a roughness or mask map, say), undoing
                // the reader's sRGB decode.
                for p in &mut image.pixels {
                    *p = Rgb::new(srgb_encode(p.x), srgb_encode(p.y), srgb_encode(p.z));
                }
            }
            Ok(Texture::bitmap(file, &image, filter, wrap, to_uv))
        }
        (None, Some(f)) => {
            t.check_keys(&["checkerboard", "uv_scale", "to_uv"])?;
            let colours = f.vec3_list()?;
            let [color0, color1] = <[Vec3; 2]>::try_from(colours).map_err(|_| {
                f.error("expected two colours [[r, g, b], [r, g, b]] (color0, color1)")
            })?;
            if color0.min_element() < 0.0 || color1.min_element() < 0.0 {
                return Err(f.error("colours must not be negative"));
            }
            Ok(Texture::Checkerboard {
                color0,
                color1,
                to_uv,
            })
        }
        (Some(_), Some(f)) => Err(f.error("a texture is a `bitmap` or a `checkerboard`, not both")),
        (None, None) => Err(t.error(
            "bitmap",
            "a texture table needs `bitmap = \"file\"` or `checkerboard = [[r, g, b], [r, g, b]]`",
        )),
    }
}

fn parse_material(t: &Tbl<'_>, base_dir: &Path) -> Result<MaterialDesc> {
    let name = t.req("name")?.name()?.to_string();
    let ty = t.req("type")?;
    let reflectance = |t: &Tbl<'_>| parse_reflectance(t, "reflectance", base_dir);
    let specular_reflectance = |t: &Tbl<'_>| specular_reflectance_or_default(t, base_dir);
    let kind = match ty.choice(
        "material type",
        &[
            ("diffuse", 0),
            ("mirror", 1),
            ("dielectric", 2),
            ("thindielectric", 3),
            ("conductor", 4),
            ("roughdielectric", 5),
            ("plastic", 6),
        ],
    )? {
        0 => {
            t.check_keys(&[
                "name",
                "type",
                "reflectance",
                "roughness",
                "fast_approximation",
            ])?;
            let alpha = t.opt("roughness", 0.0, |f| {
                f.f32_where(
                    |a| (0.0..=4.0).contains(&a),
                    "must be in [0, 4] (alpha, the facets' RMS slope; 0: Lambert)",
                )
            })?;
            if alpha > 0.0 {
                MaterialKind::RoughDiffuse {
                    reflectance: reflectance(t)?,
                    alpha,
                    fast: t.opt("fast_approximation", false, |f| f.boolean())?,
                }
            } else {
                if let Some(f) = t.get("fast_approximation") {
                    return Err(f.error("needs a `roughness` above 0"));
                }
                MaterialKind::Diffuse {
                    reflectance: reflectance(t)?,
                }
            }
        }
        1 => {
            t.check_keys(&["name", "type", "reflectance"])?;
            MaterialKind::Mirror {
                reflectance: reflectance(t)?,
            }
        }
        2 => {
            t.check_keys(&["name", "type", "ior", TINT[0], TINT[1]])?;
            MaterialKind::Dielectric {
                ior: t.req("ior")?.f32_where(|x| x > 0.0, "must be > 0")?,
                tint: parse_tint(t, base_dir)?,
            }
        }
        3 => {
            t.check_keys(&["name", "type", "ior", TINT[0], TINT[1]])?;
            MaterialKind::ThinDielectric {
                ior: t.req("ior")?.f32_where(|x| x > 0.0, "must be > 0")?,
                tint: parse_tint(t, base_dir)?,
            }
        }
        4 => {
            t.check_keys(&[
                "name",
                "type",
                "eta",
                "k",
                "metal",
                "specular_reflectance",
                "roughness",
                "distribution",
            ])?;
            let (eta, k) = conductor_index(t)?;
            MaterialKind::Conductor {
                eta,
                k,
                specular_reflectance: specular_reflectance(t)?,
                roughness: parse_roughness(t, false)?,
            }
        }
        5 => {
            t.check_keys(&[
                "name",
                "type",
                "ior",
                "roughness",
                "distribution",
                TINT[0],
                TINT[1],
            ])?;
            MaterialKind::RoughDielectric {
                ior: t.req("ior")?.f32_where(|x| x > 0.0, "must be > 0")?,
                roughness: parse_roughness(t, true)?
                    .expect("a required roughness is given or refused"),
                tint: parse_tint(t, base_dir)?,
            }
        }
        _ => {
            t.check_keys(&[
                "name",
                "type",
                "ior",
                "reflectance",
                "specular_reflectance",
                "roughness",
                "distribution",
            ])?;
            let reflectance = match t.get("reflectance") {
                Some(_) => parse_reflectance(t, "reflectance", base_dir)?,
                None => SurfaceColour::Constant(Rgb::splat(0.5)),
            };
            MaterialKind::Plastic {
                ior: t.opt("ior", PLASTIC_IOR, |f| {
                    f.f32_where(|x| x > 0.0, "must be > 0")
                })?,
                reflectance,
                specular_reflectance: match specular_reflectance(t)? {
                    SurfaceColour::Constant(c) => c,
                    SurfaceColour::Texture(_) => {
                        return Err(t.error(
                            "specular_reflectance",
                            "a plastic's specular reflectance is one colour (its \
                             `reflectance` may be a texture)",
                        ))
                    }
                },
                roughness: parse_roughness(t, false)?,
            }
        }
    };
    Ok(MaterialDesc { name, kind })
}

/// A dielectric's tint keys.
const TINT: [&str; 2] = ["specular_reflectance", "specular_transmittance"];

/// `specular_reflectance` and `specular_transmittance` of a dielectric: colours or
/// textures in [0, 1], default white (clear glass).
fn parse_tint(t: &Tbl<'_>, base_dir: &Path) -> Result<DielectricTint> {
    let colour = |key: &str| match t.get(key) {
        Some(_) => parse_reflectance(t, key, base_dir),
        None => Ok(SurfaceColour::Constant(Rgb::ONE)),
    };
    Ok(DielectricTint {
        reflectance: colour(TINT[0])?,
        transmittance: colour(TINT[1])?,
    })
}

/// Mitsuba's default index of a plastic's coating (polypropylene).
pub const PLASTIC_IOR: f32 = 1.49;

/// `specular_reflectance`: a colour or texture in [0, 1], default white.
fn specular_reflectance_or_default(t: &Tbl<'_>, base_dir: &Path) -> Result<SurfaceColour> {
    match t.get("specular_reflectance") {
        Some(_) => parse_reflectance(t, "specular_reflectance", base_dir),
        None => Ok(SurfaceColour::Constant(Rgb::ONE)),
    }
}

/// RGB fits of measured metals' complex indices (eta, k) at about 650, 550 and 450 nm, as
/// renderers commonly tabulate them for RGB (Mitsuba's spectral data sampled at those
/// wavelengths).
pub const METALS: &[(&str, [f32; 3], [f32; 3])] = &[
    ("Ag", [0.155, 0.117, 0.138], [4.828, 3.122, 2.147]),
    ("Al", [1.657, 0.880, 0.521], [9.224, 6.270, 4.837]),
    ("Au", [0.143, 0.374, 1.442], [3.983, 2.385, 1.603]),
    ("Cu", [0.200, 0.924, 1.102], [3.912, 2.452, 2.142]),
];

/// A conductor's `eta` and `k` (both, or neither with `metal`: a name of [`METALS`], or
/// `"none"`, a perfect reflector: `eta = 0`, `k = 0`, for which the Fresnel term is 1).
fn conductor_index(t: &Tbl<'_>) -> Result<(Rgb, Rgb)> {
    match (t.get("eta"), t.get("k"), t.get("metal")) {
        (Some(e), Some(k), None) => Ok((e.colour()?, k.colour()?)),
        (None, None, Some(m)) => {
            let name = m.str()?;
            if name.eq_ignore_ascii_case("none") {
                return Ok((Rgb::ZERO, Rgb::ZERO));
            }
            METALS
                .iter()
                .find(|(n, _, _)| n.eq_ignore_ascii_case(name))
                .map(|(_, e, k)| (Rgb::from_array(*e), Rgb::from_array(*k)))
                .ok_or_else(|| {
                    let names: Vec<&str> = METALS.iter().map(|m| m.0).collect();
                    m.error(format!(
                        "unknown metal \"{name}\" (known: {}, or \"none\")",
                        names.join(", ")
                    ))
                })
        }
        (None, None, None) => Ok((Rgb::ZERO, Rgb::ZERO)),
        (Some(_), Some(_), Some(m)) => Err(m.error("give `metal` or `eta` and `k`, not both")),
        (Some(_), None, _) => Err(t.error("k", "a conductor with `eta` needs `k` too")),
        (None, Some(_), _) => Err(t.error("eta", "a conductor with `k` needs `eta` too")),
    }
}

/// `roughness = alpha` or `[alpha_u, alpha_v]` (in [0, 4]; 0 on both axes: smooth, `None`)
/// and `distribution = "ggx"` (default) or `"beckmann"`; `required`: it must be given and
/// above 0.
fn parse_roughness(t: &Tbl<'_>, required: bool) -> Result<Option<Roughness>> {
    let distribution = t.opt("distribution", MicrofacetKind::Ggx, |f| {
        f.choice(
            "microfacet distribution",
            &[
                ("ggx", MicrofacetKind::Ggx),
                ("beckmann", MicrofacetKind::Beckmann),
            ],
        )
    })?;
    let field = match (t.get("roughness"), required) {
        (Some(f), _) => f,
        (None, true) => {
            return Err(t.error(
                "roughness",
                "missing: a rough dielectric needs its `roughness` (alpha > 0)",
            ))
        }
        (None, false) => {
            if let Some(d) = t.get("distribution") {
                return Err(d.error("a distribution without a `roughness`"));
            }
            return Ok(None);
        }
    };
    let [alpha_u, alpha_v] = match field.f32() {
        Ok(a) => [a, a],
        Err(_) => field.numbers::<2>("a number or an array of 2 numbers [alpha_u, alpha_v]")?,
    };
    if !(0.0..=4.0).contains(&alpha_u) || !(0.0..=4.0).contains(&alpha_v) {
        return Err(field.error(format!(
            "must be in [0, 4] (alpha, the microfacets' RMS slope), found [{alpha_u}, {alpha_v}]"
        )));
    }
    if alpha_u == 0.0 && alpha_v == 0.0 {
        if required {
            return Err(field.error("must be > 0 (a smooth dielectric is `type = \"dielectric\"`)"));
        }
        return Ok(None);
    }
    Ok(Some(Roughness {
        distribution,
        alpha_u,
        alpha_v,
    }))
}

#[derive(Clone, Copy)]
enum ShapeType {
    Quad,
    Box,
    Sphere,
    Mesh,
}

fn parse_shape(
    t: &Tbl<'_>,
    materials: &[MaterialDesc],
    media: &[MediumDesc],
    base_dir: &Path,
) -> Result<ShapeDesc> {
    let ty = t.req("type")?.choice(
        "shape type",
        &[
            ("quad", ShapeType::Quad),
            ("box", ShapeType::Box),
            ("sphere", ShapeType::Sphere),
            ("mesh", ShapeType::Mesh),
        ],
    )?;
    let specific: &[&str] = match ty {
        ShapeType::Quad => &["origin", "edge_u", "edge_v"],
        ShapeType::Box => &["min", "max"],
        ShapeType::Sphere => &["center", "radius"],
        ShapeType::Mesh => &[
            "file",
            "transform",
            "positions",
            "triangles",
            "face_normals",
        ],
    };
    let known: Vec<&str> = ["type", "material", "emission", "interior", "exterior"]
        .into_iter()
        .chain(specific.iter().copied())
        .collect();
    t.check_keys(&known)?;
    let medium_key = |key: &str| -> Result<Option<usize>> {
        let Some(field) = t.get(key) else {
            return Ok(None);
        };
        if matches!(ty, ShapeType::Quad) {
            return Err(field.error(format!(
                "a quad encloses no volume: `{key}` goes on a box, a sphere or a closed mesh"
            )));
        }
        Ok(Some(medium_index(&field, media)?))
    };
    let interior = medium_key("interior")?;
    let exterior = medium_key("exterior")?;

    let geometry = match ty {
        ShapeType::Quad => {
            let origin = t.req("origin")?.vec3()?;
            let edge_u = t.req("edge_u")?.vec3()?;
            let edge_v = t.req("edge_v")?.vec3()?;
            if edge_u.cross(edge_v).normalize_or_zero() == Vec3::ZERO {
                return Err(t.error(
                    "edge_v",
                    "`edge_u` and `edge_v` are parallel or zero: the quad has no area and no \
                     normal",
                ));
            }
            Geometry::Quad {
                origin,
                edge_u,
                edge_v,
            }
        }
        ShapeType::Box => {
            let b = parse_box(t)?;
            Geometry::Box {
                min: b.min,
                max: b.max,
            }
        }
        ShapeType::Sphere => Geometry::Sphere {
            center: t.req("center")?.vec3()?,
            radius: t.req("radius")?.f32_where(|r| r > 0.0, "must be > 0")?,
        },
        ShapeType::Mesh => parse_mesh(t, base_dir)?,
    };

    if let Some(reason) = out_of_range(&geometry) {
        return Err(t.error("", reason));
    }

    let material = match t.get("material") {
        Some(field) => {
            let name = field.name()?;
            Some(resolve_name(
                &field,
                name,
                "material",
                materials.iter().map(|m| m.name.as_str()),
            )?)
        }
        None => None,
    };
    let emission = t.opt("emission", Vec3::ZERO, Field::colour)?;
    if (interior.is_some() || exterior.is_some())
        && material.is_none()
        && emission.max_element() > 0.0
    {
        return Err(t.error(
            "emission",
            "a shape without material that bounds a medium is no surface (it is crossed \
             unseen): it cannot emit; give it a material",
        ));
    }
    if interior.is_some() {
        if let Geometry::Mesh {
            positions, indices, ..
        } = &geometry
        {
            if let Some(reason) = open_mesh(positions, indices) {
                return Err(t.error(
                    "interior",
                    format!("a medium's boundary must be a closed mesh: {reason}"),
                ));
            }
        }
    }
    Ok(ShapeDesc {
        geometry,
        material,
        emission,
        interior,
        exterior,
    })
}

/// Why the triangles `indices` do not bound a volume, if they do not: every edge must be
/// shared by exactly two triangles that run along it in opposite directions (a closed,
/// consistently wound surface). Vertices within 1e-6 of the mesh's size of each other are
/// one vertex (files split them at texture seams, and print them rounded), and triangles
/// with two corners there (a sphere's poles) have no edges.
fn open_mesh(positions: &[Vec3], indices: &[[u32; 3]]) -> Option<String> {
    use std::collections::HashMap;
    let mut b = Aabb::EMPTY;
    for &p in positions {
        b.grow_point(p);
    }
    let cell = (f64::from(b.diagonal().max_element()) * 1e-6).max(f64::MIN_POSITIVE);
    let key = |p: Vec3| (p.as_dvec3() / cell).round().to_array().map(|x| x as i64);
    let mut first_at: HashMap<[i64; 3], u32> = HashMap::with_capacity(positions.len());
    let welded: Vec<u32> = positions
        .iter()
        .enumerate()
        .map(|(i, &p)| *first_at.entry(key(p)).or_insert(i as u32))
        .collect();
    // Directed edge -> how often it is used.
    let mut edges: HashMap<(u32, u32), u32> = HashMap::with_capacity(3 * indices.len());
    for t in indices {
        let t = t.map(|i| welded[i as usize]);
        if t[0] == t[1] || t[1] == t[2] || t[2] == t[0] {
            continue;
        }
        for k in 0..3 {
            *edges.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
        }
    }
    let mut keys: Vec<&(u32, u32)> = edges.keys().collect();
    keys.sort_unstable();
    for &&(a, b) in &keys {
        let forward = edges[&(a, b)];
        let backward = edges.get(&(b, a)).copied().unwrap_or(0);
        if forward > 1 {
            return Some(format!(
                "the edge between vertices {a} and {b} is run in the same direction by {forward} \
                 triangles (inconsistent winding or more than two triangles at an edge)"
            ));
        }
        if backward == 0 {
            return Some(format!(
                "the edge between vertices {a} and {b} belongs to one triangle only (a hole)"
            ));
        }
    }
    None
}

/// Makes each shape's `interior` medium fill the shape (`interior_of`, `bounds` = its box,
/// or for a grid the part of the grid's box inside it) and checks the declarations: the
/// medium has no `bounds` of its own and does not fill all space, and a shape's `exterior` is
/// the medium around it (the innermost other medium whose box holds the shape's box, else
/// `[scene] medium`, else none). A medium named by several shapes' `interior` fills each: the
/// second and later shapes get a copy of it (`NAME@shape.N`, a medium of its own: one region
/// per medium keeps `Media::at` a walk over regions).
fn place_interiors(
    root: &Tbl<'_>,
    media: &mut Vec<MediumDesc>,
    shapes: &mut [ShapeDesc],
    global_medium: Option<usize>,
) -> Result<()> {
    let at = |i: usize, key: &str, reason: String| {
        let span = root
            .get("shape")
            .and_then(|f| f.item.get(i)?.get(key)?.span());
        root.cx.error(&format!("shape.{i}.{key}"), span, reason)
    };
    // The box of each shape that declares a medium (a sphere's from its tessellation).
    let bounds: Vec<Option<Aabb>> = shapes
        .iter()
        .map(|s| {
            (s.interior.is_some() || s.exterior.is_some())
                .then(|| crate::geometry::TriMesh::from_geometry(&s.geometry).bounds())
        })
        .collect();
    for i in 0..shapes.len() {
        let Some(mut m) = shapes[i].interior else {
            continue;
        };
        let name = media[m].name.clone();
        if media[m].interior_of.is_some() {
            let mut copy = media[m].clone();
            copy.name = format!("{name}@shape.{i}");
            copy.bounds = copy.density.as_ref().map(|g| g.world_bounds);
            copy.interior_of = None;
            media.push(copy);
            m = media.len() - 1;
            shapes[i].interior = Some(m);
        }
        if let Some(grid) = &media[m].density {
            // A grid inside a shape: the medium is where both are (Mitsuba 3 too samples a
            // heterogeneous medium only inside its grid's box).
            let (g, s) = (
                grid.world_bounds,
                bounds[i].expect("a shape with an interior"),
            );
            let both = Aabb::new(g.min.max(s.min), g.max.min(s.max));
            if !both.min.cmplt(both.max).all() {
                return Err(at(
                    i,
                    "interior",
                    format!(
                        "the grid of medium \"{name}\" ({} to {}) does not meet the shape (box {} to {}): the medium would be empty",
                        g.min, g.max, s.min, s.max
                    ),
                ));
            }
            media[m].bounds = Some(both);
            media[m].interior_of = Some(i);
            continue;
        }
        if media[m].bounds.is_some() {
            return Err(at(
                i,
                "interior",
                format!("medium \"{name}\" has `bounds`: a shape's interior medium takes the shape's place (remove `bounds`)"),
            ));
        }
        if global_medium == Some(m) {
            return Err(at(
                i,
                "interior",
                format!("medium \"{name}\" is `[scene] medium`, which fills all space: a shape's interior needs a medium of its own"),
            ));
        }
        media[m].bounds = bounds[i];
        media[m].interior_of = Some(i);
    }
    for (i, s) in shapes.iter().enumerate() {
        let (Some(e), Some(b)) = (s.exterior, bounds[i]) else {
            continue;
        };
        let holds = |o: &Aabb| *o != b && o.holds(&b);
        // The innermost holder: the smallest box that holds this one.
        let around = media
            .iter()
            .enumerate()
            .filter(|(k, m)| Some(*k) != s.interior && m.bounds.as_ref().is_some_and(holds))
            .min_by(|(_, a), (_, c)| {
                let v = |m: &MediumDesc| {
                    let d = m.bounds.map_or(Vec3::ZERO, |b| b.diagonal()).as_dvec3();
                    d.x * d.y * d.z
                };
                v(a).total_cmp(&v(c))
            })
            .map(|(k, _)| k)
            .or(global_medium);
        if around != Some(e) {
            let there = match around {
                Some(k) => format!("medium \"{}\"", media[k].name),
                None => "no medium".to_string(),
            };
            return Err(at(
                i,
                "exterior",
                format!(
                    "the exterior is medium \"{}\", but around the shape is {there}: beamrad's \
                     media are where they are (a medium fills its shape or box, `[scene] medium` \
                     the rest), so `exterior` may only name that one",
                    media[e].name
                ),
            ));
        }
    }
    Ok(())
}

/// Why `geometry` reaches beyond the coordinates the ray tracer takes, if it does: every
/// point of a shape must stay within `MAX_COORDINATE` (1e18; Embree's limit) of the origin.
fn out_of_range(geometry: &Geometry) -> Option<String> {
    let far = |p: Vec3| !(p.abs().max_element() <= MAX_COORDINATE);
    let (what, bad) = match geometry {
        Geometry::Quad {
            origin,
            edge_u,
            edge_v,
        } => (
            "a corner",
            [
                *origin,
                *origin + *edge_u,
                *origin + *edge_v,
                *origin + *edge_u + *edge_v,
            ]
            .into_iter()
            .any(far),
        ),
        Geometry::Box { min, max } => ("a corner", far(*min) || far(*max)),
        Geometry::Sphere { center, radius } => (
            "its extent",
            far(*center + Vec3::splat(*radius)) || far(*center - Vec3::splat(*radius)),
        ),
        Geometry::Mesh { positions, .. } => ("a vertex", positions.iter().copied().any(far)),
    };
    bad.then(|| {
        format!(
            "{what} of the shape lies beyond {MAX_COORDINATE:e} from the origin (the largest \
             coordinate the ray tracer takes)"
        )
    })
}

/// `file` (relative to the scene file) or inline `positions` and `triangles`, and the
/// optional `transform`.
fn parse_mesh(t: &Tbl<'_>, base_dir: &Path) -> Result<Geometry> {
    let transform = match t.get("transform") {
        Some(f) => parse_transform(&f.table()?)?,
        None => MeshTransform::default(),
    };
    if t.get("file").is_none() && t.get("positions").is_some() {
        let positions = t.req("positions")?;
        let triangles = t.req("triangles")?;
        let mesh = inline_mesh(
            positions.vec3_list()?,
            triangles.index_triples()?,
            &transform,
        )
        .map_err(|reason| positions.error(reason))?;
        return Ok(Geometry::Mesh {
            positions: mesh.positions,
            indices: mesh.indices,
            normals: Vec::new(),
            uvs: Vec::new(),
            file: PathBuf::new(),
        });
    }
    for inline in ["positions", "triangles"] {
        if t.get(inline).is_some() {
            return Err(t.error(
                inline,
                format!("`{inline}` gives an inline mesh: it needs `positions` and `triangles` and no `file`"),
            ));
        }
    }
    let file_field = t.req("file")?;
    let file = base_dir.join(file_field.name()?);
    let mesh = load_mesh(&file, &transform).map_err(|reason| file_field.error(reason))?;
    let face_normals = t.opt("face_normals", false, |f| f.boolean())?;
    Ok(Geometry::Mesh {
        positions: mesh.positions,
        indices: mesh.indices,
        normals: if face_normals {
            Vec::new()
        } else {
            mesh.normals
        },
        uvs: mesh.uvs,
        file,
    })
}

fn parse_transform(t: &Tbl<'_>) -> Result<MeshTransform> {
    t.check_keys(&["scale", "rotate", "translate", "matrix"])?;
    if let Some(f) = t.get("matrix") {
        if let Some(other) = ["scale", "rotate", "translate"]
            .into_iter()
            .find(|k| t.get(k).is_some())
        {
            return Err(t.error(
                other,
                format!("`{other}` and `matrix` exclude each other (fold it into the matrix)"),
            ));
        }
        let matrix = affine_matrix(f.matrix4()?).map_err(|reason| f.error(reason))?;
        return Ok(MeshTransform {
            matrix: Some(matrix),
            ..MeshTransform::default()
        });
    }
    let scale = match t.get("scale") {
        Some(f) => {
            let s = if f.item.as_array().is_some() {
                f.vec3()?
            } else {
                Vec3::splat(f.f32()?)
            };
            if s.cmpeq(Vec3::ZERO).any() {
                return Err(f.error("a scale factor is zero: the mesh would collapse"));
            }
            s
        }
        None => Vec3::ONE,
    };
    let rotate = match t.get("rotate") {
        Some(f) => {
            let [ax, ay, az, degrees] =
                f.numbers::<4>("an array of 4 numbers [axis_x, axis_y, axis_z, degrees]")?;
            let axis = Vec3::new(ax, ay, az).normalize_or_zero();
            if axis == Vec3::ZERO {
                return Err(f.error("the rotation axis is zero"));
            }
            Some((axis, degrees))
        }
        None => None,
    };
    Ok(MeshTransform {
        scale,
        rotate,
        translate: t.opt("translate", Vec3::ZERO, Field::vec3)?,
        matrix: None,
    })
}

/// `type = "envmap"`: `file` (a lat-long EXR, HDR, PFM, PNG or JPEG image), `scale` (default
/// 1) and `transform` (a rotation: `rotate`, or a `matrix` whose 3x3 part is orthonormal).
fn parse_envmap(t: &Tbl<'_>, base_dir: &Path) -> Result<LightDesc> {
    t.check_keys(&["type", "file", "scale", "transform"])?;
    let file_field = t.req("file")?;
    let file = base_dir.join(file_field.name()?);
    let scale = t.opt("scale", 1.0, |f| {
        f.f32_where(|s| s >= 0.0, "must not be negative")
    })?;
    let rotation = match t.get("transform") {
        Some(f) => {
            let m = parse_transform(&f.table()?)?.to_dmat4();
            let r = glam::DMat3::from_mat4(m);
            let off = (r.transpose() * r - glam::DMat3::IDENTITY)
                .to_cols_array()
                .iter()
                .fold(0.0f64, |a, &b| a.max(b.abs()));
            if off > 1e-5 || r.determinant() < 0.0 || m.w_axis.truncate() != glam::DVec3::ZERO {
                return Err(f.error(
                    "an environment map's transform must be a rotation (no scale, mirror, shear or translation)",
                ));
            }
            r
        }
        None => glam::DMat3::IDENTITY,
    };
    let image = crate::image::Image::read(&file).map_err(|e| file_field.error(e.to_string()))?;
    let map = crate::light::envmap::EnvMap::new(file.clone(), &image, scale, rotation)
        .map_err(|reason| file_field.error(format!("`{}`: {reason}", file.display())))?;
    Ok(LightDesc::EnvironmentMap { map: Arc::new(map) })
}

/// The angular radius of the sun's disc seen from the earth, in degrees (the `sun` light's
/// default `angle`).
pub const SUN_ANGLE_DEG: f32 = 0.2666;

fn parse_light(t: &Tbl<'_>, base_dir: &Path) -> Result<LightDesc> {
    #[derive(Clone, Copy, PartialEq)]
    enum Type {
        Point,
        Spot,
        Directional,
        Sun,
        Constant,
        Envmap,
    }
    let ty = t.req("type")?.choice(
        "light type",
        &[
            ("point", Type::Point),
            ("spot", Type::Spot),
            ("directional", Type::Directional),
            ("sun", Type::Sun),
            ("constant", Type::Constant),
            ("envmap", Type::Envmap),
        ],
    )?;
    if ty == Type::Envmap {
        return parse_envmap(t, base_dir);
    }
    if ty == Type::Constant {
        t.check_keys(&["type", "radiance"])?;
        return Ok(LightDesc::Environment {
            radiance: t.req("radiance")?.colour()?,
        });
    }
    if ty == Type::Directional || ty == Type::Sun {
        if ty == Type::Sun {
            t.check_keys(&["type", "direction", "irradiance", "angle"])?;
        } else {
            t.check_keys(&["type", "direction", "irradiance"])?;
        }
        let direction = t.req("direction")?.vec3()?.normalize_or_zero();
        if direction == Vec3::ZERO || !direction.is_finite() {
            return Err(t.error("direction", "`direction` must not be the zero vector"));
        }
        let angle_deg = match ty {
            Type::Sun => t.opt("angle", SUN_ANGLE_DEG, |f| {
                f.f32_where(|a| a > 0.0 && a < 90.0, "must be in (0, 90) degrees")
            })?,
            _ => 0.0,
        };
        return Ok(LightDesc::Distant {
            direction,
            irradiance: t.req("irradiance")?.colour()?,
            angle_deg,
        });
    }
    if ty == Type::Point {
        t.check_keys(&["type", "position", "intensity"])?;
        return Ok(LightDesc::Point {
            position: t.req("position")?.vec3()?,
            intensity: t.req("intensity")?.colour()?,
        });
    }
    t.check_keys(&[
        "type",
        "position",
        "to",
        "intensity",
        "cone",
        "falloff_start",
    ])?;
    let position = t.req("position")?.vec3()?;
    let to = t.req("to")?.vec3()?;
    if (to - position).normalize_or_zero() == Vec3::ZERO {
        return Err(t.error(
            "to",
            "`to` equals `position`: the spot light has no direction",
        ));
    }
    let intensity = t.req("intensity")?.colour()?;
    let cone_deg = t
        .req("cone")?
        .f32_where(|c| c > 0.0 && c < 180.0, "must be in (0, 180) degrees")?;
    let falloff_start_deg = t.opt("falloff_start", cone_deg, |f| {
        f.f32_where(|x| x >= 0.0, "must be >= 0 degrees")
    })?;
    if falloff_start_deg > cone_deg {
        return Err(t.error(
            "falloff_start",
            format!("must not exceed `cone` ({cone_deg}), found {falloff_start_deg}"),
        ));
    }
    Ok(LightDesc::Spot {
        position,
        to,
        intensity,
        cone_deg,
        falloff_start_deg,
    })
}

#[cfg(test)]
mod tests;
