//! Inner loops of the step over chunks of pairs, written so that the
//! compiler vectorizes them across pairs.
//!
//! Each kernel first gathers what it needs of the two elements of every
//! pair in the chunk into small local arrays (the only indirect loads), then
//! runs a branch-free loop over the chunk that does the arithmetic. The loop
//! is compiled three times: for the portable baseline and, on x86-64, for
//! AVX2 and for AVX-512F (the best the CPU has is chosen at run time). All
//! are the same IEEE operations in the same order (no fused multiply–add),
//! so every version gives the same bits, and the
//! results do not depend on the number of threads (each pair is computed
//! alone).

use crate::kinetics::incubation::{ring, set_ring, StepClock, WindowRows, SLOTS};
use crate::law::elastic::{tangential_split, SideParams};
use crate::loading::Cell;
use crate::material::ElasticConstants;
use crate::math::Sym;
use crate::state::PairState;
use glam::DVec3;
use std::sync::atomic::{AtomicU8, Ordering};

/// Pairs per chunk: the unit of the kernels and of the parallel split.
pub const CHUNK: usize = 256;

/// Lanes of one chunk that a kernel gathers its inputs into, at most.
const LANES: usize = 12;

/// The lanes of a kernel's gathered inputs.
type Lanes = [[f64; CHUNK]; LANES];

thread_local! {
    /// Each thread's lanes, kept from call to call: local arrays would be
    /// zeroed at every call (up to 24 KiB a chunk; `memset` was 1.4–2.7%
    /// of a step's samples in `perf`), and every lane a kernel reads it
    /// has written in the same call.
    static SCRATCH: std::cell::Cell<Option<Box<Lanes>>> = const { std::cell::Cell::new(None) };
}

/// This thread's lanes, lent to a kernel for one call (allocated at a
/// thread's first call, or again after a call that panicked). The loops
/// run in the kernel's own body, built for its instruction set; a closure
/// passed to the thread-local's accessor would be built for the baseline.
struct Scratch(Option<Box<Lanes>>);

impl Scratch {
    #[inline(always)]
    fn lend() -> Scratch {
        let lanes = SCRATCH.with(std::cell::Cell::take);
        Scratch(Some(
            lanes.unwrap_or_else(|| Box::new([[0.0; CHUNK]; LANES])),
        ))
    }

    #[inline(always)]
    fn lanes(&mut self) -> &mut Lanes {
        self.0.as_mut().expect("lent until dropped")
    }
}

/// Give this thread its kernels' lanes now, if it has none: a thread
/// otherwise takes them (24 KiB, once) at its first kernel call, which in
/// a pool may come at any step (for a caller that counts allocations).
pub fn prepare_thread() {
    drop(Scratch::lend());
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let lanes = self.0.take();
        SCRATCH.with(|s| s.set(lanes));
    }
}

/// The instruction sets the kernels are compiled for, in increasing order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
#[repr(u8)]
pub enum Simd {
    /// The portable baseline of the build target.
    Baseline = 0,
    /// x86-64 with AVX2.
    Avx2 = 1,
    /// x86-64 with AVX-512F.
    Avx512 = 2,
}

impl Simd {
    /// Its name: "baseline", "avx2" or "avx512".
    pub fn name(self) -> &'static str {
        match self {
            Simd::Baseline => "baseline",
            Simd::Avx2 => "avx2",
            Simd::Avx512 => "avx512",
        }
    }
}

static LIMIT: AtomicU8 = AtomicU8::new(Simd::Avx512 as u8);

/// Run no version above `level` even where the CPU has more (for tests that
/// compare the versions; `Simd::Avx512` lifts the limit).
pub fn limit_simd(level: Simd) {
    LIMIT.store(level as u8, Ordering::Relaxed);
}

/// The version of the kernels that runs: the best the CPU has, within the
/// limit of [`limit_simd`].
pub fn simd_level() -> Simd {
    let limit = LIMIT.load(Ordering::Relaxed);
    #[cfg(target_arch = "x86_64")]
    {
        if limit >= Simd::Avx512 as u8 && std::arch::is_x86_feature_detected!("avx512f") {
            return Simd::Avx512;
        }
        if limit >= Simd::Avx2 as u8 && std::arch::is_x86_feature_detected!("avx2") {
            return Simd::Avx2;
        }
    }
    let _ = limit;
    Simd::Baseline
}

/// A public kernel `$name` that runs `$imp` compiled for AVX-512F or AVX2
/// when the CPU has it, and for the baseline otherwise (`$imp` is
/// `#[inline(always)]`, so each version is a copy of it built for its
/// instruction set).
macro_rules! kernel {
    ($(#[$doc:meta])* $name:ident => $imp:ident ($($arg:ident: $ty:ty),* $(,)?)) => {
        $(#[$doc])*
        pub fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            let level = simd_level();
            #[cfg(target_arch = "x86_64")]
            if level == Simd::Avx512 {
                #[target_feature(enable = "avx512f")]
                unsafe fn avx512($($arg: $ty),*) {
                    $imp($($arg),*)
                }
                // SAFETY: the CPU has AVX-512F (checked just above).
                return unsafe { avx512($($arg),*) };
            }
            #[cfg(target_arch = "x86_64")]
            if level == Simd::Avx2 {
                #[target_feature(enable = "avx2")]
                unsafe fn avx2($($arg: $ty),*) {
                    $imp($($arg),*)
                }
                // SAFETY: the CPU has AVX2 (checked just above).
                return unsafe { avx2($($arg),*) };
            }
            $imp($($arg),*)
        }
    };
}

/// The unit normal of a pair from its centre vector and length (the only
/// way it is worked out, so it has the same bits wherever it is needed).
#[inline(always)]
pub(crate) fn unit(rvec: DVec3, r: f64) -> DVec3 {
    rvec * (1.0 / r)
}

/// The side weights S q⁰/r⁰ of the volumetric and Love sums, worked out
/// from the pairs' areas and contact-point distances (r⁰ = q⁰_ij + q⁰_ji)
/// where they are needed, with the arithmetic that once stored them.
#[derive(Clone, Copy)]
pub struct Weights<'a> {
    /// Contact areas.
    pub area: &'a [f64],
    /// q⁰_ij.
    pub q_i: &'a [f64],
    /// q⁰_ji.
    pub q_j: &'a [f64],
}

impl Weights<'_> {
    /// Both sides' weights of pair `q`: S q⁰_ij / r⁰ and S q⁰_ji / r⁰.
    #[inline(always)]
    pub fn sides(&self, q: usize) -> (f64, f64) {
        let c = 2 * q as u32;
        (self.of(c), self.of(c + 1))
    }

    /// The weight of incidence `c` (pair × 2 + side).
    #[inline(always)]
    pub fn of(&self, c: u32) -> f64 {
        let q = (c >> 1) as usize;
        let (a, qi, qj) = (self.area[q], self.q_i[q], self.q_j[q]);
        let side = if c & 1 == 1 { qj } else { qi };
        a * side / (qi + qj)
    }
}

/// Inputs of the pair-kinematics kernel for one chunk of pairs.
pub struct KinematicsIn<'a> {
    /// Element positions.
    pub pos: &'a [DVec3],
    /// Element angular velocities.
    pub omega: &'a [DVec3],
    /// Element materials.
    pub material: &'a [u16],
    /// Elastic constants per material.
    pub consts: &'a [ElasticConstants],
    /// The periodic cell (image offsets).
    pub cell: &'a Cell,
    /// Time step [s].
    pub dt: f64,
    /// First elements of the chunk's pairs.
    pub i: &'a [u32],
    /// Second elements.
    pub j: &'a [u32],
    /// Periodic images (empty where every pair's is [0, 0, 0]).
    pub image: &'a [[i8; 3]],
    /// q⁰_ij.
    pub q_i: &'a [f64],
    /// q⁰_ji.
    pub q_j: &'a [f64],
    /// Contact areas.
    pub area: &'a [f64],
}

/// State of the chunk's pairs that the kernel updates in place.
pub struct KinematicsOut<'a> {
    /// Tangential stress, side i.
    pub tau_i: &'a mut [DVec3],
    /// Tangential stress, side j (`None` where the sides are one, when
    /// side i's serves both: [`crate::state::Pairs::two_sided`]).
    pub tau_j: Option<&'a mut [DVec3]>,
    /// Centre-to-centre vector of the last step, replaced by the new one.
    pub rvec: &'a mut [DVec3],
    /// Δr (output).
    pub dr: &'a mut [f64],
    /// The new length (output; the length of the last step is that of
    /// `rvec`'s old vector, the same bits).
    pub r: &'a mut [f64],
    /// Energy of the tangential equalization of unequal sides over the
    /// chunk (added to, as its [`chunk_sum`]; `None` where it is not booked:
    /// without plasticity).
    pub de: Option<&'a mut f64>,
}

