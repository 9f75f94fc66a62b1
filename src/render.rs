//! The render driver: plan, build the world and photon maps, run the estimator over the
//! image in parallel, and record what happened.
//!
//! Determinism: every pixel sample draws from its own stream `(seed, pixel * spp + sample)`
//! and pixels are independent, so the image is bit-identical for any thread count. Pixel sums
//! are f64 (up to thousands of samples of widely varying magnitude).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Instant;

use rayon::prelude::*;

use crate::embree::{Device, EmbreeError};
use crate::estimate::beam::Beam;
use crate::estimate::conventional::Conventional;
use crate::estimate::maps::PhotonMaps;
use crate::estimate::photon_path::photon_path_radiance;
use crate::estimate::{path, Counters};
use crate::image::Image;
use crate::math::Rgb;
use crate::plan::Plan;
use crate::rng::{Domain, Rng};
use crate::scene::{EstimatorKind, Scene};
use crate::stats::Stats;
use crate::world::World;

/// How to run a render (not what to render: that is the scene).
#[derive(Default)]
pub struct RenderOptions<'a> {
    /// Worker threads; `None` = all cores.
    pub threads: Option<usize>,
    /// Called from worker threads with (work done, work total) of the current stage.
    pub progress: Option<&'a (dyn Fn(&str, u64, u64) + Sync)>,
    /// Set to stop the render early (returns [`RenderError::Cancelled`]).
    pub cancel: Option<&'a AtomicBool>,
}

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("Embree: {0}")]
    Embree(#[from] EmbreeError),
    #[error("cannot start {0} worker threads: {1}")]
    Threads(usize, String),
    #[error("{0}")]
    TooLarge(String),
    #[error("cancelled")]
    Cancelled,
}

pub struct RenderOutput {
    pub image: Image,
    pub stats: Stats,
}

/// Renders `scene` with its estimator.
pub fn render(scene: &Scene, options: &RenderOptions) -> Result<RenderOutput, RenderError> {
    let threads = options
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| RenderError::Threads(threads, e.to_string()))?;
    pool.install(|| render_in_pool(scene, options, threads))
}

fn render_in_pool(
    scene: &Scene,
    options: &RenderOptions,
    threads: usize,
) -> Result<RenderOutput, RenderError> {
    let start = Instant::now();
    let plan = Plan::new(scene);
    plan.check_memory().map_err(RenderError::TooLarge)?;
    let mut stats = Stats::new(scene, &plan, threads);
    let device = Device::new()?;
    let world = World::new(scene, &device)?;
    let progress = |name: &str, done: u64, total: u64| {
        if let Some(p) = options.progress {
            p(name, done, total);
        }
    };
    let max_depth = scene.render.max_depth;
    let k = scene.integrator.k;
    let (spp, render_seconds, (image, counters)) = match scene.integrator.estimator {
        EstimatorKind::Path => {
            let spp = scene.integrator.path_spp;
            let t = Instant::now();
            let out = render_pixels(scene, spp, options, |ray, rng, c| {
                path::path_radiance(&world, ray, max_depth, rng, c)
            })?;
            (spp, t.elapsed().as_secs_f64(), out)
        }
        estimator => {
            let maps = PhotonMaps::build(scene, &world, &plan, &device, &mut stats, &progress)?;
            let spp = scene.render.spp;
            let t = Instant::now();
            let out = if estimator == EstimatorKind::Conventional {
                let est = Conventional {
                    step: scene.integrator.step,
                    k,
                    radius: scene.integrator.radius,
                };
                render_pixels(scene, spp, options, |ray, rng, c| {
                    photon_path_radiance(&world, &maps, &est, ray, max_depth, k, rng, c)
                })?
            } else {
                let est = Beam {
                    kernel: scene.integrator.kernel,
                };
                render_pixels(scene, spp, options, |ray, rng, c| {
                    photon_path_radiance(&world, &maps, &est, ray, max_depth, k, rng, c)
                })?
            };
            (spp, t.elapsed().as_secs_f64(), out)
        }
    };
    stats.record_seconds("render", render_seconds);
    stats.spp = spp;
    stats.set_counters(
        &counters,
        image.width as u64 * image.height as u64 * spp as u64,
    );
    stats.record_seconds("total", start.elapsed().as_secs_f64());
    Ok(RenderOutput { image, stats })
}

/// Runs `sample` for every pixel sample (box filter: uniform positions over the pixel) and
/// averages. `sample` gets the camera ray and the sample's own random stream.
pub fn render_pixels<F>(
    scene: &Scene,
    spp: u32,
    options: &RenderOptions,
    sample: F,
) -> Result<(Image, Counters), RenderError>
where
    F: Fn(crate::math::Ray, &mut Rng, &mut Counters) -> Rgb + Sync,
{
    let (w, h) = (scene.render.width, scene.render.height);
    let camera = crate::camera::Camera::new(&scene.camera, w, h);
    let seed = scene.render.seed;
    let rows_done = AtomicU64::new(0);
    let cancelled = AtomicBool::new(false);
    let mut image = Image::new(w, h);
    let counters: Vec<Counters> = image
        .pixels
        .par_chunks_mut(w as usize)
        .enumerate()
        .map(|(j, row)| {
            let mut c = Counters::default();
            if cancelled.load(Ordering::Relaxed)
                || options.cancel.is_some_and(|f| f.load(Ordering::Relaxed))
            {
                cancelled.store(true, Ordering::Relaxed);
                return c;
            }
            for (i, px) in row.iter_mut().enumerate() {
                let pixel = j as u64 * w as u64 + i as u64;
                let mut sum = glam::DVec3::ZERO;
                for s in 0..spp {
                    let mut rng = Rng::new(seed, Domain::Camera, pixel * spp as u64 + s as u64);
                    let (dx, dy) = rng.next_2d();
                    let ray = camera.ray(i as f32 + dx, j as f32 + dy);
                    let l = sample(ray, &mut rng, &mut c);
                    if l.is_finite() && l.min_element() >= 0.0 {
                        sum += l.as_dvec3();
                    } else {
                        c.non_finite_samples += 1;
                    }
                }
                *px = (sum / spp as f64).as_vec3();
            }
            let done = rows_done.fetch_add(1, Ordering::Relaxed) + 1;
            if let Some(p) = options.progress {
                p("render", done, h as u64);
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
