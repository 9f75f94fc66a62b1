//! Photon maps and photon-disc gathering: energy per interaction depth, determinism across
//! thread counts, and the three gathering backends against each other.

mod common;

use std::collections::BTreeSet;

use beamrad::embree::Device;
use beamrad::estimate::maps::PhotonDiscs;
use beamrad::math::{Ray, Rgb, Vec3};
use beamrad::photon::disc::{DiscHit, Gathered};
use beamrad::photon::map::{Photon, PhotonMap};
use beamrad::render::{render, Prepared, RenderOptions};
use beamrad::rng::{Domain, Rng};
use beamrad::scene::Backend;
use common::*;

fn threads(n: usize) -> RenderOptions<'static> {
    RenderOptions {
        threads: Some(n),
        ..Default::default()
    }
}

/// In an unbounded medium every photon eventually collides, so the power stored at the d-th
/// interaction is `Phi_light * albedo^d` in expectation (the stored power contains sigma_s).
#[test]
fn stored_power_per_depth_follows_the_albedo() {
    for (sa, ss) in [("0.0", "0.5"), ("0.25", "0.75")] {
        let albedo =
            ss.parse::<f64>().unwrap() / (ss.parse::<f64>().unwrap() + sa.parse::<f64>().unwrap());
        let scene = load(
            "single-scatter.toml",
            &[
                ("render.max_depth", "6"),
                ("medium.0.sigma_a", &format!("[{sa}, {sa}, {sa}]")),
                ("medium.0.sigma_s", &format!("[{ss}, {ss}, {ss}]")),
                ("integrator.volume_photons", "300000"),
            ],
        );
        let prepared = Prepared::new(scene, &RenderOptions::default()).unwrap();
        let map = &prepared.maps().unwrap().volume;
        let total_light = 4.0 * std::f64::consts::PI * 4.0;
        let mut per_depth = [0.0f64; 7];
        let mut count = [0usize; 7];
        for (p, d) in map.powers.iter().zip(&map.depths) {
            per_depth[*d as usize] += p.x as f64;
            count[*d as usize] += 1;
        }
        assert_eq!(
            count[0], 0,
            "no photon is stored before its first interaction"
        );
        for d in 1..=6 {
            let expect = total_light * albedo.powi(d as i32);
            // Relative standard error of a sum over N photons of roughly equal power is
            // about 1/sqrt(N); allow 5 of them.
            let tol = 5.0 / (count[d].max(1) as f64).sqrt();
            let rel = per_depth[d] / expect - 1.0;
            eprintln!(
                "albedo {albedo:.2} depth {d}: {} photons, power {:.4} vs {:.4} ({:+.2}%)",
                count[d],
                per_depth[d],
                expect,
                100.0 * rel
            );
            assert!(
                rel.abs() < tol,
                "albedo {albedo} depth {d}: {} vs {expect}",
                per_depth[d]
            );
        }
    }
}

#[test]
fn thread_count_changes_neither_the_maps_nor_the_image() {
    // The scene's irradiance cache stays on, with 16 rays per record instead of its 64: the
    // records' gathers (marching ones for `conventional`) were most of this test's time.
    let small = [
        ("render.width", "24"),
        ("render.height", "24"),
        ("integrator.volume_photons", "30000"),
        ("integrator.surface_photons", "20000"),
        ("integrator.path_spp", "4"),
        ("integrator.final_gather", "16"),
    ];
    for (est, backend) in [
        ("path", "bbh"),
        ("beam", "bbh"),
        ("beam", "embree"),
        ("conventional", "bbh"),
    ] {
        let mut o = small.to_vec();
        o.push(("integrator.estimator", est));
        o.push(("integrator.backend", backend));
        let scene = load("smoky-box.toml", &o);
        let one = render(&scene, &threads(1)).unwrap().image;
        let two = render(&scene, &threads(2)).unwrap().image;
        let bits = |img: &beamrad::image::Image| {
            img.pixels
                .iter()
                .flat_map(|p| p.to_array().map(f32::to_bits))
                .collect::<Vec<_>>()
        };
        assert_eq!(
            bits(&one),
            bits(&two),
            "{est}/{backend}: images differ between 1 and 2 threads"
        );
        assert!(one
            .pixels
            .iter()
            .all(|p| p.is_finite() && p.min_element() >= 0.0));
        if est != "path" {
            let a = Prepared::new(scene.clone(), &threads(1)).unwrap();
            let b = Prepared::new(scene, &threads(2)).unwrap();
            let (ma, mb) = (a.maps().unwrap(), b.maps().unwrap());
            assert_eq!(ma.volume.positions(), mb.volume.positions());
            assert_eq!(ma.volume.powers, mb.volume.powers);
            assert_eq!(ma.surface.positions(), mb.surface.positions());
            assert_eq!(ma.volume.paths_emitted, mb.volume.paths_emitted);
        }
    }
}

