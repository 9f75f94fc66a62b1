//! The command line as ../shared/cli.md defines it: exit codes, error lines, outputs, stats.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn beamrad(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_beamrad"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("run beamrad")
}

fn scenes() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// An image's pixels as bits, for bit-for-bit comparisons.
fn bits(i: &beamrad::image::Image) -> Vec<[u32; 3]> {
    i.pixels
        .iter()
        .map(|p| p.to_array().map(f32::to_bits))
        .collect()
}

/// A `--stats` file.
fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// A valid small scene to break one key at a time.
const GOOD: &str = r#"
[render]
width = 8
height = 8

[camera]
from = [0, 0, -3]
to = [0, 0, 0]
fov = 40

[integrator]
estimator = "path"
path_spp = 1

[scene]
medium = "fog"

[[medium]]
name = "fog"
sigma_a = [0.1, 0.1, 0.1]
sigma_s = [0.2, 0.2, 0.2]
g = 0.0

[[material]]
name = "white"
type = "diffuse"
reflectance = [0.5, 0.5, 0.5]

[[shape]]
type = "quad"
origin = [-1, -1, 1]
edge_u = [0, 2, 0]
edge_v = [2, 0, 0]
material = "white"

[[light]]
type = "point"
position = [0, 0.5, 0]
intensity = [1, 1, 1]
"#;

#[test]
fn every_scene_error_case_exits_2_with_one_error_line_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("good.toml"), GOOD).unwrap();
    let ok = beamrad(
        &["render", "good.toml", "-o", "good.exr", "--quiet"],
        dir.path(),
    );
    assert!(
        ok.status.success(),
        "the valid scene must render: {}",
        stderr(&ok)
    );
    // (replacement applied to the valid scene, key the error must name)
    let cases: &[(&str, &str, &str)] = &[
        ("width = 8", "widht = 8", "widht"),
        ("width = 8\n", "", "render.width"),
        ("fov = 40", "fov = \"wide\"", "camera.fov"),
        (
            "sigma_a = [0.1, 0.1, 0.1]",
            "sigma_a = [0.1, 0.1]",
            "medium.0.sigma_a",
        ),
        (
            "sigma_a = [0.1, 0.1, 0.1]",
            "sigma_a = [nan, 0.1, 0.1]",
            "medium.0.sigma_a",
        ),
        (
            "sigma_s = [0.2, 0.2, 0.2]",
            "sigma_s = [0.2, -0.2, 0.2]",
            "medium.0.sigma_s",
        ),
        (
            "reflectance = [0.5, 0.5, 0.5]",
            "reflectance = [-0.5, 0.5, 0.5]",
            "material.0.reflectance",
        ),
        (
            "intensity = [1, 1, 1]",
            "intensity = [1, inf, 1]",
            "light.0.intensity",
        ),
        ("g = 0.0", "g = 1.0", "medium.0.g"),
        ("g = 0.0", "g = -1.5", "medium.0.g"),
        ("height = 8", "height = 0", "render.height"),
        (
            "material = \"white\"",
            "material = \"whit\"",
            "shape.0.material",
        ),
        ("medium = \"fog\"", "medium = \"smog\"", "scene.medium"),
        (
            "type = \"quad\"\norigin = [-1, -1, 1]\nedge_u = [0, 2, 0]\nedge_v = [2, 0, 0]",
            "type = \"mesh\"\nfile = \"missing.obj\"",
            "shape.0.file",
        ),
        ("[render]", "[render\n", ""),
    ];
    for (from, to, key) in cases {
        assert!(GOOD.contains(from), "bad test case: {from}");
        let text = GOOD.replacen(from, to, 1);
        std::fs::write(dir.path().join("bad.toml"), text).unwrap();
        let o = beamrad(
            &["render", "bad.toml", "-o", "bad.exr", "--stats", "bad.json"],
            dir.path(),
        );
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{key}: {err}");
        let lines: Vec<&str> = err.lines().collect();
        assert_eq!(lines.len(), 1, "{key}: expected one line, got {err}");
        assert!(
            lines[0].starts_with("error: ") && lines[0].contains("bad.toml"),
            "{key}: {err}"
        );
        assert!(
            lines[0].contains(key),
            "{key}: the message must name the key: {err}"
        );
        assert!(
            !err.contains("panicked") && !err.contains("RUST_BACKTRACE"),
            "{err}"
        );
        assert!(!dir.path().join("bad.exr").exists() && !dir.path().join("bad.json").exists());
    }
}

#[test]
fn a_failed_render_leaves_the_previous_output_untouched() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("out.exr"), b"previous").unwrap();
    std::fs::write(
        dir.path().join("bad.toml"),
        GOOD.replace("g = 0.0", "g = 2.0"),
    )
    .unwrap();
    let o = beamrad(&["render", "bad.toml", "-o", "out.exr"], dir.path());
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        std::fs::read(dir.path().join("out.exr")).unwrap(),
        b"previous"
    );
    // Bad flags: unknown estimator, unknown format, missing scene file, bad --set.
    for args in [
        &["render", "bad.toml", "--estimator", "magic"][..],
        &[
            "render",
            &scenes().join("lit-plane.toml").to_string_lossy(),
            "-o",
            "out.bmpx",
        ][..],
        &["render", "missing.toml"][..],
        &[
            "render",
            &scenes().join("lit-plane.toml").to_string_lossy(),
            "--set",
            "render.width",
        ][..],
        &[
            "render",
            &scenes().join("lit-plane.toml").to_string_lossy(),
            "--set",
            "render.width=-3",
        ][..],
    ] {
        let o = beamrad(args, dir.path());
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(!stderr(&o).contains("panicked"));
    }
    assert_eq!(
        std::fs::read(dir.path().join("out.exr")).unwrap(),
        b"previous"
    );
    // A marching step that would never finish is refused with the key and a usable step.
    let o = beamrad(
        &[
            "render",
            &scenes().join("single-scatter.toml").to_string_lossy(),
            "--estimator",
            "conventional",
            "--set",
            "integrator.step=1e-9",
            "--set",
            "integrator.volume_photons=1000",
            "-o",
            "out.exr",
        ],
        dir.path(),
    );
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("integrator.step") && err.contains("at least"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(dir.path().join("out.exr")).unwrap(),
        b"previous"
    );
}

