//! Lean steps: the element stresses left out where no law needs them, and
//! everything else as in full steps.

mod common;

use glam::DVec3;
use mca_core::plasticity::{Hardening, Nikolaevsky};
use mca_core::{Lattice, Simulation};

/// An elastic fcc box with a pressure on its surface (which the step adds
/// to the forces after the gather) and a random start of the velocities.
fn loaded_box(jitter: f64) -> Simulation {
    let spec = common::specimen(Lattice::Fcc, jitter, DVec3::splat(6e-3), [false; 3]);
    let mut sim = common::sim(&spec, 0.25, 0.15);
    let ramp = 20.0 * sim.dt;
    common::press_surface(&mut sim, 30e6, ramp);
    for (k, v) in sim.elements.vel.iter_mut().enumerate() {
        *v = DVec3::new((k as f64 * 0.37).sin(), (k as f64 * 0.91).cos(), 0.2) * 0.5;
    }
    sim
}

/// The bits of the whole element state.
fn state_bits(s: &Simulation) -> Vec<u64> {
    let e = &s.elements;
    let vecs = [&e.pos, &e.vel, &e.omega, &e.rot, &e.force, &e.torque];
    (vecs
        .iter()
        .flat_map(|v| v.iter().flat_map(|x| x.to_array())))
    .chain(e.stress.iter().flat_map(|t| t.0))
    .chain(e.bond_trace.iter().copied())
    .chain(s.pairs.sigma_i.iter().copied())
    .chain(s.pairs.tau_i.iter().flat_map(|t| t.to_array()))
    .chain([s.energy.external, s.time])
    .map(f64::to_bits)
    .collect()
}

#[test]
fn lean_steps_give_the_bits_of_full_steps_once_the_stresses_are_updated() {
    for jitter in [0.0, 0.05] {
        let (mut full, mut lean) = (loaded_box(jitter), loaded_box(jitter));
        assert!(lean.stress_unused());
        for round in 0..3 {
            for _ in 0..15 {
                full.step();
                lean.step_lean();
            }
            assert!(full.stress_current());
            assert!(!lean.stress_current(), "jitter {jitter}, round {round}");
            // Left out, the stresses are NaN, and the health check does not
            // take them for a fault.
            assert!(lean
                .elements
                .stress
                .iter()
                .all(|s| s.0.iter().all(|x| x.is_nan())));
            assert!(lean.fault().is_none());
            lean.update_stress();
            assert!(lean.stress_current());
            assert_eq!(
                state_bits(&full),
                state_bits(&lean),
                "jitter {jitter}, after {} steps",
                15 * (round + 1)
            );
            // The stresses are not zero: the pressure has loaded the box.
            let s = lean.average_stress();
            assert!(s.mean() < -1e5, "jitter {jitter}: mean stress {}", s.mean());
        }
        // A full step after lean ones works the stresses out too.
        lean.step_lean();
        lean.step();
        full.step_lean();
        full.step();
        assert!(lean.stress_current() && full.stress_current());
        assert_eq!(state_bits(&full), state_bits(&lean), "jitter {jitter}");
    }
}

#[test]
fn a_lean_step_keeps_the_stresses_where_a_law_needs_them() {
    let mut sim = loaded_box(0.0);
    sim.materials[0].plasticity = Some(Nikolaevsky {
        yield_stress: 50e6,
        alpha: 0.3,
        dilatancy: 0.1,
        hardening: Hardening::Linear { modulus: 0.0 },
    });
    sim.refresh();
    assert!(!sim.stress_unused());
    let mut full = sim.clone();
    for _ in 0..10 {
        sim.step_lean();
        full.step();
    }
    assert!(sim.stress_current());
    assert_eq!(state_bits(&full), state_bits(&sim));
}

#[test]
#[should_panic(expected = "the element stresses are out of date after a lean step")]
fn the_mean_stress_is_refused_while_the_stresses_are_out_of_date() {
    let mut sim = loaded_box(0.0);
    sim.step_lean();
    sim.average_stress();
}

#[test]
#[should_panic(expected = "the element stresses are out of date after a lean step")]
fn a_reader_of_the_stresses_refuses_them_out_of_date() {
    let mut sim = loaded_box(0.0);
    sim.step_lean();
    sim.update_stress();
    sim.assert_stress_current();
    sim.step_lean();
    sim.assert_stress_current();
}
