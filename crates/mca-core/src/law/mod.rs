//! Pair laws.

pub mod elastic;
