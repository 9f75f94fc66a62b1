//! Heterogeneous media from density grids (`.vdb` and `.vol`) through every estimator, on
//! scenes with known answers: a constant grid is the homogeneous box it fills, a density
//! linear along the view axis has a closed-form transmittance, a checkerboard of empty and
//! dense bricks matches the `path` reference, and a grid with a contrast of 1e10 between
//! neighbouring voxels stays finite. Small images and few photons: the whole file runs in a
//! few seconds.

use std::path::{Path, PathBuf};

use beamrad::image::Image;
use beamrad::math::{exp, Vec3};
use beamrad::medium::grid::box_transform;
use beamrad::medium::vdb::{write_dense, WriteType};
use beamrad::medium::vol::vol_bytes;
use beamrad::render::{render, RenderOptions};
use beamrad::scene::{self, Override, Scene, SceneError};

/// The estimators and backends every test runs: (estimator, backend).
const ESTIMATORS: [(&str, &str); 4] = [
    ("beam", "bbh"),
    ("beam", "embree"),
    ("conventional", "bbh"),
    ("path", "bbh"),
];

fn values(dims: [u32; 3], rho: impl Fn(u32, u32, u32) -> f32) -> Vec<f32> {
    let mut v = Vec::new();
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                v.push(rho(x, y, z));
            }
        }
    }
    v
}

/// Writes a `.vdb` of `rho` filling `lo..hi`.
fn vdb(
    dir: &Path,
    name: &str,
    dims: [u32; 3],
    rho: impl Fn(u32, u32, u32) -> f32,
    lo: Vec3,
    hi: Vec3,
) -> PathBuf {
    let path = dir.join(name);
    write_dense(
        &path,
        "density",
        WriteType::Float,
        dims,
        &values(dims, rho),
        &box_transform(dims, lo, hi),
    )
    .unwrap();
    path
}

fn load(path: &Path, overrides: &[(&str, &str)]) -> Result<Scene, SceneError> {
    let o: Vec<Override> = overrides
        .iter()
        .map(|(k, v)| Override {
            key: k.to_string(),
            value: v.to_string(),
        })
        .collect();
    scene::load(path, &o)
}

fn image(scene: &Scene) -> Image {
    render(scene, &RenderOptions::default()).unwrap().image
}

fn mean(image: &Image) -> f64 {
    image
        .pixels
        .iter()
        .map(|p| p.x as f64 + p.y as f64 + p.z as f64)
        .sum::<f64>()
        / (3 * image.pixels.len()) as f64
}

/// The scene at `path` is refused at `key` with `reason`, naming its file.
#[track_caller]
fn refused(path: &Path, key: &str, reason: &str) {
    let e = load(path, &[]).unwrap_err();
    let text = e.to_string();
    assert_eq!(e.key, key, "{text}");
    let name = path.file_name().unwrap().to_str().unwrap();
    assert!(text.contains(reason) && text.contains(name), "{text}");
}

/// The smoke cube of `scenes/smoke-cube.toml` with `medium` as its medium table, small.
fn cube_scene(dir: &Path, name: &str, medium: &str) -> PathBuf {
    let medium = format!("sigma_a = [0.1, 0.2, 0.3]\nsigma_s = [0.9, 0.8, 0.7]\n{medium}");
    spot_scene(dir, name, &medium, [16, 16, 3, 36, 30_000, 24])
}

