//! The virtual laboratory: standard tests built from scenarios, run, and
//! checked against closed forms and against each other.

mod common;
use common::ROCK;
use mca_io::build::{build_with, build_with_specimens, Options, Specimens};
use mca_lab::protocol::{element_strength, TestKind};
use mca_lab::{Observer, Outcome, Row};

struct Quiet;

impl Observer for Quiet {
    fn history(&mut self, _: &mca_core::Simulation, _: &Row) -> std::io::Result<()> {
        Ok(())
    }
    fn frame(&mut self, _: &mca_core::Simulation, _: u64) -> std::io::Result<()> {
        Ok(())
    }
}

fn run_at(text: &str, rate: Option<f64>) -> (Outcome, mca_io::build::Built) {
    let built = build_with(
        text,
        "test.toml",
        Options {
            strain_rate: rate,
            ..Default::default()
        },
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let mut plan = built.plan.clone();
    let out = plan.run(&mut Quiet).unwrap();
    (out, built)
}

fn peak(o: &Outcome) -> f64 {
    o.measured["peak_stress_pa"]
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// A small cylinder, 6 elements across and 12 long.
const CYLINDER: &str = r#"
[specimen]
shape = "cylinder"
diameter = "6 mm"
length = "12 mm"
element_size = "1 mm"
packing = "jittered-fcc"
seed = 3
"#;

fn scenario(material: &str, specimen: &str, test: &str) -> String {
    format!("{material}\n{specimen}\n[test]\n{test}\n[output]\nframes = 0\n")
}

/// A brittle rock in plane strain: a tension specimen 16 × 32 elements,
/// its strength scattered by the jitter of the packing alone (with Weibull
/// scatter of the bond strengths, m = 6, one specimen's peak moves by 2–4%
/// from rate to rate, as the fracture cascade takes another path).
fn tension_2d(extra_material: &str, test: &str) -> String {
    format!(
        r#"dimension = 2
[material]
density = "2500 kg/m3"
youngs_modulus = "20 GPa"
poisson_ratio = 0.25
[material.fracture]
compressive_strength = "100 MPa"
tensile_strength = "10 MPa"
{extra_material}
[specimen]
shape = "box"
size = ["16 mm", "32 mm"]
element_size = "1 mm"
packing = "jittered-hexagonal"
seed = 2
[test]
kind = "uniaxial-tension"
{test}
[output]
frames = 0
"#
    )
}

fn quasi_static_rate(built: &mca_io::build::Built) -> f64 {
    let t = built.test.as_ref().unwrap();
    mca_lab::protocol::quasi_static_rate(t.strain_estimate, t.transit_time, t.params.min_transits)
}

#[test]
fn peak_strength_is_rate_independent_in_the_quasi_static_band() {
    // No kinetic times: rates at which loading to failure spans 100 and
    // 200 wave transits give the same strength.
    let text = tension_2d("", "time_scaling = false\nstrain_rate = 1.0");
    let (_, built) = run_at(&text, None);
    let qs = quasi_static_rate(&built);
    let (a, _) = run_at(&text, Some(qs));
    let (b, _) = run_at(&text, Some(qs / 2.0));
    assert!(
        rel(peak(&a), peak(&b)) < 0.02,
        "{} vs {}",
        peak(&a),
        peak(&b)
    );
    // The strength is of the order of the element strength σ_t = 10 MPa.
    assert!(peak(&a) > 5e6 && peak(&a) < 10e6, "{}", peak(&a));
}

#[test]
fn time_scaling_agrees_with_a_direct_run() {
    // An incubation time of about five wave transits: at a third of the
    // quasi-static rate the scaled run (at the quasi-static rate, t_inc/3
    // raised to two transits) and the direct run must agree.
    let kin = "[material.kinetics]\nincubation_time = \"50 us\"";
    let scaled = tension_2d(kin, "strain_rate = 1.0");
    let direct = tension_2d(kin, "strain_rate = 1.0\ntime_scaling = false");
    let (_, built) = run_at(&scaled, None);
    let qs = quasi_static_rate(&built);
    let (s, bs) = run_at(&scaled, Some(qs / 3.0));
    let (d, bd) = run_at(&direct, Some(qs / 3.0));
    let ts = bs.test.as_ref().unwrap();
    assert!((ts.rate.time_scale - 1.0 / 3.0).abs() < 1e-12);
    assert!((ts.rate.simulated - qs).abs() < 1e-9 * qs);
    assert_eq!(bd.test.as_ref().unwrap().rate.time_scale, 1.0);
    let t_inc = bs.plan.sim.materials[0]
        .kinetics
        .as_ref()
        .unwrap()
        .incubation_time
        .min_time();
    // Scaled to a third, but not below two transits.
    let want = (50e-6_f64 / 3.0).max(2.0 * ts.transit_time);
    assert!(want > 50e-6_f64 / 3.0);
    assert!((t_inc - want).abs() < 1e-15, "{t_inc} vs {want}");
    assert!(
        rel(peak(&s), peak(&d)) < 0.02,
        "scaled {} vs direct {}",
        peak(&s),
        peak(&d)
    );
}

#[test]
fn free_slip_compression_recovers_the_elastic_constants() {
    let elastic = |dimension: &str, specimen: &str| {
        format!(
            r#"{dimension}
[material]
density = "2500 kg/m3"
youngs_modulus = "20 GPa"
poisson_ratio = 0.25
{specimen}
[test]
kind = "uniaxial-compression"
strain_rate = 1.0
max_strain = 4e-4
[output]
frames = 0
"#
        )
    };
    // 2D: a hexagonal rectangle 20 × 40; 3D: an fcc box 10 × 10 × 20 and
    // a jittered-fcc cylinder 10 across (their free faces read right with
    // the surface correction, docs/model.md).
    for (text, what) in [
        (
            elastic(
                "dimension = 2",
                "[specimen]\nshape = \"box\"\nsize = [\"20 mm\", \"40 mm\"]\nelement_size = \"1 mm\"\npacking = \"hexagonal\"",
            ),
            "2D hexagonal",
        ),
        (
            elastic(
                "",
                "[specimen]\nshape = \"box\"\nsize = [\"10 mm\", \"10 mm\", \"20 mm\"]\nelement_size = \"1 mm\"\npacking = \"fcc\"",
            ),
            "3D fcc box",
        ),
        (
            elastic(
                "",
                "[specimen]\nshape = \"cylinder\"\ndiameter = \"10 mm\"\nlength = \"20 mm\"\nelement_size = \"1 mm\"\npacking = \"jittered-fcc\"",
            ),
            "3D jittered-fcc cylinder",
        ),
    ] {
        let (o, _) = run_at(&text, None);
        let e = o.measured["youngs_modulus_pa"];
        let nu = o.measured["poisson_ratio"];
        assert!(rel(e, 20e9) < 0.03, "{what}: E = {e}");
        assert!(rel(nu, 0.25) < 0.05, "{what}: ν = {nu}");
    }
}

/// Rock element strengths without scatter, perfectly plastic.
const CELL_ROCK: &str = r#"
[material]
density = "2300 kg/m3"
youngs_modulus = "15 GPa"
poisson_ratio = 0.25
[material.plasticity]
compressive_yield = "120 MPa"
tensile_yield = "30 MPa"
dilatancy = 0.1
[material.fracture]
compressive_strength = "100 MPa"
tensile_strength = "10 MPa"
"#;

#[test]
fn confined_cell_strength_matches_the_element_models() {
    let cell = "[specimen]\nshape = \"box\"\nsize = [\"3 mm\", \"3 mm\", \"3 mm\"]\nelement_size = \"1 mm\"\npacking = \"simple-cubic\"\nperiodic = [\"x\", \"y\", \"z\"]";
    // p = 0 and 3 MPa fail by fracture (σ_c + 14.5 p), 10 MPa by yield
    // ((Y + 2.2 p)/0.4 with α = 0.6, Y = 48 MPa).
    for p in [0.0, 3e6, 10e6] {
        let test = format!(
            "kind = \"confined-compression\"\nconfining_pressure = {p}\nstrain_rate = 1.0\nmax_strain = 0.015\ntime_scaling = false"
        );
        let (o, built) = run_at(&scenario(CELL_ROCK, cell, &test), None);
        let want = element_strength(&built.material, TestKind::ConfinedCompression, p).unwrap();
        // A homogeneous cell that fractures keeps its axial load on the
        // contacts: its strength is the stress at which the bonds break.
        let got = o
            .measured
            .get("stress_at_first_break_pa")
            .copied()
            .unwrap_or(peak(&o));
        assert!(
            rel(got, want) < 0.02,
            "p = {p}: peak {got}, element models {want}"
        );
    }
}

#[test]
fn confined_specimen_strength_rises_with_pressure() {
    let mut last = 0.0;
    for p in [0.0, 10e6, 20e6] {
        let test = format!(
            "kind = \"confined-compression\"\nconfining_pressure = {p}\nstrain_rate = 20.0"
        );
        let (o, _) = run_at(&scenario(ROCK, CYLINDER, &test), None);
        let s = peak(&o);
        assert!(s > 1.1 * last, "p = {p}: peak {s} after {last}");
        last = s;
    }
}

#[test]
fn brazilian_disc_splits_through_its_centre() {
    let text = r#"dimension = 2
[material]
density = "2500 kg/m3"
youngs_modulus = "20 GPa"
poisson_ratio = 0.25
[material.fracture]
compressive_strength = "100 MPa"
tensile_strength = "10 MPa"
weibull_modulus = 12
seed = 1
[specimen]
shape = "disc"
diameter = "30 mm"
thickness = "1 mm"
element_size = "1 mm"
packing = "jittered-hexagonal"
seed = 2
[test]
kind = "brazilian"
strain_rate = 0.1
[output]
frames = 1
"#;
    let built = mca_io::build::build(text, "brazilian.toml").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let r = mca_io::job::execute(built, "brazilian.toml", dir.path(), 1, None).unwrap();
    let m = &r.outcome.measured;
    // The splitting strength 2P/(πDt), of the order of σ_t.
    let s = m["peak_stress_pa"];
    assert!(s > 5e6 && s < 20e6, "splitting strength {s}");
    // Most bonds broken up to the peak lie in the middle third.
    assert!(m["central_band_fraction"] > 0.5, "{m:?}");
    // Fragments: the file lists them largest first and sums to the mass.
    let csv = std::fs::read_to_string(dir.path().join("fragments.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("fragment,elements,mass_kg,volume_m3,equivalent_diameter_m")
    );
    let masses: Vec<f64> = lines
        .map(|l| l.split(',').nth(2).unwrap().parse().unwrap())
        .collect();
    assert_eq!(masses.len() as f64, m["fragments"]);
    assert!(masses.windows(2).all(|w| w[0] >= w[1]));
    let total: f64 = r.outcome.fragments.iter().map(|f| f.mass).sum();
    let sim_mass = 2500.0 * std::f64::consts::PI * 0.25 * 30e-3 * 30e-3 * 1e-3;
    assert!(rel(total, sim_mass) < 0.05, "{total} vs {sim_mass}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["test"], "brazilian");
    assert!(!summary["fragment_mass_distribution"]
        .as_array()
        .unwrap()
        .is_empty());
}

#[test]
fn shear_of_a_periodic_cell_gives_the_shear_modulus() {
    let text = r#"
[material]
density = "2500 kg/m3"
youngs_modulus = "20 GPa"
poisson_ratio = 0.25
[specimen]
shape = "box"
size = ["4 mm", "4 mm", "4 mm"]
element_size = "1 mm"
packing = "fcc"
periodic = ["x", "y", "z"]
[test]
kind = "shear"
strain_rate = 10.0
max_strain = 1e-3
"#;
    let (o, built) = run_at(text, None);
    let g = built.material.shear_modulus();
    assert!(
        rel(o.measured["shear_modulus_pa"], g) < 0.01,
        "{:?}",
        o.measured
    );
}

#[test]
fn with_incubation_the_dif_rises_earlier_in_tension_than_in_compression() {
    // σ_c/σ_t = 4, t_inc = 20 µs. K-DIF1, DIF = 1 + E ε̇ t_inc/(2σ), reaches
    // 1.05 at 0.1 σ/(E t_inc): 2.5 1/s in tension (σ_t = 10 MPa) and about
    // 25 1/s in compression (the plane-strain specimen fails near 100 MPa).
    let text = |kind: &str| {
        format!(
            r#"dimension = 2
[material]
density = "2500 kg/m3"
youngs_modulus = "20 GPa"
poisson_ratio = 0.25
[material.fracture]
compressive_strength = "40 MPa"
tensile_strength = "10 MPa"
[material.kinetics]
incubation_time = "20 us"
[specimen]
shape = "box"
size = ["16 mm", "32 mm"]
element_size = "1 mm"
packing = "jittered-hexagonal"
seed = 2
[test]
kind = "{kind}"
[output]
frames = 0
"#
        )
    };
    let rates = [0.01, 1.0, 10.0, 300.0];
    let dif = |kind: &str| -> Vec<f64> {
        let peaks: Vec<f64> = rates
            .iter()
            .map(|r| peak(&run_at(&text(kind), Some(*r)).0))
            .collect();
        peaks.iter().map(|p| p / peaks[0]).collect()
    };
    let t = dif("uniaxial-tension");
    let c = dif("uniaxial-compression");
    eprintln!("tension {t:?}\ncompression {c:?}");
    // Below the thresholds: within 5% of 1.
    assert!((t[1] - 1.0).abs() < 0.05, "tension {t:?}");
    assert!((c[1] - 1.0).abs() < 0.05, "compression {c:?}");
    // Above: tension has risen at 10 1/s, compression far less, and
    // compression rises later.
    assert!(
        t[2] > 1.1 && t[2] - 1.0 > 2.0 * (c[2] - 1.0),
        "tension {t:?}, compression {c:?}"
    );
    assert!(
        c[3] > 1.1 && t[3] > c[3],
        "tension {t:?}, compression {c:?}"
    );
}

/// A sweep's builds share their specimen: the build at another rate takes
/// a copy of the one built, with the bits of a build of its own, and a
/// scenario with another packing gets its own specimen.
#[test]
fn builds_at_several_rates_build_their_specimen_once() {
    let text = scenario(ROCK, CYLINDER, "kind = \"uniaxial-compression\"");
    let other = text.replace("seed = 3", "seed = 4");
    assert_ne!(other, text);
    let specimens = Specimens::default();
    let build = |text: &str, rate: f64, shared: Option<&Specimens>| {
        let options = Options {
            strain_rate: Some(rate),
            ..Default::default()
        };
        match shared {
            Some(s) => build_with_specimens(text, "test.toml", options, s),
            None => build_with(text, "test.toml", options),
        }
        .unwrap_or_else(|e| panic!("{e}"))
    };
    // The packing's centres, volumes and bonds, and the run's step.
    let key = |b: &mca_io::build::Built| {
        let (e, p) = (&b.plan.sim.elements, &b.plan.sim.pairs);
        let bonds: Vec<_> = (0..p.len())
            .map(|k| {
                (
                    p.i[k],
                    p.j[k],
                    p.image_of(k),
                    p.area[k],
                    p.q_i[k],
                    p.q_j[k],
                    p.rvec[k],
                )
            })
            .collect();
        (
            e.pos.clone(),
            e.volume.clone(),
            bonds,
            b.plan.sim.dt,
            b.plan.n_steps,
        )
    };
    build(&text, 1.0, Some(&specimens));
    let fast = build(&text, 100.0, Some(&specimens));
    assert_eq!(specimens.built(), 1);
    let alone = build(&text, 100.0, None);
    assert!(
        key(&fast) == key(&alone),
        "a copy differs from its own build"
    );
    let moved = build(&other, 100.0, Some(&specimens));
    assert_eq!(specimens.built(), 2);
    assert!(key(&moved) == key(&build(&other, 100.0, None)));
    assert_ne!(moved.plan.sim.elements.pos, fast.plan.sim.elements.pos);
}

/// `mca check` keeps the specimen for the runs of a sweep only when the
/// scenario lists several rates or velocities: it reads the list without a
/// build.
#[test]
fn the_rates_or_velocities_a_test_lists_are_read_without_a_build() {
    use mca_io::build::listed_values;
    let read = |file: &str| std::fs::read_to_string(format!("../../{file}")).unwrap();
    assert_eq!(
        listed_values(&read("tests/scenarios/tension-sweep.toml")),
        2
    );
    assert_eq!(listed_values(&read("examples/sandstone-sweep.toml")), 7);
    // No list, no [test], text that is not a scenario.
    assert_eq!(
        listed_values("[test]\nkind = \"uniaxial-compression\"\n"),
        0
    );
    assert_eq!(listed_values(&read("examples/elastic-wave.toml")), 0);
    assert_eq!(listed_values("[test\nrates = [1, 2]"), 0);
    // An SHPB test's striker velocities.
    assert_eq!(listed_values(&read("examples/sandstone-shpb.toml")), 3);
}

/// What a run's observer saw of the element stresses: at each history
/// row, frame and checkpoint, whether they were current and finite.
#[derive(Default)]
struct StressSeen {
    rows: Vec<u64>,
    frames: usize,
    checkpoints: Vec<u64>,
    stale: usize,
}

impl StressSeen {
    fn see(&mut self, sim: &mca_core::Simulation) {
        let finite = sim
            .elements
            .stress
            .iter()
            .all(|s| s.0.iter().all(|x| x.is_finite()));
        if !sim.stress_current() || !finite {
            self.stale += 1;
        }
    }
}

impl Observer for StressSeen {
    fn history(&mut self, sim: &mca_core::Simulation, row: &Row) -> std::io::Result<()> {
        self.see(sim);
        self.rows.push(row.step);
        Ok(())
    }
    fn frame(&mut self, sim: &mca_core::Simulation, _: u64) -> std::io::Result<()> {
        self.see(sim);
        self.frames += 1;
        Ok(())
    }
    fn checkpoint(
        &mut self,
        sim: &mca_core::Simulation,
        _: &mca_lab::run::Progress,
    ) -> std::io::Result<()> {
        self.see(sim);
        self.checkpoints.push(sim.steps);
        Ok(())
    }
}

/// An elastic 3D compression of the small cylinder for 6 µs, with history
/// rows every 5th step and 3 frames.
fn elastic_compression() -> String {
    format!(
        r#"[material]
density = "2400 kg/m3"
youngs_modulus = "30 GPa"
poisson_ratio = 0.2
{CYLINDER}
[[boundary]]
name = "top"
select = {{ side = "max", axis = "z", depth = "0.3 mm" }}
velocity = {{ z = "-0.5 m/s" }}
[[boundary]]
name = "bottom"
select = {{ side = "min", axis = "z", depth = "0.3 mm" }}
velocity = {{ z = "0.5 m/s" }}
[measure]
axis = "z"
top = "top"
bottom = "bottom"
[run]
duration = "6 us"
[output]
frames = 3
history_every = 5
"#
    )
}

#[test]
fn an_elastic_run_reads_current_stresses_between_its_lean_steps() {
    // No law of it reads the stresses, so the steps between the history
    // rows and frames are lean; the checkpoints (every 7th step) fall
    // mostly between rows.
    let text = elastic_compression();
    let built =
        build_with(&text, "test.toml", Options::default()).unwrap_or_else(|e| panic!("{e}"));
    let mut plan = built.plan.clone();
    assert!(plan.sim.stress_unused());
    let mut seen = StressSeen::default();
    let control = mca_lab::run::Control {
        every_steps: Some(7),
        ..Default::default()
    };
    let out = plan.run_from(plan.start(), &mut seen, &control).unwrap();
    assert!(out.steps > 30, "{} steps", out.steps);
    assert_eq!(seen.stale, 0, "stale or NaN stresses read");
    assert_eq!(seen.frames, 4);
    assert!(seen.rows.iter().all(|&s| s % 5 == 0 || s == out.steps));
    assert!(seen.checkpoints.iter().filter(|&&s| s % 5 != 0).count() >= 3);
    // The stresses left at the end are those of the last state, and load
    // the specimen in compression.
    assert!(plan.sim.stress_current());
    assert!(plan.sim.average_stress().0[2] < 0.0);
}

#[test]
#[should_panic(expected = "the element stresses are out of date after a lean step")]
fn a_frame_refuses_stresses_a_lean_step_left_out() {
    let text = elastic_compression();
    let built =
        build_with(&text, "test.toml", Options::default()).unwrap_or_else(|e| panic!("{e}"));
    let mut sim = built.plan.sim.clone();
    sim.step_lean();
    let dir = tempfile::tempdir().unwrap();
    let _ = mca_io::output::write_elements(&dir.path().join("frame.vtu"), &sim);
}
