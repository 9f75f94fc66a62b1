//! The irradiance cache of final gathering (Ward, Rubinstein & Clear 1988, "A Ray Tracing
//! Solution for Diffuse Interreflection"): one final gather of many rays shared by every first
//! diffuse hit near it, instead of a few gather rays per camera sample.
//!
//! A record at the diffuse point `x_i` (normal `n_i`, seen after `c_i` camera events) holds
//! `E_i = (1 / N) sum_j L_i(x_i, w_j)` over `N = integrator.final_gather` cosine-distributed
//! directions (a scrambled Sobol set of the record's own), that is the incident irradiance
//! over `pi`, with `L_i` exactly what a gather ray returns in [`super::photon_path`] (the
//! medium by the camera's volume estimate along it, the surface map where it lands, the depth
//! rules one event later). A first hit `x` with normal `n` after `c` events then takes
//! `L_r = rho E(x)`, `E(x) = sum_i w_i E_i / sum_i w_i` over the records of the same `c`, with
//! Ward's error `eps_i = |x - x_i| / R_i + sqrt(1 - n . n_i)` (`R_i` the harmonic mean distance
//! of the record's gather rays to the surfaces they hit) and the tent weight
//! `w_i = max(0, 1 - eps_i / a)`, `a = integrator.irradiance_cache`: the weight falls to zero
//! at the edge of a record's reach instead of jumping there (Ward's `1 / eps_i`), so no seam
//! shows where a record stops counting. Records "in front of" `x` (Ward's `d_i < 0` test:
//! `(x - x_i) . (n + n_i) < 0`, beyond a tolerance) see another hemisphere and are skipped.
//! Where no record reaches, the hit reads the surface map directly (counted in
//! [`Counters::cache_misses`]): the same paths, estimated the direct way.
//!
//! Determinism (the image is the same for any thread count and any crop): records are placed
//! by a pre-pass over the **whole** image, in phases of halving pixel strides (the coarsest
//! about an eighth of the image, the last every pixel). Phase `s` follows one camera path
//! from the centre of each pixel of its grid (through specular surfaces, from the pixel's own
//! stream) to its first diffuse hit and makes it a record unless the records of the earlier
//! phases already weigh [`COVERED`] there. A phase's points never test one another, so which
//! points become records depends on the pixel grid alone, and each record's gather draws from
//! its own index's streams. Records are dense where `R_i` is small (corners, contact with the
//! block, the walls near the smoke's edge), sparse on open walls.
//!
//! `R_i` is clamped to [`MIN_REACH`, `MAX_REACH`] pixel footprints over `a` (the footprint:
//! the path's length times the angle between neighbouring pixels' rays), so a record reaches
//! at least the next pixel and at most a sixteenth of a 1024-wide image, whatever the
//! geometry.
//!
//! Numerics: a record's sum over its gather rays is f64 (up to 4096 samples of widely varying
//! radiance), its mean and the interpolation are f32 (a weighted mean of a few dozen records).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use glam::DVec3;
use rayon::prelude::*;

use crate::camera::Camera;
use crate::material::{Bsdf, Transport};
use crate::math::{cbrt, Ray, Rgb, Vec3};
use crate::rng::{Domain, Rng};
use crate::sampler::Sampler;
use crate::scene::Scene;
use crate::world::World;

use super::maps::PhotonMaps;
use super::photon_path::{gather_radiance, IrradianceLookup, SurfaceShading, VolumeEstimate};
use super::Counters;

/// Least reach of a record, `a R_i`, in pixel footprints at the record: with the last phase
/// at every pixel, a record covers (weighs [`COVERED`] at) its neighbours.
pub const MIN_REACH: f32 = 2.0;
/// Largest reach of a record, in pixel footprints.
pub const MAX_REACH: f32 = 64.0;
/// The weight of the records already placed at which a pre-pass point gets no record: the
/// tent weight of one record at half its reach.
pub const COVERED: f32 = 0.5;
/// Tolerance of Ward's "in front" test, in record radii.
const IN_FRONT: f32 = 0.01;

