//! Fragments: the connected components of the graph of intact bonds.
//!
//! A pair that is breaking (nucleated, losing capacity) or a contact does
//! not hold two elements together; only `Bonded` pairs do. An element with
//! no intact bond is a fragment of its own.

use crate::sim::{Dimension, Simulation};
use crate::state::PairState;

/// One fragment.
#[derive(Clone, Debug, PartialEq)]
pub struct Fragment {
    /// Number of elements.
    pub elements: usize,
    /// Mass [kg].
    pub mass: f64,
    /// Volume [m³] (area × thickness in plane strain).
    pub volume: f64,
    /// Diameter of the sphere (plane strain: of the disc) of the same
    /// volume (area) [m].
    pub equivalent_diameter: f64,
}

/// The fragments, largest mass first (ties: the one holding the lower element
/// index first), and the index in that list of every element's fragment.
pub fn label(sim: &Simulation) -> (Vec<u32>, Vec<Fragment>) {
    let n = sim.elements.len();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn root(parent: &mut [u32], mut k: u32) -> u32 {
        while parent[k as usize] != k {
            let up = parent[parent[k as usize] as usize];
            parent[k as usize] = up;
            k = up;
        }
        k
    }
    let p = &sim.pairs;
    for k in 0..p.len() {
        if p.state[k] != PairState::Bonded {
            continue;
        }
        let (a, b) = (root(&mut parent, p.i[k]), root(&mut parent, p.j[k]));
        if a != b {
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            parent[hi as usize] = lo;
        }
    }
    let mut labels = vec![u32::MAX; n];
    let mut of_root = vec![u32::MAX; n];
    let mut frags: Vec<Fragment> = Vec::new();
    let e = &sim.elements;
    for (k, label) in labels.iter_mut().enumerate() {
        let r = root(&mut parent, k as u32) as usize;
        if of_root[r] == u32::MAX {
            of_root[r] = frags.len() as u32;
            frags.push(Fragment {
                elements: 0,
                mass: 0.0,
                volume: 0.0,
                equivalent_diameter: 0.0,
            });
        }
        let f = of_root[r];
        *label = f;
        let fr = &mut frags[f as usize];
        fr.elements += 1;
        fr.mass += e.mass[k];
        fr.volume += e.volume[k];
    }
    let thickness = sim.cell.h0.col(2).z;
    for f in frags.iter_mut() {
        f.equivalent_diameter = match sim.dimension {
            Dimension::Three => (6.0 * f.volume / std::f64::consts::PI).cbrt(),
            Dimension::PlaneStrain => (4.0 * f.volume / (thickness * std::f64::consts::PI)).sqrt(),
        };
    }
    let mut order: Vec<usize> = (0..frags.len()).collect();
    order.sort_by(|&a, &b| frags[b].mass.total_cmp(&frags[a].mass).then(a.cmp(&b)));
    let mut rank = vec![0u32; frags.len()];
    for (new, &old) in order.iter().enumerate() {
        rank[old] = new as u32;
    }
    for l in labels.iter_mut() {
        *l = rank[*l as usize];
    }
    let sorted = order.iter().map(|&k| frags[k].clone()).collect();
    (labels, sorted)
}
