//! The photon-map stages of a render: trace the maps, build their kD-trees, assign radii and
//! build the photon-disc hierarchy of the chosen backend. Plain data in, plain data out.

use std::sync::atomic::AtomicBool;
use std::time::Instant;

use smallvec::SmallVec;

use crate::embree::{Device, DiscScene, EmbreeError};
use crate::math::{Aabb, Ray, Vec3};
use crate::photon::bbh::{Bbh, OwnDiscs, Visit};
use crate::photon::disc::{disc_hit, DiscHit};
use crate::photon::map::PhotonMap;
use crate::photon::radius::{adaptive_radii_cancellable, fixed_radii};
use crate::photon::trace::{trace_photons_cancellable, MapKind, TraceSettings};
use crate::plan::Plan;
use crate::render::RenderError;
use crate::scene::{Backend, Scene};
use crate::stats::{MapStats, Stats};
use crate::world::World;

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

/// Photon discs: the volume map's positions with a radius each, and an index to find the
/// ones a ray crosses.
pub struct PhotonDiscs {
    pub radii: Vec<f32>,
    pub radii2: Vec<f32>,
    /// Positions and `r^2` per photon in tree order, as four arrays (structure of arrays), so
    /// the disc test over a BBH leaf's contiguous slots runs [`LANES`] discs per vectorised
    /// loop.
    pub discs: DiscArrays,
    pub index: DiscIndex,
}

/// Discs tested per vectorised step of the BBH leaf scan: 8 f32s are two SSE2 registers (or
/// one AVX register), and leaves hold 8 to 16 discs.
pub const LANES: usize = 8;

/// `x`, `y`, `z` and `r^2` of every disc in tree order, each array followed by `LANES`
/// padding entries (`r^2 = 0`, never gathered), so a leaf's last step may read a full
/// `LANES` block past the last disc.
#[derive(Clone, Debug, Default)]
pub struct DiscArrays {
    pub x: Vec<f32>,
    pub y: Vec<f32>,
    pub z: Vec<f32>,
    pub r2: Vec<f32>,
}

impl DiscArrays {
    /// The arrays of `positions` and `radii2` (same length), padded.
    pub fn new(positions: &[Vec3], radii2: &[f32]) -> DiscArrays {
        assert_eq!(positions.len(), radii2.len(), "one radius per photon");
        let pad = |v: &mut Vec<f32>| v.extend([0.0; LANES]);
        let mut a = DiscArrays {
            x: positions.iter().map(|p| p.x).collect(),
            y: positions.iter().map(|p| p.y).collect(),
            z: positions.iter().map(|p| p.z).collect(),
            r2: radii2.to_vec(),
        };
        for v in [&mut a.x, &mut a.y, &mut a.z, &mut a.r2] {
            pad(v);
        }
        a
    }

    /// Number of discs (without the padding).
    pub fn len(&self) -> usize {
        self.x.len().saturating_sub(LANES)
    }

    /// Whether there is no disc.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// [`disc_hit`] on disc `slot`.
    #[inline(always)]
    pub fn hit(&self, slot: u32, o: Vec3, w: Vec3, tmin: f32, tmax: f32) -> Option<DiscHit> {
        let i = slot as usize;
        let x = Vec3::new(self.x[i], self.y[i], self.z[i]);
        disc_hit(o, w, tmin, tmax, x, self.r2[i])
    }

    /// [`disc_hit`] on the `LANES` discs from `start`: the mask of gathered lanes (bit `j`
    /// for disc `start + j`) and every lane's `t` and `d2`. Eight lanes at once, with the very
    /// same arithmetic as `disc_hit` (`wide` fuses nothing, nor do glam's Vec3 ops), so the
    /// same discs are gathered with the same `t` and `d2`, bit for bit.
    #[inline(always)]
    fn test_lanes(
        &self,
        start: u32,
        o: Vec3,
        w: Vec3,
        tmin: f32,
        tmax: f32,
    ) -> (u32, [f32; LANES], [f32; LANES]) {
        use wide::f32x8;
        let a = start as usize;
        let lane = |v: &[f32]| f32x8::new(v[a..a + LANES].try_into().unwrap());
        let s = f32x8::splat;
        let (t, d2, hit) = disc_lanes(
            [lane(&self.x), lane(&self.y), lane(&self.z), lane(&self.r2)],
            [s(o.x), s(o.y), s(o.z)],
            [s(w.x), s(w.y), s(w.z)],
            [s(tmin), s(tmax)],
        );
        (hit.move_mask() as u32, t.to_array(), d2.to_array())
    }

