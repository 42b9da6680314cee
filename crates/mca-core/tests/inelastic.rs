//! Plasticity and fracture in periodic cells under homogeneous loading
//! (quasi-static issue): yield stresses, dilatancy, hardening, breaking
//! stresses, and the conservation laws after one-sided corrections.

mod common;
use common::*;
use glam::{DMat3, DVec3};
use mca_core::fracture::DruckerPrager;
use mca_core::plasticity::{Hardening, Nikolaevsky};
use mca_core::state::PairState;
use mca_core::{Lattice, Simulation};

fn plastic(alpha: f64, lam: f64, h: f64) -> Nikolaevsky {
    Nikolaevsky {
        yield_stress: 20e6,
        alpha,
        dilatancy: lam,
        hardening: Hardening::Linear { modulus: h },
    }
}

/// A periodic fcc cell under uniaxial stress along x at a constant strain
/// rate (lateral stresses held at zero), with the given models.
fn uniaxial_cell(
    sign: f64,
    plasticity: Option<Nikolaevsky>,
    fracture: Option<DruckerPrager>,
) -> Simulation {
    let mut s = periodic_cell(Lattice::Fcc, 0.0, 4.3, 0.25);
    s.materials[0].plasticity = plasticity;
    s.materials[0].fracture = fracture;
    s.refresh();
    s.cell.stress_control = [None, Some(0.0), Some(0.0)];
    s.cell.control_time = 10.0 * s.dt;
    s.cell.control_modulus = s.materials[0].p_wave_modulus();
    // 1e-3 strain over ~3000 steps: stress steps of 3e-4 of the yield stress.
    let rate = 1e-3 / (3000.0 * s.dt);
    s.cell.velocity_gradient = DMat3::from_diagonal(DVec3::new(sign * rate, 0.0, 0.0));
    s.cell.ramp = 100.0 * s.dt;
    s
}

#[test]
fn yield_in_uniaxial_compression_and_tension_and_on_the_surface() {
    for (alpha, lam) in [(0.0, 0.0), (0.3, 0.2), (0.2, 0.0)] {
        let model = plastic(alpha, lam, 0.0);
        for sign in [-1.0, 1.0] {
            let mut s = uniaxial_cell(sign, Some(model.clone()), None);
            let mut worst_phi = 0.0f64;
            for step in 0..6000 {
                s.step();
                if step > 3000 {
                    let st = &s.elements.stress[0];
                    worst_phi =
                        worst_phi.max(model.yield_function(st, s.elements.plastic_strain[0]).abs());
                }
            }
            let want = if sign < 0.0 {
                -20e6 / (1.0 - alpha)
            } else {
                20e6 / (1.0 + alpha)
            };
            let got = s.average_stress().0[0];
            assert!(
                rel(got, want) < 0.01,
                "α {alpha} Λ {lam} sign {sign}: σ {got:e} vs {want:e}"
            );
            assert!(s.elements.plastic_strain[0] > 1e-4, "no plastic flow");
            assert!(
                worst_phi / 20e6 < 1e-3,
                "α {alpha}: |Φ|/Y = {:e}",
                worst_phi / 20e6
            );
        }
    }
}

#[test]
fn plastic_dilatancy_ratio_is_lambda() {
    let lam = 0.2;
    let mut s = uniaxial_cell(-1.0, Some(plastic(0.3, lam, 0.0)), None);
    let k = s.materials[0].bulk_modulus();
    let mut start = None;
    for _ in 0..6000 {
        s.step();
        let ep = s.elements.plastic_strain[0];
        let e = s.cell.strain();
        let theta_p = e[0] + e[1] + e[2] - s.average_stress().mean() / k;
        if ep > 0.0 && start.is_none() {
            start = Some((ep, theta_p));
        }
    }
    let (ep0, th0) = start.unwrap();
    let e = s.cell.strain();
    let theta_p = e[0] + e[1] + e[2] - s.average_stress().mean() / k;
    let ratio = (theta_p - th0) / (s.elements.plastic_strain[0] - ep0);
    assert!(rel(ratio, lam) < 0.02, "dilatancy ratio {ratio} vs Λ {lam}");
}

