//! Sample sequences: the numbers every Monte Carlo decision draws.
//!
//! - **Camera samples** ([`Sampler::pixel`]): each pixel's samples are an Owen-scrambled
//!   Sobol (0,2)-sequence (Burley 2020, "Practical Hash-based Owen Scrambling"): every call of
//!   [`Sampler::next_2d`] draws the first two Sobol dimensions, every [`Sampler::next_1d`]
//!   the first, each call with its own scramble and its own shuffle of the sample index, so
//!   that every 1D and 2D projection is stratified over the pixel's samples while different
//!   calls stay independent ("padding"). For `spp = 2^m` the pixel positions form a
//!   (0, m, 2)-net: one sample in every elementary interval of area `1/spp`. After
//!   [`PIXEL_CALLS`] calls (deep path vertices, where stratification no longer pays) the
//!   sampler continues with the pixel sample's own PCG stream.
//! - **Photon paths** ([`Sampler::photon_path`]): path `j` is point `j` of a Halton sequence
//!   whose digits are randomly permuted per dimension and digit position (the seed picks the
//!   permutations; Faure & Tezuka's random digit scrambling, as pbrt-v4's
//!   `PermuteDigits`), so the first dimensions of all paths together (light, emission
//!   direction, free-flight distance, first scattering direction) are a low-discrepancy set:
//!   the photons' positions are far more even than independent ones, and a density estimate
//!   over them has much less noise at equal photon count (Keller's quasi-Monte Carlo photon
//!   tracing). Beyond [`HALTON_DIMS`] dimensions the path's own PCG stream takes over.
//!
//! - **Final-gather rays** ([`Sampler::split`]): the `n` gather rays of pixel sample `s` are
//!   samples `s n .. s n + n` of a sequence of their own (a fresh scramble), so the `spp n`
//!   gather rays of a pixel are stratified together: each call of theirs is a (0,2)-net over
//!   all of them, not `spp` separate nets of `n` points. The hemisphere at a pixel's first
//!   hits is covered `spp n` ways evenly, as if one sample had shot them all.
//!
//! Every sample is a function of `(seed, pixel, sample)` or `(seed, path)` alone, so images
//! and photon maps do not depend on the thread count. Values are in `[0, 1)`.

use crate::math::{exp2, log2};
use crate::rng::{Domain, Rng};

/// Calls of a pixel sample answered by the scrambled Sobol sequence; later calls use PCG.
pub const PIXEL_CALLS: u32 = 32;
/// Dimensions of a photon path answered by the scrambled Halton sequence.
pub const HALTON_DIMS: usize = 24;
/// The first [`HALTON_DIMS`] primes: the Halton bases.
const PRIMES: [u64; HALTON_DIMS] = [
    2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53, 59, 61, 67, 71, 73, 79, 83, 89,
];
/// The largest f32 below 1.
const ONE_MINUS_EPSILON: f32 = 1.0 - f32::EPSILON / 2.0;

/// Where a sampler's numbers come from.
#[derive(Clone, Debug)]
enum Sequence<'a> {
    /// A pixel sample: `index` of the pixel's scrambled Sobol samples, `key` the pixel's.
    Pixel { key: u32, index: u32 },
    /// Photon path `index` of the scrambled Halton sequence.
    Halton { table: &'a HaltonTable, index: u64 },
    /// PCG only.
    Independent,
}

/// A stream of uniform numbers in `[0, 1)` for one camera sample or photon path.
#[derive(Clone, Debug)]
pub struct Sampler<'a> {
    sequence: Sequence<'a>,
    /// Calls (pixel) or dimensions (Halton) drawn so far.
    dim: u32,
    rng: Rng,
}