    /// [`disc_hit`] on the discs `start..start + len` (`len <= LANES`), into `out[0..LANES]`
    /// without a branch per disc: every lane is written and the write position advances only
    /// past gathered ones (stream compaction), so the gathered discs end up first, in slot
    /// order. Returns their number. A branch per gathered disc mispredicted about once per
    /// leaf (measured).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn hit_lanes_into(
        &self,
        start: u32,
        len: u32,
        o: Vec3,
        w: Vec3,
        tmin: f32,
        tmax: f32,
        out: &mut [(u32, DiscHit)],
    ) -> usize {
        let (mask, t, d2) = self.test_lanes(start, o, w, tmin, tmax);
        let mask = mask & ((1u32 << len) - 1);
        let out = &mut out[..LANES];
        let mut n = 0usize;
        for j in 0..LANES {
            out[n] = (start + j as u32, DiscHit { t: t[j], d2: d2[j] });
            n += ((mask >> j) & 1) as usize;
        }
        n
    }
}

impl DiscArrays {
    /// [`disc_hit`] on a BBH node's own photons (the node's copies, padded with discs of
    /// `r^2 = 0` that are never gathered), compacted into `out[0..4]` like `hit_lanes_into`.
    /// Returns the number gathered.
    #[inline(always)]
    fn hit_own_into(
        own: &OwnDiscs,
        o: Vec3,
        w: Vec3,
        tmin: f32,
        tmax: f32,
        out: &mut [(u32, DiscHit)],
    ) -> usize {
        use wide::f32x4;
        let s = f32x4::splat;
        let (t, d2, hit) = disc_lanes(
            [own.x, own.y, own.z, own.r2].map(f32x4::new),
            [s(o.x), s(o.y), s(o.z)],
            [s(w.x), s(w.y), s(w.z)],
            [s(tmin), s(tmax)],
        );
        let mask = hit.move_mask() as u32;
        let (t, d2) = (t.to_array(), d2.to_array());
        let out = &mut out[..4];
        let mut n = 0usize;
        for j in 0..4 {
            out[n] = (own.slots[j], DiscHit { t: t[j], d2: d2[j] });
            n += ((mask >> j) & 1) as usize;
        }
        n
    }
}

/// [`disc_hit`]'s arithmetic lane by lane, for `wide`'s f32x4 and f32x8: `[x, y, z, r^2]` of
/// the discs, the ray's origin and unit direction, and `[tmin, tmax]`, each splat over the
/// lanes. Returns `t`, `d2` and the mask of gathered lanes. The same expressions in the same
/// order as `disc_hit` (`wide` fuses nothing, nor do glam's Vec3 ops), so every lane rounds
/// exactly as the scalar test does.
#[inline(always)]
fn disc_lanes<T>(disc: [T; 4], o: [T; 3], w: [T; 3], range: [T; 2]) -> (T, T, T)
where
    T: Copy
        + std::ops::Add<Output = T>
        + std::ops::Sub<Output = T>
        + std::ops::Mul<Output = T>
        + std::ops::BitAnd<Output = T>
        + wide::CmpGt<Output = T>
        + wide::CmpLt<Output = T>,
{
    let [x, y, z, r2] = disc;
    let (vx, vy, vz) = (x - o[0], y - o[1], z - o[2]);
    let t = vx * w[0] + vy * w[1] + vz * w[2];
    let (px, py, pz) = (vx - w[0] * t, vy - w[1] * t, vz - w[2] * t);
    let d2 = px * px + py * py + pz * pz;
    let hit = t.cmp_gt(range[0]) & t.cmp_lt(range[1]) & d2.cmp_lt(r2);
    (t, d2, hit)
}