#[test]
fn render_writes_image_and_stats_and_compare_reports_zero_for_identical_images() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes().join("smoky-box.toml");
    let scene = scene.to_string_lossy();
    for est in ["path", "beam", "conventional"] {
        let o = beamrad(
            &[
                "render",
                &scene,
                "--estimator",
                est,
                "--set",
                "render.width=16",
                "--set",
                "render.height=16",
                "--set",
                "integrator.volume_photons=20000",
                "--set",
                "integrator.surface_photons=10000",
                "--set",
                "integrator.path_spp=2",
                "--spp",
                "1",
                "--stats",
                "s.json",
                "-o",
                "x.exr",
                "-o",
                "x.png",
                "--quiet",
            ],
            dir.path(),
        );
        assert!(o.status.success(), "{est}: {}", stderr(&o));
        assert!(
            o.stderr.is_empty(),
            "--quiet must print nothing: {}",
            stderr(&o)
        );
        let stats = read_json(&dir.path().join("s.json"));
        for key in [
            "photon_trace",
            "kdtree",
            "radii",
            "hierarchy",
            "render",
            "total",
        ] {
            assert!(
                stats["seconds"][key].as_f64().is_some_and(|s| s >= 0.0),
                "{est}: seconds.{key}"
            );
        }
        for stage in [
            "photon_trace",
            "volume_map",
            "surface_map",
            "kdtree",
            "radii",
            "hierarchy",
            "render",
        ] {
            assert!(
                stats["stages"][stage]["ran"].is_boolean(),
                "{est}: stages.{stage}"
            );
            assert!(stats["stages"][stage]["reason"]
                .as_str()
                .is_some_and(|r| !r.is_empty()));
        }
        assert_eq!(stats["estimator"], est);
        assert_eq!(stats["threads"].as_u64().map(|t| t >= 1), Some(true));
        assert!(stats["rays_traced"].as_u64().unwrap() > 0);
        assert!(stats["photon_discs_gathered"].is_u64());
        if est == "path" {
            assert_eq!(stats["stages"]["photon_trace"]["ran"], false);
            assert!(stats["backend"].is_null());
        } else {
            assert_eq!(
                stats["maps"]["volume"]["photons_stored"]
                    .as_u64()
                    .map(|n| n >= 20000),
                Some(true)
            );
            assert!(stats["maps"]["volume"]["paths_emitted"].as_u64().unwrap() > 0);
            assert!(stats["maps"]["surface"]["paths_emitted"].as_u64().unwrap() > 0);
            assert_eq!(stats["stages"]["hierarchy"]["ran"], est == "beam");
        }
        let c = beamrad(&["compare", "x.exr", "x.exr", "--json"], dir.path());
        assert!(c.status.success());
        let e: serde_json::Value = serde_json::from_slice(&c.stdout).unwrap();
        for k in ["rmse", "relmse", "mae", "max_abs"] {
            assert_eq!(e[k].as_f64(), Some(0.0), "{k}");
        }
        assert!(dir.path().join("x.png").metadata().unwrap().len() > 0);
    }
    // Different sizes are an error.
    let o = beamrad(
        &[
            "render",
            &scenes().join("lit-plane.toml").to_string_lossy(),
            "-o",
            "y.exr",
            "--quiet",
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let c = beamrad(&["compare", "x.exr", "y.exr"], dir.path());
    assert_eq!(c.status.code(), Some(2));
}

#[test]
fn info_shows_volume_stages_left_out_without_media() {
    let o = beamrad(
        &[
            "info",
            &scenes().join("lit-plane.toml").to_string_lossy(),
            "--set",
            "integrator.estimator=\"beam\"",
        ],
        Path::new("."),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    let line = text
        .lines()
        .find(|l| l.trim_start().starts_with("volume_map"))
        .expect("volume_map line");
    assert!(
        line.contains("left out") && line.contains("no medium scatters"),
        "{line}"
    );
    let line = text
        .lines()
        .find(|l| l.trim_start().starts_with("surface_map"))
        .expect("surface_map line");
    assert!(
        line.contains("left out") && line.contains("max_depth = 1"),
        "{line}"
    );
}

/// The bench acceptance command's shape (`beamrad bench --photons N --backend bbh --backend
/// embree --json`), at a size that runs in a second: one row per backend, the same radiance
/// and photon count from both, the Embree kernels named (no timing is asserted: speed lives
/// in the benchmark itself); and `--photons 0` refused with exit 2.
#[test]
fn bench_json_prints_one_row_per_backend_and_refuses_zero_photons() {
    let dir = std::env::temp_dir();
    let o = beamrad(
        &[
            "bench",
            "--photons",
            "3000",
            "--backend",
            "bbh",
            "--backend",
            "embree",
            "--resolution",
            "16",
            "--threads",
            "2",
            "--json",
            "--quiet",
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON on stdout");
    let rows = report["rows"].as_array().expect("rows");
    let backends: Vec<&str> = rows
        .iter()
        .map(|r| r["backend"].as_str().unwrap())
        .collect();
    assert_eq!(backends, ["bbh", "embree"]);
    let sum = |i: usize| rows[i]["radiance_sum"].as_f64().unwrap();
    assert!(sum(0) > 0.0 && ((sum(0) - sum(1)) / sum(0)).abs() < 1e-9);
    // Tracing stops at the first path that brings the map to 3000 photons and keeps all of
    // its photons: 3000 up to 3000 + max_depth - 1 (8 in the smoky box), the same for both.
    assert_eq!(rows[0]["photons"], rows[1]["photons"]);
    assert_eq!(
        report["embree_kernels"].as_str(),
        Some(beamrad::embree::environment_kernels().name())
    );
    for r in rows {
        let photons = r["photons"].as_u64().unwrap();
        assert!((3000..3008).contains(&photons), "{photons}");
        assert_eq!(r["threads"].as_u64(), Some(2));
        assert!(r["discs_per_ray"].as_f64().unwrap() > 0.0);
        let (gather, floor) = (
            r["ns_per_disc"].as_f64().unwrap(),
            r["floor_ns_per_disc"].as_f64().unwrap(),
        );
        assert!(
            floor.is_finite() && floor > 0.0 && gather.is_finite(),
            "{r}"
        );
    }
    assert_eq!(
        report["notes"].as_array().map(Vec::len),
        Some(0),
        "{report}"
    );

    let o = beamrad(&["bench", "--photons", "0", "--quiet"], &dir);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).starts_with("error:"), "{}", stderr(&o));
}

/// Marches that could never finish are refused from what they would really do, quickly, with
/// exit 2 and the key to change: fog that fills all space so thinly (sigma_s = 1e-8) that its
/// photons spread over 1e8 units (the beam estimate renders it), and a fixed search radius of
/// 1e6 that makes every step visit every photon. Both used to run for more than 5 minutes.
#[test]
fn marches_that_cannot_finish_are_refused_and_the_beam_estimate_renders_them() {
    let dir = tempfile::tempdir().unwrap();
    let fog = dir.path().join("empty-fog.toml");
    std::fs::write(
        &fog,
        r#"
[render]
width = 32
height = 24
[camera]
from = [0, 1, -4]
to = [0, 0.5, 0]
fov = 45
[integrator]
volume_photons = 20000
surface_photons = 0
[scene]
medium = "air"
[[medium]]
name = "air"
sigma_a = [0, 0, 0]
sigma_s = [1e-8, 1e-8, 1e-8]
[[shape]]
type = "quad"
origin = [-2, 0, -2]
edge_u = [0, 0, 4]
edge_v = [4, 0, 0]
[[light]]
type = "point"
position = [0, 2, 0]
intensity = [5, 5, 5]
"#,
    )
    .unwrap();
    let fog = fog.to_string_lossy().into_owned();
    let single = scenes().join("single-scatter.toml");
    let single = single.to_string_lossy().into_owned();
    let cases: [&[&str]; 2] = [
        &[&fog],
        &[
            &single,
            "--set",
            "integrator.radius=1e6",
            "--set",
            "integrator.volume_photons=20000",
        ],
    ];
    for case in cases {
        let mut args = vec!["render"];
        args.extend_from_slice(case);
        args.extend_from_slice(&["--estimator", "conventional", "-o", "out.exr"]);
        let start = std::time::Instant::now();
        let o = beamrad(&args, dir.path());
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{case:?}: {err}");
        assert!(
            err.contains("integrator.step") && err.contains("steps per camera ray"),
            "{case:?}: {err}"
        );
        assert!(
            start.elapsed().as_secs_f64() < 60.0,
            "{case:?}: too slow to refuse"
        );
        assert!(!dir.path().join("out.exr").exists());
        eprintln!(
            "{case:?}: refused after {:.1} s",
            start.elapsed().as_secs_f64()
        );
    }
    let o = beamrad(&["render", &fog, "-o", "beam.exr", "--quiet"], dir.path());
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(dir.path().join("beam.exr").exists());
}

/// Issue 17's acceptance: the Mitsuba 0.6 smoky box (a point light, smoke inside a cube with
/// a null BSDF, the photon mapper) renders with `beamrad render box.xml -o box.exr`, and its
/// `path` render is byte for byte its TOML twin's.
#[test]
fn a_mitsuba_scene_renders_and_its_path_render_matches_the_toml_twin() {
    let dir = tempfile::tempdir().unwrap();
    let xml = scenes().join("smoky-box-mitsuba.xml");
    let twin = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/mitsuba/smoky-box-mitsuba.toml");
    std::fs::copy(&xml, dir.path().join("box.xml")).unwrap();
    let small = [
        "--set",
        "integrator.volume_photons=3000",
        "--set",
        "integrator.surface_photons=1000",
    ];
    let mut args = vec!["render", "box.xml", "-D", "res=16", "-o", "box.exr"];
    args.extend(small);
    let o = beamrad(&args, dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(dir.path().join("box.exr").is_file());
    assert!(
        stderr(&o).contains("warning: "),
        "the approximations are shown"
    );
    // The default output is named after the scene and the film's format.
    let mut args = vec!["render", "box.xml", "-D", "res=8", "-q"];
    args.extend(small);
    let o = beamrad(&args, dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(dir.path().join("box.exr").is_file());
    assert_eq!(stderr(&o), "", "--quiet silences the warnings");

    let path = |scene: &Path, out: &str| {
        let s = scene.to_string_lossy().into_owned();
        let o = beamrad(
            &[
                "render",
                &s,
                "--estimator",
                "path",
                "--set",
                "integrator.path_spp=2",
                "--set",
                "render.width=16",
                "--set",
                "render.height=12",
                "-o",
                out,
                "-q",
            ],
            dir.path(),
        );
        assert!(o.status.success(), "{}", stderr(&o));
        std::fs::read(dir.path().join(out)).unwrap()
    };
    assert_eq!(path(&xml, "xml.pfm"), path(&twin, "toml.pfm"));
}

#[test]
fn mitsuba_errors_exit_2_with_one_line_naming_file_line_and_element() {
    let dir = tempfile::tempdir().unwrap();
    let text = "<scene version=\"0.6.0\">\n  <sensor type=\"perspective\"/>\n  <emitter \
                type=\"point\"/>\n  <shape type=\"sphere\">\n    <bsdf type=\"bumpmap\"/>\n  \
                </shape>\n</scene>\n";
    std::fs::write(dir.path().join("bad.xml"), text).unwrap();
    for cmd in ["render", "info"] {
        let o = beamrad(
            &[cmd, "bad.xml", "-o", "bad.exr"][..if cmd == "info" { 2 } else { 4 }],
            dir.path(),
        );
        assert_eq!(o.status.code(), Some(2));
        let e = stderr(&o);
        assert_eq!(e.lines().count(), 1, "{e}");
        assert!(
            e.starts_with("error: bad.xml:5:5: `<bsdf type=\"bumpmap\">`: BSDF type"),
            "{e}"
        );
        assert!(!dir.path().join("bad.exr").exists());
    }
    // The format by name: an XML file called .scene, and --format forcing TOML on it.
    std::fs::write(dir.path().join("odd.scene"), text).unwrap();
    let o = beamrad(&["info", "odd.scene"], dir.path());
    assert!(stderr(&o).contains("odd.scene:5:5"), "{}", stderr(&o));
    let o = beamrad(&["info", "odd.scene", "--format", "toml"], dir.path());
    assert!(stderr(&o).contains("TOML syntax error"), "{}", stderr(&o));
    let o = beamrad(&["info", "odd.scene", "-D", "novalue"], dir.path());
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("-D novalue: expected NAME=VALUE"));
    let o = beamrad(&["info", "odd.scene", "-D", "spp=4"], dir.path());
    assert!(stderr(&o).contains("never uses `$spp`"), "{}", stderr(&o));
}

#[test]
fn info_lists_how_each_mitsuba_element_was_read() {
    let o = beamrad(&["info", "smoky-box-mitsuba.xml"], &scenes());
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("read       "), "{out}");
    assert!(
        out.contains("<shape type=\"cube\">: -> the box of medium \"smoke\""),
        "{out}"
    );
    assert!(out.contains("warnings\n"), "{out}");
    // Mitsuba's radius rule is mapped, not approximated: a note, no warning.
    assert!(out.contains("radius_rule area-ratio"), "{out}");
    assert!(out.contains("radius adaptive (area-ratio)"), "{out}");
}

#[test]
fn crop_tiles_rendered_by_four_processes_assemble_into_the_full_render() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes().join("smoky-box.toml");
    let scene = scene.to_str().unwrap();
    let args = |out: &str| -> Vec<String> {
        [
            "render",
            scene,
            "--set",
            "render.width=48",
            "--set",
            "render.height=32",
            "--spp",
            "2",
            "--set",
            "integrator.volume_photons=20000",
            "--set",
            "integrator.surface_photons=5000",
            "--quiet",
            "-o",
            out,
        ]
        .map(String::from)
        .to_vec()
    };
    // Four processes at once, each tracing its own photon maps, and a fifth for the whole.
    let tiles = [
        (0, 0, 20, 13),
        (20, 0, 48, 13),
        (0, 13, 20, 32),
        (20, 13, 48, 32),
    ];
    let mut children = vec![Command::new(env!("CARGO_BIN_EXE_beamrad"))
        .args(args("full.pfm"))
        .current_dir(dir.path())
        .spawn()
        .unwrap()];
    for (i, (x0, y0, x1, y1)) in tiles.iter().enumerate() {
        children.push(
            Command::new(env!("CARGO_BIN_EXE_beamrad"))
                .args(args(&format!("tile{i}.pfm")))
                .args(["--crop", &format!("{x0},{y0},{x1},{y1}")])
                .current_dir(dir.path())
                .spawn()
                .unwrap(),
        );
    }
    for mut c in children {
        assert!(c.wait().unwrap().success());
    }
    let read = |name: &str| beamrad::image::Image::read(&dir.path().join(name)).unwrap();
    let full = read("full.pfm");
    let mut assembled = beamrad::image::Image::new(48, 32);
    for (i, &(x0, y0, x1, y1)) in tiles.iter().enumerate() {
        let tile = read(&format!("tile{i}.pfm"));
        assert_eq!((tile.width, tile.height), (x1 - x0, y1 - y0));
        for (j, row) in tile.pixels.chunks_exact(tile.width as usize).enumerate() {
            let start = (y0 as usize + j) * 48 + x0 as usize;
            assembled.pixels[start..start + row.len()].copy_from_slice(row);
        }
    }
    assert_eq!(bits(&assembled), bits(&full));
    assert!(full.pixels.iter().any(|p| p.max_element() > 0.0));

    // A window that is empty, outside the image or not four numbers: exit 2, one line, no file.
    for crop in ["10,0,10,5", "0,0,49,5", "0,0,5", "a,b,c,d"] {
        let mut a = args("bad.pfm");
        a.extend(["--crop".to_string(), crop.to_string()]);
        let o = beamrad(
            &a.iter().map(String::as_str).collect::<Vec<_>>(),
            dir.path(),
        );
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{crop}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.starts_with("error: --crop "), "{err}");
        assert!(!dir.path().join("bad.pfm").exists());
    }
}