/// One cached final gather. Public only so that a maps file's reader can fill an array of
/// them ([`IrradianceCache::from_parts`]).
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct Record {
    p: Vec3,
    /// Unit shading normal on the side the record was seen from.
    n: Vec3,
    /// `R_i`, clamped.
    r: f32,
    /// Camera events before the record's point (its gather rays start after them).
    events: u32,
    /// `(1 / N) sum_j L_i(w_j)`: irradiance over pi.
    e: Rgb,
}

/// The first diffuse hit of a pre-pass camera path.
#[derive(Clone, Copy, Debug)]
struct Site {
    p: Vec3,
    ng: Vec3,
    /// Shading normal on `wo`'s side.
    n: Vec3,
    wo: Vec3,
    events: u32,
    /// The pixel footprint there (world units).
    footprint: f32,
}

/// Final gathers cached at pre-pass points (see the module doc).
#[derive(Debug, Default)]
pub struct IrradianceCache {
    a: f32,
    records: Vec<Record>,
    grid: Grid,
}

impl IrradianceLookup for IrradianceCache {
    fn lookup(&self, p: Vec3, n: Vec3, events: u32) -> Option<Rgb> {
        IrradianceCache::lookup(self, p, n, events)
    }
}

/// The pre-pass stopped because the render was cancelled.
#[derive(Debug)]
pub struct Cancelled;

impl IrradianceCache {
    /// Places and gathers the records for `scene` (its `integrator.final_gather` rays each,
    /// error `integrator.irradiance_cache`), with `volume` along the gather rays. Runs on the
    /// current rayon pool; returns the work done (rays, discs) with the cache.
    pub fn build(
        scene: &Scene,
        world: &World,
        maps: &PhotonMaps,
        volume: &impl VolumeEstimate,
        progress: &(dyn Fn(&str, u64, u64) + Sync),
        cancel: Option<&AtomicBool>,
    ) -> Result<(IrradianceCache, Counters), Cancelled> {
        let i = &scene.integrator;
        let (w, h) = (scene.render.width, scene.render.height);
        let camera = Camera::new(&scene.camera, w, h);
        // A progressive pass tightens the interpolation with its radii, so that the cache's
        // error vanishes with the photon estimate's bias.
        let a = i.irradiance_cache * i.pass_scale;
        let job = Job {
            world,
            maps,
            volume,
            shading: SurfaceShading::of(i),
            rays: i.final_gather.max(1),
            a,
            max_depth: scene.render.max_depth,
            seed: scene.render.seed,
            glow: !maps.volume.is_empty(),
        };
        let mut cache = IrradianceCache {
            a,
            ..Default::default()
        };
        let mut total = Counters::default();
        let cancelled = || cancel.is_some_and(|f| f.load(Ordering::Relaxed));
        let mut stride = coarsest_stride(w, h);
        let mut first = true;
        loop {
            // Row by row, so that no list of the phase's pixels is made (a quarter of a huge
            // image's at stride 1); rayon's collect keeps the rows' order.
            let rows: Vec<u32> = (0..h).step_by(stride as usize).collect();
            let (cache_ref, camera, job) = (&cache, &camera, &job);
            let sites: Vec<Site> = rows
                .par_iter()
                .flat_map_iter(|&j| {
                    (0..w)
                        .step_by(stride as usize)
                        .filter(move |&i| first || i % (2 * stride) != 0 || j % (2 * stride) != 0)
                        .filter_map(move |i| first_diffuse_hit(world, camera, i, j, w, job))
                        .filter(|s| !cache_ref.covers(s.p, s.n, s.events))
                })
                .collect();
            let base = cache.records.len() as u64;
            let done = AtomicU64::new(0);
            let gathered: Vec<Option<(Record, Counters)>> = sites
                .par_iter()
                .enumerate()
                .map(|(k, site)| {
                    if cancelled() {
                        return None;
                    }
                    let r = job.record(site, base + k as u64);
                    let d = done.fetch_add(1, Ordering::Relaxed) + 1;
                    progress("irradiance cache", d, sites.len() as u64);
                    Some(r)
                })
                .collect();
            if cancelled() {
                return Err(Cancelled);
            }
            for (r, c) in gathered.into_iter().flatten() {
                cache.records.push(r);
                total += c;
            }
            cache.grid = Grid::new(&cache.records, cache.a);
            if stride == 1 {
                break;
            }
            stride /= 2;
            first = false;
        }
        Ok((cache, total))
    }

