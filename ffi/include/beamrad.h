/*
 * beamrad.h: the C API of beamrad, volumetric photon mapping with the beam radiance estimate
 * (Jarosz, Zwicker & Jensen, EG 2008). C99 and C++ compatible. Hand-written; the test suite
 * checks that every function declared here is exported by libbeamrad.so and that the structs
 * match the library's layout.
 *
 * USAGE
 *   Build or load a scene (beamrad_scene), commit it, prepare it (beamrad_prepared: the photon
 *   maps and the photon-disc hierarchy), then query beam radiance along your rays or render
 *   images into your buffers. Units and rules are those of the scene file format: lengths in
 *   scene units, coefficients per unit, angles in degrees, colours linear RGB.
 *
 * ERRORS
 *   Every function returns a beamrad_error (BEAMRAD_OK = 0), except beamrad_last_error_code()
 *   and beamrad_last_error_message(), which read the error channel. Each call also records its
 *   outcome as the calling thread's last error: beamrad_last_error_message() returns a
 *   thread-local, NUL-terminated message ("" after a success) that stays valid until the next
 *   beamrad_ call on that thread. NULL handles, NULL or misaligned pointers, zero or wrong
 *   counts, invalid enum values, invalid rays and calls in the wrong order return an error and
 *   never crash; a bug inside the library (a panic) returns BEAMRAD_ERROR_INTERNAL, with the
 *   panic's message and location as the last error message. The library never writes to
 *   the host's stdout or stderr (not even for a panic, whatever RUST_BACKTRACE says); hosts
 *   that want its messages set a log callback (beamrad_set_log_callback). On an
 *   error, out-parameters and output buffers are left untouched unless stated otherwise.
 *   Scene validation errors name the key as in a scene file; in-memory scenes number their
 *   arrays in the order of the add calls: "medium.N", "material.N", "shape.N" (meshes),
 *   "light.N" (every kind of light shares one counter).
 *
 * HANDLES
 *   Handles are opaque and reference-counted: *_new / *_load return a handle with a count of
 *   1, *_retain adds one, *_release removes one and frees the object at zero. Counting is
 *   atomic, so handles may be retained and released on any thread. A released handle must not
 *   be used (this cannot be detected); NULL is BEAMRAD_ERROR_INVALID_HANDLE. A prepared
 *   handle keeps its own copy of the scene: the scene may be released right after
 *   beamrad_prepared_new.
 *
 * LIMITS (every value is checked at the call that passes it; see "Scenes" below)
 *   Image sides (width, height)          1 .. 32768 pixels
 *   spp, max_depth, path_spp             1 .. 4294967295 (uint32_t, at least 1)
 *   volume_photons, surface_photons      0 .. 4294967295 (a larger uint64_t is refused,
 *   k                                    1 .. 4294967295  and the message shows its value)
 *   final_gather                         0 .. 4096 (beamrad_scene_set_final_gather)
 *   irradiance_cache                     0 .. 1, 0 = off (beamrad_scene_set_irradiance_cache)
 *   seed                                 any uint64_t
 *   Media per scene                      at most 65536 (photons record theirs in 16 bits)
 *   Mesh vertex_count, triangle_count    1 .. 4294967295 (Embree's 32-bit ids)
 *   Mesh vertex coordinates              finite, magnitude at most 1e18
 *   Every float                          finite (NaN and infinity are refused)
 *   Colours (intensity, emission,        >= 0 per channel; reflectance and
 *     sigma_a, sigma_s, reflectance,       specular_reflectance also <= 1
 *     specular_reflectance, eta, k)
 *   Angles (fov_deg, cone_deg)           (0, 180) degrees; 0 <= falloff_start_deg <= cone_deg
 *   Henyey-Greenstein g                  (-1, 1)
 *   ior, step                            > 0;  radius >= 0
 *   Roughness (alpha_u, alpha_v)         [0, 4] each (see beamrad_scene_add_conductor)
 *   Environment map scale                > 0 (0 leaves the map black, which is refused)
 *   Rays                                 see beamrad_ray
 *   Memory                               see MEMORY
 *
 * MEMORY
 *   beamrad_prepared_new estimates the memory of the photon maps, their hierarchy and the
 *   image before it allocates them, and refuses with BEAMRAD_ERROR_OUT_OF_MEMORY (the message
 *   gives the estimate and the limit) when it exceeds the least of: the machine's available
 *   memory, the cgroup's headroom, the headroom under this process's RLIMIT_AS (ulimit -v) and
 *   RLIMIT_DATA, and the environment variable BEAMRAD_MEMORY_LIMIT (bytes; "off" skips the
 *   refusal, the estimate being an upper bound). Every large buffer (photon arrays, trees,
 *   hierarchy, images, copies of host arrays) is allocated fallibly: one that fails anyway
 *   returns BEAMRAD_ERROR_OUT_OF_MEMORY with its size and the estimate. The library never
 *   aborts the host for want of memory, except when a small allocation fails (then nothing
 *   can report it).
 *
 * DETERMINISM
 *   The photon maps depend only on the committed scene: its values, seed and photon counts,
 *   not on the number of threads, the machine's load, the process or the backend. Each pixel
 *   sample draws its random numbers from (seed, pixel index in the full image, sample), so a
 *   pixel's value does not depend on which other pixels are rendered, or where. Hence the same
 *   scene gives bit-identical photon maps, beam radiance and pixels in every process of the
 *   same build of beamrad (with the same Embree and system libraries) on every x86-64 CPU:
 *   Embree's kernels are pinned to AVX ("max_isa=avx" is added to the device's
 *   configuration unless the environment variable BEAMRAD_EMBREE_CONFIG names "isa" or
 *   "max_isa"; CPUs without AVX run the SSE kernels, which give the same hits), hit points, normals and elementary functions are computed by beamrad itself,
 *   and hits at edges are settled by beamrad's own rule (docs/determinism.md). With wider
 *   kernels (BEAMRAD_EMBREE_CONFIG="isa=avx2") images may differ where a ray grazes a
 *   silhouette within rounding: keep the default on a cluster of mixed CPUs. This is what
 *   lets a pipeline or a job array render tiles of one scene in separate processes
 *   (beamrad_prepared_render_region) and assemble them into exactly the full image.
 *
 * THREAD SAFETY (the only place it is stated)
 *   - Every function may be called from any thread.
 *   - A scene under construction may be edited from several threads; the edits are
 *     serialised by a lock, in whatever order they arrive. Once committed (or loaded from a
 *     file) a scene is immutable and may be prepared from any number of threads at once.
 *   - A prepared handle is immutable: any number of threads may call
 *     beamrad_prepared_beam_radiance, beamrad_prepared_render and
 *     beamrad_prepared_render_region on it concurrently.
 *     beam_radiance runs on the calling thread; render and prepare use the library's own
 *     worker threads.
 *   - Callbacks receive the caller's `void* user` untouched. Progress callbacks are called
 *     from library worker threads, one call at a time (never concurrently), and only before
 *     the call that was given them returns. The log callback is process-wide (see
 *     beamrad_set_log_callback). No callback may throw C++ exceptions or longjmp out.
 *   - Buffers passed in must stay valid and unmodified during the call; output buffers must
 *     not overlap input buffers.
 */
