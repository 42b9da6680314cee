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
/// A time law gives the time at a stress ratio: σ_eq/σ_c for the incubation
/// of fracture, σ_int/Y (the Mises–Schleicher equivalent stress over the
/// current yield stress) for relaxation. A [`TimeLaw::Table`] interpolates
/// linearly between its points and is flat outside them, so a table of one
/// repeated time is the constant law (spec §4.8 B).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum TimeLaw {
    /// The same time at every stress [s].
    Constant(f64),
    /// Times [s] at increasing stress ratios, not increasing with stress
    /// (so the first time is the longest and the last the shortest; build
    /// it with [`TimeLaw::table`] to have that checked).
    Table {
        /// Stress ratios, strictly increasing [-].
        ratio: Vec<f64>,
        /// Times at those ratios [s], positive and not increasing.
        time: Vec<f64>,
    },
}

/// Why a table cannot be a time law.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TableError {
    /// Fewer than two points.
    #[error("has {0} point(s); a table law needs at least two")]
    TooShort(usize),
    /// The ratio and time lists differ in length.
    #[error("has {0} ratios but {1} times; give one time per ratio")]
    Lengths(usize, usize),
    /// A ratio that is not positive and finite, or not above the previous one.
    #[error("ratio {value} at point {index} must be positive and above the previous ratio")]
    Ratio {
        /// Point (from 1).
        index: usize,
        /// Its ratio.
        value: f64,
    },
    /// A time that is not positive and finite.
    #[error("time {value} s at point {index} must be positive")]
    Time {
        /// Point (from 1).
        index: usize,
        /// Its time [s].
        value: f64,
    },
    /// A time above the one before it.
    #[error("time {value} s at ratio {ratio} is above the time {before} s at the ratio below it; times must not increase with stress")]
    Increasing {
        /// The ratio of the offending point.
        ratio: f64,
        /// Its time [s].
        value: f64,
        /// The time at the ratio before [s].
        before: f64,
    },
}

impl TimeLaw {
    /// A table law, checked: at least two points, ratios positive and
    /// increasing, times positive and not increasing with the ratio.
    pub fn table(ratio: Vec<f64>, time: Vec<f64>) -> Result<TimeLaw, TableError> {
        if ratio.len() != time.len() {
            return Err(TableError::Lengths(ratio.len(), time.len()));
        }
        if ratio.len() < 2 {
            return Err(TableError::TooShort(ratio.len()));
        }
        for k in 0..ratio.len() {
            let (r, t) = (ratio[k], time[k]);
            if !(r.is_finite() && r > 0.0) || (k > 0 && r <= ratio[k - 1]) {
                return Err(TableError::Ratio {
                    index: k + 1,
                    value: r,
                });
            }
            if !(t.is_finite() && t > 0.0) {
                return Err(TableError::Time {
                    index: k + 1,
                    value: t,
                });
            }
            if k > 0 && t > time[k - 1] {
                return Err(TableError::Increasing {
                    ratio: r,
                    value: t,
                    before: time[k - 1],
                });
            }
        }
        Ok(TimeLaw::Table { ratio, time })
    }

    /// The time [s] at a stress ratio (σ_eq/σ_c for fracture, σ_int/Y for
    /// relaxation).
    #[inline]
    pub fn time(&self, ratio: f64) -> f64 {
        match self {
            TimeLaw::Constant(t) => *t,
            TimeLaw::Table { ratio: r, time: t } => {
                let n = r.len();
                if ratio.is_nan() || ratio <= r[0] {
                    return t[0];
                }
                if ratio >= r[n - 1] {
                    return t[n - 1];
                }
                // First knot above the ratio (the knots are few).
                let k = r.partition_point(|&x| x <= ratio);
                let f = (ratio - r[k - 1]) / (r[k] - r[k - 1]);
                t[k - 1] + f * (t[k] - t[k - 1])
            }
        }
    }

    /// The smallest time the law gives (for the resolution check).
    pub fn min_time(&self) -> f64 {
        match self {
            TimeLaw::Constant(t) => *t,
            TimeLaw::Table { time, .. } => time[time.len() - 1],
        }
    }

    /// The largest time the law gives: the time at and below the first
    /// ratio, since times do not increase with stress.
    pub fn max_time(&self) -> f64 {
        match self {
            TimeLaw::Constant(t) => *t,
            TimeLaw::Table { time, .. } => time[0],
        }
    }

    /// Whether the time is the same at every stress.
    pub fn is_constant(&self) -> bool {
        matches!(self, TimeLaw::Constant(_))
    }

    /// The same law with every time mapped by `f` (time scaling of slow
    /// rates). A table keeps its ratios; `f` must not reverse the order of
    /// times.
    pub fn map_times(&self, f: impl Fn(f64) -> f64) -> TimeLaw {
        match self {
            TimeLaw::Constant(t) => TimeLaw::Constant(f(*t)),
            TimeLaw::Table { ratio, time } => TimeLaw::Table {
                ratio: ratio.clone(),
                time: time.iter().map(|&t| f(t)).collect(),
            },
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
