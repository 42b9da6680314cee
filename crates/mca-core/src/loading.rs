//! Boundaries and loading: named element groups, velocity drivers, and the
//! periodic cell with a prescribed homogeneous velocity gradient.

use crate::specimen::Axis;
use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

/// How a group's elements are chosen, by their initial positions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Selection {
    /// Every element.
    All,
    /// The elements within `depth` of the specimen's extreme along `axis`
    /// (the layer at the minimum side when `max` is false).
    Layer {
        /// The axis.
        axis: Axis,
        /// Which side.
        max: bool,
        /// Thickness of the layer, measured from the outermost centre [m].
        depth: f64,
    },
    /// The elements whose centres lie in an axis-aligned box.
    Region {
        /// Lower corner [m].
        min: DVec3,
        /// Upper corner [m].
        max: DVec3,
    },
}

impl Selection {
    /// Indices of the selected elements.
    pub fn select(&self, positions: &[DVec3]) -> Vec<u32> {
        match self {
            Selection::All => (0..positions.len() as u32).collect(),
            Selection::Layer { axis, max, depth } => {
                let a = axis.index();
                let ext = if *max {
                    positions.iter().fold(f64::NEG_INFINITY, |m, p| m.max(p[a]))
                } else {
                    positions.iter().fold(f64::INFINITY, |m, p| m.min(p[a]))
                };
                positions
                    .iter()
                    .enumerate()
                    .filter(|(_, p)| (p[a] - ext).abs() <= *depth)
                    .map(|(k, _)| k as u32)
                    .collect()
            }
            Selection::Region { min, max } => positions
                .iter()
                .enumerate()
                .filter(|(_, p)| p.cmpge(*min).all() && p.cmple(*max).all())
                .map(|(k, _)| k as u32)
                .collect(),
        }
    }
}

/// A named set of elements.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Group {
    /// Name used in outputs.
    pub name: String,
    /// Element indices, ascending.
    pub members: Vec<u32>,
}

/// Smooth start of a load: `sin(π t / (2 t_r))` for `t < t_r`, then 1
/// (spec §1.14). A zero ramp time starts at once.
pub fn ramp_factor(t: f64, ramp: f64) -> f64 {
    if ramp <= 0.0 || t >= ramp {
        1.0
    } else if t <= 0.0 {
        0.0
    } else {
        (0.5 * std::f64::consts::PI * t / ramp).sin()
    }
}

/// A group driven with a prescribed velocity.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Driver {
    /// Index of the group.
    pub group: usize,
    /// Prescribed velocity components [m/s]; `None` leaves a component free
    /// (a frictionless platen leaves the lateral ones free).
    pub velocity: [Option<f64>; 3],
    /// Ramp time of the smooth start [s].
    pub ramp: f64,
    /// Time after which the group is released and moves freely [s].
    pub release: Option<f64>,
    /// Hold the elements' rotation at zero (a bonded platen).
    pub fix_rotation: bool,
}

impl Driver {
    /// Whether the driver acts at time `t`.
    pub fn active(&self, t: f64) -> bool {
        self.release.is_none_or(|r| t < r)
    }

    /// Prescribed velocity components at time `t`.
    pub fn velocity_at(&self, t: f64) -> [Option<f64>; 3] {
        let f = ramp_factor(t, self.ramp);
        self.velocity.map(|c| c.map(|v| v * f))
    }
}

/// The periodic cell: its box and the homogeneous velocity gradient imposed
/// on it. Along non-periodic axes the box only serves the images of
/// bonds, which do not exist there.
/// A pressure on part of the surface, applied as dead-load tractions: element
/// k of `members` gets the force −p(t) A_k, with A_k its exposed area vector
/// (outward, see `Simulation::surface_area_vectors`) and p ramped in like a
/// driver. Used for the confining pressure of triaxial tests.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SurfaceLoad {
    /// Loaded elements.
    pub members: Vec<u32>,
    /// Their exposed area vectors [m²].
    pub area: Vec<DVec3>,
    /// Pressure once ramped in [Pa] (compression positive).
    pub pressure: f64,
    /// Ramp time [s] (the sine ramp of [`ramp_factor`]).
    pub ramp: f64,
}

