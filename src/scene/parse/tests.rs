//! Unit tests of the scene parser: one per error case of the contract, plus full scenes,
//! defaults and `--set`.

use std::path::{Path, PathBuf};

use super::*;
use crate::scene::load;

fn parse_str(text: &str, path: &Path, overrides: &[Override]) -> Result<Scene> {
    parse_toml(text, path, overrides)
}

/// The smallest valid scene: image, camera, one point light.
const MINIMAL: &str = r#"
[render]
width = 64
height = 48

[camera]
from = [0, 1, -5]
to = [0, 1, 0]
fov = 40

[[light]]
type = "point"
position = [0, 1.9, 0]
intensity = [10, 10, 10]
"#;

/// The example of `shared/scene-format.md`, plus a spot light, a mirror and a bounded medium.
const FULL: &str = r#"
[render]
width  = 512
height = 256
spp    = 4
seed   = 7
max_depth = 8

[camera]
type  = "perspective"
from  = [0, 1, -5]
to    = [0, 1, 0]
up    = [0, 1, 0]
fov   = 40

[integrator]
estimator = "conventional"
volume_photons  = 1_000_000
surface_photons = 200_000
k      = 50
radius = 0.0
step   = 0.05
backend = "embree"
path_spp = 32
kernel = "biweight"

[scene]
medium = "fog"

[[medium]]
name    = "fog"
sigma_a = [0.01, 0.01, 0.01]
sigma_s = [0.10, 0.10, 0.10]
g       = 0.0

[[medium]]
name    = "smoke"
sigma_a = [0.1, 0.2, 0.3]
sigma_s = [1, 1, 1]
g       = -0.3
bounds  = { min = [-1, 0, -1], max = [1, 2, 1] }

[[material]]
name = "white"
type = "diffuse"
reflectance = [0.73, 0.73, 0.73]

[[material]]
name = "glass"
type = "dielectric"
ior = 1.5

[[material]]
name = "chrome"
type = "mirror"
reflectance = [0.9, 0.9, 0.9]

[[shape]]
type = "quad"
origin = [-1, 0, -1]
edge_u = [2, 0, 0]
edge_v = [0, 0, 2]
material = "white"
emission = [0, 0, 0]

[[shape]]
type = "sphere"
center = [0, 0.5, 0]
radius = 0.5
material = "glass"

[[shape]]
type = "box"
min = [2, 0, 2]
max = [3, 1, 3]
material = "chrome"

[[shape]]
type = "quad"
origin = [-0.25, 1.99, -0.25]
edge_u = [0.5, 0, 0]
edge_v = [0, 0, 0.5]
emission = [5, 5, 5]

[[light]]
type = "point"
position  = [0, 1.9, 0]
intensity = [10, 10, 10]

[[light]]
type = "spot"
position = [0, 3, 0]
to = [0, 0, 0]
intensity = [100, 90, 80]
cone = 30
falloff_start = 20
"#;

fn parse_with(text: &str, overrides: &[(&str, &str)]) -> Result<Scene> {
    let overrides: Vec<Override> = overrides
        .iter()
        .map(|(k, v)| Override {
            key: k.to_string(),
            value: v.to_string(),
        })
        .collect();
    parse_str(text, Path::new("test.toml"), &overrides)
}

fn parse(text: &str) -> Result<Scene> {
    parse_with(text, &[])
}

/// Asserts an error at `key` whose message contains `needle`; returns it.
#[track_caller]
fn expect_err(text: &str, key: &str, needle: &str) -> SceneError {
    expect_err_with(text, &[], key, needle)
}

#[track_caller]
fn expect_err_with(text: &str, overrides: &[(&str, &str)], key: &str, needle: &str) -> SceneError {
    let err = match parse_with(text, overrides) {
        Ok(_) => panic!("expected an error at `{key}` containing {needle:?}"),
        Err(e) => e,
    };
    let message = err.to_string();
    assert_eq!(err.key, key, "{message}");
    assert!(
        key.is_empty() || message.contains(&format!("`{key}`")),
        "{message}"
    );
    assert!(message.contains(needle), "{needle:?} not in: {message}");
    assert_eq!(err.file, PathBuf::from("test.toml"));
    err
}

/// MINIMAL with `from` replaced by `to` (exactly one occurrence).
fn minimal_with(from: &str, to: &str) -> String {
    assert_eq!(MINIMAL.matches(from).count(), 1, "{from}");
    MINIMAL.replace(from, to)
}

fn full_with(from: &str, to: &str) -> String {
    assert_eq!(FULL.matches(from).count(), 1, "{from}");
    FULL.replace(from, to)
}

fn testdata_scene(text: &str) -> Result<Scene> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/scene/testdata/scene.toml");
    parse_str(text, &path, &[])
}

// ---- valid scenes and defaults ----

#[test]
fn full_scene_values() {
    let s = parse(FULL).unwrap();
    assert_eq!(s.source, PathBuf::from("test.toml"));
    assert_eq!(
        s.render,
        RenderSettings {
            width: 512,
            height: 256,
            spp: 4,
            seed: 7,
            max_depth: 8
        }
    );
    assert_eq!(s.camera.from, Vec3::new(0.0, 1.0, -5.0));
    assert_eq!(s.camera.fov_deg, 40.0);
    let i = &s.integrator;
    assert_eq!(i.estimator, EstimatorKind::Conventional);
    assert_eq!(i.volume_photons, 1_000_000);
    assert_eq!(i.surface_photons, 200_000);
    assert_eq!(i.step, 0.05);
    assert_eq!(i.backend, Backend::Embree);
    assert_eq!(i.path_spp, 32);
    assert_eq!(i.kernel, Kernel::Biweight);
    assert_eq!(s.media.len(), 2);
    assert_eq!(s.global_medium, Some(0));
    assert_eq!(s.media[1].sigma_a, Vec3::new(0.1, 0.2, 0.3));
    assert_eq!(s.media[1].g, -0.3);
    assert_eq!(
        s.media[1].bounds,
        Some(Aabb::new(
            Vec3::new(-1.0, 0.0, -1.0),
            Vec3::new(1.0, 2.0, 1.0)
        ))
    );
    assert_eq!(
        s.materials[1].kind,
        MaterialKind::Dielectric {
            ior: 1.5,
            tint: crate::scene::DielectricTint::clear()
        }
    );
    assert_eq!(s.shapes.len(), 4);
    assert_eq!(s.shapes[0].material, Some(0));
    assert_eq!(s.shapes[1].material, Some(1));
    assert_eq!(s.shapes[2].material, Some(2));
    assert_eq!(s.shapes[3].material, None);
    assert_eq!(s.shapes[3].emission, Vec3::splat(5.0));
    assert_eq!(
        s.shapes[1].geometry,
        Geometry::Sphere {
            center: Vec3::new(0.0, 0.5, 0.0),
            radius: 0.5
        }
    );
    assert_eq!(
        s.lights[1],
        LightDesc::Spot {
            position: Vec3::new(0.0, 3.0, 0.0),
            to: Vec3::ZERO,
            intensity: Vec3::new(100.0, 90.0, 80.0),
            cone_deg: 30.0,
            falloff_start_deg: 20.0
        }
    );
}