/// `--tile` bands and uneven `--crop` tiles, in EXR (windows in the header) and PFM (a
/// `.tile.json` sidecar), assemble into the full render bit for bit; tiles that overlap, leave
/// a gap, belong to other renders or say nothing of their window are refused with exit code 2,
/// one line naming the files, and no output.
#[test]
fn tiles_and_bands_assemble_bit_for_bit_and_bad_sets_of_tiles_are_refused() {
    use beamrad::image::{Image, ImageHeader};
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| dir.path().join(name);
    let scene = scenes().join("smoky-box.toml");
    let scene = scene.to_str().unwrap();
    let render_args = |extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = [
            "render",
            scene,
            "--set",
            "render.width=32",
            "--set",
            "render.height=24",
            // By --set, so that a job's --spp wins.
            "--set",
            "render.spp=1",
            "--set",
            "integrator.volume_photons=4000",
            "--set",
            "integrator.surface_photons=1000",
            "--threads",
            "1",
            "--quiet",
        ]
        .map(String::from)
        .to_vec();
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let crops = ["0,0,13,5", "13,0,32,11", "0,5,13,24", "13,11,32,24"];
    let mut jobs: Vec<Vec<String>> = vec![render_args(&["-o", "full.exr", "-o", "full.pfm"])];
    for i in 0..3 {
        let (exr, pfm) = (format!("band{i}.exr"), format!("band{i}.pfm"));
        jobs.push(render_args(&[
            "--tile",
            &format!("{i}/3"),
            "-o",
            &exr,
            "-o",
            &pfm,
        ]));
    }
    for (i, c) in crops.iter().enumerate() {
        jobs.push(render_args(&["--crop", c, "-o", &format!("crop{i}.pfm")]));
    }
    // The same band of two other renders: another seed, other samples per pixel.
    jobs.push(render_args(&[
        "--tile", "1/3", "--seed", "99", "-o", "seed.exr",
    ]));
    jobs.push(render_args(&[
        "--tile", "2/3", "--spp", "2", "-o", "spp.pfm",
    ]));
    let children: Vec<_> = jobs
        .iter()
        .map(|a| {
            Command::new(env!("CARGO_BIN_EXE_beamrad"))
                .args(a)
                .current_dir(dir.path())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    for (c, a) in children.into_iter().zip(&jobs) {
        let o = c.wait_with_output().unwrap();
        assert!(o.status.success(), "{a:?}: {}", stderr(&o));
    }

    // Where each tile belongs: the EXR's windows and attributes, the PFM's sidecar; a full
    // render in PFM needs no sidecar.
    let header = ImageHeader::read(
        &path("band1.exr"),
        &["beamrad:render_id", "beamrad:version"],
    )
    .unwrap();
    assert_eq!(
        (header.x, header.y, header.width, header.height),
        (0, 8, 32, 8)
    );
    assert_eq!(
        (
            header.full_x,
            header.full_y,
            header.full_width,
            header.full_height
        ),
        (0, 0, 32, 24)
    );
    assert_eq!(
        header.attribute("beamrad:version"),
        Some(env!("CARGO_PKG_VERSION"))
    );
    let id = header.attribute("beamrad:render_id").unwrap().to_string();
    assert_eq!(id.len(), 16);
    let sidecar: serde_json::Value =
        serde_json::from_slice(&std::fs::read(path("crop1.pfm.tile.json")).unwrap()).unwrap();
    assert_eq!(
        sidecar,
        serde_json::json!({"format": "beamrad-tile", "version": 1, "x0": 13, "y0": 0,
            "x1": 32, "y1": 11, "full_width": 32, "full_height": 24, "render_id": id})
    );
    assert!(path("band2.pfm.tile.json").exists());
    assert!(!path("full.pfm.tile.json").exists());

    let assemble = |args: &[&str]| {
        let mut a = vec!["assemble", "--quiet"];
        a.extend(args);
        beamrad(&a, dir.path())
    };
    for args in [
        &[
            "band0.exr",
            "band1.exr",
            "band2.exr",
            "-o",
            "bands.exr",
            "-o",
            "bands.pfm",
        ][..],
        &[
            "crop3.pfm",
            "crop1.pfm",
            "crop0.pfm",
            "crop2.pfm",
            "-o",
            "crops.exr",
        ][..],
        &["band2.pfm", "band0.exr", "band1.pfm", "-o", "mixed.pfm"][..],
    ] {
        let o = assemble(args);
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    }
    let read_bits = |name: &str| -> Vec<[u32; 3]> {
        let image = Image::read(&path(name)).unwrap();
        assert_eq!((image.width, image.height), (32, 24), "{name}");
        bits(&image)
    };
    let full = read_bits("full.exr");
    assert_eq!(read_bits("full.pfm"), full);
    assert!(full.iter().any(|p| p.iter().any(|&c| c != 0)));
    for name in ["bands.exr", "bands.pfm", "crops.exr", "mixed.pfm"] {
        assert_eq!(read_bits(name), full, "{name} differs from the full render");
    }
    // The assembled EXR is a whole image of the same render, and itself a valid "tile".
    let h = ImageHeader::read(&path("bands.exr"), &["beamrad:render_id"]).unwrap();
    assert_eq!((h.x, h.y, h.width, h.height), (0, 0, 32, 24));
    assert_eq!(h.attribute("beamrad:render_id"), Some(id.as_str()));
    assert!(!path("bands.pfm.tile.json").exists());

    // Tiles without a window: a plain EXR and PFM written by another program (no attribute,
    // no sidecar), and a PFM whose sidecar describes another size or another image size.
    let plain = Image::new(32, 8);
    plain.write(&path("plain.exr")).unwrap();
    plain.write(&path("plain.pfm")).unwrap();
    plain.write(&path("stale.pfm")).unwrap();
    plain.write(&path("other-size.pfm")).unwrap();
    let sidecar = |x0, y0, x1, y1, w, h| {
        serde_json::json!({"format": "beamrad-tile", "version": 1, "x0": x0, "y0": y0,
            "x1": x1, "y1": y1, "full_width": w, "full_height": h, "render_id": id})
        .to_string()
    };
    std::fs::write(path("stale.pfm.tile.json"), sidecar(0, 8, 32, 17, 32, 24)).unwrap();
    std::fs::write(
        path("other-size.pfm.tile.json"),
        sidecar(0, 8, 32, 16, 64, 24),
    )
    .unwrap();

    let cases: &[(&[&str], &[&str])] = &[
        (
            &["band0.exr", "band1.exr", "band2.exr", "crop0.pfm"],
            &["band0.exr", "crop0.pfm", "overlap in the window 0,0,13,5"],
        ),
        (
            &["band0.exr", "band2.exr"],
            &[
                "rows 8 to 15 of the 32x24 image are in no tile",
                "256 of 768",
            ],
        ),
        (
            &["crop0.pfm", "crop1.pfm", "crop2.pfm"],
            &["pixel (13, 11) of the 32x24 image is in no tile"],
        ),
        (
            &["band0.exr", "seed.exr", "band2.exr"],
            &["band0.exr and seed.exr are tiles of different renders"],
        ),
        (
            &["band0.pfm", "band1.pfm", "spp.pfm"],
            &["band0.pfm and spp.pfm are tiles of different renders"],
        ),
        (
            &["band0.exr", "band1.exr", "band1.exr", "band2.exr"],
            &["band1.exr is given twice"],
        ),
        (
            &["band0.exr", "plain.exr", "band2.exr"],
            &["plain.exr: no tile window", "beamrad:render_id"],
        ),
        (
            &["band0.pfm", "plain.pfm", "band2.pfm"],
            &[
                "plain.pfm: no tile window",
                "plain.pfm.tile.json does not exist",
            ],
        ),
        (
            &["band0.pfm", "stale.pfm", "band2.pfm"],
            &[
                "stale.pfm.tile.json",
                "32x9 window but",
                "stale.pfm is 32x8",
            ],
        ),
        (
            &["band0.pfm", "other-size.pfm", "band2.pfm"],
            &[
                "band0.pfm is a tile of a 32x24 image but",
                "other-size.pfm of a 64x24",
            ],
        ),
    ];
    for (tiles, wanted) in cases {
        let mut args = tiles.to_vec();
        args.extend(["-o", "bad.exr"]);
        let o = assemble(&args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{tiles:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.starts_with("error: "), "{err}");
        for w in *wanted {
            assert!(err.contains(w), "{tiles:?}: wanted {w:?} in {err}");
        }
        assert!(!path("bad.exr").exists());
    }
    // The output is checked before any tile is read.
    let o = assemble(&["plain.pfm", "-o", "no/such/folder/out.exr"]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("the folder no/such/folder does not exist"),
        "{err}"
    );

    // Bands that are malformed or do not fit: exit 2, one line naming --tile, no file.
    for (tile, wanted) in [
        ("3/3", "not below the number of bands 3"),
        ("0/25", "25 bands do not fit in the 24 rows"),
        ("0/0", "at least 1"),
        ("1", "expected I/N"),
        ("a/3", "expected I/N"),
        ("-1/3", "expected I/N"),
    ] {
        let o = beamrad(
            &render_args(&[&format!("--tile={tile}"), "-o", "bad.exr"])
                .iter()
                .map(String::as_str)
                .collect::<Vec<_>>(),
            dir.path(),
        );
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{tile}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.starts_with(&format!("error: --tile {tile}: ")), "{err}");
        assert!(err.contains(wanted), "{tile}: {err}");
        assert!(!path("bad.exr").exists());
    }
    let o = beamrad(
        &render_args(&["--tile", "0/3", "--crop", "0,0,4,4", "-o", "bad.exr"])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
        dir.path(),
    );
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.starts_with("error: ") && err.contains("--tile") && err.contains("--crop"),
        "{err}"
    );
    assert!(!path("bad.exr").exists());
}

/// A grid medium whose file is missing or whose voxels are negative: exit code 2, one
/// `error:` line naming the scene file, the key and the reason; `info` on the shipped plume
/// prints its grid.
#[test]
fn bad_grid_media_exit_2_and_info_prints_the_grid() {
    let dir = tempfile::tempdir().unwrap();
    let plume = std::fs::read_to_string(scenes().join("plume.toml")).unwrap();
    let missing = plume.replace("plume.vdb", "no-such.vdb");
    std::fs::write(dir.path().join("missing.toml"), missing).unwrap();
    let o = beamrad(&["info", "missing.toml"], dir.path());
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(
        err.lines().filter(|l| l.starts_with("error:")).count(),
        1,
        "{err}"
    );
    assert!(
        err.contains("missing.toml")
            && err.contains("medium.0.density.file")
            && err.contains("no-such.vdb"),
        "{err}"
    );
    let o = beamrad(
        &["info", &scenes().join("plume.toml").to_string_lossy()],
        dir.path(),
    );
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        out.contains("plume.vdb (grid \"density\"): 51 x 128 x 50 voxels (94851 non-zero"),
        "{out}"
    );
}