#ifndef BEAMRAD_H
#define BEAMRAD_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* The version of this header; beamrad_version() reports the library's. */
#define BEAMRAD_VERSION_MAJOR 0
#define BEAMRAD_VERSION_MINOR 1
#define BEAMRAD_VERSION_PATCH 0

/* ---------------------------------------------------------------------------------------- */
/* Errors                                                                                   */

typedef enum beamrad_error {
  BEAMRAD_OK = 0,
  BEAMRAD_ERROR_INVALID_ARGUMENT = 1, /* bad pointer, size, count, enum, string, ray */
  BEAMRAD_ERROR_INVALID_HANDLE = 2,   /* a NULL handle */
  BEAMRAD_ERROR_WRONG_STATE = 3,      /* a call in the wrong order (see each function) */
  BEAMRAD_ERROR_IO = 4,               /* a file that cannot be read or written */
  BEAMRAD_ERROR_SCENE = 5,            /* the scene fails validation (key and reason given) */
  BEAMRAD_ERROR_OUT_OF_MEMORY = 6,    /* the render or a copy does not fit (see MEMORY) */
  BEAMRAD_ERROR_CANCELLED = 7,        /* a progress callback returned non-zero */
  BEAMRAD_ERROR_RUNTIME = 8,          /* Embree or the thread pool failed */
  BEAMRAD_ERROR_INTERNAL = 9          /* a bug in beamrad (a caught panic) */
} beamrad_error;

/* The result of the last beamrad_ call on this thread (not changed by this call). */
beamrad_error beamrad_last_error_code(void);

/* The message of the last beamrad_ call on this thread, "" after a success. Thread-local;
 * valid until the next beamrad_ call on this thread. Never NULL. */
const char* beamrad_last_error_message(void);