#[test]
fn defaults_follow_the_contract() {
    let s = parse(MINIMAL).unwrap();
    assert_eq!(s.render.spp, 1);
    assert_eq!(s.render.seed, 0);
    assert_eq!(s.render.max_depth, 16);
    assert_eq!(s.camera.up, Vec3::Y);
    assert_eq!(s.integrator, IntegratorSettings::default());
    assert!(s.media.is_empty() && s.materials.is_empty() && s.shapes.is_empty());
    assert_eq!(s.global_medium, None);

    let s = parse(&full_with("falloff_start = 20\n", "")).unwrap();
    match s.lights[1] {
        LightDesc::Spot {
            cone_deg,
            falloff_start_deg,
            ..
        } => assert_eq!(falloff_start_deg, cone_deg),
        _ => panic!("not a spot"),
    }
    let s = parse(&full_with("g       = 0.0\n", "")).unwrap();
    assert_eq!(s.media[0].g, 0.0);
    let s = parse(&full_with("emission = [0, 0, 0]\n", "")).unwrap();
    assert_eq!(s.shapes[0].emission, Vec3::ZERO);
}

#[test]
fn inline_tables_and_integer_floats_are_accepted() {
    let text = r#"
render = { width = 8, height = 8 }
camera = { from = [0, 0, 0], to = [0, 0, 1], fov = 90 }
light = [{ type = "point", position = [0, 0, 0], intensity = [1, 1, 1] }]
"#;
    let s = parse(text).unwrap();
    assert_eq!(s.camera.fov_deg, 90.0);
    assert_eq!(s.lights.len(), 1);
}

#[test]
fn emissive_shape_alone_is_a_light() {
    let text = MINIMAL.split("[[light]]").next().unwrap().to_string()
        + "[[shape]]\ntype = \"sphere\"\ncenter = [0, 0, 0]\nradius = 1\nemission = [1, 0, 0]\n";
    parse(&text).unwrap();
}

// ---- syntax, unknown and missing keys, types ----

#[test]
fn toml_syntax_error_has_a_location() {
    let err = parse("[render]\nwidth = = 3\n").unwrap_err();
    assert_eq!(err.location.map(|l| l.0), Some(2), "{err}");
    assert!(err.to_string().contains("TOML syntax error"), "{err}");
    let err = parse("[render]\nwidth = 3\nwidth = 4\n").unwrap_err();
    assert!(err.to_string().contains("test.toml:3:"), "{err}");
}

#[test]
fn unknown_keys_are_refused_with_a_hint() {
    let err = expect_err(
        &minimal_with("width = 64", "widht = 64"),
        "render.widht",
        "unknown key `widht`",
    );
    assert!(err.reason.contains("did you mean `width`?"), "{err}");
    assert_eq!(err.location, Some((3, 1)));
    expect_err(
        &format!("{MINIMAL}[rendr]\n"),
        "rendr",
        "did you mean `render`?",
    );
    expect_err(
        &full_with("ior = 1.5", "ior = 1.5\nreflectance = [1, 1, 1]"),
        "material.1.reflectance",
        "unknown key",
    );
    expect_err(
        &full_with("radius = 0.5\n", "radius = 0.5\nradiu = 1\n"),
        "shape.1.radiu",
        "did you mean `radius`?",
    );
    expect_err(
        &full_with("max = [1, 2, 1] }", "max = [1, 2, 1], mix = 3 }"),
        "medium.1.bounds.mix",
        "unknown key",
    );
    expect_err(
        &full_with("cone = 30", "cone = 30\nangle = 3"),
        "light.1.angle",
        "unknown key",
    );
    expect_err(
        &full_with("kernel = \"biweight\"", "kernal = \"biweight\""),
        "integrator.kernal",
        "did you mean `kernel`?",
    );
    expect_err(
        &full_with("medium = \"fog\"", "medum = \"fog\""),
        "scene.medum",
        "unknown key",
    );
}

