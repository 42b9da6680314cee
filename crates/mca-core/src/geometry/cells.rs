//! A linear-time cell list (uniform grid) for finding new contacts.
//!
//! Elements are binned into a grid of cells whose edge is at least the
//! largest interaction range, so that every interacting pair lies in the same
//! or in adjacent cells (the 3×3×3 block around a cell; 3×3 in 2D, where the
//! grid has a single layer along z). Binning is a counting sort into CSR
//! arrays (`cell_start`, `cell_items`), O(N) and allocation-free once the
//! buffers have grown to size.
//!
//! Periodic axes are binned on the wrapped coordinate, with the box length
//! divided into a whole number of cells. When fewer than three cells fit
//! along a periodic axis the wrapped neighbour offsets −1, 0, +1 coincide;
//! they are de-duplicated, so every cell is visited once, and the periodic
//! image of each pair is always taken from the pair's own separation
//! (nearest image, by rounding), never from the cell offset. This keeps the
//! result exact for boxes of one or two cells.
//!
//! The pair search scans a half shell (each pair of neighbouring cells once,
//! from the cell with the lower index) in parallel over fixed chunks of
//! cells, on positions gathered into cell order. The pairs found are then
//! counting-sorted by their first element and each element's pairs sorted
//! by the second, so the output is fully sorted and the same for any pool
//! size; the whole search is O(N + pairs).

use glam::DVec3;
use rayon::prelude::*;

/// One reported pair: `(i, j, image)`.
type Entry = (u32, u32, [i8; 3]);

/// Number of cells one parallel task scans.
const CHUNK_CELLS: usize = 512;

/// Relative margin by which the binning edge exceeds the requested edge, so
/// that rounding in the bin index never separates a pair closer than `cell`
/// by two cells.
const MARGIN: f64 = 1e-9;

/// Upper bound on the number of cells, whatever the number of elements.
const MAX_CELLS: usize = (u32::MAX / 2) as usize;

/// Minimum number of elements per rayon task in the element-wise loops.
const MIN_LEN: usize = 4096;

/// A uniform grid of cubic cells over a bounding box, rebuilt from positions.
///
/// Along a non-periodic axis the cells have the edge asked for (or a larger
/// one when the grid is capped, see [`CellList::rebuild`]) and cover the
/// bounding box of the positions; along a periodic axis the box length is
/// split into a whole number of cells, each at least that edge long.
#[derive(Clone, Debug, Default)]
pub struct CellList {
    /// Edge requested at the last rebuild [m]: the largest range searched.
    cell: f64,
    /// Binning edge along each axis [m].
    edge: DVec3,
    /// Lower corner of the grid along non-periodic axes [m].
    origin: DVec3,
    /// Number of cells along each axis.
    dims: [usize; 3],
    /// Which axes are periodic.
    periodic: [bool; 3],
    /// Box length along periodic axes, zero along the others [m].
    period: DVec3,
    /// CSR offsets: the elements of cell `c` are
    /// `cell_items[cell_start[c]..cell_start[c + 1]]`.
    cell_start: Vec<u32>,
    /// Element indices, grouped by cell, ascending within a cell.
    cell_items: Vec<u32>,
    /// Cell of each element.
    elem_cell: Vec<u32>,
}

impl CellList {
    /// Empty list.
    ///
    /// It holds no elements until [`CellList::rebuild`] is called;
    /// [`CellList::pairs_within`] then accepts only an empty slice.
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of cells along each axis (`[0, 0, 0]` before the first rebuild).
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Binning edge along each axis [m]: never below the `cell` passed to
    /// [`CellList::rebuild`], except along a periodic axis holding a single
    /// cell, where it is the box length.
    pub fn edge(&self) -> DVec3 {
        self.edge
    }

