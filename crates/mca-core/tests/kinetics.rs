//! The kinetic times in periodic cells under homogeneous loading (spec §4):
//! incubation against its closed form, finite-time breaking, relaxation of
//! the overstress, and the exact quasi-static limit.

mod common;
use common::*;
use glam::{DMat3, DVec3};
use mca_core::fracture::DruckerPrager;
use mca_core::kinetics::incubation::nucleation_stress;
use mca_core::kinetics::{Kinetics, TimeLaw};
use mca_core::plasticity::{Hardening, Nikolaevsky};
use mca_core::state::PairState;
use mca_core::{Lattice, Material, Simulation};

fn kin(t_rel: f64, t_inc: f64, t_br: f64) -> Kinetics {
    Kinetics {
        relaxation_time: TimeLaw::Constant(t_rel),
        incubation_time: TimeLaw::Constant(t_inc),
        breaking_time: TimeLaw::Constant(t_br),
    }
}

/// A periodic fcc cell in uniaxial stress along x (lateral stresses held at
/// zero) at axial strain rate `rate`, built with material `mat`.
fn cell(mat: Material, rate: f64) -> Simulation {
    let spec = specimen(Lattice::Fcc, 0.0, DVec3::splat(4.3 * D), [true; 3]);
    let n = spec.positions.len();
    let mut s = Simulation::new(&spec, vec![mat], vec![0; n], 0.15).unwrap();
    s.cell.stress_control = [None, Some(0.0), Some(0.0)];
    s.cell.control_time = s.dt;
    s.cell.control_modulus = s.materials[0].p_wave_modulus();
    s.cell.velocity_gradient = DMat3::from_diagonal(DVec3::new(rate, 0.0, 0.0));
    s.cell.ramp = 0.0;
    s
}

fn dp() -> DruckerPrager {
    DruckerPrager {
        compressive_strength: 40e6,
        tensile_strength: 4e6,
        weibull_modulus: None,
        seed: 0,
    }
}

#[test]
fn incubation_matches_the_closed_form_over_four_decades_of_rate() {
    let dt = sim(
        &specimen(Lattice::Fcc, 0.0, DVec3::splat(4.3 * D), [true; 3]),
        0.25,
        0.15,
    )
    .dt;
    let sc = 40e6;
    let psi = 10.0;
    let e_mod = 30e9;
    for x in [0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0] {
        // σ̇_eq t_inc / σ_c = x; t_inc chosen so that nucleation takes
        // about 4000 steps, never fewer than 40 steps per t_inc.
        let ratio = nucleation_stress(1.0, x, 1.0);
        let t_inc = (4000.0 * x / ratio).max(40.0) * dt;
        let eq_rate = x * sc / t_inc;
        let mut m = material(0.25);
        m.fracture = Some(dp());
        m.kinetics = Some(kin(0.0, t_inc, 0.0));
        // Uniaxial tension: σ_eq = ψσ.
        let mut s = cell(m, eq_rate / (psi * e_mod));
        let mut got = None;
        for _ in 0..20_000 {
            s.step();
            if let Some(ev) = s.events.first() {
                got = Some(ev.sigma_eq);
                break;
            }
        }
        let got = got.expect("no nucleation");
        let want = nucleation_stress(sc, eq_rate, t_inc);
        assert!(
            rel(got, want) < 0.02,
            "σ̇t_inc/σ_c = {x}: σ* {got:e} vs {want:e}"
        );
    }
}