#[test]
fn sweep_report_only_rewrites_the_report_from_the_csv_and_names_the_cached_reference() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sw");
    let scene = scenes().join("lighthouse.toml");
    let scene = scene.to_str().unwrap();
    let o = beamrad(
        &["sweep", scene, "--out", "sw", "--report-only"],
        dir.path(),
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("has no sweep.csv"), "{}", stderr(&o));
    std::fs::create_dir_all(&out).unwrap();
    // Two configurations of an older sweep's CSV (no cpu_seconds column): it still reads.
    let header = "estimator,backend,volume_photons,k,radius,step,seed,width,height,spp,\
                  seconds_build,seconds_render,seconds_total,rmse,relmse,mae,bias,variance,\
                  bias2,rel_variance,rel_bias2,ref_relmse_noise,status";
    let rows = [
        "beam,bbh,1000,32,0,-,0,16,8,2,0.5,0.5,1.0,1e-2,2e-3,1e-2,0.01,,,,,1e-4,ok",
        "conventional,-,1000,32,0,1,0,16,8,2,0.5,9.5,10.0,1e-2,4e-3,1e-2,0.01,,,,,1e-4,ok",
    ];
    std::fs::write(
        out.join("sweep.csv"),
        format!("{header}\n{}\n", rows.join("\n")),
    )
    .unwrap();
    std::fs::write(
        out.join("reference-lighthouse-16x8-512spp-0123456789abcdef.exr"),
        b"",
    )
    .unwrap();
    let o = beamrad(
        &["sweep", scene, "--out", "sw", "--report-only", "-q"],
        dir.path(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(out.join("sweep.md")).unwrap();
    assert!(
        md.contains("Reference: `path`, 512 samples per pixel"),
        "{md}"
    );
    // The beam is 10x faster at half the error: the headline says so (wall seconds here).
    assert!(md.contains("**at least 10.0x sooner**"), "{md}");
    assert!(out.join("sweep.png").is_file());
}

/// `sweep --reference-only` renders the reference in pieces and stops; a run with more samples
/// keeps the pieces it finds and renders only the rest, and the reference is their mean
/// weighted by samples.
#[test]
fn sweep_reference_only_builds_the_reference_in_pieces_and_a_larger_one_reuses_them() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes().join("lighthouse.toml");
    let scene = scene.to_str().unwrap();
    let run = |spp: &str| {
        let o = beamrad(
            &[
                "sweep",
                scene,
                "--out",
                "sw",
                "--reference-only",
                "--reference-spp",
                spp,
            ],
            dir.path(),
        );
        assert!(o.status.success(), "{}", stderr(&o));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let files = || {
        let mut v: Vec<String> = std::fs::read_dir(dir.path().join("sw"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    };
    let out = run("2");
    assert!(
        out.contains("4 samples per pixel in two halves), its own relMSE"),
        "{out}"
    );
    let first = files();
    assert_eq!(first.len(), 3, "{first:?}");
    assert!(!first.iter().any(|f| f == "sweep.csv"), "{first:?}");
    let half0 = first
        .iter()
        .find(|f| f.ends_with(".half0.exr"))
        .unwrap()
        .clone();
    let before = std::fs::read(dir.path().join("sw").join(&half0)).unwrap();

    let out = run("6");
    assert!(out.contains("12 samples per pixel"), "{out}");
    let all = files();
    let later: Vec<&String> = all.iter().filter(|f| f.ends_with(".2+4spp.exr")).collect();
    assert_eq!(later.len(), 2, "{all:?}");
    // The first pieces were read, not rendered again.
    assert_eq!(
        std::fs::read(dir.path().join("sw").join(&half0)).unwrap(),
        before
    );
    let read = |name: &str| beamrad::image::Image::read(&dir.path().join("sw").join(name)).unwrap();
    let (a0, b0) = (
        read(&half0),
        read(later.iter().find(|f| f.contains(".half0.")).unwrap()),
    );
    let (a1, b1) = (
        read(all.iter().find(|f| f.ends_with(".half1.exr")).unwrap()),
        read(later.iter().find(|f| f.contains(".half1.")).unwrap()),
    );
    let whole = read(
        all.iter()
            .find(|f| f.contains("-12spp-") && !f.contains(".half"))
            .unwrap(),
    );
    let mut worst = 0.0f32;
    for i in 0..whole.pixels.len() {
        for c in 0..3 {
            let h0 = (2.0 * a0.pixels[i][c] as f64 + 4.0 * b0.pixels[i][c] as f64) / 6.0;
            let h1 = (2.0 * a1.pixels[i][c] as f64 + 4.0 * b1.pixels[i][c] as f64) / 6.0;
            let want = (0.5 * (h0 as f32 + h1 as f32)) as f64;
            worst =
                worst.max(((whole.pixels[i][c] as f64 - want).abs() / (want.abs() + 1e-6)) as f32);
        }
    }
    assert!(
        worst < 1e-5,
        "the reference is not the pieces' weighted mean: {worst}"
    );
    // The pieces differ: each has its own seed.
    assert_ne!(a0.pixels, b0.pixels);
    assert_ne!(a0.pixels, a1.pixels);
}

#[test]
fn sweep_refuses_a_reference_spp_it_cannot_use() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes().join("lit-plane.toml");
    let scene = scene.to_string_lossy();
    std::fs::write(dir.path().join("ref.pfm"), b"not read").unwrap();
    for (args, says) in [
        (
            &["sweep", &scene, "--reference-spp", "0"][..],
            "must be in 1..=",
        ),
        (
            &["sweep", &scene, "--reference-spp", "2000000"][..],
            "must be in 1..=",
        ),
        (
            &[
                "sweep",
                &scene,
                "--reference-spp",
                "64",
                "--reference",
                "ref.pfm",
            ][..],
            "with --reference it renders none",
        ),
        (
            &["sweep", &scene, "--reference-only", "--report-only"][..],
            "cannot be used with",
        ),
        (&["sweep", &scene, "--rescore"][..], "has no sweep.csv"),
        (
            &["sweep", &scene, "--rescore", "--reference-only"][..],
            "cannot be used with",
        ),
        (
            &[
                "sweep",
                &scene,
                "--reference-only",
                "--reference",
                "ref.pfm",
            ][..],
            "cannot be used with",
        ),
    ] {
        let o = beamrad(args, dir.path());
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(!dir.path().join("sweep-lit-plane").exists(), "{args:?}");
    }
}

/// `beamrad compare a b | head -1`: the reader closes the pipe before beamrad has written (it
/// is still loading the images), and beamrad ends quietly with success, not with
/// `println!`'s panic and backtrace (which it did).
#[test]
fn output_into_a_closed_pipe_ends_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes().join("lit-plane.toml");
    let args = [
        "render",
        scene.to_str().unwrap(),
        "--set",
        "render.width=4",
        "--set",
        "render.height=4",
        "-o",
        "a.pfm",
        "--quiet",
    ];
    let o = beamrad(&args, dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
    let mut child = Command::new(env!("CARGO_BIN_EXE_beamrad"))
        .args(["compare", "a.pfm", "a.pfm"])
        .current_dir(dir.path())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{:?}: {}", o.status, stderr(&o));
    assert!(o.stderr.is_empty(), "{}", stderr(&o));
}

/// The reproducibility guarantee of docs/determinism.md: the same scene, seed and settings
/// give the same image, bit for bit, whichever of Embree's kernels without fused multiply-adds
/// run (SSE2 on CPUs without SSE4.2, SSE4.2, the pinned AVX), here through
/// `BEAMRAD_EMBREE_CONFIG` as a user would, on the smoky box with everything that reaches
/// Embree (photon tracing through the glass sphere, the irradiance cache's pre-pass from pixel
/// centres, which meets the box's corners exactly, final gathering, next-event estimation,
/// the `path` estimator). `--stats` names the kernels. Kernels the CPU lacks are skipped.
#[test]
fn images_are_bit_identical_under_every_kernel_without_fused_multiply_adds() {
    use beamrad::embree::{Kernels, CONFIG_VAR};
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes().join("smoky-box.toml");
    let render = |estimator: &str, kernels: Option<Kernels>| {
        let name = format!("{estimator}-{}", kernels.map_or("default", Kernels::name));
        let (image, stats) = (format!("{name}.pfm"), format!("{name}.json"));
        let mut c = Command::new(env!("CARGO_BIN_EXE_beamrad"));
        c.args(["render", scene.to_str().unwrap(), "--estimator", estimator]);
        for set in [
            "render.width=40",
            "render.height=40",
            "integrator.volume_photons=6000",
            "integrator.surface_photons=3000",
            "integrator.final_gather=16",
            "integrator.path_spp=4",
        ] {
            c.args(["--set", set]);
        }
        c.args(["--quiet", "-o", &image, "--stats", &stats]);
        match kernels {
            Some(k) => c.env(CONFIG_VAR, format!("isa={k}")),
            None => c.env_remove(CONFIG_VAR),
        };
        let o = c.current_dir(dir.path()).output().unwrap();
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        let stats: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.path().join(&stats)).unwrap()).unwrap();
        let ran = stats["embree_kernels"].as_str().unwrap().to_string();
        let image = beamrad::image::Image::read(&dir.path().join(&image)).unwrap();
        let bits: Vec<[u32; 3]> = image
            .pixels
            .iter()
            .map(|p| p.to_array().map(f32::to_bits))
            .collect();
        (bits, ran)
    };
    for estimator in ["beam", "path"] {
        let (pinned, ran) = render(estimator, None);
        assert_eq!(
            ran,
            beamrad::embree::PINNED_KERNELS
                .min(Kernels::for_config(None))
                .name()
        );
        for k in Kernels::available() {
            if k.fuses_multiply_add() {
                continue;
            }
            let (image, ran) = render(estimator, Some(k));
            assert_eq!(ran, k.name());
            let differ = pinned.iter().zip(&image).filter(|(a, b)| a != b).count();
            assert_eq!(
                differ, 0,
                "{estimator}: {differ} of 1600 pixels differ under {k}"
            );
        }
    }
}

