//! The `mca` command: parse arguments, call the library, map errors to exit
//! codes (0 success, 2 bad input, 1 failed run).

use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use mca_io::build::{build_file, Built};
use mca_io::output::{write_summary, RunWriter, OUTPUT_NAMES};
use mca_io::units::{format_quantity, Dim};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Element-steps per second per thread of the elastic law on this project's
/// reference machine (BENCHMARKS.md); used for cost estimates only.
const THROUGHPUT_PER_THREAD: f64 = 1.3e6;

#[derive(Parser)]
#[command(
    name = "mca",
    version,
    about = "Movable cellular automata: dynamic deformation and fracture of brittle solids"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario and write its outputs.
    Run {
        /// Scenario file (TOML).
        scenario: PathBuf,
        /// Output directory [default: out/<scenario name>].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Worker threads [default: all cores].
        #[arg(long)]
        threads: Option<usize>,
        /// Replace the results of an earlier run in the output directory.
        #[arg(long)]
        force: bool,
        /// Run even with a time-step factor above the stability limit (the
        /// health check stops the run when it blows up).
        #[arg(long)]
        allow_unstable: bool,
    },
    /// Validate a scenario and print what a run of it would be.
    Check {
        /// Scenario file (TOML).
        scenario: PathBuf,
    },
    /// Estimate the kinetic times from standard test data (see the README
    /// for the data file) and write a material block for a scenario.
    Calibrate {
        /// Data file (TOML).
        data: PathBuf,
        /// Output directory [default: out/<data name>-calibration].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Replace the results of an earlier calibration there.
        #[arg(long)]
        force: bool,
    },
}

/// An error with its exit status.
struct Fail {
    code: u8,
    message: String,
}

fn bad_input(message: impl Into<String>) -> Fail {
    Fail {
        code: 2,
        message: message.into(),
    }
}

fn failed(message: impl Into<String>) -> Fail {
    Fail {
        code: 1,
        message: message.into(),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run {
            scenario,
            out,
            threads,
            force,
            allow_unstable,
        } => run(&scenario, out, threads, force, allow_unstable),
        Command::Check { scenario } => check(&scenario),
        Command::Calibrate { data, out, force } => calibrate(&data, out, force),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            for line in f.message.lines() {
                eprintln!("error: {line}");
            }
            ExitCode::from(f.code)
        }
    }
}

fn load(path: &Path) -> Result<Built, Fail> {
    build_file(path).map_err(|e| bad_input(e.to_string()))
}

fn threads_or_default(threads: Option<usize>) -> Result<usize, Fail> {
    match threads {
        Some(0) => Err(bad_input("--threads 0: must be at least 1")),
        Some(n) => Ok(n),
        None => Ok(std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)),
    }
}

fn default_out(scenario: &Path) -> PathBuf {
    let stem = scenario
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "run".into());
    PathBuf::from("out").join(stem)
}

/// Make `dir` ready for a run's outputs without overwriting what a user had.
fn prepare_dir(dir: &Path, force: bool) -> Result<(), Fail> {
    if dir.exists() {
        if !dir.is_dir() {
            return Err(bad_input(format!(
                "--out {}: exists and is not a directory",
                dir.display()
            )));
        }
        let non_empty = std::fs::read_dir(dir)
            .map(|mut r| r.next().is_some())
            .unwrap_or(false);
        if non_empty && !force {
            return Err(bad_input(format!(
                "output directory {} exists and is not empty; pass --force to replace the results of an earlier run there, or choose another --out",
                dir.display()
            )));
        }
        if force {
            for name in OUTPUT_NAMES {
                let p = dir.join(name);
                let r = if p.is_dir() {
                    std::fs::remove_dir_all(&p)
                } else if p.exists() {
                    std::fs::remove_file(&p)
                } else {
                    Ok(())
                };
                r.map_err(|e| failed(format!("cannot remove {}: {e}", p.display())))?;
            }
        }
    }
    std::fs::create_dir_all(dir)
        .map_err(|e| failed(format!("cannot create {}: {e}", dir.display())))
}

