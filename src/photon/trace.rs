//! Photon tracing: emit from every light in proportion to its power, follow photons through
//! media (free-flight sampling, HG scattering, absorption as weight plus Russian roulette) and
//! specular surfaces, and store volume photons at every medium scattering event and surface
//! photons on diffuse surfaces after at least one interaction. A surface photon whose path
//! from the light met only specular surfaces (no diffuse bounce, no medium scattering) is
//! marked caustic ([`Photon::caustic`]): final gathering reads those alone where it gathers.
//!
//! Sampling: path `j` is point `j` of a scrambled Halton sequence (see [`crate::sampler`]):
//! its first dimensions (light, emission, free flights, scattering directions) are spread
//! evenly over all paths, so the stored photons are far more even than independent ones.
//!
//! Determinism: path `j` always draws point `j` and stream `(seed, domain, j)`, paths run in fixed-size
//! batches whose results are concatenated in path order, and tracing stops at the first path
//! whose photons bring the count to the target. The map is therefore identical for every
//! thread count. Stored count >= target (the last path keeps all its photons, so no path is
//! cut short and the 1/paths scaling stays exact).

use std::sync::atomic::{AtomicBool, Ordering};

use rayon::prelude::*;

use crate::light::Light;
use crate::material::Transport;
use crate::math::{average, Ray};
use crate::medium::FreeFlight;
use crate::memory::{try_reserve_exact, AllocError};
use crate::photon::map::Photon;
use crate::rng::{Domain, Rng};
use crate::sampler::{HaltonTable, Sampler};
use crate::scene::SampleSequence;
use crate::world::World;

/// Which photons a pass stores.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MapKind {
    Volume,
    Surface,
}

/// Settings of one photon pass.
#[derive(Clone, Copy, Debug)]
pub struct TraceSettings {
    pub kind: MapKind,
    /// Photons to store.
    pub target: usize,
    pub max_depth: u32,
    pub seed: u64,
    /// Give up after this many paths, or as soon as the yield so far says the target lies
    /// beyond them (a scene where photons almost never land).
    pub max_paths: u64,
    /// Quasi-random (scrambled Halton) or independent paths.
    pub sequence: SampleSequence,
}

/// Stored photons and the number of paths emitted to get them.
#[derive(Clone, Debug, Default)]
pub struct TraceResult {
    pub photons: Vec<Photon>,
    pub paths_emitted: u64,
}

/// Paths per batch: large enough to amortise scheduling, small enough to overshoot little.
const BATCH: u64 = 1024;

/// Chooses lights in proportion to their average power.
struct LightChooser {
    cdf: Vec<f32>,
    probs: Vec<f32>,
    /// The light, when only one has power.
    only: Option<usize>,
}

impl LightChooser {
    fn new(lights: &[Light]) -> Option<LightChooser> {
        let w: Vec<f64> = lights
            .iter()
            .map(|l| average(l.power()).max(0.0) as f64)
            .collect();
        let total: f64 = w.iter().sum();
        if !(total > 0.0 && total.is_finite()) {
            return None;
        }
        let mut acc = 0.0;
        let cdf = w
            .iter()
            .map(|x| {
                acc += x / total;
                acc as f32
            })
            .collect();
        let probs: Vec<f32> = w.iter().map(|x| (x / total) as f32).collect();
        let mut emitting = (0..probs.len()).filter(|&i| probs[i] > 0.0);
        let only = match (emitting.next(), emitting.next()) {
            (Some(i), None) => Some(i),
            _ => None,
        };
        Some(LightChooser { cdf, probs, only })
    }

    fn choose(&self, u: f32) -> usize {
        let i = self
            .cdf
            .partition_point(|&c| c <= u)
            .min(self.cdf.len() - 1);
        // Skip zero-probability lights that a u exactly on a cdf step could land on.
        (i..self.cdf.len())
            .find(|&j| self.probs[j] > 0.0)
            .unwrap_or(i)
    }
}

