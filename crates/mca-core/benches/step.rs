//! Element-steps per second on a 100 000-element fcc box: the elastic law
//! with 1 and 2 threads, and the plastic-fracturing law on one thread.
//! Run with `cargo bench -p mca-core`.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use glam::DVec3;
use mca_core::{Lattice, Material, Shape, Simulation, Specimen, SpecimenSpec};

/// A bonded fcc box of about `n` elements with a small random velocity field.
pub fn fcc_box(n: usize) -> Simulation {
    let d = 1e-3;
    // fcc holds √2 elements per d³.
    let side = (n as f64 / 2f64.sqrt()).cbrt() * d;
    let spec = Specimen::build(&SpecimenSpec {
        lattice: Lattice::Fcc,
        element_size: d,
        shape: Shape::Box {
            size: DVec3::splat(side),
        },
        jitter: 0.0,
        seed: 1,
        periodic: [false; 3],
    })
    .unwrap();
    let mat = Material {
        name: "concrete".into(),
        density: 2400.0,
        youngs_modulus: 30e9,
        poisson_ratio: 0.2,
        plasticity: None,
        fracture: None,
        friction: 0.0,
        kinetics: None,
    };
    let n = spec.positions.len();
    let mut sim = Simulation::new(&spec, vec![mat], vec![0; n], 0.15).unwrap();
    for (k, v) in sim.elements.vel.iter_mut().enumerate() {
        *v = DVec3::new((k as f64 * 0.37).sin(), (k as f64 * 0.91).cos(), 0.0) * 0.1;
    }
    sim
}

fn elastic(c: &mut Criterion) {
    let mut group = c.benchmark_group("elastic_fcc_100k");
    group.sample_size(10);
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let mut sim = fcc_box(100_000);
        group.throughput(Throughput::Elements(sim.elements.len() as u64));
        group.bench_function(format!("threads_{threads}"), |b| {
            b.iter(|| pool.install(|| sim.step()))
        });
    }
    group.finish();
}

/// The same box with Nikolaevsky plasticity and Drucker–Prager fracture
/// switched on, strengths set so that neither acts (the cost of the checks),
/// and so that both act under the random velocity field (the cost of the
/// corrections, breaks and contacts).
fn inelastic(c: &mut Criterion) {
    use mca_core::fracture::DruckerPrager;
    use mca_core::plasticity::{Hardening, Nikolaevsky};
    let mut group = c.benchmark_group("plastic_fracture_fcc_100k");
    group.sample_size(10);
    for (label, scale, kinetic) in [
        ("models_idle", 1e6, false),
        ("models_active", 1e-3, false),
        ("kinetic_idle", 1e6, true),
    ] {
        let mut sim = fcc_box(100_000);
        sim.materials[0].plasticity = Some(Nikolaevsky {
            yield_stress: 20e6 * scale,
            alpha: 0.3,
            dilatancy: 0.1,
            hardening: Hardening::Linear { modulus: 0.0 },
        });
        sim.materials[0].fracture = Some(DruckerPrager {
            compressive_strength: 60e6 * scale,
            tensile_strength: 6e6 * scale,
            weibull_modulus: None,
            seed: 1,
        });
        sim.materials[0].friction = 0.5;
        if kinetic {
            use mca_core::kinetics::{Kinetics, TimeLaw};
            sim.materials[0].kinetics = Some(Kinetics {
                relaxation_time: TimeLaw::Constant(2e-6),
                incubation_time: TimeLaw::Constant(20e-6),
                breaking_time: TimeLaw::Constant(0.5e-6),
            });
            let np = sim.pairs.len();
            sim.pairs.window = vec![Default::default(); np];
            sim.pairs.chi_prev = vec![0.0; np];
            sim.pairs.eq_prev = vec![0.0; np];
        }
        sim.contact_detection = true;
        sim.refresh();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        group.throughput(Throughput::Elements(sim.elements.len() as u64));
        group.bench_function(format!("{label}_threads_1"), |b| {
            b.iter(|| pool.install(|| sim.step()))
        });
    }
    group.finish();
}

/// A 100 000-element hexagonal plate in plane strain with the full law
/// (plasticity, fracture, contacts, kinetic times), idle.
fn plane(c: &mut Criterion) {
    use mca_core::fracture::DruckerPrager;
    use mca_core::kinetics::{Kinetics, TimeLaw};
    use mca_core::plasticity::{Hardening, Nikolaevsky};
    let d = 1e-3;
    // Hexagonal: 2/√3 elements per d².
    let side = (100_000f64 * 3f64.sqrt() / 2.0).sqrt() * d;
    let spec = Specimen::build(&SpecimenSpec {
        lattice: Lattice::Hexagonal,
        element_size: d,
        shape: Shape::Box {
            size: DVec3::new(side, side, d),
        },
        jitter: 0.0,
        seed: 1,
        periodic: [false; 3],
    })
    .unwrap();
    let mut mat = fcc_box(10).materials[0].clone();
    mat.plasticity = Some(Nikolaevsky {
        yield_stress: 20e12,
        alpha: 0.3,
        dilatancy: 0.1,
        hardening: Hardening::Linear { modulus: 0.0 },
    });
    mat.fracture = Some(DruckerPrager {
        compressive_strength: 60e12,
        tensile_strength: 6e12,
        weibull_modulus: None,
        seed: 1,
    });
    mat.kinetics = Some(Kinetics {
        relaxation_time: TimeLaw::Constant(2e-6),
        incubation_time: TimeLaw::Constant(20e-6),
        breaking_time: TimeLaw::Constant(0.5e-6),
    });
    let n = spec.positions.len();
    let mut sim = Simulation::new(&spec, vec![mat], vec![0; n], 0.15).unwrap();
    for (k, v) in sim.elements.vel.iter_mut().enumerate() {
        *v = DVec3::new((k as f64 * 0.37).sin(), (k as f64 * 0.91).cos(), 0.0) * 0.1;
    }
    let mut group = c.benchmark_group("plane_strain_hex_100k");
    group.sample_size(10);
    group.throughput(Throughput::Elements(n as u64));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    group.bench_function("full_law_threads_1", |b| {
        b.iter(|| pool.install(|| sim.step()))
    });
    group.finish();
}

criterion_group!(benches, elastic, inelastic, plane);
criterion_main!(benches);
