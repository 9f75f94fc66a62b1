//! The photon-map stages of a render: trace the maps, build their kD-trees, assign radii and
//! build the photon-disc hierarchy of the chosen backend. Plain data in, plain data out.

use std::sync::atomic::AtomicBool;
use std::time::Instant;

use crate::embree::{Device, DiscScene, EmbreeError};
use crate::math::{Aabb, Ray, Vec3};
use crate::memory::{try_collect, try_filled, AllocError};
use crate::photon::bbh::{Bbh, BlockVisitor, Visit};
use crate::photon::disc::{disc_hit, project_lanes, DiscHit, Gathered};
use crate::photon::map::PhotonMap;
use crate::photon::occupancy::{Occupancy, Reach};
use crate::photon::radius::adaptive_radii_cancellable;
use crate::photon::trace::{trace_photons_cancellable, MapKind, TraceSettings};
use crate::plan::Plan;
use crate::scene::{Backend, EstimatorKind, RadiusRule, Scene};
use crate::stats::{MapStats, Stats};
use crate::world::World;
use wide::{f32x4, i32x4};

/// Smallest photon radius, relative to the scene's extent: coincident photons get this
/// instead of zero so every density stays finite.
pub const MIN_RADIUS_RELATIVE: f32 = 1e-6;

/// The photon-disc index a beam gather traverses.
pub enum DiscIndex {
    /// Pure-Rust bounding-box hierarchy on the kD-tree's nodes.
    Bbh(Bbh),
    /// Embree BVH over user-geometry discs (one primitive per photon, id = tree slot).
    Embree(DiscScene),
    /// Every photon tested: the oracle.
    Brute,
}

/// Why a photon stage stopped.
#[derive(Debug, thiserror::Error)]
pub enum PhotonError {
    #[error("Embree: {0}")]
    Embree(#[from] EmbreeError),
    /// A photon array, tree or hierarchy that does not fit in memory.
    #[error("out of memory: {0}")]
    OutOfMemory(#[from] AllocError),
    /// The cancel flag was set.
    #[error("cancelled")]
    Cancelled,
}

/// Photon discs: the volume map's positions with a radius each, and an index to find the
/// ones a ray crosses.
pub struct PhotonDiscs {
    pub radii: Vec<f32>,
    pub radii2: Vec<f32>,
    pub index: DiscIndex,
}

/// `r * r` in f32 per photon: the squared radii every disc test reads (the BBH squares its
/// copies the same way, so both give the same bits).
fn squared(radii: &[f32]) -> Result<Vec<f32>, AllocError> {
    try_collect(radii.iter().map(|r| r * r), "the photon radii squared")
}

/// A segment's ray and bounds splat over four lanes, once per gather: the disc tests' inputs.
#[derive(Clone, Copy, Debug)]
struct SegmentLanes {
    o: [f32x4; 3],
    w: [f32x4; 3],
    range: [f32x4; 2],
}

impl SegmentLanes {
    fn new(ray: &Ray, tmin: f32, tmax: f32) -> SegmentLanes {
        let (o, w) = (ray.origin, ray.dir);
        SegmentLanes {
            o: [o.x, o.y, o.z].map(f32x4::splat),
            w: [w.x, w.y, w.z].map(f32x4::splat),
            range: [tmin, tmax].map(f32x4::splat),
        }
    }

    /// [`disc_hit`] on four discs (`[x, y, z, r^2]`, four lanes each) of the photons `slots`
    /// (their bits as f32 lanes), into `out[0..4]` without a branch per disc: every lane is
    /// written and the write position advances only past gathered ones (stream compaction),
    /// so the gathered discs end up first, in lane order. Returns their number. The lanes
    /// `[slot, t, d2, 0]` are transposed into four 16-byte rows, each stored whole at the next
    /// record: its fourth word spills into the record after, so `out` holds five. (A branch
    /// per gathered disc mispredicted about once per leaf, measured.)
    #[inline(always)]
    fn hit_quad_into(&self, disc: [f32x4; 4], slots: f32x4, out: &mut [Gathered]) -> usize {
        let (t, d2, hit) = disc_lanes(disc, self.o, self.w, self.range);
        let mask = hit.move_mask() as u32;
        let rows = f32x4::transpose([slots, t, d2, f32x4::ZERO]);
        let words: &mut [f32] = bytemuck::cast_slice_mut(&mut out[..QUAD_OUT]);
        let mut n = 0usize;
        for (j, r) in rows.iter().enumerate() {
            words[3 * n..3 * n + 4].copy_from_slice(r.as_array_ref());
            n += ((mask >> j) & 1) as usize;
        }
        n
    }
}

/// Records a four-lane test may touch: four, the last row spilling one word into a fifth.
const QUAD_OUT: usize = 5;

/// The beam gather's [`BlockVisitor`]: tests every visited disc and appends the gathered ones
/// to `hits`.
struct BlockGather<'a> {
    seg: SegmentLanes,
    hits: &'a mut Hits,
}

impl BlockVisitor for BlockGather<'_> {
    #[inline(always)]
    fn visit(&mut self, v: Visit<'_>) {
        let seg = &self.seg;
        match v {
            Visit::Own(own) => {
                let out = self.hits.spare(QUAD_OUT);
                let disc = [own.x, own.y, own.z, own.r2].map(f32x4::new);
                let slots = f32x4::new(own.slots.map(f32::from_bits));
                self.hits.len += seg.hit_quad_into(disc, slots, out);
            }
            Visit::Quads { refs, quads } => {
                // Each quad writes its four lanes from the first free record on, five at most.
                let out = self.hits.spare(4 * refs.len() + QUAD_OUT - 4);
                let mut n = 0;
                for r in refs {
                    let disc = quads[r.quad as usize].lanes.map(f32x4::new);
                    let slots = i32x4::splat(r.slot as i32) + i32x4::new([0, 1, 2, 3]);
                    n += seg.hit_quad_into(disc, bytemuck::cast(slots), &mut out[n..]);
                }
                self.hits.len += n;
            }
        }
    }
}

