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
    estimate_channel(world, ray, max_depth, n, stream, 0)
}

fn estimate_channel(
    world: &World,
    ray: Ray,
    max_depth: u32,
    n: usize,
    stream: u64,
    channel: usize,
) -> Vec<f64> {
    let mut c = Counters::default();
    (0..n)
        .map(|i| {
            let mut sampler = Sampler::independent(Rng::new(stream, Domain::Test, i as u64));
            path_radiance(world, ray, max_depth, &mut sampler, &mut c)[channel] as f64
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

/// Shading normals: a coarse OBJ sphere (16 x 8 segments) with its exact vertex normals,
/// lit by a point light (direct light only), shades like the exact sphere far more closely
/// than the same mesh with `face_normals = true` (its facets: relMSE 5.2e-3 against 1.3e-2,
/// the rest is the coarse silhouette); and a hit's shading normal is the barycentric blend of
/// its vertices' normals, on the side of the face's.
#[test]
fn vertex_normals_shade_a_coarse_sphere_smoothly() {
    use beamrad::render::{render, RenderOptions};
    let dir = tempfile::tempdir().unwrap();
    let (nu, nv) = (16, 8);
    let mut obj = String::new();
    for j in 0..=nv {
        for i in 0..=nu {
            let (st, ct) = beamrad::math::sin_cos(std::f64::consts::PI * j as f64 / nv as f64);
            let (sp, cp) =
                beamrad::math::sin_cos(2.0 * std::f64::consts::PI * i as f64 / nu as f64);
            let (x, y, z) = (st * cp, ct, st * sp);
            obj += &format!("v {x} {y} {z}\nvn {x} {y} {z}\n");
        }
    }
    for j in 0..nv {
        for i in 0..nu {
            let a = j * (nu + 1) + i + 1;
            let (b, c, d) = (a + 1, a + nu + 2, a + nu + 1);
            obj += &format!("f {a}//{a} {d}//{d} {c}//{c}\nf {a}//{a} {c}//{c} {b}//{b}\n");
        }
    }
    let file = dir.path().join("ball.obj");
    std::fs::write(&file, obj).unwrap();
    let text = |shape: &str| {
        format!(
            "[render]\nwidth = 48\nheight = 48\nspp = 4\nmax_depth = 1\n\
             [camera]\nfrom = [0, 0, -4]\nto = [0, 0, 0]\nfov = 35\n\
             [integrator]\nestimator = \"path\"\npath_spp = 4\n\
             [[material]]\nname = \"white\"\ntype = \"diffuse\"\nreflectance = [0.8, 0.8, 0.8]\n\
             [[shape]]\n{shape}material = \"white\"\n\
             [[light]]\ntype = \"point\"\nposition = [2, 3, -3]\nintensity = [20, 20, 20]\n"
        )
    };
    let image = |shape: &str| {
        render(
            &parse(&text(shape), "ball.toml", &[]),
            &RenderOptions::default(),
        )
        .unwrap()
        .image
    };
    let mesh = format!("type = \"mesh\"\nfile = {:?}\n", file.to_str().unwrap());
    let exact = image("type = \"sphere\"\ncenter = [0, 0, 0]\nradius = 1\n");
    let smooth = image(&mesh);
    let faceted = image(&format!("{mesh}face_normals = true\n"));
    let e_smooth = beamrad::compare::compare(&smooth, &exact, None)
        .unwrap()
        .relmse;
    let e_faceted = beamrad::compare::compare(&faceted, &exact, None)
        .unwrap()
        .relmse;
    eprintln!("relMSE against the exact sphere: smooth {e_smooth:.3e}, faceted {e_faceted:.3e}");
    assert!(
        e_smooth < 0.5 * e_faceted,
        "smooth {e_smooth} vs faceted {e_faceted}"
    );

    // At a hit, the interpolated normal: within 1e-4 of the exact one, closer than the
    // face's, on the face normal's side (here inwards: the winding's).
    let scene = parse(&text(&mesh), "ball.toml", &[]);
    let device = Device::new().unwrap();
    let world = World::new(&scene, &device).unwrap();
    let ray = Ray::new(
        Vec3::new(0.0, 0.0, -4.0),
        Vec3::new(0.1, 0.05, 1.0).normalize(),
    );
    let h = world.intersect(&ray, f32::INFINITY).unwrap();
    let exact_normal = h.p.normalize();
    assert!(h.ns.dot(h.ng) > 0.0);
    assert!(
        h.ns.dot(exact_normal).abs() > 0.9999,
        "{} vs {exact_normal}",
        h.ns
    );
    assert!(h.ng.dot(exact_normal).abs() < h.ns.dot(exact_normal).abs());
}

/// Textures: a diffuse quad facing the camera under a constant sky of radiance `L` reflects
/// `rho(u, v) L` exactly. A checkerboard (Mitsuba's: `color0` where `u` and `v` are on the
/// same side of 1/2) and a 2x2 PNG bitmap (8-bit, sRGB-decoded, `v = 0` its top row), both
/// looked up at the hit's `(u, v)` (a quad's `(a, b)` of `origin + a edge_u + b edge_v`):
/// in `path` per ray against the exact value, and in the beam estimate's render pixel by
/// pixel against `rho(uv) L` at each pixel's centre.
#[test]
fn textured_reflectance_is_looked_up_at_the_hit() {
    use beamrad::render::{render, RenderOptions};
    let dir = tempfile::tempdir().unwrap();
    // sRGB 8-bit texels: top row 255 and 128 (red), bottom row 64 (green), 200 (blue).
    let png = dir.path().join("tex.png");
    let decode = beamrad::image::srgb_decode;
    let mut image = beamrad::image::Image::new(2, 2);
    let stored = [
        Vec3::new(1.0, 0.0, 0.0),
        Vec3::new(128.0 / 255.0, 0.0, 0.0),
        Vec3::new(0.0, 64.0 / 255.0, 0.0),
        Vec3::new(0.0, 0.0, 200.0 / 255.0),
    ];
    // The writer encodes linear values: give it the decoded ones so the file holds `stored`.
    for (p, s) in image.pixels.iter_mut().zip(stored) {
        *p = Vec3::new(decode(s.x), decode(s.y), decode(s.z));
    }
    image.write(&png).unwrap();
    let scene = |reflectance: &str, estimator: &str| {
        format!(
            "[render]\nwidth = 24\nheight = 24\nspp = 16\nmax_depth = 1\n\
             [camera]\nfrom = [0, 0, 3]\nto = [0, 0, 0]\nfov = 30\n\
             [integrator]\nestimator = \"{estimator}\"\npath_spp = 16\n\
             surface_photons = 20000\nvolume_photons = 0\n\
             [[material]]\nname = \"floor\"\ntype = \"diffuse\"\nreflectance = {reflectance}\n\
             [[shape]]\ntype = \"quad\"\norigin = [-1, -1, 0]\nedge_u = [2, 0, 0]\n\
             edge_v = [0, 2, 0]\nmaterial = \"floor\"\n\
             [[light]]\ntype = \"constant\"\nradiance = [1.5, 1.5, 1.5]\n"
        )
    };
    let checker = "{ checkerboard = [[0.8, 0.6, 0.4], [0.1, 0.2, 0.3]] }";
    let bitmap = format!(
        "{{ bitmap = {:?}, filter = \"nearest\" }}",
        png.to_str().unwrap()
    );
    let device = Device::new().unwrap();
    // (world point, its uv, the exact reflectance there)
    let c0 = Vec3::new(0.8, 0.6, 0.4);
    let c1 = Vec3::new(0.1, 0.2, 0.3);
    let texel = |i: usize| {
        Vec3::new(
            decode(stored[i].x),
            decode(stored[i].y),
            decode(stored[i].z),
        )
    };
    let cases = [
        (
            checker.to_string(),
            [
                (-0.5, -0.5, c0),
                (0.5, -0.5, c1),
                (-0.5, 0.5, c1),
                (0.5, 0.5, c0),
            ],
        ),
        // uv (0.25, 0.25) is the top-left texel, (0.75, 0.25) top-right, v = 0.75 the bottom row.
        (
            bitmap,
            [
                (-0.5, -0.5, texel(0)),
                (0.5, -0.5, texel(1)),
                (-0.5, 0.5, texel(2)),
                (0.5, 0.5, texel(3)),
            ],
        ),
    ];
    // Under a directional light straight down the quad's normal (irradiance E = 2), the
    // checkerboard's direct light is exactly rho(uv) E / pi, per square.
    let distant = scene(checker, "path").replace(
        "type = \"constant\"\nradiance = [1.5, 1.5, 1.5]",
        "type = \"directional\"\ndirection = [0, 0, -1]\nirradiance = [2, 2, 2]",
    );
    let world = World::new(&parse(&distant, "tex.toml", &[]), &device).unwrap();
    for (j, &(x, y, rho)) in cases[0].1.iter().enumerate() {
        let cam = Vec3::new(0.0, 0.0, 3.0);
        let ray = Ray::new(cam, (Vec3::new(x, y, 0.0) - cam).normalize());
        for c in 0..3 {
            let (mean, _) =
                mean_and_stderr(&estimate_channel(&world, ray, 1, 16, 350 + j as u64, c));
            let want = (rho[c] * 2.0 / std::f32::consts::PI) as f64;
            assert!(
                (mean - want).abs() < 1e-5,
                "({x}, {y}) channel {c}: {mean} vs {want}"
            );
        }
    }
    for (k, (reflectance, points)) in cases.iter().enumerate() {
        let world = World::new(
            &parse(&scene(reflectance, "path"), "tex.toml", &[]),
            &device,
        )
        .unwrap();
        for (j, &(x, y, rho)) in points.iter().enumerate() {
            let cam = Vec3::new(0.0, 0.0, 3.0);
            let ray = Ray::new(cam, (Vec3::new(x, y, 0.0) - cam).normalize());
            let hit = world.intersect(&ray, f32::INFINITY).unwrap();
            let uv = [(x + 1.0) / 2.0, (y + 1.0) / 2.0];
            assert!(
                (hit.uv[0] - uv[0]).abs() < 1e-5 && (hit.uv[1] - uv[1]).abs() < 1e-5,
                "{:?}",
                hit.uv
            );
            let exact = 1.5 * rho;
            for c in 0..3 {
                let samples =
                    estimate_channel(&world, ray, 1, 20_000, 300 + (10 * k + j) as u64, c);
                let (mean, se) = mean_and_stderr(&samples);
                let want = exact[c] as f64;
                assert!(
                    ((mean - want) / se.max(1e-9)).abs() < 4.0
                        && (mean - want).abs() < 0.02 * want.max(0.05),
                    "texture {k} at ({x}, {y}) channel {c}: {mean} +- {se} vs {want}"
                );
            }
        }
        // The beam estimator's render (surface NEE), each pixel against rho(uv) L at its
        // centre, away from the texture's edges (pixels whose corners see one value).
        let s = parse(&scene(reflectance, "beam"), "tex.toml", &[]);
        let out = render(&s, &RenderOptions::default()).unwrap().image;
        let (mut sum, mut want_sum, mut n) = (0.0f64, 0.0f64, 0);
        for py in 0..24u32 {
            for px in 0..24u32 {
                let value_at = |fx: f32, fy: f32| {
                    let ray = world.camera.ray(fx, fy);
                    let h = world.intersect(&ray, f32::INFINITY)?;
                    Some(world.bsdf(&h))
                };
                let corners: Vec<_> = [
                    (0.01, 0.01),
                    (0.99, 0.01),
                    (0.01, 0.99),
                    (0.99, 0.99),
                    (0.5, 0.5),
                ]
                .iter()
                .map(|&(dx, dy)| value_at(px as f32 + dx, py as f32 + dy))
                .collect();
                if corners.iter().any(|c| c.is_none() || *c != corners[4]) {
                    continue;
                }
                let Some(beamrad::material::Bsdf::Diffuse { reflectance }) = corners[4] else {
                    panic!("a diffuse quad");
                };
                let got = out.pixels[(py * 24 + px) as usize];
                sum += (got.x + got.y + got.z) as f64;
                want_sum += (1.5 * (reflectance.x + reflectance.y + reflectance.z)) as f64;
                n += 1;
                assert!(
                    (got - 1.5 * reflectance).abs().max_element()
                        < 0.35 * 1.5 * reflectance.max_element() + 0.02,
                    "texture {k}, pixel ({px}, {py}): {got} vs {}",
                    1.5 * reflectance
                );
            }
        }
        assert!(n > 300, "{n} pixels away from edges");
        assert!(
            (sum / want_sum - 1.0).abs() < 0.02,
            "texture {k}: image {sum} vs {want_sum}"
        );
    }
}

/// Glossy and layered surfaces: a smooth conductor under a constant sky reflects exactly
/// `F(cos) L` (the conductor Fresnel term of its `eta + i k`), and rough metals, rough glass
/// and plastics (smooth and rough) in a small smoky scene lit by a point light render the
/// same image mean in the beam and conventional estimators (photons stored on diffuse parts
/// only, next-event estimation and BSDF sampling at glossy hits, a plastic's base read from
/// the photon map and its coating followed) as in `path`.
#[test]
fn glossy_and_plastic_surfaces_agree_across_estimators() {
    use beamrad::render::{render, RenderOptions};
    let device = Device::new().unwrap();
    // Smooth gold under a sky of 2: F(cos theta) * 2 along the ray that sees it.
    let gold = "[render]\nwidth = 8\nheight = 8\nmax_depth = 1\n\
        [camera]\nfrom = [0, 2, -2]\nto = [0, 0, 0]\nfov = 40\n\
        [integrator]\nestimator = \"path\"\n\
        [[material]]\nname = \"gold\"\ntype = \"conductor\"\nmetal = \"Au\"\n\
        [[shape]]\ntype = \"quad\"\norigin = [-5, 0, -5]\nedge_u = [0, 0, 10]\nedge_v = [10, 0, 0]\n\
        material = \"gold\"\n\
        [[light]]\ntype = \"constant\"\nradiance = [2, 2, 2]\n";
    let world = World::new(&parse(gold, "gold.toml", &[]), &device).unwrap();
    let cam = Vec3::new(0.0, 2.0, -2.0);
    let ray = Ray::new(cam, (Vec3::new(0.3, 0.0, 0.5) - cam).normalize());
    let cos = -ray.dir.y;
    let (eta, k) = (
        Vec3::new(0.143, 0.374, 1.442),
        Vec3::new(3.983, 2.385, 1.603),
    );
    let f = beamrad::material::microfacet::fresnel_conductor(cos, eta, k);
    for c in 0..3 {
        let (mean, _) = mean_and_stderr(&estimate_channel(&world, ray, 1, 64, 400, c));
        let want = 2.0 * f[c] as f64;
        assert!(
            (mean - want).abs() < 1e-4 * want,
            "channel {c}: {mean} vs {want}"
        );
    }
    // Gold's colour: red reflects more than blue at this angle.
    assert!(f.x > 0.9 && f.z < 0.5, "{f}");

    let scene = |material: &str, estimator: &str| {
        format!(
            "[render]\nwidth = 32\nheight = 24\nspp = 16\nmax_depth = 4\n\
             [camera]\nfrom = [0, 1.2, -3]\nto = [0, 0.4, 0]\nfov = 45\n\
             [integrator]\nestimator = \"{estimator}\"\npath_spp = 256\n\
             volume_photons = 60000\nsurface_photons = 60000\n\
             [[medium]]\nname = \"smoke\"\nsigma_a = [0.05, 0.05, 0.05]\nsigma_s = [0.4, 0.4, 0.4]\n\
             g = 0.3\nbounds = {{ min = [-1.5, 0, -1.5], max = [1.5, 1.5, 1.5] }}\n\
             [[material]]\nname = \"test\"\n{material}\n\
             [[material]]\nname = \"white\"\ntype = \"diffuse\"\nreflectance = [0.7, 0.7, 0.7]\n\
             [[shape]]\ntype = \"quad\"\norigin = [-2, 0, -2]\nedge_u = [0, 0, 4]\nedge_v = [4, 0, 0]\n\
             material = \"test\"\n\
             [[shape]]\ntype = \"quad\"\norigin = [-2, 0, 1.5]\nedge_u = [4, 0, 0]\nedge_v = [0, 2, 0]\n\
             material = \"white\"\n\
             [[shape]]\ntype = \"sphere\"\ncenter = [0.4, 0.35, 0.2]\nradius = 0.35\n\
             material = \"test\"\n\
             [[light]]\ntype = \"point\"\nposition = [-0.6, 1.3, -0.4]\nintensity = [3, 3, 3]\n"
        )
    };
    let materials = [
        "type = \"conductor\"\nmetal = \"Cu\"\nroughness = 0.25\ndistribution = \"ggx\"",
        "type = \"conductor\"\nmetal = \"Al\"\nroughness = [0.1, 0.4]\ndistribution = \"beckmann\"",
        "type = \"plastic\"\nreflectance = [0.6, 0.3, 0.2]",
        "type = \"plastic\"\nreflectance = [0.2, 0.5, 0.6]\nroughness = 0.15",
        "type = \"roughdielectric\"\nior = 1.5\nroughness = 0.2",
        "type = \"diffuse\"\nreflectance = [0.7, 0.6, 0.5]\nroughness = 0.5",
        "type = \"roughdielectric\"\nior = 1.33\nroughness = 0.3\n\
         specular_transmittance = [0.9, 0.6, 0.3]",
    ];
    let mean = |s: &beamrad::scene::Scene| {
        let image = render(s, &RenderOptions::default()).unwrap().image;
        assert!(image
            .pixels
            .iter()
            .all(|p| p.is_finite() && p.min_element() >= 0.0));
        image
            .pixels
            .iter()
            .map(|p| (p.x + p.y + p.z) as f64)
            .sum::<f64>()
            / image.pixels.len() as f64
    };
    for m in materials {
        let reference = mean(&parse(&scene(m, "path"), "glossy.toml", &[]));
        for estimator in ["beam", "conventional"] {
            let got = mean(&parse(&scene(m, estimator), "glossy.toml", &[]));
            eprintln!(
                "{m:?} {estimator}: {got:.5} vs path {reference:.5} ({:+.2}%)",
                100.0 * (got / reference - 1.0)
            );
            assert!(
                (got / reference - 1.0).abs() < 0.05,
                "{m}: {estimator} {got} vs path {reference}"
            );
        }
    }
}

/// Tinted glass: under a sky of radiance `L`, a camera ray through a thin pane sees
/// `L (R' t_r + (1 - R') t_t)` (`R'` the slab's reflectance at that angle, `t_r`, `t_t` the
/// `specular_reflectance` and `specular_transmittance` tints) and through a smooth glass
/// ball, whose every path ends on the sky after reflections and refractions each tinted,
/// no more than the clear ball's; per channel, in `path`.
#[test]
fn tinted_glass_scales_reflection_and_transmission() {
    let device = Device::new().unwrap();
    let scene = |material: &str, shape: &str| {
        format!(
            "[render]\nwidth = 8\nheight = 8\nmax_depth = 16\n\
             [camera]\nfrom = [0, 0, -3]\nto = [0, 0, 0]\nfov = 40\n\
             [integrator]\nestimator = \"path\"\n\
             [[material]]\nname = \"glass\"\n{material}\n\
             [[shape]]\n{shape}material = \"glass\"\n\
             [[light]]\ntype = \"constant\"\nradiance = [2, 2, 2]\n"
        )
    };
    let pane = "type = \"quad\"\norigin = [-1, -1, 0]\nedge_u = [2, 0, 0]\nedge_v = [0, 2, 0]\n";
    let tinted = "type = \"thindielectric\"\nior = 1.5\n\
                  specular_reflectance = [1, 0.5, 0.25]\nspecular_transmittance = [0.2, 0.6, 0.9]";
    let world = World::new(&parse(&scene(tinted, pane), "pane.toml", &[]), &device).unwrap();
    let cam = Vec3::new(0.0, 0.0, -3.0);
    let ray = Ray::new(cam, (Vec3::new(0.3, 0.2, 0.0) - cam).normalize());
    let cos = ray.dir.z.abs();
    let r =
        beamrad::material::thin_slab_reflectance(beamrad::material::fresnel_dielectric(cos, 1.5));
    let (t_r, t_t) = ([1.0, 0.5, 0.25], [0.2, 0.6, 0.9]);
    for c in 0..3 {
        let (mean, se) = mean_and_stderr(&estimate_channel(
            &world,
            ray,
            16,
            20_000,
            500 + c as u64,
            c,
        ));
        let want = 2.0 * (r * t_r[c] + (1.0 - r) * t_t[c]) as f64;
        assert!(
            ((mean - want) / se.max(1e-9)).abs() < 4.0 && (mean - want).abs() < 0.02 * want,
            "pane channel {c}: {mean} +- {se} vs {want}"
        );
    }
    // A ball: clear glass gives the sky back (every path leaves to it), a tint only takes.
    let ball = "type = \"sphere\"\ncenter = [0, 0, 0]\nradius = 0.8\n";
    let ray = Ray::new(cam, (Vec3::new(0.1, 0.1, 0.0) - cam).normalize());
    let clear = World::new(
        &parse(
            &scene("type = \"dielectric\"\nior = 1.5", ball),
            "b.toml",
            &[],
        ),
        &device,
    )
    .unwrap();
    let (mean, se) = mean_and_stderr(&estimate_channel(&clear, ray, 16, 20_000, 510, 0));
    assert!(
        (mean - 2.0).abs() < 4.0 * se + 0.02,
        "clear ball: {mean} +- {se}"
    );
    let blue = World::new(
        &parse(
            &scene(
                "type = \"dielectric\"\nior = 1.5\nspecular_transmittance = [0.5, 0.8, 1]",
                ball,
            ),
            "b.toml",
            &[],
        ),
        &device,
    )
    .unwrap();
    let means: Vec<f64> = (0..3)
        .map(|c| mean_and_stderr(&estimate_channel(&blue, ray, 16, 20_000, 520 + c as u64, c)).0)
        .collect();
    // Two refractions at about 96% each: red about 0.5^2 of the sky, blue all of it.
    assert!(
        means[0] < 0.35 * 2.0 && means[1] < means[2] && (means[2] - 2.0).abs() < 0.05,
        "{means:?}"
    );
}
