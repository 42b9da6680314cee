//! The `mca` command: parse arguments, call the library, map errors to exit
//! codes (0 success, 2 bad input, 1 failed run).

use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use mca_io::output::OUTPUT_NAMES;
use mca_io::units::{format_quantity, Dim};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

mod table_law;

/// The element-steps `mca check` times of a scenario to measure its
/// throughput on this machine (about a second); at least 2 steps and at
/// most 50 follow a first one that sets up the step's workspace.
const PROBE_ELEMENT_STEPS: f64 = 2e6;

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
        /// Worker threads [default: one per 1 024 elements, at most all cores].
        #[arg(long)]
        threads: Option<usize>,
        /// Replace the results of an earlier run in the output directory.
        #[arg(long)]
        force: bool,
        /// Run even with a time-step factor above the stability limit (the
        /// health check stops the run when it blows up).
        #[arg(long)]
        allow_unstable: bool,
        /// Elements across the specimen's width (sets the element size;
        /// fewer run faster, more resolve the fracture better).
        #[arg(long)]
        resolution: Option<f64>,
        /// Write a checkpoint and stop at this step, as if interrupted (for
        /// tests of `mca resume`).
        #[arg(long, hide = true)]
        stop_at_step: Option<u64>,
        /// Run even if the memory estimate exceeds 80% of this machine's.
        #[arg(long)]
        allow_large_memory: bool,
        /// Print where the wall time went at the end: each stage of the
        /// step and the writing of outputs.
        #[arg(long)]
        timings: bool,
    },
    /// Continue an interrupted run from its checkpoint.
    Resume {
        /// The run's output directory (holding checkpoint.mca).
        dir: PathBuf,
        /// Worker threads [default: one per 1 024 elements, at most all cores].
        #[arg(long)]
        threads: Option<usize>,
        /// Checkpoint and stop again at this step (for tests).
        #[arg(long, hide = true)]
        stop_at_step: Option<u64>,
        /// As for `mca run`: accept the scenario's time-step factor above
        /// the stability limit.
        #[arg(long)]
        allow_unstable: bool,
        /// As for `mca run`: print where the wall time went.
        #[arg(long)]
        timings: bool,
    },
    /// Validate a scenario and print what a run of it would be.
    Check {
        /// Scenario file (TOML).
        scenario: PathBuf,
        /// Also say how these rates of a `[test]` would run, and what a
        /// sweep of them costs (comma-separated, 1/s) [default: the
        /// scenario's test.rates].
        #[arg(long)]
        rates: Option<String>,
        /// For an SHPB `[test]`: say what these striker velocities give
        /// (comma-separated, m/s) [default: the scenario's test.velocities].
        #[arg(long)]
        velocities: Option<String>,
        /// Elements across the specimen's width.
        #[arg(long)]
        resolution: Option<f64>,
    },
    /// Run a scenario's `[test]` at several strain rates and write the
    /// strength–rate (DIF) curve.
    Sweep {
        /// Scenario file (TOML) with a `[test]`.
        scenario: PathBuf,
        /// Strain rates, comma-separated, in 1/s [default: the scenario's
        /// test.rates].
        #[arg(long)]
        rates: Option<String>,
        /// For an SHPB `[test]`, striker velocities instead of rates,
        /// comma-separated, in m/s [default: the scenario's
        /// test.velocities].
        #[arg(long)]
        velocities: Option<String>,
        /// Output directory [default: out/<scenario name>].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Runs at once [default: one per core, at most one per rate].
        #[arg(long)]
        jobs: Option<usize>,
        /// Elements across the specimen's width.
        #[arg(long)]
        resolution: Option<f64>,
        /// Replace the results of an earlier sweep in the output directory.
        #[arg(long)]
        force: bool,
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
        /// `constant`: one time each; `table`: an incubation time that
        /// depends on stress, built to reproduce the DIF points.
        #[arg(long, value_enum, default_value = "constant")]
        time_law: TimeLawKind,
    },
    /// Plot the DIF curves of several sweeps on one plot.
    Compare {
        /// Output directories of `mca sweep`.
        #[arg(required = true)]
        sweeps: Vec<PathBuf>,
        /// The PNG to write.
        #[arg(long)]
        out: PathBuf,
        /// Replace the file if it exists.
        #[arg(long)]
        force: bool,
    },
}

/// The kind of time law `mca calibrate` builds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum TimeLawKind {
    /// One time per kinetic parameter.
    Constant,
    /// t_inc(σ_eq/σ_c) from the DIF points (and t_rel(σ_int/Y) from yield points).
    Table,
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

/// Set by SIGINT or SIGTERM: the run checkpoints and stops.
static STOP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Exit status of a run stopped by a signal after its checkpoint.
const INTERRUPTED: u8 = 130;

