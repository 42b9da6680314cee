//! Incubation of crack nucleation (spec K2): a bonded pair nucleates a
//! crack when
//!
//! χ(t) = (1/t_inc) ∫_{t−t_inc}^{t} max(σ_eq(s), 0)/σ_c ds ≥ 1,
//!
//! the a = 1 incubation-time criterion of Petrov and Morozov applied to the
//! Drucker–Prager equivalent stress.
//!
//! **Window.** The integral is kept in a ring of [`SLOTS`] slots of length
//! t_inc/[`SLOTS`], each holding the integral over its slot, plus the
//! integral over the partly filled current slot. The slot clock is global
//! (slot k spans [k, k+1)·t_inc/N of simulated time), so a pair stores only
//! its slots and its partial sum. The window integral is the partial sum,
//! the N − 1 newest full slots, and the fraction of the oldest slot still
//! inside the window; its error is at most 1/(8N²) of the window for a
//! linear ramp (0.2% at N = 8). Memory per pair: 8 + 1 values in f32, plus
//! the previous χ and σ_eq for the crossing interpolation: 44 bytes.

use super::TimeLaw;
use crate::kernels::CHUNK;

/// Slots of the ring.
pub const SLOTS: usize = 8;

/// The incubation memory of one pair.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Window {
    /// Integrals of max(σ_eq, 0)/σ_c over the completed slots [s].
    pub slots: [f32; SLOTS],
    /// Integral over the current, partly filled slot [s].
    pub partial: f32,
}

impl Window {
    /// Add the integrand `g` = max(σ_eq, 0)/σ_c held over (t, t + dt],
    /// with slots of length `slot` [s]. A step longer than a slot fills the
    /// slots it spans (the finer rings of a table law, when the step only
    /// resolves the longer times a run visits).
    #[inline]
    pub fn add(&mut self, g: f64, t: f64, dt: f64, slot: f64) {
        let mut s0 = (t / slot).floor();
        let mut boundary = (s0 + 1.0) * slot;
        if t + dt <= boundary {
            self.partial += (g * dt) as f32;
            return;
        }
        let mut first = g * (boundary - t);
        loop {
            let k = (s0 as i64).rem_euclid(SLOTS as i64) as usize;
            self.slots[k] = self.partial + first as f32;
            self.partial = 0.0;
            if t + dt <= boundary + slot {
                break;
            }
            s0 += 1.0;
            boundary += slot;
            first = g * slot;
        }
        self.partial = (g * (t + dt - boundary)) as f32;
    }

    /// χ at time `t` for incubation time `t_inc` (slot = t_inc / N).
    #[inline]
    pub fn chi(&self, t: f64, t_inc: f64) -> f64 {
        let slot = t_inc / SLOTS as f64;
        let x = t / slot;
        let s = x.floor();
        let phase = x - s;
        let cur = (s as i64).rem_euclid(SLOTS as i64) as usize;
        self.window_sum(cur, phase) / t_inc
    }

    /// The window's integral with the current slot `cur` and `phase` into
    /// it: the partial slot, the full ones behind it, newest first, and the
    /// part of the oldest still inside (it sits where the current one will
    /// be stored). One copy of the sum per slot, so that no pair works out
    /// ring indices (a step's pairs all end in the same slot).
    #[inline(always)]
    fn window_sum(&self, cur: usize, phase: f64) -> f64 {
        const _: () = assert!(SLOTS == 8, "one arm per slot");
        match cur {
            0 => self.ring_sum::<0>(phase),
            1 => self.ring_sum::<1>(phase),
            2 => self.ring_sum::<2>(phase),
            3 => self.ring_sum::<3>(phase),
            4 => self.ring_sum::<4>(phase),
            5 => self.ring_sum::<5>(phase),
            6 => self.ring_sum::<6>(phase),
            _ => self.ring_sum::<7>(phase),
        }
    }

    /// [`Window::window_sum`] with the current slot a constant.
    #[inline(always)]
    fn ring_sum<const CUR: usize>(&self, phase: f64) -> f64 {
        let mut sum = self.partial as f64;
        for m in 1..SLOTS {
            sum += self.slots[(CUR + SLOTS - m) % SLOTS] as f64;
        }
        sum + (1.0 - phase) * self.slots[CUR] as f64
    }
}