#[test]
fn a_hardening_slope_is_reproduced() {
    let (alpha, h) = (0.2, 2e9);
    let mut s = uniaxial_cell(-1.0, Some(plastic(alpha, 0.1, h)), None);
    let mut pts = Vec::new();
    for step in 0..6000 {
        s.step();
        if step > 3500 && step % 50 == 0 {
            pts.push((s.elements.plastic_strain[0], -s.average_stress().0[0]));
        }
    }
    let n = pts.len() as f64;
    let (mx, my) = pts
        .iter()
        .fold((0.0, 0.0), |a, p| (a.0 + p.0 / n, a.1 + p.1 / n));
    let slope = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>()
        / pts.iter().map(|p| (p.0 - mx).powi(2)).sum::<f64>();
    // |σ|(1 − α) = Y₀ + H ε^p in uniaxial compression.
    let want = h / (1.0 - alpha);
    assert!(rel(slope, want) < 0.01, "slope {slope:e} vs {want:e}");
}

fn dp(sc: f64, st: f64) -> DruckerPrager {
    DruckerPrager {
        compressive_strength: sc,
        tensile_strength: st,
        weibull_modulus: None,
        seed: 0,
    }
}

#[test]
fn bonds_break_at_the_uniaxial_strengths() {
    for (sign, want) in [(1.0, 4e6), (-1.0, -40e6)] {
        let mut s = uniaxial_cell(sign, None, Some(dp(40e6, 4e6)));
        if sign < 0.0 {
            // Compression needs ten times the strain: a faster rate, and a
            // tighter lateral control so that the state stays uniaxial.
            // (σ_eq is 14.5 times as sensitive to a lateral stress as to
            // the axial one at ψ = 10.)
            s.cell.velocity_gradient *= 2.0;
            s.cell.control_time = s.dt;
        } else {
            s.cell.velocity_gradient *= 0.2;
        }
        let mut at_break = None;
        let mut prev = 0.0;
        for _ in 0..12000 {
            s.step();
            if !s.events.is_empty() {
                at_break = Some(prev);
                break;
            }
            prev = s.average_stress().0[0];
        }
        let got: f64 = at_break.expect("no bond broke");
        assert!(
            rel(got, want) < 0.01,
            "sign {sign}: broke at {got:e}, want {want:e}"
        );
        let ev = &s.events[0];
        assert!(rel(ev.sigma_eq, 40e6) < 0.01);
        assert_eq!(
            ev.mode,
            if sign > 0.0 {
                mca_core::state::BreakMode::Tensile
            } else {
                mca_core::state::BreakMode::Shear
            }
        );
        // In a homogeneous cell every bond breaks in the same step.
        assert!(s.pairs.state.iter().all(|st| *st == PairState::Contact));
    }
}

#[test]
fn plasticity_and_fracture_switched_off_are_bit_identical_to_elastic() {
    let run = |with_models: bool| {
        let mut s = uniaxial_cell(-1.0, None, None);
        if with_models {
            // Present but never reached.
            s.materials[0].plasticity = Some(plastic(0.3, 0.2, 0.0).clone()).map(|mut m| {
                m.yield_stress = 1e15;
                m
            });
            s.materials[0].fracture = Some(dp(1e16, 1e15));
            s.refresh();
        }
        for _ in 0..500 {
            s.step();
        }
        s.elements
            .stress
            .iter()
            .flat_map(|x| x.0)
            .map(f64::to_bits)
            .collect::<Vec<_>>()
    };
    assert_eq!(run(false), run(true));
}

#[test]
fn newton_third_law_and_momentum_hold_in_a_plastic_fracturing_specimen() {
    let spec = specimen(Lattice::Fcc, 0.05, DVec3::splat(8.0 * D), [false; 3]);
    let mut s = sim(&spec, 0.25, 0.15);
    s.materials[0].plasticity = Some(plastic(0.3, 0.2, 0.0));
    s.materials[0].plasticity.as_mut().unwrap().yield_stress = 5e6;
    s.materials[0].fracture = Some(dp(12e6, 3e6));
    s.materials[0].friction = 0.5;
    s.refresh();
    // Violent random velocities: elements yield, bonds break.
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    for v in s.elements.vel.iter_mut() {
        *v = DVec3::new(
            rng.gen_range(-3.0..3.0),
            rng.gen_range(-3.0..3.0),
            rng.gen_range(-3.0..3.0),
        );
    }
    let (p0, l0) = (s.momentum(), s.angular_momentum());
    let scale: f64 = (0..s.elements.len())
        .map(|k| s.elements.mass[k] * s.elements.vel[k].length())
        .sum();
    for _ in 0..1500 {
        s.step();
    }
    assert!(s.broken_pairs > 10, "only {} breaks", s.broken_pairs);
    assert!(
        s.elements.plastic_strain.iter().any(|e| *e > 0.0),
        "nothing yielded"
    );
    // Forces: Σ F = 0 exactly pairwise, so the momentum is conserved.
    let total_force: DVec3 = s.elements.force.iter().sum();
    let f_scale: f64 = s.elements.force.iter().map(|f| f.length()).sum();
    assert!(
        total_force.length() < 1e-12 * f_scale,
        "Σ F = {total_force:?}"
    );
    assert!((s.momentum() - p0).length() < 1e-12 * scale);
    let l_scale = scale * 8.0 * D;
    assert!((s.angular_momentum() - l0).length() < 1e-10 * l_scale);
}

