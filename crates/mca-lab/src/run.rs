//! A run: the plan built from a scenario, the loop over steps, and the
//! measurements taken along the way.

use glam::DVec3;
use mca_core::{Axis, Simulation, Sym};
use std::collections::BTreeMap;

/// Timing of a wave front between two stations along an axis.
#[derive(Clone, Debug)]
pub struct WaveProbe {
    /// The axis.
    pub axis: Axis,
    /// Elements of the two station slabs.
    pub stations: [Vec<u32>; 2],
    /// Positions of the stations along the axis [m].
    pub x: [f64; 2],
    /// Velocity level that marks the arrival [m/s] (signed).
    pub level: f64,
}

/// What a run measures.
#[derive(Clone, Debug, Default)]
pub struct Measures {
    /// Loading axis.
    pub axis: Option<Axis>,
    /// Group driven at the max end.
    pub top: Option<usize>,
    /// Group driven at the min end.
    pub bottom: Option<usize>,
    /// Cross-section normal to the axis [m²].
    pub area: f64,
    /// Elements of the middle third, for the lateral strain.
    pub lateral: Vec<u32>,
    /// Fit E and ν.
    pub moduli: bool,
    /// Fit the shear modulus (τ against γ of a cell in shear).
    pub shear_modulus: bool,
    /// Measure a periodic cell instead of platens: the stress is the
    /// volume-average component (a, b) and the strain the cell's (the
    /// engineering shear strain for a ≠ b).
    pub cell_component: Option<(usize, usize)>,
    /// With `cell_component`, the lateral axis whose cell strain is the
    /// lateral strain.
    pub cell_lateral: Option<usize>,
    /// Count the bonds that break within a central band: (axis normal to
    /// the band, its centre, its half-width [m]). Reported as the fraction
    /// of the bonds broken up to the peak (`central_band_fraction`) and
    /// over the whole run (`central_band_fraction_at_end`).
    pub band: Option<(usize, f64, f64)>,
    /// Time a wave.
    pub wave: Option<WaveProbe>,
}

/// A ready run.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The simulation at step 0.
    pub sim: Simulation,
    /// Steps to run (at most).
    pub n_steps: u64,
    /// Stop when |axial strain| reaches this.
    pub stop_strain: Option<f64>,
    /// Steps between history rows.
    pub history_every: u64,
    /// Number of frames (0 for none).
    pub frames: u64,
    /// Write the pairs series too.
    pub pair_frames: bool,
    /// Measurements.
    pub measures: Measures,
    /// Ramp time of the loading (moduli are fitted after it) [s].
    pub ramp: f64,
    /// Stop once the stress has fallen by this fraction of its peak after
    /// failure began (a test's post-peak drop).
    pub stop_drop: Option<f64>,
    /// Fit the moduli on the rows before the peak whose |stress| lies in
    /// this band of fractions of the peak (instead of after the ramp).
    pub fit_band: Option<(f64, f64)>,
    /// Label the fragments at the end.
    pub fragments: bool,
    /// The bars of a split Hopkinson pressure bar test, which drive the
    /// two face layers.
    pub shpb: Option<crate::shpb::Setup>,
}

/// One row of history.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct Row {
    /// Time [s].
    pub time: f64,
    /// Step.
    pub step: u64,
    /// Axial strain (tension positive).
    pub axial_strain: f64,
    /// Lateral strain.
    pub lateral_strain: f64,
    /// Nominal axial stress [Pa] (tension positive).
    pub nominal_stress: f64,
    /// Volume-average stress [Pa].
    pub stress: Sym,
    /// Strain of the periodic cell.
    pub cell_strain: [f64; 6],
    /// Reaction of each group [N].
    pub reactions: Vec<DVec3>,
    /// Kinetic energy [J].
    pub kinetic: f64,
    /// Elastic energy [J].
    pub elastic: f64,
    /// Energy accounts [J].
    pub energy: mca_core::state::EnergyBudget,
}

