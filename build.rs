//! Build script: Embree 3 bindings (bindgen), the OpenImageIO C++ shim (cc + pkg-config) and
//! the OpenVDB C++ shim (cc; Debian ships no openvdb.pc, so its known paths plus pkg-config
//! for the libraries it needs: TBB and Imath).
//!
//! Everything that can fail here fails with a message naming the Debian package to install,
//! because the usual cause is a missing `-dev` package, not a bug.

use std::env;
use std::path::{Path, PathBuf};

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=ffi/oiio_shim.cpp");
    println!("cargo:rerun-if-changed=ffi/oiio_shim.h");
    println!("cargo:rerun-if-changed=ffi/vdb_shim.cpp");
    println!("cargo:rerun-if-changed=ffi/vdb_shim.h");
    println!("cargo:rerun-if-env-changed=EMBREE_DIR");

    let out_dir = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    embree_bindings(&out_dir);
    oiio_shim(&out_dir);
    vdb_shim();
}

/// Generates `$OUT_DIR/embree_sys.rs` from `<embree3/rtcore.h>` and links `libembree3`.
fn embree_bindings(out_dir: &Path) {
    // Debian ships no embree3.pc, so: $EMBREE_DIR when given, else the compiler's default paths.
    let include_dirs: Vec<PathBuf> = match env::var_os("EMBREE_DIR") {
        Some(dir) => {
            let dir = PathBuf::from(dir);
            println!(
                "cargo:rustc-link-search=native={}",
                dir.join("lib").display()
            );
            vec![dir.join("include")]
        }
        None => vec![
            PathBuf::from("/usr/include"),
            PathBuf::from("/usr/local/include"),
        ],
    };
    let header = include_dirs
        .iter()
        .map(|d| d.join("embree3").join("rtcore.h"))
        .find(|h| h.is_file())
        .unwrap_or_else(|| {
            panic!(
                "beamrad: <embree3/rtcore.h> not found in {include_dirs:?}. Install Embree 3 \
                 (`apt-get install libembree-dev`) or set EMBREE_DIR to an Embree 3 install \
                 prefix containing include/embree3/rtcore.h and lib/libembree3.so"
            )
        });
    println!("cargo:rerun-if-changed={}", header.display());
    println!("cargo:rustc-link-lib=dylib=embree3");

    let mut builder = bindgen::Builder::default()
        .header(header.to_string_lossy())
        .allowlist_function("rtc.*")
        .allowlist_type("RTC.*")
        .allowlist_var("RTC.*")
        // Enum values become plain constants named as in the C header (RTC_ERROR_NONE, ...).
        .prepend_enum_name(false)
        .derive_default(true)
        .derive_copy(true)
        .derive_debug(true)
        .layout_tests(false)
        .generate_comments(false)
        .parse_callbacks(Box::new(bindgen::CargoCallbacks::new()));
    for dir in &include_dirs {
        builder = builder.clang_arg(format!("-I{}", dir.display()));
    }
    let bindings = builder.generate().unwrap_or_else(|e| {
        panic!(
            "beamrad: bindgen failed on {}: {e}. bindgen needs libclang \
             (`apt-get install libclang-dev`) and the Embree 3 headers \
             (`apt-get install libembree-dev`)",
            header.display()
        )
    });
    bindings
        .write_to_file(out_dir.join("embree_sys.rs"))
        .expect("beamrad: could not write the Embree bindings into OUT_DIR");
}

