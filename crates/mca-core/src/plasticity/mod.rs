//! Element plasticity models.

pub mod nikolaevsky;

pub use nikolaevsky::{Hardening, Nikolaevsky, Return};