kernel! {
    /// Stage 3 for one chunk: pair kinematics, objective rotation of the
    /// stored shear (F7), slip of the contact point (F5, F6) and the
    /// tangential split (F12).
    pair_kinematics => kinematics_impl(inp: &KinematicsIn, out: KinematicsOut)
}

#[inline(always)]
fn kinematics_impl(inp: &KinematicsIn, out: KinematicsOut) {
    // A loop for each case, so that without the energy buffer its
    // arithmetic is gone, and with one side so is side j's (one side has
    // nothing to equalize).
    match (out.de.is_some(), out.tau_j.is_some()) {
        (true, true) => kinematics_loop::<true, true>(inp, out),
        (false, true) => kinematics_loop::<false, true>(inp, out),
        (_, false) => kinematics_loop::<false, false>(inp, out),
    }
}

/// The loop of [`pair_kinematics`], with the energy of equalizing unequal
/// sides booked if `BOOK`, and side j's shear carried apart if `TWO`
/// (otherwise side i's is both sides').
#[inline(always)]
fn kinematics_loop<const BOOK: bool, const TWO: bool>(inp: &KinematicsIn, out: KinematicsOut) {
    let len = out.tau_i.len();
    assert!(len <= CHUNK);
    let (pi, pj) = (&inp.i[..len], &inp.j[..len]);
    let img = (!inp.image.is_empty()).then(|| &inp.image[..len]);
    let (qi, qj, area) = (&inp.q_i[..len], &inp.q_j[..len], &inp.area[..len]);
    let KinematicsOut {
        tau_i,
        tau_j,
        rvec,
        dr,
        r,
        de,
    } = out;
    let (tau_j, rvec, dr, r) = (
        &mut tau_j.unwrap_or_default()[..if TWO { len } else { 0 }],
        &mut rvec[..len],
        &mut dr[..len],
        &mut r[..len],
    );
    let mut scratch = Scratch::lend();
    let lanes = scratch.lanes();
    // Gather: the new centre vectors, both spins and both shear moduli.
    let [d0, d1, d2, wi0, wi1, wi2, wj0, wj1, wj2, gi, gj, booked] = lanes;
    let (d, wi, wj) = ([d0, d1, d2], [wi0, wi1, wi2], [wj0, wj1, wj2]);
    for l in 0..len {
        let (i, j) = (pi[l] as usize, pj[l] as usize);
        let mut x = inp.pos[j] - inp.pos[i];
        if let Some(im) = img.map(|img| img[l]).filter(|&im| im != [0, 0, 0]) {
            x += inp.cell.image_offset(im);
        }
        let (oi, oj) = (inp.omega[i], inp.omega[j]);
        for c in 0..3 {
            d[c][l] = x[c];
            wi[c][l] = oi[c];
            wj[c][l] = oj[c];
        }
    }
    if let [one] = inp.consts {
        gi[..len].fill(one.g);
        gj[..len].fill(one.g);
    } else {
        for l in 0..len {
            gi[l] = inp.consts[inp.material[pi[l] as usize] as usize].g;
            gj[l] = inp.consts[inp.material[pj[l] as usize] as usize].g;
        }
    }
    let dt = inp.dt;
    for l in 0..len {
        let rnew = DVec3::new(d[0][l], d[1][l], d[2][l]);
        let om_i = DVec3::new(wi[0][l], wi[1][l], wi[2][l]);
        let om_j = DVec3::new(wj[0][l], wj[1][l], wj[2][l]);
        let rold = rvec[l];
        let r_new = rnew.length();
        // The length and normal of the last step.
        let r_old = rold.length();
        let (n_old, n_new) = (unit(rold, r_old), unit(rnew, r_new));
        // F7: carry the stored shear with the pair's rotation (one rotation
        // for both sides), then the mean twist about the new normal, then
        // drop any normal residue.
        let kx = n_old.cross(n_new);
        let c = n_old.dot(n_new);
        let kc = kx * (1.0 / (1.0 + c));
        let phi = 0.5 * (om_i + om_j).dot(n_new) * dt;
        let p2 = phi * phi;
        let (cp, sp_) = (1.0 - 0.5 * p2, phi * (1.0 - p2 / 6.0));
        let carry = |t: DVec3| -> DVec3 {
            let a = c * t + kx.cross(t) + kc * kx.dot(t);
            let b = cp * a + sp_ * n_new.cross(a);
            b - b.dot(n_new) * n_new
        };
        let a = carry(tau_i[l]);
        let b = if TWO { carry(tau_j[l]) } else { a };
        // F5/F6: slip of the contact point. The contact-point distances
        // scale with the current length, so the rotation term is
        // dt (q_i ω_i + q_j ω_j) × r_mid / r⁰.
        let (q_i, q_j) = (qi[l], qj[l]);
        let rmid = 0.5 * (rold + rnew);
        let rot = (dt / (q_i + q_j)) * (q_i * om_i + q_j * om_j).cross(rmid);
        let du = rnew - rold - rot;
        let dl = du - du.dot(n_new) * n_new;
        let sp = SideParams::new(gi[l], gj[l], 0.0, 0.0, q_i, q_j);
        // Sides left unequal (by a one-sided plastic correction, or by two
        // moduli) are pulled together by the split; the energy that takes is
        // booked as plastic.
        let (ea, eb) = tangential_split(a, b, DVec3::ZERO, &sp);
        let u = |q: f64, g: f64, t: DVec3| area[l] * q / (4.0 * g) * t.length_squared();
        let lost = u(q_i, sp.g_i, a) + u(q_j, sp.g_j, b) - u(q_i, sp.g_i, ea) - u(q_j, sp.g_j, eb);
        let (ta, tb) = tangential_split(a, b, dl, &sp);
        tau_i[l] = ta;
        if TWO {
            tau_j[l] = tb;
        }
        rvec[l] = rnew;
        dr[l] = r_new - r_old;
        r[l] = r_new;
        if BOOK {
            booked[l] = if a != b { lost } else { 0.0 };
        }
    }
    if let (true, Some(de)) = (BOOK, de) {
        *de += chunk_sum(&booked[..len]);
    }
}

/// The sum of a chunk's per-pair values in a fixed order (eight running
/// sums over the values in turn, then those eight in order), so that it is
/// the same for any thread count and vectorizes.
#[inline(always)]
pub fn chunk_sum(v: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let mut blocks = v.chunks_exact(8);
    for b in &mut blocks {
        for (a, x) in acc.iter_mut().zip(b) {
            *a += x;
        }
    }
    for (a, x) in acc.iter_mut().zip(blocks.remainder()) {
        *a += x;
    }
    acc.iter().sum()
}

/// Inputs of the normal split (F11) for one chunk of pairs.
pub struct NormalIn<'a> {
    /// Mean-stress increment per element.
    pub dm: &'a [f64],
    /// Element materials.
    pub material: &'a [u16],
    /// Elastic constants per material.
    pub consts: &'a [ElasticConstants],
    /// First elements of the chunk's pairs.
    pub i: &'a [u32],
    /// Second elements.
    pub j: &'a [u32],
    /// q⁰_ij.
    pub q_i: &'a [f64],
    /// q⁰_ji.
    pub q_j: &'a [f64],
    /// Normal stress before the step, side i.
    pub sigma_i: &'a [f64],
    /// Normal stress before the step, side j.
    pub sigma_j: &'a [f64],
    /// Δr.
    pub dr: &'a [f64],
    /// With unequal sides possible (plasticity): each element's bond mean
    /// stress and the pair areas, for the energy of pulling the sides
    /// together.
    pub equalize: Option<(&'a [f64], &'a [f64])>,
    /// With the pairs' states: `sigma` holds each pair's current length on
    /// entry, and r σ for a bond and 0 for any other pair on return
    /// instead of σ (the mean corrector's addends).
    pub bond_lengths: Option<&'a [PairState]>,
}

kernel! {
    /// The normal split of every pair of a chunk as a bond: the common
    /// normal stress `sigma` after the step and, with
    /// [`NormalIn::equalize`], the elastic energy `lost` by pulling unequal
    /// sides together (0 for equal sides).
    normal_split => normal_impl(inp: &NormalIn, sigma: &mut [f64], lost: &mut [f64])
}

