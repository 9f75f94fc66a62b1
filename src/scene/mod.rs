//! The validated scene: plain data, the contract of `../shared/scene-format.md` after every
//! check has passed. Nothing downstream re-validates; everything downstream may assume
//! finite, non-negative coefficients, `-1 < g < 1`, non-zero image sizes and resolved names.

use std::fmt;
use std::path::PathBuf;

use crate::math::{Aabb, Rgb, Vec3};
pub use crate::texture::SurfaceColour;

pub(crate) mod mesh;
mod mitsuba;
pub(crate) mod origins;
mod parse;
mod read;

pub use parse::{Override, MAX_COUNT, MAX_IMAGE_SIZE, MAX_MEDIA, METALS, PLASTIC_IOR};
pub use read::{load, parse_str, read_file, read_str, Format, Loaded, Note};

/// A whole scene, as the renderer sees it.
#[derive(Clone, Debug)]
pub struct Scene {
    /// The file the scene came from (for messages and relative paths); empty when built in memory.
    pub source: PathBuf,
    pub render: RenderSettings,
    pub camera: CameraDesc,
    pub integrator: IntegratorSettings,
    /// Every `[[medium]]`, in file order.
    pub media: Vec<MediumDesc>,
    /// Index into `media` of the medium named by `[scene] medium` (fills all space outside the
    /// bounded media).
    pub global_medium: Option<usize>,
    pub materials: Vec<MaterialDesc>,
    pub shapes: Vec<ShapeDesc>,
    pub lights: Vec<LightDesc>,
}

/// `[render]`.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderSettings {
    pub width: u32,
    pub height: u32,
    /// Camera samples per pixel (`path` uses `integrator.path_spp` instead).
    pub spp: u32,
    pub seed: u64,
    /// Scattering events on a light path, counting every surface and medium interaction
    /// (specular ones included); 1 = direct light only.
    pub max_depth: u32,
}

/// `[camera]`, perspective only in version 1.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraDesc {
    pub from: Vec3,
    pub to: Vec3,
    pub up: Vec3,
    /// Vertical field of view, degrees, in (0, 180).
    pub fov_deg: f32,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EstimatorKind {
    /// The beam radiance estimate (the default).
    Beam,
    /// Ray marching with a volume radiance estimate at each step.
    Conventional,
    /// Unbiased volumetric path tracing: the reference.
    Path,
    /// Single scattering by quadrature, exact up to the quadrature's 1e-9 (an extension):
    /// only for scenes of point and spot lights in media with no surfaces and `max_depth = 1`.
    Analytic,
}

impl EstimatorKind {
    pub fn name(self) -> &'static str {
        match self {
            EstimatorKind::Beam => "beam",
            EstimatorKind::Conventional => "conventional",
            EstimatorKind::Path => "path",
            EstimatorKind::Analytic => "analytic",
        }
    }
}

/// Traversal that gathers photon discs along a ray (beam estimator only).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    /// Pure-Rust bounding-box hierarchy over the photon kD-tree.
    Bbh,
    /// Embree BVH with one user-geometry primitive per photon disc.
    Embree,
    /// O(n) loop over every photon: the oracle (an extension; slow).
    Brute,
}

impl Backend {
    pub fn name(self) -> &'static str {
        match self {
            Backend::Bbh => "bbh",
            Backend::Embree => "embree",
            Backend::Brute => "brute",
        }
    }
}

/// 2D kernel over a photon disc (extension key `integrator.kernel`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// `1 / (pi r^2)`.
    Constant,
    /// `(3 / pi) (1 - s^2)^2 / r^2`, `s = d / r`.
    Biweight,
}

impl Kernel {
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Constant => "constant",
            Kernel::Biweight => "biweight",
        }
    }
}

