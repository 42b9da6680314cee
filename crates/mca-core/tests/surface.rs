//! Free surfaces: the surface correction of the carved geometry (spec §1.4
//! F3 at a free surface) and what it buys, quasi-static free-slip uniaxial
//! compressions of small fcc, jittered-fcc and hexagonal specimens that read
//! the input moduli.

mod common;
use common::*;
use glam::DVec3;
use mca_core::loading::{Driver, Group, Selection};
use mca_core::{Axis, Lattice, Shape, Simulation, Specimen, SpecimenSpec};

fn build(lattice: Lattice, jitter: f64, shape: Shape) -> Specimen {
    Specimen::build(&SpecimenSpec {
        lattice,
        element_size: D,
        shape,
        jitter,
        seed: 42,
        periodic: [false; 3],
    })
    .unwrap()
}

/// Least-squares slope of y on x.
fn slope(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
    sxy / sxx
}

/// Free-slip uniaxial compression along `axis`: the outermost layers are
/// driven along the axis only (lateral motion and spin free), ramped in
/// over `ramp_transits` P-wave transits of the length and held for as many
/// again. E and ν are the least-squares slopes of nominal stress and of
/// minus the lateral strain of the middle third against the axial strain
/// (centroid distance of the two layers), over the rows after the ramp. In
/// 2D the plane-strain values are converted to the 3D constants.
fn compress(spec: &Specimen, nu: f64, axis: Axis, ramp_transits: f64) -> (f64, f64) {
    let a = axis.index();
    let mut s: Simulation = sim(spec, nu, 0.15);
    let m = material(nu);
    let c_p = m.p_wave_speed();
    let len = spec.length(axis);
    let ramp = ramp_transits * len / c_p;
    let total = 2.0 * ramp;
    // Axial strain about 2e-4 at the end.
    let v0 = 1e-4 * len / (total - ramp * (1.0 - 2.0 / std::f64::consts::PI));
    let mut groups = [0usize; 2];
    for (g, max) in groups.iter_mut().zip([true, false]) {
        let members = Selection::Layer {
            axis,
            max,
            depth: 0.3 * D,
        }
        .select(&s.elements.pos);
        *g = s.add_group(Group {
            name: if max { "top" } else { "bottom" }.into(),
            members,
        });
        let mut vel = [None; 3];
        vel[a] = Some(if max { -v0 } else { v0 });
        s.drivers.push(Driver {
            group: *g,
            velocity: vel,
            ramp,
            release: None,
            fix_rotation: false,
        });
    }
    let lo = spec
        .positions
        .iter()
        .map(|p| p[a])
        .fold(f64::INFINITY, f64::min);
    let hi = spec
        .positions
        .iter()
        .map(|p| p[a])
        .fold(f64::NEG_INFINITY, f64::max);
    let third = (hi - lo) / 3.0;
    let middle: Vec<usize> = (0..spec.positions.len())
        .filter(|&k| (spec.positions[k][a] - 0.5 * (lo + hi)).abs() < 0.5 * third)
        .collect();
    let area = spec.cross_section(axis);
    let gauge = |s: &Simulation| (s.group_position(groups[0]) - s.group_position(groups[1]))[a];
    let g0 = gauge(&s);
    let (mut eps, mut sig, mut lat) = (Vec::new(), Vec::new(), Vec::new());
    while s.time < total {
        s.step();
        if s.time > ramp && s.steps.is_multiple_of(10) {
            eps.push(gauge(&s) / g0 - 1.0);
            let f = 0.5 * (s.reaction(groups[0])[a] - s.reaction(groups[1])[a]);
            sig.push(f / area);
            let (mut num, mut den) = (0.0, 0.0);
            for &k in &middle {
                let mut x = s.elements.pos0[k];
                let mut u = s.elements.pos[k] - x;
                x[a] = 0.0;
                u[a] = 0.0;
                if s.dimension == mca_core::Dimension::PlaneStrain {
                    x.z = 0.0;
                    u.z = 0.0;
                }
                num += u.dot(x);
                den += x.dot(x);
            }
            lat.push(num / den);
        }
    }
    let (e, nu_m) = (slope(&eps, &sig), -slope(&eps, &lat));
    if s.dimension == mca_core::Dimension::PlaneStrain {
        // E' = E/(1 − ν²), ν' = ν/(1 − ν).
        let nu3 = nu_m / (1.0 + nu_m);
        (e * (1.0 - nu3 * nu3), nu3)
    } else {
        (e, nu_m)
    }
}

