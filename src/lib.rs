//! beamrad: volumetric photon mapping with the beam radiance estimate
//! (Jarosz, Zwicker & Jensen, "The Beam Radiance Estimate for Volumetric Photon Mapping", EG 2008).
//!
//! Data flows one way: scene file -> [`scene::Scene`] (validated plain data) -> photon maps ->
//! estimators -> [`image::Image`].

// `!(x > 0.0)` is the NaN-safe test used on purpose throughout: it treats NaN as "not positive".
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod atomic_file;
pub mod bench;
pub mod camera;
pub mod capi;
pub mod compare;
pub mod embree;
pub mod estimate;
pub mod farm;
pub mod fingerprint;
pub mod geometry;
pub mod image;
pub mod info;
pub mod light;
pub mod maps_file;
pub mod material;
pub mod math;
pub mod medium;
pub mod memory;
pub mod phase;
pub mod photon;
pub mod pixel;
pub mod plan;
pub mod progressive;
pub mod render;
pub mod rng;
pub mod sampler;
pub mod scene;
pub mod stats;
pub mod sweep;
pub mod texture;
pub mod world;