impl<'a> Sampler<'a> {
    /// Sample `sample` of pixel `pixel` (row-major index) for `seed`: scrambled Sobol, then
    /// the PCG stream `(seed, domain, pixel * spp + sample)`.
    pub fn pixel(seed: u64, domain: Domain, pixel: u64, sample: u32, spp: u32) -> Sampler<'a> {
        let key = mix32(seed ^ mix64(pixel ^ ((domain as u64) << 56)));
        Sampler {
            sequence: Sequence::Pixel { key, index: sample },
            dim: 0,
            rng: Rng::new(seed, domain, pixel * spp as u64 + sample as u64),
        }
    }

    /// Photon path `path` of `table`'s scrambled Halton sequence, then the PCG stream
    /// `(seed, domain, path)`.
    pub fn photon_path(table: &'a HaltonTable, domain: Domain, path: u64) -> Sampler<'a> {
        Sampler {
            sequence: Sequence::Halton { table, index: path },
            dim: 0,
            rng: Rng::new(table.seed, domain, path),
        }
    }

    /// Independent samples from `rng` (tests, and callers with no sequence to follow).
    pub fn independent(rng: Rng) -> Sampler<'static> {
        Sampler {
            sequence: Sequence::Independent,
            dim: 0,
            rng,
        }
    }

    /// One number in `[0, 1)`.
    #[inline]
    pub fn next_1d(&mut self) -> f32 {
        match self.sequence {
            Sequence::Pixel { key, index } if self.dim < PIXEL_CALLS => {
                let k = mix32(key as u64 ^ ((self.dim as u64) << 32));
                self.dim += 1;
                let j = owen_scramble(index, k);
                to_unit(owen_scramble(j.reverse_bits(), k ^ 0x5bd1_e995))
            }
            Sequence::Halton { table, index } if (self.dim as usize) < HALTON_DIMS => {
                let d = self.dim as usize;
                self.dim += 1;
                table.sample(d, index)
            }
            _ => self.rng.next_f32(),
        }
    }

    /// Two numbers in `[0, 1)`, stratified jointly (a (0,2)-sequence) for pixel samples.
    #[inline]
    pub fn next_2d(&mut self) -> (f32, f32) {
        match self.sequence {
            Sequence::Pixel { key, index } if self.dim < PIXEL_CALLS => {
                let k = mix32(key as u64 ^ ((self.dim as u64) << 32));
                self.dim += 1;
                let j = owen_scramble(index, k);
                let x = owen_scramble(j.reverse_bits(), k ^ 0x5bd1_e995);
                let y = owen_scramble(sobol_dim1(j), k ^ 0x68e3_1da4);
                (to_unit(x), to_unit(y))
            }
            _ => (self.next_1d(), self.next_1d()),
        }
    }

    /// Three numbers: a 2D pair and a 1D one.
    #[inline]
    pub fn next_3d(&mut self) -> (f32, f32, f32) {
        let (a, b) = self.next_2d();
        (a, b, self.next_1d())
    }

    /// The seed of `n` child samplers (the gather rays of one first hit), taking one call of
    /// this sampler: see [`Split::sampler`].
    pub fn split(&mut self, n: u32) -> Split {
        let (key, index) = match self.sequence {
            Sequence::Pixel { key, index } if self.dim < PIXEL_CALLS => (Some(key), index),
            _ => (None, 0),
        };
        self.dim += 1;
        let stream = (self.rng.next_u32() as u64) << 32 | self.rng.next_u32() as u64;
        Split {
            key: key.map(|k| mix32(k as u64 ^ ((self.dim as u64) << 32) ^ SPLIT_TAG)),
            index,
            n,
            stream,
        }
    }
}

/// Keeps the scramble of split samplers apart from every call of their parent.
const SPLIT_TAG: u64 = 0x6761_7468_0000_0000;

/// What [`Sampler::split`] hands to the children of one sample.
#[derive(Clone, Copy, Debug)]
pub struct Split {
    /// The children's scramble, when the parent is a pixel sample that still follows Sobol.
    key: Option<u32>,
    /// The parent's sample index in its pixel.
    index: u32,
    n: u32,
    /// The children's PCG streams (drawn from the parent's).
    stream: u64,
}

impl Split {
    /// Child `j` (< `n`): for a pixel sample `s`, sample `s n + j` of a scrambled Sobol
    /// sequence of the pixel's own (so the children of all of the pixel's samples together
    /// are one stratified set of `spp n`), then its own PCG stream; otherwise PCG alone.
    pub fn sampler(&self, j: u32) -> Sampler<'static> {
        let rng = Rng::new(self.stream, Domain::Gather, j as u64);
        let sequence = match self.key {
            // Past 2^32 children of a pixel the indices would wrap: independent instead.
            Some(key) => match self
                .index
                .checked_mul(self.n)
                .and_then(|i| i.checked_add(j))
            {
                Some(index) => Sequence::Pixel { key, index },
                None => Sequence::Independent,
            },
            None => Sequence::Independent,
        };
        Sampler {
            sequence,
            dim: 0,
            rng,
        }
    }
}