#[inline(always)]
fn normal_impl(inp: &NormalIn, sigma: &mut [f64], lost: &mut [f64]) {
    let len = sigma.len();
    assert!(len <= CHUNK);
    let (pi, pj) = (&inp.i[..len], &inp.j[..len]);
    let (qi, qj) = (&inp.q_i[..len], &inp.q_j[..len]);
    let (si, sj, dr) = (&inp.sigma_i[..len], &inp.sigma_j[..len], &inp.dr[..len]);
    let mut scratch = Scratch::lend();
    let lanes = scratch.lanes();
    // Gather both elements' mean increments and constants (and the
    // lengths, which `sigma` holds on entry with `bond_lengths`).
    let [dmi, dmj, gi, gj, di, dj, mbi, mbj, r, ..] = lanes;
    if inp.bond_lengths.is_some() {
        r[..len].copy_from_slice(sigma);
    }
    for l in 0..len {
        let (i, j) = (pi[l] as usize, pj[l] as usize);
        dmi[l] = inp.dm[i];
        dmj[l] = inp.dm[j];
        if let Some((bond_mean, _)) = inp.equalize {
            mbi[l] = bond_mean[i];
            mbj[l] = bond_mean[j];
        }
    }
    if let [one] = inp.consts {
        // One material (the usual specimen): its constants for every pair.
        gi[..len].fill(one.g);
        gj[..len].fill(one.g);
        di[..len].fill(one.d);
        dj[..len].fill(one.d);
    } else {
        for l in 0..len {
            let (a, b) = (
                &inp.consts[inp.material[pi[l] as usize] as usize],
                &inp.consts[inp.material[pj[l] as usize] as usize],
            );
            gi[l] = a.g;
            gj[l] = b.g;
            di[l] = a.d;
            dj[l] = b.d;
        }
    }
    let side = |l: usize| SideParams::new(gi[l], gj[l], di[l], dj[l], qi[l], qj[l]);
    for l in 0..len {
        let sp = side(l);
        sigma[l] =
            crate::law::elastic::normal_split(si[l], sj[l], dr[l], dmi[l], dmj[l], &sp).sigma;
    }
    if let Some(state) = inp.bond_lengths {
        let (r, state) = (&r[..len], &state[..len]);
        for l in 0..len {
            sigma[l] = if state[l] == PairState::Bonded {
                r[l] * sigma[l]
            } else {
                0.0
            };
        }
    }
    if let Some((_, area)) = inp.equalize {
        let (area, lost) = (&area[..len], &mut lost[..len]);
        for l in 0..len {
            let sp = side(l);
            let (s_i, s_j) = (si[l], sj[l]);
            let eq = crate::law::elastic::normal_split(s_i, s_j, 0.0, 0.0, 0.0, &sp).sigma;
            let u = |q: f64, g: f64, d: f64, s: f64, m: f64| {
                area[l] * q / (4.0 * g) * (s * s - d * s * m)
            };
            let e = u(sp.q_i, sp.g_i, sp.d_i, s_i, mbi[l]) + u(sp.q_j, sp.g_j, sp.d_j, s_j, mbj[l])
                - u(sp.q_i, sp.g_i, sp.d_i, eq, mbi[l])
                - u(sp.q_j, sp.g_j, sp.d_j, eq, mbj[l]);
            lost[l] = if s_i != s_j { e } else { 0.0 };
        }
    }
}

/// What [`contact_law`] reads of one chunk of pairs.
pub struct ContactIn<'a> {
    /// The pairs' states: the law acts on the contacts only.
    pub state: &'a [PairState],
    /// First elements of the chunk's pairs.
    pub i: &'a [u32],
    /// Second elements.
    pub j: &'a [u32],
    /// Element materials.
    pub material: &'a [u16],
    /// Elastic constants per material.
    pub consts: &'a [ElasticConstants],
    /// q⁰_ij (a contact's half reference lengths).
    pub q_i: &'a [f64],
    /// q⁰_ji.
    pub q_j: &'a [f64],
    /// Contact areas.
    pub area: &'a [f64],
    /// Current centre-to-centre vectors.
    pub rvec: &'a [DVec3],
}

/// The stresses of one chunk of pairs that [`contact_law`] replaces (a
/// contact's only), and the energy it dissipates.
pub struct ContactOut<'a> {
    /// Normal stress, side i.
    pub sigma_i: &'a mut [f64],
    /// Normal stress, side j (`None` where the sides are one:
    /// [`crate::state::Pairs::two_sided`]).
    pub sigma_j: Option<&'a mut [f64]>,
    /// Tangential stress after the pair kinematics, side i; the law's on
    /// return.
    pub tau_i: &'a mut [DVec3],
    /// Tangential stress, side j (`None` with `sigma_j`).
    pub tau_j: Option<&'a mut [DVec3]>,
    /// The energy each pair's Coulomb slip dissipates (+0 for a pair that
    /// does not slip and for any other than a contact, so that the sum in
    /// pair order has the bits of the sum over the slips alone).
    pub friction: &'a mut [f64],
}

kernel! {
    /// The contact law (spec §1.11) of the contacts of a chunk: two
    /// half-lengths in series in compression, σ = E_c h / r⁰ with overlap h
    /// < 0 (E_c = r⁰ / (q⁰_ij / E_i + q⁰_ji / E_j)), and nothing in
    /// separation; the mean shear capped at μ |σ| (Coulomb slip, which
    /// dissipates S q/(2G) |τ*|² f (1 − f) per side with f = cap / |τ̄*|).
    /// Every pair of the chunk is worked out as a contact, branch-free,
    /// and only the contacts' results are kept; the other pairs are left
    /// as they are. (For a chunk of mostly contacts: [`contact_stress`] is
    /// the law of one, which the step runs contact by contact elsewhere.)
    contact_law => contact_impl(inp: &ContactIn, out: ContactOut)
}

#[inline(always)]
fn contact_impl(inp: &ContactIn, out: ContactOut) {
    assert_eq!(out.sigma_j.is_some(), out.tau_j.is_some());
    if out.tau_j.is_some() {
        contact_loop::<true>(inp, out)
    } else {
        contact_loop::<false>(inp, out)
    }
}

/// What [`contact_stress`] takes of the materials of a contact's elements
/// i and j: both contact moduli, both friction coefficients and both
/// shear moduli.
#[inline(always)]
pub(crate) fn contact_constants(a: &ElasticConstants, b: &ElasticConstants) -> [f64; 6] {
    [
        a.contact_modulus,
        b.contact_modulus,
        a.friction,
        b.friction,
        a.g,
        b.g,
    ]
}

/// The contact law of one pair of half-lengths q⁰, area, centre vector and
/// sides' shear, between elements of contact moduli `e`, friction
/// coefficients `mu` and shear moduli `g`: its normal stress, both sides'
/// shear and the energy its slip dissipates (+0 where it does not slip).
#[inline(always)]
pub(crate) fn contact_stress(
    (q_i, q_j, area): (f64, f64, f64),
    rvec: DVec3,
    (ti, tj): (DVec3, DVec3),
    [e_i, e_j, mu_i, mu_j, g_i, g_j]: [f64; 6],
) -> (f64, DVec3, DVec3, f64) {
    // In separation nothing; in compression the stress, and the shear
    // scaled to the cap where it slips. (Written with branches, so that a
    // scalar loop skips what it need not work out; the vectorized loop of
    // [`contact_law`] works out all and selects.) h is the overlap of the
    // reference length r⁰.
    let r0 = q_i + q_j;
    let h = rvec.length() - r0;
    if h < 0.0 {
        // Two half-lengths in series.
        let ec = r0 / (q_i / e_i + q_j / e_j);
        let sig = ec * h / r0;
        let mu = 0.5 * (mu_i + mu_j);
        let cap = mu * sig.abs();
        let t = (0.5 * (ti + tj)).length();
        if t > cap {
            let f = if t > 0.0 { cap / t } else { 0.0 };
            // Coulomb slip dissipates τ_new·Δl_slip: with the side
            // compliance q/(2G) that is S q/(2G) |τ*|² f (1 − f) per side
            // (the predictor τ* itself never did work).
            let w = f * (1.0 - f) * area;
            let q_g =
                q_i * ti.length_squared() / (2.0 * g_i) + q_j * tj.length_squared() / (2.0 * g_j);
            (sig, ti * f, tj * f, w * q_g)
        } else {
            (sig, ti, tj, 0.0)
        }
    } else {
        (0.0, DVec3::ZERO, DVec3::ZERO, 0.0)
    }
}

