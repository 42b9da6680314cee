//! The time step.
//!
//! [`Simulation::step`] advances the state by Δt with velocity Verlet (F18),
//! in this fixed order of stages:
//!
//! 1. **kick + loading**: half-step velocities, then the drivers' prescribed
//!    velocities at t + Δt/2;
//! 2. **drift**: positions (with the imposed homogeneous flow of a periodic
//!    cell) and the cell box;
//! 3. **pair kinematics and shear**: centre distance increment Δr (F4),
//!    objective rotation of the stored tangential stresses (F7), contact-point
//!    slip with the rotation terms (F5, F6), and the tangential split (F12);
//! 4. **volumetric predictor**: each element's kinematic volumetric strain
//!    increment and Δσ_mean ≈ K Δθ (F13b);
//! 5. **normal predictor**: the normal split (F11) with that increment;
//! 6. **mean corrector**: the Love mean of the trial stresses gives the
//!    corrected Δσ_mean (F13c);
//! 7. **normal corrector**: the normal split redone, and the contact law;
//! 8. **element stresses, forces and torques**: Love average (F14), pair
//!    forces (F15) and torques (F16) gathered through the incidence lists,
//!    with the tractions σ n + τ worked out from the pair stresses;
//!    σ_zz of plane strain;
//! 9. **kick + loading**: full-step velocities and the drivers at t + Δt.
//!
//! Every pair is updated once per stage in a parallel pass over pairs; every
//! element then gathers its pairs' values in a fixed order through a CSR
//! incidence list, so results are bit-identical for any number of threads.

use crate::kernels::{self, CHUNK};
use crate::kinetics::incubation::{self, Window, WindowRows};
use crate::law::elastic::SideParams;
use crate::material::{ElasticConstants, Material};
use crate::math::Sym;
use crate::sim::{Dimension, Simulation};
use crate::state::{BreakEvent, BreakMode, Elements, PairState, Pairs};
use glam::DVec3;
use rayon::prelude::*;
use std::time::{Duration, Instant};

/// Elements (or pairs) per parallel task: the step's loops split no finer,
/// so a thread more than one per this many elements has little to do.
pub const MIN_LEN: usize = 1024;
/// Chunks of pairs per parallel task.
const MIN_CHUNKS: usize = MIN_LEN / CHUNK;

/// Indices per chunk of the sums that do not depend on the thread count.
const SUM_CHUNK: usize = 4096;

/// Σ f(k) over k < n in fixed chunks of indices, each summed in order and
/// the chunks' sums in order, so that the result does not depend on the
/// number of threads.
pub fn det_sum_by(n: usize, f: impl Fn(usize) -> f64 + Sync) -> f64 {
    let parts: Vec<f64> = (0..n.div_ceil(SUM_CHUNK))
        .into_par_iter()
        .map(|c| (c * SUM_CHUNK..n.min((c + 1) * SUM_CHUNK)).map(&f).sum())
        .collect();
    parts.iter().sum()
}

/// Which gather of the step.
enum Gather<'a> {
    /// The gather of the step's stresses: every element, σ_zz with ν.
    Step,
    /// The elements listed: after a plastic return the yielded ones (the
    /// return itself adds what changes in their neighbours' forces and
    /// torques), after fracture the two elements of each changed pair.
    Only(&'a [usize]),
}

/// Names of the timed stages, in order.
pub const STAGE_NAMES: [&str; 11] = [
    "kick+drift",
    "contact search",
    "pair kinematics",
    "volumetric predictor",
    "normal predictor",
    "mean corrector",
    "normal corrector",
    "element gather",
    "plasticity",
    "fracture",
    "loading",
];

/// Indices into [`STAGE_NAMES`].
mod stage {
    pub const KICK: usize = 0;
    pub const SEARCH: usize = 1;
    pub const KINEMATICS: usize = 2;
    pub const VOLUMETRIC: usize = 3;
    pub const PREDICTOR: usize = 4;
    pub const MEAN: usize = 5;
    pub const CORRECTOR: usize = 6;
    pub const GATHER: usize = 7;
    pub const PLASTICITY: usize = 8;
    pub const FRACTURE: usize = 9;
    pub const LOADING: usize = 10;
}

/// Wall time spent in each stage.
#[derive(Clone, Debug, Default)]
pub struct StageTimers {
    /// Accumulated time per stage, in the order of [`STAGE_NAMES`].
    pub total: [Duration; STAGE_NAMES.len()],
    /// The contact searches run: at the first step, then each time an
    /// element had moved more than half the skin since the last.
    pub searches: u64,
}

impl StageTimers {
    /// One line per stage: its name and its time per element-step [ns]
    /// over `element_steps` (what the profiling examples print).
    pub fn per_element_step(&self, element_steps: f64) -> String {
        STAGE_NAMES
            .iter()
            .zip(self.total)
            .map(|(name, t)| {
                let ns = t.as_secs_f64() / element_steps * 1e9;
                format!("{name:>22}: {ns:8.2} ns/element-step\n")
            })
            .collect()
    }

    fn add(&mut self, k: usize, since: &mut Instant) {
        let now = Instant::now();
        self.total[k] += now - *since;
        *since = now;
    }
}

/// Per-step scratch: never part of a checkpoint, rebuilt from the state.
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    /// Elastic constants per material.
    consts: Vec<ElasticConstants>,
    /// CSR incidence: start of each element's list.
    inc_start: Vec<u32>,
    /// CSR incidence: pair index × 2 + side (0 = i, 1 = j).
    inc: Vec<u32>,
    /// Δr per pair.
    dr: Vec<f64>,
    /// Per pair: its current length r, from the pair kinematics to the
    /// normal predictor; then the mean corrector's addend r σ_trial, the
    /// length times the trial normal stress, for a bond, 0 for any other
    /// pair. (Every other stage takes a length from `rvec`, with the same
    /// bits.)
    trial: Vec<f64>,
    /// Mean-stress increment per element.
    dm: Vec<f64>,

    /// Per-element result of the plastic return: (M, σ'_mean, σ*_mean), or
    /// None if the element stayed elastic (empty without plasticity).
    plastic: Vec<Option<(f64, f64, f64)>>,
    /// Stage timers.
    pub timers: StageTimers,
    /// Cell list of the contact search.
    cells: crate::geometry::cells::CellList,
    /// Whether any material is plastic.
    has_plasticity: bool,
    /// Whether any material can fracture.
    has_fracture: bool,
    /// Per element: its bonds' own mean stress, for the normal corrector
    /// and the plastic return (each fills it anew; empty without
    /// plasticity).
    bond_means: Vec<f64>,
    /// Plane strain: σ_zz and σ_xx + σ_yy of each element before the
    /// gather's sweep (empty in 3D).
    plane_old: Vec<(f64, f64)>,
    /// The pairs `0..sorted` are in order of their first elements (the
    /// search appends its new pairs after them).
    sorted: usize,
    /// Per range of the gather's sweep: the pairs from `sorted` on that
    /// touch its elements.
    tails: Vec<Vec<u32>>,
    /// The ranges of the gather's pair sweep: one per thread unless set
    /// (tests set 0 to gather by elements always, and other counts to sweep
    /// in that many ranges however much their windows overlap).
    sweep_parts: Option<usize>,
    /// Per element: the lowest index among it and the other ends of its
    /// pairs ([`lowest_neighbours`]; empty until a plastic return in more
    /// than one run needs it).
    lowest: Vec<u32>,
    /// The runs the plastic return splits the yielded elements into: one
    /// per thread unless set (tests set other counts).
    return_runs: Option<usize>,
    /// What the plastic return's runs leave ([`Later`]), kept from step to
    /// step for their room.
    later: Vec<Later>,
    /// Whether the plastic return's runs go one after another, last first
    /// (tests: what one run takes from another then shows).
    return_backwards: bool,
    /// The step's lists and per-chunk results, kept from step to step for
    /// their room, so that a step allocates nothing once they have it
    /// ([`Scratch`]).
    scratch: Scratch,
    /// Whether the step running is a lean one ([`Simulation::step_lean`]).
    lean: bool,
    /// Whether the element stresses are out of date (NaN), left out by lean
    /// steps.
    stress_stale: bool,
}

/// What a step lists or sums by chunk, kept from step to step for its
/// room: each stage overwrites what it uses.
#[derive(Clone, Debug, Default)]
struct Scratch {
    /// Per chunk of pairs: the energies it books.
    sums: Vec<[f64; 3]>,
    /// Per material: its time of bond breaking (0 without kinetics).
    t_break: Vec<f64>,
    /// Per range of the gather's pair sweep: its window of pairs.
    windows: Vec<(usize, usize)>,
    /// Per material: what the fracture check takes from it.
    frac: Vec<Option<Frac>>,
    /// Per chunk of [`listed`]: its indices.
    lists: Vec<Vec<usize>>,
    /// Per chunk of pairs: the nucleations the fracture check finds, and
    /// a pair's rings under a stress-dependent law.
    by_chunk: Vec<ChunkLists>,
    /// The yielded elements of the plastic return.
    yielded: Vec<usize>,
    /// The nucleations found in the step.
    found: Vec<Nucleation>,
    /// The breaking pairs whose time of bond breaking ran out in the step.
    ending: Vec<usize>,
    /// The elements of the pairs that changed in the step's fracture
    /// stage, and their pairs.
    touched: Vec<usize>,
    near: Vec<usize>,
    /// The stress, force, torque and bonded trace of the elements a
    /// gather of some elements works out.
    regathered: Vec<(Sym, DVec3, DVec3, f64)>,
}

/// What the fracture check of a chunk of pairs lists: its nucleations, and
/// the rings of the pair it advances under a stress-dependent law.
#[derive(Clone, Debug, Default)]
struct ChunkLists {
    found: Vec<Nucleation>,
    rings: Vec<Window>,
}

/// A pair that nucleates a crack: its index, σ_eq, the mean stress of its
/// pair tensor and the time of nucleation.
type Nucleation = (usize, f64, f64, f64);

/// What the fracture check takes from a material: ψ, σ_c, the material
/// itself where it has an incubation time (its law), and for a constant one
/// the step's slot clock.
#[derive(Clone, Debug)]
struct Frac {
    psi: f64,
    sc: f64,
    law: Option<usize>,
    clock: Option<incubation::StepClock>,
}

impl Workspace {
    /// Rebuild the incidence lists and size the scratch for the state.
    pub fn rebuild(&mut self, el: &Elements, pairs: &Pairs, materials: &[Material]) {
        let n = el.len();
        let np = pairs.len();
        self.consts = materials.iter().map(|m| m.elastic()).collect();
        self.has_plasticity = materials.iter().any(|m| m.plasticity.is_some());
        self.has_fracture = materials.iter().any(|m| m.fracture.is_some());
        (self.inc_start, self.inc) =
            crate::geometry::incidence(n, np, |p| (pairs.i[p], pairs.j[p]));
        self.dr = vec![0.0; np];
        self.trial = vec![0.0; np];
        self.dm = vec![0.0; n];
        self.plastic = if self.has_plasticity {
            vec![None; n]
        } else {
            Vec::new()
        };

        self.lowest.clear();
        self.sorted = (1..np).find(|&p| pairs.i[p] < pairs.i[p - 1]).unwrap_or(np);
    }

    fn is_stale(&self, el: &Elements, pairs: &Pairs) -> bool {
        self.inc_start.len() != el.len() + 1 || self.dr.len() != pairs.len()
    }
}

/// Σ over an element's bonded incidences of its side weight S q⁰/r⁰ times
/// `value(pair)`: the sum of the volumetric predictor, which leaves
/// contacts and breaking pairs out (spec F13b; the mean corrector's, F13c,
/// leaves them out through its addends, which are 0 for them).
#[inline(always)]
fn bonded_sum(
    incs: &[u32],
    state: &[PairState],
    w: kernels::Weights,
    value: impl Fn(usize) -> f64,
) -> f64 {
    let mut s = 0.0;
    for &c in incs {
        let q = (c >> 1) as usize;
        if state[q] == PairState::Bonded {
            s += w.of(c) * value(q);
        }
    }
    s
}

/// The indices, in order, of the entries `v[k]` for which `keep(k, &v[k])`:
/// scanned by chunk in parallel, each chunk listing its own (most list
/// none). A parallel filter over every index, which collects item by item,
/// took as long as the fracture check itself for the breaking pairs.
/// The chunks' lists (`parts`) and the indices (`out`) are overwritten, and
/// keep their room for the next call.
fn listed<T: Sync>(
    v: &[T],
    keep: impl Fn(usize, &T) -> bool + Sync,
    parts: &mut Vec<Vec<usize>>,
    out: &mut Vec<usize>,
) {
    parts.resize_with(v.len().div_ceil(MIN_LEN), Vec::new);
    (v.par_chunks(MIN_LEN).zip(parts.par_iter_mut()).enumerate()).for_each(|(c, (chunk, list))| {
        let k0 = c * MIN_LEN;
        list.clear();
        list.extend(
            (chunk.iter().enumerate())
                .filter(|&(l, x)| keep(k0 + l, x))
                .map(|(l, _)| k0 + l),
        );
    });
    out.clear();
    parts.iter().for_each(|list| out.extend_from_slice(list));
}

/// The chunks of side j's column `v` of a pair quantity, for `chunks`
/// chunks of pairs: `None` for each where the sides are one (`v` is empty;
/// [`Pairs::two_sided`]).
fn side_chunks<T: Send>(
    v: &mut [T],
    chunks: usize,
) -> impl IndexedParallelIterator<Item = Option<&mut [T]>> {
    use rayon::iter::Either;
    if v.is_empty() {
        Either::Left((0..chunks).into_par_iter().map(|_| None))
    } else {
        Either::Right(v.par_chunks_mut(CHUNK).map(Some))
    }
}

/// Side j's value of pair `l` of a chunk ([`side_chunks`]): its own, or
/// side i's where the sides are one.
#[inline(always)]
fn of_j<T: Copy>(j: &Option<&mut [T]>, i: &[T], l: usize) -> T {
    j.as_deref().map_or(i[l], |j| j[l])
}

