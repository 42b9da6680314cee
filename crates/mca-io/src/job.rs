//! One run from a built scenario to its output directory: the resolved
//! scenario, history, cracks, frames, fragments and `summary.json`.

use crate::build::Built;
use crate::output::{write_fragments, write_summary, RunWriter};
use mca_core::Simulation;
use mca_lab::{Observer, Outcome, Row};
use std::path::Path;

/// How a run failed.
#[derive(Debug)]
pub enum JobError {
    /// An output could not be written.
    Io(String),
    /// The run became unstable; what was written up to then is kept.
    Fault(String),
}

impl std::fmt::Display for JobError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            JobError::Io(m) | JobError::Fault(m) => f.write_str(m),
        }
    }
}

/// What a finished run gives back besides its files.
pub struct JobResult {
    /// The outcome of the loop.
    pub outcome: Outcome,
    /// The summary written.
    pub summary: serde_json::Value,
    /// The stress–strain curve (strain, nominal stress [Pa]).
    pub curve: Vec<(f64, f64)>,
    /// Elements in the run.
    pub elements: usize,
    /// Where this process's wall time went: the stages of the step and the
    /// writing of outputs [s], and the steps it ran.
    pub timings: Timings,
}

/// Wall time by stage of the step, and of writing the outputs, in one
/// process (a resumed run counts from its resumption).
#[derive(Clone, Debug, Default)]
pub struct Timings {
    /// (stage, seconds), in the order of the step.
    pub stages: Vec<(&'static str, f64)>,
    /// Writing history, cracks, frames and checkpoints [s].
    pub output: f64,
    /// Steps run by this process.
    pub steps: u64,
    /// This process's wall time in the loop [s].
    pub wall: f64,
    /// The contact searches this process ran (0 without contact search).
    pub searches: u64,
}

/// Passes everything to the writer and keeps the curve.
struct Keep<'a> {
    writer: &'a mut RunWriter,
    curve: Vec<(f64, f64)>,
    /// Time spent writing [s].
    output: f64,
}

impl Keep<'_> {
    fn timed<T>(&mut self, f: impl FnOnce(&mut RunWriter) -> T) -> T {
        let t = std::time::Instant::now();
        let r = f(self.writer);
        self.output += t.elapsed().as_secs_f64();
        r
    }
}

impl Observer for Keep<'_> {
    fn history(&mut self, sim: &Simulation, row: &Row) -> std::io::Result<()> {
        self.curve.push((row.axial_strain, row.nominal_stress));
        self.timed(|w| w.history(sim, row))
    }
    fn frame(&mut self, sim: &Simulation, index: u64) -> std::io::Result<()> {
        self.timed(|w| w.frame(sim, index))
    }
    fn cracks(&mut self, events: &[mca_core::state::BreakEvent]) -> std::io::Result<()> {
        self.timed(|w| w.cracks(events))
    }
    fn progress(&mut self, step: u64, n_steps: u64) {
        self.writer.progress(step, n_steps)
    }
    fn checkpoint(
        &mut self,
        sim: &Simulation,
        progress: &mca_lab::Progress,
    ) -> std::io::Result<()> {
        self.timed(|w| w.checkpoint(sim, progress))
    }
}

/// Run `built` on `threads` threads into `dir` (which must exist and hold
/// no earlier results); `progress` gets (step, n_steps) now and then.
pub fn execute(
    built: Built,
    scenario: &str,
    dir: &Path,
    threads: usize,
    progress: Option<Box<dyn FnMut(u64, u64) + Send>>,
) -> Result<JobResult, JobError> {
    execute_with(
        built,
        scenario,
        dir,
        threads,
        progress,
        None,
        &mca_lab::Control::default(),
    )
}

/// Where a resumed run starts: the loop state and the outputs' cursors of
/// its checkpoint (the simulation is already in the plan).
pub struct Resume {
    /// The loop state.
    pub progress: mca_lab::Progress,
    /// The outputs' state.
    pub writer: crate::checkpoint::WriterState,
}

/// The pool of `threads` threads a run steps on (`mca run`, and `mca
/// check`'s cost probe), or why it cannot be started.
pub fn thread_pool(threads: usize) -> Result<rayon::ThreadPool, String> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| format!("cannot start {threads} threads: {e}"))
}

