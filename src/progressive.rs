//! Progressive passes: a beam estimate that converges to the truth (probabilistic progressive
//! photon mapping, Knaus and Zwicker 2011, in the 2D-kernel form Jarosz et al. 2011 give the
//! beam radiance estimate in "Progressive Photon Beams").
//!
//! Pass `i` (0-based) is an ordinary render of [`pass_scene`]`(scene, i)`: fresh photons (the
//! pass's own randomisation of the photon and camera sequences, so passes are independent and
//! deterministic), every photon's radius times [`radius_scale`]`(i)`, the scene's camera
//! samples. Pass 0 is the single render itself. The image is the running mean of the passes.
//!
//! Why it converges: the beam estimate's kernel is 2D (a disc across the ray), so a pass's
//! variance grows as `1 / r^2` and its bias falls as `r^2` (a smooth radiance field's second
//! order). With `r_{i+1}^2 = r_i^2 (i + alpha) / (i + 1)` (KZ11 eq. 15, `i` from 1), after `N`
//! passes `r_N^2 ~ N^(alpha - 1)`: the mean's variance falls as `N^-alpha` and its bias as
//! `N^(alpha - 1)`, so its mean squared error as `N^-min(alpha, 2 (1 - alpha))`, fastest at
//! `alpha = 2/3` (`N^-2/3`, RMSE `N^-1/3`). Surfaces follow the same rule through the surface
//! estimate's neighbour count ([`surface_k`]), the irradiance cache through its error bound.
//!
//! The error estimate ([`Accumulator::error_estimate`]) is the relMSE (as
//! [`crate::compare`] computes it, `(t - r)^2 / (r^2 + 1e-2)`) of the running mean's noise,
//! from the spread of the passes about it: per pixel, the sample variance of the pass values
//! over `N`, which for independent passes estimates `Var(mean)` without bias even though
//! later passes are noisier. It does not see the bias the radii leave (that falls as stated).
//!
//! Numerics: the mean and the sum of squared deviations per pixel are f64 (Welford's update;
//! thousands of passes of values spread over orders of magnitude), updated pixel by pixel in
//! pass order, so the image after `N` passes is the same bit for bit for any thread count and
//! any crop.

use std::path::Path;
use std::time::Instant;

use glam::DVec3;
use rayon::prelude::*;

use crate::image::{Crop, Image};
use crate::memory::{try_filled, AllocError};
use crate::render::{Prepared, RenderError, RenderOptions};
use crate::scene::{EstimatorKind, Scene};
use crate::stats::{process_cpu_seconds, PassStats, ProgressiveStats, Stats};

pub use crate::scene::DEFAULT_ALPHA;

/// The kernel-area factor of pass `pass` (0-based): `prod_{i=1}^{pass} (i + alpha) / (i + 1)`
/// (KZ11 eq. 15 applied `pass` times), in f64 (thousands of factors just below 1).
pub fn area_factor(pass: u32, alpha: f32) -> f64 {
    let a = alpha as f64;
    (1..=pass as u64).fold(1.0, |f, i| f * (i as f64 + a) / (i as f64 + 1.0))
}

/// The radius factor of pass `pass`: `sqrt(area_factor(pass, alpha))`.
pub fn radius_scale(pass: u32, alpha: f32) -> f32 {
    area_factor(pass, alpha).sqrt() as f32
}

/// The seed of pass `pass`: the scene's for pass 0 (a one-pass render is the single render),
/// else a hash of the seed and the pass, so every pass randomises the photon and camera
/// sequences afresh and passes are independent.
pub fn pass_seed(seed: u64, pass: u32) -> u64 {
    if pass == 0 {
        seed
    } else {
        xxhash_rust::xxh3::xxh3_64_with_seed(&(pass as u64 | 0x5041_5353 << 32).to_le_bytes(), seed)
    }
}

/// The scene pass `pass` of a progressive render of `base` renders: its seed
/// ([`pass_seed`]) and radius factor ([`radius_scale`], `integrator.pass_scale`).
pub fn pass_scene(base: &Scene, pass: u32) -> Scene {
    let mut s = base.clone();
    s.render.seed = pass_seed(base.render.seed, pass);
    s.integrator.pass_scale = radius_scale(pass, base.integrator.alpha);
    s
}

