//! beamrad: volumetric photon mapping with the beam radiance estimate
//! (Jarosz, Zwicker & Jensen, "The Beam Radiance Estimate for Volumetric Photon Mapping", EG 2008).
//!
//! Data flows one way: scene file -> [`scene::Scene`] (validated plain data) -> photon maps ->
//! estimators -> [`image::Image`].

pub mod math;
pub mod rng;
pub mod scene;
pub mod embree;
pub mod image;
pub mod photon;