/// The smoke cube's camera and spot light with a medium `smoke` of `g = 0.2` and the keys
/// `medium`; `[width, height, seed, fov, volume_photons, path_spp]`.
fn spot_scene(dir: &Path, name: &str, medium: &str, settings: [u32; 6]) -> PathBuf {
    let [width, height, seed, fov, photons, path_spp] = settings;
    let text = format!(
        r#"
[render]
width = {width}
height = {height}
spp = 2
seed = {seed}
[camera]
from = [0, 0, -2.5]
to = [0, 0, 0]
fov = {fov}
[integrator]
volume_photons = {photons}
surface_photons = 0
path_spp = {path_spp}
step = 0.02
[[medium]]
name = "smoke"
g = 0.2
{medium}
[[light]]
type = "spot"
position = [0, 0.9, -0.3]
to = [0, 0, 0]
intensity = [2, 2, 2]
cone = 50
falloff_start = 40
"#
    );
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// A grid of constant density 1 over the cube renders like the homogeneous cube, with every
/// estimator (image means within their noise: the grid's photons are traced by delta tracking,
/// so they are other samples of the same distribution), from a `.vdb` and from a `.vol`.
#[test]
fn constant_grid_renders_like_the_homogeneous_box() {
    let dir = tempfile::tempdir().unwrap();
    let (lo, hi) = (Vec3::splat(-0.5), Vec3::splat(0.5));
    vdb(dir.path(), "one.vdb", [12, 12, 12], |_, _, _| 1.0, lo, hi);
    std::fs::write(
        dir.path().join("one.vol"),
        vol_bytes([5, 7, 3], &values([5, 7, 3], |_, _, _| 1.0), lo, hi),
    )
    .unwrap();
    let hom = cube_scene(
        dir.path(),
        "hom.toml",
        "bounds = { min = [-0.5, -0.5, -0.5], max = [0.5, 0.5, 0.5] }",
    );
    let grid = cube_scene(dir.path(), "grid.toml", r#"density = { file = "one.vdb" }"#);
    let vol = cube_scene(
        dir.path(),
        "vol.toml",
        r#"density = { file = "one.vol", interpolation = "nearest" }"#,
    );
    for (estimator, backend) in ESTIMATORS {
        let o = [
            ("integrator.estimator", estimator),
            ("integrator.backend", backend),
        ];
        let a = mean(&image(&load(&hom, &o).unwrap()));
        let b = mean(&image(&load(&grid, &o).unwrap()));
        eprintln!(
            "{estimator}/{backend}: homogeneous {a:.5}, grid {b:.5} ({:+.2}%)",
            100.0 * (b / a - 1.0)
        );
        assert!(a > 1e-3);
        assert!(
            (b / a - 1.0).abs() < 0.03,
            "{estimator}/{backend}: grid {b} vs box {a}"
        );
        if estimator == "beam" && backend == "bbh" {
            let c = mean(&image(&load(&vol, &o).unwrap()));
            assert!((c / a - 1.0).abs() < 0.03, ".vol grid {c} vs box {a}");
        }
    }
}

/// An absorbing slab whose density is linear along the view axis, `rho(z) = 1 + 4 z` between
/// the outermost voxel centres (constant beyond them, half a voxel each side), in front of an
/// emitter: every estimator sees `Le exp(-sigma_a integral rho dz)`, the closed form within
/// 1e-5 (the camera sees one pixel down the axis).
#[test]
fn linear_density_has_the_closed_form_transmittance() {
    let dir = tempfile::tempdir().unwrap();
    let n = 10u32;
    let (z0, z1) = (0.0f64, 1.0f64);
    let h = (z1 - z0) / n as f64;
    let centre = |k: u32| z0 + (k as f64 + 0.5) * h;
    vdb(
        dir.path(),
        "ramp.vdb",
        [2, 2, n],
        |_, _, k| (1.0 + 4.0 * centre(k)) as f32,
        Vec3::new(-1.0, -1.0, z0 as f32),
        Vec3::new(1.0, 1.0, z1 as f32),
    );
    let sigma_a = 0.7f64;
    let text = format!(
        r#"
[render]
width = 1
height = 1
max_depth = 2
[camera]
from = [0, 0, -1]
to = [0, 0, 0]
fov = 0.001
[integrator]
path_spp = 2
[[medium]]
name = "ink"
sigma_a = [{sigma_a}, {sigma_a}, {sigma_a}]
sigma_s = [0, 0, 0]
density = {{ file = "ramp.vdb" }}
[[shape]]
type = "quad"
origin = [-1, -1, 1.5]
edge_u = [0, 2, 0]
edge_v = [2, 0, 0]
emission = [2, 2, 2]
"#
    );
    let path = dir.path().join("ramp.toml");
    std::fs::write(&path, text).unwrap();
    // integral rho dz over [z0, z1]: linear between the outer centres, constant outside.
    let (c0, c1) = (centre(0), centre(n - 1));
    let rho = |z: f64| 1.0 + 4.0 * z;
    let integral =
        rho(c0) * (c0 - z0) + (c1 - c0) * (rho(c0) + rho(c1)) / 2.0 + rho(c1) * (z1 - c1);
    let expect = 2.0 * exp(-sigma_a * integral);
    for (estimator, backend) in ESTIMATORS {
        let o = [
            ("integrator.estimator", estimator),
            ("integrator.backend", backend),
        ];
        let got = image(&load(&path, &o).unwrap()).pixels[0];
        for c in 0..3 {
            let rel = (got[c] as f64 - expect).abs() / expect;
            assert!(
                rel < 1e-5,
                "{estimator}/{backend}: {} vs {expect} ({rel:e})",
                got[c]
            );
        }
    }
}

/// Bricks of 8^3 voxels alternately empty and dense (a 3D checkerboard over a 32^3 grid): the
/// beam and conventional estimates against the `path` reference, image means within 6% (the
/// density estimates blur across the bricks' faces; the means keep that bias small).
#[test]
fn checkerboard_bricks_match_the_path_reference() {
    let dir = tempfile::tempdir().unwrap();
    vdb(
        dir.path(),
        "checker.vdb",
        [32, 32, 32],
        |x, y, z| {
            if (x / 8 + y / 8 + z / 8) % 2 == 0 {
                4.0
            } else {
                0.0
            }
        },
        Vec3::splat(-0.5),
        Vec3::splat(0.5),
    );
    let scene = cube_scene(
        dir.path(),
        "checker.toml",
        r#"density = { file = "checker.vdb" }"#,
    );
    let reference = mean(&image(
        &load(
            &scene,
            &[
                ("integrator.estimator", "path"),
                ("integrator.path_spp", "96"),
            ],
        )
        .unwrap(),
    ));
    for (estimator, backend) in &ESTIMATORS[..3] {
        let o = [
            ("integrator.estimator", *estimator),
            ("integrator.backend", *backend),
            ("integrator.volume_photons", "60000"),
        ];
        let m = mean(&image(&load(&scene, &o).unwrap()));
        eprintln!(
            "{estimator}/{backend}: {m:.5} vs path {reference:.5} ({:+.2}%)",
            100.0 * (m / reference - 1.0)
        );
        assert!(
            (m / reference - 1.0).abs() < 0.06,
            "{estimator}/{backend}: {m} vs {reference}"
        );
    }
}

/// Neighbouring voxels of density 1e-6 and 1e4: every estimator's image is finite and not
/// negative.
#[test]
fn huge_contrast_stays_finite_for_every_estimator() {
    let dir = tempfile::tempdir().unwrap();
    vdb(
        dir.path(),
        "contrast.vdb",
        [8, 8, 8],
        |x, y, z| if (x + y + z) % 2 == 0 { 1e4 } else { 1e-6 },
        Vec3::splat(-0.5),
        Vec3::splat(0.5),
    );
    let scene = cube_scene(
        dir.path(),
        "contrast.toml",
        r#"density = { file = "contrast.vdb" }"#,
    );
    for (estimator, backend) in ESTIMATORS {
        let o = [
            ("integrator.estimator", estimator),
            ("integrator.backend", backend),
            ("integrator.path_spp", "4"),
            ("integrator.volume_photons", "5000"),
        ];
        let img = image(&load(&scene, &o).unwrap());
        assert!(
            img.pixels
                .iter()
                .all(|p| p.is_finite() && p.min_element() >= 0.0),
            "{estimator}/{backend}"
        );
        assert!(mean(&img) > 0.0, "{estimator}/{backend}");
    }
}

/// Every refusal names the file, the key and the reason.
#[test]
fn bad_grids_are_refused_with_file_key_and_reason() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let dims = [4, 4, 4];
    let m = box_transform(dims, Vec3::splat(-0.5), Vec3::splat(0.5));
    write_dense(
        &d.join("int.vdb"),
        "density",
        WriteType::Int32,
        dims,
        &values(dims, |_, _, _| 1.0),
        &m,
    )
    .unwrap();
    write_dense(
        &d.join("neg.vdb"),
        "density",
        WriteType::Float,
        dims,
        &values(dims, |x, _, _| 1.0 - x as f32),
        &m,
    )
    .unwrap();
    write_dense(
        &d.join("other.vdb"),
        "smoke",
        WriteType::Float,
        dims,
        &values(dims, |_, _, _| 1.0),
        &m,
    )
    .unwrap();
    std::fs::write(d.join("junk.vdb"), b"not a vdb file").unwrap();
    let cases = [
        (
            r#"density = { file = "missing.vdb" }"#,
            "medium.0.density.file",
            "missing.vdb",
        ),
        (
            r#"density = { file = "junk.vdb" }"#,
            "medium.0.density.file",
            "junk.vdb",
        ),
        (
            r#"density = { file = "other.vdb" }"#,
            "medium.0.density.grid",
            "no grid named \"density\"",
        ),
        (
            r#"density = { file = "other.vdb", grid = "fire" }"#,
            "medium.0.density.grid",
            "\"smoke\"",
        ),
        (
            r#"density = { file = "int.vdb" }"#,
            "medium.0.density.grid",
            "int32",
        ),
        (
            r#"density = { file = "neg.vdb" }"#,
            "medium.0.density.file",
            "negative",
        ),
        (
            r#"density = { file = "other.vdb", grid = "smoke", interpolation = "cubic" }"#,
            "medium.0.density.interpolation",
            "cubic",
        ),
        (
            r#"density = { file = "other.vdb", grid = "smoke" }
bounds = { min = [0, 0, 0], max = [1, 1, 1] }"#,
            "medium.0.bounds",
            "not both",
        ),
    ];
    for (i, (medium, key, reason)) in cases.iter().enumerate() {
        refused(&cube_scene(d, &format!("bad{i}.toml"), medium), key, reason);
    }
}

/// Delta tracking draws a varying number of samples per path, yet the image does not depend on
/// the thread count (beam and path, bit for bit).
#[test]
fn grid_renders_do_not_depend_on_the_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    vdb(
        dir.path(),
        "checker.vdb",
        [16, 16, 16],
        |x, y, z| {
            if (x / 8 + y / 8 + z / 8) % 2 == 0 {
                3.0
            } else {
                0.2
            }
        },
        Vec3::splat(-0.5),
        Vec3::splat(0.5),
    );
    let scene = cube_scene(
        dir.path(),
        "t.toml",
        r#"density = { file = "checker.vdb" }"#,
    );
    for estimator in ["beam", "path"] {
        let s = load(
            &scene,
            &[
                ("integrator.estimator", estimator),
                ("integrator.path_spp", "4"),
                ("integrator.volume_photons", "10000"),
            ],
        )
        .unwrap();
        let images: Vec<Vec<[u32; 3]>> = [1, 2]
            .iter()
            .map(|&n| {
                let options = RenderOptions {
                    threads: Some(n),
                    ..Default::default()
                };
                let img = render(&s, &options).unwrap().image;
                img.pixels
                    .iter()
                    .map(|p| p.to_array().map(f32::to_bits))
                    .collect()
            })
            .collect();
        assert!(
            images[0] == images[1],
            "{estimator}: 1 and 2 threads differ"
        );
    }
}