/// A maps file holds what a render reuses across pixels: a render from it, whole or in crop
/// tiles, on any thread count, is bit-identical to the render that traced its own maps, for
/// every estimator (the beam estimate with and without the irradiance cache, on either
/// backend, the conventional one, `path`); and the file does not depend on the threads that
/// wrote it.
#[test]
fn renders_from_a_maps_file_match_the_traced_render_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let small = [
        ("render.width", "20"),
        ("render.height", "14"),
        ("integrator.volume_photons", "20000"),
        ("integrator.surface_photons", "10000"),
        ("integrator.path_spp", "2"),
        ("integrator.final_gather", "8"),
    ];
    let bits = |img: &beamrad::image::Image| -> Vec<[u32; 3]> {
        img.pixels
            .iter()
            .map(|p| p.to_array().map(f32::to_bits))
            .collect()
    };
    for (name, extra) in [
        ("beam, cache", vec![]),
        ("beam, no gather", vec![("integrator.final_gather", "0")]),
        ("beam, embree", vec![("integrator.backend", "embree")]),
        (
            "conventional",
            vec![("integrator.estimator", "conventional")],
        ),
        ("path", vec![("integrator.estimator", "path")]),
    ] {
        let mut o = small.to_vec();
        o.extend(extra);
        let scene = load("smoky-box.toml", &o);
        let traced = Prepared::new(scene.clone(), &threads(1)).unwrap();
        let full = traced.render(&threads(1)).unwrap().image;
        assert!(full.pixels.iter().any(|p| p.max_element() > 0.0), "{name}");
        let (a, b) = (dir.path().join("a.bpm"), dir.path().join("b.bpm"));
        traced.write_maps(&a).unwrap();
        Prepared::new(scene.clone(), &threads(2))
            .unwrap()
            .write_maps(&b)
            .unwrap();
        assert!(
            std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(),
            "{name}: the maps file depends on the thread count"
        );
        let loaded = Prepared::with_maps_file(scene, &a, &threads(2)).unwrap();
        assert_eq!(
            loaded.maps().is_some(),
            name != "path",
            "{name}: maps where the estimator has them"
        );
        assert_eq!(
            bits(&loaded.render(&threads(2)).unwrap().image),
            bits(&full),
            "{name}"
        );
        for (x0, y0, x1, y1) in [(0, 0, 7, 14), (7, 0, 20, 5), (7, 5, 20, 14)] {
            let crop = beamrad::image::Crop { x0, y0, x1, y1 };
            let tile = loaded.render_region(&threads(1), crop).unwrap().image;
            let want: Vec<[u32; 3]> = (y0..y1)
                .flat_map(|y| (x0..x1).map(move |x| (x, y)))
                .map(|(x, y)| {
                    full.pixels[(y * 20 + x) as usize]
                        .to_array()
                        .map(f32::to_bits)
                })
                .collect();
            assert_eq!(bits(&tile), want, "{name}: tile {crop}");
        }
    }
}

