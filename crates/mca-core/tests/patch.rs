//! Patch tests of the elastic engine (spec §1.15, T1–T3, T5): homogeneous
//! deformation of periodic cells on fcc, simple cubic and jittered fcc.

mod common;
use common::*;
use glam::{DMat3, DVec3};
use mca_core::{Lattice, Simulation};

fn relax_steps(jitter: f64) -> usize {
    if jitter > 0.0 {
        4000
    } else {
        0
    }
}

fn cell_size(lattice: Lattice) -> f64 {
    match lattice {
        Lattice::SimpleCubic => 4.0,
        _ => 5.7,
    }
}

#[test]
fn t1_hydrostatic_strain_gives_k_theta() {
    for (lat, jit) in PACKINGS {
        for nu in [0.0, 0.2, 0.45] {
            let mut s = periodic_cell(lat, jit, cell_size(lat), nu);
            strain_cell(&mut s, DMat3::IDENTITY, 1e-4, relax_steps(jit));
            let e = s.cell.strain();
            let theta = e[0] + e[1] + e[2];
            let k = material(nu).bulk_modulus();
            let got = s.average_stress().mean();
            assert!(
                rel(got, k * theta) < 0.005,
                "{lat:?} jitter {jit} nu {nu}: σ_mean {got:e} vs Kθ {:e}",
                k * theta
            );
        }
    }
}

#[test]
fn t2_simple_shear_gives_g_gamma_and_material_spin() {
    for (lat, jit) in PACKINGS {
        let nu = 0.2;
        let mut s = periodic_cell(lat, jit, cell_size(lat), nu);
        let shear = DMat3::from_cols(DVec3::ZERO, DVec3::new(1.0, 0.0, 0.0), DVec3::ZERO);
        // v_x = γ̇ y; engineering shear γ = ∂u_x/∂y.
        strain_cell(&mut s, shear, 1e-4, 0);
        let f = s.cell.deformation_gradient();
        let gamma = f.col(1).x;
        let g = material(nu).shear_modulus();
        if jit > 0.0 {
            // Spin is checked while shearing; the stress after relaxation.
            let l = s.cell.gradient_at(s.time);
            let spin = -0.5 * l.col(1).x;
            let mean_spin =
                s.elements.omega.iter().map(|w| w.z).sum::<f64>() / s.elements.len() as f64;
            assert!(
                rel(mean_spin, spin) < 0.01,
                "{lat:?} spin {mean_spin} vs {spin}"
            );
            s.cell.velocity_gradient = DMat3::ZERO;
            relax(&mut s, 4000);
        } else {
            let l = s.cell.gradient_at(s.time);
            let spin = -0.5 * l.col(1).x;
            for w in &s.elements.omega {
                assert!(
                    rel(w.z, spin) < 0.01,
                    "{lat:?} element spin {} vs {spin}",
                    w.z
                );
            }
        }
        let tau = s.average_stress().0[5];
        assert!(
            rel(tau, g * gamma) < 0.01,
            "{lat:?} jitter {jit}: τ {tau:e} vs Gγ {:e}",
            g * gamma
        );
    }
}

fn moduli_from_uniaxial_strain(s: &Simulation) -> (f64, f64) {
    let e = s.cell.strain()[0];
    let st = s.average_stress();
    let m = st.0[0] / e;
    let lambda = 0.5 * (st.0[1] + st.0[2]) / e;
    let g = 0.5 * (m - lambda);
    let nu = lambda / (2.0 * (lambda + g));
    (2.0 * g * (1.0 + nu), nu)
}

#[test]
fn t3_uniaxial_strain_recovers_e_and_nu() {
    for (lat, jit) in PACKINGS {
        let tol = if jit > 0.0 { 0.03 } else { 0.01 };
        for nu in [0.0, 0.2, 0.3, 0.45] {
            let mut s = periodic_cell(lat, jit, cell_size(lat), nu);
            let dir = DMat3::from_diagonal(DVec3::new(1.0, 0.0, 0.0));
            strain_cell(&mut s, dir, 1e-4, relax_steps(jit));
            let (e, nu_got) = moduli_from_uniaxial_strain(&s);
            assert!(rel(e, 30e9) < tol, "{lat:?} jitter {jit} nu {nu}: E {e:e}");
            assert!(
                (nu_got - nu).abs() < tol * nu.max(0.1),
                "{lat:?} jitter {jit}: ν {nu_got} vs {nu}"
            );
        }
    }
}