/// Set side j's value of pair `l` of a chunk, where it is stored apart.
#[inline(always)]
fn set_j<T>(j: &mut Option<&mut [T]>, l: usize, v: T) {
    if let Some(j) = j {
        j[l] = v;
    }
}

/// The pairs' side weights ([`kernels::Weights`]).
fn weights(p: &Pairs) -> kernels::Weights<'_> {
    kernels::Weights {
        area: &p.area,
        q_i: &p.q_i,
        q_j: &p.q_j,
    }
}

/// What the element gather and the pair sweep read: the incidence lists
/// and the pair state after the stress update.
fn gather_in<'a>(ws: &'a Workspace, p: &'a Pairs) -> kernels::GatherIn<'a> {
    let (sigma_j, tau_j) = p.side_j();
    kernels::GatherIn {
        inc_start: &ws.inc_start,
        inc: &ws.inc,
        w: weights(p),
        area: &p.area,
        rvec: &p.rvec,
        sigma_i: &p.sigma_i,
        sigma_j,
        tau_i: &p.tau_i,
        tau_j,
        state: &p.state,
    }
}

/// An element's new stress, force, torque and bonded trace from its sums
/// and volume; in plane strain (`plane`: ν, and σ_zz and σ_xx + σ_yy before)
/// the motion stays in the plane and σ_zz follows the in-plane trace.
#[inline(always)]
fn element_result(
    sums: &kernels::ElementSums,
    vol: f64,
    plane: Option<(f64, f64, f64)>,
) -> (Sym, DVec3, DVec3, f64) {
    let (mut force, mut torque) = (sums.force, sums.torque);
    let mut sig = sums.love.scale(1.0 / vol);
    if let Some((nu, zz, tr_old)) = plane {
        (force, torque) = in_plane(force, torque);
        sig.0[2] = zz + nu * (sig.0[0] + sig.0[1] - tr_old);
    }
    (sig, force, torque, sums.bonded_trace / vol)
}

/// Element k's new stress, force, torque and bonded trace, gathered from
/// its pairs, from its stress before `st` (in plane strain, `plane` is ν:
/// σ_zz follows the in-plane trace with it).
#[inline(always)]
fn gathered(
    inp: &kernels::GatherIn,
    k: usize,
    st: &Sym,
    vol: f64,
    plane: Option<f64>,
) -> (Sym, DVec3, DVec3, f64) {
    let before = plane.map(|nu| (nu, st.0[2], st.0[0] + st.0[1]));
    element_result(&kernels::element_sums(inp, k), vol, before)
}

/// What the plastic return's correction of a pair reads: the pairs' ends,
/// contact-point distances, areas and states, and the elements' returns,
/// materials and bonds' own mean stresses.
struct Corrections<'a> {
    pi: &'a [u32],
    pj: &'a [u32],
    qi: &'a [f64],
    qj: &'a [f64],
    area: &'a [f64],
    state: &'a [PairState],
    plastic: &'a [Option<(f64, f64, f64)>],
    consts: &'a [ElasticConstants],
    material: &'a [u16],
    bond_means: &'a [f64],
}

impl Corrections<'_> {
    /// Pair k's sides corrected by their elements' returns, and the energy
    /// that removes (None if neither element yielded).
    #[inline(always)]
    fn apply(
        &self,
        k: usize,
        si: &mut f64,
        sj: &mut f64,
        taui: &mut DVec3,
        tauj: &mut DVec3,
    ) -> Option<f64> {
        let (i, j) = (self.pi[k] as usize, self.pj[k] as usize);
        if self.state[k] != PairState::Bonded
            || (self.plastic[i].is_none() && self.plastic[j].is_none())
        {
            return None;
        }
        let mut removed = 0.0;
        for (el, q, s, t) in [(i, self.qi[k], si, taui), (j, self.qj[k], sj, tauj)] {
            if let Some((m, mean, old)) = self.plastic[el] {
                let c = &self.consts[self.material[el] as usize];
                // The bonds' own mean moves with the element's.
                let (mb0, mb1) = (self.bond_means[el], self.bond_means[el] + mean - old);
                let (s0, t0) = (*s, *t);
                (*s, *t) = side_after_return((m, mean, old), s0, t0);
                // Dissipation of a return, 2 B(new, trial − new) with
                // B the bilinear form of the side energy
                // (S q/4G)(σ² − D σ m + |τ|²): the trial itself never
                // did work, only the corrected stress did.
                let (ds, dmb, dt) = (s0 - *s, mb0 - mb1, t0 - *t);
                removed += self.area[k] * q / (2.0 * c.g)
                    * (*s * ds - 0.5 * c.d * (*s * dmb + mb1 * ds) + t.dot(dt));
            }
        }
        Some(removed)
    }
}

/// Per element: the lowest index among it and the other ends of its pairs
/// (the incidence lists `start`, `inc` of `pairs`).
fn lowest_neighbours(start: &[u32], inc: &[u32], pairs: &Pairs) -> Vec<u32> {
    (0..start.len() - 1)
        .map(|k| {
            let list = &inc[start[k] as usize..start[k + 1] as usize];
            list.iter().fold(k as u32, |lo, &c| {
                let q = (c >> 1) as usize;
                lo.min(if c & 1 == 1 { pairs.i[q] } else { pairs.j[q] })
            })
        })
        .collect()
}

/// What a run of the plastic return leaves to be made after all runs, each
/// in the order of its visits: the force changes of the elements it does
/// not own, the yielded elements it does not own to be gathered anew, and
/// the energies its corrections removed (the first run's summed as it
/// goes, from 0, as they come first).
#[derive(Clone, Debug, Default)]
struct Later {
    changes: Vec<(usize, (DVec3, DVec3))>,
    gathers: Vec<usize>,
    removed: Vec<f64>,
    sum: f64,
}

/// How many yielded elements ahead the plastic return asks for the pairs
/// it will visit.
const AHEAD: usize = 4;

/// Ask the CPU to load `v[k]` into the cache (nothing if out of range or
/// off x86-64): a hint for a loop about to visit scattered data.
#[inline(always)]
fn prefetch<T>(v: &[T], k: usize) {
    prefetch_at(v.as_ptr(), v.len(), k);
}

/// [`prefetch`] of element `k` of the `len` from `ptr`.
#[inline(always)]
fn prefetch_at<T>(ptr: *const T, len: usize, k: usize) {
    #[cfg(target_arch = "x86_64")]
    if k < len {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        // SAFETY: a prefetch reads nothing and cannot fault; the pointer is
        // to a live element anyway (in bounds).
        unsafe { _mm_prefetch::<_MM_HINT_T0>(ptr.wrapping_add(k).cast()) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (ptr, len, k);
}

/// A slice that several threads write at indices none of the others
/// touches meanwhile (the plastic return's runs, each working on its own
/// elements and pairs). It holds the slice's borrow while it lives.
struct Scattered<'a, T> {
    ptr: *mut T,
    len: usize,
    _borrow: std::marker::PhantomData<&'a mut [T]>,
}

// SAFETY: the threads that share a `Scattered` access disjoint indices
// (see `at`), as they could through `split_at_mut` were the indices
// contiguous.
unsafe impl<T: Send> Send for Scattered<'_, T> {}
unsafe impl<T: Send> Sync for Scattered<'_, T> {}

impl<'a, T> Scattered<'a, T> {
    fn new(v: &'a mut [T]) -> Self {
        Scattered {
            ptr: v.as_mut_ptr(),
            len: v.len(),
            _borrow: std::marker::PhantomData,
        }
    }

    /// Index `k`.
    ///
    /// # Safety
    /// No other thread may access index `k` while the reference lives.
    #[allow(clippy::mut_from_ref)]
    #[inline(always)]
    unsafe fn at(&self, k: usize) -> &mut T {
        assert!(k < self.len);
        // SAFETY: in bounds; exclusive by the caller's promise.
        unsafe { &mut *self.ptr.add(k) }
    }

    /// [`prefetch`] of index `k`.
    #[inline(always)]
    fn prefetch(&self, k: usize) {
        prefetch_at(self.ptr, self.len, k);
    }

    /// The whole slice, read-only.
    ///
    /// # Safety
    /// No thread may write an index the caller reads while it lives.
    #[inline(always)]
    unsafe fn all(&self) -> &[T] {
        // SAFETY: the caller's promise.
        unsafe { std::slice::from_raw_parts(self.ptr, self.len) }
    }
}

/// The element arrays a range of the gather's pair sweep writes, from its
/// first element on (`old` is empty in 3D).
struct RangeOut<'a> {
    st: &'a mut [Sym],
    f: &'a mut [DVec3],
    m: &'a mut [DVec3],
    bt: &'a mut [f64],
    old: &'a mut [(f64, f64)],
}

impl<'a> RangeOut<'a> {
    /// The first `len` elements' slices, and the others'.
    fn split_at(self, len: usize) -> (Self, Self) {
        let (st, st2) = self.st.split_at_mut(len);
        let (f, f2) = self.f.split_at_mut(len);
        let (m, m2) = self.m.split_at_mut(len);
        let (bt, bt2) = self.bt.split_at_mut(len);
        let (old, old2) = self.old.split_at_mut(len.min(self.old.len()));
        let first = RangeOut { st, f, m, bt, old };
        let rest = RangeOut {
            st: st2,
            f: f2,
            m: m2,
            bt: bt2,
            old: old2,
        };
        (first, rest)
    }
}

/// Time of bond breaking t_br of a material (0 without kinetics).
fn material_breaking_time(m: &Material) -> f64 {
    (m.kinetics.as_ref())
        .map(|kn| kn.breaking_time.time(1.0))
        .unwrap_or(0.0)
}

/// `body(t, its slices)` for each range t of `ranges` (not empty) in
/// parallel, range t holding the elements bound(t)..bound(t + 1) of `out`
/// (which starts at bound(ranges.start)): split in halves with
/// `rayon::join`, so that no list of the ranges is allocated.
fn in_ranges<'a>(
    ranges: std::ops::Range<usize>,
    bound: &(impl Fn(usize) -> usize + Sync),
    out: RangeOut<'a>,
    body: &(impl Fn(usize, RangeOut<'a>) + Sync),
) {
    debug_assert!(!ranges.is_empty());
    if ranges.len() == 1 {
        body(ranges.start, out);
        return;
    }
    let mid = ranges.start + ranges.len() / 2;
    let (a, b) = out.split_at(bound(mid) - bound(ranges.start));
    rayon::join(
        || in_ranges(ranges.start..mid, bound, a, body),
        || in_ranges(mid..ranges.end, bound, b, body),
    );
}

/// The element sums a range of the gather's pair sweep adds to: its
/// elements' stress, force, torque and bonded-trace arrays, from element
/// `e0` on.
struct Sink<'a> {
    e0: usize,
    f: &'a mut [DVec3],
    m: &'a mut [DVec3],
    st: &'a mut [Sym],
    bt: &'a mut [f64],
}

/// The sums of one element held while the pairs swept in a row have it as
/// their first end (`d` its index in the range, [`Run::NONE`] for none: a
/// sentinel rather than an `Option`, whose sums the compiler kept in memory
/// instead of registers).
#[derive(Clone, Copy)]
struct Run {
    d: usize,
    f: DVec3,
    m: DVec3,
    s: [f64; 6],
    bt: f64,
}

impl Run {
    const NONE: Run = Run {
        d: usize::MAX,
        f: DVec3::ZERO,
        m: DVec3::ZERO,
        s: [0.0; 6],
        bt: 0.0,
    };
}

impl Sink<'_> {
    /// Index in the range of element `k`, if it is the range's.
    #[inline(always)]
    fn local(&self, k: u32) -> Option<usize> {
        (k as usize)
            .checked_sub(self.e0)
            .filter(|&d| d < self.st.len())
    }

    /// Store the sums a run held (its Love sum only if `LOVE`).
    #[inline(always)]
    fn store<const LOVE: bool>(&mut self, r: &Run) {
        if r.d != usize::MAX {
            let d = r.d;
            (self.f[d], self.m[d], self.bt[d]) = (r.f, r.m, r.bt);
            if LOVE {
                self.st[d].0 = r.s;
            }
        }
    }
}

/// Add the terms of the pairs `qs` (column, pair) to the ends of each that
/// are the range's (the Love terms only if `LOVE`), in pair order, carrying
/// the run of the first end from the block before and returning it. No
/// pair of a row with the same first end has that element as its second
/// end, so holding its sums through the row gives them the same additions
/// in the same order. A pair's
/// bonded-trace term is 0 unless it is a bond: adding it leaves the sum's
/// bits (which start at +0 and so are never −0).
#[inline(always)]
fn sweep_add<const LOVE: bool>(
    terms: &kernels::PairTerms,
    qs: impl Iterator<Item = (usize, usize)>,
    (pi, pj): (&[u32], &[u32]),
    sink: &mut Sink,
    mut run: Run,
) -> Run {
    let mut first = if run.d == usize::MAX {
        u32::MAX
    } else {
        (sink.e0 + run.d) as u32
    };
    for (l, q) in qs {
        let fq = DVec3::new(terms.force[0][l], terms.force[1][l], terms.force[2][l]);
        if pi[q] != first {
            first = pi[q];
            sink.store::<LOVE>(&run);
            run = match sink.local(first) {
                Some(d) => Run {
                    d,
                    f: sink.f[d],
                    m: sink.m[d],
                    s: if LOVE { sink.st[d].0 } else { [0.0; 6] },
                    bt: sink.bt[d],
                },
                None => Run::NONE,
            };
        }
        if run.d != usize::MAX {
            run.f += fq;
            let tq = &terms.torque[0];
            run.m += DVec3::new(tq[0][l], tq[1][l], tq[2][l]);
            if LOVE {
                for (s, lv) in run.s.iter_mut().zip(&terms.love[0]) {
                    *s += lv[l];
                }
            }
            run.bt += terms.trace[0][l];
        }
        let Some(d) = sink.local(pj[q]) else {
            continue;
        };
        sink.f[d] -= fq;
        let tq = &terms.torque[1];
        sink.m[d] += DVec3::new(tq[0][l], tq[1][l], tq[2][l]);
        if LOVE {
            for (s, lv) in sink.st[d].0.iter_mut().zip(&terms.love[1]) {
                *s += lv[l];
            }
        }
        sink.bt[d] += terms.trace[1][l];
    }
    run
}

