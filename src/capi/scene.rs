//! `beamrad_scene`: a scene loaded from a file (committed at once) or built from memory
//! (`beamrad_scene_new`, then `*_set_*` / `*_add_*` calls, then `beamrad_scene_commit`).
//!
//! A scene under construction is a [`SceneBuilder`] behind a `Mutex` (edits from several
//! threads are serialised, in whatever order they arrive); a committed scene is an immutable
//! `Arc<Scene>` that any number of threads may prepare.

use std::ffi::c_char;
use std::path::Path;
use std::sync::{Arc, Mutex, MutexGuard};

use crate::math::{Aabb, Vec3};
use crate::scene::{
    parse_str, Backend, CameraDesc, DielectricTint, EstimatorKind, IntegratorSettings, Kernel,
    LightDesc, MaterialDesc, MaterialKind, MediumDesc, MicrofacetKind, Override, RenderSettings,
    Roughness, Scene, SurfaceColour, MAX_COUNT,
};

use super::builder::{scene_error, EnvMapSource, MeshShape, SceneBuilder, IN_MEMORY};
use super::error::{guard, ApiError, ApiResult, ErrorCode};
use super::handle::{borrow, new_handle, ref_count, release, retain};
use super::{c_str, opt_c_str, slice, vec3, vec3_or, write_out};
use crate::medium::albedo::AlbedoGrid;
use crate::medium::grid::{box_transform, DensityGrid, GridLoadError, GridMedium, Interpolation};
use glam::DMat4;

enum SceneState {
    Building(Box<SceneBuilder>),
    Committed(Arc<Scene>),
}

/// The object behind a `beamrad_scene*`.
pub struct SceneHandle {
    state: Mutex<SceneState>,
}

impl SceneHandle {
    fn lock(&self) -> MutexGuard<'_, SceneState> {
        // A panic while holding the lock leaves a builder at worst half-edited; it is still
        // a well-formed value that commit validates, so poisoning need not spread.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The builder, or an error when the scene is already committed.
    fn edit<R>(&self, f: impl FnOnce(&mut SceneBuilder) -> ApiResult<R>) -> ApiResult<R> {
        match &mut *self.lock() {
            SceneState::Building(b) => f(b),
            SceneState::Committed(_) => Err(ApiError::wrong_state(
                "the scene is committed (or was loaded from a file) and can no longer be edited",
            )),
        }
    }

    /// The validated scene, or an error when it is still under construction.
    pub(crate) fn committed(&self) -> ApiResult<Arc<Scene>> {
        match &*self.lock() {
            SceneState::Committed(s) => Ok(s.clone()),
            SceneState::Building(_) => Err(ApiError::wrong_state(
                "the scene is not committed: call beamrad_scene_commit first",
            )),
        }
    }
}

/// `beamrad_render_settings`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderSettingsC {
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    pub max_depth: u32,
    pub seed: u64,
}

/// `beamrad_integrator_settings`; the enums are C `int`s, range-checked on use.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IntegratorSettingsC {
    pub estimator: i32,
    pub backend: i32,
    pub kernel: i32,
    pub path_spp: u32,
    pub volume_photons: u64,
    pub surface_photons: u64,
    pub k: u64,
    pub radius: f32,
    pub step: f32,
}

fn enum_value<T: Copy>(value: i32, what: &str, values: &[(i32, T)]) -> ApiResult<T> {
    values
        .iter()
        .find(|(v, _)| *v == value)
        .map(|(_, t)| *t)
        .ok_or_else(|| ApiError::invalid(format!("{value} is not a valid {what}")))
}

/// A count from C, checked against `lo..=MAX_COUNT` with the value the caller passed (the
/// TOML the builder validates with stops at `i64::MAX`, so it would report another number).
fn count(n: u64, lo: u64, key: &str, arg: &str) -> ApiResult<usize> {
    match usize::try_from(n) {
        Ok(c) if n >= lo && c <= MAX_COUNT => Ok(c),
        _ => Err(ApiError::new(
            ErrorCode::Scene,
            format!(
                "{IN_MEMORY}: `{key}`: must be in {lo}..={MAX_COUNT}, found {n} (argument `{arg}`)"
            ),
        )),
    }
}

fn get_handle<'a>(scene: *const SceneHandle) -> ApiResult<&'a SceneHandle> {
    // SAFETY: the header's contract: a scene handle is NULL or live during the call.
    unsafe { borrow(scene, "scene") }
}

/// The reference count of a scene handle (for tests of retain/release; not exported to C).
///
/// # Safety
/// `scene` is a live handle.
#[doc(hidden)]
pub unsafe fn scene_ref_count(scene: *const SceneHandle) -> usize {
    // SAFETY: forwarded contract.
    unsafe { ref_count(scene) }
}

/// The validated scene behind a committed handle, `None` before the commit (for tests that
/// compare what the C API built with a scene file's; not exported to C).
///
/// # Safety
/// `scene` is a live handle.
#[doc(hidden)]
pub unsafe fn committed_scene(scene: *const SceneHandle) -> Option<Arc<Scene>> {
    // SAFETY: forwarded contract.
    let handle = unsafe { borrow(scene, "scene") }.ok()?;
    handle.committed().ok()
}

