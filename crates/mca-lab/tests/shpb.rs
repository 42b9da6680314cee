//! The bars of the split Hopkinson pressure bar without a specimen: the
//! bars in contact pass the pulse by the acoustic coefficients of their
//! junction, through the same gauge signals and analysis as a run.

use mca_lab::shpb::{Bar, Pulse, PulseShape, Shpb, Striker};

fn steel(diameter: f64) -> Bar {
    Bar {
        youngs_modulus: 200e9,
        density: 7850.0,
        diameter,
        length: 2.0,
        gauge: 1.0,
    }
}

/// The bars in contact, driven by a striker of the incident bar's
/// material (a rectangular pulse, the hardest case for the signals: its
/// jumps must not leak from the incident into the reflected signal).
fn in_contact(transmitted: Bar, shaper: f64) -> (Shpb, mca_lab::shpb::Analysis) {
    let incident = steel(0.05);
    let mut s = Shpb {
        pulse: Pulse {
            shape: PulseShape::Striker(Striker {
                velocity: 10.0,
                length: 0.3,
                youngs_modulus: incident.youngs_modulus,
                density: incident.density,
                diameter: incident.diameter,
            }),
            shaper,
        },
        incident,
        transmitted,
        specimen_area: 0.25 * std::f64::consts::PI * 0.05 * 0.05,
        specimen_length: 0.0,
    };
    let dt = 1e-7;
    s.align_gauges(dt);
    let rec = s.bars_in_contact(dt, 200e-6);
    let a = s.analyse(&rec);
    (s, a)
}

#[test]
fn bars_in_contact_pass_the_pulse_with_less_than_1_percent_reflected() {
    for shaper in [0.0, 20e-6] {
        let (s, a) = in_contact(steel(0.05), shaper);
        let m = &a.summary;
        eprintln!(
            "in contact, shaper {shaper}: reflected {:e}, transmitted {}",
            m.reflected_ratio, m.transmitted_ratio
        );
        assert!(m.reflected_ratio < 0.01, "reflected {}", m.reflected_ratio);
        assert!(
            (m.transmitted_ratio - 1.0).abs() < 0.01,
            "transmitted {}",
            m.transmitted_ratio
        );
        // The pulse arrives at the gauge as it left the striker: ρcv/2.
        let sigma = 0.5 * 7850.0 * s.incident.wave_speed() * 10.0;
        let peak = a.gauges.incident.iter().fold(0.0f64, |x, e| x.max(e.abs())) * 200e9;
        assert!((peak / sigma - 1.0).abs() < 1e-9, "{peak} vs {sigma}");
        // The two bar ends move together and carry the same force.
        let f = &a.faces;
        let vmax = f.front_velocity.iter().fold(0.0f64, |x, v| x.max(v.abs()));
        let gap = (0..f.time.len())
            .map(|k| (f.front_velocity[k] - f.back_velocity[k]).abs())
            .fold(0.0, f64::max);
        assert!(gap < 0.01 * vmax, "velocity jump {gap} of {vmax}");
        assert!(m.equilibrium_ratio < 0.01, "{}", m.equilibrium_ratio);
        assert!((m.peak_stress / sigma - 1.0).abs() < 0.01);
    }
}

#[test]
fn bars_of_different_impedance_reflect_and_transmit_by_the_acoustic_coefficients() {
    // A thinner transmitted bar: Z₂/Z₁ = (40/50)²; and an aluminium one.
    let aluminium = Bar {
        youngs_modulus: 70e9,
        density: 2700.0,
        ..steel(0.05)
    };
    for b2 in [steel(0.04), aluminium] {
        let (s, a) = in_contact(b2, 0.0);
        let (z1, z2) = (s.incident.impedance(), s.transmitted.impedance());
        let r = (z2 - z1) / (z1 + z2);
        let t = 2.0 * z2 / (z1 + z2);
        // Reflected over incident on the plateau of the pulse, with sign.
        let f = &a.faces;
        let mid = f
            .time
            .iter()
            .position(|x| *x > 30e-6)
            .expect("the record covers the pulse");
        let r_meas = f.reflected[mid] / f.incident[mid];
        let t_meas = s.transmitted.youngs_modulus * s.transmitted.area() * f.transmitted[mid]
            / (s.incident.youngs_modulus * s.incident.area() * f.incident[mid]);
        eprintln!("in contact: R {r_meas} vs {r}, T {t_meas} vs {t}");
        assert!((r_meas - r).abs() < 0.01 * r.abs(), "R {r_meas} vs {r}");
        assert!((t_meas - t).abs() < 0.01 * t, "T {t_meas} vs {t}");
        assert!((a.summary.reflected_ratio - r.abs()).abs() < 0.01 * r.abs());
        assert!((a.summary.transmitted_ratio - t).abs() < 0.01 * t);
    }
}
