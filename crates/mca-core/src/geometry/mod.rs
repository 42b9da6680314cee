//! Packings: lattices, jitter, contact areas and element volumes.

pub mod cells;
pub mod closure;
pub mod lattice;

pub use closure::{build_geometry, BlockGeometry, GeometryError, GeometryReport, SurfaceReport};
pub use lattice::{BlockPair, Lattice, LatticeBlock};

/// Row-compressed incidence lists of `n` elements joined by `np` pairs,
/// pair p joining `ends(p)`: element k's entries are
/// `list[start[k]..start[k + 1]]`, each pair × 2 + side (0 for the first
/// end, 1 for the second), in increasing pair order.
pub fn incidence(n: usize, np: usize, ends: impl Fn(usize) -> (u32, u32)) -> (Vec<u32>, Vec<u32>) {
    let mut start = vec![0u32; n + 1];
    for p in 0..np {
        let (i, j) = ends(p);
        start[i as usize + 1] += 1;
        start[j as usize + 1] += 1;
    }
    for k in 0..n {
        start[k + 1] += start[k];
    }
    let mut fill = start.clone();
    let mut list = vec![0u32; 2 * np];
    for p in 0..np {
        let (i, j) = ends(p);
        for (side, e) in [(0u32, i), (1, j)] {
            let slot = &mut fill[e as usize];
            list[*slot as usize] = 2 * p as u32 + side;
            *slot += 1;
        }
    }
    (start, list)
}