/// `beamrad_scene_load`: reads and validates a scene file (TOML, or Mitsuba XML by its
/// extension or content), with optional `--set`-style overrides (`keys[i] = values[i]`, e.g.
/// `"integrator.volume_photons"`, `"200000"`; a key `"$name"` sets a Mitsuba parameter).
///
/// # Safety
/// `path` is a C string; `keys` and `values` point to `override_count` C strings each (may be
/// NULL when the count is 0); `out` is writable.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_load(
    path: *const c_char,
    keys: *const *const c_char,
    values: *const *const c_char,
    override_count: usize,
    out: *mut *mut SceneHandle,
) -> ErrorCode {
    guard(|| {
        super::check_ptr(out.cast_const(), "out")?;
        // SAFETY: the header's contract for `path`.
        let path = Path::new(unsafe { c_str(path, "path") }?);
        let mut overrides = Vec::with_capacity(override_count.min(1024));
        if override_count > 0 {
            // SAFETY: the header's contract: `override_count` pointers each.
            let (keys, values) = unsafe {
                (
                    slice(keys, override_count, "keys")?,
                    slice(values, override_count, "values")?,
                )
            };
            for (i, (&k, &v)) in keys.iter().zip(values).enumerate() {
                // SAFETY: each entry is a C string by the header's contract (NULL refused).
                let (key, value) = unsafe {
                    (
                        c_str(k, &format!("keys[{i}]"))?,
                        c_str(v, &format!("values[{i}]"))?,
                    )
                };
                if key.trim().is_empty() {
                    return Err(ApiError::invalid(format!("keys[{i}] is empty")));
                }
                overrides.push(Override {
                    key: key.trim().to_string(),
                    value: value.trim().to_string(),
                });
            }
        }
        // Read here rather than in `scene::load` so that an unreadable file is an I/O error
        // and everything the parser refuses is a scene error.
        let text = std::fs::read_to_string(path).map_err(|e| {
            ApiError::new(
                ErrorCode::Io,
                format!("{}: cannot read the scene file: {e}", path.display()),
            )
        })?;
        let scene = parse_str(&text, path, &overrides)?;
        let handle = new_handle(SceneHandle {
            state: Mutex::new(SceneState::Committed(Arc::new(scene))),
        });
        // SAFETY: `out` checked non-NULL and aligned above.
        unsafe { out.write(handle) };
        Ok(())
    })
}

/// `beamrad_scene_new`: an empty scene under construction.
///
/// # Safety
/// `out` is NULL (an error) or writable.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_new(out: *mut *mut SceneHandle) -> ErrorCode {
    guard(|| {
        super::check_ptr(out.cast_const(), "out")?;
        let handle = new_handle(SceneHandle {
            state: Mutex::new(SceneState::Building(Box::default())),
        });
        // SAFETY: checked above.
        unsafe { write_out(out, handle, "out") }
    })
}

/// `beamrad_scene_retain`.
///
/// # Safety
/// `scene` is NULL (an error) or a live handle.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_retain(scene: *mut SceneHandle) -> ErrorCode {
    // SAFETY: forwarded contract.
    guard(|| unsafe { retain(scene.cast_const(), "scene") })
}

/// `beamrad_scene_release`.
///
/// # Safety
/// `scene` is NULL (an error) or a live handle whose reference the caller gives up.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_release(scene: *mut SceneHandle) -> ErrorCode {
    // SAFETY: forwarded contract.
    guard(|| unsafe { release(scene.cast_const(), "scene") })
}

/// `beamrad_render_settings_default`: `width = height = 0` (to be set), `spp = 1`,
/// `max_depth = 16`, `seed = 0`.
///
/// # Safety
/// `out` is NULL (an error) or writable.
#[no_mangle]
pub unsafe extern "C" fn beamrad_render_settings_default(out: *mut RenderSettingsC) -> ErrorCode {
    guard(|| {
        let d = RenderSettingsC {
            width: 0,
            height: 0,
            spp: 1,
            max_depth: 16,
            seed: 0,
        };
        // SAFETY: forwarded contract.
        unsafe { write_out(out, d, "out") }
    })
}

/// `beamrad_integrator_settings_default`: the scene file's defaults.
///
/// # Safety
/// `out` is NULL (an error) or writable.
#[no_mangle]
pub unsafe extern "C" fn beamrad_integrator_settings_default(
    out: *mut IntegratorSettingsC,
) -> ErrorCode {
    guard(|| {
        let d = IntegratorSettings::default();
        let c = IntegratorSettingsC {
            estimator: d.estimator as i32,
            backend: d.backend as i32,
            kernel: d.kernel as i32,
            path_spp: d.path_spp,
            volume_photons: d.volume_photons as u64,
            surface_photons: d.surface_photons as u64,
            k: d.k as u64,
            radius: d.radius,
            step: d.step,
        };
        // SAFETY: forwarded contract.
        unsafe { write_out(out, c, "out") }
    })
}

