//! The pieces of the beam gather, each on its own: kD-tree build, adaptive-radius pass, BBH
//! build, Embree build, the gather per backend and surface rays, on the volume photons of the
//! smoky box (the `beamrad bench` workload). `cargo bench --bench pieces` (10 samples each).

use std::hint::black_box;
use std::time::Duration;

use beamrad::embree::Device;
use beamrad::estimate::beam::Beam;
use beamrad::estimate::maps::PhotonDiscs;
use beamrad::estimate::Counters;
use beamrad::photon::kdtree::KdTree;
use beamrad::photon::map::PhotonMap;
use beamrad::photon::radius::adaptive_radii;
use beamrad::photon::trace::{trace_photons, MapKind, TraceSettings};
use beamrad::scene::{self, Backend};
use beamrad::world::World;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

const PHOTONS: usize = 100_000;

fn benches(c: &mut Criterion) {
    let mut c = std::mem::take(c)
        .sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    let scene = scene::load("scenes/smoky-box.toml".as_ref(), &[]).expect("scene");
    let device = Device::new().expect("Embree");
    let world = World::new(&scene, &device).expect("world");
    let traced = trace_photons(
        &world,
        &TraceSettings {
            kind: MapKind::Volume,
            target: PHOTONS,
            max_depth: scene.render.max_depth,
            seed: 0,
            max_paths: 1 << 30,
            sequence: scene.integrator.photon_sampler,
        },
        &|_, _| {},
    );
    let positions: Vec<_> = traced.photons.iter().map(|p| p.position).collect();
    let map = PhotonMap::build(&traced.photons, traced.paths_emitted);
    let extent = world.bounds.diagonal().max_element();
    let radii = adaptive_radii(&map.tree, 32, 1e-6 * extent, 0.1 * extent);
    let camera = beamrad::camera::Camera::new(&scene.camera, 32, 32);
    let rays: Vec<_> = (0..32 * 32)
        .map(|i| camera.ray((i % 32) as f32 + 0.5, (i / 32) as f32 + 0.5))
        .collect();

    let mut g = c.benchmark_group("build");
    g.throughput(Throughput::Elements(PHOTONS as u64));
    g.bench_function("kdtree", |b| {
        b.iter(|| KdTree::build(black_box(&positions)))
    });
    g.bench_function("radii_k32", |b| {
        b.iter(|| adaptive_radii(&map.tree, 32, 1e-6 * extent, 0.1 * extent))
    });
    for backend in [Backend::Bbh, Backend::Embree] {
        g.bench_function(backend.name(), |b| {
            b.iter(|| PhotonDiscs::from_radii(&map, radii.clone(), backend, &device).unwrap())
        });
    }
    g.finish();

    let mut g = c.benchmark_group("gather");
    g.throughput(Throughput::Elements(rays.len() as u64));
    let beam = Beam {
        kernel: scene.integrator.kernel,
    };
    for backend in [Backend::Bbh, Backend::Embree] {
        let discs = PhotonDiscs::from_radii(&map, radii.clone(), backend, &device).unwrap();
        g.bench_function(BenchmarkId::new("camera_rays", backend.name()), |b| {
            b.iter(|| {
                let mut c = Counters::default();
                let mut sum = 0.0f32;
                for r in &rays {
                    let tmax = world
                        .intersect(r, f32::INFINITY)
                        .map_or(f32::INFINITY, |h| h.t);
                    sum += beam
                        .gather_segment(&world, &map, &discs, r, 0.0, tmax, 8, &mut c)
                        .x;
                }
                black_box(sum)
            })
        });
    }
    g.bench_function("surface_rays", |b| {
        b.iter(|| {
            let mut hits = 0u32;
            for r in &rays {
                hits += world.intersect(r, f32::INFINITY).is_some() as u32;
            }
            black_box(hits)
        })
    });
    g.finish();
}

criterion_group!(pieces, benches);
criterion_main!(pieces);