/* The library's version (compare with BEAMRAD_VERSION_*). */
beamrad_error beamrad_version(uint32_t* major, uint32_t* minor, uint32_t* patch);

/* ---------------------------------------------------------------------------------------- */
/* Log                                                                                      */

typedef enum beamrad_log_level {
  BEAMRAD_LOG_ERROR = 0 /* an internal error: a caught panic, i.e. a bug in beamrad */
} beamrad_log_level;    /* later versions may add levels: treat unknown ones as notes */

/* Receives the library's messages: `message` is NUL-terminated, valid during the call, and
 * may span several lines (a panic's message and location, then the stack backtrace when the
 * environment variable RUST_BACKTRACE asks for one). */
typedef void (*beamrad_log_fn)(void* user, beamrad_log_level level, const char* message);

/* Sets the process-wide log callback (NULL clears it; without one, messages are dropped).
 * The callback is called on the thread where the event happens (the caller's, or one of the
 * library's worker threads), one call at a time, during any beamrad_ call; it must return
 * normally and must not call beamrad_ functions. Once this function returns, the previous
 * callback is not called again (it waits for a call in progress). */
beamrad_error beamrad_set_log_callback(beamrad_log_fn callback, void* user);

/* ---------------------------------------------------------------------------------------- */
/* Types                                                                                    */

typedef struct beamrad_scene beamrad_scene;
typedef struct beamrad_prepared beamrad_prepared;

typedef enum beamrad_estimator {
  BEAMRAD_ESTIMATOR_BEAM = 0,         /* the beam radiance estimate (default) */
  BEAMRAD_ESTIMATOR_CONVENTIONAL = 1, /* ray marching with a volume radiance estimate */
  BEAMRAD_ESTIMATOR_PATH = 2          /* unbiased volumetric path tracing (reference) */
} beamrad_estimator;

typedef enum beamrad_backend {
  BEAMRAD_BACKEND_BBH = 0,    /* pure-Rust bounding-box hierarchy (default) */
  BEAMRAD_BACKEND_EMBREE = 1, /* Embree BVH over photon discs */
  BEAMRAD_BACKEND_BRUTE = 2   /* every photon tested: the oracle (slow) */
} beamrad_backend;

typedef enum beamrad_kernel {
  BEAMRAD_KERNEL_CONSTANT = 0, /* 1 / (pi r^2) (default) */
  BEAMRAD_KERNEL_BIWEIGHT = 1  /* (3 / pi) (1 - d^2/r^2)^2 / r^2 */
} beamrad_kernel;

typedef enum beamrad_material_type {
  BEAMRAD_MATERIAL_DIFFUSE = 0,   /* reflectance in [0, 1] */
  BEAMRAD_MATERIAL_MIRROR = 1,    /* reflectance in [0, 1] */
  BEAMRAD_MATERIAL_DIELECTRIC = 2,     /* smooth glass, ior > 0 */
  BEAMRAD_MATERIAL_THIN_DIELECTRIC = 3 /* a thin glass slab: reflects, passes straight on */
} beamrad_material_type;              /* metals, frosted glass, plastics: their own calls */

/* The microfacet distribution of a rough surface (beamrad_scene_add_conductor,
 * beamrad_scene_add_rough_dielectric, beamrad_scene_add_plastic). */
typedef enum beamrad_microfacet {
  BEAMRAD_MICROFACET_GGX = 0,     /* Trowbridge-Reitz / GGX (the scene file's default) */
  BEAMRAD_MICROFACET_BECKMANN = 1 /* Beckmann: alpha is the RMS slope */
} beamrad_microfacet;

/* The scene file's [render] table. Start from beamrad_render_settings_default(). */
typedef struct beamrad_render_settings {
  uint32_t width;     /* pixels, 1..32768 (default 0: must be set) */
  uint32_t height;    /* pixels, 1..32768 (default 0: must be set) */
  uint32_t spp;       /* camera samples per pixel, 1..4294967295 (default 1) */
  uint32_t max_depth; /* scattering events on a light path, 1..4294967295 (default 16) */
  uint64_t seed;      /* default 0; same seed and settings = same result, any thread count */
} beamrad_render_settings;