/// `beamrad_scene_set_render`.
///
/// # Safety
/// `scene` is NULL or live; `settings` is NULL or readable.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_set_render(
    scene: *mut SceneHandle,
    settings: *const RenderSettingsC,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        // SAFETY: forwarded contract (one struct).
        let s = unsafe { slice(settings, 1, "settings") }?[0];
        let render = RenderSettings {
            width: s.width,
            height: s.height,
            spp: s.spp,
            seed: s.seed,
            max_depth: s.max_depth,
        };
        scene.edit(|b| Ok(b.set_render(render)?))
    })
}

/// `beamrad_scene_set_camera`: `up` may be NULL for `[0, 1, 0]`.
///
/// # Safety
/// `scene` is NULL or live; `from`, `to` are `float[3]`; `up` is NULL or `float[3]`.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_set_camera(
    scene: *mut SceneHandle,
    from: *const f32,
    to: *const f32,
    up: *const f32,
    fov_deg: f32,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        // SAFETY: forwarded contract.
        let camera = unsafe {
            CameraDesc {
                from: vec3(from, "from")?,
                to: vec3(to, "to")?,
                up: vec3_or(up, Vec3::Y, "up")?,
                fov_deg,
            }
        };
        scene.edit(|b| Ok(b.set_camera(camera)?))
    })
}

/// `beamrad_scene_set_integrator`.
///
/// # Safety
/// `scene` is NULL or live; `settings` is NULL or readable.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_set_integrator(
    scene: *mut SceneHandle,
    settings: *const IntegratorSettingsC,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        // SAFETY: forwarded contract (one struct).
        let s = unsafe { slice(settings, 1, "settings") }?[0];
        let integrator = IntegratorSettings {
            estimator: enum_value(
                s.estimator,
                "beamrad_estimator",
                &[
                    (0, EstimatorKind::Beam),
                    (1, EstimatorKind::Conventional),
                    (2, EstimatorKind::Path),
                ],
            )?,
            volume_photons: count(
                s.volume_photons,
                0,
                "integrator.volume_photons",
                "settings->volume_photons",
            )?,
            surface_photons: count(
                s.surface_photons,
                0,
                "integrator.surface_photons",
                "settings->surface_photons",
            )?,
            k: count(s.k, 1, "integrator.k", "settings->k")?,
            radius: s.radius,
            step: s.step,
            backend: enum_value(
                s.backend,
                "beamrad_backend",
                &[(0, Backend::Bbh), (1, Backend::Embree), (2, Backend::Brute)],
            )?,
            path_spp: s.path_spp,
            kernel: enum_value(
                s.kernel,
                "beamrad_kernel",
                &[(0, Kernel::Constant), (1, Kernel::Biweight)],
            )?,
            // Not in the C struct (its layout is the ABI): hosts get the library's default.
            radius_rule: IntegratorSettings::default().radius_rule,
            sampler: IntegratorSettings::default().sampler,
            photon_sampler: IntegratorSettings::default().photon_sampler,
            alpha: IntegratorSettings::default().alpha,
            pass_scale: 1.0,
            // Their own calls (beamrad_scene_set_final_gather and
            // beamrad_scene_set_irradiance_cache), kept across this one.
            final_gather: IntegratorSettings::default().final_gather,
            irradiance_cache: IntegratorSettings::default().irradiance_cache,
        };
        scene.edit(|b| {
            let (final_gather, irradiance_cache) =
                (b.integrator.final_gather, b.integrator.irradiance_cache);
            Ok(b.set_integrator(IntegratorSettings {
                final_gather,
                irradiance_cache,
                ..integrator
            })?)
        })
    })
}

/// `beamrad_scene_set_final_gather`: `integrator.final_gather`, a call of its own so that
/// `beamrad_integrator_settings` keeps its layout.
///
/// # Safety
/// `scene` is NULL or live.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_set_final_gather(
    scene: *mut SceneHandle,
    final_gather: u32,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        scene.edit(|b| Ok(b.set_final_gather(final_gather)?))
    })
}

/// `beamrad_scene_set_irradiance_cache`: `integrator.irradiance_cache` (Ward's error bound
/// `a` in `[0, 1]`, 0 = no cache; nothing without `final_gather > 0`), a call of its own like
/// `beamrad_scene_set_final_gather`.
///
/// # Safety
/// `scene` is NULL or live.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_set_irradiance_cache(
    scene: *mut SceneHandle,
    error: f32,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        scene.edit(|b| Ok(b.set_irradiance_cache(error)?))
    })
}