    /// Rebuild for `pos`, with cell edge `cell` [m] (the caller passes max diameter + skin).
    ///
    /// Periodic axes: `periodic[a]` with box length `period[a]` along axis a
    /// (the box spans [-period/2, period/2] along a periodic axis; positions
    /// may lie slightly outside and are wrapped). Along non-periodic axes the
    /// grid covers the bounding box of `pos`; `period[a]` is then ignored.
    ///
    /// The grid is capped at about 8 N cells (at least one): when the edge
    /// asked for would give more (a very elongated or sparse specimen), the
    /// edge is enlarged until it fits. All points with equal z give a single
    /// layer of cells along z.
    ///
    /// O(N) time; no allocation when the sizes are unchanged (the buffers are
    /// reused, and grow only when N or the number of cells exceeds all
    /// earlier rebuilds).
    ///
    /// # Panics
    ///
    /// If `cell` is not finite and positive, if a periodic axis has a box
    /// length that is not finite and positive, if a position is not finite,
    /// or if there are `u32::MAX` elements or more.
    pub fn rebuild(&mut self, pos: &[DVec3], cell: f64, periodic: [bool; 3], period: DVec3) {
        assert!(
            cell.is_finite() && cell > 0.0,
            "cell edge must be finite and positive, got {cell}"
        );
        for a in 0..3 {
            if periodic[a] {
                assert!(
                    period[a].is_finite() && period[a] > 0.0,
                    "periodic axis {a} needs a finite positive box length, got {}",
                    period[a]
                );
            }
        }
        let n = pos.len();
        assert!(n < u32::MAX as usize, "too many elements for a cell list");

        let mask = glam::BVec3::new(periodic[0], periodic[1], periodic[2]);
        let period = DVec3::select(mask, period, DVec3::ZERO);

        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for p in pos {
            assert!(p.is_finite(), "non-finite position {p}");
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        if n == 0 {
            lo = DVec3::ZERO;
            hi = DVec3::ZERO;
        }
        let extent = DVec3::select(mask, period, hi - lo);

        // Choose the binning edge: the one asked for, enlarged while the grid
        // would exceed the cap.
        let limit = n.saturating_mul(8).clamp(1, MAX_CELLS) as f64;
        let mut c = cell * (1.0 + MARGIN);
        let counts = loop {
            let mut counts = [1.0f64; 3];
            for a in 0..3 {
                let r = (extent[a] / c).min(1e12);
                counts[a] = if periodic[a] {
                    r.floor().max(1.0)
                } else {
                    r.floor() + 1.0
                };
            }
            let prod = counts[0] * counts[1] * counts[2];
            if prod <= limit {
                break counts;
            }
            let active = counts.iter().filter(|&&k| k > 1.0).count().max(1);
            c *= (prod / limit).powf(1.0 / active as f64).max(1.01);
        };
        let mut edge = DVec3::splat(c);
        let mut dims = [1usize; 3];
        for a in 0..3 {
            dims[a] = counts[a] as usize;
            if periodic[a] {
                edge[a] = period[a] / counts[a];
            }
        }
        self.cell = cell;
        self.edge = edge;
        self.origin = DVec3::select(mask, -0.5 * period, lo);
        self.dims = dims;
        self.periodic = periodic;
        self.period = period;

        // Cell of every element.
        let mut cells = std::mem::take(&mut self.elem_cell);
        cells.clear();
        cells.resize(n, 0);
        {
            let this = &*self;
            cells
                .par_iter_mut()
                .zip(pos.par_iter())
                .with_min_len(MIN_LEN)
                .for_each(|(c, p)| *c = this.cell_of(*p) as u32);
        }
        self.elem_cell = cells;

        // Counting sort into CSR form.
        let ncells = dims[0] * dims[1] * dims[2];
        self.cell_start.clear();
        self.cell_start.resize(ncells + 1, 0);
        for &c in &self.elem_cell {
            self.cell_start[c as usize + 1] += 1;
        }
        for c in 0..ncells {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        self.cell_items.clear();
        self.cell_items.resize(n, 0);
        for (i, &c) in self.elem_cell.iter().enumerate() {
            let slot = self.cell_start[c as usize];
            self.cell_items[slot as usize] = i as u32;
            self.cell_start[c as usize] = slot + 1;
        }
        // Each start has moved on to the next cell's start: shift back.
        for c in (1..=ncells).rev() {
            self.cell_start[c] = self.cell_start[c - 1];
        }
        self.cell_start[0] = 0;
    }

    /// Every unordered pair (i, j), i < j, whose centre distance (minimum image along periodic axes)
    /// is below `cutoff(i, j)`, appended to `out` as (i, j, image) where image: [i8; 3] is the periodic
    /// shift such that pos[j] + image ⊙ period − pos[i] is the short vector. Output order is
    /// deterministic and independent of thread count: sorted by (i, j, image).
    ///
    /// `cutoff` is called with `i < j`, and only for pairs closer than the
    /// `cell` edge. Earlier contents of `out` are kept. Each pair appears at
    /// most once, with its nearest image (when a box is shorter than twice
    /// the cutoff, farther images of the same pair, and images of an element
    /// with itself, are not reported). Image 0 is reported along
    /// non-periodic axes.
    ///
    /// The search reaches as far as the `cell` edge given to
    /// [`CellList::rebuild`]: cutoffs above it act as `cell`. `pos` is
    /// normally the slice the list was rebuilt from; it may also be a later
    /// configuration of the same elements (a Verlet skin), and every pair is
    /// still found as long as `cutoff(i, j)` plus twice the largest
    /// displacement since the rebuild stays within `cell`.
    ///
    /// O(N + pairs) time; allocates its temporary buffers (positions in cell
    /// order, the pairs of each chunk, one counter per element) on each call.
    ///
    /// # Panics
    ///
    /// If `pos.len()` differs from the number of elements at the last
    /// rebuild, or if a reported image does not fit in an `i8` (positions
    /// more than ~63 box lengths out of the box).
    pub fn pairs_within(
        &self,
        pos: &[DVec3],
        cutoff: impl Fn(usize, usize) -> f64 + Sync,
        out: &mut Vec<(u32, u32, [i8; 3])>,
    ) {
        let n = self.elem_cell.len();
        assert_eq!(
            pos.len(),
            n,
            "pairs_within got {} positions, the cell list was built for {n}",
            pos.len()
        );
        if n < 2 {
            return;
        }
        // Positions in CSR order, so that each cell's elements are contiguous.
        let sorted: Vec<DVec3> = self
            .cell_items
            .par_iter()
            .with_min_len(MIN_LEN)
            .map(|&i| pos[i as usize])
            .collect();
        let ncells = self.cell_start.len() - 1;
        let periodic = self.periodic.contains(&true);
        let chunks: Vec<Vec<Entry>> = (0..ncells.div_ceil(CHUNK_CELLS))
            .into_par_iter()
            .map(|k| {
                if periodic {
                    self.scan_chunk::<true>(k, &sorted, &cutoff)
                } else {
                    self.scan_chunk::<false>(k, &sorted, &cutoff)
                }
            })
            .collect();
        drop(sorted);

        // Counting sort by first element, then each element's pairs by j.
        let total: usize = chunks.iter().map(Vec::len).sum();
        assert!(total < u32::MAX as usize, "too many pairs");
        let mut next = vec![0u32; n + 1];
        for &(i, _, _) in chunks.iter().flatten() {
            next[i as usize + 1] += 1;
        }
        for e in 0..n {
            next[e + 1] += next[e];
        }
        let base = out.len();
        out.resize(base + total, (0, 0, [0; 3]));
        let tail = &mut out[base..];
        for &entry in chunks.iter().flatten() {
            let k = &mut next[entry.0 as usize];
            tail[*k as usize] = entry;
            *k += 1;
        }
        drop(chunks);
        tail.par_chunk_by_mut(|a, b| a.0 == b.0)
            .for_each(|group| group.sort_unstable_by_key(|e| e.1));
    }

    /// Flat index of the cell holding `p`.
    fn cell_of(&self, p: DVec3) -> usize {
        let mut idx = [0usize; 3];
        for a in 0..3 {
            let n = self.dims[a];
            if n <= 1 {
                continue;
            }
            let k = if self.periodic[a] {
                let u = p[a] / self.period[a];
                ((u - nearest(DVec3::splat(u)).x + 0.5) * n as f64) as usize
            } else {
                // A negative offset saturates to cell 0.
                ((p[a] - self.origin[a]) / self.edge[a]) as usize
            };
            idx[a] = k.min(n - 1);
        }
        idx[0] + self.dims[0] * (idx[1] + self.dims[1] * idx[2])
    }

    /// The distinct neighbours (offsets −1, 0, +1) of cell coordinate `x`
    /// along an axis of `n` cells, ascending; returns them and their count.
    fn neighbours(x: usize, n: usize, periodic: bool) -> ([usize; 3], usize) {
        let mut list = [0usize; 3];
        let mut len = 0;
        let mut push = |v: usize| {
            if !list[..len].contains(&v) {
                list[len] = v;
                len += 1;
            }
        };
        if x > 0 {
            push(x - 1);
        } else if periodic {
            push(n - 1);
        }
        push(x);
        if x + 1 < n {
            push(x + 1);
        } else if periodic {
            push(0);
        }
        list[..len].sort_unstable();
        (list, len)
    }

    /// The pairs met scanning cells `k·CHUNK_CELLS ..` of chunk `k`, as
    /// `(min, max, image)`, unsorted. Half shell: a pair of distinct cells
    /// is scanned from the one with the lower flat index, a pair within one
    /// cell from the lower slot.
    fn scan_chunk<const PERIODIC: bool>(
        &self,
        k: usize,
        sorted: &[DVec3],
        cutoff: &(impl Fn(usize, usize) -> f64 + Sync),
    ) -> Vec<Entry> {
        let ncells = self.cell_start.len() - 1;
        let c0 = k * CHUNK_CELLS;
        let c1 = (c0 + CHUNK_CELLS).min(ncells);
        let mut pairs: Vec<Entry> = Vec::new();

        let [nx, ny, nz] = self.dims;
        let reach2 = self.cell * self.cell;
        let period = self.period;
        let inv_period = DVec3::select(
            glam::BVec3::new(self.periodic[0], self.periodic[1], self.periodic[2]),
            1.0 / period,
            DVec3::ZERO,
        );
        let items = &self.cell_items;
        let start = &self.cell_start;
        let mut ranges = [(0usize, 0usize); 27];

        for c in c0..c1 {
            let a0 = start[c] as usize;
            let a1 = start[c + 1] as usize;
            if a0 == a1 {
                continue;
            }
            // Slot ranges of the neighbour cells above this one, merged
            // where contiguous; the first is the cell's own (trimmed below).
            let (x, y, z) = (c % nx, (c / nx) % ny, c / (nx * ny));
            let (xs, lx) = Self::neighbours(x, nx, self.periodic[0]);
            let (ys, ly) = Self::neighbours(y, ny, self.periodic[1]);
            let (zs, lz) = Self::neighbours(z, nz, self.periodic[2]);
            ranges[0] = (a1, a1);
            let mut nr = 1;
            for &cz in &zs[..lz] {
                for &cy in &ys[..ly] {
                    for &cx in &xs[..lx] {
                        let nb = cx + nx * (cy + ny * cz);
                        if nb <= c {
                            continue;
                        }
                        let b0 = start[nb] as usize;
                        let b1 = start[nb + 1] as usize;
                        if b0 == b1 {
                            continue;
                        }
                        if ranges[nr - 1].1 == b0 {
                            ranges[nr - 1].1 = b1;
                        } else {
                            ranges[nr] = (b0, b1);
                            nr += 1;
                        }
                    }
                }
            }

            for a in a0..a1 {
                let i = items[a];
                let pi = sorted[a];
                ranges[0].0 = a + 1;
                for &(b0, b1) in &ranges[..nr] {
                    for (&j, &pj) in items[b0..b1].iter().zip(&sorted[b0..b1]) {
                        let d0 = pj - pi;
                        let (img, r2) = if PERIODIC {
                            let img = -nearest(d0 * inv_period);
                            (img, (d0 + img * period).length_squared())
                        } else {
                            (DVec3::ZERO, d0.length_squared())
                        };
                        if r2 >= reach2 {
                            continue;
                        }
                        let (lo, hi, img) = if i < j { (i, j, img) } else { (j, i, -img) };
                        let cut = cutoff(lo as usize, hi as usize);
                        if r2 < cut * cut {
                            assert!(
                                img.abs().max_element() <= 127.0,
                                "periodic image of pair ({lo}, {hi}) does not fit in i8"
                            );
                            pairs.push((lo, hi, [img.x as i8, img.y as i8, img.z as i8]));
                        }
                    }
                }
            }
        }
        pairs
    }
}

/// Component-wise rounding to the nearest integer (halves to even), exact
/// for |x| < 2⁵¹: adding and subtracting 1.5·2⁵² leaves no fraction bits.
/// Branch-free and without a libm call on baseline x86-64.
fn nearest(v: DVec3) -> DVec3 {
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    (v + SHIFT) - SHIFT
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::time::Instant;

    /// Random centres: uniform in `[lo, hi]` per axis, sizes in `[0.6, 1.0]`.
    fn random_points(seed: u64, n: usize, lo: DVec3, hi: DVec3) -> (Vec<DVec3>, Vec<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut pos = Vec::with_capacity(n);
        let mut size = Vec::with_capacity(n);
        for _ in 0..n {
            let u = DVec3::new(rng.gen(), rng.gen(), rng.gen());
            pos.push(lo + u * (hi - lo));
            size.push(rng.gen_range(0.6..1.0));
        }
        (pos, size)
    }

    /// O(N²) reference, nearest of the 27 images along the periodic axes.
    fn brute(
        pos: &[DVec3],
        cutoff: &dyn Fn(usize, usize) -> f64,
        periodic: [bool; 3],
        period: DVec3,
    ) -> Vec<Entry> {
        let range = |p: bool| if p { -1..=1 } else { 0..=0 };
        let mut images = Vec::new();
        for sz in range(periodic[2]) {
            for sy in range(periodic[1]) {
                for sx in range(periodic[0]) {
                    images.push([sx as i8, sy as i8, sz as i8]);
                }
            }
        }
        let per = DVec3::select(
            glam::BVec3::new(periodic[0], periodic[1], periodic[2]),
            period,
            DVec3::ZERO,
        );
        let mut out = Vec::new();
        for i in 0..pos.len() {
            for j in i + 1..pos.len() {
                let d0 = pos[j] - pos[i];
                let mut best = (f64::INFINITY, [0i8; 3]);
                for s in &images {
                    let sv = DVec3::new(s[0] as f64, s[1] as f64, s[2] as f64);
                    let r2 = (d0 + sv * per).length_squared();
                    if r2 < best.0 {
                        best = (r2, *s);
                    }
                }
                let cut = cutoff(i, j);
                if best.0 < cut * cut {
                    out.push((i as u32, j as u32, best.1));
                }
            }
        }
        out
    }

    /// Cell list search for the standard cutoff 1.05·(sᵢ + sⱼ)/2, with
    /// cell = 1.05·max size.
    fn search(
        pos: &[DVec3],
        size: &[f64],
        periodic: [bool; 3],
        period: DVec3,
    ) -> (CellList, Vec<Entry>) {
        let cell = 1.05 * size.iter().cloned().fold(0.0, f64::max);
        let mut cl = CellList::new();
        cl.rebuild(pos, cell, periodic, period);
        let mut out = Vec::new();
        cl.pairs_within(pos, |i, j| 0.5 * (size[i] + size[j]) * 1.05, &mut out);
        (cl, out)
    }

    /// Search and compare with the brute force; returns the list and the
    /// number of pairs.
    fn check(pos: &[DVec3], size: &[f64], periodic: [bool; 3], period: DVec3) -> (CellList, usize) {
        let (cl, got) = search(pos, size, periodic, period);
        let want = brute(
            pos,
            &|i, j| 0.5 * (size[i] + size[j]) * 1.05,
            periodic,
            period,
        );
        assert_eq!(got.len(), want.len(), "pair count");
        assert_eq!(got, want);
        // Every reported image gives the short vector.
        for &(i, j, s) in &got {
            let sv = DVec3::new(s[0] as f64, s[1] as f64, s[2] as f64);
            let d = pos[j as usize]
                + sv * DVec3::select(
                    glam::BVec3::new(periodic[0], periodic[1], periodic[2]),
                    period,
                    DVec3::ZERO,
                )
                - pos[i as usize];
            assert!(d.length() < 1.05 * 1.0 + 1e-12);
        }
        (cl, got.len())
    }

    /// Points spanning `[-0.55 L, 0.55 L]` along periodic axes (some outside
    /// the box) and `[0, extent]` along the others.
    fn box_points(seed: u64, n: usize, periodic: [bool; 3], len: DVec3) -> (Vec<DVec3>, Vec<f64>) {
        let mask = glam::BVec3::new(periodic[0], periodic[1], periodic[2]);
        let lo = DVec3::select(mask, -0.55 * len, DVec3::ZERO);
        let hi = DVec3::select(mask, 0.55 * len, len);
        random_points(seed, n, lo, hi)
    }

    #[test]
    fn cells_match_brute_force_3d() {
        let (pos, size) = random_points(1, 2000, DVec3::ZERO, DVec3::splat(8.0));
        let (_, npairs) = check(&pos, &size, [false; 3], DVec3::ZERO);
        assert!(npairs > 2000, "too few pairs to be a test: {npairs}");
    }

    #[test]
    fn cells_match_brute_force_periodic() {
        let l = DVec3::splat(8.0);
        // All three axes periodic.
        let (pos, size) = box_points(2, 2000, [true; 3], l);
        let (cl, npairs) = check(&pos, &size, [true; 3], l);
        assert_eq!(cl.dims(), [7, 7, 7]);
        assert!(npairs > 2000);
        // Only one axis periodic.
        for a in 0..3 {
            let mut periodic = [false; 3];
            periodic[a] = true;
            let (pos, size) = box_points(3 + a as u64, 2000, periodic, l);
            check(&pos, &size, periodic, l);
        }
    }

    #[test]
    fn cells_periodic_box_two_cells_wide() {
        // The largest cutoff is the cell edge, 1.05; a box 2.5 cutoffs wide
        // holds two cells along each periodic axis.
        let w = 2.5 * 1.05;
        let size = |n: usize| vec![1.0; n];
        // All three axes periodic, 2 × 2 × 2 cells.
        let l = DVec3::splat(w);
        let (pos, _) = box_points(10, 400, [true; 3], l);
        let (cl, npairs) = check(&pos, &size(400), [true; 3], l);
        assert_eq!(cl.dims(), [2, 2, 2]);
        assert!(npairs > 1000);
        // One periodic axis 2 cells wide, a long non-periodic rod.
        let l = DVec3::new(w, 20.0, 4.0);
        let (pos, size_r) = box_points(11, 2000, [true, false, false], l);
        let (cl, _) = check(&pos, &size_r, [true, false, false], l);
        assert_eq!(cl.dims()[0], 2);
        // Mixed: y periodic 2 cells wide, z periodic wide, x not.
        let l = DVec3::new(6.0, w, 6.0);
        let (pos, size_m) = box_points(12, 2000, [false, true, true], l);
        let (cl, _) = check(&pos, &size_m, [false, true, true], l);
        assert_eq!(cl.dims()[1], 2);
        // Narrower still: 1.5 cutoffs, a single cell along the axis.
        let l = DVec3::new(1.5 * 1.05, 10.0, 10.0);
        let (pos, size_n) = box_points(13, 2000, [true, false, false], l);
        let (cl, _) = check(&pos, &size_n, [true, false, false], l);
        assert_eq!(cl.dims()[0], 1);
    }

    #[test]
    fn cells_periodic_image_by_hand() {
        let pos = [DVec3::new(-4.5, 0.0, 0.0), DVec3::new(4.5, 0.2, 0.0)];
        let mut cl = CellList::new();
        cl.rebuild(&pos, 1.5, [true, false, false], DVec3::new(10.0, 0.0, 0.0));
        let mut out = vec![(7, 7, [0; 3])];
        cl.pairs_within(&pos, |_, _| 1.5, &mut out);
        // pos[1] − 10 x̂ − pos[0] = (−1, 0.2, 0).
        assert_eq!(out, vec![(7, 7, [0; 3]), (0, 1, [-1, 0, 0])]);
        // Wrapped positions far outside the box give the same pair.
        let moved = [pos[0] + DVec3::new(30.0, 0.0, 0.0), pos[1]];
        cl.rebuild(
            &moved,
            1.5,
            [true, false, false],
            DVec3::new(10.0, 0.0, 0.0),
        );
        out.clear();
        cl.pairs_within(&moved, |_, _| 1.5, &mut out);
        assert_eq!(out, vec![(0, 1, [2, 0, 0])]);
    }

    #[test]
    fn cells_match_brute_force_2d() {
        let flat = |(pos, size): (Vec<DVec3>, Vec<f64>)| {
            let pos: Vec<DVec3> = pos.iter().map(|p| DVec3::new(p.x, p.y, 0.0)).collect();
            (pos, size)
        };
        let (pos, size) = flat(random_points(20, 2000, DVec3::ZERO, DVec3::splat(30.0)));
        let (cl, npairs) = check(&pos, &size, [false; 3], DVec3::ZERO);
        assert_eq!(cl.dims()[2], 1);
        assert!(npairs > 1000);
        // Periodic in x and y (z periodic too: one layer, nothing changes).
        let l = DVec3::new(30.0, 30.0, 1.0);
        for periodic in [
            [true, true, false],
            [true, true, true],
            [true, false, false],
        ] {
            let (pos, size) = flat(box_points(21, 2000, periodic, l));
            let (cl, _) = check(&pos, &size, periodic, l);
            assert_eq!(cl.dims()[2], 1);
        }
        // A strip two cells wide.
        let l = DVec3::new(2.5 * 1.05, 100.0, 0.0);
        let (pos, size) = flat(box_points(22, 2000, [true, false, false], l));
        let (cl, _) = check(&pos, &size, [true, false, false], l);
        assert_eq!((cl.dims()[0], cl.dims()[2]), (2, 1));
    }

    #[test]
    fn cells_empty_single_and_elongated() {
        let mut cl = CellList::new();
        let mut out = Vec::new();
        cl.pairs_within(&[], |_, _| 1.0, &mut out);
        cl.rebuild(&[], 1.0, [false; 3], DVec3::ZERO);
        cl.pairs_within(&[], |_, _| 1.0, &mut out);
        cl.rebuild(&[], 1.0, [true; 3], DVec3::ONE);
        cl.pairs_within(&[], |_, _| 1.0, &mut out);
        assert!(out.is_empty());

        let one = [DVec3::new(3.0, -2.0, 1.0)];
        cl.rebuild(&one, 1.0, [false; 3], DVec3::ZERO);
        assert_eq!(cl.dims(), [1, 1, 1]);
        cl.pairs_within(&one, |_, _| 1.0, &mut out);
        cl.rebuild(&one, 1.0, [true; 3], DVec3::splat(1000.0));
        assert!(cl.dims().iter().product::<usize>() <= 8);
        cl.pairs_within(&one, |_, _| 1.0, &mut out);
        assert!(out.is_empty());

        // A needle 10⁷ long with a dense cluster at one end: the grid is
        // capped at 8 N cells and stays exact.
        let (mut pos, size) = random_points(30, 3000, DVec3::ZERO, DVec3::new(1e7, 2.0, 2.0));
        for p in pos.iter_mut().take(1500) {
            p.x *= 1e-6;
        }
        let (cl, npairs) = check(&pos, &size, [false; 3], DVec3::ZERO);
        assert!(cl.dims().iter().product::<usize>() <= 8 * 3000);
        assert!(npairs > 100);
        // Two far-apart points, 2D.
        let two = [DVec3::ZERO, DVec3::new(1e12, 0.0, 0.0)];
        let (cl, npairs) = check(&two, &[1.0, 1.0], [false; 3], DVec3::ZERO);
        assert!(cl.dims().iter().product::<usize>() <= 16);
        assert_eq!(npairs, 0);
    }

    #[test]
    fn cells_same_output_for_1_and_2_threads() {
        let l = DVec3::new(40.0, 30.0, 20.0);
        let periodic = [true, false, true];
        let (pos, size) = box_points(40, 30_000, periodic, l);
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| search(&pos, &size, periodic, l))
        };
        let (cl, one) = run(1);
        let (_, two) = run(2);
        assert!(cl.dims().iter().product::<usize>() > 8 * CHUNK_CELLS);
        assert!(one.len() > 30_000);
        assert_eq!(one, two);
        // Sorted by (i, j, image), each pair once.
        assert!(one.windows(2).all(|w| (w[0].0, w[0].1) < (w[1].0, w[1].1)));
        assert!(one.iter().all(|e| e.0 < e.1));
    }

