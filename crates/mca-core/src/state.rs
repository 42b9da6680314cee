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
    /// Trace of the Love sum over the element's bonded pairs only (in-plane
    /// in 2D) [Pa]: the reference of the next step's mean-stress corrector.
    pub bond_trace: Vec<f64>,
    /// Accumulated equivalent plastic strain ε^p_int [-].
    pub plastic_strain: Vec<f64>,
    /// Accumulated plastic volumetric strain θ^p [-].
    pub plastic_volume: Vec<f64>,
    /// Overstress Φ left outside the yield surface by the relaxation of
    /// spec K1 [Pa] (0 without a relaxation time).
    pub overstress: Vec<f64>,
    /// Number of bonds at the start.
    pub bonds0: Vec<u32>,
    /// Number of bonds broken so far.
    pub broken: Vec<u32>,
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

    /// Damage of element `k`: the fraction of its initial bonds broken.
    pub fn damage(&self, k: usize) -> f64 {
        if self.bonds0[k] == 0 {
            0.0
        } else {
            self.broken[k] as f64 / self.bonds0[k] as f64
        }
    }
}

/// How a bond broke, by the sign of the mean stress of its pair tensor.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum BreakMode {
    /// σ_mean > 0 at the pair.
    Tensile,
    /// σ_mean ≤ 0 at the pair (shear-dominated).
    Shear,
}

/// A bond that broke.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BreakEvent {
    /// Time [s].
    pub time: f64,
    /// Step.
    pub step: u64,
    /// Pair index.
    pub pair: u32,
    /// First element.
    pub i: u32,
    /// Second element.
    pub j: u32,
    /// Contact point [m].
    pub position: DVec3,
    /// Tensile or shear-dominated.
    pub mode: BreakMode,
    /// Drucker–Prager equivalent stress at the break [Pa].
    pub sigma_eq: f64,
    /// Mean stress of the pair tensor [Pa].
    pub mean_stress: f64,
}

/// Energies that leave or enter the elastic and kinetic store [J].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EnergyBudget {
    /// Work done by the drivers.
    pub external: f64,
    /// Elastic energy removed by plastic corrections.
    pub plastic: f64,
    /// Elastic energy released by bond breaks.
    pub fracture: f64,
    /// Elastic energy removed by the friction cap of contacts.
    pub friction: f64,
}

/// What a pair is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u8)]
pub enum PairState {
    /// Linked ("chemically bound"): the full many-body law.
    Bonded = 0,
    /// Unbonded (a broken bond or a contact found by proximity): compression
    /// only, with Coulomb friction (spec §1.11).
    Contact = 1,
    /// Nucleated, losing its capacity over the breaking time (spec K3).
    Breaking = 2,
}