/// How adaptive photon radii follow the local photon density (extension key
/// `integrator.radius_rule`); see [`crate::photon::radius`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RadiusRule {
    /// The distance to the k-th nearest other photon.
    Knn,
    /// The distance to the `m = floor(sqrt(k))`-th nearest, times `(k / m)^(1/3)`: the same
    /// expected radius as `Knn` for a locally uniform 3D density, from a search of `sqrt(k)`
    /// photons instead of `k`.
    KnnExtrapolated,
    /// The distance to the `m = floor(sqrt(k))`-th nearest, times `(k / m)^(1/2)`: the rule of
    /// Mitsuba 0.5/0.6's beam radiance estimate (an area ratio; larger discs than `Knn`).
    AreaRatio,
}

impl RadiusRule {
    pub fn name(self) -> &'static str {
        match self {
            RadiusRule::Knn => "knn",
            RadiusRule::KnnExtrapolated => "knn-extrapolated",
            RadiusRule::AreaRatio => "area-ratio",
        }
    }
}

/// Where the numbers of camera samples or photon paths come from (extension keys
/// `integrator.sampler` and `integrator.photon_sampler`); see [`crate::sampler`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SampleSequence {
    /// Low-discrepancy: per-pixel Owen-scrambled Sobol (camera), scrambled Halton (photons).
    QuasiRandom,
    /// Independent PCG streams (what every sample used before; for comparisons).
    Independent,
}

/// `integrator.alpha`'s default: the asymptotically best ratio for the beam estimate's 2D
/// kernel (relMSE as `N^-2/3`, see [`crate::progressive`]), and the best of those measured on
/// docs/results.md's scenes.
pub const DEFAULT_ALPHA: f32 = 2.0 / 3.0;

/// `[integrator]`.
#[derive(Clone, Debug, PartialEq)]
pub struct IntegratorSettings {
    pub estimator: EstimatorKind,
    /// Photons to store in the volume map.
    pub volume_photons: usize,
    /// Photons to store on diffuse surfaces; 0 = no surface map.
    pub surface_photons: usize,
    /// Nearest neighbours for adaptive radii and the conventional estimate (>= 1).
    pub k: usize,
    /// > 0: fixed radius for every photon; 0: adaptive from the k-th nearest neighbour.
    pub radius: f32,
    /// Ray-marching step of the conventional estimator (> 0).
    pub step: f32,
    pub backend: Backend,
    /// Samples per pixel of the `path` estimator.
    pub path_spp: u32,
    /// Final-gather rays at the first diffuse hit of a camera path (photon-map estimators);
    /// 0 = read the surface photon map there directly. See [`crate::estimate::gather`].
    pub final_gather: u32,
    /// Ward's error bound `a` of the irradiance cache that shares final gathers between
    /// nearby first hits; 0 = no cache, every camera sample gathers. See
    /// [`crate::estimate::cache`].
    pub irradiance_cache: f32,
    pub kernel: Kernel,
    /// How adaptive radii (`radius = 0`) follow the k nearest photons.
    pub radius_rule: RadiusRule,
    /// Camera samples (and the `path` reference's first dimensions).
    pub sampler: SampleSequence,
    /// Photon paths.
    pub photon_sampler: SampleSequence,
    /// The radius reduction of a progressive render's passes, in (0, 1): pass `i + 1`'s
    /// kernel area is pass `i`'s times `(i + alpha) / (i + 1)` (Knaus and Zwicker 2011,
    /// eq. 15); see [`crate::progressive`]. Not a map setting (a single render ignores it).
    pub alpha: f32,
    /// Not a scene key: the radius factor of one progressive pass (1 for a single render),
    /// set by [`crate::progressive::pass_scene`]. Scales every volume photon's radius, the
    /// surface estimate's area (through its neighbour count) and the irradiance cache's
    /// error bound, so that bias and variance both vanish as passes accumulate.
    pub pass_scale: f32,
}

impl IntegratorSettings {
    /// The surface radiance estimate's neighbour count: `k` scaled by a progressive pass's
    /// area factor (`pass_scale^2`), since with the same photon count the k-th nearest
    /// neighbour's disc area is proportional to `k`; at least 2 (one photon inside the disc).
    pub fn surface_k(&self) -> usize {
        if self.pass_scale == 1.0 {
            return self.k;
        }
        let s2 = self.pass_scale as f64 * self.pass_scale as f64;
        ((self.k as f64 * s2).round() as usize).clamp(self.k.min(2), self.k)
    }
}

