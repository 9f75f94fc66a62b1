//! A tiny sweep (seconds): one CSV row per configuration, finite errors, and a configuration
//! forced to fail (`step = 0`) reported in its own row while the others complete.

mod common;

use std::path::PathBuf;

use beamrad::scene::{Backend, EstimatorKind};
use beamrad::sweep::{self, report, Config, SceneSource, SweepOptions};
use common::scene_path;

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("beamrad-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn tiny_configs() -> Vec<Config> {
    let beam = Config {
        estimator: EstimatorKind::Beam,
        backend: Backend::Bbh,
        volume_photons: 2_000,
        k: 16,
        radius: 0.0,
        step: 0.05,
        seed: 0,
        passes: 0,
    };
    vec![
        beam.clone(),
        Config {
            seed: 1,
            ..beam.clone()
        },
        Config {
            backend: Backend::Embree,
            ..beam.clone()
        },
        Config {
            radius: 0.1,
            ..beam.clone()
        },
        Config {
            estimator: EstimatorKind::Conventional,
            ..beam.clone()
        },
        // Forced to fail: the scene format requires step > 0.
        Config {
            estimator: EstimatorKind::Conventional,
            step: 0.0,
            ..beam.clone()
        },
    ]
}

/// A sweep of 12x8 pixels on 2 threads into `dir`, with a rendered reference.
fn tiny_options(
    dir: &std::path::Path,
    reference_spp: u32,
    keep_renders: bool,
) -> SweepOptions<'static> {
    SweepOptions {
        out_dir: dir.to_path_buf(),
        width: 12,
        height: 8,
        reference_spp,
        reference: None,
        threads: Some(2),
        preset: "custom".into(),
        keep_renders,
        on_row: None,
        log: None,
    }
}

