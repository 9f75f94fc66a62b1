//! One point of a sweep ([`Config`]) and the presets that generate a list of them.
//!
//! A point is a single render, or (`passes > 0`) a progressive render of that many passes
//! ([`crate::progressive`]), which gives one row at each of its [`checkpoints`].

use std::fmt;

use crate::scene::{Backend, EstimatorKind, Override, Scene};

/// One render of a sweep: the settings that differ from the scene file.
///
/// Every value is applied to the scene as a `--set` override, so it is validated exactly as
/// the scene file is: an invalid value (e.g. `step = 0`) fails that configuration alone,
/// with the parser's message in its `status`.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// `beam` or `conventional` (`path` is the reference, not a sweep point).
    pub estimator: EstimatorKind,
    /// Disc-gathering backend; meaningful for the beam estimator only.
    pub backend: Backend,
    /// Photons stored in the volume map.
    pub volume_photons: usize,
    /// Nearest neighbours: adaptive radii (beam) or the density estimate (conventional).
    pub k: usize,
    /// Fixed photon radius (> 0) or 0 for adaptive radii from the k nearest neighbours.
    pub radius: f32,
    /// Ray-marching step; meaningful for the conventional estimator only.
    pub step: f32,
    /// `render.seed`: photon tracing and camera samples.
    pub seed: u64,
    /// 0: one render. Otherwise a progressive render of this many passes (beam only), one
    /// row at each of its [`checkpoints`].
    pub passes: u32,
}

impl Config {
    /// The scene overrides that turn the scene file into this configuration.
    pub fn overrides(&self) -> Vec<Override> {
        let set = |key: &str, value: String| Override {
            key: key.to_string(),
            value,
        };
        vec![
            set(
                "integrator.estimator",
                format!("\"{}\"", self.estimator.name()),
            ),
            set("integrator.backend", format!("\"{}\"", self.backend.name())),
            set("integrator.volume_photons", self.volume_photons.to_string()),
            set("integrator.k", self.k.to_string()),
            set("integrator.radius", format!("{:?}", self.radius)),
            set("integrator.step", format!("{:?}", self.step)),
            set("render.seed", self.seed.to_string()),
        ]
    }

    /// The estimator as reported: `progressive` for a progressive render (of the beam
    /// estimate), else the estimator's name.
    pub fn estimator_label(&self) -> &'static str {
        if self.passes > 0 {
            "progressive"
        } else {
            self.estimator.name()
        }
    }

    /// The backend as reported: `-` for the conventional estimator, which gathers no discs.
    pub fn backend_label(&self) -> &'static str {
        match self.estimator {
            EstimatorKind::Beam => self.backend.name(),
            _ => "-",
        }
    }

    /// The step as reported: `-` for the beam estimator, which does not march.
    pub fn step_label(&self) -> String {
        match self.estimator {
            EstimatorKind::Conventional => format!("{}", self.step),
            _ => "-".to_string(),
        }
    }

    /// The configuration without its seed: renders of one group differ only in their noise,
    /// so their spread is the estimator's variance. A progressive render's is that of its
    /// last checkpoint (see [`group_key`]).
    pub fn group(&self) -> String {
        group_key(
            self.estimator_label(),
            self.backend_label(),
            self.volume_photons,
            self.k,
            self.radius,
            &self.step_label(),
            self.passes,
        )
    }

    /// A file-name-safe label, unique within a sweep (see [`render_stem`]); a progressive
    /// render's is that of its last checkpoint.
    pub fn file_stem(&self) -> String {
        render_stem(
            self.estimator_label(),
            self.backend_label(),
            self.volume_photons,
            self.k,
            self.radius,
            &self.step_label(),
            self.seed,
            self.passes,
        )
    }
}

/// The pass counts at which a progressive render of `passes` passes gives a row: 1, 2, 4,
/// 8, ... up to `passes`, and `passes` itself when it is not a power of two. None for 0.
pub fn checkpoints(passes: u32) -> Vec<u32> {
    let mut v: Vec<u32> = std::iter::successors(Some(1u32), |p| p.checked_mul(2))
        .take_while(|&p| p <= passes)
        .collect();
    if passes > 0 && !passes.is_power_of_two() {
        v.push(passes);
    }
    v
}

/// A row's group (its configuration without the seed) from what it reports:
/// `<estimator> <backend> N=<N> k=<k> r=<radius> step=<step>`, and ` passes=<passes>` for a
/// progressive render's checkpoint (`passes > 0`).
pub fn group_key(
    estimator: &str,
    backend: &str,
    volume_photons: usize,
    k: usize,
    radius: f32,
    step: &str,
    passes: u32,
) -> String {
    let mut key = format!("{estimator} {backend} N={volume_photons} k={k} r={radius} step={step}");
    if passes > 0 {
        key.push_str(&format!(" passes={passes}"));
    }
    key
}