impl Default for IntegratorSettings {
    fn default() -> Self {
        IntegratorSettings {
            estimator: EstimatorKind::Beam,
            volume_photons: 1_000_000,
            surface_photons: 200_000,
            k: 50,
            radius: 0.0,
            step: 0.1,
            backend: Backend::Bbh,
            path_spp: 64,
            final_gather: 0,
            irradiance_cache: 0.0,
            kernel: Kernel::Constant,
            radius_rule: RadiusRule::Knn,
            sampler: SampleSequence::QuasiRandom,
            photon_sampler: SampleSequence::QuasiRandom,
            alpha: DEFAULT_ALPHA,
            pass_scale: 1.0,
        }
    }
}

/// `[[medium]]`: a homogeneous medium, or (with `density`) a heterogeneous one whose
/// coefficients are `sigma_a rho(p)`, `sigma_s rho(p)` (with an `albedo` grid, see there).
#[derive(Clone, Debug, PartialEq)]
pub struct MediumDesc {
    pub name: String,
    pub sigma_a: Rgb,
    pub sigma_s: Rgb,
    /// Henyey-Greenstein asymmetry in (-1, 1).
    pub g: f32,
    /// The box the medium fills; `None`: present only when `[scene] medium` names it. For a
    /// grid medium, the world box of its voxels.
    pub bounds: Option<Aabb>,
    /// The density grid (read and validated), placed in the scene.
    pub density: Option<std::sync::Arc<crate::medium::grid::GridMedium>>,
    /// A spatially varying albedo `a(p)` (with `density` only): then `sigma_s` holds the
    /// extinction per unit density, `sigma_a` is 0, and the medium's coefficients are
    /// `sigma_s(p) = a(p) sigma_s rho(p)`, `sigma_a(p) = (1 - a(p)) sigma_s rho(p)`.
    pub albedo: Option<std::sync::Arc<crate::medium::albedo::AlbedoGrid>>,
    /// The shape whose `interior` this medium is (`bounds` is then the shape's box): the
    /// medium fills the inside of that box, sphere or closed mesh.
    pub interior_of: Option<usize>,
}

#[derive(Clone, Debug, PartialEq)]
pub enum MaterialKind {
    /// Lambertian reflection of `reflectance` (a colour or a texture).
    Diffuse { reflectance: SurfaceColour },
    /// Oren-Nayar reflection (`type = "diffuse"` with a `roughness`): Lambertian
    /// microfacets of RMS slope `alpha`, the full model or (`fast`) its qualitative form.
    RoughDiffuse {
        reflectance: SurfaceColour,
        alpha: f32,
        fast: bool,
    },
    /// Perfect specular reflection scaled by `reflectance`.
    Mirror { reflectance: SurfaceColour },
    /// Smooth glass of index `ior` inside, its reflection and transmission tinted.
    Dielectric { ior: f32, tint: DielectricTint },
    /// A thin glass slab (`type = "thindielectric"`): reflection and straight transmission.
    ThinDielectric { ior: f32, tint: DielectricTint },
    /// A metal (`type = "conductor"`): Fresnel reflectance of the complex index `eta + i k`
    /// (relative to the outside) times `specular_reflectance`; a mirror when `roughness` is
    /// `None`, else a microfacet surface (Walter et al. 2007).
    Conductor {
        eta: Rgb,
        k: Rgb,
        specular_reflectance: SurfaceColour,
        roughness: Option<Roughness>,
    },
    /// Frosted glass (`type = "roughdielectric"`): Walter et al.'s microfacet reflection and
    /// refraction, index `ior` inside.
    RoughDielectric {
        ior: f32,
        roughness: Roughness,
        tint: DielectricTint,
    },
    /// Mitsuba's `plastic` and `roughplastic` (`type = "plastic"`): a dielectric coating of
    /// index `ior` (smooth, or microfacet with `roughness`) over a diffuse base of
    /// `reflectance`; the coating's reflection scaled by `specular_reflectance`.
    Plastic {
        ior: f32,
        reflectance: SurfaceColour,
        specular_reflectance: Rgb,
        roughness: Option<Roughness>,
    },
}