/// Why a progressive render cannot run for this scene, if it cannot.
pub fn unsupported(scene: &Scene) -> Option<&'static str> {
    match scene.integrator.estimator {
        EstimatorKind::Beam | EstimatorKind::Path => None,
        EstimatorKind::Conventional => Some(
            "progressive passes shrink every photon's radius, and the conventional estimate's \
             k nearest photons set their own: use the beam estimator",
        ),
        EstimatorKind::Analytic => {
            Some("the analytic estimate is exact: it has no noise for passes to average")
        }
    }
}

/// When a progressive render stops: after `passes` passes, when the next pass would end
/// after `seconds`, or once the error estimate is at most `target_error`, whichever comes
/// first (at least one pass always runs). All `None`: one pass.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Budget {
    pub passes: Option<u32>,
    pub seconds: Option<f64>,
    pub target_error: Option<f64>,
}

/// Why a progressive render stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stop {
    Passes,
    Time,
    TargetError,
    /// The cancel flag was set: the image holds the passes completed before it.
    Cancelled,
}

impl Stop {
    pub fn name(self) -> &'static str {
        match self {
            Stop::Passes => "passes",
            Stop::Time => "time",
            Stop::TargetError => "target_error",
            Stop::Cancelled => "cancelled",
        }
    }
}

/// The running mean of the passes and the squared deviations about it, per pixel (f64).
#[derive(Clone, Debug, PartialEq)]
pub struct Accumulator {
    pub width: u32,
    pub height: u32,
    pub passes: u32,
    mean: Vec<DVec3>,
    m2: Vec<DVec3>,
}

impl Accumulator {
    /// An empty accumulator (48 bytes per pixel), or the allocation that failed.
    pub fn new(width: u32, height: u32) -> Result<Accumulator, AllocError> {
        let n = width as usize * height as usize;
        Ok(Accumulator {
            width,
            height,
            passes: 0,
            mean: try_filled(n, DVec3::ZERO, "the progressive render's running mean")?,
            m2: try_filled(
                n,
                DVec3::ZERO,
                "the progressive render's squared deviations",
            )?,
        })
    }

    /// Adds one pass's image (Welford's update, pixel by pixel).
    pub fn add(&mut self, image: &Image) {
        assert_eq!((image.width, image.height), (self.width, self.height));
        self.passes += 1;
        let n = self.passes as f64;
        self.mean
            .par_iter_mut()
            .zip(self.m2.par_iter_mut())
            .zip(image.pixels.par_iter())
            .for_each(|((mean, m2), x)| {
                let x = x.as_dvec3();
                let d = x - *mean;
                *mean += d / n;
                *m2 += d * (x - *mean);
            });
    }

    /// The running mean as an image.
    pub fn image(&self) -> Image {
        let mut image = Image::new(self.width, self.height);
        for (p, m) in image.pixels.iter_mut().zip(&self.mean) {
            *p = m.as_vec3();
        }
        image
    }

    /// The estimated relMSE of the running mean's noise: the mean over pixels and channels
    /// of `s^2 / N / (m^2 + 1e-2)`, `s^2` the pixel's sample variance over the `N` passes and
    /// `m` its mean. `None` before two passes.
    pub fn error_estimate(&self) -> Option<f64> {
        if self.passes < 2 || self.mean.is_empty() {
            return None;
        }
        let n = self.passes as f64;
        let sum: f64 = self
            .mean
            .par_iter()
            .zip(self.m2.par_iter())
            .map(|(m, m2)| {
                let var = *m2 / ((n - 1.0) * n);
                let rel = var / (*m * *m + DVec3::splat(1e-2));
                rel.x + rel.y + rel.z
            })
            .sum();
        Some(sum / (3.0 * self.mean.len() as f64))
    }
}

/// Where a progressive render stands: what a checkpoint file holds
/// ([`State::write`], [`State::read`]) to resume it.
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    pub accumulator: Accumulator,
    /// The pixels rendered (a crop of the image, or all of it).
    pub crop: Crop,
    /// Wall seconds of the passes so far (every session's).
    pub seconds: f64,
}

impl State {
    pub fn new(crop: Crop) -> Result<State, AllocError> {
        Ok(State {
            accumulator: Accumulator::new(crop.width(), crop.height())?,
            crop,
            seconds: 0.0,
        })
    }