/// [`sweep_add`], with the Love sums if `love`.
#[inline(always)]
fn sweep_add_as(
    love: bool,
    terms: &kernels::PairTerms,
    qs: impl Iterator<Item = (usize, usize)>,
    ends: (&[u32], &[u32]),
    sink: &mut Sink,
    run: Run,
) -> Run {
    if love {
        sweep_add::<true>(terms, qs, ends, sink, run)
    } else {
        sweep_add::<false>(terms, qs, ends, sink, run)
    }
}

/// A force and torque that keep the motion in the plane (plane strain).
#[inline(always)]
fn in_plane(mut force: DVec3, mut torque: DVec3) -> (DVec3, DVec3) {
    force.z = 0.0;
    torque.x = 0.0;
    torque.y = 0.0;
    (force, torque)
}

/// A bonded side of an element after the element's plastic return
/// `(M, σ'_mean, σ*_mean)` (F23): σ → σ'_mean + M (σ − σ*_mean), τ → M τ.
#[inline(always)]
fn side_after_return((m, mean, old): (f64, f64, f64), s: f64, t: DVec3) -> (f64, DVec3) {
    (mean + m * (s - old), t * m)
}

/// The unit normal of bond `c` (incidence code: pair × 2 + side of an
/// element), its area signed for the element's side and its current
/// contact-point distance times area, as [`kernels::element_sums`] takes
/// them.
#[inline(always)]
fn bond_geometry(rvec: &[DVec3], area: &[f64], w: kernels::Weights, c: u32) -> (DVec3, f64, f64) {
    let q = (c >> 1) as usize;
    let s_area = if c & 1 == 1 { -area[q] } else { area[q] };
    let r = rvec[q].length();
    (kernels::unit(rvec[q], r), s_area, w.of(c) * r)
}

/// The change of an element's force and torque, before their factors ½ in
/// [`kernels::element_sums`], when the other side of one of its bonds,
/// `(σ, τ)` before, is corrected for its element's plastic return `ret`
/// ([`side_after_return`]); the bond's geometry from [`bond_geometry`].
#[inline(always)]
fn force_change(
    ret: (f64, f64, f64),
    s0: f64,
    t0: DVec3,
    (nn, s_area, qcs): (DVec3, f64, f64),
) -> (DVec3, DVec3) {
    let (s, t) = side_after_return(ret, s0, t0);
    let dt = t - t0;
    (s_area * ((s - s0) * nn + dt), qcs * nn.cross(dt))
}

/// Add a [`force_change`] to an element's force and torque (kept in the
/// plane in plane strain).
#[inline(always)]
fn add_force_change(f: &mut DVec3, m: &mut DVec3, (df, dm): (DVec3, DVec3), plane: bool) {
    let (df, dm) = if plane { in_plane(df, dm) } else { (df, dm) };
    *f += 0.5 * df;
    *m += 0.5 * dm;
}

#[inline(always)]
fn side_params(consts: &[ElasticConstants], mi: u16, mj: u16, q_i: f64, q_j: f64) -> SideParams {
    let (a, b) = (&consts[mi as usize], &consts[mj as usize]);
    SideParams::new(a.g, b.g, a.d, b.d, q_i, q_j)
}

impl Simulation {
    /// Run `steps` steps on a worker of `pool`, as a run does (so that each
    /// stage's parallel loops start there instead of being handed to the
    /// pool, and lean ones, [`Simulation::step_lean`], with the stresses
    /// updated after the last), and return the wall time they took [s].
    pub fn timed_steps(&mut self, pool: &rayon::ThreadPool, steps: usize) -> f64 {
        pool.install(|| {
            let start = Instant::now();
            for _ in 0..steps {
                self.step_lean();
            }
            let elapsed = start.elapsed().as_secs_f64();
            self.update_stress();
            elapsed
        })
    }

    /// Advance by one time step, as [`Simulation::step`], but leave the
    /// element stresses out of date where no stage of the step needs them
    /// (an elastic 3D specimen without stress control: [`Simulation::stress_unused`]).
    /// Everything else has the bits of a full step, and so do the stresses
    /// once a full step or [`Simulation::update_stress`] works them out
    /// again: they enter no law of such a specimen. Until then they are
    /// NaN and [`Simulation::stress_current`] is false. For a run loop: a
    /// lean step wherever the stresses are not read at its end (no history
    /// row, frame or checkpoint) saves their sums in the element gather.
    pub fn step_lean(&mut self) {
        self.ws.lean = true;
        self.step();
        self.ws.lean = false;
    }

    /// Whether no stage of a step reads the element stresses: 3D (plane
    /// strain carries σ_zz from step to step), no plasticity or fracture
    /// (their yield and pair tensors take the stresses) and no stress
    /// control (it takes the mean stress).
    pub fn stress_unused(&self) -> bool {
        self.dimension == Dimension::Three
            && !self.ws.has_plasticity
            && !self.ws.has_fracture
            && self.cell.stress_control.iter().all(|c| c.is_none())
    }

    /// Whether the element stresses are those of the current state (false
    /// after a lean step, [`Simulation::step_lean`]).
    pub fn stress_current(&self) -> bool {
        !self.ws.stress_stale
    }

    /// For a reader of the element stresses (the mean stress, a frame, a
    /// checkpoint): panic if a lean step left them out of date, which is a
    /// fault of the caller's loop.
    pub fn assert_stress_current(&self) {
        assert!(
            self.stress_current(),
            "the element stresses are out of date after a lean step: update them first"
        );
    }

    /// Work out the element stresses of the current state if a lean step
    /// left them out: each element's gather, which has the bits of the
    /// step's sweep (the forces it also gives are left as they are: the
    /// step added the surface loads to them).
    pub fn update_stress(&mut self) {
        if !self.ws.stress_stale {
            return;
        }
        let inp = gather_in(&self.ws, &self.pairs);
        let e = &mut self.elements;
        let vol = &e.volume[..];
        (e.stress.par_iter_mut().with_min_len(MIN_LEN).enumerate())
            .for_each(|(k, st)| *st = gathered(&inp, k, st, vol[k], None).0);
        self.ws.stress_stale = false;
    }

    /// Advance by one time step (see the module documentation for the stages).
    pub fn step(&mut self) {
        if self.ws.is_stale(&self.elements, &self.pairs) {
            self.refresh();
        }
        let mut clock = Instant::now();
        let dt = self.dt;
        let t_half = self.time + 0.5 * dt;
        self.half_kick();
        self.apply_drivers(t_half);
        if self.cell.stress_control.iter().any(|c| c.is_some()) {
            let s = self.average_stress();
            self.cell.update_control(&s);
        }
        self.ws.timers.add(stage::LOADING, &mut clock);
        self.drift(t_half);
        self.ws.timers.add(stage::KICK, &mut clock);
        if self.contact_detection {
            self.update_contacts();
            self.ws.timers.add(stage::SEARCH, &mut clock);
        }
        self.pair_kinematics();
        self.ws.timers.add(stage::KINEMATICS, &mut clock);
        self.volumetric_predictor();
        self.ws.timers.add(stage::VOLUMETRIC, &mut clock);
        self.normal_predictor();
        self.ws.timers.add(stage::PREDICTOR, &mut clock);
        self.mean_corrector();
        self.ws.timers.add(stage::MEAN, &mut clock);
        self.normal_corrector();
        self.ws.timers.add(stage::CORRECTOR, &mut clock);
        self.gather_stress_force(Gather::Step);
        self.ws.timers.add(stage::GATHER, &mut clock);
        if self.ws.has_plasticity {
            self.plastic_return();
        }
        self.ws.timers.add(stage::PLASTICITY, &mut clock);
        if self.ws.has_fracture {
            // The energy a break releases includes what the other bonds of
            // the two elements lose with their many-body term, so it is
            // booked as the change of the whole elastic energy.
            let mut found = std::mem::take(&mut self.ws.scratch.found);
            self.fracture_candidates(&mut found);
            let mut ending = std::mem::take(&mut self.ws.scratch.ending);
            ending.clear();
            if self.breaking > 0 {
                self.end_breaking(&mut ending);
            }
            if !found.is_empty() || !ending.is_empty() {
                // Only the two elements of a changed pair gather anything
                // new, and only their pairs' energies change.
                let mut touched = std::mem::take(&mut self.ws.scratch.touched);
                let mut near = std::mem::take(&mut self.ws.scratch.near);
                touched.clear();
                touched.extend(
                    (ending.iter().copied().chain(found.iter().map(|f| f.0)))
                        .flat_map(|k| [self.pairs.i[k] as usize, self.pairs.j[k] as usize]),
                );
                touched.sort_unstable();
                touched.dedup();
                self.pairs_of(&touched, &mut near);
                let energy = |s: &Simulation| -> f64 {
                    near.iter().map(|&k| s.pair_energy(k, &s.ws.consts)).sum()
                };
                let before = energy(self);
                for &k in &ending {
                    self.make_contact(k);
                    self.breaking -= 1;
                }
                self.breaking += found
                    .iter()
                    .filter(|f| self.breaking_time(f.0) > 0.0)
                    .count() as u64;
                self.break_pairs(&found);
                self.gather_stress_force(Gather::Only(&touched));
                self.energy.fracture += before - energy(self);
                (self.ws.scratch.touched, self.ws.scratch.near) = (touched, near);
            }
            (self.ws.scratch.found, self.ws.scratch.ending) = (found, ending);
        }
        self.ws.timers.add(stage::FRACTURE, &mut clock);
        if !self.loads.is_empty() {
            self.apply_loads(t_half, self.time + dt);
        }
        self.external_work(t_half);
        self.time += dt;
        self.steps += 1;
        self.half_kick();
        self.apply_drivers(self.time);
        self.ws.timers.add(stage::KICK, &mut clock);
    }

    /// Half a kick of the velocities and spins with the current forces,
    /// with viscous damping if set.
    fn half_kick(&mut self) {
        let h = 0.5 * self.dt;
        let c = self.damping;
        let e = &mut self.elements;
        let keep = 1.0 / (1.0 + c * h);
        (
            e.vel.par_iter_mut(),
            e.omega.par_iter_mut(),
            e.force.par_iter(),
            e.torque.par_iter(),
            e.mass.par_iter(),
            e.inertia.par_iter(),
        )
            .into_par_iter()
            .with_min_len(MIN_LEN)
            .for_each(|(v, w, f, m, mass, j)| {
                *v = (*v + h / mass * *f) * keep;
                *w = (*w + h / j * *m) * keep;
            });
    }

    /// Overwrite the prescribed velocity components of driven groups.
    fn apply_drivers(&mut self, t: f64) {
        for d in &self.drivers {
            if !d.active(t) {
                continue;
            }
            let v = d.velocity_at(t);
            let e = &mut self.elements;
            for &k in &self.groups[d.group].members {
                let k = k as usize;
                for (a, c) in v.iter().enumerate() {
                    if let Some(c) = c {
                        e.vel[k][a] = *c;
                    }
                }
                if d.fix_rotation {
                    e.omega[k] = DVec3::ZERO;
                }
            }
        }
    }

    /// Add the surface pressures at `t_end` to the forces, and book their
    /// work over the step, −p(t_half) A·v_half Δt (midpoint rule; the
    /// velocities are still those of the half step).
    fn apply_loads(&mut self, t_half: f64, t_end: f64) {
        let e = &mut self.elements;
        let mut work = 0.0;
        for l in &self.loads {
            let (p_half, p_end) = (l.pressure_at(t_half), l.pressure_at(t_end));
            for (&k, a) in l.members.iter().zip(&l.area) {
                let k = k as usize;
                work -= p_half * a.dot(e.vel[k]) * self.dt;
                e.force[k] -= p_end * *a;
            }
        }
        self.energy.external += work;
    }

    /// Work of the drivers over the step: the trapezoid rule on the reaction
    /// along each prescribed component times the prescribed velocity at the
    /// half step, plus the change of the driven elements' own kinetic energy
    /// in those components.
    fn external_work(&mut self, t_half: f64) {
        if self.drivers.is_empty() {
            return;
        }
        if self.driver_reactions.len() != self.drivers.len() {
            self.driver_reactions = vec![DVec3::ZERO; self.drivers.len()];
        }
        let dt = self.dt;
        for (n, d) in self.drivers.iter().enumerate() {
            let r_new = if d.active(t_half) {
                self.reaction(d.group)
            } else {
                DVec3::ZERO
            };
            let r_old = std::mem::replace(&mut self.driver_reactions[n], r_new);
            if !d.active(t_half) {
                continue;
            }
            let (v_half, v0, v1) = (
                d.velocity_at(t_half),
                d.velocity_at(self.time),
                d.velocity_at(self.time + dt),
            );
            let mass: f64 = self.groups[d.group]
                .members
                .iter()
                .map(|&k| self.elements.mass[k as usize])
                .sum();
            for a in 0..3 {
                if let (Some(vh), Some(a0), Some(a1)) = (v_half[a], v0[a], v1[a]) {
                    self.energy.external +=
                        0.5 * (r_old[a] + r_new[a]) * vh * dt + 0.5 * mass * (a1 * a1 - a0 * a0);
                }
            }
        }
    }

    /// The pairs of elements closer than (d_i + d_j)/2 + skin, each once
    /// with i < j and its nearest image, sorted by (i, j, image): the cell
    /// list rebuilt on the current positions and searched.
    fn search_pairs(&mut self) -> Vec<(u32, u32, [i8; 3])> {
        let e = &self.elements;
        let dmax = e.size.iter().fold(0.0f64, |m, v| m.max(*v));
        let skin = self.skin;
        let h = self.cell.h;
        let period = DVec3::new(h.col(0).x, h.col(1).y, h.col(2).z);
        self.ws
            .cells
            .rebuild(&e.pos, dmax + skin, self.cell.periodic, period);
        let size = &e.size;
        let mut found = Vec::new();
        self.ws
            .cells
            .pairs_within(&e.pos, |i, j| 0.5 * (size[i] + size[j]) + skin, &mut found);
        found
    }