/// The factors of a dielectric's reflection and transmission (Mitsuba's
/// `specular_reflectance` and `specular_transmittance`): white for clear glass; other
/// colours tint it (not physical, as in Mitsuba: an artist's control).
#[derive(Clone, Debug, PartialEq)]
pub struct DielectricTint {
    pub reflectance: SurfaceColour,
    pub transmittance: SurfaceColour,
}

impl DielectricTint {
    /// Clear glass.
    pub fn clear() -> DielectricTint {
        DielectricTint {
            reflectance: SurfaceColour::Constant(Rgb::ONE),
            transmittance: SurfaceColour::Constant(Rgb::ONE),
        }
    }

    pub fn is_textured(&self) -> bool {
        self.reflectance.is_textured() || self.transmittance.is_textured()
    }
}

/// A microfacet distribution's kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MicrofacetKind {
    Ggx,
    Beckmann,
}

/// The roughness of a microfacet surface: `alpha` along the surface's two tangents (equal:
/// isotropic), in (0, 1]-ish (Mitsuba's and pbrt's `alpha`, the RMS slope for Beckmann).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Roughness {
    pub distribution: MicrofacetKind,
    pub alpha_u: f32,
    pub alpha_v: f32,
}

impl MaterialKind {
    /// True when a colour of the material is a texture.
    pub fn is_textured(&self) -> bool {
        match self {
            MaterialKind::Diffuse { reflectance }
            | MaterialKind::Mirror { reflectance }
            | MaterialKind::RoughDiffuse { reflectance, .. } => reflectance.is_textured(),
            MaterialKind::Conductor {
                specular_reflectance,
                ..
            } => specular_reflectance.is_textured(),
            MaterialKind::Plastic { reflectance, .. } => reflectance.is_textured(),
            MaterialKind::Dielectric { tint, .. }
            | MaterialKind::ThinDielectric { tint, .. }
            | MaterialKind::RoughDielectric { tint, .. } => tint.is_textured(),
        }
    }

    /// True for materials with a diffuse part, where photons are stored and read: `diffuse`
    /// and the base of `plastic` (with a reflectance above 0).
    pub fn has_diffuse_part(&self) -> bool {
        match self {
            MaterialKind::Diffuse { reflectance }
            | MaterialKind::RoughDiffuse { reflectance, .. }
            | MaterialKind::Plastic { reflectance, .. } => reflectance.max().max_element() > 0.0,
            _ => false,
        }
    }

    /// The type's name as the scene format spells it.
    pub fn type_name(&self) -> &'static str {
        match self {
            MaterialKind::Diffuse { .. } => "diffuse",
            MaterialKind::RoughDiffuse { .. } => "diffuse (rough)",
            MaterialKind::Mirror { .. } => "mirror",
            MaterialKind::Dielectric { .. } => "dielectric",
            MaterialKind::ThinDielectric { .. } => "thindielectric",
            MaterialKind::Conductor {
                roughness: None, ..
            } => "conductor",
            MaterialKind::Conductor { .. } => "conductor (rough)",
            MaterialKind::RoughDielectric { .. } => "roughdielectric",
            MaterialKind::Plastic {
                roughness: None, ..
            } => "plastic",
            MaterialKind::Plastic { .. } => "plastic (rough)",
        }
    }
}

