//! The photon-map estimators (conventional and beam) against the single-scattering quadrature,
//! against each other, and against the `path` reference.

mod common;

use beamrad::compare::compare;
use beamrad::estimate::Counters;
use beamrad::image::Image;
use beamrad::math::Ray;
use beamrad::render::{render, Prepared, RenderOptions};
use beamrad::scene::{LightDesc, Scene};
use common::*;

/// Camera rays through the centres of an n x n grid of the scene's image.
fn grid_rays(scene: &Scene, n: u32) -> Vec<Ray> {
    let cam = beamrad::camera::Camera::new(&scene.camera, n, n);
    (0..n * n)
        .map(|i| cam.ray((i % n) as f32 + 0.5, (i / n) as f32 + 0.5))
        .collect()
}

fn quadrature(scene: &Scene, rays: &[Ray]) -> Vec<f64> {
    let m = &scene.media[0];
    let LightDesc::Point {
        position,
        intensity,
    } = scene.lights[0]
    else {
        panic!("point light expected")
    };
    rays.iter()
        .map(|r| {
            single_scatter_quadrature(
                r,
                position,
                intensity.x as f64,
                m.sigma_s.x as f64,
                (m.sigma_s.x + m.sigma_a.x) as f64,
                m.g as f64,
            )
        })
        .collect()
}

/// relMSE as cli.md defines it, and the relative bias of the mean.
fn errors(test: &[f64], reference: &[f64]) -> (f64, f64) {
    let n = test.len() as f64;
    let relmse = test
        .iter()
        .zip(reference)
        .map(|(t, r)| (t - r).powi(2) / (r * r + 1e-2))
        .sum::<f64>()
        / n;
    let bias = test.iter().sum::<f64>() / reference.iter().sum::<f64>() - 1.0;
    (relmse, bias)
}

fn estimate(scene: &Scene, rays: &[Ray]) -> Vec<f64> {
    let prepared = Prepared::new(scene.clone(), &RenderOptions::default()).unwrap();
    let mut c = Counters::default();
    rays.iter()
        .enumerate()
        .map(|(i, r)| prepared.radiance(*r, i as u64, &mut c).x as f64)
        .collect()
}

/// Mean relMSE and mean bias of `scene` over the seeds 1..=4 (photon maps and camera samples
/// change with the seed): a lucky or unlucky seed can neither pass nor fail a test alone.
fn over_seeds(scene: &Scene, rays: &[Ray], exact: &[f64]) -> (f64, f64) {
    let seeds = 1..=4u64;
    let n = seeds.clone().count() as f64;
    let (mut relmse, mut bias) = (0.0, 0.0);
    for seed in seeds {
        let mut s = scene.clone();
        s.render.seed = seed;
        let (e, b) = errors(&estimate(&s, rays), exact);
        relmse += e / n;
        bias += b / n;
    }
    (relmse, bias)
}

/// On the analytic scene, k = 32, means over 4 seeds: the beam estimate's relMSE is below
/// 8e-5 at 400k photons and lower than at 100k, its mean bias within 0.6%; the conventional
/// estimate's relMSE is below 6e-5 and its bias within 2%; for isotropic, forward and
/// backward scattering.
///
/// Measured (12x12 rays): beam 1.4e-5 to 2.8e-5 at 400k with bias <= 0.3%; with independent
/// (not quasi-random) photons it was 1.8e-4 to 2.7e-4, so the bound also guards the photon
/// sequence. The conventional estimate's bias comes out near -1%: its k-NN density counts the
/// k - 1 photons inside the sphere through the k-th, exact for Poisson-distributed photons,
/// while quasi-random photons are more even than Poisson ones (docs/accuracy.md).
#[test]
fn single_scattering_over_seeds_converges_to_quadrature() {
    for g in ["0.0", "0.7", "-0.6"] {
        let scene = |est: &str, n: &str| {
            load(
                "single-scatter.toml",
                &[
                    ("medium.0.g", g),
                    ("integrator.k", "32"),
                    ("integrator.estimator", est),
                    ("integrator.volume_photons", n),
                ],
            )
        };
        let base = scene("beam", "100000");
        let rays = grid_rays(&base, 12);
        let exact = quadrature(&base, &rays);
        let beam_100k = over_seeds(&base, &rays, &exact);
        let beam = over_seeds(&scene("beam", "400000"), &rays, &exact);
        let conv = over_seeds(&scene("conventional", "400000"), &rays, &exact);
        for (label, (relmse, bias)) in [
            ("beam 100k", beam_100k),
            ("beam 400k", beam),
            ("conventional 400k", conv),
        ] {
            eprintln!(
                "g = {g:>4} {label:>18}: relMSE {relmse:.3e}, bias {:+.2}%",
                100.0 * bias
            );
        }
        assert!(beam.0 < 8e-5, "g = {g}: beam relMSE {:.3e} at 400k", beam.0);
        assert!(
            beam.0 < beam_100k.0,
            "g = {g}: beam relMSE does not decrease from 100k to 400k photons"
        );
        assert!(beam.1.abs() < 0.006, "g = {g}: beam bias {:.4}", beam.1);
        assert!(conv.0 < 6e-5, "g = {g}: conventional relMSE {:.3e}", conv.0);
        assert!(
            conv.1.abs() < 0.02,
            "g = {g}: conventional bias {:.4}",
            conv.1
        );
    }
}

