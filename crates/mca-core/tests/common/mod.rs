//! Builders shared by the physics tests.
#![allow(dead_code)]

use glam::{DMat3, DVec3};
use mca_core::{Lattice, Material, Shape, Simulation, Specimen, SpecimenSpec};

pub const D: f64 = 1e-3;

pub fn material(nu: f64) -> Material {
    Material {
        name: "test".into(),
        density: 2500.0,
        youngs_modulus: 30e9,
        poisson_ratio: nu,
        plasticity: None,
        fracture: None,
        friction: 0.0,
        kinetics: None,
    }
}

/// (lattice, jitter) of the three 3D packings the patch tests run on.
pub const PACKINGS: [(Lattice, f64); 3] = [
    (Lattice::Fcc, 0.0),
    (Lattice::SimpleCubic, 0.0),
    (Lattice::Fcc, 0.05),
];

pub fn specimen(lattice: Lattice, jitter: f64, size: DVec3, periodic: [bool; 3]) -> Specimen {
    Specimen::build(&SpecimenSpec {
        lattice,
        element_size: D,
        shape: Shape::Box { size },
        jitter,
        seed: 42,
        periodic,
    })
    .unwrap()
}

pub fn sim(spec: &Specimen, nu: f64, kappa: f64) -> Simulation {
    let n = spec.positions.len();
    Simulation::new(spec, vec![material(nu)], vec![0; n], kappa).unwrap()
}

/// A fully periodic cell of about `cells` element sizes across.
pub fn periodic_cell(lattice: Lattice, jitter: f64, across: f64, nu: f64) -> Simulation {
    let s = specimen(lattice, jitter, DVec3::splat(across * D), [true; 3]);
    sim(&s, nu, 0.15)
}

/// Strain a periodic cell homogeneously: the velocity gradient `l` ramps in
/// over `ramp_steps` and acts until the strain reaches about `strain` in the
/// largest component; then, if `relax_steps > 0`, the flow stops and the cell
/// relaxes with damping. Returns the steps run under flow.
pub fn strain_cell(sim: &mut Simulation, dir: DMat3, strain: f64, relax_steps: usize) {
    let ramp_steps = 400.0;
    let ramp = ramp_steps * sim.dt;
    let hold = 200.0 * sim.dt;
    // ∫ ramp: the sine ramp contributes 2 t_r / π of a full-rate interval.
    let t_eff = 2.0 * ramp / std::f64::consts::PI + hold;
    let rate = strain / t_eff;
    sim.cell.velocity_gradient = dir * rate;
    sim.cell.ramp = ramp;
    let steps = ((ramp + hold) / sim.dt).round() as usize;
    for _ in 0..steps {
        sim.step();
    }
    if relax_steps > 0 {
        sim.cell.velocity_gradient = DMat3::ZERO;
        sim.cell.stress_control = [None; 3];
        relax(sim, relax_steps);
    }
}

/// Damped relaxation near critical damping of the lowest cell modes.
pub fn relax(sim: &mut Simulation, steps: usize) {
    let old = sim.damping;
    sim.damping = 0.05 / sim.dt;
    for _ in 0..steps {
        sim.step();
    }
    sim.damping = old;
    // Settle the last damping transient out of the velocities.
    for v in sim.elements.vel.iter_mut() {
        *v = DVec3::ZERO;
    }
}

/// Energy drift over a run: the slope of a least-squares line of `e`
/// against `t`, times the run's length, over the initial energy `e0`.
pub fn energy_drift(t: &[f64], e: &[f64], e0: f64) -> f64 {
    let n = t.len() as f64;
    let (mt, me) = (t.iter().sum::<f64>() / n, e.iter().sum::<f64>() / n);
    let slope = t
        .iter()
        .zip(e)
        .map(|(a, b)| (a - mt) * (b - me))
        .sum::<f64>()
        / t.iter().map(|a| (a - mt).powi(2)).sum::<f64>();
    slope * (t[t.len() - 1] - t[0]) / e0
}

pub fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}