/// The slot bookkeeping of one step of a ring with slots of a given length:
/// the same for every pair, so it is worked out once per step
/// ([`Window::add_clocked`], [`Window::chi_clocked`] give the bits of
/// [`Window::add`] and [`Window::chi`]).
#[derive(Clone, Copy, Debug)]
pub struct StepClock {
    pub(crate) t: f64,
    pub(crate) dt: f64,
    pub(crate) slot: f64,
    /// End of the slot that holds `t`.
    pub(crate) boundary: f64,
    /// Ring index of that slot.
    pub(crate) k: usize,
    /// Whether the step crosses at most one slot boundary.
    pub(crate) single: bool,
    /// Ring index of the slot that holds `t + dt`.
    pub(crate) cur: usize,
    /// Phase of `t + dt` in its slot.
    pub(crate) phase: f64,
}

impl StepClock {
    /// The clock of the step from `t` to `t + dt` for a window of `t_inc`.
    pub fn new(t: f64, dt: f64, t_inc: f64) -> StepClock {
        let slot = t_inc / SLOTS as f64;
        let s0 = (t / slot).floor();
        let boundary = (s0 + 1.0) * slot;
        let x = (t + dt) / slot;
        let s = x.floor();
        StepClock {
            t,
            dt,
            slot,
            boundary,
            k: (s0 as i64).rem_euclid(SLOTS as i64) as usize,
            single: t + dt <= boundary + slot,
            cur: (s as i64).rem_euclid(SLOTS as i64) as usize,
            phase: x - s,
        }
    }
}

impl Window {
    /// [`Window::add`] with the step's bookkeeping done once.
    #[inline]
    pub fn add_clocked(&mut self, g: f64, c: &StepClock) {
        if c.t + c.dt <= c.boundary {
            self.partial += (g * c.dt) as f32;
        } else if c.single {
            let first = g * (c.boundary - c.t);
            self.slots[c.k] = self.partial + first as f32;
            self.partial = (g * (c.t + c.dt - c.boundary)) as f32;
        } else {
            self.add(g, c.t, c.dt, c.slot);
        }
    }

    /// [`Window::chi`] at the end of the step of `c`.
    #[inline]
    pub fn chi_clocked(&self, c: &StepClock, t_inc: f64) -> f64 {
        self.window_sum(c.cur, c.phase) / t_inc
    }

    /// The integral over the last `len` ≤ [`SLOTS`]·`slot` before `t` of a
    /// ring with slots of length `slot`: the partial slot, the full slots
    /// behind it, and the fraction of the next one still inside.
    #[inline]
    pub fn integral(&self, t: f64, len: f64, slot: f64) -> f64 {
        let x = t / slot;
        let s = x.floor();
        let phase = x - s;
        let cur = (s as i64).rem_euclid(SLOTS as i64) as usize;
        let back = (len / slot - phase).max(0.0);
        let full = (back.floor() as usize).min(SLOTS - 1);
        let frac = (back - full as f64).min(1.0);
        let mut sum = self.partial as f64;
        for m in 1..=full {
            sum += self.slots[(cur + SLOTS - m) % SLOTS] as f64;
        }
        sum + frac * self.slots[(cur + SLOTS - full - 1) % SLOTS] as f64
    }
}

/// Rows of a ring in [`Windows`]: its slots, then its partial sum.
pub const ROWS: usize = SLOTS + 1;

/// The rings of [`CHUNK`] consecutive pairs (or rings) in rows: row `m <
/// SLOTS` holds slot m of each, row [`SLOTS`] the partial sums.
pub type WindowRows = [[f32; CHUNK]; ROWS];

/// The incubation rings of all pairs, in the order of [`Window`]s a pair
/// after another (each pair's rings together), stored by chunk of
/// [`CHUNK`] rings in rows ([`WindowRows`]), so that a loop over the pairs
/// of a chunk reads and writes each slot as a contiguous row and
/// vectorizes. It serializes as the list of its rings (a `Vec<Window>`'s
/// form), so checkpoints do not depend on the layout.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Windows {
    len: usize,
    rows: Vec<WindowRows>,
}

