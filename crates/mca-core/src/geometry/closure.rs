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

use super::lattice::LatticeBlock;
use crate::math::Sym;
use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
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
