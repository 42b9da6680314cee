//! The step allocates nothing on the heap once its scratch has its room,
//! except where the pair set changes: a step in which no pair nucleates or
//! ends breaking and no contact search runs makes no allocation, in the
//! bench's five cases and three runs more (a yielding box, the UCS and the
//! table-law examples; performance issue: "no allocation inside the
//! step"). The allocations are counted by this test binary's global
//! allocator, on every thread; the binary holds this one test, so that no
//! other test allocates meanwhile.

#[path = "../benches/common/mod.rs"]
mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// The system allocator, counting its allocations while `COUNTING`.
struct Counting;
static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// What tells a step that changed the pair set: the pairs broken and
/// breaking, the contacts, the pairs and the searches run.
fn pair_set(sim: &mca_core::Simulation) -> [u64; 5] {
    [
        sim.broken_pairs,
        sim.breaking,
        sim.contacts,
        sim.pairs.len() as u64,
        sim.timers().searches,
    ]
}

/// The steps of the case (after the first in the pool) that changed no
/// pair, and those that did; panics at a step that changed none and
/// allocated.
fn quiet_steps(
    pool: &rayon::ThreadPool,
    case: &str,
    sim: &mut mca_core::Simulation,
) -> (usize, usize) {
    let (mut quiet, mut changed) = (0, 0);
    // Every thread's kernel lanes first: a thread that took no chunk in
    // the first step would take them at its first chunk, at any step.
    pool.broadcast(|_| mca_core::kernels::prepare_thread());
    pool.install(|| {
        // A step in the pool first: the pool's threads and the scratch of a
        // parallel step take their room.
        sim.step();
        for _ in 0..30 {
            let before = pair_set(sim);
            ALLOCATIONS.store(0, Ordering::Relaxed);
            COUNTING.store(true, Ordering::Relaxed);
            sim.step();
            COUNTING.store(false, Ordering::Relaxed);
            let made = ALLOCATIONS.load(Ordering::Relaxed);
            if pair_set(sim) == before {
                quiet += 1;
                assert_eq!(
                    made, 0,
                    "{case}: step {} changed no pair and allocated {made} times",
                    sim.steps
                );
            } else {
                changed += 1;
                println!(
                    "{case}: step {} changed the pairs and allocated {made} times",
                    sim.steps
                );
            }
        }
    });
    println!(
        "{case}: {quiet} steps changed no pair and allocated nothing, {changed} changed the pairs"
    );
    (quiet, changed)
}

#[test]
fn a_step_that_changes_no_pair_allocates_nothing() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    for &(case, file, amplitude, warm, plate) in &common::CASES {
        let mut sim = common::build(file, 3e3, amplitude, warm, plate);
        let (quiet, _) = quiet_steps(&pool, case, &mut sim);
        // The elastic law, the plate and the kinetic law before most of
        // its pairs nucleate have steps that change no pair; the others
        // break bonds in every step.
        if ["elastic", "plate", "kinetic"].contains(&case) {
            assert!(quiet >= 5, "{case}: {quiet} steps changed no pair");
        }
    }
    // Case (b) with bonds too strong to break: its elements yield, and no
    // pair changes.
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("benches/scenarios/plastic-fracture.toml"),
    )
    .unwrap();
    let text = (text.replace("\"10 MPa\"", "\"10 GPa\"")).replace("\"1 MPa\"", "\"1 GPa\"");
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("plastic.toml");
    std::fs::write(&file, text).unwrap();
    // (An absolute path replaces the bench's scenario folder.)
    let mut sim = common::build(file.to_str().unwrap(), 3e3, 0.5, common::WARM, false);
    let plastic = sim.energy.plastic;
    let (quiet, changed) = quiet_steps(&pool, "plastic only", &mut sim);
    assert_eq!((quiet, changed), (30, 0));
    assert!(
        sim.energy.plastic > plastic,
        "no element yielded: {} J",
        sim.energy.plastic - plastic
    );
    // Laboratory tests from the start of their loading (no bond breaks
    // yet): the platens' drivers, their reactions and work; and a table
    // law of the incubation time, whose pairs hold a ring per level.
    let example = |name: &str| {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../examples")
            .join(name);
        mca_io::build::build_file_with(&path, Default::default())
            .unwrap_or_else(|e| panic!("{e}"))
            .plan
            .sim
    };
    let mut sim = example("sandstone-ucs.toml");
    assert!(!sim.drivers.is_empty());
    let (quiet, changed) = quiet_steps(&pool, "sandstone-ucs", &mut sim);
    assert_eq!((quiet, changed), (30, 0));
    assert!(sim.energy.external != 0.0, "the platens did no work");
    let mut sim = example("sandstone-table-law.toml");
    assert!(
        sim.pairs.window_levels > 1,
        "{} levels",
        sim.pairs.window_levels
    );
    let (quiet, changed) = quiet_steps(&pool, "sandstone-table-law", &mut sim);
    assert_eq!((quiet, changed), (30, 0));
}