/// [`disc_hit`] lane by lane over four discs: `[x, y, z, r^2]` of the discs, the ray's
/// origin and unit direction, and `[tmin, tmax]`, each splat over the lanes. Returns `t`,
/// `d2` (from [`project_lanes`], which rounds as `disc_hit` does) and the mask of gathered
/// lanes.
#[inline(always)]
fn disc_lanes(
    disc: [f32x4; 4],
    o: [f32x4; 3],
    w: [f32x4; 3],
    range: [f32x4; 2],
) -> (f32x4, f32x4, f32x4) {
    use wide::{CmpGt, CmpLt};
    let [x, y, z, r2] = disc;
    let (t, d2) = project_lanes([x, y, z], o, w);
    let hit = t.cmp_gt(range[0]) & t.cmp_lt(range[1]) & d2.cmp_lt(r2);
    (t, d2, hit)
}

/// The gathered discs of a gather, in gather order, with room to spare: the branch-free
/// writers fill up to a batch of quads' worth of entries past the last hit, so the storage
/// beyond [`len`](Self::len) is scratch, kept initialised and reused across
/// [`clear`](Self::clear)s (re-filling it per segment cost more than the disc tests,
/// measured). 256 entries to start with, doubled when a gather needs more; a plain `Vec`, not
/// a `SmallVec`, whose every access tested which storage it was in (callgrind). The beam
/// estimate keeps one per thread across rays (see
/// [`crate::estimate::beam::Beam::gather_segment`]).
#[derive(Clone, Debug)]
pub struct Hits {
    slots: Vec<Gathered>,
    len: usize,
}

const NO_HIT: Gathered = Gathered {
    slot: 0,
    t: 0.0,
    d2: 0.0,
};

impl Default for Hits {
    fn default() -> Hits {
        Hits::new()
    }
}

impl Hits {
    /// An empty buffer.
    pub fn new() -> Hits {
        Hits {
            slots: vec![NO_HIT; 256],
            len: 0,
        }
    }

    /// The hits gathered since the last `clear`.
    pub fn as_slice(&self) -> &[Gathered] {
        &self.slots[..self.len]
    }

    /// Number of hits.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there is no hit.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Forgets the hits, keeps the storage.
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Appends one hit.
    pub fn push(&mut self, hit: Gathered) {
        self.spare(1)[0] = hit;
        self.len += 1;
    }

    /// The `k` scratch entries from `len` on, grown if need be.
    #[inline(always)]
    fn spare(&mut self, k: usize) -> &mut [Gathered] {
        if self.slots.len() < self.len + k {
            self.grow(k);
        }
        &mut self.slots[self.len..self.len + k]
    }

    #[cold]
    fn grow(&mut self, k: usize) {
        let n = (2 * self.slots.len()).max(self.len + k);
        self.slots.resize(n, NO_HIT);
    }
}

