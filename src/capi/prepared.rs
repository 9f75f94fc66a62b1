//! `beamrad_prepared`: a committed scene with its world, photon maps and photon-disc
//! hierarchy built ([`Prepared::new`]); immutable, so queries and renders may run from any
//! number of threads at once.

use std::ffi::{c_char, c_int, c_void, CString};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

use crate::embree::validate_ray;
use crate::estimate::Counters;
use crate::image::Crop;
use crate::math::{Ray, Vec3};
use crate::render::{Prepared, RenderOptions};

use super::error::{guard, ApiError, ApiResult, ErrorCode};
use super::handle::{borrow, new_handle, release, retain};
use super::scene::SceneHandle;
use super::{slice, slice_mut, write_out, UserPtr};

/// `beamrad_progress_fn`: `(user, stage, done, total)`; non-zero asks to stop.
pub type ProgressFnC = Option<unsafe extern "C" fn(*mut c_void, *const c_char, u64, u64) -> c_int>;

/// The object behind a `beamrad_prepared*`.
pub struct PreparedHandle {
    prepared: Prepared,
}

// Queries from many threads are the point of the handle; fail the build, not the host, if a
// library change ever makes `Prepared` thread-unsafe.
const _: () = {
    const fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<PreparedHandle>();
};

/// `beamrad_ray`: `origin + t dir` for `t` in `[tmin, tmax]`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayC {
    pub origin: [f32; 3],
    pub dir: [f32; 3],
    pub tmin: f32,
    pub tmax: f32,
}

/// The host's progress callback, called one report at a time (never concurrently) from
/// whichever worker thread made progress, and turned into the library's cancel flag.
struct Progress {
    callback: ProgressFnC,
    user: UserPtr,
    /// Serialises the calls, so the host's callback needs no locking of its own.
    lock: Mutex<()>,
    cancel: AtomicBool,
}

impl Progress {
    fn new(callback: ProgressFnC, user: *mut c_void) -> Progress {
        Progress {
            callback,
            user: UserPtr(user),
            lock: Mutex::new(()),
            cancel: AtomicBool::new(false),
        }
    }

    fn report(&self, stage: &str, done: u64, total: u64) {
        let Some(callback) = self.callback else {
            return;
        };
        // Once cancelled, stay quiet: the host said stop.
        if self.cancel.load(Ordering::Relaxed) {
            return;
        }
        let _serial = self.lock.lock().unwrap_or_else(|e| e.into_inner());
        let stage = CString::new(stage).unwrap_or_default();
        // SAFETY: the host's callback with its own `user` and a NUL-terminated stage name
        // that lives until the call returns (the header's contract for callbacks).
        let stop = unsafe { callback(self.user.0, stage.as_ptr(), done, total) };
        if stop != 0 {
            self.cancel.store(true, Ordering::Relaxed);
        }
    }

    fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }
}

fn get_handle<'a>(prepared: *const PreparedHandle) -> ApiResult<&'a PreparedHandle> {
    // SAFETY: the header's contract: a prepared handle is NULL or live during the call.
    unsafe { borrow(prepared, "prepared") }
}

/// `beamrad_prepared_new`: builds the world, the photon maps and the photon-disc hierarchy of
/// a committed scene. `threads = 0`: all cores. Cancelling from `progress` stops photon
/// tracing within one batch of paths and the radius pass within a few hundred photons (the
/// kD-tree and hierarchy builds run to their end), and returns `BEAMRAD_ERROR_CANCELLED`.
///
/// # Safety
/// `scene` is NULL or live; `progress` NULL or a function; `out` writable.
#[no_mangle]
pub unsafe extern "C" fn beamrad_prepared_new(
    scene: *mut SceneHandle,
    threads: u32,
    progress: ProgressFnC,
    user: *mut c_void,
    out: *mut *mut PreparedHandle,
) -> ErrorCode {
    guard(|| {
        // SAFETY: the header's contract for `scene`.
        let scene = unsafe { borrow(scene.cast_const(), "scene") }?.committed()?;
        // SAFETY: the header's contract for `out`, `progress` and `user`, forwarded.
        unsafe {
            prepare_into(out, threads, progress, user, |o| {
                Prepared::new((*scene).clone(), o)
            })
        }
    })
}

