//! Media, where they are, and transmittance along rays.
//!
//! A medium is a function of position only (the contract's "invisible boundaries"): inside a
//! bounded medium's box, or inside the shape it is the `interior` of ([`region`]), that
//! medium; elsewhere the unbounded `[scene] medium` if any. Regions may nest (a medium inside
//! a medium): a point is in the innermost region that holds it (the one whose box lies inside
//! the others'; the scene reader refuses regions whose boxes overlap without nesting). Along a
//! ray the medium is therefore piecewise: each piece is one medium, homogeneous (constant
//! coefficients) or a density grid ([`grid`]: `sigma(p) = sigma rho(p)`), and every integral
//! below is a sum over those pieces. Free flights through grids are sampled by (spectral) delta
//! tracking against the grid's brick majorants; optical depths through them are exact for the
//! grid's interpolant ([`grid::GridMedium::density_integral`]).
//!
//! Numerics: optical depths are f32 per piece (sigma_t * length, or sigma_t times a grid's
//! integral summed in f64), summed in f32: the pieces are few and each is exact to f32
//! precision. A zero coefficient over an infinite length counts as zero optical depth (not
//! `0 * inf = NaN`), so transmittance is always in [0, 1].

pub mod albedo;
pub mod bricks;
pub mod grid;
pub mod region;
pub mod vdb;
pub mod vol;

use std::sync::Arc;

use smallvec::SmallVec;

use crate::math::{exp, ln, Aabb, DVec3, Ray, Rgb, Vec3};
use crate::phase::{HenyeyGreenstein, PhaseToward};
use crate::sampler::Sampler;
use crate::scene::Scene;

use albedo::AlbedoGrid;
use grid::{DepthTable, GridMedium};
use region::Region;

/// The largest f32 below 1.
const ONE_MINUS_EPSILON: f32 = 1.0 - f32::EPSILON / 2.0;

/// One medium: homogeneous, or (with `grid`) heterogeneous with coefficients `sigma_x rho(p)`.
#[derive(Clone, Debug)]
pub struct Medium {
    /// Absorption (per unit density for a grid).
    pub sigma_a: Rgb,
    /// Scattering (per unit density for a grid).
    pub sigma_s: Rgb,
    /// `sigma_a + sigma_s`.
    pub sigma_t: Rgb,
    pub phase: HenyeyGreenstein,
    /// The box; for a grid, the world box of its voxels; for a shape's interior, the
    /// shape's box.
    pub bounds: Option<Aabb>,
    /// The density grid of a heterogeneous medium.
    pub grid: Option<Arc<GridMedium>>,
    /// A spatially varying albedo `a(p)`: `sigma_s` is then the extinction (per unit density)
    /// and `sigma_a` 0, and the coefficients at `p` are `a(p) sigma_s` and `(1 - a(p)) sigma_s`.
    pub albedo: Option<Arc<AlbedoGrid>>,
    /// The inside of the sphere or closed mesh whose `interior` this medium is (`bounds` is
    /// then its box); `None`: the medium fills `bounds`.
    pub region: Option<Arc<Region>>,
}

impl Medium {
    /// `sigma_t` at `p` (a point inside the medium).
    #[inline]
    pub fn sigma_t_at(&self, p: Vec3) -> Rgb {
        match &self.grid {
            Some(g) => self.sigma_t * g.density(p),
            None => self.sigma_t,
        }
    }

    /// `sigma_s` at `p` (a point inside the medium): `sigma_s rho(p)`, times the albedo
    /// `a(p)` of an albedo grid.
    #[inline]
    pub fn sigma_s_at(&self, p: Vec3) -> Rgb {
        let s = match &self.albedo {
            Some(a) => self.sigma_s * a.at(p),
            None => self.sigma_s,
        };
        match &self.grid {
            Some(g) => s * g.density(p),
            None => s,
        }
    }
}

/// A piece of a ray inside one medium: `[t0, t1]` in `media[medium]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    pub t0: f32,
    pub t1: f32,
    pub medium: u32,
}

/// The pieces of a ray segment, in increasing `t`; gaps are vacuum.
pub type Intervals = SmallVec<[Interval; 4]>;

/// Result of free-flight distance sampling on a segment.
#[derive(Clone, Copy, Debug)]
pub enum FreeFlight {
    /// A real scattering event at `t` in `medium`; `weight = sigma_s(t) Tr(t) / pdf(t)`.
    Scatter { t: f32, medium: u32, weight: Rgb },
    /// The segment was crossed; `weight = Tr(segment) / P(crossing)`.
    Pass { weight: Rgb },
}

/// The optical depth along a ray from its origin, as a function of `t`: the ray's medium
/// pieces, each `sigma_t` over `[start, start + length]`, so that
/// `tau(t) = sum_k sigma_t,k clamp(t - start_k, 0, length_k)` (f32: the pieces are few and
/// each term is exact to f32 precision; `length` may be infinite, `t` never is).
///
/// A grid medium's piece adds `sigma_t D(t)` with `D` its tabulated density integral
/// ([`DepthTable`], built by one walk over the grid's cells along the ray), so the optical
/// depth stays exact there too, at the cost of a binary search per evaluation.
///
/// Built once per camera segment and evaluated per photon disc: the beam estimate's
/// transmittance `Tr(0, t_i)` to a disc anywhere on the segment, inside a medium or not.
#[derive(Clone, Debug, Default)]
pub struct DepthProfile {
    pieces: SmallVec<[DepthPiece; 4]>,
    grids: SmallVec<[GridDepth; 1]>,
    grey: bool,
}

/// A grid medium's piece of a [`DepthProfile`]: `tau(t) = sigma_t D(t)`.
#[derive(Clone, Debug)]
struct GridDepth {
    sigma_t: Rgb,
    table: DepthTable,
}

/// One medium piece of a [`DepthProfile`].
#[derive(Clone, Copy, Debug)]
pub struct DepthPiece {
    start: f32,
    length: f32,
    sigma_t: Rgb,
}

impl DepthPiece {
    /// This piece's optical depth up to `t`, first channel (the grey case).
    #[inline(always)]
    pub fn grey_at(&self, t: f32) -> f32 {
        self.sigma_t.x * (t - self.start).max(0.0).min(self.length)
    }
}

