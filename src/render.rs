//! The render driver: plan, build the world and photon maps, run the estimator over the
//! image in parallel, and record what happened.
//!
//! Determinism: sample `s` of pixel `p` draws the pixel's scrambled Sobol samples and then
//! its own stream `(seed, p * spp + s)` (see [`crate::sampler`]), and pixels are independent, so the image is bit-identical for any thread count. Pixel sums
//! are f64 (up to thousands of samples of widely varying magnitude). `p` is the pixel's index
//! in the full image, so a crop window ([`Prepared::render_region`]) holds exactly the
//! same values as those pixels of a full render: tiles rendered apart (in other processes,
//! on other machines of the same build, see docs/farm.md) assemble into the full image.

use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Instant;

use rayon::prelude::*;

use crate::embree::{Device, EmbreeError};
use crate::estimate::beam::Beam;
use crate::estimate::cache::{self, IrradianceCache};
use crate::estimate::conventional::{self, Conventional};
use crate::estimate::maps::{PhotonError, PhotonMaps};
use crate::estimate::photon_path::{photon_path_radiance, SurfaceShading, VolumeEstimate};
use crate::estimate::{analytic, path, Counters};
use crate::image::{Crop, Image};
use crate::maps_file::{self, MapsFileError};
use crate::math::{Ray, Rgb};
use crate::memory::AllocError;
use crate::pixel::LightsInView;
use crate::plan::{gib, memory_limit, MemoryLimit, Plan};
use crate::rng::{Domain, Rng};
use crate::sampler::Sampler;
use crate::scene::{EstimatorKind, SampleSequence, Scene};
use crate::stats::Stats;
use crate::world::World;

/// A progress report: `(stage, work done, work total)`, called from worker threads.
pub type ProgressFn<'a> = dyn Fn(&str, u64, u64) + Sync + 'a;

/// How to run a render (not what to render: that is the scene).
#[derive(Default)]
pub struct RenderOptions<'a> {
    /// Worker threads; `None` = all cores.
    pub threads: Option<usize>,
    /// Called from worker threads with (work done, work total) of the current stage.
    pub progress: Option<&'a ProgressFn<'a>>,
    /// Set to stop the render early (returns [`RenderError::Cancelled`]).
    pub cancel: Option<&'a AtomicBool>,
}

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("Embree: {0}")]
    Embree(#[from] EmbreeError),
    #[error("cannot start {0} worker threads: {1}")]
    Threads(usize, String),
    /// Refused before the work: the plan's estimate exceeds the memory limit.
    #[error("{0}")]
    TooLarge(String),
    /// A large buffer that did not fit although the estimate did (or the check was off).
    #[error(
        "out of memory: {source}; the render needs about {:.1} GiB (photon maps, hierarchy, image){}",
        gib(*estimated_bytes),
        limit.map_or(String::new(), |l| format!(" and {:.1} GiB {}", gib(l.bytes), l.source.describe()))
    )]
    OutOfMemory {
        source: AllocError,
        /// The plan's estimate ([`Plan::estimated_bytes`]).
        estimated_bytes: u64,
        /// The memory limit when the allocation failed.
        limit: Option<MemoryLimit>,
    },
    #[error("cancelled")]
    Cancelled,
    /// A maps file (`render --maps`) that cannot be used.
    #[error("{0}")]
    MapsFile(#[from] crate::maps_file::MapsFileError),
    /// Settings that are valid alone but unusable for this scene (e.g. a marching step that
    /// would take millions of steps per ray through the photons' extent).
    #[error("{0}")]
    Settings(String),
}

impl RenderError {
    /// A buffer of the render planned as `plan` that did not fit.
    pub fn out_of_memory(source: AllocError, plan: &Plan) -> RenderError {
        RenderError::OutOfMemory {
            source,
            estimated_bytes: plan.estimated_bytes,
            limit: memory_limit(),
        }
    }