/// Receives what a run produces.
pub trait Observer {
    /// A history row.
    fn history(&mut self, sim: &Simulation, row: &Row) -> std::io::Result<()>;
    /// A frame, `index` counting from 0.
    fn frame(&mut self, sim: &Simulation, index: u64) -> std::io::Result<()>;
    /// Bonds that broke in the last step.
    fn cracks(&mut self, _events: &[mca_core::state::BreakEvent]) -> std::io::Result<()> {
        Ok(())
    }
    /// Progress of the run.
    fn progress(&mut self, _step: u64, _n_steps: u64) {}
    /// A checkpoint is due: the simulation and the loop's own state at the
    /// top of a step, before anything of that step is written.
    fn checkpoint(&mut self, _sim: &Simulation, _progress: &Progress) -> std::io::Result<()> {
        Ok(())
    }
}

/// The run loop's own state between steps: with the simulation, all a
/// resumed run needs to continue exactly as if never stopped.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct Progress {
    /// Initial gauge length [m].
    pub gauge0: f64,
    /// Next frame to write.
    pub next_frame: u64,
    /// History rows so far (for the fits).
    pub rows: Vec<Row>,
    /// Wave arrival times at the two stations.
    pub wave_times: [Option<f64>; 2],
    /// Station velocities at the last step.
    pub wave_prev: [f64; 2],
    /// Peak |stress| with its strain and time.
    pub peak: Option<(f64, f64, f64)>,
    /// Tensile breaks so far.
    pub tensile: u64,
    /// Shear breaks so far.
    pub shear: u64,
    /// Breaks in the central band so far.
    pub in_band: u64,
    /// (in band, all) breaks up to the peak.
    pub band_at_peak: (u64, u64),
    /// Stress and strain at the first break.
    pub first_break: Option<(f64, f64)>,
    /// Wall time spent before this session [s].
    pub wall_time: f64,
    /// What the bars of an SHPB test carried so far.
    pub shpb: Option<crate::shpb::FaceRecord>,
}

/// When a run checkpoints, and whether it must stop.
#[derive(Default)]
pub struct Control<'a> {
    /// Checkpoint every this many steps.
    pub every_steps: Option<u64>,
    /// Checkpoint every this many seconds of wall time.
    pub every_seconds: Option<f64>,
    /// Set from outside (a signal) to checkpoint and stop.
    pub stop: Option<&'a std::sync::atomic::AtomicBool>,
    /// Checkpoint and stop at this step (for tests of resumption).
    pub stop_at_step: Option<u64>,
}

/// What a finished run reports.
#[derive(Clone, Debug, Default)]
pub struct Outcome {
    /// Steps run.
    pub steps: u64,
    /// Wall time [s].
    pub wall_time: f64,
    /// Measured quantities, by the summary key.
    pub measured: BTreeMap<String, f64>,
    /// Why the run stopped.
    pub stop_reason: String,
    /// The fragments at the end, largest first (with `Plan::fragments`).
    pub fragments: Vec<mca_core::fragments::Fragment>,
    /// Each element's fragment (with `Plan::fragments`).
    pub fragment_of: Vec<u32>,
    /// The health check's finding, if the run stopped unstable.
    pub fault: Option<mca_core::sim::Fault>,
    /// The run was stopped from outside after writing a checkpoint; the
    /// measurements are not taken.
    pub interrupted: bool,
    /// The signals and analysis of an SHPB test.
    pub shpb: Option<crate::shpb::Analysis>,
}