/// `beamrad_scene_add_material`: `reflectance` for diffuse and mirror (NULL for dielectric),
/// `ior` for dielectric (ignored otherwise).
///
/// # Safety
/// `scene` is NULL or live; `name` a C string; `reflectance` NULL or `float[3]`.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_add_material(
    scene: *mut SceneHandle,
    name: *const c_char,
    material_type: i32,
    reflectance: *const f32,
    ior: f32,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        // SAFETY: forwarded contract.
        let name = unsafe { c_str(name, "name") }?.to_string();
        let ty = enum_value(
            material_type,
            "beamrad_material_type",
            &[(0, 0), (1, 1), (2, 2), (3, 3)],
        )?;
        // SAFETY: the header's contract for `reflectance` (NULL is refused by `vec3`).
        let reflectance = || unsafe { vec3(reflectance, "reflectance") };
        let kind = match ty {
            0 => MaterialKind::Diffuse {
                reflectance: reflectance()?.into(),
            },
            1 => MaterialKind::Mirror {
                reflectance: reflectance()?.into(),
            },
            2 => MaterialKind::Dielectric {
                ior,
                tint: DielectricTint::clear(),
            },
            _ => MaterialKind::ThinDielectric {
                ior,
                tint: DielectricTint::clear(),
            },
        };
        scene.edit(|b| Ok(b.add_material(MaterialDesc { name, kind })?))
    })
}

/// The distribution of a `beamrad_microfacet` (a C `int`).
fn microfacet(value: i32) -> ApiResult<MicrofacetKind> {
    enum_value(
        value,
        "beamrad_microfacet",
        &[(0, MicrofacetKind::Ggx), (1, MicrofacetKind::Beckmann)],
    )
}

/// A microfacet roughness from C. Its values are the parser's to check (the builder writes
/// them as `roughness = [alpha_u, alpha_v]`; `[0, 0]` reads as smooth where that is allowed).
fn roughness(alpha_u: f32, alpha_v: f32, distribution: i32) -> ApiResult<Roughness> {
    Ok(Roughness {
        distribution: microfacet(distribution)?,
        alpha_u,
        alpha_v,
    })
}

/// `beamrad_scene_add_conductor`: the file's `type = "conductor"` with `eta` and `k`,
/// `specular_reflectance` (NULL: white) and `roughness = [alpha_u, alpha_v]` (0, 0: a smooth
/// metal) with its `distribution`.
///
/// # Safety
/// `scene` is NULL or live; `name` a C string; `eta`, `k` `float[3]`; `specular_reflectance`
/// NULL or `float[3]`.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_add_conductor(
    scene: *mut SceneHandle,
    name: *const c_char,
    eta: *const f32,
    k: *const f32,
    specular_reflectance: *const f32,
    alpha_u: f32,
    alpha_v: f32,
    distribution: i32,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        // SAFETY: forwarded contract.
        let (name, eta, k, specular_reflectance) = unsafe {
            (
                c_str(name, "name")?.to_string(),
                vec3(eta, "eta")?,
                vec3(k, "k")?,
                vec3_or(specular_reflectance, Vec3::ONE, "specular_reflectance")?,
            )
        };
        let kind = MaterialKind::Conductor {
            eta,
            k,
            specular_reflectance: SurfaceColour::Constant(specular_reflectance),
            roughness: Some(roughness(alpha_u, alpha_v, distribution)?),
        };
        scene.edit(|b| Ok(b.add_material(MaterialDesc { name, kind })?))
    })
}

/// `beamrad_scene_add_rough_dielectric`: the file's `type = "roughdielectric"`, frosted glass
/// of index `ior` with `roughness = [alpha_u, alpha_v]` (above 0) and its `distribution`.
///
/// # Safety
/// `scene` is NULL or live; `name` a C string.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_add_rough_dielectric(
    scene: *mut SceneHandle,
    name: *const c_char,
    ior: f32,
    alpha_u: f32,
    alpha_v: f32,
    distribution: i32,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        // SAFETY: forwarded contract.
        let name = unsafe { c_str(name, "name") }?.to_string();
        let kind = MaterialKind::RoughDielectric {
            ior,
            roughness: roughness(alpha_u, alpha_v, distribution)?,
            tint: DielectricTint::clear(),
        };
        scene.edit(|b| Ok(b.add_material(MaterialDesc { name, kind })?))
    })
}

/// `beamrad_scene_add_plastic`: the file's `type = "plastic"`, a coating of index `ior` over a
/// diffuse base of `reflectance`, `specular_reflectance` (NULL: white) and `roughness =
/// [alpha_u, alpha_v]` (0, 0: a smooth coating) with its `distribution`.
///
/// # Safety
/// `scene` is NULL or live; `name` a C string; `reflectance` `float[3]`;
/// `specular_reflectance` NULL or `float[3]`.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_add_plastic(
    scene: *mut SceneHandle,
    name: *const c_char,
    ior: f32,
    reflectance: *const f32,
    specular_reflectance: *const f32,
    alpha_u: f32,
    alpha_v: f32,
    distribution: i32,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        // SAFETY: forwarded contract.
        let (name, reflectance, specular_reflectance) = unsafe {
            (
                c_str(name, "name")?.to_string(),
                vec3(reflectance, "reflectance")?,
                vec3_or(specular_reflectance, Vec3::ONE, "specular_reflectance")?,
            )
        };
        let kind = MaterialKind::Plastic {
            ior,
            reflectance: SurfaceColour::Constant(reflectance),
            specular_reflectance,
            roughness: Some(roughness(alpha_u, alpha_v, distribution)?),
        };
        scene.edit(|b| Ok(b.add_material(MaterialDesc { name, kind })?))
    })
}

