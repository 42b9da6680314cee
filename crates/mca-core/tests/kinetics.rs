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
    cell_of(
        &specimen(Lattice::Fcc, 0.0, DVec3::splat(4.3 * D), [true; 3]),
        mat,
        rate,
    )
}

/// [`cell`] on a given periodic specimen.
fn cell_of(spec: &mca_core::Specimen, mat: Material, rate: f64) -> Simulation {
    let n = spec.positions.len();
    let mut s = Simulation::new(spec, vec![mat], vec![0; n], 0.15).unwrap();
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
            let sig = s.pairs.mean_sides(k).0;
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

/// A jittered periodic cell with scattered bond strengths, compressed until
/// bonds break, with every kinetic time active: the stresses and pair
/// states at the end, bit for bit.
fn scattered_run(kinetics: Kinetics) -> (Vec<u64>, Vec<PairState>, u64) {
    let mut m = material(0.25);
    m.plasticity = Some(Nikolaevsky {
        hardening: Hardening::Linear { modulus: 5e9 },
        ..plastic(0.3, 0.2)
    });
    m.fracture = Some(DruckerPrager {
        weibull_modulus: Some(4.0),
        seed: 11,
        ..dp()
    });
    m.kinetics = Some(kinetics);
    let spec = specimen(Lattice::Fcc, 0.05, DVec3::splat(4.3 * D), [true; 3]);
    let mut s = cell_of(&spec, m, -300.0);
    for _ in 0..2500 {
        s.step();
    }
    let bits = s
        .elements
        .stress
        .iter()
        .flat_map(|x| x.0)
        .chain(s.elements.pos.iter().flat_map(|p| p.to_array()))
        .map(f64::to_bits)
        .collect();
    (bits, s.pairs.state.clone(), s.broken_pairs)
}

#[test]
fn flat_time_tables_are_bit_identical_to_constant_times() {
    let dt = 4.3e-8;
    let (t_rel, t_inc, t_br) = (40.0 * dt, 400.0 * dt, 20.0 * dt);
    let flat = |t: f64| TimeLaw::table(vec![0.5, 1.0, 2.5], vec![t, t, t]).unwrap();
    let constant = scattered_run(kin(t_rel, t_inc, t_br));
    let table = scattered_run(Kinetics {
        relaxation_time: flat(t_rel),
        incubation_time: flat(t_inc),
        breaking_time: TimeLaw::Constant(t_br),
    });
    assert!(constant.2 > 0, "no bond broke");
    assert!(constant.1.contains(&PairState::Breaking) || constant.1.contains(&PairState::Contact));
    assert_eq!(constant.1, table.1);
    assert_eq!(constant.2, table.2);
    assert!(constant.0 == table.0, "stresses or positions differ");
    // A law that is not flat changes the run.
    let steep = scattered_run(Kinetics {
        relaxation_time: flat(t_rel),
        incubation_time: TimeLaw::table(vec![1.0, 1.5], vec![t_inc, 0.2 * t_inc]).unwrap(),
        breaking_time: TimeLaw::Constant(t_br),
    });
    assert!(steep.0 != constant.0);
}

#[test]
fn a_step_load_nucleates_after_the_window_at_its_stress() {
    // t_inc falls from 4000 to 400 steps between σ_eq/σ_c = 1 and 3.
    let dt_nominal = 4.3e-8;
    let law = TimeLaw::table(
        vec![1.0, 3.0],
        vec![4000.0 * dt_nominal, 400.0 * dt_nominal],
    )
    .unwrap();
    let (e_mod, st, psi) = (30e9, 4e6, 10.0);
    for target in [1.5, 2.5] {
        let mut m = material(0.25);
        m.fracture = Some(dp());
        m.kinetics = Some(Kinetics {
            relaxation_time: TimeLaw::Constant(0.0),
            incubation_time: law.clone(),
            breaking_time: TimeLaw::Constant(0.0),
        });
        // Tension to σ = target·σ_t over 6 steps, then held.
        let mut s = cell(m, 0.0);
        let ramp = 6.0 * s.dt;
        let rate = target * st / e_mod / ramp;
        s.cell.velocity_gradient = DMat3::from_diagonal(DVec3::new(rate, 0.0, 0.0));
        while s.time < ramp * (1.0 - 1e-9) {
            s.step();
            assert!(s.events.is_empty(), "nucleated during the ramp");
        }
        s.cell.velocity_gradient = DMat3::ZERO;
        let ev = loop {
            s.step();
            if let Some(ev) = s.events.first() {
                break ev.clone();
            }
            assert!(s.steps < 100_000, "no nucleation at {target}");
        };
        // Under the held ratio x the window spans t_inc(x), so χ = x t/t_inc(x)
        // reaches 1 after t_inc(x)/x, counted from the ramp's middle.
        let x = ev.sigma_eq / (psi * st);
        assert!(rel(x, target) < 0.01, "held at {x}, aimed at {target}");
        let want = 0.5 * ramp + law.time(x) / x;
        assert!(
            rel(ev.time, want) < 0.01,
            "x {x}: nucleation at {:e} s, want {want:e} s (t_inc(x) = {:e} s)",
            ev.time,
            law.time(x)
        );
    }
}

#[test]
fn a_stress_dependent_relaxation_time_sets_the_steady_overstress_at_its_ratio() {
    let dt = 4.3e-8;
    // t_rel falls from 120 to 20 steps between σ_int/Y = 1 and 1.3.
    let law = TimeLaw::table(vec![1.0, 1.3], vec![120.0 * dt, 20.0 * dt]).unwrap();
    // The steady overstress Φ and σ_int/Y of a cell compressed at `rate`.
    let steady = |rate: f64, t_rel: TimeLaw| {
        let mut m = material(0.25);
        m.plasticity = Some(plastic(0.0, 0.0));
        m.kinetics = Some(Kinetics {
            relaxation_time: t_rel,
            incubation_time: TimeLaw::Constant(0.0),
            breaking_time: TimeLaw::Constant(0.0),
        });
        let g = m.shear_modulus();
        let mut s = cell(m, rate);
        while s.time < 20e6 / 30e9 / f64::abs(rate) + 40.0 * 120.0 * dt {
            s.step();
        }
        let over = s.elements.overstress[0];
        (over, 1.0 + over / 20e6, 3.0 * g * rate.abs() * s.dt)
    };
    for rate in [-20.0, -60.0] {
        let (over, x, step) = steady(rate, law.clone());
        assert!(
            x > 1.05 && x < 1.28,
            "x = {x}: the law is not visited off its ends"
        );
        // The time is read at the trial's ratio, one step's growth above Φ;
        // a constant time equal to it gives the same steady overstress.
        let t = law.time(x + step / 20e6);
        let (c_over, ..) = steady(rate, TimeLaw::Constant(t));
        assert!(
            rel(over, c_over) < 0.01,
            "ε̇ {rate}: overstress {over:e} at x = {x:.4}; a constant t_rel = {t:e} s gives {c_over:e}"
        );
    }
}