#[test]
fn missing_required_keys() {
    expect_err(
        &minimal_with("width = 64\n", ""),
        "render.width",
        "missing required key",
    );
    expect_err(
        &minimal_with("height = 48\n", ""),
        "render.height",
        "missing required key",
    );
    expect_err(
        &minimal_with("fov = 40\n", ""),
        "camera.fov",
        "missing required key",
    );
    expect_err(
        &minimal_with("from = [0, 1, -5]\n", ""),
        "camera.from",
        "missing",
    );
    expect_err(
        &minimal_with("to = [0, 1, 0]\n", ""),
        "camera.to",
        "missing",
    );
    let no_camera = MINIMAL.replace("[camera]", "[cam]");
    expect_err(&no_camera, "cam", "unknown key");
    let text = MINIMAL.replace(
        "[camera]\nfrom = [0, 1, -5]\nto = [0, 1, 0]\nfov = 40\n",
        "",
    );
    expect_err(&text, "camera", "missing required key `camera`");
    expect_err("[camera]\n", "render", "missing required key `render`");
    expect_err(
        &full_with("name    = \"fog\"\n", ""),
        "medium.0.name",
        "missing",
    );
    expect_err(
        &full_with("sigma_a = [0.01, 0.01, 0.01]\n", ""),
        "medium.0.sigma_a",
        "missing",
    );
    expect_err(
        &full_with("sigma_s = [1, 1, 1]\n", ""),
        "medium.1.sigma_s",
        "missing",
    );
    expect_err(&full_with("ior = 1.5\n", ""), "material.1.ior", "missing");
    expect_err(
        &full_with("reflectance = [0.9, 0.9, 0.9]\n", ""),
        "material.2.reflectance",
        "missing",
    );
    expect_err(
        &full_with("type = \"dielectric\"\n", ""),
        "material.1.type",
        "missing",
    );
    expect_err(
        &full_with("radius = 0.5\n", ""),
        "shape.1.radius",
        "missing",
    );
    expect_err(
        &full_with("edge_u = [2, 0, 0]\n", ""),
        "shape.0.edge_u",
        "missing",
    );
    expect_err(
        &full_with("min = [2, 0, 2]\n", ""),
        "shape.2.min",
        "missing",
    );
    expect_err(
        &full_with("type = \"sphere\"\n", ""),
        "shape.1.type",
        "missing",
    );
    expect_err(&full_with("cone = 30\n", ""), "light.1.cone", "missing");
    expect_err(&full_with("to = [0, 0, 0]\n", ""), "light.1.to", "missing");
    expect_err(
        &minimal_with("intensity = [10, 10, 10]\n", ""),
        "light.0.intensity",
        "missing",
    );
    expect_err(
        &minimal_with("type = \"point\"\n", ""),
        "light.0.type",
        "missing",
    );
    // The missing key is located at its table's header.
    let err = expect_err(&minimal_with("fov = 40\n", ""), "camera.fov", "missing");
    assert_eq!(err.location, Some((6, 1)));
}

#[test]
fn wrong_types() {
    let err = expect_err(
        &minimal_with("width = 64", "width = \"64\""),
        "render.width",
        "expected an integer, found a string",
    );
    assert_eq!(err.location, Some((3, 9)));
    expect_err(
        &minimal_with("fov = 40", "fov = \"wide\""),
        "camera.fov",
        "expected a number, found a string",
    );
    expect_err(
        &minimal_with("intensity = [10, 10, 10]", "intensity = [10, 10]"),
        "light.0.intensity",
        "found an array of 2 elements",
    );
    expect_err(
        &minimal_with("intensity = [10, 10, 10]", "intensity = 10"),
        "light.0.intensity",
        "expected an array of 3 numbers",
    );
    expect_err(
        &minimal_with("from = [0, 1, -5]", "from = [0, \"1\", -5]"),
        "camera.from",
        "element 1: expected a number, found a string",
    );
    expect_err(
        &format!("integrator = 3\n{MINIMAL}"),
        "integrator",
        "expected a table",
    );
    expect_err(
        &format!("{MINIMAL}[medium]\nname = \"x\"\n"),
        "medium",
        "expected an array of tables `[[medium]]`",
    );
    expect_err(
        &full_with("material = \"glass\"", "material = 3"),
        "shape.1.material",
        "expected a string",
    );
}

// ---- numbers ----

#[test]
fn non_finite_numbers() {
    expect_err(
        &minimal_with("fov = 40", "fov = nan"),
        "camera.fov",
        "finite",
    );
    expect_err(
        &minimal_with("from = [0, 1, -5]", "from = [0, inf, -5]"),
        "camera.from",
        "finite",
    );
    expect_err(
        &full_with("g       = 0.0", "g = -inf"),
        "medium.0.g",
        "finite",
    );
    expect_err(
        &full_with("radius = 0.5", "radius = 1e300"),
        "shape.1.radius",
        "too large",
    );
    expect_err(
        &full_with("step   = 0.05", "step = nan"),
        "integrator.step",
        "finite",
    );
}

#[test]
fn integer_keys() {
    expect_err(
        &minimal_with("width = 64", "width = 64.0"),
        "render.width",
        "found the float 64",
    );
    expect_err(
        &minimal_with("width = 64", "width = -64"),
        "render.width",
        "1..=32768",
    );
    expect_err(
        &format!("[integrator]\nk = 2.5\n{MINIMAL}"),
        "integrator.k",
        "integer",
    );
    expect_err(
        &format!("[integrator]\nvolume_photons = -1\n{MINIMAL}"),
        "integrator.volume_photons",
        "must be in 0..=",
    );
    expect_err(
        &minimal_with("height = 48", "height = 48\nseed = -1"),
        "render.seed",
        "must not be negative",
    );
    let s = parse(&minimal_with(
        "height = 48",
        "height = 48\nseed = 9_223_372_036_854_775_807",
    ))
    .unwrap();
    assert_eq!(s.render.seed, i64::MAX as u64);
}

#[test]
fn image_sizes() {
    expect_err(
        &minimal_with("width = 64", "width = 0"),
        "render.width",
        "1..=32768",
    );
    expect_err(
        &minimal_with("height = 48", "height = 32769"),
        "render.height",
        "1..=32768",
    );
    let s = parse(&minimal_with("height = 48", "height = 32768")).unwrap();
    assert_eq!(s.render.height, 32768);
}

#[test]
fn render_counts_at_least_one() {
    expect_err(
        &minimal_with("height = 48", "height = 48\nspp = 0"),
        "render.spp",
        "1..=",
    );
    expect_err(
        &minimal_with("height = 48", "height = 48\nmax_depth = 0"),
        "render.max_depth",
        "1..=",
    );
}

#[test]
fn negative_colours_and_coefficients() {
    expect_err(
        &full_with(
            "sigma_a = [0.01, 0.01, 0.01]",
            "sigma_a = [0.01, -0.01, 0.01]",
        ),
        "medium.0.sigma_a",
        "must not be negative",
    );
    expect_err(
        &full_with("sigma_s = [1, 1, 1]", "sigma_s = [1, 1, -1]"),
        "medium.1.sigma_s",
        "must not be negative",
    );
    expect_err(
        &full_with(
            "reflectance = [0.73, 0.73, 0.73]",
            "reflectance = [-0.1, 0, 0]",
        ),
        "material.0.reflectance",
        "must not be negative",
    );
    expect_err(
        &full_with(
            "reflectance = [0.73, 0.73, 0.73]",
            "reflectance = [1.1, 0, 0]",
        ),
        "material.0.reflectance",
        "[0, 1]",
    );
    expect_err(
        &full_with("emission = [5, 5, 5]", "emission = [5, -5, 5]"),
        "shape.3.emission",
        "must not be negative",
    );
    expect_err(
        &full_with("intensity = [100, 90, 80]", "intensity = [-1, 0, 0]"),
        "light.1.intensity",
        "must not be negative",
    );
}