/// Copies a flat C array of triples into a `Vec` (one `f` per triple), reporting an
/// allocation failure as out-of-memory rather than aborting.
fn copy_triples<T: Copy, U>(src: &[T], f: impl Fn(&[T]) -> U, what: &str) -> ApiResult<Vec<U>> {
    let n = src.len() / 3;
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| {
        ApiError::new(
            ErrorCode::OutOfMemory,
            format!("cannot allocate a copy of `{what}` ({n} triples)"),
        )
    })?;
    v.extend(src.chunks_exact(3).map(f));
    Ok(v)
}

/// `beamrad_scene_add_mesh`: `vertex_count` xyz triples and `triangle_count` index triples,
/// copied; checked at once with the mesh-file rules.
///
/// # Safety
/// `scene` is NULL or live; `vertices` holds `3 * vertex_count` floats, `indices`
/// `3 * triangle_count` uint32s; `material` is NULL or a C string; `emission` NULL or
/// `float[3]`.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_add_mesh(
    scene: *mut SceneHandle,
    vertices: *const f32,
    vertex_count: usize,
    indices: *const u32,
    triangle_count: usize,
    material: *const c_char,
    emission: *const f32,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        // Embree names vertices and triangles with 32-bit ids.
        for (n, what) in [
            (vertex_count, "vertex_count"),
            (triangle_count, "triangle_count"),
        ] {
            if n > u32::MAX as usize {
                return Err(ApiError::invalid(format!(
                    "`{what}` is {n}: a mesh holds at most {} (32-bit ids)",
                    u32::MAX
                )));
            }
        }
        let triples = |n: usize, what: &str| {
            n.checked_mul(3)
                .ok_or_else(|| ApiError::invalid(format!("`{what}` has an impossible count {n}")))
        };
        // SAFETY: forwarded contract (the counts are of triples).
        let (v, i, material, emission) = unsafe {
            (
                slice(vertices, triples(vertex_count, "vertices")?, "vertices")?,
                slice(indices, triples(triangle_count, "indices")?, "indices")?,
                opt_c_str(material, "material")?.map(str::to_string),
                vec3_or(emission, Vec3::ZERO, "emission")?,
            )
        };
        let mesh = MeshShape {
            positions: copy_triples(v, |c| Vec3::new(c[0], c[1], c[2]), "vertices")?,
            indices: copy_triples(i, |c| [c[0], c[1], c[2]], "indices")?,
            material,
            emission,
        };
        scene.edit(|b| Ok(b.add_mesh(mesh)?))
    })
}

/// `beamrad_scene_add_point_light`: intensity in W/sr.
///
/// # Safety
/// `scene` is NULL or live; `position` and `intensity` are `float[3]`.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_add_point_light(
    scene: *mut SceneHandle,
    position: *const f32,
    intensity: *const f32,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        // SAFETY: forwarded contract.
        let light = unsafe {
            LightDesc::Point {
                position: vec3(position, "position")?,
                intensity: vec3(intensity, "intensity")?,
            }
        };
        scene.edit(|b| Ok(b.add_light(light)?))
    })
}

/// `beamrad_scene_add_spot_light`: half-angles in degrees, `falloff_start_deg <= cone_deg`.
///
/// # Safety
/// `scene` is NULL or live; `position`, `to` and `intensity` are `float[3]`.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_add_spot_light(
    scene: *mut SceneHandle,
    position: *const f32,
    to: *const f32,
    intensity: *const f32,
    cone_deg: f32,
    falloff_start_deg: f32,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        // SAFETY: forwarded contract.
        let light = unsafe {
            LightDesc::Spot {
                position: vec3(position, "position")?,
                to: vec3(to, "to")?,
                intensity: vec3(intensity, "intensity")?,
                cone_deg,
                falloff_start_deg,
            }
        };
        scene.edit(|b| Ok(b.add_light(light)?))
    })
}

/// `beamrad_scene_add_distant_light`: a directional light (`angle_deg = 0`) or a sun of that
/// angular radius, irradiance in W/m^2 (see [`crate::light`] for how it enters the scene).
///
/// # Safety
/// `scene` is NULL or live; `direction` and `irradiance` are `float[3]`.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_add_distant_light(
    scene: *mut SceneHandle,
    direction: *const f32,
    irradiance: *const f32,
    angle_deg: f32,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        if !(0.0..90.0).contains(&angle_deg) {
            return Err(ApiError::invalid(format!(
                "`angle_deg` = {angle_deg}: expected 0 (directional) or an angular radius in (0, 90) degrees"
            )));
        }
        // SAFETY: forwarded contract.
        let light = unsafe {
            LightDesc::Distant {
                direction: vec3(direction, "direction")?,
                irradiance: vec3(irradiance, "irradiance")?,
                angle_deg,
            }
        };
        scene.edit(|b| Ok(b.add_light(light)?))
    })
}