    /// A photon stage's failure, an allocation with the plan's estimate.
    fn from_photons(e: PhotonError, plan: &Plan) -> RenderError {
        match e {
            PhotonError::Embree(e) => RenderError::Embree(e),
            PhotonError::OutOfMemory(a) => RenderError::out_of_memory(a, plan),
            PhotonError::Cancelled => RenderError::Cancelled,
        }
    }

    /// Whether the render did not fit in memory (refused up front or failed to allocate),
    /// as opposed to a bug or a broken installation.
    pub fn is_out_of_memory(&self) -> bool {
        match self {
            RenderError::TooLarge(_) | RenderError::OutOfMemory { .. } => true,
            RenderError::Embree(e) => e.is_out_of_memory(),
            RenderError::MapsFile(e) => matches!(e, MapsFileError::OutOfMemory { .. }),
            _ => false,
        }
    }
}

pub struct RenderOutput {
    pub image: Image,
    pub stats: Stats,
}

/// Renders `scene` with its estimator: [`Prepared::new`] then [`Prepared::render`].
pub fn render(scene: &Scene, options: &RenderOptions) -> Result<RenderOutput, RenderError> {
    let r = &scene.render;
    render_region(scene, Crop::full(r.width, r.height), options)
}

/// Renders the pixels of `crop` of `scene`: [`Prepared::new`] then
/// [`Prepared::render_region`].
pub fn render_region(
    scene: &Scene,
    crop: Crop,
    options: &RenderOptions,
) -> Result<RenderOutput, RenderError> {
    let start = Instant::now();
    let prepared = Prepared::new(scene.clone(), options)?;
    let mut out = prepared.render_region(options, crop)?;
    out.stats
        .seconds
        .insert("total".into(), start.elapsed().as_secs_f64());
    Ok(out)
}

/// A scene made ready to render: its world (Embree surfaces, lights, media) and the photon
/// maps and disc hierarchy its estimator needs. Read-only once built, so any number of
/// threads may query it ([`radiance`](Self::radiance), [`beam_radiance`](Self::beam_radiance))
/// or render from it.
pub struct Prepared {
    scene: Scene,
    plan: Plan,
    world: World,
    /// `None` for the `path` estimator.
    maps: Option<PhotonMaps>,
    /// The final gathers shared between pixels (`integrator.irradiance_cache > 0`).
    cache: Option<IrradianceCache>,
    /// Build-stage statistics (photon stages); [`render`](Self::render) adds its own.
    stats: Stats,
    pool: rayon::ThreadPool,
    threads: usize,
    _device: Device,
}

