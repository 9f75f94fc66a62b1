//! `beamrad bench`: times the photon-disc hierarchy build and the beam gather of every backend
//! on a fixed, deterministic workload, against the floor of the gather.
//!
//! # Workload
//! - Photons: the volume photons of the built-in smoky box (`scenes/smoky-box.toml`, seed 0),
//!   traced afresh for every requested count, so the density and its anisotropy are those of a
//!   real render at that budget. Adaptive radii from the `k = 32` nearest photons.
//! - Rays: the scene's camera at `resolution x resolution` pixel centres, each clipped to its
//!   first surface hit, in coherent `TILE x TILE` pixel tiles (one rayon task per tile).
//!
//! # What is measured
//! - `build_s`: the backend's hierarchy build alone (BBH boxes or Embree BVH) from the radii.
//! - `rays_per_s`, `ns_per_disc`: the full beam estimate of every camera ray's first segment
//!   ([`Beam::gather_segment`]: traversal, disc tests and contributions),
//!   divided by rays and by gathered discs.
//! - `candidates_per_disc`: discs tested per gathered disc: for the BBH its nodes' own
//!   photons and every lane of every leaf quad tested (padding included), for Embree its
//!   callbacks, for brute force every photon.
//! - `floor_ns_per_disc`: the same rays' contributions evaluated from precomputed disc lists
//!   ([`DiscTerms::contribution`] on every `(slot, hit)`: kernel, transmittance, phase,
//!   power): the work any method must do, with the search taken away.
//!
//! - `grid_ns_per_disc`, `grid_floor_ns_per_disc`: the same two with the box's medium replaced
//!   by a density grid of constant density 1 (64^3 voxels, the same transmittance): the beam
//!   estimate's per-disc transmittance is then a lookup in the ray's tabulated optical depth
//!   ([`crate::medium::DepthProfile`]: a binary search and a quartic) instead of one linear
//!   term; `grid_profile_ns_per_ray` is the time to build that table once per camera segment
//!   (the walk over the grid's cells), which the per-disc columns leave out.
//!
//! Every timing repeats whole passes over the ray set, gather and floor in alternation, until
//! the gather's add up to [`BenchSettings::min_seconds`] (at least five each, after one
//! untimed warm-up pass each), and reports each one's fastest pass and `gather_over_floor`,
//! the median ratio of the two passes of a round (see `time_interleaved`).

use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use crate::camera::Camera;
use crate::embree::{set_flush_denormals, Device, EmbreeError};
use crate::estimate::beam::{Beam, DiscTerms};
use crate::estimate::maps::{PhotonDiscs, PhotonError, MIN_RADIUS_RELATIVE};
use crate::estimate::Counters;
use crate::math::Ray;
use crate::memory::AllocError;
use crate::photon::disc::Gathered;
use crate::photon::map::PhotonMap;
use crate::photon::radius::adaptive_radii_cancellable;
use crate::photon::trace::{trace_photons_cancellable, MapKind, TraceSettings};
use crate::plan;
use crate::scene::{Backend, Scene};
use crate::stats::process_cpu_seconds;
use crate::world::World;

/// The workload's scene: the default smoky box.
const SCENE_TEXT: &str = include_str!("../../scenes/smoky-box.toml");

/// Camera rays per tile side: 8 x 8 neighbouring pixels per rayon task share their path
/// through the hierarchy, so its nodes stay in cache.
pub const TILE: u32 = 8;

/// The photon counts `beamrad bench` runs without `--photons`.
pub const DEFAULT_PHOTONS: [usize; 4] = [10_000, 100_000, 1_000_000, 10_000_000];

/// What to run.
#[derive(Clone, Debug)]
pub struct BenchSettings {
    /// Volume photon counts (each traced afresh).
    pub photons: Vec<usize>,
    pub backends: Vec<Backend>,
    /// Worker threads; `None` = all cores.
    pub threads: Option<usize>,
    /// Camera rays: `resolution^2` pixel centres.
    pub resolution: u32,
    /// Neighbours of the adaptive radius.
    pub k: usize,
    /// Brute force is skipped above this many photons (it is O(rays x photons)).
    pub brute_max_photons: usize,
    /// Each timing repeats passes over the rays, gather and floor in turn, until the gather's
    /// add up to at least this long (and at least five rounds).
    pub min_seconds: f64,
}

