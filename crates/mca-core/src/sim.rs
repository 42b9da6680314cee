//! The simulation: state, materials, loading and the derived quantities that
//! outputs and tests read.

use crate::geometry::Lattice;
use crate::law::elastic::SideParams;
use crate::loading::{Cell, Driver, Group};
use crate::material::{ElasticConstants, Material};
use crate::math::Sym;
use crate::specimen::Specimen;
use crate::state::{BreakEvent, Elements, EnergyBudget, PairState, Pairs};
use crate::step::{det_sum_by, Workspace};
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// What the health check found.
#[derive(Clone, Debug, PartialEq)]
pub struct Fault {
    /// Step at which it was found.
    pub step: u64,
    /// Element index.
    pub element: usize,
    /// "position", "velocity" or "stress".
    pub quantity: &'static str,
    /// Its magnitude (NaN or infinite when not finite).
    pub value: f64,
    /// The velocity limit of the check [m/s].
    pub limit: f64,
}

impl std::fmt::Display for Fault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.quantity == "velocity" && self.value.is_finite() {
            write!(
                f,
                "the run became unstable at step {}: element {} has a velocity of {:.3e} m/s, above half the P-wave speed ({:.3e} m/s); try a smaller run.time_step_factor",
                self.step, self.element, self.value, self.limit
            )
        } else {
            write!(
                f,
                "the run became unstable at step {}: element {} has a non-finite {}; try a smaller run.time_step_factor",
                self.step, self.element, self.quantity
            )
        }
    }
}

/// Space dimension of the model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Dimension {
    /// Three-dimensional.
    Three,
    /// Two-dimensional plane strain: motion in the xy plane, rotations about
    /// z, and σ_zz carried as an element state variable (spec §1.9).
    PlaneStrain,
}

impl Dimension {
    /// Moment-of-inertia factor j in J = j m d² (sphere 1/10, disc 1/8).
    pub fn inertia_factor(self) -> f64 {
        match self {
            Dimension::Three => 0.1,
            Dimension::PlaneStrain => 0.125,
        }
    }
}

/// Errors in setting up a simulation.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SimError {
    /// The time-step factor is not below the stability limit.
    #[error("time step factor {factor} is above the stability limit {limit:.3} for this material (Δt = κ d / C_p; use at most {limit:.3}, 0.1–0.2 recommended)")]
    Unstable {
        /// Requested κ.
        factor: f64,
        /// Its limit.
        limit: f64,
    },
    /// The time-step factor is not positive.
    #[error("time step factor {0} must be positive")]
    NonPositiveFactor(f64),
    /// An element's material index is out of range.
    #[error("material index {0} out of range")]
    Material(u16),
}

/// A running simulation.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Simulation {
    /// 3D or plane strain.
    pub dimension: Dimension,
    /// Materials, indexed by `elements.material`.
    pub materials: Vec<Material>,
    /// Elements.
    pub elements: Elements,
    /// Pairs.
    pub pairs: Pairs,
    /// The periodic cell.
    pub cell: Cell,
    /// Named groups of elements.
    pub groups: Vec<Group>,
    /// Velocity drivers acting on groups.
    pub drivers: Vec<Driver>,
    /// Pressures on parts of the surface.
    #[serde(default)]
    pub loads: Vec<crate::loading::SurfaceLoad>,
    /// Current time [s].
    pub time: f64,
    /// Steps completed.
    pub steps: u64,
    /// Time step [s].
    pub dt: f64,
    /// Viscous damping rate on velocities and spins [1/s] (0 in dynamic runs).
    pub damping: f64,
    /// Energy accounts.
    pub energy: EnergyBudget,
    /// Bonds broken in the last step (drained by the caller).
    pub events: Vec<BreakEvent>,
    /// Bonds broken so far.
    pub broken_pairs: u64,
    /// Number of unbonded (contact) pairs.
    pub contacts: u64,
    /// Number of pairs breaking (nucleated, not yet contacts).
    pub breaking: u64,
    /// Reaction of each driver's group at the last step [N] (for the
    /// trapezoid rule of the external work).
    pub driver_reactions: Vec<DVec3>,
    /// Find new contacts between elements that were never bonded (on by
    /// default when a material can fracture).
    pub contact_detection: bool,
    /// Skin of the contact search [m] (spec §1.13: 0.1 d).
    pub skin: f64,
    /// Contact area given to a contact found by proximity [m²] (the
    /// nominal bond area of the packing).
    pub contact_area: f64,
    /// Positions at the last contact search (part of the state: the next
    /// search is due when an element has moved half the skin from here).
    #[serde(default)]
    pub(crate) pos_at_search: Vec<DVec3>,
    #[serde(skip)]
    pub(crate) ws: Workspace,
}