    pub fn passes(&self) -> u32 {
        self.accumulator.passes
    }

    /// Writes the state for `scene` to `path` atomically (see [`checkpoint`]).
    pub fn write(&self, path: &Path, scene: &Scene) -> std::io::Result<()> {
        crate::atomic_file::write_atomically(path, &checkpoint::encode(self, scene))
    }

    /// Reads the checkpoint at `path`, refused (with the reason) when it is damaged, of
    /// another build, or of another scene, settings or crop than `scene` and `crop`.
    pub fn read(path: &Path, scene: &Scene, crop: Crop) -> Result<State, CheckpointError> {
        let fail = |reason: String| CheckpointError {
            path: path.to_path_buf(),
            reason,
        };
        let len = std::fs::metadata(path)
            .map_err(|e| fail(e.to_string()))?
            .len();
        // The pixels and at most a few kilobytes of header and settings: a file much larger
        // is not this render's and is not read into memory to find that out.
        let pixels = crop.width() as u64 * crop.height() as u64 * 48;
        if len > pixels + (1 << 20) {
            return Err(fail(format!(
                "{len} bytes, more than a checkpoint of these {}x{} pixels holds",
                crop.width(),
                crop.height()
            )));
        }
        let bytes = std::fs::read(path).map_err(|e| fail(e.to_string()))?;
        checkpoint::decode(&bytes, scene, crop).map_err(fail)
    }
}

/// A checkpoint that cannot be resumed: the file and why.
#[derive(Debug, thiserror::Error)]
#[error("{}: cannot resume from this checkpoint: {reason}", path.display())]
pub struct CheckpointError {
    pub path: std::path::PathBuf,
    pub reason: String,
}

/// One finished pass, as [`render`] reports it to its caller.
#[derive(Clone, Debug)]
pub struct PassReport<'a> {
    pub pass: PassStats,
    pub state: &'a State,
}

/// A finished progressive render: the running mean's image, the last pass's statistics with
/// the passes' times and counts summed into them and [`ProgressiveStats`], the state to
/// resume from, and why it stopped.
pub struct ProgressiveOutput {
    pub image: Image,
    pub stats: Stats,
    pub state: State,
    pub stop: Stop,
}