/// The random digit permutations of a scrambled Halton sequence for one seed: for each
/// dimension `d` (base `PRIMES[d]`) and digit position `k`, a permutation of the digits.
#[derive(Clone, Debug)]
pub struct HaltonTable {
    seed: u64,
    /// Per dimension: for each digit position `k` and digit `j`, the permuted digit's share
    /// of the radical inverse, `perm_k(j) b^-(k+1)` (so a digit costs one add).
    digit_values: Vec<Vec<f64>>,
    /// Per dimension and digit position `k`: the value of the permuted zeros from `k` on, so
    /// that a radical inverse stops at the index's last non-zero digit.
    tails: Vec<Vec<f64>>,
    /// Base 2's permutations as bits: bit `63 - k` set when digit position `k` swaps 0 and 1,
    /// so dimension 0 is a bit reversal and one XOR (the permutations of `{0, 1}` are the
    /// identity and the swap).
    base2_flips: u64,
}

impl HaltonTable {
    /// The permutations for `seed`, with enough digit positions for path indices below 2^48
    /// and for f32 precision.
    pub fn new(seed: u64, domain: Domain) -> HaltonTable {
        let mut digit_values = Vec::with_capacity(HALTON_DIMS);
        let mut tails = Vec::with_capacity(HALTON_DIMS);
        for (d, &b) in PRIMES.iter().enumerate() {
            // b^n > 2^48: every digit of any index, and far below f32 spacing of the result.
            let n = (48.0 / log2(b as f64)).ceil() as usize;
            let mut rng = Rng::new(seed, domain, 0x4841_4c54_0000_0000 | d as u64);
            let mut table = Vec::with_capacity(n * b as usize);
            for _ in 0..n {
                let mut p: Vec<u8> = (0..b as u8).collect();
                for i in (1..p.len()).rev() {
                    let j = ((rng.next_u32() as u64 * (i as u64 + 1)) >> 32) as usize;
                    p.swap(i, j);
                }
                table.extend_from_slice(&p);
            }
            let scale = |k: usize| (b as f64).powi(-(k as i32) - 1);
            let values: Vec<f64> = (0..table.len())
                .map(|i| table[i] as f64 * scale(i / b as usize))
                .collect();
            let mut tail = vec![0.0f64; n + 1];
            for k in (0..n).rev() {
                tail[k] = tail[k + 1] + values[k * b as usize];
            }
            digit_values.push(values);
            tails.push(tail);
        }
        let base2_flips = (0..tails[0].len() - 1)
            .filter(|&k| digit_values[0][2 * k] != 0.0)
            .fold(0u64, |m, k| m | 1 << (63 - k));
        HaltonTable {
            seed,
            digit_values,
            tails,
            base2_flips,
        }
    }

    /// Dimension `d` of point `index`: the radical inverse of `index` in base `PRIMES[d]`
    /// with every digit (leading zeros included) replaced by its permutation.
    #[inline]
    fn sample(&self, d: usize, index: u64) -> f32 {
        if d == 0 {
            // Every one of the 48 digit positions, as the general loop and its tail give.
            let bits = (index.reverse_bits() ^ self.base2_flips) >> 16;
            return ((bits as f64 * exp2(-48f64)) as f32).min(ONE_MINUS_EPSILON);
        }
        let (p, t) = (&self.digit_values[d], &self.tails[d]);
        // A constant base per arm, so the divisions become multiplications.
        macro_rules! arms {
            ($($i:literal)*) => {
                match d {
                    $($i => permuted_radical_inverse::<{ PRIMES[$i] }>(index, p, t),)*
                    _ => unreachable!("dimension below HALTON_DIMS"),
                }
            };
        }
        arms!(0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23)
    }
}

#[inline]
fn permuted_radical_inverse<const B: u64>(index: u64, values: &[f64], tail: &[f64]) -> f32 {
    let mut value = 0.0f64;
    let mut k = 0;
    // Path indices fit 32 bits in practice, and a 32-bit division by a constant is a cheaper
    // multiply than a 64-bit one (photon tracing spends most of its sampling time here).
    if let Ok(mut i) = u32::try_from(index) {
        let b = B as u32;
        while i != 0 && k + 1 < tail.len() {
            value += values[k * B as usize + (i % b) as usize];
            i /= b;
            k += 1;
        }
    } else {
        let mut i = index;
        while i != 0 && k + 1 < tail.len() {
            value += values[k * B as usize + (i % B) as usize];
            i /= B;
            k += 1;
        }
    }
    ((value + tail[k]) as f32).min(ONE_MINUS_EPSILON)
}

/// Sobol's second dimension of `index` (32-bit fraction): the XOR of the direction numbers
/// `v_0 = 2^31`, `v_k = v_{k-1} ^ (v_{k-1} >> 1)` of its set bits. With the first dimension
/// (`index.reverse_bits()`) it is a (0,2)-sequence.
#[inline]
fn sobol_dim1(mut index: u32) -> u32 {
    let mut v = 1u32 << 31;
    let mut x = 0u32;
    while index != 0 {
        if index & 1 != 0 {
            x ^= v;
        }
        index >>= 1;
        v ^= v >> 1;
    }
    x
}

