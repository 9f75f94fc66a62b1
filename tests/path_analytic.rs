//! The `path` reference against analytic answers.

mod common;

use beamrad::embree::Device;
use beamrad::estimate::path::path_radiance;
use beamrad::estimate::Counters;
use beamrad::math::{exp, Ray, Vec3};
use beamrad::rng::{Domain, Rng};
use beamrad::sampler::Sampler;
use beamrad::world::World;
use common::*;

fn estimate(world: &World, ray: Ray, max_depth: u32, n: usize, stream: u64) -> Vec<f64> {
    let mut c = Counters::default();
    (0..n)
        .map(|i| {
            let mut sampler = Sampler::independent(Rng::new(stream, Domain::Test, i as u64));
            path_radiance(world, ray, max_depth, &mut sampler, &mut c).x as f64
        })
        .collect()
}

/// The TOML keys of an inline mesh of `g`'s triangles (`type`, `positions`, `triangles`).
fn inline_mesh(g: &beamrad::scene::Geometry) -> String {
    let m = beamrad::geometry::TriMesh::from_geometry(g);
    let list = |items: Vec<String>| items.join(", ");
    format!(
        "type = \"mesh\"\npositions = [{}]\ntriangles = [{}]\n",
        list(
            m.positions
                .iter()
                .map(|p| format!("[{}, {}, {}]", p.x, p.y, p.z))
                .collect()
        ),
        list(
            m.indices
                .iter()
                .map(|t| format!("[{}, {}, {}]", t[0], t[1], t[2]))
                .collect()
        )
    )
}

#[test]
fn diffuse_plane_lit_by_point_light() {
    let scene = load("lit-plane.toml", &[]);
    let device = Device::new().unwrap();
    let world = World::new(&scene, &device).unwrap();
    let light = Vec3::new(0.5, 1.5, 0.3);
    let cam = Vec3::new(0.0, 2.0, -2.0);
    for target in [
        Vec3::ZERO,
        Vec3::new(1.0, 0.0, 1.0),
        Vec3::new(-2.0, 0.0, 0.5),
        Vec3::new(0.5, 0.0, -1.0),
    ] {
        let ray = Ray::new(cam, (target - cam).normalize());
        let l = estimate(&world, ray, 1, 4, 1);
        let d = light - target;
        let expect = 0.5 / std::f64::consts::PI * 4.0 * (d.y / d.length()) as f64
            / d.length_squared() as f64;
        // Next-event estimation to a point light is deterministic: agreement to f32 precision.
        for v in l {
            assert!(
                (v / expect - 1.0).abs() < 1e-4,
                "at {target}: {v} vs {expect}"
            );
        }
    }
}

/// The plane above under a directional light and under a sun of 5 degrees: `L = (rho / pi)
/// E cos(alpha)`, `alpha` the angle between the normal and the light's axis (for the sun's
/// cone the cosine integrates to `pi sin^2(theta) cos(alpha)` over the cap, so the same
/// value). The directional light's next-event estimate is deterministic (agreement to f32
/// precision); the sun's is a mean within 3.5 standard errors.
#[test]
fn diffuse_plane_lit_by_distant_lights() {
    let device = Device::new().unwrap();
    let direction = Vec3::new(0.3, -1.0, 0.5).normalize();
    let cos_alpha = -direction.y as f64;
    let e = 3.0f64;
    for light in [
        format!(
            "type = \"directional\"\ndirection = [0.3, -1, 0.5]\nirradiance = [{e}, {e}, {e}]\n"
        ),
        format!(
            "type = \"sun\"\ndirection = [0.3, -1, 0.5]\nirradiance = [{e}, {e}, {e}]\nangle = 5\n"
        ),
    ] {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/scenes/lit-plane.toml"
        ))
        .unwrap()
        .replace(
            "type = \"point\"\nposition = [0.5, 1.5, 0.3]\nintensity = [4, 4, 4]\n",
            &light,
        );
        let scene = parse(&text, "distant.toml", &[]);
        let world = World::new(&scene, &device).unwrap();
        let cam = Vec3::new(0.0, 2.0, -2.0);
        let expect = 0.5 / std::f64::consts::PI * e * cos_alpha;
        for (k, target) in [
            Vec3::ZERO,
            Vec3::new(1.0, 0.0, 1.0),
            Vec3::new(-4.0, 0.0, 4.5),
        ]
        .into_iter()
        .enumerate()
        {
            let ray = Ray::new(cam, (target - cam).normalize());
            let l = estimate(&world, ray, 1, 4000, 40 + k as u64);
            if light.contains("directional") {
                for v in &l {
                    assert!(
                        (v / expect - 1.0).abs() < 1e-4,
                        "at {target}: {v} vs {expect}"
                    );
                }
            } else {
                let (mean, se) = mean_and_stderr(&l);
                assert!(
                    ((mean - expect) / se).abs() < 3.5 && (mean / expect - 1.0).abs() < 0.01,
                    "sun at {target}: {mean} +- {se} vs {expect}"
                );
            }
        }
    }
}