/// The smoke cube's camera and light, 24 x 24, with the medium keys `medium` (which give
/// their own coefficients).
fn albedo_scene(dir: &Path, name: &str, medium: &str, photons: u32) -> PathBuf {
    spot_scene(dir, name, medium, [24, 24, 5, 40, photons, 64])
}

fn channel_means(image: &Image) -> [f64; 3] {
    let n = image.pixels.len() as f64;
    let mut m = [0.0; 3];
    for p in &image.pixels {
        for c in 0..3 {
            m[c] += p[c] as f64 / n;
        }
    }
    m
}

/// An RGB `.vol` of `albedo(x, y, z)` filling `lo..hi`.
fn albedo_vol(dims: [u32; 3], albedo: impl Fn(u32, u32, u32) -> [f32; 3]) -> Vec<u8> {
    let mut v = Vec::new();
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                v.extend(albedo(x, y, z));
            }
        }
    }
    beamrad::medium::vol::vol_bytes_channels(dims, 3, &v, Vec3::ZERO, Vec3::ONE)
}

/// An albedo grid of one constant colour is the constant albedo `sigma_s = albedo sigma_t`:
/// with coefficients exact in binary the images are bit-identical in every estimator (the
/// grid changes what a collision weighs, not which samples are drawn).
#[test]
fn constant_albedo_grid_is_the_constant_albedo_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let density = values([6, 6, 6], |x, y, z| 0.5 + ((x + 2 * y + 3 * z) % 4) as f32);
    std::fs::write(
        dir.path().join("rho.vol"),
        vol_bytes([6, 6, 6], &density, Vec3::splat(-0.5), Vec3::splat(0.5)),
    )
    .unwrap();
    std::fs::write(
        dir.path().join("albedo.vol"),
        albedo_vol([3, 2, 2], |_, _, _| [0.75, 0.5, 0.25]),
    )
    .unwrap();
    let density = r#"density = { file = "rho.vol" }"#;
    let constant = albedo_scene(
        dir.path(),
        "constant.toml",
        &format!("sigma_t = [1, 2, 4]\nalbedo = [0.75, 0.5, 0.25]\n{density}"),
        4000,
    );
    let grid = albedo_scene(
        dir.path(),
        "grid.toml",
        &format!(
            "sigma_t = [1, 2, 4]\nalbedo = {{ file = \"albedo.vol\", box = {{ min = [-0.5, -0.5, -0.5], max = [0.5, 0.5, 0.5] }} }}\n{density}"
        ),
        4000,
    );
    for (estimator, backend) in ESTIMATORS {
        let o = [
            ("integrator.estimator", estimator),
            ("integrator.backend", backend),
            ("integrator.path_spp", "2"),
        ];
        let bits = |p: &Path| -> Vec<u32> {
            image(&load(p, &o).unwrap())
                .pixels
                .iter()
                .flat_map(|p| p.to_array().map(f32::to_bits))
                .collect()
        };
        let a = bits(&constant);
        assert!(a.iter().any(|&b| f32::from_bits(b) > 0.0));
        assert!(
            a == bits(&grid),
            "{estimator}/{backend}: the constant albedo grid differs"
        );
    }
}