/// With a fixed radius on the same photon map, the conventional estimate's marching limit
/// (step -> 0) of `sum_j p Phi_j / (4/3 pi R^3)` integrated along the ray equals the beam
/// estimate with the kernel that integrates the sphere's chord:
/// `integral over t of 1_{|x_t - x_j| < R} / (4/3 pi R^3) dt = 2 sqrt(R^2 - d^2) / (4/3 pi R^3)`,
/// whose disc integral is 1. Its mean over the disc equals the constant kernel's `1 / (pi R^2)`,
/// so on a smooth photon density the two estimates agree up to noise; we check agreement
/// of image means to 1% and per-ray relMSE against each other below 2e-3.
#[test]
fn beam_equals_conventional_in_the_small_step_limit_with_fixed_radius() {
    let set = |est: &'static str| {
        load(
            "single-scatter.toml",
            &[
                ("integrator.estimator", est),
                ("integrator.radius", "0.15"),
                ("integrator.step", "0.002"),
                ("integrator.volume_photons", "200000"),
            ],
        )
    };
    let rays = grid_rays(&set("beam"), 8);
    let beam = estimate(&set("beam"), &rays);
    let conv = estimate(&set("conventional"), &rays);
    let (relmse, bias) = errors(&conv, &beam);
    eprintln!(
        "conventional vs beam, fixed radius: relMSE {relmse:.3e}, bias {:+.3}%",
        100.0 * bias
    );
    assert!(bias.abs() < 0.01, "mean differs by {:.3}%", 100.0 * bias);
    assert!(relmse < 2e-3, "relMSE {relmse:.3e}");
}

/// Multiple scattering in the smoky box: the beam estimate (and the conventional one) against
/// a `path` reference. The tolerance, relMSE < 0.02 on a 32x32 image, is set by the
/// reference's own noise (a path-traced glass caustic in smoke at 2048 spp) and the
/// photon-map blur at 200k photons; a missing or doubled light transport term (e.g. double
/// counted direct light, a wrong sigma_s convention) gives relMSE > 0.1 and a bias > 10%.
#[test]
fn smoky_box_multiple_scattering_matches_path_reference() {
    let small = [("render.width", "32"), ("render.height", "32")];
    let with = |extra: &[(&'static str, &'static str)]| {
        let mut o = small.to_vec();
        o.extend_from_slice(extra);
        load("smoky-box.toml", &o)
    };
    let opts = RenderOptions::default();
    let reference = render(
        &with(&[
            ("integrator.estimator", "path"),
            ("integrator.path_spp", "2048"),
        ]),
        &opts,
    )
    .unwrap()
    .image;
    let photons = [
        ("integrator.volume_photons", "200000"),
        ("integrator.surface_photons", "100000"),
        ("render.spp", "16"),
    ];
    for est in ["beam", "conventional"] {
        let mut o = photons.to_vec();
        o.push(("integrator.estimator", est));
        let image: Image = render(&with(&o), &opts).unwrap().image;
        let e = compare(&image, &reference, None).unwrap();
        eprintln!(
            "{est}: relMSE {:.3e}, bias {:+.2}%",
            e.relmse,
            100.0 * e.relative_bias
        );
        assert!(e.relmse < 0.02, "{est}: relMSE {:.3e}", e.relmse);
        assert!(
            e.relative_bias.abs() < 0.05,
            "{est}: bias {:.3}",
            e.relative_bias
        );
    }
}