fn main() -> ExitCode {
    one_malloc_arena();
    let cli = Cli::parse();
    // Runs catch SIGINT and SIGTERM to checkpoint and stop (a second signal
    // while the checkpoint is written is ignored: the handler only sets the
    // flag); the short commands keep the default behaviour.
    if matches!(
        cli.command,
        Command::Run { .. } | Command::Resume { .. } | Command::Sweep { .. }
    ) {
        let _ = ctrlc::set_handler(|| STOP.store(true, std::sync::atomic::Ordering::SeqCst));
    }
    if let Command::Run { timings: true, .. } | Command::Resume { timings: true, .. } = &cli.command
    {
        TIMINGS.store(true, std::sync::atomic::Ordering::Relaxed);
    }
    let result = match cli.command {
        Command::Run {
            scenario,
            out,
            threads,
            force,
            allow_unstable,
            resolution,
            stop_at_step,
            allow_large_memory,
            timings: _,
        } => run(
            &scenario,
            out,
            threads,
            force,
            mca_io::build::Options {
                allow_unstable,
                resolution,
                allow_large_memory,
                ..Default::default()
            },
            stop_at_step,
        ),
        Command::Resume {
            dir,
            threads,
            stop_at_step,
            allow_unstable,
            timings: _,
        } => resume(&dir, threads, stop_at_step, allow_unstable),
        Command::Check {
            scenario,
            rates,
            velocities,
            resolution,
        } => check(&scenario, rates, velocities, resolution),
        Command::Sweep {
            scenario,
            rates,
            velocities,
            out,
            jobs,
            resolution,
            force,
        } => sweep(&scenario, rates, velocities, out, jobs, resolution, force),
        Command::Calibrate {
            data,
            out,
            force,
            time_law,
        } => calibrate(&data, out, force, time_law),
        Command::Compare { sweeps, out, force } => table_law::compare(&sweeps, &out, force),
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

/// The threads of a run of `elements` elements: `threads` if given, else
/// the cores, at most [`useful_threads`].
fn run_threads(threads: Option<usize>, elements: usize) -> Result<usize, Fail> {
    let n = threads_or_default(threads)?;
    Ok(match threads {
        Some(_) => n,
        None => n.min(useful_threads(elements)),
    })
}

/// The most threads a run of `elements` elements gains from: one per
/// [`mca_core::step::MIN_LEN`] elements, at least one. The step's loops
/// split no finer, and a thread more only slows a smaller run down
/// (BENCHMARKS.md, "Threads of a small run").
fn useful_threads(elements: usize) -> usize {
    (elements / mca_core::step::MIN_LEN).max(1)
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
    prepare_dir_for(dir, force, "run", |name| OUTPUT_NAMES.contains(&name))
}

/// Make `dir` ready for the outputs of a `what` ("run", "sweep"): refuse a
/// non-empty directory unless `force`, which removes only the entries
/// `owned` says the command writes.
fn prepare_dir_for(
    dir: &Path,
    force: bool,
    what: &str,
    owned: impl Fn(&str) -> bool,
) -> Result<(), Fail> {
    if dir.exists() {
        if !dir.is_dir() {
            return Err(bad_input(format!(
                "--out {}: exists and is not a directory",
                dir.display()
            )));
        }
        let entries: Vec<String> = std::fs::read_dir(dir)
            .map(|r| {
                r.flatten()
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .collect()
            })
            .unwrap_or_default();
        if !entries.is_empty() && !force {
            return Err(bad_input(format!(
                "output directory {} exists and is not empty; pass --force to replace the results of an earlier {what} there, or choose another --out",
                dir.display()
            )));
        }
        for name in entries.iter().filter(|n| owned(n)) {
            let p = dir.join(name);
            let r = if p.is_dir() {
                std::fs::remove_dir_all(&p)
            } else {
                std::fs::remove_file(&p)
            };
            r.map_err(|e| failed(format!("cannot remove {}: {e}", p.display())))?;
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
    options: mca_io::build::Options,
    stop_at_step: Option<u64>,
) -> Result<(), Fail> {
    threads_or_default(threads)?;
    check_resolution(options.resolution)?;
    let built =
        mca_io::build::build_file_with(scenario, options).map_err(|e| bad_input(e.to_string()))?;
    let threads = run_threads(threads, built.plan.sim.elements.len())?;
    let dir = out.unwrap_or_else(|| default_out(scenario));
    prepare_dir(&dir, force)?;
    if let Some(t) = &built.test {
        for n in &t.notes {
            eprintln!("note: {n}");
        }
    }
    execute_and_report(
        built,
        &scenario.display().to_string(),
        &dir,
        threads,
        None,
        stop_at_step,
    )
}

/// Run (or continue) a job with a progress bar, checkpoints and the
/// signal flag, and report how it ended.
fn execute_and_report(
    built: mca_io::build::Built,
    scenario: &str,
    dir: &Path,
    threads: usize,
    resume: Option<mca_io::job::Resume>,
    stop_at_step: Option<u64>,
) -> Result<(), Fail> {
    let n_steps = built.plan.n_steps;
    let control = mca_lab::Control {
        every_steps: built.checkpoint_every,
        every_seconds: Some(60.0 * built.checkpoint_minutes),
        stop: Some(&STOP),
        stop_at_step,
    };
    let bar = if std::io::stderr().is_terminal() {
        let b = ProgressBar::new(n_steps);
        b.set_style(
            ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} steps, eta {eta}{msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        // A test stopped by its post-peak drop ends well before its strain
        // limit, which the bar counts to.
        if let Some(t) = built.test.as_ref().filter(|t| stops_at_drop(t)) {
            b.set_message(format!(
                " (to the strain limit; the estimated failure strain is at step {}, and the run stops at the post-peak drop)",
                steps_to_failure(t, built.plan.sim.dt)
            ));
        }
        b.set_position(built.plan.sim.steps);
        Some(b)
    } else {
        None
    };
    let progress: Option<Box<dyn FnMut(u64, u64) + Send>> = bar.clone().map(|b| {
        let f: Box<dyn FnMut(u64, u64) + Send> = Box::new(move |s, _| b.set_position(s));
        f
    });
    let result =
        mca_io::job::execute_with(built, scenario, dir, threads, progress, resume, &control);
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let r = result.map_err(|e| match e {
        mca_io::job::JobError::Fault(m) if dir.join(mca_io::checkpoint::FILE).exists() => {
            failed(format!(
                "{m}; the last good checkpoint is {} (try a smaller run.time_step_factor)",
                dir.join(mca_io::checkpoint::FILE).display()
            ))
        }
        e => failed(e.to_string()),
    })?;
    if r.outcome.interrupted {
        eprintln!(
            "{}; checkpoint written to {}; continue with: mca resume {}",
            r.outcome.stop_reason,
            dir.join(mca_io::checkpoint::FILE).display(),
            dir.display()
        );
        return Err(Fail {
            code: INTERRUPTED,
            message: String::new(),
        });
    }
    let wall = r.outcome.wall_time.max(1e-9);
    let element_steps = r.outcome.steps as f64 * r.elements as f64;
    eprintln!(
        "done: {} steps of {} elements in {:.1} s ({:.2e} element-steps/s); {}; results in {}",
        r.outcome.steps,
        r.elements,
        r.outcome.wall_time,
        element_steps / wall,
        r.outcome.stop_reason,
        dir.display()
    );
    for (k, v) in &r.outcome.measured {
        eprintln!("  {k} = {v:.6e}");
    }
    if TIMINGS.load(std::sync::atomic::Ordering::Relaxed) {
        print_timings(&r.timings, r.elements);
    }
    Ok(())
}

/// Have every thread allocate from one malloc arena (glibc's malloc gives
/// each thread its own). The build of a specimen runs on rayon's workers
/// and the run on the threads of its own pool, so the memory the build
/// freed stayed in the workers' arenas beside the run's: a 10⁶-element
/// run's peak was 4.5% higher (BENCHMARKS.md, "Memory"). The step
/// allocates only a few small vectors, so its threads seldom wait on the
/// arena's lock. Before any thread starts.
fn one_malloc_arena() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets a parameter of malloc; no other thread
    // exists yet.
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, 1);
    }
}

/// Whether `--timings` was given.
static TIMINGS: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// The `--timings` table: seconds, share of the loop's wall time and cost
/// per element-step of each stage, of writing, and of the rest.
fn print_timings(t: &mca_io::job::Timings, elements: usize) {
    let wall = t.wall.max(1e-12);
    let per = (t.steps as f64 * elements as f64).max(1.0);
    eprintln!("step kernels: {}", mca_core::kernels::simd_level().name());
    if t.searches > 0 {
        eprintln!(
            "contact searches: {} in {} steps (at the first step, then each time an element had moved more than half the skin)",
            t.searches, t.steps
        );
    }
    eprintln!(
        "timings ({} steps of {elements} elements in {:.2} s):",
        t.steps, t.wall
    );
    let row = |name: &str, s: f64| {
        eprintln!(
            "  {name:<22} {s:>9.3} s {:>6.1}% {:>9.1} ns/element-step",
            100.0 * s / wall,
            1e9 * s / per
        )
    };
    let mut accounted = t.output;
    for (name, s) in &t.stages {
        row(name, *s);
        accounted += s;
    }
    row("writing outputs", t.output);
    row("rest (measurements)", (t.wall - accounted).max(0.0));
}

fn resume(
    dir: &Path,
    threads: Option<usize>,
    stop_at_step: Option<u64>,
    allow_unstable: bool,
) -> Result<(), Fail> {
    threads_or_default(threads)?;
    let path = dir.join(mca_io::checkpoint::FILE);
    if !path.exists() {
        let done = dir.join("summary.json").exists();
        return Err(bad_input(format!(
            "{}: no checkpoint there{}",
            dir.display(),
            if done {
                " (the run finished: summary.json is written)"
            } else {
                ""
            }
        )));
    }
    let c = mca_io::checkpoint::read(&path).map_err(|e| bad_input(e.to_string()))?;
    let resolved = dir.join("scenario.resolved.toml");
    let options = mca_io::build::Options {
        allow_unstable,
        ..Default::default()
    };
    let mut built =
        mca_io::build::build_file_with(&resolved, options).map_err(|e| bad_input(e.to_string()))?;
    if built.plan.sim.elements.len() != c.sim.elements.len() {
        return Err(bad_input(format!(
            "{}: holds {} elements but {} builds {}; they are not of the same run",
            path.display(),
            c.sim.elements.len(),
            resolved.display(),
            built.plan.sim.elements.len()
        )));
    }
    eprintln!(
        "resuming {} at step {} of {}",
        c.scenario, c.sim.steps, built.plan.n_steps
    );
    built.plan.sim = c.sim;
    let threads = run_threads(threads, built.plan.sim.elements.len())?;
    let resume = mca_io::job::Resume {
        progress: c.progress,
        writer: c.writer,
    };
    execute_and_report(built, &c.scenario, dir, threads, Some(resume), stop_at_step)
}

fn check_resolution(resolution: Option<f64>) -> Result<Option<f64>, Fail> {
    match resolution {
        Some(r) if !(r >= 2.0 && r.is_finite()) => Err(bad_input(format!(
            "--resolution {r}: must be at least 2 elements across the specimen"
        ))),
        r => Ok(r),
    }
}

/// Parse `--rates`: comma-separated positive strain rates in 1/s (a unit
/// such as "1/ms" may follow a number).
fn parse_rates(text: &str) -> Result<Vec<f64>, Fail> {
    parse_positive_list(
        text,
        ("rates", "strain rate", "1e-3,1,1000"),
        Dim::Rate,
        "rate must be a positive strain rate in 1/s",
    )
}

/// Parse `--velocities`: comma-separated positive striker velocities in
/// m/s (a unit such as "mm/ms" may follow a number).
fn parse_velocities(text: &str) -> Result<Vec<f64>, Fail> {
    parse_positive_list(
        text,
        ("velocities", "striker velocity", "5,10,20"),
        Dim::Velocity,
        "striker velocity must be a positive speed in m/s",
    )
}

/// A comma-separated list of positive quantities of `dim` given to
/// `--flag`: plain numbers in SI, or numbers with a unit. `names` is the
/// flag, what one entry is called and an example list; `rule` ends the
/// message for an entry that is not positive ("every {rule}").
fn parse_positive_list(
    text: &str,
    names: (&str, &str, &str),
    dim: Dim,
    rule: &str,
) -> Result<Vec<f64>, Fail> {
    let (flag, one, example) = names;
    let parts: Vec<&str> = text
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect();
    if parts.is_empty() {
        return Err(bad_input(format!(
            "--{flag} \"{text}\": must list at least one {one}, e.g. --{flag} {example}"
        )));
    }
    let mut out = Vec::new();
    for p in parts {
        let v = match p.parse::<f64>() {
            Ok(v) => v,
            Err(_) => mca_io::units::parse_quantity(p, dim)
                .map_err(|e| bad_input(format!("--{flag}: {e}")))?,
        };
        if !(v > 0.0 && v.is_finite()) {
            return Err(bad_input(format!(
                "--{flag}: \"{p}\" is not positive: every {rule}"
            )));
        }
        out.push(v);
    }
    Ok(out)
}

/// What a sweep varies: strain rates, or the striker velocities of an
/// SHPB test.
#[derive(Clone, Copy, PartialEq)]
enum Swept {
    Rates,
    Velocities,
}

impl Swept {
    fn dim(self) -> Dim {
        match self {
            Swept::Rates => Dim::Rate,
            Swept::Velocities => Dim::Velocity,
        }
    }

    fn dir_name(self, v: f64) -> String {
        match self {
            Swept::Rates => rate_dir_name(v),
            Swept::Velocities => format!("velocity_{v:e}_m_per_s"),
        }
    }

    /// What the runs are called in messages.
    fn what(self) -> &'static str {
        match self {
            Swept::Rates => "rate",
            Swept::Velocities => "striker velocity",
        }
    }

    /// What determines the run of value `v` besides the scenario: runs of
    /// equal keys are the same simulation.
    fn run_key(self, test: &mca_io::protocol::TestSetup, v: f64) -> String {
        match self {
            Swept::Rates => test.run_key(v),
            Swept::Velocities => format!("v{:x}", v.to_bits()),
        }
    }

    /// The build options of value `v`, the other options as `options`.
    fn options(self, v: f64, options: mca_io::build::Options) -> mca_io::build::Options {
        match self {
            Swept::Rates => mca_io::build::Options {
                strain_rate: Some(v),
                ..options
            },
            Swept::Velocities => mca_io::build::Options {
                striker_velocity: Some(v),
                ..options
            },
        }
    }

    /// [`Swept::what`], several of them.
    fn what_plural(self) -> &'static str {
        match self {
            Swept::Rates => "rates",
            Swept::Velocities => "striker velocities",
        }
    }
}