/// A grid medium rotated and scaled by `transform`, with an RGB albedo grid that runs from
/// red to blue across it (and a density that rises along another axis): the beam estimate's
/// per-channel image mean within 2% of the `path` reference's (measured +1.6%, +1.2%, +0.6%;
/// `path` at 64 spp is within 0.1% of 1024 spp), the conventional estimate's within 5%
/// (+4.5%: its k-NN bias at the box's faces, +3.2% with a constant albedo in the same
/// scene, is issue 31's), and the colours land on the side of the image the albedo puts
/// them.
#[test]
fn rgb_albedo_grid_matches_the_path_reference_in_every_estimator() {
    let dir = tempfile::tempdir().unwrap();
    let dims = [12, 12, 12];
    let density = values(dims, |_, y, _| 0.5 + y as f32 / 4.0);
    std::fs::write(
        dir.path().join("rho.vol"),
        vol_bytes(dims, &density, Vec3::ZERO, Vec3::ONE),
    )
    .unwrap();
    std::fs::write(
        dir.path().join("albedo.vol"),
        albedo_vol([8, 4, 4], |x, _, _| {
            let f = x as f32 / 7.0;
            [0.95 - 0.85 * f, 0.4, 0.1 + 0.85 * f]
        }),
    )
    .unwrap();
    // The unit cube, centred, scaled to 1.2 x 1 x 0.8 and turned 25 degrees about y.
    let place = r#"box = { min = [-0.5, -0.5, -0.5], max = [0.5, 0.5, 0.5] }, transform = { scale = [1.2, 1, 0.8], rotate = [0, 1, 0, 25] }"#;
    let scene = albedo_scene(
        dir.path(),
        "rgb.toml",
        &format!(
            "sigma_t = [1.5, 1.5, 1.5]\ndensity = {{ file = \"rho.vol\", {place} }}\n\
             albedo = {{ file = \"albedo.vol\", {place} }}"
        ),
        60_000,
    );
    let path = image(&load(&scene, &[("integrator.estimator", "path")]).unwrap());
    let reference = channel_means(&path);
    // The albedo's red end is at -x: the image's right (the camera looks along +z, y up).
    let halves = |img: &Image| {
        let (mut right, mut left) = ([0.0f64; 3], [0.0f64; 3]);
        for (i, p) in img.pixels.iter().enumerate() {
            let w = img.width as usize;
            let side = if i % w < w / 2 { &mut left } else { &mut right };
            for c in 0..3 {
                side[c] += p[c] as f64;
            }
        }
        (left, right)
    };
    let (left, right) = halves(&path);
    assert!(
        right[0] > 1.5 * right[2] && left[2] > 1.5 * left[0],
        "{left:?} {right:?}"
    );
    for (estimator, backend) in &ESTIMATORS[..3] {
        let o = [
            ("integrator.estimator", *estimator),
            ("integrator.backend", *backend),
        ];
        let m = channel_means(&image(&load(&scene, &o).unwrap()));
        for c in 0..3 {
            let rel = m[c] / reference[c] - 1.0;
            eprintln!(
                "{estimator}/{backend} channel {c}: {:.5} vs path {:.5} ({:+.2}%)",
                m[c],
                reference[c],
                100.0 * rel
            );
            let bound = if *estimator == "beam" { 0.02 } else { 0.05 };
            assert!(
                rel.abs() < bound,
                "{estimator}/{backend} channel {c}: {m:?} vs {reference:?}"
            );
        }
    }
}