/// `[[material]]`.
#[derive(Clone, Debug, PartialEq)]
pub struct MaterialDesc {
    pub name: String,
    pub kind: MaterialKind,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Geometry {
    /// Parallelogram `origin + a edge_u + b edge_v`, `a, b in [0, 1]`, normal `edge_u x edge_v`.
    Quad {
        origin: Vec3,
        edge_u: Vec3,
        edge_v: Vec3,
    },
    /// Axis-aligned box, normals outwards.
    Box { min: Vec3, max: Vec3 },
    /// Sphere, normals outwards.
    Sphere { center: Vec3, radius: f32 },
    /// Triangle mesh with its transform already applied.
    Mesh {
        positions: Vec<Vec3>,
        indices: Vec<[u32; 3]>,
        /// Per-vertex shading normals (unit, or zero where the file's was unusable), or
        /// empty: the faces' normals (`face_normals = true`, or a file without normals).
        normals: Vec<Vec3>,
        /// Per-vertex texture coordinates (Mitsuba's orientation: `v = 0` at an image's top
        /// row), or empty.
        uvs: Vec<[f32; 2]>,
        /// The mesh file; empty for an inline mesh (or one built in memory).
        file: PathBuf,
    },
}

/// `[[shape]]`.
#[derive(Clone, Debug, PartialEq)]
pub struct ShapeDesc {
    pub geometry: Geometry,
    /// Index into `Scene::materials`; `None`: black (a pure emitter or absorber).
    pub material: Option<usize>,
    /// One-sided emitted radiance along the normal; non-zero makes the shape an area light.
    pub emission: Rgb,
    /// The medium inside the shape (a box, sphere or closed mesh), if any.
    pub interior: Option<usize>,
    /// The medium declared outside it: checked to be the one around it (media are where
    /// they are, not where rays have been).
    pub exterior: Option<usize>,
}

impl ShapeDesc {
    /// A shape without material that bounds a medium: no surface at all (Mitsuba's `null`
    /// BSDF), crossed by every ray without an event.
    pub fn is_boundary_only(&self) -> bool {
        self.material.is_none()
            && (self.interior.is_some() || self.exterior.is_some())
            && self.emission == Rgb::ZERO
    }
}

/// `[[light]]`.
#[derive(Clone, Debug, PartialEq)]
pub enum LightDesc {
    /// Isotropic point light, `intensity` in W/sr.
    Point { position: Vec3, intensity: Rgb },
    /// Spot light aimed at `to`: full intensity inside `falloff_start_deg`, smooth falloff to
    /// zero at `cone_deg` (half-angles).
    Spot {
        position: Vec3,
        to: Vec3,
        intensity: Rgb,
        cone_deg: f32,
        falloff_start_deg: f32,
    },
    /// A light at infinity (`type = "directional"` or `"sun"`): light travelling along the
    /// unit `direction` with `irradiance` (W/m^2) on a surface facing it, from a cone of
    /// half-angle `angle_deg` around it (0: a single direction; the sun's disc: 0.2666).
    Distant {
        direction: Vec3,
        irradiance: Rgb,
        angle_deg: f32,
    },
    /// A uniform environment (`type = "constant"`): `radiance` (W/m^2/sr) from every
    /// direction, seen by rays that escape the scene.
    Environment { radiance: Rgb },
    /// An environment map (`type = "envmap"`): the radiance of a lat-long image (times its
    /// `scale`, turned by its rotation), read and validated.
    EnvironmentMap {
        map: std::sync::Arc<crate::light::envmap::EnvMap>,
    },
}

/// A scene that cannot be used, with where and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SceneError {
    pub file: PathBuf,
    /// 1-based line and column, where the parser knows them.
    pub location: Option<(usize, usize)>,
    /// Dotted key path, e.g. `medium.0.g` or `render.width`; for a Mitsuba scene, the XML
    /// element (`<float name="g">`), with the key in the reason.
    pub key: String,
    pub reason: String,
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some((line, col)) = self.location {
            write!(f, ":{line}:{col}")?;
        }
        if self.key.is_empty() {
            write!(f, ": {}", self.reason)
        } else {
            write!(f, ": `{}`: {}", self.key, self.reason)
        }
    }
}

impl std::error::Error for SceneError {}
