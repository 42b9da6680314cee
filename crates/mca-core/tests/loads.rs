//! Surface pressures: the exposed area vectors and what a pressure does.

mod common;

use glam::DVec3;
use mca_core::Lattice;

#[test]
fn exposed_areas_sum_to_zero_and_cover_each_face() {
    for (lattice, jitter) in common::PACKINGS {
        let size = DVec3::new(6e-3, 8e-3, 10e-3);
        let spec = common::specimen(lattice, jitter, size, [false; 3]);
        let sim = common::sim(&spec, 0.25, 0.1);
        let a = sim.surface_area_vectors();
        let total = a.iter().fold(DVec3::ZERO, |s, v| s + *v);
        let scale: f64 = a.iter().map(|v| v.length()).sum();
        assert!(total.length() < 1e-12 * scale, "{lattice:?}: Σ A = {total}");
        // On simple cubic the x components on the +x half add up to the
        // face area y × z exactly, the others likewise.
        if lattice != Lattice::SimpleCubic {
            continue;
        }
        for ax in 0..3 {
            let plus: f64 = (0..a.len())
                .filter(|&k| sim.elements.pos0[k][ax] > 0.0)
                .map(|k| a[k][ax])
                .sum();
            let face = spec.size.x * spec.size.y * spec.size.z / spec.size[ax];
            assert!(
                (plus / face - 1.0).abs() < 1e-12,
                "{lattice:?} jitter {jitter}: axis {ax}: {plus} vs {face}"
            );
        }
    }
}

#[test]
fn a_pressure_on_every_face_gives_a_hydrostatic_state_and_books_its_work() {
    let p = 20e6;
    let spec = common::specimen(
        Lattice::SimpleCubic,
        0.0,
        DVec3::new(6e-3, 6e-3, 6e-3),
        [false; 3],
    );
    let mut sim = common::sim(&spec, 0.25, 0.1);
    let a = sim.surface_area_vectors();
    let ramp = 400.0 * sim.dt;
    common::press_surface(&mut sim, p, ramp);
    for _ in 0..600 {
        sim.step();
    }
    common::relax(&mut sim, 4000);
    // Statics: the pair forces across each mid-plane carry p times the
    // face area.
    let pr = &sim.pairs;
    for ax in 0..3 {
        let mut f = 0.0;
        for k in 0..pr.len() {
            let (xi, xj) = (
                sim.elements.pos[pr.i[k] as usize][ax],
                sim.elements.pos[pr.j[k] as usize][ax],
            );
            if xi < 0.0 && xj > 0.0 || xi > 0.0 && xj < 0.0 {
                let n = pr.rvec[k].normalize();
                let (sig, tau) = pr.mean_sides(k);
                let force = pr.area[k] * (sig * n + tau);
                f += force[ax] * if xi < 0.0 { 1.0 } else { -1.0 };
            }
        }
        let face = 36e-6;
        assert!((f / (-p * face) - 1.0).abs() < 0.01, "axis {ax}: {f} N");
    }
    // The interior elements carry about −p. Known bias: a surface element
    // under a traction reads its Love sum without the loaded face, so its
    // many-body mean stress is low and the interior takes more of the load
    // (up to 11% more in this 6-element cube).
    let interior: Vec<usize> = (0..a.len()).filter(|&k| a[k].length() == 0.0).collect();
    assert_eq!(interior.len(), 64);
    for &k in &interior {
        let s = sim.elements.stress[k];
        for c in 0..3 {
            assert!(
                (s.0[c] / -p - 1.0).abs() < 0.15,
                "element {k}: σ_{c}{c} = {} for p = {p}",
                s.0[c]
            );
        }
        for c in 3..6 {
            assert!(
                s.0[c].abs() < 0.05 * p,
                "element {k}: shear {c}: {}",
                s.0[c]
            );
        }
    }
    // No net force: the centre of mass stays put.
    assert!(sim.momentum().length() < 1e-12);
    // The work of the pressure equals the stored energy plus what the
    // damping took, and is positive (it compresses).
    assert!(sim.energy.external > 0.0);
    let k = sim.materials[0].bulk_modulus();
    let v = spec.size.x * spec.size.y * spec.size.z;
    let stored = 0.5 * p * p / k * v;
    assert!(
        sim.energy.external >= 0.95 * stored,
        "work {} vs p²V/2K {}",
        sim.energy.external,
        stored
    );
}
