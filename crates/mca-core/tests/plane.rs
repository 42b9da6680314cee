//! Two-dimensional plane strain on hexagonal, square and jittered hexagonal
//! packings: the patch tests of the foundation in 2D (spec §1.9, §1.15).

mod common;
use common::*;
use glam::{DMat3, DVec3};
use mca_core::{Lattice, Simulation};

const PLANE: [(Lattice, f64); 3] = [
    (Lattice::Hexagonal, 0.0),
    (Lattice::Square, 0.0),
    (Lattice::Hexagonal, 0.05),
];

fn cell2d(lattice: Lattice, jitter: f64, nu: f64) -> Simulation {
    let s = specimen(
        lattice,
        jitter,
        DVec3::new(8.0 * D, 8.0 * D, D),
        [true, true, false],
    );
    sim(&s, nu, 0.15)
}

fn relax_steps(jitter: f64) -> usize {
    if jitter > 0.0 {
        4000
    } else {
        0
    }
}

#[test]
fn t1_plane_strain_areal_compression_gives_k_theta() {
    for (lat, jit) in PLANE {
        for nu in [0.0, 0.2, 0.45] {
            let mut s = cell2d(lat, jit, nu);
            strain_cell(
                &mut s,
                DMat3::from_diagonal(DVec3::new(1.0, 1.0, 0.0)),
                1e-4,
                relax_steps(jit),
            );
            let e = s.cell.strain();
            let theta = e[0] + e[1];
            let k = material(nu).bulk_modulus();
            let got = s.average_stress().mean();
            assert!(
                rel(got, k * theta) < 0.005,
                "{lat:?} jitter {jit} ν {nu}: σ_mean {got:e} vs Kθ {:e}",
                k * theta
            );
            // σ_zz = ν (σ_xx + σ_yy) in plane strain.
            let st = s.average_stress().0;
            let zz_err = if nu == 0.0 {
                st[2].abs() / st[0].abs()
            } else {
                rel(st[2], nu * (st[0] + st[1]))
            };
            assert!(zz_err < 0.005, "{lat:?} ν {nu}: σ_zz {:e}", st[2]);
        }
    }
}

#[test]
fn t2_plane_simple_shear_gives_g_gamma_and_material_spin() {
    for (lat, jit) in PLANE {
        let mut s = cell2d(lat, jit, 0.25);
        let shear = DMat3::from_cols(DVec3::ZERO, DVec3::new(1.0, 0.0, 0.0), DVec3::ZERO);
        strain_cell(&mut s, shear, 1e-4, 0);
        let l = s.cell.gradient_at(s.time);
        let spin = -0.5 * l.col(1).x;
        let mean_spin = s.elements.omega.iter().map(|w| w.z).sum::<f64>() / s.elements.len() as f64;
        assert!(
            rel(mean_spin, spin) < 0.01,
            "{lat:?} spin {mean_spin} vs {spin}"
        );
        if jit > 0.0 {
            s.cell.velocity_gradient = DMat3::ZERO;
            relax(&mut s, 4000);
        }
        let gamma = s.cell.deformation_gradient().col(1).x;
        let tau = s.average_stress().0[5];
        let g = material(0.25).shear_modulus();
        assert!(
            rel(tau, g * gamma) < 0.01,
            "{lat:?} jitter {jit}: τ {tau:e} vs Gγ {:e}",
            g * gamma
        );
    }
}

#[test]
fn t3_plane_uniaxial_strain_recovers_e_and_nu() {
    for (lat, jit) in PLANE {
        let tol = if jit > 0.0 { 0.03 } else { 0.01 };
        for nu in [0.0, 0.2, 0.3, 0.45] {
            let mut s = cell2d(lat, jit, nu);
            strain_cell(
                &mut s,
                DMat3::from_diagonal(DVec3::new(1.0, 0.0, 0.0)),
                1e-4,
                relax_steps(jit),
            );
            let e = s.cell.strain()[0];
            let st = s.average_stress();
            let m = st.0[0] / e;
            let lambda = st.0[1] / e;
            let g = 0.5 * (m - lambda);
            let nu_got = lambda / (2.0 * (lambda + g));
            let e_got = 2.0 * g * (1.0 + nu_got);
            assert!(
                rel(e_got, 30e9) < tol,
                "{lat:?} jitter {jit} ν {nu}: E {e_got:e}"
            );
            assert!(
                (nu_got - nu).abs() < tol * nu.max(0.1),
                "{lat:?} jitter {jit}: ν {nu_got} vs {nu}"
            );
            // Out of plane the strain is zero and σ_zz = λ ε (= σ_yy).
            let zz_err = if nu == 0.0 {
                st.0[2].abs() / st.0[0].abs()
            } else {
                rel(st.0[2], lambda * e)
            };
            assert!(zz_err < tol, "σ_zz {:e}", st.0[2]);
        }
    }
}

