//! Contact areas and element volumes that satisfy the consistency condition.
//!
//! Regular lattices take the nominal areas of the table in `lattice.rs`.
//! A jittered lattice (centres displaced at random, uniformly within ±jitter·d
//! along each in-plane axis, with a fixed seed) takes the "closure projection"
//! of spec §1.4: the nominal areas are changed by the least-norm relative
//! amounts `x_p` (S_p = S⁰_p (1 + x_p)) that make
//!
//! * every element closed, `Σ_j S_ij n_ij = 0` (dim·N constraints), and
//! * the block's fabric exact, `Σ_pairs r S n⊗n = V I` (6 or 3 constraints),
//!
//! then `Ω_i = Σ_j q_ij S_ij / dim`. The least-norm problem is solved through
//! its normal equations `A Aᵀ y = b`, `x = Aᵀ y`, by Jacobi-preconditioned
//! conjugate gradients, matrix-free. The deviatoric part of the per-element
//! residual of F3 cannot be zeroed with positive areas; it is reported.
//!
//! [`area_projection`] generalizes the projection to hard rows held exactly
//! and soft rows fitted in least squares, each a component of an element's
//! closure or fabric; the surface correction of carved specimens
//! (`specimen.rs`) uses it.

use super::lattice::LatticeBlock;
use crate::math::Sym;
use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

/// How well a block's geometry satisfies the consistency condition F3.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct GeometryReport {
    /// Jitter of the centres as a fraction of d.
    pub jitter: f64,
    /// max_i |Σ_j S_ij n_ij| / Σ_j S_ij.
    pub closure_max: f64,
    /// max_i |Σ_j q_ij S_ij / (dim Ω_i) − 1|.
    pub trace_max: f64,
    /// Largest component of Σ_pairs r S n⊗n / V − I.
    pub global_max: f64,
    /// RMS over elements of the spectral norm (largest |eigenvalue|) of
    /// A_i = Σ_j q S n⊗n / Ω_i − I, the per-element residual of F3.
    pub deviatoric_rms: f64,
    /// Largest such norm.
    pub deviatoric_max: f64,
    /// Smallest and largest area correction factor S/S⁰.
    pub area_factor_range: [f64; 2],
    /// Conjugate-gradient iterations used (0 for regular lattices).
    pub iterations: usize,
    /// The surface correction of a carved specimen (zero for a block).
    pub surface: SurfaceReport,
}

/// How well a carved specimen's free surfaces satisfy F3 after the surface
/// correction: every element's closure along the directions it keeps, and
/// the part of a surface element's fabric deficit Ω I − F tangential to its
/// free surfaces (the components t⊗t and n⊗t), over Ω.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SurfaceReport {
    /// Elements on a free surface.
    pub elements: usize,
    /// max_i |closure along the kept directions| / Σ_j S_ij, over all elements.
    pub closure_max: f64,
    /// RMS over surface elements of the tangential fabric deficit before the
    /// correction.
    pub fabric_rms_before: f64,
    /// The same after the correction.
    pub fabric_rms: f64,
    /// Its largest value after the correction.
    pub fabric_max: f64,
    /// Largest change of an interior element's fabric, over Ω (Frobenius).
    pub interior_change_max: f64,
    /// Largest residual of the exact (hard) rows, relative to the largest
    /// right-hand side.
    pub hard_residual: f64,
    /// Smallest and largest area factor of the bonds allowed to change.
    pub area_factor_range: [f64; 2],
    /// Conjugate-gradient iterations over all passes.
    pub iterations: usize,
    /// Iterated least-squares passes.
    pub passes: usize,
    /// Whether the interior fabric was held exactly (regular lattices, only
    /// bonds between surface elements changed) rather than its trace.
    pub exact_interior: bool,
}

/// Errors of the geometry build.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GeometryError {
    /// The correction would need a non-positive area.
    #[error("jitter {jitter} is too large: the closure correction needs an area factor of {factor:.3} (must stay above 0.05); use a jitter of at most 0.15")]
    JitterTooLarge {
        /// Requested jitter.
        jitter: f64,
        /// Smallest area factor found.
        factor: f64,
    },
    /// The surface correction would need a non-positive area.
    #[error("the surface correction needs an area factor of {factor:.3} (must stay above 0.05)")]
    SurfaceArea {
        /// Smallest area factor found.
        factor: f64,
    },
    /// The solver did not converge.
    #[error("the closure correction of the jittered packing did not converge (residual {residual:.3e} after {iterations} iterations)")]
    NoConvergence {
        /// Relative residual reached.
        residual: f64,
        /// Iterations made.
        iterations: usize,
    },
}