/* The scene file's [integrator] table. Start from beamrad_integrator_settings_default(). */
typedef struct beamrad_integrator_settings {
  beamrad_estimator estimator; /* default BEAM */
  beamrad_backend backend;     /* beam estimator only; default BBH */
  beamrad_kernel kernel;       /* beam estimator only; default CONSTANT */
  uint32_t path_spp;           /* samples per pixel of the PATH estimator, >= 1 (default 64) */
  uint64_t volume_photons;     /* photons to store in the volume map, 0..2^32-1 (1000000) */
  uint64_t surface_photons;    /* photons on diffuse surfaces, 0 = none, 0..2^32-1 (200000) */
  uint64_t k;                  /* nearest neighbours, 1..2^32-1 (default 50) */
  float radius;                /* > 0: fixed photon radius; 0: adaptive from k-NN (default) */
  float step;                  /* ray-marching step, CONVENTIONAL only, > 0 (default 0.1) */
} beamrad_integrator_settings;

/* A ray segment: origin + t dir for t in [tmin, tmax]. dir need not be unit length (t is
 * measured in units of |dir|, as in Embree). Valid rays have finite components of magnitude
 * at most 1e18, a non-zero dir and 0 <= tmin <= tmax, tmin finite (tmax may be INFINITY). */
typedef struct beamrad_ray {
  float origin[3];
  float dir[3];
  float tmin;
  float tmax;
} beamrad_ray;

/* Progress of a long call: `stage` names it ("volume photons", "surface photons",
 * "photon discs" (counting the photons whose radius is done), "render"), `done` of `total`
 * units finished. Return 0 to go on, non-zero to cancel: the call then
 * returns BEAMRAD_ERROR_CANCELLED (see each function for how soon it stops). */
typedef int (*beamrad_progress_fn)(void* user, const char* stage, uint64_t done,
                                   uint64_t total);

/* ---------------------------------------------------------------------------------------- */
/* Scenes                                                                                   */

/* Reads and validates a scene file (scene format version 1, or a Mitsuba 0.6/3 XML scene:
 * .xml, see docs/mitsuba.md), with optional overrides applied first, like the CLI's --set:
 * keys[i] = values[i], e.g. "integrator.volume_photons" and "200000" (keys and values may be
 * NULL when override_count is 0); a key "$name" sets a Mitsuba scene parameter, like the
 * CLI's -D name=value. The scene comes back committed. BEAMRAD_ERROR_IO: the file cannot be read; BEAMRAD_ERROR_SCENE: it is invalid
 * (the message gives file:line:column, key and reason). */
beamrad_error beamrad_scene_load(const char* path, const char* const* keys,
                                 const char* const* values, size_t override_count,
                                 beamrad_scene** out);

/* An empty scene under construction. Set render settings and a camera, add lights, then
 * beamrad_scene_commit(). */
beamrad_error beamrad_scene_new(beamrad_scene** out);
beamrad_error beamrad_scene_retain(beamrad_scene* scene);
beamrad_error beamrad_scene_release(beamrad_scene* scene);

/* Defaults of the two settings structs (the scene file's defaults). */
beamrad_error beamrad_render_settings_default(beamrad_render_settings* out);
beamrad_error beamrad_integrator_settings_default(beamrad_integrator_settings* out);

/* The edits below return BEAMRAD_ERROR_WRONG_STATE on a committed scene. Each call checks its
 * own values at once, so a bad one never enters the scene (which has no way to remove an
 * item): NULL or misaligned pointers, bad counts and enum values are
 * BEAMRAD_ERROR_INVALID_ARGUMENT; values that break the scene file's rules (see LIMITS) and
 * mesh geometry are BEAMRAD_ERROR_SCENE, naming the key as in a file and the argument, e.g.
 * "`light.2.cone`: must be in (0, 180) degrees, found 200 (argument `cone_deg`)". Names
 * must be non-empty, and unique among the scene's materials and among its media; the box of
 * a bounded medium must not overlap the box of one added before. A refused call adds
 * nothing, so the next item gets the same index.
 *
 * beamrad_scene_commit() checks what needs the whole scene, all of which later calls can
 * fix: render settings and a camera set, at least one light that emits (a light with a
 * non-zero intensity, or a mesh with a non-zero emission), every material a mesh names
 * added, the global medium added and without bounds. Preparing checks what needs the
 * geometry and the machine: memory (MEMORY) and a CONVENTIONAL step of at most 1e6 steps
 * across the scene (BEAMRAD_ERROR_SCENE). */

/* Required. */
beamrad_error beamrad_scene_set_render(beamrad_scene* scene,
                                       const beamrad_render_settings* settings);

/* Required. Perspective camera at `from` looking at `to`; `up` may be NULL for (0, 1, 0);
 * fov_deg is the vertical field of view in (0, 180). */
beamrad_error beamrad_scene_set_camera(beamrad_scene* scene, const float from[3],
                                       const float to[3], const float up[3], float fov_deg);

