//! The C API (`ffi/include/beamrad.h`, `src/capi/`): the header compiles as C99 and C++17 and
//! matches the library's exports and layouts; the C++ pipeline example, linked shared and
//! static, prints the numbers the Rust API gives on the same scene and rays; and misuse (NULL
//! handles, zero and wrong sizes, NaN rays, bad enums, wrong order, panics) returns errors.
//!
//! The misuse tests call the exported functions directly through the rlib: they are the same
//! symbols a C host calls, and each call is `unsafe` only because it takes raw pointers.

use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::ptr::{null, null_mut};
use std::sync::OnceLock;

use beamrad::capi::prepared::{self, PreparedHandle, RayC};
use beamrad::capi::scene::{self, IntegratorSettingsC, RenderSettingsC, SceneHandle};
use beamrad::capi::{self as c, ErrorCode};
use beamrad::estimate::Counters;
use beamrad::math::{Aabb, Ray, Vec3};
use beamrad::render::{Prepared, RenderOptions};
use beamrad::scene::{
    CameraDesc, Geometry, IntegratorSettings, LightDesc, MaterialDesc, MaterialKind, MediumDesc,
    RenderSettings, Scene, ShapeDesc,
};

const MANIFEST: &str = env!("CARGO_MANIFEST_DIR");

fn header_dir() -> PathBuf {
    Path::new(MANIFEST).join("ffi/include")
}

/// The directory holding libbeamrad.so and libbeamrad.a built from this source. `cargo test`
/// builds the library's cdylib and staticlib next to the test binary, in
/// `target/<profile>/deps/`, with the test binary's own profile (it does not copy them up to
/// `target/<profile>/`, as `cargo build` does); failing that, `target/<profile>/`; failing
/// that, `cargo build --lib` makes them.
fn lib_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let exe = std::env::current_exe().expect("test binary path");
        let deps = exe.parent().expect("target/<profile>/deps").to_path_buf();
        let has_libs =
            |d: &Path| d.join("libbeamrad.so").is_file() && d.join("libbeamrad.a").is_file();
        if has_libs(&deps) {
            return deps;
        }
        let profile_dir = deps.parent().expect("target/<profile>").to_path_buf();
        if !has_libs(&profile_dir) {
            let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
            let status = Command::new(cargo)
                .args(["build", "--lib"])
                .current_dir(MANIFEST)
                .status()
                .expect("run cargo build --lib");
            assert!(status.success(), "cargo build --lib failed");
        }
        profile_dir
    })
}

/// A fresh scratch directory under the target directory.
fn scratch(name: &str) -> PathBuf {
    let dir = lib_dir().join("capi-tests").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A command running `exe`, a program built by [`compile`], that loads the libbeamrad.so it
/// was linked with: cargo's LD_LIBRARY_PATH for test binaries also names `target/<profile>/`,
/// where an older `cargo build` may have left another libbeamrad.so, and it takes precedence
/// over the program's RUNPATH.
fn linked(exe: &Path) -> Command {
    let mut cmd = Command::new(exe);
    cmd.env("LD_LIBRARY_PATH", lib_dir());
    cmd
}

/// Runs a compiler or program, panicking with its output when it fails.
fn run(cmd: &mut Command) -> String {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{cmd:?} failed:\n{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    text
}

const STATIC_LIBS: &[&str] = &[
    "-lembree3",
    "-lOpenImageIO",
    "-lOpenImageIO_Util",
    "-lopenvdb",
    "-ltbb",
    "-lImath-3_1",
    "-lstdc++",
    "-lpthread",
    "-ldl",
    "-lm",
];

/// Compiles `source` (C if it ends in `.c`, else C++17) against the header and links the
/// shared or the static library.
fn compile(source: &Path, exe: &Path, shared: bool) {
    let is_c = source.extension().is_some_and(|e| e == "c");
    let mut cmd = Command::new(if is_c { "cc" } else { "c++" });
    cmd.arg(if is_c { "-std=c99" } else { "-std=c++17" })
        .args(["-Wall", "-Wextra", "-Werror", "-pedantic", "-O1", "-I"])
        .arg(header_dir())
        .arg(source)
        .arg("-o")
        .arg(exe);
    if shared {
        cmd.arg(format!("-L{}", lib_dir().display()))
            .arg("-lbeamrad")
            .arg(format!("-Wl,-rpath,{}", lib_dir().display()));
    } else {
        cmd.arg(lib_dir().join("libbeamrad.a")).args(STATIC_LIBS);
    }
    run(&mut cmd);
}

#[test]
fn header_compiles_as_c99_and_cpp17_with_warnings_as_errors() {
    let dir = scratch("header");
    let src = dir.join("only_header.c");
    std::fs::write(&src, "#include <beamrad.h>\nint main(void) { return 0; }\n").unwrap();
    for (compiler, lang) in [("cc", "-std=c99"), ("c++", "-std=c++17")] {
        let mut cmd = Command::new(compiler);
        if compiler == "c++" {
            cmd.args(["-x", "c++"]);
        }
        run(cmd
            .args([
                lang,
                "-Wall",
                "-Wextra",
                "-Werror",
                "-pedantic",
                "-fsyntax-only",
                "-I",
            ])
            .arg(header_dir())
            .arg(&src));
    }
}

/// The names of the functions the header declares (`beamrad_xxx(`).
fn declared_functions() -> Vec<String> {
    let header = std::fs::read_to_string(header_dir().join("beamrad.h")).unwrap();
    let mut names: Vec<String> = header
        .match_indices("beamrad_")
        .filter_map(|(i, _)| {
            let rest = &header[i..];
            let end = rest.find(|ch: char| !(ch.is_ascii_alphanumeric() || ch == '_'))?;
            rest[end..]
                .starts_with('(')
                .then(|| rest[..end].to_string())
        })
        .collect();
    names.sort();
    names.dedup();
    names
}

#[test]
fn every_declared_function_is_exported_by_the_shared_library() {
    let declared = declared_functions();
    assert!(
        declared.len() >= 25,
        "parsed too few declarations: {declared:?}"
    );
    let nm = run(Command::new("nm")
        .args(["-D", "--defined-only"])
        .arg(lib_dir().join("libbeamrad.so")));
    let exported: Vec<&str> = nm
        .lines()
        .filter_map(|l| l.split_whitespace().nth(2))
        .collect();
    let missing: Vec<&String> = declared
        .iter()
        .filter(|d| !exported.contains(&d.as_str()))
        .collect();
    assert!(missing.is_empty(), "declared but not exported: {missing:?}");
}

#[test]
fn struct_layouts_and_version_agree_between_header_and_library() {
    let dir = scratch("layout");
    let src = dir.join("layout.c");
    std::fs::write(
        &src,
        r#"#include <beamrad.h>
#include <stdio.h>
#define OFF(T, f) printf(#T "." #f " %zu\n", offsetof(T, f))
int main(void) {
  uint32_t major, minor, patch;
  if (beamrad_version(&major, &minor, &patch) != BEAMRAD_OK) return 1;
  printf("version %u.%u.%u header %d.%d.%d\n", (unsigned)major, (unsigned)minor,
         (unsigned)patch, BEAMRAD_VERSION_MAJOR, BEAMRAD_VERSION_MINOR, BEAMRAD_VERSION_PATCH);
  printf("sizeof ray %zu render %zu integrator %zu enum %zu\n", sizeof(beamrad_ray),
         sizeof(beamrad_render_settings), sizeof(beamrad_integrator_settings),
         sizeof(beamrad_error));
  OFF(beamrad_ray, tmax);
  OFF(beamrad_render_settings, seed);
  OFF(beamrad_integrator_settings, volume_photons);
  OFF(beamrad_integrator_settings, k);
  OFF(beamrad_integrator_settings, step);
  return 0;
}
"#,
    )
    .unwrap();
    let exe = dir.join("layout");
    compile(&src, &exe, true);
    let out = run(&mut linked(&exe));
    let v = env!("CARGO_PKG_VERSION");
    use std::mem::{offset_of, size_of};
    let expected = format!(
        "version {v} header {v}\nsizeof ray {} render {} integrator {} enum {}\n\
         beamrad_ray.tmax {}\nbeamrad_render_settings.seed {}\n\
         beamrad_integrator_settings.volume_photons {}\nbeamrad_integrator_settings.k {}\n\
         beamrad_integrator_settings.step {}\n",
        size_of::<RayC>(),
        size_of::<RenderSettingsC>(),
        size_of::<IntegratorSettingsC>(),
        size_of::<ErrorCode>(),
        offset_of!(RayC, tmax),
        offset_of!(RenderSettingsC, seed),
        offset_of!(IntegratorSettingsC, volume_photons),
        offset_of!(IntegratorSettingsC, k),
        offset_of!(IntegratorSettingsC, step),
    );
    assert_eq!(out, expected);
}

/// The scene of `ffi/examples/pipeline.cpp`, built with the Rust API.
fn pipeline_scene() -> Scene {
    let v = Vec3::new;
    Scene {
        source: PathBuf::new(),
        render: RenderSettings {
            width: 32,
            height: 32,
            spp: 4,
            seed: 7,
            max_depth: 8,
        },
        camera: CameraDesc {
            from: v(0.0, 1.0, -5.0),
            to: v(0.0, 1.0, 0.0),
            up: Vec3::Y,
            fov_deg: 40.0,
        },
        integrator: IntegratorSettings {
            volume_photons: 20000,
            surface_photons: 5000,
            k: 20,
            ..IntegratorSettings::default()
        },
        media: vec![MediumDesc {
            name: "smoke".into(),
            sigma_a: Vec3::splat(0.05),
            sigma_s: v(0.6, 0.5, 0.4),
            g: 0.3,
            bounds: Some(Aabb::new(v(-1.0, 0.0, -1.0), v(1.0, 2.0, 1.0))),
            density: None,
            albedo: None,
            interior_of: None,
        }],
        global_medium: None,
        materials: vec![MaterialDesc {
            name: "floor".into(),
            kind: MaterialKind::Diffuse {
                reflectance: Vec3::splat(0.7).into(),
            },
        }],
        shapes: vec![ShapeDesc {
            geometry: Geometry::Mesh {
                positions: vec![
                    v(-3.0, 0.0, -3.0),
                    v(-3.0, 0.0, 3.0),
                    v(3.0, 0.0, 3.0),
                    v(3.0, 0.0, -3.0),
                ],
                indices: vec![[0, 1, 2], [0, 2, 3]],
                normals: Vec::new(),
                uvs: Vec::new(),
                file: PathBuf::new(),
            },
            material: Some(0),
            emission: Vec3::ZERO,
            interior: None,
            exterior: None,
        }],
        lights: vec![LightDesc::Spot {
            position: v(0.0, 2.5, 0.0),
            to: Vec3::ZERO,
            intensity: Vec3::splat(8.0),
            cone_deg: 35.0,
            falloff_start_deg: 25.0,
        }],
    }
}

/// What the example printed: its rays with their beam radiance, and the image mean.
#[derive(Debug, PartialEq)]
struct PipelineOutput {
    rays: Vec<([f32; 8], [f32; 3])>,
    image_mean: [f64; 3],
    beam_vs_render: f64,
    tiles_match: bool,
}

fn parse_pipeline(text: &str) -> PipelineOutput {
    let mut out = PipelineOutput {
        rays: Vec::new(),
        image_mean: [0.0; 3],
        beam_vs_render: 0.0,
        tiles_match: false,
    };
    for line in text.lines() {
        let words: Vec<&str> = line.split_whitespace().collect();
        let f = |i: usize| words[i].parse::<f32>().unwrap();
        match words.first() {
            Some(&"ray") => {
                assert_eq!(words[9], "beam", "{line}");
                out.rays.push((
                    std::array::from_fn(|i| f(1 + i)),
                    std::array::from_fn(|i| f(10 + i)),
                ));
            }
            Some(&"image_mean") => {
                out.image_mean = std::array::from_fn(|i| words[1 + i].parse().unwrap());
            }
            Some(&"beam_vs_render") => out.beam_vs_render = words[1].parse().unwrap(),
            Some(&"tiles_match") => out.tiles_match = words[1] == "1",
            _ => panic!("unexpected line: {line}"),
        }
    }
    out
}

#[test]
fn pipeline_example_linked_shared_and_static_matches_the_rust_api() {
    let dir = scratch("pipeline");
    let source = Path::new(MANIFEST).join("ffi/examples/pipeline.cpp");
    let mut outputs = Vec::new();
    for shared in [true, false] {
        let exe = dir.join(if shared {
            "pipeline_shared"
        } else {
            "pipeline_static"
        });
        compile(&source, &exe, shared);
        let image = dir.join(format!("pipeline_{shared}.pfm"));
        let text = run(linked(&exe).arg(&image));
        outputs.push((parse_pipeline(&text), image));
    }
    let (shared, image_path) = &outputs[0];
    assert_eq!(shared, &outputs[1].0, "shared and static builds disagree");
    assert_eq!(shared.rays.len(), 12);
    assert!(
        shared.tiles_match,
        "the example's two tiles differ from its render"
    );

    let prepared = Prepared::new(pipeline_scene(), &RenderOptions::default()).unwrap();
    for (ray, beam) in &shared.rays {
        // The header's ray contract: any direction length, t in units of |dir|; the library
        // wants a unit direction, so the C API divides by |dir| and scales t by it.
        let dir = Vec3::new(ray[3], ray[4], ray[5]);
        let len = dir.length();
        let r = Ray::new(Vec3::new(ray[0], ray[1], ray[2]), dir / len);
        let expected = prepared
            .beam_radiance(&r, ray[6] * len, ray[7] * len, &mut Counters::default())
            .unwrap();
        // %.9g round-trips f32 exactly and both sides are deterministic: equal, not close.
        assert_eq!(Vec3::from_array(*beam), expected, "ray {ray:?}");
    }
    let image = prepared.render(&RenderOptions::default()).unwrap().image;
    let n = image.pixels.len() as f64;
    let mut mean = [0.0f64; 3];
    for p in &image.pixels {
        for c in 0..3 {
            mean[c] += p[c] as f64;
        }
    }
    assert_eq!(shared.image_mean, mean.map(|m| m / n));
    // The written file holds the rendered pixels.
    let written = beamrad::image::Image::read(image_path).unwrap();
    assert_eq!(written.pixels, image.pixels);
    // The example's own comparison: beam radiance along pixel-centre rays against the rendered
    // pixels (box-filtered, 4 samples) of smoke-only pixels. Not equal, but the same quantity.
    assert!(
        (0.8..1.25).contains(&shared.beam_vs_render),
        "beam/render = {}",
        shared.beam_vs_render
    );
}

// ------------------------------------------------------------------------------------------
// The host's own process: `tests/capi_host.c`, linked to the shared library, run as a child so
// that its exit status and its stdout and stderr are what a host sees.

/// `tests/capi_host.c`, compiled once.
fn capi_host() -> &'static Path {
    static EXE: OnceLock<PathBuf> = OnceLock::new();
    EXE.get_or_init(|| {
        let dir = scratch("host");
        let exe = dir.join("capi_host");
        compile(&Path::new(MANIFEST).join("tests/capi_host.c"), &exe, true);
        exe
    })
}

/// Runs `capi_host ARGS` under `ulimit -v KIB` (the child alone is limited), with `env` set.
fn host_under_ulimit_v(kib: u64, args: &[&str], env: &[(&str, &str)]) -> std::process::Output {
    let mut cmd = Command::new("sh");
    cmd.arg("-c")
        .arg(format!("ulimit -v {kib} && exec \"$0\" \"$@\""))
        .arg(capi_host())
        .args(args)
        .env("LD_LIBRARY_PATH", lib_dir());
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("run capi_host")
}

/// The host survived (exit 0, nothing on stderr); its one stdout line.
#[track_caller]
fn host_line(o: &std::process::Output) -> String {
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    assert!(
        o.status.success(),
        "the host died: {:?}\nstdout: {out}\nstderr: {err}",
        o.status
    );
    assert_eq!(err, "", "the library wrote to the host's stderr");
    assert_eq!(out.lines().count(), 1, "{out}");
    out.trim_end().to_string()
}

#[test]
fn out_of_memory_under_an_address_space_limit_is_an_error_code_not_an_abort() {
    // The issue-19 host: 20M volume photons (about 2.4 GiB planned) under `ulimit -v 1100000`
    // (1.05 GiB, of which the libraries, Embree and the threads take about 0.45: OpenImageIO
    // is loaded only when an image goes through it). It used to die of SIGABRT at the
    // tracer's buffer (0.75 GiB, more than is left). Refused by the estimate, and with the
    // refusal switched off, by the first allocation that fails.
    let scene = format!("{MANIFEST}/scenes/smoky-box.toml");
    let args = [
        "prepare",
        scene.as_str(),
        "integrator.volume_photons",
        "20000000",
    ];
    let refused = host_line(&host_under_ulimit_v(1_100_000, &args, &[]));
    assert!(refused.starts_with("prepare 6 "), "{refused}");
    assert!(
        refused.contains("needs about 2.4 GiB") && refused.contains("RLIMIT_AS"),
        "{refused}"
    );
    let failed = host_line(&host_under_ulimit_v(
        1_100_000,
        &args,
        &[(beamrad::plan::MEMORY_LIMIT_VAR, "off")],
    ));
    assert!(failed.starts_with("prepare 6 "), "{failed}");
    // 20M + max_depth photons of 40 bytes: the tracer's buffer, allocated before any path.
    let photon = std::mem::size_of::<beamrad::photon::map::Photon>();
    assert_eq!(photon, 40);
    let bytes = (20_000_000 + 8) * photon; // max_depth = 8 in smoky-box.toml
    assert!(
        failed.contains(&format!("cannot allocate {bytes} bytes"))
            && failed.contains("needs about 2.4 GiB"),
        "{failed}"
    );
}

#[test]
fn a_panic_prints_nothing_in_the_host_and_comes_back_as_internal_with_its_location() {
    // A panic on a library worker thread, under RUST_BACKTRACE=full: Rust's default hook
    // would print "thread ... panicked" and a backtrace on the host's stderr.
    let run = |args: &[&str]| {
        let o = linked(capi_host())
            .args(args)
            .env("RUST_BACKTRACE", "full")
            .output()
            .expect("run capi_host");
        let (out, err) = (
            String::from_utf8_lossy(&o.stdout).into_owned(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        );
        assert!(
            o.status.success(),
            "the host died: {:?}\n{out}\n{err}",
            o.status
        );
        assert_eq!(err, "", "the library wrote to the host's stderr");
        out
    };
    let out = run(&["panic"]);
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 2, "{out}");
    assert!(lines[0].starts_with("panic 9 internal error"), "{out}");
    assert!(lines[0].contains("deliberate panic"), "{out}");
    // The location of the panic, found although it happened on another thread.
    assert!(lines[0].contains("(at src/capi/mod.rs:"), "{out}");
    assert_eq!(lines[1], "version 0 ");
    // With a log callback, the same message, the thread and the backtrace go to it.
    let out = run(&["panic", "log"]);
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 3, "{out}");
    assert!(lines[0].starts_with("log 0 internal error"), "{out}");
    assert!(lines[0].contains("on thread 'beamrad-worker-0'"), "{out}");
    assert!(
        lines[0].contains("deliberate panic") && lines[0].contains("stack backtrace:"),
        "{out}"
    );
    assert!(lines[1].starts_with("panic 9 internal error"), "{out}");
    assert_eq!(lines[2], "version 0 ");
}