fn run(
    scenario: &Path,
    out: Option<PathBuf>,
    threads: Option<usize>,
    force: bool,
    allow_unstable: bool,
) -> Result<(), Fail> {
    let threads = threads_or_default(threads)?;
    let options = mca_io::build::Options {
        allow_unstable,
        ..Default::default()
    };
    let built =
        mca_io::build::build_file_with(scenario, options).map_err(|e| bad_input(e.to_string()))?;
    let dir = out.unwrap_or_else(|| default_out(scenario));
    prepare_dir(&dir, force)?;
    mca_io::atomic::write_atomic(
        &dir.join("scenario.resolved.toml"),
        built.resolved.as_bytes(),
    )
    .map_err(|e| failed(format!("cannot write the resolved scenario: {e}")))?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| failed(format!("cannot start {threads} threads: {e}")))?;
    let mut plan = built.plan;
    let fracture = plan.sim.materials.iter().any(|m| m.fracture.is_some());
    let n_steps = plan.n_steps;
    let mut writer = RunWriter::new(
        &dir,
        plan.pair_frames,
        plan.sim.cell.periodic.iter().any(|p| *p),
    )
    .map_err(|e| failed(format!("cannot write to {}: {e}", dir.display())))?;
    let bar = if std::io::stderr().is_terminal() {
        let b = ProgressBar::new(n_steps);
        b.set_style(
            ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} steps, eta {eta}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        let b2 = b.clone();
        writer.on_progress = Some(Box::new(move |s, _| b2.set_position(s)));
        Some(b)
    } else {
        None
    };
    let outcome = pool
        .install(|| plan.run(&mut writer))
        .and_then(|o| writer.finish(fracture).map(|_| o))
        .map_err(|e| failed(format!("writing outputs in {} failed: {e}", dir.display())))?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let sim = &plan.sim;
    let element_steps = outcome.steps as f64 * sim.elements.len() as f64;
    let mut summary = serde_json::json!({
        "scenario": scenario.display().to_string(),
        "n_elements": sim.elements.len(),
        "n_pairs": sim.pairs.len(),
        "n_steps": outcome.steps,
        "time_step_s": sim.dt,
        "simulated_time_s": sim.time,
        "wall_time_s": outcome.wall_time,
        "element_steps_per_s": element_steps / outcome.wall_time.max(1e-9),
        "threads": threads,
        "stop_reason": outcome.stop_reason,
        "p_wave_speed_m_per_s": built.p_wave_speed,
        "bar_wave_speed_m_per_s": built.material.bar_wave_speed(),
        "input_youngs_modulus_pa": built.material.youngs_modulus,
        "input_poisson_ratio": built.material.poisson_ratio,
    });
    for (k, v) in &outcome.measured {
        summary[k] = serde_json::json!(v);
    }
    write_summary(&dir, &summary).map_err(|e| failed(format!("cannot write summary.json: {e}")))?;
    if let Some(f) = &outcome.fault {
        return Err(failed(format!(
            "{f}; the outputs up to step {} are in {}",
            f.step,
            dir.display()
        )));
    }
    eprintln!(
        "done: {} steps of {} elements in {:.1} s ({:.2e} element-steps/s); results in {}",
        outcome.steps,
        sim.elements.len(),
        outcome.wall_time,
        element_steps / outcome.wall_time.max(1e-9),
        dir.display()
    );
    for (k, v) in &outcome.measured {
        eprintln!("  {k} = {v:.6e}");
    }
    Ok(())
}

fn calibrate(path: &Path, out: Option<PathBuf>, force: bool) -> Result<(), Fail> {
    use mca_lab::calibrate::Mode;
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path)
        .map_err(|e| bad_input(format!("{name}: cannot be read: {e}")))?;
    let data =
        mca_io::calibration_data::read(&text, &name).map_err(|e| bad_input(e.to_string()))?;
    let c = data.calibrate();
    let q = |v: f64| format_quantity(v, Dim::Time);
    let mut report = String::new();
    report.push_str(&format!("calibration of {name}\n"));
    report.push_str(&format!(
        "relaxation time t_rel = {}\n",
        q(c.relaxation_time)
    ));
    report.push_str(&format!(
        "incubation time t_inc = {}\n",
        q(c.incubation_time)
    ));
    report.push_str(&format!(
        "breaking time t_br = {} (element size / Rayleigh wave speed {})\n",
        q(c.breaking_time),
        format_quantity(data.material.rayleigh_wave_speed(), Dim::Velocity)
    ));
    let mode = |m: Mode| {
        if m == Mode::Tension {
            "tension"
        } else {
            "compression"
        }
    };
    for (p, fit) in data.dif.iter().zip(&c.dif_fit) {
        report.push_str(&format!(
            "DIF point, {} at {}: measured {:.3}, model {:.3} ({:+.1}%)\n",
            mode(p.mode),
            format_quantity(p.strain_rate, Dim::Rate),
            p.dif,
            fit,
            100.0 * (fit / p.dif - 1.0)
        ));
    }
    for (p, fit) in data.yields.iter().zip(&c.yield_fit) {
        report.push_str(&format!(
            "yield point, {} at {}: measured {}, model {} ({:+.1}%)\n",
            mode(p.mode),
            format_quantity(p.strain_rate, Dim::Rate),
            format_quantity(p.stress, Dim::Pressure),
            format_quantity(*fit, Dim::Pressure),
            100.0 * (fit / p.stress - 1.0)
        ));
    }
    for n in &c.notes {
        report.push_str(&format!("note: {n}\n"));
    }
    let m = &data.material;
    let block = format!(
        "# Material block from `mca calibrate {name}`: paste it into a scenario.\n\
         # The strengths are the quasi-static ones of the data; as element-scale\n\
         # inputs they may need adjusting so that a specimen reproduces them.\n\
         [material]\nname = \"{}\"\ndensity = {}\nyoungs_modulus = {}\npoisson_ratio = {}\n\n\
         [material.fracture]\ncompressive_strength = {}\ntensile_strength = {}\n\n\
         [material.kinetics]\nrelaxation_time = \"{}\"\nincubation_time = \"{}\"\nbreaking_time = \"{}\"\n",
        m.name,
        m.density,
        m.youngs_modulus,
        m.poisson_ratio,
        data.compressive_strength,
        data.tensile_strength,
        q(c.relaxation_time),
        q(c.incubation_time),
        q(c.breaking_time),
    );
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "data".into());
    let dir = out.unwrap_or_else(|| PathBuf::from("out").join(format!("{stem}-calibration")));
    if dir.join("material.toml").exists() && !force {
        return Err(bad_input(format!(
            "{} exists; pass --force to replace it, or choose another --out",
            dir.join("material.toml").display()
        )));
    }
    std::fs::create_dir_all(&dir)
        .map_err(|e| failed(format!("cannot create {}: {e}", dir.display())))?;
    mca_io::atomic::write_atomic(&dir.join("material.toml"), block.as_bytes())
        .and_then(|_| mca_io::atomic::write_atomic(&dir.join("report.txt"), report.as_bytes()))
        .map_err(|e| failed(format!("cannot write to {}: {e}", dir.display())))?;
    if !data.dif.is_empty() {
        use mca_io::plot::{log_x_plot, Series};
        let (lo, hi) = data.dif.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
            (a.min(p.strain_rate), b.max(p.strain_rate))
        });
        let (lo, hi) = (lo / 10.0, hi * 10.0);
        let mut series = Vec::new();
        for (mode, s, color) in [
            (Mode::Tension, data.tensile_strength, [200, 40, 40]),
            (Mode::Compression, data.compressive_strength, [40, 80, 200]),
        ] {
            let pts: Vec<(f64, f64)> = data
                .dif
                .iter()
                .filter(|p| p.mode == mode)
                .map(|p| (p.strain_rate, p.dif))
                .collect();
            if pts.is_empty() {
                continue;
            }
            let curve = (0..=200)
                .map(|k| {
                    let r = lo * (hi / lo).powf(k as f64 / 200.0);
                    (
                        r,
                        mca_lab::calibrate::model_dif(m.youngs_modulus, s, r, c.incubation_time),
                    )
                })
                .collect();
            series.push(Series {
                points: curve,
                color,
                markers: false,
                label: format!("model, {}", mode_name(mode)),
            });
            series.push(Series {
                points: pts,
                color,
                markers: true,
                label: format!("data, {}", mode_name(mode)),
            });
        }
        log_x_plot(&dir.join("dif.png"), &series, "strain rate [1/s]", "DIF")
            .map_err(|e| failed(format!("cannot write dif.png: {e}")))?;
    }
    print!("{report}");
    println!(
        "material block written to {}",
        dir.join("material.toml").display()
    );
    Ok(())
}