/// `render --maps` with a file it must not use: made for another scene, with other settings
/// (the message names the key), of another format version or build, truncated, damaged in a
/// section or in its header, not a maps file at all, or missing: exit 2, one `error:` line
/// saying which, no output. Other samples per pixel are not other settings.
#[test]
fn a_maps_file_for_something_else_or_damaged_is_refused_naming_why() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes().join("smoky-box.toml");
    let scene = scene.to_str().unwrap();
    let small = [
        "--set",
        "render.width=16",
        "--set",
        "render.height=12",
        "--set",
        "integrator.volume_photons=5000",
        "--set",
        "integrator.surface_photons=2000",
        "--set",
        "integrator.final_gather=4",
        "--quiet",
    ];
    let with = |head: &[&str], extra: &[&str]| -> Vec<String> {
        head.iter()
            .chain(&small)
            .chain(extra)
            .map(|s| s.to_string())
            .collect()
    };
    let run = |args: &[String]| {
        beamrad(
            &args.iter().map(String::as_str).collect::<Vec<_>>(),
            dir.path(),
        )
    };
    let o = run(&with(&["prepare", scene, "-o", "box.bpm"], &[]));
    assert!(o.status.success(), "{}", stderr(&o));
    let good = std::fs::read(dir.path().join("box.bpm")).unwrap();
    let o = run(&with(
        &["render", scene, "--maps", "box.bpm", "-o", "ok.pfm"],
        &["--spp", "3"],
    ));
    assert!(o.status.success(), "other spp is fine: {}", stderr(&o));

    let variant = |name: &str, bytes: Vec<u8>| {
        std::fs::write(dir.path().join(name), bytes).unwrap();
        name.to_string()
    };
    let patched = |at: usize, with: &[u8]| {
        let mut b = good.clone();
        b[at..at + with.len()].copy_from_slice(with);
        b
    };
    let last = good.len() - 1;
    let cases: Vec<(String, Vec<&str>, &str)> = vec![
        (
            "box.bpm".into(),
            vec!["--set", "medium.0.g=0.5"],
            "made for another scene",
        ),
        (
            "box.bpm".into(),
            vec!["--set", "integrator.volume_photons=6000"],
            "integrator.volume_photons = 5000 (this render: 6000)",
        ),
        ("box.bpm".into(), vec!["--seed", "3"], "render.seed"),
        (
            variant("v.bpm", patched(8, &[9, 0, 0, 0])),
            vec![],
            "format version 9",
        ),
        (
            variant("b.bpm", patched(16, b"0.0.0-other\0\0\0\0\0")),
            vec![],
            "made by beamrad 0.0.0-other",
        ),
        (
            variant("t.bpm", good[..good.len() / 2].to_vec()),
            vec![],
            "truncated",
        ),
        (
            variant("s.bpm", patched(last, &[good[last] ^ 1])),
            vec![],
            "fail their checksum",
        ),
        (
            variant("h.bpm", patched(64 + 8, &[0x7f])),
            vec![],
            "header fails its checksum",
        ),
        (
            variant("n.bpm", b"P6 not a maps file".to_vec()),
            vec![],
            "not a beamrad maps file",
        ),
        ("missing.bpm".into(), vec![], "no such file"),
    ];
    for (file, extra, want) in cases {
        let o = run(&with(
            &["render", scene, "--maps", &file, "-o", "bad.pfm"],
            &extra,
        ));
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{file} {extra:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.starts_with("error: ") && err.contains(&file), "{err}");
        assert!(
            err.contains(want),
            "{file} {extra:?}: wanted {want:?} in {err}"
        );
        assert!(!dir.path().join("bad.pfm").exists());
    }
}