#[test]
fn tiles_from_four_host_processes_assemble_into_the_full_render() {
    // A first process prepares the scene and writes its maps file; four load the scene and
    // the maps file and render one tile each, a fifth traces its own maps and renders the
    // whole image. Uneven tiles, so no row or column split is special.
    let dir = scratch("tiles");
    let maps = dir.join("maps.bpm");
    let scene = format!("{MANIFEST}/scenes/smoky-box.toml");
    let overrides = [
        "render.width",
        "40",
        "render.height",
        "30",
        "render.spp",
        "2",
        "integrator.volume_photons",
        "20000",
        "integrator.surface_photons",
        "5000",
    ];
    let tiles = [
        (0, 0, 17, 11),
        (17, 0, 40, 11),
        (0, 11, 17, 30),
        (17, 11, 40, 30),
    ];
    let windows: Vec<String> = std::iter::once("full".to_string())
        .chain(
            tiles
                .iter()
                .map(|t| format!("{},{},{},{}", t.0, t.1, t.2, t.3)),
        )
        .collect();
    let o = linked(capi_host())
        .env("CAPI_HOST_MAPS", &maps)
        .arg("prepare")
        .arg(&scene)
        .args(overrides)
        .output()
        .unwrap();
    assert_eq!(host_line(&o), "prepare 0", "{}", host_line(&o));
    let children: Vec<_> = windows
        .iter()
        .enumerate()
        .map(|(i, window)| {
            let out = dir.join(format!("{i}.pfm"));
            let mut host = linked(capi_host());
            if i > 0 {
                host.env("CAPI_HOST_MAPS", &maps);
            }
            let child = host
                .arg("render")
                .arg(&out)
                .arg(window)
                .arg(&scene)
                .args(overrides)
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .expect("start capi_host");
            (child, out)
        })
        .collect();
    let images: Vec<beamrad::image::Image> = children
        .into_iter()
        .map(|(child, out)| {
            let line = host_line(&child.wait_with_output().unwrap());
            assert_eq!(line, "render 0", "{line}");
            beamrad::image::Image::read(&out).unwrap()
        })
        .collect();
    let full = &images[0];
    assert_eq!((full.width, full.height), (40, 30));
    let mut assembled = vec![Vec3::splat(-1.0); 40 * 30];
    for (&(x0, y0, x1, y1), tile) in tiles.iter().zip(&images[1..]) {
        assert_eq!((tile.width, tile.height), (x1 - x0, y1 - y0));
        for (j, row) in tile.pixels.chunks_exact(tile.width as usize).enumerate() {
            let start = (y0 as usize + j) * 40 + x0 as usize;
            assembled[start..start + row.len()].copy_from_slice(row);
        }
    }
    let bits = |p: &[Vec3]| -> Vec<[u32; 3]> {
        p.iter().map(|v| v.to_array().map(f32::to_bits)).collect()
    };
    assert_eq!(bits(&assembled), bits(&full.pixels));
    assert!(full.pixels.iter().any(|p| p.max_element() > 0.0));
}

