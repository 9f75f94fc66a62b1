//! Rendering one image on many machines: the tiles a render is split into and their assembly.

pub mod tiles;