    /// The cache's error bound `a` and its records, for a maps file.
    pub fn parts(&self) -> (f32, &[Record]) {
        (self.a, &self.records)
    }

    /// The cache of [`parts`](Self::parts): the lookup grid is rebuilt from the records (it is
    /// a function of them). `Err` when `a` or a record's radius is not a positive finite
    /// number, which the grid's cell size needs.
    pub fn from_parts(a: f32, records: Vec<Record>) -> Result<IrradianceCache, String> {
        if !(a > 0.0 && a.is_finite())
            || records
                .iter()
                .any(|r| !(r.r > 0.0 && r.r.is_finite() && r.p.is_finite()))
        {
            return Err(format!(
                "an irradiance cache of error {a} with an invalid record"
            ));
        }
        let grid = Grid::new(&records, a);
        Ok(IrradianceCache { a, records, grid })
    }

    /// Number of records.
    pub fn len(&self) -> usize {
        self.records.len()
    }

    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }

    /// `E(x)` at the diffuse point `p` with unit normal `n` (on the side it is seen from)
    /// after `events` camera events: the records' weighted mean (module doc), `None` where no
    /// record of the same depth reaches.
    pub fn lookup(&self, p: Vec3, n: Vec3, events: u32) -> Option<Rgb> {
        let (sum_w, sum_e) = self.weighted(p, n, events);
        (sum_w > 0.0).then(|| sum_e / sum_w)
    }

    /// `(sum_i w_i, sum_i w_i E_i)` over the records of depth `events` at `(p, n)`.
    fn weighted(&self, p: Vec3, n: Vec3, events: u32) -> (f32, Rgb) {
        let (mut sum_w, mut sum_e) = (0.0f32, Rgb::ZERO);
        for &k in self.grid.at(p) {
            let r = &self.records[k as usize];
            if r.events == events {
                let w = tent(r, p, n, self.a);
                sum_w += w;
                sum_e += r.e * w;
            }
        }
        (sum_w, sum_e)
    }

    /// Whether the records of depth `events` already weigh [`COVERED`] at `(p, n)`.
    ///
    /// Tried and dropped: also giving a point its own record where the records over it
    /// disagree by more than `a` (their spread over their mean). On the smoky box at 128x128
    /// it made 2.4x the records for the same error (1.01e-3 against 1.00e-3): the records'
    /// own gather noise passes for disagreement. What the ceiling beside the light needed
    /// was the light-distance bound on `R_i` (module doc).
    fn covers(&self, p: Vec3, n: Vec3, events: u32) -> bool {
        self.weighted(p, n, events).0 >= COVERED
    }
}

/// The tent weight `max(0, 1 - eps_i / a)` of record `r` at `(p, n)`, 0 for a record in front.
#[inline]
fn tent(r: &Record, p: Vec3, n: Vec3, a: f32) -> f32 {
    let cos = n.dot(r.n);
    if cos <= 0.0 {
        return 0.0;
    }
    let d = p - r.p;
    if d.dot(n + r.n) < -IN_FRONT * r.r {
        return 0.0;
    }
    let eps = d.length() / r.r + (1.0 - cos).max(0.0).sqrt();
    (1.0 - eps / a).max(0.0)
}

/// The first phase's stride: the largest power of two at most an eighth of the image's
/// longer side (1 for images up to 15 pixels).
fn coarsest_stride(w: u32, h: u32) -> u32 {
    let s = (w.max(h) / 8).max(1);
    1 << (31 - s.leading_zeros())
}

/// What every record of one cache needs.
struct Job<'a, V> {
    world: &'a World,
    maps: &'a PhotonMaps,
    volume: &'a V,
    shading: SurfaceShading<'static>,
    rays: u32,
    a: f32,
    max_depth: u32,
    seed: u64,
    /// Whether a scattering medium glows around the lights (see [`MIN_REACH`]'s module doc).
    glow: bool,
}