/// Renders passes of `scene` over `crop` (from `resume`'s state, if given) until `budget`
/// says stop or `options.cancel` is set, calling `on_pass` after every pass. Errors are the
/// render's ([`RenderError::Settings`] for a scene that cannot run progressively), and
/// [`RenderError::Cancelled`] only when cancelled before any pass completed.
pub fn render(
    scene: &Scene,
    crop: Crop,
    budget: &Budget,
    resume: Option<State>,
    options: &RenderOptions,
    on_pass: &mut dyn FnMut(&PassReport),
) -> Result<ProgressiveOutput, RenderError> {
    if let Some(why) = unsupported(scene) {
        return Err(RenderError::Settings(format!(
            "`integrator.estimator` = \"{}\": {why}",
            scene.integrator.estimator.name()
        )));
    }
    let start = Instant::now();
    let mut state = match resume {
        Some(s) => s,
        None => State::new(crop)
            .map_err(|e| RenderError::out_of_memory(e, &crate::plan::Plan::new(scene)))?,
    };
    let seconds_before = state.seconds;
    let cancelled = || {
        options
            .cancel
            .is_some_and(|c| c.load(std::sync::atomic::Ordering::Relaxed))
    };
    let mut prepared: Option<Prepared> = None;
    let mut merged: Option<Stats> = None;
    let mut per_pass = Vec::new();
    let mut last_pass_seconds = 0.0f64;
    let mut error = state.accumulator.error_estimate();
    let stop = loop {
        let done = state.passes();
        let elapsed = seconds_before + start.elapsed().as_secs_f64();
        if done >= 1 {
            if budget.passes.is_some_and(|n| done >= n) {
                break Stop::Passes;
            }
            if budget
                .target_error
                .is_some_and(|e| error.is_some_and(|x| x <= e))
            {
                break Stop::TargetError;
            }
            if budget
                .seconds
                .is_some_and(|t| elapsed + last_pass_seconds > t)
            {
                break Stop::Time;
            }
            if budget == &Budget::default() {
                break Stop::Passes;
            }
        }
        if cancelled() {
            break Stop::Cancelled;
        }
        let (t, cpu) = (Instant::now(), process_cpu_seconds());
        let pass_scene = pass_scene(scene, done);
        let outcome = match prepared.as_mut() {
            Some(p) => p.start_pass(pass_scene, options),
            None => Prepared::new(pass_scene, options).map(|p| prepared = Some(p)),
        }
        .and_then(|()| {
            let p = prepared.as_ref().expect("prepared above");
            p.render_region(options, crop)
        });
        let out = match outcome {
            Ok(out) => out,
            Err(RenderError::Cancelled) if done >= 1 => break Stop::Cancelled,
            Err(e) => return Err(e),
        };
        state.accumulator.add(&out.image);
        error = state.accumulator.error_estimate();
        last_pass_seconds = t.elapsed().as_secs_f64();
        state.seconds = seconds_before + start.elapsed().as_secs_f64();
        let pass = PassStats {
            pass: done,
            seconds: last_pass_seconds,
            cpu_seconds: process_cpu_seconds() - cpu,
            radius_scale: radius_scale(done, scene.integrator.alpha),
            volume_paths_emitted: out.stats.maps.get("volume").map_or(0, |m| m.paths_emitted),
            error_estimate: error,
        };
        merged = Some(match merged {
            None => out.stats,
            Some(mut m) => {
                m.add_pass(&out.stats);
                m
            }
        });
        on_pass(&PassReport {
            pass: pass.clone(),
            state: &state,
        });
        per_pass.push(pass);
    };
    let mut stats = match merged {
        Some(stats) => stats,
        None if state.passes() == 0 => return Err(RenderError::Cancelled),
        // Resumed with nothing left to do: the checkpoint's image, no pass rendered now.
        None => {
            let threads = crate::render::thread_count(options.threads);
            Stats::new(scene, &crate::plan::Plan::new(scene), threads)
        }
    };
    stats.seed = scene.render.seed;
    stats
        .seconds
        .insert("total".into(), start.elapsed().as_secs_f64());
    stats.progressive = Some(ProgressiveStats {
        alpha: scene.integrator.alpha,
        passes: state.passes(),
        stop: stop.name().to_string(),
        error_estimate: error,
        seconds_before_resume: seconds_before,
        per_pass,
    });
    Ok(ProgressiveOutput {
        image: state.accumulator.image(),
        stats,
        state,
        stop,
    })
}

/// The checkpoint file: `BEAMRADS`, format version, the build, the crop, passes and seconds,
/// the settings text (so a mismatch names its keys), the scene's fingerprint, then each
/// pixel's mean and squared deviations (f64, little-endian), and an XXH3 of all before it.
mod checkpoint {
    use super::*;
    use crate::fingerprint;

    const MAGIC: &[u8; 8] = b"BEAMRADS";
    const VERSION: u32 = 1;

    /// What must match to resume: every render and integrator setting (the spp and the seed
    /// too: they decide the passes' samples).
    fn settings_text(scene: &Scene) -> String {
        format!("{:?}\n{:?}", scene.render, scene.integrator)
    }

    pub(super) fn encode(state: &State, scene: &Scene) -> Vec<u8> {
        let text = settings_text(scene);
        let version = env!("CARGO_PKG_VERSION");
        let a = &state.accumulator;
        let mut b = Vec::with_capacity(128 + text.len() + a.mean.len() * 48);
        b.extend_from_slice(MAGIC);
        b.extend_from_slice(&VERSION.to_le_bytes());
        for x in [
            state.crop.x0,
            state.crop.y0,
            state.crop.x1,
            state.crop.y1,
            a.passes,
        ] {
            b.extend_from_slice(&x.to_le_bytes());
        }
        b.extend_from_slice(&state.seconds.to_le_bytes());
        b.extend_from_slice(&fingerprint::scene_hash(scene).to_le_bytes());
        for s in [version, text.as_str()] {
            b.extend_from_slice(&(s.len() as u64).to_le_bytes());
            b.extend_from_slice(s.as_bytes());
        }
        for v in a.mean.iter().chain(&a.m2) {
            for c in v.to_array() {
                b.extend_from_slice(&c.to_le_bytes());
            }
        }
        let sum = xxhash_rust::xxh3::xxh3_64(&b);
        b.extend_from_slice(&sum.to_le_bytes());
        b
    }