/// `beamrad_scene_add_constant_environment`: radiance in W/(m^2 sr) from every direction.
///
/// # Safety
/// `scene` is NULL or live; `radiance` is `float[3]`.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_add_constant_environment(
    scene: *mut SceneHandle,
    radiance: *const f32,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        // SAFETY: forwarded contract.
        let radiance = unsafe { vec3(radiance, "radiance") }?;
        scene.edit(|b| {
            one_environment(b)?;
            Ok(b.add_light(LightDesc::Environment { radiance })?)
        })
    })
}

/// Refuses a second environment light (constant or map): the scene file allows one, and a
/// scene cannot drop the first again.
fn one_environment(b: &SceneBuilder) -> ApiResult {
    match b.environment() {
        Some(i) => Err(ApiError::invalid(format!(
            "the scene has an environment already (`light.{i}`): at most one, constant or map \
             (add their radiances)"
        ))),
        None => Ok(()),
    }
}

/// `beamrad_scene_add_environment_map`: the file's `type = "envmap"` with `file = path`,
/// `scale` and, when `rotation_axis` is not NULL, `transform = { rotate = [x, y, z,
/// rotation_deg] }`; the image is read (and checked) by the scene parser, here, once.
///
/// # Safety
/// `scene` is NULL or live; `path` a C string; `rotation_axis` NULL or `float[3]`.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_add_environment_map(
    scene: *mut SceneHandle,
    path: *const c_char,
    scale: f32,
    rotation_axis: *const f32,
    rotation_deg: f32,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        // SAFETY: forwarded contract.
        let (file, axis) = unsafe {
            (
                c_str(path, "path")?.to_string(),
                if rotation_axis.is_null() {
                    None
                } else {
                    Some(vec3(rotation_axis, "rotation_axis")?)
                },
            )
        };
        let source = EnvMapSource {
            file,
            scale,
            rotate: axis.map(|a| [a.x, a.y, a.z, rotation_deg]),
        };
        scene.edit(|b| {
            one_environment(b)?;
            Ok(b.add_environment_map(&source)?)
        })
    })
}

/// `beamrad_scene_add_medium`: homogeneous; `bounds_min`/`bounds_max` both NULL (unbounded:
/// present only as the global medium) or both `float[3]`.
///
/// # Safety
/// `scene` is NULL or live; `name` a C string; `sigma_a`, `sigma_s` `float[3]`; the bounds
/// NULL or `float[3]`.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_add_medium(
    scene: *mut SceneHandle,
    name: *const c_char,
    sigma_a: *const f32,
    sigma_s: *const f32,
    g: f32,
    bounds_min: *const f32,
    bounds_max: *const f32,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        let bounds = match (bounds_min.is_null(), bounds_max.is_null()) {
            (true, true) => None,
            // SAFETY: forwarded contract.
            (false, false) => Some(unsafe {
                Aabb::new(
                    vec3(bounds_min, "bounds_min")?,
                    vec3(bounds_max, "bounds_max")?,
                )
            }),
            _ => {
                return Err(ApiError::invalid(
                    "`bounds_min` and `bounds_max` must be both NULL (unbounded) or both set",
                ))
            }
        };
        // SAFETY: forwarded contract.
        let medium = unsafe {
            MediumDesc {
                name: c_str(name, "name")?.to_string(),
                sigma_a: vec3(sigma_a, "sigma_a")?,
                sigma_s: vec3(sigma_s, "sigma_s")?,
                g,
                bounds,
                density: None,
                albedo: None,
                interior_of: None,
            }
        };
        scene.edit(|b| Ok(b.add_medium(medium)?))
    })
}

/// The interpolation of a `beamrad_interpolation` (a C `int`).
fn interpolation(value: i32) -> ApiResult<Interpolation> {
    match value {
        0 => Ok(Interpolation::Trilinear),
        1 => Ok(Interpolation::Nearest),
        v => Err(ApiError::invalid(format!(
            "`interpolation` = {v}: expected BEAMRAD_INTERPOLATION_TRILINEAR (0) or BEAMRAD_INTERPOLATION_NEAREST (1)"
        ))),
    }
}

/// A grid medium's description, its grid already placed.
///
/// # Safety
/// `name` a C string; `sigma_a`, `sigma_s` `float[3]`.
unsafe fn grid_medium(
    name: *const c_char,
    sigma_a: *const f32,
    sigma_s: *const f32,
    g: f32,
    grid: GridMedium,
) -> ApiResult<MediumDesc> {
    // SAFETY: forwarded contract.
    unsafe {
        Ok(MediumDesc {
            name: c_str(name, "name")?.to_string(),
            sigma_a: vec3(sigma_a, "sigma_a")?,
            sigma_s: vec3(sigma_s, "sigma_s")?,
            g,
            bounds: Some(grid.world_bounds),
            density: Some(Arc::new(grid)),
            albedo: None,
            interior_of: None,
        })
    }
}