#[test]
fn g_must_be_inside_minus_one_one() {
    expect_err(
        &full_with("g       = -0.3", "g = 1"),
        "medium.1.g",
        "(-1, 1)",
    );
    expect_err(
        &full_with("g       = -0.3", "g = -1.0"),
        "medium.1.g",
        "(-1, 1)",
    );
    parse(&full_with("g       = -0.3", "g = 0.99")).unwrap();
}

#[test]
fn camera_checks() {
    expect_err(
        &minimal_with("fov = 40", "fov = 0"),
        "camera.fov",
        "(0, 180)",
    );
    expect_err(
        &minimal_with("fov = 40", "fov = 180"),
        "camera.fov",
        "(0, 180)",
    );
    expect_err(
        &minimal_with("to = [0, 1, 0]", "to = [0, 1, -5]"),
        "camera.to",
        "equals `from`",
    );
    expect_err(
        &minimal_with("fov = 40", "fov = 40\nup = [0, 0, 2]"),
        "camera.up",
        "parallel to the view direction",
    );
    expect_err(
        &minimal_with("fov = 40", "fov = 40\nup = [0, 0, 0]"),
        "camera.up",
        "zero",
    );
    expect_err(
        &minimal_with("fov = 40", "fov = 40\ntype = \"orthographic\""),
        "camera.type",
        "unknown camera type \"orthographic\"",
    );
}

#[test]
fn integrator_checks() {
    let with = |line: &str| format!("[integrator]\n{line}\n{MINIMAL}");
    expect_err(&with("k = 0"), "integrator.k", "1..=");
    expect_err(&with("step = 0"), "integrator.step", "must be > 0");
    expect_err(&with("radius = -0.1"), "integrator.radius", "must be >= 0");
    expect_err(&with("path_spp = 0"), "integrator.path_spp", "1..=");
    expect_err(
        &with("final_gather = -1"),
        "integrator.final_gather",
        "must be in 0..=4096, found -1",
    );
    expect_err(
        &with("final_gather = 100000"),
        "integrator.final_gather",
        "must be in 0..=4096, found 100000",
    );
    expect_err(&with("final_gather = 2.5"), "integrator.final_gather", "");
    for bad in ["-0.1", "1.5", "nan", "inf"] {
        expect_err(
            &with(&format!("irradiance_cache = {bad}")),
            "integrator.irradiance_cache",
            "",
        );
    }
    expect_err(
        &with("irradiance_cache = 2"),
        "integrator.irradiance_cache",
        "must be in [0, 1] (0 = no cache), found 2",
    );
    expect_err(
        &with("irradiance_cache = \"yes\""),
        "integrator.irradiance_cache",
        "",
    );
    let err = expect_err(
        &with("estimator = \"bean\""),
        "integrator.estimator",
        "unknown estimator",
    );
    assert!(err.reason.contains("did you mean `beam`?"), "{err}");
    expect_err(
        &with("backend = \"optix\""),
        "integrator.backend",
        "unknown backend",
    );
    expect_err(
        &with("kernel = \"gauss\""),
        "integrator.kernel",
        "unknown kernel",
    );
    let s = parse(&with("backend = \"brute\"\nvolume_photons = 1_000")).unwrap();
    assert_eq!(s.integrator.backend, Backend::Brute);
    assert_eq!(s.integrator.volume_photons, 1000);
}

// ---- names and references ----

#[test]
fn unknown_names_are_refused() {
    let err = expect_err(
        &full_with("material = \"glass\"", "material = \"glas\""),
        "shape.1.material",
        "unknown material \"glas\"",
    );
    assert!(err.reason.contains("did you mean `glass`?"), "{err}");
    expect_err(
        &full_with("medium = \"fog\"", "medium = \"mist\""),
        "scene.medium",
        "unknown medium \"mist\"",
    );
    expect_err(
        &format!("{MINIMAL}[scene]\nmedium = \"fog\"\n"),
        "scene.medium",
        "no `[[medium]]` is defined",
    );
    expect_err(
        &full_with("medium = \"fog\"", "medium = \"smoke\""),
        "scene.medium",
        "has `bounds`",
    );
}

#[test]
fn duplicate_names_are_refused() {
    expect_err(
        &full_with("name    = \"smoke\"", "name = \"fog\""),
        "medium.1.name",
        "duplicate name \"fog\"",
    );
    expect_err(
        &full_with("name = \"glass\"", "name = \"white\""),
        "material.1.name",
        "duplicate name \"white\" (also `material.0.name`)",
    );
    expect_err(
        &full_with("name = \"glass\"", "name = \"\""),
        "material.1.name",
        "empty",
    );
}

#[test]
fn unknown_enum_values() {
    expect_err(
        &full_with("type = \"sphere\"", "type = \"cone\""),
        "shape.1.type",
        "shape type",
    );
    expect_err(
        &full_with("type = \"spot\"", "type = \"area\""),
        "light.1.type",
        "light type",
    );
    expect_err(
        &full_with("type = \"mirror\"", "type = \"metal\""),
        "material.2.type",
        "material type",
    );
}

// ---- geometry ----

#[test]
fn bounded_media_must_not_overlap() {
    let text = format!(
        "{FULL}\n[[medium]]\nname = \"haze\"\nsigma_a = [0, 0, 0]\nsigma_s = [1, 1, 1]\n\
         bounds = {{ min = [0.5, 0.5, 0.5], max = [3, 3, 3] }}\n"
    );
    let err = expect_err(&text, "medium.2.bounds", "overlap");
    assert!(err.location.is_some(), "{err}");
    // Touching boxes do not overlap.
    let text = text.replace("min = [0.5, 0.5, 0.5]", "min = [1, 0, -1]");
    parse(&text).unwrap();
}