    struct Reader<'a>(&'a [u8]);

    impl<'a> Reader<'a> {
        fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
            if self.0.len() < n {
                return Err("the file is truncated".into());
            }
            let (head, rest) = self.0.split_at(n);
            self.0 = rest;
            Ok(head)
        }
        fn u32(&mut self) -> Result<u32, String> {
            Ok(u32::from_le_bytes(
                self.take(4)?.try_into().expect("4 bytes"),
            ))
        }
        fn u64(&mut self) -> Result<u64, String> {
            Ok(u64::from_le_bytes(
                self.take(8)?.try_into().expect("8 bytes"),
            ))
        }
        fn f64(&mut self) -> Result<f64, String> {
            Ok(f64::from_bits(self.u64()?))
        }
        fn text(&mut self) -> Result<String, String> {
            let n = usize::try_from(self.u64()?).map_err(|_| "the file is damaged".to_string())?;
            let bytes = self.take(n)?;
            String::from_utf8(bytes.to_vec()).map_err(|_| "the file is damaged".into())
        }
    }

    pub(super) fn decode(bytes: &[u8], scene: &Scene, crop: Crop) -> Result<State, String> {
        if bytes.len() < 16 || &bytes[..8] != MAGIC {
            return Err("not a beamrad checkpoint".into());
        }
        let (body, sum) = bytes.split_at(bytes.len() - 8);
        if xxhash_rust::xxh3::xxh3_64(body).to_le_bytes() != sum {
            return Err("the file is damaged or truncated (checksum mismatch)".into());
        }
        let mut r = Reader(&body[8..]);
        let version = r.u32()?;
        if version != VERSION {
            return Err(format!(
                "checkpoint format {version}, this build reads format {VERSION}"
            ));
        }
        let (x0, y0, x1, y1, passes) = (r.u32()?, r.u32()?, r.u32()?, r.u32()?, r.u32()?);
        let seconds = r.f64()?;
        let hash = r.u64()?;
        let build = r.text()?;
        let text = r.text()?;
        let ours = env!("CARGO_PKG_VERSION");
        if build != ours {
            return Err(format!(
                "written by beamrad {build}, this is beamrad {ours}"
            ));
        }
        if hash != fingerprint::scene_hash(scene) {
            return Err("it was made for another scene".into());
        }
        let diffs = fingerprint::differences(&settings_text(scene), &text, "checkpoint");
        if !diffs.is_empty() {
            return Err(format!(
                "it was made with other settings: {}",
                diffs.join(", ")
            ));
        }
        let saved = Crop { x0, y0, x1, y1 };
        if saved != crop {
            return Err(format!(
                "it holds the pixels {saved} (x0,y0,x1,y1), this render {crop}"
            ));
        }
        let n = crop.width() as usize * crop.height() as usize;
        if r.0.len() != n * 48 {
            return Err("the file is damaged (pixel data of the wrong size)".into());
        }
        let mut values =
            r.0.chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")));
        let mut vec3s = |count: usize| -> Vec<DVec3> {
            (0..count)
                .map(|_| {
                    let mut v = [0.0; 3];
                    for c in &mut v {
                        *c = values.next().unwrap_or(0.0);
                    }
                    DVec3::from_array(v)
                })
                .collect()
        };
        let mean = vec3s(n);
        let m2 = vec3s(n);
        let finite = |v: &DVec3| v.is_finite() && v.min_element() >= 0.0;
        if passes == 0 || !mean.iter().all(finite) || !m2.iter().all(finite) {
            return Err("the file is damaged (no passes, or non-finite or negative values)".into());
        }
        Ok(State {
            accumulator: Accumulator {
                width: crop.width(),
                height: crop.height(),
                passes,
                mean,
                m2,
            },
            crop,
            seconds,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn area_factor_follows_the_recurrence_and_the_power_law() {
        let alpha = 2.0f32 / 3.0;
        let a = alpha as f64;
        assert_eq!(area_factor(0, alpha), 1.0);
        assert!((area_factor(1, alpha) - (1.0 + a) / 2.0).abs() < 1e-15);
        for i in 1..50u32 {
            let (this, next) = (area_factor(i, alpha), area_factor(i + 1, alpha));
            let ratio = (i as f64 + 1.0 + a) / (i as f64 + 2.0);
            assert!((next / this - ratio).abs() < 1e-12, "pass {i}");
        }
        // prod (i + a) / (i + 1) = Gamma(n + 1 + a) / (Gamma(1 + a) Gamma(n + 2)) ~ n^(a - 1)
        // / Gamma(1 + a): Gamma(5/3) = 0.902745.
        let n = 4000u32;
        let predicted = crate::math::powf(n as f64, a - 1.0) / 0.902_745_292_95;
        assert!((area_factor(n, alpha) / predicted - 1.0).abs() < 2e-3);
    }

    #[test]
    fn pass_zero_is_the_single_render_and_passes_differ() {
        assert_eq!(pass_seed(7, 0), 7);
        let seeds: std::collections::HashSet<u64> = (0..1000).map(|p| pass_seed(7, p)).collect();
        assert_eq!(seeds.len(), 1000);
        assert_ne!(pass_seed(7, 1), pass_seed(8, 1));
    }

    #[test]
    fn surface_k_scales_with_the_area_and_keeps_one_photon_inside() {
        let mut i = crate::scene::IntegratorSettings {
            k: 50,
            ..Default::default()
        };
        assert_eq!(i.surface_k(), 50);
        i.pass_scale = 0.5f32.sqrt();
        assert_eq!(i.surface_k(), 25);
        i.pass_scale = 0.01;
        assert_eq!(i.surface_k(), 2);
        i.k = 1;
        assert_eq!(i.surface_k(), 1);
    }

    #[test]
    fn the_accumulator_is_the_mean_and_estimates_its_variance() {
        let mut acc = Accumulator::new(2, 1).unwrap();
        let values = [1.0f32, 3.0, 2.0, 6.0];
        for v in values {
            let mut im = Image::new(2, 1);
            im.pixels[0] = glam::Vec3::splat(v);
            im.pixels[1] = glam::Vec3::splat(0.0);
            acc.add(&im);
        }
        let im = acc.image();
        assert_eq!(im.pixels[0], glam::Vec3::splat(3.0));
        // Sample variance of {1, 3, 2, 6}: 14 / 3; of the mean: 14 / 12; relMSE term over
        // 3^2 + 0.01; the dark pixel adds 0.
        let expected = (14.0 / 12.0) / (9.0 + 1e-2) / 2.0;
        assert!((acc.error_estimate().unwrap() - expected).abs() < 1e-12);
    }

    #[test]
    fn a_checkpoint_round_trips_and_names_what_differs() {
        let scene = crate::scene::parse_str(
            "[render]\nwidth = 3\nheight = 2\n[camera]\nfrom = [0, 0, 5]\nto = [0, 0, 0]\nfov = 40\n\
             [[light]]\ntype = \"point\"\nposition = [0, 2, 0]\nintensity = [1, 1, 1]\n",
            Path::new("t.toml"),
            &[],
        )
        .expect("scene");
        let crop = Crop::full(3, 2);
        let mut state = State::new(crop).unwrap();
        let mut im = Image::new(3, 2);
        im.pixels[4] = glam::Vec3::new(0.5, 0.25, 2.0);
        state.accumulator.add(&im);
        state.seconds = 1.5;
        let bytes = checkpoint::encode(&state, &scene);
        assert_eq!(checkpoint::decode(&bytes, &scene, crop), Ok(state.clone()));

        let mut other = scene.clone();
        other.render.spp = 9;
        let e = checkpoint::decode(&bytes, &other, crop).unwrap_err();
        assert!(e.contains("render.spp"), "{e}");
        let e = checkpoint::decode(&bytes, &scene, Crop::full(2, 2)).unwrap_err();
        assert!(e.contains("pixels"), "{e}");
        let mut damaged = bytes.clone();
        damaged[100] ^= 1;
        let e = checkpoint::decode(&damaged, &scene, crop).unwrap_err();
        assert!(e.contains("damaged"), "{e}");
        let e = checkpoint::decode(&bytes[..bytes.len() - 9], &scene, crop).unwrap_err();
        assert!(e.contains("damaged") || e.contains("truncated"), "{e}");
        let e = checkpoint::decode(b"not a checkpoint at all", &scene, crop).unwrap_err();
        assert!(e.contains("not a beamrad checkpoint"), "{e}");
    }
}