/// `farm slurm` without a cluster: the dry run prints the three sbatch commands chained by
/// their ids; a fake `sbatch` and `scontrol` on PATH take the real submission and `--wait`;
/// bad input, a missing sbatch and a refused job exit 2 with one error line.
#[test]
fn farm_slurm_dry_run_prints_the_job_chain_and_a_fake_sbatch_takes_the_jobs() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes().join("smoky-box.toml");
    let scene = scene.to_str().unwrap();
    let out = dir.path().join("my box.exr");
    let out = out.to_str().unwrap();
    let farm = |extra: &[&str], path: &str| {
        let mut args = vec!["farm", "slurm", scene, "--set", "render.height=48"];
        args.extend(["--tiles", "4", "-o", out]);
        args.extend(extra);
        Command::new(env!("CARGO_BIN_EXE_beamrad"))
            .args(&args)
            .current_dir(dir.path())
            .env("PATH", path)
            .output()
            .unwrap()
    };
    let path = std::env::var("PATH").unwrap_or_default();
    let o = farm(&["--partition", "p1", "--dry-run"], &path);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    for part in [
        "prepare=$(sbatch --parsable --job-name=beamrad-prepare-smoky-box",
        "array=$(sbatch --parsable",
        "--array=0-3 --dependency=afterok:$prepare --kill-on-invalid-dep=yes",
        "--dependency=afterany:$array",
        "render.sh')",
        "assemble.sh' $array",
        "-p p1",
    ] {
        assert!(text.contains(part), "{part}: {text}");
    }
    let work = dir.path().join("my box-farm");
    for script in ["prepare.sh", "render.sh", "assemble.sh"] {
        assert!(work.join(script).is_file(), "{script}");
    }

    let one_error = |o: &Output, what: &str| {
        let err = stderr(o);
        assert_eq!(o.status.code(), Some(2), "{what}: {err}");
        assert_eq!(err.lines().count(), 1, "{what}: {err}");
        assert!(err.starts_with("error: ") && err.contains(what), "{err}");
    };
    one_error(
        &farm(&["--set", "render.height=3"], &path),
        "--tiles 4: must be in 1..=3",
    );
    one_error(&farm(&["--time", "soon"], &path), "--time");
    one_error(&farm(&["--set", "render.widht=3"], &path), "widht");
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    one_error(&farm(&[], empty.to_str().unwrap()), "sbatch: not found");

    // sbatch answers ids 101, 102, 103 (as a federation does, `ID;CLUSTER`) and logs its
    // arguments; scontrol says every job completed.
    let bin = dir.path().join("bin");
    std::fs::create_dir(&bin).unwrap();
    let log = dir.path().join("sbatch.log");
    let fake = |name: &str, body: &str| {
        use std::os::unix::fs::PermissionsExt;
        let p = bin.join(name);
        std::fs::write(&p, format!("#!/bin/sh\n{body}\n")).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
    };
    fake(
        "sbatch",
        &format!(
            "[ -n \"$FAIL\" ] && {{ echo 'sbatch: error: Batch job submission failed: Invalid \
             partition name specified' >&2; exit 1; }}\necho \"$*\" >> '{log}'\n\
             echo \"$((100 + $(wc -l < '{log}')));cluster\"",
            log = log.display()
        ),
    );
    fake(
        "scontrol",
        "echo \"JobId=$4 JobName=x JobState=COMPLETED Reason=None ExitCode=0:0\"",
    );
    let path = format!("{}:{path}", bin.display());
    let o = farm(&["--wait", "--retries", "1"], &path);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    for part in [
        "prepare   job 101: log ",
        "render    job 102: 4 tasks 102_0..102_3",
        "assemble  job 103: log ",
        "assembled ",
    ] {
        assert!(text.contains(part), "{part}: {text}");
    }
    let calls = std::fs::read_to_string(&log).unwrap();
    let calls: Vec<&str> = calls.lines().collect();
    assert_eq!(calls.len(), 3, "{calls:?}");
    assert!(
        calls[1].contains("--array=0-3 --dependency=afterok:101"),
        "{}",
        calls[1]
    );
    assert!(
        calls[2].contains("--dependency=afterany:102"),
        "{}",
        calls[2]
    );
    assert!(calls[2].ends_with("assemble.sh 102"), "{}", calls[2]);
    assert!(std::fs::read_to_string(work.join("render.sh"))
        .unwrap()
        .contains("retries=1\n"));

    let o = Command::new(env!("CARGO_BIN_EXE_beamrad"))
        .args(["farm", "slurm", scene, "--tiles", "2", "-o", out])
        .env("PATH", &path)
        .env("FAIL", "1")
        .output()
        .unwrap();
    one_error(&o, "Invalid partition name specified");
}

