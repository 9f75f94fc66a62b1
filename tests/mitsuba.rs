//! The Mitsuba XML reader (issue 17): XML scenes and their hand-written TOML twins give the
//! same `Scene` and bit-identical images; every mapping that converts a value is checked
//! against its formula; every refusal names the file, line and element.

use std::path::{Path, PathBuf};

use beamrad::math::{atan, tan};
use beamrad::render::{render, RenderOptions};
use beamrad::scene::{self, Geometry, LightDesc, Loaded, Override, Scene, SceneError};

fn manifest() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn sets(overrides: &[(&str, &str)]) -> Vec<Override> {
    overrides
        .iter()
        .map(|(k, v)| Override {
            key: k.to_string(),
            value: v.to_string(),
        })
        .collect()
}

fn read(path: &Path, overrides: &[(&str, &str)]) -> Loaded {
    scene::read_file(path, None, &sets(overrides)).unwrap_or_else(|e| panic!("{e}"))
}

/// Every field but `source`.
fn assert_same_scene(a: &Scene, b: &Scene) {
    assert_eq!(a.render, b.render);
    assert_eq!(a.camera, b.camera);
    assert_eq!(a.integrator, b.integrator);
    assert_eq!(a.media, b.media);
    assert_eq!(a.global_medium, b.global_medium);
    assert_eq!(a.materials, b.materials);
    assert_eq!(a.shapes.len(), b.shapes.len());
    for (i, (x, y)) in a.shapes.iter().zip(&b.shapes).enumerate() {
        assert_eq!(x, y, "shape {i}");
    }
    assert_eq!(a.lights, b.lights);
}

fn assert_same_image(a: &Scene, b: &Scene) {
    let options = RenderOptions {
        threads: Some(2),
        ..Default::default()
    };
    let ia = render(a, &options).unwrap().image;
    let ib = render(b, &options).unwrap().image;
    assert_eq!((ia.width, ia.height), (ib.width, ib.height));
    let bits = |v: &beamrad::math::Vec3| v.to_array().map(f32::to_bits);
    assert!(
        ia.pixels
            .iter()
            .zip(&ib.pixels)
            .all(|(p, q)| bits(p) == bits(q)),
        "images differ"
    );
    assert!(
        ia.pixels.iter().any(|p| p.max_element() > 0.0),
        "a black image"
    );
}

#[test]
fn the_smoky_box_reads_as_its_toml_twin() {
    let xml = read(&manifest().join("scenes/smoky-box-mitsuba.xml"), &[]);
    let toml = read(
        &manifest().join("tests/mitsuba/smoky-box-mitsuba.toml"),
        &[],
    );
    assert_same_scene(&xml.scene, &toml.scene);
    assert_eq!(xml.format, scene::Format::Mitsuba);
    assert_eq!(xml.output_extension, Some("exr"));
    // The one approximation the docs promise: the caustic map (the radius rule is Mitsuba's).
    let warnings: Vec<&str> = xml
        .notes
        .iter()
        .filter(|n| n.warning)
        .map(|n| n.text.as_str())
        .collect();
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(warnings[0].contains("caustic"), "{warnings:?}");
    assert_eq!(
        xml.scene.integrator.radius_rule,
        scene::RadiusRule::AreaRatio
    );
}

#[test]
fn the_smoky_box_renders_bit_for_bit_as_its_toml_twin() {
    let small = [
        ("render.width", "20"),
        ("render.height", "16"),
        ("integrator.volume_photons", "4000"),
        ("integrator.surface_photons", "2000"),
    ];
    let xml_path = manifest().join("scenes/smoky-box-mitsuba.xml");
    let toml_path = manifest().join("tests/mitsuba/smoky-box-mitsuba.toml");
    for estimator in ["\"beam\"", "\"path\""] {
        let mut o = small.to_vec();
        o.push(("integrator.estimator", estimator));
        o.push(("integrator.path_spp", "2"));
        let a = read(&xml_path, &o).scene;
        let b = read(&toml_path, &o).scene;
        assert_same_scene(&a, &b);
        assert_same_image(&a, &b);
    }
}

#[test]
fn a_mitsuba_3_scene_reads_and_renders_as_its_toml_twin() {
    let xml = read(&manifest().join("tests/mitsuba/spot-v3.xml"), &[]);
    let toml = read(&manifest().join("tests/mitsuba/spot-v3.toml"), &[]);
    assert_same_scene(&xml.scene, &toml.scene);
    assert_same_image(&xml.scene, &toml.scene);
    assert_eq!(xml.output_extension, Some("pfm"));
    // The conductor is one-sided in Mitsuba; beamrad's mirror is not.
    assert!(xml
        .notes
        .iter()
        .any(|n| n.warning && n.element.contains("conductor")));
}

/// Renders `scene` and checks every pixel is finite and non-negative.
fn render_checked(scene: &Scene) -> beamrad::image::Image {
    let image = render(scene, &RenderOptions::default()).unwrap().image;
    assert!(image
        .pixels
        .iter()
        .all(|p| p.is_finite() && p.min_element() >= 0.0));
    image
}

/// A 0.6 scene around `body` (a camera looking along +z from the origin, 8x6 pixels, a
/// point light), with `body` starting on line 4.
fn scene06(body: &str) -> String {
    format!(
        "<scene version=\"0.6.0\">\n<sensor type=\"perspective\"><film type=\"hdrfilm\"><integer \
         name=\"width\" value=\"8\"/><integer name=\"height\" value=\"6\"/></film></sensor>\n\
         <emitter type=\"point\"><point name=\"position\" x=\"0\" y=\"0\" z=\"2\"/></emitter>\n\
         {body}\n</scene>\n"
    )
}

fn parse(text: &str, overrides: &[(&str, &str)]) -> Result<Loaded, SceneError> {
    scene::read_str(
        text,
        &manifest().join("tests/mitsuba/t.xml"),
        None,
        &sets(overrides),
    )
}

fn ok(text: &str) -> Loaded {
    parse(text, &[]).unwrap_or_else(|e| panic!("{e}"))
}

/// Refused at `line`, with `needle` in the message, naming the file and line.
#[track_caller]
fn refused(text: &str, overrides: &[(&str, &str)], line: usize, needle: &str) {
    let e = parse(text, overrides).expect_err("refused");
    let shown = e.to_string();
    assert!(shown.contains(needle), "{shown}");
    assert!(shown.contains("t.xml"), "{shown}");
    assert_eq!(e.location.map(|l| l.0), Some(line), "{shown}");
    assert!(!shown.contains('\n'), "one line: {shown}");
}

