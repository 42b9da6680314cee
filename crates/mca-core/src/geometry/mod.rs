//! Packings: lattices, jitter, contact areas and element volumes.

pub mod cells;
pub mod closure;
pub mod lattice;

pub use closure::{build_geometry, BlockGeometry, GeometryError, GeometryReport, SurfaceReport};
pub use lattice::{BlockPair, Lattice, LatticeBlock};