/// The gathered discs of a gather, `(slot, hit)` in gather order, with room to spare: the
/// branch-free writers fill up to `LANES` entries past the last hit, so the storage beyond
/// [`len`](Self::len) is scratch, kept initialised and reused across [`clear`](Self::clear)s
/// (re-filling it per segment cost more than the disc tests, measured). Inline up to 256
/// entries: shorter gathers allocate nothing, longer ones once per doubling (a per-thread
/// buffer kept across rays measured no faster).
#[derive(Clone, Debug)]
pub struct Hits {
    slots: SmallVec<[(u32, DiscHit); 256]>,
    len: usize,
}

const NO_HIT: (u32, DiscHit) = (0, DiscHit { t: 0.0, d2: 0.0 });

impl Default for Hits {
    fn default() -> Hits {
        Hits::new()
    }
}

impl Hits {
    /// An empty buffer.
    pub fn new() -> Hits {
        Hits {
            slots: SmallVec::from_elem(NO_HIT, 256),
            len: 0,
        }
    }

    /// The hits gathered since the last `clear`.
    pub fn as_slice(&self) -> &[(u32, DiscHit)] {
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
    pub fn push(&mut self, hit: (u32, DiscHit)) {
        self.room();
        self.slots[self.len] = hit;
        self.len += 1;
    }

    /// At least `LANES` writable entries from `len` on.
    #[inline(always)]
    fn room(&mut self) {
        if self.slots.len() < self.len + LANES {
            self.grow();
        }
    }

    #[cold]
    fn grow(&mut self) {
        let n = (2 * self.slots.len()).max(self.len + LANES);
        self.slots.resize(n, NO_HIT);
    }

    /// The `LANES` scratch entries from `len` on (after [`room`](Self::room)).
    #[inline(always)]
    fn spare(&mut self) -> &mut [(u32, DiscHit)] {
        &mut self.slots[self.len..self.len + LANES]
    }
}

/// How [`PhotonDiscs`] are made: fixed radius (`radius > 0`) or the adaptive one from the k-th
/// nearest neighbour, the scene's extent (the scale of the minimum and fallback radii), and
/// the backend whose index is built.
#[derive(Clone, Copy, Debug)]
pub struct DiscSettings {
    pub radius: f32,
    pub k: usize,
    pub extent: f32,
    pub backend: Backend,
}

/// Everything the photon-map estimators read.
pub struct PhotonMaps {
    pub volume: PhotonMap,
    pub surface: PhotonMap,
    /// Built for the beam estimator only.
    pub discs: Option<PhotonDiscs>,
    /// Bounds of the volume photons grown by their largest radius (empty when none).
    pub volume_bounds: Aabb,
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
    ) -> Result<PhotonDiscs, EmbreeError> {
        let settings = DiscSettings {
            radius,
            k,
            extent,
            backend,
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
    ) -> Result<Option<PhotonDiscs>, EmbreeError> {
        let DiscSettings {
            radius,
            k,
            extent,
            backend,
        } = *settings;
        let t = Instant::now();
        let radii = if radius > 0.0 {
            fixed_radii(map.len(), radius)
        } else {
            let (min, fallback) = (MIN_RADIUS_RELATIVE * extent, 0.1 * extent);
            match adaptive_radii_cancellable(&map.tree, k, min, fallback, progress, cancel) {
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
    ) -> Result<PhotonDiscs, EmbreeError> {
        let radii2: Vec<f32> = radii.iter().map(|r| r * r).collect();
        let discs = DiscArrays::new(map.positions(), &radii2);
        let index = match backend {
            Backend::Bbh => DiscIndex::Bbh(Bbh::build(&map.tree, &radii)),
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
                let bounds: Vec<Aabb> = map
                    .positions()
                    .iter()
                    .zip(&radii)
                    .map(|(&p, &r)| {
                        // Embree's f32 box tests round at the scale of the coordinates: far
                        // from the origin a photon's box can be smaller than that rounding, so
                        // pad by a few ulps of |p| and of the photon cloud (where rays run); the exact
                        // disc test runs afterwards.
                        let pad = r + 8.0 * f32::EPSILON * (p.abs().max_element() + extent);
                        Aabb::new(p - Vec3::splat(pad), p + Vec3::splat(pad))
                    })
                    .collect();
                DiscIndex::Embree(DiscScene::new(device, &bounds)?)
            }
            Backend::Brute => DiscIndex::Brute,
        };
        Ok(PhotonDiscs {
            radii,
            radii2,
            discs,
            index,
        })
    }

    /// Memory held by the radii and the index, in bytes (Embree: the bounds it reads; the
    /// BVH Embree allocates itself is not counted).
    pub fn bytes(&self) -> u64 {
        let index = match &self.index {
            DiscIndex::Bbh(b) => b.bytes(),
            DiscIndex::Embree(s) => (s.len() * std::mem::size_of::<Aabb>()) as u64,
            DiscIndex::Brute => 0,
        };
        (self.radii.len() + self.radii2.len() + 4 * self.discs.x.len()) as u64 * 4 + index
    }

    /// Appends to `hits` every photon disc the segment `[tmin, tmax]` of `ray` (unit
    /// direction) gathers, as [`gather`](Self::gather) does (which runs this for the BBH);
    /// returns the nodes visited. The BBH path writes without a branch per disc (see
    /// `DiscArrays::hit_lanes_into`).
    pub fn gather_into(
        &self,
        map: &PhotonMap,
        ray: &Ray,
        tmin: f32,
        tmax: f32,
        hits: &mut Hits,
    ) -> u64 {
        let DiscIndex::Bbh(b) = &self.index else {
            return self.gather(map, ray, tmin, tmax, |slot, hit| hits.push((slot, hit)));
        };
        let discs = &self.discs;
        let (o, w) = (ray.origin, ray.dir);
        b.visit_segment_blocks(ray, tmin, tmax, |v| match v {
            Visit::Own(own) => {
                hits.room();
                hits.len += DiscArrays::hit_own_into(own, o, w, tmin, tmax, hits.spare());
            }
            Visit::Leaf { start, len } => {
                for s in (start..start + len).step_by(LANES) {
                    hits.room();
                    let m = (start + len - s).min(LANES as u32);
                    hits.len += discs.hit_lanes_into(s, m, o, w, tmin, tmax, hits.spare());
                }
            }
        })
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
            for &(slot, hit) in hits.as_slice() {
                f(slot, hit);
            }
            return visited;
        }
        let discs = &self.discs;
        let (o, w) = (ray.origin, ray.dir);
        let mut test = |slot: u32| {
            if let Some(h) = discs.hit(slot, o, w, tmin, tmax) {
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
                for slot in 0..discs.len() as u32 {
                    test(slot);
                }
                discs.len() as u64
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
    ) -> Result<PhotonMaps, RenderError> {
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
            };
            trace_photons_cancellable(
                world,
                &settings,
                &|done, total| progress(name, done, total),
                cancel,
            )
            .ok_or(RenderError::Cancelled)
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
        let volume = PhotonMap::build(&volume_trace.photons, volume_trace.paths_emitted);
        let surface = PhotonMap::build(&surface_trace.photons, surface_trace.paths_emitted);
        drop((volume_trace, surface_trace));
        stats.record_seconds("kdtree", t.elapsed().as_secs_f64());
        for (name, map, planned) in [
            ("volume", &volume, plan.volume_photons),
            ("surface", &surface, plan.surface_photons),
        ] {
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

        let discs = if plan.runs("hierarchy") && !volume.is_empty() {
            let settings = DiscSettings {
                radius: scene.integrator.radius,
                k: scene.integrator.k,
                extent,
                backend: scene.integrator.backend,
            };
            let d = PhotonDiscs::build_cancellable(
                &volume,
                &settings,
                device,
                Some(stats),
                &|done, total| progress("photon discs", done, total),
                cancel,
            )?
            .ok_or(RenderError::Cancelled)?;
            progress("photon discs", volume.len() as u64, volume.len() as u64);
            Some(d)
        } else {
            None
        };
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
        Ok(PhotonMaps {
            volume,
            surface,
            discs,
            volume_bounds,
        })
    }
}