/// The worker threads a render uses for `RenderOptions::threads`: the number given, or one
/// per core the system reports (1 when it reports none).
pub fn thread_count(threads: Option<usize>) -> usize {
    threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

fn thread_pool(threads: Option<usize>) -> Result<(rayon::ThreadPool, usize), RenderError> {
    let n = thread_count(threads);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        // Named for a host's debugger, profiler and log (the C API names the thread of a panic).
        .thread_name(|i| format!("beamrad-worker-{i}"))
        .build()
        .map_err(|e| RenderError::Threads(n, e.to_string()))?;
    Ok((pool, n))
}

/// Refuses a conventional render that cannot finish, by what its march will really do (see
/// [`conventional::march_cost`]), before rendering on `threads` threads. Public for the
/// sweep, which renders conventional configurations on photon maps built for another one.
pub fn check_march(
    scene: &Scene,
    world: &World,
    maps: &PhotonMaps,
    threads: usize,
) -> Result<(), RenderError> {
    if scene.integrator.estimator != EstimatorKind::Conventional || maps.volume_bounds.is_empty() {
        return Ok(());
    }
    let (i, est) = (&scene.integrator, Conventional::of(&scene.integrator));
    let (w, h) = (scene.render.width, scene.render.height);
    let cost = conventional::march_cost(world, maps, &est, w, h, scene.render.spp, threads);
    conventional::check_march_cost(&cost, i.step, threads).map_err(RenderError::Settings)
}

impl Prepared {
    /// Plans the pipeline, refuses it when it cannot fit in memory (before anything is
    /// allocated, and again once the world is built), builds the world and runs the planned
    /// photon stages (tracing, kD-trees, radii, hierarchy).
    pub fn new(scene: Scene, options: &RenderOptions) -> Result<Prepared, RenderError> {
        Self::build(scene, None, options)
    }

    /// [`new`](Self::new) with the photon stages and the irradiance cache read from the maps
    /// file at `maps` ([`crate::maps_file`]) instead of run: renders from it are bit-identical
    /// to renders of [`new`](Self::new). [`RenderError::MapsFile`] when the file was made for
    /// another scene or other settings, by another format or build, or is damaged.
    pub fn with_maps_file(
        scene: Scene,
        maps: &Path,
        options: &RenderOptions,
    ) -> Result<Prepared, RenderError> {
        Self::build(scene, Some(maps), options)
    }

    /// Writes what this render reuses across pixels (photon maps, radii, hierarchy,
    /// irradiance cache) to a maps file at `path`, atomically; returns its size in bytes.
    pub fn write_maps(&self, path: &Path) -> std::io::Result<u64> {
        maps_file::write(path, &self.scene, self.maps.as_ref(), self.cache.as_ref())
    }

    fn build(
        scene: Scene,
        maps_path: Option<&Path>,
        options: &RenderOptions,
    ) -> Result<Prepared, RenderError> {
        let plan = Plan::new(&scene);
        plan.check_memory().map_err(RenderError::TooLarge)?;
        if scene.integrator.estimator == EstimatorKind::Analytic {
            if let Some(why) = analytic::unsupported(&scene) {
                return Err(RenderError::Settings(format!(
                    "`integrator.estimator` = \"analytic\": {why}"
                )));
            }
        }
        let (pool, threads) = thread_pool(options.threads)?;
        let mut stats = Stats::new(&scene, &plan, threads);
        let device = Device::new()?;
        stats.embree_kernels = device.kernels().to_string();
        let world = World::new(&scene, &device)?;
        // Again, now that the device, the worker threads and the surfaces map their share of
        // the address space: under `ulimit -v` that share decides what is left for photons.
        plan.check_memory().map_err(RenderError::TooLarge)?;
        let (maps, cache) = match maps_path {
            Some(path) => {
                let t = Instant::now();
                // On the render's threads: the file is read in parallel chunks.
                let loaded = pool.install(|| maps_file::read(path, &scene, &device))?;
                stats.record_seconds("maps_load", t.elapsed().as_secs_f64());
                crate::estimate::maps::record_maps(&mut stats, &plan, loaded.maps.as_ref());
                if let Some(c) = &loaded.cache {
                    stats.set_cache(c.len(), &Counters::default());
                }
                if let Some(m) = &loaded.maps {
                    check_march(&scene, &world, m, threads)?;
                }
                // A maps file holds the cache its settings call for.
                (loaded.maps, loaded.cache)
            }
            None => {
                let stages = Stages {
                    scene: &scene,
                    world: &world,
                    plan: &plan,
                    device: &device,
                    pool: &pool,
                    threads,
                };
                stages.run(&mut stats, options)?
            }
        };
        Ok(Prepared {
            scene,
            plan,
            world,
            maps,
            cache,
            stats,
            pool,
            threads,
            _device: device,
        })
    }

    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    pub fn maps(&self) -> Option<&PhotonMaps> {
        self.maps.as_ref()
    }

    /// The build stages' statistics (times, photon counts); a render's own add to them.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// Worker threads of its pool (`RenderOptions::threads`, or all cores).
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Makes this the render of another pass of a progressive render: `scene` is
    /// [`crate::progressive::pass_scene`] of the same scene as this one's, so the world is
    /// kept, and the photon maps and cache are traced again for it. The previous pass's are
    /// dropped first, so memory stays that of one pass.
    pub fn start_pass(&mut self, scene: Scene, options: &RenderOptions) -> Result<(), RenderError> {
        debug_assert_eq!(
            crate::fingerprint::scene_hash(&scene),
            crate::fingerprint::scene_hash(&self.scene),
            "a pass of another scene"
        );
        self.maps = None;
        self.cache = None;
        let mut stats = Stats::new(&scene, &self.plan, self.threads);
        stats.embree_kernels = self.stats.embree_kernels.clone();
        let stages = Stages {
            scene: &scene,
            world: &self.world,
            plan: &self.plan,
            device: &self._device,
            pool: &self.pool,
            threads: self.threads,
        };
        (self.maps, self.cache) = stages.run(&mut stats, options)?;
        self.scene = scene;
        self.stats = stats;
        Ok(())
    }

    /// One radiance sample of the scene's estimator along `ray` (unit direction), drawing from
    /// the stream `(seed, Camera, stream)`.
    pub fn radiance(&self, ray: Ray, stream: u64, counters: &mut Counters) -> Rgb {
        let rng = Rng::new(self.scene.render.seed, Domain::Camera, stream);
        let mut sampler = Sampler::independent(rng);
        self.sample(ray, &mut sampler, counters)
    }

    fn sample(&self, ray: Ray, sampler: &mut Sampler, c: &mut Counters) -> Rgb {
        let i = &self.scene.integrator;
        let max_depth = self.scene.render.max_depth;
        match (&self.maps, i.estimator) {
            (_, EstimatorKind::Analytic) => analytic::single_scatter_radiance(&self.world, &ray),
            (None, _) | (_, EstimatorKind::Path) => {
                path::path_radiance(&self.world, ray, max_depth, sampler, c)
            }
            (Some(maps), EstimatorKind::Conventional) => {
                let est = Conventional::of(i);
                let shading = SurfaceShading::of(i).with_cache(self.cache.as_ref());
                photon_path_radiance(&self.world, maps, &est, ray, max_depth, shading, sampler, c)
            }
            (Some(maps), EstimatorKind::Beam) => {
                let est = Beam { kernel: i.kernel };
                let shading = SurfaceShading::of(i).with_cache(self.cache.as_ref());
                photon_path_radiance(&self.world, maps, &est, ray, max_depth, shading, sampler, c)
            }
        }
    }

    /// The beam radiance estimate of the medium alone along the segment `[tmin, tmax]` of
    /// `ray` (unit direction): `sum_i K(d_i, r_i) Tr(o, o + t_i w) p(w_i, -w) Phi_i` over the
    /// photon discs with `t_i` in the segment, every photon depth counted. `None` when the
    /// scene has no photon-disc hierarchy (not the beam estimator, or no scattering medium).
    pub fn beam_radiance(
        &self,
        ray: &Ray,
        tmin: f32,
        tmax: f32,
        counters: &mut Counters,
    ) -> Option<Rgb> {
        let maps = self.maps.as_ref()?;
        maps.discs.as_ref()?;
        let est = Beam {
            kernel: self.scene.integrator.kernel,
        };
        let mut sampler = Sampler::independent(Rng::new(0, Domain::Camera, 0));
        Some(est.segment(
            &self.world,
            maps,
            ray,
            tmin,
            tmax,
            self.scene.render.max_depth,
            &mut sampler,
            counters,
        ))
    }

    /// Renders the image with the scene's estimator from the prepared maps.
    pub fn render(&self, options: &RenderOptions) -> Result<RenderOutput, RenderError> {
        let r = &self.scene.render;
        self.render_region(options, Crop::full(r.width, r.height))
    }

    /// Renders the pixels of `crop` only, into an image of the crop's size whose pixels equal
    /// those of [`render`](Self::render) bit for bit. [`RenderError::Settings`] when the crop
    /// is empty or not inside the image.
    pub fn render_region(
        &self,
        options: &RenderOptions,
        crop: Crop,
    ) -> Result<RenderOutput, RenderError> {
        let start = Instant::now();
        let spp = match self.scene.integrator.estimator {
            EstimatorKind::Path | EstimatorKind::Analytic => self.scene.integrator.path_spp,
            _ => self.scene.render.spp,
        };
        let (image, counters) = self.pool.install(|| {
            render_region_pixels(&self.scene, crop, spp, options, |ray, sampler, c| {
                self.sample(ray, sampler, c)
            })
        })?;
        let mut stats = self.stats.clone();
        stats.threads = self.threads;
        stats.record_seconds("render", start.elapsed().as_secs_f64());
        stats.spp = spp;
        stats.set_counters(
            &counters,
            image.width as u64 * image.height as u64 * spp as u64,
        );
        let build: f64 = BUILD_STAGES
            .iter()
            .filter_map(|k| stats.seconds.get(*k))
            .sum();
        stats
            .seconds
            .insert("total".into(), build + start.elapsed().as_secs_f64());
        Ok(RenderOutput { image, stats })
    }
}

/// What the photon stages of a render read: they trace its maps and gather its irradiance
/// cache (a first pass's, or every pass's of a progressive render).
struct Stages<'a> {
    scene: &'a Scene,
    world: &'a World,
    plan: &'a Plan,
    device: &'a Device,
    pool: &'a rayon::ThreadPool,
    threads: usize,
}