/// Traces one photon path, appending the photons it stores.
fn trace_path(
    world: &World,
    chooser: &LightChooser,
    s: &TraceSettings,
    sampler: &mut Sampler,
    out: &mut Vec<Photon>,
) {
    // A single light that emits needs no choice, and its emission gets the sequence's first
    // dimensions (so zero-power lights beside it change nothing).
    let li = match chooser.only {
        Some(i) => i,
        None => chooser.choose(sampler.next_1d()),
    };
    let Some(em) = world.lights[li].sample_emission(sampler) else {
        return;
    };
    let mut beta = em.power / chooser.probs[li];
    let start = beta.max_element();
    if !(start > 0.0 && start.is_finite()) {
        return;
    }
    // Photons of an area light start just off its surface so the emitter does not shadow
    // them; point and spot lights are not on a surface and start exactly at the light (an
    // offset there would shift every photon by f32 rounding of the light's position).
    let origin = match world.lights[li] {
        Light::Area(_) => world.offset(em.ray.origin, em.ray.dir, em.ray.dir),
        _ => em.ray.origin,
    };
    let mut ray = Ray::new(origin, em.ray.dir);
    let mut depth = 0u32;
    // Light, then specular surfaces only (LS*): what a photon landing now is a caustic of.
    let mut caustic = true;
    loop {
        let hit = world.intersect(&ray, f32::INFINITY);
        let tmax = hit.map_or(f32::INFINITY, |h| h.t);
        match world.media.sample_free_flight(&ray, 0.0, tmax, sampler) {
            FreeFlight::Scatter { t, medium, weight } => {
                beta *= weight;
                depth += 1;
                if depth > s.max_depth {
                    return;
                }
                let p = ray.at(t);
                if s.kind == MapKind::Volume && beta.max_element() > 0.0 {
                    out.push(Photon {
                        position: p,
                        direction: ray.dir,
                        power: beta,
                        depth: depth.min(255) as u8,
                        medium: medium as u16,
                        caustic: false,
                    });
                }
                caustic = false;
                let ps = world
                    .media
                    .get(medium)
                    .phase
                    .sample(ray.dir, sampler.next_2d());
                ray = Ray::new(p, ps.dir);
            }
            FreeFlight::Pass { weight } => {
                beta *= weight;
                let Some(h) = hit else { return };
                depth += 1;
                if depth > s.max_depth {
                    return;
                }
                let bsdf = world.bsdf(&h);
                if s.kind == MapKind::Surface
                    && depth >= 2
                    && bsdf.is_diffuse()
                    && beta.max_element() > 0.0
                {
                    out.push(Photon {
                        position: h.p,
                        direction: ray.dir,
                        power: beta,
                        depth: depth.min(255) as u8,
                        medium: 0,
                        caustic,
                    });
                }
                let u = sampler.next_3d();
                let Some(bs) = bsdf.sample(-ray.dir, h.ns, u, Transport::Power) else {
                    return;
                };
                if !h.sides_agree(bs.wi) {
                    return;
                }
                beta *= bs.weight;
                caustic &= bs.specular;
                ray = Ray::new(world.offset(h.p, h.ng, bs.wi), bs.wi);
            }
        }
        // Russian roulette that keeps photon powers near their emitted value (equal-power
        // photons make the best density estimates): survive with beta / start.
        let q = (beta.max_element() / start).min(1.0);
        if !(q > 0.0) {
            return;
        }
        if q < 1.0 {
            if sampler.next_1d() >= q {
                return;
            }
            beta /= q;
        }
    }
}