/// A sun over fog that fills all space, with a diffuse ground plane (the outdoor case): the
/// beam estimate's image mean over two seeds within 3% of `path` (single scattering and
/// direct light: max_depth = 1; measured +0.8%), and the photons emitted where the camera
/// sees: the disc the sun enters through lights every point of the world's bounds and
/// (measured) 99.9% of the view frustum out to the fog's view depth, and 1.5% of the stored
/// photons land inside that frustum (most scatter in the fog between the disc and the view:
/// the cost of a medium that fills all space).
#[test]
fn sun_over_fog_filling_all_space_matches_path() {
    use beamrad::photon::trace::{trace_photons, MapKind, TraceSettings};
    let text = "[render]\nwidth = 24\nheight = 16\nspp = 2\nmax_depth = 1\n\
        [camera]\nfrom = [0, 1, -4]\nto = [0, 0.6, 0]\nfov = 50\n\
        [integrator]\nvolume_photons = 300_000\nsurface_photons = 0\nk = 16\npath_spp = 256\n\
        [scene]\nmedium = \"fog\"\n\
        [[medium]]\nname = \"fog\"\nsigma_a = [0.05, 0.05, 0.05]\nsigma_s = [0.3, 0.3, 0.3]\ng = 0.5\n\
        [[material]]\nname = \"ground\"\ntype = \"diffuse\"\nreflectance = [0.5, 0.5, 0.5]\n\
        [[shape]]\ntype = \"quad\"\norigin = [-6, 0, -6]\nedge_u = [0, 0, 12]\nedge_v = [12, 0, 0]\nmaterial = \"ground\"\n\
        [[light]]\ntype = \"sun\"\ndirection = [0.4, -1, 0.6]\nirradiance = [3, 3, 3]\n";
    let mean = |overrides: &[(&str, &str)]| {
        let scene = parse(text, "sun.toml", overrides);
        let image = render(&scene, &RenderOptions::default()).unwrap().image;
        image.pixels.iter().map(|p| p.x as f64).sum::<f64>() / image.pixels.len() as f64
    };
    let reference = mean(&[("integrator.estimator", "path")]);
    let beam = (mean(&[("render.seed", "1")]) + mean(&[("render.seed", "2")])) / 2.0;
    eprintln!(
        "sun over fog: beam {beam:.5} vs path {reference:.5} ({:+.2}%)",
        100.0 * (beam / reference - 1.0)
    );
    assert!(
        (beam / reference - 1.0).abs() < 0.03,
        "beam {beam} vs path {reference}"
    );

    // Every point the camera sees inside the world's bounds is lit through the disc; of the
    // view frustum out to the fog's view depth, the part on the sun's side of the disc's
    // plane is not (the stated loss, measured here).
    let scene = parse(text, "sun.toml", &[]);
    let device = beamrad::embree::Device::new().unwrap();
    let world = beamrad::world::World::new(&scene, &device).unwrap();
    let depth = beamrad::world::VIEW_DEPTH / 0.35;
    let camera = beamrad::camera::Camera::new(&scene.camera, 24, 16);
    let (mut lit, mut total) = (0, 0);
    for i in 0..=8 {
        for j in 0..=8 {
            let r = camera.ray(3.0 * i as f32, 2.0 * j as f32);
            for k in 1..=20 {
                let p = r.at(depth * k as f32 / 20.0);
                let is_lit = world.lights[0].sample_li(p, (0.5, 0.5)).is_some();
                assert!(
                    is_lit || !world.bounds.contains(p),
                    "{p} in the world's bounds gets no sunlight"
                );
                lit += is_lit as u32;
                total += 1;
            }
        }
    }
    eprintln!(
        "sun over fog: {:.1}% of the view frustum (to depth {depth:.1}) lit",
        100.0 * lit as f64 / total as f64
    );
    assert!(lit * 2 > total, "{lit} of {total}");
    let traced = trace_photons(
        &world,
        &TraceSettings {
            kind: MapKind::Volume,
            target: 100_000,
            max_depth: 1,
            seed: 1,
            max_paths: u64::MAX,
            sequence: beamrad::scene::SampleSequence::QuasiRandom,
        },
        &|_, _| {},
    );
    let seen = traced
        .photons
        .iter()
        .filter(|ph| {
            (ph.position - camera.position()).length() <= depth
                && camera
                    .project(ph.position)
                    .is_some_and(|(x, y)| (0.0..=24.0).contains(&x) && (0.0..=16.0).contains(&y))
        })
        .count() as f64
        / traced.photons.len() as f64;
    eprintln!(
        "sun over fog: {:.1}% of the photons inside the view frustum",
        100.0 * seen
    );
    assert!(seen > 0.01, "{seen}");
}