    /// Neighbour update (spec §1.11, §1.13): when an element has moved more
    /// than half the skin since the last search, search again with a cell
    /// list: pairs of elements closer than (d_i + d_j)/2 + skin that are not
    /// paired yet become (inactive) contacts, and contacts farther apart are
    /// dropped. New pairs are appended in the search's sorted order, so the
    /// pair list stays independent of the thread count.
    fn update_contacts(&mut self) {
        let e = &self.elements;
        let half = 0.5 * self.skin;
        let moved = self.pos_at_search.len() != e.len()
            || e.pos
                .par_chunks(MIN_LEN)
                .zip(self.pos_at_search.par_chunks(MIN_LEN))
                .any(|(a, b)| {
                    a.iter()
                        .zip(b)
                        .any(|(a, b)| (*a - *b).length_squared() > half * half)
                });
        if !moved || e.pos.par_iter().any(|x| !x.is_finite()) {
            return;
        }
        self.ws.timers.searches += 1;
        let found = self.search_pairs();
        // The existing pair of each found one (the search reports i < j),
        // looked up in the incidence list of i: a pair whose other end, seen
        // from i, is j across the same image. Should there be two, the later
        // one counts. `NONE` where there is none (pair indices fit in u32,
        // as in the incidence lists).
        const NONE: u32 = u32::MAX;
        let p = &self.pairs;
        let (start, inc) = (&self.ws.inc_start, &self.ws.inc);
        let existing: Vec<u32> = found
            .par_iter()
            .with_min_len(MIN_LEN)
            .map(|&(i, j, im)| {
                debug_assert!(i < j);
                let list = &inc[start[i as usize] as usize..start[i as usize + 1] as usize];
                list.iter()
                    .filter_map(|&c| {
                        let k = (c >> 1) as usize;
                        let (other, image) = if c & 1 == 0 {
                            (p.j[k], p.image_of(k))
                        } else {
                            (p.i[k], p.image_of(k).map(|v| -v))
                        };
                        (other == j && image == im).then_some(c >> 1)
                    })
                    .max()
                    .unwrap_or(NONE)
            })
            .collect();
        let mut near = vec![false; p.len()];
        let mut new_pairs = Vec::new();
        for (f, k) in found.into_iter().zip(existing) {
            if k == NONE {
                new_pairs.push(f);
            } else {
                near[k as usize] = true;
            }
        }
        let keep: Vec<bool> = (0..p.len())
            .map(|k| p.state[k] == PairState::Bonded || near[k])
            .collect();
        let dropped = keep.iter().filter(|k| !**k).count();
        if dropped > 0 {
            self.pairs.retain(&keep);
        }
        let size = &self.elements.size;
        for (i, j, im) in &new_pairs {
            let r0 = 0.5 * (size[*i as usize] + size[*j as usize]);
            let rv = self.elements.pos[*j as usize] + self.cell.image_offset(*im)
                - self.elements.pos[*i as usize];
            self.pairs
                .push_bond(*i, *j, *im, self.contact_area, 0.5 * r0, 0.5 * r0, rv);
            let k = self.pairs.len() - 1;
            self.pairs.state[k] = PairState::Contact;
        }
        self.contacts = self
            .pairs
            .state
            .iter()
            .filter(|s| **s == PairState::Contact)
            .count() as u64;
        self.pos_at_search = self.elements.pos.clone();
        if dropped > 0 || !new_pairs.is_empty() {
            self.refresh();
        }
    }

    /// Positions, rotations and the cell box over one step.
    fn drift(&mut self, t_half: f64) {
        let dt = self.dt;
        let l = self.cell.gradient_at(t_half);
        let flow = self.cell.has_flow();
        let e = &mut self.elements;
        let plane = self.dimension == Dimension::PlaneStrain;
        (
            e.pos.par_iter_mut(),
            e.rot.par_iter_mut(),
            e.vel.par_iter_mut(),
            e.omega.par_iter_mut(),
        )
            .into_par_iter()
            .with_min_len(MIN_LEN)
            .for_each(|(x, th, v, w)| {
                if plane {
                    v.z = 0.0;
                    w.x = 0.0;
                    w.y = 0.0;
                }
                let adv = if flow { l * *x } else { DVec3::ZERO };
                *x += dt * (*v + adv);
                *th += dt * *w;
            });
        if flow {
            self.cell.h += dt * (l * self.cell.h);
        }
    }

    /// Every element's bond mean stress ([`Simulation::bond_mean`]) into
    /// `out` (the workspace's buffer, lent).
    fn fill_bond_means(&self, out: &mut Vec<f64>) {
        out.resize(self.elements.len(), 0.0);
        (out.par_iter_mut().with_min_len(MIN_LEN).enumerate())
            .for_each(|(k, b)| *b = self.bond_mean(k));
    }

    /// Stage 3: pair kinematics, objective rotation and the tangential law
    /// ([`kernels::pair_kinematics`] over chunks of pairs).
    fn pair_kinematics(&mut self) {
        let e = &self.elements;
        let ws = &mut self.ws;
        let p = &mut self.pairs;
        let inp = |k0: usize| kernels::KinematicsIn {
            pos: &e.pos,
            omega: &e.omega,
            material: &e.material,
            consts: &ws.consts,
            cell: &self.cell,
            dt: self.dt,
            i: &p.i[k0..],
            j: &p.j[k0..],
            image: p.image.get(k0..).unwrap_or_default(),
            q_i: &p.q_i[k0..],
            q_j: &p.q_j[k0..],
            area: &p.area[k0..],
        };
        let book = ws.has_plasticity;
        let booked = &mut ws.scratch.sums;
        let chunks = p.len().div_ceil(CHUNK);
        booked.resize(chunks, [0.0; 3]);
        (
            p.tau_i.par_chunks_mut(CHUNK),
            side_chunks(&mut p.tau_j, chunks),
            p.rvec.par_chunks_mut(CHUNK),
            ws.dr.par_chunks_mut(CHUNK),
            ws.trial.par_chunks_mut(CHUNK),
            booked.par_iter_mut(),
        )
            .into_par_iter()
            .with_min_len(MIN_CHUNKS)
            .enumerate()
            .for_each(|(c, (tau_i, tau_j, rvec, dr, r, de))| {
                de[0] = 0.0;
                let out = kernels::KinematicsOut {
                    tau_i,
                    tau_j,
                    rvec,
                    dr,
                    r,
                    de: book.then_some(&mut de[0]),
                };
                kernels::pair_kinematics(&inp(c * CHUNK), out);
            });
        // Sides left unequal by a one-sided plastic correction are pulled
        // together by the tangential split: plastic work.
        if book {
            self.energy.plastic += booked.iter().map(|de| de[0]).sum::<f64>();
        }
    }

    /// Stage 4 (F13b): Δσ_mean ≈ K Δθ, Δθ_i = Σ_j S q⁰_ij Δr / (r⁰ Ω_i).
    fn volumetric_predictor(&mut self) {
        let e = &self.elements;
        let state = &self.pairs.state[..];
        let ws = &mut self.ws;
        let (start, inc, dr, consts) = (&ws.inc_start[..], &ws.inc[..], &ws.dr[..], &ws.consts[..]);
        let (w, vol, mat) = (weights(&self.pairs), &e.volume[..], &e.material[..]);
        ws.dm
            .par_iter_mut()
            .with_min_len(MIN_LEN)
            .enumerate()
            .for_each(|(k, dm)| {
                let incs = &inc[start[k] as usize..start[k + 1] as usize];
                let s = bonded_sum(incs, state, w, |q| dr[q]);
                *dm = consts[mat[k] as usize].k * s / vol[k];
            });
    }

    /// Stage 5: trial normal stresses from the predicted mean increments.
    fn normal_predictor(&mut self) {
        let mat = &self.elements.material;
        let p = &self.pairs;
        let ws = &mut self.ws;
        let (dr, dm, consts) = (&ws.dr, &ws.dm, &ws.consts);
        ws.trial
            .par_chunks_mut(CHUNK)
            .with_min_len(MIN_CHUNKS)
            .enumerate()
            .for_each(|(c, tr)| {
                let k0 = c * CHUNK;
                let inp = kernels::NormalIn {
                    dm,
                    material: mat,
                    consts,
                    i: &p.i[k0..],
                    j: &p.j[k0..],
                    q_i: &p.q_i[k0..],
                    q_j: &p.q_j[k0..],
                    sigma_i: &p.sigma_i[k0..],
                    sigma_j: &p.side_j().0[k0..],
                    dr: &dr[k0..],
                    equalize: None,
                    // What the mean corrector adds (so that it looks up
                    // neither the state nor the length of a pair): `tr`
                    // holds the lengths now.
                    bond_lengths: Some(&p.state[k0..]),
                };
                kernels::normal_split(&inp, tr, &mut []);
            });
    }

    /// Stage 6 (F13c): Δσ_mean = (Love mean of the trial stresses) − σ_mean(n).
    fn mean_corrector(&mut self) {
        let e = &self.elements;
        let plane = self.dimension == Dimension::PlaneStrain;
        let ws = &mut self.ws;
        let (start, inc, trial) = (&ws.inc_start[..], &ws.inc[..], &ws.trial[..]);
        let w = weights(&self.pairs);
        let (consts, vol, bt) = (&ws.consts[..], &e.volume[..], &e.bond_trace[..]);
        ws.dm
            .par_iter_mut()
            .with_min_len(MIN_LEN)
            .enumerate()
            .for_each(|(k, dm)| {
                // q_current S = (S q⁰/r⁰) r. Over the bonds only, as in
                // `bonded_sum`: a pair that is not a bond adds w · 0 = +0,
                // which leaves the sum's bits (it starts at +0).
                let incs = &inc[start[k] as usize..start[k + 1] as usize];
                let s = (incs.iter()).fold(0.0, |s, &c| s + w.of(c) * trial[(c >> 1) as usize]);
                // The increment of the bonds' own Love mean: contacts are
                // left out of both ends (spec F13b/F13c), otherwise an
                // opening crack would pump tension into the remaining bonds.
                let dtr = s / vol[k] - bt[k];
                *dm = if plane {
                    // σ_zz follows the in-plane trace with ν (spec §1.9).
                    (1.0 + consts[e.material[k] as usize].nu) * dtr / 3.0
                } else {
                    dtr / 3.0
                };
            });
    }