impl Plan {
    /// Measure the current state.
    pub fn row(&self, sim: &Simulation, gauge0: f64) -> Row {
        let m = &self.measures;
        let mut row = Row {
            time: sim.time,
            step: sim.steps,
            stress: sim.average_stress(),
            cell_strain: sim.cell.strain(),
            reactions: (0..sim.groups.len()).map(|g| sim.reaction(g)).collect(),
            kinetic: sim.kinetic_energy(),
            elastic: sim.elastic_energy(),
            energy: sim.energy.clone(),
            ..Default::default()
        };
        if let Some((a, b)) = m.cell_component {
            let idx = |a: usize, b: usize| -> usize {
                match (a.min(b), a.max(b)) {
                    (x, y) if x == y => x,
                    (1, 2) => 3,
                    (0, 2) => 4,
                    _ => 5,
                }
            };
            let k = idx(a, b);
            row.nominal_stress = row.stress.0[k];
            row.axial_strain = if a == b {
                row.cell_strain[k]
            } else {
                2.0 * row.cell_strain[k]
            };
            if let Some(l) = m.cell_lateral {
                row.lateral_strain = row.cell_strain[l];
            }
        } else if let Some(axis) = m.axis {
            let a = axis.index();
            let mut f = Vec::new();
            if let Some(t) = m.top {
                f.push(row.reactions[t][a]);
            }
            if let Some(b) = m.bottom {
                f.push(-row.reactions[b][a]);
            }
            if !f.is_empty() && m.area > 0.0 {
                row.nominal_stress = f.iter().sum::<f64>() / f.len() as f64 / m.area;
            }
            if gauge0 > 0.0 {
                row.axial_strain = (self.gauge(sim) - gauge0) / gauge0;
            }
            row.lateral_strain = lateral_strain(sim, &m.lateral, a);
        }
        row
    }

    /// Distance along the axis between the top and bottom groups [m].
    pub fn gauge(&self, sim: &Simulation) -> f64 {
        let m = &self.measures;
        match (m.axis, m.top, m.bottom) {
            (Some(axis), Some(t), Some(b)) => {
                (sim.group_position(t) - sim.group_position(b))[axis.index()]
            }
            _ => 0.0,
        }
    }

    /// The loop state of a run not yet started.
    pub fn start(&self) -> Progress {
        Progress {
            gauge0: self.gauge(&self.sim),
            shpb: self.shpb.as_ref().map(|_| crate::shpb::FaceRecord {
                dt: self.sim.dt,
                ..Default::default()
            }),
            ..Default::default()
        }
    }

    /// Run to the end, feeding the observer.
    pub fn run(&mut self, obs: &mut dyn Observer) -> std::io::Result<Outcome> {
        let p = self.start();
        self.run_from(p, obs, &Control::default())
    }