/* Optional (default: beamrad_integrator_settings_default()). Keeps the final-gather count
 * and the irradiance cache set by beamrad_scene_set_final_gather and
 * beamrad_scene_set_irradiance_cache. */
beamrad_error beamrad_scene_set_integrator(beamrad_scene* scene,
                                           const beamrad_integrator_settings* settings);

/* Optional: the scene file's integrator.final_gather, gather rays at the first diffuse hit of
 * every camera path (BEAM and CONVENTIONAL estimators), 0 .. 4096; 0 reads the surface photon
 * map there directly. A call of its own so that beamrad_integrator_settings keeps its layout;
 * beamrad_scene_set_integrator leaves it as it is. Default: the scene file's default. */
beamrad_error beamrad_scene_set_final_gather(beamrad_scene* scene, uint32_t final_gather);

/* Optional: the scene file's integrator.irradiance_cache, Ward's error bound a in [0, 1]: the
 * final gathers (of final_gather rays each) are made at points placed by a pre-pass over the
 * image and shared by the first hits within their reach; 0 (the default) gathers at every
 * camera sample; with final_gather = 0 it does nothing. A call of its own, kept by
 * beamrad_scene_set_integrator. */
beamrad_error beamrad_scene_set_irradiance_cache(beamrad_scene* scene, float error);

/* A named material. `reflectance` (float[3], in [0, 1]) for DIFFUSE and MIRROR, may be NULL
 * for DIELECTRIC and THIN_DIELECTRIC; `ior` (> 0) for those two, ignored otherwise. Names are
 * unique. */
beamrad_error beamrad_scene_add_material(beamrad_scene* scene, const char* name,
                                         beamrad_material_type type, const float reflectance[3],
                                         float ior);

/* The three calls below are the scene file's "conductor", "roughdielectric" and "plastic"
 * (docs/scenes.md, Glossy and layered surfaces), named and checked as beamrad_scene_add_material's.
 * Their roughness is the file's `roughness = [alpha_u, alpha_v]`: alpha (dimensionless, the
 * microfacets' RMS slope for Beckmann) along the surface's two tangents, each in [0, 4], equal
 * for an isotropic surface; alpha_u = alpha_v = 0 is a smooth surface (where one is allowed).
 * `distribution` is a beamrad_microfacet, checked even where the surface is smooth (it is then
 * unused). A bad value is BEAMRAD_ERROR_SCENE with the file's key and the argument, e.g.
 * "`material.2.roughness`: must be in [0, 4] ... (arguments `alpha_u`, `alpha_v`)". */

/* A metal: the Fresnel reflectance of the complex index eta + i k (float[3] each, per channel,
 * >= 0, relative to the medium outside; eta = k = 0 reflects everything) times
 * `specular_reflectance` (float[3] in [0, 1]; NULL: white). A mirror for alpha_u = alpha_v = 0,
 * else a microfacet surface. */
beamrad_error beamrad_scene_add_conductor(beamrad_scene* scene, const char* name,
                                          const float eta[3], const float k[3],
                                          const float specular_reflectance[3], float alpha_u,
                                          float alpha_v, beamrad_microfacet distribution);

/* Frosted glass of index `ior` (> 0) inside: microfacet reflection and refraction. Its
 * roughness must be above 0 on some axis (a smooth glass is BEAMRAD_MATERIAL_DIELECTRIC). */
beamrad_error beamrad_scene_add_rough_dielectric(beamrad_scene* scene, const char* name,
                                                 float ior, float alpha_u, float alpha_v,
                                                 beamrad_microfacet distribution);

/* A plastic: a dielectric coating of index `ior` (> 0; the scene file's default is 1.49,
 * polypropylene) over a diffuse base of `reflectance` (float[3] in [0, 1], required), the
 * coating's reflection scaled by `specular_reflectance` (float[3] in [0, 1]; NULL: white).
 * A smooth coating for alpha_u = alpha_v = 0, else a microfacet one. */
beamrad_error beamrad_scene_add_plastic(beamrad_scene* scene, const char* name, float ior,
                                        const float reflectance[3],
                                        const float specular_reflectance[3], float alpha_u,
                                        float alpha_v, beamrad_microfacet distribution);

/* A triangle mesh, copied: `vertices` holds vertex_count xyz triples (3 * vertex_count
 * floats), `indices` triangle_count index triples (3 * triangle_count uint32s, each below
 * vertex_count). `material` names a material, added before or after (NULL: black);
 * `emission` (float[3] radiance, one-sided along the normal (v1 - v0) x (v2 - v0)) may be
 * NULL for none: a mesh with a non-zero emission is an area light. */
