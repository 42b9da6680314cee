//! Element-steps per second of the five stored benchmark scenarios
//! (`benches/scenarios/`): (a) the elastic law, (b) plasticity and fracture,
//! (c) the full kinetic law, (d) a fragmenting specimen with many contacts,
//! each as an fcc box, and (e) case (c) on a 2D plane-strain plate of a
//! hexagonal packing; each of about 10⁴, 10⁵ and 10⁶ elements, on 1 and 2
//! threads. A case starts after a warm-up of 4 µs of simulated time (one
//! step for (a)), so that elements yield, bonds break or the specimen has
//! fragmented, at every size alike: the kinetic times are times, so a step
//! count would reach less far in a finer box. The steps timed are the first
//! 20 from the start, over and over from a copy of it: every size and
//! thread count times the same stretch of the run, however many steps the
//! measurement takes. The steps are lean ones, as a run takes between
//! its history rows and frames (`Simulation::step_lean`: only (a) leaves
//! anything out, the element stresses). After each case the time of each
//! stage of the step is printed per element-step.
//!
//! `cargo bench -p mca-io --bench cases`; `MCA_BENCH_SIZES=1e4,1e5` picks
//! the sizes and `MCA_BENCH_CASES=elastic,kinetic` the cases.

use criterion::{criterion_group, criterion_main, Criterion, SamplingMode, Throughput};
mod common;
use common::{build, CASES};
use mca_core::state::PairState;
use mca_core::Simulation;

/// Steps after the start that a measurement times, then starts over.
const WINDOW: u64 = 20;

/// Add the stage times of `sim` since its start to `total`.
fn add(total: &mut [std::time::Duration], sim: &Simulation) {
    for (t, d) in total.iter_mut().zip(sim.timers().total) {
        *t += d;
    }
}

fn list(var: &str, default: &str) -> Vec<String> {
    std::env::var(var)
        .unwrap_or_else(|_| default.into())
        .split(',')
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .collect()
}

fn cases(c: &mut Criterion) {
    let sizes: Vec<f64> = list("MCA_BENCH_SIZES", "1e4,1e5,1e6")
        .iter()
        .map(|s| s.parse().expect("MCA_BENCH_SIZES: numbers such as 1e5"))
        .collect();
    let wanted = list(
        "MCA_BENCH_CASES",
        "elastic,plastic-fracture,kinetic,fragmenting,plate",
    );
    for (name, file, amplitude, warm, plate) in CASES {
        if !wanted.iter().any(|w| w == name) {
            continue;
        }
        for &n in &sizes {
            let start = build(file, n, amplitude, warm, plate);
            let elements = start.elements.len();
            let contacts = start
                .pairs
                .state
                .iter()
                .filter(|s| **s == PairState::Contact)
                .count();
            let mut group = c.benchmark_group(format!("{name}_{n:.0e}"));
            group.sample_size(10);
            // As many iterations in each sample: a step of 10⁶ elements
            // takes about a second.
            group.sampling_mode(SamplingMode::Flat);
            group.throughput(Throughput::Elements(elements as u64));
            for threads in [1usize, 2] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                // The steps timed are the first `WINDOW` after the start,
                // over and over (from a copy of the start, made outside the
                // timing), so that every size and thread count is measured
                // in the same physical state.
                let mut stages = [std::time::Duration::ZERO; mca_core::step::STAGE_NAMES.len()];
                let mut steps = 0u64;
                group.bench_function(format!("threads_{threads}"), |b| {
                    b.iter_custom(|iters| {
                        let mut timed = std::time::Duration::ZERO;
                        let mut sim = start.clone();
                        for k in 0..iters {
                            if k > 0 && k % WINDOW == 0 {
                                add(&mut stages, &sim);
                                sim = start.clone();
                            }
                            let t0 = std::time::Instant::now();
                            pool.install(|| sim.step_lean());
                            timed += t0.elapsed();
                        }
                        add(&mut stages, &sim);
                        steps += iters;
                        timed
                    })
                });
                let per = |d: std::time::Duration| {
                    d.as_secs_f64() / (steps.max(1) as f64 * elements as f64) * 1e9
                };
                let stages: Vec<String> = mca_core::step::STAGE_NAMES
                    .iter()
                    .zip(stages)
                    .filter(|(_, d)| per(*d) >= 0.5)
                    .map(|(s, d)| format!("{s} {:.0}", per(d)))
                    .collect();
                eprintln!(
                    "{name} {elements} elements, {} pairs ({} contacts), {threads} threads, ns per element-step: {}",
                    start.pairs.len(),
                    contacts,
                    stages.join(", ")
                );
            }
            group.finish();
        }
    }
}

criterion_group!(benches, cases);
criterion_main!(benches);
