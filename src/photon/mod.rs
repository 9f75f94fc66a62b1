//! Volume photon map acceleration: the kD-tree over photon positions, adaptive photon radii, the
//! photon-disc test, and the bounding-box hierarchy over photon discs that the beam radiance
//! estimate gathers with (Jarosz, Zwicker & Jensen 2008, section 4: steps 1-4).
//!
//! Everything here works in **tree order**: [`kdtree::KdTree::build`] permutes the photons so
//! that node `i` holds photon `i`; radii and BBH boxes are indexed by the same slot.

pub mod bbh;
pub mod disc;
pub mod kdtree;
pub mod map;
pub mod occupancy;
pub mod radius;
pub mod trace;