beamrad_error beamrad_scene_add_mesh(beamrad_scene* scene, const float* vertices,
                                     size_t vertex_count, const uint32_t* indices,
                                     size_t triangle_count, const char* material,
                                     const float emission[3]);

/* An isotropic point light; intensity in W/sr. */
beamrad_error beamrad_scene_add_point_light(beamrad_scene* scene, const float position[3],
                                            const float intensity[3]);

/* A light at infinity travelling along `direction` with `irradiance` (W/m^2 on a surface
 * facing it): a directional light for angle_deg = 0, a sun of that angular radius (degrees,
 * < 90; the real sun's is 0.2666) otherwise. It enters the scene through a disc about the
 * scene's bounds (docs/scenes.md, Distant lights). A zero direction is refused (BEAMRAD_ERROR_SCENE,
 * "light.N.direction"), a negative or NaN angle (BEAMRAD_ERROR_INVALID_ARGUMENT). */
beamrad_error beamrad_scene_add_distant_light(beamrad_scene* scene, const float direction[3],
                                              const float irradiance[3], float angle_deg);

/* A uniform environment: `radiance` (W/(m^2 sr), >= 0) arriving from every direction, seen
 * by rays that escape the scene and lighting it like the sky (docs/scenes.md, Distant lights: it
 * enters through discs about the scene). At most one environment per scene, constant or map
 * (a second: BEAMRAD_ERROR_INVALID_ARGUMENT). */
beamrad_error beamrad_scene_add_constant_environment(beamrad_scene* scene,
                                                     const float radiance[3]);

/* An environment map: the radiance (W/(m^2 sr)) arriving from each direction, read from the
 * lat-long image at `path` (EXR, HDR, PFM, PNG or JPEG; a relative path is taken from the
 * process's working directory) times `scale` (> 0) and turned by rotation_deg degrees
 * (right-handed) about `rotation_axis` (float[3], non-zero, any length; NULL: not turned, and
 * rotation_deg is ignored). The scene file's `type = "envmap"` with `file`, `scale` and
 * `transform = { rotate = [x, y, z, deg] }`, in Mitsuba 3's orientation (y up): seen by rays
 * that escape, and lighting the scene as a constant environment does. The image is read here,
 * once (the commit does not read it again). A file that is missing or cannot be read, or an
 * image that is black everywhere (also at scale 0) or has a negative or non-finite pixel:
 * BEAMRAD_ERROR_SCENE, "`light.N.file`: <path>: <reason> (argument `path`)"; a bad scale or
 * axis: BEAMRAD_ERROR_SCENE, keys "light.N.scale", "light.N.transform.rotate". At most one
 * environment per scene, as for beamrad_scene_add_constant_environment. */
beamrad_error beamrad_scene_add_environment_map(beamrad_scene* scene, const char* path,
                                                float scale, const float rotation_axis[3],
                                                float rotation_deg);

/* A spot light at `position` aimed at `to`: full intensity (W/sr) inside falloff_start_deg,
 * smooth falloff to zero at cone_deg (half-angles, 0 <= falloff_start_deg <= cone_deg < 180).
 */
beamrad_error beamrad_scene_add_spot_light(beamrad_scene* scene, const float position[3],
                                           const float to[3], const float intensity[3],
                                           float cone_deg, float falloff_start_deg);

/* A homogeneous medium: absorption and scattering coefficients (float[3], >= 0) and the
 * Henyey-Greenstein g in (-1, 1). With bounds (both float[3], min < max) it fills its box;
 * with both NULL it is present only when named by beamrad_scene_set_global_medium(). Boxes
 * of bounded media must not overlap unless one lies inside the other (the inner one holds
 * its points). Media inside spheres and closed meshes (a shape's `interior`) come from scene
 * files (beamrad_scene_load); this builder places media in boxes or all space. */
beamrad_error beamrad_scene_add_medium(beamrad_scene* scene, const char* name,
                                       const float sigma_a[3], const float sigma_s[3], float g,
                                       const float bounds_min[3], const float bounds_max[3]);

/* How a grid medium's density is looked up between voxel centres. */
typedef enum beamrad_interpolation {
  BEAMRAD_INTERPOLATION_TRILINEAR = 0, /* the eight voxels around the point (default) */
  BEAMRAD_INTERPOLATION_NEAREST = 1    /* the voxel that holds the point */
} beamrad_interpolation;

