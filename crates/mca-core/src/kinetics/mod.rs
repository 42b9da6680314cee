//! The kinetic generalization: three time parameters that make the
//! quasi-static element models dynamic (Grigoriev, Shilko, Skripnyak &
//! Psakhie, Int. J. Impact Eng. 123 (2019); reading of spec §4).
//!
//! * t_rel, relaxation time of local stresses (K1, [`relaxation`]);
//! * t_inc, incubation time of crack nucleation (K2, [`incubation`]);
//! * t_br, time of bond breaking (K3, in the step).
//!
//! Each time is given by a [`TimeLaw`]; all three at zero give back the
//! quasi-static models exactly.

pub mod incubation;
pub mod relaxation;

use serde::{Deserialize, Serialize};

/// A characteristic time as a function of the loading it acts under.
///
/// Only constant times exist so far; a tabulated, stress-dependent law
/// (spec §4.8 B) fits behind the same method.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum TimeLaw {
    /// The same time at every stress [s].
    Constant(f64),
}

impl TimeLaw {
    /// The time [s] at a stress ratio (σ_eq/σ_c for fracture, σ_int/Y for
    /// relaxation).
    #[inline]
    pub fn time(&self, _ratio: f64) -> f64 {
        match self {
            TimeLaw::Constant(t) => *t,
        }
    }

    /// The smallest time the law gives (for the resolution check).
    pub fn min_time(&self) -> f64 {
        match self {
            TimeLaw::Constant(t) => *t,
        }
    }
}

/// The three time parameters of a material.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Kinetics {
    /// Relaxation time of local stresses t_rel (K1).
    pub relaxation_time: TimeLaw,
    /// Incubation time of crack nucleation t_inc (K2).
    pub incubation_time: TimeLaw,
    /// Time of bond breaking t_br (K3).
    pub breaking_time: TimeLaw,
}

impl Kinetics {
    /// All three times zero: the quasi-static models.
    pub fn is_quasi_static(&self) -> bool {
        self.relaxation_time.min_time() <= 0.0
            && self.incubation_time.min_time() <= 0.0
            && self.breaking_time.min_time() <= 0.0
    }
}