/// The message for a rate flag given to an SHPB test, or a velocity flag
/// to another.
fn refuse_flags(
    kind: mca_lab::protocol::TestKind,
    rates: bool,
    velocities: bool,
) -> Result<(), Fail> {
    let shpb = kind == mca_lab::protocol::TestKind::Shpb;
    if shpb && rates {
        return Err(bad_input(
            "--rates: a \"shpb\" test is loaded by its striker, not at a strain rate: give striker velocities with --velocities (m/s)",
        ));
    }
    if !shpb && velocities {
        return Err(bad_input(format!(
            "--velocities: applies only to kind = \"shpb\"; this \"{}\" test is swept over strain rates (--rates)",
            kind.name()
        )));
    }
    Ok(())
}

fn calibrate(
    path: &Path,
    out: Option<PathBuf>,
    force: bool,
    time_law: TimeLawKind,
) -> Result<(), Fail> {
    use mca_lab::calibrate::Mode;
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path)
        .map_err(|e| bad_input(format!("{name}: cannot be read: {e}")))?;
    let data =
        mca_io::calibration_data::read(&text, &name).map_err(|e| bad_input(e.to_string()))?;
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
    if time_law == TimeLawKind::Table {
        return table_law::calibrate_table(&name, &data, &dir);
    }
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
    std::fs::create_dir_all(&dir)
        .map_err(|e| failed(format!("cannot create {}: {e}", dir.display())))?;
    mca_io::atomic::write_atomic(&dir.join("material.toml"), block.as_bytes())
        .and_then(|_| mca_io::atomic::write_atomic(&dir.join("report.txt"), report.as_bytes()))
        .map_err(|e| failed(format!("cannot write to {}: {e}", dir.display())))?;
    if !data.dif.is_empty() {
        use mca_io::plot::{log_x_plot, Series};
        let (lo, hi) = rate_span(&data);
        let (lo, hi) = (lo / 10.0, hi * 10.0);
        let mut series = Vec::new();
        for (mode, s, color) in [
            (Mode::Tension, data.tensile_strength, [200, 40, 40]),
            (Mode::Compression, data.compressive_strength, [40, 80, 200]),
        ] {
            let pts = dif_points(&data, mode);
            if pts.is_empty() {
                continue;
            }
            let curve = log_rates(lo, hi)
                .map(|r| {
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

/// The lowest and highest strain rates of the data's DIF points [1/s].
pub(crate) fn rate_span(data: &mca_lab::calibrate::Data) -> (f64, f64) {
    data.dif.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
        (a.min(p.strain_rate), b.max(p.strain_rate))
    })
}

/// The data's DIF points of one mode, as (strain rate, DIF).
pub(crate) fn dif_points(
    data: &mca_lab::calibrate::Data,
    mode: mca_lab::calibrate::Mode,
) -> Vec<(f64, f64)> {
    data.dif
        .iter()
        .filter(|p| p.mode == mode)
        .map(|p| (p.strain_rate, p.dif))
        .collect()
}

/// 201 strain rates from `lo` to `hi`, evenly spaced on a log axis: the
/// model curves of the calibration plots.
pub(crate) fn log_rates(lo: f64, hi: f64) -> impl Iterator<Item = f64> {
    (0..=200).map(move |k| lo * (hi / lo).powf(k as f64 / 200.0))
}

pub(crate) fn mode_name(m: mca_lab::calibrate::Mode) -> &'static str {
    match m {
        mca_lab::calibrate::Mode::Tension => "tension",
        mca_lab::calibrate::Mode::Compression => "compression",
    }
}

fn check(
    scenario: &Path,
    rates: Option<String>,
    velocities: Option<String>,
    resolution: Option<f64>,
) -> Result<(), Fail> {
    let resolution = check_resolution(resolution)?;
    let rates = rates.map(|r| parse_rates(&r)).transpose()?;
    let velocities = velocities.map(|v| parse_velocities(&v)).transpose()?;
    let options = mca_io::build::Options {
        resolution,
        strain_rate: rates.as_ref().map(|r| r[0]),
        striker_velocity: velocities.as_ref().map(|v| v[0]),
        ..Default::default()
    };
    let (text, name) =
        mca_io::build::read_scenario(scenario).map_err(|e| bad_input(e.to_string()))?;
    // The runs of a sweep have one specimen: it is built once, and kept
    // for the check of each run if the check covers several rates or
    // velocities.
    let sweeps = (rates.as_ref().or(velocities.as_ref()))
        .map_or_else(|| mca_io::build::listed_values(&text), Vec::len)
        > 1;
    let specimens = mca_io::build::Specimens::default();
    let build = |options| {
        if sweeps {
            mca_io::build::build_with_specimens(&text, &name, options, &specimens)
        } else {
            mca_io::build::build_with(&text, &name, options)
        }
        .map_err(|e| bad_input(e.to_string()))
    };
    // The run builds the same specimen, pairs (and bars) first: this
    // build's time is its set-up's.
    let clock = std::time::Instant::now();
    let built = build(options)?;
    let setup = clock.elapsed().as_secs_f64();
    if let Some(t) = &built.test {
        refuse_flags(t.params.kind, rates.is_some(), velocities.is_some())?;
    }
    // The rates or velocities of a sweep, when the check covers several.
    let mut swept = None;
    let p = &built.plan;
    let sim = &p.sim;
    let n = sim.elements.len() as f64;
    let threads = run_threads(None, sim.elements.len())? as f64;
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
    // Stress-dependent time laws, as the run uses them (built from a DIF
    // table, scaled for a slow rate).
    if let Some(kn) = &built.material.kinetics {
        for (law, time, ratio) in [
            (&kn.incubation_time, "t_inc", "σ_eq/σ_c"),
            (&kn.relaxation_time, "t_rel", "σ_int/Y"),
        ] {
            if let mca_core::kinetics::TimeLaw::Table { ratio: r, time: t } = law {
                let knots: Vec<String> = r
                    .iter()
                    .zip(t)
                    .map(|(x, v)| format!("{x:.4}: {}", format_quantity(*v, Dim::Time)))
                    .collect();
                println!("{time}({ratio}): {}", knots.join(", "));
            }
        }
    }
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
    let gib = mca_io::build::GIB;
    println!(
        "estimated memory: {:.2} GiB{}",
        mca_io::build::memory_estimate(n, mca_io::build::rings(built.material.kinetics.as_ref()))
            / gib,
        mca_io::build::machine_memory()
            .map(|m| format!(" (this machine has {:.1} GiB)", m / gib))
            .unwrap_or_default()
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
    if let Some(t) = built.test.as_ref().filter(|t| t.shpb.is_some()) {
        let list = check_shpb(t, velocities);
        swept = Some((Swept::Velocities, list)).filter(|(_, l)| l.len() > 1);
    } else if let Some(t) = &built.test {
        let pr = &t.params;
        println!(
            "test: {} ({} platens), estimated failure strain {:.2e}, one wave transit {}",
            pr.kind.name(),
            if pr.bonded { "bonded" } else { "free-slip" },
            t.strain_estimate,
            format_quantity(t.transit_time, Dim::Time)
        );
        println!(
            "quasi-static rate: {} (loading spans {:.0} wave transits); slower rates {}",
            format_quantity(
                mca_lab::protocol::quasi_static_rate(
                    t.strain_estimate,
                    t.transit_time,
                    pr.min_transits
                ),
                Dim::Rate
            ),
            pr.min_transits,
            if pr.time_scaling {
                "run at it with scaled kinetic times"
            } else {
                "run directly (time_scaling = false)"
            }
        );
        println!(
            "ramp {}, stop at {:.0}% post-peak drop or strain {:.3e}",
            format_quantity(t.ramp, Dim::Time),
            100.0 * pr.stop_drop,
            t.max_strain
        );
        let list = rates.clone().unwrap_or_else(|| {
            if pr.rates.is_empty() {
                vec![t.rate.requested]
            } else {
                pr.rates.clone()
            }
        });
        for &r in &list {
            for line in t.describe_rate(r) {
                println!("{line}");
            }
        }
        swept = Some((Swept::Rates, list)).filter(|(_, l)| l.len() > 1);
        for n in &t.notes {
            if !n.contains("too slow to simulate") && !n.starts_with("warning") {
                println!("note: {n}");
            }
        }
    }
    // A standard test stops at the post-peak drop, if it has one, or at
    // its strain limit: the steps to the estimated failure strain as well.
    let to_failure = (built.test.as_ref())
        .filter(|t| stops_at_drop(t))
        .map(|t| (steps_to_failure(t, sim.dt), t.params.stop_drop));
    let size = RunSize::of(&built, &specimens);
    let test = built.test;
    // The cost: a few steps of this very scenario, timed on this machine.
    // On a pool of the run's threads, as `mca run` steps.
    let mut probe = built.plan.sim;
    let inelastic =
        (probe.materials.iter()).any(|m| m.plasticity.is_some() || m.fracture.is_some());
    let (rate, steps) = throughput(&mut probe, threads as usize)?;
    let time = |element_steps: f64| wall_time(element_steps / rate);
    let measured = format!(
        "on {threads} threads ({rate:.2e} element-steps/s, measured over {steps} steps of this scenario)"
    );
    match to_failure {
        Some((failure, drop)) => println!(
            "estimated cost: {:.3e} element-steps to the estimated failure strain, {:.3e} to the strain limit; about {} to {} {measured}; the run stops at the {:.0}% post-peak drop or at the strain limit, whichever comes first",
            n * failure as f64,
            element_steps,
            time(n * failure as f64),
            time(element_steps),
            100.0 * drop
        ),
        None => println!(
            "estimated cost: {element_steps:.3e} element-steps, about {} {measured}",
            time(element_steps)
        ),
    }
    if inelastic {
        // The probe steps the specimen before anything yields or cracks.
        println!(
            "  once it yields or cracks a step costs up to {INELASTIC_COST:.0}× more (BENCHMARKS.md: the inelastic cases against the elastic one): up to about {}",
            time(INELASTIC_COST * element_steps)
        );
    }
    println!(
        "set-up: about {} (this check's build of the same specimen and pairs)",
        wall_time(setup)
    );
    if let (Some((swept, list)), Some(test)) = (swept, &test) {
        let runs = |v: f64| build(swept.options(v, options));
        check_sweep(
            (swept, &list),
            test,
            &runs,
            &size,
            &mut probe,
            (threads as usize, rate),
        )?;
    }
    println!("ok");
    Ok(())
}

/// How many times the probe's step time a step costs at most once the
/// specimen yields or cracks: the plasticity-and-fracture, kinetic and
/// fragmenting cases of BENCHMARKS.md step at 0.5–0.7 of the elastic
/// case's rate in full steps (sessions 21–22; the elastic case's lean
/// steps since are faster, but an inelastic probe takes full ones).
const INELASTIC_COST: f64 = 2.0;

/// A wall time of `seconds` for humans: in s (or ms) up to two minutes,
/// then in minutes up to two hours, then in hours.
fn wall_time(seconds: f64) -> String {
    if seconds < 120.0 {
        format_quantity(seconds, Dim::Time)
    } else if seconds < 7200.0 {
        format!("{:.0} min", seconds / 60.0)
    } else {
        format!("{:.1} h", seconds / 3600.0)
    }
}

/// Whether a test's run stops at its post-peak drop: an SHPB run lasts its
/// set time, and a stop_drop of 0 runs to the strain limit.
fn stops_at_drop(t: &mca_io::protocol::TestSetup) -> bool {
    t.shpb.is_none() && t.params.stop_drop > 0.0
}

/// The steps of a test run to its estimated failure strain, with time step
/// `dt`.
fn steps_to_failure(t: &mca_io::protocol::TestSetup, dt: f64) -> u64 {
    (t.time_to_strain(t.strain_estimate) / dt).ceil() as u64
}

/// The element-steps per second of `sim` on a pool of `threads` threads,
/// over a few steps after one, and those steps.
fn throughput(sim: &mut mca_core::sim::Simulation, threads: usize) -> Result<(f64, usize), Fail> {
    let n = sim.elements.len() as f64;
    let steps = (PROBE_ELEMENT_STEPS / n).clamp(2.0, 50.0) as usize;
    let pool = mca_io::job::thread_pool(threads).map_err(|message| Fail { code: 1, message })?;
    sim.timed_steps(&pool, 1);
    let elapsed = sim.timed_steps(&pool, steps);
    Ok(((steps as f64 * n) / elapsed.max(1e-9), steps))
}

/// What `mca check` says of a sweep of `values` (rates or velocities): the
/// steps of each distinct run (built by `runs`), and the element-steps and
/// wall time of all of them as `mca sweep` would run them, with the
/// throughput of `probe` on a run's threads (`measured` is the rate
/// already measured, on its threads).
fn check_sweep(
    (swept, rates): (Swept, &[f64]),
    test: &mca_io::protocol::TestSetup,
    runs: &dyn Fn(f64) -> Result<mca_io::build::Built, Fail>,
    size: &RunSize,
    probe: &mut mca_core::sim::Simulation,
    measured: (usize, f64),
) -> Result<(), Fail> {
    let keys: Vec<String> = rates.iter().map(|r| swept.run_key(test, *r)).collect();
    let same_as = same_runs(&keys);
    let stops = stops_at_drop(test);
    // (element-steps to the estimated failure strain, at most) of each run.
    let mut cost = Vec::new();
    for (k, &rate) in rates.iter().enumerate() {
        if same_as[k].is_some() {
            continue;
        }
        let b = runs(rate)?;
        let t = b.test.as_ref().expect("a test scenario builds a test");
        let at_most = b.plan.n_steps;
        let failure = if stops {
            steps_to_failure(t, b.plan.sim.dt)
        } else {
            at_most
        };
        let copies: Vec<String> = (0..rates.len())
            .filter(|&c| same_as[c] == Some(k))
            .map(|c| format_quantity(rates[c], swept.dim()))
            .collect();
        let steps = match swept {
            _ if stops => {
                format!("{failure} steps to the estimated failure strain, {at_most} at most")
            }
            Swept::Rates => format!("{at_most} steps (stop_drop = 0: to the strain limit)"),
            Swept::Velocities => format!("{at_most} steps"),
        };
        println!(
            "run at {}{}: {steps}",
            format_quantity(rate, swept.dim()),
            if copies.is_empty() {
                String::new()
            } else {
                format!(" (and {})", copies.join(", "))
            }
        );
        let n = b.plan.sim.elements.len() as f64;
        cost.push((n * failure as f64, n * at_most as f64));
    }
    let layout = sweep_layout(None, cost.len(), size)?;
    if let Some(note) = &layout.note {
        println!("{note}");
    }
    let rate = if layout.threads == measured.0 {
        measured.1
    } else {
        throughput(probe, layout.threads)?.0
    };
    let wall = |part: fn(&(f64, f64)) -> f64| {
        let durations: Vec<f64> = cost.iter().map(|c| part(c) / rate).collect();
        wall_time(sweep_wall_time(&durations, layout.jobs))
    };
    let (failure, at_most) = (
        cost.iter().map(|c| c.0).sum::<f64>(),
        cost.iter().map(|c| c.1).sum::<f64>(),
    );
    let total = if stops {
        format!(
            "{failure:.3e} element-steps to the estimated failure strains, {at_most:.3e} at most; about {} to {}",
            wall(|c| c.0),
            wall(|c| c.1)
        )
    } else {
        format!("{at_most:.3e} element-steps, about {}", wall(|c| c.1))
    };
    println!(
        "sweep: {} {} ({} distinct runs), {} at a time on {} thread(s) each: {total} ({rate:.2e} element-steps/s a run)",
        rates.len(),
        swept.what_plural(),
        cost.len(),
        layout.jobs,
        layout.threads,
    );
    Ok(())
}

/// What `mca check` says of an SHPB test: the bars, the pulse, the
/// specimen between them, the coupling and the run's window.
/// What `mca check` says of an SHPB test, and the striker velocities it
/// said it of.
fn check_shpb(t: &mca_io::protocol::TestSetup, velocities: Option<Vec<f64>>) -> Vec<f64> {
    let Some(r) = &t.shpb else {
        return Vec::new();
    };
    let s = &r.setup.shpb;
    let q = format_quantity;
    for (name, b) in [("incident", &s.incident), ("transmitted", &s.transmitted)] {
        println!(
            "{name} bar: E {}, density {}, diameter {}, length {}, gauge {} from the specimen; wave speed {}, impedance {:.4e} kg/s",
            q(b.youngs_modulus, Dim::Pressure),
            q(b.density, Dim::Density),
            q(b.diameter, Dim::Length),
            q(b.length, Dim::Length),
            q(b.gauge, Dim::Length),
            q(b.wave_speed(), Dim::Velocity),
            b.impedance()
        );
    }
    let b1 = &s.incident;
    let what = match &s.pulse.shape {
        mca_lab::shpb::PulseShape::Striker(st) => format!(
            "striker {} long at {}",
            q(st.length, Dim::Length),
            q(st.velocity, Dim::Velocity)
        ),
        mca_lab::shpb::PulseShape::Trapezoid { .. } => "trapezoid".into(),
        mca_lab::shpb::PulseShape::HalfSine { .. } => "half-sine".into(),
        mca_lab::shpb::PulseShape::Table { time, .. } => format!("table of {} points", time.len()),
    };
    println!(
        "pulse: {what}: incident stress {}, {} long, pulse shaper {}",
        q(s.pulse.peak(b1), Dim::Pressure),
        q(s.pulse.duration(b1), Dim::Time),
        q(s.pulse.shaper, Dim::Time)
    );
    println!(
        "specimen between the bars: {} long (between the driven layers), area {:.4e} m2, P-wave transit {}; P-wave impedance over the bars' {:.3}",
        q(s.specimen_length, Dim::Length),
        s.specimen_area,
        q(r.setup.transit_time, Dim::Time),
        r.specimen_impedance / b1.impedance()
    );
    println!(
        "run: {} after the incident front reaches the specimen (the bars' echoes arrive after {}); coupling k Δt / Z = {:.3} (incident), {:.3} (transmitted), stable below 2",
        q(r.duration, Dim::Time),
        q(s.window(), Dim::Time),
        r.coupling[0],
        r.coupling[1]
    );
    let list = velocities.unwrap_or_else(|| {
        t.params
            .shpb
            .as_ref()
            .map(|p| p.velocities.clone())
            .unwrap_or_default()
    });
    for &v in &list {
        for line in t.describe_velocity(v) {
            println!("{line}");
        }
    }
    for n in &t.notes {
        println!("note: {n}");
    }
    list
}

/// One rate of a sweep, once run.
struct RateRun {
    requested: f64,
    dir: PathBuf,
    result: Result<mca_io::job::JobResult, String>,
}

fn rate_dir_name(rate: f64) -> String {
    format!("rate_{rate:e}_per_s")
}

fn sweep(
    scenario: &Path,
    rates: Option<String>,
    velocities: Option<String>,
    out: Option<PathBuf>,
    jobs: Option<usize>,
    resolution: Option<f64>,
    force: bool,
) -> Result<(), Fail> {
    let resolution = check_resolution(resolution)?;
    let rates = rates.map(|r| parse_rates(&r)).transpose()?;
    let velocities = velocities.map(|v| parse_velocities(&v)).transpose()?;
    let name = scenario.display().to_string();
    let text = std::fs::read_to_string(scenario)
        .map_err(|e| bad_input(format!("{name}: cannot be read: {e}")))?;
    // The mode is the test's: rates, or the striker velocities of an SHPB.
    // Every run has the same specimen: it is built once.
    let specimens = mca_io::build::Specimens::default();
    let build = |value: Option<f64>, swept: Swept| {
        let options = mca_io::build::Options {
            resolution,
            ..Default::default()
        };
        let options = value.map_or(options, |v| swept.options(v, options));
        mca_io::build::build_with_specimens(&text, &name, options, &specimens)
            .map_err(|e| bad_input(e.to_string()))
    };
    // Validate once, at the first rate asked for.
    let first = build(rates.as_ref().map(|r| r[0]), Swept::Rates)?;
    let Some(test) = first.test.clone() else {
        return Err(bad_input(format!(
            "{name}: has no [test] section; `mca sweep` runs a standard test at several rates (see docs/guide.md)"
        )));
    };
    refuse_flags(test.params.kind, rates.is_some(), velocities.is_some())?;
    if let Some(sh) = &test.params.shpb {
        let mut v = match velocities {
            Some(v) => v,
            None if !sh.velocities.is_empty() => sh.velocities.clone(),
            None => {
                return Err(bad_input(format!(
                    "--velocities is needed: the [test] of {name} has no `velocities` list"
                )))
            }
        };
        v.sort_by(f64::total_cmp);
        v.dedup();
        // Validate at the first velocity too (a prescribed pulse refuses
        // velocities here).
        build(Some(v[0]), Swept::Velocities)?;
        let size = RunSize::of(&first, &specimens);
        drop(first);
        return sweep_runs(
            scenario,
            &name,
            v,
            out,
            jobs,
            force,
            &test,
            (Swept::Velocities, size),
            &|v| build(v, Swept::Velocities),
        );
    }
    let mut rates = match rates {
        Some(r) => r,
        None if !test.params.rates.is_empty() => test.params.rates.clone(),
        None => {
            return Err(bad_input(format!(
                "--rates is needed: the [test] of {name} has no `rates` list"
            )))
        }
    };
    rates.sort_by(f64::total_cmp);
    rates.dedup();
    let reference = test.params.reference_rate.unwrap_or(rates[0]);
    if !rates.iter().any(|r| (r / reference - 1.0).abs() < 1e-9) {
        eprintln!(
            "note: the reference rate {} of the DIF is not among the rates; it is run too",
            format_quantity(reference, Dim::Rate)
        );
        rates.push(reference);
        rates.sort_by(f64::total_cmp);
    }
    let size = RunSize::of(&first, &specimens);
    drop(first);
    sweep_runs(
        scenario,
        &name,
        rates,
        out,
        jobs,
        force,
        &test,
        (Swept::Rates, size),
        &|v| build(v, Swept::Rates),
    )
}

/// The size of a sweep's runs.
#[derive(Clone, Copy, Debug)]
struct RunSize {
    /// The specimen's elements.
    elements: usize,
    /// The memory a run may take ([`mca_io::build::memory_estimate`]) [bytes].
    memory: f64,
    /// The memory of the specimen the sweep keeps for its builds [bytes].
    kept: f64,
}

impl RunSize {
    fn of(built: &mca_io::build::Built, specimens: &mca_io::build::Specimens) -> RunSize {
        let elements = built.plan.sim.elements.len();
        let rings = mca_io::build::rings(built.material.kinetics.as_ref());
        RunSize {
            elements,
            memory: mca_io::build::memory_estimate(elements as f64, rings),
            kept: specimens.bytes(),
        }
    }

    /// How many of `jobs` runs at a time fit, beside the kept specimen, in
    /// the share of `machine` bytes a single run may take
    /// ([`mca_io::build::MEMORY_SHARE`], as the build's check): at least
    /// one (the build refuses a run that does not fit alone).
    fn runs_that_fit(&self, jobs: usize, machine: f64) -> usize {
        let room = mca_io::build::MEMORY_SHARE * machine - self.kept;
        jobs.min((room / self.memory).floor().max(1.0) as usize)
    }
}

/// How a sweep runs its distinct runs.
struct Layout {
    /// Runs at a time.
    jobs: usize,
    /// Threads of each run.
    threads: usize,
    /// Why fewer runs go at a time than asked, if they do.
    note: Option<String>,
}

/// The layout of a sweep of `runs` distinct runs of `size`: `jobs` at a
/// time (one per core unless told), no more than there are runs, and no
/// more than fit in memory; the cores shared among them, and no more
/// threads to a run than it gains from.
fn sweep_layout(jobs: Option<usize>, runs: usize, size: &RunSize) -> Result<Layout, Fail> {
    let cores = threads_or_default(None)?;
    let asked = match jobs {
        Some(0) => return Err(bad_input("--jobs 0: must be at least 1")),
        Some(j) => j,
        None => cores,
    }
    .min(runs);
    let machine = mca_io::build::machine_memory();
    let jobs = machine.map_or(asked, |m| size.runs_that_fit(asked, m));
    let note = machine.filter(|_| jobs < asked).map(|machine| {
        format!(
            "note: {asked} runs at a time would need about {:.1} GiB of this machine's {:.1} GiB; {jobs} at a time",
            (asked as f64 * size.memory + size.kept) / mca_io::build::GIB,
            machine / mca_io::build::GIB
        )
    });
    Ok(Layout {
        jobs,
        threads: (cores / jobs).clamp(1, useful_threads(size.elements)),
        note,
    })
}

/// For each of a sweep's values, the first earlier one whose run it copies
/// (the same key), if any.
fn same_runs(keys: &[String]) -> Vec<Option<usize>> {
    (0..keys.len())
        .map(|k| (0..k).find(|&j| keys[j] == keys[k]))
        .collect()
}

/// The wall time of runs that take `durations`, started in that order,
/// each as soon as one of `jobs` slots comes free (as a sweep starts its
/// runs).
fn sweep_wall_time(durations: &[f64], jobs: usize) -> f64 {
    let mut free = vec![0.0f64; jobs.max(1)];
    for d in durations {
        let first = (0..free.len())
            .min_by(|&a, &b| free[a].total_cmp(&free[b]))
            .expect("at least one slot");
        free[first] += d;
    }
    free.into_iter().fold(0.0, f64::max)
}

/// Run the sweep's values (rates or striker velocities), in parallel,
/// and write its outputs.
#[allow(clippy::too_many_arguments)]
fn sweep_runs(
    scenario: &Path,
    name: &str,
    rates: Vec<f64>,
    out: Option<PathBuf>,
    jobs: Option<usize>,
    force: bool,
    test: &mca_io::protocol::TestSetup,
    (swept, size): (Swept, RunSize),
    build: &(dyn Fn(Option<f64>) -> Result<mca_io::build::Built, Fail> + Sync),
) -> Result<(), Fail> {
    use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
    use std::sync::Mutex;
    let reference = test.params.reference_rate.unwrap_or(rates[0]);
    let dir = out.unwrap_or_else(|| default_out(scenario));
    prepare_sweep_dir(&dir, force)?;
    for &r in &rates {
        let lines = match swept {
            Swept::Rates => test.describe_rate(r),
            Swept::Velocities => test.describe_velocity(r),
        };
        for line in lines {
            eprintln!("{line}");
        }
    }
    // Rates that resolve to the same simulation (slow rates run at the
    // quasi-static rate with the same kept or floored times) are run once
    // and their results copied. Each run is built when it starts (from the
    // specimen built once), so that only the runs in progress are in memory.
    let keys: Vec<String> = rates.iter().map(|r| swept.run_key(test, *r)).collect();
    let same_as = same_runs(&keys);
    let unique: Vec<usize> = (0..rates.len()).filter(|&k| same_as[k].is_none()).collect();
    let Layout {
        jobs,
        threads,
        note,
    } = sweep_layout(jobs, unique.len(), &size)?;
    if let Some(note) = note {
        eprintln!("{note}");
    }
    eprintln!(
        "sweep of {} {} ({} distinct runs), {} at a time on {} thread(s) each; results in {}",
        rates.len(),
        swept.what_plural(),
        unique.len(),
        jobs,
        threads,
        dir.display()
    );
    let next = AtomicUsize::new(0);
    let done_steps: Vec<std::sync::Arc<AtomicU64>> = rates
        .iter()
        .map(|_| std::sync::Arc::new(AtomicU64::new(0)))
        .collect();
    let total_steps: Vec<AtomicU64> = rates.iter().map(|_| AtomicU64::new(0)).collect();
    let finished = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<RateRun>>> = Mutex::new((0..rates.len()).map(|_| None).collect());
    let start = std::time::Instant::now();
    std::thread::scope(|s| {
        for _ in 0..jobs {
            s.spawn(|| loop {
                if STOP.load(Ordering::SeqCst) {
                    // Count the runs not started as done, once.
                    let rest = next.swap(unique.len(), Ordering::SeqCst);
                    if rest < unique.len() {
                        finished.fetch_add(unique.len() - rest, Ordering::SeqCst);
                    }
                    break;
                }
                let u = next.fetch_add(1, Ordering::SeqCst);
                if u >= unique.len() {
                    break;
                }
                let k = unique[u];
                let rate = rates[k];
                let rdir = dir.join(swept.dir_name(rate));
                let result = build(Some(rate)).map_err(|f| f.message).and_then(|b| {
                    std::fs::create_dir_all(&rdir)
                        .map_err(|e| format!("cannot create {}: {e}", rdir.display()))?;
                    total_steps[k].store(b.plan.n_steps, Ordering::Relaxed);
                    let counter = done_steps[k].clone();
                    let progress: Box<dyn FnMut(u64, u64) + Send> =
                        Box::new(move |step, _| counter.store(step, Ordering::Relaxed));
                    let control = mca_lab::Control {
                        every_steps: b.checkpoint_every,
                        every_seconds: Some(60.0 * b.checkpoint_minutes),
                        stop: Some(&STOP),
                        stop_at_step: None,
                    };
                    mca_io::job::execute_with(
                        b,
                        name,
                        &rdir,
                        threads,
                        Some(progress),
                        None,
                        &control,
                    )
                    .map_err(|e| e.to_string())
                });
                done_steps[k].store(total_steps[k].load(Ordering::Relaxed), Ordering::Relaxed);
                match &result {
                    Ok(r) if r.outcome.interrupted => eprintln!(
                        "{} {}: {} (checkpoint written)",
                        swept.what(),
                        format_quantity(rate, swept.dim()),
                        r.outcome.stop_reason
                    ),
                    Ok(r) => eprintln!(
                        "{} {}: peak {} at strain {:.3e}{}, {} ({:.0} s)",
                        swept.what(),
                        format_quantity(rate, swept.dim()),
                        format_quantity(
                            r.outcome
                                .measured
                                .get("peak_stress_pa")
                                .copied()
                                .unwrap_or(0.0),
                            Dim::Pressure
                        ),
                        r.outcome
                            .measured
                            .get("strain_at_peak")
                            .copied()
                            .unwrap_or(0.0),
                        match r.outcome.measured.get("mean_strain_rate_per_s") {
                            Some(v) if swept == Swept::Velocities =>
                                format!(", mean strain rate {}", format_quantity(*v, Dim::Rate)),
                            _ => String::new(),
                        },
                        r.outcome.stop_reason,
                        r.outcome.wall_time
                    ),
                    Err(e) => eprintln!(
                        "{} {}: failed: {e}",
                        swept.what(),
                        format_quantity(rate, swept.dim())
                    ),
                }
                results.lock().unwrap()[k] = Some(RateRun {
                    requested: rate,
                    dir: rdir,
                    result,
                });
                finished.fetch_add(1, Ordering::SeqCst);
            });
        }
        // Progress: the steps done of the runs started, now and then.
        let mut last = std::time::Instant::now();
        while finished.load(Ordering::SeqCst) < unique.len() {
            std::thread::sleep(std::time::Duration::from_millis(200));
            if last.elapsed().as_secs_f64() >= 15.0 {
                last = std::time::Instant::now();
                let done: u64 = done_steps.iter().map(|c| c.load(Ordering::Relaxed)).sum();
                let total: u64 = total_steps.iter().map(|c| c.load(Ordering::Relaxed)).sum();
                eprintln!(
                    "sweep: {}/{} runs done; the runs started are {:.0}% through their steps{} ({:.0} s)",
                    finished.load(Ordering::SeqCst),
                    unique.len(),
                    100.0 * done as f64 / total.max(1) as f64,
                    if stops_at_drop(test) {
                        " to the strain limit (most stop well before it, at the post-peak drop)"
                    } else {
                        ""
                    },
                    start.elapsed().as_secs_f64()
                );
            }
        }
    });
    let mut results = results.into_inner().unwrap();
    if STOP.load(Ordering::SeqCst) {
        let stopped: Vec<String> = results
            .iter()
            .flatten()
            .filter(|r| r.result.as_ref().is_ok_and(|j| j.outcome.interrupted))
            .map(|r| format!("mca resume {}", r.dir.display()))
            .collect();
        eprintln!(
            "sweep interrupted: dif.csv is not written; the finished rates are in {}{}",
            dir.display(),
            if stopped.is_empty() {
                String::new()
            } else {
                format!(
                    "; the runs in progress wrote checkpoints, continue them with: {}",
                    stopped.join("; ")
                )
            }
        );
        return Err(Fail {
            code: INTERRUPTED,
            message: String::new(),
        });
    }
    for k in 0..rates.len() {
        let Some(j) = same_as[k] else { continue };
        let copied = match (&results[j], build(Some(rates[k]))) {
            (Some(src), Ok(b)) => copy_run(src, rates[k], &b, &dir),
            _ => None,
        };
        results[k] = copied;
    }
    let runs: Vec<RateRun> = results.into_iter().flatten().collect();
    if swept == Swept::Velocities {
        return write_velocity_sweep(&dir, &runs, test, start.elapsed().as_secs_f64());
    }
    write_sweep(&dir, &runs, reference, test, start.elapsed().as_secs_f64())
}

/// The results of `src` for `rate`, which resolved to the same simulation:
/// its folder copied, with this rate's resolved scenario and summary.
fn copy_run(src: &RateRun, rate: f64, built: &mca_io::build::Built, dir: &Path) -> Option<RateRun> {
    let rdir = dir.join(rate_dir_name(rate));
    let result = match &src.result {
        Err(e) => Err(e.clone()),
        Ok(r) => (|| -> Result<mca_io::job::JobResult, String> {
            copy_dir(&src.dir, &rdir)
                .map_err(|e| format!("cannot copy {}: {e}", src.dir.display()))?;
            let mut summary = r.summary.clone();
            if let Some(t) = &built.test {
                summary["strain_rate_per_s"] = serde_json::json!(t.rate.requested);
                summary["time_scale"] = serde_json::json!(t.rate.time_scale);
                summary["notes"] = serde_json::json!(t.notes);
            }
            summary["same_run_as"] = serde_json::json!(rate_dir_name(src.requested));
            mca_io::output::write_summary(&rdir, &summary).map_err(|e| e.to_string())?;
            mca_io::atomic::write_atomic(
                &rdir.join("scenario.resolved.toml"),
                built.resolved.as_bytes(),
            )
            .map_err(|e| e.to_string())?;
            Ok(mca_io::job::JobResult {
                outcome: r.outcome.clone(),
                summary,
                curve: r.curve.clone(),
                elements: r.elements,
                timings: r.timings.clone(),
            })
        })(),
    };
    eprintln!(
        "rate {}: the same simulation as {} (copied)",
        format_quantity(rate, Dim::Rate),
        format_quantity(src.requested, Dim::Rate)
    );
    Some(RateRun {
        requested: rate,
        dir: rdir,
        result,
    })
}

fn copy_dir(from: &Path, to: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(to)?;
    for e in std::fs::read_dir(from)? {
        let e = e?;
        let target = to.join(e.file_name());
        if e.file_type()?.is_dir() {
            copy_dir(&e.path(), &target)?;
        } else {
            std::fs::copy(e.path(), target)?;
        }
    }
    Ok(())
}

/// Make the sweep directory ready: refuse to mix with earlier results
/// unless `force`, which removes only what a sweep writes.
fn prepare_sweep_dir(dir: &Path, force: bool) -> Result<(), Fail> {
    prepare_dir_for(dir, force, "sweep", |name| {
        SWEEP_NAMES.contains(&name)
            || name.starts_with("rate_") && name.ends_with("_per_s")
            || name.starts_with("velocity_") && name.ends_with("_m_per_s")
    })
}

/// Files a sweep writes besides its rate folders.
const SWEEP_NAMES: [&str; 4] = ["dif.csv", "dif.png", "stress_strain.png", "sweep.json"];

/// The outputs of a sweep of an SHPB test over striker velocities:
/// `dif.csv` against the strain rate measured before each peak, `dif.png`,
/// `stress_strain.png` (the three-wave curves) and `sweep.json`.
/// Colours of the curves of several runs or sweeps on one plot.
pub(crate) const PALETTE: [[u8; 3]; 8] = [
    [40, 80, 200],
    [200, 40, 40],
    [40, 160, 60],
    [200, 130, 0],
    [130, 40, 170],
    [0, 150, 160],
    [120, 120, 120],
    [0, 0, 0],
];

/// A sweep's entry in sweep.json: `base`, then the run's summary keys
/// `keys`, or the run's error.
fn sweep_entry(mut entry: serde_json::Value, r: &RateRun, keys: &[&str]) -> serde_json::Value {
    match &r.result {
        Ok(j) => {
            for k in keys {
                if let Some(v) = j.summary.get(*k) {
                    entry[*k] = v.clone();
                }
            }
        }
        Err(m) => entry["error"] = serde_json::json!(m),
    }
    entry
}

/// The files every sweep writes: dif.csv, sweep.json, dif.png (the DIF
/// points as a line, each marked plain or, if `flagged`, with `flag`), and
/// stress_strain.png (one curve per run, labelled by its swept value);
/// then the table of `rows` under `header` on the terminal, and the failed
/// runs as the error.
struct SweepFiles<'a> {
    csv: String,
    summary: serde_json::Value,
    /// (x, DIF, flagged).
    points: Vec<(f64, f64, bool)>,
    line: String,
    flag: String,
    dif_x: &'a str,
    curve_x: &'a str,
    swept: Swept,
    header: &'a str,
    rows: Vec<String>,
}

fn write_sweep_files(dir: &Path, runs: &[RateRun], f: SweepFiles) -> Result<(), Fail> {
    use mca_io::plot::{linear_plot, log_x_plot, Series};
    let io = |what: &str, e: std::io::Error| failed(format!("cannot write {what}: {e}"));
    mca_io::atomic::write_atomic(&dir.join("dif.csv"), f.csv.as_bytes())
        .map_err(|e| io("dif.csv", e))?;
    let mut text = serde_json::to_string_pretty(&f.summary).unwrap_or_default();
    text.push('\n');
    mca_io::atomic::write_atomic(&dir.join("sweep.json"), text.as_bytes())
        .map_err(|e| io("sweep.json", e))?;
    if !f.points.is_empty() {
        let pick = |flagged: bool| -> Vec<(f64, f64)> {
            f.points
                .iter()
                .filter(|p| p.2 == flagged)
                .map(|p| (p.0, p.1))
                .collect()
        };
        let mut series = vec![
            Series {
                points: f.points.iter().map(|p| (p.0, p.1)).collect(),
                color: [40, 80, 200],
                markers: false,
                label: f.line,
            },
            Series {
                points: pick(false),
                color: [40, 80, 200],
                markers: true,
                label: String::new(),
            },
        ];
        let flagged = pick(true);
        if !flagged.is_empty() {
            series.push(Series {
                points: flagged,
                color: [200, 120, 0],
                markers: true,
                label: f.flag,
            });
        }
        log_x_plot(&dir.join("dif.png"), &series, f.dif_x, "DIF").map_err(|e| io("dif.png", e))?;
    }
    let curves: Vec<Series> = runs
        .iter()
        .enumerate()
        .filter_map(|(k, r)| {
            let j = r.result.as_ref().ok()?;
            Some(Series {
                points: j
                    .curve
                    .iter()
                    .map(|(e, s)| (e.abs(), s.abs() / 1e6))
                    .collect(),
                color: PALETTE[k % PALETTE.len()],
                markers: false,
                label: format_quantity(r.requested, f.swept.dim()),
            })
        })
        .collect();
    if !curves.is_empty() {
        linear_plot(
            &dir.join("stress_strain.png"),
            &curves,
            f.curve_x,
            "stress [MPa]",
        )
        .map_err(|e| io("stress_strain.png", e))?;
    }
    println!("{}", f.header);
    for row in f.rows {
        println!("{row}");
    }
    println!(
        "dif.csv, dif.png and stress_strain.png written to {}",
        dir.display()
    );
    sweep_failures(runs, f.swept)
}

/// The error of a sweep whose runs failed, one line per run.
fn sweep_failures(runs: &[RateRun], swept: Swept) -> Result<(), Fail> {
    let failures: Vec<String> = runs
        .iter()
        .filter_map(|r| {
            r.result.as_ref().err().map(|m| {
                format!(
                    "{} {}: {m}",
                    swept.what(),
                    format_quantity(r.requested, swept.dim())
                )
            })
        })
        .collect();
    if failures.is_empty() {
        Ok(())
    } else {
        Err(failed(failures.join("\n")))
    }
}

fn write_velocity_sweep(
    dir: &Path,
    runs: &[RateRun],
    test: &mca_io::protocol::TestSetup,
    wall: f64,
) -> Result<(), Fail> {
    let get = |r: &RateRun, k: &str| -> f64 {
        r.result
            .as_ref()
            .ok()
            .and_then(|j| j.summary.get(k).and_then(|v| v.as_f64()))
            .unwrap_or(f64::NAN)
    };
    let given = test.params.shpb.as_ref().and_then(|s| s.reference_strength);
    let reference = given
        .or_else(|| runs.first().map(|r| get(r, "peak_stress_pa")))
        .unwrap_or(f64::NAN);
    let mut csv = String::from(
        "striker_velocity_m_per_s,strain_rate_per_s,peak_stress_pa,dif,strain_at_peak,equilibrium_ratio\n",
    );
    let tol = mca_lab::shpb::EQUILIBRIUM_TOLERANCE;
    let mut entries = Vec::new();
    let mut points = Vec::new();
    for r in runs {
        let (rate, peak) = (get(r, "mean_strain_rate_per_s"), get(r, "peak_stress_pa"));
        let (strain, eq) = (get(r, "strain_at_peak"), get(r, "equilibrium_ratio"));
        let dif = peak / reference;
        csv.push_str(&format!(
            "{:e},{:e},{:e},{:e},{:e},{:e}\n",
            r.requested, rate, peak, dif, strain, eq
        ));
        if dif.is_finite() && rate > 0.0 {
            // NaN equilibrium (a failed analysis) counts as out of it.
            points.push((rate, dif, eq.is_nan() || eq > tol));
        }
        entries.push(sweep_entry(
            serde_json::json!({
                "striker_velocity_m_per_s": r.requested,
                "dir": r.dir.file_name().map(|n| n.to_string_lossy().into_owned()),
                "strain_rate_per_s": rate,
                "peak_stress_pa": peak,
                "dif": dif,
                "strain_at_peak": strain,
                "equilibrium_ratio": eq,
            }),
            r,
            &[
                "in_equilibrium",
                "wave_transits_to_failure",
                "stop_reason",
                "fragments",
            ],
        ));
    }
    let summary = serde_json::json!({
        "test": test.params.kind.name(),
        "reference_strength_pa": reference,
        "reference": if given.is_some() {
            "test.reference_strength"
        } else {
            "the lowest striker velocity"
        },
        "wall_time_s": wall,
        "velocities": entries,
    });
    let rows: Vec<String> = entries
        .iter()
        .map(|e| {
            let f = |k: &str| e[k].as_f64().unwrap_or(f64::NAN);
            format!(
                "{:e}  {:.4e}  {:.4e}  {:.3}  {:.3}",
                f("striker_velocity_m_per_s"),
                f("strain_rate_per_s"),
                f("peak_stress_pa"),
                f("dif"),
                f("equilibrium_ratio")
            )
        })
        .collect();
    write_sweep_files(
        dir,
        runs,
        SweepFiles {
            csv,
            summary,
            points,
            line: "shpb, three-wave peak".into(),
            flag: format!(
                "faces out of equilibrium (> {:.0}%) before the peak",
                100.0 * tol
            ),
            dif_x: "strain rate before the peak [1/s]",
            curve_x: "strain (three-wave)",
            swept: Swept::Velocities,
            header: "velocity [m/s]  strain rate [1/s]  peak [Pa]  DIF  equilibrium",
            rows,
        },
    )
}

fn write_sweep(
    dir: &Path,
    runs: &[RateRun],
    reference: f64,
    test: &mca_io::protocol::TestSetup,
    wall: f64,
) -> Result<(), Fail> {
    let peak = |r: &RateRun| -> Option<(f64, f64)> {
        let o = &r.result.as_ref().ok()?.outcome;
        Some((
            *o.measured.get("peak_stress_pa")?,
            o.measured.get("strain_at_peak").copied().unwrap_or(0.0),
        ))
    };
    let ref_peak = runs
        .iter()
        .find(|r| (r.requested / reference - 1.0).abs() < 1e-9)
        .and_then(peak);
    let mut csv = String::from("strain_rate_per_s,peak_stress_pa,dif,strain_at_peak\n");
    let mut points = Vec::new();
    let mut entries = Vec::new();
    for r in runs {
        let (p, e) = peak(r).unwrap_or((f64::NAN, f64::NAN));
        let dif = ref_peak.map(|(rp, _)| p / rp).unwrap_or(f64::NAN);
        csv.push_str(&format!("{:e},{:e},{:e},{:e}\n", r.requested, p, dif, e));
        let transits = r
            .result
            .as_ref()
            .ok()
            .and_then(|j| j.summary["wave_transits_to_failure"].as_f64())
            .unwrap_or(f64::INFINITY);
        if dif.is_finite() {
            let inertial = transits < mca_lab::protocol::MIN_EQUILIBRIUM_TRANSITS;
            points.push((r.requested, dif, inertial));
        }
        entries.push(sweep_entry(
            serde_json::json!({
                "strain_rate_per_s": r.requested,
                "dir": r.dir.file_name().map(|n| n.to_string_lossy().into_owned()),
                "peak_stress_pa": p,
                "dif": dif,
                "strain_at_peak": e,
            }),
            r,
            &[
                "simulated_strain_rate_per_s",
                "time_scale",
                "wave_transits_to_failure",
                "stop_reason",
                "fragments",
                "notes",
            ],
        ));
    }
    let rows: Vec<String> = entries
        .iter()
        .map(|e| {
            let f = |k: &str| e[k].as_f64().unwrap_or(f64::NAN);
            format!(
                "{:e}  {:.4e}  {:.3}  {:.3e}",
                f("strain_rate_per_s"),
                f("peak_stress_pa"),
                f("dif"),
                f("strain_at_peak")
            )
        })
        .collect();
    let summary = serde_json::json!({
        "test": test.params.kind.name(),
        "reference_rate_per_s": reference,
        "reference_peak_stress_pa": ref_peak.map(|p| p.0),
        "wall_time_s": wall,
        "rates": entries,
    });
    let shear = test.params.kind == mca_lab::protocol::TestKind::Shear;
    write_sweep_files(
        dir,
        runs,
        SweepFiles {
            csv,
            summary,
            points,
            line: format!("{}, simulated", test.params.kind.name()),
            flag: "fewer than 4 wave transits to failure: inertia".into(),
            dif_x: "strain rate [1/s]",
            curve_x: if shear { "shear strain" } else { "strain" },
            swept: Swept::Rates,
            header: "rate [1/s]  peak [Pa]  DIF  strain at peak",
            rows,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::RunSize;

    /// Runs at a time are as many as fit beside the kept specimen in 80%
    /// of the machine, at least one, at most those asked for.
    #[test]
    fn a_sweep_runs_as_many_at_a_time_as_fit_in_memory() {
        let size = RunSize {
            elements: 1_000_000,
            memory: 6.0,
            kept: 1.0,
        };
        // 0.8 × 24 − 1 = 18.2: three runs of 6.
        assert_eq!(size.runs_that_fit(8, 24.0), 3);
        assert_eq!(size.runs_that_fit(2, 24.0), 2);
        // 0.8 × 16.25 − 1 = 12 exactly: two.
        assert_eq!(size.runs_that_fit(4, 16.25), 2);
        // Not even one fits: one (the build refuses what cannot run alone).
        assert_eq!(size.runs_that_fit(2, 5.0), 1);
    }

    /// Runs start in their order, each on the first slot to come free.
    #[test]
    fn a_sweeps_wall_time_is_that_of_its_runs_started_in_order() {
        use super::sweep_wall_time;
        // Two slots: 4 | 3, then 2 after 3 (ends at 5), 1 after 4 (5).
        assert_eq!(sweep_wall_time(&[4.0, 3.0, 2.0, 1.0], 2), 5.0);
        // The short runs first: 1 | 2, 3 after 1 (4), 4 after 2 (6).
        assert_eq!(sweep_wall_time(&[1.0, 2.0, 3.0, 4.0], 2), 6.0);
        assert_eq!(sweep_wall_time(&[4.0, 3.0, 2.0, 1.0], 1), 10.0);
        assert_eq!(sweep_wall_time(&[4.0, 3.0, 2.0, 1.0], 8), 4.0);
        assert_eq!(sweep_wall_time(&[], 2), 0.0);
    }

    #[test]
    fn wall_times_are_given_in_seconds_minutes_or_hours() {
        use super::wall_time;
        assert_eq!(wall_time(0.2404), "240.4 ms");
        assert_eq!(wall_time(119.0), "119 s");
        assert_eq!(wall_time(3492.0), "58 min");
        assert_eq!(wall_time(14250.0), "4.0 h");
    }
}
