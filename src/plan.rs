//! The pipeline plan: which stages a scene needs, decided once before any work starts.
//!
//! A stage is left out when the scene cannot use it: no scattering medium means no volume
//! photons (and no marching or gathering), no diffuse surface or `surface_photons = 0` or
//! `max_depth = 1` means no surface photon map, the `path` estimator uses no photon maps.

use crate::scene::{EstimatorKind, RadiusRule, Scene};

/// One stage of the pipeline and whether it runs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PlannedStage {
    pub name: &'static str,
    pub run: bool,
    /// Why it runs or why it is left out.
    pub reason: String,
}

/// What a render of a scene will do.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Plan {
    pub estimator: EstimatorKind,
    pub stages: Vec<PlannedStage>,
    /// Photons to store in the volume map (0 when it is left out).
    pub volume_photons: usize,
    /// Photons to store in the surface map (0 when it is left out).
    pub surface_photons: usize,
    /// Estimated peak memory of photon maps, hierarchy, image and density grids, in bytes.
    pub estimated_bytes: u64,
}

/// Bytes per stored photon, as laid out in [`crate::photon::map::PhotonMap`]: the kD-tree
/// node (position and split, 16), the position again in tree order (12), the tree order (4),
/// direction (12), power (12), depth (1), medium (2) and, in a surface map with caustics,
/// the caustic flag (1).
pub const BYTES_PER_PHOTON: u64 = 60;
/// Bytes per traced photon alive while its map is built: the tracer's `Photon` (40), the
/// positions copied out for the tree build (12) and the build's scratch (~16); freed once
/// the map exists. Measured: peak RSS of 110 bytes per photon at 1e8 photons
/// (docs/benchmarks.md, "Memory and 1e8 photons"), within `BYTES_PER_PHOTON` plus this.
pub const BYTES_PER_TRACED_PHOTON: u64 = 68;
/// Bytes per photon of the BBH at the peak of its build: one box per kD-tree node (24, freed
/// once the wide nodes exist) and the wide nodes (~5 per photon measured: 240 bytes per wide
/// node, one per ~48 photons), rounded up to 32.
pub const BYTES_PER_BBH_NODE: u64 = 32;
/// Bytes per photon of the photon discs: radius and radius squared (8), the BBH's leaf records
/// (copies of `[x, y, z, r^2]`, 64 bytes per 4 discs, leaves of 8-16 padded to a multiple of
/// 4, and one 64-byte record of quad spheres per leaf: 20-29) and a BBH node. The leaf
/// records are made after the kD-tree boxes are freed, so the build's peak is the larger of
/// boxes and wide nodes (~29) and wide nodes and leaf records (~25-34): the 16 here and the
/// node's 32 cover both.
/// (Embree's BVH needs more, [`BYTES_PER_EMBREE_DISC`].) Measured peak RSS at 1e7 photons:
/// docs/benchmarks.md.
pub const BYTES_PER_DISC_NODE: u64 = 8 + 16 + BYTES_PER_BBH_NODE;
/// Bytes per photon of the Embree backend: the bounds array (24, copied once into the scene)
/// and Embree's BVH and build buffers, measured as peak RSS (docs/benchmarks.md).
pub const BYTES_PER_EMBREE_DISC: u64 = 8 + 24 + 96;
/// Bytes per pixel at the peak of a render: the image (f32 RGB, 12) and the interleaved copy
/// the image writer hands to the encoder (12).
pub const BYTES_PER_PIXEL: u64 = 24;

