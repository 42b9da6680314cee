//! # mca-lab
//!
//! The virtual laboratory: runs with their measurements (moduli from a
//! stress–strain curve, wave speeds), and the test protocols, sweeps and
//! calibration built on them.

pub mod protocol;
pub mod run;
pub mod shpb;

pub use run::{Control, Measures, Observer, Outcome, Plan, Progress, Row, WaveProbe};
pub mod calibrate;
pub mod timelaw;