#[test]
fn bbh_and_embree_render_the_same_image() {
    let o = [
        ("render.width", "32"),
        ("render.height", "32"),
        ("integrator.volume_photons", "50000"),
        ("integrator.surface_photons", "20000"),
    ];
    let mut a = o.to_vec();
    a.push(("integrator.backend", "bbh"));
    let mut b = o.to_vec();
    b.push(("integrator.backend", "embree"));
    let ia = render(&load("smoky-box.toml", &a), &RenderOptions::default())
        .unwrap()
        .image;
    let ib = render(&load("smoky-box.toml", &b), &RenderOptions::default())
        .unwrap()
        .image;
    for (p, q) in ia.pixels.iter().zip(&ib.pixels) {
        for c in 0..3 {
            assert!(
                (p[c] - q[c]).abs() <= 1e-5 * p[c].abs().max(q[c].abs()) + 1e-30,
                "{p} vs {q}"
            );
        }
    }
}

/// A random photon cloud with adaptive radii, and rays of every awkward kind.
fn cloud(n: usize, offset: Vec3) -> PhotonMap {
    let mut rng = Rng::new(7, Domain::Test, n as u64);
    let photons: Vec<Photon> = (0..n)
        .map(|i| {
            // Clustered: half uniform in a box, half in a small ball.
            let u = Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32());
            let position = if i % 2 == 0 {
                u * 2.0 - Vec3::ONE
            } else {
                (u - Vec3::splat(0.5)) * 0.2
            } + offset;
            Photon {
                position,
                direction: Vec3::Z,
                power: Rgb::ONE,
                depth: 1,
                medium: 0,
                caustic: false,
            }
        })
        .collect();
    PhotonMap::build(&photons, 1)
}

fn awkward_rays(count: usize, offset: Vec3, map: &PhotonMap) -> Vec<(Ray, f32, f32)> {
    let mut rng = Rng::new(8, Domain::Test, 0);
    let mut rays = Vec::new();
    for i in 0..count {
        let dir = loop {
            let v = Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 2.0 - Vec3::ONE;
            if v.length_squared() > 1e-3 && v.length_squared() <= 1.0 {
                break v.normalize();
            }
        };
        let (origin, dir, tmin, tmax) = match i % 6 {
            // Random rays through the cloud.
            0 => (
                offset + dir * -3.0 + Vec3::new(rng.next_f32() - 0.5, rng.next_f32() - 0.5, 0.0),
                dir,
                0.0,
                6.0,
            ),
            // Rays starting on a photon (inside its disc).
            1 => (
                map.positions()[rng.next_u32() as usize % map.len()],
                dir,
                0.0,
                1.0,
            ),
            // Axis-aligned rays.
            2 => {
                let axis = [Vec3::X, Vec3::Y, Vec3::Z, -Vec3::X][rng.next_u32() as usize % 4];
                (
                    offset - axis * 2.0
                        + (Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) - 0.5) * 0.3,
                    axis,
                    0.0,
                    4.0,
                )
            }
            // Short and zero-length segments.
            3 => (
                offset + dir * -0.1,
                dir,
                0.05,
                0.05 + if rng.next_f32() < 0.5 { 0.0 } else { 0.05 },
            ),
            // Segments ending inside the cloud (a surface hit).
            4 => (offset + dir * -2.0, dir, 0.0, 2.0),
            // Grazing a photon's disc edge.
            _ => {
                let p = map.positions()[rng.next_u32() as usize % map.len()];
                let side = dir.cross(Vec3::new(0.3, 0.9, 0.1)).normalize();
                (p - dir * 1.5 + side * 0.01, dir, 0.0, 3.0)
            }
        };
        rays.push((Ray::new(origin, dir), tmin, tmax));
    }
    rays
}

