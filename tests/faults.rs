//! Faults (issue 8, docs/robustness.md): renders that cannot fit in memory, outputs that
//! cannot be written (read-only, under a file, disk full), SIGINT during a render, a mesh
//! file truncated mid-way, an Embree device that cannot be created. Each gives one clear
//! `error:` line and the exit code of ../shared/cli.md, and nothing on disk is lost.

use std::ffi::{CStr, CString};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::ptr::null_mut;
use std::time::{Duration, Instant};

use beamrad::capi::{self as c, prepared, scene, ErrorCode};

fn beamrad_cmd(args: &[&str], cwd: &Path) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_beamrad"));
    cmd.args(args).current_dir(cwd);
    cmd
}

fn run(args: &[&str], cwd: &Path) -> Output {
    beamrad_cmd(args, cwd).output().expect("run beamrad")
}

fn scene(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes")
        .join(name)
        .to_string_lossy()
        .into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Exactly one line, `error: ...`, no panic.
fn one_error_line(o: &Output) -> String {
    let err = stderr(o);
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "expected one error line, got:\n{err}");
    assert!(lines[0].starts_with("error: "), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    lines[0].to_string()
}

/// Files in `dir` whose names mark them as temporaries of an interrupted or failed write.
fn temporaries(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter(|p| p.to_string_lossy().contains(".tmp-"))
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn photon_counts_that_cannot_fit_are_refused_before_allocation() {
    let dir = tempfile::tempdir().unwrap();
    let start = Instant::now();
    let o = run(
        &[
            "render",
            &scene("smoky-box.toml"),
            "--set",
            "integrator.volume_photons=4000000000",
            "-o",
            "out.exr",
        ],
        dir.path(),
    );
    let line = one_error_line(&o);
    assert_eq!(o.status.code(), Some(2), "{line}");
    // 4e9 photons at the plan's bytes per photon (map and disc hierarchy): hundreds of GiB.
    let expect = 4e9
        * (beamrad::plan::BYTES_PER_PHOTON + beamrad::plan::BYTES_PER_DISC_NODE) as f64
        / (1u64 << 30) as f64;
    let (gib, _) = estimate_and_limit(&line);
    assert!(
        gib >= expect && gib < 1.2 * expect,
        "{line}: expected about {expect:.1} GiB"
    );
    eprintln!("refused after {:?}", start.elapsed());
    assert!(!dir.path().join("out.exr").exists());
}

#[test]
fn image_sizes_that_cannot_fit_are_refused_before_allocation() {
    let dir = tempfile::tempdir().unwrap();
    let start = Instant::now();
    // 32768 x 32768 pixels of 24 bytes: 24 GiB, refused under an 8 GiB cap whatever the
    // machine has.
    let o = beamrad_cmd(
        &[
            "render",
            &scene("lit-plane.toml"),
            "--set",
            "render.width=32768",
            "--set",
            "render.height=32768",
            "--spp",
            "100000",
            "-o",
            "out.exr",
        ],
        dir.path(),
    )
    .env(beamrad::plan::MEMORY_LIMIT_VAR, (8u64 << 30).to_string())
    .output()
    .unwrap();
    let line = one_error_line(&o);
    assert_eq!(o.status.code(), Some(2), "{line}");
    assert!(
        line.contains("24.0 GiB") && line.contains("8.0 GiB"),
        "{line}"
    );
    eprintln!("refused after {:?}", start.elapsed());
}

#[test]
fn c_api_refuses_a_render_that_cannot_fit() {
    let path = CString::new(scene("smoky-box.toml")).unwrap();
    let key = CString::new("integrator.volume_photons").unwrap();
    let value = CString::new("4000000000").unwrap();
    let (keys, values) = ([key.as_ptr()], [value.as_ptr()]);
    let mut s = null_mut();
    // SAFETY: valid C strings and arrays of one pointer each; `s` is writable.
    let code = unsafe {
        scene::beamrad_scene_load(path.as_ptr(), keys.as_ptr(), values.as_ptr(), 1, &mut s)
    };
    assert_eq!(code, ErrorCode::Ok);
    let mut p = null_mut();
    // SAFETY: `s` is the live scene loaded above; no progress callback; `p` is writable.
    let code = unsafe { prepared::beamrad_prepared_new(s, 1, None, null_mut(), &mut p) };
    assert_eq!(code, ErrorCode::OutOfMemory);
    assert!(p.is_null());
    // SAFETY: the message is a NUL-terminated string owned by this thread's error slot.
    let message = unsafe { CStr::from_ptr(c::beamrad_last_error_message()) }
        .to_string_lossy()
        .into_owned();
    assert!(message.contains("GiB"), "{message}");
    // SAFETY: releases the reference taken by `beamrad_scene_load`.
    assert_eq!(unsafe { scene::beamrad_scene_release(s) }, ErrorCode::Ok);
}

/// An address-space limit like the issue-19 host's (`ulimit -v 1500000` there; here 1200000
/// KiB, about 1.14 GiB, of which libraries, Embree's device and the worker threads take about
/// 0.55 since OpenImageIO is loaded only when an image goes through it): too little for the
/// 20M-photon scene's 0.75 GiB tracer buffer.
const ULIMIT_V_KIB: u64 = 1_200_000;

/// `beamrad ARGS` run under `ulimit -v ULIMIT_V_KIB` (the limit applies to the child alone).
fn run_under_ulimit_v<S: AsRef<std::ffi::OsStr>>(
    args: &[S],
    cwd: &Path,
    env: &[(&str, &str)],
) -> Output {
    let mut cmd = Command::new("sh");
    cmd.arg("-c")
        .arg(format!("ulimit -v {ULIMIT_V_KIB} && exec \"$0\" \"$@\""))
        .arg(env!("CARGO_BIN_EXE_beamrad"))
        .args(args)
        .current_dir(cwd);
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("run beamrad under ulimit -v")
}

/// `beamrad render` of the issue-19 scene: the smoky box with 20M volume photons.
fn twenty_million_photons() -> Vec<String> {
    [
        "render",
        &scene("smoky-box.toml"),
        "--set",
        "integrator.volume_photons=20000000",
        "-o",
        "out.exr",
    ]
    .map(String::from)
    .to_vec()
}

/// The GiB figures of "needs about X GiB ... but only Y GiB".
fn estimate_and_limit(line: &str) -> (f64, f64) {
    let after = |word: &str| -> f64 {
        line.split(word)
            .nth(1)
            .and_then(|r| r.split(" GiB").next())
            .and_then(|n| n.trim().parse().ok())
            .unwrap_or_else(|| panic!("no `{word}` GiB figure in {line}"))
    };
    (after("about "), after("only "))
}

#[test]
fn a_render_beyond_the_address_space_limit_is_refused_with_the_estimate() {
    // 20M volume photons: about 2.4 GiB planned, against 1.4 GiB of address space. Before
    // RLIMIT_AS was read, the tracer's 800 MB buffer aborted the process (exit 134).
    let dir = tempfile::tempdir().unwrap();
    let start = Instant::now();
    let o = run_under_ulimit_v(&twenty_million_photons(), dir.path(), &[]);
    let line = one_error_line(&o);
    assert_eq!(o.status.code(), Some(2), "{line}");
    assert!(line.contains("RLIMIT_AS"), "{line}");
    let (need, left) = estimate_and_limit(&line);
    assert!((2.3..2.6).contains(&need), "{line}");
    assert!(
        left > 0.0 && left < ULIMIT_V_KIB as f64 / (1u64 << 20) as f64,
        "{line}"
    );
    // Refused before tracing: in well under the seconds 20M photons take.
    assert!(
        start.elapsed() < Duration::from_secs(10),
        "{:?}",
        start.elapsed()
    );
    assert!(!dir.path().join("out.exr").exists());
}

#[test]
fn an_allocation_that_fails_anyway_exits_2_with_its_size_and_the_estimate() {
    // With the refusal off (BEAMRAD_MEMORY_LIMIT=off), the scene reaches its first
    // large allocation, the tracer's 800 MB buffer, which fails under the limit: exit 2 with
    // the buffer's size and the estimate, where it used to abort (exit 134).
    let dir = tempfile::tempdir().unwrap();
    let off = [(beamrad::plan::MEMORY_LIMIT_VAR, "off")];
    let o = run_under_ulimit_v(&twenty_million_photons(), dir.path(), &off);
    let line = one_error_line(&o);
    assert_eq!(o.status.code(), Some(2), "{line}");
    assert!(
        line.contains("cannot allocate 800000320 bytes") && line.contains("traced volume photons"),
        "{line}"
    );
    assert!(line.contains("RLIMIT_AS"), "{line}");
    assert!(line.contains("needs about 2.4 GiB"), "{line}");
    // The image: 32768 x 32768 pixels of 12 bytes, allocated when rendering starts.
    let o = run_under_ulimit_v(
        &[
            "render",
            &scene("lit-plane.toml"),
            "--set",
            "render.width=32768",
            "--set",
            "render.height=32768",
            "-o",
            "out.exr",
        ],
        dir.path(),
        &off,
    );
    let line = one_error_line(&o);
    assert_eq!(o.status.code(), Some(2), "{line}");
    assert!(
        line.contains("cannot allocate 12884901888 bytes") && line.contains("for the image"),
        "{line}"
    );
    assert!(!dir.path().join("out.exr").exists());
}

/// A small tmpfs at `dir` (we run as root in CI); `None` with a note when mounting fails.
fn mount_tmpfs(dir: &Path, options: &str) -> Option<()> {
    std::fs::create_dir_all(dir).unwrap();
    let status = Command::new("mount")
        .args(["-t", "tmpfs", "-o", options, "tmpfs"])
        .arg(dir)
        .stderr(Stdio::null())
        .status();
    if status.is_ok_and(|s| s.success()) {
        Some(())
    } else {
        eprintln!(
            "note: cannot mount a tmpfs at {} (not root?): case skipped",
            dir.display()
        );
        None
    }
}

fn unmount(dir: &Path) {
    let _ = Command::new("umount").arg(dir).status();
}

#[test]
fn unwritable_outputs_are_refused_before_rendering() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("a-file"), b"x").unwrap();
    let lit = scene("lit-plane.toml");
    // A path under a file.
    let o = run(&["render", &lit, "-o", "a-file/out.exr"], dir.path());
    let line = one_error_line(&o);
    assert_eq!(o.status.code(), Some(2), "{line}");
    assert!(line.contains("a-file/out.exr"), "{line}");
    // A read-only file system (a read-only tmpfs; /proc, where no file can be created, when
    // mounting is not allowed). Root ignores permission bits, so a chmod'ed folder is no test.
    let ro = dir.path().join("ro");
    let target = if mount_tmpfs(&ro, "ro,size=64k").is_some() {
        ro.join("out.exr")
    } else {
        PathBuf::from("/proc/beamrad-robustness-out.exr")
    };
    let target_s = target.to_string_lossy().into_owned();
    let o = run(
        &["render", &lit, "-o", &target_s, "--stats", "s.json"],
        dir.path(),
    );
    if ro.join("out.exr") == target {
        unmount(&ro);
    }
    let line = one_error_line(&o);
    assert_eq!(o.status.code(), Some(2), "{line}");
    assert!(
        line.contains(&target_s) && line.contains("creating a file"),
        "{line}"
    );
    // Refused before the render: no stats were written either.
    assert!(!dir.path().join("s.json").exists());
}

