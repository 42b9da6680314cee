//! Regular lattices on an integer grid, and periodic blocks built from them.
//!
//! Every lattice is described by an integer grid: a site sits at grid point
//! `h` when `is_site(h)` holds, at position `h ⊙ unit`. Neighbours are found
//! from a fixed list of grid offsets (half of the neighbour shell, so that
//! every bond is enumerated once), which makes the topology exact and the
//! build linear in the number of sites.
//!
//! | lattice | neighbours | contact area S | element volume Ω |
//! |---|---|---|---|
//! | fcc | 12 | d²/(2√2) | d³/√2 |
//! | simple cubic | 6 | d² | d³ |
//! | hexagonal (2D) | 6 | d·h/√3 | (√3/2) d²·h |
//! | square (2D) | 4 | d·h | d²·h |
//!
//! These areas and volumes satisfy the consistency condition (spec F3)
//! `Σ_j q_ij S_ij n_ij ⊗ n_ij = Ω_i I` exactly for an interior element.

use glam::DVec3;
use serde::{Deserialize, Serialize};

/// The regular packings mca builds specimens from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Lattice {
    /// Face-centred cubic (3D, the default).
    Fcc,
    /// Simple cubic (3D). Carries a zero-energy counter-rotation mode (spec §1.9).
    SimpleCubic,
    /// Hexagonal close packing (2D, the default in 2D).
    Hexagonal,
    /// Square (2D). Carries a zero-energy counter-rotation mode (spec §1.9).
    Square,
}

const FCC_OFFSETS: [[i64; 3]; 6] = [
    [1, 1, 0],
    [1, -1, 0],
    [1, 0, 1],
    [1, 0, -1],
    [0, 1, 1],
    [0, 1, -1],
];
const SC_OFFSETS: [[i64; 3]; 3] = [[1, 0, 0], [0, 1, 0], [0, 0, 1]];
const HEX_OFFSETS: [[i64; 3]; 3] = [[2, 0, 0], [1, 1, 0], [-1, 1, 0]];
const SQUARE_OFFSETS: [[i64; 3]; 2] = [[1, 0, 0], [0, 1, 0]];

impl Lattice {
    /// 3 for the space lattices, 2 for the plane ones.
    pub fn dimension(self) -> usize {
        match self {
            Lattice::Fcc | Lattice::SimpleCubic => 3,
            Lattice::Hexagonal | Lattice::Square => 2,
        }
    }

    /// Length of one grid unit along each axis, for element size `d` [m].
    pub fn unit(self, d: f64) -> DVec3 {
        match self {
            Lattice::Fcc => DVec3::splat(d / 2f64.sqrt()),
            Lattice::SimpleCubic => DVec3::splat(d),
            Lattice::Hexagonal => DVec3::new(d / 2.0, d * 3f64.sqrt() / 2.0, 0.0),
            Lattice::Square => DVec3::new(d, d, 0.0),
        }
    }

    /// Grid units per repeating cell along each axis (1 along z in 2D).
    pub fn period(self) -> [i64; 3] {
        match self {
            Lattice::Fcc => [2, 2, 2],
            Lattice::SimpleCubic => [1, 1, 1],
            Lattice::Hexagonal => [2, 2, 1],
            Lattice::Square => [1, 1, 1],
        }
    }

    /// Whether grid point `h` holds a site.
    #[inline]
    pub fn is_site(self, h: [i64; 3]) -> bool {
        match self {
            Lattice::Fcc => (h[0] + h[1] + h[2]).rem_euclid(2) == 0,
            Lattice::Hexagonal => (h[0] + h[1]).rem_euclid(2) == 0,
            Lattice::SimpleCubic | Lattice::Square => true,
        }
    }

    /// Half of the nearest-neighbour shell, as grid offsets.
    pub fn half_offsets(self) -> &'static [[i64; 3]] {
        match self {
            Lattice::Fcc => &FCC_OFFSETS,
            Lattice::SimpleCubic => &SC_OFFSETS,
            Lattice::Hexagonal => &HEX_OFFSETS,
            Lattice::Square => &SQUARE_OFFSETS,
        }
    }

    /// Nominal contact area S of a bond [m²]; `thickness` is used in 2D only.
    pub fn nominal_area(self, d: f64, thickness: f64) -> f64 {
        match self {
            Lattice::Fcc => d * d / (2.0 * 2f64.sqrt()),
            Lattice::SimpleCubic => d * d,
            Lattice::Hexagonal => d * thickness / 3f64.sqrt(),
            Lattice::Square => d * thickness,
        }
    }

    /// Nominal element volume Ω [m³]; `thickness` is used in 2D only.
    pub fn nominal_volume(self, d: f64, thickness: f64) -> f64 {
        match self {
            Lattice::Fcc => d * d * d / 2f64.sqrt(),
            Lattice::SimpleCubic => d * d * d,
            Lattice::Hexagonal => 3f64.sqrt() / 2.0 * d * d * thickness,
            Lattice::Square => d * d * thickness,
        }
    }

    /// Number of grid units along an axis that best fits `length` [m]: a whole
    /// number of periods, at least one.
    pub fn grid_count(self, axis: usize, length: f64, d: f64) -> i64 {
        let p = self.period()[axis];
        let u = self.unit(d)[axis];
        if u == 0.0 {
            return 1;
        }
        let cells = (length / (u * p as f64)).round() as i64;
        cells.max(1) * p
    }
}

/// One bond of a block: element `i` to the image of element `j` shifted by
/// `image` block lengths.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BlockPair {
    /// First element.
    pub i: u32,
    /// Second element.
    pub j: u32,
    /// Periodic image of `j` (in block lengths along each axis).
    pub image: [i8; 3],
}