/// Stability limit of the time-step factor κ in Δt = κ d / C_p (spec F19):
/// the uniform rotation mode has ω² = 4GΩ/J, so with J = j m d² the limit
/// is κ = √j C_p/c_s; the translational modes cap it at 1.
pub fn stability_limit(material: &Material, dimension: Dimension) -> f64 {
    let j = dimension.inertia_factor();
    (j.sqrt() * material.p_wave_speed() / material.shear_wave_speed()).min(1.0)
}

impl Simulation {
    /// Build a simulation of `specimen`, element k taking material
    /// `material_of[k]`, with time step Δt = κ d_min / max C_p.
    pub fn new(
        specimen: &Specimen,
        materials: Vec<Material>,
        material_of: Vec<u16>,
        time_step_factor: f64,
    ) -> Result<Simulation, SimError> {
        let bonds = specimen.bonds.clone();
        Self::assemble(specimen, bonds, materials, material_of, time_step_factor)
    }

    /// [`Simulation::new`], taking the specimen's bonds (it is left
    /// without them), which are freed as soon as the pairs hold them: a
    /// lower peak of memory for a large specimen.
    pub fn from_specimen(
        specimen: &mut Specimen,
        materials: Vec<Material>,
        material_of: Vec<u16>,
        time_step_factor: f64,
    ) -> Result<Simulation, SimError> {
        let bonds = std::mem::take(&mut specimen.bonds);
        Self::assemble(specimen, bonds, materials, material_of, time_step_factor)
    }