impl Windows {
    /// `len` empty rings.
    pub fn zeroed(len: usize) -> Windows {
        Windows {
            len,
            rows: vec![[[0.0; CHUNK]; ROWS]; len.div_ceil(CHUNK)],
        }
    }

    /// Number of rings.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Ring `r`.
    pub fn get(&self, r: usize) -> Window {
        assert!(r < self.len, "ring {r} of {}", self.len);
        ring(&self.rows, r)
    }

    /// Set ring `r`.
    pub fn set(&mut self, r: usize, w: Window) {
        assert!(r < self.len, "ring {r} of {}", self.len);
        set_ring(&mut self.rows, r, w)
    }

    /// Append a ring.
    pub fn push(&mut self, w: Window) {
        if self.len == self.rows.len() * CHUNK {
            self.rows.push([[0.0; CHUNK]; ROWS]);
        }
        self.len += 1;
        self.set(self.len - 1, w);
    }

    /// The rings in order.
    pub fn iter(&self) -> impl Iterator<Item = Window> + '_ {
        (0..self.len).map(|r| ring(&self.rows, r))
    }

    /// Keep only the rings `r` for which `keep(r)` is true, in order (in
    /// place; the lanes after the last ring are left at zero, as a push
    /// finds them).
    pub fn retain(&mut self, mut keep: impl FnMut(usize) -> bool) {
        let mut kept = 0;
        for r in 0..self.len {
            if keep(r) {
                if kept != r {
                    let w = ring(&self.rows, r);
                    set_ring(&mut self.rows, kept, w);
                }
                kept += 1;
            }
        }
        self.len = kept;
        self.rows.truncate(kept.div_ceil(CHUNK));
        if let Some(last) = self.rows.last_mut() {
            for row in last.iter_mut() {
                row[(kept - 1) % CHUNK + 1..].fill(0.0);
            }
        }
    }

    /// The chunks of rows, to be split among parallel tasks (chunk c holds
    /// the rings from c × [`CHUNK`] on).
    pub fn rows_mut(&mut self) -> &mut [WindowRows] {
        &mut self.rows
    }
}

/// Ring `r` of chunks of rows (counted from the first chunk's first ring).
#[inline]
pub fn ring(rows: &[WindowRows], r: usize) -> Window {
    let (c, l) = (&rows[r / CHUNK], r % CHUNK);
    Window {
        slots: std::array::from_fn(|m| c[m][l]),
        partial: c[SLOTS][l],
    }
}

/// Set ring `r` of chunks of rows.
#[inline]
pub fn set_ring(rows: &mut [WindowRows], r: usize, w: Window) {
    let (c, l) = (&mut rows[r / CHUNK], r % CHUNK);
    for (row, v) in c.iter_mut().zip(w.slots.iter().chain([&w.partial])) {
        row[l] = *v;
    }
}

impl FromIterator<Window> for Windows {
    fn from_iter<I: IntoIterator<Item = Window>>(iter: I) -> Windows {
        let mut ws = Windows::default();
        for w in iter {
            ws.push(w);
        }
        ws
    }
}

impl serde::Serialize for Windows {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.iter())
    }
}

impl<'de> serde::Deserialize<'de> for Windows {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Windows, D::Error> {
        /// Takes the rings one by one, with no list of them in between.
        struct Rings;
        impl<'de> serde::de::Visitor<'de> for Rings {
            type Value = Windows;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a list of incubation rings")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<Windows, A::Error> {
                let mut ws = Windows::default();
                while let Some(w) = seq.next_element()? {
                    ws.push(w);
                }
                Ok(ws)
            }
        }
        d.deserialize_seq(Rings)
    }
}

/// Rings of a stress-dependent law: level ℓ has slots of t₀/(N·2^ℓ), t₀ the
/// law's longest time, so a window of length t_inc(x) is read from the
/// finest level that holds it, over between N/2 and N of its slots.
pub fn levels(law: &TimeLaw) -> usize {
    let (hi, lo) = (law.max_time(), law.min_time());
    if law.is_constant() || lo.is_nan() || lo <= 0.0 || hi <= lo {
        1
    } else {
        1 + (hi / lo).log2().ceil() as usize
    }
}

