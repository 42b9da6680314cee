//! Run one of the bench's stored scenarios (`benches/scenarios/`) from the
//! bench's start, after its warm-up, for a number of steps, and print the
//! element-steps per second and the time of each stage of the step: for
//! `perf record`, and for `valgrind --tool=callgrind`, whose instruction
//! counts do not depend on the load of a shared machine (run it for two
//! step counts and take the difference, which leaves the set-up out):
//!
//! `cargo run --release -p mca-io --example profile_case -- kinetic 1e5 40`
//!
//! (case, about how many elements, steps; `RAYON_NUM_THREADS` sets the
//! threads).

#[path = "../benches/common/mod.rs"]
mod common;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: profile_case CASE ELEMENTS STEPS (CASE: elastic, plastic-fracture, kinetic, fragmenting or plate)";
    let [case, size, steps] = &args[..] else {
        eprintln!("{usage}");
        std::process::exit(2);
    };
    let Some(&(_, file, amplitude, warm, plate)) = common::CASES.iter().find(|c| c.0 == case)
    else {
        eprintln!("case: unknown \"{case}\"; {usage}");
        std::process::exit(2);
    };
    let (Ok(size), Ok(steps)) = (size.parse::<f64>(), steps.parse::<usize>()) else {
        eprintln!("ELEMENTS and STEPS: numbers such as 1e5 and 40; {usage}");
        std::process::exit(2);
    };
    let mut sim = common::build(file, size, amplitude, warm, plate);
    let n = sim.elements.len();
    let pool = rayon::ThreadPoolBuilder::new()
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    let wall = sim.timed_steps(&pool, steps);
    println!(
        "{case}: {n} elements, {steps} steps, {:.3} M element-steps/s",
        (n * steps) as f64 / wall / 1e6
    );
    print!("{}", sim.timers().per_element_step((n * steps) as f64));
}
