//! The state of a simulation: elements and pairs as struct-of-arrays.
//!
//! Only what a checkpoint must hold lives here; per-step scratch lives in
//! [`crate::step::Workspace`].

use crate::math::Sym;
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// Per-element state (spec §1.2).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Elements {
    /// Centre position R_i [m].
    pub pos: Vec<DVec3>,
    /// Initial centre position [m] (displacement output).
    pub pos0: Vec<DVec3>,
    /// Velocity relative to the imposed homogeneous flow (the full velocity
    /// is `vel + L·pos` in a periodic cell with velocity gradient L) [m/s].
    pub vel: Vec<DVec3>,
    /// Angular velocity ω_i [rad/s].
    pub omega: Vec<DVec3>,
    /// Rotation vector θ_i (integral of ω) [rad].
    pub rot: Vec<DVec3>,
    /// Total pair force on the element at the current step [N].
    pub force: Vec<DVec3>,
    /// Total pair torque on the element at the current step [N·m].
    pub torque: Vec<DVec3>,
    /// Mass m_i [kg].
    pub mass: Vec<f64>,
    /// Moment of inertia J_i [kg·m²].
    pub inertia: Vec<f64>,
    /// Equivalent diameter d_i [m].
    pub size: Vec<f64>,
    /// Volume Ω_i [m³] (area × thickness in 2D).
    pub volume: Vec<f64>,
    /// Average (Love) stress tensor σ^i [Pa]; in 2D plane strain, `zz` is the
    /// out-of-plane stress state variable.
    pub stress: Vec<Sym>,
    /// Material index.
    pub material: Vec<u16>,
}

impl Elements {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.pos.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }
}

/// What a pair is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u8)]
pub enum PairState {
    /// Linked ("chemically bound"): the full many-body law.
    Bonded = 0,
}

/// Per-pair state (spec §1.3). Both sides are stored.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Pairs {
    /// First element.
    pub i: Vec<u32>,
    /// Second element.
    pub j: Vec<u32>,
    /// Periodic image of `j`, in cell vectors.
    pub image: Vec<[i8; 3]>,
    /// Contact area S_ij [m²] (length × thickness in 2D), frozen.
    pub area: Vec<f64>,
    /// Initial distance from the centre of i to the contact point, q⁰_ij [m].
    pub q_i: Vec<f64>,
    /// Initial distance from the centre of j to the contact point, q⁰_ji [m].
    pub q_j: Vec<f64>,
    /// Centre-to-centre vector R_j − R_i at the last completed step [m].
    pub rvec: Vec<DVec3>,
    /// Normal stress, side i [Pa] (tension positive).
    pub sigma_i: Vec<f64>,
    /// Normal stress, side j [Pa].
    pub sigma_j: Vec<f64>,
    /// Tangential stress vector, side i [Pa].
    pub tau_i: Vec<DVec3>,
    /// Tangential stress vector, side j [Pa].
    pub tau_j: Vec<DVec3>,
    /// Total central strain of element i in the pair, ε_ij [-].
    pub eps_i: Vec<f64>,
    /// Total central strain of element j in the pair, ε_ji [-].
    pub eps_j: Vec<f64>,
    /// State of each pair.
    pub state: Vec<PairState>,
}

impl Pairs {
    /// Number of pairs.
    pub fn len(&self) -> usize {
        self.i.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.i.is_empty()
    }

    /// Append a stress-free bonded pair.
    #[allow(clippy::too_many_arguments)]
    pub fn push_bond(
        &mut self,
        i: u32,
        j: u32,
        image: [i8; 3],
        area: f64,
        q_i: f64,
        q_j: f64,
        rvec: DVec3,
    ) {
        self.i.push(i);
        self.j.push(j);
        self.image.push(image);
        self.area.push(area);
        self.q_i.push(q_i);
        self.q_j.push(q_j);
        self.rvec.push(rvec);
        self.sigma_i.push(0.0);
        self.sigma_j.push(0.0);
        self.tau_i.push(DVec3::ZERO);
        self.tau_j.push(DVec3::ZERO);
        self.eps_i.push(0.0);
        self.eps_j.push(0.0);
        self.state.push(PairState::Bonded);
    }
}