#[test]
fn disk_full_keeps_the_previous_file_and_leaves_no_temporary() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full");
    if mount_tmpfs(&full, "size=64k").is_none() {
        return;
    }
    let result = std::panic::catch_unwind(|| {
        for ext in ["exr", "pfm", "png", "hdr"] {
            let out = full.join(format!("out.{ext}"));
            std::fs::write(&out, b"previous").unwrap();
            // Fill the file system to the last block.
            let filler = full.join("filler");
            let _ = std::fs::write(&filler, vec![7u8; 1 << 20]);
            let o = run(
                &[
                    "render",
                    &scene("lit-plane.toml"),
                    "--set",
                    "render.width=64",
                    "--set",
                    "render.height=64",
                    "-o",
                    &out.to_string_lossy(),
                    "--quiet",
                ],
                dir.path(),
            );
            let _ = std::fs::remove_file(&filler);
            let line = one_error_line(&o);
            assert_eq!(o.status.code(), Some(1), "{ext}: {line}");
            assert!(line.contains(&format!("out.{ext}")), "{ext}: {line}");
            assert_eq!(std::fs::read(&out).unwrap(), b"previous", "{ext}");
            assert!(
                temporaries(&full).is_empty(),
                "{ext}: {:?}",
                temporaries(&full)
            );
            eprintln!("disk full, .{ext}: {line}");
        }
    });
    unmount(&full);
    if let Err(e) = result {
        std::panic::resume_unwind(e);
    }
}

