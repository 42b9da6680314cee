//! # mca-core
//!
//! The movable cellular automata (MCA) method: simply deformable elements
//! with many-body pair forces (Psakhie, Shilko, Smolin et al.), integrated
//! explicitly. This crate holds the state, the packings, the pair law, the
//! loading and the step; it knows nothing of files or command lines.
//!
//! Everything is SI and `f64`. Equations and the reading taken of each are in
//! `docs/model.md` of the repository.

pub mod fracture;
pub mod fragments;
pub mod geometry;
pub mod kernels;
pub mod kinetics;
pub mod material;
pub mod math;
pub mod plasticity;

pub use material::{ElasticConstants, Material};
pub use math::Sym;
pub mod law;
pub mod loading;
pub mod sim;
pub mod specimen;
pub mod state;
pub mod step;

pub use geometry::Lattice;
pub use sim::{Dimension, SimError, Simulation};
pub use specimen::{Axis, Shape, Specimen, SpecimenSpec};
