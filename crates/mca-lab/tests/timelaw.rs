//! Time laws built from DIF tables reproduce them in homogeneous runs of
//! the element models (the core's cell, not the closed form they were
//! built with).

use mca_core::fracture::DruckerPrager;
use mca_core::kinetics::{Kinetics, TimeLaw};
use mca_core::Material;
use mca_lab::timelaw::{
    dif_linear, homogeneous_dif, incubation_from_dif, time_to_strength, RatePoint,
};

fn sandstone(law: TimeLaw) -> Material {
    Material {
        name: "sandstone".into(),
        density: 2300.0,
        youngs_modulus: 15e9,
        poisson_ratio: 0.25,
        plasticity: None,
        fracture: Some(DruckerPrager {
            compressive_strength: 100e6,
            tensile_strength: 10e6,
            weibull_modulus: None,
            seed: 0,
        }),
        friction: 0.5,
        kinetics: Some(Kinetics {
            relaxation_time: TimeLaw::Constant(0.0),
            incubation_time: law,
            breaking_time: TimeLaw::Constant(0.0),
        }),
    }
}

fn points(rates: &[f64], dif: &[f64]) -> Vec<RatePoint> {
    rates
        .iter()
        .zip(dif)
        .map(|(&strain_rate, &dif)| RatePoint { strain_rate, dif })
        .collect()
}

fn reproduce(compression: bool, pts: &[RatePoint]) {
    let m0 = sandstone(TimeLaw::Constant(0.0));
    let dp = m0.fracture.as_ref().unwrap();
    let s = if compression {
        dp.compressive_strength
    } else {
        dp.tensile_strength
    };
    let law = incubation_from_dif(pts, m0.youngs_modulus, s).unwrap();
    let m = sandstone(law.clone());
    for p in pts {
        let got = homogeneous_dif(&m, compression, p.strain_rate).unwrap();
        assert!(
            (got / p.dif - 1.0).abs() < 0.02,
            "{} at {} 1/s: DIF {got:.4} from the cell, {} in the table (law {law:?})",
            if compression {
                "compression"
            } else {
                "tension"
            },
            p.strain_rate,
            p.dif
        );
    }
    // The constant law through the first point misses the last by far.
    let TimeLaw::Table { time, .. } = &law else {
        panic!("not a table")
    };
    let last = pts[pts.len() - 1];
    let constant = dif_linear(
        &TimeLaw::Constant(time[0]),
        time_to_strength(m0.youngs_modulus, s, last.strain_rate),
    );
    assert!(constant > 1.2 * last.dif, "{constant} vs {}", last.dif);
}

#[test]
fn a_compression_table_is_reproduced_by_homogeneous_runs() {
    // Close to log-linear over 1–10³ 1/s, gentler than the √ rise.
    reproduce(
        true,
        &points(&[1.0, 10.0, 100.0, 1000.0], &[1.04, 1.15, 1.4, 2.0]),
    );
}

#[test]
fn a_tension_table_is_reproduced_by_homogeneous_runs() {
    reproduce(
        false,
        &points(&[0.1, 1.0, 10.0, 100.0], &[1.05, 1.3, 1.9, 3.2]),
    );
}