impl Plan {
    pub fn new(scene: &Scene) -> Plan {
        let est = scene.integrator.estimator;
        let photon_based = !matches!(est, EstimatorKind::Path | EstimatorKind::Analytic);
        let scattering = scene
            .media
            .iter()
            .enumerate()
            .filter(|(i, m)| m.bounds.is_some() || scene.global_medium == Some(*i))
            .any(|(_, m)| m.sigma_s.max_element() > 0.0);
        let diffuse = scene.shapes.iter().any(|s| {
            s.material
                .is_some_and(|m| scene.materials[m].kind.has_diffuse_part())
        });

        let volume = if !photon_based {
            Err(format!("the {} estimator uses no photon maps", est.name()))
        } else if !scattering {
            Err("no medium scatters light".to_string())
        } else if scene.integrator.volume_photons == 0 {
            Err("integrator.volume_photons = 0".to_string())
        } else {
            Ok(format!(
                "{} photons in the medium",
                scene.integrator.volume_photons
            ))
        };
        let surface = if !photon_based {
            Err(format!("the {} estimator uses no photon maps", est.name()))
        } else if scene.render.max_depth < 2 {
            Err("max_depth = 1: surfaces are lit directly only".to_string())
        } else if !diffuse {
            Err("no diffuse surface to hold photons".to_string())
        } else if scene.integrator.surface_photons == 0 {
            Err("integrator.surface_photons = 0".to_string())
        } else {
            Ok(format!(
                "{} photons on diffuse surfaces for indirect light",
                scene.integrator.surface_photons
            ))
        };
        let any_map = volume.is_ok() || surface.is_ok();
        let stage = |name: &'static str, r: Result<String, String>| match r {
            Ok(reason) => PlannedStage {
                name,
                run: true,
                reason,
            },
            Err(reason) => PlannedStage {
                name,
                run: false,
                reason,
            },
        };
        let photon_trace = if any_map {
            Ok("volume and/or surface map needed".into())
        } else {
            Err("no photon map needed".into())
        };
        let kdtree = if any_map {
            Ok("balanced kD-tree over each photon map".into())
        } else {
            Err("no photon map".into())
        };
        let radii = match (&volume, est) {
            (Ok(_), EstimatorKind::Beam) if scene.integrator.radius > 0.0 => {
                Ok(format!("fixed radius {}", scene.integrator.radius))
            }
            (Ok(_), EstimatorKind::Beam) => {
                let k = scene.integrator.k;
                let (m, _) = crate::photon::radius::rule_search(scene.integrator.radius_rule, k);
                Ok(match scene.integrator.radius_rule {
                    RadiusRule::Knn => format!("adaptive radius from the k = {k} nearest photons"),
                    RadiusRule::KnnExtrapolated => format!(
                        "adaptive radius from the {m} nearest photons, extrapolated to k = {k}"
                    ),
                    RadiusRule::AreaRatio => format!(
                        "adaptive radius from the {m} nearest photons, scaled by area to k = {k}"
                    ),
                })
            }
            (Ok(_), _) => Err("the conventional estimate searches neighbours at each step".into()),
            (Err(_), _) => Err("no volume photon map".into()),
        };
        let hierarchy = match (&volume, est) {
            (Ok(_), EstimatorKind::Beam) => Ok(format!(
                "photon-disc hierarchy ({})",
                scene.integrator.backend.name()
            )),
            (Ok(_), _) => Err("only the beam estimate gathers photon discs".into()),
            (Err(_), _) => Err("no volume photon map".into()),
        };
        let i = &scene.integrator;
        let irradiance_cache = if !photon_based {
            Err(format!("the {} estimator does not gather", est.name()))
        } else if i.final_gather == 0 {
            Err("integrator.final_gather = 0: the first diffuse hit reads the photon map".into())
        } else if i.irradiance_cache == 0.0 {
            Err("integrator.irradiance_cache = 0: every camera sample gathers".into())
        } else if scene.render.max_depth < 2 {
            Err("max_depth = 1: no indirect light to gather".into())
        } else if !diffuse {
            Err("no diffuse surface to gather at".into())
        } else {
            Ok(format!(
                "final gathers of {} rays at pre-pass points, reused within a = {}",
                i.final_gather, i.irradiance_cache
            ))
        };
        let vol_n = if volume.is_ok() {
            scene.integrator.volume_photons
        } else {
            0
        };
        let surf_n = if surface.is_ok() {
            scene.integrator.surface_photons
        } else {
            0
        };
        let pixels = scene.render.width as u64 * scene.render.height as u64;
        let hier = if hierarchy.is_ok() {
            let per = match scene.integrator.backend {
                crate::scene::Backend::Embree => BYTES_PER_EMBREE_DISC,
                _ => BYTES_PER_DISC_NODE,
            };
            vol_n as u64 * per
        } else {
            0
        };
        // The traced photons of the larger map are alive while its tree is built, before any
        // hierarchy exists: the peak is whichever of the two is larger.
        let traced = vol_n.max(surf_n) as u64 * BYTES_PER_TRACED_PHOTON;
        // Density grids are read with the scene, so their size is known exactly.
        let grids: u64 = scene
            .media
            .iter()
            .filter_map(|m| m.density.as_ref())
            .map(|g| g.memory_bytes())
            .sum();
        let estimated_bytes = (vol_n as u64 + surf_n as u64) * BYTES_PER_PHOTON
            + hier.max(traced)
            + pixels * BYTES_PER_PIXEL
            + grids;
        let stages = vec![
            stage("photon_trace", photon_trace),
            stage("volume_map", volume),
            stage("surface_map", surface),
            stage("kdtree", kdtree),
            stage("radii", radii),
            stage("hierarchy", hierarchy),
            stage("irradiance_cache", irradiance_cache),
            PlannedStage {
                name: "render",
                run: true,
                reason: format!("{} estimator", est.name()),
            },
        ];
        Plan {
            estimator: est,
            stages,
            volume_photons: vol_n,
            surface_photons: surf_n,
            estimated_bytes,
        }
    }

    pub fn runs(&self, name: &str) -> bool {
        self.stages.iter().any(|s| s.name == name && s.run)
    }

    /// Refuses a render whose estimated memory exceeds the least of the limits this process
    /// runs under ([`memory_limit`]), with the estimate and that limit in the message.
    pub fn check_memory(&self) -> Result<(), String> {
        match enforced_memory_limit() {
            Some(limit) if self.estimated_bytes > limit.bytes => Err(format!(
                "the render needs about {:.1} GiB (photon maps, hierarchy, image) but only {:.1} GiB {}",
                gib(self.estimated_bytes),
                gib(limit.bytes),
                limit.source.describe()
            )),
            _ => Ok(()),
        }
    }
}