/// Fabric Σ q S n⊗n (row-major 3×3) and closure Σ S n of every element.
fn fabric_and_closure(s: &Specimen) -> (Vec<[[f64; 3]; 3]>, Vec<DVec3>) {
    let n = s.positions.len();
    let mut f = vec![[[0.0; 3]; 3]; n];
    let mut c = vec![DVec3::ZERO; n];
    for b in &s.bonds {
        let nn = b.rvec.normalize();
        for (k, q, sign) in [(b.i as usize, b.q_i, 1.0), (b.j as usize, b.q_j, -1.0)] {
            c[k] += sign * b.area * nn;
            for a in 0..3 {
                for bb in 0..3 {
                    f[k][a][bb] += q * b.area * nn[a] * nn[bb];
                }
            }
        }
    }
    (f, c)
}

fn bx(x: f64, y: f64, z: f64) -> Shape {
    Shape::Box {
        size: DVec3::new(x * D, y * D, z * D),
    }
}

fn cylinder(diameter: f64, length: f64) -> Shape {
    Shape::Cylinder {
        diameter: diameter * D,
        length: length * D,
        axis: Axis::Z,
    }
}

/// Number of bonds of each element.
fn degree(s: &Specimen) -> Vec<usize> {
    let mut n = vec![0; s.positions.len()];
    for b in &s.bonds {
        n[b.i as usize] += 1;
        n[b.j as usize] += 1;
    }
    n
}

/// The centres of an fcc {100} face: the four in-face bonds restore the
/// tangential fabric (yy, zz, yz and the xy, xz parts of the deficit vanish,
/// against 0.25 Ω each before) with the closure tangential to the face
/// exact; interior elements keep F3 exactly.
#[test]
#[allow(clippy::needless_range_loop)]
fn fcc_face_deficit_lies_along_the_normal_and_the_interior_keeps_f3() {
    let s = build(Lattice::Fcc, 0.0, bx(10.0, 10.0, 20.0));
    let (f, c) = fabric_and_closure(&s);
    let xmax = s.positions.iter().map(|p| p.x).fold(f64::MIN, f64::max);
    let deg = degree(&s);
    let mut faces = 0;
    for k in 0..s.positions.len() {
        let (p, v) = (s.positions[k], s.volumes[k]);
        let ssum: f64 = s
            .bonds
            .iter()
            .filter(|b| b.i as usize == k || b.j as usize == k)
            .map(|b| b.area)
            .sum();
        if (p.x - xmax).abs() < 1e-9 && p.y.abs() < 2.0 * D && p.z.abs() < 2.0 * D {
            faces += 1;
            for (a, b) in [(1, 1), (2, 2), (1, 2), (0, 1), (0, 2)] {
                let m = if a == b { v - f[k][a][b] } else { -f[k][a][b] };
                assert!(
                    m.abs() < 0.01 * v,
                    "face element {p:?}: M_{a}{b} = {}",
                    m / v
                );
            }
            assert!(c[k].y.abs().max(c[k].z.abs()) < 1e-9 * ssum, "{:?}", c[k]);
        }
        if deg[k] == 12 {
            for a in 0..3 {
                for b in 0..3 {
                    let want = if a == b { v } else { 0.0 };
                    assert!((f[k][a][b] - want).abs() < 1e-9 * v, "interior F3 at {p:?}");
                }
            }
            assert!(c[k].length() < 1e-9 * ssum);
        }
    }
    assert!(faces > 10);
    let g = &s.geometry.surface;
    assert!(g.fabric_rms_before > 0.3, "{g:?}");
    assert!(g.fabric_rms < 0.25 * g.fabric_rms_before, "{g:?}");
    assert!(g.closure_max < 1e-9 && g.hard_residual < 1e-9, "{g:?}");
    assert!(g.interior_change_max < 1e-9, "{g:?}");
    assert!(
        g.area_factor_range[0] > 0.25 && g.area_factor_range[1] < 3.0,
        "{g:?}"
    );
}

