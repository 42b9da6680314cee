//! Dynamic tests of the elastic engine (spec §1.15 T4, T6): wave speeds,
//! energy and momentum conservation, and bit-identical results for any
//! number of threads.

mod common;
use common::*;
use glam::DVec3;
use mca_core::{Lattice, Simulation};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A pulse in a laterally periodic (constrained) bar: the half-amplitude
/// point of a ramped velocity front, timed at two stations.
fn constrained_bar_speed(lattice: Lattice, jitter: f64, nu: f64) -> f64 {
    let len = 160.0 * D;
    let spec = specimen(
        lattice,
        jitter,
        DVec3::new(len, 4.0 * D, 4.0 * D),
        [false, true, true],
    );
    let mut s = sim(&spec, nu, 0.15);
    pulse_speed(&mut s, len, material(nu).p_wave_speed())
}

#[test]
fn t4_p_wave_in_a_constrained_bar() {
    for (lat, jit) in PACKINGS {
        for nu in [0.2, 0.45] {
            let c = constrained_bar_speed(lat, jit, nu);
            let want = material(nu).p_wave_speed();
            assert!(
                rel(c, want) < 0.02,
                "{lat:?} jitter {jit} nu {nu}: {c} vs {want} m/s"
            );
        }
    }
}

/// The fundamental longitudinal mode of a free bar, periodic along its
/// axis: the velocity projection on sin(2πx/L) crosses zero a quarter
/// period after the start, so c = L / (4 t_quarter).
fn free_bar_speed(lattice: Lattice, jitter: f64, nu: f64, width: f64, aspect: f64) -> f64 {
    let len = aspect * width;
    let spec = specimen(
        lattice,
        jitter,
        DVec3::new(len, width, width),
        [true, false, false],
    );
    let mut s = sim(&spec, nu, 0.25);
    let len = s.cell.h.col(0).x;
    let k = 2.0 * std::f64::consts::PI / len;
    for e in 0..s.elements.len() {
        s.elements.vel[e].x = 0.05 * (k * s.elements.pos[e].x).sin();
    }
    let proj = |s: &Simulation| -> f64 {
        (0..s.elements.len())
            .map(|e| s.elements.mass[e] * s.elements.vel[e].x * (k * s.elements.pos0[e].x).sin())
            .sum()
    };
    let a0 = proj(&s);
    let mut prev = (0.0, a0);
    loop {
        s.step();
        let a = proj(&s);
        if a <= 0.0 {
            let t = prev.0 + (prev.1 / (prev.1 - a)) * (s.time - prev.0);
            return len / (4.0 * t);
        }
        prev = (s.time, a);
    }
}

/// The fundamental mode of a free bar 12 elements across. Before the
/// surface correction of the carved geometry (docs/model.md, "Free
/// surfaces") the {100} faces of fcc bars were soft (bar speed low by about
/// 0.4 d/W: 5% at W = 10 d), and this test needed fcc bars 28 elements
/// across. The aspect ratio keeps the Rayleigh–Love dispersion of the mode
/// below 0.3%.
#[test]
fn t4_bar_wave_in_a_thin_free_bar() {
    for (lat, jit) in PACKINGS {
        let nu = 0.25;
        let (width, aspect) = (12.0, 12.0);
        let c = free_bar_speed(lat, jit, nu, width * D, aspect);
        let want = material(nu).bar_wave_speed();
        assert!(
            rel(c, want) < 0.02,
            "{lat:?} jitter {jit}: {c} vs {want} m/s"
        );
    }
}

fn excited_free_box(lattice: Lattice, jitter: f64, seed: u64) -> Simulation {
    let spec = specimen(lattice, jitter, DVec3::splat(6.0 * D), [false; 3]);
    let mut s = sim(&spec, 0.2, 0.1);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // Random velocities of ~0.2 m/s give strains of ~5e-5.
    for k in 0..s.elements.len() {
        s.elements.vel[k] = DVec3::new(
            rng.gen_range(-0.2..0.2),
            rng.gen_range(-0.2..0.2),
            rng.gen_range(-0.2..0.2),
        );
    }
    s
}

#[test]
fn t6_energy_is_conserved_without_damping() {
    for (lat, jit) in PACKINGS {
        let mut s = excited_free_box(lat, jit, 3);
        let mut t = Vec::new();
        let mut e = Vec::new();
        let e0 = s.kinetic_energy() + s.elastic_energy();
        for step in 0..10_000 {
            s.step();
            if step % 10 == 0 {
                t.push(s.time);
                e.push(s.kinetic_energy() + s.elastic_energy());
            }
        }
        let drift = energy_drift(&t, &e, e0);
        assert!(
            drift.abs() < 1e-3,
            "{lat:?} jitter {jit}: energy drift {drift:e} over 1e4 steps"
        );
        // The kinetic energy must really have been exchanged with the pairs.
        assert!(s.elastic_energy() > 0.1 * e0);
    }
}