impl Default for BenchSettings {
    fn default() -> BenchSettings {
        BenchSettings {
            photons: DEFAULT_PHOTONS.to_vec(),
            backends: vec![Backend::Bbh, Backend::Embree, Backend::Brute],
            threads: None,
            resolution: 64,
            k: 32,
            brute_max_photons: 200_000,
            min_seconds: 0.5,
        }
    }
}

/// One measured backend at one photon count (the `bench` contract's columns, then extras).
#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    pub backend: String,
    pub photons: usize,
    pub build_s: f64,
    pub rays_per_s: f64,
    pub discs_per_ray: f64,
    pub ns_per_disc: f64,
    pub floor_ns_per_disc: f64,
    /// CPU time (all threads) per gathered disc, gather and floor: robust to other processes
    /// sharing the cores, unlike the wall-clock columns.
    pub cpu_ns_per_disc: f64,
    pub floor_cpu_ns_per_disc: f64,
    /// Discs tested (BBH lanes, Embree callbacks, brute-force photons) per gathered disc.
    pub candidates_per_disc: f64,
    /// Gather time over floor time: the median over the timing's rounds of one gather pass
    /// over the floor pass next to it (see `time_interleaved`).
    pub gather_over_floor: f64,
    pub threads: usize,
    /// Photon tracing, kD-tree and k-NN radius pass: shared by the backends of one count.
    pub trace_s: f64,
    pub kdtree_s: f64,
    pub radii_s: f64,
    /// The mean disc radius (world units): the gather's cost grows with it.
    pub mean_radius: f64,
    /// Bytes per photon of the map, radii and this backend's index (Embree: its bounds
    /// array; Embree's own BVH memory is not visible from here).
    pub bytes_per_photon: f64,
    /// Sum of all rays' radiance (all channels): equal across backends up to f64 rounding.
    pub radiance_sum: f64,
    /// The gather and its floor per disc with the medium as a constant density grid, and the
    /// time to build a camera segment's optical-depth table (see the module doc).
    pub grid_ns_per_disc: f64,
    pub grid_floor_ns_per_disc: f64,
    pub grid_profile_ns_per_ray: f64,
}

/// The rows, and what was left out and why.
#[derive(Clone, Debug, Default, Serialize)]
pub struct BenchReport {
    pub rows: Vec<BenchRow>,
    pub notes: Vec<String>,
    /// The instruction set of Embree's kernels (the `embree` backend's traversal and the
    /// photon tracing's surfaces): "avx" (the pin), "avx2", ...
    pub embree_kernels: String,
}