fn mode_name(m: mca_lab::calibrate::Mode) -> &'static str {
    match m {
        mca_lab::calibrate::Mode::Tension => "tension",
        mca_lab::calibrate::Mode::Compression => "compression",
    }
}

fn check(scenario: &Path) -> Result<(), Fail> {
    let built = load(scenario)?;
    let p = &built.plan;
    let sim = &p.sim;
    let n = sim.elements.len() as f64;
    let threads = threads_or_default(None)? as f64;
    let element_steps = n * p.n_steps as f64;
    let g = &built.geometry;
    println!("scenario: {}", scenario.display());
    println!("elements: {}", sim.elements.len());
    println!("pairs: {}", sim.pairs.len());
    println!(
        "time step: {} (factor {} of the stability limit {:.3})",
        format_quantity(sim.dt, Dim::Time),
        built.kappa.0,
        built.kappa.1
    );
    println!("steps: {}", p.n_steps);
    println!(
        "simulated time: {}",
        format_quantity(p.n_steps as f64 * sim.dt, Dim::Time)
    );
    println!(
        "P-wave speed: {}; one transit of {} takes {} ({:.0} steps)",
        format_quantity(built.p_wave_speed, Dim::Velocity),
        format_quantity(built.length, Dim::Length),
        format_quantity(built.length / built.p_wave_speed, Dim::Time),
        built.length / built.p_wave_speed / sim.dt
    );
    println!(
        "estimated cost: {:.3e} element-steps, about {} on {} threads",
        element_steps,
        format_quantity(element_steps / (THROUGHPUT_PER_THREAD * threads), Dim::Time),
        threads
    );
    println!(
        "packing: consistency F3 closure max {:.1e}, trace max {:.1e}, global max {:.1e}, deviatoric residual rms {:.3} max {:.3} (jitter {})",
        g.closure_max, g.trace_max, g.global_max, g.deviatoric_rms, g.deviatoric_max, g.jitter
    );
    if g.jitter > 0.0 && g.deviatoric_max > 2.0 * g.jitter {
        println!("warning: the deviatoric residual exceeds twice the jitter: the packing geometry is suspect");
    }
    for (k, grp) in sim.groups.iter().enumerate() {
        let driven = sim.drivers.iter().any(|d| d.group == k);
        println!(
            "group {}: {} elements{}",
            grp.name,
            grp.members.len(),
            if driven { ", driven" } else { "" }
        );
    }
    println!("ok");
    Ok(())
}