    fn assemble(
        specimen: &Specimen,
        bonds: Vec<crate::specimen::Bond>,
        materials: Vec<Material>,
        material_of: Vec<u16>,
        time_step_factor: f64,
    ) -> Result<Simulation, SimError> {
        let dimension = if specimen.spec.lattice.dimension() == 2 {
            Dimension::PlaneStrain
        } else {
            Dimension::Three
        };
        if time_step_factor.is_nan() || time_step_factor <= 0.0 {
            return Err(SimError::NonPositiveFactor(time_step_factor));
        }
        for &m in &material_of {
            if m as usize >= materials.len() {
                return Err(SimError::Material(m));
            }
        }
        let limit = materials
            .iter()
            .map(|m| stability_limit(m, dimension))
            .fold(f64::INFINITY, f64::min);
        if time_step_factor > limit {
            return Err(SimError::Unstable {
                factor: time_step_factor,
                limit,
            });
        }
        let d = specimen.spec.element_size;
        let n = specimen.positions.len();
        let mut el = Elements {
            pos: specimen.positions.clone(),
            pos0: specimen.positions.clone(),
            vel: vec![DVec3::ZERO; n],
            omega: vec![DVec3::ZERO; n],
            rot: vec![DVec3::ZERO; n],
            force: vec![DVec3::ZERO; n],
            torque: vec![DVec3::ZERO; n],
            mass: vec![0.0; n],
            inertia: vec![0.0; n],
            size: vec![d; n],
            volume: specimen.volumes.clone(),
            stress: vec![Sym::ZERO; n],
            material: material_of,
            bond_trace: vec![0.0; n],
            plastic_strain: vec![0.0; n],
            plastic_volume: vec![0.0; n],
            overstress: vec![0.0; n],
            bonds0: vec![0; n],
            broken: vec![0; n],
        };
        let jf = dimension.inertia_factor();
        for k in 0..n {
            let m = materials[el.material[k] as usize].density * el.volume[k];
            el.mass[k] = m;
            el.inertia[k] = jf * m * d * d;
        }
        let mut pairs = Pairs::from_bonds(bonds);
        for (&i, &j) in pairs.i.iter().zip(&pairs.j) {
            el.bonds0[i as usize] += 1;
            el.bonds0[j as usize] += 1;
        }
        // Scatter of pair strengths, one draw per pair in pair order.
        for (m, mat) in materials.iter().enumerate() {
            if let Some(f) = &mat.fracture {
                if let Some(wm) = f.weibull_modulus {
                    use rand::{Rng, SeedableRng};
                    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(f.seed);
                    if pairs.strength.is_empty() {
                        pairs.strength = vec![1.0; pairs.len()];
                    }
                    for k in 0..pairs.len() {
                        let u: f64 = rng.gen();
                        if el.material[pairs.i[k] as usize] as usize == m {
                            pairs.strength[k] =
                                crate::fracture::drucker_prager::weibull_factor(u, wm);
                        }
                    }
                }
            }
        }
        let cmax = materials
            .iter()
            .map(|m| m.p_wave_speed())
            .fold(0.0, f64::max);
        let dt = time_step_factor * d / cmax;
        let mut sim = Simulation {
            dimension,
            materials,
            elements: el,
            pairs,
            cell: Cell::new(specimen.cell, specimen.spec.periodic),
            groups: Vec::new(),
            drivers: Vec::new(),
            loads: Vec::new(),
            time: 0.0,
            steps: 0,
            dt,
            damping: 0.0,
            energy: EnergyBudget::default(),
            events: Vec::new(),
            broken_pairs: 0,
            contacts: 0,
            breaking: 0,
            driver_reactions: Vec::new(),
            contact_detection: false,
            skin: 0.1 * d,
            contact_area: specimen.spec.lattice.nominal_area(d, specimen.cell.z),
            pos_at_search: Vec::new(),
            ws: Workspace::default(),
        };
        sim.contact_detection = sim.materials.iter().any(|m| m.fracture.is_some());
        if sim.materials.iter().any(|m| {
            m.kinetics
                .as_ref()
                .is_some_and(|k| k.incubation_time.min_time() > 0.0)
        }) {
            let np = sim.pairs.len();
            let levels = sim
                .materials
                .iter()
                .filter_map(|m| m.kinetics.as_ref())
                .map(|k| crate::kinetics::incubation::levels(&k.incubation_time))
                .max()
                .unwrap_or(1);
            sim.pairs.window_levels = levels;
            sim.pairs.window = crate::kinetics::incubation::Windows::zeroed(np * levels);
            sim.pairs.chi_prev = vec![0.0; np];
            sim.pairs.eq_prev = vec![0.0; np];
        }
        sim.refresh();
        Ok(sim)
    }

    /// The lattice a specimen of this simulation would use by default.
    pub fn default_lattice(dimension: Dimension) -> Lattice {
        match dimension {
            Dimension::Three => Lattice::Fcc,
            Dimension::PlaneStrain => Lattice::Hexagonal,
        }
    }

    /// Elastic constants of each material.
    pub fn constants(&self) -> Vec<ElasticConstants> {
        self.materials.iter().map(|m| m.elastic()).collect()
    }

    /// Side parameters of pair `p`.
    pub fn side_params(&self, p: usize) -> SideParams {
        let ci =
            self.materials[self.elements.material[self.pairs.i[p] as usize] as usize].elastic();
        let cj =
            self.materials[self.elements.material[self.pairs.j[p] as usize] as usize].elastic();
        SideParams::new(ci.g, cj.g, ci.d, cj.d, self.pairs.q_i[p], self.pairs.q_j[p])
    }

    /// Add a named group; returns its index.
    pub fn add_group(&mut self, group: Group) -> usize {
        self.groups.push(group);
        self.groups.len() - 1
    }

    /// Index of the group called `name`.
    pub fn group_index(&self, name: &str) -> Option<usize> {
        self.groups.iter().position(|g| g.name == name)
    }

    /// Full velocity of element `k`, imposed flow included [m/s].
    pub fn velocity(&self, k: usize) -> DVec3 {
        let v = self.elements.vel[k];
        if self.cell.has_flow() {
            v + self.cell.gradient_at(self.time) * self.elements.pos[k]
        } else {
            v
        }
    }

    /// Kinetic energy, translational (relative to the imposed flow) plus
    /// rotational [J].
    pub fn kinetic_energy(&self) -> f64 {
        let e = &self.elements;
        det_sum_by(e.len(), |k| {
            0.5 * e.mass[k] * e.vel[k].length_squared()
                + 0.5 * e.inertia[k] * e.omega[k].length_squared()
        })
    }