/// Compiles `ffi/oiio_shim.cpp` against OpenImageIO into `$OUT_DIR/libbeamrad_oiio.so`, a
/// shared library linked against OpenImageIO that beamrad embeds and loads when first needed.
fn oiio_shim(out_dir: &Path) {
    let oiio = pkg_config::Config::new()
        .atleast_version("2.0")
        // We print the link lines ourselves to fix their order after the shim.
        .cargo_metadata(false)
        .probe("OpenImageIO")
        .unwrap_or_else(|e| {
            panic!(
                "beamrad: OpenImageIO 2.x not found through pkg-config. Install it with \
                 `apt-get install libopenimageio-dev pkg-config`. pkg-config said: {e}"
            )
        });
    let mut build = cc::Build::new();
    build
        .cpp(true)
        .std("c++17")
        .file("ffi/oiio_shim.cpp")
        .include("ffi")
        .warnings(true);
    for dir in &oiio.include_paths {
        build.include(dir);
    }
    for (name, value) in &oiio.defines {
        build.define(name, value.as_deref());
    }
    // A shared library of its own, embedded in beamrad and loaded at the first image that
    // goes through OpenImageIO (src/image/oiio.rs): linking OpenImageIO into beamrad made
    // every process relocate its ~260 libraries at start-up.
    let objects = build.compile_intermediates();
    let so = out_dir.join("libbeamrad_oiio.so");
    let mut link = build.get_compiler().to_command();
    link.arg("-shared")
        .arg("-o")
        .arg(&so)
        .args(&objects)
        .arg("-Wl,-soname,libbeamrad_oiio.so")
        .arg("-Wl,--no-undefined");
    for dir in &oiio.link_paths {
        link.arg(format!("-L{}", dir.display()));
    }
    link.args(["-lOpenImageIO", "-lOpenImageIO_Util"]);
    let status = link.status().unwrap_or_else(|e| {
        panic!("beamrad: cannot run the C++ compiler to link the OpenImageIO shim: {e}")
    });
    assert!(
        status.success(),
        "beamrad: linking the OpenImageIO shim failed ({status}): is libopenimageio-dev complete?"
    );
}

/// Compiles `ffi/vdb_shim.cpp` against OpenVDB and links shim, openvdb and what its headers
/// call into: TBB and Imath (the `half` type). OpenVDB's headers also include Boost's (header
/// only: libboost-dev).
fn vdb_shim() {
    let header = ["/usr/include", "/usr/local/include"]
        .iter()
        .map(|d| Path::new(d).join("openvdb").join("openvdb.h"))
        .find(|h| h.is_file())
        .unwrap_or_else(|| {
            panic!(
                "beamrad: <openvdb/openvdb.h> not found in /usr/include or /usr/local/include. \
                 Install OpenVDB with `apt-get install libopenvdb-dev libboost-dev`"
            )
        });
    println!("cargo:rerun-if-changed={}", header.display());
    let probe = |name: &str| {
        pkg_config::Config::new()
            .cargo_metadata(false)
            .probe(name)
            .unwrap_or_else(|e| {
                panic!(
                    "beamrad: {name} (needed by OpenVDB) not found through pkg-config. Install \
                     it with `apt-get install libopenvdb-dev pkg-config`. pkg-config said: {e}"
                )
            })
    };
    let (tbb, imath) = (probe("tbb"), probe("Imath"));
    let mut build = cc::Build::new();
    build
        .cpp(true)
        .std("c++17")
        .file("ffi/vdb_shim.cpp")
        .include("ffi")
        .warnings(true)
        // OpenVDB 10's own headers trip -Wunused-parameter and friends.
        .flag_if_supported("-Wno-unused-parameter");
    for lib in [&tbb, &imath] {
        for dir in &lib.include_paths {
            build.include(dir);
        }
    }
    build.cpp_link_stdlib(None).compile("vdb_shim");
    for lib in [&tbb, &imath] {
        for dir in &lib.link_paths {
            println!("cargo:rustc-link-search=native={}", dir.display());
        }
    }
    println!("cargo:rustc-link-lib=dylib=openvdb");
    for lib in [&tbb, &imath] {
        for name in &lib.libs {
            println!("cargo:rustc-link-lib=dylib={name}");
        }
    }
    println!("cargo:rustc-link-lib=dylib=stdc++");
}