    /// Stage 7: the final normal split of bonds, the contact law of
    /// unbonded pairs (spec §1.11: compression only, σ̄ = E_c h/r⁰, Coulomb
    /// cap on the shear), and the K3 cap of breaking pairs.
    fn normal_corrector(&mut self) {
        let mat = &self.elements.material;
        let (bt, plane) = (
            &self.elements.bond_trace,
            self.dimension == Dimension::PlaneStrain,
        );
        let mut scratch = std::mem::take(&mut self.ws.scratch);
        scratch.t_break.clear();
        scratch
            .t_break
            .extend(self.materials.iter().map(material_breaking_time));
        let t_break = &scratch.t_break[..];
        let t_end = self.time + self.dt;
        // Only a one-sided plastic correction leaves the sides unequal.
        let mut bond_means = std::mem::take(&mut self.ws.bond_means);
        if self.ws.has_plasticity {
            self.fill_bond_means(&mut bond_means);
        }
        let bond_means_in = self.ws.has_plasticity.then_some(&bond_means[..]);
        let p = &mut self.pairs;
        let ws = &self.ws;
        let (dr, dm, consts) = (&ws.dr, &ws.dm, &ws.consts);
        let bond_mean = |k: usize| {
            if plane {
                (1.0 + consts[mat[k] as usize].nu) * bt[k] / 3.0
            } else {
                bt[k] / 3.0
            }
        };
        let (pi, pj, qi, qj, state, area) = (&p.i, &p.j, &p.q_i, &p.q_j, &p.state, &p.area);
        let rvec = &p.rvec;
        let (p_t0, p_s0, p_tau0) = (&p.break_t0, &p.break_s0, &p.break_tau0);
        // The energies the chunks book: plastic (the pulling together of
        // unequal sides, only with plasticity), friction and the K3 cap (0
        // where no contact or breaking pair acts).
        let book_plastic = ws.has_plasticity;
        let any_contact = self.contacts > 0;
        let booked = &mut scratch.sums;
        let chunks = state.len().div_ceil(CHUNK);
        booked.resize(chunks, [0.0; 3]);
        (
            p.sigma_i.par_chunks_mut(CHUNK),
            side_chunks(&mut p.sigma_j, chunks),
            p.tau_i.par_chunks_mut(CHUNK),
            side_chunks(&mut p.tau_j, chunks),
            booked.par_iter_mut(),
        )
            .into_par_iter()
            .with_min_len(MIN_CHUNKS)
            .enumerate()
            .for_each(|(c, (si, mut sj, taui, mut tauj, booked))| {
                let k0 = c * CHUNK;
                let len = si.len();
                // Every pair's split as a bond (vectorized), then the law of
                // its state.
                let mut bond = [0.0f64; CHUNK];
                let mut lost = [0.0f64; CHUNK];
                // The energies the contacts' friction and the caps of
                // breaking pairs dissipate, summed in pair order.
                let (mut friction, mut cap) = (0.0, 0.0);
                let inp = kernels::NormalIn {
                    dm,
                    material: mat,
                    consts,
                    i: &pi[k0..],
                    j: &pj[k0..],
                    q_i: &qi[k0..],
                    q_j: &qj[k0..],
                    sigma_i: si,
                    sigma_j: sj.as_deref().unwrap_or(si),
                    dr: &dr[k0..],
                    equalize: bond_means_in.map(|b| (b, &area[k0..])),
                    bond_lengths: None,
                };
                kernels::normal_split(&inp, &mut bond[..len], &mut lost[..len]);
                let states = &state[k0..k0 + len];
                // A chunk of mostly contacts takes their law vectorized
                // (the energies of the slips summed after, in pair order);
                // any other one contact by contact.
                let dense = any_contact
                    && 2 * states.iter().filter(|&&s| s == PairState::Contact).count() >= len;
                if dense {
                    let mut slipped = [0.0f64; CHUNK];
                    let inp = kernels::ContactIn {
                        state: states,
                        i: &pi[k0..],
                        j: &pj[k0..],
                        material: mat,
                        consts,
                        q_i: &qi[k0..],
                        q_j: &qj[k0..],
                        area: &area[k0..],
                        rvec: &rvec[k0..],
                    };
                    let out = kernels::ContactOut {
                        sigma_i: si,
                        sigma_j: sj.as_deref_mut(),
                        tau_i: taui,
                        tau_j: tauj.as_deref_mut(),
                        friction: &mut slipped[..len],
                    };
                    kernels::contact_law(&inp, out);
                    friction = slipped[..len].iter().fold(friction, |f, &e| f + e);
                }
                for l in 0..len {
                    let k = k0 + l;
                    // The elements and materials of a pair, which a bond's
                    // law does not need (looked up only by the others).
                    let ends = || {
                        let (i, j) = (pi[k] as usize, pj[k] as usize);
                        (i, j, mat[i], mat[j])
                    };
                    match states[l] {
                        PairState::Bonded => {
                            // Sides left unequal by a one-sided plastic
                            // correction are pulled together by the split;
                            // the energy that takes (`lost`) is booked as
                            // plastic.
                            si[l] = bond[l];
                            set_j(&mut sj, l, bond[l]);
                        }
                        PairState::Breaking => {
                            lost[l] = 0.0;
                            let (i, j, mi, mj) = ends();
                            // K3: the bond law, then its capacity capped by
                            // φ = 1 − (t − t₀)/t_br: σ̄ ≤ φσ₀ (compression
                            // is not capped), |τ̄| ≤ φτ₀ + μ max(−σ̄, 0).
                            let sp = side_params(consts, mi, mj, qi[k], qj[k]);
                            let t_br = t_break[mi as usize];
                            let phi = (1.0 - (t_end - p_t0[k]) / t_br).clamp(0.0, 1.0);
                            let (mbi, mbj) = (bond_mean(i), bond_mean(j));
                            let mut sig = bond[l];
                            let cap_n = phi * p_s0[k] as f64;
                            let mut energy = 0.0;
                            if sig > cap_n {
                                let d = sig - cap_n;
                                // Dissipation 2B(new, trial − new) per side.
                                energy += area[k] * sp.q_i / (2.0 * sp.g_i)
                                    * (cap_n * d - 0.5 * sp.d_i * mbi * d)
                                    + area[k] * sp.q_j / (2.0 * sp.g_j)
                                        * (cap_n * d - 0.5 * sp.d_j * mbj * d);
                                sig = cap_n;
                            }
                            si[l] = sig;
                            set_j(&mut sj, l, sig);
                            let mu =
                                0.5 * (consts[mi as usize].friction + consts[mj as usize].friction);
                            let cap_t = phi * p_tau0[k] as f64 + mu * (-sig).max(0.0);
                            let tj = of_j(&tauj, taui, l);
                            let t = (0.5 * (taui[l] + tj)).length();
                            if t > cap_t {
                                let f = if t > 0.0 { cap_t / t } else { 0.0 };
                                energy += f
                                    * (1.0 - f)
                                    * area[k]
                                    * (sp.q_i * taui[l].length_squared() / (2.0 * sp.g_i)
                                        + sp.q_j * tj.length_squared() / (2.0 * sp.g_j));
                                taui[l] *= f;
                                set_j(&mut tauj, l, tj * f);
                            }
                            cap += energy;
                        }
                        PairState::Contact => {
                            lost[l] = 0.0;
                            if dense {
                                continue;
                            }
                            let (_, _, mi, mj) = ends();
                            let c = kernels::contact_constants(
                                &consts[mi as usize],
                                &consts[mj as usize],
                            );
                            let t = (taui[l], of_j(&tauj, taui, l));
                            let (s, ta, tb, e) =
                                kernels::contact_stress((qi[k], qj[k], area[k]), rvec[k], t, c);
                            si[l] = s;
                            set_j(&mut sj, l, s);
                            taui[l] = ta;
                            set_j(&mut tauj, l, tb);
                            friction += e;
                        }
                    }
                }
                let plastic = if book_plastic {
                    kernels::chunk_sum(&lost[..len])
                } else {
                    0.0
                };
                *booked = [plastic, friction, cap];
            });
        let total = |e: usize| booked.iter().map(|b| b[e]).sum::<f64>();
        self.energy.plastic += total(0);
        self.energy.friction += total(1);
        self.energy.fracture += total(2);
        (self.ws.bond_means, self.ws.scratch) = (bond_means, scratch);
    }

    /// Stage 8: Love stresses, forces and torques; σ_zz in plane strain.
    /// Regathers after a plastic return or a fracture skip what did not
    /// change (its gather would give the same bits): see [`Gather`].
    fn gather_stress_force(&mut self, which: Gather) {
        if matches!(which, Gather::Step) && self.gather_sweep() {
            return;
        }
        let (elastic_zz, only) = match which {
            Gather::Step => (true, None),
            Gather::Only(only) => (false, Some(only)),
        };
        let plane = self.dimension == Dimension::PlaneStrain;
        let mut new = std::mem::take(&mut self.ws.scratch.regathered);
        let ws = &self.ws;
        let inp = gather_in(ws, &self.pairs);
        let consts = &ws.consts[..];
        let e = &mut self.elements;
        let (vol, mat) = (&e.volume[..], &e.material[..]);
        let one = |k: usize, st: &Sym| -> (Sym, DVec3, DVec3, f64) {
            let nu = if elastic_zz {
                consts[mat[k] as usize].nu
            } else {
                0.0
            };
            gathered(&inp, k, st, vol[k], plane.then_some(nu))
        };
        match only {
            None => (
                e.stress.par_iter_mut(),
                e.force.par_iter_mut(),
                e.torque.par_iter_mut(),
                e.bond_trace.par_iter_mut(),
            )
                .into_par_iter()
                .with_min_len(MIN_LEN)
                .enumerate()
                .for_each(|(k, (st, f, m, bt))| (*st, *f, *m, *bt) = one(k, st)),
            Some(ks) => {
                new.resize(ks.len(), Default::default());
                (new.par_iter_mut().zip(ks).with_min_len(MIN_LEN))
                    .for_each(|(new, &k)| *new = one(k, &e.stress[k]));
                for (&k, &new) in ks.iter().zip(&new) {
                    (e.stress[k], e.force[k], e.torque[k], e.bond_trace[k]) = new;
                }
            }
        }
        self.ws.scratch.regathered = new;
        if only.is_none() {
            self.ws.stress_stale = false;
        }
    }

    /// The step's gather (stage 8, [`Gather::Step`]) as a sweep over the
    /// pairs instead of over the elements' incidences: each pair's terms
    /// are worked out once for both of its sides (in vectorized blocks,
    /// [`kernels::pair_terms`]) and added to its two elements. Each element
    /// still adds its terms in the order of its incidence list (increasing
    /// pair order), so the sums have the bits of [`kernels::element_sums`].
    /// The elements are split into one range per thread, each range
    /// sweeping the window of pairs its elements' lists span and adding
    /// only to its own elements. Where the pairs the search appended after
    /// the bonds (out of their order) stretch the windows to overlap by
    /// more than a quarter of the pairs, each range sweeps the bonds' part
    /// of its window and then a list of the appended pairs that touch it
    /// (all of them after the window, so the order holds). Returns false,
    /// having changed nothing, if even that sweeps too much to pay.
    fn gather_sweep(&mut self) -> bool {
        let n = self.elements.len();
        let np = self.pairs.len();
        let parts = match self.ws.sweep_parts {
            Some(0) => return false,
            Some(parts) => parts,
            None if np >= 4 * MIN_LEN => rayon::current_num_threads().max(1),
            None => 1,
        };
        let mut tails = std::mem::take(&mut self.ws.tails);
        let mut plane_old = std::mem::take(&mut self.ws.plane_old);
        let mut windows = std::mem::take(&mut self.ws.scratch.windows);
        let ws = &self.ws;
        let (start, inc) = (&ws.inc_start[..], &ws.inc[..]);
        // Range t's elements are bound(t)..bound(t + 1).
        let bound = |t: usize| n * t / parts;
        // The window of pairs below `tail` that each range's incidence
        // lists span, into `windows`; returns the pairs swept in all.
        let windows_below = |tail: usize, windows: &mut Vec<(usize, usize)>| -> usize {
            windows.resize(parts, (0, 0));
            (windows.par_iter_mut().enumerate()).for_each(|(t, window)| {
                *window = (bound(t)..bound(t + 1)).fold((usize::MAX, 0), |(lo, hi), k| {
                    let list = &inc[start[k] as usize..start[k + 1] as usize];
                    let below = if tail < np {
                        list.partition_point(|&c| ((c >> 1) as usize) < tail)
                    } else {
                        list.len()
                    };
                    if below == 0 {
                        return (lo, hi);
                    }
                    let first = (list[0] >> 1) as usize;
                    let last = (list[below - 1] >> 1) as usize;
                    (lo.min(first), hi.max(last + 1))
                })
            });
            windows.iter().map(|&(lo, hi)| hi.saturating_sub(lo)).sum()
        };
        let forced = ws.sweep_parts.is_some();
        let pays = |swept: usize| parts == 1 || forced || swept <= np + np / 4;
        tails.resize_with(parts, Vec::new);
        tails.iter_mut().for_each(Vec::clear);
        // One range's window is all the pairs: each is some element's.
        let swept = if parts == 1 {
            windows.clear();
            windows.push((0, np));
            np
        } else {
            windows_below(np, &mut windows)
        };
        // Where the pairs the search appended after the bonds (out of their
        // order) stretch the windows too far, each range sweeps only the
        // bonds' part and lists the appended pairs that touch it.
        let tail = ws.sorted;
        let sweeps = if (!pays(swept) || forced) && parts > 1 && tail < np {
            let listed = windows_below(tail, &mut windows);
            let (pi, pj) = (&self.pairs.i[..], &self.pairs.j[..]);
            tails.par_iter_mut().enumerate().for_each(|(t, list)| {
                let mine = |k: u32| (bound(t)..bound(t + 1)).contains(&(k as usize));
                list.extend(
                    (tail..np)
                        .filter(|&q| mine(pi[q]) || mine(pj[q]))
                        .map(|q| q as u32),
                );
            });
            pays(listed + tails.iter().map(Vec::len).sum::<usize>())
        } else {
            pays(swept)
        };
        if !sweeps {
            (self.ws.tails, self.ws.plane_old) = (tails, plane_old);
            self.ws.scratch.windows = windows;
            return false;
        }
        let plane = self.dimension == Dimension::PlaneStrain;
        // A lean step leaves the stresses out where no stage needs them.
        let love = !(ws.lean && self.stress_unused());
        let p = &self.pairs;
        let consts = &ws.consts[..];
        let (pi, pj) = (&p.i[..], &p.j[..]);
        let inp = gather_in(ws, p);
        let e = &mut self.elements;
        let (vol, mat) = (&e.volume[..], &e.material[..]);
        // σ_zz in plane strain follows the in-plane trace from the stress
        // before: each element's σ_zz and σ_xx + σ_yy are kept here.
        plane_old.resize(if plane { n } else { 0 }, (0.0, 0.0));
        // The element arrays the ranges write, each range its slices.
        let out = RangeOut {
            st: &mut e.stress[..],
            f: &mut e.force[..],
            m: &mut e.torque[..],
            bt: &mut e.bond_trace[..],
            old: &mut plane_old[..],
        };
        in_ranges(0..parts, &bound, out, &|t, out| {
            let RangeOut { st, f, m, bt, old } = out;
            let (e0, (lo, hi)) = (bound(t), windows[t]);
            let listed = &tails[t][..];
            if plane {
                for (o, s) in old.iter_mut().zip(st.iter()) {
                    *o = (s.0[2], s.0[0] + s.0[1]);
                }
            }
            if love {
                st.fill(Sym::default());
            }
            f.fill(DVec3::ZERO);
            m.fill(DVec3::ZERO);
            bt.fill(0.0);
            let mut terms = kernels::PairTerms::default();
            // Each block's terms added to the ends of its pairs in the range
            // (`sweep_add`).
            let mut sink = Sink { e0, f, m, st, bt };
            let mut run = Run::NONE;
            let mut b0 = lo;
            while b0 < hi {
                let len = (hi - b0).min(kernels::SWEEP);
                if love {
                    kernels::pair_terms(&inp, b0, len, &mut terms);
                } else {
                    kernels::pair_terms_lean(&inp, b0, len, &mut terms);
                }
                let qs = (b0..b0 + len).enumerate();
                run = sweep_add_as(love, &terms, qs, (pi, pj), &mut sink, run);
                b0 += len;
            }
            // Then the listed pairs, all after the window.
            for at in listed.chunks(kernels::SWEEP) {
                kernels::pair_terms_at(&inp, at, &mut terms);
                let qs = at.iter().map(|&q| q as usize).enumerate();
                run = sweep_add_as(love, &terms, qs, (pi, pj), &mut sink, run);
            }
            if love {
                sink.store::<true>(&run);
            } else {
                sink.store::<false>(&run);
            }
            let Sink { f, m, st, bt, .. } = sink;
            for d in 0..f.len() {
                let k = e0 + d;
                let raw = if love { st[d].0 } else { [0.0; 6] };
                let (diag, off) = (
                    DVec3::new(raw[0], raw[1], raw[2]),
                    DVec3::new(raw[3], raw[4], raw[5]),
                );
                let sums = kernels::ElementSums::halved(f[d], m[d], diag, off, bt[d]);
                let before = plane.then(|| (consts[mat[k] as usize].nu, old[d].0, old[d].1));
                let new;
                (new, f[d], m[d], bt[d]) = element_result(&sums, vol[k], before);
                if love {
                    st[d] = new;
                }
            }
        });
        self.ws.plane_old = plane_old;
        self.ws.tails = tails;
        self.ws.scratch.windows = windows;
        if !love && !self.ws.stress_stale {
            // Out of date from now on: NaN, so that no reader takes them for
            // this step's.
            self.elements.stress.fill(Sym([f64::NAN; 6]));
        }
        self.ws.stress_stale = !love;
        true
    }