/// The pitfalls the issue lists are each a case here: photons behind the origin, photons
/// projecting beyond tmax, rays starting inside discs, zero-length segments, far offsets.
#[test]
fn bbh_embree_and_brute_force_gather_the_same_photons() {
    let device = Device::new().unwrap();
    for offset in [Vec3::ZERO, Vec3::new(1e6, -1e6, 5e5)] {
        let map = cloud(20_000, offset);
        let extent = 2.0;
        let build = |b| PhotonDiscs::build(&map, 0.0, 16, extent, b, &device, None).unwrap();
        let (bbh, embree, brute) = (
            build(Backend::Bbh),
            build(Backend::Embree),
            build(Backend::Brute),
        );
        assert_eq!(bbh.radii, brute.radii);
        let mut total = 0usize;
        let mut most_hits = 0usize;
        for (ray, tmin, tmax) in awkward_rays(10_000, offset, &map) {
            let gather = |d: &PhotonDiscs| {
                let mut ids = Vec::new();
                let mut sum = 0.0f64;
                d.gather(&map, &ray, tmin, tmax, |slot, hit| {
                    ids.push(slot);
                    sum += hit.t as f64 + hit.d2 as f64;
                });
                let set: BTreeSet<u32> = ids.iter().copied().collect();
                assert_eq!(
                    set.len(),
                    ids.len(),
                    "a disc was gathered twice for one ray"
                );
                (set, sum)
            };
            // The renderer's branch-free path, appended after what the buffer already holds:
            // for every backend the very hits of brute force's scalar `disc_hit`, with the
            // same `t` and `d2` bit for bit (the BBH's lanes round as the scalar test does).
            let mut expect = Vec::new();
            brute.gather(&map, &ray, tmin, tmax, |slot, h| {
                expect.push((slot, h.t.to_bits(), h.d2.to_bits()))
            });
            for d in [&bbh, &embree, &brute] {
                let mut hits = beamrad::estimate::maps::Hits::new();
                hits.push(Gathered::new(u32::MAX, DiscHit { t: 7.0, d2: 7.0 }));
                d.gather_into(&map, &ray, tmin, tmax, &mut hits);
                assert_eq!(hits.as_slice()[0].slot, u32::MAX, "gather_into appends");
                let mut got: Vec<_> = hits.as_slice()[1..]
                    .iter()
                    .map(|g| (g.slot, g.t.to_bits(), g.d2.to_bits()))
                    .collect();
                got.sort_unstable();
                assert_eq!(got, expect, "gather_into vs brute force at offset {offset}");
                most_hits = most_hits.max(got.len());
            }
            let (a, sa) = gather(&bbh);
            let (b, sb) = gather(&embree);
            let (c, sc) = gather(&brute);
            assert_eq!(a, c, "bbh vs brute at offset {offset}");
            assert_eq!(b, c, "embree vs brute at offset {offset}");
            for s in [sa, sb] {
                assert!((s - sc).abs() <= 1e-6 * sc.abs(), "sums {s} vs {sc}");
            }
            for &slot in &c {
                let t = (map.positions()[slot as usize] - ray.origin).dot(ray.dir);
                assert!(
                    t > tmin && t < tmax,
                    "photon outside the segment was gathered"
                );
            }
            total += c.len();
        }
        assert!(total > 10_000, "the rays must gather something: {total}");
        // Past the hit buffer's first 256 entries, so its growth path ran too.
        assert!(
            most_hits > 256,
            "no ray gathered more than {most_hits} discs"
        );
    }
}

/// Fewer photons than k: every radius is finite and positive.
#[test]
fn fewer_photons_than_k_give_finite_radii() {
    let device = Device::new().unwrap();
    for n in [1usize, 2, 5] {
        let map = cloud(n, Vec3::ZERO);
        let d = PhotonDiscs::build(&map, 0.0, 50, 2.0, Backend::Bbh, &device, None).unwrap();
        assert!(
            d.radii.iter().all(|r| r.is_finite() && *r > 0.0),
            "{n}: {:?}",
            d.radii
        );
    }
}