pub use crate::memory::gib;

/// Caps the memory a render may use, in bytes (e.g. `BEAMRAD_MEMORY_LIMIT=8589934592`), below
/// what the machine reports: for shared hosts, and for tests of the refusal. `off` skips the
/// refusal altogether (the estimate is an upper bound): a render that does not fit then fails
/// at its first large allocation that does not fit, with the same error, instead of up front.
pub const MEMORY_LIMIT_VAR: &str = "BEAMRAD_MEMORY_LIMIT";

/// Where a memory limit comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LimitSource {
    /// `MemAvailable` in /proc/meminfo.
    Available,
    /// The cgroup v2 headroom, `memory.max - memory.current`.
    Cgroup,
    /// [`MEMORY_LIMIT_VAR`].
    Variable,
    /// The address-space limit (`RLIMIT_AS`, `ulimit -v`) less the process's size (`VmSize`).
    AddressSpace,
    /// The data-segment limit (`RLIMIT_DATA`, `ulimit -d`) less the process's data (`VmData`).
    DataSegment,
}

impl LimitSource {
    /// The end of "only N GiB ...": what the limit is.
    pub fn describe(self) -> String {
        match self {
            LimitSource::Available => "of memory is available".into(),
            LimitSource::Cgroup => "is left under the cgroup's memory.max".into(),
            LimitSource::Variable => format!("is allowed by {MEMORY_LIMIT_VAR}"),
            LimitSource::AddressSpace => {
                "of address space is left under the process's RLIMIT_AS (ulimit -v)".into()
            }
            LimitSource::DataSegment => {
                "of data segment is left under the process's RLIMIT_DATA (ulimit -d)".into()
            }
        }
    }
}

/// The memory a render may still use, in bytes, and the limit that sets it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MemoryLimit {
    pub bytes: u64,
    pub source: LimitSource,
}