    #[test]
    fn cells_rebuild_reuses_buffers() {
        let (pos, _) = random_points(50, 5000, DVec3::ZERO, DVec3::splat(15.0));
        let mut cl = CellList::new();
        let snapshot = |cl: &CellList| {
            [
                (cl.cell_start.capacity(), cl.cell_start.as_ptr() as usize),
                (cl.cell_items.capacity(), cl.cell_items.as_ptr() as usize),
                (cl.elem_cell.capacity(), cl.elem_cell.as_ptr() as usize),
            ]
        };
        cl.rebuild(&pos, 1.05, [false; 3], DVec3::ZERO);
        let first = snapshot(&cl);
        cl.rebuild(&pos, 1.05, [false; 3], DVec3::ZERO);
        assert_eq!(snapshot(&cl), first);
        // Same sizes, moved positions; then fewer cells.
        let moved: Vec<DVec3> = pos.iter().map(|p| *p * 0.999 + DVec3::X).collect();
        cl.rebuild(&moved, 1.05, [false; 3], DVec3::ZERO);
        assert_eq!(snapshot(&cl), first);
        cl.rebuild(&pos, 2.0, [false; 3], DVec3::ZERO);
        assert_eq!(snapshot(&cl), first);
    }

    #[test]
    fn cells_verlet_skin_finds_moved_pairs() {
        // Rebuild with a skin, move every element by less than skin/2: the
        // search on the new positions still matches the brute force.
        let (pos, _) = random_points(60, 2000, DVec3::ZERO, DVec3::splat(10.0));
        let mut rng = ChaCha8Rng::seed_from_u64(61);
        let skin = 0.2;
        let mut cl = CellList::new();
        cl.rebuild(&pos, 1.0 + skin, [false; 3], DVec3::ZERO);
        let moved: Vec<DVec3> = pos
            .iter()
            .map(|p| {
                let u = DVec3::new(rng.gen(), rng.gen(), rng.gen()) - 0.5;
                *p + u.normalize_or_zero() * rng.gen_range(0.0..0.5 * skin)
            })
            .collect();
        let mut out = Vec::new();
        cl.pairs_within(&moved, |_, _| 1.0, &mut out);
        assert_eq!(out, brute(&moved, &|_, _| 1.0, [false; 3], DVec3::ZERO));
    }