#[test]
fn every_unsupported_element_is_refused_with_its_line() {
    let cases: &[(&str, &str)] = &[
        (
            r#"<shape type="sphere"><bsdf type="diffuse"><texture name="reflectance" type="volume"/></bsdf></shape>"#,
            "texture type \"volume\" is not supported",
        ),
        (
            r#"<shape type="sphere"><bsdf type="blendbsdf"/></shape>"#,
            "BSDF type \"blendbsdf\" is not supported",
        ),
        (
            r#"<shape type="sphere"><bsdf type="roughplastic"><boolean name="nonlinear" value="true"/></bsdf></shape>"#,
            "nonlinear plastic",
        ),
        (r#"<emitter type="envmap"/>"#, "needs a `filename`"),
        (r#"<emitter type="sunsky"/>"#, "no sky model"),
        (
            r#"<emitter type="directional"><vector name="direction" x="0" y="0" z="0"/></emitter>"#,
            "direction is zero",
        ),
        (
            r#"<medium type="heterogeneous" id="m"/><shape type="cube"><ref name="interior" id="m"/></shape>"#,
            "needs a `density` gridvolume",
        ),
        (
            r#"<medium type="homogeneous" id="m"><string name="material" value="Ketchup"/></medium><shape type="cube"><ref name="interior" id="m"/></shape>"#,
            "preset medium",
        ),
        (
            r#"<medium type="homogeneous" id="m"><rgb name="sigmaA" value="1"/></medium><shape type="cube"><ref name="interior" id="m"/></shape>"#,
            "give both sigmaA and sigmaS",
        ),
        (
            r#"<medium type="homogeneous" id="m"><rgb name="sigmaA" value="1"/><rgb name="sigmaS" value="1"/><phase type="rayleigh"/></medium><shape type="cube"><ref name="interior" id="m"/></shape>"#,
            "phase function \"rayleigh\"",
        ),
        (
            r#"<shape type="serialized"><string name="filename" value="a.serialized"/></shape>"#,
            "no maintained Rust reader",
        ),
        (r#"<shape type="cylinder"/>"#, "shape type \"cylinder\""),
        (r#"<shape type="shapegroup"/>"#, "shape type \"shapegroup\""),
        (
            r#"<shape type="sphere"><transform name="toWorld"><scale x="2"/></transform></shape>"#,
            "an ellipsoid is not supported",
        ),
        (
            r#"<shape type="sphere"><animation name="toWorld"/></shape>"#,
            "animated transforms",
        ),
        (
            r#"<shape type="sphere"><float name="radiuss" value="1"/></shape>"#,
            "unknown or unsupported parameter `radiuss`",
        ),
        (
            r#"<shape type="sphere"><transform name="to_world"/></shape>"#,
            "camelCase",
        ),
        (
            r#"<shape type="sphere"><float name="radius" value="$r"/></shape>"#,
            "`$r` is not defined",
        ),
        (
            r#"<shape type="sphere"><ref id="nothing"/></shape>"#,
            "no element has id",
        ),
        (r#"<foo/>"#, "unknown element <foo>"),
        (
            r#"<integrator type="bdpt"/>"#,
            "integrator \"bdpt\" is not supported",
        ),
        (
            r#"<integrator type="path"><boolean name="hideEmitters" value="true"/></integrator>"#,
            "hideEmitters is not supported",
        ),
        (
            r#"<integrator type="volpath"><integer name="maxDepth" value="1"/></integrator>"#,
            "maxDepth 1",
        ),
        (
            r#"<medium type="homogeneous" id="m"><rgb name="sigmaA" value="1"/><rgb name="sigmaS" value="1"/></medium><shape type="rectangle"><ref name="interior" id="m"/></shape>"#,
            "a rectangle or disk encloses nothing",
        ),
        (
            r#"<shape type="sphere"><bsdf type="null"/><emitter type="area"/></shape>"#,
            "a null BSDF on an emitting shape",
        ),
        (
            r#"<shape type="sphere"><bsdf type="diffuse"><spectrum name="reflectance" value="400:0.1, 700:0.5"/></bsdf></shape>"#,
            "beamrad renders RGB",
        ),
        (
            r#"<shape type="sphere"><bsdf type="diffuse"><blackbody name="reflectance" temperature="3000"/></bsdf></shape>"#,
            "black-body",
        ),
        (r#"<sensor type="perspective"/>"#, "a second <sensor>"),
        (
            r#"<shape type="obj"><string name="filename" value="missing.obj"/></shape>"#,
            "cannot read mesh",
        ),
        (r#"<include filename="no-such-file.xml"/>"#, "cannot read"),
        (
            r#"<shape type="sphere"><bsdf type="diffuse"><rgb name="reflectance" value="1.5, 0, 0"/></bsdf></shape>"#,
            "must be in [0, 1] per channel",
        ),
        (
            r#"<medium type="homogeneous" id="m"><rgb name="sigmaA" value="1"/><rgb name="sigmaS" value="1"/><phase type="hg"><float name="g" value="1"/></phase></medium><shape type="cube"><ref name="interior" id="m"/><bsdf type="null"/></shape>"#,
            "must be in (-1, 1)",
        ),
    ];
    for (body, needle) in cases {
        refused(&scene06(body), &[], 4, needle);
    }
}

#[test]
fn shared_validation_errors_name_the_xml_element_and_the_key() {
    let text = scene06(
        "<medium type=\"homogeneous\" id=\"m\"><rgb name=\"sigmaA\" value=\"1\"/><rgb \
         name=\"sigmaS\" value=\"1\"/>\n<phase type=\"hg\">\n<float name=\"g\" value=\"-1\"/>\
         </phase></medium><shape type=\"cube\"><ref name=\"interior\" id=\"m\"/><bsdf \
         type=\"null\"/></shape>",
    );
    let e = parse(&text, &[]).unwrap_err();
    assert_eq!(e.key, "<float name=\"g\">");
    assert_eq!(e.location, Some((6, 1)));
    assert!(e.reason.contains("(beamrad's `medium.0.g`)"), "{e}");
}

#[test]
fn scene_level_refusals() {
    let no_sensor = "<scene version=\"0.6.0\">\n<emitter type=\"point\"/>\n</scene>";
    refused(no_sensor, &[], 1, "no <sensor>");
    let no_light = "<scene version=\"0.6.0\">\n<sensor type=\"perspective\"/>\n</scene>";
    refused(no_light, &[], 1, "no emitter");
    let mirrored = scene06("").replace(
        "<sensor type=\"perspective\">",
        "<sensor type=\"perspective\"><transform name=\"toWorld\"><scale x=\"-1\"/></transform>",
    );
    refused(&mirrored, &[], 2, "mirrors the image");
    let ortho = scene06("").replace("perspective", "orthographic");
    refused(&ortho, &[], 2, "pinhole perspective camera");
    let crop = scene06("").replace(
        "value=\"6\"/>",
        "value=\"6\"/><integer name=\"cropWidth\" value=\"4\"/>",
    );
    refused(&crop, &[], 2, "a crop window");
    let ldr = scene06("").replace("hdrfilm", "ldrfilm");
    refused(&ldr, &[], 2, "linear images");
    let dup = scene06(r#"<bsdf type="diffuse" id="a"/><bsdf type="diffuse" id="a"/>"#);
    refused(&dup, &[], 4, "duplicate id \"a\"");
    refused(
        "<scene version=\"0.6.0\">\n<shape>\n</scene>",
        &[],
        3,
        "XML syntax error",
    );
    refused("<scene version=\"1.0.0\"/>", &[], 1, "0.4-0.6 and 2-3");
    let e = parse(&scene06(""), &[("$unused", "1")]).unwrap_err();
    assert!(e.reason.contains("never uses `$unused`"), "{e}");
    // A --set value is checked like the file's and says where it came from.
    let e = parse(&scene06(""), &[("render.width", "0")]).unwrap_err();
    assert!(e.reason.contains("--set render.width=0"), "{e}");
}

#[test]
fn includes_defaults_aliases_and_defines() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("materials.xml"),
        "<scene version=\"3.0.0\">\n<default name=\"refl\" value=\"0.25\"/>\n<bsdf \
         type=\"diffuse\" id=\"grey\"><rgb name=\"reflectance\" value=\"$refl\"/></bsdf>\n<alias \
         id=\"grey\" as=\"gray\"/>\n</scene>",
    )
    .unwrap();
    let main = dir.path().join("main.xml");
    std::fs::write(
        &main,
        scene06(
            "<include filename=\"materials.xml\"/><default name=\"r\" value=\"0.5\"/><shape \
             type=\"sphere\"><float name=\"radius\" value=\"$r\"/><ref id=\"gray\"/></shape>",
        ),
    )
    .unwrap();
    let s = read(&main, &[]).scene;
    assert_eq!(
        s.shapes[0].geometry,
        Geometry::Sphere {
            center: beamrad::math::Vec3::ZERO,
            radius: 0.5
        }
    );
    assert_eq!(s.materials[0].name, "grey");
    let s = read(&main, &[("$r", "2"), ("$refl", "0.75")]).scene;
    assert_eq!(
        s.shapes[0].geometry,
        Geometry::Sphere {
            center: beamrad::math::Vec3::ZERO,
            radius: 2.0
        }
    );
    assert_eq!(
        s.materials[0].kind,
        scene::MaterialKind::Diffuse {
            reflectance: beamrad::math::Vec3::splat(0.75).into()
        }
    );
    // An error inside the included file names that file and its line.
    std::fs::write(
        dir.path().join("materials.xml"),
        "<scene version=\"3.0.0\">\n\n<bsdf type=\"bumpmap\" id=\"gray\"/>\n</scene>",
    )
    .unwrap();
    let e = scene::read_file(&main, None, &[]).unwrap_err();
    assert!(e.file.ends_with("materials.xml"), "{e}");
    assert_eq!(e.location, Some((3, 1)));
    // A file that includes itself.
    std::fs::write(&main, scene06("<include filename=\"main.xml\"/>")).unwrap();
    let e = scene::read_file(&main, None, &[]).unwrap_err();
    assert!(e.reason.contains("includes itself"), "{e}");
}

/// The vertical field of view for a `fov` along `axis` of a `w`x`h` film.
fn vertical_fov(fov: &str, axis: Option<&str>, w: u32, h: u32) -> f32 {
    let axis = axis.map_or(String::new(), |a| {
        format!("<string name=\"fovAxis\" value=\"{a}\"/>")
    });
    let text = scene06("").replace(
        "<sensor type=\"perspective\">",
        &format!("<sensor type=\"perspective\">{fov}{axis}"),
    );
    let text = text
        .replace("value=\"8\"", &format!("value=\"{w}\""))
        .replace("value=\"6\"", &format!("value=\"{h}\""));
    ok(&text).scene.camera.fov_deg
}

#[test]
fn fields_of_view_convert_to_vertical() {
    let fov = r#"<float name="fov" value="60"/>"#;
    let t = tan((30f64).to_radians());
    let deg = |tan_half: f64| (2.0 * atan(tan_half)).to_degrees() as f32;
    assert_eq!(vertical_fov(fov, Some("y"), 40, 20), 60.0);
    assert_eq!(vertical_fov(fov, None, 40, 20), deg(t / 2.0));
    assert_eq!(vertical_fov(fov, Some("x"), 40, 20), deg(t / 2.0));
    assert_eq!(vertical_fov(fov, Some("smaller"), 40, 20), 60.0);
    assert_eq!(vertical_fov(fov, Some("larger"), 40, 20), deg(t / 2.0));
    assert_eq!(vertical_fov(fov, Some("smaller"), 20, 40), deg(t * 2.0));
    // The diagonal: tan(v/2) = tan(d/2) h / sqrt(w^2 + h^2).
    assert_eq!(
        vertical_fov(fov, Some("diagonal"), 30, 40),
        deg(t * 40.0 / 50.0)
    );
    // Mitsuba's default: a 50 mm lens on 35 mm film, along the diagonal.
    let d = (36f64 * 36.0 + 24.0 * 24.0).sqrt() / 100.0;
    let v = vertical_fov("", None, 30, 40);
    assert!((v - deg(d * 40.0 / 50.0)).abs() < 1e-5, "{v}");
}

#[test]
fn a_camera_matrix_is_the_same_camera_as_its_lookat() {
    let with = |transform: &str| {
        let text = scene06("").replace(
            "<sensor type=\"perspective\">",
            &format!(
                "<sensor type=\"perspective\"><transform name=\"toWorld\">{transform}</transform>"
            ),
        );
        ok(&text).scene.camera
    };
    let look = with(r#"<lookat origin="1, 2, 3" target="1, 2, 4" up="0, 1, 0"/>"#);
    let moved = with(r#"<translate x="1" y="2" z="3"/>"#);
    assert_eq!(
        (look.from, look.to, look.up),
        (moved.from, moved.to, moved.up)
    );
    // A quarter turn about y: the camera looks along +x.
    let turned = with(r#"<rotate y="1" angle="90"/>"#);
    assert_eq!(turned.to, beamrad::math::Vec3::X);
    refused(
        &scene06("").replace(
            "<sensor type=\"perspective\">",
            "<sensor type=\"perspective\"><transform name=\"toWorld\"><lookat origin=\"0,0,0\" target=\"0,0,1\"/></transform>",
        ),
        &[],
        2,
        "without `up`",
    );
}

#[test]
fn shapes_map_exactly_or_with_a_warning() {
    // A cube turned a quarter about y is still a box; turned by 30 degrees, a mesh.
    let box_of = |angle: &str| {
        let l = ok(&scene06(&format!(
            "<shape type=\"cube\"><transform name=\"toWorld\"><scale x=\"2\"/><rotate y=\"1\" \
             angle=\"{angle}\"/></transform></shape>"
        )));
        l.scene.shapes[0].geometry.clone()
    };
    assert_eq!(
        box_of("90"),
        Geometry::Box {
            min: beamrad::math::Vec3::new(-1.0, -1.0, -2.0),
            max: beamrad::math::Vec3::new(1.0, 1.0, 2.0)
        }
    );
    let Geometry::Mesh {
        positions, indices, ..
    } = box_of("30")
    else {
        panic!("a mesh")
    };
    assert_eq!((positions.len(), indices.len()), (8, 12));
    for t in &indices {
        let [a, b, c] = t.map(|i| positions[i as usize]);
        assert!((b - a).cross(c - a).dot(a + b + c) > 0.0, "outward");
    }
    // A disk: 64 triangles of the disk's area, facing +z, with a warning.
    let l = ok(&scene06(
        r#"<shape type="disk"><transform name="toWorld"><scale value="0.5"/></transform><emitter type="area"/></shape>"#,
    ));
    let Geometry::Mesh {
        positions, indices, ..
    } = &l.scene.shapes[0].geometry
    else {
        panic!("a mesh")
    };
    let area: f32 = indices
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| positions[i as usize]);
            (b - a).cross(c - a).z / 2.0
        })
        .sum();
    assert!((area - std::f32::consts::PI * 0.25).abs() < 1e-5, "{area}");
    assert!(l
        .notes
        .iter()
        .any(|n| n.warning && n.text.contains("64-sided")));
    // A mirrored rectangle keeps Mitsuba's normal (+z turned by the inverse transpose).
    let l = ok(&scene06(
        r#"<shape type="rectangle"><transform name="toWorld"><scale x="-1"/></transform></shape>"#,
    ));
    let Geometry::Quad { edge_u, edge_v, .. } = l.scene.shapes[0].geometry else {
        panic!("a quad")
    };
    assert!(edge_u.cross(edge_v).z > 0.0);
}

#[test]
fn lights_and_materials_convert_as_documented() {
    let l = ok(&scene06(
        r#"<emitter type="spot"><transform name="toWorld"><lookat origin="0,0,0" target="0,0,-1"/></transform></emitter>
<shape type="sphere"><bsdf type="dielectric"/></shape>
<shape type="sphere"><bsdf type="conductor"><rgb name="eta" value="2"/><rgb name="k" value="0"/></bsdf></shape>
<shape type="sphere"><bsdf type="diffuse"/></shape>
<shape type="sphere"><bsdf type="roughdiffuse"><float name="alpha" value="0.3"/></bsdf></shape>
<shape type="sphere"><bsdf type="thindielectric"><rgb name="specularTransmittance" value="0.2, 0.6, 0.9"/></bsdf></shape>"#,
    ));
    let LightDesc::Spot {
        cone_deg,
        falloff_start_deg,
        to,
        ..
    } = l.scene.lights[1]
    else {
        panic!("a spot")
    };
    assert_eq!((cone_deg, falloff_start_deg), (20.0, 15.0));
    assert_eq!(to, beamrad::math::Vec3::new(0.0, 0.0, -1.0));
    let kinds: Vec<_> = l.scene.materials.iter().map(|m| m.kind.clone()).collect();
    assert_eq!(
        kinds[0],
        scene::MaterialKind::Dielectric {
            ior: (1.5046f64 / 1.000277) as f32,
            tint: scene::DielectricTint::clear(),
        }
    );
    // eta = 2 in air (1.000277), k = 0, relative to the air.
    assert_eq!(
        kinds[1],
        scene::MaterialKind::Conductor {
            eta: beamrad::math::Vec3::splat((2.0 / 1.000277f64) as f32),
            k: beamrad::math::Vec3::ZERO,
            specular_reflectance: beamrad::math::Vec3::ONE.into(),
            roughness: None,
        }
    );
    assert_eq!(
        kinds[2],
        scene::MaterialKind::Diffuse {
            reflectance: beamrad::math::Vec3::splat(0.5).into()
        }
    );
    assert_eq!(
        kinds[3],
        scene::MaterialKind::RoughDiffuse {
            reflectance: beamrad::math::Vec3::splat(0.5).into(),
            alpha: 0.3,
            fast: false,
        }
    );
    // A tinted pane: its transmission's colour, its reflection clear.
    assert_eq!(
        kinds[4],
        scene::MaterialKind::ThinDielectric {
            ior: (1.5046f64 / 1.000277) as f32,
            tint: scene::DielectricTint {
                reflectance: beamrad::math::Vec3::ONE.into(),
                transmittance: beamrad::math::Vec3::new(0.2, 0.6, 0.9).into(),
            },
        }
    );
    let warned = |what: &str| l.notes.iter().any(|n| n.warning && n.text.contains(what));
    assert!(warned("smoothstep"), "the spot's falloff");
    assert!(warned("black from behind"), "the conductor");
    assert!(warned("black seen from behind"), "a bare diffuse");
    assert!(warned("Gaussian"), "the default reconstruction filter");
}

#[test]
fn media_coefficients_convert_as_documented() {
    let medium = |inner: &str, version: &str| {
        let text = scene06(&format!(
            "<medium type=\"homogeneous\" id=\"m\">{inner}</medium><shape type=\"cube\"><ref \
             name=\"interior\" id=\"m\"/><bsdf type=\"null\"/></shape>"
        ))
        .replace("0.6.0", version);
        ok(&text).scene.media[0].clone()
    };
    let m = medium(
        r#"<rgb name="sigmaT" value="2"/><rgb name="albedo" value="0.25"/><float name="scale" value="2"/>"#,
        "0.6.0",
    );
    assert_eq!((m.sigma_a.x, m.sigma_s.x, m.g), (3.0, 1.0, 0.0));
    let m = medium(
        r#"<rgb name="sigmaA" value="1"/><rgb name="sigmaS" value="2"/><float name="g" value="0.5"/>"#,
        "0.6.0",
    );
    assert_eq!(
        (m.sigma_a.x, m.sigma_s.x, m.g),
        (1.0, 1.0, 0.0),
        "reduced sigma_s"
    );
    let m = medium(r#"<phase type="hg"/>"#, "3.0.0");
    assert_eq!(
        (m.sigma_a.x, m.sigma_s.x, m.g),
        (0.25, 0.75, 0.8),
        "Mitsuba 3's defaults"
    );
}

#[test]
fn set_overrides_apply_to_the_translated_scene() {
    let path = manifest().join("scenes/smoky-box-mitsuba.xml");
    let s = read(&path, &[("integrator.k", "7"), ("$res", "16")]).scene;
    assert_eq!((s.integrator.k, s.render.width), (7, 16));
    let e = scene::read_file(&path, None, &sets(&[("medium.0.g", "2")])).unwrap_err();
    assert!(e.reason.contains("--set medium.0.g=2"), "{e}");
    let e = scene::read_file(&path, None, &sets(&[("medium.9.g", "0")])).unwrap_err();
    assert!(e.reason.contains("out of range"), "{e}");
}

#[test]
fn the_format_is_chosen_by_extension_content_or_name() {
    let dir = tempfile::tempdir().unwrap();
    let odd: PathBuf = dir.path().join("box.scene");
    std::fs::write(&odd, scene06("")).unwrap();
    assert_eq!(read(&odd, &[]).format, scene::Format::Mitsuba);
    let e = scene::read_file(&odd, Some(scene::Format::Toml), &[]).unwrap_err();
    assert!(e.reason.contains("TOML syntax error"), "{e}");
}

/// `beamrad_scene_load` reads `.xml` through the same reader, `$name` keys as parameters.
#[test]
fn the_c_api_loads_a_mitsuba_scene() {
    use beamrad::capi::scene as cscene;
    use std::ffi::CString;
    let path = CString::new(
        manifest()
            .join("scenes/smoky-box-mitsuba.xml")
            .to_string_lossy()
            .into_owned(),
    )
    .unwrap();
    let keys = [c"$res".as_ptr(), c"integrator.k".as_ptr()];
    let values = [c"24".as_ptr(), c"8".as_ptr()];
    let mut s = std::ptr::null_mut();
    let (mut w, mut h) = (0u32, 0u32);
    // SAFETY: valid C strings and out-pointers, as the header requires.
    unsafe {
        assert_eq!(
            cscene::beamrad_scene_load(path.as_ptr(), keys.as_ptr(), values.as_ptr(), 2, &mut s),
            beamrad::capi::ErrorCode::Ok
        );
        assert_eq!(
            cscene::beamrad_scene_get_image_size(s, &mut w, &mut h),
            beamrad::capi::ErrorCode::Ok
        );
        assert_eq!(
            cscene::beamrad_scene_release(s),
            beamrad::capi::ErrorCode::Ok
        );
    }
    assert_eq!((w, h), (24, 24));
}

/// Writes a 2x3x4 `.vol` grid of `values` over the box (-0.5, -0.5, 1) to (0.5, 0.5, 3).
fn write_test_vol(path: &Path, values: &[f32]) {
    let bytes = beamrad::medium::vol::vol_bytes(
        [2, 3, 4],
        values,
        beamrad::math::Vec3::new(-0.5, -0.5, 1.0),
        beamrad::math::Vec3::new(0.5, 0.5, 3.0),
    );
    std::fs::write(path, bytes).unwrap();
}

/// A heterogeneous medium with a `gridvolume` of a `.vol` file becomes a grid medium: the
/// grid's box, `sigma_s = albedo scale` and `sigma_a = (1 - albedo) scale` per unit density, in
/// both dialects; an `albedo` gridvolume becomes an albedo grid (`sigma_t = scale`), one of
/// values above 1 is refused naming the XML file.
#[test]
fn heterogeneous_gridvolume_media_become_grid_media() {
    let dir = tempfile::tempdir().unwrap();
    write_test_vol(&dir.path().join("smoke.vol"), &[0.5f32; 2 * 3 * 4]);
    let v06 = scene06(
        r#"<medium type="heterogeneous" id="m"><volume name="density" type="gridvolume"><string name="filename" value="smoke.vol"/></volume><volume name="albedo" type="constvolume"><spectrum name="value" value="0.8"/></volume><float name="scale" value="10"/><string name="method" value="woodcock"/></medium><shape type="cube"><transform name="toWorld"><scale value="10"/></transform><ref name="interior" id="m"/></shape>"#,
    );
    let v3 = v06
        .replace("version=\"0.6.0\"", "version=\"3.0.0\"")
        .replace(r#""toWorld"><scale"#, r#""to_world"><scale"#)
        .replace(
            r#"<volume name="density" type="gridvolume"><string name="filename" value="smoke.vol"/></volume><volume name="albedo" type="constvolume"><spectrum name="value" value="0.8"/></volume>"#,
            r#"<volume name="sigma_t" type="gridvolume"><string name="filename" value="smoke.vol"/></volume><float name="albedo" value="0.8"/>"#,
        )
        .replace(r#"<string name="method" value="woodcock"/>"#, "")
        // Mitsuba 3 fills the unit cube unless told to use the file's box.
        .replace(
            r#"<string name="filename" value="smoke.vol"/></volume>"#,
            r#"<string name="filename" value="smoke.vol"/><boolean name="use_grid_bbox" value="true"/></volume>"#,
        );
    for text in [&v06, &v3] {
        let path = dir.path().join("t.xml");
        std::fs::write(&path, text).unwrap();
        let scene = read(&path, &[]).scene;
        let m = &scene.media[0];
        let g = m.density.as_ref().expect("a grid medium");
        assert_eq!(g.grid.dims(), [2, 3, 4]);
        assert!(
            (m.sigma_s - beamrad::math::Vec3::splat(8.0))
                .abs()
                .max_element()
                < 1e-5
        );
        assert!(
            (m.sigma_a - beamrad::math::Vec3::splat(2.0))
                .abs()
                .max_element()
                < 1e-5
        );
        let b = m.bounds.unwrap();
        assert!(
            (b.min.z - 1.0).abs() < 1e-5 && (b.max.z - 3.0).abs() < 1e-5,
            "{b:?}"
        );
    }
    let grid_albedo = v06.replace(
        r#"<volume name="albedo" type="constvolume"><spectrum name="value" value="0.8"/></volume>"#,
        r#"<volume name="albedo" type="gridvolume"><string name="filename" value="albedo.vol"/></volume>"#,
    );
    let path = dir.path().join("albedo.xml");
    std::fs::write(&path, &grid_albedo).unwrap();
    write_test_vol(&dir.path().join("albedo.vol"), &[0.25f32; 2 * 3 * 4]);
    let scene = read(&path, &[]).scene;
    let m = &scene.media[0];
    let albedo = m.albedo.as_ref().expect("an albedo grid");
    assert_eq!(albedo.max, beamrad::math::Vec3::splat(0.25));
    assert_eq!(
        (m.sigma_a, m.sigma_s),
        (beamrad::math::Vec3::ZERO, beamrad::math::Vec3::splat(10.0))
    );
    write_test_vol(&dir.path().join("albedo.vol"), &[1.25f32; 2 * 3 * 4]);
    let e = scene::read_file(&path, None, &[]).unwrap_err().to_string();
    assert!(
        e.contains("the largest albedo is 1.25") && e.contains("albedo.xml:"),
        "{e}"
    );
}

/// A Mitsuba 3 grid lands where Mitsuba 3 puts it: without `use_grid_bbox` voxel `ijk` of an
/// `n`-voxel grid sits at `to_world ((ijk + 1/2) / n)` whatever box the file gives; with it,
/// at `to_world` of the file's own voxel centre. Checked against points computed by hand for
/// a rotated, scaled and moved grid; Mitsuba 0.6's `toWorld` maps the file's box.
#[test]
fn grid_volumes_are_placed_by_to_world_as_in_mitsuba() {
    use beamrad::math::DVec3;
    let dir = tempfile::tempdir().unwrap();
    let values: Vec<f32> = (0..2 * 3 * 4).map(|i| i as f32 / 24.0).collect();
    write_test_vol(&dir.path().join("g.vol"), &values);
    // to_world: scale 2, then a quarter turn about z (x -> y, y -> -x), then move by (1, 2, 3).
    let scene = |version: &str, extra: &str| {
        let (sigma, world) = if version == "3.0.0" {
            ("sigma_t", "to_world")
        } else {
            ("density", "toWorld")
        };
        format!(
            "<scene version=\"{version}\">\n<sensor type=\"perspective\"><film type=\"hdrfilm\">\
             <integer name=\"width\" value=\"8\"/><integer name=\"height\" value=\"6\"/></film>\
             </sensor>\n<emitter type=\"point\"><point name=\"position\" x=\"0\" y=\"0\" \
             z=\"2\"/></emitter>\n<medium type=\"heterogeneous\" id=\"m\"><volume \
             name=\"{sigma}\" type=\"gridvolume\"><string name=\"filename\" value=\"g.vol\"/>\
             {extra}<transform name=\"{world}\"><scale value=\"2\"/><rotate z=\"1\" \
             angle=\"90\"/><translate x=\"1\" y=\"2\" z=\"3\"/></transform></volume><float \
             name=\"albedo\" value=\"0.5\"/></medium><shape type=\"cube\"><transform \
             name=\"{world}\"><scale value=\"10\"/></transform><ref name=\"interior\" \
             id=\"m\"/></shape>\n</scene>"
        )
    };
    let to_world = |p: DVec3| DVec3::new(-2.0 * p.y + 1.0, 2.0 * p.x + 2.0, 2.0 * p.z + 3.0);
    let path = dir.path().join("g.xml");
    let cases = [
        // Mitsuba 3: the unit cube, voxel centres at (ijk + 1/2) / n.
        (scene("3.0.0", ""), true),
        // With use_grid_bbox, or in 0.6: the file's box, centres at min + (ijk + 1/2) size / n.
        (
            scene("3.0.0", "<boolean name=\"use_grid_bbox\" value=\"true\"/>"),
            false,
        ),
        (
            scene("0.6.0", "").replace("<float name=\"albedo\" value=\"0.5\"/>", ""),
            false,
        ),
    ];
    for (text, unit) in cases {
        std::fs::write(&path, &text).unwrap();
        let s = read(&path, &[]).scene;
        let g = s.media[0].density.as_ref().expect("a grid medium");
        let n = DVec3::new(2.0, 3.0, 4.0);
        let (lo, size) = if unit {
            (DVec3::ZERO, DVec3::ONE)
        } else {
            (DVec3::new(-0.5, -0.5, 1.0), DVec3::new(1.0, 1.0, 2.0))
        };
        for ijk in [
            DVec3::ZERO,
            DVec3::new(1.0, 2.0, 3.0),
            DVec3::new(1.0, 0.0, 2.0),
        ] {
            let expect = to_world(lo + (ijk + 0.5) * size / n);
            // A .vol grid is dense: voxel ijk is index point ijk.
            let index = ijk;
            let got = g.to_world.transform_point3(index);
            assert!(
                (got - expect).length() < 1e-9,
                "{unit}: voxel {ijk}: {got} vs {expect}"
            );
        }
    }
}

/// Mitsuba 3 scenes as its users write them: `<path>` folders searched (latest first, before
/// the scene's own) for includes and meshes, a `moment` around the real integrator, and a
/// `thindielectric` shell; then rendered by `path` and the beam estimate.
#[test]
fn paths_moments_and_thin_dielectrics_read_and_render() {
    let dir = tempfile::tempdir().unwrap();
    for sub in ["meshes", "lib", "lib/more"] {
        std::fs::create_dir_all(dir.path().join(sub)).unwrap();
    }
    // Two files named panel.obj: the later <path> wins.
    let panel = |x: f32| format!("v {x} -1 0\nv {x} 1 0\nv 1 1 0\nv 1 -1 0\nf 1 2 3\nf 1 3 4\n");
    std::fs::write(dir.path().join("meshes/panel.obj"), panel(-1.0)).unwrap();
    std::fs::write(dir.path().join("lib/more/panel.obj"), panel(0.0)).unwrap();
    std::fs::write(
        dir.path().join("lib/glass.xml"),
        "<scene version=\"3.0.0\">\n<bsdf type=\"thindielectric\" id=\"shell\"><float \
         name=\"int_ior\" value=\"1.5\"/><float name=\"ext_ior\" value=\"1\"/></bsdf>\n</scene>",
    )
    .unwrap();
    let main = dir.path().join("main.xml");
    let scene = |integrator: &str| {
        format!(
            "<scene version=\"3.0.0\">\n<path value=\"meshes\"/>\n<path value=\"lib\"/>\n\
             <path value=\"more\"/>\n<include filename=\"glass.xml\"/>\n{integrator}\n\
             <sensor type=\"perspective\"><float name=\"fov\" value=\"30\"/><transform \
             name=\"to_world\"><lookat origin=\"0, 0, -3\" target=\"0, 0, 0\" up=\"0, 1, \
             0\"/></transform><film type=\"hdrfilm\"><integer name=\"width\" value=\"8\"/>\
             <integer name=\"height\" value=\"8\"/><rfilter type=\"box\"/></film><sampler \
             type=\"independent\"><integer name=\"sample_count\" value=\"4\"/></sampler>\
             </sensor>\n<shape type=\"obj\"><string name=\"filename\" value=\"panel.obj\"/>\
             <boolean name=\"face_normals\" value=\"true\"/><ref id=\"shell\"/></shape>\n\
             <shape type=\"rectangle\"><transform name=\"to_world\"><rotate y=\"1\" \
             angle=\"180\"/><translate z=\"1\"/></transform><emitter type=\"area\"><rgb name=\"radiance\" value=\"2\"/></emitter>\
             </shape>\n</scene>"
        )
    };
    let moment = "<integrator type=\"moment\"><integrator type=\"volpath\"><integer \
                  name=\"max_depth\" value=\"4\"/></integrator></integrator>";
    std::fs::write(&main, scene(moment)).unwrap();
    let loaded = read(&main, &[]);
    let s = &loaded.scene;
    // `more` resolved inside `lib` (a <path> resolves like a file), searched first.
    match &s.shapes[0].geometry {
        Geometry::Mesh {
            positions, file, ..
        } => {
            assert_eq!(positions[0], beamrad::math::Vec3::new(0.0, -1.0, 0.0));
            assert!(file.ends_with("lib/more/panel.obj"), "{}", file.display());
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(
        s.materials[0].kind,
        scene::MaterialKind::ThinDielectric {
            ior: 1.5,
            tint: scene::DielectricTint::clear(),
        }
    );
    assert_eq!(s.integrator.estimator, beamrad::scene::EstimatorKind::Path);
    assert_eq!(s.render.max_depth, 3);
    assert!(loaded
        .notes
        .iter()
        .any(|n| n.warning && n.text.contains("second moment")));
    for estimator in ["path", "beam"] {
        let loaded = read(&main, &[("integrator.estimator", estimator)]);
        let image = render_checked(&loaded.scene);
        // The emitter is seen through the shell (left half: uncovered by the panel).
        assert!(image.pixels.iter().any(|p| p.x > 1.0), "{estimator}");
    }

    // A folder that does not exist, and a moment around nothing.
    std::fs::write(
        &main,
        scene(moment).replace("value=\"meshes\"", "value=\"nowhere\""),
    )
    .unwrap();
    let e = scene::read_file(&main, None, &[]).unwrap_err();
    assert!(e.reason.contains("is not a folder"), "{e}");
    assert_eq!(e.location, Some((2, 1)));
    std::fs::write(&main, scene("<integrator type=\"moment\"/>")).unwrap();
    let e = scene::read_file(&main, None, &[]).unwrap_err();
    assert!(e.reason.contains("needs the integrator it wraps"), "{e}");
}

/// Mitsuba 3's homogeneous coefficients as `constvolume`s are the same medium as spectra; a
/// grid there, or a coefficient given both ways, is refused at its line.
#[test]
fn constant_volumes_are_coefficients() {
    let medium = |body: &str| {
        format!(
            "<scene version=\"3.0.0\">\n<sensor type=\"perspective\"><ref id=\"m\"/><film \
             type=\"hdrfilm\"><integer name=\"width\" value=\"8\"/><integer name=\"height\" \
             value=\"6\"/></film></sensor>\n<emitter type=\"point\"><point name=\"position\" \
             x=\"0\" y=\"0\" z=\"2\"/></emitter>\n<medium type=\"homogeneous\" id=\"m\">\n{body}\n\
             </medium>\n</scene>\n"
        )
    };
    let as_volumes = ok(&medium(
        "<volume type=\"constvolume\" name=\"sigma_t\"><rgb name=\"value\" value=\"2, 1, 0.5\"/>\
         </volume><volume type=\"constvolume\" name=\"albedo\"><float name=\"value\" \
         value=\"0.5\"/></volume>",
    ));
    let as_spectra = ok(&medium(
        "<rgb name=\"sigma_t\" value=\"2, 1, 0.5\"/><float name=\"albedo\" value=\"0.5\"/>",
    ));
    assert_eq!(as_volumes.scene.media, as_spectra.scene.media);
    assert_eq!(
        as_volumes.scene.media[0].sigma_s,
        beamrad::math::Vec3::new(1.0, 0.5, 0.25)
    );
    refused(
        &medium(
            "<volume type=\"gridvolume\" name=\"sigma_t\"><string name=\"filename\" \
             value=\"x.vol\"/></volume>",
        ),
        &[],
        5,
        "makes the medium heterogeneous",
    );
    refused(
        &medium(
            "<float name=\"albedo\" value=\"0.5\"/><volume type=\"constvolume\" \
             name=\"albedo\"><float name=\"value\" value=\"0.5\"/></volume>",
        ),
        &[],
        5,
        "given twice",
    );
}

/// Media where Mitsuba scenes put them: smoke inside a null sphere, haze inside an OBJ cube
/// behind a thin glass shell, both filling their shapes (`interior`), rendered by `path`
/// and the beam estimate; a medium inside a rectangle is refused with the reason.
#[test]
fn media_inside_spheres_and_meshes_read_and_render() {
    let dir = tempfile::tempdir().unwrap();
    let cube = beamrad::geometry::TriMesh::from_geometry(&Geometry::Box {
        min: beamrad::math::Vec3::new(0.4, -0.5, -0.5),
        max: beamrad::math::Vec3::new(1.4, 0.5, 0.5),
    });
    let mut obj = String::new();
    for p in &cube.positions {
        obj += &format!("v {} {} {}\n", p.x, p.y, p.z);
    }
    for t in &cube.indices {
        obj += &format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    std::fs::write(dir.path().join("cube.obj"), obj).unwrap();
    let main = dir.path().join("media.xml");
    let scene = |rectangle: &str| {
        format!(
            "<scene version=\"3.0.0\">\n<integrator type=\"volpath\"><integer name=\"max_depth\" \
             value=\"3\"/></integrator>\n<sensor type=\"perspective\"><float name=\"fov\" \
             value=\"40\"/><transform name=\"to_world\"><lookat origin=\"0, 0, -4\" target=\"0, \
             0, 0\" up=\"0, 1, 0\"/></transform><film type=\"hdrfilm\"><integer name=\"width\" \
             value=\"8\"/><integer name=\"height\" value=\"8\"/><rfilter type=\"box\"/></film>\
             <sampler type=\"independent\"><integer name=\"sample_count\" value=\"16\"/>\
             </sampler></sensor>\n\
             <medium type=\"homogeneous\" id=\"smoke\"><float name=\"sigma_t\" value=\"2\"/>\
             <float name=\"albedo\" value=\"0.8\"/></medium>\n\
             <medium type=\"homogeneous\" id=\"haze\"><float name=\"sigma_t\" value=\"1\"/>\
             <float name=\"albedo\" value=\"0.9\"/></medium>\n\
             <shape type=\"sphere\"><point name=\"center\" x=\"-0.7\" y=\"0\" z=\"0\"/><float \
             name=\"radius\" value=\"0.5\"/><bsdf type=\"null\"/><ref name=\"interior\" \
             id=\"smoke\"/></shape>\n\
             <shape type=\"obj\"><string name=\"filename\" value=\"cube.obj\"/><boolean \
             name=\"face_normals\" value=\"true\"/><bsdf type=\"thindielectric\"/><ref \
             name=\"interior\" id=\"haze\"/></shape>\n{rectangle}\
             <emitter type=\"point\"><point name=\"position\" x=\"0\" y=\"1.5\" z=\"-1\"/><rgb \
             name=\"intensity\" value=\"20\"/></emitter>\n</scene>"
        )
    };
    std::fs::write(&main, scene("")).unwrap();
    let loaded = read(&main, &[]);
    let s = &loaded.scene;
    assert_eq!(s.global_medium, None);
    assert_eq!(s.media.len(), 2);
    let sphere = s
        .shapes
        .iter()
        .position(|sh| matches!(sh.geometry, Geometry::Sphere { .. }))
        .unwrap();
    assert!(s.shapes[sphere].is_boundary_only());
    let smoke = s.shapes[sphere].interior.unwrap();
    assert_eq!(s.media[smoke].interior_of, Some(sphere));
    assert_eq!(s.media[smoke].sigma_s, beamrad::math::Vec3::splat(1.6));
    let mesh = s
        .shapes
        .iter()
        .position(|sh| matches!(sh.geometry, Geometry::Mesh { .. }))
        .unwrap();
    assert!(s.shapes[mesh].interior.is_some() && s.shapes[mesh].material.is_some());
    for estimator in ["path", "beam"] {
        let loaded = read(
            &main,
            &[
                ("integrator.estimator", estimator),
                ("integrator.volume_photons", "20000"),
            ],
        );
        let image = render_checked(&loaded.scene);
        let lit = image.pixels.iter().filter(|p| p.x > 0.0).count();
        // The sphere and the cube cover about 6 and 8 of the 64 pixels.
        assert!(lit >= 10, "{estimator}: {lit} lit pixels");
    }
    std::fs::write(
        &main,
        scene(
            "<shape type=\"rectangle\"><bsdf type=\"null\"/><ref name=\"interior\" \
             id=\"smoke\"/></shape>\n",
        ),
    )
    .unwrap();
    let e = scene::read_file(&main, None, &[]).unwrap_err();
    assert!(e.to_string().contains("encloses nothing"), "{e}");
}

/// tests/mitsuba/media-v3.xml, a Mitsuba 3 file using `<path>`, `moment`, smoke in an OBJ
/// sphere with a null BSDF inside a `thindielectric` shell, and a grid placed by `to_world`:
/// it reads as documented and renders with `path` and the beam estimate.
#[test]
fn a_mitsuba_3_scene_of_media_on_shapes_renders_in_both_estimators() {
    let path = manifest().join("tests/mitsuba/media-v3.xml");
    let loaded = read(&path, &[]);
    let s = &loaded.scene;
    assert_eq!(s.global_medium, None);
    let smoke = s.media.iter().position(|m| m.name == "smoke").unwrap();
    let puff = s.media.iter().position(|m| m.name == "puff").unwrap();
    let holder = s.media[smoke].interior_of.expect("smoke fills a shape");
    assert!(s.shapes[holder].is_boundary_only());
    assert!(matches!(s.shapes[holder].geometry, Geometry::Mesh { .. }));
    // The grid fills the unit cube moved by (0.4, 0, -0.5).
    let b = s.media[puff].bounds.unwrap();
    assert!(
        (b.min - beamrad::math::Vec3::new(0.4, 0.0, -0.5))
            .abs()
            .max_element()
            < 1e-5
    );
    assert!(
        (b.max - beamrad::math::Vec3::new(1.4, 1.0, 0.5))
            .abs()
            .max_element()
            < 1e-5
    );
    // Its RGB albedo grid too: red at the grid's -x face, blue at its +x face.
    let albedo = s.media[puff].albedo.as_ref().expect("an albedo grid");
    let red = albedo.at(beamrad::math::Vec3::new(0.45, 0.5, 0.0));
    let blue = albedo.at(beamrad::math::Vec3::new(1.35, 0.5, 0.0));
    assert!(
        (red - beamrad::math::Vec3::new(0.95, 0.5, 0.15))
            .abs()
            .max_element()
            < 1e-5
            && (blue - beamrad::math::Vec3::new(0.15, 0.5, 0.95))
                .abs()
                .max_element()
                < 1e-5,
        "{red} {blue}"
    );
    assert!(s
        .materials
        .iter()
        .any(|m| matches!(m.kind, scene::MaterialKind::ThinDielectric { .. })));
    assert!(loaded
        .notes
        .iter()
        .any(|n| n.warning && n.text.contains("second moment")));
    for estimator in ["path", "beam"] {
        let loaded = read(
            &path,
            &[
                ("integrator.estimator", estimator),
                ("integrator.volume_photons", "20000"),
                ("integrator.surface_photons", "20000"),
            ],
        );
        let image = render_checked(&loaded.scene);
        let lit = image.pixels.iter().filter(|p| p.x > 0.0).count();
        assert!(
            lit > image.pixels.len() / 2,
            "{estimator}: {lit} lit pixels"
        );
    }
}

/// A heterogeneous medium inside a sphere (or any closed shape) is where the grid's box and
/// the shape overlap, as Mitsuba samples it only inside its grid's box: the sphere becomes
/// the medium's boundary, the grid's box is cut to the sphere's.
#[test]
fn a_grid_inside_a_sphere_is_cut_by_it() {
    let dir = tempfile::tempdir().unwrap();
    write_test_vol(&dir.path().join("smoke.vol"), &[0.5f32; 2 * 3 * 4]);
    // The grid's box is (-0.5, -0.5, 1) to (0.5, 0.5, 3); the sphere of radius 1 about
    // (0, 0, 1.5) reaches z = 2.5.
    let text = scene06(
        r#"<medium type="heterogeneous" id="m"><volume name="density" type="gridvolume"><string name="filename" value="smoke.vol"/></volume><float name="scale" value="4"/></medium><shape type="sphere"><point name="center" x="0" y="0" z="1.5"/><float name="radius" value="1"/><ref name="interior" id="m"/></shape>"#,
    );
    let path = dir.path().join("s.xml");
    std::fs::write(&path, text).unwrap();
    let s = read(&path, &[]).scene;
    let m = &s.media[0];
    let holder = m.interior_of.expect("the sphere holds the grid");
    assert!(s.shapes[holder].is_boundary_only());
    let b = m.bounds.unwrap();
    assert!(
        (b.min.z - 1.0).abs() < 1e-3 && (b.max.z - 2.5).abs() < 1e-2,
        "{b:?}"
    );
    assert!((b.max.x - 0.5).abs() < 1e-3, "{b:?}");
}

/// One `<medium>` inside two spheres fills both (a medium per shape, named apart).
#[test]
fn a_medium_inside_two_shapes_fills_both() {
    let sphere = |x: f64| {
        format!(
            r#"<shape type="sphere"><point name="center" x="{x}" y="0" z="3"/><float name="radius" value="0.5"/><ref name="interior" id="smoke"/></shape>"#
        )
    };
    let text = scene06(&format!(
        r#"<medium type="homogeneous" id="smoke"><rgb name="sigmaA" value="0.1"/><rgb name="sigmaS" value="0.5"/></medium>{}{}"#,
        sphere(-1.0),
        sphere(1.0)
    ));
    let s = ok(&text).scene;
    assert_eq!(s.media.len(), 2);
    assert_ne!(s.media[0].name, s.media[1].name);
    let holders: Vec<_> = s.media.iter().map(|m| m.interior_of).collect();
    assert_eq!(holders, [Some(0), Some(1)]);
    assert!(s.media.iter().all(|m| m.sigma_s == s.media[0].sigma_s));
}

/// A `directional` emitter is a directional light: its `direction` (or its `toWorld`'s +z)
/// normalised, its `irradiance`.
#[test]
fn directional_emitters_become_directional_lights() {
    for emitter in [
        r#"<emitter type="directional"><vector name="direction" x="0" y="-2" z="0"/><rgb name="irradiance" value="3, 2, 1"/></emitter>"#,
        r#"<emitter type="directional"><transform name="toWorld"><lookat origin="0, 0, 0" target="0, -1, 0" up="0, 0, 1"/></transform><rgb name="irradiance" value="3, 2, 1"/></emitter>"#,
    ] {
        let s = ok(&scene06(emitter).replace(
            r#"<emitter type="point"><point name="position" x="0" y="0" z="2"/></emitter>"#,
            "",
        ))
        .scene;
        assert_eq!(s.lights.len(), 1);
        let LightDesc::Distant {
            direction,
            irradiance,
            angle_deg,
        } = s.lights[0]
        else {
            panic!("{:?}", s.lights[0])
        };
        assert!(
            (direction - beamrad::math::Vec3::new(0.0, -1.0, 0.0)).length() < 1e-6,
            "{direction}"
        );
        assert_eq!(
            (irradiance, angle_deg),
            (beamrad::math::Vec3::new(3.0, 2.0, 1.0), 0.0)
        );
    }
}

/// A `constant` emitter is a constant environment of its `radiance`.
#[test]
fn constant_emitters_become_environments() {
    let s = ok(&scene06(
        r#"<emitter type="constant"><rgb name="radiance" value="0.5, 1, 2"/></emitter>"#,
    ))
    .scene;
    assert!(s.lights.iter().any(|l| *l
        == LightDesc::Environment {
            radiance: beamrad::math::Vec3::new(0.5, 1.0, 2.0)
        }));
}

/// An `envmap` emitter is an environment map of its image, `scale` and `to_world` rotation.
#[test]
fn envmap_emitters_become_environment_maps() {
    let dir = tempfile::tempdir().unwrap();
    let mut sky = beamrad::image::Image::new(8, 4);
    for (k, p) in sky.pixels.iter_mut().enumerate() {
        *p = beamrad::math::Vec3::splat(1.0 + k as f32);
    }
    sky.write(&dir.path().join("sky.exr")).unwrap();
    let path = dir.path().join("e.xml");
    std::fs::write(
        &path,
        "<scene version=\"3.0.0\"><sensor type=\"perspective\"><film type=\"hdrfilm\">\
         <integer name=\"width\" value=\"8\"/><integer name=\"height\" value=\"6\"/></film>\
         </sensor><emitter type=\"envmap\"><string name=\"filename\" value=\"sky.exr\"/>\
         <float name=\"scale\" value=\"2\"/><transform name=\"to_world\"><rotate y=\"1\" \
         angle=\"90\"/></transform></emitter></scene>",
    )
    .unwrap();
    let s = read(&path, &[]).scene;
    let LightDesc::EnvironmentMap { map } = &s.lights[0] else {
        panic!("{:?}", s.lights[0])
    };
    assert_eq!(map.scale, 2.0);
    assert_eq!(map.dims(), (8, 4));
    // A quarter turn about y takes the map's -z (its centre column) to -x.
    let r = map.rotation();
    let mz = r * beamrad::math::DVec3::new(0.0, 0.0, -1.0);
    assert!(
        (mz - beamrad::math::DVec3::new(-1.0, 0.0, 0.0)).length() < 1e-9,
        "{mz}"
    );
}

/// `<texture>`: a checkerboard inline and a bitmap declared at the top and referenced, on
/// diffuse reflectances, as beamrad's texture tables (Mitsuba 3's `to_uv` and 0.6's
/// `uscale`/`vscale` both), and what cannot be honoured refused at its line.
#[test]
fn textures_read_as_texture_tables() {
    use beamrad::texture::{Filter, SurfaceColour, Texture, UvTransform, Wrap};
    let dir = tempfile::tempdir().unwrap();
    let mut img = beamrad::image::Image::new(2, 2);
    img.pixels = vec![beamrad::math::Vec3::splat(0.25); 4];
    img.write(&dir.path().join("wood.exr")).unwrap();
    let xml = r#"<scene version="3.0.0">
<sensor type="perspective"><film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="6"/></film></sensor>
<emitter type="point"><point name="position" x="0" y="0" z="2"/></emitter>
<texture type="bitmap" id="wood"><string name="filename" value="wood.exr"/><string name="filter_type" value="nearest"/><string name="wrap_mode" value="mirror"/></texture>
<shape type="rectangle"><bsdf type="twosided"><bsdf type="diffuse"><texture type="checkerboard" name="reflectance"><rgb name="color0" value="0.9"/><transform name="to_uv"><scale x="4" y="2"/><translate x="0.5" y="0"/></transform></texture></bsdf></bsdf></shape>
<shape type="rectangle"><bsdf type="twosided"><bsdf type="diffuse"><ref name="reflectance" id="wood"/></bsdf></bsdf></shape>
</scene>
"#;
    let file = dir.path().join("t.xml");
    std::fs::write(&file, xml).unwrap();
    let l = scene::read_file(&file, None, &[]).unwrap_or_else(|e| panic!("{e}"));
    let colour = |i: usize| match &l.scene.materials[i].kind {
        scene::MaterialKind::Diffuse {
            reflectance: SurfaceColour::Texture(t),
        } => (**t).clone(),
        other => panic!("{other:?}"),
    };
    assert_eq!(
        colour(0),
        Texture::Checkerboard {
            color0: beamrad::math::Vec3::splat(0.9),
            color1: beamrad::math::Vec3::splat(0.2),
            to_uv: UvTransform([4.0, 0.0, 0.5, 0.0, 2.0, 0.0]),
        }
    );
    let Texture::Bitmap {
        width,
        filter,
        wrap,
        to_uv,
        ..
    } = colour(1)
    else {
        panic!()
    };
    assert_eq!(
        (width, filter, wrap, to_uv),
        (2, Filter::Nearest, Wrap::Mirror, UvTransform::IDENTITY)
    );
    assert!(
        !l.notes.iter().any(|n| n.text.contains("never referenced")),
        "the referenced texture is used"
    );
    render_checked(&l.scene);

    // 0.6's offsets and scales; an unknown filter refused at its line.
    let l = ok(&scene06(
        r#"<shape type="sphere"><bsdf type="diffuse"><texture type="checkerboard" name="reflectance"><float name="uscale" value="3"/><float name="voffset" value="0.25"/></texture></bsdf></shape>"#,
    ));
    let scene::MaterialKind::Diffuse {
        reflectance: SurfaceColour::Texture(t),
    } = &l.scene.materials[0].kind
    else {
        panic!()
    };
    assert!(matches!(**t, Texture::Checkerboard { to_uv, .. }
        if to_uv == UvTransform([3.0, 0.0, 0.0, 0.0, 1.0, 0.25])));
    refused(
        &scene06(
            r#"<shape type="sphere"><bsdf type="diffuse"><texture type="bitmap" name="reflectance">
<string name="filename" value="x.png"/><string name="filterType" value="cubic"/></texture></bsdf></shape>"#,
        ),
        &[],
        5,
        "unknown filter_type \"cubic\"",
    );
}

/// tests/mitsuba/surfaces-v3.xml, a Mitsuba 3 file with an environment map, a directional
/// light, a checkerboard roughplastic floor, a roughconductor, a roughdielectric OBJ sphere
/// with vertex normals and a bitmap-textured plastic, in fog: it reads as documented and
/// renders in every estimator, the photon estimators' image means within 6% of `path`'s.
#[test]
fn a_mitsuba_3_scene_of_textures_lights_and_rough_surfaces_renders_in_every_estimator() {
    use beamrad::texture::{SurfaceColour, Texture};
    let path = manifest().join("tests/mitsuba/surfaces-v3.xml");
    let loaded = read(&path, &[]);
    let s = &loaded.scene;
    assert!(s
        .lights
        .iter()
        .any(|l| matches!(l, LightDesc::EnvironmentMap { .. })));
    assert!(s
        .lights
        .iter()
        .any(|l| matches!(l, LightDesc::Distant { angle_deg, .. } if *angle_deg == 0.0)));
    let kind = |f: &dyn Fn(&scene::MaterialKind) -> bool| s.materials.iter().any(|m| f(&m.kind));
    assert!(kind(&|k| matches!(k, scene::MaterialKind::Plastic {
        reflectance: SurfaceColour::Texture(t), roughness: Some(r), ..
    } if matches!(**t, Texture::Checkerboard { .. }) && r.alpha_u == 0.2)));
    assert!(kind(&|k| matches!(k, scene::MaterialKind::Plastic {
        reflectance: SurfaceColour::Texture(t), roughness: None, ..
    } if matches!(**t, Texture::Bitmap { .. }))));
    assert!(kind(&|k| matches!(k, scene::MaterialKind::Conductor {
        roughness: Some(r), eta, ..
    } if r.distribution == scene::MicrofacetKind::Ggx && (eta.x - 0.143).abs() < 1e-3)));
    assert!(kind(
        &|k| matches!(k, scene::MaterialKind::RoughDielectric { roughness, .. }
        if roughness.distribution == scene::MicrofacetKind::Beckmann)
    ));
    let (ball, material) = s
        .shapes
        .iter()
        .find_map(|sh| match &sh.geometry {
            Geometry::Mesh { normals, uvs, .. } if !normals.is_empty() => {
                Some((uvs.len(), sh.material))
            }
            _ => None,
        })
        .expect("the OBJ with its vertex normals");
    assert_eq!(ball, 17 * 9, "a texture coordinate per vertex");
    assert!(matches!(
        s.materials[material.unwrap()].kind,
        scene::MaterialKind::RoughDielectric { .. }
    ));
    let mean = |estimator: &str| {
        let loaded = read(
            &path,
            &[
                ("integrator.estimator", estimator),
                ("integrator.path_spp", "128"),
                ("integrator.volume_photons", "40000"),
                ("integrator.surface_photons", "40000"),
            ],
        );
        let image = render_checked(&loaded.scene);
        image
            .pixels
            .iter()
            .map(|p| (p.x + p.y + p.z) as f64)
            .sum::<f64>()
            / image.pixels.len() as f64
    };
    let reference = mean("path");
    assert!(reference > 0.1, "{reference}");
    for estimator in ["beam", "conventional"] {
        let m = mean(estimator);
        eprintln!(
            "{estimator}: {m:.4} vs path {reference:.4} ({:+.2}%)",
            100.0 * (m / reference - 1.0)
        );
        assert!(
            (m / reference - 1.0).abs() < 0.06,
            "{estimator}: {m} vs path {reference}"
        );
    }
}