#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error("Embree: {0}")]
    Embree(#[from] EmbreeError),
    #[error("cannot start {0} worker threads: {1}")]
    Threads(usize, String),
    /// A photon count that cannot fit in memory (refused before anything is allocated).
    #[error("{0}")]
    TooLarge(String),
    #[error("{0}")]
    BadSettings(String),
    /// A buffer that did not fit although the estimate did.
    #[error("out of memory: {0}")]
    OutOfMemory(#[from] AllocError),
}

impl From<PhotonError> for BenchError {
    fn from(e: PhotonError) -> BenchError {
        match e {
            PhotonError::Embree(e) => BenchError::Embree(e),
            PhotonError::OutOfMemory(e) => BenchError::OutOfMemory(e),
            // The bench passes no cancel flag.
            PhotonError::Cancelled => unreachable!("the bench is never cancelled"),
        }
    }
}

/// Bytes one volume photon needs at the peak of a bench run with `backends`: the photon map
/// and radii ([`plan::BYTES_PER_PHOTON`], [`plan::BYTES_PER_DISC_NODE`]) plus the traced
/// photons still alive while the map is built ([`plan::BYTES_PER_TRACED_PHOTON`]), plus
/// Embree's BVH when it is among the backends.
pub fn peak_bytes_per_photon(backends: &[Backend]) -> u64 {
    let embree = if backends.contains(&Backend::Embree) {
        plan::BYTES_PER_EMBREE_DISC
    } else {
        0
    };
    (plan::BYTES_PER_PHOTON + plan::BYTES_PER_TRACED_PHOTON)
        .max(plan::BYTES_PER_PHOTON + plan::BYTES_PER_DISC_NODE + embree)
}

/// Refuses settings whose largest photon count cannot fit in the available memory, with the
/// estimate in the message.
pub fn check_memory(settings: &BenchSettings) -> Result<(), BenchError> {
    let Some(&n) = settings.photons.iter().max() else {
        return Ok(());
    };
    let per = peak_bytes_per_photon(&settings.backends);
    let need = n as u64 * per;
    match plan::enforced_memory_limit() {
        Some(limit) if need > limit.bytes => Err(BenchError::TooLarge(format!(
            "{n} photons need about {:.1} GiB ({per} bytes per photon at the peak) but only \
             {:.1} GiB {}",
            plan::gib(need),
            plan::gib(limit.bytes),
            limit.source.describe()
        ))),
        _ => Ok(()),
    }
}

/// A camera ray clipped to its first surface.
#[derive(Clone, Copy)]
struct CameraRay {
    ray: Ray,
    tmax: f32,
}

/// The workload shared by every count: the world and its camera rays in tile order.
struct Workload {
    scene: Scene,
    world: World,
    /// The same scene with its medium as a constant density grid over the same box.
    grid_world: World,
    rays: Vec<CameraRay>,
    extent: f32,
}

impl Workload {
    fn new(device: &Device, resolution: u32) -> Result<Workload, BenchError> {
        let scene = crate::scene::parse_str(SCENE_TEXT, "smoky-box.toml".as_ref(), &[])
            .map_err(|e| BenchError::BadSettings(format!("built-in scene: {e}")))?;
        let world = World::new(&scene, device)?;
        let grid_world = World::new(&constant_grid_scene(&scene)?, device)?;
        let camera = Camera::new(&scene.camera, resolution, resolution);
        let mut rays = Vec::with_capacity((resolution * resolution) as usize);
        for ty in (0..resolution).step_by(TILE as usize) {
            for tx in (0..resolution).step_by(TILE as usize) {
                for j in ty..(ty + TILE).min(resolution) {
                    for i in tx..(tx + TILE).min(resolution) {
                        let ray = camera.ray(i as f32 + 0.5, j as f32 + 0.5);
                        let tmax = world
                            .intersect(&ray, f32::INFINITY)
                            .map_or(f32::INFINITY, |h| h.t);
                        rays.push(CameraRay { ray, tmax });
                    }
                }
            }
        }
        let extent = world.bounds.diagonal().max_element().max(f32::MIN_POSITIVE);
        Ok(Workload {
            scene,
            world,
            grid_world,
            rays,
            extent,
        })
    }

    fn trace(&self, photons: usize) -> Result<PhotonMap, AllocError> {
        let settings = TraceSettings {
            kind: MapKind::Volume,
            target: photons,
            max_depth: self.scene.render.max_depth,
            seed: 0,
            max_paths: (photons as u64).saturating_mul(1000).max(1 << 20),
            sequence: self.scene.integrator.photon_sampler,
        };
        let traced = trace_photons_cancellable(&self.world, &settings, &|_, _| {}, None)?
            .unwrap_or_default();
        PhotonMap::try_build(&traced.photons, traced.paths_emitted)
    }

    fn beam(&self) -> Beam {
        Beam {
            kernel: self.scene.integrator.kernel,
        }
    }
}

/// `scene` with its first medium (a box) replaced by a density grid of constant density 1 and
/// 64^3 voxels over the same box: the same medium, its transmittance looked up in a table.
fn constant_grid_scene(scene: &Scene) -> Result<Scene, BenchError> {
    use crate::medium::grid::{box_transform, DensityGrid, GridMedium, Interpolation};
    let mut scene = scene.clone();
    let bad = |e: String| BenchError::BadSettings(format!("built-in grid: {e}"));
    let medium = scene
        .media
        .first_mut()
        .ok_or_else(|| bad("the scene has no medium".into()))?;
    let b = medium
        .bounds
        .ok_or_else(|| bad("the medium has no box".into()))?;
    let dims = [64u32; 3];
    let grid = DensityGrid::from_dense(dims, &vec![1.0; 64 * 64 * 64]).map_err(bad)?;
    let grid = GridMedium::new(
        grid,
        Interpolation::Trilinear,
        box_transform(dims, b.min, b.max),
        String::new(),
    )
    .map_err(bad)?;
    medium.bounds = Some(grid.world_bounds);
    medium.density = Some(std::sync::Arc::new(grid));
    Ok(scene)
}

/// Seconds per pass of one timing: the fastest pass's wall clock, and CPU time (all threads)
/// over all passes.
#[derive(Clone, Copy, Debug)]
struct PassTime {
    wall: f64,
    cpu: f64,
}

/// Times the gather and the floor in alternation: one untimed pass of each, then rounds of
/// one pass each until the gather passes add up to `min_seconds` (and at least five rounds,
/// unless a pass alone takes `min_seconds`). Each gets its fastest pass: on a shared machine
/// other guests slow passes down, never speed them up. Alternating puts both in the same
/// stretch of the machine's load; the third result, the median over the rounds of gather
/// pass / floor pass, compares passes a few milliseconds apart and so holds best when the
/// load changes (it hits the two differently: the floor streams its lists from memory).
/// CPU time is the mean over the passes (the process clock ticks every 10 ms).
fn time_interleaved(
    min_seconds: f64,
    mut gather: impl FnMut(),
    mut floor: impl FnMut(),
) -> (PassTime, PassTime, f64) {
    gather();
    floor();
    let mut best = [f64::INFINITY; 2];
    let mut gather_total = 0.0f64;
    let mut cpu = [0.0f64; 2];
    let mut ratios = Vec::new();
    let mut rounds = 0u32;
    loop {
        let mut pass_s = [0.0f64; 2];
        for (i, pass) in [&mut gather as &mut dyn FnMut(), &mut floor]
            .into_iter()
            .enumerate()
        {
            let (t, c) = (Instant::now(), process_cpu_seconds());
            pass();
            let s = t.elapsed().as_secs_f64();
            cpu[i] += process_cpu_seconds() - c;
            best[i] = best[i].min(s);
            pass_s[i] = s;
        }
        ratios.push(pass_s[0] / pass_s[1]);
        gather_total += pass_s[0];
        rounds += 1;
        if gather_total >= min_seconds && (rounds >= 5 || best[0] >= min_seconds) {
            let time = |i: usize| PassTime {
                wall: best[i],
                cpu: cpu[i] / rounds as f64,
            };
            ratios.sort_by(f64::total_cmp);
            return (time(0), time(1), ratios[ratios.len() / 2]);
        }
    }
}

/// The gather of every camera ray, tile by tile in parallel: `(radiance sum, counters)`.
fn gather_all(
    w: &Workload,
    world: &World,
    map: &PhotonMap,
    discs: &PhotonDiscs,
) -> (f64, Counters) {
    let beam = w.beam();
    let max_depth = w.scene.render.max_depth;
    let tiles: Vec<(f64, Counters)> = w
        .rays
        .par_chunks((TILE * TILE) as usize)
        // One task per tile: tiles differ in cost by 2x or more (the lit top of the box), and
        // rayon's default split hands each thread a fixed half unless stealing splits it.
        .with_max_len(1)
        .map(|tile| {
            let mut c = Counters::default();
            let mut sum = 0.0f64;
            for r in tile {
                let l =
                    beam.gather_segment(world, map, discs, &r.ray, 0.0, r.tmax, max_depth, &mut c);
                sum += l.as_dvec3().element_sum();
            }
            (sum, c)
        })
        .collect();
    let mut total = Counters::default();
    let mut sum = 0.0;
    for (s, c) in tiles {
        sum += s;
        total += c;
    }
    (sum, total)
}

/// The disc lists of every camera ray's segment, gathered once: the input of the floor.
struct DiscLists {
    /// Per segment: its constants and the range of its hits in `hits`.
    segments: Vec<(DiscTerms, std::ops::Range<usize>)>,
    /// Per tile: the range of its segments in `segments`.
    tiles: Vec<std::ops::Range<usize>>,
    hits: Vec<Gathered>,
}

impl DiscLists {
    fn gather(w: &Workload, world: &World, map: &PhotonMap, discs: &PhotonDiscs) -> DiscLists {
        let kernel = w.scene.integrator.kernel;
        let max_depth = w.scene.render.max_depth;
        let mut lists = DiscLists {
            segments: Vec::new(),
            tiles: Vec::new(),
            hits: Vec::new(),
        };
        for tile in w.rays.chunks((TILE * TILE) as usize) {
            let first = lists.segments.len();
            for r in tile {
                let terms = DiscTerms::new(world, &r.ray, r.tmax, kernel, max_depth);
                let start = lists.hits.len();
                discs.gather(map, &r.ray, 0.0, r.tmax, |slot, hit| {
                    lists.hits.push(Gathered::new(slot, hit));
                });
                lists.segments.push((terms, start..lists.hits.len()));
            }
            lists.tiles.push(first..lists.segments.len());
        }
        lists
    }

    /// The contributions of every listed disc, tile by tile in parallel.
    fn evaluate(&self, map: &PhotonMap, radii2: &[f32]) -> f64 {
        let tiles: Vec<f64> = self
            .tiles
            .par_iter()
            .with_max_len(1)
            .map(|range| {
                let mut sum = 0.0f64;
                let mut trs = smallvec::SmallVec::new();
                for (terms, hits) in &self.segments[range.clone()] {
                    let (s, _) = terms.evaluate(map, radii2, &self.hits[hits.clone()], &mut trs);
                    sum += s.as_vec3().as_dvec3().element_sum();
                }
                sum
            })
            .collect();
        tiles.iter().sum()
    }
}

/// The fastest of repeated passes building every camera segment's optical-depth table through
/// the grid (in parallel by tile, as the gather), in seconds per pass.
fn time_profiles(w: &Workload, min_seconds: f64) -> f64 {
    let pass = || {
        w.rays
            .par_chunks((TILE * TILE) as usize)
            .with_max_len(1)
            .map(|tile| {
                tile.iter()
                    .map(|r| {
                        w.grid_world
                            .media
                            .depth_profile(&r.ray, r.tmax)
                            .grid_cells()
                    })
                    .sum::<usize>()
            })
            .sum::<usize>()
    };
    let (mut best, mut total, mut rounds) = (f64::INFINITY, 0.0, 0);
    std::hint::black_box(pass());
    while total < min_seconds || rounds < 5 {
        let t = Instant::now();
        std::hint::black_box(pass());
        let s = t.elapsed().as_secs_f64();
        best = best.min(s);
        total += s;
        rounds += 1;
    }
    best
}

/// Runs the benchmark: for each photon count, trace, build the tree and radii, build and time
/// every backend, then the floor. `log` receives one line per finished step (progress).
pub fn run(
    settings: &BenchSettings,
    log: &(dyn Fn(&str) + Sync),
) -> Result<BenchReport, BenchError> {
    if settings.photons.contains(&0) {
        return Err(BenchError::BadSettings(
            "--photons must be at least 1".into(),
        ));
    }
    if settings.backends.is_empty() {
        return Err(BenchError::BadSettings("no backend to run".into()));
    }
    check_memory(settings)?;
    let threads = crate::render::thread_count(settings.threads);
    // FTZ/DAZ on every worker (Embree's recommendation): denormal radiance is invisible, and
    // a denormal operand costs ~100 cycles on the slow path.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .start_handler(|_| set_flush_denormals())
        .build()
        .map_err(|e| BenchError::Threads(threads, e.to_string()))?;
    pool.install(|| run_in_pool(settings, threads, log))
}

fn run_in_pool(
    settings: &BenchSettings,
    threads: usize,
    log: &(dyn Fn(&str) + Sync),
) -> Result<BenchReport, BenchError> {
    let device = Device::new()?;
    let w = Workload::new(&device, settings.resolution)?;
    let mut report = BenchReport {
        embree_kernels: device.kernels().to_string(),
        ..BenchReport::default()
    };
    for &n in &settings.photons {
        let t = Instant::now();
        let map = w.trace(n)?;
        let trace_and_tree_s = t.elapsed().as_secs_f64();
        // The kD-tree alone, rebuilt from the traced positions for its own time.
        let t = Instant::now();
        let tree = crate::photon::kdtree::KdTree::try_build(map.positions())?;
        let kdtree_s = t.elapsed().as_secs_f64();
        drop(tree);
        let trace_s = (trace_and_tree_s - kdtree_s).max(0.0);
        let t = Instant::now();
        let radii = adaptive_radii_cancellable(
            &map.tree,
            w.scene.integrator.radius_rule,
            settings.k,
            MIN_RADIUS_RELATIVE * w.extent,
            0.1 * w.extent,
            &|_, _| {},
            None,
        )?
        .unwrap_or_default();
        let radii_s = t.elapsed().as_secs_f64();
        let mean_radius = radii.iter().map(|&r| r as f64).sum::<f64>() / radii.len().max(1) as f64;
        log(&format!(
            "{} photons: trace {trace_s:.2} s, kD-tree {kdtree_s:.2} s, radii {radii_s:.2} s",
            map.len()
        ));
        let mut lists: Option<DiscLists> = None;
        let mut grid_lists: Option<DiscLists> = None;
        let mut count_rows = Vec::new();
        for &backend in &settings.backends {
            if backend == Backend::Brute && n > settings.brute_max_photons {
                report.notes.push(format!(
                    "brute skipped at {n} photons (above {}: O(rays x photons))",
                    settings.brute_max_photons
                ));
                continue;
            }
            let t = Instant::now();
            let discs = PhotonDiscs::from_radii(&map, radii.clone(), backend, &device)?;
            let build_s = t.elapsed().as_secs_f64();
            // The floor's lists from the first backend: every backend gathers the same discs.
            let lists = lists.get_or_insert_with(|| DiscLists::gather(&w, &w.world, &map, &discs));
            let mut result = (0.0, Counters::default());
            let mut check = 0.0;
            let (pass_s, floor_s, gather_over_floor) = time_interleaved(
                settings.min_seconds,
                || result = gather_all(&w, &w.world, &map, &discs),
                || check = lists.evaluate(&map, &discs.radii2),
            );
            let grid_lists = grid_lists
                .get_or_insert_with(|| DiscLists::gather(&w, &w.grid_world, &map, &discs));
            let mut grid_sum = 0.0;
            let (grid_pass_s, grid_floor_s, _) = time_interleaved(
                settings.min_seconds,
                || grid_sum = gather_all(&w, &w.grid_world, &map, &discs).0,
                || {
                    grid_lists.evaluate(&map, &discs.radii2);
                },
            );
            let profile_s = time_profiles(&w, settings.min_seconds);
            let (radiance_sum, c) = result;
            let rel = (check - radiance_sum).abs() / radiance_sum.abs().max(f64::MIN_POSITIVE);
            if rel > 1e-6 {
                report.notes.push(format!(
                    "{n} photons: floor radiance {check} differs from {}'s gather, {radiance_sum}",
                    backend.name()
                ));
            }
            // The grid's tabulated optical depth is the box's to f32 rounding of the table.
            let rel = (grid_sum - radiance_sum).abs() / radiance_sum.abs().max(f64::MIN_POSITIVE);
            if rel > 1e-4 {
                report.notes.push(format!(
                    "{n} photons: the constant grid's radiance {grid_sum} differs from the box's, {radiance_sum} ({rel:e})"
                ));
            }
            let rays = w.rays.len() as f64;
            let gathered = c.photons_gathered.max(1) as f64;
            let row = BenchRow {
                backend: backend.name().to_string(),
                photons: map.len(),
                build_s,
                rays_per_s: rays / pass_s.wall,
                discs_per_ray: c.photons_gathered as f64 / rays,
                ns_per_disc: pass_s.wall * 1e9 / gathered,
                floor_ns_per_disc: floor_s.wall * 1e9 / gathered,
                cpu_ns_per_disc: pass_s.cpu * 1e9 / gathered,
                floor_cpu_ns_per_disc: floor_s.cpu * 1e9 / gathered,
                candidates_per_disc: c.nodes_visited as f64 / gathered,
                gather_over_floor,
                threads,
                trace_s,
                kdtree_s,
                radii_s,
                mean_radius,
                bytes_per_photon: (map.bytes() + discs.bytes()) as f64 / map.len() as f64,
                radiance_sum,
                grid_ns_per_disc: grid_pass_s.wall * 1e9 / gathered,
                grid_floor_ns_per_disc: grid_floor_s.wall * 1e9 / gathered,
                grid_profile_ns_per_ray: profile_s * 1e9 / rays,
            };
            log(&format!(
                "  {}: build {:.3} s, {:.0} rays/s, {:.1} ns/disc (floor {:.1})",
                row.backend, row.build_s, row.rays_per_s, row.ns_per_disc, row.floor_ns_per_disc
            ));
            count_rows.push(row);
        }
        let first_sum = count_rows.first().map(|r| r.radiance_sum);
        for row in count_rows {
            let first = first_sum.unwrap_or(row.radiance_sum);
            let rel = (row.radiance_sum - first).abs() / first.abs().max(f64::MIN_POSITIVE);
            if rel > 1e-9 {
                report.notes.push(format!(
                    "{n} photons: {} radiance differs from the first backend's by {rel:e}",
                    row.backend
                ));
            }
            report.rows.push(row);
        }
    }
    Ok(report)
}

/// The rows as a plain-text table (the contract's columns, then candidates per disc).
pub fn format_table(report: &BenchReport) -> String {
    let mut s = format!(
        "{:<8} {:>10} {:>9} {:>11} {:>13} {:>11} {:>17} {:>11} {:>7} {:>9} {:>9} {:>12} {:>8} {:>10} {:>10}\n",
        "backend",
        "photons",
        "build_s",
        "rays_per_s",
        "discs_per_ray",
        "ns_per_disc",
        "floor_ns_per_disc",
        "cand/disc",
        "threads",
        "cpu_ns",
        "floor_cpu",
        "gather/floor",
        "grid_ns",
        "grid_floor",
        "profile_ns"
    );
    for r in &report.rows {
        s += &format!(
            "{:<8} {:>10} {:>9.4} {:>11.0} {:>13.1} {:>11.2} {:>17.2} {:>11.2} {:>7} {:>9.2} {:>9.2} {:>12.3} {:>8.2} {:>10.2} {:>10.0}\n",
            r.backend,
            r.photons,
            r.build_s,
            r.rays_per_s,
            r.discs_per_ray,
            r.ns_per_disc,
            r.floor_ns_per_disc,
            r.candidates_per_disc,
            r.threads,
            r.cpu_ns_per_disc,
            r.floor_cpu_ns_per_disc,
            r.gather_over_floor,
            r.grid_ns_per_disc,
            r.grid_floor_ns_per_disc,
            r.grid_profile_ns_per_ray
        );
    }
    for n in &report.notes {
        s += &format!("note: {n}\n");
    }
    s += &format!("embree kernels: {}\n", report.embree_kernels);
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_bench_runs_and_backends_agree() {
        let settings = BenchSettings {
            photons: vec![2000],
            backends: vec![Backend::Bbh, Backend::Embree, Backend::Brute],
            threads: Some(2),
            resolution: 16,
            min_seconds: 0.0,
            ..BenchSettings::default()
        };
        let report = run(&settings, &|_| {}).unwrap();
        assert_eq!(report.rows.len(), 3);
        assert!(report.notes.is_empty(), "{:?}", report.notes);
        for r in &report.rows {
            assert!(r.discs_per_ray > 0.0 && r.ns_per_disc > 0.0 && r.floor_ns_per_disc > 0.0);
            assert!(r.candidates_per_disc >= 1.0);
            // A timing, so only its form is checked here (speed lives in benchmarks).
            assert!(r.gather_over_floor.is_finite() && r.gather_over_floor > 0.0);
            assert!(r.grid_ns_per_disc > 0.0 && r.grid_floor_ns_per_disc > 0.0);
            assert!(r.grid_profile_ns_per_ray > 0.0);
        }
    }

    #[test]
    fn refuses_counts_that_cannot_fit() {
        let settings = BenchSettings {
            photons: vec![usize::MAX / 1024],
            ..BenchSettings::default()
        };
        match check_memory(&settings) {
            Err(BenchError::TooLarge(m)) => assert!(m.contains("bytes per photon"), "{m}"),
            other => panic!("expected a refusal, got {other:?}"),
        }
    }
}