/// The file stem of a sweep's kept render (`DIR/renders/<stem>.exr`) from what its row
/// reports: `<estimator>-<backend>-n<N>-k<k>-r<radius>-s<step>-seed<seed>`, and
/// `-p<passes>` for a progressive render's checkpoint (`passes > 0`), file-name safe.
pub fn render_stem(
    estimator: &str,
    backend: &str,
    volume_photons: usize,
    k: usize,
    radius: f32,
    step: &str,
    seed: u64,
    passes: u32,
) -> String {
    let mut stem =
        format!("{estimator}-{backend}-n{volume_photons}-k{k}-r{radius}-s{step}-seed{seed}");
    if passes > 0 {
        stem.push_str(&format!("-p{passes}"));
    }
    stem.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

impl fmt::Display for Config {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} seed={}", self.group(), self.seed)
    }
}

/// A named sweep: the image size, the reference's samples and the configurations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    /// A small image and a dozen configurations: minutes on 2 cores.
    Quick,
    /// A larger image, more photon counts, k, radii and steps: tens of minutes.
    Full,
    /// The paper's scale (Jarosz et al. 2008, section 6): 1024 pixels wide, the beam and
    /// the conventional estimate on identical photon maps, a few photon counts and steps
    /// around the scene's own for the equal-error comparison: hours on 2 cores, most of it
    /// the reference.
    Paper,
}

impl Preset {
    /// `quick` or `full`.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Quick => "quick",
            Preset::Full => "full",
            Preset::Paper => "paper",
        }
    }

    /// Image width of the sweep's renders (the height keeps the scene's aspect ratio).
    pub fn width(self) -> u32 {
        match self {
            Preset::Quick => 160,
            Preset::Full => 320,
            Preset::Paper => 1024,
        }
    }

    /// Passes of the preset's progressive render (0: none). The paper preset has none: its
    /// hours go to the paper's comparison.
    pub fn progressive_passes(self) -> u32 {
        match self {
            Preset::Quick => 16,
            Preset::Full => 64,
            Preset::Paper => 0,
        }
    }

    /// Seeds per configuration when `--seeds` is not given.
    pub fn default_seeds(self) -> u32 {
        match self {
            Preset::Quick => 2,
            Preset::Full | Preset::Paper => 3,
        }
    }

    /// Samples per pixel of each half of the `path` reference: a multiple of the scene's
    /// `integrator.path_spp`, and at least 1024 (quick) or 4096 (full, paper), so that the
    /// reference's noise stays well below the errors the sweep measures (the report says by
    /// how much: see [`super::report`]).
    pub fn reference_spp(self, scene: &Scene) -> u32 {
        let (m, least) = match self {
            Preset::Quick => (4, 1024),
            Preset::Full | Preset::Paper => (8, 4096),
        };
        scene.integrator.path_spp.saturating_mul(m).max(least)
    }

    /// The sweep's image size for `scene`: [`width`](Self::width) and the scene's aspect.
    pub fn size(self, scene: &Scene) -> (u32, u32) {
        let w = self.width();
        let h = (w as f64 * scene.render.height as f64 / scene.render.width as f64).round();
        (w, (h as u32).max(1))
    }

    /// The configurations of this preset around the scene's own settings (photon count `N`,
    /// `k`, `step`), each for seeds `0..seeds`. `typical_radius` is the median adaptive photon
    /// radius (see [`super::typical_radius`]); the fixed-radius points use it.
    ///
    /// The beam and conventional points at equal `N` and seed use bit-identical photon maps
    /// (tracing depends on neither the estimator nor `k`), which is the paper's
    /// equal-photon-map comparison. Last comes the progressive render of
    /// [`progressive_passes`](Self::progressive_passes) passes at the scene's `N` and `k`
    /// (bbh, adaptive radii): its first pass is the beam point of the same settings and seed.
    pub fn configs(self, scene: &Scene, seeds: u32, typical_radius: f32) -> Vec<Config> {
        let i = &scene.integrator;
        let n = i.volume_photons.max(4);
        let (k, step) = (i.k, i.step);
        let base = Config {
            estimator: EstimatorKind::Beam,
            backend: Backend::Bbh,
            volume_photons: n,
            k,
            radius: 0.0,
            step,
            seed: 0,
            passes: 0,
        };
        let beam = |backend, volume_photons, k, radius| Config {
            backend,
            volume_photons,
            k,
            radius,
            ..base.clone()
        };
        let conv = |volume_photons, k, step| Config {
            estimator: EstimatorKind::Conventional,
            volume_photons,
            k,
            step,
            ..base.clone()
        };
        let mut points = match self {
            Preset::Quick => vec![
                beam(Backend::Bbh, n / 4, k, 0.0),
                beam(Backend::Bbh, n, k, 0.0),
                beam(Backend::Embree, n, k, 0.0),
                beam(Backend::Bbh, n, k, typical_radius),
                conv(n, k, step),
                conv(n, k, step * 4.0),
                conv(n, k, step * 16.0),
            ],
            Preset::Full => {
                let mut v = Vec::new();
                for m in [n / 4, n / 2, n, 2 * n] {
                    v.push(beam(Backend::Bbh, m, k, 0.0));
                    v.push(beam(Backend::Embree, m, k, 0.0));
                }
                for kk in [k / 2, 2 * k] {
                    v.push(beam(Backend::Bbh, n, kk.max(1), 0.0));
                }
                for r in [0.5, 1.0, 2.0] {
                    v.push(beam(Backend::Bbh, n, k, typical_radius * r));
                }
                for m in [n / 4, n, 2 * n] {
                    for s in [0.25, 1.0, 4.0, 16.0] {
                        v.push(conv(m, k, step * s));
                    }
                }
                v.push(conv(n, (k / 2).max(1), step));
                v.push(conv(n, 2 * k, step));
                v
            }
            // Every point at the scene's photon count shares one photon map per seed.
            Preset::Paper => vec![
                beam(Backend::Bbh, n / 4, k, 0.0),
                beam(Backend::Bbh, n / 2, k, 0.0),
                beam(Backend::Bbh, n, k, 0.0),
                beam(Backend::Embree, n, k, 0.0),
                conv(n, k, step * 0.5),
                conv(n, k, step),
                conv(n, k, step * 2.0),
                conv(n, k, step * 4.0),
            ],
        };
        if self.progressive_passes() > 0 {
            points.push(Config {
                passes: self.progressive_passes(),
                ..base.clone()
            });
        }
        // A typical radius of 0 (no photons to measure) makes a fixed-radius point a copy of
        // the adaptive one; small scenes can make `n / 4 == n`.
        let mut unique: Vec<Config> = Vec::new();
        for c in points {
            if !unique.contains(&c) {
                unique.push(c);
            }
        }
        let points = unique;
        let mut all = Vec::new();
        for c in points {
            for seed in 0..seeds.max(1) as u64 {
                all.push(Config {
                    seed: scene.render.seed.wrapping_add(seed),
                    ..c.clone()
                });
            }
        }
        all
    }
}