/// How [`PhotonDiscs`] are made: fixed radius (`radius > 0`) or the adaptive one from the k-th
/// nearest neighbour, the scene's extent (the scale of the minimum and fallback radii), and
/// the backend whose index is built.
#[derive(Clone, Copy, Debug)]
pub struct DiscSettings {
    pub radius: f32,
    pub rule: RadiusRule,
    pub k: usize,
    pub extent: f32,
    pub backend: Backend,
    /// Every radius's factor (`integrator.pass_scale`: a progressive pass's, else 1).
    pub scale: f32,
}

/// Everything the photon-map estimators read.
pub struct PhotonMaps {
    pub volume: PhotonMap,
    pub surface: PhotonMap,
    /// Built for the beam estimator only.
    pub discs: Option<PhotonDiscs>,
    /// Bounds of the volume photons grown by their largest radius (empty when none).
    pub volume_bounds: Aabb,
    /// Where the volume photons are, for the conventional estimator's march (built for it
    /// only).
    pub occupancy: Option<Occupancy>,
}

impl PhotonDiscs {
    /// Builds the radii (fixed when `radius > 0`, else adaptive from the k-th nearest
    /// neighbour) and the index of `backend` over `map`.
    pub fn build(
        map: &PhotonMap,
        radius: f32,
        k: usize,
        extent: f32,
        backend: Backend,
        device: &Device,
        stats: Option<&mut Stats>,
    ) -> Result<PhotonDiscs, PhotonError> {
        let settings = DiscSettings {
            radius,
            rule: RadiusRule::Knn,
            k,
            extent,
            backend,
            scale: 1.0,
        };
        let discs = Self::build_cancellable(map, &settings, device, stats, &|_, _| {}, None)?;
        Ok(discs.expect("no cancel flag, so never cancelled"))
    }

    /// [`build`](Self::build) with `progress(done, total)` over the radius pass (photons) and
    /// `Ok(None)` once `cancel` is set.
    pub fn build_cancellable(
        map: &PhotonMap,
        settings: &DiscSettings,
        device: &Device,
        stats: Option<&mut Stats>,
        progress: &(dyn Fn(u64, u64) + Sync),
        cancel: Option<&AtomicBool>,
    ) -> Result<Option<PhotonDiscs>, PhotonError> {
        let DiscSettings {
            radius,
            rule,
            k,
            extent,
            backend,
            scale,
        } = *settings;
        let t = Instant::now();
        let radii = if radius > 0.0 {
            try_filled(map.len(), radius * scale, "the photon radii")?
        } else {
            let (min, fallback) = (MIN_RADIUS_RELATIVE * extent, 0.1 * extent);
            match adaptive_radii_cancellable(&map.tree, rule, k, min, fallback, progress, cancel)? {
                // Scaled after the rule (its floor too): a pass's discs are the first pass's
                // discs shrunk about their photons, whatever the rule.
                Some(mut r) if scale != 1.0 => {
                    r.iter_mut().for_each(|x| *x *= scale);
                    r
                }
                Some(r) => r,
                None => return Ok(None),
            }
        };
        let radii_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let discs = PhotonDiscs::from_radii(map, radii, backend, device)?;
        if let Some(s) = stats {
            s.record_seconds("radii", radii_s);
            s.record_seconds("hierarchy", t.elapsed().as_secs_f64());
        }
        Ok(Some(discs))
    }

    /// Builds the index of `backend` over `map` with the given radii (tree order): the
    /// hierarchy stage alone, which the benchmark times per backend.
    pub fn from_radii(
        map: &PhotonMap,
        radii: Vec<f32>,
        backend: Backend,
        device: &Device,
    ) -> Result<PhotonDiscs, PhotonError> {
        let radii2 = squared(&radii)?;
        let index = match backend {
            Backend::Bbh => DiscIndex::Bbh(Bbh::try_build(&map.tree, &radii)?),
            Backend::Embree => {
                let mut cloud = Aabb::EMPTY;
                for &p in map.positions() {
                    cloud.grow_point(p);
                }
                let extent = if cloud.is_empty() {
                    0.0
                } else {
                    cloud.diagonal().max_element()
                };
                let bounds: Vec<Aabb> = try_collect(
                    map.positions().iter().zip(&radii).map(|(&p, &r)| {
                        // Embree's f32 box tests round at the scale of the coordinates: far
                        // from the origin a photon's box can be smaller than that rounding, so
                        // pad by a few ulps of |p| and of the photon cloud (where rays run); the exact
                        // disc test runs afterwards.
                        let pad = r + 8.0 * f32::EPSILON * (p.abs().max_element() + extent);
                        Aabb::new(p - Vec3::splat(pad), p + Vec3::splat(pad))
                    }),
                    "the photon discs' bounds for Embree",
                )?;
                DiscIndex::Embree(DiscScene::new(device, &bounds)?)
            }
            Backend::Brute => DiscIndex::Brute,
        };
        Ok(PhotonDiscs {
            radii,
            radii2,
            index,
        })
    }

