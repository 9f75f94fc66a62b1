//! Rendering one image on many machines: the tiles a render is split into, their assembly,
//! and a render as jobs of a scheduler (Slurm).

pub mod slurm;
pub mod tiles;
