//! Writes `scenes/plume.vdb`, the smoke plume of `scenes/plume.toml`: a rising column of smoke
//! that widens, leans and breaks up with height, as a sparse OpenVDB float grid `density`
//! (64 x 128 x 64 voxels, those below 0.02 left out). Deterministic: the same file every run.
//!
//! `cargo run --release --example make_plume [OUT.vdb]`

use beamrad::math::{powf, sin, Vec3};
use beamrad::medium::grid::box_transform;
use beamrad::medium::vdb::{write_dense, WriteType};

/// An integer hash to [0, 1) (Wang-style mixing; any fixed hash does).
fn hash(x: i32, y: i32, z: i32) -> f32 {
    let mut h = (x as u32).wrapping_mul(0x8da6_b343)
        ^ (y as u32).wrapping_mul(0xd816_3841)
        ^ (z as u32).wrapping_mul(0xcb1a_b31f);
    h = (h ^ (h >> 13)).wrapping_mul(0x5bd1_e995);
    h ^= h >> 15;
    (h >> 8) as f32 / (1u32 << 24) as f32
}

/// Value noise in [0, 1): the hash on the integer lattice, interpolated with a smoothstep.
fn value_noise(p: Vec3) -> f32 {
    let i = p.floor();
    let f = p - i;
    let s = f * f * (Vec3::splat(3.0) - 2.0 * f);
    let (x, y, z) = (i.x as i32, i.y as i32, i.z as i32);
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let c = |dx, dy, dz| hash(x + dx, y + dy, z + dz);
    let x00 = lerp(c(0, 0, 0), c(1, 0, 0), s.x);
    let x10 = lerp(c(0, 1, 0), c(1, 1, 0), s.x);
    let x01 = lerp(c(0, 0, 1), c(1, 0, 1), s.x);
    let x11 = lerp(c(0, 1, 1), c(1, 1, 1), s.x);
    lerp(lerp(x00, x10, s.y), lerp(x01, x11, s.y), s.z)
}

/// Three octaves of value noise, in [0, 1).
fn turbulence(p: Vec3) -> f32 {
    (value_noise(p) * 4.0 + value_noise(p * 2.03) * 2.0 + value_noise(p * 4.01)) / 7.0
}

/// The plume's density at `p` in the unit box `[-0.5, 0.5] x [0, 2] x [-0.5, 0.5]`.
fn density(p: Vec3) -> f32 {
    let h = p.y / 2.0;
    // The column leans and wiggles as it rises, and widens from 0.05 to 0.4.
    let centre = Vec3::new(
        0.12 * h + 0.05 * sin(7.0 * h),
        p.y,
        0.04 * sin(5.0 * h + 1.0),
    );
    let radius = 0.05 + 0.35 * h;
    let d = Vec3::new(p.x - centre.x, 0.0, p.z - centre.z).length() / radius;
    let noise = turbulence(p * 9.0 + Vec3::new(0.0, -3.0 * h, 0.0));
    // Dense at the source, thinning as it spreads; the noise erodes the edge into wisps.
    let profile = (1.0 - d * d * (0.6 + 0.8 * noise)).max(0.0);
    let fade = powf((1.0 - h).max(0.0), 0.7) * (h * 20.0).min(1.0);
    (profile * fade * (0.4 + 1.2 * noise) * 1.5).max(0.0)
}

fn main() {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/plume.vdb").to_string());
    let dims = [64u32, 128, 64];
    let (lo, hi) = (Vec3::new(-0.5, 0.0, -0.5), Vec3::new(0.5, 2.0, 0.5));
    let cell = (hi - lo) / Vec3::new(dims[0] as f32, dims[1] as f32, dims[2] as f32);
    let mut values = Vec::with_capacity((dims[0] * dims[1] * dims[2]) as usize);
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                let p = lo + (Vec3::new(x as f32, y as f32, z as f32) + 0.5) * cell;
                let v = density(p);
                values.push(if v < 0.02 { 0.0 } else { v });
            }
        }
    }
    let kept = values.iter().filter(|&&v| v > 0.0).count();
    write_dense(
        std::path::Path::new(&out),
        "density",
        WriteType::Float,
        dims,
        &values,
        &box_transform(dims, lo, hi),
    )
    .unwrap_or_else(|e| {
        eprintln!("error: {out}: {e}");
        std::process::exit(1)
    });
    println!("{out}: {kept} of {} voxels", values.len());
}