/// A box of smoke under a constant environment (light from every direction, through the
/// environment's discs): the beam and conventional estimates' image means (two seeds)
/// within 2% and 5% of `path`, and the furnace's conservative box gives the environment's
/// radiance back in the beam estimate too (within 2%).
#[test]
fn constant_environment_lights_a_medium_alike_in_every_estimator() {
    let text = |sigma_a: f32| {
        format!(
            "[render]\nwidth = 20\nheight = 20\nspp = 2\nmax_depth = 32\n\
             [camera]\nfrom = [0, 0.5, -3]\nto = [0, 0, 0]\nfov = 50\n\
             [integrator]\nvolume_photons = 150_000\nsurface_photons = 0\npath_spp = 128\n\
             [[medium]]\nname = \"smoke\"\nsigma_a = [{sigma_a}, {sigma_a}, {sigma_a}]\n\
             sigma_s = [1.5, 1.2, 0.9]\ng = 0.3\n\
             bounds = {{ min = [-0.8, -0.8, -0.8], max = [0.8, 0.8, 0.8] }}\n\
             [[light]]\ntype = \"constant\"\nradiance = [1, 1, 1]\n"
        )
    };
    let mean = |t: &str, overrides: &[(&str, &str)]| {
        let scene = parse(t, "env.toml", overrides);
        let image = render(&scene, &RenderOptions::default()).unwrap().image;
        let n = image.pixels.len() as f64;
        image
            .pixels
            .iter()
            .map(|p| p.x as f64 + p.z as f64)
            .sum::<f64>()
            / (2.0 * n)
    };
    let absorbing = text(0.4);
    let reference = mean(&absorbing, &[("integrator.estimator", "path")]);
    for (estimator, bound) in [("beam", 0.02), ("conventional", 0.05)] {
        let m = (mean(&absorbing, &[("integrator.estimator", estimator)])
            + mean(
                &absorbing,
                &[("integrator.estimator", estimator), ("render.seed", "1")],
            ))
            / 2.0;
        eprintln!(
            "environment: {estimator} {m:.5} vs path {reference:.5} ({:+.2}%)",
            100.0 * (m / reference - 1.0)
        );
        assert!(
            (m / reference - 1.0).abs() < bound,
            "{estimator}: {m} vs {reference}"
        );
    }
    let furnace = mean(&text(0.0), &[]);
    eprintln!("environment furnace: beam {furnace:.5} vs 1");
    assert!((furnace - 1.0).abs() < 0.02, "furnace {furnace}");
}

/// A box of smoke and a floor under an environment map (an EXR with a bright patch above a
/// dim sky, turned by its transform): the beam estimate's image mean over two seeds within 2%
/// of `path`'s, and the map seen directly where rays escape.
#[test]
fn environment_map_lights_a_medium_alike_in_path_and_beam() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (64u32, 32u32);
    let mut sky = Image::new(w, h);
    for j in 0..h {
        for i in 0..w {
            let patch = (20..26).contains(&i) && (6..10).contains(&j);
            sky.pixels[(j * w + i) as usize] = if patch {
                beamrad::math::Vec3::new(40.0, 36.0, 30.0)
            } else {
                beamrad::math::Vec3::new(0.2, 0.3, 0.5) * (1.0 - j as f32 / h as f32)
            };
        }
    }
    let file = dir.path().join("sky.exr");
    sky.write(&file).unwrap();
    let text = format!(
        "[render]\nwidth = 24\nheight = 16\nspp = 2\nmax_depth = 8\n\
         [camera]\nfrom = [0, 0.8, -3.5]\nto = [0, 0.3, 0]\nfov = 55\n\
         [integrator]\nvolume_photons = 150_000\nsurface_photons = 60_000\npath_spp = 256\n\
         [[medium]]\nname = \"smoke\"\nsigma_a = [0.2, 0.2, 0.2]\nsigma_s = [1.2, 1.0, 0.8]\ng = 0.2\n\
         bounds = {{ min = [-0.7, 0, -0.7], max = [0.7, 1.2, 0.7] }}\n\
         [[material]]\nname = \"floor\"\ntype = \"diffuse\"\nreflectance = [0.5, 0.5, 0.5]\n\
         [[shape]]\ntype = \"quad\"\norigin = [-3, 0, -3]\nedge_u = [0, 0, 6]\nedge_v = [6, 0, 0]\nmaterial = \"floor\"\n\
         [[light]]\ntype = \"envmap\"\nfile = {:?}\nscale = 1.5\ntransform = {{ rotate = [0, 1, 0, 40] }}\n",
        file.to_str().unwrap()
    );
    let mean = |overrides: &[(&str, &str)]| {
        let scene = parse(&text, "envmap.toml", overrides);
        let image = render(&scene, &RenderOptions::default()).unwrap().image;
        let n = image.pixels.len() as f64;
        image
            .pixels
            .iter()
            .map(|p| (p.x + p.y + p.z) as f64)
            .sum::<f64>()
            / (3.0 * n)
    };
    let reference = mean(&[("integrator.estimator", "path")]);
    let beam = (mean(&[]) + mean(&[("render.seed", "1")])) / 2.0;
    eprintln!(
        "environment map: beam {beam:.5} vs path {reference:.5} ({:+.2}%)",
        100.0 * (beam / reference - 1.0)
    );
    assert!(reference > 0.0);
    assert!(
        (beam / reference - 1.0).abs() < 0.02,
        "beam {beam} vs path {reference}"
    );
}