/// While no material is plastic a pair stores one value for both its
/// sides (`Pairs::two_sided`), and that gives the bits of storing both:
/// a box with fracture, breaking pairs and contacts run twice, once
/// elastic and once with a plastic material that never yields (whose
/// pairs hold both sides, kept equal bit for bit by the split, the contact
/// law and the cap of a breaking pair).
#[test]
fn one_value_for_both_sides_gives_the_bits_of_two_equal_sides() {
    use mca_core::kinetics::{Kinetics, TimeLaw};
    use rand::{Rng, SeedableRng};
    let spec = specimen(
        Lattice::Fcc,
        0.05,
        DVec3::new(10.0 * D, 8.0 * D, 8.0 * D),
        [false; 3],
    );
    let run = |yielding: Option<Nikolaevsky>| {
        let mut m = material(0.25);
        m.fracture = Some(DruckerPrager {
            weibull_modulus: Some(6.0),
            ..dp(40e6, 4e6)
        });
        m.friction = 0.4;
        m.kinetics = Some(Kinetics {
            relaxation_time: TimeLaw::Constant(0.0),
            incubation_time: TimeLaw::Constant(0.2e-6),
            breaking_time: TimeLaw::Constant(0.2e-6),
        });
        m.plasticity = yielding;
        let n = spec.positions.len();
        let mut s = Simulation::new(&spec, vec![m], vec![0; n], 0.15).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for v in s.elements.vel.iter_mut() {
            *v = DVec3::new(
                rng.gen_range(-4.0..4.0),
                rng.gen_range(-4.0..4.0),
                rng.gen_range(-4.0..4.0),
            );
        }
        let mut breaking = false;
        for _ in 0..300 {
            s.step();
            breaking |= s.pairs.state.contains(&PairState::Breaking);
        }
        (s, breaking)
    };
    let (one, breaking) = run(None);
    let (two, _) = run(Some(Nikolaevsky {
        yield_stress: 1e15,
        ..plastic(0.2, 0.1, 0.0)
    }));
    assert!(!one.pairs.two_sided() && one.pairs.sigma_j.is_empty());
    assert!(two.pairs.two_sided() && two.pairs.sigma_j.len() == two.pairs.len());
    assert!(two.elements.plastic_strain.iter().all(|&e| e == 0.0));
    // Every law of a pair acted.
    assert!(breaking && one.broken_pairs > 50, "{}", one.broken_pairs);
    assert!(one.pairs.state.contains(&PairState::Contact));
    assert!(one.energy.friction > 0.0 && one.energy.fracture > 0.0);
    let bits = |s: &Simulation| -> Vec<u64> {
        let (e, p) = (&s.elements, &s.pairs);
        let (sigma_j, tau_j) = p.side_j();
        (e.pos
            .iter()
            .chain(&e.vel)
            .chain(&e.omega)
            .chain(&p.tau_i)
            .chain(tau_j))
        .flat_map(|v| v.to_array())
        .chain(e.stress.iter().flat_map(|t| t.0))
        .chain(p.sigma_i.iter().chain(sigma_j).copied())
        .chain([s.energy.friction, s.energy.fracture, s.energy.plastic])
        .chain([s.elastic_energy()])
        .map(f64::to_bits)
        .collect()
    };
    assert_eq!(one.pairs.len(), two.pairs.len());
    assert_eq!(one.events, two.events);
    assert_eq!(bits(&one), bits(&two));
    // The two sides are still one value each, so the pairs can store them
    // as one again; sides that differ cannot.
    let mut joined = two.pairs.clone();
    assert!(joined.join_sides() && !joined.two_sided());
    let mut apart = two.pairs.clone();
    apart.sigma_j[3] = f64::from_bits(apart.sigma_j[3].to_bits() + 1);
    assert!(!apart.join_sides() && apart.two_sided());
}