/// A constant environment of radiance `L`: a diffuse plane (nothing above it) reflects
/// `rho L`, and a box of non-absorbing smoke in front of the camera gives `L` back (the white
/// furnace: every scattering keeps the power), both in `path`, the camera and the smoke's
/// light arriving from every direction.
#[test]
fn constant_environment_furnace_and_plane() {
    let device = Device::new().unwrap();
    let plane = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/lit-plane.toml"
    ))
    .unwrap()
    .replace(
        "type = \"point\"\nposition = [0.5, 1.5, 0.3]\nintensity = [4, 4, 4]\n",
        "type = \"constant\"\nradiance = [2, 2, 2]\n",
    );
    let world = World::new(&parse(&plane, "env.toml", &[]), &device).unwrap();
    let cam = Vec3::new(0.0, 2.0, -2.0);
    for (k, target) in [Vec3::ZERO, Vec3::new(1.0, 0.0, 1.0)]
        .into_iter()
        .enumerate()
    {
        let ray = Ray::new(cam, (target - cam).normalize());
        let (mean, se) = mean_and_stderr(&estimate(&world, ray, 1, 20_000, 70 + k as u64));
        assert!(
            ((mean - 1.0) / se).abs() < 3.5 && (mean - 1.0).abs() < 0.02,
            "plane at {target}: {mean} +- {se} vs 1"
        );
    }
    let furnace = "[render]\nwidth = 8\nheight = 8\nmax_depth = 256\n\
        [camera]\nfrom = [0, 0, -3]\nto = [0, 0, 0]\nfov = 40\n\
        [integrator]\nestimator = \"path\"\n\
        [[medium]]\nname = \"smoke\"\nsigma_a = [0, 0, 0]\nsigma_s = [2, 2, 2]\ng = 0.4\n\
        bounds = { min = [-1, -1, -1], max = [1, 1, 1] }\n\
        [[light]]\ntype = \"constant\"\nradiance = [1.5, 1.5, 1.5]\n";
    let world = World::new(&parse(furnace, "furnace.toml", &[]), &device).unwrap();
    for (k, target) in [Vec3::ZERO, Vec3::new(0.5, 0.3, 0.0)]
        .into_iter()
        .enumerate()
    {
        let ray = Ray::new(
            Vec3::new(0.0, 0.0, -3.0),
            (target - Vec3::new(0.0, 0.0, -3.0)).normalize(),
        );
        let (mean, se) = mean_and_stderr(&estimate(&world, ray, 256, 20_000, 80 + k as u64));
        assert!(
            ((mean - 1.5) / se).abs() < 3.5 && (mean / 1.5 - 1.0).abs() < 0.02,
            "furnace toward {target}: {mean} +- {se} vs 1.5"
        );
    }
}