/// Spawns a render, waits `after`, sends SIGINT, and returns the output and how long the
/// process took to stop after the signal.
fn interrupt(args: &[&str], cwd: &Path, after: Duration) -> (Output, Duration) {
    let child = beamrad_cmd(args, cwd)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(after);
    let pid = child.id() as i32;
    let sent = Instant::now();
    // SAFETY: `kill` has no memory-safety preconditions; `pid` is our own live child.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGINT) }, 0);
    let o = child.wait_with_output().unwrap();
    (o, sent.elapsed())
}

#[test]
fn sigint_during_a_render_exits_130_and_keeps_the_previous_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.exr");
    // During the pixel loop (path reference, a few seconds of work) and during photon tracing
    // (twenty million photons to trace before any pixel).
    for (label, args) in [
        (
            "render",
            vec!["--estimator", "path", "--set", "integrator.path_spp=4096"],
        ),
        (
            "photon tracing",
            vec![
                "--estimator",
                "beam",
                "--set",
                "integrator.volume_photons=20000000",
            ],
        ),
    ] {
        std::fs::write(&out, b"previous").unwrap();
        let scene_path = scene("smoky-box.toml");
        let mut a = vec![
            "render",
            &scene_path,
            "--set",
            "render.width=96",
            "--set",
            "render.height=96",
            "--threads",
            "2",
            "-o",
            "out.exr",
            "--stats",
            "s.json",
        ];
        a.extend(args.iter().copied());
        let (o, stop) = interrupt(&a, dir.path(), Duration::from_millis(1500));
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(130), "{label}: {err}");
        assert!(err.contains("error: interrupted"), "{label}: {err}");
        assert_eq!(std::fs::read(&out).unwrap(), b"previous", "{label}");
        assert!(!dir.path().join("s.json").exists(), "{label}");
        assert!(temporaries(dir.path()).is_empty(), "{label}");
        eprintln!("SIGINT during {label}: stopped {stop:?} after the signal");
    }
}