/// Traces paths until `settings.target` photons are stored (or `max_paths` is reached).
/// `progress(stored, target)` is called between rounds.
///
/// # Panics
/// When the photons do not fit in memory (the render pipeline uses
/// [`trace_photons_cancellable`], which reports it).
pub fn trace_photons(
    world: &World,
    settings: &TraceSettings,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> TraceResult {
    match trace_photons_cancellable(world, settings, progress, None) {
        Ok(traced) => traced.unwrap_or_default(),
        Err(e) => panic!("{e}"),
    }
}

/// [`trace_photons`] that stops early when `cancel` is set (polled once per batch of
/// paths), returning `Ok(None)`, and returns an error when the photons do not fit in memory.
pub fn trace_photons_cancellable(
    world: &World,
    settings: &TraceSettings,
    progress: &(dyn Fn(u64, u64) + Sync),
    cancel: Option<&AtomicBool>,
) -> Result<Option<TraceResult>, AllocError> {
    let cancelled = || cancel.is_some_and(|c| c.load(Ordering::Relaxed));
    let mut result = TraceResult::default();
    if settings.target == 0 || settings.max_depth == 0 {
        return Ok(Some(result));
    }
    let Some(chooser) = LightChooser::new(&world.lights) else {
        return Ok(Some(result));
    };
    let domain = match settings.kind {
        MapKind::Volume => Domain::VolumePhoton,
        MapKind::Surface => Domain::SurfacePhoton,
    };
    let halton = (settings.sequence == SampleSequence::QuasiRandom)
        .then(|| HaltonTable::new(settings.seed, domain));
    // Tracing stops at the first path that reaches the target, and a path stores at most
    // `max_depth` photons, so this never grows: no doubling to 2x the map at 1e8 photons.
    try_reserve_exact(
        &mut result.photons,
        settings.target.saturating_add(settings.max_depth as usize),
        match settings.kind {
            MapKind::Volume => "the traced volume photons",
            MapKind::Surface => "the traced surface photons",
        },
    )?;
    let mut next_path = 0u64;
    // The first round is small; later rounds are sized from the yield so far. Both depend only
    // on results, never on timing, so the schedule is the same for any thread count.
    let mut round_paths = BATCH * 16;
    while result.photons.len() < settings.target && next_path < settings.max_paths {
        let round_paths_now = round_paths.min(settings.max_paths - next_path);
        let batches = round_paths_now.div_ceil(BATCH);
        let outputs: Vec<(Vec<Photon>, Vec<u32>)> = (0..batches)
            .into_par_iter()
            .map(|b| {
                if cancelled() {
                    return (Vec::new(), Vec::new());
                }
                let first = next_path + b * BATCH;
                let last = (first + BATCH).min(next_path + round_paths_now);
                let mut photons = Vec::new();
                let mut per_path = Vec::with_capacity((last - first) as usize);
                for j in first..last {
                    let before = photons.len();
                    let mut sampler = match &halton {
                        Some(table) => Sampler::photon_path(table, domain, j),
                        None => Sampler::independent(Rng::new(settings.seed, domain, j)),
                    };
                    trace_path(world, &chooser, settings, &mut sampler, &mut photons);
                    per_path.push((photons.len() - before) as u32);
                }
                (photons, per_path)
            })
            .collect();
        if cancelled() {
            return Ok(None);
        }
        'merge: for (photons, per_path) in outputs {
            let mut offset = 0usize;
            for n in per_path {
                let n = n as usize;
                result
                    .photons
                    .extend_from_slice(&photons[offset..offset + n]);
                offset += n;
                next_path += 1;
                if result.photons.len() >= settings.target {
                    break 'merge;
                }
            }
        }
        progress(
            result.photons.len().min(settings.target) as u64,
            settings.target as u64,
        );
        let stored = result.photons.len().max(1) as f64;
        let needed = settings.target.saturating_sub(result.photons.len()) as f64;
        // A scene that stores almost nothing (a surface map where photons can hardly land
        // twice) would spend the whole path budget for a map that never fills: once the
        // yield so far says the target lies beyond `max_paths`, keep what was stored. Past
        // 2^20 paths only, so an unlucky first round does not decide; the same rule on the
        // same results for any thread count.
        if needed > 0.0
            && next_path >= 1 << 20
            && next_path as f64 + needed * next_path as f64 / stored > settings.max_paths as f64
        {
            break;
        }
        let estimate = (needed * next_path as f64 / stored * 1.05) as u64 + BATCH;
        round_paths = estimate.clamp(BATCH, BATCH * 1024);
    }
    result.paths_emitted = next_path;
    Ok(Some(result))
}