/// A periodic block of lattice sites with its bonds, before carving.
#[derive(Clone, Debug)]
pub struct LatticeBlock {
    /// The lattice.
    pub lattice: Lattice,
    /// Element size d [m].
    pub element_size: f64,
    /// Grid units along each axis.
    pub grid: [i64; 3],
    /// Physical size of the block [m] (z is the thickness in 2D).
    pub size: DVec3,
    /// Site positions, the block centred on the origin.
    pub positions: Vec<DVec3>,
    /// Grid coordinates of each site.
    pub grid_coords: Vec<[i64; 3]>,
    /// Bonds, each once, including those across the periodic faces.
    pub pairs: Vec<BlockPair>,
}

impl LatticeBlock {
    /// Build a block of `grid` units (each a whole number of periods).
    /// `thickness` is the out-of-plane size in 2D [m].
    pub fn new(lattice: Lattice, element_size: f64, grid: [i64; 3], thickness: f64) -> Self {
        let unit = lattice.unit(element_size);
        let mut size = DVec3::new(
            grid[0] as f64 * unit.x,
            grid[1] as f64 * unit.y,
            grid[2] as f64 * unit.z,
        );
        if lattice.dimension() == 2 {
            size.z = thickness;
        }
        let n_grid = (grid[0] * grid[1] * grid[2]) as usize;
        let mut index = vec![u32::MAX; n_grid];
        let mut positions = Vec::new();
        let mut grid_coords = Vec::new();
        let flat = |h: [i64; 3]| (h[0] + grid[0] * (h[1] + grid[1] * h[2])) as usize;
        // Each grid plane owns a slab one unit thick centred on it, so the
        // block spans [-size/2, size/2] with sites half a unit inside.
        let origin = -0.5 * size + 0.5 * unit;
        for hz in 0..grid[2] {
            for hy in 0..grid[1] {
                for hx in 0..grid[0] {
                    let h = [hx, hy, hz];
                    if !lattice.is_site(h) {
                        continue;
                    }
                    index[flat(h)] = positions.len() as u32;
                    let mut p = origin
                        + DVec3::new(hx as f64 * unit.x, hy as f64 * unit.y, hz as f64 * unit.z);
                    if lattice.dimension() == 2 {
                        p.z = 0.0;
                    }
                    positions.push(p);
                    grid_coords.push(h);
                }
            }
        }
        let mut pairs = Vec::with_capacity(positions.len() * lattice.half_offsets().len());
        for (i, h) in grid_coords.iter().enumerate() {
            for o in lattice.half_offsets() {
                let mut image = [0i8; 3];
                let mut hj = [0i64; 3];
                for a in 0..3 {
                    let v = h[a] + o[a];
                    image[a] = v.div_euclid(grid[a]) as i8;
                    hj[a] = v.rem_euclid(grid[a]);
                }
                let j = index[flat(hj)];
                debug_assert!(j != u32::MAX);
                if j as usize == i {
                    // A bond to the element's own image: only in a block one
                    // period thick, which validation refuses for periodic axes.
                    continue;
                }
                pairs.push(BlockPair {
                    i: i as u32,
                    j,
                    image,
                });
            }
        }
        LatticeBlock {
            lattice,
            element_size,
            grid,
            size,
            positions,
            grid_coords,
            pairs,
        }
    }

    /// The centre-to-centre vector of a bond, image included.
    pub fn bond_vector(&self, p: &BlockPair) -> DVec3 {
        let img = DVec3::new(p.image[0] as f64, p.image[1] as f64, p.image[2] as f64);
        self.positions[p.j as usize] + img * self.size - self.positions[p.i as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_regular(lattice: Lattice, grid: [i64; 3]) {
        let d = 1e-3;
        let h = 1e-3;
        let b = LatticeBlock::new(lattice, d, grid, h);
        let n_nb = 2 * lattice.half_offsets().len();
        assert_eq!(b.pairs.len() * 2, b.positions.len() * n_nb);
        let s = lattice.nominal_area(d, h);
        let omega = lattice.nominal_volume(d, h);
        // Consistency F3 for every element and total volume.
        let mut acc = vec![[0.0f64; 9]; b.positions.len()];
        for p in &b.pairs {
            let r = b.bond_vector(p);
            assert!(
                (r.length() - d).abs() < 1e-12 * d,
                "{lattice:?} bond length"
            );
            let n = r / r.length();
            for (e, _) in [(p.i, 0), (p.j, 1)] {
                for a in 0..3 {
                    for c in 0..3 {
                        acc[e as usize][3 * a + c] += 0.5 * d * s * n[a] * n[c];
                    }
                }
            }
        }
        let dim = lattice.dimension();
        for m in &acc {
            for a in 0..3 {
                for c in 0..3 {
                    let want = if a == c && a < dim { omega } else { 0.0 };
                    assert!(
                        (m[3 * a + c] - want).abs() < 1e-12 * omega,
                        "{lattice:?} F3"
                    );
                }
            }
        }
        let vol = b.positions.len() as f64 * omega;
        assert!((vol / (b.size.x * b.size.y * b.size.z) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn regular_lattices_satisfy_consistency_exactly() {
        check_regular(Lattice::Fcc, [4, 6, 4]);
        check_regular(Lattice::SimpleCubic, [3, 2, 4]);
        check_regular(Lattice::Hexagonal, [6, 4, 1]);
        check_regular(Lattice::Square, [3, 5, 1]);
    }
}