#[test]
fn a_region_is_exactly_those_pixels_of_the_full_render_and_bad_regions_are_refused() {
    let p = capi_prepared(0);
    let render_region = |window: (u32, u32, u32, u32), rgb: &mut [f32]| {
        let (x0, y0, x1, y1) = window;
        // SAFETY: `p` is live; `rgb` holds the count passed.
        unsafe {
            prepared::beamrad_prepared_render_region(
                p,
                x0,
                y0,
                x1,
                y1,
                rgb.as_mut_ptr(),
                rgb.len(),
                None,
                null_mut(),
            )
        }
    };
    let mut full = vec![0.0f32; 32 * 32 * 3];
    // SAFETY: as above.
    ok(unsafe {
        prepared::beamrad_prepared_render(p, full.as_mut_ptr(), full.len(), None, null_mut())
    });
    for window in [
        (0, 0, 32, 32),
        (5, 3, 18, 29),
        (31, 31, 32, 32),
        (0, 20, 32, 21),
    ] {
        let (x0, y0, x1, y1) = window;
        let w = (x1 - x0) as usize;
        let mut tile = vec![-1.0f32; w * (y1 - y0) as usize * 3];
        ok(render_region(window, &mut tile));
        for (j, row) in tile.chunks_exact(w * 3).enumerate() {
            let start = ((y0 as usize + j) * 32 + x0 as usize) * 3;
            let expected = &full[start..start + w * 3];
            assert_eq!(
                row.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                expected.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                "{window:?} row {j}"
            );
        }
    }
    use ErrorCode::InvalidArgument as Arg;
    let mut rgb = vec![-1.0f32; 30];
    for (window, needle) in [
        ((3, 0, 3, 10), "empty or not inside the 32x32 image"),
        ((0, 5, 10, 4), "empty or not inside"),
        ((30, 0, 33, 1), "need x0 < x1 <= 32"),
        (
            (0, 0, 10, 2),
            "`rgb` holds 30 floats but the 10x2 region needs 60",
        ),
    ] {
        expect_error(render_region(window, &mut rgb), Arg, needle);
    }
    assert!(rgb.iter().all(|&x| x == -1.0), "untouched on errors");
    let mut seen: Vec<String> = Vec::new();
    let user = (&mut seen as *mut Vec<String>).cast::<c_void>();
    // SAFETY: `seen` outlives the call; the callback follows its contract.
    let code = unsafe {
        prepared::beamrad_prepared_render_region(
            p,
            0,
            0,
            10,
            1,
            rgb.as_mut_ptr(),
            rgb.len(),
            Some(cancel_at_once),
            user,
        )
    };
    expect_error(code, ErrorCode::Cancelled, "cancelled");
    assert_eq!(seen, ["render"]);
    assert!(rgb.iter().all(|&x| x == -1.0), "untouched when cancelled");
    // SAFETY: the last use of `p`.
    ok(unsafe { prepared::beamrad_prepared_release(p) });
}

// ------------------------------------------------------------------------------------------
// Misuse, through the exported functions.

fn message() -> String {
    // SAFETY: the library returns a NUL-terminated thread-local string, valid until the next
    // call on this thread; it is copied at once.
    unsafe { CStr::from_ptr(c::beamrad_last_error_message()) }
        .to_string_lossy()
        .into_owned()
}

/// Asserts `code` is `expected` and that the message mentions `needle`.
#[track_caller]
fn expect_error(code: ErrorCode, expected: ErrorCode, needle: &str) {
    let m = message();
    assert_eq!(code, expected, "message: {m}");
    assert_eq!(c::beamrad_last_error_code(), expected);
    assert!(m.contains(needle), "message {m:?} lacks {needle:?}");
}

#[track_caller]
fn ok(code: ErrorCode) {
    assert_eq!(code, ErrorCode::Ok, "{}", message());
    assert_eq!(message(), "");
}

/// The pipeline scene through the C API (`estimator` as a `beamrad_estimator`).
fn capi_scene(estimator: i32) -> *mut SceneHandle {
    let mut s = null_mut();
    // SAFETY: every pointer is a live local or a constant array of the documented size.
    unsafe {
        ok(scene::beamrad_scene_new(&mut s));
        let mut render = std::mem::zeroed::<RenderSettingsC>();
        ok(scene::beamrad_render_settings_default(&mut render));
        render.width = 32;
        render.height = 32;
        render.spp = 4;
        render.max_depth = 8;
        render.seed = 7;
        ok(scene::beamrad_scene_set_render(s, &render));
        let (from, to) = ([0.0f32, 1.0, -5.0], [0.0f32, 1.0, 0.0]);
        ok(scene::beamrad_scene_set_camera(
            s,
            from.as_ptr(),
            to.as_ptr(),
            null(),
            40.0,
        ));
        let mut integrator = std::mem::zeroed::<IntegratorSettingsC>();
        ok(scene::beamrad_integrator_settings_default(&mut integrator));
        integrator.estimator = estimator;
        integrator.volume_photons = 20000;
        integrator.surface_photons = 5000;
        integrator.k = 20;
        ok(scene::beamrad_scene_set_integrator(s, &integrator));
        let name = CString::new("floor").unwrap();
        let grey = [0.7f32; 3];
        ok(scene::beamrad_scene_add_material(
            s,
            name.as_ptr(),
            0,
            grey.as_ptr(),
            0.0,
        ));
        let vertices = [
            -3.0f32, 0.0, -3.0, -3.0, 0.0, 3.0, 3.0, 0.0, 3.0, 3.0, 0.0, -3.0,
        ];
        let indices = [0u32, 1, 2, 0, 2, 3];
        ok(scene::beamrad_scene_add_mesh(
            s,
            vertices.as_ptr(),
            4,
            indices.as_ptr(),
            2,
            name.as_ptr(),
            null(),
        ));
        let smoke = CString::new("smoke").unwrap();
        let (sa, ss) = ([0.05f32; 3], [0.6f32, 0.5, 0.4]);
        let (lo, hi) = ([-1.0f32, 0.0, -1.0], [1.0f32, 2.0, 1.0]);
        ok(scene::beamrad_scene_add_medium(
            s,
            smoke.as_ptr(),
            sa.as_ptr(),
            ss.as_ptr(),
            0.3,
            lo.as_ptr(),
            hi.as_ptr(),
        ));
        let (at, aim, power) = ([0.0f32, 2.5, 0.0], [0.0f32; 3], [8.0f32; 3]);
        ok(scene::beamrad_scene_add_spot_light(
            s,
            at.as_ptr(),
            aim.as_ptr(),
            power.as_ptr(),
            35.0,
            25.0,
        ));
        ok(scene::beamrad_scene_commit(s));
    }
    s
}

fn capi_prepared(estimator: i32) -> *mut PreparedHandle {
    let s = capi_scene(estimator);
    let mut p = null_mut();
    // SAFETY: `s` is live; the scene reference is given up after the prepared one holds its
    // own copy.
    unsafe {
        ok(prepared::beamrad_prepared_new(
            s,
            1,
            None,
            null_mut(),
            &mut p,
        ));
        ok(scene::beamrad_scene_release(s));
    }
    p
}

/// 64 rays across the smoke box, from the camera.
fn smoke_rays() -> Vec<RayC> {
    (0..64)
        .map(|i| {
            let x = (i % 8) as f32 / 7.0 - 0.5;
            let y = (i / 8) as f32 / 7.0 - 0.5;
            RayC {
                origin: [0.0, 1.0, -5.0],
                dir: [x * 0.4, y * 0.4, 1.0],
                tmin: 0.0,
                tmax: f32::INFINITY,
            }
        })
        .collect()
}

#[test]
fn null_handles_and_null_pointers_are_errors() {
    let mut out = null_mut();
    let mut rgb = [0.0f32; 3];
    let ray = smoke_rays()[0];
    let (mut w, mut h) = (0u32, 0u32);
    // SAFETY: NULL handles and NULL pointers are what is tested; the rest are live locals.
    unsafe {
        use ErrorCode::{InvalidArgument as Arg, InvalidHandle as Handle};
        expect_error(scene::beamrad_scene_retain(null_mut()), Handle, "scene");
        expect_error(scene::beamrad_scene_release(null_mut()), Handle, "NULL");
        expect_error(scene::beamrad_scene_commit(null_mut()), Handle, "NULL");
        expect_error(
            scene::beamrad_scene_set_render(null_mut(), null()),
            Handle,
            "NULL",
        );
        expect_error(
            scene::beamrad_scene_get_image_size(null(), &mut w, &mut h),
            Handle,
            "NULL",
        );
        expect_error(
            prepared::beamrad_prepared_retain(null_mut()),
            Handle,
            "prepared",
        );
        expect_error(
            prepared::beamrad_prepared_release(null_mut()),
            Handle,
            "NULL",
        );
        expect_error(
            prepared::beamrad_prepared_new(null_mut(), 0, None, null_mut(), &mut out),
            Handle,
            "scene",
        );
        expect_error(
            prepared::beamrad_prepared_beam_radiance(null(), &ray, 1, rgb.as_mut_ptr(), 3),
            Handle,
            "prepared",
        );
        expect_error(
            prepared::beamrad_prepared_render(null(), rgb.as_mut_ptr(), 3, None, null_mut()),
            Handle,
            "prepared",
        );
        expect_error(scene::beamrad_scene_new(null_mut()), Arg, "out");
        expect_error(c::beamrad_version(null_mut(), &mut w, &mut h), Arg, "NULL");
        expect_error(
            scene::beamrad_scene_load(null(), null(), null(), 0, &mut null_mut()),
            Arg,
            "path",
        );
        let s = capi_scene(0);
        expect_error(
            scene::beamrad_scene_get_image_size(s, &mut w, null_mut()),
            Arg,
            "height",
        );
        expect_error(
            prepared::beamrad_prepared_new(s, 0, None, null_mut(), null_mut()),
            Arg,
            "out",
        );
        ok(scene::beamrad_scene_release(s));
    }
}

#[test]
fn zero_and_wrong_sizes_nan_rays_and_bad_enums_are_errors() {
    let p = capi_prepared(0);
    let mut rays = smoke_rays()[..4].to_vec();
    let mut rgb = vec![-1.0f32; 12];
    // SAFETY: `p` is live; buffers are live locals of the sizes passed, except where a wrong
    // size is what is tested (always smaller than the buffer, so nothing is overrun).
    unsafe {
        use ErrorCode::InvalidArgument as Arg;
        let beam = |rays: &[RayC], n: usize, rgb: &mut [f32], m: usize| {
            prepared::beamrad_prepared_beam_radiance(p, rays.as_ptr(), n, rgb.as_mut_ptr(), m)
        };
        expect_error(beam(&rays, 0, &mut rgb, 0), Arg, "count of 0");
        expect_error(beam(&rays, 4, &mut rgb, 11), Arg, "need 12");
        expect_error(
            prepared::beamrad_prepared_beam_radiance(p, null(), 4, rgb.as_mut_ptr(), 12),
            Arg,
            "rays",
        );
        // One NaN ray fails the batch, names its index and leaves the output untouched.
        rays[2].dir[1] = f32::NAN;
        expect_error(beam(&rays, 4, &mut rgb, 12), Arg, "ray 2");
        assert!(rgb.iter().all(|&x| x == -1.0));
        rays[2] = smoke_rays()[2];
        for bad in [
            RayC {
                tmin: f32::NAN,
                ..rays[0]
            },
            RayC {
                tmax: f32::NAN,
                ..rays[0]
            },
            RayC {
                tmin: 2.0,
                tmax: 1.0,
                ..rays[0]
            },
            RayC {
                dir: [0.0; 3],
                ..rays[0]
            },
            RayC {
                origin: [f32::INFINITY, 0.0, 0.0],
                ..rays[0]
            },
        ] {
            rays[3] = bad;
            expect_error(beam(&rays, 4, &mut rgb, 12), Arg, "ray 3");
        }
        rays[3] = smoke_rays()[3];
        ok(beam(&rays, 4, &mut rgb, 12));
        assert!(rgb.iter().all(|&x| x >= 0.0) && rgb.iter().any(|&x| x > 0.0));

        let mut image = vec![0.0f32; 32 * 32 * 3];
        let render = |n: usize, image: &mut [f32]| {
            prepared::beamrad_prepared_render(p, image.as_mut_ptr(), n, None, null_mut())
        };
        expect_error(render(0, &mut image), Arg, "needs 3072");
        expect_error(render(32 * 32 * 3 - 1, &mut image), Arg, "needs 3072");
        let path = CString::new(scratch("sizes").join("x.pfm").to_str().unwrap()).unwrap();
        expect_error(
            beamrad::capi::image::beamrad_image_write(path.as_ptr(), image.as_ptr(), 0, 0, 32),
            Arg,
            "0x32",
        );
        expect_error(
            beamrad::capi::image::beamrad_image_write(path.as_ptr(), image.as_ptr(), 3, 32, 32),
            Arg,
            "needs 3072",
        );
        ok(prepared::beamrad_prepared_release(p));

        let mut s = null_mut();
        ok(scene::beamrad_scene_new(&mut s));
        let mut integrator = std::mem::zeroed::<IntegratorSettingsC>();
        ok(scene::beamrad_integrator_settings_default(&mut integrator));
        integrator.backend = 7;
        expect_error(
            scene::beamrad_scene_set_integrator(s, &integrator),
            Arg,
            "beamrad_backend",
        );
        let name = CString::new("m").unwrap();
        expect_error(
            scene::beamrad_scene_add_material(s, name.as_ptr(), -1, null(), 1.5),
            Arg,
            "beamrad_material_type",
        );
        expect_error(
            scene::beamrad_scene_add_material(s, name.as_ptr(), 4, null(), 1.5),
            Arg,
            "beamrad_material_type",
        );
        expect_error(
            scene::beamrad_scene_add_material(s, name.as_ptr(), 0, null(), 0.0),
            Arg,
            "reflectance",
        );
        let v = [0.0f32; 9];
        let bad_index = [0u32, 1, 3];
        expect_error(
            scene::beamrad_scene_add_mesh(s, v.as_ptr(), 0, bad_index.as_ptr(), 1, null(), null()),
            Arg,
            "count of 0",
        );
        expect_error(
            scene::beamrad_scene_add_mesh(s, v.as_ptr(), 3, bad_index.as_ptr(), 1, null(), null()),
            ErrorCode::Scene,
            "shape.0",
        );
        ok(scene::beamrad_scene_release(s));
    }
}