#[test]
fn truncated_mesh_files_are_refused_with_the_key_and_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/scene/testdata");
    let ply = std::fs::read(data.join("quad_binary.ply")).unwrap();
    let header_end = ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let cases: Vec<(&str, Vec<u8>)> = vec![
        // Cut inside the vertex data, inside the face list, inside the header.
        ("cut.ply", ply[..header_end + 20].to_vec()),
        ("cut-faces.ply", ply[..ply.len() - 3].to_vec()),
        ("cut-header.ply", ply[..40].to_vec()),
        // An OBJ cut in the middle of its face line refers to vertices that are not there.
        (
            "cut.obj",
            b"v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\nf 1 2 1".to_vec(),
        ),
        ("cut-vertices.obj", b"v 0 0 0\nv 1 0\nf 1 2 3\n".to_vec()),
    ];
    for (name, bytes) in cases {
        std::fs::write(dir.path().join(name), bytes).unwrap();
        let text = format!(
            "[render]\nwidth = 4\nheight = 4\n[camera]\nfrom = [0, 0, -3]\nto = [0, 0, 0]\n\
             fov = 40\n[integrator]\nestimator = \"path\"\npath_spp = 1\n\
             [[shape]]\ntype = \"mesh\"\nfile = \"{name}\"\n\
             [[light]]\ntype = \"point\"\nposition = [0, 0, -1]\nintensity = [1, 1, 1]\n"
        );
        std::fs::write(dir.path().join("s.toml"), text).unwrap();
        let o = run(&["render", "s.toml", "-o", "o.exr", "--quiet"], dir.path());
        if name == "cut.obj" {
            // Cut at a line boundary the file is a valid, smaller mesh: it renders.
            assert!(o.status.success(), "{name}: {}", stderr(&o));
            continue;
        }
        let line = one_error_line(&o);
        assert_eq!(o.status.code(), Some(2), "{name}: {line}");
        assert!(
            line.contains("shape.0.file") && line.contains(name),
            "{name}: {line}"
        );
        eprintln!("{name}: {line}");
    }
}

#[test]
fn embree_device_errors_are_reported() {
    // Embree refuses a malformed configuration: `rtcNewDevice` returns NULL.
    let Err(e) = beamrad::embree::Device::with_config("threads=abc") else {
        panic!("Embree accepted threads=abc");
    };
    assert!(e.to_string().contains("threads=abc"), "{e}");
    assert!(beamrad::embree::Device::with_config("threads=1").is_ok());
    // Through the CLI (BEAMRAD_EMBREE_CONFIG): an internal failure, exit 1, one line.
    let dir = tempfile::tempdir().unwrap();
    let o = beamrad_cmd(
        &["render", &scene("lit-plane.toml"), "-o", "o.exr"],
        dir.path(),
    )
    .env(beamrad::embree::CONFIG_VAR, "threads=abc")
    .output()
    .unwrap();
    let line = one_error_line(&o);
    assert_eq!(o.status.code(), Some(1), "{line}");
    assert!(
        line.contains("Embree") && line.contains("threads=abc"),
        "{line}"
    );
    assert!(!dir.path().join("o.exr").exists());
}
