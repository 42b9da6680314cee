//! Calibration recovers the kinetic times from points that the model itself
//! generates in homogeneous periodic-cell runs with known times.

use glam::{DMat3, DVec3};
use mca_core::fracture::DruckerPrager;
use mca_core::kinetics::{Kinetics, TimeLaw};
use mca_core::plasticity::{Hardening, Nikolaevsky};
use mca_core::{Lattice, Material, Shape, Simulation, Specimen, SpecimenSpec};
use mca_lab::calibrate::{Data, DifPoint, Mode, YieldPoint};

fn material() -> Material {
    Material {
        name: "concrete".into(),
        density: 2400.0,
        youngs_modulus: 30e9,
        poisson_ratio: 0.2,
        plasticity: None,
        fracture: None,
        friction: 0.5,
        kinetics: None,
    }
}

/// A periodic fcc cell in uniaxial stress along x at axial strain rate `rate`.
fn cell(mat: Material, rate: f64) -> Simulation {
    let spec = Specimen::build(&SpecimenSpec {
        lattice: Lattice::Fcc,
        element_size: 1e-3,
        shape: Shape::Box {
            size: DVec3::splat(4.3e-3),
        },
        jitter: 0.0,
        seed: 1,
        periodic: [true; 3],
    })
    .unwrap();
    let n = spec.positions.len();
    let mut s = Simulation::new(&spec, vec![mat], vec![0; n], 0.15).unwrap();
    s.cell.stress_control = [None, Some(0.0), Some(0.0)];
    s.cell.control_time = s.dt;
    s.cell.control_modulus = s.materials[0].p_wave_modulus();
    s.cell.velocity_gradient = DMat3::from_diagonal(DVec3::new(rate, 0.0, 0.0));
    s
}

fn times(t_rel: f64, t_inc: f64) -> Kinetics {
    Kinetics {
        relaxation_time: TimeLaw::Constant(t_rel),
        incubation_time: TimeLaw::Constant(t_inc),
        breaking_time: TimeLaw::Constant(0.0),
    }
}

fn data(
    dif: Vec<DifPoint>,
    yields: Vec<YieldPoint>,
    yield_stress: Option<(f64, f64)>,
    lam: f64,
) -> Data {
    Data {
        material: material(),
        compressive_strength: 40e6,
        tensile_strength: 4e6,
        element_size: 1e-3,
        yield_stress,
        dilatancy: lam,
        dif,
        yields,
    }
}

#[test]
fn incubation_time_is_recovered_from_the_models_own_dif_points() {
    let t_inc = 20e-6;
    let mut pts = Vec::new();
    for rate in [0.3, 1.0, 3.0, 10.0, 30.0] {
        let mut m = material();
        m.fracture = Some(DruckerPrager {
            compressive_strength: 40e6,
            tensile_strength: 4e6,
            weibull_modulus: None,
            seed: 0,
        });
        m.kinetics = Some(times(0.0, t_inc));
        let mut s = cell(m, rate);
        let dif = loop {
            s.step();
            if !s.events.is_empty() {
                // σ_eq at nucleation over σ_c: the axial stress over σ_t.
                break s.events[0].sigma_eq / 40e6;
            }
            assert!(s.steps < 3_000_000, "no nucleation at {rate} /s");
        };
        pts.push(DifPoint {
            mode: Mode::Tension,
            strain_rate: rate,
            dif,
        });
    }
    let c = data(pts.clone(), vec![], None, 0.0).calibrate();
    assert!(
        (c.incubation_time / t_inc - 1.0).abs() < 0.05,
        "t_inc {:e} vs {t_inc:e} from {pts:?}",
        c.incubation_time
    );
    // Without yield points it says so and takes t_rel = t_inc.
    assert!(c
        .notes
        .iter()
        .any(|n| n.contains("cannot determine the relaxation time")));
    assert_eq!(c.relaxation_time, c.incubation_time);
    // t_br from the element size and the Rayleigh speed.
    assert!((c.breaking_time - 1e-3 / material().rayleigh_wave_speed()).abs() < 1e-15);
}

#[test]
fn relaxation_time_is_recovered_from_the_models_own_yield_points() {
    let (t_rel, alpha, lam, y) = (2e-6, 0.2, 0.1, 20e6);
    let (yc, yt) = (y / (1.0 - alpha), y / (1.0 + alpha));
    let mut pts = Vec::new();
    for rate in [20.0, 50.0, 100.0] {
        let mut m = material();
        m.plasticity = Some(Nikolaevsky {
            yield_stress: y,
            alpha,
            dilatancy: lam,
            hardening: Hardening::Linear { modulus: 0.0 },
        });
        m.kinetics = Some(times(t_rel, 0.0));
        let mut s = cell(m, -rate);
        // Past the yield strain and 25 relaxation times on the plateau.
        let t_end = yc / 30e9 / rate + 25.0 * t_rel;
        while s.time < t_end {
            s.step();
        }
        pts.push(YieldPoint {
            mode: Mode::Compression,
            strain_rate: rate,
            stress: -s.average_stress().0[0],
        });
    }
    let c = data(vec![], pts.clone(), Some((yc, yt)), lam).calibrate();
    assert!(
        (c.relaxation_time / t_rel - 1.0).abs() < 0.05,
        "t_rel {:e} vs {t_rel:e} from {pts:?}",
        c.relaxation_time
    );
    assert!(c
        .notes
        .iter()
        .any(|n| n.contains("cannot determine the incubation time")));
}