/// A simple cubic face lacks only the bond normal to it: nothing changes.
/// A fully periodic block has no free surface: nothing changes either.
#[test]
fn simple_cubic_and_periodic_blocks_are_left_alone() {
    let s = build(Lattice::SimpleCubic, 0.0, bx(6.0, 6.0, 8.0));
    let g = &s.geometry.surface;
    assert!(g.fabric_rms_before < 1e-12 && g.fabric_rms < 1e-12, "{g:?}");
    assert!(s
        .bonds
        .iter()
        .all(|b| (b.area / (D * D) - 1.0).abs() < 1e-12));
    let p = specimen(Lattice::Fcc, 0.05, DVec3::splat(6.0 * D), [true; 3]);
    assert_eq!(p.geometry.surface.elements, 0);
    // Periodic along z: only the x and y faces are free.
    let bar = specimen(
        Lattice::Fcc,
        0.0,
        DVec3::new(6.0 * D, 6.0 * D, 6.0 * D),
        [false, false, true],
    );
    let free = specimen(Lattice::Fcc, 0.0, DVec3::splat(6.0 * D), [false; 3]);
    assert!(bar.geometry.surface.elements < free.geometry.surface.elements);
    assert!(bar.geometry.surface.fabric_rms < 0.25 * bar.geometry.surface.fabric_rms_before);
}

/// Jittered fcc cylinder: closure and the element volumes (the trace of F3)
/// stay exact everywhere; the surface deficit is fitted in least squares
/// (the staircase outline and the jitter leave no exact solution), halving
/// its rms; interior deviatoric fabric moves by a few per cent at most.
#[test]
fn jittered_cylinder_keeps_closure_and_volumes() {
    let s = build(Lattice::Fcc, 0.05, cylinder(10.0, 12.0));
    let (f, c) = fabric_and_closure(&s);
    let deg = degree(&s);
    for k in 0..s.positions.len() {
        if deg[k] < 12 {
            continue;
        }
        let v = s.volumes[k];
        let tr = f[k][0][0] + f[k][1][1] + f[k][2][2];
        assert!((tr / (3.0 * v) - 1.0).abs() < 1e-9, "trace at {k}");
        assert!(c[k].length() < 1e-9 * s.bonds[0].area, "closure at {k}");
    }
    let g = &s.geometry.surface;
    assert!(g.closure_max < 1e-9, "{g:?}");
    assert!(g.fabric_rms < 0.6 * g.fabric_rms_before, "{g:?}");
    assert!(g.interior_change_max < 0.1, "{g:?}");
    assert!(g.area_factor_range[0] >= 0.25, "{g:?}");
}

/// 2D hexagonal rectangle: the flat faces normal to y (rows of bonds along
/// x) get their in-face xx fabric back; the zigzag faces normal to x are
/// fitted in least squares.
#[test]
fn hexagonal_edge_deficit_is_fitted() {
    let s = build(Lattice::Hexagonal, 0.0, bx(10.0, 20.0, 1.0));
    let (f, c) = fabric_and_closure(&s);
    let ymax = s.positions.iter().map(|p| p.y).fold(f64::MIN, f64::max);
    for k in 0..s.positions.len() {
        let p = s.positions[k];
        if (p.y - ymax).abs() < 1e-9 && p.x.abs() < 2.0 * D {
            let v = s.volumes[k];
            assert!(
                (f[k][0][0] / v - 1.0).abs() < 0.03,
                "{p:?}: {}",
                f[k][0][0] / v
            );
            assert!(f[k][0][1].abs() < 0.03 * v);
            assert!(c[k].x.abs() < 1e-9 * s.bonds[0].area);
        }
    }
    let g = &s.geometry.surface;
    assert!(g.fabric_rms < 0.75 * g.fabric_rms_before, "{g:?}");
    assert!(
        g.closure_max < 1e-9 && g.interior_change_max < 1e-9,
        "{g:?}"
    );
}