/* A heterogeneous medium: coefficients sigma_a rho(p), sigma_s rho(p) (float[3], >= 0, per
 * unit density) with the density rho read from `path`: an OpenVDB .vdb file (the float grid
 * `grid_name`, NULL for "density"; its active voxels' box is the medium) or a Mitsuba .vol
 * file (one channel). The file's index-to-world transform places it, then `to_world` (NULL for
 * the identity; 16 doubles, row-major, acting on column vectors). `interpolation` is a
 * beamrad_interpolation. Missing files, missing or non-float grids and negative or non-finite
 * voxels are refused (BEAMRAD_ERROR_SCENE, keys "medium.N.density.file" / ".grid"). The
 * grid's box must not overlap another bounded medium's. */
beamrad_error beamrad_scene_add_grid_medium_file(beamrad_scene* scene, const char* name,
                                                 const float sigma_a[3], const float sigma_s[3],
                                                 float g, const char* path,
                                                 const char* grid_name, int interpolation,
                                                 const double to_world[16]);

/* A heterogeneous medium from the caller's dense array of nx * ny * nz densities
 * (density[(z * ny + y) * nx + x], copied; only bricks of 8^3 with a non-zero voxel are kept)
 * filling the box box_min..box_max (voxel centres at box_min + (i + 1/2) (box_max - box_min) /
 * n). Otherwise as beamrad_scene_add_grid_medium_file. */
beamrad_error beamrad_scene_add_grid_medium(beamrad_scene* scene, const char* name,
                                            const float sigma_a[3], const float sigma_s[3],
                                            float g, uint32_t nx, uint32_t ny, uint32_t nz,
                                            const float* density, const float box_min[3],
                                            const float box_max[3], int interpolation);

/* Gives the grid medium `name` (added already by beamrad_scene_add_grid_medium or
 * beamrad_scene_add_grid_medium_file) a spatially varying RGB albedo a(p): nx * ny * nz voxels,
 * rgb[((z * ny + y) * nx + x) * 3 + c] in [0, 1] (copied), filling box_min..box_max as a
 * density array does; outside that box the nearest face's values. The medium's extinction per
 * unit density becomes sigma_t = sigma_a + sigma_s as added, split at each point:
 * sigma_s(p) = a(p) sigma_t rho(p), sigma_a(p) = (1 - a(p)) sigma_t rho(p). Refused: no medium
 * of that name (BEAMRAD_ERROR_INVALID_ARGUMENT); a medium without a grid, one with an albedo
 * grid already, a degenerate box, values above 1, negative or not finite
 * (BEAMRAD_ERROR_SCENE, key "medium.N.albedo"). */
beamrad_error beamrad_scene_set_medium_albedo_grid(beamrad_scene* scene, const char* name,
                                                   uint32_t nx, uint32_t ny, uint32_t nz,
                                                   const float* rgb, const float box_min[3],
                                                   const float box_max[3], int interpolation);

/* The unbounded medium that fills all space (by name; NULL clears). A medium of that name
 * added already must have no bounds; one added later is checked by the commit. */
beamrad_error beamrad_scene_set_global_medium(beamrad_scene* scene, const char* name);

/* Checks what needs the whole scene (see above); afterwards it is immutable.
 * BEAMRAD_ERROR_SCENE names the key and the reason, and leaves the scene editable;
 * BEAMRAD_ERROR_WRONG_STATE if already committed. */
beamrad_error beamrad_scene_commit(beamrad_scene* scene);

/* The image size of a committed scene (BEAMRAD_ERROR_WRONG_STATE before the commit). */
beamrad_error beamrad_scene_get_image_size(const beamrad_scene* scene, uint32_t* width,
                                           uint32_t* height);

/* ---------------------------------------------------------------------------------------- */
/* Prepared scenes: photon maps and the photon-disc hierarchy                               */

/* Builds the world, traces the photon maps and builds their hierarchy for a committed scene
 * (BEAMRAD_ERROR_WRONG_STATE if not committed), on `threads` worker threads (0: all cores),
 * which renders from the handle also use. `progress` may be NULL. Cancelling stops photon
 * tracing within one batch of paths and the radius pass within a few hundred photons; the
 * kD-tree and hierarchy builds run to their end. BEAMRAD_ERROR_OUT_OF_MEMORY: see MEMORY. */
beamrad_error beamrad_prepared_new(beamrad_scene* scene, uint32_t threads,
                                   beamrad_progress_fn progress, void* user,
                                   beamrad_prepared** out);