#[test]
fn scene_errors_name_the_key_and_calls_in_the_wrong_order_are_refused() {
    // SAFETY: all handles and pointers are live locals.
    unsafe {
        let mut s = null_mut();
        ok(scene::beamrad_scene_new(&mut s));
        let mut p = null_mut();
        expect_error(
            prepared::beamrad_prepared_new(s, 0, None, null_mut(), &mut p),
            ErrorCode::WrongState,
            "beamrad_scene_commit",
        );
        // A failed commit names the key and leaves the scene editable.
        expect_error(scene::beamrad_scene_commit(s), ErrorCode::Scene, "render");
        let mut render = std::mem::zeroed::<RenderSettingsC>();
        ok(scene::beamrad_render_settings_default(&mut render));
        // The defaults' width of 0 is refused at the call, naming the argument.
        expect_error(
            scene::beamrad_scene_set_render(s, &render),
            ErrorCode::Scene,
            "`render.width`: must be in 1..=32768, found 0 (argument `settings->width`)",
        );
        render.width = 8;
        render.height = 8;
        ok(scene::beamrad_scene_set_render(s, &render));
        expect_error(scene::beamrad_scene_commit(s), ErrorCode::Scene, "camera");
        let (from, to) = ([0.0f32, 1.0, -4.0], [0.0f32, 1.0, 0.0]);
        ok(scene::beamrad_scene_set_camera(
            s,
            from.as_ptr(),
            to.as_ptr(),
            null(),
            40.0,
        ));
        // No light yet: fixable by adding one, so the commit's to find.
        expect_error(scene::beamrad_scene_commit(s), ErrorCode::Scene, "light");
        let (at, power) = ([0.0f32, 1.0, 0.0], [1.0f32; 3]);
        ok(scene::beamrad_scene_add_point_light(
            s,
            at.as_ptr(),
            power.as_ptr(),
        ));
        ok(scene::beamrad_scene_commit(s));
        ok(scene::beamrad_scene_release(s));

        let s = capi_scene(2);
        let mut w = 0;
        let mut h = 0;
        ok(scene::beamrad_scene_get_image_size(s, &mut w, &mut h));
        assert_eq!((w, h), (32, 32));
        expect_error(
            scene::beamrad_scene_commit(s),
            ErrorCode::WrongState,
            "already",
        );
        expect_error(
            scene::beamrad_scene_set_global_medium(s, null()),
            ErrorCode::WrongState,
            "committed",
        );
        // The path estimator builds no photon discs: no beam radiance to ask for.
        ok(prepared::beamrad_prepared_new(
            s,
            1,
            None,
            null_mut(),
            &mut p,
        ));
        ok(scene::beamrad_scene_release(s));
        let ray = smoke_rays()[0];
        let mut rgb = [0.0f32; 3];
        expect_error(
            prepared::beamrad_prepared_beam_radiance(p, &ray, 1, rgb.as_mut_ptr(), 3),
            ErrorCode::WrongState,
            "\"path\"",
        );
        ok(prepared::beamrad_prepared_release(p));
    }
}

#[test]
fn each_call_is_checked_at_once_and_a_refused_item_is_not_added() {
    let c = |s: &str| CString::new(s).unwrap();
    let (fog, smoke, white, later) = (c("fog"), c("smoke"), c("white"), c("later"));
    let (lo, hi) = ([-1.0f32, 0.0, -1.0], [1.0f32, 2.0, 1.0]);
    let (mid_lo, mid_hi) = ([0.5f32, 1.0, 0.5], [3.0f32, 3.0, 3.0]);
    let (zero, half, one) = ([0.0f32; 3], [0.5f32; 3], [1.0f32; 3]);
    let (at, down) = ([0.0f32, 1.9, 0.0], [0.0f32; 3]);
    use ErrorCode::Scene;
    // SAFETY: every pointer is a live local of the documented size, except the mesh's
    // oversized counts, which are refused before the arrays are read.
    unsafe {
        let mut s = null_mut();
        ok(scene::beamrad_scene_new(&mut s));
        let mut render = std::mem::zeroed::<RenderSettingsC>();
        ok(scene::beamrad_render_settings_default(&mut render));
        render.width = 4;
        render.height = 4;
        ok(scene::beamrad_scene_set_render(s, &render));
        let (from, to) = ([0.0f32, 1.0, -4.0], [0.0f32, 1.0, 0.0]);
        expect_error(
            scene::beamrad_scene_set_camera(s, from.as_ptr(), to.as_ptr(), null(), 0.0),
            Scene,
            "`camera.fov`: must be in (0, 180) degrees, found 0 (argument `fov_deg`)",
        );
        expect_error(
            scene::beamrad_scene_set_camera(s, from.as_ptr(), from.as_ptr(), null(), 40.0),
            Scene,
            "`camera.to`",
        );
        ok(scene::beamrad_scene_set_camera(
            s,
            from.as_ptr(),
            to.as_ptr(),
            null(),
            40.0,
        ));

        // Media: a bad g is refused and not added, so the next medium is medium.0 again.
        let medium =
            |name: &CString, sigma_s: &[f32; 3], g: f32, b: Option<(&[f32; 3], &[f32; 3])>| {
                let (l, h) = b.map_or((null(), null()), |(l, h)| (l.as_ptr(), h.as_ptr()));
                scene::beamrad_scene_add_medium(
                    s,
                    name.as_ptr(),
                    zero.as_ptr(),
                    sigma_s.as_ptr(),
                    g,
                    l,
                    h,
                )
            };
        expect_error(
            medium(&fog, &half, 1.5, Some((&lo, &hi))),
            Scene,
            "`medium.0.g`: must be in (-1, 1), found 1.5 (argument `g`)",
        );
        ok(medium(&fog, &half, 0.2, Some((&lo, &hi))));
        expect_error(
            medium(&fog, &half, 0.0, None),
            Scene,
            "`medium.1.name`: duplicate name \"fog\" (also `medium.0.name`)",
        );
        expect_error(
            medium(&smoke, &half, 0.0, Some((&mid_lo, &mid_hi))),
            Scene,
            "`medium.1.bounds`: the bounds of medium \"smoke\" overlap those of medium \"fog\"",
        );
        expect_error(
            medium(&smoke, &half, 0.0, Some((&hi, &lo))),
            Scene,
            "`medium.1.bounds.max`",
        );
        expect_error(
            medium(&smoke, &[0.5, -1.0, 0.5], 0.0, None),
            Scene,
            "`medium.1.sigma_s`: must not be negative",
        );
        ok(medium(&smoke, &half, 0.0, None));
        expect_error(
            scene::beamrad_scene_set_global_medium(s, fog.as_ptr()),
            Scene,
            "`scene.medium`: medium \"fog\" has `bounds`",
        );
        expect_error(
            scene::beamrad_scene_set_global_medium(s, c"".as_ptr()),
            Scene,
            "`scene.medium`: must not be empty (argument `name`)",
        );
        // A medium not added yet may be named; the commit checks it is there.
        ok(scene::beamrad_scene_set_global_medium(s, c"haze".as_ptr()));

        // Lights.
        let spot = |cone: f32, falloff: f32| {
            scene::beamrad_scene_add_spot_light(
                s,
                at.as_ptr(),
                down.as_ptr(),
                one.as_ptr(),
                cone,
                falloff,
            )
        };
        expect_error(
            spot(200.0, 10.0),
            Scene,
            "`light.0.cone`: must be in (0, 180) degrees, found 200 (argument `cone_deg`)",
        );
        expect_error(
            spot(30.0, 40.0),
            Scene,
            "`light.0.falloff_start`: must not exceed `cone` (30), found 40 (argument `falloff_start_deg`)",
        );
        ok(spot(30.0, 20.0));
        let nan = [f32::NAN, 1.0, 1.0];
        expect_error(
            scene::beamrad_scene_add_point_light(s, at.as_ptr(), nan.as_ptr()),
            Scene,
            "`light.1.intensity`: element 0: must be a finite number",
        );

        // Materials and meshes.
        let too_bright = [1.5f32, 0.5, 0.5];
        expect_error(
            scene::beamrad_scene_add_material(s, white.as_ptr(), 0, too_bright.as_ptr(), 0.0),
            Scene,
            "`material.0.reflectance`: must be in [0, 1] per channel",
        );
        ok(scene::beamrad_scene_add_material(
            s,
            white.as_ptr(),
            0,
            half.as_ptr(),
            0.0,
        ));
        expect_error(
            scene::beamrad_scene_add_material(s, white.as_ptr(), 1, half.as_ptr(), 0.0),
            Scene,
            "`material.1.name`: duplicate name \"white\"",
        );
        expect_error(
            scene::beamrad_scene_add_material(s, c"glass".as_ptr(), 2, null(), -1.0),
            Scene,
            "`material.1.ior`: must be > 0, found -1 (argument `ior`)",
        );
        // BEAMRAD_MATERIAL_THIN_DIELECTRIC takes an ior, checked the same way.
        expect_error(
            scene::beamrad_scene_add_material(s, c"pane".as_ptr(), 3, null(), 0.0),
            Scene,
            "`material.1.ior`: must be > 0, found 0 (argument `ior`)",
        );
        let v = [-3.0f32, 0.0, -3.0, -3.0, 0.0, 3.0, 3.0, 0.0, 3.0];
        let tri = [0u32, 1, 2];
        // A material added later is fine at the call; the commit finds it missing.
        ok(scene::beamrad_scene_add_mesh(
            s,
            v.as_ptr(),
            3,
            tri.as_ptr(),
            1,
            later.as_ptr(),
            null(),
        ));
        let dark = [-1.0f32, 0.0, 0.0];
        expect_error(
            scene::beamrad_scene_add_mesh(s, v.as_ptr(), 3, tri.as_ptr(), 1, null(), dark.as_ptr()),
            Scene,
            "`shape.1.emission`: must not be negative, found [-1, 0, 0] (argument `emission`)",
        );
        expect_error(
            scene::beamrad_scene_add_mesh(s, v.as_ptr(), 1 << 32, tri.as_ptr(), 1, null(), null()),
            ErrorCode::InvalidArgument,
            "`vertex_count` is 4294967296: a mesh holds at most 4294967295",
        );

        // Counts: refused with the value passed, whatever its size.
        let mut integrator = std::mem::zeroed::<IntegratorSettingsC>();
        ok(scene::beamrad_integrator_settings_default(&mut integrator));
        for (field, value, needle) in [
            (0, u64::MAX, "`integrator.volume_photons`: must be in 0..=4294967295, found 18446744073709551615 (argument `settings->volume_photons`)"),
            (0, 1 << 63, "found 9223372036854775808"),
            (1, 1 << 32, "`integrator.surface_photons`: must be in 0..=4294967295, found 4294967296"),
            (2, 0, "`integrator.k`: must be in 1..=4294967295, found 0 (argument `settings->k`)"),
            (2, u64::MAX, "`integrator.k`: must be in 1..=4294967295, found 18446744073709551615"),
        ] {
            let mut bad = integrator;
            *[&mut bad.volume_photons, &mut bad.surface_photons, &mut bad.k][field] = value;
            expect_error(scene::beamrad_scene_set_integrator(s, &bad), Scene, needle);
        }
        let mut bad = integrator;
        bad.step = 0.0;
        expect_error(
            scene::beamrad_scene_set_integrator(s, &bad),
            Scene,
            "`integrator.step`: must be > 0, found 0 (argument `settings->step`)",
        );
        integrator.volume_photons = u32::MAX.into();
        integrator.k = u32::MAX.into();
        ok(scene::beamrad_scene_set_integrator(s, &integrator));
        integrator.volume_photons = 2000;
        integrator.surface_photons = 0;
        integrator.k = 16;
        ok(scene::beamrad_scene_set_integrator(s, &integrator));
        expect_error(
            scene::beamrad_scene_set_final_gather(s, 5000),
            Scene,
            "`integrator.final_gather`: must be in 0..=4096, found 5000 (argument `final_gather`)",
        );
        ok(scene::beamrad_scene_set_final_gather(s, 4));
        // Kept across a later beamrad_scene_set_integrator (its struct has no such field).
        ok(scene::beamrad_scene_set_integrator(s, &integrator));
        expect_error(
            scene::beamrad_scene_set_irradiance_cache(s, 1.5),
            Scene,
            "`integrator.irradiance_cache`: must be in [0, 1] (0 = no cache), found 1.5 (argument `error`)",
        );
        ok(scene::beamrad_scene_set_irradiance_cache(s, 0.3));
        ok(scene::beamrad_scene_set_integrator(s, &integrator));
        ok(scene::beamrad_scene_set_irradiance_cache(s, 0.0));
        ok(scene::beamrad_scene_set_final_gather(s, 0));

        // What needs the whole scene, each fixable by a later call (in the parser's order).
        expect_error(
            scene::beamrad_scene_commit(s),
            Scene,
            "`scene.medium`: unknown medium \"haze\"",
        );
        ok(scene::beamrad_scene_set_global_medium(s, smoke.as_ptr()));
        expect_error(
            scene::beamrad_scene_commit(s),
            Scene,
            "`shape.0.material`: unknown material \"later\"",
        );
        ok(scene::beamrad_scene_add_material(
            s,
            later.as_ptr(),
            0,
            half.as_ptr(),
            0.0,
        ));
        ok(scene::beamrad_scene_commit(s));
        let mut p = null_mut();
        ok(prepared::beamrad_prepared_new(
            s,
            1,
            None,
            null_mut(),
            &mut p,
        ));
        let mut image = vec![-1.0f32; 4 * 4 * 3];
        ok(prepared::beamrad_prepared_render(
            p,
            image.as_mut_ptr(),
            image.len(),
            None,
            null_mut(),
        ));
        assert!(image.iter().all(|&x| x.is_finite() && x >= 0.0));
        assert!(image.iter().any(|&x| x > 0.0));
        ok(prepared::beamrad_prepared_release(p));
        ok(scene::beamrad_scene_release(s));
    }
}