#[test]
fn absorbing_medium_in_front_of_an_emitter() {
    let device = Device::new().unwrap();
    // sigma_a d over the channels (d = 2 from the camera to the quad).
    for (sigma, label) in [
        ("[0.5, 1.0, 2.0]", "moderate"),
        ("[100, 100, 100]", "dense: tau = 200"),
        ("[5e-9, 5e-9, 5e-9]", "thin: tau = 1e-8"),
    ] {
        let scene = load("absorbing-slab.toml", &[("medium.0.sigma_a", sigma)]);
        let world = World::new(&scene, &device).unwrap();
        let ray = Ray::new(Vec3::new(0.0, 0.0, -1.0), Vec3::Z);
        let sa = scene.media[0].sigma_a;
        let mut c = Counters::default();
        let mut sampler = Sampler::independent(Rng::new(0, Domain::Test, 0));
        let l = path_radiance(&world, ray, 4, &mut sampler, &mut c);
        for ch in 0..3 {
            let expect = 2.0 * exp(-(sa[ch] as f64) * 2.0);
            let got = l[ch] as f64;
            assert!(got.is_finite() && got >= 0.0, "{label}: {got}");
            assert!(
                (got - expect).abs() <= 1e-5 * expect + 1e-30,
                "{label} channel {ch}: {got} vs {expect}"
            );
        }
    }
}

#[test]
fn single_scattering_matches_quadrature() {
    let device = Device::new().unwrap();
    for (g, label) in [
        ("0.0", "isotropic"),
        ("0.7", "forward"),
        ("-0.6", "backward"),
    ] {
        let scene = load("single-scatter.toml", &[("medium.0.g", g)]);
        let world = World::new(&scene, &device).unwrap();
        let m = &scene.media[0];
        let beamrad::scene::LightDesc::Point {
            position: light, ..
        } = scene.lights[0]
        else {
            panic!("point light expected")
        };
        let camera = Vec3::new(0.0, 0.0, -3.0);
        let mut worst = 0.0f64;
        for (k, target) in [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(0.3, 1.55, 0.0),
            Vec3::new(-0.8, 0.4, 0.0),
            Vec3::new(0.9, -0.9, 0.0),
            Vec3::new(0.31, 1.6, 0.0),
            Vec3::new(-0.2, -0.6, 0.0),
        ]
        .into_iter()
        .enumerate()
        {
            let ray = Ray::new(camera, (target - camera).normalize());
            let samples = estimate(&world, ray, 1, 40_000, 100 + k as u64);
            let (mean, se) = mean_and_stderr(&samples);
            let exact = single_scatter_quadrature(
                &ray,
                light,
                4.0,
                m.sigma_s.x as f64,
                (m.sigma_s.x + m.sigma_a.x) as f64,
                m.g as f64,
            );
            let z = (mean - exact) / se;
            worst = worst.max(z.abs());
            assert!(
                z.abs() < 3.0,
                "{label} ray {k}: path {mean} +- {se} vs quadrature {exact} ({z:.2} sigma)"
            );
        }
        eprintln!("{label}: worst deviation {worst:.2} standard errors");
    }
}