impl Stages<'_> {
    /// The planned photon stages (none for `path` and `analytic`) and the irradiance cache,
    /// their times and counts recorded in `stats`.
    fn run(
        &self,
        stats: &mut Stats,
        options: &RenderOptions,
    ) -> Result<(Option<PhotonMaps>, Option<IrradianceCache>), RenderError> {
        let (scene, plan) = (self.scene, self.plan);
        if matches!(
            scene.integrator.estimator,
            EstimatorKind::Path | EstimatorKind::Analytic
        ) {
            return Ok((None, None));
        }
        let progress = |name: &str, done: u64, total: u64| {
            if let Some(p) = options.progress {
                p(name, done, total);
            }
        };
        let maps = self
            .pool
            .install(|| {
                PhotonMaps::build(
                    scene,
                    self.world,
                    plan,
                    self.device,
                    stats,
                    &progress,
                    options.cancel,
                )
            })
            .map_err(|e| RenderError::from_photons(e, plan))?;
        check_march(scene, self.world, &maps, self.threads)?;
        let cache = if plan.runs("irradiance_cache") {
            let t = Instant::now();
            let (cache, c) = self
                .pool
                .install(|| build_cache(scene, self.world, &maps, options))
                .map_err(|_| RenderError::Cancelled)?;
            stats.record_seconds("irradiance_cache", t.elapsed().as_secs_f64());
            stats.set_cache(cache.len(), &c);
            Some(cache)
        } else {
            None
        };
        Ok((Some(maps), cache))
    }
}

