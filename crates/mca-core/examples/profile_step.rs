//! Run the 100 000-element elastic benchmark case for a number of steps and
//! print the stage timers (for profiling:
//! `cargo run --release --example profile_step -- STEPS ELEMENTS [elastic|kinetic]`).
use glam::DVec3;
use mca_core::{Lattice, Material, Shape, Simulation, Specimen, SpecimenSpec};

fn main() {
    let steps: usize = std::env::args()
        .nth(1)
        .map(|a| a.parse().unwrap())
        .unwrap_or(50);
    let d = 1e-3;
    let nel: f64 = std::env::args()
        .nth(2)
        .map(|a| a.parse().unwrap())
        .unwrap_or(100_000.0);
    let side = (nel / 2f64.sqrt()).cbrt() * d;
    let mut spec = Specimen::build(&SpecimenSpec {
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
        name: "c".into(),
        density: 2400.0,
        youngs_modulus: 30e9,
        poisson_ratio: 0.2,
        plasticity: None,
        fracture: None,
        friction: 0.0,
        kinetics: None,
    };
    let n = spec.positions.len();
    let mut sim = Simulation::from_specimen(&mut spec, vec![mat], vec![0; n], 0.15).unwrap();
    for (k, v) in sim.elements.vel.iter_mut().enumerate() {
        *v = DVec3::new((k as f64 * 0.37).sin(), (k as f64 * 0.91).cos(), 0.0) * 0.1;
    }
    if std::env::args().nth(3).as_deref() == Some("kinetic") {
        use mca_core::fracture::DruckerPrager;
        use mca_core::kinetics::{Kinetics, TimeLaw};
        use mca_core::plasticity::{Hardening, Nikolaevsky};
        let m = &mut sim.materials[0];
        m.plasticity = Some(Nikolaevsky {
            yield_stress: 20e12,
            alpha: 0.3,
            dilatancy: 0.1,
            hardening: Hardening::Linear { modulus: 0.0 },
        });
        m.fracture = Some(DruckerPrager {
            compressive_strength: 60e12,
            tensile_strength: 6e12,
            weibull_modulus: None,
            seed: 1,
        });
        m.friction = 0.5;
        m.kinetics = Some(Kinetics {
            relaxation_time: TimeLaw::Constant(2e-6),
            incubation_time: TimeLaw::Constant(20e-6),
            breaking_time: TimeLaw::Constant(0.5e-6),
        });
        let np = sim.pairs.len();
        sim.pairs.window = mca_core::kinetics::incubation::Windows::zeroed(np);
        sim.pairs.chi_prev = vec![0.0; np];
        sim.pairs.eq_prev = vec![0.0; np];
        sim.contact_detection = true;
        sim.refresh();
    }
    let memory = |when: &str| {
        let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
        let kib = |key: &str| -> f64 {
            status
                .lines()
                .find(|l| l.starts_with(key))
                .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
                .unwrap_or(f64::NAN)
        };
        println!(
            "{when}: resident {:.0} B/element, peak {:.0} B/element",
            kib("VmRSS:") * 1024.0 / n as f64,
            kib("VmHWM:") * 1024.0 / n as f64
        );
    };
    drop(spec);
    sim.step();
    memory("after set-up and one step");
    let pool = rayon::ThreadPoolBuilder::new()
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    let el = sim.timed_steps(&pool, steps);
    println!(
        "{} elements, {:.3} M element-steps/s",
        n,
        (n * steps) as f64 / el / 1e6
    );
    print!("{}", sim.timers().per_element_step((n * steps) as f64));
}