/// The loop of [`contact_law`], with side j's stresses apart if `TWO`
/// (otherwise side i's are both sides').
#[inline(always)]
fn contact_loop<const TWO: bool>(inp: &ContactIn, out: ContactOut) {
    let len = out.sigma_i.len();
    assert!(len <= CHUNK);
    let (state, rvec, area) = (&inp.state[..len], &inp.rvec[..len], &inp.area[..len]);
    let (qi, qj) = (&inp.q_i[..len], &inp.q_j[..len]);
    let ContactOut {
        sigma_i,
        sigma_j,
        tau_i,
        tau_j,
        friction,
    } = out;
    let side = if TWO { len } else { 0 };
    let (sigma_j, tau_i, tau_j, friction) = (
        &mut sigma_j.unwrap_or_default()[..side],
        &mut tau_i[..len],
        &mut tau_j.unwrap_or_default()[..side],
        &mut friction[..len],
    );
    let mut scratch = Scratch::lend();
    let lanes = scratch.lanes();
    // Both elements' contact moduli, friction coefficients and shear moduli.
    let [ei, ej, mi, mj, gi, gj, ..] = lanes;
    if let [one] = inp.consts {
        let six = [&mut *ei, &mut *ej, &mut *mi, &mut *mj, &mut *gi, &mut *gj];
        for (lane, v) in six.into_iter().zip(contact_constants(one, one)) {
            lane[..len].fill(v);
        }
    } else {
        let (pi, pj) = (&inp.i[..len], &inp.j[..len]);
        for l in 0..len {
            let (a, b) = (
                &inp.consts[inp.material[pi[l] as usize] as usize],
                &inp.consts[inp.material[pj[l] as usize] as usize],
            );
            let c = contact_constants(a, b);
            (ei[l], ej[l], mi[l], mj[l], gi[l], gj[l]) = (c[0], c[1], c[2], c[3], c[4], c[5]);
        }
    }
    for l in 0..len {
        let (ti, tj) = (tau_i[l], if TWO { tau_j[l] } else { tau_i[l] });
        let c = [ei[l], ej[l], mi[l], mj[l], gi[l], gj[l]];
        let (s, a, b, e) = contact_stress((qi[l], qj[l], area[l]), rvec[l], (ti, tj), c);
        // Every pair's values stored, the old ones where it is no contact
        // (a select rather than a branch, so that the loop vectorizes).
        let contact = state[l] == PairState::Contact;
        sigma_i[l] = if contact { s } else { sigma_i[l] };
        tau_i[l] = if contact { a } else { tau_i[l] };
        if TWO {
            sigma_j[l] = if contact { s } else { sigma_j[l] };
            tau_j[l] = if contact { b } else { tau_j[l] };
        }
        friction[l] = if contact { e } else { 0.0 };
    }
}

/// Inputs of the element gather: the incidence lists and the pair state
/// after the step's stress update.
pub struct GatherIn<'a> {
    /// CSR incidence: start of each element's list.
    pub inc_start: &'a [u32],
    /// CSR incidence: pair index × 2 + side (0 = i, 1 = j).
    pub inc: &'a [u32],
    /// Side weights S q⁰/r⁰.
    pub w: Weights<'a>,
    /// Contact areas.
    pub area: &'a [f64],
    /// Current centre-to-centre vectors (their lengths are the current
    /// lengths).
    pub rvec: &'a [DVec3],
    /// Normal stress, side i.
    pub sigma_i: &'a [f64],
    /// Normal stress, side j.
    pub sigma_j: &'a [f64],
    /// Tangential stress, side i.
    pub tau_i: &'a [DVec3],
    /// Tangential stress, side j.
    pub tau_j: &'a [DVec3],
    /// Pair states.
    pub state: &'a [PairState],
}

/// What an element gathers from its pairs (before the division by its
/// volume).
#[derive(Clone, Copy, Debug, Default)]
pub struct ElementSums {
    /// Σ w r sym(n ⊗ t) over the element's sides (the Love sum).
    pub love: Sym,
    /// Σ of the pair forces on the element.
    pub force: DVec3,
    /// Σ of their torques about its centre.
    pub torque: DVec3,
    /// Σ w r n·t over its bonded sides.
    pub bonded_trace: f64,
}

impl ElementSums {
    /// The sums from sums of the terms before their factors ½: the force,
    /// the torque, the Love sum's diagonal and its doubled off-diagonal yz,
    /// xz, xy (a product by ½ is exact away from the subnormal range, so
    /// these have the bits of sums of the halved terms).
    #[inline(always)]
    pub fn halved(force: DVec3, torque: DVec3, diag: DVec3, off: DVec3, bonded_trace: f64) -> Self {
        let off = 0.5 * off;
        ElementSums {
            love: Sym([diag.x, diag.y, diag.z, off.x, off.y, off.z]),
            force: 0.5 * force,
            torque: 0.5 * torque,
            bonded_trace,
        }
    }
}

/// The Love term of one side, w r sym(n ⊗ (σ n + τ)), before the factor
/// ½ of its off-diagonal part: its diagonal, and its doubled yz, xz, xy.
#[inline(always)]
fn love_term(qcs: f64, nn: DVec3, s: f64, t: DVec3) -> (DVec3, DVec3) {
    let (a, b) = (qcs * nn, s * nn + t);
    let off = DVec3::new(
        a.y * b.z + a.z * b.y,
        a.x * b.z + a.z * b.x,
        a.x * b.y + a.y * b.x,
    );
    (a * b, off)
}

/// Stage 8 for element `k`: its Love sum, force, torque and bonded trace
/// over its incidences, in the order of its incidence list, with the
/// tractions σ n + τ of both sides worked out from the pair stresses.
///
/// A scalar loop, built for the baseline only: its AVX2 and AVX-512 builds
/// measured slower, and so did vectorizing it across incidences or across
/// elements (the indirect loads cost more than the arithmetic saves).
#[inline]
pub fn element_sums(inp: &GatherIn, k: usize) -> ElementSums {
    let np = inp.area.len();
    let (w, rvec, area) = (inp.w, &inp.rvec[..np], inp.area);
    let (si, sj) = (&inp.sigma_i[..np], &inp.sigma_j[..np]);
    let (taui, tauj, state) = (&inp.tau_i[..np], &inp.tau_j[..np], &inp.state[..np]);
    // The factors ½ of the force, the torque and the Love sum's off-diagonal
    // terms are taken once, at the end (`ElementSums::halved`).
    let (mut force, mut torque) = (DVec3::ZERO, DVec3::ZERO);
    let (mut diag, mut off) = (DVec3::ZERO, DVec3::ZERO);
    let mut bonded_trace = 0.0;
    for &c in &inp.inc[inp.inc_start[k] as usize..inp.inc_start[k + 1] as usize] {
        let q = (c >> 1) as usize;
        let side_j = c & 1 == 1;
        let r = rvec[q].length();
        let nn = unit(rvec[q], r);
        let (ti, tj) = (taui[q], tauj[q]);
        // Current contact-point distance times area: w r.
        let qcs = w.of(c) * r;
        // Force on i is S (σ̄ n + τ̄) with the sides' means; on j its
        // opposite. Its torque about either centre is q n × S τ̄ (n × n = 0).
        let tsum = ti + tj;
        let s_area = if side_j { -area[q] } else { area[q] };
        force += s_area * ((si[q] + sj[q]) * nn + tsum);
        torque += qcs * nn.cross(tsum);
        let (s, t) = if side_j { (sj[q], tj) } else { (si[q], ti) };
        let (d, o) = love_term(qcs, nn, s, t);
        diag += d;
        off += o;
        if state[q] == PairState::Bonded {
            bonded_trace += d.x + d.y + d.z;
        }
    }
    ElementSums::halved(force, torque, diag, off, bonded_trace)
}

/// Pairs per block of the gather's pair sweep ([`pair_terms`]).
pub const SWEEP: usize = 64;

/// What each pair of a block adds to the sums of [`element_sums`] of its two
/// elements, before the factors ½ (one column per pair).
#[derive(Clone, Debug)]
pub struct PairTerms {
    /// The force term of side i, S ((σ_i + σ_j) n + τ_i + τ_j) (side j
    /// adds its opposite).
    pub force: [[f64; SWEEP]; 3],
    /// The torque terms of sides i and j, w r n × (τ_i + τ_j).
    pub torque: [[[f64; SWEEP]; 3]; 2],
    /// The Love terms of sides i and j: the diagonal, then the doubled
    /// off-diagonal yz, xz, xy.
    pub love: [[[f64; SWEEP]; 6]; 2],
    /// The bonded-trace terms of sides i and j: the trace of the Love term
    /// for a bond, 0 for any other pair.
    pub trace: [[f64; SWEEP]; 2],
}

impl Default for PairTerms {
    fn default() -> Self {
        PairTerms {
            force: [[0.0; SWEEP]; 3],
            torque: [[[0.0; SWEEP]; 3]; 2],
            love: [[[0.0; SWEEP]; 6]; 2],
            trace: [[0.0; SWEEP]; 2],
        }
    }
}