impl std::str::FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> Result<Preset, String> {
        match s {
            "quick" => Ok(Preset::Quick),
            "full" => Ok(Preset::Full),
            "paper" => Ok(Preset::Paper),
            _ => Err(format!(
                "unknown preset `{s}` (expected quick, full or paper)"
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checkpoints_double_up_to_the_pass_count() {
        assert!(checkpoints(0).is_empty());
        assert_eq!(checkpoints(1), [1]);
        assert_eq!(checkpoints(16), [1, 2, 4, 8, 16]);
        assert_eq!(checkpoints(6), [1, 2, 4, 6]);
    }

    #[test]
    fn presets_end_with_a_progressive_render_per_seed_whose_first_pass_is_a_beam_point() {
        let scene = crate::scene::parse_str(
            "[render]\nwidth = 4\nheight = 2\nseed = 5\n[camera]\nfrom = [0, 0, 5]\n\
             to = [0, 0, 0]\nfov = 40\n[integrator]\nvolume_photons = 1000\nk = 8\n\
             [[light]]\ntype = \"point\"\nposition = [0, 2, 0]\nintensity = [1, 1, 1]\n",
            std::path::Path::new("t.toml"),
            &[],
        )
        .expect("scene");
        for (preset, passes) in [(Preset::Quick, 16), (Preset::Full, 64)] {
            let configs = preset.configs(&scene, 2, 0.1);
            let progressive: Vec<Config> =
                configs.iter().filter(|c| c.passes > 0).cloned().collect();
            assert_eq!(progressive.len(), 2, "{preset:?}: one per seed");
            assert_eq!(
                &configs[configs.len() - 2..],
                progressive,
                "{preset:?}: last"
            );
            for (c, seed) in progressive.iter().zip([5, 6]) {
                assert_eq!((c.passes, c.seed), (passes, seed));
                assert_eq!(
                    c.group(),
                    format!("progressive bbh N=1000 k=8 r=0 step=- passes={passes}")
                );
                let single = Config {
                    passes: 0,
                    ..c.clone()
                };
                assert!(configs.contains(&single), "{preset:?}: {single}");
                assert_eq!(single.overrides(), c.overrides());
            }
        }
        assert!(Preset::Paper
            .configs(&scene, 2, 0.1)
            .iter()
            .all(|c| c.passes == 0));
    }
}