impl<V: VolumeEstimate> Job<'_, V> {
    /// The record at `site`: its gather, `R_i` and reach (module doc), from the streams of
    /// record `index`.
    /// The distance from `p` to the nearest light.
    fn light_distance(&self, p: Vec3) -> f32 {
        let lights = self.world.lights.iter();
        lights.map(|l| l.distance(p)).fold(f32::INFINITY, f32::min)
    }

    fn record(&self, site: &Site, index: u64) -> (Record, Counters) {
        let world = self.world;
        let unit = Bsdf::Diffuse {
            reflectance: Rgb::ONE,
        };
        let mut c = Counters::default();
        let (mut sum, mut inverse_distance) = (DVec3::ZERO, 0.0f64);
        for j in 0..self.rays {
            let mut s = Sampler::pixel(self.seed, Domain::CacheGather, index, j, self.rays);
            let (u0, u1) = s.next_2d();
            let Some(b) = unit.sample(site.wo, site.n, (u0, u1, 0.0), Transport::Radiance) else {
                continue;
            };
            // A shading normal tilted past the surface: that direction leaves below it.
            if b.wi.dot(site.ng) * site.wo.dot(site.ng) <= 0.0 {
                continue;
            }
            let ray = Ray::new(world.offset(site.p, site.ng, b.wi), b.wi);
            c.rays += 1;
            if let Some(hit) = world.intersect(&ray, f32::INFINITY) {
                inverse_distance += 1.0 / (hit.t as f64).max(1e-9);
            }
            c.gather_rays += 1;
            let li = gather_radiance(
                world,
                self.maps,
                self.volume,
                ray,
                site.events,
                self.max_depth,
                self.shading,
                &mut s,
                &mut c,
            );
            sum += li.as_dvec3();
        }
        let harmonic = self.rays as f64 / inverse_distance;
        let (lo, hi) = (
            MIN_REACH * site.footprint / self.a,
            MAX_REACH * site.footprint / self.a,
        );
        let mut r = harmonic as f32;
        if self.glow {
            r = r.min(self.light_distance(site.p));
        }
        let r = r.min(hi).max(lo);
        let record = Record {
            p: site.p,
            n: site.n,
            r,
            events: site.events,
            e: (sum / self.rays as f64).as_vec3(),
        };
        (record, c)
    }
}

/// The first diffuse hit of the camera path through the centre of pixel `(i, j)` that a
/// gather there could use (fewer than `max_depth` events before it), following specular
/// surfaces as camera paths do, from the pixel's pre-pass stream.
fn first_diffuse_hit<V>(
    world: &World,
    camera: &Camera,
    i: u32,
    j: u32,
    w: u32,
    job: &Job<'_, V>,
) -> Option<Site> {
    let pixel = j as u64 * w as u64 + i as u64;
    let mut sampler = Sampler::independent(Rng::new(job.seed, Domain::CachePass, pixel));
    let (x, y) = (i as f32 + 0.5, j as f32 + 0.5);
    let mut ray = camera.ray(x, y);
    let angle = (camera.ray(x + 1.0, y).dir - ray.dir).length();
    let (mut travelled, mut events) = (0.0f32, 0u32);
    loop {
        let hit = world.intersect(&ray, f32::INFINITY)?;
        travelled += hit.t;
        events += 1;
        if events >= job.max_depth {
            return None;
        }
        let bsdf = world.bsdf(&hit);
        let wo = -ray.dir;
        if matches!(bsdf, Bsdf::Diffuse { .. }) {
            let n = if wo.dot(hit.ns) < 0.0 {
                -hit.ns
            } else {
                hit.ns
            };
            let footprint = travelled * angle;
            return (footprint > 0.0 && footprint.is_finite()).then_some(Site {
                p: hit.p,
                ng: hit.ng,
                n,
                wo,
                events,
                footprint,
            });
        }
        // Camera paths go on from a plastic by its coating alone (its base is read there).
        let rest = bsdf.split().1?;
        let s = rest.sample(wo, hit.ns, sampler.next_3d(), Transport::Radiance)?;
        if !hit.sides_agree(s.wi) {
            return None;
        }
        ray = Ray::new(world.offset(hit.p, hit.ng, s.wi), s.wi);
    }
}