#[test]
fn tiny_sweep_reports_every_configuration_and_the_failed_one() {
    let source = SceneSource::load(&scene_path("single-scatter.toml")).unwrap();
    let dir = out_dir("sweep");
    let configs = tiny_configs();
    let options = tiny_options(&dir, 16, false);
    let outcome = sweep::run(&source, &configs, &options).unwrap();

    let rows = report::read_csv(&outcome.csv).unwrap();
    assert_eq!(rows.len(), configs.len(), "one CSV row per configuration");
    // The CSV keeps every row (numbers to 6 significant digits).
    for (a, b) in rows.iter().zip(&outcome.rows) {
        assert_eq!(
            (&a.group(), a.seed, &a.status),
            (&b.group(), b.seed, &b.status)
        );
        assert!(!b.ok() || (a.relmse - b.relmse).abs() <= 1e-5 * b.relmse.abs());
    }
    let failed: Vec<_> = rows.iter().filter(|r| !r.ok()).collect();
    assert_eq!(failed.len(), 1, "only the step = 0 configuration fails");
    assert!(
        failed[0].status.contains("integrator.step") && failed[0].status.contains("> 0"),
        "the status says why: {}",
        failed[0].status
    );
    assert_eq!(failed[0].step, "0");
    for r in rows.iter().filter(|r| r.ok()) {
        for (name, x) in [
            ("rmse", r.rmse),
            ("relmse", r.relmse),
            ("mae", r.mae),
            ("bias", r.bias),
            ("seconds", r.seconds_total),
            ("cpu seconds", r.cpu_seconds),
        ] {
            assert!(
                x.is_finite() && (name == "bias" || x >= 0.0),
                "{name} = {x} in {r:?}"
            );
        }
        assert_eq!((r.width, r.height), (12, 8));
        assert!(r.ref_relmse_noise.is_finite() && r.ref_relmse_noise > 0.0);
    }
    // The two seeds of the first configuration give its variance, on the group's last row.
    let with_variance: Vec<_> = rows.iter().filter(|r| !r.variance.is_nan()).collect();
    assert_eq!(with_variance.len(), 1);
    assert!(with_variance[0].variance >= 0.0);

    let md = std::fs::read_to_string(&outcome.markdown).unwrap();
    assert!(md.contains("| beam | bbh |") && md.contains("| conventional |"));
    assert!(md.contains("Failed renders") && md.contains("integrator.step"));
    let png = beamrad::image::Image::read(&outcome.plot).unwrap();
    assert!(png.width > 100 && png.height > 100);

    // The reference is cached: a second sweep reuses it and writes the same rows (times aside).
    let again = sweep::run(&source, &configs[..1], &options).unwrap();
    assert_eq!(again.reference.image, outcome.reference.image);
    assert_eq!(again.rows[0].relmse, outcome.rows[0].relmse);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `sweep::rescore` measures the kept renders against a reference built after them: errors,
/// their split over the seeds and the reference's noise are those of the new reference, the
/// times are those measured, a failed row stays failed, and the CSV on disk says the same.
#[test]
fn rescoring_measures_the_kept_renders_against_a_larger_reference() {
    let source = SceneSource::load(&scene_path("single-scatter.toml")).unwrap();
    let dir = out_dir("rescore");
    let configs = tiny_configs();
    let options = tiny_options(&dir, 8, true);
    let before = sweep::run(&source, &configs, &options).unwrap();
    let larger =
        sweep::reference::cached_reference(&source, &dir, 12, 8, 40, &Default::default(), &|_| {})
            .unwrap();
    let noise = larger.noise.unwrap();
    assert_eq!(noise.spp, 80);
    assert_ne!(larger.image, before.reference.image);
    let cx = report::ReportContext {
        scene: "single-scatter".into(),
        preset: "custom".into(),
        reference: larger.describe(),
        threads: 2,
        volume_photons: 2_000,
        k: 16,
        step: 0.05,
    };
    let after = sweep::rescore(&dir, &larger, &cx).unwrap();
    assert_eq!(after.len(), before.rows.len());
    for (a, b) in after.iter().zip(&before.rows) {
        assert_eq!((a.group(), a.seed, a.ok()), (b.group(), b.seed, b.ok()));
        if !b.ok() {
            assert_eq!(a.status, b.status);
            continue;
        }
        // Times as the CSV kept them (to 1e-4 s).
        assert!((a.seconds_total - b.seconds_total).abs() <= 5e-5);
        assert!((a.cpu_seconds - b.cpu_seconds).abs() <= 5e-5);
        let render = beamrad::image::Image::read(
            &dir.join("renders").join(format!("{}.exr", b.file_stem())),
        )
        .unwrap();
        let e = beamrad::compare::compare(&render, &larger.image, None).unwrap();
        assert_eq!((a.relmse, a.rmse), (e.relmse, e.rmse));
        assert_ne!(a.relmse, b.relmse);
        assert_eq!(a.ref_relmse_noise, noise.relmse);
    }
    // The group of two seeds has its split again, against the new reference's noise.
    let split: Vec<_> = after.iter().filter(|r| !r.variance.is_nan()).collect();
    assert_eq!(split.len(), 1);
    let pair: Vec<_> = after
        .iter()
        .filter(|r| r.group() == split[0].group())
        .collect();
    let rel = (pair[0].relmse + pair[1].relmse) / 2.0;
    assert!((split[0].rel_bias2 - (rel - split[0].rel_variance - noise.relmse)).abs() < 1e-12);
    let csv = report::read_csv(&dir.join("sweep.csv")).unwrap();
    for (a, b) in csv.iter().zip(&after) {
        assert!(!b.ok() || (a.relmse - b.relmse).abs() <= 1e-5 * b.relmse);
    }
    assert_eq!(
        sweep::reference::describe_cached(&dir).unwrap(),
        larger.describe()
    );
    // The kept reference image is the new reference's, as the same writer makes it.
    let png = dir.join("larger.png");
    larger.image.write(&png).unwrap();
    let kept = std::fs::read(dir.join("renders").join("reference.png")).unwrap();
    assert_eq!(kept, std::fs::read(&png).unwrap());
    before.reference.image.write(&png).unwrap();
    assert_ne!(kept, std::fs::read(&png).unwrap());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_given_reference_sets_the_size_and_has_unknown_noise() {
    let source = SceneSource::load(&scene_path("single-scatter.toml")).unwrap();
    let dir = out_dir("given");
    std::fs::create_dir_all(&dir).unwrap();
    let reference = dir.join("ref.exr");
    beamrad::image::Image::new(6, 4).write(&reference).unwrap();
    let options = SweepOptions {
        width: 100,
        height: 100,
        reference: Some(reference),
        threads: Some(1),
        ..tiny_options(&dir, 1, true)
    };
    let outcome = sweep::run(&source, &tiny_configs()[..1], &options).unwrap();
    assert!(outcome.reference.noise.is_none());
    let r = &outcome.rows[0];
    assert!(r.ok(), "{}", r.status);
    assert_eq!((r.width, r.height), (6, 4));
    assert!(r.ref_relmse_noise.is_nan());
    // The render as EXR and PNG, and the reference as PNG.
    assert_eq!(dir.join("renders").read_dir().unwrap().count(), 3);
    assert!(matches!(
        sweep::run(&source, &[], &options),
        Err(sweep::SweepError::Empty)
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn analytic_scenes_get_the_quadrature_as_their_reference_and_others_path() {
    let source = |name: &str| SceneSource::load(&scene_path(name)).unwrap();
    let est = |name: &str| sweep::reference::reference_estimator(&source(name)).unwrap();
    // Single scattering in fog that fills all space, no surfaces: quadrature applies.
    assert_eq!(est("fog-offscreen.toml"), "analytic");
    // Surfaces and multiple scattering: only `path` renders them.
    assert_eq!(est("smoky-box.toml"), "path");
    assert_eq!(est("smoke-cube.toml"), "path");
}

/// A progressive configuration of 4 passes gives, per seed, a row at passes 1, 2 and 4: the
/// running mean's error at the time the render had taken by then. Its pass 1 is the single
/// beam render of the same settings and seed, bit for bit; by pass 4 the error is lower. The
/// checkpoints aggregate over seeds like any group (the split on the last seed's rows), the
/// report tables them apart, `rescore` finds their kept renders, and a progressive
/// configuration that cannot run is one row with its status.
#[test]
fn a_progressive_configuration_reports_the_running_mean_at_each_checkpoint() {
    let source = SceneSource::load(&scene_path("single-scatter.toml")).unwrap();
    let dir = out_dir("progressive");
    let beam = tiny_configs()[0].clone();
    let progressive = Config {
        passes: 4,
        ..beam.clone()
    };
    assert_eq!(sweep::checkpoints(4), [1, 2, 4]);
    let configs = vec![
        beam.clone(),
        progressive.clone(),
        Config {
            seed: 1,
            ..progressive.clone()
        },
        // Refused: the conventional estimate's radii are its k nearest photons'.
        Config {
            estimator: EstimatorKind::Conventional,
            ..progressive.clone()
        },
    ];
    let options = tiny_options(&dir, 16, true);
    let outcome = sweep::run(&source, &configs, &options).unwrap();
    assert_eq!(
        outcome.rows.len(),
        1 + 2 * 3 + 1,
        "the single render, 3 checkpoints per seed, the refused one"
    );
    let (rows, refused) = outcome.rows.split_at(7);
    assert_eq!(refused[0].passes, 4);
    assert!(
        refused[0].status.starts_with("refused: ") && refused[0].status.contains("conventional"),
        "{}",
        refused[0].status
    );
    assert!(rows.iter().all(|r| r.ok()), "{rows:?}");
    let single = &rows[0];
    assert_eq!((single.estimator.as_str(), single.passes), ("beam", 0));
    let seed0: Vec<_> = rows[1..4].iter().collect();
    assert_eq!(
        seed0.iter().map(|r| r.passes).collect::<Vec<_>>(),
        [1, 2, 4]
    );
    for r in &rows[1..] {
        assert_eq!(
            (r.estimator.as_str(), r.backend.as_str()),
            ("progressive", "bbh")
        );
        assert!(r.seconds_build.is_nan() && r.seconds_render.is_nan());
        assert!(r.cpu_seconds.is_finite() && r.cpu_seconds >= 0.0);
    }
    assert!(
        seed0
            .windows(2)
            .all(|w| w[1].seconds_total > w[0].seconds_total),
        "{seed0:?}"
    );
    assert!(seed0[0].seconds_total > 0.0);
    // Pass 1 is the single render: the same image, so the same errors.
    assert_eq!(
        (seed0[0].rmse, seed0[0].relmse, seed0[0].mae, seed0[0].bias),
        (single.rmse, single.relmse, single.mae, single.bias)
    );
    assert!(
        seed0[2].relmse < seed0[0].relmse,
        "4 passes {} against 1 pass {}",
        seed0[2].relmse,
        seed0[0].relmse
    );
    // Each checkpoint is a group over the two seeds, split on the second seed's row.
    let split: Vec<u32> = rows
        .iter()
        .filter(|r| !r.variance.is_nan())
        .map(|r| r.passes)
        .collect();
    assert_eq!(split, [1, 2, 4]);
    assert!(rows[4..].iter().all(|r| r.seed == 1 && r.variance >= 0.0));

    let csv = report::read_csv(&outcome.csv).unwrap();
    assert_eq!(
        csv.iter().map(|r| r.passes).collect::<Vec<_>>(),
        [0, 1, 2, 4, 1, 2, 4, 4]
    );
    let md = std::fs::read_to_string(&outcome.markdown).unwrap();
    assert!(md.contains("## Progressive"), "{md}");
    assert!(md.contains("| bbh | 2000 | 16 | 0 | 4 | 2 |"), "{md}");
    assert!(
        !md.contains("| progressive |"),
        "not in the single renders' table"
    );

    // Measured again against the same reference, every row is as it was: the checkpoints'
    // renders were kept under their own names, and their groups split as before.
    let cx = report::ReportContext {
        scene: "single-scatter".into(),
        preset: "custom".into(),
        reference: outcome.reference.describe(),
        threads: 2,
        volume_photons: 2_000,
        k: 16,
        step: 0.05,
    };
    let again = sweep::rescore(&dir, &outcome.reference, &cx).unwrap();
    for (a, b) in again.iter().zip(rows) {
        assert_eq!((a.group(), a.seed), (b.group(), b.seed));
        assert_eq!((a.relmse, a.rmse), (b.relmse, b.rmse));
        // The same images: the same split, or none (NaN) on the same rows.
        assert_eq!(a.rel_variance.to_bits(), b.rel_variance.to_bits());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