/// `beamrad_scene_add_grid_medium_file`: a heterogeneous medium whose density is read from an
/// OpenVDB `.vdb` (float grid `grid_name`, NULL for "density") or Mitsuba `.vol` file, placed
/// by the file's index-to-world transform and then `to_world` (NULL: identity).
///
/// # Safety
/// `scene` is NULL or live; `name`, `path` C strings, `grid_name` NULL or a C string;
/// `sigma_a`, `sigma_s` `float[3]`; `to_world` NULL or `double[16]`.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_add_grid_medium_file(
    scene: *mut SceneHandle,
    name: *const c_char,
    sigma_a: *const f32,
    sigma_s: *const f32,
    g: f32,
    path: *const c_char,
    grid_name: *const c_char,
    interpolation_mode: i32,
    to_world: *const f64,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        // SAFETY: forwarded contract.
        let (path, grid_name, transform) = unsafe {
            (
                c_str(path, "path")?,
                opt_c_str(grid_name, "grid_name")?.unwrap_or("density"),
                matrix_or_identity(to_world)?,
            )
        };
        let interpolation = interpolation(interpolation_mode)?;
        scene.edit(|b| {
            let key = format!("medium.{}.density", b.media.len());
            let grid = GridMedium::load(Path::new(path), grid_name, interpolation, transform)
                .map_err(|e| match e {
                    GridLoadError::File(r) => {
                        scene_error(format!("{key}.file"), format!("{r} (argument `path`)"))
                    }
                    GridLoadError::Grid(r) => {
                        scene_error(format!("{key}.grid"), format!("{r} (argument `grid_name`)"))
                    }
                })?;
            // SAFETY: forwarded contract.
            let medium = unsafe { grid_medium(name, sigma_a, sigma_s, g, grid) }?;
            Ok(b.add_medium(medium)?)
        })
    })
}

/// A dense grid's box from the arguments `box_min`, `box_max`: finite, `min < max`.
fn check_grid_box(key: &str, lo: Vec3, hi: Vec3) -> ApiResult<()> {
    if !(lo.is_finite() && hi.is_finite() && lo.cmplt(hi).all()) {
        return Err(scene_error(
            key.to_string(),
            format!("the box {lo} to {hi} needs min < max on every axis (arguments `box_min`, `box_max`)"),
        )
        .into());
    }
    Ok(())
}

/// `beamrad_scene_add_grid_medium`: a heterogeneous medium from the caller's dense array of
/// `nx * ny * nz` densities (`density[(z * ny + y) * nx + x]`, copied; sparse storage keeps only
/// the non-zero bricks) filling the box `box_min`..`box_max`, voxel centres at
/// `box_min + (i + 1/2) (box_max - box_min) / n`.
///
/// # Safety
/// `scene` is NULL or live; `name` a C string; `sigma_a`, `sigma_s`, `box_min`, `box_max`
/// `float[3]`; `density` NULL or `nx * ny * nz` floats.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_add_grid_medium(
    scene: *mut SceneHandle,
    name: *const c_char,
    sigma_a: *const f32,
    sigma_s: *const f32,
    g: f32,
    nx: u32,
    ny: u32,
    nz: u32,
    density: *const f32,
    box_min: *const f32,
    box_max: *const f32,
    interpolation_mode: i32,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        let count = (nx as u64) * (ny as u64) * (nz as u64);
        let count = usize::try_from(count)
            .map_err(|_| ApiError::invalid("`nx * ny * nz` does not fit in memory"))?;
        // SAFETY: forwarded contract.
        let (values, lo, hi) = unsafe {
            (
                slice(density, count, "density")?,
                vec3(box_min, "box_min")?,
                vec3(box_max, "box_max")?,
            )
        };
        let interpolation = interpolation(interpolation_mode)?;
        scene.edit(|b| {
            let key = format!("medium.{}.density", b.media.len());
            check_grid_box(&key, lo, hi)?;
            let dims = [nx, ny, nz];
            let grid = DensityGrid::from_dense(dims, values)
                .and_then(|grid| {
                    GridMedium::new(
                        grid,
                        interpolation,
                        box_transform(dims, lo, hi),
                        String::new(),
                    )
                })
                .map_err(|r| scene_error(key, format!("{r} (argument `density`)")))?;
            // SAFETY: forwarded contract.
            let medium = unsafe { grid_medium(name, sigma_a, sigma_s, g, grid) }?;
            Ok(b.add_medium(medium)?)
        })
    })
}