impl SurfaceLoad {
    /// Pressure at time `t` [Pa].
    pub fn pressure_at(&self, t: f64) -> f64 {
        self.pressure * ramp_factor(t, self.ramp)
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// Periodic axes.
    pub periodic: [bool; 3],
    /// Initial box matrix H⁰ (columns are the cell vectors) [m].
    pub h0: DMat3,
    /// Current box matrix H [m].
    pub h: DMat3,
    /// Target velocity gradient L [1/s]; the imposed one is L · ramp(t).
    pub velocity_gradient: DMat3,
    /// Ramp time of the velocity gradient [s].
    pub ramp: f64,
    /// Target average normal stress along each axis [Pa]: where set, the
    /// diagonal rate of the gradient along that axis is not prescribed but
    /// adjusted each step to hold the cell's average stress at the target
    /// (uniaxial stress, confinement).
    pub stress_control: [Option<f64>; 3],
    /// Response time of the stress control [s].
    pub control_time: f64,
    /// Stiffness the control divides by [Pa] (the P-wave modulus).
    pub control_modulus: f64,
    /// Current controlled rates [1/s].
    pub control_rate: [f64; 3],
}

impl Cell {
    /// A box cell of the given size with no imposed flow.
    pub fn new(size: DVec3, periodic: [bool; 3]) -> Cell {
        let h = DMat3::from_diagonal(size);
        Cell {
            periodic,
            h0: h,
            h,
            velocity_gradient: DMat3::ZERO,
            ramp: 0.0,
            stress_control: [None; 3],
            control_time: 0.0,
            control_modulus: 0.0,
            control_rate: [0.0; 3],
        }
    }

    /// Whether a homogeneous flow is imposed.
    pub fn has_flow(&self) -> bool {
        self.velocity_gradient != DMat3::ZERO || self.stress_control.iter().any(|c| c.is_some())
    }

    /// The imposed velocity gradient at time `t`, controlled rates included.
    pub fn gradient_at(&self, t: f64) -> DMat3 {
        let mut l = self.velocity_gradient * ramp_factor(t, self.ramp);
        for a in 0..3 {
            if self.stress_control[a].is_some() {
                let mut c = l.col(a);
                c[a] = self.control_rate[a];
                *l.col_mut(a) = c;
            }
        }
        l
    }

    /// Update the controlled rates from the cell's average stress
    /// (first order: ε̇ = −(σ − σ_target)/(M t_c)).
    pub fn update_control(&mut self, average_stress: &crate::math::Sym) {
        for a in 0..3 {
            if let Some(target) = self.stress_control[a] {
                self.control_rate[a] =
                    -(average_stress.0[a] - target) / (self.control_modulus * self.control_time);
            }
        }
    }

    /// Offset of the periodic image `image` [m].
    #[inline(always)]
    pub fn image_offset(&self, image: [i8; 3]) -> DVec3 {
        self.h * DVec3::new(image[0] as f64, image[1] as f64, image[2] as f64)
    }

    /// Deformation gradient of the cell, F = H (H⁰)⁻¹.
    pub fn deformation_gradient(&self) -> DMat3 {
        self.h * self.h0.inverse()
    }

    /// Small-strain tensor of the cell, sym(F) − I, as [xx, yy, zz, yz, xz, xy].
    pub fn strain(&self) -> [f64; 6] {
        let f = self.deformation_gradient();
        let c = |r: usize, s: usize| f.col(s)[r];
        [
            c(0, 0) - 1.0,
            c(1, 1) - 1.0,
            c(2, 2) - 1.0,
            0.5 * (c(1, 2) + c(2, 1)),
            0.5 * (c(0, 2) + c(2, 0)),
            0.5 * (c(0, 1) + c(1, 0)),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_is_smooth_and_reaches_one() {
        assert_eq!(ramp_factor(0.0, 1.0), 0.0);
        assert!((ramp_factor(0.5, 1.0) - (std::f64::consts::PI / 4.0).sin()).abs() < 1e-15);
        assert_eq!(ramp_factor(2.0, 1.0), 1.0);
        assert_eq!(ramp_factor(0.3, 0.0), 1.0);
    }

    #[test]
    fn layer_selection_takes_the_outermost_elements() {
        let pos: Vec<DVec3> = (0..5).map(|k| DVec3::new(0.0, 0.0, k as f64)).collect();
        let s = Selection::Layer {
            axis: Axis::Z,
            max: true,
            depth: 1.5,
        };
        assert_eq!(s.select(&pos), vec![3, 4]);
    }
}