/// Runs `build` with the host's thread count and progress callback (turned into the cancel
/// flag) and writes the new handle to `out`: the body of `beamrad_prepared_new` and
/// `beamrad_prepared_new_from_maps`. `BEAMRAD_ERROR_CANCELLED` when the callback asked to
/// stop, even if `build` finished.
///
/// # Safety
/// `progress` NULL or a function taking `user`; `out` writable.
unsafe fn prepare_into(
    out: *mut *mut PreparedHandle,
    threads: u32,
    progress: ProgressFnC,
    user: *mut c_void,
    build: impl FnOnce(&RenderOptions) -> Result<Prepared, crate::render::RenderError>,
) -> ApiResult<()> {
    super::check_ptr(out.cast_const(), "out")?;
    let progress = Progress::new(progress, user);
    let report = |stage: &str, done: u64, total: u64| progress.report(stage, done, total);
    let options = RenderOptions {
        threads: (threads > 0).then_some(threads as usize),
        progress: Some(&report),
        cancel: Some(&progress.cancel),
    };
    let prepared = build(&options)?;
    if progress.cancelled() {
        return Err(ApiError::new(
            ErrorCode::Cancelled,
            "cancelled by the progress callback",
        ));
    }
    // SAFETY: `out` checked above.
    unsafe { write_out(out, new_handle(PreparedHandle { prepared }), "out") }
}

/// `beamrad_prepared_new_from_maps`: [`beamrad_prepared_new`] with the photon maps, radii,
/// disc hierarchy and irradiance cache read from the maps file at `maps_path` (written by
/// `beamrad_prepared_write_maps` or `beamrad prepare`) instead of built: renders from it are
/// bit-identical. `BEAMRAD_ERROR_INVALID_ARGUMENT` naming why when the file is missing,
/// made for another scene or other settings, of another format version or build, truncated
/// or damaged.
///
/// # Safety
/// `scene` is NULL or live; `maps_path` a C string; `progress` NULL or a function; `out`
/// writable.
#[no_mangle]
pub unsafe extern "C" fn beamrad_prepared_new_from_maps(
    scene: *mut SceneHandle,
    maps_path: *const c_char,
    threads: u32,
    progress: ProgressFnC,
    user: *mut c_void,
    out: *mut *mut PreparedHandle,
) -> ErrorCode {
    guard(|| {
        // SAFETY: the header's contract for `scene`.
        let scene = unsafe { borrow(scene.cast_const(), "scene") }?.committed()?;
        // SAFETY: the header's contract for `maps_path`.
        let maps = std::path::Path::new(unsafe { super::c_str(maps_path, "maps_path") }?);
        // SAFETY: the header's contract for `out`, `progress` and `user`, forwarded.
        unsafe {
            prepare_into(out, threads, progress, user, |o| {
                Prepared::with_maps_file((*scene).clone(), maps, o)
            })
        }
    })
}

/// `beamrad_prepared_write_maps`: writes what renders of the prepared scene reuse across
/// pixels to a maps file at `path` (atomically: the file appears whole or not at all), for
/// `beamrad_prepared_new_from_maps` and `beamrad render --maps` in other processes.
///
/// # Safety
/// `prepared` is NULL or live; `path` a C string.
#[no_mangle]
pub unsafe extern "C" fn beamrad_prepared_write_maps(
    prepared: *const PreparedHandle,
    path: *const c_char,
) -> ErrorCode {
    guard(|| {
        let h = get_handle(prepared)?;
        // SAFETY: the header's contract for `path`.
        let path = std::path::Path::new(unsafe { super::c_str(path, "path") }?);
        h.prepared
            .write_maps(path)
            .map_err(|e| ApiError::new(ErrorCode::Io, format!("{}: {e}", path.display())))?;
        Ok(())
    })
}

/// `beamrad_prepared_retain`.
///
/// # Safety
/// `prepared` is NULL (an error) or a live handle.
#[no_mangle]
pub unsafe extern "C" fn beamrad_prepared_retain(prepared: *mut PreparedHandle) -> ErrorCode {
    // SAFETY: forwarded contract.
    guard(|| unsafe { retain(prepared.cast_const(), "prepared") })
}

/// `beamrad_prepared_release`.
///
/// # Safety
/// `prepared` is NULL (an error) or a live handle whose reference the caller gives up.
#[no_mangle]
pub unsafe extern "C" fn beamrad_prepared_release(prepared: *mut PreparedHandle) -> ErrorCode {
    // SAFETY: forwarded contract.
    guard(|| unsafe { release(prepared.cast_const(), "prepared") })
}

