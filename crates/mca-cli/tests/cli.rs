//! The `mca` command as a user runs it: exit codes, messages, outputs.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn mca(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mca"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("mca runs")
}

/// Run `mca` and require that it succeeded (its stderr is the message).
fn mca_ok(args: &[&str]) -> Output {
    let o = mca(args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    o
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

const BAD: &[(&str, &str)] = &[
    ("unknown-key", "unknown-key.toml:5: material.stiffness: unknown key `stiffness`, expected one of `name`, `density`, `youngs_modulus`, `poisson_ratio`, `friction`, `plasticity`, `fracture`, `kinetics`"),
    ("wrong-type", "wrong-type.toml:3: material.youngs_modulus: invalid type: boolean `true`, expected a number (SI) or a string with a unit such as \"30 GPa\""),
    ("missing-density", "missing-density.toml:1: material: missing key `density`"),
    ("poisson-ratio-half", "poisson-ratio-half.toml:4: material.poisson_ratio = 0.5: must be greater than -1 and less than 0.5"),
    ("negative-modulus", "negative-modulus.toml:3: material.youngs_modulus = \"-30 GPa\": must be positive"),
    ("zero-density", "zero-density.toml:2: material.density = 0: must be positive"),
    ("time-step-above-limit", "time-step-above-limit.toml:13: run.time_step_factor = 0.8: is above the stability limit 0.516 for this material; use at most 0.516 (0.1 to 0.2 recommended)"),
    ("element-larger-than-specimen", "element-larger-than-specimen.toml:9: specimen.element_size = \"8 mm\": element size 0.008 m is larger than the specimen (size x = 0.006 m)"),
    ("wrong-unit", "wrong-unit.toml:3: material.youngs_modulus = \"30 mm\": unit \"mm\" measures length, but a pressure is expected such as \"30 GPa\", \"40 MPa\" or a number in Pa (accepted units: Pa, kPa, MPa, GPa)"),
    ("unknown-shape", "unknown-shape.toml:7: specimen.shape = \"sphere\": must be one of \"box\", \"cylinder\", \"disc\""),
    ("syntax-error", "syntax-error.toml:1: invalid table header; expected `.`, `]`"),
    ("empty", "empty.toml:1: missing key `material`"),
    ("plasticity-alpha-one", "plasticity-alpha-one.toml:8: material.plasticity.alpha = 1: must be at least 0 and less than 1"),
    ("fracture-negative-tensile", "fracture-negative-tensile.toml:8: material.fracture.tensile_strength = \"-4 MPa\": must be positive"),
    ("fracture-compressive-below-tensile", "fracture-compressive-below-tensile.toml:7: material.fracture.compressive_strength = \"4 MPa\": must not be below tensile_strength"),
    ("negative-friction", "negative-friction.toml:5: material.friction = -0.3: must not be negative"),
    ("kinetics-unresolved", "kinetics-unresolved.toml:11: material.kinetics.incubation_time = \"0.2 us\": is not resolved by the time step 40.25 ns: it needs Δt ≤ incubation_time/20 = 10 ns, 4.0 times smaller; lower run.time_step_factor to 0.037 or the element size"),
    ("plane-cylinder", "plane-cylinder.toml:9: specimen.shape = \"cylinder\": is a 3D shape; in 2D use \"box\" (a rectangle) or \"disc\""),
    ("test-unknown-kind", "test-unknown-kind.toml:24: test.kind = \"torsion\": must be one of \"uniaxial-compression\", \"uniaxial-tension\", \"confined-compression\", \"brazilian\", \"shear\", \"shpb\""),
    ("test-with-boundary", "test-with-boundary.toml:23: test: sets up the loading and the end of the run itself; remove [[boundary]] (or the [test])"),
    ("test-confined-without-pressure", "test-confined-without-pressure.toml:23: test.confining_pressure: missing key `confining_pressure` for kind = \"confined-compression\""),
    ("test-brazilian-on-a-box", "test-brazilian-on-a-box.toml:23: test.kind: \"brazilian\" needs specimen.shape = \"disc\" (not periodic)"),
    ("test-negative-rate", "test-negative-rate.toml:25: test.rates = -100: every rate must be positive"),
    ("test-stop-drop-one", "test-stop-drop-one.toml:26: test.stop_drop = 1: must be at least 0 (0: run to max_strain) and below 1"),
    ("law-time-zero", "law-time-zero.toml:12: material.kinetics.incubation_law: time 0 s at point 2 must be positive"),
    ("law-time-increasing", "law-time-increasing.toml:12: material.kinetics.incubation_law: time 9 us at ratio 2 is above the time 8 us at the ratio below it; times must not increase with stress"),
    ("law-one-point", "law-one-point.toml:12: material.kinetics.incubation_law: has 1 point(s); a table law needs at least two"),
    ("law-dif-below-one", "law-dif-below-one.toml:12: material.kinetics.incubation_law: DIF table: DIF 0.95 at the highest rate 100 1/s is below 1: the data show no strength increase to build a law from"),
    ("law-dif-one-point", "law-dif-one-point.toml:12: material.kinetics.incubation_law: DIF table: has 1 point(s); a table law needs at least two"),
    ("law-and-time", "law-and-time.toml:13: material.kinetics.incubation_law: give either `incubation_time` or `incubation_law`, not both"),
    ("law-dif-too-steep", "law-dif-too-steep.toml:12: material.kinetics.incubation_law: DIF table: DIF 3 at 10 1/s needs the time 3 ms, above the 133.3 us of the point below it: the DIF rises faster than a law whose times do not increase with stress allows (keeping 133.3 us gives 1.100 there)"),
    ("shpb-missing-bar-key", "shpb-missing-bar-key.toml:16: test.incident_bar: missing key `density`"),
    ("shpb-negative-velocity", "shpb-negative-velocity.toml:23: test.striker.velocity = \"-5 m/s\": must be positive"),
    ("shpb-zero-bar-length", "shpb-zero-bar-length.toml:20: test.incident_bar.length = \"0 m\": must be positive"),
    ("shpb-pulse-too-long", "shpb-pulse-too-long.toml:12: test.striker.length: the incident pulse lasts 792.5 us, longer than the 198.1 us between the incident and the reflected wave at the incident bar's gauge (499.9 mm from the specimen): they would overlap there; place the gauge farther from the specimen (test.incident_bar.gauge, at least 2 m) or shorten the pulse"),
    ("shpb-duration-too-long", "shpb-duration-too-long.toml:12: test.duration: 1 ms is longer than the bars allow: echoes from their far ends reach the specimen or a gauge 198.2 us after the incident front (2(length − gauge)/c of the shorter bar)"),
    ("shpb-unreadable-pulse", "shpb-unreadable-pulse.toml:24: test.pulse.file = \"no-such-pulse.csv\": cannot be read: No such file or directory (os error 2)"),
    ("shpb-with-rates", "shpb-with-rates.toml:15: test.rates = [...]: does not apply to kind = \"shpb\": it is swept over striker velocities, test.velocities"),
    ("hardening-table-not-increasing", "hardening-table-not-increasing.toml:8: material.plasticity.hardening_table.plastic_strain = [0.0, 0.02, 0.01]: must start at 0 and increase strictly"),
];

#[test]
fn bad_scenarios_give_their_message_exit_2_and_leave_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    for (name, want) in BAD {
        let file = format!("tests/scenarios/bad/{name}.toml");
        let want = format!("error: tests/scenarios/bad/{want}\n");
        let o = mca(&["check", &file]);
        assert_eq!(o.status.code(), Some(2), "{name}: check exit status");
        assert_eq!(stderr(&o), want, "{name}: check message");
        let out = tmp.path().join(name);
        let o = mca(&["run", &file, "--out", out.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{name}: run exit status");
        assert_eq!(stderr(&o), want, "{name}: run message");
        assert!(!out.exists(), "{name}: an output directory was left behind");
    }
}

#[test]
fn check_reports_every_problem_at_once() {
    let o = mca(&["check", "tests/scenarios/bad/several-problems.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        stderr(&o),
        "error: tests/scenarios/bad/several-problems.toml:2: material.density = \"-1 kg/m3\": must be positive\n\
         error: tests/scenarios/bad/several-problems.toml:4: material.poisson_ratio = 0.7: must be greater than -1 and less than 0.5\n"
    );
}

#[test]
fn check_prints_derived_quantities() {
    let o = mca_ok(&["check", "examples/elastic-compression.toml"]);
    let s = String::from_utf8_lossy(&o.stdout);
    for key in [
        "elements: ",
        "pairs: ",
        "time step: ",
        "steps: ",
        "estimated cost: ",
        "packing: consistency F3",
    ] {
        assert!(s.contains(key), "missing {key:?} in\n{s}");
    }
}

/// The cost estimate measures the first steps, before anything yields or
/// cracks: for a material that can, it gives the bound of a step that has,
/// twice the time; and it gives the set-up's time, measured by its own
/// build.
#[test]
fn check_bounds_the_cost_of_an_inelastic_run_and_gives_the_set_up() {
    let line = |s: &str, key: &str| -> Option<String> {
        s.lines().find(|l| l.contains(key)).map(str::to_string)
    };
    let seconds = |l: &str, after: &str| -> f64 {
        let v = l
            .split(after)
            .nth(1)
            .unwrap()
            .split_whitespace()
            .collect::<Vec<_>>();
        let x: f64 = v[0].parse().unwrap();
        match v[1] {
            "s" => x,
            "ms" => x * 1e-3,
            "min" => x * 60.0,
            u => panic!("unit {u} in {l}"),
        }
    };
    for (example, inelastic) in [
        ("examples/concrete-kinetic.toml", true),
        ("examples/elastic-compression.toml", false),
    ] {
        let o = mca_ok(&["check", example]);
        let s = String::from_utf8_lossy(&o.stdout).to_string();
        let cost = line(&s, "estimated cost: ").unwrap();
        let bound = line(&s, "once it yields or cracks a step costs up to 2× more");
        assert_eq!(bound.is_some(), inelastic, "{example}:\n{s}");
        if let Some(bound) = bound {
            let (a, b) = (seconds(&cost, " about "), seconds(&bound, "up to about "));
            assert!((b / a - 2.0).abs() < 0.01, "{a} s, bound {b} s");
        }
        let setup = line(&s, "set-up: about ").unwrap();
        assert!(setup.ends_with("(this check's build of the same specimen and pairs)"));
        assert!(seconds(&setup, "set-up: about ") > 0.0);
    }
}

#[test]
fn an_existing_output_directory_is_not_overwritten_without_force() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let o = mca(&[
        "run",
        "examples/elastic-wave.toml",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("exists and is not empty; pass --force"),
        "{}",
        stderr(&o)
    );
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 1);
    // With --force the run goes ahead and the user's other file stays.
    mca_ok(&[
        "run",
        "examples/elastic-wave.toml",
        "--out",
        out.to_str().unwrap(),
        "--force",
    ]);
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine"
    );
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn elastic_wave_example_measures_the_p_wave_speed_and_threads_agree() {
    let tmp = tempfile::tempdir().unwrap();
    let one = tmp.path().join("one");
    let two = tmp.path().join("two");
    for (dir, t) in [(&one, "1"), (&two, "2")] {
        mca_ok(&[
            "run",
            "examples/elastic-wave.toml",
            "--out",
            dir.to_str().unwrap(),
            "--threads",
            t,
        ]);
    }
    let h1 = std::fs::read(one.join("history.csv")).unwrap();
    let h2 = std::fs::read(two.join("history.csv")).unwrap();
    assert!(h1.len() > 1000);
    assert!(h1 == h2, "history.csv differs between 1 and 2 threads");
    let s = summary(&one);
    for key in [
        "n_elements",
        "n_pairs",
        "n_steps",
        "time_step_s",
        "wall_time_s",
        "element_steps_per_s",
    ] {
        assert!(s[key].is_number(), "summary lacks {key}");
    }
    let c = s["wave_speed_m_per_s"].as_f64().unwrap();
    let cp = s["p_wave_speed_m_per_s"].as_f64().unwrap();
    assert!((c / cp - 1.0).abs() < 0.02, "wave speed {c} vs {cp}");
    // Frames: a PVD listing every VTU, each a complete VTK file.
    let pvd = std::fs::read_to_string(one.join("frames.pvd")).unwrap();
    let files: Vec<&str> = pvd
        .split("file=\"")
        .skip(1)
        .map(|s| s.split('"').next().unwrap())
        .collect();
    assert_eq!(files.len(), 13);
    for f in files {
        let bytes = std::fs::read(one.join(f)).unwrap();
        assert!(
            bytes.starts_with(b"<?xml") || bytes.starts_with(b"<VTKFile"),
            "{f}"
        );
        assert!(bytes.ends_with(b"</VTKFile>\n"), "{f} is incomplete");
    }
    assert!(one.join("pairs.pvd").exists());
    let resolved = std::fs::read_to_string(one.join("scenario.resolved.toml")).unwrap();
    assert!(resolved.contains("time_step_factor = 0.15"));
    // The resolved scenario is itself a valid scenario.
    let r = mca(&[
        "check",
        one.join("scenario.resolved.toml").to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
}

#[test]
fn elastic_compression_example_reports_the_moduli() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("ec");
    mca_ok(&[
        "run",
        "examples/elastic-compression.toml",
        "--out",
        out.to_str().unwrap(),
    ]);
    let s = summary(&out);
    let e = s["youngs_modulus_pa"].as_f64().unwrap();
    let nu = s["poisson_ratio"].as_f64().unwrap();
    // A 12-element-wide fcc cylinder: with the surface correction of the
    // carved geometry (docs/model.md, "Free surfaces") its free surface no
    // longer softens it (it read 8% low before).
    assert!((e / 30e9 - 1.0).abs() < 0.03, "E = {e:e}");
    assert!((nu - 0.2).abs() < 0.02, "ν = {nu}");
}

#[test]
fn a_fracturing_cell_logs_its_cracks_at_the_tensile_strength() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("t");
    mca_ok(&[
        "run",
        "tests/scenarios/tension-cell.toml",
        "--out",
        out.to_str().unwrap(),
    ]);
    let cracks = std::fs::read_to_string(out.join("cracks.csv")).unwrap();
    let mut lines = cracks.lines();
    assert_eq!(
        lines.next().unwrap(),
        "time_s,step,pair,i,j,x_m,y_m,z_m,mode,sigma_eq_pa,mean_stress_pa"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let s = summary(&out);
    assert_eq!(rows.len() as f64, s["broken_pairs"].as_f64().unwrap());
    assert!(!rows.is_empty());
    for r in &rows {
        assert_eq!(r[8], "tensile");
        let seq: f64 = r[9].parse().unwrap();
        // σ_eq = ψ σ at the break, ψ = 10: 40 MPa within 1%.
        assert!((seq / 40e6 - 1.0).abs() < 0.01, "σ_eq {seq}");
        let mean: f64 = r[10].parse().unwrap();
        assert!((mean / (4e6 / 3.0) - 1.0).abs() < 0.02, "σ_mean {mean}");
    }
    assert_eq!(s["tensile_cracks"].as_f64(), Some(rows.len() as f64));
}

#[test]
fn calibrate_writes_a_material_block_and_a_line_per_point() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("cal");
    let o = mca_ok(&[
        "calibrate",
        "examples/concrete-data.toml",
        "--out",
        out.to_str().unwrap(),
    ]);
    let report = String::from_utf8_lossy(&o.stdout).into_owned();
    assert_eq!(
        report
            .lines()
            .filter(|l| l.starts_with("DIF point, tension at "))
            .count(),
        3,
        "{report}"
    );
    assert!(
        report.contains("cannot determine the relaxation time"),
        "{report}"
    );
    let png = std::fs::read(out.join("dif.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let block = std::fs::read_to_string(out.join("material.toml")).unwrap();
    // The block is a valid material section: it builds into a scenario.
    let scenario = format!(
        "{block}\n[specimen]\nshape = \"box\"\nsize = [\"6 mm\", \"6 mm\", \"6 mm\"]\nelement_size = \"1 mm\"\n\n[run]\nduration = \"1 us\"\ntime_step_factor = 0.02\n"
    );
    let f = tmp.path().join("s.toml");
    std::fs::write(&f, scenario).unwrap();
    let c = mca(&["check", f.to_str().unwrap()]);
    assert_eq!(c.status.code(), Some(0), "{}", stderr(&c));
    // A second calibration into the same place is refused without --force.
    let again = mca(&[
        "calibrate",
        "examples/concrete-data.toml",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(again.status.code(), Some(2));
}

#[test]
fn calibrate_builds_a_table_law_that_reproduces_every_point() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("cal");
    let o = mca_ok(&[
        "calibrate",
        "--time-law",
        "table",
        "examples/sandstone-dif.toml",
        "--out",
        out.to_str().unwrap(),
    ]);
    let report = String::from_utf8_lossy(&o.stdout).into_owned();
    // (a): every point, its homogeneous run within 2%, the constant time off.
    let rows: Vec<&str> = report
        .lines()
        .filter(|l| l.starts_with("  compression at "))
        .collect();
    assert_eq!(rows.len(), 6, "{report}");
    let percent = |row: &str, after: &str| -> f64 {
        let s = &row[row.find(after).unwrap() + after.len()..];
        let s = &s[s.find('(').unwrap() + 1..s.find("%)").unwrap()];
        s.parse().unwrap()
    };
    let mut constant_worst: f64 = 0.0;
    for r in &rows {
        assert!(percent(r, "table law").abs() <= 2.0, "{r}");
        constant_worst = constant_worst.max(percent(r, "constant time").abs());
    }
    assert!(
        constant_worst > 10.0,
        "the constant time fits too: {report}"
    );
    assert!(
        report.contains("(b) tension predicted from the compression law"),
        "{report}"
    );
    assert!(report.contains("(c) trapezoidal pulse"), "{report}");
    for f in ["dif.png", "pulse.png"] {
        let png = std::fs::read(out.join(f)).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{f}");
    }
    let csv = std::fs::read_to_string(out.join("pulse.csv")).unwrap();
    assert!(csv.starts_with("duration_s,threshold_table_law,threshold_constant_time\n"));
    // Thresholds fall as pulses lengthen and reach 1 for long ones.
    let table: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    assert!(table.windows(2).all(|w| w[1] <= w[0] + 1e-9), "{table:?}");
    assert!((table[table.len() - 1] - 1.0).abs() < 1e-3, "{table:?}");
    // The block builds into a scenario, with the law as a ratio/time table
    // whose ratios are the DIF points.
    let block = std::fs::read_to_string(out.join("material.toml")).unwrap();
    assert!(
        block.contains("[material.kinetics.incubation_law]\nratio = [1.040000, 1.150000, 1.220000, 1.300000, 1.400000, 1.520000]\n"),
        "{block}"
    );
    let scenario = format!(
        "{block}\n[specimen]\nshape = \"box\"\nsize = [\"6 mm\", \"6 mm\", \"6 mm\"]\nelement_size = \"1 mm\"\n\n[run]\nduration = \"1 us\"\n"
    );
    let f = tmp.path().join("s.toml");
    std::fs::write(&f, scenario).unwrap();
    let c = mca(&["check", f.to_str().unwrap()]);
    assert_eq!(c.status.code(), Some(0), "{}", stderr(&c));
    // One point is not a table.
    let bad = tmp.path().join("bad");
    let o = mca(&[
        "calibrate",
        "--time-law",
        "table",
        "tests/calibration/bad/one-point-for-a-table.toml",
        "--out",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        stderr(&o),
        "error: tests/calibration/bad/one-point-for-a-table.toml: the tension DIF points: has 1 point(s); a table law needs at least two\n"
    );
    assert!(!bad.exists());
}

#[test]
fn compare_plots_several_sweeps_and_refuses_what_is_not_one() {
    let tmp = tempfile::tempdir().unwrap();
    for (name, rows) in [
        ("a", "1,5e7,1,0.01\n10,6e7,1.2,0.01\n"),
        ("b", "1,5e7,1,0.01\n10,5.5e7,1.1,0.01\n"),
    ] {
        let d = tmp.path().join(name);
        std::fs::create_dir(&d).unwrap();
        std::fs::write(
            d.join("dif.csv"),
            format!("strain_rate_per_s,peak_stress_pa,dif,strain_at_peak\n{rows}"),
        )
        .unwrap();
    }
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let png = tmp.path().join("both.png");
    let args = |force: bool| {
        let mut v = vec![
            "compare".to_string(),
            a.display().to_string(),
            b.display().to_string(),
            "--out".into(),
            png.display().to_string(),
        ];
        if force {
            v.push("--force".into());
        }
        v
    };
    let run = |v: Vec<String>| mca(&v.iter().map(String::as_str).collect::<Vec<_>>());
    let o = run(args(false));
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(&std::fs::read(&png).unwrap()[..8], b"\x89PNG\r\n\x1a\n");
    let o = run(args(false));
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        stderr(&o),
        format!(
            "error: {} exists; pass --force to replace it, or choose another --out\n",
            png.display()
        )
    );
    assert_eq!(run(args(true)).status.code(), Some(0));
    let empty = tmp.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let o = mca(&[
        "compare",
        a.to_str().unwrap(),
        empty.to_str().unwrap(),
        "--out",
        tmp.path().join("x.png").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).starts_with(&format!(
            "error: {}: cannot be read (",
            empty.join("dif.csv").display()
        )),
        "{}",
        stderr(&o)
    );
    assert!(!tmp.path().join("x.png").exists());
}

#[test]
fn timings_account_for_the_loops_wall_time_by_stage() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("t");
    let o = mca_ok(&["run", RESUME, "--out", out.to_str().unwrap(), "--timings"]);
    let err = stderr(&o);
    let head = err
        .lines()
        .find(|l| l.starts_with("timings ("))
        .expect(&err);
    let wall: f64 = head[head.find(" in ").unwrap() + 4..head.rfind(" s):").unwrap()]
        .parse()
        .unwrap();
    let rows: Vec<(String, f64)> = err
        .lines()
        .skip_while(|l| !l.starts_with("timings ("))
        .skip(1)
        .map(|l| {
            let (name, rest) = l.trim().split_at(22);
            (
                name.trim().to_string(),
                rest.split_whitespace().next().unwrap().parse().unwrap(),
            )
        })
        .collect();
    let names: Vec<&str> = rows.iter().map(|r| r.0.as_str()).collect();
    assert_eq!(
        names,
        [
            "kick+drift",
            "contact search",
            "pair kinematics",
            "volumetric predictor",
            "normal predictor",
            "mean corrector",
            "normal corrector",
            "element gather",
            "plasticity",
            "fracture",
            "loading",
            "writing outputs",
            "rest (measurements)",
        ]
    );
    // The rows add up to the loop's wall time (printed to the millisecond),
    // and a fracturing run spends time on fracture.
    let total: f64 = rows.iter().map(|r| r.1).sum();
    assert!(
        (total - wall).abs() < 0.01 + 0.001 * wall,
        "{total} vs {wall}: {err}"
    );
    let time = |name: &str| rows.iter().find(|r| r.0 == name).unwrap().1;
    assert!(
        time("fracture") > 0.0 && time("pair kinematics") > 0.0,
        "{err}"
    );
    // The fracturing run searches for contacts, but not at every step.
    let steps: u64 = head["timings (".len()..head.find(" steps").unwrap()]
        .parse()
        .unwrap();
    let line = (err.lines())
        .find(|l| l.starts_with("contact searches: "))
        .expect(&err);
    let searches: u64 = line["contact searches: ".len()..line.find(" in ").unwrap()]
        .parse()
        .unwrap();
    assert_eq!(
        line,
        format!("contact searches: {searches} in {steps} steps (at the first step, then each time an element had moved more than half the skin)")
    );
    assert!(0 < searches && searches < steps / 2, "{line}");
}

#[test]
fn plane_strain_compression_example_recovers_e_and_nu() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("pc");
    mca_ok(&[
        "run",
        "examples/plane-compression.toml",
        "--out",
        out.to_str().unwrap(),
    ]);
    let s = summary(&out);
    let e = s["youngs_modulus_pa"].as_f64().unwrap();
    let nu = s["poisson_ratio"].as_f64().unwrap();
    assert!((e / 30e9 - 1.0).abs() < 0.03, "E = {e:e}");
    assert!((nu - 0.2).abs() < 0.01, "ν = {nu}");
    // The same compression in 3D agrees within 3% (plane strain corrected).
    let out3 = tmp.path().join("c3");
    mca_ok(&[
        "run",
        "tests/scenarios/compression-3d-sc.toml",
        "--out",
        out3.to_str().unwrap(),
    ]);
    let e3 = summary(&out3)["youngs_modulus_pa"].as_f64().unwrap();
    assert!((e / e3 - 1.0).abs() < 0.03, "2D E {e:e} vs 3D E {e3:e}");
    // The frames of a 2D run lie in the plane z = 0.
    let pvd = std::fs::read_to_string(out.join("frames.pvd")).unwrap();
    assert!(pvd.contains("elements_000000.vtu"));
}

#[test]
fn calibrate_refuses_bad_data() {
    for (name, want) in [
        ("no-points", "no-points.toml:1: dif: no data points: give at least one [[dif]] (strain rate, DIF) point"),
        ("dif-below-half", "dif-below-half.toml:12: dif[0].dif = 0.3: must be at least 0.5 (a dynamic strength over the quasi-static one)"),
        ("negative-rate", "negative-rate.toml:11: dif[0].strain_rate = \"-10 /s\": must be a positive strain rate"),
        ("missing-strength", "missing-strength.toml:1: material: missing key `tensile_strength`"),
    ] {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("c");
        let o = mca(&["calibrate", &format!("tests/calibration/bad/{name}.toml"), "--out", out.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{name}");
        assert_eq!(stderr(&o), format!("error: tests/calibration/bad/{want}\n"), "{name}");
        assert!(!out.exists(), "{name}: output left behind");
    }
}

#[test]
fn a_run_driven_unstable_stops_with_the_diagnostic_and_exit_1() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("u");
    // Refused without the override.
    let o = mca(&[
        "run",
        "tests/scenarios/unstable.toml",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let o = mca(&[
        "run",
        "tests/scenarios/unstable.toml",
        "--out",
        out.to_str().unwrap(),
        "--allow-unstable",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.starts_with("error: the run became unstable at step "),
        "{err}"
    );
    assert!(
        err.contains("element ") && err.contains("try a smaller run.time_step_factor"),
        "{err}"
    );
    // The outputs written so far stay, complete.
    let s = summary(&out);
    assert!(s["stop_reason"]
        .as_str()
        .unwrap()
        .contains("became unstable"));
    let h = std::fs::read_to_string(out.join("history.csv")).unwrap();
    assert!(h.ends_with('\n') && h.lines().count() > 2);
    // The last good checkpoint (every 4 steps) is kept and named, and it
    // is usable: resuming from it runs into the same instability.
    assert!(err.contains("the last good checkpoint is"), "{err}");
    let o = mca(&["resume", out.to_str().unwrap(), "--allow-unstable"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("the run became unstable at step 8"),
        "{}",
        stderr(&o)
    );
}

const RESUME: &str = "tests/scenarios/resume.toml";

/// Every output file of a run directory, by relative path, except the
/// summary (compared apart) and the checkpoint.
fn outputs(dir: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    let mut out = std::collections::BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().display().to_string();
                if rel != "summary.json" && rel != "checkpoint.mca" {
                    out.insert(rel, std::fs::read(&p).unwrap());
                }
            }
        }
    }
    out
}

/// summary.json without what depends on the wall clock or the threads.
fn summary_physics(dir: &Path) -> serde_json::Value {
    let mut s = summary(dir);
    for k in ["wall_time_s", "element_steps_per_s", "threads"] {
        s.as_object_mut().unwrap().remove(k);
    }
    s
}

#[test]
fn a_resumed_run_is_bit_identical_to_an_uninterrupted_one() {
    // Before any break, at the first break (step 157), during the
    // fracture with breaking pairs and new contacts, and twice in one run.
    resumes_bit_identically(RESUME, &[vec![1], vec![157], vec![450], vec![300, 640]]);
}

#[test]
fn a_resumed_run_with_a_table_law_is_bit_identical() {
    // The rings of a stress-dependent incubation time go into the checkpoint.
    resumes_bit_identically("tests/scenarios/resume-table-law.toml", &[vec![400]]);
}

/// Runs of `scenario` stopped at each list of steps and resumed give the
/// outputs of an uninterrupted run, bit for bit.
fn resumes_bit_identically(scenario: &str, stop_lists: &[Vec<u64>]) {
    let tmp = tempfile::tempdir().unwrap();
    let full = tmp.path().join("full");
    mca_ok(&["run", scenario, "--out", full.to_str().unwrap()]);
    let want = outputs(&full);
    assert!(want.contains_key("cracks.csv") && want.contains_key("frames/elements_000002.vtu"));
    for stops in stop_lists {
        let dir = tmp.path().join(format!("stop-{stops:?}"));
        let d = dir.to_str().unwrap();
        let first = stops[0].to_string();
        let o = mca(&["run", scenario, "--out", d, "--stop-at-step", &first]);
        assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
        assert!(
            stderr(&o).ends_with(&format!(
                "interrupted at step {first}; checkpoint written to {d}/checkpoint.mca; continue with: mca resume {d}\n"
            )),
            "{}",
            stderr(&o)
        );
        for again in &stops[1..] {
            let o = mca(&["resume", d, "--stop-at-step", &again.to_string()]);
            assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
        }
        mca_ok(&["resume", d]);
        let got = outputs(&dir);
        assert_eq!(
            got.keys().collect::<Vec<_>>(),
            want.keys().collect::<Vec<_>>(),
            "{stops:?}"
        );
        for (name, bytes) in &want {
            assert!(got[name] == *bytes, "{stops:?}: {name} differs");
        }
        assert_eq!(summary_physics(&dir), summary_physics(&full), "{stops:?}");
        assert!(
            !dir.join("checkpoint.mca").exists(),
            "a finished run keeps no checkpoint"
        );
        let o = mca(&["resume", d]);
        assert_eq!(o.status.code(), Some(2));
        assert_eq!(
            stderr(&o),
            format!(
                "error: {d}: no checkpoint there (the run finished: summary.json is written)\n"
            )
        );
    }
}

#[test]
fn a_damaged_or_foreign_checkpoint_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let d = dir.to_str().unwrap();
    let o = mca(&["run", RESUME, "--out", d, "--stop-at-step", "300"]);
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    let path = dir.join("checkpoint.mca");
    let good = std::fs::read(&path).unwrap();
    let cp = path.display();
    let cases: Vec<(Vec<u8>, String)> = vec![
        (
            {
                let mut b = good.clone();
                let k = b.len() / 2;
                b[k] ^= 0x10;
                b
            },
            format!("error: {cp}: the checkpoint is damaged (checksum mismatch); start the run again or restore the file\n"),
        ),
        (
            {
                let mut b = good.clone();
                b[16..20].copy_from_slice(&7u32.to_le_bytes());
                b
            },
            format!("error: {cp}: checkpoint format version 7; this mca reads version 2 only (resume it with the mca that wrote it, or start the run again)\n"),
        ),
        (
            good[..good.len() - 100].to_vec(),
            format!(
                "error: {cp}: the checkpoint is damaged ({} bytes of state where the header says {}); start the run again or restore the file\n",
                good.len() - 136,
                good.len() - 36
            ),
        ),
        (
            b"\x00\x01garbage".to_vec(),
            format!("error: {cp}: is not an mca checkpoint (it does not start with the checkpoint header)\n"),
        ),
    ];
    for (bytes, want) in cases {
        std::fs::write(&path, &bytes).unwrap();
        let o = mca(&["resume", d]);
        assert_eq!(o.status.code(), Some(2));
        assert_eq!(stderr(&o), want);
    }
    // The good one still resumes.
    std::fs::write(&path, &good).unwrap();
    mca_ok(&["resume", d]);
}

const SWEEP: &str = "tests/scenarios/tension-sweep.toml";

#[test]
fn sweep_refuses_an_empty_or_non_positive_rate_list() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sweep");
    let out = out.to_str().unwrap();
    for (rates, want) in [
        ("", "error: --rates \"\": must list at least one strain rate, e.g. --rates 1e-3,1,1000\n"),
        (" , ", "error: --rates \" , \": must list at least one strain rate, e.g. --rates 1e-3,1,1000\n"),
        ("1,-2", "error: --rates: \"-2\" is not positive: every rate must be a positive strain rate in 1/s\n"),
        ("0", "error: --rates: \"0\" is not positive: every rate must be a positive strain rate in 1/s\n"),
    ] {
        let o = mca(&["sweep", SWEEP, "--rates", rates, "--out", out]);
        assert_eq!(o.status.code(), Some(2), "--rates {rates:?}");
        assert_eq!(stderr(&o), want);
        assert!(!Path::new(out).exists());
    }
    let o = mca(&[
        "sweep",
        "examples/elastic-compression.toml",
        "--rates",
        "1",
        "--out",
        out,
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("has no [test] section"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn check_says_which_rates_are_scaled_and_which_are_too_fast_for_equilibrium() {
    let o = mca_ok(&["check", SWEEP, "--rates", "0.01,1000"]);
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    let scaled = text
        .lines()
        .find(|l| l.starts_with("rate 0.01 1/s: scaled, simulated at"))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(
        scaled.contains("more than the 100 that make it quasi-static"),
        "{scaled}"
    );
    assert!(
        text.lines().any(|l| l.starts_with("warning: at 1000 1/s the specimen fails after about")
            && l.ends_with("(fewer than 4): it cannot reach stress equilibrium, so its strength reflects its inertia")),
        "{text}"
    );
}

#[test]
fn sweep_writes_the_dif_curve_and_one_run_per_rate() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sweep");
    mca_ok(&[
        "sweep",
        SWEEP,
        "--out",
        out.to_str().unwrap(),
        "--jobs",
        "2",
    ]);
    let csv = std::fs::read_to_string(out.join("dif.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(
        lines[0],
        "strain_rate_per_s,peak_stress_pa,dif,strain_at_peak"
    );
    assert_eq!(lines.len(), 3);
    let row = |k: usize| -> Vec<f64> { lines[k].split(',').map(|v| v.parse().unwrap()).collect() };
    let (slow, fast) = (row(1), row(2));
    assert_eq!(slow[0], 0.01);
    assert_eq!(slow[2], 1.0);
    assert!(fast[2] > 1.5, "DIF at 100 1/s: {}", fast[2]);
    assert!((fast[1] / slow[1] - fast[2]).abs() < 1e-12);
    for png in ["dif.png", "stress_strain.png"] {
        let bytes = std::fs::read(out.join(png)).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{png}");
    }
    // The slow rate ran faster with scaled times, and says so.
    let s = summary(&out.join("rate_1e-2_per_s"));
    assert_eq!(s["strain_rate_per_s"], 0.01);
    let sim = s["simulated_strain_rate_per_s"].as_f64().unwrap();
    assert!(sim > 0.01);
    assert!((s["time_scale"].as_f64().unwrap() - 0.01 / sim).abs() < 1e-15);
    let f = summary(&out.join("rate_1e2_per_s"));
    assert_eq!(f["time_scale"], 1.0);
    assert!(out.join("rate_1e2_per_s/fragments.csv").exists());
    // A second sweep into the same folder needs --force.
    let o = mca(&[
        "sweep",
        SWEEP,
        "--out",
        out.to_str().unwrap(),
        "--rates",
        "100",
    ]);
    assert_eq!(o.status.code(), Some(2));
}

/// Start `mca run` of the sweep scenario into `dir` on one thread and return
/// once its history.csv holds `bytes` bytes.
fn spawn_run_under_way(dir: &Path, bytes: u64, stderr: std::process::Stdio) -> std::process::Child {
    let child = Command::new(env!("CARGO_BIN_EXE_mca"))
        .args([
            "run",
            SWEEP,
            "--out",
            dir.to_str().unwrap(),
            "--threads",
            "1",
        ])
        .current_dir(root())
        .stderr(stderr)
        .spawn()
        .unwrap();
    let history = dir.join("history.csv");
    let t0 = std::time::Instant::now();
    while std::fs::metadata(&history).map(|m| m.len()).unwrap_or(0) < bytes {
        assert!(t0.elapsed().as_secs() < 60, "the run did not start");
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    child
}

#[test]
fn sigint_writes_a_checkpoint_and_the_run_resumes_to_the_same_end() {
    let tmp = tempfile::tempdir().unwrap();
    let full = tmp.path().join("full");
    mca_ok(&[
        "run",
        SWEEP,
        "--out",
        full.to_str().unwrap(),
        "--threads",
        "1",
    ]);
    let dir = tmp.path().join("int");
    // Interrupt once the run is under way.
    let child = spawn_run_under_way(&dir, 4096, std::process::Stdio::piped());
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let o = child.wait_with_output().unwrap();
    if o.status.code() == Some(0) {
        // The run ended before the signal arrived: nothing to resume.
        return;
    }
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("continue with: mca resume"),
        "{}",
        stderr(&o)
    );
    assert!(dir.join("checkpoint.mca").exists());
    assert!(!dir.join("summary.json").exists());
    // Everything on disk is complete: the history ends with a full line.
    let h = std::fs::read_to_string(dir.join("history.csv")).unwrap();
    assert!(h.ends_with('\n'));
    mca_ok(&["resume", dir.to_str().unwrap(), "--threads", "1"]);
    let (want, got) = (outputs(&full), outputs(&dir));
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>()
    );
    for (name, bytes) in &want {
        assert!(got[name] == *bytes, "{name} differs");
    }
    assert_eq!(summary_physics(&dir), summary_physics(&full));
}

#[test]
fn a_run_too_large_for_the_machine_is_refused_before_it_allocates() {
    let Some(total) = mca_io::build::machine_memory() else {
        return;
    };
    // 2.7e7 elements at 2.5 KiB each: more than 80% of any machine below
    // 80 GiB.
    if total > 80.0 * 1024.0 * 1024.0 * 1024.0 {
        return;
    }
    let o = mca(&["check", "tests/scenarios/huge.toml"]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.starts_with("error: tests/scenarios/huge.toml:11: specimen.element_size = \"1 mm\": gives about 2.70e7 elements, which need about 64.4 GiB of memory; this machine has "),
        "{err}"
    );
    assert!(
        err.ends_with(
            "GiB; use a larger element size, or pass --allow-large-memory to try anyway\n"
        ),
        "{err}"
    );
    let o = mca(&["check", "examples/sandstone-sweep.toml"]);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        out.lines()
            .any(|l| l.starts_with("estimated memory: 0.01 GiB (this machine has ")),
        "{out}"
    );
}

#[test]
fn a_killed_run_leaves_only_whole_lines_and_complete_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("killed");
    let mut child = spawn_run_under_way(&dir, 8192, std::process::Stdio::null());
    child.kill().unwrap(); // SIGKILL: no chance to clean up
    child.wait().unwrap();
    for name in ["history.csv", "cracks.csv"] {
        let Ok(text) = std::fs::read_to_string(dir.join(name)) else {
            continue;
        };
        assert!(
            text.is_empty() || text.ends_with('\n'),
            "{name} ends mid-line"
        );
        let mut lines = text.lines();
        let n = lines.next().map(|h| h.split(',').count()).unwrap_or(0);
        assert!(
            lines.all(|l| l.split(',').count() == n),
            "{name}: a short line"
        );
    }
    // Frames and collections are written whole or not at all.
    for e in std::fs::read_dir(dir.join("frames")).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        assert!(name.ends_with(".vtu"), "a temporary file is left: {name}");
        let bytes = std::fs::read(&p).unwrap();
        assert!(bytes.ends_with(b"</VTKFile>\n"), "{name} is incomplete");
    }
}

const SHPB: &str = "tests/scenarios/shpb-small.toml";

#[test]
fn shpb_sweeps_take_striker_velocities_and_refuse_rates() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sweep");
    let refused = |scenario: &str, flag: &str, list: &str, want: &str| {
        let o = mca(&[
            "sweep",
            scenario,
            flag,
            list,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2), "{flag} {list}");
        assert_eq!(stderr(&o), format!("error: {want}\n"));
    };
    refused(SHPB, "--rates", "100", "--rates: a \"shpb\" test is loaded by its striker, not at a strain rate: give striker velocities with --velocities (m/s)");
    refused(SWEEP, "--velocities", "5", "--velocities: applies only to kind = \"shpb\"; this \"uniaxial-tension\" test is swept over strain rates (--rates)");
    refused(SHPB, "--velocities", "4,-1", "--velocities: \"-1\" is not positive: every striker velocity must be a positive speed in m/s");
    assert!(!out.exists());
    // The scenario's velocities, 4 and 8 m/s.
    let o = mca_ok(&["sweep", SHPB, "--out", out.to_str().unwrap(), "--jobs", "2"]);
    assert!(
        stderr(&o).contains("sweep of 2 striker velocities (2 distinct runs), 2 at a time"),
        "{}",
        stderr(&o)
    );
    let csv = std::fs::read_to_string(out.join("dif.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(
        lines[0],
        "striker_velocity_m_per_s,strain_rate_per_s,peak_stress_pa,dif,strain_at_peak,equilibrium_ratio"
    );
    assert_eq!(lines.len(), 3);
    let row = |k: usize| -> Vec<f64> { lines[k].split(',').map(|v| v.parse().unwrap()).collect() };
    let (slow, fast) = (row(1), row(2));
    assert_eq!((slow[0], fast[0]), (4.0, 8.0));
    assert_eq!(slow[3], 1.0, "the lowest velocity is the reference");
    // A faster striker loads faster; the rate is the measured one.
    assert!(fast[1] > 1.5 * slow[1], "{} vs {}", fast[1], slow[1]);
    let s = summary(&out.join("velocity_8e0_m_per_s"));
    assert_eq!(s["striker_velocity_m_per_s"], 8.0);
    assert!((s["strain_rate_per_s"].as_f64().unwrap() / fast[1] - 1.0).abs() < 1e-12);
    for f in ["bars.csv", "bars.png", "shpb.csv", "shpb.png"] {
        assert!(out.join("velocity_8e0_m_per_s").join(f).exists(), "{f}");
    }
    for png in ["dif.png", "stress_strain.png"] {
        let bytes = std::fs::read(out.join(png)).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{png}");
    }
    // mca check says what each velocity gives.
    let o = mca_ok(&["check", SHPB]);
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        text.lines()
            .any(|l| l.starts_with("striker velocity 8 m/s: incident stress 158.5 MPa")),
        "{text}"
    );
}

#[test]
fn a_resumed_shpb_run_is_bit_identical_to_an_uninterrupted_one() {
    let tmp = tempfile::tempdir().unwrap();
    let full = tmp.path().join("full");
    mca_ok(&["run", SHPB, "--out", full.to_str().unwrap()]);
    let want = outputs(&full);
    assert!(want.contains_key("bars.csv") && want.contains_key("shpb.csv"));
    for stops in [vec![1u64], vec![400, 800]] {
        let dir = tmp.path().join(format!("stop-{stops:?}"));
        let d = dir.to_str().unwrap();
        let o = mca(&[
            "run",
            SHPB,
            "--out",
            d,
            "--stop-at-step",
            &stops[0].to_string(),
        ]);
        assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
        for again in &stops[1..] {
            let o = mca(&["resume", d, "--stop-at-step", &again.to_string()]);
            assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
        }
        mca_ok(&["resume", d]);
        let got = outputs(&dir);
        assert_eq!(
            got.keys().collect::<Vec<_>>(),
            want.keys().collect::<Vec<_>>()
        );
        for (name, bytes) in &want {
            assert!(got[name] == *bytes, "{stops:?}: {name} differs");
        }
        assert_eq!(summary_physics(&dir), summary_physics(&full), "{stops:?}");
    }
}

/// Without `--threads` a run takes one thread per 1 024 elements, at least
/// one and at most the cores (more only slow a small run down), and `mca
/// check` estimates the cost on as many; `--threads` is taken as given.
#[test]
fn runs_take_a_thread_per_1024_elements_unless_told() {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let tmp = tempfile::tempdir().unwrap();
    for (extra, want) in [(&[][..], 1), (&["--threads", "2"][..], 2)] {
        let out = tmp.path().join(format!("t{want}"));
        let mut args = vec!["run", RESUME, "--out", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        mca_ok(&args);
        assert_eq!(summary(&out)["threads"], want, "{args:?}");
    }
    for (file, elements) in [(RESUME, 240), ("examples/elastic-compression.toml", 3672)] {
        let o = mca_ok(&["check", file]);
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(text.contains(&format!("elements: {elements}\n")), "{text}");
        let want = cores.min(elements / 1024).max(1);
        assert!(text.contains(&format!(" on {want} threads (")), "{text}");
    }
}

/// A sweep shares the cores among its runs at a time, and gives a run no
/// more threads than `mca run` would: one per 1 024 elements.
#[test]
fn a_sweep_of_a_small_specimen_runs_on_one_thread() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sweep");
    let o = mca_ok(&[
        "sweep",
        SWEEP,
        "--rates",
        "100",
        "--jobs",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert!(
        err.contains("(1 distinct runs), 1 at a time on 1 thread(s) each"),
        "{err}"
    );
    assert_eq!(summary(&out.join("rate_1e2_per_s"))["threads"], 1);
}

/// `mca check` of a sweep gives each distinct run's steps, to the estimated
/// failure strain and at most, and the sweep's element-steps as their
/// sums. The runs of `mca sweep` then take no more steps than that, and
/// reach the estimated failure strain at the step given: after the ramp
/// of the platen speed, and within it (a ramp of 20 us).
#[test]
fn check_gives_the_steps_of_each_run_of_a_sweep_and_the_runs_keep_to_them() {
    let tmp = tempfile::tempdir().unwrap();
    let ramped = tmp.path().join("ramped.toml");
    let text = std::fs::read_to_string(root().join(SWEEP)).unwrap();
    std::fs::write(
        &ramped,
        text.replace("[test]\n", "[test]\nramp = \"20 us\"\n"),
    )
    .unwrap();
    for (k, file) in [SWEEP, ramped.to_str().unwrap()].into_iter().enumerate() {
        let out = tmp.path().join(format!("sweep{k}"));
        check_and_sweep(file, &out);
    }
}

fn check_and_sweep(file: &str, out: &Path) {
    let o = mca_ok(&["check", file]);
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    let after = |prefix: &str, end: char| -> f64 {
        let at = text
            .find(prefix)
            .unwrap_or_else(|| panic!("{prefix:?} in\n{text}"));
        let rest = &text[at + prefix.len()..];
        rest[..rest.find(end).unwrap()].parse().unwrap()
    };
    let elements = after("elements: ", '\n');
    let strain = after("estimated failure strain ", ',');
    // (directory, steps to the estimated failure strain, at most).
    let mut runs = Vec::new();
    for (rate, dir) in [
        ("0.01 1/s", "rate_1e-2_per_s"),
        ("100 1/s", "rate_1e2_per_s"),
    ] {
        let line = (text.lines())
            .find(|l| l.starts_with(&format!("run at {rate}: ")))
            .unwrap_or_else(|| panic!("{rate} in\n{text}"));
        let words: Vec<&str> = line.split_whitespace().collect();
        assert_eq!(words[5..9], ["steps", "to", "the", "estimated"], "{line}");
        assert!(line.ends_with(" at most"), "{line}");
        let failure: u64 = words[4].parse().unwrap();
        let at_most: u64 = words[words.len() - 3].parse().unwrap();
        assert!(failure < at_most, "{line}");
        runs.push((dir, failure, at_most));
    }
    let sum = |f: fn(&(&str, u64, u64)) -> u64| elements * runs.iter().map(f).sum::<u64>() as f64;
    // As many at a time as cores, at most the two runs.
    let jobs = std::thread::available_parallelism().map_or(1, |n| n.get().min(2));
    let want = format!(
        "sweep: 2 rates (2 distinct runs), {jobs} at a time on 1 thread(s) each: {:.3e} element-steps to the estimated failure strains, {:.3e} at most; about ",
        sum(|r| r.1),
        sum(|r| r.2)
    );
    assert!(
        text.lines().any(|l| l.starts_with(&want)),
        "{want:?} in\n{text}"
    );

    mca_ok(&["sweep", file, "--out", out.to_str().unwrap()]);
    let mut reached = 0;
    for (dir, failure, at_most) in runs {
        let s = summary(&out.join(dir));
        let steps = s["n_steps"].as_u64().unwrap();
        assert!(steps <= at_most, "{dir}: {steps} steps, at most {at_most}");
        if steps <= failure {
            // It failed before the estimated failure strain.
            continue;
        }
        // The axial strain at the time of that step, between history rows.
        let t = failure as f64 * s["time_step_s"].as_f64().unwrap();
        let csv = std::fs::read_to_string(out.join(dir).join("history.csv")).unwrap();
        let rows: Vec<[f64; 2]> = (csv.lines().skip(1))
            .map(|l| {
                let v: Vec<f64> = l.split(',').take(3).map(|x| x.parse().unwrap()).collect();
                [v[0], v[2]]
            })
            .collect();
        let k = rows.iter().position(|r| r[0] >= t).unwrap();
        let ([t0, e0], [t1, e1]) = (rows[k - 1], rows[k]);
        let at = e0 + (e1 - e0) * (t - t0) / (t1 - t0);
        // 5.00e-4 as printed, and within one step of it.
        assert!(
            (at.abs() / strain - 1.0).abs() < 0.01,
            "{file} {dir}: strain {at:e} at step {failure}, estimated failure strain {strain:e}"
        );
        reached += 1;
    }
    // The fast run fails later than the quasi-static estimate (its DIF).
    assert!(reached >= 1, "{file}");
}

/// `mca check` of an SHPB test's striker velocities gives each run's
/// steps, those of a check of that velocity alone, and the sweep's
/// element-steps as their sum.
#[test]
fn check_gives_the_steps_of_each_run_of_an_shpb_sweep() {
    let stdout = |args: &[&str]| String::from_utf8_lossy(&mca_ok(args).stdout).into_owned();
    let number = |text: &str, prefix: &str, end: &str| -> f64 {
        let at = text
            .find(prefix)
            .unwrap_or_else(|| panic!("{prefix:?} in\n{text}"));
        let rest = &text[at + prefix.len()..];
        rest[..rest.find(end).unwrap()].parse().unwrap()
    };
    let text = stdout(&["check", SHPB]);
    let elements = number(&text, "elements: ", "\n");
    let mut sum = 0.0;
    for v in ["4", "8"] {
        let steps = number(&text, &format!("\nrun at {v} m/s: "), " steps\n");
        let alone = stdout(&["check", SHPB, "--velocities", v]);
        assert_eq!(number(&alone, "\nsteps: ", "\n"), steps, "{v} m/s");
        assert!(!alone.contains("\nsweep: "), "{alone}");
        sum += elements * steps;
    }
    let jobs = std::thread::available_parallelism().map_or(1, |n| n.get().min(2));
    let want = format!(
        "\nsweep: 2 striker velocities (2 distinct runs), {jobs} at a time on 1 thread(s) each: {sum:.3e} element-steps, about "
    );
    assert!(text.contains(&want), "{want:?} in\n{text}");
}