/* beamrad_prepared_new with the photon maps, radii, disc hierarchy and irradiance cache read
 * from the maps file at `maps_path` (written by beamrad_prepared_write_maps or
 * `beamrad prepare`) instead of built: renders from it are bit-identical to those of
 * beamrad_prepared_new, so tiles on many machines share one photon pass.
 * BEAMRAD_ERROR_INVALID_ARGUMENT, naming why, when the file is missing, made for another scene
 * or other settings (the samples per pixel may differ), of another format version or build,
 * truncated or damaged. */
beamrad_error beamrad_prepared_new_from_maps(beamrad_scene* scene, const char* maps_path,
                                             uint32_t threads, beamrad_progress_fn progress,
                                             void* user, beamrad_prepared** out);

/* Writes what renders of the prepared scene reuse across pixels (photon maps, radii, disc
 * hierarchy, irradiance cache records) to the maps file `path`, whole or not at all
 * (BEAMRAD_ERROR_IO naming the file). */
beamrad_error beamrad_prepared_write_maps(const beamrad_prepared* prepared, const char* path);

beamrad_error beamrad_prepared_retain(beamrad_prepared* prepared);
beamrad_error beamrad_prepared_release(beamrad_prepared* prepared);

beamrad_error beamrad_prepared_get_image_size(const beamrad_prepared* prepared,
                                              uint32_t* width, uint32_t* height);

/* The beam radiance estimate of the media alone along each ray's segment (every photon
 * depth up to max_depth; surfaces neither block nor add): rgb[3 i + c] for ray i, channel c.
 * ray_count >= 1 and rgb_count == 3 * ray_count. Every ray is checked before any is
 * evaluated: one invalid ray (NaN, zero direction, bad interval) fails the whole call with
 * BEAMRAD_ERROR_INVALID_ARGUMENT naming its index, and rgb is left untouched.
 * BEAMRAD_ERROR_WRONG_STATE when the scene has no photon discs (not the BEAM estimator, or no
 * medium that stores volume photons). Runs on the calling thread; deterministic. */
beamrad_error beamrad_prepared_beam_radiance(const beamrad_prepared* prepared,
                                             const beamrad_ray* rays, size_t ray_count,
                                             float* rgb, size_t rgb_count);

/* Renders the scene's image with its estimator into `rgb`: linear RGB, row-major from the
 * top-left pixel, rgb_count == width * height * 3 exactly. `progress` may be NULL; cancelling
 * stops within a row of pixels (rgb is then left untouched). */
beamrad_error beamrad_prepared_render(const beamrad_prepared* prepared, float* rgb,
                                      size_t rgb_count, beamrad_progress_fn progress,
                                      void* user);

/* Renders the pixels [x0, x1) x [y0, y1) of the image (a tile, pbrt's pixel bounds; 0 <= x0 <
 * x1 <= width, 0 <= y0 < y1 <= height, else BEAMRAD_ERROR_INVALID_ARGUMENT) into `rgb`:
 * linear RGB, row-major from pixel (x0, y0), rgb_count == (x1 - x0) * (y1 - y0) * 3 exactly.
 * The values are bit-identical to the same pixels of beamrad_prepared_render, and of any
 * process that prepares the same scene (see DETERMINISM), so tiles rendered by several
 * threads, processes or machines assemble into exactly the full image. Progress (stage
 * "render", rows of the tile) and cancelling as for beamrad_prepared_render. */
beamrad_error beamrad_prepared_render_region(const beamrad_prepared* prepared, uint32_t x0,
                                             uint32_t y0, uint32_t x1, uint32_t y1, float* rgb,
                                             size_t rgb_count, beamrad_progress_fn progress,
                                             void* user);

/* ---------------------------------------------------------------------------------------- */
/* Images                                                                                   */

/* Writes width * height linear RGB pixels (rgb_count == width * height * 3, row-major from
 * the top) to `path`; the extension picks the format: .exr (float), .pfm, .hdr, .png and .jpg
 * (sRGB, 8-bit). Non-finite pixels are refused; the file appears whole or not at all. */
beamrad_error beamrad_image_write(const char* path, const float* rgb, size_t rgb_count,
                                  uint32_t width, uint32_t height);

/* ---------------------------------------------------------------------------------------- */
/* For tests only                                                                           */

/* Panics inside the library on purpose, on one of its worker threads as a bug in a render
 * would; returns BEAMRAD_ERROR_INTERNAL with the message ("... a deliberate panic ...") and
 * its location, prints nothing, and sends the message to the log callback. Lets a host
 * check that no panic crosses the boundary and the process lives on. */
beamrad_error beamrad_debug_panic(void);

#ifdef __cplusplus
}
#endif

#endif /* BEAMRAD_H */