    /// The discs of a maps file: `radii` with the hierarchy it held (`bbh`, for the BBH
    /// backend), or the index of `backend` built here (Embree's BVH cannot be saved).
    pub fn with_index(
        map: &PhotonMap,
        radii: Vec<f32>,
        bbh: Option<Bbh>,
        backend: Backend,
        device: &Device,
    ) -> Result<PhotonDiscs, PhotonError> {
        match (backend, bbh) {
            (Backend::Bbh, Some(b)) => Ok(PhotonDiscs {
                radii2: squared(&radii)?,
                radii,
                index: DiscIndex::Bbh(b),
            }),
            (backend, _) => PhotonDiscs::from_radii(map, radii, backend, device),
        }
    }

    /// Memory held by the radii and the index, in bytes (Embree: the bounds it reads; the
    /// BVH Embree allocates itself is not counted).
    pub fn bytes(&self) -> u64 {
        let index = match &self.index {
            DiscIndex::Bbh(b) => b.bytes(),
            DiscIndex::Embree(s) => (s.len() * std::mem::size_of::<Aabb>()) as u64,
            DiscIndex::Brute => 0,
        };
        (self.radii.len() + self.radii2.len()) as u64 * 4 + index
    }

    /// Appends to `hits` every photon disc the segment `[tmin, tmax]` of `ray` (unit
    /// direction) gathers, as [`gather`](Self::gather) does (which runs this for the BBH);
    /// returns the nodes visited. The BBH path writes without a branch per disc (see
    /// `SegmentLanes::hit_quad_into`).
    pub fn gather_into(
        &self,
        map: &PhotonMap,
        ray: &Ray,
        tmin: f32,
        tmax: f32,
        hits: &mut Hits,
    ) -> u64 {
        let DiscIndex::Bbh(b) = &self.index else {
            return self.gather(map, ray, tmin, tmax, |slot, hit| {
                hits.push(Gathered::new(slot, hit))
            });
        };
        let mut gather = BlockGather {
            seg: SegmentLanes::new(ray, tmin, tmax),
            hits,
        };
        b.visit_segment_blocks(ray, tmin, tmax, &mut gather)
    }

    /// Calls `f(slot, hit)` once for every photon disc the segment `[tmin, tmax]` of `ray`
    /// (unit direction) gathers; returns the nodes (BBH), callbacks (Embree) or photons
    /// (brute force) visited.
    pub fn gather(
        &self,
        map: &PhotonMap,
        ray: &Ray,
        tmin: f32,
        tmax: f32,
        mut f: impl FnMut(u32, DiscHit),
    ) -> u64 {
        if let DiscIndex::Bbh(_) = &self.index {
            // The BBH has one traversal, the renderer's.
            let mut hits = Hits::new();
            let visited = self.gather_into(map, ray, tmin, tmax, &mut hits);
            for &g in hits.as_slice() {
                f(g.slot, g.hit());
            }
            return visited;
        }
        let (positions, radii2) = (map.positions(), &self.radii2);
        let (o, w) = (ray.origin, ray.dir);
        let mut test = |slot: u32| {
            let i = slot as usize;
            if let Some(h) = disc_hit(o, w, tmin, tmax, positions[i], radii2[i]) {
                f(slot, h);
            }
        };
        match &self.index {
            DiscIndex::Bbh(_) => unreachable!("handled above"),
            DiscIndex::Embree(scene) => match scene.visit(ray, tmin, tmax, &mut test) {
                Ok(s) => s.callbacks,
                // A segment Embree would refuse (non-finite or astronomically far) gathers
                // nothing, exactly as the open-interval rule does for degenerate segments.
                Err(_) => 0,
            },
            DiscIndex::Brute => {
                for slot in 0..positions.len() as u32 {
                    test(slot);
                }
                positions.len() as u64
            }
        }
    }
}