/// Areas and volumes of a block.
#[derive(Clone, Debug)]
pub struct BlockGeometry {
    /// Contact area of each block pair [m²].
    pub areas: Vec<f64>,
    /// Volume of each element [m³].
    pub volumes: Vec<f64>,
    /// Quality of the consistency condition.
    pub report: GeometryReport,
}

/// Displace the block's centres by the jitter (if any) and compute areas and
/// volumes satisfying F3 as far as positive areas allow.
pub fn build_geometry(
    block: &mut LatticeBlock,
    jitter: f64,
    seed: u64,
    thickness: f64,
) -> Result<BlockGeometry, GeometryError> {
    let lat = block.lattice;
    let d = block.element_size;
    let dim = lat.dimension();
    let s0 = lat.nominal_area(d, thickness);
    let n = block.positions.len();
    let np = block.pairs.len();
    if jitter > 0.0 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for p in block.positions.iter_mut() {
            let mut dx = DVec3::ZERO;
            for a in 0..dim {
                dx[a] = rng.gen_range(-jitter..=jitter) * d;
            }
            *p += dx;
        }
    }
    let bonds: Vec<DVec3> = block.pairs.iter().map(|p| block.bond_vector(p)).collect();
    let mut areas = vec![s0; np];
    let mut iterations = 0;
    if jitter > 0.0 {
        let vol = block.size.x * block.size.y * block.size.z;
        let (x, it) = closure_projection(block, &bonds, s0, vol, dim)?;
        iterations = it;
        for (a, xp) in areas.iter_mut().zip(&x) {
            *a = s0 * (1.0 + xp);
        }
        let fmin = x.iter().fold(f64::INFINITY, |m, v| m.min(1.0 + v));
        if fmin < 0.05 {
            return Err(GeometryError::JitterTooLarge {
                jitter,
                factor: fmin,
            });
        }
    }
    let mut volumes = vec![0.0; n];
    if jitter > 0.0 {
        for (k, p) in block.pairs.iter().enumerate() {
            let w = 0.5 * bonds[k].length() * areas[k] / dim as f64;
            volumes[p.i as usize] += w;
            volumes[p.j as usize] += w;
        }
        // One global factor on areas and volumes so that Σ Ω = V exactly.
        let vol = block.size.x * block.size.y * block.size.z;
        let c = vol / volumes.iter().sum::<f64>();
        areas.iter_mut().for_each(|a| *a *= c);
        volumes.iter_mut().for_each(|v| *v *= c);
    } else {
        volumes.fill(lat.nominal_volume(d, thickness));
    }
    let report = report(block, &bonds, &areas, &volumes, jitter, s0, iterations);
    Ok(BlockGeometry {
        areas,
        volumes,
        report,
    })
}

fn fabric_components(dim: usize) -> &'static [(usize, usize)] {
    if dim == 3 {
        &[(0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)]
    } else {
        &[(0, 0), (1, 1), (0, 1)]
    }
}

