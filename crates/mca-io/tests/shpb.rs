//! The split Hopkinson pressure bar with an MCA specimen between its bars:
//! elastic specimens against the acoustic closed forms of 1D waves, and the
//! equilibrium of a rock specimen with and without a pulse shaper.

mod common;
use common::ROCK;
use mca_io::build::{build_with, Built, Options};
use mca_lab::shpb::Analysis;
use mca_lab::{Observer, Row};

/// Keeps the volume-average axial stress of the specimen between its driven
/// layers (whose Love sums lack the bar side) at every history row.
#[derive(Default)]
struct Average {
    rows: Vec<(f64, f64)>,
}

impl Observer for Average {
    fn history(&mut self, sim: &mca_core::Simulation, row: &Row) -> std::io::Result<()> {
        let mut inner = vec![true; sim.elements.len()];
        for g in &sim.groups {
            for &k in &g.members {
                inner[k as usize] = false;
            }
        }
        let (mut s, mut v) = (0.0, 0.0);
        for k in (0..inner.len()).filter(|&k| inner[k]) {
            s += sim.elements.stress[k].0[2] * sim.elements.volume[k];
            v += sim.elements.volume[k];
        }
        self.rows.push((row.time, s / v));
        Ok(())
    }
    fn frame(&mut self, _: &mca_core::Simulation, _: u64) -> std::io::Result<()> {
        Ok(())
    }
}

fn build(text: &str) -> Built {
    build_with(text, "shpb.toml", Options::default()).unwrap_or_else(|e| panic!("{e}"))
}

fn run(text: &str) -> (Analysis, Built, Vec<(f64, f64)>) {
    let built = build(text);
    let mut plan = built.plan.clone();
    let mut avg = Average::default();
    let out = plan.run(&mut avg).unwrap();
    assert!(out.fault.is_none(), "{}", out.stop_reason);
    (
        out.shpb.expect("an SHPB run analyses its signals"),
        built,
        avg.rows,
    )
}

/// Bars of aluminium, 1 m long with their gauges in the middle.
fn bars(diameter: f64) -> String {
    format!(
        r#"[test.incident_bar]
youngs_modulus = "70 GPa"
density = "2700 kg/m3"
diameter = {diameter}
length = "1 m"
"#
    )
}

/// A slender elastic box 60 mm long, periodic across (no free surface)
/// and with ν = 0 (no lateral coupling, so its waves travel at √(E/ρ) and
/// its impedance is √(Eρ)A_s), between
/// bars of diameter `diameter`, loaded by a trapezoid pulse.
fn elastic(diameter: f64, pulse: &str, extra: &str) -> String {
    format!(
        r#"[material]
density = "2500 kg/m3"
youngs_modulus = "40 GPa"
poisson_ratio = 0.0
[specimen]
shape = "box"
size = ["4 mm", "4 mm", "60 mm"]
element_size = "1 mm"
packing = "fcc"
periodic = ["x", "y"]
[test]
kind = "shpb"
{extra}
{}
[test.pulse]
{pulse}
[output]
frames = 0
"#,
        bars(diameter)
    )
}

/// The bar diameter that gives the box's impedance over `ratio`.
fn diameter_for(ratio: f64) -> f64 {
    let probe = build(&elastic(0.004, SHORT, ""));
    let a_s = probe.plan.measures.area;
    let z_s = (40e9f64 * 2500.0).sqrt() * a_s;
    let a_b = z_s / ratio / (70e9f64 * 2700.0).sqrt();
    (4.0 * a_b / std::f64::consts::PI).sqrt()
}

/// 4 µs rise, 10 µs plateau, 4 µs fall: shorter than the round trip of
/// the specimen (30 µs), so the first reflection and the first
/// transmission stand apart from the later ones.
const SHORT: &str =
    "shape = \"trapezoid\"\namplitude = \"20 MPa\"\nduration = \"18 us\"\nrise = \"4 us\"";

fn mean_over(t: &[f64], v: &[f64], from: f64, to: f64) -> f64 {
    let sel: Vec<f64> = (0..t.len())
        .filter(|&k| t[k] >= from && t[k] <= to)
        .map(|k| v[k])
        .collect();
    sel.iter().sum::<f64>() / sel.len() as f64
}