/// [`execute`], or continue a checkpointed run (`resume`), checkpointing
/// as `control` says. An interrupted run returns with
/// `outcome.interrupted` set, its checkpoint written and no summary; a run
/// that ends removes its checkpoint, one that faults keeps the last.
pub fn execute_with(
    built: Built,
    scenario: &str,
    dir: &Path,
    threads: usize,
    progress: Option<Box<dyn FnMut(u64, u64) + Send>>,
    resume: Option<Resume>,
    control: &mca_lab::Control,
) -> Result<JobResult, JobError> {
    let io = |what: &str, e: std::io::Error| JobError::Io(format!("{what}: {e}"));
    if resume.is_none() {
        crate::atomic::write_atomic(
            &dir.join("scenario.resolved.toml"),
            built.resolved.as_bytes(),
        )
        .map_err(|e| io("cannot write the resolved scenario", e))?;
    }
    let pool = thread_pool(threads).map_err(JobError::Io)?;
    let mut plan = built.plan;
    let fracture = plan.sim.materials.iter().any(|m| m.fracture.is_some());
    let cell = plan.sim.cell.periodic.iter().any(|p| *p);
    let (writer, start, curve0) = match resume {
        None => (
            RunWriter::new(dir, plan.pair_frames, cell),
            plan.start(),
            Vec::new(),
        ),
        Some(r) => {
            let curve = r
                .progress
                .rows
                .iter()
                .map(|row| (row.axial_strain, row.nominal_stress))
                .collect();
            (
                RunWriter::resume(dir, plan.pair_frames, cell, &r.writer),
                r.progress,
                curve,
            )
        }
    };
    let mut writer = writer.map_err(|e| io(&format!("cannot write to {}", dir.display()), e))?;
    writer.on_progress = progress;
    writer.scenario = scenario.to_string();
    let mut keep = Keep {
        writer: &mut writer,
        curve: curve0,
        output: 0.0,
    };
    let (steps0, loop_start) = (plan.sim.steps, std::time::Instant::now());
    let outcome = pool
        .install(|| plan.run_from(start, &mut keep, control))
        .map_err(|e| io(&format!("writing outputs in {} failed", dir.display()), e))?;
    let mut curve = std::mem::take(&mut keep.curve);
    let output = keep.output;
    let finish = std::time::Instant::now();
    writer
        .finish(fracture)
        .map_err(|e| io(&format!("writing outputs in {} failed", dir.display()), e))?;
    let timings = Timings {
        stages: mca_core::step::STAGE_NAMES
            .iter()
            .copied()
            .zip(plan.sim.timers().total.iter().map(|d| d.as_secs_f64()))
            .collect(),
        output: output + finish.elapsed().as_secs_f64(),
        steps: plan.sim.steps - steps0,
        wall: loop_start.elapsed().as_secs_f64(),
        searches: plan.sim.timers().searches,
    };
    if outcome.interrupted {
        return Ok(JobResult {
            elements: plan.sim.elements.len(),
            outcome,
            summary: serde_json::Value::Null,
            curve,
            timings,
        });
    }
    if plan.fragments {
        write_fragments(dir, &outcome.fragments)
            .map_err(|e| io("cannot write fragments.csv", e))?;
    }
    let sim = &plan.sim;
    let element_steps = outcome.steps as f64 * sim.elements.len() as f64;
    let mut summary = serde_json::json!({
        "scenario": scenario,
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
    if let Some(t) = &built.test {
        summary["test"] = serde_json::json!(t.params.kind.name());
        summary["strain_rate_per_s"] = serde_json::json!(t.rate.requested);
        summary["simulated_strain_rate_per_s"] = serde_json::json!(t.rate.simulated);
        summary["time_scale"] = serde_json::json!(t.rate.time_scale);
        summary["wave_transits_to_failure"] = serde_json::json!(t.rate.transits);
        summary["estimated_failure_strain"] = serde_json::json!(t.strain_estimate);
        if t.params.kind == mca_lab::protocol::TestKind::ConfinedCompression {
            summary["confining_pressure_pa"] = serde_json::json!(t.params.pressure);
        }
        summary["notes"] = serde_json::json!(t.notes);
    }
    for (k, v) in &outcome.measured {
        summary[k] = serde_json::json!(v);
    }
    if let (Some(a), Some(setup)) = (&outcome.shpb, &plan.shpb) {
        crate::shpb::write(dir, a).map_err(|e| io("cannot write the SHPB signals", e))?;
        let extra = crate::shpb::summary(setup, a);
        summary["in_equilibrium"] = extra["in_equilibrium"].clone();
        if let Some(v) = extra.get("striker_velocity_m_per_s") {
            summary["striker_velocity_m_per_s"] = v.clone();
        }
        summary["shpb"] = extra;
        // The laboratory's stress–strain curve.
        let f = &a.faces;
        curve = f
            .strain_three_wave
            .iter()
            .zip(&f.stress_three_wave)
            .map(|(e, s)| (*e, *s))
            .collect();
    }
    if plan.fragments {
        let masses: Vec<f64> = outcome.fragments.iter().map(|f| f.mass).collect();
        summary["fragment_mass_distribution"] = mass_distribution(&masses);
    }
    write_summary(dir, &summary).map_err(|e| io("cannot write summary.json", e))?;
    let checkpoint = dir.join(crate::checkpoint::FILE);
    if outcome.fault.is_none() && checkpoint.exists() {
        std::fs::remove_file(&checkpoint).map_err(|e| io("cannot remove the checkpoint", e))?;
    }
    if let Some(f) = &outcome.fault {
        return Err(JobError::Fault(format!(
            "{f}; the outputs up to step {} are in {}",
            f.step,
            dir.display()
        )));
    }
    Ok(JobResult {
        elements: sim.elements.len(),
        outcome,
        summary,
        curve,
        timings,
    })
}

/// Fragment masses in bins of a factor of 2 below the largest (bin k holds
/// masses in (max/2^(k+1), max/2^k], the largest in bin 0): for each
/// non-empty bin its mass range, the number of fragments and the fraction
/// of the total mass.
pub fn mass_distribution(masses: &[f64]) -> serde_json::Value {
    let total: f64 = masses.iter().sum();
    let Some(max) = masses.iter().copied().reduce(f64::max) else {
        return serde_json::json!([]);
    };
    let mut bins: Vec<(usize, f64)> = vec![(0, 0.0); 64];
    for &x in masses {
        let k = if x > 0.0 {
            ((max / x).log2().ceil() as usize).saturating_sub(1).min(63)
        } else {
            63
        };
        bins[k].0 += 1;
        bins[k].1 += x;
    }
    serde_json::Value::Array(
        bins.iter()
            .enumerate()
            .filter(|(_, b)| b.0 > 0)
            .map(|(k, (n, m))| {
                let hi = max / 2f64.powi(k as i32);
                serde_json::json!({
                    "mass_min_kg": 0.5 * hi,
                    "mass_max_kg": hi,
                    "fragments": n,
                    "mass_fraction": m / total,
                })
            })
            .collect(),
    )
}