/// Nested uniform (Owen) scrambling of the bits of `x`, most significant first, keyed by
/// `seed`: the Laine-Karras hash on the reversed bits with Burley's constants (each output bit
/// depends only on the input bits at and above it, so stratification is kept).
#[inline]
fn owen_scramble(x: u32, seed: u32) -> u32 {
    let mut v = x.reverse_bits();
    v = v.wrapping_add(seed);
    v ^= v.wrapping_mul(0x6c50_b47c);
    v ^= v.wrapping_mul(0xb82f_1e52);
    v ^= v.wrapping_mul(0xc7af_e638);
    v ^= v.wrapping_mul(0x8d22_f6e6);
    v.reverse_bits()
}

/// The top 24 bits of a 32-bit fraction as an f32 in `[0, 1)`.
#[inline]
fn to_unit(x: u32) -> f32 {
    (x >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// SplitMix64's finaliser.
#[inline]
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[inline]
fn mix32(z: u64) -> u32 {
    (mix64(z) >> 32) as u32
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every elementary interval of area `1/n` (`2^a x 2^b` boxes, `a + b = log2 n`) holds
    /// exactly one of the points.
    fn is_02_net(points: &[(f32, f32)]) -> bool {
        let m = points.len().trailing_zeros();
        (0..=m).all(|a| {
            let (nx, ny) = (1usize << a, 1usize << (m - a));
            let mut seen = vec![false; points.len()];
            points.iter().all(|&(x, y)| {
                let cell = (x * nx as f32) as usize * ny + (y * ny as f32) as usize;
                !std::mem::replace(&mut seen[cell], true)
            })
        })
    }

    #[test]
    fn pixel_samples_are_02_nets_in_every_2d_call_and_stratified_in_1d() {
        for spp in [1u32, 4, 16, 64, 256] {
            for pixel in [0u64, 1, 77, 1 << 40] {
                let mut samplers: Vec<Sampler> = (0..spp)
                    .map(|s| Sampler::pixel(9, Domain::Camera, pixel, s, spp))
                    .collect();
                for call in 0..6 {
                    if call % 2 == 0 {
                        let pts: Vec<(f32, f32)> =
                            samplers.iter_mut().map(|s| s.next_2d()).collect();
                        assert!(is_02_net(&pts), "spp {spp} pixel {pixel} call {call}");
                    } else {
                        let mut bins = vec![0; spp as usize];
                        for s in &mut samplers {
                            bins[(s.next_1d() * spp as f32) as usize] += 1;
                        }
                        assert!(bins.iter().all(|&b| b == 1), "spp {spp} call {call}");
                    }
                }
            }
        }
    }

    #[test]
    fn pixel_calls_and_pixels_are_decorrelated() {
        // Two calls of one pixel, and one call of two pixels, must not give the same points.
        let a: Vec<(f32, f32)> = (0..16)
            .map(|s| Sampler::pixel(1, Domain::Camera, 5, s, 16).next_2d())
            .collect();
        let b: Vec<(f32, f32)> = (0..16)
            .map(|s| {
                let mut x = Sampler::pixel(1, Domain::Camera, 5, s, 16);
                x.next_2d();
                x.next_2d()
            })
            .collect();
        let c: Vec<(f32, f32)> = (0..16)
            .map(|s| Sampler::pixel(1, Domain::Camera, 6, s, 16).next_2d())
            .collect();
        assert_ne!(a, b);
        assert_ne!(a, c);
        // The mean of x*y over many pixels' first calls: 1/4 if x and y are uncorrelated.
        let mut sum = 0.0f64;
        let n = 4096;
        for p in 0..n {
            let (x, y) = Sampler::pixel(3, Domain::Camera, p, 0, 1).next_2d();
            sum += (x * y) as f64;
        }
        assert!((sum / n as f64 - 0.25).abs() < 0.01, "{}", sum / n as f64);
    }

    #[test]
    fn deep_pixel_calls_fall_back_to_the_pcg_stream() {
        let mut s = Sampler::pixel(2, Domain::Camera, 3, 1, 4);
        for _ in 0..PIXEL_CALLS {
            s.next_1d();
        }
        let mut rng = Rng::new(2, Domain::Camera, 3 * 4 + 1);
        assert_eq!(s.next_1d(), rng.next_f32());
    }

    #[test]
    fn split_samplers_of_a_pixel_are_one_stratified_set() {
        // 4 samples x 16 gather rays: every call of the 64 children is a (0,2)-net together.
        let (spp, n) = (4u32, 16u32);
        let mut parents: Vec<Sampler> = (0..spp)
            .map(|s| Sampler::pixel(3, Domain::Camera, 11, s, spp))
            .collect();
        let splits: Vec<Split> = parents
            .iter_mut()
            .map(|p| {
                p.next_2d();
                p.split(n)
            })
            .collect();
        let mut children: Vec<Sampler> = splits
            .iter()
            .flat_map(|s| (0..n).map(move |j| s.sampler(j)))
            .collect();
        for call in 0..3 {
            let pts: Vec<(f32, f32)> = children.iter_mut().map(|c| c.next_2d()).collect();
            assert!(is_02_net(&pts), "call {call}");
        }
        // The parent's next call is not the children's first.
        let first: Vec<(f32, f32)> = (0..spp)
            .map(|s| splits[s as usize].sampler(0).next_2d())
            .collect();
        let parent: Vec<(f32, f32)> = parents.iter_mut().map(|p| p.next_2d()).collect();
        assert_ne!(first, parent);
        // Two splits of one sample differ, and an independent parent gives PCG children.
        let mut p = Sampler::pixel(3, Domain::Camera, 11, 0, spp);
        let (a, b) = (p.split(n), p.split(n));
        assert_ne!(a.sampler(0).next_2d(), b.sampler(0).next_2d());
        let mut q = Sampler::independent(Rng::new(1, Domain::Test, 0));
        let c = q.split(n).sampler(2);
        assert!(matches!(c.sequence, Sequence::Independent));
    }

    #[test]
    fn halton_dimensions_are_stratified_and_jointly_even() {
        let table = HaltonTable::new(7, Domain::VolumePhoton);
        // 1D: the first b^2 points of dimension d fill the b^2 bins once each.
        for (d, &b) in PRIMES.iter().enumerate().take(8) {
            let n = (b * b) as usize;
            let mut bins = vec![0; n];
            for i in 0..n as u64 {
                bins[(table.sample(d, i) * n as f32) as usize] += 1;
            }
            assert!(bins.iter().all(|&c| c == 1), "dimension {d}");
        }
        // 2D: 2^3 x 3^2 points of dimensions 0 and 1, one in each of the 8 x 9 boxes.
        let mut seen = [false; 72];
        for i in 0..72u64 {
            let (x, y) = (table.sample(0, i), table.sample(1, i));
            let cell = (x * 8.0) as usize * 9 + (y * 9.0) as usize;
            assert!(!std::mem::replace(&mut seen[cell], true), "point {i}");
        }
    }

    #[test]
    fn halton_paths_follow_the_sequence_then_pcg_and_seeds_differ() {
        let table = HaltonTable::new(1, Domain::VolumePhoton);
        let mut s = Sampler::photon_path(&table, Domain::VolumePhoton, 12);
        let first: Vec<f32> = (0..HALTON_DIMS).map(|_| s.next_1d()).collect();
        for (d, &x) in first.iter().enumerate() {
            assert_eq!(x, table.sample(d, 12));
            assert!((0.0..1.0).contains(&x));
        }
        let mut rng = Rng::new(1, Domain::VolumePhoton, 12);
        assert_eq!(s.next_1d(), rng.next_f32());
        let other = HaltonTable::new(2, Domain::VolumePhoton);
        assert_ne!(table.sample(0, 12), other.sample(0, 12));
    }

    #[test]
    fn halton_base_2_shortcut_equals_the_digit_by_digit_inverse() {
        for seed in [0, 7, 1 << 40] {
            let t = HaltonTable::new(seed, Domain::VolumePhoton);
            for i in (0..5000u64).chain([u32::MAX as u64, (1 << 40) + 12345, (1 << 48) - 1]) {
                let slow = permuted_radical_inverse::<2>(i, &t.digit_values[0], &t.tails[0]);
                assert_eq!(t.sample(0, i), slow, "seed {seed} index {i}");
            }
        }
    }

    #[test]
    fn halton_means_are_uniform_over_many_points() {
        let table = HaltonTable::new(5, Domain::SurfacePhoton);
        for d in [0, 5, 13, 23] {
            let n = 100_000u64;
            let mean: f64 = (0..n).map(|i| table.sample(d, i) as f64).sum::<f64>() / n as f64;
            assert!((mean - 0.5).abs() < 1e-3, "dimension {d}: {mean}");
        }
    }
}