/// The stages [`Prepared::new`] runs before rendering, whose seconds a render's total counts.
const BUILD_STAGES: [&str; 6] = [
    "maps_load",
    "photon_trace",
    "kdtree",
    "radii",
    "hierarchy",
    "irradiance_cache",
];

/// The irradiance cache of `scene` on `maps`, gathered with the scene's own volume estimate
/// (see [`IrradianceCache::build`]). Public for the sweep, which renders ray-marching
/// configurations on maps built for another one.
pub fn build_cache(
    scene: &Scene,
    world: &World,
    maps: &PhotonMaps,
    options: &RenderOptions,
) -> Result<(IrradianceCache, Counters), cache::Cancelled> {
    let progress = |name: &str, done: u64, total: u64| {
        if let Some(p) = options.progress {
            p(name, done, total);
        }
    };
    let (progress, cancel) = (&progress, options.cancel);
    let i = &scene.integrator;
    match i.estimator {
        EstimatorKind::Conventional => {
            let est = Conventional::of(i);
            IrradianceCache::build(scene, world, maps, &est, progress, cancel)
        }
        _ => {
            let est = Beam { kernel: i.kernel };
            IrradianceCache::build(scene, world, maps, &est, progress, cancel)
        }
    }
}

/// Runs `sample` for every pixel sample (box filter: positions over the pixel from its
/// (0,2)-sequence, drawn toward a light in view in the pixel that holds it: [`crate::pixel`])
/// and averages. `sample` gets the camera ray and the sample's sampler, whose first pair
/// placed the sample in the pixel.
pub fn render_pixels<F>(
    scene: &Scene,
    spp: u32,
    options: &RenderOptions,
    sample: F,
) -> Result<(Image, Counters), RenderError>
where
    F: Fn(Ray, &mut Sampler, &mut Counters) -> Rgb + Sync,
{
    let crop = Crop::full(scene.render.width, scene.render.height);
    render_region_pixels(scene, crop, spp, options, sample)
}