    /// Plastic return of every yielding element (F22) and its correction
    /// passed on to the element's side of each pair (F23); the elastic
    /// energy the corrections remove is booked as plastic work. The elements
    /// with a bond to a yielded one get the change of their force and torque
    /// ([`force_change`]); the yielded ones are gathered anew (the others
    /// would gather the same bits).
    fn plastic_return(&mut self) {
        let dt = self.dt;
        let materials = &self.materials;
        let consts = &self.ws.consts;
        let plane = self.dimension == Dimension::PlaneStrain;
        let e = &mut self.elements;
        let mat = &e.material;
        (
            e.stress.par_iter_mut(),
            e.plastic_strain.par_iter_mut(),
            e.plastic_volume.par_iter_mut(),
            self.ws.plastic.par_iter_mut(),
            e.overstress.par_iter_mut(),
        )
            .into_par_iter()
            .with_min_len(MIN_LEN)
            .enumerate()
            .for_each(|(k, (st, ep, tp, out, over))| {
                *out = None;
                let Some(model) = &materials[mat[k] as usize].plasticity else {
                    return;
                };
                let c = &consts[mat[k] as usize];
                let law = materials[mat[k] as usize]
                    .kinetics
                    .as_ref()
                    .map(|kn| &kn.relaxation_time)
                    .filter(|law| law.max_time() > 0.0);
                let r = if let Some(law) = law {
                    let h = |ratio: f64| dt / law.time(ratio);
                    let (r, left) = model.relaxed_return(st, *ep, c.g, c.k, *over, h);
                    *over = left;
                    r
                } else {
                    model.return_map(st, *ep, c.g, c.k)
                };
                if let Some(r) = r {
                    let old_mean = st.mean();
                    *st = crate::plasticity::nikolaevsky::corrected(st, &r);
                    *ep += r.dlambda;
                    *tp += r.dtheta;
                    *out = Some((r.m, r.mean, old_mean));
                }
            });
        let mut yielded = std::mem::take(&mut self.ws.scratch.yielded);
        let scratch = &mut self.ws.scratch;
        listed(
            &self.ws.plastic,
            |_, p| p.is_some(),
            &mut scratch.lists,
            &mut yielded,
        );
        if yielded.is_empty() {
            self.ws.scratch.yielded = yielded;
            return;
        }
        // The corrections are one-sided: each side apart (as
        // `Simulation::refresh` stores them with a plastic material).
        self.pairs.separate_sides();
        let n = self.elements.len();
        let (start, inc) = (&self.ws.inc_start[..], &self.ws.inc[..]);
        let plastic = &self.ws.plastic;
        // Pair k from yielded element y to element o is visited from y
        // unless o yielded too and comes first (each pair once).
        let visited_from = |y: usize, o: usize| plastic[o].is_none() || o > y;
        let runs = (self.ws.return_runs)
            .unwrap_or_else(rayon::current_num_threads)
            .clamp(1, yielded.len());
        if runs > 1 && self.ws.lowest.len() != n {
            self.ws.lowest = lowest_neighbours(start, inc, &self.pairs);
        }
        let mut bond_means = std::mem::take(&mut self.ws.bond_means);
        let mut later = std::mem::take(&mut self.ws.later);
        self.fill_bond_means(&mut bond_means);
        let e = &mut self.elements;
        let (material, vol) = (&e.material, &e.volume);
        let (stress, force, torque, trace) = (
            &mut e.stress,
            &mut e.force,
            &mut e.torque,
            &mut e.bond_trace,
        );
        let p = &mut self.pairs;
        let (pi, pj, qi, qj, area, state) = (&p.i, &p.j, &p.q_i, &p.q_j, &p.area, &p.state);
        let corrections = Corrections {
            pi,
            pj,
            qi,
            qj,
            area,
            state,
            plastic,
            consts,
            material,
            bond_means: &bond_means,
        };
        let mut removed_sum = 0.0;
        // Only the yielded elements' pairs are visited: each pair once,
        // from its yielded element of lower index (so by the yielded element
        // and then by the pair). Of the elements that did not yield only the
        // force and torque change, by what the corrections of their bonds'
        // other sides add ([`force_change`], from the sides before). After
        // its visit all of a yielded element's pairs are final (those to a
        // yielded one of lower index were corrected at its visit), so it is
        // gathered anew then, while they are in the cache.
        //
        // The yielded elements are split into runs of consecutive ones,
        // visited in parallel. A run owns the elements from its first
        // yielded one on whose pairs all end there too: every yielded
        // element with a pair to an owned one is the run's or a later
        // run's. So a run visits all the pairs of a yielded element it
        // owns, and is the first to reach an owned one that did not
        // yield; it gathers anew the one, and adds the force changes of
        // the other, at once, and no other run sees them meanwhile.
        // What the runs leave (the elements they do not own: near the
        // starts of later runs, or across a periodic boundary) is made
        // after them, in the order of the runs and each run's in the
        // order of its visits, as are the sums of the energies the
        // corrections remove. That gives the bits of one visit after
        // another, for any number of runs.
        let w = kernels::Weights {
            area: &p.area,
            q_i: &p.q_i,
            q_j: &p.q_j,
        };
        let lowest = &self.ws.lowest[..];
        let m = yielded.len();
        let first = |t: usize| m * t / runs;
        let rvec = &p.rvec[..];
        let (sigma_i, sigma_j) = (
            Scattered::new(&mut p.sigma_i),
            Scattered::new(&mut p.sigma_j),
        );
        let (tau_i, tau_j) = (Scattered::new(&mut p.tau_i), Scattered::new(&mut p.tau_j));
        let (forces, torques) = (Scattered::new(force), Scattered::new(torque));
        let (stresses, traces) = (Scattered::new(stress), Scattered::new(trace));
        let inc_start = &self.ws.inc_start[..];
        // Element y gathered anew from its pairs.
        //
        // SAFETY (for the callers): no other thread writes y, its pairs
        // or their sides meanwhile.
        let regather = |y: usize| unsafe {
            let inp = kernels::GatherIn {
                inc_start,
                inc,
                w,
                area,
                rvec,
                sigma_i: sigma_i.all(),
                sigma_j: sigma_j.all(),
                tau_i: tau_i.all(),
                tau_j: tau_j.all(),
                state,
            };
            let new = gathered(&inp, y, stresses.at(y), vol[y], plane.then_some(0.0));
            (
                *stresses.at(y),
                *forces.at(y),
                *torques.at(y),
                *traces.at(y),
            ) = new;
        };
        let visit = |t: usize, later: &mut Later| {
            let ys = &yielded[first(t)..first(t + 1)];
            let lo = if t == 0 { 0 } else { ys[0] };
            let own = |k: usize| lo == 0 || lowest[k] as usize >= lo;
            later.changes.clear();
            later.gathers.clear();
            later.removed.clear();
            later.sum = 0.0;
            for (nth, &y) in ys.iter().enumerate() {
                if let Some(&z) = ys.get(nth + AHEAD) {
                    for &c in &inc[start[z] as usize..start[z + 1] as usize] {
                        let k = (c >> 1) as usize;
                        prefetch(pi, k);
                        prefetch(pj, k);
                        prefetch(state, k);
                        sigma_i.prefetch(k);
                        sigma_j.prefetch(k);
                        tau_i.prefetch(k);
                        tau_j.prefetch(k);
                        prefetch(rvec, k);
                        prefetch(area, k);
                        prefetch(qi, k);
                        prefetch(qj, k);
                    }
                }
                if let Some(&z) = ys.get(nth + 2 * AHEAD) {
                    prefetch(inc, start[z] as usize);
                }
                for &c in &inc[start[y] as usize..start[y + 1] as usize] {
                    let k = (c >> 1) as usize;
                    let (i, j) = (pi[k] as usize, pj[k] as usize);
                    let o = if c & 1 == 1 { i } else { j };
                    if !visited_from(y, o) {
                        continue;
                    }
                    // SAFETY: pair k is visited once, from y, by this run;
                    // another run gathers anew at once only elements all of
                    // whose pairs it visits.
                    let (si, sj, taui, tauj) =
                        unsafe { (sigma_i.at(k), sigma_j.at(k), tau_i.at(k), tau_j.at(k)) };
                    // A bond with one yielded end: the change of the other
                    // end's force, from the sides before.
                    let one_yielded = match (plastic[i], plastic[j]) {
                        (Some(ret), None) => Some((j, ret, 2 * k as u32 + 1, *si, *taui)),
                        (None, Some(ret)) => Some((i, ret, 2 * k as u32, *sj, *tauj)),
                        _ => None,
                    };
                    if let Some((to, ret, c, s0, t0)) = one_yielded {
                        if state[k] == PairState::Bonded {
                            let at = bond_geometry(rvec, area, w, c);
                            let change = force_change(ret, s0, t0, at);
                            if own(to) {
                                // SAFETY: `to` is owned: later runs leave
                                // its changes to after the runs.
                                let (f, mt) = unsafe { (forces.at(to), torques.at(to)) };
                                add_force_change(f, mt, change, plane);
                            } else {
                                later.changes.push((to, change));
                            }
                        }
                    }
                    if let Some(removed) = corrections.apply(k, si, sj, taui, tauj) {
                        if t == 0 {
                            later.sum += removed;
                        } else {
                            later.removed.push(removed);
                        }
                    }
                }
                if own(y) {
                    // SAFETY: y is owned: this run has visited all its
                    // pairs, and no other run reaches y or them.
                    regather(y);
                } else {
                    later.gathers.push(y);
                }
            }
        };
        later.resize_with(runs, Later::default);
        if self.ws.return_backwards {
            (later.iter_mut().enumerate().rev()).for_each(|(t, l)| visit(t, l));
        } else {
            (later.par_iter_mut().enumerate()).for_each(|(t, l)| visit(t, l));
        }
        for run in &later[..runs] {
            removed_sum += run.sum;
            removed_sum = run.removed.iter().fold(removed_sum, |sum, &x| sum + x);
            for &(to, change) in &run.changes {
                // SAFETY: the runs are done.
                let (f, mt) = unsafe { (forces.at(to), torques.at(to)) };
                add_force_change(f, mt, change, plane);
            }
            for &y in &run.gathers {
                // SAFETY: the runs are done.
                regather(y);
            }
        }
        self.energy.plastic += removed_sum;
        (self.ws.bond_means, self.ws.later) = (bond_means, later);
        self.ws.scratch.yielded = yielded;
    }