    /// Best of two rounds of (rebuild, pairs_within) in ms, and the pair count.
    fn time_search(
        cl: &mut CellList,
        pos: &[DVec3],
        periodic: bool,
        side: f64,
    ) -> (f64, f64, usize) {
        let mut out = Vec::new();
        let mut best = (f64::INFINITY, f64::INFINITY);
        for _ in 0..2 {
            let t0 = Instant::now();
            cl.rebuild(pos, 1.05, [periodic; 3], DVec3::splat(side));
            let t1 = Instant::now();
            out.clear();
            cl.pairs_within(pos, |_, _| 1.05, &mut out);
            let t2 = Instant::now();
            best.0 = best.0.min((t1 - t0).as_secs_f64() * 1e3);
            best.1 = best.1.min((t2 - t1).as_secs_f64() * 1e3);
        }
        (best.0, best.1, out.len())
    }

    #[test]
    fn cells_timing_million() {
        // 10⁶ random centres at the fcc number density √2/d³ (d = 1), cutoff
        // and cell 1.05 d. A print, not an assertion; run alone for a clean
        // figure: cargo test --release -p mca-core --lib cells_timing -- --nocapture
        let n = 1_000_000;
        let side = (n as f64 / 2f64.sqrt()).cbrt();
        let (pos, _) = random_points(70, n, DVec3::ZERO, DVec3::splat(side));
        let mut cl = CellList::new();
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            for periodic in [false, true] {
                let (rebuild, pairs, count) =
                    pool.install(|| time_search(&mut cl, &pos, periodic, side));
                println!(
                    "cells timing: N = {n}, {} cells, {threads} thread(s), periodic {periodic}: \
                     rebuild {rebuild:.1} ms, pairs_within {pairs:.1} ms, {count} pairs",
                    cl.dims().iter().product::<usize>(),
                );
            }
        }
    }
}