/// Advance the incubation of one pair by a step from `t` to `t + dt`: `win`
/// holds its rings (one for a constant time), `eq_prev` the σ_eq of the
/// previous step, `seq` the new one, `sc` the pair's σ_c. Returns χ at
/// `t + dt`. A constant time t_inc is the window of K2; a law t_inc(x) reads
/// the window of length t_inc(x) at the current ratio x = σ_eq/σ_c.
#[inline]
pub fn advance(
    law: &TimeLaw,
    win: &mut [Window],
    eq_prev: f64,
    seq: f64,
    sc: f64,
    t: f64,
    dt: f64,
) -> f64 {
    let t0 = law.max_time();
    // Trapezoid of the integrand over the step.
    let g = 0.5 * (eq_prev.max(0.0) + seq.max(0.0)) / sc;
    let n = levels(law).min(win.len());
    if n == 1 {
        win[0].add(g, t, dt, t0 / SLOTS as f64);
        let len = law.time(seq / sc);
        return if len == t0 {
            win[0].chi(t + dt, t0)
        } else {
            win[0].integral(t + dt, len, t0 / SLOTS as f64) / len
        };
    }
    let mut slot = t0 / SLOTS as f64;
    for w in win[..n].iter_mut() {
        w.add(g, t, dt, slot);
        slot *= 0.5;
    }
    let len = law.time(seq / sc);
    let level = ((t0 / len).log2().floor().max(0.0) as usize).min(n - 1);
    let slot = t0 / SLOTS as f64 / (1u64 << level) as f64;
    win[level].integral(t + dt, len, slot) / len
}

/// Closed-form stress at nucleation under linear loading σ = σ̇ t (spec
/// K0c, K-DIF1): σ_c + σ̇ t_inc / 2 while σ̇ t_inc ≤ 2 σ_c, √(2 σ_c σ̇ t_inc)
/// above.
pub fn nucleation_stress(sigma_c: f64, rate: f64, t_inc: f64) -> f64 {
    let x = rate * t_inc;
    if x <= 2.0 * sigma_c {
        sigma_c + 0.5 * x
    } else {
        (2.0 * sigma_c * x).sqrt()
    }
}

