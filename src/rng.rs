//! Deterministic random streams: one independent PCG32 stream per pixel sample and per photon
//! path, so an image or photon map never depends on which thread drew which numbers.

/// Which part of the pipeline a stream belongs to; keeps e.g. pixel 7 and photon path 7 apart.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Domain {
    Camera = 1,
    VolumePhoton = 2,
    SurfacePhoton = 3,
    Reference = 4,
    Test = 5,
    /// Final-gather rays (their streams are split from a camera sample's).
    Gather = 6,
    /// The irradiance cache's pre-pass camera paths (one per pixel).
    CachePass = 7,
    /// The gather rays of irradiance cache records (one stream per record and ray).
    CacheGather = 8,
}

/// PCG32 (O'Neill 2014, XSH-RR output on a 64-bit LCG).
#[derive(Clone, Debug)]
pub struct Rng {
    state: u64,
    inc: u64,
}

/// SplitMix64 finaliser: decorrelates nearby seeds and indices before they seed PCG.
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

impl Rng {
    /// The stream for `(seed, domain, index)`; `index` is e.g. `pixel * spp + sample` or a
    /// photon path number.
    pub fn new(seed: u64, domain: Domain, index: u64) -> Rng {
        let a = mix64(seed ^ mix64(domain as u64));
        let b = mix64(index.wrapping_add(0x9e37_79b9_7f4a_7c15) ^ a);
        let mut rng = Rng {
            state: 0,
            inc: (mix64(b ^ 0xda94_2042_e4dd_58b5) << 1) | 1,
        };
        rng.next_u32();
        rng.state = rng.state.wrapping_add(a ^ b);
        rng.next_u32();
        rng
    }

    pub fn next_u32(&mut self) -> u32 {
        let old = self.state;
        self.state = old
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(self.inc);
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        let rot = (old >> 59) as u32;
        xorshifted.rotate_right(rot)
    }

    /// Uniform in [0, 1): 24 random bits, so the result is never rounded up to 1.
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u32() >> 8) as f32 * (1.0 / 16_777_216.0)
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        let hi = (self.next_u32() as u64) << 21;
        let lo = (self.next_u32() >> 11) as u64;
        (hi | lo) as f64 * (1.0 / 9_007_199_254_740_992.0)
    }

    pub fn next_2d(&mut self) -> (f32, f32) {
        let a = self.next_f32();
        (a, self.next_f32())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn draw(seed: u64, domain: Domain, index: u64) -> Vec<u32> {
        let mut r = Rng::new(seed, domain, index);
        (0..8).map(|_| r.next_u32()).collect()
    }

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a = draw(3, Domain::Camera, 7);
        assert_eq!(a, draw(3, Domain::Camera, 7));
        assert_ne!(a, draw(3, Domain::Camera, 8));
        assert_ne!(a, draw(3, Domain::VolumePhoton, 7));
        assert_ne!(a, draw(4, Domain::Camera, 7));
    }

    #[test]
    fn uniform_mean_and_range() {
        let mut r = Rng::new(0, Domain::Test, 0);
        let n = 200_000;
        let mut sum = 0.0f64;
        for _ in 0..n {
            let x = r.next_f32();
            assert!((0.0..1.0).contains(&x));
            sum += x as f64;
        }
        let mean = sum / n as f64;
        // Standard error of the mean is 1/sqrt(12 n) = 6.5e-4; allow 5 sigma.
        assert!((mean - 0.5).abs() < 3.3e-3, "mean {mean}");
    }
}
