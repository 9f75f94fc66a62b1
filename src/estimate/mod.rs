//! Radiance estimators: `path` (the reference), and the photon-map estimators `conventional`
//! (ray marching) and `beam` (the beam radiance estimate).

pub mod analytic;
pub mod beam;
pub mod cache;
pub mod conventional;
pub mod equiangular;
pub mod gather;
pub mod maps;
pub mod mis;
pub mod path;
pub mod photon_path;
pub mod surface;
/// Work counted per pixel sample and summed per render (deterministic: no shared atomics).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Rays sent to Embree (intersection and shadow queries).
    pub rays: u64,
    /// Photon discs gathered (beam) or photons used (conventional).
    pub photons_gathered: u64,
    /// Hierarchy nodes or Embree callbacks visited.
    pub nodes_visited: u64,
    /// Camera ray segments that gathered photons.
    pub gather_segments: u64,
    /// The largest number of discs gathered on one segment.
    pub max_gathered: u64,
    /// Samples that came out non-finite and were dropped (should stay 0).
    pub non_finite_samples: u64,
    /// Final-gather rays traced (each also counted in `rays`).
    pub gather_rays: u64,
    /// First diffuse hits that found no irradiance-cache record and read the surface map.
    pub cache_misses: u64,
}

impl std::ops::AddAssign for Counters {
    fn add_assign(&mut self, o: Counters) {
        self.rays += o.rays;
        self.photons_gathered += o.photons_gathered;
        self.nodes_visited += o.nodes_visited;
        self.gather_segments += o.gather_segments;
        self.max_gathered = self.max_gathered.max(o.max_gathered);
        self.non_finite_samples += o.non_finite_samples;
        self.gather_rays += o.gather_rays;
        self.cache_misses += o.cache_misses;
    }
}