#[test]
fn t4_plane_p_wave_and_t6_energy() {
    for (lat, jit) in PLANE {
        let nu = 0.25;
        // P-wave: a ramped front in a strip periodic along y.
        let len = 160.0 * D;
        let spec = specimen(lat, jit, DVec3::new(len, 4.0 * D, D), [false, true, false]);
        let mut s = sim(&spec, nu, 0.15);
        let c_p = material(nu).p_wave_speed();
        let c = pulse_speed(&mut s, len, c_p);
        assert!(rel(c, c_p) < 0.02, "{lat:?} jitter {jit}: {c} vs {c_p}");
        // Energy of a free, excited plate.
        let spec = specimen(lat, jit, DVec3::new(12.0 * D, 12.0 * D, D), [false; 3]);
        let mut s = sim(&spec, 0.2, 0.1);
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        for v in s.elements.vel.iter_mut() {
            *v = DVec3::new(rng.gen_range(-0.2..0.2), rng.gen_range(-0.2..0.2), 0.0);
        }
        let e0 = s.kinetic_energy() + s.elastic_energy();
        let (mut t, mut e) = (Vec::new(), Vec::new());
        for step in 0..10_000 {
            s.step();
            if step % 10 == 0 {
                t.push(s.time);
                e.push(s.kinetic_energy() + s.elastic_energy());
            }
        }
        let drift = energy_drift(&t, &e, e0);
        assert!(drift.abs() < 1e-3, "{lat:?} jitter {jit}: drift {drift:e}");
        assert!(
            s.elements.vel.iter().all(|v| v.z == 0.0)
                && s.elements.omega.iter().all(|w| w.x == 0.0 && w.y == 0.0)
        );
    }
}

/// A 2D cell under uniaxial in-plane stress along x (σ_yy held at zero,
/// ε_zz = 0) at axial strain rate `rate`.
fn stress_cell2d(mut s: Simulation, rate: f64) -> Simulation {
    s.cell.stress_control = [None, Some(0.0), None];
    s.cell.control_time = s.dt;
    s.cell.control_modulus = s.materials[0].p_wave_modulus();
    s.cell.velocity_gradient = DMat3::from_diagonal(DVec3::new(rate, 0.0, 0.0));
    s
}

#[test]
fn plane_strain_modulus_agrees_with_3d_after_the_plane_strain_correction() {
    let nu = 0.3;
    let mut s2 = stress_cell2d(cell2d(Lattice::Hexagonal, 0.0, nu), -20.0);
    let mut s3 = stress_cell2d(periodic_cell(Lattice::Fcc, 0.0, 4.3, nu), -20.0);
    s3.cell.stress_control = [None, Some(0.0), Some(0.0)];
    for _ in 0..2000 {
        s2.step();
        s3.step();
    }
    let e2 = s2.average_stress().0[0] / s2.cell.strain()[0] * (1.0 - nu * nu);
    let e3 = s3.average_stress().0[0] / s3.cell.strain()[0];
    assert!(rel(e2, e3) < 0.03, "2D {e2:e} vs 3D {e3:e}");
    assert!(rel(e3, 30e9) < 0.01);
}

#[test]
fn plane_strain_plasticity_stays_on_the_surface_and_bonds_break_at_sigma_c() {
    use mca_core::fracture::DruckerPrager;
    use mca_core::plasticity::{Hardening, Nikolaevsky};
    let model = Nikolaevsky {
        yield_stress: 20e6,
        alpha: 0.3,
        dilatancy: 0.2,
        hardening: Hardening::Linear { modulus: 0.0 },
    };
    for sign in [-1.0, 1.0] {
        let mut s = cell2d(Lattice::Hexagonal, 0.0, 0.25);
        s.materials[0].plasticity = Some(model.clone());
        s.refresh();
        let mut s = stress_cell2d(s, sign * 1e-3 / (3000.0 * 4e-8));
        let mut worst = 0.0f64;
        for step in 0..6000 {
            s.step();
            let st = &s.elements.stress[0];
            let phi = model.yield_function(st, s.elements.plastic_strain[0]);
            if step > 4000 {
                worst = worst.max(phi.abs());
            }
            assert!(phi < 1e-3 * 20e6, "outside the surface: Φ = {phi:e}");
        }
        assert!(s.elements.plastic_strain[0] > 1e-4, "no plastic flow");
        assert!(worst < 1e-3 * 20e6, "|Φ|/Y = {:e}", worst / 20e6);
    }
    // Fracture: the first break comes when σ_eq of the plane-strain tensor
    // (σ_zz included) reaches σ_c. (At ψ = 10 the confinement by σ_zz keeps
    // σ_eq negative in plane-strain compression, so compression uses ψ = 3.)
    for (sign, st) in [(-1.0, 40e6 / 3.0), (1.0, 4e6)] {
        let dp = DruckerPrager {
            compressive_strength: 40e6,
            tensile_strength: st,
            weibull_modulus: None,
            seed: 0,
        };
        let mut s = cell2d(Lattice::Hexagonal, 0.0, 0.25);
        s.materials[0].fracture = Some(dp.clone());
        s.refresh();
        let mut s = stress_cell2d(s, sign * 2e-3 / (3000.0 * 4e-8));
        let mut prev = mca_core::Sym::ZERO;
        for _ in 0..12_000 {
            s.step();
            if !s.events.is_empty() {
                break;
            }
            prev = s.elements.stress[0];
        }
        let ev = s.events.first().expect("no break");
        assert!(
            rel(ev.sigma_eq, 40e6) < 0.01,
            "σ_eq at break {:e}",
            ev.sigma_eq
        );
        assert!(dp.equivalent_stress(&prev) < 40e6, "broke late");
    }
}