/// Progressive passes: `--passes`, `--time` and `--target-error` stop where they say (in the
/// stats), a one-pass render is the plain render, the image after N passes does not depend on
/// the thread count or a crop, a checkpointed render resumed to N passes is the render of N
/// passes bit for bit, and every misuse exits 2 with one line and no output.
#[test]
fn progressive_budgets_stop_where_they_say_and_a_resumed_render_is_the_uninterrupted_one() {
    use beamrad::image::Image;
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes().join("smoky-box.toml");
    let scene = scene.to_str().unwrap();
    let run = |extra: &[&str]| -> Output {
        let mut a = vec![
            "render",
            scene,
            "--set",
            "render.width=24",
            "--set",
            "render.height=20",
            "--spp",
            "2",
            "--set",
            "integrator.volume_photons=8000",
            "--set",
            "integrator.surface_photons=3000",
            "--set",
            "integrator.final_gather=8",
            "--quiet",
        ];
        a.extend_from_slice(extra);
        beamrad(&a, dir.path())
    };
    let ok = |extra: &[&str]| {
        let o = run(extra);
        assert!(o.status.success(), "{extra:?}: {}", stderr(&o));
    };
    let read = |name: &str| Image::read(&dir.path().join(name)).unwrap();
    let stats = |name: &str| read_json(&dir.path().join(name));

    ok(&["-o", "plain.pfm"]);
    ok(&["--passes", "1", "-o", "one.pfm"]);
    assert_eq!(bits(&read("one.pfm")), bits(&read("plain.pfm")));

    ok(&[
        "--passes",
        "3",
        "--threads",
        "2",
        "-o",
        "three.pfm",
        "--stats",
        "three.json",
    ]);
    let s = stats("three.json");
    let p = &s["progressive"];
    assert_eq!(p["passes"], 3);
    assert_eq!(p["stop"], "passes");
    let per_pass = p["per_pass"].as_array().unwrap();
    assert_eq!(per_pass.len(), 3);
    let scales: Vec<f64> = per_pass
        .iter()
        .map(|x| x["radius_scale"].as_f64().unwrap())
        .collect();
    // r^2 by (1 + 2/3) / 2, then by (2 + 2/3) / 3.
    let expect = [
        1.0,
        (5.0f64 / 6.0).sqrt(),
        (5.0f64 / 6.0 * 8.0 / 9.0).sqrt(),
    ];
    for (s, e) in scales.iter().zip(expect) {
        assert!((s - e).abs() < 1e-6, "{scales:?}");
    }
    assert!(p["error_estimate"].as_f64().unwrap() > 0.0);
    // Every pass traced its own photons: three maps' worth of paths.
    assert!(s["maps"]["volume"]["paths_emitted"].as_u64().unwrap() >= 3 * 8000 / 8);

    let three = read("three.pfm");
    assert_ne!(bits(&three), bits(&read("one.pfm")));
    ok(&["--passes", "3", "--threads", "1", "-o", "three-1t.pfm"]);
    assert_eq!(bits(&read("three-1t.pfm")), bits(&three));
    ok(&[
        "--passes",
        "3",
        "--crop",
        "5,4,17,15",
        "-o",
        "three-crop.pfm",
    ]);
    let crop = read("three-crop.pfm");
    for j in 0..11 {
        for i in 0..12 {
            let full = three.pixels[(j + 4) * 24 + i + 5];
            let c = crop.pixels[j * 12 + i];
            assert_eq!(
                c.to_array().map(f32::to_bits),
                full.to_array().map(f32::to_bits)
            );
        }
    }

    // A time budget shorter than a pass: one pass. An error target any image meets: the first
    // pass with an estimate (two passes).
    ok(&["--time", "1ms", "-o", "t.pfm", "--stats", "t.json"]);
    assert_eq!(stats("t.json")["progressive"]["passes"], 1);
    assert_eq!(stats("t.json")["progressive"]["stop"], "time");
    ok(&["--target-error", "1e9", "-o", "e.pfm", "--stats", "e.json"]);
    assert_eq!(stats("e.json")["progressive"]["passes"], 2);
    assert_eq!(stats("e.json")["progressive"]["stop"], "target_error");

    // Two passes saved, resumed to three: the three-pass render bit for bit.
    ok(&["--passes", "2", "--checkpoint", "run.ckpt", "-o", "two.pfm"]);
    ok(&[
        "--passes",
        "3",
        "--checkpoint",
        "run.ckpt",
        "--resume",
        "-o",
        "resumed.pfm",
        "--stats",
        "r.json",
    ]);
    assert_eq!(bits(&read("resumed.pfm")), bits(&three));
    let r = stats("r.json");
    assert_eq!(r["progressive"]["per_pass"].as_array().unwrap().len(), 1);
    assert!(r["progressive"]["seconds_before_resume"].as_f64().unwrap() > 0.0);
    // Resumed past its budget: the checkpoint's image, no pass rendered.
    ok(&[
        "--passes",
        "3",
        "--checkpoint",
        "run.ckpt",
        "--resume",
        "-o",
        "again.pfm",
    ]);
    assert_eq!(bits(&read("again.pfm")), bits(&three));

    let refused = |extra: &[&str], needle: &str| {
        let o = run(extra);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{extra:?}: {err}");
        assert!(err.contains(needle), "{extra:?}: {err}");
        assert!(!dir.path().join("bad.pfm").exists(), "{extra:?}");
    };
    refused(
        &["--passes", "4", "--checkpoint", "run.ckpt", "-o", "bad.pfm"],
        "add --resume",
    );
    refused(
        &[
            "--passes",
            "4",
            "--checkpoint",
            "run.ckpt",
            "--resume",
            "--set",
            "integrator.k=7",
            "-o",
            "bad.pfm",
        ],
        "integrator.k = 7 (checkpoint: 32)",
    );
    refused(
        &[
            "--passes",
            "4",
            "--checkpoint",
            "run.ckpt",
            "--resume",
            "--crop",
            "0,0,4,4",
            "-o",
            "bad.pfm",
        ],
        "holds the pixels",
    );
    refused(
        &[
            "--passes",
            "4",
            "--checkpoint",
            "none.ckpt",
            "--resume",
            "-o",
            "bad.pfm",
        ],
        "no such checkpoint",
    );
    std::fs::write(
        dir.path().join("junk.ckpt"),
        b"BEAMRADS and then nothing useful",
    )
    .unwrap();
    refused(
        &[
            "--passes",
            "4",
            "--checkpoint",
            "junk.ckpt",
            "--resume",
            "-o",
            "bad.pfm",
        ],
        "damaged",
    );
    refused(
        &["--checkpoint", "x.ckpt", "-o", "bad.pfm"],
        "--checkpoint saves a progressive",
    );
    // Refused by the flags' parser (its message, then a line pointing to --help).
    for (extra, needle) in [
        (&["--resume", "--passes", "2"][..], "--checkpoint"),
        (&["--passes", "0"][..], "--passes"),
        (&["--time=-3s"][..], "expected a positive duration"),
        (&["--time", "soon"][..], "expected a positive duration"),
        (&["--target-error", "nan"][..], "expected a positive relMSE"),
    ] {
        let o = run(&[extra, &["-o", "bad.pfm"][..]].concat());
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert!(
            err.starts_with("error: ") && err.contains(needle),
            "{extra:?}: {err}"
        );
        assert!(!dir.path().join("bad.pfm").exists(), "{extra:?}");
    }
    refused(
        &[
            "--passes",
            "2",
            "--estimator",
            "conventional",
            "-o",
            "bad.pfm",
        ],
        "conventional",
    );
    refused(
        &["--passes", "2", "--maps", "run.ckpt", "-o", "bad.pfm"],
        "--maps",
    );
}