impl DepthProfile {
    /// Optical depth at `t >= 0` (finite), per channel.
    #[inline]
    pub fn at(&self, t: f32) -> Rgb {
        let mut tau = Rgb::ZERO;
        for p in &self.pieces {
            tau += p.sigma_t * (t - p.start).max(0.0).min(p.length);
        }
        for g in &self.grids {
            tau += g.sigma_t * g.table.at(t);
        }
        tau
    }

    /// Optical depth at `t` of a grey profile ([`Self::is_grey`]): the first channel of
    /// [`Self::at`].
    #[inline]
    pub fn grey_at(&self, t: f32) -> f32 {
        let homogeneous: f32 = self.pieces.iter().map(|p| p.grey_at(t)).sum();
        if self.grids.is_empty() {
            return homogeneous;
        }
        homogeneous
            + self
                .grids
                .iter()
                .map(|g| g.sigma_t.x * g.table.at(t))
                .sum::<f32>()
    }

    /// The one piece of a grey profile that has exactly one (a ray through one medium, the
    /// common case), for loops over discs that vectorise.
    #[inline]
    pub fn single_grey_piece(&self) -> Option<DepthPiece> {
        match self.pieces.as_slice() {
            [p] if self.grey && self.grids.is_empty() => Some(*p),
            _ => None,
        }
    }

    /// The smallest `t` at which every channel's optical depth reaches `tau` (infinite when
    /// some channel never does): where a march that stops at zero transmittance stops.
    pub fn distance_to(&self, tau: f32) -> f32 {
        if !self.grids.is_empty() {
            return self.distance_to_by_bisection(tau);
        }
        (0..3)
            .map(|c| {
                let mut before = 0.0f32;
                for p in &self.pieces {
                    let sigma = p.sigma_t[c];
                    let piece = if sigma > 0.0 { sigma * p.length } else { 0.0 };
                    if sigma > 0.0 && before + piece >= tau {
                        return p.start + (tau - before) / sigma;
                    }
                    before += piece;
                }
                f32::INFINITY
            })
            .fold(0.0f32, f32::max)
    }

    /// [`Self::distance_to`] of a profile with grid pieces: `tau(t)` is non-decreasing, so
    /// bisection on the smallest channel over the profile's extent (to f32 resolution).
    fn distance_to_by_bisection(&self, tau: f32) -> f32 {
        let end = self
            .pieces
            .iter()
            .map(|p| p.start + p.length)
            .chain(self.grids.iter().map(|g| g.table.end()))
            .fold(0.0f32, f32::max);
        let reached = |t: f32| self.at(t).min_element() >= tau;
        if !end.is_finite() || !reached(end) {
            // An infinite homogeneous piece: fall back to where its channels get there.
            let homogeneous = DepthProfile {
                pieces: self.pieces.clone(),
                grids: SmallVec::new(),
                grey: self.grey,
            };
            return if end.is_finite() {
                f32::INFINITY
            } else {
                homogeneous.distance_to(tau)
            };
        }
        let (mut lo, mut hi) = (0.0f32, end);
        for _ in 0..64 {
            let mid = 0.5 * (lo + hi);
            if !(mid > lo && mid < hi) {
                break;
            }
            if reached(mid) {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        hi
    }

    /// Whether every piece has equal `sigma_t` in all channels (one transmittance serves all
    /// three).
    pub fn is_grey(&self) -> bool {
        self.grey
    }

    /// Cells of the grid pieces' tables (0 without grids): the work of building the profile.
    pub fn grid_cells(&self) -> usize {
        self.grids.iter().map(|g| g.table.cells()).sum()
    }
}

/// [`Media::phases_toward`]: `p(w_in, w_out)` of the medium a photon scattered in.
#[derive(Clone, Debug)]
pub struct PhasesToward {
    phases: SmallVec<[PhaseToward; 2]>,
}

impl PhasesToward {
    /// The phase function of every photon, when all media share one.
    #[inline]
    pub fn single(&self) -> Option<&PhaseToward> {
        match self.phases.as_slice() {
            [p] => Some(p),
            _ => None,
        }
    }

    /// `p(w_in, w_out)` (1/sr) in medium `medium` for the unit propagation direction `w_in`.
    #[inline]
    pub fn eval(&self, medium: u16, w_in: Vec3) -> f32 {
        let p = if self.phases.len() == 1 {
            &self.phases[0]
        } else {
            &self.phases[medium as usize]
        };
        p.eval(w_in)
    }
}

/// Every medium of a scene.
#[derive(Clone, Debug, Default)]
pub struct Media {
    pub media: Vec<Medium>,
    /// Indices of media with bounds, innermost first when regions nest.
    bounded: Vec<u32>,
    global: Option<u32>,
    /// Some bounded medium's box lies inside another's: pieces are resolved innermost first.
    nested: bool,
    /// No nesting and no shape's interior: every bounded medium is exactly its box.
    boxes_only: bool,
}

/// The medium pieces of one ray from `t = 0` on ([`Media::along`]): a path segment asks
/// for the medium, the free-flight density and the transmittance at several points of it (per
/// light, for its equiangular sample), and each query would otherwise clip the ray against
/// every medium's box again. Every answer equals the [`Media`] method's bit for bit: the
/// pieces of `[0, t]` are these pieces cut at `t`.
pub struct Along<'a> {
    media: &'a Media,
    ray: Ray,
    intervals: Intervals,
}

impl Along<'_> {
    /// [`Media::medium_along`].
    pub fn medium_at(&self, t: f32) -> Option<u32> {
        self.intervals
            .iter()
            .find(|iv| t >= iv.t0 && t <= iv.t1)
            .map(|iv| iv.medium)
    }

    /// [`Media::free_flight_pdf`].
    pub fn free_flight_pdf(&self, t: f32) -> f32 {
        let ray = &self.ray;
        let mut tau = Rgb::ZERO;
        for iv in &self.intervals {
            let m = &self.media.media[iv.medium as usize];
            if t < iv.t0 {
                return 0.0;
            }
            if t <= iv.t1 {
                let sigma_t = match &m.grid {
                    Some(g) => {
                        tau += m.sigma_t * g.density_integral(ray, iv.t0, t);
                        m.sigma_t * g.density(ray.at(t))
                    }
                    None => {
                        tau += optical_depth(m.sigma_t, t - iv.t0);
                        m.sigma_t
                    }
                };
                return (sigma_t * exp_neg(tau)).dot(Rgb::splat(1.0 / 3.0));
            }
            tau += self.media.piece_depth(ray, iv);
        }
        0.0
    }

