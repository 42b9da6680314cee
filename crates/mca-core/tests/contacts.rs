//! Contacts of unbonded pairs (spec §1.11): found by proximity, compression
//! only, Coulomb friction, and the energy budget of a fracturing specimen.

mod common;
use common::*;
use glam::DVec3;
use mca_core::fracture::DruckerPrager;
use mca_core::loading::{Driver, Group, Selection};
use mca_core::state::PairState;
use mca_core::{Axis, Lattice, Simulation};

/// Two blocks cut from one box along x = 0 (the bonds across removed), the
/// right one moved by `gap` and given velocity `v`; friction μ.
fn two_blocks(gap: f64, v: DVec3, mu: f64) -> Simulation {
    let spec = specimen(
        Lattice::Fcc,
        0.0,
        DVec3::new(12.0 * D, 6.0 * D, 6.0 * D),
        [false; 3],
    );
    let mut s = sim(&spec, 0.25, 0.15);
    s.materials[0].friction = mu;
    let right: Vec<bool> = s.elements.pos.iter().map(|p| p.x > 0.0).collect();
    let keep: Vec<bool> = (0..s.pairs.len())
        .map(|k| right[s.pairs.i[k] as usize] == right[s.pairs.j[k] as usize])
        .collect();
    s.pairs.retain(&keep);
    for (k, &r) in right.iter().enumerate() {
        if r {
            s.elements.pos[k].x += gap;
            s.elements.pos0[k].x += gap;
            s.elements.vel[k] = v;
        } else {
            s.elements.vel[k] = -v;
        }
    }
    s.contact_detection = true;
    s.refresh();
    s
}

#[test]
fn blocks_that_meet_push_but_never_pull_and_bounce_off() {
    let mut s = two_blocks(0.05 * D, DVec3::new(-0.5, 0.0, 0.0), 0.0);
    let e0 = s.kinetic_energy();
    let mut touched = false;
    for _ in 0..3000 {
        s.step();
        for k in 0..s.pairs.len() {
            if s.pairs.state[k] == PairState::Contact {
                let sig = s.pairs.mean_sides(k).0;
                assert!(sig <= 0.0, "tensile contact stress {sig}");
                touched |= sig < 0.0;
            }
        }
    }
    assert!(touched, "the blocks never met");
    // They separated again, moving apart, with the energy they had.
    let vr: f64 = (0..s.elements.len())
        .filter(|&k| s.elements.pos0[k].x > 0.0)
        .map(|k| s.elements.vel[k].x)
        .sum();
    assert!(vr > 0.0, "the right block did not bounce back");
    let e1 = s.kinetic_energy() + s.elastic_energy();
    assert!(
        (e1 / e0 - 1.0).abs() < 1e-2,
        "frictionless collision changed the energy by {}",
        e1 / e0 - 1.0
    );
}

#[test]
fn a_sliding_contact_obeys_coulomb_and_dissipates() {
    let mu = 0.4;
    // Colliding along x while sliding along y.
    let mut s = two_blocks(0.01 * D, DVec3::new(-0.3, 1.0, 0.0), mu);
    let e0 = s.kinetic_energy() + s.elastic_energy();
    let mut worst = 0.0f64;
    let mut sliding = 0;
    for _ in 0..1500 {
        s.step();
        for k in 0..s.pairs.len() {
            if s.pairs.state[k] != PairState::Contact {
                continue;
            }
            let (sig, tau) = s.pairs.mean_sides(k);
            let tau = tau.length();
            if sig < 0.0 {
                worst = worst.max(tau / (mu * sig.abs()));
                if tau > 0.999 * mu * sig.abs() {
                    sliding += 1;
                }
            } else {
                assert_eq!(tau, 0.0);
            }
        }
    }
    assert!(sliding > 0, "no contact reached the Coulomb limit");
    assert!(worst <= 1.0 + 1e-12, "|τ|/(μ|σ|) reached {worst}");
    assert!(s.energy.friction > 0.0);
    let e1 = s.kinetic_energy() + s.elastic_energy();
    assert!(e1 < e0, "friction must not create energy");
    // The budget closes: what friction took is what the store lost.
    assert!(
        ((e0 - e1) / s.energy.friction - 1.0).abs() < 0.05,
        "{} vs {}",
        e0 - e1,
        s.energy.friction
    );
}

#[test]
fn the_energy_budget_of_a_fracturing_compression_balances() {
    let spec = specimen(
        Lattice::Fcc,
        0.05,
        DVec3::new(8.0 * D, 8.0 * D, 16.0 * D),
        [false; 3],
    );
    let mut s = sim(&spec, 0.25, 0.15);
    s.materials[0].fracture = Some(DruckerPrager {
        compressive_strength: 40e6,
        tensile_strength: 4e6,
        weibull_modulus: Some(6.0),
        seed: 3,
    });
    s.materials[0].friction = 0.5;
    s = {
        // Rebuild so the Weibull scatter is drawn.
        let n = spec.positions.len();
        Simulation::new(&spec, s.materials.clone(), vec![0; n], 0.15).unwrap()
    };
    for (name, max, v) in [("top", true, -0.15), ("bottom", false, 0.15)] {
        let m = Selection::Layer {
            axis: Axis::Z,
            max,
            depth: 0.3 * D,
        }
        .select(&s.elements.pos);
        let g = s.add_group(Group {
            name: name.into(),
            members: m,
        });
        s.drivers.push(Driver {
            group: g,
            velocity: [None, None, Some(v)],
            ramp: 300.0 * s.dt,
            release: None,
            fix_rotation: false,
        });
    }
    let mut peak = 0.0f64;
    for _ in 0..12_000 {
        s.step();
        peak = peak.max(s.reaction(0).z);
    }
    assert!(s.broken_pairs > 100, "only {} bonds broke", s.broken_pairs);
    let b = &s.energy;
    let stored = s.kinetic_energy() + s.elastic_energy();
    let imbalance = b.external - (stored + b.fracture + b.friction + b.plastic);
    assert!(b.fracture > 0.0 && b.friction > 0.0);
    assert!(imbalance.abs() < 0.01 * b.external, "imbalance {imbalance:e} of external work {:e} (fracture {:e}, friction {:e}, stored {stored:e})", b.external, b.fracture, b.friction);
    // The load did fall after a peak.
    assert!(s.reaction(0).z < 0.8 * peak);
}