/// Albedo grids and the `sigma_t`/`albedo` form: each malformed medium refused with its key.
#[test]
fn bad_albedos_are_refused_with_file_key_and_reason() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("rho.vol"),
        vol_bytes([2, 2, 2], &[1.0; 8], Vec3::ZERO, Vec3::ONE),
    )
    .unwrap();
    std::fs::write(
        d.join("bright.vol"),
        albedo_vol([2, 2, 2], |x, _, _| [0.5, 0.5 + x as f32, 0.5]),
    )
    .unwrap();
    let density = r#"density = { file = "rho.vol" }"#;
    let cases = [
        (
            format!("sigma_t = [1, 1, 1]\nalbedo = {{ file = \"bright.vol\" }}\n{density}"),
            "medium.0.albedo.file",
            "channel 1: the largest albedo is 1.5",
        ),
        (
            format!("sigma_t = [1, 1, 1]\nalbedo = {{ file = \"none.vol\" }}\n{density}"),
            "medium.0.albedo.file",
            "none.vol",
        ),
        (
            format!("sigma_t = [1, 1, 1]\nalbedo = {{ file = \"rho.vol\", wrap = 1 }}\n{density}"),
            "medium.0.albedo.wrap",
            "unknown key",
        ),
        (
            "sigma_t = [1, 1, 1]\nalbedo = { file = \"bright.vol\" }\nbounds = { min = [0, 0, 0], max = [1, 1, 1] }".to_string(),
            "medium.0.albedo",
            "give the medium a `density`",
        ),
        (
            "sigma_t = [1, 1, 1]\nalbedo = [0.5, 1.2, 0.5]".to_string(),
            "medium.0.albedo",
            "[0, 1]",
        ),
        (
            "sigma_t = [1, 1, 1]\nsigma_s = [1, 1, 1]\nalbedo = [0.5, 0.5, 0.5]".to_string(),
            "medium.0.sigma_s",
            "not both",
        ),
        (
            "sigma_a = [1, 1, 1]\nsigma_s = [1, 1, 1]\nalbedo = [0.5, 0.5, 0.5]".to_string(),
            "medium.0.albedo",
            "goes with `sigma_t`",
        ),
        (
            "sigma_t = [1, 1, 1]".to_string(),
            "medium.0.albedo",
            "missing required key",
        ),
    ];
    for (i, (medium, key, reason)) in cases.iter().enumerate() {
        refused(
            &albedo_scene(d, &format!("bad{i}.toml"), medium, 1000),
            key,
            reason,
        );
    }
}