    /// Run from `progress` (a start or a checkpoint) to the end,
    /// checkpointing as `control` says.
    pub fn run_from(
        &mut self,
        progress: Progress,
        obs: &mut dyn Observer,
        control: &Control,
    ) -> std::io::Result<Outcome> {
        let start = std::time::Instant::now();
        let Progress {
            gauge0,
            mut next_frame,
            mut rows,
            mut wave_times,
            mut wave_prev,
            mut peak,
            mut tensile,
            mut shear,
            mut in_band,
            mut band_at_peak,
            mut first_break,
            wall_time: wall_before,
            mut shpb,
        } = progress;
        let first_step = self.sim.steps;
        let mut last_checkpoint = (self.sim.steps, std::time::Instant::now());
        let frame_at = |k: u64| -> u64 {
            if self.frames == 0 {
                u64::MAX
            } else {
                (k as f64 * self.n_steps as f64 / self.frames as f64).round() as u64
            }
        };
        // Whether a history row is due at the end of step `k`, and frame
        // `f` (the next one) by then.
        let row_due = |k: u64| k.is_multiple_of(self.history_every) || k >= self.n_steps;
        let frame_due = |f: u64, k: u64| f <= self.frames && frame_at(f) <= k;
        let mut stop_reason = "end of run".to_string();
        let can_break = self.sim.materials.iter().any(|m| m.fracture.is_some());
        let mut fault = None;
        loop {
            let step = self.sim.steps;
            let last = step >= self.n_steps;
            // Checkpoint at the top of a step, before it writes anything.
            let stop = control
                .stop
                .is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed))
                || control.stop_at_step == Some(step);
            let due = step > first_step
                && (control
                    .every_steps
                    .is_some_and(|n| step - last_checkpoint.0 >= n)
                    || control
                        .every_seconds
                        .is_some_and(|s| last_checkpoint.1.elapsed().as_secs_f64() >= s));
            if (stop || due) && !last {
                let p = Progress {
                    gauge0,
                    next_frame,
                    rows: rows.clone(),
                    wave_times,
                    wave_prev,
                    peak,
                    tensile,
                    shear,
                    in_band,
                    band_at_peak,
                    first_break,
                    wall_time: wall_before + start.elapsed().as_secs_f64(),
                    shpb: shpb.clone(),
                };
                self.sim.update_stress();
                obs.checkpoint(&self.sim, &p)?;
                last_checkpoint = (step, std::time::Instant::now());
                if stop {
                    return Ok(Outcome {
                        steps: step,
                        wall_time: p.wall_time,
                        stop_reason: format!("interrupted at step {step}"),
                        interrupted: true,
                        ..Default::default()
                    });
                }
            }
            if row_due(step) {
                let row = self.row(&self.sim, gauge0);
                if peak.is_none_or(|(s, _, _)| row.nominal_stress.abs() > s) {
                    peak = Some((row.nominal_stress.abs(), row.axial_strain, row.time));
                    band_at_peak = (in_band, tensile + shear);
                }
                obs.history(&self.sim, &row)?;
                if let (Some(drop), Some((s, e, _))) = (self.stop_drop, peak) {
                    // Only a drop after failure began counts: waves make the
                    // stress wobble before it.
                    let failing = if can_break {
                        self.sim.broken_pairs > 0
                    } else {
                        row.time > 2.0 * self.ramp
                    };
                    if failing
                        && !last
                        && s > 0.0
                        && row.nominal_stress.abs() <= (1.0 - drop) * s
                        && row.axial_strain.abs() > e.abs()
                    {
                        stop_reason =
                            format!("stress fell to {:.0}% of its peak", 100.0 * (1.0 - drop));
                        rows.push(row);
                        if next_frame <= self.frames {
                            obs.frame(&self.sim, next_frame)?;
                        }
                        break;
                    }
                }
                if let Some(limit) = self.stop_strain {
                    if row.axial_strain.abs() >= limit && !last {
                        stop_reason = format!("axial strain reached {limit}");
                        rows.push(row);
                        if next_frame <= self.frames {
                            obs.frame(&self.sim, next_frame)?;
                        }
                        break;
                    }
                }
                rows.push(row);
            }
            while frame_due(next_frame, step) {
                obs.frame(&self.sim, next_frame)?;
                next_frame += 1;
            }
            if last {
                break;
            }
            if let (Some(setup), Some(rec)) = (&self.shpb, shpb.as_mut()) {
                setup.couple(&mut self.sim, rec);
            }
            // The stresses are read only where a history row or a frame is
            // due (or a checkpoint, which updates them): a lean step leaves
            // them out elsewhere, where no law needs them.
            if row_due(step + 1) || frame_due(next_frame, step + 1) {
                self.sim.step();
            } else {
                self.sim.step_lean();
            }
            {
                if let Some(f) = self.sim.fault() {
                    stop_reason = f.to_string();
                    fault = Some(f);
                    break;
                }
            }
            if !self.sim.events.is_empty() {
                if first_break.is_none() {
                    let row = self.row(&self.sim, gauge0);
                    first_break = Some((row.nominal_stress.abs(), row.axial_strain));
                }
                let events = std::mem::take(&mut self.sim.events);
                for ev in &events {
                    if let Some((a, c, hw)) = self.measures.band {
                        if (ev.position[a] - c).abs() <= hw {
                            in_band += 1;
                        }
                    }
                    match ev.mode {
                        mca_core::state::BreakMode::Tensile => tensile += 1,
                        mca_core::state::BreakMode::Shear => shear += 1,
                    }
                }
                obs.cracks(&events)?;
            }
            if let Some(w) = &self.measures.wave {
                let a = w.axis.index();
                for s in 0..2 {
                    let v = w.stations[s]
                        .iter()
                        .map(|&k| self.sim.elements.vel[k as usize][a])
                        .sum::<f64>()
                        / w.stations[s].len().max(1) as f64;
                    if wave_times[s].is_none() && (v - w.level) * w.level.signum() >= 0.0 {
                        let f = (w.level - wave_prev[s]) / (v - wave_prev[s]);
                        wave_times[s] = Some(self.sim.time - self.sim.dt * (1.0 - f));
                    }
                    wave_prev[s] = v;
                }
            }
            if self.sim.steps.is_multiple_of(64) {
                obs.progress(self.sim.steps, self.n_steps);
            }
        }
        // A fault may stop the loop after a lean step.
        self.sim.update_stress();
        let mut measured = BTreeMap::new();
        if self.sim.materials.iter().any(|m| m.fracture.is_some()) {
            measured.insert("broken_pairs".to_string(), self.sim.broken_pairs as f64);
            measured.insert("tensile_cracks".to_string(), tensile as f64);
            measured.insert("shear_cracks".to_string(), shear as f64);
            if let Some((s, e)) = first_break {
                measured.insert("stress_at_first_break_pa".to_string(), s);
                measured.insert("strain_at_first_break".to_string(), e);
            }
            if self.measures.band.is_some() {
                if band_at_peak.1 > 0 {
                    measured.insert(
                        "central_band_fraction".to_string(),
                        band_at_peak.0 as f64 / band_at_peak.1 as f64,
                    );
                }
                if tensile + shear > 0 {
                    measured.insert(
                        "central_band_fraction_at_end".to_string(),
                        in_band as f64 / (tensile + shear) as f64,
                    );
                }
            }
        }
        if let (Some(w), [Some(t0), Some(t1)]) = (&self.measures.wave, wave_times) {
            measured.insert(
                "wave_speed_m_per_s".to_string(),
                (w.x[1] - w.x[0]).abs() / (t1 - t0),
            );
        }
        let fit: Vec<&Row> = match (self.fit_band, peak) {
            (Some((lo, hi)), Some((s, _, t))) => rows
                .iter()
                .filter(|r| {
                    r.time <= t
                        && r.nominal_stress.abs() >= lo * s
                        && r.nominal_stress.abs() <= hi * s
                })
                .collect(),
            _ => rows.iter().filter(|r| r.time > self.ramp).collect(),
        };
        if self.measures.shear_modulus {
            let g: Vec<f64> = fit.iter().map(|r| r.axial_strain).collect();
            let t: Vec<f64> = fit.iter().map(|r| r.nominal_stress).collect();
            if let Some(gm) = slope(&g, &t) {
                measured.insert("shear_modulus_pa".to_string(), gm);
            }
        }
        if self.measures.moduli {
            let (e, nu) = fit_moduli(&fit);
            if self.sim.dimension == mca_core::Dimension::PlaneStrain {
                // In plane strain the curve gives E' = E/(1 − ν²) and
                // ν' = ν/(1 − ν); report both and the 3D constants.
                if let (Some(ep), Some(nup)) = (e, nu) {
                    measured.insert("plane_strain_modulus_pa".to_string(), ep);
                    measured.insert("plane_strain_poisson_ratio".to_string(), nup);
                    let nu3 = nup / (1.0 + nup);
                    measured.insert("youngs_modulus_pa".to_string(), ep * (1.0 - nu3 * nu3));
                    measured.insert("poisson_ratio".to_string(), nu3);
                }
            } else {
                if let Some(e) = e {
                    measured.insert("youngs_modulus_pa".to_string(), e);
                }
                if let Some(nu) = nu {
                    measured.insert("poisson_ratio".to_string(), nu);
                }
            }
        }
        if self.measures.top.is_some()
            || self.measures.bottom.is_some()
            || self.measures.cell_component.is_some()
        {
            if let Some((s, e, _)) = peak {
                measured.insert("peak_stress_pa".to_string(), s);
                measured.insert("strain_at_peak".to_string(), e);
            }
        }
        let shpb = match (&self.shpb, &shpb) {
            (Some(setup), Some(rec)) => {
                let a = setup.shpb.analyse(rec);
                let s = &a.summary;
                for (k, v) in [
                    ("peak_stress_pa", s.peak_stress),
                    ("strain_at_peak", s.strain_at_peak),
                    ("time_at_peak_s", s.peak_time),
                    ("strain_rate_per_s", s.mean_strain_rate),
                    ("mean_strain_rate_per_s", s.mean_strain_rate),
                    ("equilibrium_window_start_s", s.window_start),
                    ("equilibrium_ratio", s.equilibrium_ratio),
                    ("face_equilibrium_ratio", s.face_equilibrium_ratio),
                    ("peak_stress_one_wave_pa", s.peak_stress_one_wave),
                    ("peak_face_stress_pa", s.peak_face_stress),
                    ("reflected_ratio", s.reflected_ratio),
                    ("transmitted_ratio", s.transmitted_ratio),
                    ("wave_transits_to_failure", s.peak_time / setup.transit_time),
                ] {
                    measured.insert(k.to_string(), v);
                }
                Some(a)
            }
            _ => None,
        };
        let (fragment_of, fragments) = if self.fragments {
            mca_core::fragments::label(&self.sim)
        } else {
            (Vec::new(), Vec::new())
        };
        if self.fragments {
            let total: f64 = fragments.iter().map(|f| f.mass).sum();
            measured.insert("fragments".to_string(), fragments.len() as f64);
            if let Some(f) = fragments.first() {
                measured.insert("largest_fragment_mass_fraction".to_string(), f.mass / total);
            }
            // Mass-weighted median fragment mass: half the mass is in
            // fragments at least this heavy.
            let mut acc = 0.0;
            for f in &fragments {
                acc += f.mass;
                if acc >= 0.5 * total {
                    measured.insert("median_fragment_mass_kg".to_string(), f.mass);
                    break;
                }
            }
            let single = fragments.iter().filter(|f| f.elements == 1).count();
            measured.insert("single_element_fragments".to_string(), single as f64);
        }
        Ok(Outcome {
            fragments,
            fragment_of,
            interrupted: false,
            steps: self.sim.steps,
            wall_time: wall_before + start.elapsed().as_secs_f64(),
            measured,
            stop_reason,
            fault,
            shpb,
        })
    }
}