kernel! {
    /// The terms of the element gather of the `len` pairs from `b0` on,
    /// with the arithmetic of [`element_sums`] (so the same bits),
    /// each pair's shared part worked out once for both of its sides.
    pair_terms => terms_impl(inp: &GatherIn, b0: usize, len: usize, out: &mut PairTerms)
}

kernel! {
    /// [`pair_terms`] without the Love terms (left as they were), for a
    /// sweep that does not add them.
    pair_terms_lean => terms_lean_impl(inp: &GatherIn, b0: usize, len: usize, out: &mut PairTerms)
}

kernel! {
    /// [`pair_terms`] of the pairs listed in `at` (at most [`SWEEP`]).
    pair_terms_at => terms_at_impl(inp: &GatherIn, at: &[u32], out: &mut PairTerms)
}

#[inline(always)]
fn terms_impl(inp: &GatherIn, b0: usize, len: usize, out: &mut PairTerms) {
    terms_loop::<true>(inp, b0, len, out)
}

#[inline(always)]
fn terms_lean_impl(inp: &GatherIn, b0: usize, len: usize, out: &mut PairTerms) {
    terms_loop::<false>(inp, b0, len, out)
}

/// The loop of [`pair_terms`], with the Love terms if `LOVE`.
#[inline(always)]
fn terms_loop<const LOVE: bool>(inp: &GatherIn, b0: usize, len: usize, out: &mut PairTerms) {
    assert!(len <= SWEEP);
    let b = b0..b0 + len;
    let area = &inp.area[b.clone()];
    let rvec = &inp.rvec[b.clone()];
    let (si, sj) = (&inp.sigma_i[b.clone()], &inp.sigma_j[b.clone()]);
    let (taui, tauj) = (&inp.tau_i[b.clone()], &inp.tau_j[b.clone()]);
    let state = &inp.state[b];
    for l in 0..len {
        let (wi, wj) = inp.w.sides(b0 + l);
        let side = [(si[l], taui[l], wi), (sj[l], tauj[l], wj)];
        let bonded = state[l] == PairState::Bonded;
        pair_term::<LOVE>(out, l, rvec[l], area[l], side, bonded);
    }
}

#[inline(always)]
fn terms_at_impl(inp: &GatherIn, at: &[u32], out: &mut PairTerms) {
    assert!(at.len() <= SWEEP);
    for (l, &q) in at.iter().enumerate() {
        let q = q as usize;
        let (wi, wj) = inp.w.sides(q);
        let side = [
            (inp.sigma_i[q], inp.tau_i[q], wi),
            (inp.sigma_j[q], inp.tau_j[q], wj),
        ];
        let bonded = inp.state[q] == PairState::Bonded;
        pair_term::<true>(out, l, inp.rvec[q], inp.area[q], side, bonded);
    }
}

/// Column `l` of [`PairTerms`] for a pair of centre vector `rvec` and area
/// `area`, with each side's (σ, τ, w), a bond if `bonded` (its Love terms
/// only if `LOVE`).
#[inline(always)]
fn pair_term<const LOVE: bool>(
    out: &mut PairTerms,
    l: usize,
    rvec: DVec3,
    area: f64,
    side: [(f64, DVec3, f64); 2],
    bonded: bool,
) {
    let r = rvec.length();
    let nn = unit(rvec, r);
    let [(si, ti, _), (sj, tj, _)] = side;
    let tsum = ti + tj;
    let f = area * ((si + sj) * nn + tsum);
    let cross = nn.cross(tsum);
    for c in 0..3 {
        out.force[c][l] = f[c];
    }
    for (k, (s, t, w)) in side.into_iter().enumerate() {
        let qcs = w * r;
        let torque = qcs * cross;
        let (d, off) = love_term(qcs, nn, s, t);
        for c in 0..3 {
            out.torque[k][c][l] = torque[c];
            if LOVE {
                out.love[k][c][l] = d[c];
                out.love[k][3 + c][l] = off[c];
            }
        }
        out.trace[k][l] = if bonded { d[0] + d[1] + d[2] } else { 0.0 };
    }
}

/// What [`incubation_clocked`] reads of one chunk of pairs.
pub struct IncubationIn<'a> {
    /// The pairs' states: only bonds incubate.
    pub state: &'a [PairState],
    /// σ_eq of each pair at the end of the step [Pa].
    pub seq: &'a [f64],
    /// σ_c of each pair [Pa].
    pub sc: &'a [f64],
    /// The step's slot clock for the incubation time.
    pub clock: &'a StepClock,
    /// The incubation time t_inc [s].
    pub t_inc: f64,
}

kernel! {
    /// The incubation (K2) of one chunk of pairs over a step, with a
    /// constant incubation time: each bond's ring (`rows`, one per pair)
    /// takes the step's trapezoid of max(σ_eq, 0)/σ_c and gives its χ,
    /// with the arithmetic of [`Window::add_clocked`] and
    /// [`Window::chi_clocked`] (so their bits). The bonds' χ and σ_eq of
    /// the last step (`prev`) are replaced by this step's; `out` takes, for
    /// every pair, the new χ and the χ and σ_eq of the last step (only the
    /// bonds' mean anything: the other pairs keep their rings).
    ///
    /// [`Window::add_clocked`]: crate::kinetics::incubation::Window::add_clocked
    /// [`Window::chi_clocked`]: crate::kinetics::incubation::Window::chi_clocked
    incubation_clocked => incubation_impl(
        rows: &mut WindowRows,
        inp: &IncubationIn,
        prev: (&mut [f32], &mut [f32]),
        out: (&mut [f64], &mut [f64], &mut [f64]),
    )
}

#[inline(always)]
fn incubation_impl(
    rows: &mut WindowRows,
    inp: &IncubationIn,
    (chis, eqs): (&mut [f32], &mut [f32]),
    (chi, c0, e0): (&mut [f64], &mut [f64], &mut [f64]),
) {
    let len = inp.seq.len();
    assert!(len <= CHUNK);
    let (state, seq, sc) = (&inp.state[..len], &inp.seq[..len], &inp.sc[..len]);
    let (chis, eqs) = (&mut chis[..len], &mut eqs[..len]);
    let (chi, c0, e0) = (&mut chi[..len], &mut c0[..len], &mut e0[..len]);
    let c = inp.clock;
    for l in 0..len {
        (c0[l], e0[l]) = (chis[l] as f64, eqs[l] as f64);
    }
    // The trapezoid of the integrand over the step, as in `advance`.
    let g = |l: usize| 0.5 * (e0[l].max(0.0) + seq[l].max(0.0)) / sc[l];
    let bond = |l: usize| state[l] == PairState::Bonded;
    if c.t + c.dt <= c.boundary {
        for (l, p) in rows[SLOTS][..len].iter_mut().enumerate() {
            let new = *p + (g(l) * c.dt) as f32;
            *p = if bond(l) { new } else { *p };
        }
    } else if c.single {
        let [slot, partial] = rows
            .get_disjoint_mut([c.k, SLOTS])
            .expect("a slot is not the partial row");
        for l in 0..len {
            let g = g(l);
            let (first, rest) = (g * (c.boundary - c.t), g * (c.t + c.dt - c.boundary));
            let b = bond(l);
            slot[l] = if b {
                partial[l] + first as f32
            } else {
                slot[l]
            };
            partial[l] = if b { rest as f32 } else { partial[l] };
        }
    } else {
        // A step over more than one boundary (rare): ring by ring.
        for l in (0..len).filter(|&l| bond(l)) {
            let mut w = ring(std::slice::from_ref(rows), l);
            w.add(g(l), c.t, c.dt, c.slot);
            set_ring(std::slice::from_mut(rows), l, w);
        }
    }
    // χ: the partial slot, the full ones behind the current, newest first,
    // and the part of the oldest still inside (`Window::ring_sum`).
    let back: [&[f32; CHUNK]; SLOTS - 1] =
        std::array::from_fn(|m| &rows[(c.cur + SLOTS - 1 - m) % SLOTS]);
    let (oldest, partial) = (&rows[c.cur], &rows[SLOTS]);
    let inside = 1.0 - c.phase;
    for l in 0..len {
        let mut sum = partial[l] as f64;
        for row in &back {
            sum += row[l] as f64;
        }
        let x = (sum + inside * oldest[l] as f64) / inp.t_inc;
        chi[l] = x;
        let b = bond(l);
        chis[l] = if b { x as f32 } else { chis[l] };
        eqs[l] = if b { seq[l] as f32 } else { eqs[l] };
    }
}

