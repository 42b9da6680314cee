//! The stored benchmark scenarios (`benches/scenarios/`) and how a case is
//! set up from one: shared by the bench (`benches/cases.rs`) and the
//! profiling example (`examples/profile_case.rs`), so that both run the
//! same state.

use glam::DVec3;
use mca_core::Simulation;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// Case, scenario file, amplitude of the random velocity field [m/s],
/// simulated time run before timing [s] (at least one step), and whether it
/// is a 2D plate.
pub const CASES: [(&str, &str, f64, f64, bool); 5] = [
    ("elastic", "elastic.toml", 0.5, 0.0, false),
    (
        "plastic-fracture",
        "plastic-fracture.toml",
        0.5,
        WARM,
        false,
    ),
    ("kinetic", "kinetic.toml", 0.5, WARM, false),
    ("fragmenting", "fragmenting.toml", 2.0, WARM, false),
    ("plate", "plate.toml", 0.5, WARM, true),
];

/// The warm-up of the inelastic cases [s]: twice the time of bond breaking
/// of (c) and (d), so that the fragmenting specimen's bonds have become
/// contacts; (c)'s incubation time, 10 µs, is not reached.
pub const WARM: f64 = 4e-6;

/// The scenario of a case at about `n` elements, with the velocity field
/// (in the plane for a plate).
pub fn build(file: &str, n: f64, amplitude: f64, warm: f64, plate: bool) -> Simulation {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("benches/scenarios")
        .join(file);
    // An fcc box holds √2 elements per d³; a hexagonal plate 2/√3 per d².
    let across = if plate {
        (n * 3f64.sqrt() / 2.0).sqrt().round()
    } else {
        (n / 2f64.sqrt()).cbrt().round()
    };
    let options = mca_io::build::Options {
        resolution: Some(across),
        allow_large_memory: true,
        ..Default::default()
    };
    let mut sim = mca_io::build::build_file_with(&path, options)
        .unwrap_or_else(|e| panic!("{e}"))
        .plan
        .sim;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for v in sim.elements.vel.iter_mut() {
        *v = amplitude
            * DVec3::new(
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            );
        if plate {
            v.z = 0.0;
        }
    }
    sim.step();
    while sim.time < warm {
        sim.step();
    }
    sim.reset_timers();
    sim
}