#[test]
fn boxes_need_min_below_max() {
    expect_err(
        &full_with("max = [1, 2, 1] }", "max = [1, -2, 1] }"),
        "medium.1.bounds.max",
        "`min` must be below `max`",
    );
    expect_err(
        &full_with("max = [3, 1, 3]", "max = [3, 1, 2]"),
        "shape.2.max",
        "`min` must be below `max`",
    );
}

#[test]
fn degenerate_shapes() {
    expect_err(
        &full_with("radius = 0.5", "radius = 0"),
        "shape.1.radius",
        "must be > 0",
    );
    expect_err(
        &full_with("radius = 0.5", "radius = -1"),
        "shape.1.radius",
        "must be > 0",
    );
    expect_err(
        &full_with("edge_v = [0, 0, 2]", "edge_v = [4, 0, 0]"),
        "shape.0.edge_v",
        "parallel",
    );
    expect_err(
        &full_with("ior = 1.5", "ior = 0"),
        "material.1.ior",
        "must be > 0",
    );
    expect_err(
        &full_with("ior = 1.5", "ior = inf"),
        "material.1.ior",
        "finite",
    );
}

#[test]
fn spot_light_checks() {
    expect_err(
        &full_with("falloff_start = 20", "falloff_start = 40"),
        "light.1.falloff_start",
        "must not exceed `cone`",
    );
    expect_err(
        &full_with("falloff_start = 20", "falloff_start = -1"),
        "light.1.falloff_start",
        ">= 0",
    );
    expect_err(
        &full_with("cone = 30", "cone = 0"),
        "light.1.cone",
        "(0, 180)",
    );
    expect_err(
        &full_with("cone = 30", "cone = 180"),
        "light.1.cone",
        "(0, 180)",
    );
    expect_err(
        &full_with("to = [0, 0, 0]", "to = [0, 3, 0]"),
        "light.1.to",
        "no direction",
    );
}

#[test]
fn at_least_one_light() {
    let dark = MINIMAL.split("[[light]]").next().unwrap();
    expect_err(dark, "light", "the scene has no light");
    let zero = minimal_with("intensity = [10, 10, 10]", "intensity = [0, 0, 0]");
    expect_err(&zero, "light", "no light");
}

// ---- meshes ----

#[test]
fn mesh_shapes_load_relative_to_the_scene() {
    let text = format!(
        "{MINIMAL}\n[[shape]]\ntype = \"mesh\"\nfile = \"quad.obj\"\n\
         transform = {{ scale = 2, rotate = [0, 0, 1, 90], translate = [0, 0, 1] }}\n\
         [[shape]]\ntype = \"mesh\"\nfile = \"quad_binary.ply\"\n\
         transform = {{ scale = [1, 2, 3] }}\n"
    );
    let s = testdata_scene(&text).unwrap();
    let Geometry::Mesh {
        positions,
        indices,
        file,
        ..
    } = &s.shapes[0].geometry
    else {
        panic!("not a mesh")
    };
    assert_eq!(indices.len(), 2);
    assert!(file.ends_with("testdata/quad.obj"));
    // (1, 0, 0) -> scale 2 -> (2, 0, 0) -> rotate 90 about z -> (0, 2, 0) -> + (0, 0, 1).
    assert!((positions[1] - Vec3::new(0.0, 2.0, 1.0)).length() < 1e-5);
    let Geometry::Mesh { positions, .. } = &s.shapes[1].geometry else {
        panic!("not a mesh")
    };
    assert_eq!(positions[2], Vec3::new(1.0, 2.0, 0.0));
}

#[test]
fn mesh_errors_name_the_file_and_key() {
    let mesh = |file: &str, extra: &str| {
        format!("{MINIMAL}\n[[shape]]\ntype = \"mesh\"\nfile = \"{file}\"\n{extra}")
    };
    for (file, needle) in [
        ("missing.obj", "missing.obj"),
        ("quad_truncated.ply", "truncated"),
        ("no_faces.ply", "no triangles"),
        ("bad_index.ply", "vertex 7"),
        ("nan_vertex.obj", "not finite"),
        ("quad.stl", "unknown mesh format"),
    ] {
        let err = testdata_scene(&mesh(file, "")).unwrap_err();
        assert_eq!(err.key, "shape.0.file", "{err}");
        assert!(err.to_string().contains(needle), "{err}");
        assert!(err.to_string().contains(file), "{err}");
        assert!(err.location.is_some(), "{err}");
    }
    let err = testdata_scene(&mesh("quad.obj", "transform = { scale = [1, 0, 1] }")).unwrap_err();
    assert_eq!(err.key, "shape.0.transform.scale", "{err}");
    let err =
        testdata_scene(&mesh("quad.obj", "transform = { rotate = [0, 0, 0, 9] }")).unwrap_err();
    assert_eq!(err.key, "shape.0.transform.rotate", "{err}");
    let err = testdata_scene(&mesh("quad.obj", "transform = { rotate = [0, 1, 9] }")).unwrap_err();
    assert!(err.reason.contains("4 numbers"), "{err}");
    let err = testdata_scene(&mesh("quad.obj", "transform = { shift = [0, 1, 9] }")).unwrap_err();
    assert_eq!(err.key, "shape.0.transform.shift", "{err}");
    let err = testdata_scene(&mesh(
        "quad.obj",
        "transform = { scale = 3e38, rotate = [0, 0, 1, 45] }",
    ))
    .unwrap_err();
    assert!(
        err.reason.contains("not finite after the transform"),
        "{err}"
    );
    let err = testdata_scene(&format!("{MINIMAL}\n[[shape]]\ntype = \"mesh\"\n")).unwrap_err();
    assert_eq!(err.key, "shape.0.file", "{err}");
}

// ---- --set ----