/// `beamrad_scene_set_medium_albedo_grid`: gives the grid medium `name` a spatially varying
/// RGB albedo `a(p)` from the caller's dense array (`rgb[((z * ny + y) * nx + x) * 3 + c]`,
/// copied) filling `box_min`..`box_max` like a density array. Its extinction per unit density
/// becomes `sigma_a + sigma_s` as added, split at each point: `sigma_s(p) = a(p) sigma_t
/// rho(p)` (see [`crate::medium::albedo`]).
///
/// # Safety
/// `scene` is NULL or live; `name` a C string; `box_min`, `box_max` `float[3]`; `rgb` NULL or
/// `3 nx ny nz` floats.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_set_medium_albedo_grid(
    scene: *mut SceneHandle,
    name: *const c_char,
    nx: u32,
    ny: u32,
    nz: u32,
    rgb: *const f32,
    box_min: *const f32,
    box_max: *const f32,
    interpolation_mode: i32,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        let count = (nx as u64) * (ny as u64) * (nz as u64) * 3;
        let count = usize::try_from(count)
            .map_err(|_| ApiError::invalid("`3 nx ny nz` does not fit in memory"))?;
        // SAFETY: forwarded contract.
        let (name, values, lo, hi) = unsafe {
            (
                c_str(name, "name")?,
                slice(rgb, count, "rgb")?,
                vec3(box_min, "box_min")?,
                vec3(box_max, "box_max")?,
            )
        };
        let interpolation = interpolation(interpolation_mode)?;
        scene.edit(|b| {
            let Some(index) = b.media.iter().position(|m| m.name == name) else {
                return Err(ApiError::invalid(format!(
                    "no medium named \"{name}\" (add it with beamrad_scene_add_grid_medium first)"
                )));
            };
            let key = format!("medium.{index}.albedo");
            let m = &mut b.media[index];
            if m.density.is_none() {
                return Err(scene_error(
                    key,
                    format!("medium \"{name}\" has no density grid: an albedo grid varies the albedo of a grid medium"),
                )
                .into());
            }
            if m.albedo.is_some() {
                return Err(scene_error(key, format!("medium \"{name}\" has an albedo grid already")).into());
            }
            check_grid_box(&key, lo, hi)?;
            let dims = [nx, ny, nz];
            let to_world = box_transform(dims, lo, hi);
            let channels = (0..3)
                .map(|c| {
                    let plane: Vec<f32> = values.iter().skip(c).step_by(3).copied().collect();
                    DensityGrid::from_dense(dims, &plane)
                        .and_then(|g| GridMedium::new(g, interpolation, to_world, String::new()))
                        .map_err(|e| format!("channel {c}: {e}"))
                })
                .collect::<Result<Vec<_>, _>>()
                .and_then(|channels| AlbedoGrid::new(channels, "the caller's array".to_string()))
                .map_err(|r| scene_error(key, format!("{r} (argument `rgb`)")))?;
            m.sigma_s += m.sigma_a;
            m.sigma_a = Vec3::ZERO;
            m.albedo = Some(Arc::new(channels));
            Ok(())
        })
    })
}

/// Sixteen doubles, row-major, acting on column vectors (`p' = M p`), or the identity for NULL.
///
/// # Safety
/// `ptr` NULL or 16 doubles.
unsafe fn matrix_or_identity(ptr: *const f64) -> ApiResult<DMat4> {
    if ptr.is_null() {
        return Ok(DMat4::IDENTITY);
    }
    // SAFETY: forwarded contract.
    let m = unsafe { slice(ptr, 16, "to_world") }?;
    let rows: [f64; 16] = m.try_into().expect("16 values");
    Ok(DMat4::from_cols_array(&rows).transpose())
}

/// `beamrad_scene_set_global_medium`: the (unbounded) medium that fills all space; NULL clears.
///
/// # Safety
/// `scene` is NULL or live; `name` NULL or a C string.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_set_global_medium(
    scene: *mut SceneHandle,
    name: *const c_char,
) -> ErrorCode {
    guard(|| {
        let scene = get_handle(scene)?;
        // SAFETY: forwarded contract.
        let name = unsafe { opt_c_str(name, "name") }?.map(str::to_string);
        scene.edit(|b| Ok(b.set_global_medium(name)?))
    })
}

/// `beamrad_scene_commit`: validates the scene with the scene file's rules; afterwards it is
/// immutable. On a validation error the scene stays editable.
///
/// # Safety
/// `scene` is NULL or live.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_commit(scene: *mut SceneHandle) -> ErrorCode {
    guard(|| {
        let handle = get_handle(scene)?;
        let mut state = handle.lock();
        let built = match &mut *state {
            SceneState::Building(b) => b.build()?,
            SceneState::Committed(_) => {
                return Err(ApiError::wrong_state("the scene is already committed"))
            }
        };
        *state = SceneState::Committed(Arc::new(built));
        Ok(())
    })
}

/// `beamrad_scene_get_image_size`: the committed scene's `render.width` and `render.height`.
///
/// # Safety
/// `scene` is NULL or live; `width` and `height` writable.
#[no_mangle]
pub unsafe extern "C" fn beamrad_scene_get_image_size(
    scene: *const SceneHandle,
    width: *mut u32,
    height: *mut u32,
) -> ErrorCode {
    guard(|| {
        let s = get_handle(scene)?.committed()?;
        super::check_ptr(height.cast_const(), "height")?;
        // SAFETY: forwarded contract.
        unsafe {
            write_out(width, s.render.width, "width")?;
            write_out(height, s.render.height, "height")
        }
    })
}