/// Single scattering of a thin spot beam (3 degrees) crossed far from its lamp: `path` against
/// the quadrature of the analytic estimator. Equiangular sampling clipped to the cone is what
/// finds the crossing; toward the lamp alone it is a sliver of the sampled angles.
#[test]
fn thin_spot_beam_single_scattering_matches_quadrature() {
    let device = Device::new().unwrap();
    let text = r#"
[render]
width = 8
height = 8
max_depth = 1
[camera]
from = [0, 0, -3]
to = [0, 0, 0]
fov = 50
[integrator]
path_spp = 16
[scene]
medium = "fog"
[[medium]]
name = "fog"
sigma_a = [0.02, 0.02, 0.02]
sigma_s = [0.1, 0.1, 0.1]
g = 0.3
[[light]]
type = "spot"
position = [-6, 0.5, 4]
to = [6, 0.2, 1]
intensity = [500, 500, 500]
cone = 3
falloff_start = 2
"#;
    let scene = parse(text, "spot-beam.toml", &[]);
    let world = World::new(&scene, &device).unwrap();
    let camera = Vec3::new(0.0, 0.0, -3.0);
    let mut worst_rel_se = 0.0f64;
    for (k, target) in [
        Vec3::new(0.0, 0.4, 2.5),
        Vec3::new(2.0, 0.3, 1.7),
        Vec3::new(-2.5, 0.45, 3.2),
    ]
    .into_iter()
    .enumerate()
    {
        let ray = Ray::new(camera, (target - camera).normalize());
        let exact = beamrad::estimate::analytic::single_scatter_radiance(&world, &ray).x as f64;
        assert!(exact > 0.0, "ray {k} misses the beam");
        let samples = estimate(&world, ray, 1, 20_000, 300 + k as u64);
        let (mean, se) = mean_and_stderr(&samples);
        let z = (mean - exact) / se;
        worst_rel_se = worst_rel_se.max(se / exact);
        eprintln!("ray {k}: path {mean} +- {se} vs quadrature {exact} ({z:.2} sigma)");
        assert!(z.abs() < 3.0, "ray {k}: path {mean} +- {se} vs {exact}");
    }
    assert!(
        worst_rel_se < 0.01,
        "relative standard error {worst_rel_se}"
    );
}

/// A shadow ray towards a point sampled on an area light stops just off the light's surface
/// (`World::unoccluded` with the sample's normal), not short of it along the ray: at grazing
/// angles the latter left its end within rounding of the light's own plane, so whether the
/// light shadowed its own sample was decided by Embree's rounding. With nothing else in the
/// scene, no sample may be shadowed, however grazing.
#[test]
fn area_light_samples_are_never_shadowed_by_the_light_itself() {
    let scene = parse(
        r#"
        [render]
        width = 4
        height = 4
        [camera]
        from = [0, 0, -5]
        to = [0, 0, 0]
        fov = 40
        [[shape]]
        type = "quad"
        origin = [-0.25, 1.98, -0.25]
        edge_u = [0.5, 0, 0]
        edge_v = [0, 0, 0.5]
        emission = [1, 1, 1]
        "#,
        "grazing.toml",
        &[],
    );
    let device = Device::new().unwrap();
    let world = World::new(&scene, &device).unwrap();
    let light = &world.lights[0];
    let mut sampler = Sampler::independent(Rng::new(5, Domain::Test, 0));
    let mut tested = 0;
    for i in 0..20_000 {
        // Beside the light and 1e-2 .. 1e-5 below its plane: the light faces down (edge_u x
        // edge_v points to -y), so these points see its front at grazing angles. (The smoky
        // box's light, where the old shortening shadowed 5% of such samples.)
        let height = 10f32.powi(-2 - (i % 4));
        let p = Vec3::new(
            0.3 + 0.6 * sampler.next_1d(),
            1.98 - height,
            1.6 * sampler.next_1d() - 0.8,
        );
        let Some(ls) = light.sample_li(p, sampler.next_2d()) else {
            continue;
        };
        tested += 1;
        assert!(
            world.unoccluded(p, ls.point, ls.normal),
            "sample {i}: {p} to {} shadowed by the light itself",
            ls.point
        );
    }
    assert!(tested > 10_000, "{tested} samples faced the light");
}

