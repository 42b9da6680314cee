//! The vectorized kernels of the step give the same bits in their AVX-512,
//! AVX2 and baseline versions, on any number of threads, with every part of the law
//! acting: two materials, plasticity, fracture with scatter, incubation,
//! breaking pairs and contacts; and without plasticity, whose pairs store
//! one value for both sides; and the lean steps of an elastic specimen.
//! (One test in its own binary: it switches the kernels' version for the
//! whole process.)

mod common;
use common::*;
use glam::DVec3;
use mca_core::fracture::DruckerPrager;
use mca_core::kernels::Simd;
use mca_core::kinetics::{Kinetics, TimeLaw};
use mca_core::plasticity::{Hardening, Nikolaevsky};
use mca_core::state::PairState;
use mca_core::{Lattice, Simulation};

/// The jittered fcc box of both runs, 16 × 10 × 10 elements.
fn jittered_box() -> mca_core::Specimen {
    let size = DVec3::new(16.0 * D, 10.0 * D, 10.0 * D);
    specimen(Lattice::Fcc, 0.05, size, [false; 3])
}

/// The state after 300 steps, and the most pairs breaking at once (the
/// soft material plastic if `plastic`).
fn run(threads: usize, limit: Simd, plastic: bool) -> (Simulation, usize) {
    mca_core::kernels::limit_simd(limit);
    assert!(mca_core::kernels::simd_level() <= limit);
    pool(threads).install(|| {
        let spec = jittered_box();
        let mut soft = material(0.25);
        soft.plasticity = plastic.then_some(Nikolaevsky {
            yield_stress: 15e6,
            alpha: 0.2,
            dilatancy: 0.1,
            hardening: Hardening::Linear { modulus: 0.0 },
        });
        soft.fracture = Some(DruckerPrager {
            compressive_strength: 40e6,
            tensile_strength: 4e6,
            weibull_modulus: Some(6.0),
            seed: 3,
        });
        soft.friction = 0.4;
        soft.kinetics = Some(Kinetics {
            relaxation_time: TimeLaw::Constant(0.3e-6),
            incubation_time: TimeLaw::Constant(0.5e-6),
            breaking_time: TimeLaw::Constant(0.2e-6),
        });
        let mut stiff = soft.clone();
        stiff.name = "stiff".into();
        stiff.youngs_modulus = 70e9;
        let n = spec.positions.len();
        let which = (0..n)
            .map(|k| u16::from(spec.positions[k].x > 8.0 * D))
            .collect();
        let mut s = Simulation::new(&spec, vec![soft, stiff], which, 0.15).unwrap();
        s.contact_detection = true;
        s.refresh();
        random_velocities(&mut s, 5, 4.0);
        let mut breaking = 0;
        for _ in 0..300 {
            s.step();
            let now = s
                .pairs
                .state
                .iter()
                .filter(|&&st| st == PairState::Breaking);
            breaking = breaking.max(now.count());
        }
        (s, breaking)
    })
}

/// An elastic box after 200 steps, lean ones if `lean` (with the stresses
/// updated at the end).
fn elastic_run(threads: usize, limit: Simd, lean: bool) -> Simulation {
    mca_core::kernels::limit_simd(limit);
    pool(threads).install(|| {
        let spec = jittered_box();
        let mut s = sim(&spec, 0.25, 0.15);
        random_velocities(&mut s, 6, 1.0);
        for _ in 0..200 {
            if lean {
                s.step_lean();
            } else {
                s.step();
            }
        }
        assert_eq!(s.stress_current(), !lean);
        s.update_stress();
        s
    })
}

fn bits(s: &Simulation) -> Vec<u64> {
    let (e, p) = (&s.elements, &s.pairs);
    let v3 = |v: &DVec3| [v.x, v.y, v.z];
    e.pos
        .iter()
        .chain(&e.vel)
        .chain(&e.omega)
        .flat_map(v3)
        .chain(e.stress.iter().flat_map(|t| t.0))
        .chain(e.plastic_strain.iter().copied())
        .chain(e.overstress.iter().copied())
        .chain(p.sigma_i.iter().copied())
        .chain(p.sigma_j.iter().copied())
        .chain(p.tau_i.iter().chain(&p.tau_j).flat_map(v3))
        .chain(p.window.iter().flat_map(|w| w.slots).map(f64::from))
        .chain(p.chi_prev.iter().map(|&c| f64::from(c)))
        .chain([
            s.energy.plastic,
            s.energy.fracture,
            s.energy.friction,
            s.elastic_energy(),
        ])
        .map(f64::to_bits)
        .collect()
}

#[test]
fn avx512_avx2_and_baseline_kernels_give_the_same_bits_on_any_thread_count() {
    for plastic in [true, false] {
        let (a, breaking) = run(1, Simd::Avx512, plastic);
        let (b, _) = run(2, Simd::Avx2, plastic);
        let (c, _) = run(2, Simd::Baseline, plastic);
        mca_core::kernels::limit_simd(Simd::Avx512);
        // Every branch of the law acted.
        assert_eq!(
            a.elements.plastic_strain.iter().any(|&ep| ep > 0.0),
            plastic
        );
        assert_eq!(a.pairs.two_sided(), plastic);
        assert!(a.broken_pairs > 50, "{} bonds broke", a.broken_pairs);
        assert!(breaking > 0 && a.pairs.state.contains(&PairState::Contact));
        assert!(a.energy.friction > 0.0);
        assert_eq!(a.energy.plastic > 0.0, plastic);
        assert_eq!(a.pairs.len(), b.pairs.len());
        for other in [&b, &c] {
            assert_eq!(a.events, other.events);
            assert_eq!(bits(&a), bits(other));
        }
    }
    // Lean steps, in each version, against full ones.
    let full = elastic_run(1, Simd::Avx512, false);
    for (threads, limit) in [(1, Simd::Avx512), (2, Simd::Avx2), (2, Simd::Baseline)] {
        let lean = elastic_run(threads, limit, true);
        assert_eq!(bits(&full), bits(&lean), "{limit:?} on {threads} threads");
    }
    mca_core::kernels::limit_simd(Simd::Avx512);
    assert!(full.elements.stress.iter().any(|t| t.von_mises() > 1e5));
}