fn check_compression(name: &str, spec: &Specimen, axis: Axis) {
    let nu = 0.25;
    let (e, n) = compress(spec, nu, axis, 15.0);
    eprintln!("{name}: E/E0 = {:.4}, ν = {:.4}", e / 30e9, n);
    assert!(rel(e, 30e9) < 0.03, "{name}: E = {e:e}");
    assert!(rel(n, nu) < 0.05, "{name}: ν = {n}");
}

/// Free-slip uniaxial compression of an fcc box 10 × 10 × 20 elements:
/// without the surface correction it read E 8% low (0.916 E, ν 0.244).
#[test]
fn compressed_fcc_box_reads_the_input_moduli() {
    let s = build(Lattice::Fcc, 0.0, bx(10.0, 10.0, 20.0));
    check_compression("fcc box", &s, Axis::Z);
}

/// A 5%-jittered fcc cylinder 10 elements across (before: 0.897 E, ν 0.242).
#[test]
fn compressed_jittered_fcc_cylinder_reads_the_input_moduli() {
    let s = build(Lattice::Fcc, 0.05, cylinder(10.0, 20.0));
    check_compression("jittered fcc cylinder", &s, Axis::Z);
}

/// Plane strain: hexagonal and 5%-jittered hexagonal rectangles 10 × 20
/// (before: 0.940 E for the regular one).
#[test]
fn compressed_hexagonal_rectangles_read_the_input_moduli() {
    for jitter in [0.0, 0.05] {
        let s = build(Lattice::Hexagonal, jitter, bx(10.0, 20.0, 1.0));
        check_compression(&format!("hexagonal, jitter {jitter}"), &s, Axis::Y);
    }
}

/// Surface residuals and build times of assorted specimens
/// (`MCA_ONLY=name` picks one, including the large ones).
#[test]
#[ignore]
fn probe_geometry() {
    let disc = |dia: f64, th: f64| Shape::Disc {
        diameter: dia * D,
        thickness: th * D,
        axis: Axis::Z,
    };
    let cases = vec![
        ("fcc box", Lattice::Fcc, 0.0, bx(10.0, 10.0, 20.0)),
        ("sc box", Lattice::SimpleCubic, 0.0, bx(10.0, 10.0, 20.0)),
        ("jfcc box", Lattice::Fcc, 0.05, bx(10.0, 10.0, 20.0)),
        ("fcc cyl", Lattice::Fcc, 0.0, cylinder(10.0, 20.0)),
        ("jfcc cyl", Lattice::Fcc, 0.05, cylinder(10.0, 20.0)),
        ("fcc cyl 20", Lattice::Fcc, 0.0, cylinder(20.0, 20.0)),
        ("fcc disc", Lattice::Fcc, 0.0, disc(10.0, 2.0)),
        ("hex rect", Lattice::Hexagonal, 0.0, bx(10.0, 20.0, 1.0)),
        ("jhex rect", Lattice::Hexagonal, 0.05, bx(10.0, 20.0, 1.0)),
        ("square rect", Lattice::Square, 0.0, bx(10.0, 20.0, 1.0)),
        ("hex disc", Lattice::Hexagonal, 0.0, disc(10.0, 1.0)),
        ("jhex disc", Lattice::Hexagonal, 0.05, disc(10.0, 1.0)),
        ("big fcc box", Lattice::Fcc, 0.0, bx(40.0, 40.0, 40.0)),
        ("big jfcc box", Lattice::Fcc, 0.05, bx(40.0, 40.0, 40.0)),
    ];
    let only = std::env::var("MCA_ONLY").unwrap_or_default();
    for (name, lat, jit, shape) in cases {
        if (!only.is_empty() && only != name) || (only.is_empty() && name.starts_with("big")) {
            continue;
        }
        let t = std::time::Instant::now();
        let s = Specimen::build(&SpecimenSpec {
            lattice: lat,
            element_size: D,
            shape,
            jitter: jit,
            seed: 42,
            periodic: [false; 3],
        });
        let dt = t.elapsed().as_secs_f64();
        match s {
            Ok(s) => eprintln!(
                "{name}: n={} {dt:.2}s {:?}",
                s.positions.len(),
                s.geometry.surface
            ),
            Err(e) => eprintln!("{name}: ERROR {e}"),
        }
    }
}