/// An emitting quad (radiance 2) behind a thin glass pane of index 1.5, seen through it at
/// normal incidence and at 60 degrees: the pane passes `1 - 2R/(1+R)` of the radiance (`R`
/// the Fresnel reflectance at that angle; the slab's internal bounces summed) straight on,
/// and what it reflects finds nothing behind the camera. In `path` per sample (each sample
/// transmits or reflects) and in a whole render by the beam estimate and `path`.
#[test]
fn a_thin_pane_passes_one_minus_its_slab_reflectance_straight_through() {
    use beamrad::material::fresnel_dielectric;
    use beamrad::render::{render, RenderOptions};
    let text = |estimator: &str, angle: f32| {
        let (s, c) = beamrad::math::sin_cos(angle.to_radians());
        format!(
            "[render]\nwidth = 8\nheight = 8\nspp = 64\nmax_depth = 4\n\
             [camera]\nfrom = [0, 0, -1]\nto = [0, 0, 0]\nfov = 1\n\
             [integrator]\nestimator = \"{estimator}\"\npath_spp = 64\n\
             [[material]]\nname = \"pane\"\ntype = \"thindielectric\"\nior = 1.5\n\
             [[shape]]\ntype = \"quad\"\norigin = [{ox}, -1, {oz}]\nedge_u = [0, 2, 0]\n\
             edge_v = [{ux}, 0, {uz}]\nmaterial = \"pane\"\n\
             [[shape]]\ntype = \"quad\"\norigin = [-1, -1, 1]\nedge_u = [0, 2, 0]\n\
             edge_v = [2, 0, 0]\nemission = [2, 2, 2]\n",
            ox = -0.4 * c,
            oz = 0.4 * s,
            ux = 0.8 * c,
            uz = -0.8 * s,
        )
    };
    let device = Device::new().unwrap();
    for angle in [0.0f32, 60.0] {
        // The slab's reflectance summed over its internal bounces, written out here.
        let r = fresnel_dielectric(beamrad::math::cos(angle.to_radians()), 1.5) as f64;
        let expect = 2.0 * (1.0 - 2.0 * r / (1.0 + r));
        let scene = parse(&text("path", angle), "pane.toml", &[]);
        let world = World::new(&scene, &device).unwrap();
        let ray = Ray::new(Vec3::new(0.0, 0.0, -1.0), Vec3::Z);
        let samples = estimate(&world, ray, 4, 40_000, 7);
        for &v in &samples {
            assert!(
                v == 0.0 || (v - 2.0).abs() < 1e-6,
                "{angle} deg: a sample of {v}"
            );
        }
        let (mean, err) = mean_and_stderr(&samples);
        assert!(
            (mean - expect).abs() < 4.0 * err,
            "{angle} deg: {mean} +- {err} vs {expect}"
        );
        for estimator in ["beam", "path"] {
            let scene = parse(&text(estimator, angle), "pane.toml", &[]);
            let image = render(&scene, &RenderOptions::default()).unwrap().image;
            let values: Vec<f64> = image.pixels.iter().map(|p| p.x as f64).collect();
            let mean = values.iter().sum::<f64>() / values.len() as f64;
            // 64 pixels x 64 samples of a two-valued variable.
            let err = 2.0 * (expect / 2.0 * (1.0 - expect / 2.0) / 4096.0).sqrt();
            assert!(
                (mean - expect).abs() < 4.0 * err,
                "{estimator}, {angle} deg: {mean} vs {expect} (+- {err})"
            );
        }
    }
}