/// Least-norm relative area corrections; returns them and the iteration count.
fn closure_projection(
    block: &LatticeBlock,
    bonds: &[DVec3],
    s0: f64,
    vol: f64,
    dim: usize,
) -> Result<(Vec<f64>, usize), GeometryError> {
    let n = block.positions.len();
    let comps = fabric_components(dim);
    let nc = comps.len();
    let d = block.element_size;
    // Global rows are scaled by 1/d so that their entries are of the size of
    // the element rows'.
    let g = 1.0 / d;
    let normals: Vec<DVec3> = bonds.iter().map(|r| *r / r.length()).collect();
    let lengths: Vec<f64> = bonds.iter().map(|r| r.length()).collect();
    let rows = dim * n + nc;
    let apply_at = |y: &[f64], x: &mut [f64]| {
        for (k, p) in block.pairs.iter().enumerate() {
            let nn = normals[k];
            let (i, j) = (p.i as usize, p.j as usize);
            let mut v = 0.0;
            for a in 0..dim {
                v += nn[a] * (y[dim * i + a] - y[dim * j + a]);
            }
            let mut w = 0.0;
            for (c, &(a, b)) in comps.iter().enumerate() {
                w += nn[a] * nn[b] * y[dim * n + c];
            }
            x[k] = s0 * v + g * s0 * lengths[k] * w;
        }
    };
    let apply_a = |x: &[f64], out: &mut [f64]| {
        out.fill(0.0);
        for (k, p) in block.pairs.iter().enumerate() {
            let nn = normals[k];
            let (i, j) = (p.i as usize, p.j as usize);
            for a in 0..dim {
                out[dim * i + a] += s0 * nn[a] * x[k];
                out[dim * j + a] -= s0 * nn[a] * x[k];
            }
            for (c, &(a, b)) in comps.iter().enumerate() {
                out[dim * n + c] += g * s0 * lengths[k] * nn[a] * nn[b] * x[k];
            }
        }
    };
    // Right-hand side: the residual of the constraints at x = 0.
    let ones = vec![0.0; bonds.len()];
    let mut b = vec![0.0; rows];
    apply_a(&ones, &mut b);
    for (k, p) in block.pairs.iter().enumerate() {
        let nn = normals[k];
        let (i, j) = (p.i as usize, p.j as usize);
        for a in 0..dim {
            b[dim * i + a] -= s0 * nn[a];
            b[dim * j + a] += s0 * nn[a];
        }
        for (c, &(a, bb)) in comps.iter().enumerate() {
            b[dim * n + c] -= g * s0 * lengths[k] * nn[a] * nn[bb];
        }
    }
    for (c, &(a, bb)) in comps.iter().enumerate() {
        if a == bb {
            b[dim * n + c] += g * vol;
        }
    }
    // Jacobi preconditioner: the diagonal of A Aᵀ.
    let mut diag = vec![0.0; rows];
    for (k, p) in block.pairs.iter().enumerate() {
        let nn = normals[k];
        for a in 0..dim {
            let v = (s0 * nn[a]).powi(2);
            diag[dim * p.i as usize + a] += v;
            diag[dim * p.j as usize + a] += v;
        }
        for (c, &(a, bb)) in comps.iter().enumerate() {
            diag[dim * n + c] += (g * s0 * lengths[k] * nn[a] * nn[bb]).powi(2);
        }
    }
    let project = |v: &mut [f64]| {
        // Remove the rigid-translation null space from the element rows.
        for a in 0..dim {
            let mean = (0..n).map(|i| v[dim * i + a]).sum::<f64>() / n as f64;
            for i in 0..n {
                v[dim * i + a] -= mean;
            }
        }
    };
    let bnorm = b.iter().map(|v| v * v).sum::<f64>().sqrt();
    let mut y = vec![0.0; rows];
    let mut r = b.clone();
    project(&mut r);
    let mut z: Vec<f64> = r
        .iter()
        .zip(&diag)
        .map(|(r, d)| r / d.max(1e-300))
        .collect();
    let mut p = z.clone();
    let mut rz: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
    let mut tmp_x = vec![0.0; bonds.len()];
    let mut ap = vec![0.0; rows];
    let max_it = 20_000;
    let tol = 1e-13;
    let mut it = 0;
    let mut rnorm = r.iter().map(|v| v * v).sum::<f64>().sqrt();
    while it < max_it && rnorm > tol * bnorm {
        apply_at(&p, &mut tmp_x);
        apply_a(&tmp_x, &mut ap);
        project(&mut ap);
        let pap: f64 = p.iter().zip(&ap).map(|(a, b)| a * b).sum();
        if pap <= 0.0 {
            break;
        }
        let alpha = rz / pap;
        for k in 0..rows {
            y[k] += alpha * p[k];
            r[k] -= alpha * ap[k];
        }
        for k in 0..rows {
            z[k] = r[k] / diag[k].max(1e-300);
        }
        let rz_new: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
        let beta = rz_new / rz;
        rz = rz_new;
        for k in 0..rows {
            p[k] = z[k] + beta * p[k];
        }
        rnorm = r.iter().map(|v| v * v).sum::<f64>().sqrt();
        it += 1;
    }
    if rnorm > 1e-9 * bnorm {
        return Err(GeometryError::NoConvergence {
            residual: rnorm / bnorm,
            iterations: it,
        });
    }
    let mut x = vec![0.0; bonds.len()];
    apply_at(&y, &mut x);
    Ok((x, it))
}

/// The conditions one element keeps in a least-norm area projection: rows
/// of its closure `Σ_j S_ij n_ij` and of its fabric `F_i = Σ_j q_ij S_ij
/// n_ij ⊗ n_ij`, each read along a unit vector `t` (`t · C_i`) or an
/// orthonormal symmetric tensor `G` (`G : F_i`).
#[derive(Clone, Debug, Default)]
pub(crate) struct ElementRows {
    /// Closure directions, held exactly (hard rows).
    pub closure: Vec<DVec3>,
    /// Fabric components held exactly (hard rows).
    pub hard: Vec<Sym>,
    /// Fabric components fitted in least squares (soft rows).
    pub soft: Vec<Sym>,
    /// Target of the closure; `None` keeps the current one.
    pub closure_target: Option<DVec3>,
    /// Target of the fabric; `None` keeps the current one.
    pub fabric_target: Option<Sym>,
}

/// The pairs of a projection: endpoints, unit normal from i to j, area and
/// contact-point distances.
pub(crate) struct ProjectionPairs<'a> {
    pub ends: &'a [(usize, usize)],
    pub normals: &'a [DVec3],
    pub areas: &'a [f64],
    pub q: &'a [(f64, f64)],
    /// Weight of each pair's change: the norm minimized is Σ (x_k/w_k)²,
    /// and a pair of weight 0 keeps its area.
    pub weight: &'a [f64],
}