/// Per-pair state (spec §1.3). Both sides are stored.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Pairs {
    /// First element.
    pub i: Vec<u32>,
    /// Second element.
    pub j: Vec<u32>,
    /// Periodic image of `j`, in cell vectors; empty while every pair's is
    /// [0, 0, 0] (no pair crosses a periodic boundary: [`Pairs::image_of`]).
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
    /// Normal stress, side j [Pa]; empty while the sides are one
    /// ([`Pairs::two_sided`]), when side j's is side i's
    /// ([`Pairs::side_j`]).
    pub sigma_j: Vec<f64>,
    /// Tangential stress vector, side i [Pa].
    pub tau_i: Vec<DVec3>,
    /// Tangential stress vector, side j [Pa]; empty with `sigma_j`.
    pub tau_j: Vec<DVec3>,
    /// Strength factor of the pair (Weibull scatter); empty where no
    /// material scatters its strengths (a factor of 1).
    pub strength: Vec<f64>,
    /// State of each pair.
    pub state: Vec<PairState>,
    /// Incubation windows (empty unless a material has an incubation time).
    pub window: crate::kinetics::incubation::Windows,
    /// χ at the last step (with `window`).
    pub chi_prev: Vec<f32>,
    /// σ_eq at the last step (with `window`) [Pa].
    pub eq_prev: Vec<f32>,
    /// Rings per pair in `window` (1, or the levels of a stress-dependent
    /// incubation law; `window` holds them pair after pair).
    pub window_levels: usize,
    /// Time of nucleation of a breaking pair [s]. This and the next two are
    /// empty until a pair first nucleates with a time of bond breaking, and
    /// then hold one value per pair.
    pub break_t0: Vec<f64>,
    /// Normal stress at nucleation, max(σ̄, 0) [Pa].
    pub break_s0: Vec<f32>,
    /// Shear stress at nucleation |τ̄| [Pa].
    pub break_tau0: Vec<f32>,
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

    /// Whether side j's stresses are stored apart from side i's. The split
    /// of a step leaves both sides of a pair the same stresses (spec F11,
    /// F12), and so do the contact law and the cap of a breaking pair; only
    /// a one-sided plastic correction makes them differ. So while no
    /// material is plastic one value per pair serves both sides, and
    /// `sigma_j` and `tau_j` are empty ([`Pairs::separate_sides`] and
    /// [`Pairs::join_sides`] switch; `Simulation::refresh` chooses).
    pub fn two_sided(&self) -> bool {
        !self.sigma_j.is_empty()
    }

    /// Side j's normal and tangential stresses: its own where the sides are
    /// stored apart, side i's otherwise.
    pub fn side_j(&self) -> (&[f64], &[DVec3]) {
        if self.two_sided() {
            (&self.sigma_j, &self.tau_j)
        } else {
            (&self.sigma_i, &self.tau_i)
        }
    }

    /// The periodic image of pair `k`'s element j.
    pub fn image_of(&self, k: usize) -> [i8; 3] {
        self.image.get(k).copied().unwrap_or([0; 3])
    }

    /// The sides' means σ̄ and **τ̄** of pair `k` (spec F15).
    pub fn mean_sides(&self, k: usize) -> (f64, DVec3) {
        let (sigma_j, tau_j) = self.side_j();
        (
            0.5 * (self.sigma_i[k] + sigma_j[k]),
            0.5 * (self.tau_i[k] + tau_j[k]),
        )
    }

    /// Store side j's stresses apart (a copy of side i's where they are
    /// not yet).
    pub fn separate_sides(&mut self) {
        if !self.two_sided() {
            self.sigma_j = self.sigma_i.clone();
            self.tau_j = self.tau_i.clone();
        }
    }

    /// Store one value per pair for both sides, if each pair's two sides
    /// hold the same bits; returns whether they are one now.
    pub fn join_sides(&mut self) -> bool {
        let same = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        let same3 = |a: &[DVec3], b: &[DVec3]| {
            (a.iter().zip(b)).all(|(x, y)| same(&x.to_array(), &y.to_array()))
        };
        if self.two_sided() && same(&self.sigma_i, &self.sigma_j) && same3(&self.tau_i, &self.tau_j)
        {
            (self.sigma_j, self.tau_j) = (Vec::new(), Vec::new());
        }
        !self.two_sided()
    }

    /// Keep only the pairs for which `keep[k]` is true, in order.
    pub fn retain(&mut self, keep: &[bool]) {
        fn filter<T: Copy>(v: &mut Vec<T>, keep: &[bool]) {
            let mut k = 0;
            v.retain(|_| {
                k += 1;
                keep[k - 1]
            });
        }
        filter(&mut self.i, keep);
        filter(&mut self.j, keep);
        filter(&mut self.image, keep);
        filter(&mut self.area, keep);
        filter(&mut self.q_i, keep);
        filter(&mut self.q_j, keep);
        filter(&mut self.rvec, keep);
        filter(&mut self.sigma_i, keep);
        filter(&mut self.sigma_j, keep);
        filter(&mut self.tau_i, keep);
        filter(&mut self.tau_j, keep);
        filter(&mut self.strength, keep);
        filter(&mut self.state, keep);
        if !self.window.is_empty() {
            let levels = self.window_levels.max(1);
            self.window.retain(|r| keep[r / levels]);
            filter(&mut self.chi_prev, keep);
            filter(&mut self.eq_prev, keep);
        }
        filter(&mut self.break_t0, keep);
        filter(&mut self.break_s0, keep);
        filter(&mut self.break_tau0, keep);
    }

    /// The stress-free bonded pairs of `bonds`: the pairs that
    /// [`Pairs::push_bond`] would make of them one by one, with each column
    /// allocated once, at its size (the normal stresses are zero pages
    /// until the first step writes them; the shear vectors and the states
    /// are written here). The bonds are freed as the pairs fill: they are
    /// turned round in place, then taken from the end in blocks, each
    /// block's room given back (a large list's memory is a mapping of its
    /// own, which shrinks in place) before the pairs' columns grow by as
    /// much. So a set-up holds the bonds or the pairs' copy of them, not
    /// both (together they were its peak).
    pub fn from_bonds(mut bonds: Vec<crate::specimen::Bond>) -> Pairs {
        /// Bonds per block: 4 Mi bytes of them.
        const BLOCK: usize = (4 << 20) / std::mem::size_of::<crate::specimen::Bond>();
        let n = bonds.len();
        let mut p = Pairs {
            sigma_i: vec![0.0; n],
            tau_i: vec![DVec3::ZERO; n],
            state: vec![PairState::Bonded; n],
            ..Pairs::default()
        };
        p.i.reserve_exact(n);
        p.j.reserve_exact(n);
        let images = bonds.iter().any(|b| b.image != [0; 3]);
        if images {
            p.image.reserve_exact(n);
        }
        p.area.reserve_exact(n);
        p.q_i.reserve_exact(n);
        p.q_j.reserve_exact(n);
        p.rvec.reserve_exact(n);
        bonds.reverse();
        while !bonds.is_empty() {
            let from = bonds.len().saturating_sub(BLOCK);
            for b in bonds.drain(from..).rev() {
                p.i.push(b.i);
                p.j.push(b.j);
                if images {
                    p.image.push(b.image);
                }
                p.area.push(b.area);
                p.q_i.push(b.q_i);
                p.q_j.push(b.q_j);
                p.rvec.push(b.rvec);
            }
            bonds.shrink_to_fit();
        }
        p
    }

    /// Append a stress-free bonded pair (to both sides' stresses where they
    /// are stored apart).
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
        if image != [0; 3] || !self.image.is_empty() {
            self.image.resize(self.len(), [0; 3]);
            self.image.push(image);
        }
        self.i.push(i);
        self.j.push(j);
        self.area.push(area);
        self.q_i.push(q_i);
        self.q_j.push(q_j);
        self.rvec.push(rvec);
        if self.two_sided() {
            self.sigma_j.push(0.0);
            self.tau_j.push(DVec3::ZERO);
        }
        self.sigma_i.push(0.0);
        self.tau_i.push(DVec3::ZERO);
        if !self.strength.is_empty() {
            self.strength.push(1.0);
        }
        self.state.push(PairState::Bonded);
        if !self.window.is_empty() {
            for _ in 0..self.window_levels.max(1) {
                self.window.push(Default::default());
            }
            self.chi_prev.push(0.0);
            self.eq_prev.push(0.0);
        }
        if !self.break_t0.is_empty() {
            self.break_t0.push(0.0);
            self.break_s0.push(0.0);
            self.break_tau0.push(0.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::specimen::Bond;

    /// `from_bonds` makes the pairs that pushing the bonds one by one does
    /// (every column; `Debug` prints each f64 so that it reads back exact).
    #[test]
    fn pairs_from_bonds_are_the_pushed_ones() {
        let bonds: Vec<Bond> = (0..5u32)
            .map(|k| Bond {
                i: k,
                j: k + 1,
                image: [0, (k % 2) as i8, -1],
                area: 1e-6 * (k + 1) as f64,
                q_i: 0.4e-3 + 1e-5 * k as f64,
                q_j: 0.6e-3,
                rvec: DVec3::new(1e-3, 0.1e-3 * k as f64, -0.2e-3),
            })
            .collect();
        let mut pushed = Pairs::default();
        for b in &bonds {
            pushed.push_bond(b.i, b.j, b.image, b.area, b.q_i, b.q_j, b.rvec);
        }
        let all = |p: &Pairs| format!("{p:?}");
        assert_eq!(all(&Pairs::from_bonds(bonds.clone())), all(&pushed));
    }

    /// `from_bonds` makes the pushed pairs over blocks of bonds and the
    /// part of one too (more bonds than a block of 4 MiB holds).
    #[test]
    fn pairs_from_a_bond_list_are_those_from_the_bonds() {
        let n = 3 * (4 << 20) / std::mem::size_of::<Bond>() / 2;
        let bonds: Vec<Bond> = (0..n as u32)
            .map(|k| Bond {
                i: k,
                j: k.wrapping_mul(7) % n as u32,
                image: [(k % 3) as i8 - 1, 0, (k % 2) as i8],
                area: 1e-6 + 1e-12 * k as f64,
                q_i: 0.4e-3 + 1e-10 * k as f64,
                q_j: 0.6e-3 - 1e-10 * k as f64,
                rvec: DVec3::new(1e-3, 1e-9 * k as f64, -0.2e-3),
            })
            .collect();
        let mut want = Pairs::default();
        for b in &bonds {
            want.push_bond(b.i, b.j, b.image, b.area, b.q_i, b.q_j, b.rvec);
        }
        let got = Pairs::from_bonds(bonds);
        assert_eq!(got.len(), n);
        assert_eq!(format!("{got:?}"), format!("{want:?}"));
    }

    /// The pairs store no images while every pair's is [0, 0, 0], and all
    /// of them from the first that is not; `image_of` reads either.
    #[test]
    fn images_are_stored_from_the_first_pair_across_a_boundary() {
        let bond = |k: u32, image: [i8; 3]| Bond {
            i: k,
            j: k + 1,
            image,
            area: 1e-6,
            q_i: 0.5e-3,
            q_j: 0.5e-3,
            rvec: DVec3::new(1e-3, 0.0, 0.0),
        };
        let inside: Vec<Bond> = (0..4).map(|k| bond(k, [0; 3])).collect();
        let mut p = Pairs::from_bonds(inside.clone());
        assert!(p.image.is_empty());
        let b = bond(4, [0, -1, 0]);
        p.push_bond(b.i, b.j, b.image, b.area, b.q_i, b.q_j, b.rvec);
        p.push_bond(5, 6, [0; 3], 1e-6, 0.5e-3, 0.5e-3, b.rvec);
        assert_eq!(p.image.len(), 6);
        let images: Vec<[i8; 3]> = (0..6).map(|k| p.image_of(k)).collect();
        let mut want = vec![[0; 3]; 6];
        want[4] = [0, -1, 0];
        assert_eq!(images, want);
        p.retain(&[true, false, true, true, true, false]);
        let images: Vec<[i8; 3]> = (0..p.len()).map(|k| p.image_of(k)).collect();
        assert_eq!(images, [[0; 3], [0; 3], [0; 3], [0, -1, 0]]);
        let mut across = inside;
        across[2].image = [1, 0, 0];
        let p = Pairs::from_bonds(across.clone());
        assert_eq!(p.image, across.iter().map(|b| b.image).collect::<Vec<_>>());
        assert_eq!(p.image_of(2), [1, 0, 0]);
    }
}