/// A sphere of smoke (no surface: `interior` on a shape without material) lit by a point
/// light at its centre, seen from outside: single scattering has the 1D integral
/// `L = int sigma_s p(cos) I exp(-sigma_t (t - t_in)) exp(-sigma_t d) / d^2 dt` over the chord,
/// `d` the distance to the centre; integrated in the angle subtended at the light. The same
/// with the sphere given as a closed triangle mesh (its tessellation, 5e-4 of the radius off),
/// and with the smoke a grid of constant density 1 (from a `.vol` whose box holds the sphere)
/// inside the sphere: a grid medium in a shape is where both are.
#[test]
fn a_medium_inside_a_sphere_matches_quadrature() {
    let (sigma_s, sigma_a, g, intensity) = (0.8f64, 0.2f64, 0.3f64, 4.0f64);
    let inline = inline_mesh(&beamrad::scene::Geometry::Sphere {
        center: Vec3::ZERO,
        radius: 1.0,
    });
    let dir = tempfile::tempdir().unwrap();
    let vol = dir.path().join("ones.vol");
    std::fs::write(
        &vol,
        beamrad::medium::vol::vol_bytes([3, 3, 3], &[1.0; 27], Vec3::splat(-1.5), Vec3::splat(1.5)),
    )
    .unwrap();
    let sphere = "type = \"sphere\"\ncenter = [0, 0, 0]\nradius = 1\n";
    let device = Device::new().unwrap();
    for (shape, grid) in [
        (sphere.to_string(), String::new()),
        (inline, String::new()),
        (
            sphere.to_string(),
            format!("density = {{ file = {:?} }}\n", vol.to_str().unwrap()),
        ),
    ] {
        let text = format!(
            "[render]\nwidth = 8\nheight = 8\nmax_depth = 1\n\
             [camera]\nfrom = [0, 0, -3]\nto = [0, 0, 0]\nfov = 45\n\
             [integrator]\nestimator = \"path\"\n\
             [[medium]]\nname = \"smoke\"\nsigma_a = [{sigma_a}, {sigma_a}, {sigma_a}]\n\
             sigma_s = [{sigma_s}, {sigma_s}, {sigma_s}]\ng = {g}\n{grid}\
             [[shape]]\n{shape}interior = \"smoke\"\n\
             [[light]]\ntype = \"point\"\nposition = [0, 0, 0]\n\
             intensity = [{intensity}, {intensity}, {intensity}]\n"
        );
        let scene = parse(&text, "sphere.toml", &[]);
        let world = World::new(&scene, &device).unwrap();
        // The camera is outside any medium; inside the sphere is the smoke (and only there:
        // the grid's box holds the sphere's corners too).
        assert_eq!(world.media.at(Vec3::new(0.0, 0.0, -3.0)), None);
        assert_eq!(world.media.at(Vec3::new(0.2, 0.3, 0.1)), Some(0));
        assert_eq!(world.media.at(Vec3::new(0.9, 0.9, 0.0)), None);
        let camera = Vec3::new(0.0, 0.0, -3.0);
        for (k, target) in [
            Vec3::new(0.25, 0.0, 0.0),
            Vec3::new(0.0, 0.6, 0.0),
            Vec3::new(-0.5, -0.5, 0.0),
        ]
        .into_iter()
        .enumerate()
        {
            let ray = Ray::new(camera, (target - camera).normalize());
            let (o, w) = (ray.origin.as_dvec3(), ray.dir.as_dvec3());
            let t0 = -o.dot(w);
            let h = (o + w * t0).length();
            let half = (1.0 - h * h).sqrt();
            let (t_in, t_out) = (t0 - half, t0 + half);
            let (phi_in, phi_out) = (
                beamrad::math::atan2(-half, h),
                beamrad::math::atan2(half, h),
            );
            let f = |phi: f64| {
                let (s, c) = beamrad::math::sin_cos(phi);
                let t = t0 + h * s / c;
                let d = h / c;
                exp(-(sigma_s + sigma_a) * ((t - t_in) + d)) * hg(g, -s)
            };
            let n = 4000;
            let dx = (phi_out - phi_in) / n as f64;
            let mut sum = f(phi_in) + f(phi_out);
            for i in 1..n {
                sum += f(phi_in + i as f64 * dx) * if i % 2 == 1 { 4.0 } else { 2.0 };
            }
            let exact = sigma_s * intensity / h * sum * dx / 3.0;
            assert!(t_out > t_in);
            let samples = estimate(&world, ray, 1, 40_000, 300 + k as u64);
            let (mean, se) = mean_and_stderr(&samples);
            let z = (mean - exact) / se;
            assert!(
                z.abs() < 3.5,
                "ray {k}: path {mean} +- {se} vs quadrature {exact} ({z:.2} sigma)"
            );
        }
    }
}

