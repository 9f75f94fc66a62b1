//! TEMPORARY (merged with the kdtree branch's module).
pub mod map;
pub mod trace;