#[test]
fn a_specimen_of_the_bars_impedance_passes_the_pulse_and_three_waves_match_the_faces() {
    // A long pulse (20 µs rise, 60 µs plateau) that the specimen sees for
    // many transits.
    let long =
        "shape = \"trapezoid\"\namplitude = \"20 MPa\"\nduration = \"100 us\"\nrise = \"20 us\"";
    let (a, built, avg) = run(&elastic(diameter_for(1.0), long, "duration = \"150 us\""));
    let m = &a.summary;
    eprintln!(
        "matched: reflected {:.4}, transmitted {:.4}",
        m.reflected_ratio, m.transmitted_ratio
    );
    assert!(m.reflected_ratio < 0.01, "reflected {}", m.reflected_ratio);
    assert!(
        (m.transmitted_ratio - 1.0).abs() < 0.02,
        "{}",
        m.transmitted_ratio
    );
    // After the first transits, the three-wave stress against the stress
    // on the faces in the simulation and against the specimen's own
    // volume-average stress.
    let setup = built.plan.shpb.as_ref().unwrap();
    let transit = setup.shpb.specimen_length / (40e9f64 / 2500.0).sqrt();
    let f = &a.faces;
    let peak = m.peak_stress;
    let (mut faces, mut inside) = (0.0f64, 0.0f64);
    for k in 0..f.time.len() {
        let s3 = f.stress_three_wave[k];
        if f.time[k] < 2.0 * transit || s3.abs() < 0.1 * peak {
            continue;
        }
        let face = 0.5 * (f.front_stress[k] + f.back_stress[k]);
        faces = faces.max((s3 - face).abs() / s3.abs());
    }
    // On the plateau, once the stress is uniform in the specimen (from a
    // transit after the rise to the fall), the elements carry what the
    // bars measure.
    for &(t, s) in &avg {
        if t < 20e-6 + transit + 5e-6 || t > 75e-6 {
            continue;
        }
        let s3 = mca_lab::shpb::interp(&f.time, &f.stress_three_wave, t, 0.0, 0.0);
        inside = inside.max((s3 - s).abs() / s3.abs());
    }
    eprintln!(
        "matched: three-wave vs faces {faces:.4}, vs the elements on the plateau {inside:.4}"
    );
    assert!(faces < 0.03, "three-wave against the faces: {faces}");
    assert!(inside < 0.01, "three-wave against the elements: {inside}");
}

#[test]
fn a_specimen_of_another_impedance_reflects_and_transmits_by_the_acoustic_coefficients() {
    for ratio in [0.5, 2.0] {
        let (a, built, _) = run(&elastic(diameter_for(ratio), SHORT, "duration = \"80 us\""));
        // Z_s/Z_b as built: the specimen's √(Eρ)A_s over the bars' ρcA.
        let setup = built.plan.shpb.as_ref().unwrap();
        let x =
            (40e9f64 * 2500.0).sqrt() * setup.shpb.specimen_area / setup.shpb.incident.impedance();
        assert!((x / ratio - 1.0).abs() < 1e-9);
        let r = (x - 1.0) / (x + 1.0);
        // First into the specimen, then out of it: T = T_bs T_sb.
        let t = 2.0 * x / (1.0 + x) * 2.0 / (1.0 + x);
        let transit = setup.shpb.specimen_length / (40e9f64 / 2500.0).sqrt();
        let f = &a.faces;
        let inc = mean_over(&f.time, &f.incident, 6e-6, 12e-6);
        let r_meas = mean_over(&f.time, &f.reflected, 6e-6, 12e-6) / inc;
        let t_meas = mean_over(&f.time, &f.transmitted, transit + 6e-6, transit + 12e-6) / inc;
        eprintln!(
            "Z_s/Z_b = {x}: R {r_meas:.4} vs {r:.4} ({:+.2}%), T {t_meas:.4} vs {t:.4} ({:+.2}%)",
            100.0 * (r_meas / r - 1.0),
            100.0 * (t_meas / t - 1.0)
        );
        assert!((r_meas / r - 1.0).abs() < 0.02, "R {r_meas} vs {r}");
        assert!((t_meas / t - 1.0).abs() < 0.02, "T {t_meas} vs {t}");
    }
}