    /// [`Media::transmittance`] over `[0, t]`.
    pub fn transmittance_to(&self, t: f32) -> Rgb {
        if self.media.is_empty() {
            return Rgb::ONE;
        }
        let mut tau = Rgb::ZERO;
        for iv in self.intervals.iter().take_while(|iv| iv.t0 < t) {
            let piece = Interval {
                t1: iv.t1.min(t),
                ..*iv
            };
            tau += self.media.piece_depth(&self.ray, &piece);
        }
        exp_neg(tau)
    }
}

/// Optical depth `sigma_t * len` with `0 * inf = 0`.
#[inline]
fn optical_depth(sigma_t: Rgb, len: f32) -> Rgb {
    Rgb::new(
        if sigma_t.x > 0.0 {
            sigma_t.x * len
        } else {
            0.0
        },
        if sigma_t.y > 0.0 {
            sigma_t.y * len
        } else {
            0.0
        },
        if sigma_t.z > 0.0 {
            sigma_t.z * len
        } else {
            0.0
        },
    )
}

/// The region of a shape's interior medium (the reader accepts boxes, spheres and closed
/// meshes). A box is its `bounds`, so it gets no region of its own, and so does a closed mesh
/// that is exactly an axis-aligned box (every vertex at a corner of its bounds and the whole
/// box's volume enclosed: a cube exported as 12 triangles): the same region, at a box's
/// cost.
fn region_of(g: &crate::scene::Geometry) -> Option<Region> {
    use crate::scene::Geometry;
    match g {
        Geometry::Box { .. } | Geometry::Quad { .. } => None,
        Geometry::Sphere { center, radius } => Some(Region::Sphere {
            center: center.as_dvec3(),
            radius: f64::from(*radius),
        }),
        Geometry::Mesh {
            positions, indices, ..
        } => {
            let mesh = region::ClosedMesh::new(positions, indices);
            (!mesh.is_its_box()).then_some(Region::Mesh(mesh))
        }
    }
}

/// Overlapping pieces of nested media, `pieces` in innermost-first priority order (as
/// `Media::bounded`): each stretch of the ray goes to the first piece that covers it.
fn innermost(pieces: SmallVec<[Interval; 4]>) -> SmallVec<[Interval; 4]> {
    if pieces.len() < 2 {
        return pieces;
    }
    let mut cuts: SmallVec<[f32; 8]> = pieces.iter().flat_map(|p| [p.t0, p.t1]).collect();
    cuts.sort_by(f32::total_cmp);
    cuts.dedup();
    let mut out: SmallVec<[Interval; 4]> = SmallVec::new();
    for w in cuts.windows(2) {
        let (a, b) = (w[0], w[1]);
        let mid = 0.5 * (a + b);
        let Some(p) = pieces.iter().find(|p| p.t0 <= mid && mid <= p.t1) else {
            continue;
        };
        match out.last_mut() {
            Some(last) if last.medium == p.medium && last.t1 == a => last.t1 = b,
            _ => out.push(Interval {
                t0: a,
                t1: b,
                medium: p.medium,
            }),
        }
    }
    out
}

/// `exp(-tau)` per channel, in [0, 1] for every non-negative `tau` (including inf).
#[inline]
pub fn exp_neg(tau: Rgb) -> Rgb {
    Rgb::new(exp(-tau.x), exp(-tau.y), exp(-tau.z))
}

impl Media {
    /// The media of a validated scene; a bounded medium is present whether or not it is
    /// named, an unbounded one only when `[scene] medium` names it.
    pub fn from_scene(scene: &Scene) -> Media {
        let media: Vec<Medium> = scene
            .media
            .iter()
            .map(|m| Medium {
                sigma_a: m.sigma_a,
                sigma_s: m.sigma_s,
                sigma_t: m.sigma_a + m.sigma_s,
                phase: HenyeyGreenstein::new(m.g as f64),
                bounds: m.bounds,
                grid: m.density.clone(),
                albedo: m.albedo.clone(),
                region: m
                    .interior_of
                    .and_then(|s| region_of(&scene.shapes[s].geometry))
                    .map(Arc::new),
            })
            .collect();
        let global = scene
            .global_medium
            .filter(|&i| scene.media[i].bounds.is_none())
            .map(|i| i as u32);
        Media::new(media, global)
    }

    /// The media with bounds ordered innermost first: by how many other boxes hold each
    /// one's box, then by index.
    fn new(media: Vec<Medium>, global: Option<u32>) -> Media {
        let boxes: Vec<(u32, Aabb)> = (0..media.len() as u32)
            .filter_map(|i| Some((i, media[i as usize].bounds?)))
            .collect();
        let depth = |b: &Aabb| boxes.iter().filter(|(_, o)| o != b && o.holds(b)).count();
        let nested = boxes.iter().any(|(_, b)| depth(b) > 0);
        let mut bounded: Vec<u32> = boxes.iter().map(|&(i, _)| i).collect();
        bounded.sort_by_key(|&i| {
            let b = media[i as usize].bounds.expect("bounded medium has bounds");
            (std::cmp::Reverse(depth(&b)), i)
        });
        let boxes_only = !nested && bounded.iter().all(|&i| media[i as usize].region.is_none());
        Media {
            media,
            bounded,
            global,
            nested,
            boxes_only,
        }
    }

    /// True when no ray can meet a medium.
    pub fn is_empty(&self) -> bool {
        self.bounded.is_empty() && self.global.is_none()
    }

    /// True when some medium scatters (a volume photon map is worth building).
    pub fn scatters(&self) -> bool {
        self.bounded
            .iter()
            .copied()
            .chain(self.global)
            .any(|i| self.media[i as usize].sigma_s.max_element() > 0.0)
    }

    /// The medium at `p`, if any.
    pub fn at(&self, p: Vec3) -> Option<u32> {
        for &i in &self.bounded {
            let m = &self.media[i as usize];
            if m.bounds.is_some_and(|b| b.contains(p))
                && m.region.as_ref().map_or(true, |r| r.contains(p))
            {
                return Some(i);
            }
        }
        self.global
    }