/// Ctrl-C during a progressive render writes the image of the passes completed (exit 130),
/// and the checkpoint it saves resumes.
#[test]
fn an_interrupted_progressive_render_writes_the_passes_completed_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scenes().join("single-scatter.toml");
    let args = [
        "render",
        scene.to_str().unwrap(),
        "--set",
        "integrator.volume_photons=20000",
        "--set",
        "render.width=16",
        "--set",
        "render.height=16",
        "--quiet",
        "--passes",
        "100000",
        "--checkpoint",
        "run.ckpt",
        "-o",
        "out.pfm",
    ];
    let child = Command::new(env!("CARGO_BIN_EXE_beamrad"))
        .args(args)
        .current_dir(dir.path())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Passes of this size take a few hundredths of a second: several are done by then.
    std::thread::sleep(std::time::Duration::from_millis(2500));
    interrupt(child.id()).unwrap();
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(130), "{err}");
    assert!(err.contains("pass(es) completed"), "{err}");
    assert!(err.contains("--resume"), "{err}");
    let image = beamrad::image::Image::read(&dir.path().join("out.pfm")).unwrap();
    assert!(image.pixels.iter().all(|p| p.is_finite()));
    assert!(image.pixels.iter().any(|p| p.max_element() > 0.0));
    let mut more: Vec<&str> = args.to_vec();
    let n = more.iter().position(|a| *a == "100000").unwrap();
    more[n] = "1";
    more.push("--resume");
    more.extend(["--stats", "s.json"]);
    let o = beamrad(&more, dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
    let s = read_json(&dir.path().join("s.json"));
    assert!(s["progressive"]["passes"].as_u64().unwrap() >= 1, "{s}");
    assert_eq!(s["progressive"]["per_pass"].as_array().unwrap().len(), 0);
}

/// SIGINT to `pid` through `kill(1)` (the test crate has no signal API of its own).
fn interrupt(pid: u32) -> std::io::Result<std::process::ExitStatus> {
    Command::new("kill")
        .args(["-INT", &pid.to_string()])
        .status()
}