kernel! {
    /// The Drucker–Prager equivalent stress (F24) and the mean stress of the
    /// pair tensor (F25) of every pair of a chunk, with `psi` = σ_c/σ_t of
    /// each pair's material.
    pair_equivalent_stress => equivalent_impl(
        stress: &[Sym],
        ij: (&[u32], &[u32]),
        q: (&[f64], &[f64]),
        psi: &[f64],
        out: (&mut [f64], &mut [f64]),
    )
}

#[inline(always)]
fn equivalent_impl(
    stress: &[Sym],
    (pi, pj): (&[u32], &[u32]),
    (qi, qj): (&[f64], &[f64]),
    psi: &[f64],
    (seq, mean): (&mut [f64], &mut [f64]),
) {
    let len = seq.len();
    assert!(len <= CHUNK);
    let (pi, pj, qi, qj, psi, mean) = (
        &pi[..len],
        &pj[..len],
        &qi[..len],
        &qj[..len],
        &psi[..len],
        &mut mean[..len],
    );
    let mut scratch = Scratch::lend();
    let lanes = scratch.lanes();
    let [si0, si1, si2, si3, si4, si5, sj0, sj1, sj2, sj3, sj4, sj5] = lanes;
    let si = [si0, si1, si2, si3, si4, si5];
    let sj = [sj0, sj1, sj2, sj3, sj4, sj5];
    for l in 0..len {
        let (a, b) = (stress[pi[l] as usize].0, stress[pj[l] as usize].0);
        for c in 0..6 {
            si[c][l] = a[c];
            sj[c][l] = b[c];
        }
    }
    for l in 0..len {
        let a = Sym(std::array::from_fn(|c| si[c][l]));
        let b = Sym(std::array::from_fn(|c| sj[c][l]));
        let tp = crate::fracture::drucker_prager::pair_tensor(&a, &b, qi[l], qj[l]);
        let p = psi[l];
        seq[l] = 0.5 * (p + 1.0) * tp.von_mises() + 1.5 * (p - 1.0) * tp.mean();
        mean[l] = tp.mean();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The gather takes its factors ½ once, at the end; the sums must have
    /// the bits of sums of the halved terms, in the incidence order.
    #[test]
    fn element_sums_have_the_bits_of_the_halved_terms_summed() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let np = 40;
        let mut v = || {
            DVec3::new(
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            )
        };
        let rvec: Vec<DVec3> = (0..np).map(|_| v() * 1e-3).collect();
        let tau_i: Vec<DVec3> = (0..np).map(|_| v() * 3e6).collect();
        let tau_j: Vec<DVec3> = (0..np).map(|_| v() * 3e6).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let mut s = |scale: f64| -> Vec<f64> {
            (0..np).map(|_| rng.gen_range(-1.0..1.0) * scale).collect()
        };
        let (sigma_i, sigma_j) = (s(5e6), s(5e6));
        let area: Vec<f64> = s(1e-6).iter().map(|a| a.abs()).collect();
        let q_i: Vec<f64> = s(1e-3).iter().map(|a| a.abs()).collect();
        let q_j: Vec<f64> = s(1e-3).iter().map(|a| a.abs()).collect();
        let weights = Weights {
            area: &area,
            q_i: &q_i,
            q_j: &q_j,
        };
        let w: Vec<f64> = (0..2 * np as u32).map(|c| weights.of(c)).collect();
        let r: Vec<f64> = rvec.iter().map(|x| x.length()).collect();
        let state: Vec<PairState> = (0..np)
            .map(|p| {
                if p % 3 == 0 {
                    PairState::Contact
                } else {
                    PairState::Bonded
                }
            })
            .collect();
        // Two elements sharing the pairs: 0 on side i of the even pairs and
        // side j of the odd, 1 the other way round; unsorted lists.
        let mut inc: Vec<u32> = (0..np as u32).rev().map(|p| 2 * p + (p & 1)).collect();
        inc.extend((0..np as u32).map(|p| 2 * p + 1 - (p & 1)));
        let inc_start = vec![0, np as u32, 2 * np as u32];
        let inp = GatherIn {
            inc_start: &inc_start,
            inc: &inc,
            w: weights,
            area: &area,
            rvec: &rvec,
            sigma_i: &sigma_i,
            sigma_j: &sigma_j,
            tau_i: &tau_i,
            tau_j: &tau_j,
            state: &state,
        };
        for k in 0..2 {
            let mut want = ElementSums::default();
            for &c in &inc[inc_start[k] as usize..inc_start[k + 1] as usize] {
                let (q, side_j) = ((c >> 1) as usize, c & 1 == 1);
                let nn = unit(rvec[q], r[q]);
                let qcs = w[c as usize] * r[q];
                let tsum = tau_i[q] + tau_j[q];
                let fp = (0.5 * area[q]) * ((sigma_i[q] + sigma_j[q]) * nn + tsum);
                want.force += if side_j { -fp } else { fp };
                want.torque += (0.5 * qcs) * nn.cross(tsum);
                let ts = if side_j {
                    sigma_j[q] * nn + tau_j[q]
                } else {
                    sigma_i[q] * nn + tau_i[q]
                };
                let love = Sym::sym_outer(qcs * nn, ts);
                want.love = want.love.add(&love);
                if state[q] == PairState::Bonded {
                    want.bonded_trace += love.trace();
                }
            }
            let got = element_sums(&inp, k);
            let bits = |s: &ElementSums| -> Vec<u64> {
                let v = [s.force.to_array(), s.torque.to_array()].concat();
                v.iter()
                    .chain(&s.love.0)
                    .chain([&s.bonded_trace])
                    .map(|x| x.to_bits())
                    .collect()
            };
            assert_eq!(bits(&got), bits(&want), "element {k}");
        }
    }

    /// The kernels' lanes are kept from call to call, unzeroed: a call must
    /// give the bits it gives on a fresh thread, whatever the calls before
    /// it on its thread left there (here the normal split, whose lanes of
    /// the bond means are written only when it books the energy of
    /// equalizing).
    #[test]
    fn a_kernel_reads_only_the_lanes_it_wrote_in_the_same_call() {
        let consts = [(12e9, 20e9), (30e9, 45e9)].map(|(g, k)| ElasticConstants {
            g,
            k,
            d: 1.0 - 2.0 * g / (3.0 * k),
            nu: 0.25,
            contact_modulus: 2.0 * g,
            friction: 0.5,
        });
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut vals = |n: usize, scale: f64| -> Vec<f64> {
            (0..n).map(|_| rng.gen_range(-1.0..1.0) * scale).collect()
        };
        let positive = |v: Vec<f64>| -> Vec<f64> { v.iter().map(|q| q.abs() + 1e-4).collect() };
        // Two sets of inputs for a full chunk over 6 elements.
        let inputs: Vec<_> = (0..2)
            .map(|_| {
                (
                    vals(6, 1e6),
                    vals(6, 1e6),
                    positive(vals(CHUNK, 1e-3)),
                    positive(vals(CHUNK, 1e-3)),
                    vals(CHUNK, 5e6),
                    vals(CHUNK, 5e6),
                    vals(CHUNK, 1e-6),
                )
            })
            .collect();
        let material = [0u16, 1, 0, 1, 1, 0];
        let i: Vec<u32> = (0..CHUNK as u32).map(|l| l % 6).collect();
        let j: Vec<u32> = (0..CHUNK as u32).map(|l| (l * 5 + 1) % 6).collect();
        let area = vec![1e-6; CHUNK];
        let split = |set: usize, len: usize, book: bool| -> Vec<u64> {
            let (dm, bond_mean, q_i, q_j, sigma_i, sigma_j, dr) = &inputs[set];
            let inp = NormalIn {
                dm,
                material: &material,
                consts: &consts,
                i: &i,
                j: &j,
                q_i,
                q_j,
                sigma_i,
                sigma_j,
                dr,
                equalize: book.then_some((&bond_mean[..], &area[..])),
                bond_lengths: None,
            };
            let (mut sigma, mut lost) = (vec![0.0; len], vec![0.0; len]);
            normal_split(&inp, &mut sigma, if book { &mut lost } else { &mut [] });
            sigma.iter().chain(&lost).map(|x| x.to_bits()).collect()
        };
        for book in [false, true] {
            let fresh = std::thread::scope(|s| s.spawn(|| split(1, 5, book)).join().unwrap());
            assert!(fresh.iter().any(|&b| b != 0));
            // After full chunks of the other inputs, booked and not.
            split(0, CHUNK, true);
            split(0, CHUNK, false);
            assert_eq!(split(1, 5, book), fresh, "booked: {book}");
        }
    }
    /// A chunk's sum is eight running sums over its values in turn, added
    /// in order (so the same bits wherever the chunk is summed), and within
    /// rounding of the exact sum.
    #[test]
    fn a_chunk_sum_adds_eight_running_sums_in_order() {
        let v: Vec<f64> = (0..203)
            .map(|l| (l as f64 * 0.37).sin() * 10f64.powi(l % 7))
            .collect();
        let mut acc = [0.0f64; 8];
        for (l, x) in v.iter().enumerate() {
            acc[l % 8] += x;
        }
        let want = acc[1..].iter().fold(acc[0], |s, a| s + a);
        assert_eq!(chunk_sum(&v).to_bits(), want.to_bits());
        let mut sorted = v.clone();
        sorted.sort_by(|a, b| a.abs().total_cmp(&b.abs()));
        let exact: f64 = sorted.iter().sum();
        let size: f64 = v.iter().map(|x| x.abs()).sum();
        assert!((chunk_sum(&v) - exact).abs() <= 1e-14 * size);
        assert_eq!(chunk_sum(&v[..5]), v[..5].iter().sum::<f64>());
    }

    /// The elastic constants of the kernels' one-material tests.
    fn constants() -> ElasticConstants {
        ElasticConstants {
            g: 12e9,
            k: 20e9,
            d: 1.0 - 2.0 * 12e9 / (3.0 * 20e9),
            nu: 0.25,
            contact_modulus: 24e9,
            friction: 0.5,
        }
    }

    /// With one material the kernels fill its constants instead of looking
    /// them up pair by pair; that must give the bits of the lookup (here
    /// through a second, identical material, so that the lookup runs).
    #[test]
    fn one_materials_constants_give_the_bits_of_their_lookup() {
        let c = constants();
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let mut vals = |n: usize, scale: f64| -> Vec<f64> {
            (0..n).map(|_| rng.gen_range(-1.0..1.0) * scale).collect()
        };
        let positive = |v: Vec<f64>| -> Vec<f64> { v.iter().map(|q| q.abs() + 1e-4).collect() };
        let n = 7;
        let vec3 = |v: Vec<f64>| -> Vec<DVec3> { v.chunks(3).map(DVec3::from_slice).collect() };
        let (pos, omega) = (vec3(vals(3 * n, 2e-3)), vec3(vals(3 * n, 50.0)));
        let (dm, bond_mean) = (vals(n, 1e6), vals(n, 1e6));
        let (q_i, q_j) = (positive(vals(CHUNK, 1e-3)), positive(vals(CHUNK, 1e-3)));
        let (sigma_i, sigma_j, dr) = (vals(CHUNK, 5e6), vals(CHUNK, 5e6), vals(CHUNK, 1e-9));
        let (tau_i, tau_j) = (vec3(vals(3 * CHUNK, 3e6)), vec3(vals(3 * CHUNK, 3e6)));
        let i: Vec<u32> = (0..CHUNK as u32).map(|l| l % n as u32).collect();
        let j: Vec<u32> = (0..CHUNK as u32).map(|l| (l * 3 + 1) % n as u32).collect();
        let rvec: Vec<DVec3> = (0..CHUNK)
            .map(|l| pos[j[l] as usize] - pos[i[l] as usize])
            .collect();
        let area = positive(vals(CHUNK, 1e-6));
        let cell = Cell::new(DVec3::splat(1.0), [false; 3]);
        let run = |consts: &[ElasticConstants], material: &[u16]| -> Vec<u64> {
            let inp = KinematicsIn {
                pos: &pos,
                omega: &omega,
                material,
                consts,
                cell: &cell,
                dt: 1e-7,
                i: &i,
                j: &j,
                image: &[[0; 3]; CHUNK],
                q_i: &q_i,
                q_j: &q_j,
                area: &area,
            };
            let (mut ti, mut tj, mut rv) = (tau_i.clone(), tau_j.clone(), rvec.clone());
            let mut r: Vec<f64> = rvec.iter().map(|x| x.length()).collect();
            let (mut d, mut de) = (vec![0.0; CHUNK], 0.0);
            let out = KinematicsOut {
                tau_i: &mut ti,
                tau_j: Some(&mut tj),
                rvec: &mut rv,
                dr: &mut d,
                r: &mut r,
                de: Some(&mut de),
            };
            pair_kinematics(&inp, out);
            let inp = NormalIn {
                dm: &dm,
                material,
                consts,
                i: &i,
                j: &j,
                q_i: &q_i,
                q_j: &q_j,
                sigma_i: &sigma_i,
                sigma_j: &sigma_j,
                dr: &dr,
                equalize: Some((&bond_mean, &area)),
                bond_lengths: None,
            };
            let (mut sigma, mut lost) = (vec![0.0; CHUNK], vec![0.0; CHUNK]);
            normal_split(&inp, &mut sigma, &mut lost);
            let v3 = ti.iter().chain(&tj).flat_map(|t| t.to_array());
            (v3.chain(d).chain([de]).chain(sigma).chain(lost))
                .map(f64::to_bits)
                .collect()
        };
        let one = run(&[c], &[0; 7]);
        assert!(one.iter().filter(|&&b| b != 0).count() > 5 * CHUNK);
        assert_eq!(one, run(&[c, c], &[0, 1, 1, 0, 1, 0, 1]));
    }

    /// With the pairs' lengths and states, the normal split gives the mean
    /// corrector's addends: r σ for a bond, 0 for a contact or a breaking
    /// pair.
    #[test]
    fn the_split_with_bond_lengths_gives_r_sigma_for_bonds_only() {
        let c = constants();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut vals = |n: usize, lo: f64, hi: f64| -> Vec<f64> {
            (0..n).map(|_| rng.gen_range(lo..hi)).collect()
        };
        let (dm, q_i, q_j) = (
            vals(7, -1e6, 1e6),
            vals(CHUNK, 1e-4, 1e-3),
            vals(CHUNK, 1e-4, 1e-3),
        );
        let (sigma_i, sigma_j, dr) = (
            vals(CHUNK, -5e6, 5e6),
            vals(CHUNK, -5e6, 5e6),
            vals(CHUNK, -1e-6, 1e-6),
        );
        let r = vals(CHUNK, 1e-3, 2e-3);
        let states = [
            PairState::Bonded,
            PairState::Contact,
            PairState::Bonded,
            PairState::Breaking,
        ];
        let state: Vec<PairState> = (0..CHUNK).map(|l| states[l % 4]).collect();
        let i: Vec<u32> = (0..CHUNK as u32).map(|l| l % 7).collect();
        let j: Vec<u32> = (0..CHUNK as u32).map(|l| (l * 3 + 1) % 7).collect();
        let split = |lengths: bool| -> Vec<f64> {
            let inp = NormalIn {
                dm: &dm,
                material: &[0; 7],
                consts: &[c],
                i: &i,
                j: &j,
                q_i: &q_i,
                q_j: &q_j,
                sigma_i: &sigma_i,
                sigma_j: &sigma_j,
                dr: &dr,
                equalize: None,
                bond_lengths: lengths.then_some(&state[..]),
            };
            // With the lengths, they are what `sigma` holds on entry.
            let mut sigma = if lengths {
                r.clone()
            } else {
                vec![f64::NAN; CHUNK]
            };
            normal_split(&inp, &mut sigma, &mut []);
            sigma
        };
        let (plain, addends) = (split(false), split(true));
        for l in 0..CHUNK {
            let want = if l % 2 == 0 { r[l] * plain[l] } else { 0.0 };
            assert!(plain[l] != 0.0, "pair {l}: a zero stress proves nothing");
            assert_eq!(addends[l].to_bits(), want.to_bits(), "pair {l}");
        }
    }

    /// The contacts' law over a chunk (vectorized, every pair worked out
    /// and the contacts' kept) gives each contact the bits of the law of
    /// one ([`contact_stress`], which the step runs contact by contact in a
    /// chunk of few), with one value for both sides and with two, one
    /// material and two; leaves every other pair as it was; and follows
    /// the closed forms: nothing apart, σ = E_c h / r⁰ in compression, the
    /// shear kept below the cap μ|σ| and scaled onto it above, with the
    /// slip's energy S q/(2G) |τ*|² f (1 − f) per side.
    #[test]
    fn the_contacts_law_over_a_chunk_has_the_bits_of_the_law_of_one() {
        let soft = constants();
        let stiff = ElasticConstants {
            g: 30e9,
            contact_modulus: 70e9,
            friction: 0.3,
            ..soft
        };
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let len = CHUNK - 3;
        let (mut q_i, mut q_j, mut area) = (vec![], vec![], vec![]);
        let (mut rvec, mut tau_i, mut tau_j, mut state) = (vec![], vec![], vec![], vec![]);
        let unit = |rng: &mut ChaCha8Rng| {
            DVec3::new(
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            )
            .normalize()
        };
        for l in 0..len {
            let (qi, qj) = (rng.gen_range(4e-4..6e-4), rng.gen_range(4e-4..6e-4));
            // Apart, in compression, and in compression with a shear well
            // above any cap, in turn.
            let strain = [1e-3, -1e-3, -1e-4][l % 3];
            let n = unit(&mut rng);
            let shear = n.cross(unit(&mut rng)) * [1e5, 1e5, 1e8][l % 3];
            q_i.push(qi);
            q_j.push(qj);
            area.push(rng.gen_range(1e-7..2e-7));
            rvec.push(n * (qi + qj) * (1.0 + strain));
            tau_i.push(shear);
            tau_j.push(shear * rng.gen_range(0.5..1.5));
            // Five in seven pairs are contacts (a chunk the step gives
            // the kernel).
            state.push(if l % 7 < 2 {
                PairState::Bonded
            } else {
                PairState::Contact
            });
        }
        let contacts = state.iter().filter(|&&s| s == PairState::Contact).count();
        assert!(2 * contacts >= len);
        let (i, j): (Vec<u32>, Vec<u32>) = (0..len as u32).map(|l| (l % 5, (l + 2) % 5)).unzip();
        let sigma: Vec<f64> = (0..len).map(|l| l as f64 + 0.5).collect();
        for (materials, two) in [
            (vec![soft], false),
            (vec![soft, stiff], true),
            (vec![soft, stiff], false),
        ] {
            let material: Vec<u16> = (0..5).map(|e| (e % materials.len()) as u16).collect();
            let inp = ContactIn {
                state: &state,
                i: &i,
                j: &j,
                material: &material,
                consts: &materials,
                q_i: &q_i,
                q_j: &q_j,
                area: &area,
                rvec: &rvec,
            };
            let (mut si, mut sj) = (sigma.clone(), sigma.clone());
            let (mut ti, mut tj) = (tau_i.clone(), tau_j.clone());
            let mut friction = vec![f64::NAN; len];
            contact_law(
                &inp,
                ContactOut {
                    sigma_i: &mut si,
                    sigma_j: two.then_some(&mut sj[..]),
                    tau_i: &mut ti,
                    tau_j: two.then_some(&mut tj[..]),
                    friction: &mut friction,
                },
            );
            let mut regimes = [0; 3];
            for l in 0..len {
                if state[l] != PairState::Contact {
                    assert_eq!(
                        (si[l], sj[l], ti[l], tj[l]),
                        (sigma[l], sigma[l], tau_i[l], tau_j[l])
                    );
                    assert_eq!(friction[l].to_bits(), 0, "pair {l}");
                    continue;
                }
                let (a, b) = (
                    materials[material[i[l] as usize] as usize],
                    materials[material[j[l] as usize] as usize],
                );
                let c = contact_constants(&a, &b);
                let side_j = if two { tau_j[l] } else { tau_i[l] };
                let one = contact_stress((q_i[l], q_j[l], area[l]), rvec[l], (tau_i[l], side_j), c);
                let got = (si[l], ti[l], if two { tj[l] } else { ti[l] }, friction[l]);
                let bits = |(s, t, u, e): (f64, DVec3, DVec3, f64)| {
                    [s, t.x, t.y, t.z, u.x, u.y, u.z, e].map(f64::to_bits)
                };
                assert_eq!(bits(got), bits(one), "pair {l}");
                if two {
                    assert_eq!(sj[l].to_bits(), si[l].to_bits());
                } else {
                    assert_eq!((sj[l], tj[l]), (sigma[l], tau_j[l]), "side j is not stored");
                }
                // The closed forms.
                let r0 = q_i[l] + q_j[l];
                let h = rvec[l].length() - r0;
                let (s, t, u, e) = got;
                if h >= 0.0 {
                    assert_eq!((s, t, u, e), (0.0, DVec3::ZERO, DVec3::ZERO, 0.0));
                    regimes[0] += 1;
                    continue;
                }
                let ec = r0 / (q_i[l] / a.contact_modulus + q_j[l] / b.contact_modulus);
                assert!(
                    (s - ec * h / r0).abs() <= 1e-12 * s.abs() && s < 0.0,
                    "pair {l}"
                );
                let cap = 0.5 * (a.friction + b.friction) * s.abs();
                let before = (0.5 * (tau_i[l] + side_j)).length();
                let after = (0.5 * (t + u)).length();
                if before <= cap {
                    assert_eq!((t, u, e), (tau_i[l], side_j, 0.0));
                    regimes[1] += 1;
                } else {
                    let f = cap / before;
                    assert!(
                        (after - cap).abs() <= 1e-12 * cap,
                        "pair {l}: |τ̄| {after} cap {cap}"
                    );
                    let want = f
                        * (1.0 - f)
                        * area[l]
                        * (q_i[l] * tau_i[l].length_squared() / (2.0 * a.g)
                            + q_j[l] * side_j.length_squared() / (2.0 * b.g));
                    assert!((e - want).abs() <= 1e-12 * want && e > 0.0, "pair {l}");
                    regimes[2] += 1;
                }
            }
            assert!(
                regimes.iter().all(|&n| n > 20),
                "apart, stuck, slipping: {regimes:?}"
            );
        }
    }

    /// The incubation kernel gives each bond the bits of its ring's
    /// `add_clocked` and `chi_clocked`, in every version, for steps within
    /// a slot, across one boundary and across several, ending in every slot;
    /// the other pairs keep their rings, χ and σ_eq.
    #[test]
    fn the_incubation_kernel_gives_the_bits_of_the_clocked_window() {
        use crate::kinetics::incubation::{test_steps, Window, Windows};
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let len = CHUNK - 3;
        let t_inc = 10e-6;
        let state: Vec<PairState> = (0..len)
            .map(|l| [PairState::Bonded, PairState::Contact, PairState::Breaking][l % 5 % 3])
            .collect();
        let sc: Vec<f64> = (0..len).map(|_| rng.gen_range(5e6..2e7)).collect();
        let mut chis: Vec<f32> = (0..len).map(|_| rng.gen_range(0.0..0.5)).collect();
        let mut eqs: Vec<f32> = (0..len).map(|_| rng.gen_range(-1e6..2e7)).collect();
        let mut ws = Windows::zeroed(len);
        let mut plain: Vec<Window> = (0..len)
            .map(|_| Window {
                slots: std::array::from_fn(|_| rng.gen_range(0.0..1e-7)),
                partial: rng.gen_range(0.0..1e-7),
            })
            .collect();
        for (l, w) in plain.iter().enumerate() {
            ws.set(l, *w);
        }
        for (step, (_, _, clock)) in test_steps(t_inc, 120).into_iter().enumerate() {
            let seq: Vec<f64> = (0..len).map(|_| rng.gen_range(-5e6..3e7)).collect();
            let (before_chi, before_eq) = (chis.clone(), eqs.clone());
            let inp = IncubationIn {
                state: &state,
                seq: &seq,
                sc: &sc,
                clock: &clock,
                t_inc,
            };
            let (mut chi, mut c0, mut e0) = ([0.0; CHUNK], [0.0; CHUNK], [0.0; CHUNK]);
            let start = ws.clone();
            for level in [Simd::Baseline, Simd::Avx2, Simd::Avx512] {
                limit_simd(level);
                let (mut w, mut c, mut e) = (start.clone(), before_chi.clone(), before_eq.clone());
                let out = (&mut chi[..], &mut c0[..], &mut e0[..]);
                incubation_clocked(&mut w.rows_mut()[0], &inp, (&mut c, &mut e), out);
                if level == Simd::Baseline {
                    (ws, chis, eqs) = (w, c, e);
                } else {
                    assert_eq!((&w, &c, &e), (&ws, &chis, &eqs), "step {step}, {level:?}");
                }
            }
            limit_simd(Simd::Avx512);
            for l in 0..len {
                assert_eq!((c0[l], e0[l]), (before_chi[l] as f64, before_eq[l] as f64));
                if state[l] != PairState::Bonded {
                    assert_eq!(ws.get(l), plain[l], "step {step}, pair {l}");
                    assert_eq!((chis[l], eqs[l]), (before_chi[l], before_eq[l]));
                    continue;
                }
                let g = 0.5 * ((before_eq[l] as f64).max(0.0) + seq[l].max(0.0)) / sc[l];
                plain[l].add_clocked(g, &clock);
                let want = plain[l].chi_clocked(&clock, t_inc);
                assert_eq!(ws.get(l), plain[l], "step {step}, pair {l}");
                assert_eq!(chi[l].to_bits(), want.to_bits(), "step {step}, pair {l}");
                assert_eq!((chis[l], eqs[l]), (want as f32, seq[l] as f32));
            }
        }
    }
}