    /// Drucker–Prager fracture of bonded pairs (F24, F25) on the element
    /// stresses after plasticity: the pairs that nucleate a crack this step,
    /// with σ_eq, the mean stress of their pair tensor and the time of
    /// nucleation. Without an incubation time a pair nucleates when
    /// σ_eq ≥ σ_c (times its strength factor); with one, its window of
    /// max(σ_eq, 0)/σ_c is advanced and it nucleates when χ crosses 1, the
    /// time and stress interpolated within the step (spec K2). With a
    /// stress-dependent law the window's length is t_inc at the current
    /// σ_eq/σ_c ([`incubation::advance`]; docs/model.md, "Time laws").
    /// They are written into `found` (what it held is dropped).
    fn fracture_candidates(&mut self, found: &mut Vec<Nucleation>) {
        let materials = &self.materials;
        let e = &self.elements;
        let (t, dt) = (self.time, self.dt);
        let p = &mut self.pairs;
        let kinetic = !p.window.is_empty();
        // Rings per pair: one, or the levels of a stress-dependent law.
        let levels = p.window_levels.max(1);
        // The incubation law of a material, where it has one.
        let law_of = |m: usize| {
            (materials[m].kinetics.as_ref())
                .map(|kn| &kn.incubation_time)
                .filter(|l| l.max_time() > 0.0)
        };
        let scratch = &mut self.ws.scratch;
        scratch.frac.clear();
        scratch
            .frac
            .extend(materials.iter().enumerate().map(|(m, mat)| {
                let dp = mat.fracture.as_ref()?;
                let law = law_of(m);
                let clock = law
                    .filter(|l| l.is_constant())
                    .map(|l| incubation::StepClock::new(t, dt, l.max_time()));
                Some(Frac {
                    psi: dp.psi(),
                    sc: dp.compressive_strength,
                    law: law.map(|_| m),
                    clock,
                })
            }));
        let frac = &scratch.frac[..];
        // A material's law as found above (not checked again: a table
        // law's longest time is a search of its table).
        let law = |f: &Frac| {
            (f.law.and_then(|m| materials[m].kinetics.as_ref())).map(|kn| &kn.incubation_time)
        };
        let (pi, pj, qi, qj, state, strength) = (&p.i, &p.j, &p.q_i, &p.q_j, &p.state, &p.strength);
        // The material whose strengths pair k takes.
        let frac_of = |k: usize| -> Option<&Frac> {
            frac[e.material[pi[k] as usize] as usize]
                .as_ref()
                .or(frac[e.material[pj[k] as usize] as usize].as_ref())
        };
        // The nucleation of pair k, whose χ crossed 1 in the step (χ and
        // σ_eq now and at the last step): σ_eq and the time interpolated to
        // χ = 1.
        let nucleation = |k: usize, (chi, c0): (f64, f64), (seq, e0): (f64, f64), mean: f64| {
            let f = ((1.0 - c0) / (chi - c0)).clamp(0.0, 1.0);
            (k, e0 + f * (seq - e0), mean, t + f * dt)
        };
        // A single material with a constant incubation time: its chunks
        // incubate in one vectorized pass (`kernels::incubation_clocked`).
        let clocked = match frac {
            [Some(f)] if levels == 1 => law(f)
                .zip(f.clock.as_ref())
                .map(|(law, clock)| (f, law, clock)),
            _ => None,
        };
        // The nucleations of chunk c, into its `found` (emptied first).
        let chunk = |c: usize,
                     mut win: Option<(&mut [WindowRows], &mut [f32], &mut [f32])>,
                     lists: &mut ChunkLists| {
            let ChunkLists {
                found,
                rings: rings_of,
            } = lists;
            found.clear();
            let k0 = c * CHUNK;
            let len = CHUNK.min(state.len() - k0);
            // The bonds of the chunk (listed without a branch); a chunk of
            // contacts has nothing to check.
            let mut bonds = [0u16; CHUNK];
            let mut m = 0;
            for (l, st) in state[k0..k0 + len].iter().enumerate() {
                bonds[m] = l as u16;
                m += usize::from(*st == PairState::Bonded);
            }
            if m == 0 {
                return;
            }
            // Each pair's material's strengths, looked up once.
            let mut psi = [0.0f64; CHUNK];
            let mut of: [Option<&Frac>; CHUNK] = [None; CHUNK];
            if let [one] = frac {
                of[..len].fill(one.as_ref());
                if let Some(f) = one {
                    psi[..len].fill(f.psi);
                }
            } else {
                for l in 0..len {
                    of[l] = frac_of(k0 + l);
                    if let Some(f) = of[l] {
                        psi[l] = f.psi;
                    }
                }
            }
            let mut seq = [0.0f64; CHUNK];
            let mut mean = [0.0f64; CHUNK];
            if 2 * m >= len {
                kernels::pair_equivalent_stress(
                    &e.stress,
                    (&pi[k0..], &pj[k0..]),
                    (&qi[k0..], &qj[k0..]),
                    &psi,
                    (&mut seq[..len], &mut mean[..len]),
                );
            } else {
                // More than half of the chunk is not bonds (contacts and
                // breaking pairs, which do not nucleate): only the bonds'
                // stresses, gathered into lanes of their own and put back in
                // their places (the others' are left at 0: only the bonds'
                // are used).
                let mut ends = [[0u32; CHUNK]; 2];
                let mut q = [[0.0f64; CHUNK]; 3];
                for (n, &l) in bonds[..m].iter().enumerate() {
                    let (l, k) = (l as usize, k0 + l as usize);
                    (ends[0][n], ends[1][n]) = (pi[k], pj[k]);
                    (q[0][n], q[1][n], q[2][n]) = (qi[k], qj[k], psi[l]);
                }
                let (mut seq_b, mut mean_b) = ([0.0f64; CHUNK], [0.0f64; CHUNK]);
                kernels::pair_equivalent_stress(
                    &e.stress,
                    (&ends[0], &ends[1]),
                    (&q[0], &q[1]),
                    &q[2],
                    (&mut seq_b[..m], &mut mean_b[..m]),
                );
                for (n, &l) in bonds[..m].iter().enumerate() {
                    seq[l as usize] = seq_b[n];
                    mean[l as usize] = mean_b[n];
                }
            }
            if let (Some((w, chis, eqs)), Some((f, law, clock))) = (win.as_mut(), clocked) {
                let mut sc = [f.sc; CHUNK];
                if !strength.is_empty() {
                    for (s, k) in sc[..len].iter_mut().zip(&strength[k0..k0 + len]) {
                        *s = f.sc * k;
                    }
                }
                let (mut chi, mut c0, mut e0) = ([0.0; CHUNK], [0.0; CHUNK], [0.0; CHUNK]);
                let inp = kernels::IncubationIn {
                    state: &state[k0..k0 + len],
                    seq: &seq[..len],
                    sc: &sc[..len],
                    clock,
                    t_inc: law.max_time(),
                };
                kernels::incubation_clocked(
                    &mut w[0],
                    &inp,
                    (chis, eqs),
                    (&mut chi, &mut c0, &mut e0),
                );
                for &l in &bonds[..m] {
                    let l = l as usize;
                    if chi[l] >= 1.0 {
                        found.push(nucleation(
                            k0 + l,
                            (chi[l], c0[l]),
                            (seq[l], e0[l]),
                            mean[l],
                        ));
                    }
                }
                return;
            }
            for &l in &bonds[..m] {
                let l = l as usize;
                let k = k0 + l;
                let Some(f) = of[l] else {
                    continue;
                };
                let sc = match strength.get(k) {
                    Some(s) => f.sc * s,
                    None => f.sc,
                };
                let seq = seq[l];
                match (win.as_mut(), law(f)) {
                    (Some((w, chis, eqs)), Some(law)) => {
                        let e0 = eqs[l] as f64;
                        let chi = match &f.clock {
                            Some(clock) => {
                                let g = 0.5 * (e0.max(0.0) + seq.max(0.0)) / sc;
                                let mut ring = incubation::ring(w, l * levels);
                                ring.add_clocked(g, clock);
                                incubation::set_ring(w, l * levels, ring);
                                ring.chi_clocked(clock, law.max_time())
                            }
                            None => {
                                // The pair's rings, one per level.
                                let rings = l * levels..(l + 1) * levels;
                                rings_of.clear();
                                rings_of.extend(rings.clone().map(|r| incubation::ring(w, r)));
                                let chi = incubation::advance(law, rings_of, e0, seq, sc, t, dt);
                                for (r, ring) in rings.zip(rings_of.iter()) {
                                    incubation::set_ring(w, r, *ring);
                                }
                                chi
                            }
                        };
                        let c0 = chis[l] as f64;
                        chis[l] = chi as f32;
                        eqs[l] = seq as f32;
                        if chi >= 1.0 {
                            found.push(nucleation(k, (chi, c0), (seq, e0), mean[l]));
                        }
                    }
                    _ => {
                        if seq >= sc {
                            found.push((k, seq, mean[l], t + dt));
                        }
                    }
                }
            }
        };
        let parts = &mut scratch.by_chunk;
        parts.resize_with(state.len().div_ceil(CHUNK), Default::default);
        if kinetic {
            (
                p.window.rows_mut().par_chunks_mut(levels),
                p.chi_prev.par_chunks_mut(CHUNK),
                p.eq_prev.par_chunks_mut(CHUNK),
                parts.par_iter_mut(),
            )
                .into_par_iter()
                .with_min_len(MIN_CHUNKS)
                .enumerate()
                .for_each(|(c, (w, chis, eqs, f))| chunk(c, Some((w, chis, eqs)), f));
        } else {
            (parts.par_iter_mut().enumerate())
                .with_min_len(MIN_CHUNKS)
                .for_each(|(c, f)| chunk(c, None, f));
        }
        found.clear();
        parts.iter().for_each(|f| found.extend_from_slice(&f.found));
    }

    /// Time of bond breaking t_br of pair `k` (0 without kinetics).
    fn breaking_time(&self, k: usize) -> f64 {
        material_breaking_time(
            &self.materials[self.elements.material[self.pairs.i[k] as usize] as usize],
        )
    }

    /// Turn pair `k` into a contact: its tensile stress released, its shear
    /// capped at μ|σ̄| (spec §3.3, §1.12), and its reference length set so
    /// that the contact law gives the bond's compressive stress at this
    /// moment (zero overlap for a bond that broke in tension), so the switch
    /// of law makes no jump of force and creates no energy.
    fn make_contact(&mut self, k: usize) {
        let consts = &self.ws.consts;
        let p = &mut self.pairs;
        let (i, j) = (p.i[k] as usize, p.j[k] as usize);
        p.state[k] = PairState::Contact;
        let sig = p.mean_sides(k).0.min(0.0);
        let (ci, cj) = (
            &consts[self.elements.material[i] as usize],
            &consts[self.elements.material[j] as usize],
        );
        let r0 = p.q_i[k] + p.q_j[k];
        let ec = r0 / (p.q_i[k] / ci.contact_modulus + p.q_j[k] / cj.contact_modulus);
        let scale = p.rvec[k].length() / (1.0 + sig / ec) / r0;
        p.q_i[k] *= scale;
        p.q_j[k] *= scale;
        let two = p.two_sided();
        p.sigma_i[k] = sig;
        if two {
            p.sigma_j[k] = sig;
        }
        let mu = 0.5 * (ci.friction + cj.friction);
        let t = p.mean_sides(k).1.length();
        let cap = mu * sig.abs();
        if t > cap {
            let f = if t > 0.0 { cap / t } else { 0.0 };
            p.tau_i[k] *= f;
            if two {
                p.tau_j[k] *= f;
            }
        }
        self.contacts += 1;
    }

    /// Nucleate the cracks found: with a breaking time the pair starts
    /// losing its capacity (spec K3), without one it becomes a contact at
    /// once. Each emits a [`BreakEvent`].
    fn break_pairs(&mut self, found: &[Nucleation]) {
        for &(k, seq, mean, t_nuc) in found {
            let (i, j) = (self.pairs.i[k] as usize, self.pairs.j[k] as usize);
            if self.breaking_time(k) > 0.0 {
                let p = &mut self.pairs;
                if p.break_t0.is_empty() {
                    let np = p.len();
                    (p.break_t0, p.break_s0, p.break_tau0) =
                        (vec![0.0; np], vec![0.0; np], vec![0.0; np]);
                }
                p.state[k] = PairState::Breaking;
                p.break_t0[k] = t_nuc;
                let (s0, tau0) = p.mean_sides(k);
                p.break_s0[k] = s0.max(0.0) as f32;
                p.break_tau0[k] = tau0.length() as f32;
            } else {
                self.make_contact(k);
            }
            self.elements.broken[i] += 1;
            self.elements.broken[j] += 1;
            self.broken_pairs += 1;
            let p = &self.pairs;
            let frac = p.q_i[k] / (p.q_i[k] + p.q_j[k]);
            let position = self.elements.pos[i] + frac * p.rvec[k];
            self.events.push(BreakEvent {
                time: t_nuc,
                step: self.steps + 1,
                pair: k as u32,
                i: i as u32,
                j: j as u32,
                position,
                mode: if mean > 0.0 {
                    BreakMode::Tensile
                } else {
                    BreakMode::Shear
                },
                sigma_eq: seq,
                mean_stress: mean,
            });
        }
    }

    /// The breaking pairs whose breaking time has run out, which become
    /// contacts, into `ending`.
    fn end_breaking(&mut self, ending: &mut Vec<usize>) {
        let mut lists = std::mem::take(&mut self.ws.scratch.lists);
        let t = self.time + self.dt;
        let p = &self.pairs;
        let ends = |k: usize, s: &PairState| {
            *s == PairState::Breaking && t >= p.break_t0[k] + self.breaking_time(k)
        };
        listed(&p.state, ends, &mut lists, ending);
        self.ws.scratch.lists = lists;
    }

    /// The pairs of the elements `elements`, in increasing order, each
    /// once, into `out`.
    fn pairs_of(&self, elements: &[usize], out: &mut Vec<usize>) {
        let (start, inc) = (&self.ws.inc_start, &self.ws.inc);
        out.clear();
        out.extend(
            (elements.iter())
                .flat_map(|&k| inc[start[k] as usize..start[k + 1] as usize].iter())
                .map(|&c| (c >> 1) as usize),
        );
        out.sort_unstable();
        out.dedup();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fracture::DruckerPrager;
    use crate::plasticity::{Hardening, Nikolaevsky};
    use crate::{Lattice, Shape, Specimen, SpecimenSpec};

    /// A jittered box of a plastic, brittle rock with contact search,
    /// periodic along the axes given.
    fn rock_in(periodic: [bool; 3]) -> Simulation {
        rock_with(Lattice::Fcc, periodic)
    }

    /// [`rock_in`] on the lattice given (a hexagonal one is a plate in
    /// plane strain).
    fn rock_with(lattice: Lattice, periodic: [bool; 3]) -> Simulation {
        let d = 1e-3;
        let thick = if lattice == Lattice::Hexagonal {
            1.0
        } else {
            9.0
        };
        let spec = Specimen::build(&SpecimenSpec {
            lattice,
            element_size: d,
            shape: Shape::Box {
                size: DVec3::new(12.0 * d, 9.0 * d, thick * d),
            },
            jitter: 0.05,
            seed: 11,
            periodic,
        })
        .unwrap();
        let mat = Material {
            name: "rock".into(),
            density: 2500.0,
            youngs_modulus: 30e9,
            poisson_ratio: 0.25,
            plasticity: Some(Nikolaevsky {
                yield_stress: 15e6,
                alpha: 0.2,
                dilatancy: 0.1,
                hardening: Hardening::Linear { modulus: 0.0 },
            }),
            fracture: Some(DruckerPrager {
                compressive_strength: 60e6,
                tensile_strength: 6e6,
                weibull_modulus: Some(6.0),
                seed: 3,
            }),
            friction: 0.4,
            kinetics: None,
        };
        let n = spec.positions.len();
        let mut s = Simulation::new(&spec, vec![mat], vec![0; n], 0.15).unwrap();
        s.contact_detection = true;
        s.refresh();
        s
    }

    /// 240 steps: a few kicked elements first, then a velocity field over
    /// the whole box; `check` after each step.
    fn drive(s: &mut Simulation, mut check: impl FnMut(&mut Simulation)) {
        let n = s.elements.len();
        for step in 0..240 {
            if step % 40 == 0 {
                let k = (step * 37) % n;
                s.elements.vel[k] += DVec3::new(3.0, -2.0, 1.5) * (1.0 + step as f64 / 40.0);
            }
            if step == 120 {
                for (k, v) in s.elements.vel.iter_mut().enumerate() {
                    let x = k as f64;
                    *v += 3.0 * DVec3::new((0.37 * x).sin(), (0.91 * x).cos(), (0.53 * x).sin());
                }
            }
            s.step();
            check(s);
        }
    }

    fn bits<'a>(v: impl IntoIterator<Item = &'a f64>) -> Vec<u64> {
        v.into_iter().map(|x| x.to_bits()).collect()
    }

    fn vec_bits(v: &[DVec3]) -> Vec<u64> {
        bits(&v.iter().flat_map(|x| x.to_array()).collect::<Vec<_>>())
    }