/// The memory a render may use: the least of `MemAvailable` (/proc/meminfo), the cgroup v2
/// headroom (inside a container /proc/meminfo shows the host's memory, not the container's),
/// `BEAMRAD_MEMORY_LIMIT`, and the headroom under the process's own resource limits: an
/// allocation beyond `RLIMIT_AS` or `RLIMIT_DATA` fails however much memory the machine has
/// (a host process may run under `ulimit -v`). `None` when none is known.
///
/// The rlimit headroom is the limit less what the process maps already (`VmSize`, `VmData`),
/// so it shrinks as the process grows: [`crate::render::Prepared::new`] checks once up front
/// and again once Embree's device, the worker threads and the surfaces are in place (on
/// 2 cores they map about 0.4 GiB of address space, measured).
pub fn memory_limit() -> Option<MemoryLimit> {
    let meminfo = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|text| proc_kib(&text, "MemAvailable:"));
    let read_u64 =
        |path: &str| -> Option<u64> { std::fs::read_to_string(path).ok()?.trim().parse().ok() };
    // "max" (no limit) does not parse, which is what it means.
    let cgroup = read_u64("/sys/fs/cgroup/memory.max")
        .map(|max| max.saturating_sub(read_u64("/sys/fs/cgroup/memory.current").unwrap_or(0)));
    let variable = std::env::var(MEMORY_LIMIT_VAR)
        .ok()
        .and_then(|v| v.trim().parse::<u64>().ok());
    let limits = std::fs::read_to_string("/proc/self/limits").unwrap_or_default();
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let headroom = |limit_name: &str, usage_key: &str| {
        let limit = soft_limit(&limits, limit_name)?;
        Some(limit.saturating_sub(proc_kib(&status, usage_key).unwrap_or(0)))
    };
    [
        (meminfo, LimitSource::Available),
        (cgroup, LimitSource::Cgroup),
        (variable, LimitSource::Variable),
        (
            headroom("Max address space", "VmSize:"),
            LimitSource::AddressSpace,
        ),
        (
            headroom("Max data size", "VmData:"),
            LimitSource::DataSegment,
        ),
    ]
    .into_iter()
    .filter_map(|(bytes, source)| bytes.map(|bytes| MemoryLimit { bytes, source }))
    .min_by_key(|l| l.bytes)
}

/// The limit renders are refused beyond: [`memory_limit`], or `None` when
/// `BEAMRAD_MEMORY_LIMIT=off`.
pub fn enforced_memory_limit() -> Option<MemoryLimit> {
    let off = std::env::var(MEMORY_LIMIT_VAR).is_ok_and(|v| v.trim() == "off");
    if off {
        None
    } else {
        memory_limit()
    }
}

/// [`enforced_memory_limit`] in bytes.
pub fn available_memory_bytes() -> Option<u64> {
    enforced_memory_limit().map(|l| l.bytes)
}

/// The value of a `Key:   123 kB` line of /proc/meminfo or /proc/self/status, in bytes.
fn proc_kib(text: &str, key: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with(key))?;
    let kib: u64 = line[key.len()..].split_whitespace().next()?.parse().ok()?;
    Some(kib.saturating_mul(1024))
}

/// The soft limit of the /proc/self/limits row `name` (`Max address space   1536000000
/// unlimited   bytes`); `None` when unlimited or absent. Read from /proc rather than with
/// `getrlimit`, which would be the crate's only `unsafe` outside its FFI modules.
fn soft_limit(limits: &str, name: &str) -> Option<u64> {
    let line = limits.lines().find(|l| l.starts_with(name))?;
    line[name.len()..].split_whitespace().next()?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: &str =
        "Limit                     Soft Limit           Hard Limit           Units     \n\
        Max data size             unlimited            unlimited            bytes     \n\
        Max stack size            8388608              unlimited            bytes     \n\
        Max address space         1536000000           unlimited            bytes     \n";

    #[test]
    fn rlimits_and_proc_sizes_parse() {
        assert_eq!(soft_limit(LIMITS, "Max address space"), Some(1_536_000_000));
        assert_eq!(soft_limit(LIMITS, "Max data size"), None);
        assert_eq!(soft_limit(LIMITS, "Max stack size"), Some(8_388_608));
        let status = "Name:\tbeamrad\nVmPeak:\t  965952 kB\nVmSize:\t  491204 kB\n";
        assert_eq!(proc_kib(status, "VmSize:"), Some(491_204 * 1024));
        assert_eq!(proc_kib(status, "VmData:"), None);
    }

    #[test]
    fn this_process_has_a_memory_limit() {
        // MemAvailable exists on every Linux this runs on.
        let limit = memory_limit().expect("a memory limit");
        assert!(limit.bytes > 0);
    }
}
