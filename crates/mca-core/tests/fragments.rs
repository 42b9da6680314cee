//! Fragment labelling on specimens cut into known pieces.

mod common;

use glam::DVec3;
use mca_core::state::PairState;
use mca_core::Lattice;

#[test]
fn a_box_cut_by_two_planes_and_one_loose_element_gives_five_exact_fragments() {
    // 6 × 4 × 4 simple-cubic elements of 1 mm, centred on the origin.
    let spec = common::specimen(
        Lattice::SimpleCubic,
        0.0,
        DVec3::new(6e-3, 4e-3, 4e-3),
        [false; 3],
    );
    let mut sim = common::sim(&spec, 0.25, 0.1);
    let n = sim.elements.len();
    assert_eq!(n, 96);
    // The loose element: the corner at the most negative x, y, z.
    let corner = (0..n)
        .min_by(|&a, &b| {
            let s =
                |k: usize| sim.elements.pos0[k].x + sim.elements.pos0[k].y + sim.elements.pos0[k].z;
            s(a).total_cmp(&s(b))
        })
        .unwrap() as u32;
    let pos = sim.elements.pos0.clone();
    let p = &mut sim.pairs;
    for k in 0..p.len() {
        let (a, b) = (pos[p.i[k] as usize], pos[p.j[k] as usize]);
        let cut_x = a.x.signum() != b.x.signum();
        let cut_y = a.y.signum() != b.y.signum();
        if cut_x || cut_y || p.i[k] == corner || p.j[k] == corner {
            p.state[k] = PairState::Contact;
        }
    }
    let (labels, frags) = mca_core::fragments::label(&sim);
    let counts: Vec<usize> = frags.iter().map(|f| f.elements).collect();
    assert_eq!(counts, vec![24, 24, 24, 23, 1]);
    let m1 = sim.elements.mass[0];
    for f in &frags {
        assert!((f.mass - f.elements as f64 * m1).abs() < 1e-12 * f.mass);
        let v = f.elements as f64 * 1e-9;
        assert!((f.volume - v).abs() < 1e-9 * v);
        let d = (6.0 * v / std::f64::consts::PI).cbrt();
        assert!((f.equivalent_diameter - d).abs() < 1e-9 * d);
    }
    // Every element's label names the fragment holding its quadrant.
    assert_eq!(labels[corner as usize], 4);
    for k in 0..n {
        if k as u32 == corner {
            continue;
        }
        let same: Vec<usize> = (0..n)
            .filter(|&j| j as u32 != corner)
            .filter(|&j| {
                pos[j].x.signum() == pos[k].x.signum() && pos[j].y.signum() == pos[k].y.signum()
            })
            .collect();
        assert!(same.iter().all(|&j| labels[j] == labels[k]));
        assert_eq!(frags[labels[k] as usize].elements, same.len());
    }
}

#[test]
fn an_intact_specimen_is_one_fragment_and_a_breaking_bond_does_not_hold() {
    let spec = common::specimen(Lattice::Fcc, 0.0, DVec3::new(4e-3, 4e-3, 4e-3), [false; 3]);
    let mut sim = common::sim(&spec, 0.25, 0.1);
    let (_, frags) = mca_core::fragments::label(&sim);
    assert_eq!(frags.len(), 1);
    assert_eq!(frags[0].elements, sim.elements.len());
    // Cut every bond of element 0 except one, which is breaking.
    let p = &mut sim.pairs;
    let mine: Vec<usize> = (0..p.len())
        .filter(|&k| p.i[k] == 0 || p.j[k] == 0)
        .collect();
    for (n, &k) in mine.iter().enumerate() {
        p.state[k] = if n == 0 {
            PairState::Breaking
        } else {
            PairState::Contact
        };
    }
    let (labels, frags) = mca_core::fragments::label(&sim);
    assert_eq!(frags.len(), 2);
    assert_eq!(frags[1].elements, 1);
    assert_eq!(labels[0], 1);
}