impl PhotonMaps {
    /// Runs the planned photon stages for `scene`, recording their times and counts.
    pub fn build(
        scene: &Scene,
        world: &World,
        plan: &Plan,
        device: &Device,
        stats: &mut Stats,
        progress: &(dyn Fn(&str, u64, u64) + Sync),
        cancel: Option<&AtomicBool>,
    ) -> Result<PhotonMaps, PhotonError> {
        let extent = world.bounds.diagonal().max_element().max(f32::MIN_POSITIVE);
        let trace = |kind: MapKind, target: usize, name: &'static str| {
            let settings = TraceSettings {
                kind,
                target,
                max_depth: scene.render.max_depth,
                seed: scene.render.seed,
                // Enough for any scene that stores photons at all; one that stores almost
                // none ends with a small map instead of tracing forever.
                max_paths: (target as u64).saturating_mul(1000).max(1 << 20),
                sequence: scene.integrator.photon_sampler,
            };
            trace_photons_cancellable(
                world,
                &settings,
                &|done, total| progress(name, done, total),
                cancel,
            )?
            .ok_or(PhotonError::Cancelled)
        };
        let t = Instant::now();
        let volume_trace = if plan.volume_photons > 0 {
            trace(MapKind::Volume, plan.volume_photons, "volume photons")?
        } else {
            Default::default()
        };
        let surface_trace = if plan.surface_photons > 0 {
            trace(MapKind::Surface, plan.surface_photons, "surface photons")?
        } else {
            Default::default()
        };
        stats.record_seconds("photon_trace", t.elapsed().as_secs_f64());

        let t = Instant::now();
        let volume = PhotonMap::try_build(&volume_trace.photons, volume_trace.paths_emitted)?;
        let surface = PhotonMap::try_build(&surface_trace.photons, surface_trace.paths_emitted)?;
        drop((volume_trace, surface_trace));
        stats.record_seconds("kdtree", t.elapsed().as_secs_f64());
        record_map(stats, plan, "volume", &volume);
        record_map(stats, plan, "surface", &surface);

        let discs = if plan.runs("hierarchy") && !volume.is_empty() {
            let settings = DiscSettings {
                radius: scene.integrator.radius,
                rule: scene.integrator.radius_rule,
                k: scene.integrator.k,
                extent,
                backend: scene.integrator.backend,
                scale: scene.integrator.pass_scale,
            };
            let d = PhotonDiscs::build_cancellable(
                &volume,
                &settings,
                device,
                Some(stats),
                &|done, total| progress("photon discs", done, total),
                cancel,
            )?
            .ok_or(PhotonError::Cancelled)?;
            progress("photon discs", volume.len() as u64, volume.len() as u64);
            Some(d)
        } else {
            None
        };
        Ok(PhotonMaps::complete(scene, volume, surface, discs))
    }

    /// The maps of `volume` and `surface` with `discs` (the beam estimator's, or none), and
    /// what follows from them: the volume photons' bounds and, for the conventional estimator,
    /// their occupancy boxes. Shared by [`build`](Self::build) and a maps file's reader, so a
    /// loaded render holds what a traced one does.
    pub fn complete(
        scene: &Scene,
        volume: PhotonMap,
        surface: PhotonMap,
        discs: Option<PhotonDiscs>,
    ) -> PhotonMaps {
        let mut volume_bounds = Aabb::EMPTY;
        for &p in volume.positions() {
            volume_bounds.grow_point(p);
        }
        let grow = match &discs {
            Some(d) => d.radii.iter().copied().fold(0.0f32, f32::max),
            None => scene.integrator.radius,
        };
        if !volume_bounds.is_empty() {
            volume_bounds = Aabb::new(
                volume_bounds.min - Vec3::splat(grow),
                volume_bounds.max + Vec3::splat(grow),
            );
        }
        let occupancy = (scene.integrator.estimator == EstimatorKind::Conventional
            && !volume.is_empty())
        .then(|| {
            let reach = if scene.integrator.radius > 0.0 {
                Reach::Radius(scene.integrator.radius)
            } else {
                Reach::Nearest(scene.integrator.k)
            };
            Occupancy::build(&volume.tree, reach)
        });
        PhotonMaps {
            volume,
            surface,
            discs,
            volume_bounds,
            occupancy,
        }
    }
}

/// Records the counts of photon map `name` ("volume" or "surface") in `stats` where `plan`
/// runs it.
pub fn record_map(stats: &mut Stats, plan: &Plan, name: &str, map: &PhotonMap) {
    let planned = match name {
        "volume" => plan.volume_photons,
        _ => plan.surface_photons,
    };
    if planned > 0 {
        stats.maps.insert(
            name.to_string(),
            MapStats {
                photons_stored: map.len() as u64,
                paths_emitted: map.paths_emitted,
                bytes: map.bytes(),
            },
        );
    }
}

/// [`record_map`] for both maps of a loaded render.
pub fn record_maps(stats: &mut Stats, plan: &Plan, maps: Option<&PhotonMaps>) {
    if let Some(m) = maps {
        record_map(stats, plan, "volume", &m.volume);
        record_map(stats, plan, "surface", &m.surface);
    }
}
