//! Which of Embree's kernels a device runs: the instruction set its traversal and triangle
//! tests use. beamrad caps them at AVX ([`super::device::PINNED_KERNELS`]); with wider ones
//! (`BEAMRAD_EMBREE_CONFIG=isa=avx2`) images stay the same but where a ray passes within
//! rounding distance of a silhouette or a vertex (docs/determinism.md). `--stats`, `bench`
//! and `info` record the kernels.

use std::fmt;

/// The instruction set of Embree's kernels, among the targets Debian's Embree 3 is built for
/// (its `verbose=1` banner: "SSE2 SSE4.2 AVX AVX2 AVX512 (compile time enabled)").
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Kernels {
    Sse2,
    Sse42,
    Avx,
    /// AVX2 with FMA3 (Embree's AVX2 target also needs BMI1, BMI2 and LZCNT).
    Avx2,
    /// Embree's AVX512SKX: AVX-512 F, DQ, CD, BW and VL.
    Avx512,
}

impl Kernels {
    /// The name Embree's `isa=` configuration takes: "sse2", "sse4.2", "avx", "avx2",
    /// "avx512".
    pub fn name(self) -> &'static str {
        match self {
            Kernels::Sse2 => "sse2",
            Kernels::Sse42 => "sse4.2",
            Kernels::Avx => "avx",
            Kernels::Avx2 => "avx2",
            Kernels::Avx512 => "avx512",
        }
    }

    /// The kernels Embree picks on this CPU with the configuration string `config` (`None`:
    /// Embree's default): the best target the CPU has, capped by a `max_isa=` entry, or the
    /// target of an `isa=` entry (which Embree refuses when the CPU lacks it). An unknown
    /// name caps nothing here and is Embree's to refuse.
    pub fn for_config(config: Option<&str>) -> Kernels {
        let cap = config
            .into_iter()
            .flat_map(Kernels::entries)
            .filter_map(Kernels::from_embree_name)
            .min();
        let best = Kernels::best_on_this_cpu();
        cap.map_or(best, |c| c.min(best))
    }

    /// Whether the kernels use fused multiply-adds (AVX2, AVX-512): one rounding where the
    /// others round twice, so their edge tests decide a ray that passes within rounding
    /// distance of an edge or a vertex differently, and even robust (watertight) traversal
    /// can let such a ray through, the antisymmetry watertightness rests on being lost.
    pub fn fuses_multiply_add(self) -> bool {
        self >= Kernels::Avx2
    }

    /// Whether `config` chooses the kernels itself (an `isa=` or `max_isa=` entry).
    pub fn is_chosen_by(config: &str) -> bool {
        Kernels::entries(config).next().is_some()
    }

    /// The values of the `isa=` and `max_isa=` entries of an Embree configuration string.
    fn entries(config: &str) -> impl Iterator<Item = &str> {
        config
            .split(',')
            .filter_map(|entry| entry.split_once('='))
            .filter(|(key, _)| matches!(key.trim(), "isa" | "max_isa"))
            .map(|(_, value)| value.trim())
    }

    /// The target an Embree ISA name selects at most ("sse4.1" runs the SSE2 kernels:
    /// there is no SSE4.1 target).
    fn from_embree_name(name: &str) -> Option<Kernels> {
        Some(match name.to_ascii_lowercase().as_str() {
            "sse" | "sse2" | "sse3" | "ssse3" | "sse4.1" => Kernels::Sse2,
            "sse4.2" => Kernels::Sse42,
            "avx" | "avxi" => Kernels::Avx,
            "avx2" => Kernels::Avx2,
            "avx512" | "avx512skx" | "avx512knl" => Kernels::Avx512,
            _ => return None,
        })
    }

    #[cfg(target_arch = "x86_64")]
    fn best_on_this_cpu() -> Kernels {
        use std::arch::is_x86_feature_detected as has;
        if has!("avx512f")
            && has!("avx512dq")
            && has!("avx512cd")
            && has!("avx512bw")
            && has!("avx512vl")
        {
            Kernels::Avx512
        } else if has!("avx2") && has!("fma") && has!("bmi1") && has!("bmi2") && has!("lzcnt") {
            Kernels::Avx2
        } else if has!("avx") {
            Kernels::Avx
        } else if has!("sse4.2") && has!("popcnt") {
            Kernels::Sse42
        } else {
            Kernels::Sse2
        }
    }

    /// Elsewhere Embree emulates SSE (through NEON on ARM): its SSE2 code path.
    #[cfg(not(target_arch = "x86_64"))]
    fn best_on_this_cpu() -> Kernels {
        Kernels::Sse2
    }

    /// Every target this CPU can run, lowest first (for tests that compare them).
    pub fn available() -> Vec<Kernels> {
        let best = Kernels::best_on_this_cpu();
        [
            Kernels::Sse2,
            Kernels::Sse42,
            Kernels::Avx,
            Kernels::Avx2,
            Kernels::Avx512,
        ]
        .into_iter()
        .filter(|&k| k <= best)
        .collect()
    }
}

impl fmt::Display for Kernels {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn configuration_caps_the_cpus_best() {
        let best = Kernels::for_config(None);
        assert_eq!(Kernels::available().last(), Some(&best));
        assert_eq!(
            Kernels::for_config(Some("isa=sse4.2")),
            Kernels::Sse42.min(best)
        );
        assert_eq!(
            Kernels::for_config(Some("threads=2, max_isa = SSE2 ,verbose=0")),
            Kernels::Sse2
        );
        assert_eq!(Kernels::for_config(Some("isa=avx512")), best);
        assert_eq!(Kernels::for_config(Some("threads=1")), best);
        assert_eq!(Kernels::for_config(Some("isa=pentium")), best);
        assert_eq!(Kernels::Sse42.to_string(), "sse4.2");
    }
}