#[test]
fn scene_files_load_with_overrides_and_report_io_and_scene_errors() {
    let path = CString::new(format!("{MANIFEST}/scenes/smoky-box.toml")).unwrap();
    let keys = [
        c"integrator.volume_photons".as_ptr(),
        c"render.width".as_ptr(),
    ];
    let values = [c"1000".as_ptr(), c"16".as_ptr()];
    let mut s = null_mut();
    let (mut w, mut h) = (0, 0);
    // SAFETY: C strings and arrays are live locals of the counts passed.
    unsafe {
        ok(scene::beamrad_scene_load(
            path.as_ptr(),
            keys.as_ptr(),
            values.as_ptr(),
            2,
            &mut s,
        ));
        ok(scene::beamrad_scene_get_image_size(s, &mut w, &mut h));
        assert_eq!(w, 16);
        ok(scene::beamrad_scene_release(s));
        let bad = [c"2.5".as_ptr(), c"16".as_ptr()];
        expect_error(
            scene::beamrad_scene_load(path.as_ptr(), keys.as_ptr(), bad.as_ptr(), 1, &mut s),
            ErrorCode::Scene,
            "integrator.volume_photons",
        );
        let missing = c"/nonexistent/scene.toml";
        expect_error(
            scene::beamrad_scene_load(missing.as_ptr(), null(), null(), 0, &mut s),
            ErrorCode::Io,
            "cannot read",
        );
    }
}

#[test]
fn retain_and_release_count_references() {
    // SAFETY: the handle stays live until the last release, which is the last use.
    unsafe {
        let s = capi_scene(0);
        assert_eq!(scene::scene_ref_count(s), 1);
        ok(scene::beamrad_scene_retain(s));
        ok(scene::beamrad_scene_retain(s));
        assert_eq!(scene::scene_ref_count(s), 3);
        ok(scene::beamrad_scene_release(s));
        ok(scene::beamrad_scene_release(s));
        assert_eq!(scene::scene_ref_count(s), 1);
        // Still live after the two extra releases: usable, then gone with the last one.
        let (mut w, mut h) = (0, 0);
        ok(scene::beamrad_scene_get_image_size(s, &mut w, &mut h));
        let mut p = null_mut();
        ok(prepared::beamrad_prepared_new(
            s,
            1,
            None,
            null_mut(),
            &mut p,
        ));
        ok(scene::beamrad_scene_release(s));
        // The prepared handle outlives the scene handle (it holds its own copy).
        ok(prepared::beamrad_prepared_retain(p));
        ok(prepared::beamrad_prepared_release(p));
        let ray = smoke_rays()[9];
        let mut rgb = [0.0f32; 3];
        ok(prepared::beamrad_prepared_beam_radiance(
            p,
            &ray,
            1,
            rgb.as_mut_ptr(),
            3,
        ));
        ok(prepared::beamrad_prepared_release(p));
    }
}

/// A prepared handle shared with other threads (the header makes it thread-safe).
#[derive(Clone, Copy)]
struct Shared(*const PreparedHandle);
// SAFETY: the C API documents prepared handles as safe to query from any number of threads.
unsafe impl Send for Shared {}

fn beam_batch(p: Shared, rays: &[RayC]) -> Vec<f32> {
    let mut rgb = vec![0.0f32; rays.len() * 3];
    // SAFETY: `p` is live for the whole test; the buffers are of the sizes passed.
    let code = unsafe {
        prepared::beamrad_prepared_beam_radiance(
            p.0,
            rays.as_ptr(),
            rays.len(),
            rgb.as_mut_ptr(),
            rgb.len(),
        )
    };
    assert_eq!(code, ErrorCode::Ok, "{}", message());
    rgb
}