/// Most cells of the lookup grid.
const MAX_CELLS: usize = 1 << 21;

/// A uniform grid over the records' reaches: cell `c` lists, in record order, every record
/// whose reach (`a R_i` around `x_i`) overlaps it.
#[derive(Debug, Default)]
struct Grid {
    min: Vec3,
    inv_cell: f32,
    dims: [usize; 3],
    /// `items[starts[c]..starts[c + 1]]` are cell `c`'s records.
    starts: Vec<u32>,
    items: Vec<u32>,
}

impl Grid {
    fn new(records: &[Record], a: f32) -> Grid {
        if records.is_empty() {
            return Grid::default();
        }
        let reach = |r: &Record| a * r.r;
        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for r in records {
            lo = lo.min(r.p - reach(r));
            hi = hi.max(r.p + reach(r));
        }
        let mut reaches: Vec<f32> = records.iter().map(reach).collect();
        reaches.sort_by(f32::total_cmp);
        let (median, largest) = (reaches[reaches.len() / 2], reaches[reaches.len() - 1]);
        let extent = (hi - lo).max_element();
        // Cells of about a typical reach, but no record in more than ~9^3 of them.
        let mut cell = median
            .max(largest / 4.0)
            .max(extent / 256.0)
            .max(f32::MIN_POSITIVE);
        let count = |cell: f32| ((hi - lo) / cell).ceil().max(Vec3::ONE);
        let n = count(cell);
        let cells = n.x as f64 * n.y as f64 * n.z as f64;
        if cells > MAX_CELLS as f64 {
            cell *= cbrt(cells / MAX_CELLS as f64) as f32 * 1.01;
        }
        let n = count(cell);
        let dims = [n.x as usize, n.y as usize, n.z as usize];
        let mut grid = Grid {
            min: lo,
            inv_cell: 1.0 / cell,
            dims,
            starts: vec![0; dims[0] * dims[1] * dims[2] + 1],
            items: Vec::new(),
        };
        let span = |g: &Grid, r: &Record| (g.coords(r.p - reach(r)), g.coords(r.p + reach(r)));
        for r in records {
            let (a, b) = span(&grid, r);
            grid.each_cell(a, b, |g, c| g.starts[c + 1] += 1);
        }
        for c in 1..grid.starts.len() {
            grid.starts[c] += grid.starts[c - 1];
        }
        let mut next = grid.starts.clone();
        grid.items = vec![0; *grid.starts.last().unwrap_or(&0) as usize];
        for (k, r) in records.iter().enumerate() {
            let (a, b) = span(&grid, r);
            grid.each_cell(a, b, |g, c| {
                g.items[next[c] as usize] = k as u32;
                next[c] += 1;
            });
        }
        grid
    }

    /// The cell coordinates of `p`, clamped to the grid.
    fn coords(&self, p: Vec3) -> [usize; 3] {
        let q = (p - self.min) * self.inv_cell;
        let f = |x: f32, n: usize| (x.max(0.0) as usize).min(n - 1);
        [
            f(q.x, self.dims[0]),
            f(q.y, self.dims[1]),
            f(q.z, self.dims[2]),
        ]
    }

    fn each_cell(&mut self, a: [usize; 3], b: [usize; 3], mut f: impl FnMut(&mut Grid, usize)) {
        for z in a[2]..=b[2] {
            for y in a[1]..=b[1] {
                for x in a[0]..=b[0] {
                    let c = (z * self.dims[1] + y) * self.dims[0] + x;
                    f(self, c);
                }
            }
        }
    }