/// [`render_pixels`] for the pixels of `crop` only: an image of the crop's size whose pixel
/// `(i, j)` is pixel `(x0 + i, y0 + j)` of the full image, bit for bit (its camera ray and its
/// samples' streams are those of the full image's pixel).
pub fn render_region_pixels<F>(
    scene: &Scene,
    crop: Crop,
    spp: u32,
    options: &RenderOptions,
    sample: F,
) -> Result<(Image, Counters), RenderError>
where
    F: Fn(Ray, &mut Sampler, &mut Counters) -> Rgb + Sync,
{
    let (w, h) = (scene.render.width, scene.render.height);
    if !crop.fits(w, h) {
        return Err(RenderError::Settings(format!(
            "the crop window {crop} (x0,y0,x1,y1) is empty or not inside the {w}x{h} image"
        )));
    }
    let camera = crate::camera::Camera::new(&scene.camera, w, h);
    let lights_in_view = LightsInView::new(scene, &camera);
    let seed = scene.render.seed;
    let sequence = scene.integrator.sampler;
    let rows_done = AtomicU64::new(0);
    let cancelled = AtomicBool::new(false);
    let mut image = Image::try_new(crop.width(), crop.height())
        .map_err(|e| RenderError::out_of_memory(e, &Plan::new(scene)))?;
    let counters: Vec<Counters> = image
        .pixels
        .par_chunks_mut(crop.width() as usize)
        // One task per row, so idle threads steal single rows: rows differ in cost several
        // times over (a lit beam, a mirror), and rayon's default split would fix each
        // thread's share up front (measured: 2 threads at 1.5x of one instead of 2x).
        .with_max_len(1)
        .enumerate()
        .map(|(row_index, row)| {
            let j = crop.y0 + row_index as u32;
            let mut c = Counters::default();
            if cancelled.load(Ordering::Relaxed)
                || options.cancel.is_some_and(|f| f.load(Ordering::Relaxed))
            {
                cancelled.store(true, Ordering::Relaxed);
                return c;
            }
            for (px, i) in row.iter_mut().zip(crop.x0..crop.x1) {
                let pixel = j as u64 * w as u64 + i as u64;
                let mut sum = glam::DVec3::ZERO;
                let placement = lights_in_view.placement(i, j, spp);
                for s in 0..spp {
                    let mut sampler = match sequence {
                        SampleSequence::QuasiRandom => {
                            Sampler::pixel(seed, Domain::Camera, pixel, s, spp)
                        }
                        SampleSequence::Independent => Sampler::independent(Rng::new(
                            seed,
                            Domain::Camera,
                            pixel * spp as u64 + s as u64,
                        )),
                    };
                    let Some((dx, dy, weight)) = placement.place(s, sampler.next_2d()) else {
                        continue;
                    };
                    let ray = camera.ray(i as f32 + dx, j as f32 + dy);
                    let l = sample(ray, &mut sampler, &mut c);
                    if l.is_finite() && l.min_element() >= 0.0 {
                        sum += l.as_dvec3() * weight;
                    } else {
                        c.non_finite_samples += 1;
                    }
                }
                *px = (sum / spp as f64).as_vec3();
            }
            let done = rows_done.fetch_add(1, Ordering::Relaxed) + 1;
            if let Some(p) = options.progress {
                p("render", done, crop.height() as u64);
            }
            c
        })
        .collect();
    if cancelled.load(Ordering::Relaxed) {
        return Err(RenderError::Cancelled);
    }
    let mut total = Counters::default();
    for c in counters {
        total += c;
    }
    Ok((image, total))
}