    /// Elastic energy stored in the pairs [J]: Σ over bonded sides of
    /// ½ S q⁰ (σ e + |τ|²/(2G)) with the elastic central strain
    /// e = (σ − D σ_mean)/(2G) of the side's element, and over contacts
    /// ½ S q⁰ (σ²/E_c + |τ|²/(2G)). For a homogeneous strain under the
    /// consistency condition it equals ½ σ:ε times the volume (spec T6).
    /// Summed in parallel in fixed chunks (the same bits for any number of
    /// threads), like [`Simulation::kinetic_energy`].
    pub fn elastic_energy(&self) -> f64 {
        let consts = self.constants();
        det_sum_by(self.pairs.len(), |k| self.pair_energy(k, &consts))
    }

    /// Mean stress of the bonds of element `k` alone [Pa]: what the
    /// many-body term of its bonds follows (contacts left out).
    pub fn bond_mean(&self, k: usize) -> f64 {
        let tr = self.elements.bond_trace[k];
        match self.dimension {
            Dimension::Three => tr / 3.0,
            Dimension::PlaneStrain => {
                let nu = self.materials[self.elements.material[k] as usize].poisson_ratio;
                (1.0 + nu) * tr / 3.0
            }
        }
    }

    /// Elastic energy of pair `k` [J] (see [`Simulation::elastic_energy`]).
    pub fn pair_energy(&self, k: usize, consts: &[ElasticConstants]) -> f64 {
        let p = &self.pairs;
        let e = &self.elements;
        let (i, j) = (p.i[k] as usize, p.j[k] as usize);
        let (ci, cj) = (
            &consts[e.material[i] as usize],
            &consts[e.material[j] as usize],
        );
        let side = |c: &ElasticConstants, q: f64, sig: f64, tau: DVec3, mean: f64| -> f64 {
            let normal = match p.state[k] {
                PairState::Bonded | PairState::Breaking => sig * (sig - c.d * mean) / (2.0 * c.g),
                PairState::Contact => sig * sig / c.contact_modulus,
            };
            0.5 * p.area[k] * q * (normal + tau.length_squared() / (2.0 * c.g))
        };
        let (sigma_j, tau_j) = p.side_j();
        side(ci, p.q_i[k], p.sigma_i[k], p.tau_i[k], self.bond_mean(i))
            + side(cj, p.q_j[k], sigma_j[k], tau_j[k], self.bond_mean(j))
    }

    /// Total linear momentum [kg·m/s] (relative to the imposed flow).
    pub fn momentum(&self) -> DVec3 {
        let e = &self.elements;
        (0..e.len()).fold(DVec3::ZERO, |acc, k| acc + e.mass[k] * e.vel[k])
    }

    /// Total angular momentum about the origin, orbital plus spin [kg·m²/s].
    pub fn angular_momentum(&self) -> DVec3 {
        let e = &self.elements;
        (0..e.len()).fold(DVec3::ZERO, |acc, k| {
            acc + e.pos[k].cross(e.mass[k] * e.vel[k]) + e.inertia[k] * e.omega[k]
        })
    }

    /// Volume-weighted average of the element stresses [Pa].
    ///
    /// # Panics
    /// After a lean step, until the stresses are updated
    /// ([`Simulation::update_stress`]).
    pub fn average_stress(&self) -> Sym {
        self.assert_stress_current();
        let e = &self.elements;
        let mut s = Sym::ZERO;
        let mut v = 0.0;
        for k in 0..e.len() {
            s = s.add(&e.stress[k].scale(e.volume[k]));
            v += e.volume[k];
        }
        s.scale(1.0 / v)
    }

    /// Force that the drivers of group `g` apply to it: minus the pair forces
    /// on its elements [N].
    pub fn reaction(&self, g: usize) -> DVec3 {
        -self.groups[g]
            .members
            .iter()
            .fold(DVec3::ZERO, |acc, &k| acc + self.elements.force[k as usize])
    }