#[test]
fn overrides_change_values() {
    let s = parse_with(
        FULL,
        &[
            ("integrator.volume_photons", "200000"),
            ("medium.0.g", "0.8"),
            ("integrator.backend", "bbh"),
            ("integrator.estimator", "\"path\""),
            ("shape.3.emission", "[1, 2, 3]"),
            ("light.0.intensity", "[4, 5, 6]"),
            ("render.width", "100"),
            ("camera.from.2", "-6"),
        ],
    )
    .unwrap();
    assert_eq!(s.integrator.volume_photons, 200_000);
    assert_eq!(s.media[0].g, 0.8);
    assert_eq!(s.integrator.backend, Backend::Bbh);
    assert_eq!(s.integrator.estimator, EstimatorKind::Path);
    assert_eq!(s.shapes[3].emission, Vec3::new(1.0, 2.0, 3.0));
    assert_eq!(
        s.lights[0],
        LightDesc::Point {
            position: Vec3::new(0.0, 1.9, 0.0),
            intensity: Vec3::new(4.0, 5.0, 6.0)
        }
    );
    assert_eq!(s.render.width, 100);
    assert_eq!(s.camera.from.z, -6.0);
    // Overrides apply in order, and may add keys or tables that the file lacks.
    let s = parse_with(
        MINIMAL,
        &[
            ("integrator.k", "5"),
            ("integrator.k", "6"),
            ("render.spp", "3"),
        ],
    )
    .unwrap();
    assert_eq!(s.integrator.k, 6);
    assert_eq!(s.render.spp, 3);
}

#[test]
fn bad_override_values_are_checked_like_the_file() {
    let err = expect_err_with(FULL, &[("medium.0.g", "1.5")], "medium.0.g", "(-1, 1)");
    assert_eq!(err.location, None);
    assert!(
        err.reason.contains("(from `--set medium.0.g=1.5`)"),
        "{err}"
    );
    expect_err_with(
        FULL,
        &[("integrator.backend", "optix")],
        "integrator.backend",
        "--set integrator.backend",
    );
    expect_err_with(
        MINIMAL,
        &[("render.widht", "3")],
        "render.widht",
        "unknown key",
    );
    expect_err_with(
        MINIMAL,
        &[("rendr.width", "3")],
        "rendr",
        "did you mean `render`?",
    );
    expect_err_with(
        MINIMAL,
        &[("render.width", "abc")],
        "render.width",
        "found a string",
    );
    expect_err_with(
        MINIMAL,
        &[("camera.from", "[1, 2]")],
        "camera.from",
        "2 elements",
    );
    expect_err_with(
        FULL,
        &[("medium.1.bounds", "{ min = [0, 0, 0], max = [0, 1, 1] }")],
        "medium.1.bounds.max",
        "--set medium.1.bounds",
    );
}

#[test]
fn bad_override_paths_name_the_key() {
    let err = expect_err_with(FULL, &[("medium.5.g", "0.1")], "medium.5.g", "out of range");
    assert!(err.reason.contains("`medium` has 2 elements"), "{err}");
    expect_err_with(
        FULL,
        &[("render.width.x", "1")],
        "render.width.x",
        "not a table",
    );
    expect_err_with(
        FULL,
        &[("medium.fog.g", "1")],
        "medium.fog.g",
        "must be an index",
    );
    expect_err_with(FULL, &[("", "1")], "", "dotted key");
}

#[test]
fn errors_never_panic_on_odd_documents() {
    for text in [
        "",
        "render = []",
        "[[render]]\nwidth = 1",
        "camera = \"x\"",
        "shape = 3",
        "shape = [1, 2]",
        "light = [{}]",
        "[[shape]]\ntype = 3",
        "[[medium]]\nbounds = 3",
        "\u{feff}[render]\nwidth = 1",
    ] {
        let result = parse(text);
        assert!(result.is_err(), "{text}");
        let _ = parse_with(text, &[("render.width", "3"), ("shape.0.x", "1")]);
    }
}

#[test]
fn override_from_str() {
    let o: Override = "medium.0.g=0.8".parse().unwrap();
    assert_eq!((o.key.as_str(), o.value.as_str()), ("medium.0.g", "0.8"));
    let o: Override = " shape.0.file = a=b.obj ".parse().unwrap();
    assert_eq!(
        (o.key.as_str(), o.value.as_str()),
        ("shape.0.file", "a=b.obj")
    );
    assert!("medium.0.g".parse::<Override>().is_err());
    assert!("=3".parse::<Override>().is_err());
}

#[test]
fn load_reads_a_scene_file_with_a_mesh() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/scene/testdata/example.toml");
    let s = load(&path, &[]).unwrap();
    assert_eq!(s.source, path);
    assert_eq!(s.shapes.len(), 2);
    assert!(
        matches!(s.shapes[1].geometry, Geometry::Mesh { ref indices, .. } if indices.len() == 2)
    );
    let s = load(
        &path,
        &[
            "shape.1.file=quad_ascii.ply".parse().unwrap(),
            "render.spp=2".parse().unwrap(),
        ],
    )
    .unwrap();
    assert_eq!(s.render.spp, 2);
    let err = load(&path, &["shape.1.file=gone.ply".parse().unwrap()]).unwrap_err();
    assert_eq!(err.key, "shape.1.file");
    assert!(
        err.reason.contains("gone.ply") && err.reason.contains("--set"),
        "{err}"
    );

    let err = load(Path::new("no/such/scene.toml"), &[]).unwrap_err();
    assert!(
        err.to_string()
            .starts_with("no/such/scene.toml: cannot read"),
        "{err}"
    );
}

#[test]
fn shapes_beyond_the_ray_tracers_range_are_refused() {
    let quad = "[[shape]]\ntype = \"quad\"\norigin = [9223372036854775807, 0, 0]\nedge_u = [1, 0, \
                0]\nedge_v = [0, 1, 0]\n";
    expect_err(&format!("{MINIMAL}{quad}"), "shape.0", "beyond 1e18");
    let sphere = "[[shape]]\ntype = \"sphere\"\ncenter = [0, 0, 0]\nradius = 2e18\n";
    expect_err(&format!("{MINIMAL}{sphere}"), "shape.0", "its extent");
}

