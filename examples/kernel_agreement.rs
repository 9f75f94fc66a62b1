//! How often Embree's kernels disagree on a surface hit once beamrad has done its part
//! (docs/determinism.md): every kernel the CPU has against the pinned AVX, on the triangles of a
//! scene, for random rays and for rays aimed exactly at an edge or a vertex (the only places
//! where rounding can decide). Run: `cargo run --release --example kernel_agreement
//! [SCENE.toml] [RAYS]`; prints one row per kernel (with `SHOW=1`, the first disagreements).
//! Random origins may lie inside a solid shape, where coplanar faces of two shapes (a box's
//! bottom on the floor) are met at the same distance and Embree's traversal order decides.

use beamrad::embree::{Device, Kernels, SurfaceScene, TriangleMesh, PINNED_KERNELS};
use beamrad::geometry::TriMesh;
use beamrad::math::{Aabb, Ray, Vec3};

/// A small deterministic generator (the example needs no stream layout of its own).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }

    fn point_in(&mut self, b: &Aabb) -> Vec3 {
        let u = Vec3::new(self.next(), self.next(), self.next());
        b.min + (b.max - b.min) * u
    }
}

/// Disagreements with the reference kernels over one set of rays.
#[derive(Default)]
struct Tally {
    hit_vs_miss: u64,
    other_hit: u64,
    shadow: u64,
}

fn main() {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .unwrap_or_else(|| "scenes/smoky-box.toml".into());
    let rays: usize = args
        .next()
        .map_or(200_000, |n| n.parse().expect("RAYS: a count"));
    let scene = beamrad::scene::load(std::path::Path::new(&path), &[]).expect("a scene");
    let meshes: Vec<TriMesh> = scene
        .shapes
        .iter()
        .map(|s| TriMesh::from_geometry(&s.geometry))
        .collect();
    let views: Vec<TriangleMesh> = meshes
        .iter()
        .map(|m| TriangleMesh {
            positions: &m.positions,
            indices: &m.indices,
        })
        .collect();
    if meshes.iter().all(|m| m.indices.is_empty()) {
        println!("{path}: no triangles");
        return;
    }
    let bounds = meshes.iter().fold(Aabb::EMPTY, |b, m| b.union(&m.bounds()));
    // Origins inside the scene's box, shrunk so they lie off its walls.
    let centre = (bounds.min + bounds.max) * 0.5;
    let inner = Aabb::new(
        centre + (bounds.min - centre) * 0.9,
        centre + (bounds.max - centre) * 0.9,
    );
    let mut rng = Lcg(12345);
    let mut random = Vec::with_capacity(rays);
    let mut aimed = Vec::with_capacity(rays);
    while aimed.len() < rays {
        let o = rng.point_in(&inner);
        let d = rng.point_in(&bounds) - o;
        random.push((Ray::new(o, d.normalize()), 2.0 * d.length()));
        // A point exactly on an edge of a random triangle (at a vertex one time in ten).
        let m = &meshes[(rng.next() * meshes.len() as f32) as usize % meshes.len()];
        if m.indices.is_empty() {
            continue;
        }
        let t = m.indices[(rng.next() * m.indices.len() as f32) as usize % m.indices.len()];
        let (a, b) = (
            m.positions[t[0] as usize],
            m.positions[t[1 + (rng.next() < 0.5) as usize] as usize],
        );
        let f = if rng.next() < 0.1 { 0.0 } else { rng.next() };
        let d = a + (b - a) * f - o;
        if d.length() > 1e-3 {
            // Shadow rays run on past the edge, so they cross it.
            aimed.push((Ray::new(o, d.normalize()), 1.5 * d.length()));
        }
    }
    let answers = |kernels: Kernels, set: &[(Ray, f32)]| {
        let device = Device::with_config(&format!("isa={kernels}")).expect("a device");
        let s = SurfaceScene::new(&device, &views).expect("the scene");
        set.iter()
            .map(|(r, len)| {
                let hit = s.intersect(r, 0.0, f32::INFINITY).unwrap();
                (hit, s.occluded(r, 0.0, *len).unwrap())
            })
            .collect::<Vec<_>>()
    };
    let pinned = PINNED_KERNELS.min(Kernels::for_config(None));
    println!("{path}: {rays} random rays and {rays} aimed at edges, against {pinned} kernels");
    println!("kernels  rays     hit/miss  other hit  shadow");
    for (label, set) in [("random", &random), ("edges", &aimed)] {
        let reference = answers(pinned, set);
        for k in Kernels::available() {
            let mut tally = Tally::default();
            for (idx, (a, b)) in reference.iter().zip(answers(k, set)).enumerate() {
                if a.0.is_some() != b.0.is_some() {
                    tally.hit_vs_miss += 1;
                } else if a.0 != b.0 {
                    tally.other_hit += 1;
                    if std::env::var_os("SHOW").is_some() && tally.other_hit <= 3 {
                        println!("  {k}: {:?}\n    vs {:?}", a.0, b.0);
                        println!("    ray {:?}", set[idx].0);
                    }
                }
                tally.shadow += u64::from(a.1 != b.1);
            }
            println!(
                "{:<8} {:<8} {:>8} {:>10} {:>7}",
                k.name(),
                label,
                tally.hit_vs_miss,
                tally.other_hit,
                tally.shadow
            );
        }
    }
}