#[test]
fn momentum_of_a_free_specimen_is_conserved() {
    for (lat, jit) in PACKINGS {
        let mut s = excited_free_box(lat, jit, 5);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for w in s.elements.omega.iter_mut() {
            *w = DVec3::new(
                rng.gen_range(-300.0..300.0),
                rng.gen_range(-300.0..300.0),
                0.0,
            );
        }
        let (p0, l0) = (s.momentum(), s.angular_momentum());
        let p_scale: f64 = (0..s.elements.len())
            .map(|k| s.elements.mass[k] * s.elements.vel[k].length())
            .sum();
        let l_scale: f64 = (0..s.elements.len())
            .map(|k| {
                s.elements.mass[k] * s.elements.pos[k].length() * s.elements.vel[k].length()
                    + s.elements.inertia[k] * s.elements.omega[k].length()
            })
            .sum();
        for _ in 0..3000 {
            s.step();
        }
        let dp = (s.momentum() - p0).length() / p_scale;
        let dl = (s.angular_momentum() - l0).length() / l_scale;
        assert!(dp < 1e-12, "{lat:?}: linear momentum changed by {dp:e}");
        assert!(dl < 1e-10, "{lat:?}: angular momentum changed by {dl:e}");
    }
}

#[test]
fn results_are_bit_identical_for_any_thread_count() {
    // The state after 200 steps, and its kinetic and elastic energies
    // measured on the same threads.
    let run = |threads: usize| -> (Simulation, [f64; 2]) {
        pool(threads).install(|| {
            // Large enough that the parallel passes really split.
            let spec = specimen(
                Lattice::Fcc,
                0.05,
                DVec3::new(20.0 * D, 12.0 * D, 12.0 * D),
                [false; 3],
            );
            let mut s = sim(&spec, 0.3, 0.15);
            random_velocities(&mut s, 1, 1.0);
            for _ in 0..200 {
                s.step();
            }
            let energies = [s.kinetic_energy(), s.elastic_energy()];
            (s, energies)
        })
    };
    let ((a, ea), (b, eb)) = (run(1), run(2));
    assert!(a.pairs.len() > 2 * 4096, "{}", a.pairs.len());
    assert_eq!(ea.map(f64::to_bits), eb.map(f64::to_bits));
    assert!(a.elements.len() > 2 * 1024, "{}", a.elements.len());
    let bits = |s: &Simulation| -> Vec<u64> {
        let e = &s.elements;
        (0..e.len())
            .flat_map(|k| {
                [
                    e.pos[k].x,
                    e.pos[k].y,
                    e.pos[k].z,
                    e.vel[k].x,
                    e.omega[k].y,
                    e.stress[k].0[5],
                ]
            })
            .chain(s.pairs.sigma_i.iter().copied())
            .map(f64::to_bits)
            .collect()
    };
    assert_eq!(bits(&a), bits(&b));
}

#[test]
fn a_simulation_taking_the_bonds_is_the_one_borrowing_them() {
    let spec = specimen(
        Lattice::Fcc,
        0.05,
        DVec3::new(8.0 * D, 6.0 * D, 6.0 * D),
        [false; 3],
    );
    let n = spec.positions.len();
    let mut taken = spec.clone();
    let mut a = Simulation::new(&spec, vec![material(0.25)], vec![0; n], 0.15).unwrap();
    let mut b =
        Simulation::from_specimen(&mut taken, vec![material(0.25)], vec![0; n], 0.15).unwrap();
    assert!(taken.bonds.is_empty() && !spec.bonds.is_empty());
    assert_eq!(taken.positions, spec.positions);
    assert_eq!(b.pairs.len(), spec.bonds.len());
    for s in [&mut a, &mut b] {
        for (k, v) in s.elements.vel.iter_mut().enumerate() {
            *v = DVec3::new((k as f64).sin(), (k as f64).cos(), 0.5) * 0.1;
        }
        for _ in 0..20 {
            s.step();
        }
    }
    let bits = |s: &Simulation| -> Vec<u64> {
        (s.elements.pos.iter().flat_map(|p| p.to_array()))
            .chain(s.pairs.area.iter().copied())
            .chain(s.pairs.sigma_i.iter().copied())
            .map(f64::to_bits)
            .collect()
    };
    assert_eq!(bits(&a), bits(&b));
}

/// The health check finds the first element at fault in index order,
/// whichever of its blocks of elements that lies in and whatever else is
/// at fault after it: a non-finite position, velocity or stress, or a
/// speed above half the P-wave speed (and not at it).
#[test]
fn the_health_check_reports_the_first_element_at_fault() {
    let mut s = periodic_cell(Lattice::SimpleCubic, 0.0, 10.0, 0.25);
    let n = s.elements.len();
    assert_eq!(n, 1000);
    assert!(s.fault().is_none());
    let limit = 0.5 * s.materials[0].p_wave_speed();
    // At the limit is not above it.
    s.elements.vel[3] = DVec3::new(0.0, limit, 0.0);
    assert!(s.fault().is_none());
    let fault = |s: &Simulation| {
        let f = s.fault().expect("a fault");
        assert_eq!(f.limit, limit);
        (f.element, f.quantity, f.value)
    };
    s.elements.vel[n - 1] = DVec3::new(0.0, 0.0, -2.0 * limit);
    assert_eq!(fault(&s), (n - 1, "velocity", 2.0 * limit));
    s.elements.vel[700] = DVec3::new(f64::NAN, 0.0, 0.0);
    let (k, what, v) = fault(&s);
    assert_eq!((k, what), (700, "velocity"));
    assert!(v.is_nan());
    s.elements.stress[300].0[4] = f64::INFINITY;
    let (k, what, v) = fault(&s);
    assert_eq!((k, what), (300, "stress"));
    assert!(v.is_nan());
    s.elements.pos[257].y = f64::NEG_INFINITY;
    let (k, what, v) = fault(&s);
    assert_eq!((k, what, v), (257, "position", f64::INFINITY));
    s.elements.vel[256] = DVec3::new(1.5 * limit, 0.0, 0.0);
    assert_eq!(fault(&s), (256, "velocity", 1.5 * limit));
}