#[test]
fn breaking_pairs_lose_their_capacity_linearly_then_become_contacts() {
    let mut m = material(0.25);
    m.fracture = Some(dp());
    let dt = 4.3e-8;
    let t_br = 100.0 * dt;
    m.kinetics = Some(kin(0.0, 0.0, t_br));
    let mut s = cell(m, 20.0);
    let mut nucleated = None;
    let mut checked = 0;
    for _ in 0..6000 {
        s.step();
        if nucleated.is_none() {
            if let Some(ev) = s.events.first() {
                nucleated = Some(ev.time);
            }
            continue;
        }
        let t0 = nucleated.unwrap();
        let k = 0;
        let phi = 1.0 - (s.time - t0) / t_br;
        if phi > 0.0 {
            assert_eq!(s.pairs.state[k], PairState::Breaking);
            let sig = 0.5 * (s.pairs.sigma_i[k] + s.pairs.sigma_j[k]);
            let cap = phi * s.pairs.break_s0[k] as f64;
            // Still pulled, so the bond sits on its falling capacity.
            assert!(
                (sig - cap).abs() <= 0.01 * s.pairs.break_s0[k] as f64,
                "σ̄ {sig:e} vs φσ₀ {cap:e}"
            );
            checked += 1;
        } else {
            assert_eq!(s.pairs.state[k], PairState::Contact);
            assert!(s.pairs.sigma_i[k] <= 0.0);
            break;
        }
    }
    assert!(checked > 90, "only {checked} steps of breaking checked");
}

fn plastic(alpha: f64, lam: f64) -> Nikolaevsky {
    Nikolaevsky {
        yield_stress: 20e6,
        alpha,
        dilatancy: lam,
        hardening: Hardening::Linear { modulus: 0.0 },
    }
}

#[test]
fn overstress_approaches_e_eff_rate_t_rel_and_then_decays_exponentially() {
    let mut m = material(0.25);
    m.plasticity = Some(plastic(0.0, 0.0));
    let g = m.shear_modulus();
    let dt = 4.3e-8;
    let t_rel = 50.0 * dt;
    m.kinetics = Some(kin(t_rel, 0.0, 0.0));
    let rate = -50.0;
    let mut s = cell(m, rate);
    // Yield at 20 MPa is reached at ε = 6.7e-4 (1.3e-5 s); then 20 t_rel more.
    while s.time < 20e6 / 30e9 / rate.abs() + 25.0 * t_rel {
        s.step();
    }
    let over = s.elements.overstress[0];
    // Uniaxial stress with α = Λ = 0: E_eff = 3G (spec K-DIF2).
    let want = 3.0 * g * rate.abs() * t_rel;
    assert!(
        rel(over, want) < 0.03,
        "overstress {over:e} vs 3G ε̇ t_rel {want:e}"
    );
    let vm = s.elements.stress[0].von_mises();
    assert!(rel(vm - 20e6, want) < 0.03, "σ_int − Y = {:e}", vm - 20e6);
    // Hold every strain: the overstress decays as exp(−t/t_rel).
    s.cell.velocity_gradient = DMat3::ZERO;
    s.cell.stress_control = [None; 3];
    let t0 = s.time;
    let phi0 = s.elements.overstress[0];
    for _ in 0..100 {
        s.step();
    }
    let decay = s.elements.overstress[0] / phi0;
    let want = (-(s.time - t0) / t_rel).exp();
    assert!(rel(decay, want) < 0.02, "decay {decay} vs {want}");
}

#[test]
fn zero_times_are_exactly_the_quasi_static_models() {
    let run = |kinetics: Option<Kinetics>| {
        let mut m = material(0.25);
        // Yields at 28.6 MPa, hardens, breaks at 40 MPa.
        m.plasticity = Some(Nikolaevsky {
            hardening: Hardening::Linear { modulus: 5e9 },
            ..plastic(0.3, 0.2)
        });
        m.fracture = Some(dp());
        m.kinetics = kinetics;
        let mut s = cell(m, -200.0);
        for _ in 0..1500 {
            s.step();
        }
        assert!(s.elements.plastic_strain[0] > 0.0 && s.broken_pairs > 0);
        s.elements
            .stress
            .iter()
            .flat_map(|x| x.0)
            .map(f64::to_bits)
            .collect::<Vec<_>>()
    };
    assert_eq!(run(None), run(Some(kin(0.0, 0.0, 0.0))));
}