#[test]
fn inline_meshes_and_matrix_transforms() {
    let mesh = "[[shape]]\ntype = \"mesh\"\npositions = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]\n\
                triangles = [[0, 1, 2]]\ntransform = { matrix = [[2, 0, 0, 1], [0, 2, 0, 0], [0, \
                0, 2, 0], [0, 0, 0, 1]] }\n";
    let s = parse(&format!("{MINIMAL}{mesh}")).unwrap();
    let Geometry::Mesh {
        positions, file, ..
    } = &s.shapes[0].geometry
    else {
        panic!("a mesh")
    };
    assert_eq!(positions[1], Vec3::new(3.0, 0.0, 0.0));
    assert!(file.as_os_str().is_empty());
    let bad = mesh.replace("[[0, 1, 2]]", "[[0, 1, 3]]");
    expect_err(&format!("{MINIMAL}{bad}"), "shape.0.positions", "vertex 3");
    let bad = mesh.replace("triangles = [[0, 1, 2]]\n", "");
    expect_err(&format!("{MINIMAL}{bad}"), "shape.0.triangles", "missing");
    let bad = mesh.replace("[0, 0, 0, 1]] }", "[0, 0, 1, 1]] }");
    expect_err(
        &format!("{MINIMAL}{bad}"),
        "shape.0.transform.matrix",
        "last row",
    );
    let bad = mesh.replace("matrix = ", "scale = 2, matrix = ");
    expect_err(
        &format!("{MINIMAL}{bad}"),
        "shape.0.transform.scale",
        "exclude",
    );
    let both = mesh.replace("positions", "file = \"quad.obj\"\npositions");
    assert!(parse(&format!("{MINIMAL}{both}")).is_err());
}

// ---- media on shapes ----

#[test]
fn interiors_fill_their_shapes_and_bad_declarations_are_refused() {
    let medium = |name: &str| {
        format!("[[medium]]\nname = \"{name}\"\nsigma_a = [0, 0, 0]\nsigma_s = [1, 1, 1]\n")
    };
    let sphere = "[[shape]]\ntype = \"sphere\"\ncenter = [0, 1, 0]\nradius = 0.5\n";
    let text = format!("{MINIMAL}{}{sphere}interior = \"smoke\"\n", medium("smoke"));
    let s = parse(&text).unwrap();
    assert_eq!(s.shapes[0].interior, Some(0));
    assert_eq!(s.media[0].interior_of, Some(0));
    assert_eq!(
        s.media[0].bounds,
        Some(crate::geometry::TriMesh::from_geometry(&s.shapes[0].geometry).bounds())
    );
    assert!(s.shapes[0].is_boundary_only());
    // Nested: a sphere of smoke inside a box of fog, its exterior the fog.
    let fog = "bounds = { min = [-2, -1, -2], max = [2, 3, 2] }\n";
    let nested = format!(
        "{MINIMAL}{}{}{fog}{sphere}interior = \"smoke\"\nexterior = \"fog\"\n",
        medium("smoke"),
        medium("fog")
    );
    parse(&nested).unwrap();
    // The exterior must be what is around the shape.
    expect_err(
        &format!(
            "{MINIMAL}{}{}{sphere}interior = \"smoke\"\nexterior = \"fog\"\n",
            medium("smoke"),
            medium("fog")
        ),
        "shape.0.exterior",
        "around the shape is no medium",
    );
    expect_err(
        &format!("{MINIMAL}{}[[shape]]\ntype = \"quad\"\norigin = [0, 0, 0]\nedge_u = [1, 0, 0]\nedge_v = [0, 0, 1]\ninterior = \"smoke\"\n", medium("smoke")),
        "shape.0.interior",
        "a quad encloses no volume",
    );
    // Two shapes sharing an interior: the second fills a copy of the medium; the same
    // shape twice is two media in one place.
    let apart =
        "[[shape]]\ntype = \"sphere\"\ncenter = [5, 0, 0]\nradius = 1\ninterior = \"smoke\"\n";
    let shared = parse(&format!(
        "{MINIMAL}{}{sphere}interior = \"smoke\"\n{apart}",
        medium("smoke")
    ))
    .unwrap();
    assert_eq!(shared.media.len(), 2);
    assert_eq!(shared.media[1].name, "smoke@shape.1");
    assert_eq!(shared.media[1].sigma_s, shared.media[0].sigma_s);
    assert_eq!(
        (shared.shapes[0].interior, shared.shapes[1].interior),
        (Some(0), Some(1))
    );
    assert_eq!(shared.media[1].interior_of, Some(1));
    assert!(shared.media[1].bounds.unwrap().min.x > 3.9);
    expect_err(
        &format!(
            "{MINIMAL}{}{sphere}interior = \"smoke\"\n{sphere}interior = \"smoke\"\n",
            medium("smoke")
        ),
        "shape.1.interior",
        "overlap",
    );
    expect_err(
        &format!(
            "{MINIMAL}{}{fog}{sphere}interior = \"smoke\"\n",
            medium("smoke")
        ),
        "shape.0.interior",
        "has `bounds`",
    );
    expect_err(
        &format!(
            "{MINIMAL}{}{sphere}interior = \"smoke\"\nemission = [1, 1, 1]\n",
            medium("smoke")
        ),
        "shape.0.emission",
        "cannot emit",
    );
    expect_err(
        &format!(
            "{MINIMAL}{}{sphere}interior = \"nothing\"\n",
            medium("smoke")
        ),
        "shape.0.interior",
        "nothing",
    );
    // A mesh with a hole (one triangle of a tetrahedron missing).
    let open =
        "[[shape]]\ntype = \"mesh\"\npositions = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]\n\
                triangles = [[0, 2, 1], [0, 1, 3], [0, 3, 2]]\ninterior = \"smoke\"\n";
    expect_err(
        &format!("{MINIMAL}{}{open}", medium("smoke")),
        "shape.0.interior",
        "belongs to one triangle only",
    );
    let closed = open.replace("[0, 3, 2]]", "[0, 3, 2], [1, 2, 3]]");
    parse(&format!("{MINIMAL}{}{closed}", medium("smoke"))).unwrap();
    // Partly overlapping regions.
    let beside = "bounds = { min = [0.2, 0.5, -1], max = [2, 2, 1] }\n";
    expect_err(
        &format!(
            "{MINIMAL}{}{}{beside}{sphere}interior = \"smoke\"\n",
            medium("smoke"),
            medium("fog")
        ),
        "medium.1.bounds",
        "overlap",
    );
}

