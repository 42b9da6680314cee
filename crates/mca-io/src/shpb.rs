//! Outputs of a split Hopkinson pressure bar test: the gauge signals
//! (`bars.csv`, `bars.png`) and the specimen's histories as a laboratory
//! works them out, beside the face stresses measured in the simulation
//! (`shpb.csv`, `shpb.png`).

use crate::atomic::write_atomic;
use crate::plot::{linear_plot, Series};
use mca_lab::shpb::{Analysis, Setup, EQUILIBRIUM_TOLERANCE};
use std::path::Path;

/// Files an SHPB run writes besides those of every run.
pub const FILES: [&str; 4] = ["bars.csv", "bars.png", "shpb.csv", "shpb.png"];

fn csv(columns: &[(&str, &[f64])]) -> String {
    let mut text = columns.iter().map(|c| c.0).collect::<Vec<_>>().join(",");
    text.push('\n');
    let n = columns.iter().map(|c| c.1.len()).min().unwrap_or(0);
    for k in 0..n {
        let row: Vec<String> = columns.iter().map(|c| format!("{:e}", c.1[k])).collect();
        text.push_str(&row.join(","));
        text.push('\n');
    }
    text
}

/// Write `bars.csv`, `shpb.csv` and their plots into `dir`.
pub fn write(dir: &Path, a: &Analysis) -> std::io::Result<()> {
    let g = &a.gauges;
    write_atomic(
        &dir.join("bars.csv"),
        csv(&[
            ("time_s", &g.time),
            ("incident_bar_strain", &g.incident_bar),
            ("transmitted_bar_strain", &g.transmitted_bar),
            ("incident_strain", &g.incident),
            ("reflected_strain", &g.reflected),
        ])
        .as_bytes(),
    )?;
    let f = &a.faces;
    write_atomic(
        &dir.join("shpb.csv"),
        csv(&[
            ("time_s", &f.time),
            ("incident_strain", &f.incident),
            ("reflected_strain", &f.reflected),
            ("transmitted_strain", &f.transmitted),
            ("stress_one_wave_pa", &f.stress_one_wave),
            ("stress_three_wave_pa", &f.stress_three_wave),
            ("strain_rate_one_wave_per_s", &f.strain_rate_one_wave),
            ("strain_rate_three_wave_per_s", &f.strain_rate_three_wave),
            ("strain_one_wave", &f.strain_one_wave),
            ("strain_three_wave", &f.strain_three_wave),
            ("front_velocity_m_per_s", &f.front_velocity),
            ("back_velocity_m_per_s", &f.back_velocity),
            ("front_face_stress_pa", &f.front_stress),
            ("back_face_stress_pa", &f.back_stress),
            ("face_strain", &f.face_strain),
            ("equilibrium_ratio", &f.equilibrium),
        ])
        .as_bytes(),
    )?;
    let us = |t: &[f64], y: &[f64], scale: f64| -> Vec<(f64, f64)> {
        t.iter().zip(y).map(|(t, y)| (t * 1e6, y * scale)).collect()
    };
    let t0 = g.time.first().copied().unwrap_or(0.0);
    let tg: Vec<f64> = g.time.iter().map(|t| t - t0).collect();
    linear_plot(
        &dir.join("bars.png"),
        &[
            Series {
                points: us(&tg, &g.incident_bar, 1e6),
                color: [40, 80, 200],
                markers: false,
                label: "incident bar gauge (incident + reflected)".into(),
            },
            Series {
                points: us(&tg, &g.transmitted_bar, 1e6),
                color: [200, 40, 40],
                markers: false,
                label: "transmitted bar gauge".into(),
            },
        ],
        &format!("time [us] from {:.1} us after the impact", t0 * 1e6),
        "strain [1e-6], tension positive",
    )?;
    linear_plot(
        &dir.join("shpb.png"),
        &[
            Series {
                points: us(&f.time, &f.stress_three_wave, -1e-6),
                color: [40, 80, 200],
                markers: false,
                label: "three-wave".into(),
            },
            Series {
                points: us(&f.time, &f.stress_one_wave, -1e-6),
                color: [40, 160, 60],
                markers: false,
                label: "one-wave".into(),
            },
            Series {
                points: us(&f.time, &f.front_stress, -1e-6),
                color: [200, 130, 0],
                markers: false,
                label: "front face (simulation)".into(),
            },
            Series {
                points: us(&f.time, &f.back_stress, -1e-6),
                color: [200, 40, 40],
                markers: false,
                label: "back face (simulation)".into(),
            },
        ],
        "time after the incident front reaches the specimen [us]",
        "compressive stress in the specimen [MPa]",
    )
}

/// The SHPB's entries of `summary.json`: the bars, the pulse, and whether
/// the specimen was in equilibrium before the peak.
pub fn summary(setup: &Setup, a: &Analysis) -> serde_json::Value {
    let s = &setup.shpb;
    let bar = |b: &mca_lab::shpb::Bar| {
        serde_json::json!({
            "youngs_modulus_pa": b.youngs_modulus,
            "density_kg_per_m3": b.density,
            "diameter_m": b.diameter,
            "length_m": b.length,
            "gauge_m": b.gauge,
            "wave_speed_m_per_s": b.wave_speed(),
            "impedance_kg_per_s": b.impedance(),
        })
    };
    let mut v = serde_json::json!({
        "incident_bar": bar(&s.incident),
        "transmitted_bar": bar(&s.transmitted),
        "specimen_area_m2": s.specimen_area,
        "specimen_length_m": s.specimen_length,
        "incident_peak_stress_pa": s.pulse.peak(&s.incident),
        "pulse_duration_s": s.pulse.duration(&s.incident),
        "pulse_shaper_s": s.pulse.shaper,
        "equilibrium_tolerance": EQUILIBRIUM_TOLERANCE,
        "in_equilibrium": a.summary.equilibrium_ratio <= EQUILIBRIUM_TOLERANCE,
    });
    if let mca_lab::shpb::PulseShape::Striker(st) = &s.pulse.shape {
        v["striker_velocity_m_per_s"] = serde_json::json!(st.velocity);
    }
    v
}
