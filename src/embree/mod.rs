//! TEMPORARY stub with the agreed API (replaced by the real wrapper from the ffi branch).
#![allow(dead_code, unused_variables)]
use crate::math::{Aabb, Ray, Vec3};

#[derive(Clone)]
pub struct Device;
impl Device {
    pub fn new() -> Result<Device, EmbreeError> {
        Err(EmbreeError::Stub)
    }
}
#[derive(Debug, thiserror::Error)]
pub enum EmbreeError {
    #[error("stub")]
    Stub,
}
#[derive(Debug, thiserror::Error)]
pub enum RayError {
    #[error("stub")]
    Stub,
}
pub struct TriangleMesh<'a> {
    pub positions: &'a [Vec3],
    pub indices: &'a [[u32; 3]],
}
pub struct Hit {
    pub t: f32,
    pub geom_id: u32,
    pub prim_id: u32,
    pub u: f32,
    pub v: f32,
    pub ng: Vec3,
}
pub struct SurfaceScene;
impl SurfaceScene {
    pub fn new(device: &Device, meshes: &[TriangleMesh]) -> Result<SurfaceScene, EmbreeError> {
        Err(EmbreeError::Stub)
    }
    pub fn intersect(&self, ray: &Ray, tmin: f32, tmax: f32) -> Result<Option<Hit>, RayError> {
        Err(RayError::Stub)
    }
    pub fn occluded(&self, ray: &Ray, tmin: f32, tmax: f32) -> Result<bool, RayError> {
        Err(RayError::Stub)
    }
}
pub struct VisitStats {
    pub callbacks: u64,
}
pub struct DiscScene;
impl DiscScene {
    pub fn new(device: &Device, bounds: &[Aabb]) -> Result<DiscScene, EmbreeError> {
        Err(EmbreeError::Stub)
    }
    pub fn visit(
        &self,
        ray: &Ray,
        tmin: f32,
        tmax: f32,
        visit: &mut dyn FnMut(u32),
    ) -> Result<VisitStats, RayError> {
        Err(RayError::Stub)
    }
}
pub fn set_flush_denormals() {}
