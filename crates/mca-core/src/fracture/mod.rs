//! Fracture criteria of pairs.

pub mod drucker_prager;

pub use drucker_prager::DruckerPrager;
