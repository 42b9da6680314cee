//! # mca-io
//!
//! The boundary of mca: scenario files and units, and the output formats
//! (VTU/PVD for ParaView, CSV, JSON). Everything inside is SI `f64`; units
//! are parsed here and nowhere else.

pub mod atomic;
pub mod build;
pub mod calibration_data;
pub mod checkpoint;
pub mod job;
pub mod output;
pub mod plot;
pub mod protocol;
pub mod scenario;
pub mod shpb;
pub mod units;
pub mod vtu;