    /// The records whose reach may hold `p` (none outside the grid).
    fn at(&self, p: Vec3) -> &[u32] {
        if self.starts.is_empty() {
            return &[];
        }
        let q = (p - self.min) * self.inv_cell;
        let inside = |x: f32, n: usize| x >= 0.0 && x < n as f32;
        if !(inside(q.x, self.dims[0]) && inside(q.y, self.dims[1]) && inside(q.z, self.dims[2])) {
            return &[];
        }
        let [x, y, z] = self.coords(p);
        let c = (z * self.dims[1] + y) * self.dims[0] + x;
        &self.items[self.starts[c] as usize..self.starts[c + 1] as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::powf;
    use crate::rng::Rng;

    fn record(p: Vec3, n: Vec3, r: f32, e: f32) -> Record {
        Record {
            p,
            n,
            r,
            events: 1,
            e: Rgb::splat(e),
        }
    }

    /// The grid hands every record whose weight can be positive at a point (and the lookup's
    /// weighted mean over them is the brute-force one), for records of radii 0.01-1 spread
    /// over a box, at points inside and around it.
    #[test]
    fn the_grid_finds_every_record_that_reaches_a_point() {
        let mut rng = Rng::new(7, Domain::Test, 0);
        let mut u = || rng.next_f32();
        let a = 0.3;
        let records: Vec<Record> = (0..500)
            .map(|k| {
                let p = Vec3::new(u(), u(), u()) * 2.0 - 1.0;
                let r = 0.01 * powf(100f32, u());
                record(p, Vec3::Y, r, k as f32)
            })
            .collect();
        let cache = IrradianceCache {
            a,
            grid: Grid::new(&records, a),
            records,
        };
        let (mut hits, mut misses) = (0, 0);
        for _ in 0..4000 {
            let p = Vec3::new(u(), u(), u()) * 2.6 - 1.3;
            let listed = cache.grid.at(p);
            let (mut w, mut e) = (0.0f32, 0.0f32);
            for (k, r) in cache.records.iter().enumerate() {
                let t = tent(r, p, Vec3::Y, a);
                if t > 0.0 {
                    assert!(listed.contains(&(k as u32)), "record {k} reaches {p}");
                    w += t;
                    e += t * r.e.x;
                }
            }
            match cache.lookup(p, Vec3::Y, 1) {
                Some(got) => {
                    hits += 1;
                    assert!((got.x - e / w).abs() <= 1e-3 * (e / w).abs().max(1.0));
                }
                None => {
                    misses += 1;
                    assert_eq!(w, 0.0);
                }
            }
        }
        assert!(hits > 100 && misses > 100, "{hits} hits, {misses} misses");
    }

    /// The tent weight is 1 at the record, falls linearly with distance to 0 at `a R`, with
    /// the normal's deviation as Ward's error, and is 0 for records in front of the point or
    /// facing away.
    #[test]
    fn the_tent_weight_follows_wards_error() {
        let (a, r) = (0.25, 2.0);
        let rec = record(Vec3::ZERO, Vec3::Y, r, 1.0);
        let w = |p: Vec3, n: Vec3| tent(&rec, p, n, a);
        assert_eq!(w(Vec3::ZERO, Vec3::Y), 1.0);
        assert!((w(Vec3::new(0.25, 0.0, 0.0), Vec3::Y) - 0.5).abs() < 1e-6);
        assert_eq!(w(Vec3::new(0.5, 0.0, 0.0), Vec3::Y), 0.0);
        // sqrt(1 - cos) = a / 2: half the weight.
        let cos: f32 = 1.0 - (a / 2.0) * (a / 2.0);
        let n = Vec3::new((1.0 - cos * cos).sqrt(), cos, 0.0);
        assert!((w(Vec3::ZERO, n) - 0.5).abs() < 1e-5);
        assert_eq!(w(Vec3::ZERO, -Vec3::Y), 0.0);
        // A record above the point's surface (the point lies behind it, d . n < 0).
        assert_eq!(w(Vec3::new(0.0, -0.1, 0.0), Vec3::Y), 0.0);
        assert!(w(Vec3::new(0.0, 0.1, 0.0), Vec3::Y) > 0.0);
    }

    #[test]
    fn the_coarsest_stride_is_a_power_of_two_near_an_eighth() {
        assert_eq!(coarsest_stride(1, 1), 1);
        assert_eq!(coarsest_stride(16, 9), 2);
        assert_eq!(coarsest_stride(128, 128), 16);
        assert_eq!(coarsest_stride(1000, 20), 64);
        assert_eq!(coarsest_stride(1024, 576), 128);
    }
}