#[test]
fn queries_from_four_threads_equal_the_single_threaded_ones() {
    let p = Shared(capi_prepared(0));
    let rays = smoke_rays();
    let single = beam_batch(p, &rays);
    assert!(single.iter().any(|&x| x > 0.0));
    let results: Vec<Vec<f32>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..4)
            .map(|t| {
                let rays = &rays;
                scope.spawn(move || {
                    // Each thread asks several times, in its own order of batches.
                    let mut out = vec![0.0f32; rays.len() * 3];
                    for round in 0..8 {
                        let k = (round + t) % 4;
                        let chunk = &rays[k * 16..(k + 1) * 16];
                        out[k * 48..(k + 1) * 48].copy_from_slice(&beam_batch(p, chunk));
                    }
                    out
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for r in results {
        assert_eq!(r, single);
    }
    // SAFETY: every thread has finished with the handle.
    unsafe { ok(prepared::beamrad_prepared_release(p.0.cast_mut())) };
}

#[test]
fn a_panic_comes_back_as_an_internal_error_and_the_host_lives_on() {
    expect_error(
        c::beamrad_debug_panic(),
        ErrorCode::Internal,
        "deliberate panic",
    );
    // The next call works, and clears the message.
    let (mut a, mut b, mut d) = (0, 0, 0);
    // SAFETY: live locals.
    ok(unsafe { c::beamrad_version(&mut a, &mut b, &mut d) });
    // The last error is per thread: a failure here is not seen on another thread.
    expect_error(c::beamrad_debug_panic(), ErrorCode::Internal, "panic");
    let other = std::thread::spawn(|| (c::beamrad_last_error_code(), message()))
        .join()
        .unwrap();
    assert_eq!(other, (ErrorCode::Ok, String::new()));
    assert_eq!(c::beamrad_last_error_code(), ErrorCode::Internal);
}

unsafe extern "C" fn cancel_at_once(
    user: *mut c_void,
    stage: *const c_char,
    _done: u64,
    _total: u64,
) -> c_int {
    // SAFETY: `user` is the `Vec<String>` the test passed; calls are never concurrent.
    let seen = unsafe { &mut *user.cast::<Vec<String>>() };
    // SAFETY: the library passes a NUL-terminated stage name.
    seen.push(
        unsafe { CStr::from_ptr(stage) }
            .to_string_lossy()
            .into_owned(),
    );
    1
}

#[test]
fn a_progress_callback_can_cancel_preparing_and_rendering() {
    let s = capi_scene(0);
    let mut seen: Vec<String> = Vec::new();
    let user = (&mut seen as *mut Vec<String>).cast::<c_void>();
    let mut p = null_mut();
    // SAFETY: `s` and `seen` are live for the calls; the callback matches its contract.
    unsafe {
        expect_error(
            prepared::beamrad_prepared_new(s, 1, Some(cancel_at_once), user, &mut p),
            ErrorCode::Cancelled,
            "cancelled",
        );
        assert!(p.is_null());
        // Once asked to stop, the library stops reporting.
        assert_eq!(seen.len(), 1, "{seen:?}");
        ok(prepared::beamrad_prepared_new(
            s,
            1,
            None,
            null_mut(),
            &mut p,
        ));
        ok(scene::beamrad_scene_release(s));
        seen.clear();
        let mut image = vec![-1.0f32; 32 * 32 * 3];
        expect_error(
            prepared::beamrad_prepared_render(
                p,
                image.as_mut_ptr(),
                image.len(),
                Some(cancel_at_once),
                user,
            ),
            ErrorCode::Cancelled,
            "cancelled",
        );
        assert_eq!(seen, ["render"]);
        assert!(image.iter().all(|&x| x == -1.0));
        ok(prepared::beamrad_prepared_render(
            p,
            image.as_mut_ptr(),
            image.len(),
            None,
            null_mut(),
        ));
        // Image writing: a good path, an unknown extension, an unwritable folder.
        let dir = scratch("write");
        for (name, expected) in [
            ("ok.exr", ErrorCode::Ok),
            ("bad.xyz", ErrorCode::InvalidArgument),
            ("missing/dir/x.pfm", ErrorCode::Io),
        ] {
            let path = CString::new(dir.join(name).to_str().unwrap()).unwrap();
            let code = beamrad::capi::image::beamrad_image_write(
                path.as_ptr(),
                image.as_ptr(),
                image.len(),
                32,
                32,
            );
            assert_eq!(code, expected, "{name}: {}", message());
        }
        ok(prepared::beamrad_prepared_release(p));
    }
}

/// The pipeline scene with its smoke box replaced by a grid medium added by `add` (which gets
/// the scene handle and returns the add call's code), rendered: the image mean.
fn grid_scene_mean(add: impl Fn(*mut SceneHandle) -> ErrorCode) -> f64 {
    let mut s = null_mut();
    let mut rgb = vec![0.0f32; 32 * 32 * 3];
    // SAFETY: every pointer is a live local or a constant array of the documented size.
    unsafe {
        ok(scene::beamrad_scene_new(&mut s));
        let mut render = std::mem::zeroed::<RenderSettingsC>();
        ok(scene::beamrad_render_settings_default(&mut render));
        render.width = 32;
        render.height = 32;
        render.spp = 2;
        render.max_depth = 4;
        ok(scene::beamrad_scene_set_render(s, &render));
        let (from, to) = ([0.0f32, 1.0, -4.0], [0.0f32, 1.0, 0.0]);
        ok(scene::beamrad_scene_set_camera(
            s,
            from.as_ptr(),
            to.as_ptr(),
            null(),
            40.0,
        ));
        let mut integrator = std::mem::zeroed::<IntegratorSettingsC>();
        ok(scene::beamrad_integrator_settings_default(&mut integrator));
        integrator.volume_photons = 20000;
        integrator.surface_photons = 0;
        ok(scene::beamrad_scene_set_integrator(s, &integrator));
        ok(add(s));
        let (at, aim, power) = ([0.0f32, 2.5, 0.0], [0.0f32, 1.0, 0.0], [8.0f32; 3]);
        ok(scene::beamrad_scene_add_spot_light(
            s,
            at.as_ptr(),
            aim.as_ptr(),
            power.as_ptr(),
            35.0,
            25.0,
        ));
        ok(scene::beamrad_scene_commit(s));
        let mut p = null_mut();
        ok(prepared::beamrad_prepared_new(
            s,
            1,
            None,
            null_mut(),
            &mut p,
        ));
        ok(prepared::beamrad_prepared_render(
            p,
            rgb.as_mut_ptr(),
            rgb.len(),
            None,
            null_mut(),
        ));
        ok(prepared::beamrad_prepared_release(p));
        ok(scene::beamrad_scene_release(s));
    }
    rgb.iter().map(|&v| v as f64).sum::<f64>() / rgb.len() as f64
}

/// A grid medium from a caller's dense array and from a `.vdb` file, both of constant density
/// 1 over the box of a homogeneous medium, render like it (image means within 3%); bad grids
/// are refused with the key and the argument.
#[test]
fn grid_media_from_a_file_and_from_a_dense_array() {
    let smoke = CString::new("smoke").unwrap();
    let (sa, ss) = ([0.05f32; 3], [0.6f32, 0.5, 0.4]);
    let (lo, hi) = ([-1.0f32, 0.0, -1.0], [1.0f32, 2.0, 1.0]);
    let dims = [6u32, 6, 6];
    let ones = vec![1.0f32; 216];
    let dir = tempfile::tempdir().unwrap();
    let vdb = dir.path().join("ones.vdb");
    beamrad::medium::vdb::write_dense(
        &vdb,
        "density",
        beamrad::medium::vdb::WriteType::Float,
        dims,
        &ones,
        &beamrad::medium::grid::box_transform(dims, Vec3::from(lo), Vec3::from(hi)),
    )
    .unwrap();
    let vdb_c = CString::new(vdb.to_str().unwrap()).unwrap();
    // SAFETY (all three closures): live handles, constant arrays of the documented sizes.
    let box_mean = grid_scene_mean(|s| unsafe {
        scene::beamrad_scene_add_medium(
            s,
            smoke.as_ptr(),
            sa.as_ptr(),
            ss.as_ptr(),
            0.3,
            lo.as_ptr(),
            hi.as_ptr(),
        )
    });
    let dense_mean = grid_scene_mean(|s| unsafe {
        scene::beamrad_scene_add_grid_medium(
            s,
            smoke.as_ptr(),
            sa.as_ptr(),
            ss.as_ptr(),
            0.3,
            6,
            6,
            6,
            ones.as_ptr(),
            lo.as_ptr(),
            hi.as_ptr(),
            0,
        )
    });
    let file_mean = grid_scene_mean(|s| unsafe {
        scene::beamrad_scene_add_grid_medium_file(
            s,
            smoke.as_ptr(),
            sa.as_ptr(),
            ss.as_ptr(),
            0.3,
            vdb_c.as_ptr(),
            null(),
            1,
            null(),
        )
    });
    assert!(box_mean > 1e-4);
    for (what, m) in [("dense", dense_mean), ("file", file_mean)] {
        assert!(
            (m / box_mean - 1.0).abs() < 0.03,
            "{what}: {m} vs box {box_mean}"
        );
    }
    let mut s = null_mut();
    let missing = CString::new(dir.path().join("none.vdb").to_str().unwrap()).unwrap();
    let fire = CString::new("fire").unwrap();
    let mut negative = ones.clone();
    negative[7] = -2.0;
    // SAFETY: as above.
    unsafe {
        ok(scene::beamrad_scene_new(&mut s));
        let file = |path: &CString, grid: *const c_char, interp: i32| {
            scene::beamrad_scene_add_grid_medium_file(
                s,
                smoke.as_ptr(),
                sa.as_ptr(),
                ss.as_ptr(),
                0.3,
                path.as_ptr(),
                grid,
                interp,
                null(),
            )
        };
        expect_error(
            file(&missing, null(), 0),
            ErrorCode::Scene,
            "medium.0.density.file",
        );
        expect_error(
            file(&vdb_c, fire.as_ptr(), 0),
            ErrorCode::Scene,
            "no grid named \"fire\"",
        );
        expect_error(
            file(&vdb_c, null(), 7),
            ErrorCode::InvalidArgument,
            "interpolation",
        );
        let code = scene::beamrad_scene_add_grid_medium(
            s,
            smoke.as_ptr(),
            sa.as_ptr(),
            ss.as_ptr(),
            0.3,
            6,
            6,
            6,
            negative.as_ptr(),
            lo.as_ptr(),
            hi.as_ptr(),
            0,
        );
        expect_error(code, ErrorCode::Scene, "negative");
        ok(scene::beamrad_scene_release(s));
    }
}

/// An RGB albedo grid on a grid medium through the C API: a constant albedo of 1/2 with
/// `sigma_a + sigma_s = 1` renders bit for bit like `sigma_a = sigma_s = 1/2` (equal image
/// means: the sums of identical images), a varying one changes the image; bad calls are
/// refused with the key.
#[test]
fn albedo_grids_through_the_c_api() {
    let smoke = CString::new("smoke").unwrap();
    let (lo, hi) = ([-1.0f32, 0.0, -1.0], [1.0f32, 2.0, 1.0]);
    let ones = vec![1.0f32; 216];
    let halves = vec![0.5f32; 3 * 8];
    let ramp: Vec<f32> = (0..8)
        .flat_map(|i| [i as f32 / 7.0, 0.5, 1.0 - i as f32 / 7.0])
        .collect();
    // SAFETY (all closures): live handles, constant arrays of the documented sizes.
    let grid = |s, sa: [f32; 3], ss: [f32; 3]| unsafe {
        scene::beamrad_scene_add_grid_medium(
            s,
            smoke.as_ptr(),
            sa.as_ptr(),
            ss.as_ptr(),
            0.3,
            6,
            6,
            6,
            ones.as_ptr(),
            lo.as_ptr(),
            hi.as_ptr(),
            0,
        )
    };
    let albedo = |s, rgb: &[f32]| unsafe {
        scene::beamrad_scene_set_medium_albedo_grid(
            s,
            smoke.as_ptr(),
            2,
            2,
            2,
            rgb.as_ptr(),
            lo.as_ptr(),
            hi.as_ptr(),
            0,
        )
    };
    let constant = grid_scene_mean(|s| grid(s, [0.5; 3], [0.5; 3]));
    let split = grid_scene_mean(|s| match grid(s, [0.25; 3], [0.75; 3]) {
        ErrorCode::Ok => albedo(s, &halves),
        e => e,
    });
    let varying = grid_scene_mean(|s| match grid(s, [0.25; 3], [0.75; 3]) {
        ErrorCode::Ok => albedo(s, &ramp),
        e => e,
    });
    assert!(constant > 1e-4);
    assert_eq!(constant, split);
    assert!(
        (varying / constant - 1.0).abs() > 1e-3,
        "{varying} {constant}"
    );
    let mut s = null_mut();
    let mut bright = halves.clone();
    bright[4] = 1.5;
    // SAFETY: as above.
    unsafe {
        ok(scene::beamrad_scene_new(&mut s));
        expect_error(
            albedo(s, &halves),
            ErrorCode::InvalidArgument,
            "no medium named",
        );
        ok(scene::beamrad_scene_add_medium(
            s,
            smoke.as_ptr(),
            [0.5f32; 3].as_ptr(),
            [0.5f32; 3].as_ptr(),
            0.0,
            lo.as_ptr(),
            hi.as_ptr(),
        ));
        expect_error(albedo(s, &halves), ErrorCode::Scene, "no density grid");
        ok(scene::beamrad_scene_release(s));
        ok(scene::beamrad_scene_new(&mut s));
        ok(grid(s, [0.5; 3], [0.5; 3]));
        expect_error(
            albedo(s, &bright),
            ErrorCode::Scene,
            "channel 1: the largest albedo is 1.5",
        );
        ok(albedo(s, &halves));
        expect_error(albedo(s, &halves), ErrorCode::Scene, "already");
        ok(scene::beamrad_scene_release(s));
    }
}

/// A distant light through the C API lights the scene (the image brightens over the same
/// scene without it); a zero direction and a negative angle are refused, as are a second
/// environment and a negative radiance.
#[test]
fn distant_lights_through_the_c_api() {
    let smoke = CString::new("smoke").unwrap();
    let (lo, hi) = ([-1.0f32, 0.0, -1.0], [1.0f32, 2.0, 1.0]);
    let (sa, ss) = ([0.05f32; 3], [0.6f32; 3]);
    // SAFETY (all closures): live handles, constant arrays of the documented sizes.
    let medium = |s| unsafe {
        scene::beamrad_scene_add_medium(
            s,
            smoke.as_ptr(),
            sa.as_ptr(),
            ss.as_ptr(),
            0.0,
            lo.as_ptr(),
            hi.as_ptr(),
        )
    };
    let sun = |s, dir: [f32; 3], angle: f32| unsafe {
        scene::beamrad_scene_add_distant_light(s, dir.as_ptr(), [2.0f32; 3].as_ptr(), angle)
    };
    let without = grid_scene_mean(medium);
    for angle in [0.0, 1.0] {
        let with = grid_scene_mean(|s| match medium(s) {
            ErrorCode::Ok => sun(s, [0.3, -1.0, 0.2], angle),
            e => e,
        });
        assert!(with > 1.2 * without, "angle {angle}: {with} vs {without}");
    }
    let mut s = null_mut();
    // SAFETY: as above.
    unsafe {
        ok(scene::beamrad_scene_new(&mut s));
        expect_error(sun(s, [0.0; 3], 0.0), ErrorCode::Scene, "light.0.direction");
        expect_error(
            sun(s, [0.0, -1.0, 0.0], -1.0),
            ErrorCode::InvalidArgument,
            "angle_deg",
        );
        expect_error(
            sun(s, [0.0, -1.0, 0.0], f32::NAN),
            ErrorCode::InvalidArgument,
            "angle_deg",
        );
        ok(sun(s, [0.0, -1.0, 0.0], 0.0));
        let sky = [0.5f32, 0.6, 0.9];
        ok(scene::beamrad_scene_add_constant_environment(
            s,
            sky.as_ptr(),
        ));
        expect_error(
            scene::beamrad_scene_add_constant_environment(s, sky.as_ptr()),
            ErrorCode::InvalidArgument,
            "at most one",
        );
        let negative = [-1.0f32, 0.0, 0.0];
        ok(scene::beamrad_scene_release(s));
        ok(scene::beamrad_scene_new(&mut s));
        expect_error(
            scene::beamrad_scene_add_constant_environment(s, negative.as_ptr()),
            ErrorCode::Scene,
            "light.0.radiance",
        );
        ok(scene::beamrad_scene_release(s));
    }
}

// ------------------------------------------------------------------------------------------
// Glossy materials and environment maps.

/// `[render]`, `[camera]` and a point light, as a scene file and through the C API: what the
/// tests below add to.
const SCENE_HEAD: &str = "[render]\nwidth = 8\nheight = 8\n\
     [camera]\nfrom = [0, 1, -4]\nto = [0, 1, 0]\nfov = 40\n\
     [[light]]\ntype = \"point\"\nposition = [0, 2, 0]\nintensity = [1, 1, 1]\n";

/// A scene under construction with what [`SCENE_HEAD`] holds.
fn capi_scene_head() -> *mut SceneHandle {
    let mut s = null_mut();
    // SAFETY: every pointer is a live local or a constant array of the documented size.
    unsafe {
        ok(scene::beamrad_scene_new(&mut s));
        let mut render = std::mem::zeroed::<RenderSettingsC>();
        ok(scene::beamrad_render_settings_default(&mut render));
        render.width = 8;
        render.height = 8;
        ok(scene::beamrad_scene_set_render(s, &render));
        let (from, to) = ([0.0f32, 1.0, -4.0], [0.0f32, 1.0, 0.0]);
        ok(scene::beamrad_scene_set_camera(
            s,
            from.as_ptr(),
            to.as_ptr(),
            null(),
            40.0,
        ));
        let (at, power) = ([0.0f32, 2.0, 0.0], [1.0f32; 3]);
        ok(scene::beamrad_scene_add_point_light(
            s,
            at.as_ptr(),
            power.as_ptr(),
        ));
    }
    s
}

/// Commits `s`, releases it and returns the validated scene.
fn commit_and_take(s: *mut SceneHandle) -> std::sync::Arc<Scene> {
    // SAFETY: `s` is a live handle; the scene is taken before it is released.
    unsafe {
        ok(scene::beamrad_scene_commit(s));
        let committed = scene::committed_scene(s).expect("committed");
        ok(scene::beamrad_scene_release(s));
        committed
    }
}

/// [`SCENE_HEAD`] and `tables` as a scene file.
fn toml_scene(tables: &str) -> Scene {
    let text = format!("{SCENE_HEAD}{tables}");
    beamrad::scene::parse_str(&text, Path::new("equivalent.toml"), &[])
        .unwrap_or_else(|e| panic!("{e}\n{text}"))
}

/// The reason the scene file reader gives for `tables` after [`SCENE_HEAD`].
fn toml_reason(tables: &str) -> String {
    let text = format!("{SCENE_HEAD}{tables}");
    beamrad::scene::parse_str(&text, Path::new("equivalent.toml"), &[])
        .expect_err("the scene file is refused")
        .reason
}

/// A 32x16 lat-long sky (a bright patch above a dim gradient) written as an EXR in `dir`.
fn write_sky(dir: &Path) -> PathBuf {
    let (w, h) = (32u32, 16u32);
    let mut sky = beamrad::image::Image::new(w, h);
    for j in 0..h {
        for i in 0..w {
            let patch = (10..13).contains(&i) && (3..5).contains(&j);
            sky.pixels[(j * w + i) as usize] = if patch {
                Vec3::new(30.0, 27.0, 22.0)
            } else {
                Vec3::new(0.25, 0.3, 0.5) * (1.0 - j as f32 / h as f32)
            };
        }
    }
    let file = dir.join("sky.exr");
    sky.write(&file).unwrap();
    file
}

const GGX: i32 = 0;
const BECKMANN: i32 = 1;

/// Conductors, rough dielectrics and plastics added through the C API are exactly the
/// materials of the equivalent scene file (NULL specular reflectances white, zero roughness
/// smooth); their refusals carry the scene file's key and reason, with the C arguments.
#[test]
fn glossy_materials_through_the_c_api_equal_the_scene_files() {
    let s = capi_scene_head();
    let (gold, brushed, frosted, red, satin) = (c"gold", c"brushed", c"frosted", c"red", c"satin");
    // Values exact in binary, so that the scene file's decimals parse to the same floats.
    let (eta, k) = ([0.125f32, 0.375, 1.5], [4.0f32, 2.375, 1.625]);
    let tint = [0.875f32, 0.75, 0.625];
    let (base, satin_base, grey) = (
        [0.625f32, 0.125, 0.125],
        [0.25f32, 0.375, 0.5],
        [0.75f32; 3],
    );
    // SAFETY: live handle, C-string literals, constant arrays of the documented sizes.
    unsafe {
        ok(scene::beamrad_scene_add_conductor(
            s,
            gold.as_ptr(),
            eta.as_ptr(),
            k.as_ptr(),
            null(),
            0.0,
            0.0,
            GGX,
        ));
        ok(scene::beamrad_scene_add_conductor(
            s,
            brushed.as_ptr(),
            eta.as_ptr(),
            k.as_ptr(),
            tint.as_ptr(),
            0.0625,
            0.25,
            BECKMANN,
        ));
        ok(scene::beamrad_scene_add_rough_dielectric(
            s,
            frosted.as_ptr(),
            1.5,
            0.125,
            0.125,
            GGX,
        ));
        ok(scene::beamrad_scene_add_plastic(
            s,
            red.as_ptr(),
            1.5,
            base.as_ptr(),
            null(),
            0.0,
            0.0,
            BECKMANN,
        ));
        ok(scene::beamrad_scene_add_plastic(
            s,
            satin.as_ptr(),
            1.625,
            satin_base.as_ptr(),
            grey.as_ptr(),
            0.1875,
            0.1875,
            GGX,
        ));
    }
    let built = commit_and_take(s);
    let file = toml_scene(
        "[[material]]\nname = \"gold\"\ntype = \"conductor\"\neta = [0.125, 0.375, 1.5]\nk = [4, 2.375, 1.625]\n\
         [[material]]\nname = \"brushed\"\ntype = \"conductor\"\neta = [0.125, 0.375, 1.5]\nk = [4, 2.375, 1.625]\n\
         specular_reflectance = [0.875, 0.75, 0.625]\nroughness = [0.0625, 0.25]\ndistribution = \"beckmann\"\n\
         [[material]]\nname = \"frosted\"\ntype = \"roughdielectric\"\nior = 1.5\nroughness = 0.125\n\
         [[material]]\nname = \"red\"\ntype = \"plastic\"\nior = 1.5\nreflectance = [0.625, 0.125, 0.125]\n\
         [[material]]\nname = \"satin\"\ntype = \"plastic\"\nior = 1.625\nreflectance = [0.25, 0.375, 0.5]\n\
         specular_reflectance = [0.75, 0.75, 0.75]\nroughness = 0.1875\n",
    );
    assert_eq!(built.materials, file.materials);
    assert!(matches!(
        built.materials[0].kind,
        MaterialKind::Conductor {
            roughness: None,
            ..
        }
    ));

    let in_memory = beamrad::capi::builder::IN_MEMORY;
    let s = capi_scene_head();
    let name = c"m";
    // SAFETY (all closures): live handle, C-string literals, constant arrays of the
    // documented sizes or NULL where the header allows it.
    let conductor = |au: f32, av: f32, distribution: i32, eta: [f32; 3]| unsafe {
        scene::beamrad_scene_add_conductor(
            s,
            name.as_ptr(),
            eta.as_ptr(),
            [1.0f32; 3].as_ptr(),
            null(),
            au,
            av,
            distribution,
        )
    };
    let rough_glass = |ior: f32, au: f32, av: f32, distribution: i32| unsafe {
        scene::beamrad_scene_add_rough_dielectric(s, name.as_ptr(), ior, au, av, distribution)
    };
    let plastic = |reflectance: *const f32, specular: *const f32| unsafe {
        scene::beamrad_scene_add_plastic(
            s,
            name.as_ptr(),
            1.5,
            reflectance,
            specular,
            0.1,
            0.1,
            GGX,
        )
    };
    // The reader's own reason, with the key renumbered and the arguments named.
    let negative = toml_reason(
        "[[material]]\nname = \"m\"\ntype = \"conductor\"\neta = [1, 1, 1]\nk = [1, 1, 1]\nroughness = [-0.5, 0.25]\n",
    );
    expect_error(
        conductor(-0.5, 0.25, GGX, [1.0; 3]),
        ErrorCode::Scene,
        &format!(
            "{in_memory}: `material.0.roughness`: {negative} (arguments `alpha_u`, `alpha_v`)"
        ),
    );
    assert_eq!(
        message(),
        format!("{in_memory}: `material.0.roughness`: {negative} (arguments `alpha_u`, `alpha_v`)")
    );
    expect_error(
        conductor(0.25, 4.5, GGX, [1.0; 3]),
        ErrorCode::Scene,
        "must be in [0, 4]",
    );
    expect_error(
        conductor(0.25, f32::NAN, GGX, [1.0; 3]),
        ErrorCode::Scene,
        "`material.0.roughness`: element 1: must be a finite number, found NaN (arguments `alpha_u`, `alpha_v`)",
    );
    expect_error(
        conductor(0.25, 0.25, GGX, [f32::NAN, 1.0, 1.0]),
        ErrorCode::Scene,
        "`material.0.eta`: element 0: must be a finite number, found NaN (argument `eta`)",
    );
    expect_error(
        conductor(0.25, 0.25, GGX, [-1.0, 1.0, 1.0]),
        ErrorCode::Scene,
        "`material.0.eta`: must not be negative",
    );
    for bad in [2, -1] {
        expect_error(
            conductor(0.25, 0.25, bad, [1.0; 3]),
            ErrorCode::InvalidArgument,
            &format!("{bad} is not a valid beamrad_microfacet"),
        );
        // Checked even where the surface is smooth and the distribution unused.
        expect_error(
            conductor(0.0, 0.0, bad, [1.0; 3]),
            ErrorCode::InvalidArgument,
            "beamrad_microfacet",
        );
        expect_error(
            rough_glass(1.5, 0.1, 0.1, bad),
            ErrorCode::InvalidArgument,
            "beamrad_microfacet",
        );
    }
    let smooth = toml_reason(
        "[[material]]\nname = \"m\"\ntype = \"roughdielectric\"\nior = 1.5\nroughness = [0, 0]\n",
    );
    expect_error(
        rough_glass(1.5, 0.0, 0.0, GGX),
        ErrorCode::Scene,
        &format!("`material.0.roughness`: {smooth} (arguments `alpha_u`, `alpha_v`)"),
    );
    assert!(smooth.contains("must be > 0"), "{smooth}");
    expect_error(
        rough_glass(f32::NAN, 0.1, 0.1, GGX),
        ErrorCode::Scene,
        "`material.0.ior`: must be a finite number, found NaN (argument `ior`)",
    );
    expect_error(
        rough_glass(-1.0, 0.1, 0.1, GGX),
        ErrorCode::Scene,
        "`material.0.ior`: must be > 0",
    );
    let (bright, dim) = ([1.5f32, 0.5, 0.5], [0.5f32; 3]);
    expect_error(
        plastic(bright.as_ptr(), null()),
        ErrorCode::Scene,
        "`material.0.reflectance`",
    );
    expect_error(
        plastic(dim.as_ptr(), bright.as_ptr()),
        ErrorCode::Scene,
        "`material.0.specular_reflectance`",
    );
    expect_error(
        plastic(null(), null()),
        ErrorCode::InvalidArgument,
        "`reflectance` is NULL",
    );
    // Refused items were not added: the next one is material.0, and names stay unique.
    ok(plastic(dim.as_ptr(), null()));
    expect_error(
        conductor(0.1, 0.1, GGX, [1.0; 3]),
        ErrorCode::Scene,
        "`material.1.name`: duplicate name \"m\"",
    );
    // SAFETY: NULL handle and NULL name are refused before anything is read.
    unsafe {
        expect_error(
            scene::beamrad_scene_add_conductor(
                null_mut(),
                name.as_ptr(),
                eta.as_ptr(),
                k.as_ptr(),
                null(),
                0.0,
                0.0,
                GGX,
            ),
            ErrorCode::InvalidHandle,
            "scene",
        );
        expect_error(
            scene::beamrad_scene_add_rough_dielectric(s, null(), 1.5, 0.1, 0.1, GGX),
            ErrorCode::InvalidArgument,
            "`name` is NULL",
        );
        expect_error(
            scene::beamrad_scene_add_conductor(
                s,
                c"n".as_ptr(),
                null(),
                k.as_ptr(),
                null(),
                0.0,
                0.0,
                GGX,
            ),
            ErrorCode::InvalidArgument,
            "`eta` is NULL",
        );
    }
    let built = commit_and_take(s);
    assert_eq!(built.materials.len(), 1);
}

/// An environment map added through the C API is the scene file's light (the same image,
/// scale and rotation), read once; a missing or unreadable file names the file, bad values
/// name the key and argument, and a second environment of either kind is refused.
#[test]
fn environment_maps_through_the_c_api_equal_the_scene_files() {
    let dir = tempfile::tempdir().unwrap();
    let sky = write_sky(dir.path());
    let path = CString::new(sky.to_str().unwrap()).unwrap();
    let axis = [0.0f32, 2.0, 0.0];
    // SAFETY (all closures): live handles, C strings, constant arrays or NULL.
    let envmap = |s, path: &CStr, scale: f32, axis: *const f32, deg: f32| unsafe {
        scene::beamrad_scene_add_environment_map(s, path.as_ptr(), scale, axis, deg)
    };
    let constant =
        |s| unsafe { scene::beamrad_scene_add_constant_environment(s, [0.5f32; 3].as_ptr()) };
    for rotated in [true, false] {
        let s = capi_scene_head();
        let (axis_ptr, transform) = if rotated {
            (axis.as_ptr(), "transform = { rotate = [0, 2, 0, 40] }\n")
        } else {
            (null(), "")
        };
        ok(envmap(s, &path, 1.5, axis_ptr, 40.0));
        let built = commit_and_take(s);
        let file = toml_scene(&format!(
            "[[light]]\ntype = \"envmap\"\nfile = {:?}\nscale = 1.5\n{transform}",
            sky.to_str().unwrap()
        ));
        assert_eq!(built.lights, file.lights, "rotated: {rotated}");
        assert!(matches!(&built.lights[1], LightDesc::EnvironmentMap { map } if map.scale == 1.5));
    }

    // The image is read when it is added, not again at the commit.
    let copy = dir.path().join("copy.exr");
    std::fs::copy(&sky, &copy).unwrap();
    let s = capi_scene_head();
    ok(envmap(
        s,
        &CString::new(copy.to_str().unwrap()).unwrap(),
        1.0,
        null(),
        0.0,
    ));
    std::fs::remove_file(&copy).unwrap();
    let built = commit_and_take(s);
    assert!(matches!(&built.lights[1], LightDesc::EnvironmentMap { .. }));

    let s = capi_scene_head();
    let missing = dir.path().join("missing.exr");
    let missing_c = CString::new(missing.to_str().unwrap()).unwrap();
    expect_error(
        envmap(s, &missing_c, 1.0, null(), 0.0),
        ErrorCode::Scene,
        &format!(
            "`light.1.file`: {}: no such file (argument `path`)",
            missing.display()
        ),
    );
    let garbage = dir.path().join("garbage.exr");
    std::fs::write(&garbage, b"not an image").unwrap();
    expect_error(
        envmap(
            s,
            &CString::new(garbage.to_str().unwrap()).unwrap(),
            1.0,
            null(),
            0.0,
        ),
        ErrorCode::Scene,
        &format!("`light.1.file`: {}", garbage.display()),
    );
    expect_error(
        envmap(s, c"", 1.0, null(), 0.0),
        ErrorCode::Scene,
        "`light.1.file`: must not be empty",
    );
    let negative = toml_reason(&format!(
        "[[light]]\ntype = \"envmap\"\nfile = {:?}\nscale = -1\n",
        sky.to_str().unwrap()
    ));
    expect_error(
        envmap(s, &path, -1.0, null(), 0.0),
        ErrorCode::Scene,
        &format!("`light.1.scale`: {negative} (argument `scale`)"),
    );
    expect_error(
        envmap(s, &path, f32::NAN, null(), 0.0),
        ErrorCode::Scene,
        "`light.1.scale`: must be a finite number, found NaN (argument `scale`)",
    );
    expect_error(
        envmap(s, &path, 1.0, [0.0f32; 3].as_ptr(), 30.0),
        ErrorCode::Scene,
        "`light.1.transform.rotate`: the rotation axis is zero (arguments `rotation_axis`, `rotation_deg`)",
    );
    expect_error(
        envmap(s, &path, 1.0, axis.as_ptr(), f32::INFINITY),
        ErrorCode::Scene,
        "`light.1.transform.rotate`: element 3: must be a finite number",
    );
    // SAFETY: NULL handle and NULL path are refused before anything is read.
    unsafe {
        expect_error(
            scene::beamrad_scene_add_environment_map(null_mut(), path.as_ptr(), 1.0, null(), 0.0),
            ErrorCode::InvalidHandle,
            "scene",
        );
        expect_error(
            scene::beamrad_scene_add_environment_map(s, null(), 1.0, null(), 0.0),
            ErrorCode::InvalidArgument,
            "`path` is NULL",
        );
    }
    // Nothing refused was added: the map is light.1, and one environment is all a scene holds.
    ok(envmap(s, &path, 1.0, null(), 0.0));
    expect_error(
        envmap(s, &path, 1.0, null(), 0.0),
        ErrorCode::InvalidArgument,
        "at most one",
    );
    expect_error(
        constant(s),
        ErrorCode::InvalidArgument,
        "`light.1`): at most one",
    );
    let built = commit_and_take(s);
    assert_eq!(built.lights.len(), 2);

    let s = capi_scene_head();
    ok(constant(s));
    expect_error(
        envmap(s, &path, 1.0, null(), 0.0),
        ErrorCode::InvalidArgument,
        "at most one",
    );
    // SAFETY: `s` is live.
    unsafe { ok(scene::beamrad_scene_commit(s)) };
    expect_error(
        envmap(s, &path, 1.0, null(), 0.0),
        ErrorCode::WrongState,
        "committed",
    );
    // SAFETY: `s` is live.
    unsafe { ok(scene::beamrad_scene_release(s)) };
}

/// A plastic floor and a rough metal wall under an environment map (its only light), built
/// and rendered through the C API: a finite, non-negative image, lit, with the sky seen above.
#[test]
fn plastic_and_conductor_under_an_environment_map_render_through_the_c_api() {
    let dir = tempfile::tempdir().unwrap();
    let sky = CString::new(write_sky(dir.path()).to_str().unwrap()).unwrap();
    let (width, height) = (24u32, 16u32);
    let mut rgb = vec![f32::NAN; (width * height * 3) as usize];
    let mut s = null_mut();
    // SAFETY: every pointer is a live local, a C string or a constant array of the
    // documented size.
    unsafe {
        ok(scene::beamrad_scene_new(&mut s));
        let mut render = std::mem::zeroed::<RenderSettingsC>();
        ok(scene::beamrad_render_settings_default(&mut render));
        render.width = width;
        render.height = height;
        render.spp = 2;
        render.max_depth = 4;
        ok(scene::beamrad_scene_set_render(s, &render));
        let (from, to) = ([0.0f32, 1.0, -3.0], [0.0f32, 0.6, 0.0]);
        ok(scene::beamrad_scene_set_camera(
            s,
            from.as_ptr(),
            to.as_ptr(),
            null(),
            60.0,
        ));
        let mut integrator = std::mem::zeroed::<IntegratorSettingsC>();
        ok(scene::beamrad_integrator_settings_default(&mut integrator));
        integrator.volume_photons = 0;
        integrator.surface_photons = 5000;
        integrator.k = 10;
        ok(scene::beamrad_scene_set_integrator(s, &integrator));
        let (base, copper) = (
            [0.5f32, 0.25, 0.125],
            ([0.2f32, 0.92, 1.1], [3.9f32, 2.45, 2.14]),
        );
        ok(scene::beamrad_scene_add_plastic(
            s,
            c"plastic".as_ptr(),
            1.49,
            base.as_ptr(),
            null(),
            0.1,
            0.1,
            GGX,
        ));
        ok(scene::beamrad_scene_add_conductor(
            s,
            c"copper".as_ptr(),
            copper.0.as_ptr(),
            copper.1.as_ptr(),
            null(),
            0.2,
            0.05,
            BECKMANN,
        ));
        let floor = [
            -2.0f32, 0.0, -2.0, -2.0, 0.0, 2.0, 2.0, 0.0, 2.0, 2.0, 0.0, -2.0,
        ];
        let wall = [
            -0.8f32, 0.0, 0.5, 0.8, 0.0, 0.5, 0.8, 1.2, 0.5, -0.8, 1.2, 0.5,
        ];
        let quads = [0u32, 1, 2, 0, 2, 3];
        ok(scene::beamrad_scene_add_mesh(
            s,
            floor.as_ptr(),
            4,
            quads.as_ptr(),
            2,
            c"plastic".as_ptr(),
            null(),
        ));
        ok(scene::beamrad_scene_add_mesh(
            s,
            wall.as_ptr(),
            4,
            quads.as_ptr(),
            2,
            c"copper".as_ptr(),
            null(),
        ));
        let axis = [0.0f32, 1.0, 0.0];
        ok(scene::beamrad_scene_add_environment_map(
            s,
            sky.as_ptr(),
            1.0,
            axis.as_ptr(),
            30.0,
        ));
        ok(scene::beamrad_scene_commit(s));
        let mut p = null_mut();
        ok(prepared::beamrad_prepared_new(
            s,
            2,
            None,
            null_mut(),
            &mut p,
        ));
        ok(scene::beamrad_scene_release(s));
        ok(prepared::beamrad_prepared_render(
            p,
            rgb.as_mut_ptr(),
            rgb.len(),
            None,
            null_mut(),
        ));
        ok(prepared::beamrad_prepared_release(p));
    }
    assert!(
        rgb.iter().all(|v| v.is_finite() && *v >= 0.0),
        "a pixel is not finite or negative"
    );
    let mean = |rows: std::ops::Range<u32>| {
        let px = &rgb[(rows.start * width * 3) as usize..(rows.end * width * 3) as usize];
        px.iter().map(|&v| v as f64).sum::<f64>() / px.len() as f64
    };
    // The top rows see the sky; the bottom ones the lit floor and the wall.
    assert!(mean(0..2) > 0.0, "the sky is black");
    assert!(
        mean(height / 2..height) > 0.0,
        "the floor and wall are black"
    );
}