#[test]
fn plane_strain_incubation_matches_the_closed_form() {
    use mca_core::fracture::DruckerPrager;
    use mca_core::kinetics::incubation::nucleation_stress;
    use mca_core::kinetics::{Kinetics, TimeLaw};
    let sc = 40e6;
    for x in [0.1, 1.0, 10.0, 100.0] {
        let mut s = cell2d(Lattice::Hexagonal, 0.0, 0.25);
        let dt = s.dt;
        let ratio = nucleation_stress(1.0, x, 1.0);
        let t_inc = (3000.0 * x / ratio).max(40.0) * dt;
        s.materials[0].fracture = Some(DruckerPrager {
            compressive_strength: sc,
            tensile_strength: 4e6,
            weibull_modulus: None,
            seed: 0,
        });
        s.materials[0].kinetics = Some(Kinetics {
            relaxation_time: TimeLaw::Constant(0.0),
            incubation_time: TimeLaw::Constant(t_inc),
            breaking_time: TimeLaw::Constant(0.0),
        });
        let n = s.pairs.len();
        s.pairs.window = mca_core::kinetics::incubation::Windows::zeroed(n);
        s.pairs.chi_prev = vec![0.0; n];
        s.pairs.eq_prev = vec![0.0; n];
        s.refresh();
        // Measure the σ_eq rate of this loading in a first elastic step.
        let dp = s.materials[0].fracture.clone().unwrap();
        let probe_rate = 1.0;
        let mut p = stress_cell2d(cell2d(Lattice::Hexagonal, 0.0, 0.25), probe_rate);
        for _ in 0..400 {
            p.step();
        }
        let eq_per_rate = dp.equivalent_stress(&p.elements.stress[0]) / p.time / probe_rate;
        let rate = x * sc / t_inc / eq_per_rate;
        let mut s = stress_cell2d(s, rate);
        let mut got = None;
        for _ in 0..20_000 {
            s.step();
            if let Some(ev) = s.events.first() {
                got = Some(ev.sigma_eq);
                break;
            }
        }
        let want = nucleation_stress(sc, x * sc / t_inc, t_inc);
        let got = got.expect("no nucleation");
        assert!(rel(got, want) < 0.02, "x {x}: {got:e} vs {want:e}");
    }
}

#[test]
fn t5_plane_rigid_motion_leaves_only_centrifugal_stress_and_fragments_meet() {
    for (lat, jit) in PLANE {
        let spec = specimen(lat, jit, DVec3::new(10.0 * D, 10.0 * D, D), [false; 3]);
        let mut s = sim(&spec, 0.25, 0.15);
        let w = DVec3::new(0.0, 0.0, 900.0);
        let c = s.elements.pos.iter().sum::<DVec3>() / s.elements.len() as f64;
        for k in 0..s.elements.len() {
            s.elements.vel[k] = DVec3::new(2.0, -1.0, 0.0) + w.cross(s.elements.pos[k] - c);
            s.elements.omega[k] = w;
        }
        let steps = (0.1 / w.length() / s.dt) as usize;
        for _ in 0..steps {
            s.step();
        }
        let r = s
            .elements
            .pos0
            .iter()
            .map(|x| (*x - c).length())
            .fold(0.0, f64::max);
        let max = s
            .elements
            .stress
            .iter()
            .map(|x| x.max_abs())
            .fold(0.0, f64::max);
        assert!(
            max < 2500.0 * w.length_squared() * r * r,
            "{lat:?}: {max:e} Pa"
        );
    }
    // Two plates cut apart meet, push, and part again in 2D too.
    let spec = specimen(
        Lattice::Hexagonal,
        0.0,
        DVec3::new(16.0 * D, 8.0 * D, D),
        [false; 3],
    );
    let mut s = sim(&spec, 0.25, 0.15);
    let right: Vec<bool> = s.elements.pos.iter().map(|p| p.x > 0.0).collect();
    let keep: Vec<bool> = (0..s.pairs.len())
        .map(|k| right[s.pairs.i[k] as usize] == right[s.pairs.j[k] as usize])
        .collect();
    s.pairs.retain(&keep);
    for (k, &rt) in right.iter().enumerate() {
        s.elements.vel[k] = DVec3::new(if rt { -0.5 } else { 0.5 }, 0.0, 0.0);
        if rt {
            s.elements.pos[k].x += 0.05 * D;
        }
    }
    s.contact_detection = true;
    s.refresh();
    let mut pushed = false;
    for _ in 0..3000 {
        s.step();
        for k in 0..s.pairs.len() {
            if s.pairs.state[k] == mca_core::state::PairState::Contact {
                assert!(s.pairs.sigma_i[k] <= 0.0);
                pushed |= s.pairs.sigma_i[k] < 0.0;
            }
        }
    }
    assert!(pushed, "the plates never met");
}