/// A grid medium as a shape's interior fills what the grid's box and the shape share: a slab
/// of constant density poking out of a sphere on both sides is the slab cut by the sphere
/// (points in the slab outside the sphere hold no medium), rendered alike by every estimator:
/// image means of the beam estimate within 5% of `path` (measured -0.3%), the conventional
/// march's within 10% (-6.5%: its k-NN bias here, -6.7% for the same slab as a plain grid
/// box and -7.1% as a homogeneous box; the slab's parts outside the sphere would add 40%);
/// a grid that misses its shape is refused.
#[test]
fn a_grid_inside_a_sphere_fills_what_both_hold() {
    let dir = tempfile::tempdir().unwrap();
    let (lo, hi) = (Vec3::new(-1.4, -0.5, -0.5), Vec3::new(1.4, 0.5, 0.5));
    std::fs::write(
        dir.path().join("slab.vol"),
        vol_bytes([7, 3, 3], &[2.0; 63], lo, hi),
    )
    .unwrap();
    let sphere = |center: &str| {
        format!(
            "density = {{ file = \"slab.vol\" }}\n\
             [[shape]]\ntype = \"sphere\"\ncenter = {center}\nradius = 1\ninterior = \"smoke\"\n"
        )
    };
    let scene = cube_scene(dir.path(), "slab.toml", &sphere("[0, 0, 0]"));
    let s = load(&scene, &[]).unwrap();
    let b = s.media[0].bounds.unwrap();
    assert!(
        (b.min - Vec3::new(-1.0, -0.5, -0.5)).abs().max_element() < 1e-2,
        "{b:?}"
    );
    assert!(
        (b.max - Vec3::new(1.0, 0.5, 0.5)).abs().max_element() < 1e-2,
        "{b:?}"
    );
    let device = beamrad::embree::Device::new().unwrap();
    let world = beamrad::world::World::new(&s, &device).unwrap();
    assert_eq!(world.media.at(Vec3::new(0.9, 0.0, 0.0)), Some(0));
    assert_eq!(world.media.at(Vec3::new(0.9, 0.45, 0.45)), None);
    let reference = mean(&image(
        &load(
            &scene,
            &[
                ("integrator.estimator", "path"),
                ("integrator.path_spp", "64"),
            ],
        )
        .unwrap(),
    ));
    assert!(reference > 0.0);
    for (estimator, backend) in &ESTIMATORS[..3] {
        let o = [
            ("integrator.estimator", *estimator),
            ("integrator.backend", *backend),
            ("integrator.volume_photons", "60000"),
        ];
        let m = mean(&image(&load(&scene, &o).unwrap()));
        eprintln!(
            "{estimator}/{backend}: {m:.5} vs path {reference:.5} ({:+.2}%)",
            100.0 * (m / reference - 1.0)
        );
        let bound = if *estimator == "beam" { 0.05 } else { 0.1 };
        assert!(
            (m / reference - 1.0).abs() < bound,
            "{estimator}/{backend}: {m} vs {reference}"
        );
    }
    let away = cube_scene(dir.path(), "away.toml", &sphere("[0, 3, 0]"));
    let e = load(&away, &[]).unwrap_err();
    assert_eq!(e.key, "shape.0.interior");
    assert!(e.to_string().contains("does not meet the shape"), "{e}");
}
