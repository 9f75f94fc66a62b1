//! What a render did, for `--stats`: every stage run or left out (with the reason), wall
//! seconds per stage, photon counts per map, rays and photon discs.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::estimate::Counters;
use crate::plan::Plan;
use crate::scene::{EstimatorKind, Scene};

#[derive(Clone, Debug, Serialize)]
pub struct StageStats {
    pub ran: bool,
    pub reason: String,
    pub seconds: f64,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct MapStats {
    pub photons_stored: u64,
    pub paths_emitted: u64,
    pub bytes: u64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Stats {
    pub estimator: String,
    /// The disc-gathering backend (beam estimator only).
    pub backend: Option<String>,
    pub threads: usize,
    /// The instruction set of the Embree kernels that intersected the surfaces ("avx" unless
    /// `BEAMRAD_EMBREE_CONFIG` chose others): the SSE2, SSE4.2 and AVX kernels give the same
    /// image; AVX2's and AVX-512's differ where a ray passes within rounding of a silhouette
    /// (docs/determinism.md).
    pub embree_kernels: String,
    pub width: u32,
    pub height: u32,
    /// Samples per pixel actually used (`path_spp` for the path estimator).
    pub spp: u32,
    pub seed: u64,
    pub stages: BTreeMap<String, StageStats>,
    /// Wall seconds per stage, plus `total`.
    pub seconds: BTreeMap<String, f64>,
    pub maps: BTreeMap<String, MapStats>,
    pub rays_traced: u64,
    pub photon_discs_gathered: u64,
    pub camera_samples: u64,
    /// Gather statistics per ray segment (beam estimator).
    pub discs_per_segment_mean: f64,
    pub discs_per_segment_max: u64,
    pub nodes_visited_per_segment_mean: f64,
    pub non_finite_samples: u64,
    pub estimated_bytes: u64,
    /// `integrator.final_gather` (photon-map estimators; 0 = the direct read).
    pub final_gather: u32,
    /// Final-gather rays traced (also counted in `rays_traced`), the cache's included.
    pub gather_rays: u64,
    /// Records of the irradiance cache (0 without one).
    pub cache_records: u64,
    /// Rays and gather rays of the cache's pre-pass (also counted in `rays_traced` and
    /// `gather_rays`).
    pub cache_rays: u64,
    /// First diffuse hits that no cache record reached (they read the surface map).
    pub cache_misses: u64,
    /// The pre-pass's counters, added to the render's.
    #[serde(skip)]
    cache_counters: Counters,
    /// A progressive render's passes (`render --passes/--time/--target-error`); the counts
    /// and stage seconds above are then the passes' sums.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub progressive: Option<ProgressiveStats>,
}

/// A progressive render ([`crate::progressive`]): how it shrank radii, how many passes it
/// ran and why it stopped, and each pass run in this session.
#[derive(Clone, Debug, Serialize)]
pub struct ProgressiveStats {
    pub alpha: f32,
    /// Passes in the image, a resumed checkpoint's included.
    pub passes: u32,
    /// `passes`, `time`, `target_error` or `cancelled`.
    pub stop: String,
    /// The estimated relMSE of the image's noise (none after one pass).
    pub error_estimate: Option<f64>,
    /// Wall seconds of the checkpoint's passes this render resumed from (0 if none).
    pub seconds_before_resume: f64,
    pub per_pass: Vec<PassStats>,
}

/// One pass of a progressive render.
#[derive(Clone, Debug, Serialize)]
pub struct PassStats {
    /// 0-based.
    pub pass: u32,
    pub seconds: f64,
    /// CPU seconds of the process over the pass, user and system, all threads
    /// ([`process_cpu_seconds`]): on a shared machine it moves far less than wall time.
    pub cpu_seconds: f64,
    /// Every photon radius's factor in this pass.
    pub radius_scale: f32,
    pub volume_paths_emitted: u64,
    /// The estimate once this pass was added.
    pub error_estimate: Option<f64>,
}

impl Stats {
    pub fn new(scene: &Scene, plan: &Plan, threads: usize) -> Stats {
        let stages = plan
            .stages
            .iter()
            .map(|s| {
                (
                    s.name.to_string(),
                    StageStats {
                        ran: s.run,
                        reason: s.reason.clone(),
                        seconds: 0.0,
                    },
                )
            })
            .collect();
        let seconds = [
            "photon_trace",
            "kdtree",
            "radii",
            "hierarchy",
            "render",
            "total",
        ]
        .iter()
        .map(|s| (s.to_string(), 0.0))
        .collect();
        Stats {
            estimator: scene.integrator.estimator.name().to_string(),
            backend: (scene.integrator.estimator == EstimatorKind::Beam)
                .then(|| scene.integrator.backend.name().to_string()),
            threads,
            embree_kernels: crate::embree::environment_kernels().to_string(),
            width: scene.render.width,
            height: scene.render.height,
            spp: scene.render.spp,
            seed: scene.render.seed,
            stages,
            seconds,
            maps: BTreeMap::new(),
            rays_traced: 0,
            photon_discs_gathered: 0,
            camera_samples: 0,
            discs_per_segment_mean: 0.0,
            discs_per_segment_max: 0,
            nodes_visited_per_segment_mean: 0.0,
            non_finite_samples: 0,
            estimated_bytes: plan.estimated_bytes,
            final_gather: scene.integrator.final_gather,
            gather_rays: 0,
            cache_records: 0,
            cache_rays: 0,
            cache_misses: 0,
            cache_counters: Counters::default(),
            progressive: None,
        }
    }

    /// Adds another pass's work to these statistics: stage seconds (not `total`), rays,
    /// discs, camera samples, gather rays and cache counts, photons per map.
    pub fn add_pass(&mut self, other: &Stats) {
        for (k, v) in &other.seconds {
            if k != "total" {
                self.record_seconds(k, *v);
            }
        }
        for (k, m) in &other.maps {
            let e = self.maps.entry(k.clone()).or_default();
            e.photons_stored += m.photons_stored;
            e.paths_emitted += m.paths_emitted;
            e.bytes = e.bytes.max(m.bytes);
        }
        let segments = |s: &Stats| {
            if s.discs_per_segment_mean > 0.0 {
                s.photon_discs_gathered as f64 / s.discs_per_segment_mean
            } else {
                0.0
            }
        };
        let (a, b) = (segments(self), segments(other));
        let nodes =
            self.nodes_visited_per_segment_mean * a + other.nodes_visited_per_segment_mean * b;
        self.rays_traced += other.rays_traced;
        self.photon_discs_gathered += other.photon_discs_gathered;
        self.camera_samples += other.camera_samples;
        if a + b > 0.0 {
            self.discs_per_segment_mean = self.photon_discs_gathered as f64 / (a + b);
            self.nodes_visited_per_segment_mean = nodes / (a + b);
        }
        self.discs_per_segment_max = self.discs_per_segment_max.max(other.discs_per_segment_max);
        self.non_finite_samples += other.non_finite_samples;
        self.gather_rays += other.gather_rays;
        self.cache_records += other.cache_records;
        self.cache_rays += other.cache_rays;
        self.cache_misses += other.cache_misses;
    }

    /// Adds `seconds` to stage `name` (and its entry in `stages`, if planned).
    pub fn record_seconds(&mut self, name: &str, seconds: f64) {
        *self.seconds.entry(name.to_string()).or_insert(0.0) += seconds;
        if let Some(s) = self.stages.get_mut(name) {
            s.seconds += seconds;
        }
    }

    /// The irradiance cache's size and the work of its pre-pass, `c`.
    pub fn set_cache(&mut self, records: usize, c: &Counters) {
        self.cache_records = records as u64;
        self.cache_rays = c.rays;
        self.cache_counters = *c;
    }

    /// The render's work `c` (the cache's pre-pass, if any, added to it).
    pub fn set_counters(&mut self, c: &Counters, camera_samples: u64) {
        let mut c = *c;
        c += self.cache_counters;
        let c = &c;
        self.rays_traced = c.rays;
        self.photon_discs_gathered = c.photons_gathered;
        self.camera_samples = camera_samples;
        let segs = c.gather_segments.max(1) as f64;
        self.discs_per_segment_mean = c.photons_gathered as f64 / segs;
        self.discs_per_segment_max = c.max_gathered;
        self.nodes_visited_per_segment_mean = c.nodes_visited as f64 / segs;
        self.non_finite_samples = c.non_finite_samples;
        self.gather_rays = c.gather_rays;
        self.cache_misses = c.cache_misses;
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|_| "{}".into())
    }
}

/// CPU seconds this process has used so far, user and system, all threads: fields 14 and 15
/// of `/proc/self/stat`, in the kernel's `USER_HZ` ticks (100 per second in Linux's user ABI
/// on every architecture it runs on); NaN where there is no such file. On a shared machine
/// wall time counts the time other processes hold the cores and CPU time does not, so the
/// sweep, the benchmarks and progressive passes report it beside wall time.
pub fn process_cpu_seconds() -> f64 {
    const USER_HZ: f64 = 100.0;
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    // The command name (field 2) is in parentheses and may hold spaces: count after it.
    let Some(rest) = stat.rfind(')').map(|i| &stat[i + 1..]) else {
        return f64::NAN;
    };
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // `rest` starts at field 3 (state): utime and stime are fields 14 and 15.
    match (fields.get(11), fields.get(12)) {
        (Some(u), Some(s)) => match (u.parse::<u64>(), s.parse::<u64>()) {
            (Ok(u), Ok(s)) => (u + s) as f64 / USER_HZ,
            _ => f64::NAN,
        },
        _ => f64::NAN,
    }
}