/// Result of [`area_projection`].
#[derive(Clone, Debug, Default)]
pub(crate) struct Projection {
    /// Relative area changes x (S = S⁰(1 + x)); zero for inactive pairs.
    pub x: Vec<f64>,
    /// Conjugate-gradient iterations over all outer passes.
    pub iterations: usize,
    /// Outer (iterated-Tikhonov) passes.
    pub passes: usize,
    /// Largest hard-row residual, relative to the largest right-hand side.
    pub hard_residual: f64,
}

/// `n · G · n`.
#[inline]
fn nn(g: &Sym, n: DVec3) -> f64 {
    n.dot(g.dot(n))
}

/// A row-compressed sparse matrix.
struct Csr {
    start: Vec<usize>,
    col: Vec<u32>,
    val: Vec<f64>,
}

impl Csr {
    fn rows(&self) -> usize {
        self.start.len() - 1
    }

    fn mul(&self, x: &[f64], out: &mut [f64]) {
        out.par_iter_mut()
            .with_min_len(4096)
            .enumerate()
            .for_each(|(r, o)| {
                let mut s = 0.0;
                for k in self.start[r]..self.start[r + 1] {
                    s += self.val[k] * x[self.col[k] as usize];
                }
                *o = s;
            });
    }

    /// The transpose, as another row-compressed matrix with `cols` rows.
    fn transpose(&self, cols: usize) -> Csr {
        let mut count = vec![0usize; cols + 1];
        for &c in &self.col {
            count[c as usize + 1] += 1;
        }
        for c in 0..cols {
            count[c + 1] += count[c];
        }
        let mut next = count.clone();
        let mut col = vec![0u32; self.col.len()];
        let mut val = vec![0.0; self.val.len()];
        for r in 0..self.rows() {
            for k in self.start[r]..self.start[r + 1] {
                let c = self.col[k] as usize;
                col[next[c]] = r as u32;
                val[next[c]] = self.val[k];
                next[c] += 1;
            }
        }
        Csr {
            start: count,
            col,
            val,
        }
    }
}

/// Whether a row's entries are all negligible against a typical entry.
fn empty_row(vals: &[f64], typical: f64) -> bool {
    vals.iter().all(|v| v.abs() <= 1e-12 * typical.abs())
}

/// Block-Jacobi preconditioner of A Aᵀ + δ P_soft: the dense block of the
/// rows of each element (they share its pairs), Cholesky-factored with a
/// small shift so that rows made dependent by the band edge stay safe.
struct BlockJacobi {
    blocks: Vec<(usize, usize)>,
    /// Lower Cholesky factors, row-major, one per block.
    factors: Vec<Vec<f64>>,
}

impl BlockJacobi {
    fn new(a: &Csr, blocks: &[(usize, usize)], diag: &[f64]) -> BlockJacobi {
        let mut factors = Vec::with_capacity(blocks.len());
        for &(f, e) in blocks {
            let nb = e - f;
            let mut m = vec![0.0; nb * nb];
            for r in 0..nb {
                let rr = &a.val[a.start[f + r]..a.start[f + r + 1]];
                for c in 0..=r {
                    let cc = &a.val[a.start[f + c]..a.start[f + c + 1]];
                    let v: f64 = rr.iter().zip(cc).map(|(x, y)| x * y).sum();
                    m[r * nb + c] = v;
                    m[c * nb + r] = v;
                }
                // The diagonal carries the δ of soft rows.
                m[r * nb + r] = diag[f + r];
            }
            let shift = 1e-8 * (0..nb).map(|r| m[r * nb + r]).fold(0.0f64, f64::max);
            for r in 0..nb {
                m[r * nb + r] += shift;
            }
            // In-place Cholesky.
            for j in 0..nb {
                let mut d = m[j * nb + j];
                for k in 0..j {
                    d -= m[j * nb + k] * m[j * nb + k];
                }
                let d = d.max(shift.max(1e-300)).sqrt();
                m[j * nb + j] = d;
                for i in j + 1..nb {
                    let mut v = m[i * nb + j];
                    for k in 0..j {
                        v -= m[i * nb + k] * m[j * nb + k];
                    }
                    m[i * nb + j] = v / d;
                }
            }
            factors.push(m);
        }
        BlockJacobi {
            blocks: blocks.to_vec(),
            factors,
        }
    }