/// Progressive passes converge: on the analytic scene (the light just above the image) with
/// discs wide enough to leave a clear bias (a fixed radius of 0.3), the bias over six seeds
/// of the rows nearest the light shrinks with passes, and the relMSE against the exact pixel
/// integrals falls, as the shrinking radii promise (`integrator.alpha` = 2/3: the mean of 16
/// passes' kernel areas is 0.58 of the first's).
///
/// Measured: +10.5% at 1 pass, +9.7% at 4, +6.9% at 16 (0.66x: at this radius the bias
/// grows less than quadratically with it); relMSE 1.18e-3, 7.9e-4, 3.7e-4.
#[test]
fn progressive_passes_shrink_the_bias_over_seeds_and_the_error() {
    use beamrad::image::Crop;
    use beamrad::progressive::{self, Budget};
    let scene = |est: &str, seed: &str| {
        load(
            "single-scatter.toml",
            &[
                ("render.width", "16"),
                ("render.height", "16"),
                ("render.spp", "2"),
                ("render.seed", seed),
                ("integrator.k", "200"),
                ("integrator.estimator", est),
                ("integrator.volume_photons", "20000"),
                // Out of view, above the image: a bias that is the radii's, not the heavy
                // tail of the pixels next to the light's image.
                ("light.0.position", "[0.3, 1.8, 0.5]"),
                ("integrator.radius", "0.3"),
            ],
        )
    };
    let exact = render(&scene("analytic", "1"), &RenderOptions::default())
        .unwrap()
        .image;
    let checkpoints = [1u32, 4, 16];
    let seeds = ["1", "2", "3", "4", "5", "6"];
    let mut mean_images: Vec<Vec<f64>> = vec![vec![0.0; 256]; checkpoints.len()];
    let mut relmse = vec![0.0; checkpoints.len()];
    for seed in seeds {
        let s = scene("beam", seed);
        let budget = Budget {
            passes: Some(16),
            ..Budget::default()
        };
        let mut at = Vec::new();
        progressive::render(
            &s,
            Crop::full(16, 16),
            &budget,
            None,
            &RenderOptions::default(),
            &mut |r| {
                if checkpoints.contains(&r.state.passes()) {
                    at.push(r.state.accumulator.image());
                }
            },
        )
        .unwrap();
        assert_eq!(at.len(), checkpoints.len());
        for (c, im) in at.iter().enumerate() {
            for (m, p) in mean_images[c].iter_mut().zip(&im.pixels) {
                *m += p.x as f64 / seeds.len() as f64;
            }
            relmse[c] += compare(im, &exact, None).unwrap().relmse / seeds.len() as f64;
        }
    }
    // The two rows nearest the light, where the discs are widest against the radiance's
    // curvature: there the bias stands far above what the photon maps of six seeds leave
    // (a map's photons fluctuate together, about 1% image-wide at 20k photons).
    let top = 0..32;
    let exact_sum: f64 = exact.pixels[top.clone()].iter().map(|p| p.x as f64).sum();
    let bias: Vec<f64> = mean_images
        .iter()
        .map(|m| m[top.clone()].iter().sum::<f64>() / exact_sum - 1.0)
        .collect();
    for (c, n) in checkpoints.iter().enumerate() {
        eprintln!(
            "{n:>2} passes: bias of the top rows {:+.3}%, relMSE {:.3e}",
            100.0 * bias[c],
            relmse[c]
        );
    }
    assert!(
        bias[0].abs() > 0.05,
        "the test needs a clear bias at one pass: {bias:?}"
    );
    for c in 1..checkpoints.len() {
        assert!(
            bias[c].abs() < bias[c - 1].abs(),
            "bias does not shrink: {bias:?}"
        );
        assert!(
            relmse[c] < 0.8 * relmse[c - 1],
            "relMSE does not fall: {relmse:?}"
        );
    }
    assert!(bias[2].abs() < 0.8 * bias[0].abs(), "{bias:?}");
}