    /// The medium that fills all space outside every bounded one, if any.
    pub fn global(&self) -> Option<u32> {
        self.global
    }

    pub fn get(&self, i: u32) -> &Medium {
        &self.media[i as usize]
    }

    /// True when some medium present is a density grid.
    pub fn has_grids(&self) -> bool {
        self.media.iter().any(|m| m.grid.is_some())
    }

    /// The optical depth of one piece of `ray`.
    #[inline]
    fn piece_depth(&self, ray: &Ray, iv: &Interval) -> Rgb {
        let m = &self.media[iv.medium as usize];
        match &m.grid {
            Some(g) => m.sigma_t * g.density_integral(ray, iv.t0, iv.t1),
            None => optical_depth(m.sigma_t, iv.t1 - iv.t0),
        }
    }

    /// The medium pieces of the segment `[tmin, tmax]` of `ray`, sorted by `t`.
    pub fn intervals(&self, ray: &Ray, tmin: f32, tmax: f32) -> Intervals {
        let mut out = Intervals::new();
        if !(tmin < tmax) {
            return out;
        }
        let inv = ray.dir.recip();
        let mut boxes: SmallVec<[Interval; 4]> = SmallVec::new();
        for &i in &self.bounded {
            let m = &self.media[i as usize];
            let b = m.bounds.expect("bounded medium has bounds");
            if let Some((t0, t1)) = b.clip(ray, inv, tmin, tmax) {
                match &m.region {
                    None if t0 < t1 => boxes.push(Interval { t0, t1, medium: i }),
                    None => {}
                    // Only rays that meet the shape's box pay for its crossings.
                    Some(r) => {
                        boxes.extend(r.spans(ray, t0, t1).into_iter().map(|(t0, t1)| Interval {
                            t0,
                            t1,
                            medium: i,
                        }))
                    }
                }
            }
        }
        if self.nested {
            boxes = innermost(boxes);
        }
        // Pieces do not overlap (validated, or resolved above), so sorting by entry orders
        // them completely.
        boxes.sort_by(|a, b| a.t0.total_cmp(&b.t0));
        let Some(global) = self.global else {
            return boxes;
        };
        let mut t = tmin;
        for b in boxes {
            if b.t0 > t {
                out.push(Interval {
                    t0: t,
                    t1: b.t0,
                    medium: global,
                });
            }
            t = t.max(b.t1);
            out.push(b);
        }
        if t < tmax {
            out.push(Interval {
                t0: t,
                t1: tmax,
                medium: global,
            });
        }
        out
    }

    /// The optical depth profile of `ray` (unit direction) over `[0, tmax]`: see
    /// [`DepthProfile`]. Pieces with `sigma_t = 0` are left out.
    pub fn depth_profile(&self, ray: &Ray, tmax: f32) -> DepthProfile {
        let mut profile = DepthProfile {
            pieces: SmallVec::new(),
            grids: SmallVec::new(),
            grey: true,
        };
        for iv in self.intervals(ray, 0.0, tmax) {
            let m = &self.media[iv.medium as usize];
            let sigma_t = m.sigma_t;
            if let (Some(g), true) = (&m.grid, sigma_t.max_element() > 0.0) {
                let table = g.depth_table(ray, iv.t0, iv.t1);
                if table.cells() > 0 {
                    profile.grey &= sigma_t.x == sigma_t.y && sigma_t.y == sigma_t.z;
                    profile.grids.push(GridDepth { sigma_t, table });
                }
            } else if sigma_t.max_element() > 0.0 {
                profile.grey &= sigma_t.x == sigma_t.y && sigma_t.y == sigma_t.z;
                profile.pieces.push(DepthPiece {
                    start: iv.t0,
                    length: iv.t1 - iv.t0,
                    sigma_t,
                });
            }
        }
        profile
    }

    /// Every medium's phase function towards the fixed unit direction `w_out`, for the
    /// photon estimates: one entry when all media share it (the common case, where a photon's
    /// medium need not be looked up).
    pub fn phases_toward(&self, w_out: Vec3) -> PhasesToward {
        let first = self
            .media
            .first()
            .map_or(HenyeyGreenstein::new(0.0), |m| m.phase);
        let phases = if self.media.iter().all(|m| m.phase.g() == first.g()) {
            smallvec::smallvec![first.toward(w_out)]
        } else {
            self.media.iter().map(|m| m.phase.toward(w_out)).collect()
        };
        PhasesToward { phases }
    }

    /// Optical depth `integral sigma_t dt` over `[tmin, tmax]` (unit-length `ray.dir`).
    pub fn optical_depth(&self, ray: &Ray, tmin: f32, tmax: f32) -> Rgb {
        let mut tau = Rgb::ZERO;
        for iv in self.intervals(ray, tmin, tmax) {
            tau += self.piece_depth(ray, &iv);
        }
        tau
    }

    /// Optical depth along the straight segment from `from` to `to`, in f64 throughout: for
    /// quadratures, whose adaptive refinement needs an integrand free of f32 rounding noise.
    pub fn optical_depth_between(&self, from: DVec3, to: DVec3) -> DVec3 {
        let d = to - from;
        let len = d.length();
        if !(len > 0.0) {
            return DVec3::ZERO;
        }
        if !self.boxes_only {
            // Shapes' interiors: their pieces (f32 ends) and the sum of piece depths.
            let ray = Ray::new(from.as_vec3(), (d / len).as_vec3());
            return self.optical_depth(&ray, 0.0, len as f32).as_dvec3();
        }
        let (mut tau, mut inside) = (DVec3::ZERO, 0.0);
        for &i in &self.bounded {
            let m = &self.media[i as usize];
            let b = m.bounds.expect("bounded medium has bounds");
            let (lo, hi) = (b.min.as_dvec3(), b.max.as_dvec3());
            let (mut t0, mut t1) = (0.0f64, 1.0f64);
            for axis in 0..3 {
                if d[axis] == 0.0 {
                    if from[axis] < lo[axis] || from[axis] > hi[axis] {
                        t1 = -1.0;
                    }
                    continue;
                }
                let a = (lo[axis] - from[axis]) / d[axis];
                let c = (hi[axis] - from[axis]) / d[axis];
                t0 = t0.max(a.min(c));
                t1 = t1.min(a.max(c));
            }
            if t1 > t0 {
                let piece = (t1 - t0) * len;
                tau += match &m.grid {
                    // The grid's walk is f64 inside, from an f32 ray.
                    Some(g) => {
                        let ray = Ray::new(from.as_vec3(), (d / len).as_vec3());
                        m.sigma_t.as_dvec3()
                            * g.density_integral(&ray, (t0 * len) as f32, (t1 * len) as f32) as f64
                    }
                    None => m.sigma_t.as_dvec3() * piece,
                };
                inside += piece;
            }
        }
        if let Some(g) = self.global {
            tau += self.media[g as usize].sigma_t.as_dvec3() * (len - inside).max(0.0);
        }
        tau
    }