/// `beamrad_prepared_get_image_size`.
///
/// # Safety
/// `prepared` is NULL or live; `width` and `height` writable.
#[no_mangle]
pub unsafe extern "C" fn beamrad_prepared_get_image_size(
    prepared: *const PreparedHandle,
    width: *mut u32,
    height: *mut u32,
) -> ErrorCode {
    guard(|| {
        let r = &get_handle(prepared)?.prepared.scene().render;
        super::check_ptr(height.cast_const(), "height")?;
        // SAFETY: forwarded contract.
        unsafe {
            write_out(width, r.width, "width")?;
            write_out(height, r.height, "height")
        }
    })
}

/// A host ray as the library's unit-direction ray and segment: `o + t d` for `t` in
/// `[tmin, tmax]` is `o + s (d / |d|)` for `s` in `[tmin |d|, tmax |d|]`, so the host may pass
/// directions of any length (Embree's convention). Invalid rays are refused with the index.
fn unit_segment(index: usize, r: &RayC) -> ApiResult<(Ray, f32, f32)> {
    let bad = |reason: String| ApiError::invalid(format!("ray {index}: {reason}"));
    let ray = Ray::new(Vec3::from_array(r.origin), Vec3::from_array(r.dir));
    validate_ray(&ray, r.tmin, r.tmax).map_err(|e| bad(e.to_string()))?;
    let length = ray.dir.length();
    let unit = Ray::new(ray.origin, ray.dir / length);
    let (tmin, tmax) = (r.tmin * length, r.tmax * length);
    // The rescaled ray can still fail (a subnormal direction overflows 1 / |d|).
    validate_ray(&unit, tmin, tmax).map_err(|e| bad(e.to_string()))?;
    Ok((unit, tmin, tmax))
}

/// `beamrad_prepared_beam_radiance`: the beam radiance estimate of the medium along each ray's
/// segment, `rgb[3 i .. 3 i + 3]` for ray `i`. Runs on the calling thread (call it from many
/// threads for parallelism). Every ray is checked first: one bad ray fails the whole call and
/// leaves `rgb` untouched.
///
/// # Safety
/// `prepared` is NULL or live; `rays` holds `ray_count` rays and `rgb` `rgb_count` floats,
/// not overlapping.
#[no_mangle]
pub unsafe extern "C" fn beamrad_prepared_beam_radiance(
    prepared: *const PreparedHandle,
    rays: *const RayC,
    ray_count: usize,
    rgb: *mut f32,
    rgb_count: usize,
) -> ErrorCode {
    guard(|| {
        let p = &get_handle(prepared)?.prepared;
        // SAFETY: the header's contract for `rays`.
        let rays = unsafe { slice(rays, ray_count, "rays") }?;
        if Some(rgb_count) != ray_count.checked_mul(3) {
            return Err(ApiError::invalid(format!(
                "`rgb` holds {rgb_count} floats but {ray_count} rays need {}",
                ray_count.saturating_mul(3)
            )));
        }
        // SAFETY: the header's contract for `rgb` (exclusive, not overlapping `rays`).
        let rgb = unsafe { slice_mut(rgb, rgb_count, "rgb") }?;
        if p.maps().and_then(|m| m.discs.as_ref()).is_none() {
            return Err(ApiError::wrong_state(format!(
                "the scene has no photon discs (estimator \"{}\"): beam radiance needs the \
                 beam estimator and a scattering medium that stores volume photons",
                p.scene().integrator.estimator.name()
            )));
        }
        let segments = rays
            .iter()
            .enumerate()
            .map(|(i, r)| unit_segment(i, r))
            .collect::<ApiResult<Vec<_>>>()?;
        let mut counters = Counters::default();
        for ((ray, tmin, tmax), out) in segments.iter().zip(rgb.chunks_exact_mut(3)) {
            let l = p
                .beam_radiance(ray, *tmin, *tmax, &mut counters)
                .ok_or_else(|| ApiError::new(ErrorCode::Internal, "photon discs vanished"))?;
            out.copy_from_slice(&l.to_array());
        }
        Ok(())
    })
}