    /// Exposed area vector of every element, A_i = −Σ_j S_ij n_ij over its
    /// bonded pairs, in the current configuration (call it before the run)
    /// [m²]. Closure (F3) makes it zero in
    /// the interior; on the surface it is the outward area of the missing
    /// neighbours' faces, and Σ_i A_i = 0 exactly.
    pub fn surface_area_vectors(&self) -> Vec<DVec3> {
        let p = &self.pairs;
        let mut a = vec![DVec3::ZERO; self.elements.len()];
        for k in 0..p.len() {
            if p.state[k] != crate::state::PairState::Bonded {
                continue;
            }
            let sn = p.area[k] * p.rvec[k].normalize();
            a[p.i[k] as usize] -= sn;
            a[p.j[k] as usize] += sn;
        }
        a
    }

    /// Mean position of group `g` [m].
    pub fn group_position(&self, g: usize) -> DVec3 {
        let m = &self.groups[g].members;
        m.iter()
            .fold(DVec3::ZERO, |acc, &k| acc + self.elements.pos[k as usize])
            / m.len().max(1) as f64
    }

    /// Number of elements times steps so far.
    pub fn element_steps(&self) -> u64 {
        self.steps * self.elements.len() as u64
    }

    /// Stage timers of the steps so far.
    pub fn timers(&self) -> &crate::step::StageTimers {
        &self.ws.timers
    }

    /// Set the stage timers back to zero.
    pub fn reset_timers(&mut self) {
        self.ws.timers = Default::default();
    }

    /// A cheap health check of the state: the first element (in index
    /// order, so the same for any thread count) with a non-finite position,
    /// velocity or stress (where current: [`Simulation::stress_current`]),
    /// or a velocity above half the fastest P-wave speed, which no physical
    /// loading of a solid reaches.
    pub fn fault(&self) -> Option<Fault> {
        use rayon::prelude::*;
        let e = &self.elements;
        let v_max = 0.5
            * self
                .materials
                .iter()
                .map(|m| m.p_wave_speed())
                .fold(0.0, f64::max);
        // Whether element k is at fault, every test evaluated (no branch, so
        // that a block of elements is checked in vector lanes).
        // Stresses a lean step left out (NaN) are not tested: the forces
        // of a non-finite pair stress make the velocities non-finite.
        let current = self.stress_current();
        let at_fault = |k: usize| {
            let finite = |v: DVec3| v.x.is_finite() & v.y.is_finite() & v.z.is_finite();
            let s = e.stress[k].0;
            let stress = !current | s.iter().fold(true, |all, x| all & x.is_finite());
            !finite(e.pos[k]) | !finite(e.vel[k]) | !stress | (e.vel[k].length() > v_max)
        };
        // The first block with a fault (in tasks of the step's size), then
        // its first element. Searched element by element, with the search's
        // bookkeeping for each, the check took 5% of a 2 184-element run.
        const BLOCK: usize = 256;
        let blocks = e.len().div_ceil(BLOCK);
        let first = (0..blocks)
            .into_par_iter()
            .with_min_len(crate::step::MIN_LEN / BLOCK)
            .position_first(|b| {
                (b * BLOCK..e.len().min((b + 1) * BLOCK)).fold(false, |any, k| any | at_fault(k))
            })?;
        let bad = (first * BLOCK..e.len())
            .find(|&k| at_fault(k))
            .expect("the block holds a fault");
        let (quantity, value) = if !e.pos[bad].is_finite() {
            ("position", e.pos[bad].length())
        } else if current && !e.stress[bad].0.iter().all(|s| s.is_finite()) {
            ("stress", f64::NAN)
        } else {
            ("velocity", e.vel[bad].length())
        };
        Some(Fault {
            step: self.steps,
            element: bad,
            quantity,
            value,
            limit: v_max,
        })
    }

    /// Must be called after the pair or element arrays are changed from
    /// outside the step (it rebuilds the incidence lists).
    ///
    /// It also chooses how the pairs store their sides
    /// ([`Pairs::two_sided`]): apart if a material is plastic, as one
    /// otherwise (where they hold the same bits).
    pub fn refresh(&mut self) {
        if self.materials.iter().any(|m| m.plasticity.is_some()) {
            self.pairs.separate_sides();
        } else {
            self.pairs.join_sides();
        }
        self.ws
            .rebuild(&self.elements, &self.pairs, &self.materials);
    }
}