/// `n` steps (t, Δt and their clock) for tests of a window of `t_inc`:
/// a fraction of a slot long, or 0.9 to 2.7 slots, so that they stay
/// within a slot, cross one boundary or several, and end in every slot of
/// the ring (checked).
#[cfg(test)]
pub(crate) fn test_steps(t_inc: f64, n: usize) -> Vec<(f64, f64, StepClock)> {
    let slot = t_inc / SLOTS as f64;
    let (mut t, mut steps) = (0.0, Vec::with_capacity(n));
    let (mut ends, mut crossings) = ([0usize; SLOTS], [0usize; 3]);
    for k in 0..n {
        let dt = slot * [0.13, 0.31, 0.9, 0.07, 2.7][k % 5];
        let c = StepClock::new(t, dt, t_inc);
        ends[c.cur] += 1;
        let boundaries = ((t + dt) / slot).floor() - (t / slot).floor();
        crossings[(boundaries as usize).min(2)] += 1;
        steps.push((t, dt, c));
        t += dt;
    }
    assert!(ends.iter().all(|&e| e > 0), "slots ended in: {ends:?}");
    assert!(crossings.iter().all(|&c| c > 0), "crossings: {crossings:?}");
    steps
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Steps longer than a slot fill every slot they span.
    #[test]
    fn a_long_step_fills_the_slots_it_spans() {
        let slot = 1.0;
        let mut w = Window::default();
        w.add(2.0, 0.3, 3.5, slot);
        // Slots 0..3 complete (0 holds 0.7 s of it), 0.8 s into slot 3.
        assert!((w.slots[0] - 1.4).abs() < 1e-6 && (w.slots[1] - 2.0).abs() < 1e-6);
        assert!((w.slots[2] - 2.0).abs() < 1e-6 && (w.partial - 1.6).abs() < 1e-6);
        // The last 2.5 s hold 2 × 2.5.
        assert!((w.integral(3.8, 2.5, slot) - 5.0).abs() < 1e-5);
    }

    /// The clocked forms, which a constant incubation time uses, give the
    /// bits of `add` and `chi`: steps ending in every slot of the ring,
    /// within a slot, across one boundary and across several.
    #[test]
    fn the_clocked_window_gives_the_bits_of_the_plain_one() {
        let t_inc = 10e-6;
        let slot = t_inc / SLOTS as f64;
        let (mut plain, mut clocked) = (Window::default(), Window::default());
        for (k, (t, dt, c)) in test_steps(t_inc, 400).into_iter().enumerate() {
            let g = 0.5 + 0.37 * (k as f64 * 0.61).sin();
            plain.add(g, t, dt, slot);
            clocked.add_clocked(g, &c);
            assert_eq!(plain, clocked, "step {k}");
            let (a, b) = (plain.chi(t + dt, t_inc), clocked.chi_clocked(&c, t_inc));
            assert_eq!(a.to_bits(), b.to_bits(), "step {k}");
        }
    }

    /// The rings stored by chunk in rows come back as they were put in,
    /// across chunk boundaries, after a push, and after keeping some; they
    /// serialize with the bytes of the list of rings.
    #[test]
    fn windows_keep_their_rings_in_order_and_serialize_as_a_list() {
        let ring = |r: usize| Window {
            slots: std::array::from_fn(|m| (r * 10 + m) as f32),
            partial: -(r as f32),
        };
        let n = 2 * CHUNK + 7;
        let mut ws = Windows::zeroed(n);
        assert_eq!((ws.len(), ws.get(n - 1)), (n, Window::default()));
        for r in 0..n {
            ws.set(r, ring(r));
        }
        ws.push(ring(n));
        let list: Vec<Window> = (0..=n).map(ring).collect();
        assert_eq!(ws.iter().collect::<Vec<_>>(), list);
        assert_eq!(
            bincode::serialize(&ws).unwrap(),
            bincode::serialize(&list).unwrap()
        );
        let back: Windows = bincode::deserialize(&bincode::serialize(&list).unwrap()).unwrap();
        assert_eq!(back, ws);
        ws.retain(|r| r % 3 != 1);
        let kept: Vec<Window> = list
            .into_iter()
            .enumerate()
            .filter(|(r, _)| r % 3 != 1)
            .map(|(_, w)| w)
            .collect();
        assert_eq!(ws.iter().collect::<Vec<_>>(), kept);
        assert_eq!(ws, kept.iter().copied().collect::<Windows>());
        // Down to one chunk, and to none.
        ws.retain(|r| r < 3);
        assert_eq!(ws, kept[..3].iter().copied().collect::<Windows>());
        ws.retain(|_| false);
        assert_eq!(ws, Windows::default());
    }

    /// Feed a linear ramp and find the crossing; compare with the closed form.
    #[test]
    fn the_window_reproduces_the_closed_form_under_a_ramp() {
        let (sc, t_inc) = (1.0, 1.0);
        for x in [0.01, 0.1, 1.0, 3.0, 10.0, 100.0] {
            let rate = x * sc / t_inc;
            let dt = t_inc / 400.0;
            let mut w = Window::default();
            let (mut t, mut chi_prev, mut s_prev) = (0.0f64, 0.0f64, 0.0f64);
            let got = loop {
                let s = rate * (t + dt);
                // Midpoint of the step for the integrand.
                w.add(
                    0.5 * (s + rate * t).max(0.0) / sc,
                    t,
                    dt,
                    t_inc / SLOTS as f64,
                );
                t += dt;
                let chi = w.chi(t, t_inc);
                if chi >= 1.0 {
                    let f = (1.0 - chi_prev) / (chi - chi_prev);
                    break s_prev + f * (s - s_prev);
                }
                chi_prev = chi;
                s_prev = s;
            };
            let want = nucleation_stress(sc, rate, t_inc);
            assert!((got / want - 1.0).abs() < 0.003, "x {x}: {got} vs {want}");
        }
    }
}