    /// The density with which [`sample_free_flight`](Self::sample_free_flight) on
    /// `[0, tmax]` of `ray` (unit direction) scatters at `t < tmax`:
    /// `mean_c sigma_t,c(t) Tr_c(0, t)` (0 where no medium is).
    pub fn free_flight_pdf(&self, ray: &Ray, t: f32) -> f32 {
        self.along(ray).free_flight_pdf(t)
    }

    /// The medium of `ray` at parameter `t` (the interval that holds it), if any.
    pub fn medium_along(&self, ray: &Ray, t: f32) -> Option<u32> {
        self.along(ray).medium_at(t)
    }

    /// The medium pieces of `ray` from `t = 0` on, found once for the many queries at points
    /// of one path segment (see [`Along`]).
    pub fn along(&self, ray: &Ray) -> Along<'_> {
        Along {
            media: self,
            ray: *ray,
            intervals: self.intervals(ray, 0.0, f32::INFINITY),
        }
    }

    /// The smallest range `[t0, t1]` of `[0, tmax]` of `ray` that holds every piece of a
    /// scattering medium, if any: where scattering events can happen.
    pub fn scattering_range(&self, ray: &Ray, tmax: f32) -> Option<(f32, f32)> {
        let mut range: Option<(f32, f32)> = None;
        for iv in self.intervals(ray, 0.0, tmax) {
            if self.media[iv.medium as usize].sigma_s.max_element() > 0.0 {
                range = Some(range.map_or((iv.t0, iv.t1), |(a, _)| (a, iv.t1)));
            }
        }
        range
    }

    /// Transmittance `Tr = exp(-integral sigma_t dt)` over `[tmin, tmax]`, in [0, 1].
    pub fn transmittance(&self, ray: &Ray, tmin: f32, tmax: f32) -> Rgb {
        if self.is_empty() {
            return Rgb::ONE;
        }
        exp_neg(self.optical_depth(ray, tmin, tmax))
    }

    /// Free-flight sampling on `[tmin, tmax]` (unit-length `ray.dir`) with spectral MIS:
    /// a channel `c` is picked uniformly and a distance drawn with pdf
    /// `sigma_t,c(t) Tr_c(t)`; the weights use the channel-averaged ("hero", one-sample MIS)
    /// pdf `p(t) = mean_c sigma_t,c(t) Tr_c(t)` and `P(cross) = mean_c Tr_c(tmax)`, so chromatic
    /// media stay unbiased and every weight is finite.
    pub fn sample_free_flight(
        &self,
        ray: &Ray,
        tmin: f32,
        tmax: f32,
        sampler: &mut Sampler,
    ) -> FreeFlight {
        if self.is_empty() {
            return FreeFlight::Pass { weight: Rgb::ONE };
        }
        let intervals = self.intervals(ray, tmin, tmax);
        if intervals
            .iter()
            .all(|iv| self.media[iv.medium as usize].sigma_s == Rgb::ZERO)
        {
            // Nothing can scatter here: the expected weight of crossing is Tr itself, so take it
            // exactly instead of sampling a collision that would only absorb.
            let mut tau = Rgb::ZERO;
            for iv in &intervals {
                tau += self.piece_depth(ray, iv);
            }
            return FreeFlight::Pass {
                weight: exp_neg(tau),
            };
        }
        if intervals
            .iter()
            .any(|iv| self.media[iv.medium as usize].grid.is_some())
        {
            return self.track_free_flight(ray, &intervals, sampler);
        }
        // One number picks both the channel and the distance (its fraction within the
        // channel's third), so a photon path's free flight takes one sample dimension: grey
        // media (all channels alike) use it for the distance alone.
        let u = sampler.next_1d();
        let grey = intervals.iter().all(|iv| {
            let st = self.media[iv.medium as usize].sigma_t;
            st.x == st.y && st.y == st.z
        });
        let (channel, u) = if grey {
            (0, u)
        } else {
            let c = ((u * 3.0) as usize).min(2);
            (c, (u * 3.0 - c as f32).clamp(0.0, ONE_MINUS_EPSILON))
        };
        // Target optical depth in the chosen channel; 1 - u in (0, 1] keeps ln finite.
        let mut remaining = -ln(1.0 - u);
        let mut tau = Rgb::ZERO;
        for iv in &intervals {
            let m = &self.media[iv.medium as usize];
            let st = m.sigma_t[channel];
            let len = iv.t1 - iv.t0;
            let piece = if st > 0.0 { st * len } else { 0.0 };
            if piece > remaining {
                let dt = remaining / st;
                let t = (iv.t0 + dt).min(iv.t1);
                let tr = exp_neg(tau + optical_depth(m.sigma_t, dt));
                let pdf = (m.sigma_t * tr).dot(Rgb::splat(1.0 / 3.0));
                if !(pdf > 0.0) {
                    break;
                }
                return FreeFlight::Scatter {
                    t,
                    medium: iv.medium,
                    weight: m.sigma_s_at(ray.at(t)) * tr / pdf,
                };
            }
            remaining -= piece;
            tau += optical_depth(m.sigma_t, len);
        }
        let tr = exp_neg(tau);
        let p_cross = (tr.x + tr.y + tr.z) / 3.0;
        if p_cross > 0.0 {
            FreeFlight::Pass {
                weight: tr / p_cross,
            }
        } else {
            FreeFlight::Pass { weight: Rgb::ZERO }
        }
    }

    /// The majorant pieces of one interval of `ray`: `f(t0, t1, mu)` with
    /// `mu >= max_c sigma_t,c` on `[t0, t1]` (a grid's brick majorants times its largest
    /// channel; a homogeneous piece's largest channel); pieces with `mu = 0` left out.
    fn majorants(&self, ray: &Ray, iv: &Interval, mut f: impl FnMut(f32, f32, f32) -> bool) {
        let m = &self.media[iv.medium as usize];
        let scale = m.sigma_t.max_element();
        if !(scale > 0.0) {
            return;
        }
        match &m.grid {
            Some(g) => g.majorant_segments(ray, iv.t0, iv.t1, |a, b, rho| {
                rho <= 0.0 || f(a, b, rho * scale)
            }),
            None => {
                f(iv.t0, iv.t1, scale);
            }
        }
    }

    /// Free-flight sampling by spectral tracking (Kutz et al. 2017) against the majorants
    /// `mu` of [`Self::majorants`]: tentative collisions at rate `mu`; at each, a real one with
    /// probability `P_r = mean_c sigma_t,c / mu` (scattering, weight
    /// `sigma_s,c / mean_c sigma_t,c`: absorption folded in, as in the homogeneous case),
    /// else a null one with weight `(mu - sigma_t,c) / (mu - mean_c sigma_t,c)`. Unbiased for
    /// every channel; in grey media every null weight is 1 and the scattering weight is the
    /// albedo (plain delta tracking, distributed exactly as `sigma_t Tr`).
    fn track_free_flight(
        &self,
        ray: &Ray,
        intervals: &Intervals,
        sampler: &mut Sampler,
    ) -> FreeFlight {
        let mut weight = Rgb::ONE;
        let mut event = None;
        for iv in intervals {
            let m = &self.media[iv.medium as usize];
            self.majorants(ray, iv, |a, b, mu| {
                let mut t = a;
                loop {
                    // 1 - u in (0, 1]: the step is finite.
                    t -= ln(1.0 - sampler.next_1d()) / mu;
                    if !(t < b) {
                        return true;
                    }
                    let x = ray.at(t);
                    let sigma_t = m.sigma_t_at(x);
                    let mean = sigma_t.dot(Rgb::splat(1.0 / 3.0));
                    let p_real = (mean / mu).min(1.0);
                    if sampler.next_1d() < p_real {
                        event = Some(FreeFlight::Scatter {
                            t,
                            medium: iv.medium,
                            weight: weight * m.sigma_s_at(x) / mean,
                        });
                        return false;
                    }
                    weight *= (Rgb::splat(mu) - sigma_t).max(Rgb::ZERO) / (mu - mean);
                }
            });
            if let Some(e) = event {
                return e;
            }
        }
        FreeFlight::Pass { weight }
    }

    /// Transmittance over `[tmin, tmax]` of `ray` estimated by ratio tracking (Novak et al.
    /// 2014): the product of `1 - sigma_t,c / mu` over tentative collisions at rate `mu` (the
    /// majorants of [`Self::majorants`]). Unbiased per channel, in [0, 1]; homogeneous pieces
    /// are taken exactly. For estimators that want a cheap unbiased transmittance where the
    /// exact walk over every cell ([`Self::transmittance`]) costs too much.
    pub fn transmittance_ratio_tracking(
        &self,
        ray: &Ray,
        tmin: f32,
        tmax: f32,
        sampler: &mut Sampler,
    ) -> Rgb {
        let mut tr = Rgb::ONE;
        for iv in self.intervals(ray, tmin, tmax) {
            let m = &self.media[iv.medium as usize];
            if m.grid.is_none() {
                tr *= exp_neg(self.piece_depth(ray, &iv));
                continue;
            }
            self.majorants(ray, &iv, |a, b, mu| {
                let mut t = a;
                loop {
                    t -= ln(1.0 - sampler.next_1d()) / mu;
                    if !(t < b) {
                        return true;
                    }
                    tr *= (Rgb::ONE - m.sigma_t_at(ray.at(t)) / mu).max(Rgb::ZERO);
                    if tr.max_element() <= 0.0 {
                        return false;
                    }
                }
            });
        }
        tr
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Domain, Rng};

    fn medium(sa: f32, ss: f32, bounds: Option<Aabb>) -> Medium {
        Medium {
            sigma_a: Rgb::splat(sa),
            sigma_s: Rgb::splat(ss),
            sigma_t: Rgb::splat(sa + ss),
            phase: HenyeyGreenstein::new(0.0),
            bounds,
            grid: None,
            albedo: None,
            region: None,
        }
    }

    fn media(list: Vec<Medium>, global: Option<u32>) -> Media {
        Media::new(list, global)
    }

    #[test]
    fn transmittance_of_a_box_and_global_medium() {
        let b = Aabb::new(Vec3::new(-1.0, -1.0, 2.0), Vec3::new(1.0, 1.0, 4.0));
        let m = media(
            vec![medium(0.5, 0.5, Some(b)), medium(0.1, 0.0, None)],
            Some(1),
        );
        let ray = Ray::new(Vec3::ZERO, Vec3::Z);
        let iv = m.intervals(&ray, 0.0, 10.0);
        assert_eq!(iv.len(), 3);
        assert_eq!((iv[1].t0, iv[1].t1, iv[1].medium), (2.0, 4.0, 0));
        let tr = m.transmittance(&ray, 0.0, 10.0);
        let expect = exp(-(0.1f32 * 8.0 + 1.0 * 2.0));
        assert!((tr.x - expect).abs() < 1e-6);
    }

    #[test]
    fn along_answers_as_the_media_do_bit_for_bit() {
        // Two boxes (one a grid) in a global medium, rays from inside, outside and between
        // them: the pieces cut at t are the pieces of [0, t].
        let (lo, hi) = (Vec3::new(-1.0, -1.0, 2.0), Vec3::new(1.0, 1.0, 4.0));
        let sa = Rgb::new(0.1, 0.2, 0.3);
        let ss = Rgb::new(0.5, 0.4, 0.3);
        let grid = grid_medium(
            [4, 4, 4],
            |i, j, k| 0.2 + (i + 2 * j + 3 * k) as f32 * 0.1,
            lo + Vec3::Z * 4.0,
            hi + Vec3::Z * 4.0,
            sa,
            ss,
        );
        let m = media(
            vec![
                medium(0.5, 0.5, Some(Aabb::new(lo, hi))),
                grid,
                medium(0.05, 0.02, None),
            ],
            Some(2),
        );
        let mut rng = Rng::new(7, Domain::Test, 0);
        for _ in 0..200 {
            let mut u = || rng.next_f32();
            let o = Vec3::new(u() * 4.0 - 2.0, u() * 4.0 - 2.0, u() * 10.0 - 1.0);
            let d = Vec3::new(u() - 0.5, u() - 0.5, u() * 2.0 - 0.6);
            let ray = Ray::new(o, d.normalize());
            let along = m.along(&ray);
            for i in 1..40 {
                let t = i as f32 * 0.37;
                let tr = m.transmittance(&ray, 0.0, t);
                let a = along.transmittance_to(t);
                assert_eq!(
                    a.to_array().map(f32::to_bits),
                    tr.to_array().map(f32::to_bits),
                    "{t}"
                );
                // The medium at t is the one [0, t] ends in, and the free-flight density there
                // is mean_c sigma_t,c(t) Tr_c(0, t).
                let last = m.intervals(&ray, 0.0, t).last().copied();
                let medium = along.medium_at(t);
                assert_eq!(medium, last.map(|iv| iv.medium), "{t}");
                let expect = medium.map_or(0.0, |k| {
                    (m.media[k as usize].sigma_t_at(ray.at(t)) * tr).dot(Rgb::splat(1.0 / 3.0))
                });
                let pdf = along.free_flight_pdf(t);
                assert!(
                    (pdf - expect).abs() <= 1e-5 * expect.max(1e-3),
                    "{t}: {pdf} vs {expect}"
                );
            }
        }
    }

    #[test]
    fn dense_thin_and_infinite_stay_in_range() {
        let m = media(vec![medium(200.0, 0.0, None)], Some(0));
        let ray = Ray::new(Vec3::ZERO, Vec3::X);
        let tr = m.transmittance(&ray, 0.0, 1.0);
        assert!(tr.x >= 0.0 && tr.x < 1e-80_f32.max(f32::MIN_POSITIVE) && !tr.x.is_nan());
        let thin = media(vec![medium(1e-8, 0.0, None)], Some(0));
        let tr = thin.transmittance(&ray, 0.0, 1.0);
        assert!((tr.x - (1.0 - 1e-8)).abs() < 1e-7);
        let vacuum_channel = media(vec![medium(0.0, 0.0, None)], Some(0));
        assert_eq!(
            vacuum_channel.transmittance(&ray, 0.0, f32::INFINITY),
            Rgb::ONE
        );
        let dense_inf = m.transmittance(&ray, 0.0, f32::INFINITY);
        assert_eq!(dense_inf, Rgb::ZERO);
    }

    #[test]
    fn free_flight_is_unbiased_for_transmittance() {
        // E[weight of Pass] over all samples (Scatter counting 0) equals Tr: a chromatic medium.
        let mut med = medium(0.0, 0.0, None);
        med.sigma_a = Rgb::new(0.2, 1.0, 3.0);
        med.sigma_s = Rgb::new(0.0, 0.0, 1e-3);
        med.sigma_t = med.sigma_a + med.sigma_s;
        let m = media(vec![med], Some(0));
        let ray = Ray::new(Vec3::ZERO, Vec3::X);
        let mut rng = Sampler::independent(Rng::new(0, Domain::Test, 9));
        let n = 200_000;
        let mut sum = Rgb::ZERO.as_dvec3();
        for _ in 0..n {
            if let FreeFlight::Pass { weight } = m.sample_free_flight(&ray, 0.0, 1.5, &mut rng) {
                sum += weight.as_dvec3();
            }
        }
        let est = sum / n as f64;
        let exact = exp_neg(Rgb::new(0.2, 1.0, 3.001) * 1.5).as_dvec3();
        for c in 0..3 {
            assert!(
                (est[c] - exact[c]).abs() < 0.01 * exact[c] + 2e-3,
                "channel {c}: {} vs {}",
                est[c],
                exact[c]
            );
        }
    }

    #[test]
    fn free_flight_scatter_weight_integrates_single_scattering() {
        // E[sum over Scatter of weight] = integral sigma_s Tr dt = (sigma_s/sigma_t)(1 - e^{-sigma_t L}).
        let m = media(vec![medium(0.3, 0.7, None)], Some(0));
        let ray = Ray::new(Vec3::ZERO, Vec3::Y);
        let mut rng = Sampler::independent(Rng::new(0, Domain::Test, 10));
        let n = 200_000;
        let mut sum = 0.0f64;
        for _ in 0..n {
            if let FreeFlight::Scatter { weight, t, .. } =
                m.sample_free_flight(&ray, 0.0, 2.0, &mut rng)
            {
                assert!((0.0..=2.0).contains(&t));
                sum += weight.x as f64;
            }
        }
        let exact = 0.7 * (1.0 - exp(-2.0f64));
        assert!(
            (sum / n as f64 - exact).abs() < 5e-3,
            "{} vs {exact}",
            sum / n as f64
        );
    }

    /// A grid medium filling `lo..hi` with `dims` voxels of `rho(x, y, z)` (voxel indices).
    fn grid_medium(
        dims: [u32; 3],
        rho: impl Fn(u32, u32, u32) -> f32,
        lo: Vec3,
        hi: Vec3,
        sigma_a: Rgb,
        sigma_s: Rgb,
    ) -> Medium {
        let mut values = Vec::new();
        for z in 0..dims[2] {
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    values.push(rho(x, y, z));
                }
            }
        }
        let grid = grid::DensityGrid::from_dense(dims, &values).unwrap();
        let g = GridMedium::new(
            grid,
            grid::Interpolation::Trilinear,
            grid::box_transform(dims, lo, hi),
            String::new(),
        )
        .unwrap();
        Medium {
            sigma_a,
            sigma_s,
            sigma_t: sigma_a + sigma_s,
            phase: HenyeyGreenstein::new(0.0),
            bounds: Some(g.world_bounds),
            grid: Some(Arc::new(g)),
            albedo: None,
            region: None,
        }
    }

    #[test]
    fn constant_grid_is_the_homogeneous_box() {
        let (lo, hi) = (Vec3::new(-1.0, 0.0, -1.0), Vec3::new(1.0, 2.0, 1.0));
        let sa = Rgb::new(0.1, 0.2, 0.3);
        let ss = Rgb::new(0.5, 0.4, 0.3);
        let grid = media(
            vec![grid_medium([5, 6, 7], |_, _, _| 1.0, lo, hi, sa, ss)],
            None,
        );
        let mut hom = medium(0.0, 0.0, Some(Aabb::new(lo, hi)));
        (hom.sigma_a, hom.sigma_s, hom.sigma_t) = (sa, ss, sa + ss);
        let hom = media(vec![hom], None);
        let ray = Ray::new(
            Vec3::new(-3.0, 0.3, -0.2),
            Vec3::new(1.0, 0.4, 0.1).normalize(),
        );
        let (pg, ph) = (
            grid.depth_profile(&ray, 10.0),
            hom.depth_profile(&ray, 10.0),
        );
        for i in 0..=100 {
            let t = i as f32 * 0.1;
            let (a, b) = (pg.at(t), ph.at(t));
            assert!((a - b).abs().max_element() < 2e-6, "{t}: {a} vs {b}");
            assert!((grid.free_flight_pdf(&ray, t) - hom.free_flight_pdf(&ray, t)).abs() < 1e-6);
        }
        let (a, b) = (
            grid.transmittance(&ray, 0.0, 10.0),
            hom.transmittance(&ray, 0.0, 10.0),
        );
        assert!((a - b).abs().max_element() < 1e-6);
    }

    #[test]
    fn free_flight_in_a_linear_density_follows_sigma_t_tr() {
        // rho = 1 + x / 3 along x on [0, 4] (16 voxels, linear, so trilinear is exact inside
        // the outermost centres); grey, albedo 0.6. Along the x axis from x = 0:
        // tau(x) = s (x + x^2 / 6) with s = sigma_t (clamped ends aside: compare inside).
        let n = 16;
        let h = 4.0 / n as f32;
        let rho = |x: u32, _: u32, _: u32| 1.0 + (x as f32 + 0.5) * h / 3.0;
        let s = 0.5f32;
        let m = media(
            vec![grid_medium(
                [n, 2, 2],
                rho,
                Vec3::new(0.0, -1.0, -1.0),
                Vec3::new(4.0, 1.0, 1.0),
                Rgb::splat(0.4 * s),
                Rgb::splat(0.6 * s),
            )],
            None,
        );
        let ray = Ray::new(Vec3::new(0.0, 0.0, 0.0), Vec3::X);
        // The exact optical depth the sampler must follow, from the grid itself (checked against
        // the closed form between the outermost voxel centres).
        let tau = |x: f32| m.optical_depth(&ray, 0.0, x).x as f64;
        let closed = |x: f64| s as f64 * (x + x * x / 6.0);
        let (a, b) = (0.5 * h as f64, 4.0 - 0.5 * h as f64);
        let between = tau(b as f32) - tau(a as f32);
        assert!(
            (between - (closed(b) - closed(a))).abs() < 1e-5,
            "{between}"
        );
        let mut rng = Sampler::independent(Rng::new(0, Domain::Test, 11));
        let samples = 100_000;
        let bins = 20;
        let mut hist = vec![0u32; bins];
        let mut weights = 0.0f64;
        for _ in 0..samples {
            if let FreeFlight::Scatter { t, weight, .. } =
                m.sample_free_flight(&ray, 0.0, 4.0, &mut rng)
            {
                hist[((t / 4.0 * bins as f32) as usize).min(bins - 1)] += 1;
                weights += weight.x as f64;
                assert!((weight.x - 0.6).abs() < 1e-5, "{weight}");
            }
        }
        // Chi-square of the histogram against P(bin) = Tr(start) - Tr(end).
        let mut chi2 = 0.0;
        for (k, &count) in hist.iter().enumerate() {
            let (x0, x1) = (
                k as f32 * 4.0 / bins as f32,
                (k + 1) as f32 * 4.0 / bins as f32,
            );
            let p = exp(-tau(x0)) - exp(-tau(x1));
            let e = p * samples as f64;
            chi2 += (count as f64 - e).powi(2) / e;
        }
        // 19 degrees of freedom: P(chi2 > 43.8) = 0.001.
        assert!(chi2 < 43.8, "chi2 = {chi2}, histogram {hist:?}");
        let expected = 0.6 * (1.0 - exp(-tau(4.0)));
        assert!((weights / samples as f64 - expected).abs() < 5e-3);
    }

    #[test]
    fn spectral_tracking_and_ratio_tracking_are_unbiased() {
        // A chromatic checkerboard of dense and empty voxels, and a homogeneous global medium.
        let m = media(
            vec![
                grid_medium(
                    [6, 6, 6],
                    |x, y, z| if (x + y + z) % 2 == 0 { 2.0 } else { 0.0 },
                    Vec3::splat(-1.0),
                    Vec3::splat(1.0),
                    Rgb::new(0.2, 0.8, 1.5),
                    Rgb::new(0.05, 0.05, 0.05),
                ),
                medium(0.05, 0.0, None),
            ],
            Some(1),
        );
        let ray = Ray::new(
            Vec3::new(-2.0, 0.1, 0.2),
            Vec3::new(1.0, 0.1, -0.05).normalize(),
        );
        let exact = m.transmittance(&ray, 0.0, 5.0).as_dvec3();
        let mut rng = Sampler::independent(Rng::new(0, Domain::Test, 12));
        let n = 100_000;
        let (mut pass, mut ratio) = (DVec3::ZERO, DVec3::ZERO);
        for _ in 0..n {
            if let FreeFlight::Pass { weight } = m.sample_free_flight(&ray, 0.0, 5.0, &mut rng) {
                pass += weight.as_dvec3();
            }
            let tr = m.transmittance_ratio_tracking(&ray, 0.0, 5.0, &mut rng);
            assert!(tr.min_element() >= 0.0 && tr.max_element() <= 1.0);
            ratio += tr.as_dvec3();
        }
        for c in 0..3 {
            let (p, r) = (pass[c] / n as f64, ratio[c] / n as f64);
            assert!(
                (p - exact[c]).abs() < 0.02 * exact[c] + 3e-3,
                "pass {c}: {p} vs {}",
                exact[c]
            );
            assert!(
                (r - exact[c]).abs() < 0.01 * exact[c] + 2e-3,
                "ratio {c}: {r} vs {}",
                exact[c]
            );
        }
    }
}