    /// `listed` gives what a serial filter gives, across its chunks.
    #[test]
    fn listed_gives_the_indices_of_a_filter_in_order() {
        let v: Vec<u32> = (0..5 * MIN_LEN as u32 + 17)
            .map(|k| k.wrapping_mul(2_654_435_761) % 97)
            .collect();
        let keep = |k: usize, x: &u32| *x < 5 && k % 3 != 1;
        let want: Vec<usize> = (0..v.len()).filter(|&k| keep(k, &v[k])).collect();
        assert!(
            want.len() > 50 && want[want.len() - 1] > 4 * MIN_LEN,
            "{want:?}"
        );
        let (mut parts, mut out) = (Vec::new(), vec![7]);
        listed(&v, keep, &mut parts, &mut out);
        assert_eq!(out, want);
        // Again, into the lists of the first call.
        listed(&v[..3 * MIN_LEN], keep, &mut parts, &mut out);
        assert_eq!(
            out,
            want.iter()
                .copied()
                .filter(|&k| k < 3 * MIN_LEN)
                .collect::<Vec<_>>()
        );
    }

    /// The profiling examples' table: a line per stage, in the order of
    /// the names, each its time over the element-steps in ns.
    #[test]
    fn stage_times_per_element_step_are_listed_by_name() {
        let mut t = StageTimers::default();
        t.total[stage::GATHER] = Duration::from_millis(3);
        let text = t.per_element_step(2e6);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), STAGE_NAMES.len());
        assert_eq!(
            lines[stage::GATHER],
            "        element gather:     1.50 ns/element-step"
        );
        assert_eq!(lines[0], "            kick+drift:     0.00 ns/element-step");
    }

    /// After a plastic return (the yielded elements gathered in full, the
    /// change of their neighbours' forces added) and after fracture (the
    /// changed pairs' elements gathered) every element has the stress and
    /// bonded trace of a full gather of its pairs, bit for bit, and its
    /// force and torque to within rounding of the terms it sums; step after
    /// step, with few and with many elements yielding, in 3D and in plane
    /// strain. (The changes are added to the gathered sums, so a force may
    /// differ in its last bits; by no more than 10⁻¹² of the sum of the
    /// sizes of its terms.)
    #[test]
    fn partial_regathers_match_a_full_gather() {
        for lattice in [Lattice::Fcc, Lattice::Hexagonal] {
            let mut s = rock_with(lattice, [false; 3]);
            let n = s.elements.len();
            let (mut few, mut many) = (0, 0);
            drive(&mut s, |s| {
                let step = s.steps;
                let yielded = s.ws.plastic.iter().filter(|p| p.is_some()).count();
                // Few: under one element in 16 (where the return once
                // changed its method; both shares are still to be covered).
                if yielded > 0 && yielded * 16 < n {
                    few += 1;
                } else if yielded * 16 >= n {
                    many += 1;
                }
                let e = &s.elements;
                let stress: Vec<f64> = e.stress.iter().flat_map(|x| x.0).collect();
                let before = (bits(&stress), e.force.clone(), e.torque.clone());
                let trace = bits(&e.bond_trace);
                // Each element's sums of the sizes of its force and torque
                // terms.
                let (p, ws) = (&s.pairs, &s.ws);
                let size = |k: usize| {
                    let (mut f, mut m) = (0.0, 0.0);
                    for &c in &ws.inc[ws.inc_start[k] as usize..ws.inc_start[k + 1] as usize] {
                        let q = (c >> 1) as usize;
                        let (t, r) = (
                            p.tau_i[q].length() + p.tau_j[q].length(),
                            p.rvec[q].length(),
                        );
                        f += p.area[q] * (p.sigma_i[q].abs() + p.sigma_j[q].abs() + t);
                        m += weights(p).of(c) * r * t;
                    }
                    (f, m)
                };
                let sizes: Vec<(f64, f64)> = (0..n).map(size).collect();
                let all: Vec<usize> = (0..n).collect();
                s.gather_stress_force(Gather::Only(&all));
                let e = &s.elements;
                let stress: Vec<f64> = e.stress.iter().flat_map(|x| x.0).collect();
                assert_eq!(before.0, bits(&stress), "stress, step {step}");
                assert_eq!(trace, bits(&e.bond_trace), "bonded trace, step {step}");
                for (k, &(f, m)) in sizes.iter().enumerate() {
                    let (df, dm) = (before.1[k] - e.force[k], before.2[k] - e.torque[k]);
                    assert!(
                        df.length() <= 1e-12 * f && dm.length() <= 1e-12 * m,
                        "{lattice:?}, step {step}, element {k}: force off by {df}, torque \
                         by {dm}, of terms summing to {f:e} N and {m:e} N·m"
                    );
                }
            });
            assert!(
                few > 0 && many > 0,
                "{lattice:?}: steps with few yielded: {few}, with many: {many}"
            );
            assert!(s.broken_pairs > 0, "{lattice:?}: no bond broke");
        }
    }

    /// The step's gather as a sweep over the pairs gives the bits of the
    /// gather over the elements' incidences, in 3D and in plane strain, in
    /// any number of ranges, with bonds breaking and contacts; and with the
    /// last third of the pairs taken as appended by the search ("cut"), so
    /// that the ranges list those pairs instead of sweeping them.
    #[test]
    fn the_pair_sweep_gives_the_bits_of_the_element_gather() {
        for lattice in [Lattice::Fcc, Lattice::Hexagonal] {
            let run = |parts: usize, cut: bool| {
                let mut s = rock_with(lattice, [false; 3]);
                let plane = lattice == Lattice::Hexagonal;
                assert_eq!(s.dimension == Dimension::PlaneStrain, plane);
                s.ws.sweep_parts = Some(parts);
                let mut out = Vec::new();
                let mut listed = 0;
                drive(&mut s, |s| {
                    listed += s.ws.tails.iter().map(Vec::len).sum::<usize>();
                    if cut {
                        s.ws.sorted = s.ws.sorted.min(2 * s.pairs.len() / 3);
                    }
                    let e = &s.elements;
                    let stress: Vec<f64> = e.stress.iter().flat_map(|x| x.0).collect();
                    out.push((
                        bits(&stress),
                        vec_bits(&e.force),
                        vec_bits(&e.torque),
                        bits(&e.bond_trace),
                    ));
                });
                (out, s.broken_pairs, s.contacts, listed)
            };
            let (want, broken, contacts, _) = run(0, false);
            assert!(
                broken > 0 && contacts > 0,
                "{lattice:?}: {broken} broken, {contacts} contacts"
            );
            for (parts, cut) in [(1, false), (2, false), (5, false), (2, true), (5, true)] {
                let (got, _, _, listed) = run(parts, cut);
                assert_eq!(
                    listed > 0,
                    cut,
                    "{lattice:?}, {parts} ranges: {listed} listed"
                );
                for (step, (a, b)) in want.iter().zip(&got).enumerate() {
                    assert!(
                        a == b,
                        "{lattice:?}, {parts} ranges, cut {cut}: step {step} differs"
                    );
                }
            }
        }
    }

    /// A rebuild of the contact search keeps, unchanged and in order, every
    /// bond and every pair it finds again; drops the contacts it does not;
    /// and appends each pair it finds that did not exist, once. In a free
    /// box and in one periodic along x and y, where pairs across the faces
    /// differ by their image alone.
    #[test]
    fn a_search_rebuild_keeps_found_pairs_and_adds_only_new_ones() {
        for periodic in [[false; 3], [true, true, false]] {
            search_rebuild_in(periodic);
        }
    }

    fn search_rebuild_in(periodic: [bool; 3]) {
        let mut s = rock_in(periodic);
        drive(&mut s, |_| {});
        let key = |i: u32, j: u32, im: [i8; 3]| {
            if i < j {
                (i, j, im)
            } else {
                (j, i, im.map(|v| -v))
            }
        };
        let keys = |p: &Pairs| -> Vec<_> {
            (0..p.len())
                .map(|k| key(p.i[k], p.j[k], p.image_of(k)))
                .collect()
        };
        // Move the second element of a contact out of its reach, to just
        // beyond the element farthest along x, which it had no pair with.
        let before = s.pairs.clone();
        let far = (0..before.len())
            .find(|&k| before.state[k] == PairState::Contact)
            .expect("the drive leaves contacts");
        let moved = before.j[far] as usize;
        let e = &s.elements;
        let last = (0..e.len())
            .max_by(|&a, &b| e.pos[a].x.total_cmp(&e.pos[b].x))
            .unwrap();
        let to = e.pos[last] + DVec3::new(e.size[last], 0.0, 0.0);
        s.elements.pos[moved] = to;
        // What the search finds now.
        let found = s.search_pairs();
        s.pos_at_search.clear();
        s.update_contacts();
        let (old, new) = (keys(&before), keys(&s.pairs));
        let kept: Vec<usize> = (0..before.len())
            .filter(|&k| before.state[k] == PairState::Bonded || found.contains(&old[k]))
            .collect();
        assert!(kept.len() < before.len(), "nothing was dropped");
        assert!(!kept.contains(&far));
        for (m, &k) in kept.iter().enumerate() {
            assert_eq!(new[m], old[k], "pair {m}");
            assert_eq!(s.pairs.state[m], before.state[k]);
            assert_eq!(s.pairs.sigma_i[m].to_bits(), before.sigma_i[k].to_bits());
            assert_eq!(s.pairs.tau_j[m], before.tau_j[k]);
        }
        let added: Vec<_> = found.iter().filter(|f| !old.contains(f)).collect();
        assert!(added
            .iter()
            .any(|f| f.0 as usize == moved || f.1 as usize == moved));
        assert_eq!(new.len(), kept.len() + added.len());
        for (m, f) in added.iter().enumerate() {
            assert_eq!(&new[kept.len() + m], *f);
            assert_eq!(s.pairs.state[kept.len() + m], PairState::Contact);
        }
        let mut unique = new.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), new.len(), "a pair is listed twice");
    }

    /// The plastic return in any number of runs gives the bits of one run
    /// after another, in a box and across a periodic boundary (whose pairs
    /// leave their ends to the work after the runs); run last first, any
    /// run that took what another makes would change it.
    #[test]
    fn the_plastic_return_in_runs_gives_the_bits_of_one_run() {
        for periodic in [[false; 3], [true, false, false]] {
            let cases = [(1, false), (2, false), (5, true), (64, true)];
            let runs: Vec<Vec<u64>> = (cases.into_iter())
                .map(|(runs, backwards)| {
                    let mut s = rock_in(periodic);
                    s.ws.return_runs = Some(runs);
                    s.ws.return_backwards = backwards;
                    drive(&mut s, |_| {});
                    let yielded = s.elements.plastic_strain.iter().filter(|&&e| e > 0.0);
                    assert!(yielded.count() > 64);
                    let (e, p) = (&s.elements, &s.pairs);
                    let mut out = vec_bits(&e.pos);
                    out.extend(vec_bits(&e.vel));
                    out.extend(vec_bits(&e.omega));
                    out.extend(vec_bits(&p.tau_i));
                    out.extend(vec_bits(&p.tau_j));
                    out.extend(bits(p.sigma_i.iter().chain(&p.sigma_j)));
                    out.extend(bits(&[s.energy.plastic]));
                    out
                })
                .collect();
            for (k, run) in runs.iter().enumerate().skip(1) {
                assert!(run == &runs[0], "case {k} in {periodic:?}");
            }
        }
    }

    /// The fracture stage nucleates exactly the bonds whose Drucker–Prager
    /// equivalent stress of the pair tensor reaches their strength (F24,
    /// F25), with σ_eq and the mean stress bit for bit as the formulas give
    /// them: in a chunk where most pairs are contacts (whose bonds' stresses
    /// are worked out in lanes of their own) as in chunks of mostly bonds.
    #[test]
    fn fracture_nucleates_the_bonds_at_their_strength() {
        use rand::{Rng, SeedableRng};
        let mut s = rock_in([false; 3]);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for st in s.elements.stress.iter_mut() {
            *st = Sym(std::array::from_fn(|_| rng.gen_range(-1.0..1.0) * 15e6));
        }
        // The first chunk three pairs in four contacts, the others one in
        // eight.
        let np = s.pairs.len();
        assert!(np > 3 * CHUNK);
        for k in 0..np {
            if (k < CHUNK && k % 4 != 0) || k % 8 == 7 {
                s.pairs.state[k] = PairState::Contact;
            }
        }
        // Into a list that held something; then again, into the chunks'
        // lists of the first call (without an incubation time the check
        // changes nothing).
        let mut found = vec![(7, 0.0, 0.0, 0.0)];
        s.fracture_candidates(&mut found);
        let mut again = Vec::new();
        s.fracture_candidates(&mut again);
        assert_eq!(again, found);
        let dp = s.materials[0].fracture.clone().expect("a brittle rock");
        let (e, p) = (&s.elements, &s.pairs);
        let expected: Vec<(usize, f64, f64, f64)> = (0..np)
            .filter(|&k| p.state[k] == PairState::Bonded)
            .filter_map(|k| {
                let (i, j) = (p.i[k] as usize, p.j[k] as usize);
                let tp = crate::fracture::drucker_prager::pair_tensor(
                    &e.stress[i],
                    &e.stress[j],
                    p.q_i[k],
                    p.q_j[k],
                );
                let seq = dp.equivalent_stress(&tp);
                let sc = dp.compressive_strength * p.strength[k];
                (seq >= sc).then_some((k, seq, tp.mean(), s.time + s.dt))
            })
            .collect();
        let all_bits = |v: &[(usize, f64, f64, f64)]| -> Vec<(usize, u64, u64, u64)> {
            (v.iter())
                .map(|&(k, a, b, c)| (k, a.to_bits(), b.to_bits(), c.to_bits()))
                .collect()
        };
        assert_eq!(all_bits(&found), all_bits(&expected));
        let first = found.iter().filter(|f| f.0 < CHUNK).count();
        assert!(
            first > 5 && found.len() - first > 50,
            "{first} of {}",
            found.len()
        );
    }
}