    /// z = M⁻¹ r, block by block (in parallel: each block is solved alone,
    /// so the result does not depend on the number of threads).
    fn apply(&self, r: &[f64], z: &mut [f64]) {
        // Groups of consecutive blocks, each with its own part of z.
        const GROUP: usize = 256;
        let mut parts = Vec::with_capacity(self.blocks.len().div_ceil(GROUP));
        let mut rest = z;
        let mut at = 0;
        for (g, blocks) in self.blocks.chunks(GROUP).enumerate() {
            let (f, e) = (blocks[0].0, blocks[blocks.len() - 1].1);
            let (_, tail) = rest.split_at_mut(f - at);
            let (part, tail) = tail.split_at_mut(e - f);
            parts.push((g * GROUP, part));
            (rest, at) = (tail, e);
        }
        parts.into_par_iter().for_each(|(first, part)| {
            let offset = self.blocks[first].0;
            let end = (first + GROUP).min(self.blocks.len());
            for b in first..end {
                let (f, e) = self.blocks[b];
                self.solve(b, &r[f..e], &mut part[f - offset..e - offset]);
            }
        });
    }

    /// Solve block `b` for the right-hand side `r` into `z`.
    fn solve(&self, b: usize, r: &[f64], z: &mut [f64]) {
        let l = &self.factors[b];
        let nb = r.len();
        z.copy_from_slice(r);
        for i in 0..nb {
            let mut v = z[i];
            for k in 0..i {
                v -= l[i * nb + k] * z[k];
            }
            z[i] = v / l[i * nb + i];
        }
        for i in (0..nb).rev() {
            let mut v = z[i];
            for k in i + 1..nb {
                v -= l[k * nb + i] * z[k];
            }
            z[i] = v / l[i * nb + i];
        }
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Least-norm relative area changes `x` of the weighted pairs that hold every
/// hard row of `rows` exactly and fit the soft rows in least squares:
/// the limit δ → 0 of min ‖x‖² + ‖A_s x − b_s‖²/δ subject to A_h x = b_h,
/// approached by iterated Tikhonov passes (until a pass gains less than 1%) (each pass solves the problem for the
/// remaining residual with the norm of its own increment, which converges
/// to the minimum-norm least-squares solution). Each pass is the min-norm
/// problem of `[A_h 0; A_s −√δ I]`, solved through its normal equations by
/// conjugate gradients preconditioned with the dense blocks of each
/// element's rows, with the rigid motions that leave every closure row
/// unchanged projected out. The norm minimized is Σ (x_k/w_k)² with the
/// pair weights w of `pairs`.
///
/// Rows are scaled to be dimensionless: fabric rows by 1/Ω_i, closure rows
/// by q̄_i/Ω_i with q̄_i the mean contact-point distance of the element.
pub(crate) fn area_projection(
    rows: &[ElementRows],
    positions: &[DVec3],
    volumes: &[f64],
    pairs: &ProjectionPairs,
    dim: usize,
) -> Result<Projection, GeometryError> {
    let n = rows.len();
    let np = pairs.ends.len();
    // Incidence: (pair, side) of each element; side +1 for i, −1 for j.
    let mut inc: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    let mut qsum = vec![0.0; n];
    let mut nbonds = vec![0usize; n];
    let mut cur_c = vec![DVec3::ZERO; n];
    let mut cur_f = vec![Sym::ZERO; n];
    for (k, &(i, j)) in pairs.ends.iter().enumerate() {
        let (nk, s) = (pairs.normals[k], pairs.areas[k]);
        let (qi, qj) = pairs.q[k];
        qsum[i] += qi;
        qsum[j] += qj;
        nbonds[i] += 1;
        nbonds[j] += 1;
        cur_c[i] += s * nk;
        cur_c[j] -= s * nk;
        let o = Sym::sym_outer(nk, nk);
        cur_f[i] = cur_f[i].add(&o.scale(s * qi));
        cur_f[j] = cur_f[j].add(&o.scale(s * qj));
        if pairs.weight[k] > 0.0 {
            inc[i].push((k, 1.0));
            inc[j].push((k, -1.0));
        }
    }
    // Assemble the rows: closure, hard fabric, soft fabric of each element.
    let mut a = Csr {
        start: vec![0],
        col: Vec::new(),
        val: Vec::new(),
    };
    let mut b = Vec::new();
    let mut soft = Vec::new();
    // (element, closure direction, scale) of each closure row, for the
    // rigid-motion null space.
    let mut closure_rows: Vec<(usize, usize, DVec3, f64)> = Vec::new();
    let max_w = pairs.weight.iter().fold(0.0f64, |m, w| m.max(*w));
    // Rows of each element, contiguous: [first, end).
    let mut blocks: Vec<(usize, usize)> = Vec::new();
    for (i, er) in rows.iter().enumerate() {
        if inc[i].is_empty() {
            continue;
        }
        let first = b.len();
        // Closure rows in units of fabric: times the mean q over Ω.
        let c_scale = qsum[i] / (nbonds[i] as f64 * volumes[i]);
        for &t in &er.closure {
            let scale = c_scale;
            let at = a.col.len();
            for &(k, side) in &inc[i] {
                a.col.push(k as u32);
                let w = pairs.weight[k];
                a.val
                    .push(w * scale * side * pairs.areas[k] * pairs.normals[k].dot(t));
            }
            if empty_row(&a.val[at..], scale * pairs.areas[inc[i][0].0] * max_w) {
                a.col.truncate(at);
                a.val.truncate(at);
                continue;
            }
            closure_rows.push((b.len(), i, t, scale));
            a.start.push(a.col.len());
            b.push(
                er.closure_target
                    .map_or(0.0, |c| scale * t.dot(c - cur_c[i])),
            );
            soft.push(false);
        }
        for (g, is_soft) in er
            .hard
            .iter()
            .map(|g| (g, false))
            .chain(er.soft.iter().map(|g| (g, true)))
        {
            let scale = 1.0 / volumes[i];
            let at = a.col.len();
            for &(k, side) in &inc[i] {
                let q = if side > 0.0 {
                    pairs.q[k].0
                } else {
                    pairs.q[k].1
                };
                a.col.push(k as u32);
                let w = pairs.weight[k];
                a.val
                    .push(w * scale * pairs.areas[k] * q * nn(g, pairs.normals[k]));
            }
            let k0 = inc[i][0].0;
            if empty_row(
                &a.val[at..],
                scale * pairs.areas[k0] * pairs.q[k0].0 * max_w,
            ) {
                a.col.truncate(at);
                a.val.truncate(at);
                continue;
            }
            a.start.push(a.col.len());
            let target = er
                .fabric_target
                .map_or(Sym::ZERO, |t| t.add(&cur_f[i].scale(-1.0)));
            b.push(scale * sym_ddot(g, &target));
            soft.push(is_soft);
        }
        if b.len() > first {
            blocks.push((first, b.len()));
        }
    }
    let m = a.rows();
    let mut out = Projection {
        x: vec![0.0; np],
        ..Default::default()
    };
    if m == 0 {
        return Ok(out);
    }
    // Row norms: the diagonal of A Aᵀ.
    let mut diag = vec![0.0; m];
    for (r, d) in diag.iter_mut().enumerate() {
        *d = a.val[a.start[r]..a.start[r + 1]]
            .iter()
            .map(|v| v * v)
            .sum::<f64>();
    }
    let soft_diag: Vec<f64> = (0..m).filter(|&r| soft[r]).map(|r| diag[r]).collect();
    let delta = if soft_diag.is_empty() {
        0.0
    } else {
        0.1 * soft_diag.iter().sum::<f64>() / soft_diag.len() as f64
    };
    for r in 0..m {
        if soft[r] {
            diag[r] += delta;
        }
    }
    let precond = BlockJacobi::new(&a, &blocks, &diag);
    let a_t = a.transpose(np);
    // Rigid motions u_i = c + ω × x_i that every closure row of their
    // elements can express leave A Aᵀ singular: find and remove them.
    let mut null: Vec<Vec<f64>> = Vec::new();
    {
        let centre = DVec3::ZERO;
        let mut candidates: Vec<Box<dyn Fn(DVec3) -> DVec3>> = Vec::new();
        for e in [DVec3::X, DVec3::Y, DVec3::Z].into_iter().take(dim) {
            candidates.push(Box::new(move |_x| e));
        }
        let rot_axes: Vec<DVec3> = if dim == 3 {
            vec![DVec3::X, DVec3::Y, DVec3::Z]
        } else {
            vec![DVec3::Z]
        };
        for w in rot_axes {
            candidates.push(Box::new(move |x: DVec3| w.cross(x - centre)));
        }
        let mut at = vec![0.0; np];
        let amax = a.val.iter().fold(0.0f64, |s, v| s.max(v.abs()));
        for u in candidates {
            let mut y = vec![0.0; m];
            for &(r, i, t, scale) in &closure_rows {
                let ui = u(positions[i]);
                y[r] = t.dot(ui) / scale;
            }
            let ny = dot(&y, &y).sqrt();
            if ny == 0.0 {
                continue;
            }
            a_t.mul(&y, &mut at);
            if dot(&at, &at).sqrt() > 1e-9 * amax * ny {
                continue;
            }
            for v in &null {
                let c = dot(&y, v);
                for (yk, vk) in y.iter_mut().zip(v) {
                    *yk -= c * vk;
                }
            }
            let ny = dot(&y, &y).sqrt();
            if ny > 1e-6 {
                y.iter_mut().for_each(|v| *v /= ny);
                null.push(y);
            }
        }
    }
    // Element-wise updates run in parallel (each value alone, so the same
    // bits); the dot products stay serial sums.
    const PAR: usize = 4096;
    let project = |v: &mut [f64]| {
        for u in &null {
            let c = dot(v, u);
            v.par_iter_mut()
                .with_min_len(PAR)
                .zip(u)
                .for_each(|(vk, uk)| *vk -= c * uk);
        }
    };
    project(&mut b);
    let bmax = b.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    let bnorm = dot(&b, &b).sqrt();
    if bnorm == 0.0 {
        return Ok(out);
    }
    let tol = 1e-12 * bnorm;
    let mut ax = vec![0.0; m];
    let mut r = vec![0.0; m];
    let mut z = vec![0.0; m];
    let mut p = vec![0.0; m];
    let mut ap = vec![0.0; m];
    let mut y = vec![0.0; m];
    let mut y_best = vec![0.0; m];
    let mut tmp = vec![0.0; np];
    let mut dx = vec![0.0; np];
    let max_passes = 60;
    let max_it = 20_000;
    let mut last_soft = f64::INFINITY;
    for pass in 0..max_passes {
        // Residual of the constraints at the current x.
        a.mul(&out.x, &mut ax);
        for k in 0..m {
            r[k] = b[k] - ax[k];
        }
        project(&mut r);
        let soft_res: f64 = (0..m).filter(|&k| soft[k]).map(|k| r[k] * r[k]).sum();
        let hard_res: f64 = (0..m).filter(|&k| !soft[k]).map(|k| r[k] * r[k]).sum();
        out.hard_residual = (0..m)
            .filter(|&k| !soft[k])
            .fold(0.0f64, |s, k| s.max(r[k].abs()))
            / bmax;
        // Stop once a pass gains less than 1% of the soft residual.
        if pass > 0
            && hard_res.sqrt() < 1e3 * tol
            && (soft_res.sqrt() < tol || soft_res.sqrt() > 0.99 * last_soft.sqrt())
        {
            break;
        }
        if pass > 0 {
            last_soft = soft_res;
        }
        out.passes = pass + 1;
        // Solve (A Aᵀ + δ P_soft) y = r by PCG.
        y.fill(0.0);
        let rnorm0 = dot(&r, &r).sqrt();
        precond.apply(&r, &mut z);
        p.copy_from_slice(&z);
        let mut rz = dot(&r, &z);
        let mut rnorm = rnorm0;
        let mut best = rnorm0;
        y_best.fill(0.0);
        let mut it = 0;
        // The first pass meets the hard rows to round-off; later ones only
        // need to keep them there while they reduce the soft residual.
        let pass_tol = if pass == 0 {
            tol
        } else {
            tol.max(1e-10 * rnorm0)
        };
        while it < max_it && rnorm > pass_tol {
            a_t.mul(&p, &mut tmp);
            a.mul(&tmp, &mut ap);
            (ap.par_iter_mut().with_min_len(PAR))
                .zip(&p)
                .zip(&soft)
                .for_each(|((a, p), &s)| {
                    if s {
                        *a += delta * p;
                    }
                });
            project(&mut ap);
            let pap = dot(&p, &ap);
            if pap <= 0.0 {
                break;
            }
            let alpha = rz / pap;
            (y.par_iter_mut().with_min_len(PAR))
                .zip(&mut r)
                .zip(&p)
                .zip(&ap)
                .for_each(|(((y, r), p), ap)| {
                    *y += alpha * p;
                    *r -= alpha * ap;
                });
            precond.apply(&r, &mut z);
            let rz_new = dot(&r, &z);
            let beta = rz_new / rz;
            rz = rz_new;
            (p.par_iter_mut().with_min_len(PAR))
                .zip(&z)
                .for_each(|(p, z)| *p = z + beta * *p);
            rnorm = dot(&r, &r).sqrt();
            it += 1;
            if rnorm < best {
                best = rnorm;
                y_best.copy_from_slice(&y);
            } else if rnorm > 1e3 * best {
                // Past the attainable accuracy (or an inconsistent system)
                // the recurrence drifts: keep the best iterate.
                break;
            }
        }
        y.copy_from_slice(&y_best);
        rnorm = best;
        out.iterations += it;
        if rnorm > 1e-9 * rnorm0.max(bnorm * 1e-3) {
            return Err(GeometryError::NoConvergence {
                residual: rnorm / bnorm,
                iterations: out.iterations,
            });
        }
        a_t.mul(&y, &mut dx);
        for (xk, d) in out.x.iter_mut().zip(&dx) {
            *xk += d;
        }
    }
    // Back from the weighted unknowns x/w.
    for (xk, w) in out.x.iter_mut().zip(pairs.weight) {
        *xk *= w;
    }
    Ok(out)
}

/// `A : B` of two symmetric tensors.
pub(crate) fn sym_ddot(a: &Sym, b: &Sym) -> f64 {
    let (a, b) = (a.0, b.0);
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + 2.0 * (a[3] * b[3] + a[4] * b[4] + a[5] * b[5])
}

fn report(
    block: &LatticeBlock,
    bonds: &[DVec3],
    areas: &[f64],
    volumes: &[f64],
    jitter: f64,
    s0: f64,
    iterations: usize,
) -> GeometryReport {
    let dim = block.lattice.dimension();
    let n = block.positions.len();
    let mut closure = vec![DVec3::ZERO; n];
    let mut area_sum = vec![0.0; n];
    let mut fabric = vec![[0.0f64; 9]; n];
    let mut global = [0.0f64; 9];
    for (k, p) in block.pairs.iter().enumerate() {
        let r = bonds[k].length();
        let nn = bonds[k] / r;
        let s = areas[k];
        closure[p.i as usize] += s * nn;
        closure[p.j as usize] -= s * nn;
        area_sum[p.i as usize] += s;
        area_sum[p.j as usize] += s;
        for a in 0..3 {
            for b in 0..3 {
                let v = 0.5 * r * s * nn[a] * nn[b];
                fabric[p.i as usize][3 * a + b] += v;
                fabric[p.j as usize][3 * a + b] += v;
                global[3 * a + b] += 2.0 * v;
            }
        }
    }
    let vol = block.size.x * block.size.y * block.size.z;
    let mut rep = GeometryReport {
        jitter,
        iterations,
        ..Default::default()
    };
    let mut dev2 = 0.0;
    for i in 0..n {
        rep.closure_max = rep.closure_max.max(closure[i].length() / area_sum[i]);
        let tr: f64 = (0..dim).map(|a| fabric[i][4 * a]).sum::<f64>();
        rep.trace_max = rep
            .trace_max
            .max((tr / (dim as f64 * volumes[i]) - 1.0).abs());
        let f = &fabric[i];
        let v = volumes[i];
        let mut m = Sym([
            f[0] / v - 1.0,
            f[4] / v - 1.0,
            f[8] / v - 1.0,
            f[5] / v,
            f[2] / v,
            f[1] / v,
        ]);
        if dim == 2 {
            m.0[2] = 0.0;
        }
        let e = m.eigenvalues();
        let norm = e[0].abs().max(e[2].abs());
        dev2 += norm * norm;
        rep.deviatoric_max = rep.deviatoric_max.max(norm);
    }
    rep.deviatoric_rms = (dev2 / n as f64).sqrt();
    for a in 0..dim {
        for b in 0..dim {
            let want = if a == b { 1.0 } else { 0.0 };
            rep.global_max = rep.global_max.max((global[3 * a + b] / vol - want).abs());
        }
    }
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for s in areas {
        lo = lo.min(s / s0);
        hi = hi.max(s / s0);
    }
    rep.area_factor_range = [lo, hi];
    rep
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::lattice::Lattice;

    #[test]
    fn regular_fcc_is_exact() {
        let mut b = LatticeBlock::new(Lattice::Fcc, 1e-3, [6, 6, 6], 0.0);
        let g = build_geometry(&mut b, 0.0, 1, 0.0).unwrap();
        assert!(g.report.closure_max < 1e-12);
        assert!(g.report.trace_max < 1e-12);
        assert!(g.report.deviatoric_max < 1e-12);
        assert!(g.report.global_max < 1e-12);
    }

    #[test]
    fn jittered_fcc_meets_the_spec_tolerances() {
        for jitter in [0.05, 0.10] {
            let mut b = LatticeBlock::new(Lattice::Fcc, 1e-3, [8, 8, 8], 0.0);
            let g = build_geometry(&mut b, jitter, 7, 0.0).unwrap();
            let r = &g.report;
            assert!(r.closure_max <= 1e-6, "closure {r:?}");
            assert!(r.trace_max <= 1e-9, "trace {r:?}");
            assert!(r.global_max <= 1e-9, "global {r:?}");
            assert!(
                r.deviatoric_rms > 0.1 * jitter,
                "residual implausibly small {r:?}"
            );
            assert!(r.deviatoric_max <= 2.0 * jitter, "geometry bug {r:?}");
            eprintln!("{r:?}");
            assert!(r.area_factor_range[0] > 0.05);
        }
    }

    #[test]
    fn jittered_hexagonal_meets_the_spec_tolerances() {
        let mut b = LatticeBlock::new(Lattice::Hexagonal, 1e-3, [16, 16, 1], 1e-3);
        let g = build_geometry(&mut b, 0.05, 3, 1e-3).unwrap();
        let r = &g.report;
        assert!(
            r.closure_max <= 1e-6 && r.trace_max <= 1e-9 && r.global_max <= 1e-9,
            "{r:?}"
        );
    }
}