/// Every estimator walks a shape's interior: the sphere of smoke above rendered by the beam
/// estimate and the conventional march agrees with `path` (image means within 5%: measured
/// -2.3% and +0.4%, the estimators' bias at 1e5 photons); smoke in a box gives the same
/// image as inside a 12-triangle cube mesh (recognised as its box), and smoke in a sphere
/// nearly the same as inside its tessellation (the mesh path).
#[test]
fn every_estimator_renders_media_inside_shapes() {
    use beamrad::render::{render, RenderOptions};
    let text = |estimator: &str, shape: &str, bounds: &str| {
        format!(
            "[render]\nwidth = 16\nheight = 16\nspp = 4\nmax_depth = 2\n\
             [camera]\nfrom = [0, 0, -3]\nto = [0, 0, 0]\nfov = 45\n\
             [integrator]\nestimator = \"{estimator}\"\nvolume_photons = 100000\n\
             path_spp = 256\nk = 32\nstep = 0.01\n\
             [[medium]]\nname = \"smoke\"\nsigma_a = [0.2, 0.2, 0.2]\n\
             sigma_s = [0.8, 0.8, 0.8]\ng = 0.3\n{bounds}\
             {shape}\
             [[light]]\ntype = \"point\"\nposition = [0, 0.1, 0]\nintensity = [4, 4, 4]\n"
        )
    };
    let mean = |scene: &beamrad::scene::Scene| {
        let image = render(scene, &RenderOptions::default()).unwrap().image;
        assert!(image
            .pixels
            .iter()
            .all(|p| p.is_finite() && p.min_element() >= 0.0));
        image.pixels.iter().map(|p| p.x as f64).sum::<f64>() / image.pixels.len() as f64
    };
    let sphere =
        "[[shape]]\ntype = \"sphere\"\ncenter = [0, 0, 0]\nradius = 1\ninterior = \"smoke\"\n";
    let reference = mean(&parse(&text("path", sphere, ""), "s.toml", &[]));
    assert!(reference > 0.0);
    for estimator in ["beam", "conventional"] {
        let m = mean(&parse(&text(estimator, sphere, ""), "s.toml", &[]));
        assert!(
            (m / reference - 1.0).abs() < 0.05,
            "{estimator}: image mean {m} vs path {reference}"
        );
    }
    let cube = beamrad::scene::Geometry::Box {
        min: Vec3::splat(-0.8),
        max: Vec3::splat(0.8),
    };
    let mesh = format!("[[shape]]\n{}interior = \"smoke\"\n", inline_mesh(&cube));
    let boxed = "bounds = { min = [-0.8, -0.8, -0.8], max = [0.8, 0.8, 0.8] }\n";
    for estimator in ["beam", "path"] {
        let a = mean(&parse(&text(estimator, "", boxed), "b.toml", &[]));
        let b = mean(&parse(&text(estimator, &mesh, ""), "m.toml", &[]));
        // The cube mesh is recognised as its box: the same region, the same image.
        assert_eq!(a, b, "{estimator}: box {a} vs cube mesh {b}");
    }
    // The general mesh path: the sphere's tessellation (9216 triangles through the
    // hierarchy) against the exact sphere, in the beam estimate.
    let inline = format!(
        "[[shape]]\n{}interior = \"smoke\"\n",
        inline_mesh(&beamrad::scene::Geometry::Sphere {
            center: Vec3::ZERO,
            radius: 1.0,
        })
    );
    let exact = mean(&parse(&text("beam", sphere, ""), "s.toml", &[]));
    let tessellated = mean(&parse(&text("beam", &inline, ""), "t.toml", &[]));
    assert!(
        (tessellated / exact - 1.0).abs() < 5e-3,
        "beam: sphere {exact} vs its mesh {tessellated}"
    );
}