/// `beamrad_prepared_render`: renders the scene's image (row-major from the top, linear RGB)
/// into `rgb`, which holds exactly `width * height * 3` floats. Cancelling from `progress`
/// stops within a row of pixels and returns `BEAMRAD_ERROR_CANCELLED` (`rgb` is then
/// untouched).
///
/// # Safety
/// `prepared` is NULL or live; `rgb` holds `rgb_count` writable floats; `progress` NULL or a
/// function.
#[no_mangle]
pub unsafe extern "C" fn beamrad_prepared_render(
    prepared: *const PreparedHandle,
    rgb: *mut f32,
    rgb_count: usize,
    progress: ProgressFnC,
    user: *mut c_void,
) -> ErrorCode {
    // SAFETY: forwarded contract.
    guard(|| unsafe { render_window(prepared, None, rgb, rgb_count, progress, user) })
}

/// `beamrad_prepared_render_region`: renders the pixels `[x0, x1) x [y0, y1)` of the scene's
/// image into `rgb` (row-major from pixel `(x0, y0)`, exactly `(x1 - x0) (y1 - y0) 3`
/// floats), bit-identical to those pixels of `beamrad_prepared_render`. Cancelling as there.
///
/// # Safety
/// `prepared` is NULL or live; `rgb` holds `rgb_count` writable floats; `progress` NULL or a
/// function.
#[no_mangle]
pub unsafe extern "C" fn beamrad_prepared_render_region(
    prepared: *const PreparedHandle,
    x0: u32,
    y0: u32,
    x1: u32,
    y1: u32,
    rgb: *mut f32,
    rgb_count: usize,
    progress: ProgressFnC,
    user: *mut c_void,
) -> ErrorCode {
    let window = Some(Crop { x0, y0, x1, y1 });
    // SAFETY: forwarded contract.
    guard(|| unsafe { render_window(prepared, window, rgb, rgb_count, progress, user) })
}

/// The two render exports: the window (`None`: the whole image) checked against the image,
/// `rgb_count` against the window, then [`render_into`].
///
/// # Safety
/// As [`beamrad_prepared_render`].
unsafe fn render_window(
    prepared: *const PreparedHandle,
    window: Option<Crop>,
    rgb: *mut f32,
    rgb_count: usize,
    progress: ProgressFnC,
    user: *mut c_void,
) -> ApiResult {
    let p = &get_handle(prepared)?.prepared;
    let r = &p.scene().render;
    let (w, h) = (r.width, r.height);
    let crop = window.unwrap_or(Crop::full(w, h));
    if !crop.fits(w, h) {
        let Crop { x0, y0, x1, y1 } = crop;
        return Err(ApiError::invalid(format!(
            "the region [{x0}, {x1}) x [{y0}, {y1}) is empty or not inside the {w}x{h} image \
             (need x0 < x1 <= {w} and y0 < y1 <= {h})"
        )));
    }
    let need = crop.width() as usize * crop.height() as usize * 3;
    if rgb_count != need {
        return Err(ApiError::invalid(format!(
            "`rgb` holds {rgb_count} floats but the {}x{} {} needs {need}",
            crop.width(),
            crop.height(),
            if window.is_some() { "region" } else { "image" }
        )));
    }
    // SAFETY: the header's contract for `rgb`.
    let rgb = unsafe { slice_mut(rgb, rgb_count, "rgb") }?;
    render_into(p, crop, rgb, progress, user)
}

/// Renders `crop` into the host's `rgb` (checked to hold it), reporting to `progress`; `rgb`
/// is left untouched when the host cancels.
fn render_into(
    p: &Prepared,
    crop: Crop,
    rgb: &mut [f32],
    progress: ProgressFnC,
    user: *mut c_void,
) -> ApiResult {
    let progress = Progress::new(progress, user);
    let report = |stage: &str, done: u64, total: u64| progress.report(stage, done, total);
    let options = RenderOptions {
        threads: None,
        progress: Some(&report),
        cancel: Some(&progress.cancel),
    };
    let out = p.render_region(&options, crop)?;
    // A stop asked during the last rows may come after the last check; the host asked, so
    // the answer is the same either way.
    if progress.cancelled() {
        return Err(ApiError::new(
            ErrorCode::Cancelled,
            "cancelled by the progress callback",
        ));
    }
    for (dst, px) in rgb.chunks_exact_mut(3).zip(&out.image.pixels) {
        dst.copy_from_slice(&px.to_array());
    }
    Ok(())
}