/// Least-squares lateral strain of the elements `members`: Σ u·x / Σ x·x
/// over their lateral displacements and positions.
pub fn lateral_strain(sim: &Simulation, members: &[u32], axis: usize) -> f64 {
    let e = &sim.elements;
    let (mut num, mut den) = (0.0, 0.0);
    for &k in members {
        let k = k as usize;
        let mut x = e.pos0[k];
        let mut u = e.pos[k] - e.pos0[k];
        x[axis] = 0.0;
        u[axis] = 0.0;
        num += u.dot(x);
        den += x.dot(x);
    }
    if den > 0.0 {
        num / den
    } else {
        0.0
    }
}

/// Slope of y on x by least squares.
pub fn slope(x: &[f64], y: &[f64]) -> Option<f64> {
    let n = x.len() as f64;
    if x.len() < 2 {
        return None;
    }
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
    if sxx <= 0.0 {
        return None;
    }
    Some(
        x.iter()
            .zip(y)
            .map(|(a, b)| (a - mx) * (b - my))
            .sum::<f64>()
            / sxx,
    )
}

/// E from nominal stress against axial strain, ν from lateral against axial.
pub fn fit_moduli(rows: &[&Row]) -> (Option<f64>, Option<f64>) {
    let eps: Vec<f64> = rows.iter().map(|r| r.axial_strain).collect();
    let sig: Vec<f64> = rows.iter().map(|r| r.nominal_stress).collect();
    let lat: Vec<f64> = rows.iter().map(|r| r.lateral_strain).collect();
    (slope(&eps, &sig), slope(&eps, &lat).map(|s| -s))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slope_of_a_line() {
        let x = [1.0, 2.0, 3.0, 4.0];
        let y: Vec<f64> = x.iter().map(|v| 3.0 * v - 1.0).collect();
        assert!((slope(&x, &y).unwrap() - 3.0).abs() < 1e-14);
        assert_eq!(slope(&[1.0], &[2.0]), None);
    }
}