#[test]
fn distant_and_environment_lights_are_read_and_checked() {
    let with = |light: &str| format!("{MINIMAL}[[light]]\n{light}\n");
    let s = parse(&with(
        "type = \"sun\"\ndirection = [0, -2, 0]\nirradiance = [1, 2, 3]",
    ))
    .unwrap();
    assert!(s.lights.contains(&LightDesc::Distant {
        direction: Vec3::new(0.0, -1.0, 0.0),
        irradiance: Vec3::new(1.0, 2.0, 3.0),
        angle_deg: super::SUN_ANGLE_DEG,
    }));
    let s = parse(&with("type = \"constant\"\nradiance = [0.5, 0.5, 0.5]")).unwrap();
    assert!(s.lights.contains(&LightDesc::Environment {
        radiance: Vec3::splat(0.5)
    }));
    expect_err(
        &with("type = \"directional\"\ndirection = [0, 0, 0]\nirradiance = [1, 1, 1]"),
        "light.1.direction",
        "zero vector",
    );
    expect_err(
        &with("type = \"directional\"\ndirection = [0, 1, 0]\nirradiance = [1, 1, 1]\nangle = 2"),
        "light.1.angle",
        "unknown key",
    );
    expect_err(
        &with("type = \"sun\"\ndirection = [0, 1, 0]\nirradiance = [1, 1, 1]\nangle = 90"),
        "light.1.angle",
        "(0, 90)",
    );
    expect_err(
        &with("type = \"constant\"\nradiance = [1, 1, 1]\n[[light]]\ntype = \"constant\"\nradiance = [1, 1, 1]"),
        "light.2.type",
        "at most one",
    );
    expect_err(
        &with("type = \"envmap\"\nfile = \"no-such-sky.exr\""),
        "light.1.file",
        "no-such-sky.exr",
    );
    expect_err(
        &with("type = \"envmap\"\nfile = \"sky.exr\"\ntransform = { scale = 2 }"),
        "light.1.transform",
        "must be a rotation",
    );
    expect_err(
        &with("type = \"envmap\"\nfile = \"sky.exr\"\nscale = -1"),
        "light.1.scale",
        "negative",
    );
}

#[test]
fn texture_tables_are_read_and_bad_ones_refused() {
    use crate::texture::{Filter, SurfaceColour, Texture, UvTransform, Wrap};
    let white = "reflectance = [0.73, 0.73, 0.73]";
    let s = parse(&full_with(
        white,
        "reflectance = { checkerboard = [[0.9, 0.9, 0.9], [0.1, 0.2, 0.3]], uv_scale = [4, 2] }",
    ))
    .unwrap();
    let MaterialKind::Diffuse {
        reflectance: SurfaceColour::Texture(t),
    } = &s.materials[0].kind
    else {
        panic!("{:?}", s.materials[0].kind)
    };
    assert_eq!(
        **t,
        Texture::Checkerboard {
            color0: Rgb::splat(0.9),
            color1: Rgb::new(0.1, 0.2, 0.3),
            to_uv: UvTransform::scale_offset([4.0, 2.0], [0.0, 0.0]),
        }
    );
    assert!(s.materials[0].kind.is_textured() && !s.materials[1].kind.is_textured());
    let s = parse(&full_with(
        white,
        "reflectance = { checkerboard = [[0.5, 0.5, 0.5], [0, 0, 0]], \
         to_uv = [[0, 1, 0.5], [1, 0, 0], [0, 0, 1]] }",
    ))
    .unwrap();
    let MaterialKind::Diffuse {
        reflectance: SurfaceColour::Texture(t),
    } = &s.materials[0].kind
    else {
        panic!()
    };
    assert!(matches!(**t, Texture::Checkerboard { to_uv, .. }
        if to_uv == UvTransform([0.0, 1.0, 0.5, 1.0, 0.0, 0.0])));

    // A bitmap next to the scene (relative to its folder), with its keys.
    let dir = tempfile::tempdir().unwrap();
    let mut img = crate::image::Image::new(2, 1);
    img.pixels = vec![Rgb::new(0.5, 0.25, 0.0), Rgb::new(2.0, 0.0, 0.0)];
    img.write(&dir.path().join("hot.exr")).unwrap();
    img.pixels[1] = Rgb::splat(1.0);
    img.write(&dir.path().join("ok.exr")).unwrap();
    let scene_path = dir.path().join("scene.toml");
    let with = |r: &str| parse_str(&full_with(white, r), &scene_path, &[]);
    let s = with("reflectance = { bitmap = \"ok.exr\", filter = \"nearest\", wrap = \"clamp\" }")
        .unwrap();
    let MaterialKind::Diffuse {
        reflectance: SurfaceColour::Texture(t),
    } = &s.materials[0].kind
    else {
        panic!()
    };
    let Texture::Bitmap {
        width,
        height,
        filter,
        wrap,
        ref texels,
        ..
    } = **t
    else {
        panic!()
    };
    assert_eq!(
        (width, height, filter, wrap),
        (2, 1, Filter::Nearest, Wrap::Clamp)
    );
    assert_eq!(texels[0], Rgb::new(0.5, 0.25, 0.0));
    let refused = |r: &str, key: &str, needle: &str| {
        let e = with(r).unwrap_err();
        assert_eq!(e.key, key, "{e}");
        assert!(e.to_string().contains(needle), "{needle:?} not in {e}");
    };
    refused(
        "reflectance = { bitmap = \"hot.exr\" }",
        "material.0.reflectance",
        "texels up to [2, 0.25, 0]",
    );
    refused(
        "reflectance = { bitmap = \"missing.png\" }",
        "material.0.reflectance.bitmap",
        "missing.png",
    );
    refused(
        "reflectance = { bitmap = \"ok.exr\", filter = \"cubic\" }",
        "material.0.reflectance.filter",
        "bilinear",
    );
    refused(
        "reflectance = { bitmap = \"ok.exr\", checkerboard = [[0, 0, 0], [1, 1, 1]] }",
        "material.0.reflectance.checkerboard",
        "not both",
    );
    refused(
        "reflectance = { checkerboard = [[0, 0, 0]] }",
        "material.0.reflectance.checkerboard",
        "two colours",
    );
    refused(
        "reflectance = { checkerboard = [[0, 0, 0], [1, 1, 1]], to_uv = [[1, 0, 0], [0, 1, 0], [1, 0, 1]] }",
        "material.0.reflectance.to_uv",
        "affine",
    );
    refused(
        "reflectance = { uv_scale = 2 }",
        "material.0.reflectance.bitmap",
        "needs",
    );
}