/// A rock cylinder 20 mm across and long (the material of the lab tests)
/// between steel bars of 25 mm, struck at 4 m/s by a 0.5 m striker, with a pulse shaper of
/// rise time `shaper`.
fn rock(shaper: &str) -> String {
    format!(
        r#"{ROCK}
[specimen]
shape = "cylinder"
diameter = "20 mm"
length = "20 mm"
element_size = "2 mm"
packing = "jittered-fcc"
seed = 3
[test]
kind = "shpb"
pulse_shaper = "{shaper}"
[test.incident_bar]
youngs_modulus = "200 GPa"
density = "7850 kg/m3"
diameter = "25 mm"
length = "2 m"
[test.striker]
velocity = "4 m/s"
length = "0.5 m"
[output]
frames = 0
"#
    )
}

#[test]
fn a_pulse_shaper_brings_the_faces_into_equilibrium_before_the_peak() {
    let tmp = tempfile::tempdir().unwrap();
    let mut ratios = Vec::new();
    for shaper in ["0 us", "150 us"] {
        let dir = tmp.path().join(shaper.replace(' ', ""));
        std::fs::create_dir_all(&dir).unwrap();
        let built = build(&rock(shaper));
        let r = mca_io::job::execute(built, "rock", &dir, 2, None).unwrap();
        let s = &r.summary;
        let ratio = s["equilibrium_ratio"].as_f64().unwrap();
        eprintln!(
            "shaper {shaper}: peak {:.1} MPa at {:.1} us, mean rate {:.0} 1/s, equilibrium {ratio:.4} (faces {:.4}), in equilibrium {}",
            s["peak_stress_pa"].as_f64().unwrap() / 1e6,
            s["time_at_peak_s"].as_f64().unwrap() * 1e6,
            s["mean_strain_rate_per_s"].as_f64().unwrap(),
            s["face_equilibrium_ratio"].as_f64().unwrap(),
            s["in_equilibrium"]
        );
        assert_eq!(s["in_equilibrium"].as_bool(), Some(ratio <= 0.05));
        for f in ["bars.csv", "bars.png", "shpb.csv", "shpb.png"] {
            assert!(dir.join(f).exists(), "{f}");
        }
        ratios.push(ratio);
    }
    assert!(ratios[0] > 0.05, "without a shaper: {}", ratios[0]);
    assert!(ratios[1] < 0.05, "with a shaper: {}", ratios[1]);
}

#[test]
fn a_pulse_read_from_a_csv_drives_the_bar_and_is_kept_inline() {
    let tmp = tempfile::tempdir().unwrap();
    // A recorded pulse: a header, a ramp to −500 µε over 10 µs, held, off.
    std::fs::write(
        tmp.path().join("pulse.csv"),
        "time_s,strain\n0,0\n10e-6,-5e-4\n40e-6,-5e-4\n50e-6,0\n",
    )
    .unwrap();
    let text = elastic(0.004, "shape = \"table\"\nfile = \"pulse.csv\"", "");
    let file = tmp.path().join("table.toml");
    std::fs::write(&file, &text).unwrap();
    let built = mca_io::build::build_file(&file).unwrap_or_else(|e| panic!("{e}"));
    let s = &built.plan.shpb.as_ref().unwrap().shpb;
    assert!((s.incident_stress(25e-6) + 70e9 * 5e-4).abs() < 1e-3);
    assert!((s.incident_stress(5e-6) + 0.5 * 70e9 * 5e-4).abs() < 1e-3);
    assert_eq!(s.incident_stress(60e-6), 0.0);
    // The resolved scenario holds the table itself and builds the same.
    let again = build(&built.resolved);
    assert_eq!(again.plan.shpb.as_ref().unwrap().shpb.pulse, s.pulse);
    // A tensile record is refused.
    std::fs::write(tmp.path().join("pulse.csv"), "0,0\n1e-5,5e-4\n2e-5,0\n").unwrap();
    let e = mca_io::build::build_file(&file)
        .err()
        .expect("refused")
        .to_string();
    assert!(e.contains("is not a compressive pulse"), "{e}");
}