#[test]
fn t3_uniaxial_stress_recovers_e_and_nu() {
    for (lat, jit) in PACKINGS {
        let tol = if jit > 0.0 { 0.03 } else { 0.01 };
        for nu in [0.0, 0.2, 0.3, 0.45] {
            let mut s = periodic_cell(lat, jit, cell_size(lat), nu);
            // Axial strain prescribed, lateral stresses held at zero.
            s.cell.stress_control = [None, Some(0.0), Some(0.0)];
            s.cell.control_time = 20.0 * s.dt;
            s.cell.control_modulus = material(nu).p_wave_modulus();
            let dir = DMat3::from_diagonal(DVec3::new(1.0, 0.0, 0.0));
            strain_cell(&mut s, dir, 1e-4, 0);
            if jit > 0.0 {
                s.cell.velocity_gradient = DMat3::ZERO;
                s.cell.control_time = 200.0 * s.dt;
                relax(&mut s, 6000);
            } else {
                // Let the lateral control settle with the axial strain held.
                s.cell.velocity_gradient = DMat3::ZERO;
                for _ in 0..400 {
                    s.step();
                }
            }
            let e = s.cell.strain();
            let st = s.average_stress();
            let e_got = st.0[0] / e[0];
            let nu_got = -0.5 * (e[1] + e[2]) / e[0];
            assert!(
                st.0[1].abs() < 1e-3 * st.0[0].abs(),
                "{lat:?}: lateral stress {}",
                st.0[1]
            );
            assert!(
                rel(e_got, 30e9) < tol,
                "{lat:?} jitter {jit} nu {nu}: E {e_got:e}"
            );
            assert!(
                (nu_got - nu).abs() < tol * nu.max(0.1),
                "{lat:?} jitter {jit}: ν {nu_got} vs {nu}"
            );
        }
    }
}

#[test]
fn t5_rigid_translation_and_rotation_produce_no_stress() {
    for (lat, jit) in PACKINGS {
        let spec = specimen(lat, jit, DVec3::splat(6e-3), [false; 3]);
        let mut s = sim(&spec, 0.25, 0.15);
        let v0 = DVec3::new(3.0, -1.0, 2.0);
        let w = DVec3::new(200.0, -500.0, 800.0);
        let c = s.elements.pos.iter().sum::<DVec3>() / s.elements.len() as f64;
        for k in 0..s.elements.len() {
            s.elements.vel[k] = v0 + w.cross(s.elements.pos[k] - c);
            s.elements.omega[k] = w;
        }
        // About 0.1 rad of rotation.
        let steps = (0.1 / w.length() / s.dt) as usize;
        for _ in 0..steps {
            s.step();
        }
        let max = s
            .elements
            .stress
            .iter()
            .map(|x| x.max_abs())
            .fold(0.0, f64::max);
        // The only stress a rigid rotation may cause is the centrifugal one,
        // of order ρω²R² (6e4 Pa here); a lost rotation term in the shear
        // increment would give ~G·0.1 = 1e9 Pa, a missing objective update a
        // similar amount.
        let r_max = s
            .elements
            .pos0
            .iter()
            .map(|x| (*x - c).length())
            .fold(0.0, f64::max);
        let centrifugal = 2500.0 * w.length_squared() * r_max * r_max;
        assert!(
            max < centrifugal,
            "{lat:?} jitter {jit}: max stress {max:e} Pa after {steps} steps (ρω²R² = {centrifugal:e})"
        );
        // A pure translation leaves only round-off.
        let max_trans = {
            let mut t = sim(&spec, 0.25, 0.15);
            for k in 0..t.elements.len() {
                t.elements.vel[k] = v0;
            }
            for _ in 0..steps {
                t.step();
            }
            t.elements
                .stress
                .iter()
                .map(|x| x.max_abs())
                .fold(0.0, f64::max)
        };
        assert!(
            max_trans < 1e-12 * 12e9,
            "{lat:?}: translation alone gave {max_trans:e} Pa"
        );
    }
}
