//! The split Hopkinson pressure bar (SHPB): two elastic bars as 1D
//! waveguides, the incident pulse (a striker or a prescribed shape), the
//! coupling of the bars to the two faces of an MCA specimen, the strain
//! signals at the bars' gauges, and the classical one-wave and three-wave
//! analysis a laboratory applies to them.
//!
//! Conventions. The bars lie along the loading axis: the incident bar on
//! the side of the smaller coordinate, the transmitted bar on the other.
//! Stresses and strains are positive in tension, so the incident pulse is
//! negative. In a bar of impedance ρc (per unit area) a wave travelling
//! towards +axis carries σ = −ρc v, one travelling towards −axis σ = +ρc v
//! (d'Alembert; exact for the non-dispersive 1D bar). The simulation's time
//! t is 0 when the incident front reaches the specimen; the gauge signals
//! carry the laboratory's time, 0 at the impact on the far end of the
//! incident bar: t_lab = t + L₁/c₁.
//!
//! Bar ends. At the specimen end of the incident bar the incoming wave
//! σ_I(t) is known (the pulse, delayed by L₁/c₁); with F₁ the axial force
//! the bar applies to the specimen (positive pushing into it), the end
//! stress is σ_I + σ_R = −F₁/A₁ and the end velocity
//! v₁ = (σ_R − σ_I)/(ρ₁c₁) = −2σ_I/(ρ₁c₁) − F₁/Z₁, Z = ρcA. The
//! transmitted bar only carries the wave leaving the specimen:
//! σ_T = F₂/A₂ with F₂ the axial force it applies to the specimen
//! (negative, pushing back), v₂ = −σ_T/(ρ₂c₂) = −F₂/Z₂. Both relations
//! hold while no echo from a far end has come back, which the set-up
//! checks (see [`Shpb::window`]).
//!
//! Coupling. The outermost element layer at each face is driven with the
//! bar end's velocity; each step takes the velocity over the step from the
//! incident wave at the half step and the layer's reaction at the start of
//! the step (explicit, the force lagging by half a step). With k the axial
//! stiffness between the driven layer and the rest of the specimen, the
//! layer's displacement then obeys x ← x(1 − kΔt/Z): stable for kΔt/Z < 2
//! ([`face_stiffness`]; the set-up refuses kΔt/Z ≥ 1).

use mca_core::Simulation;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// A cylindrical elastic bar, non-dispersive (1D).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bar {
    /// Young's modulus E [Pa].
    pub youngs_modulus: f64,
    /// Density ρ [kg/m³].
    pub density: f64,
    /// Diameter [m].
    pub diameter: f64,
    /// Length [m].
    pub length: f64,
    /// Distance of the strain gauge from the specimen end [m].
    pub gauge: f64,
}

impl Bar {
    /// Cross-section A [m²].
    pub fn area(&self) -> f64 {
        0.25 * PI * self.diameter * self.diameter
    }

    /// Bar wave speed c = √(E/ρ) [m/s].
    pub fn wave_speed(&self) -> f64 {
        (self.youngs_modulus / self.density).sqrt()
    }

    /// Impedance Z = ρcA [kg/s] (force per velocity).
    pub fn impedance(&self) -> f64 {
        self.density * self.wave_speed() * self.area()
    }

    /// Time a wave takes between the specimen end and the gauge [s].
    pub fn gauge_delay(&self) -> f64 {
        self.gauge / self.wave_speed()
    }
}

/// A striker bar hitting the far end of the incident bar.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Striker {
    /// Impact velocity [m/s].
    pub velocity: f64,
    /// Length [m].
    pub length: f64,
    /// Young's modulus [Pa].
    pub youngs_modulus: f64,
    /// Density [kg/m³].
    pub density: f64,
    /// Diameter [m].
    pub diameter: f64,
}

impl Striker {
    /// Impedance ρcA [kg/s].
    pub fn impedance(&self) -> f64 {
        let a = 0.25 * PI * self.diameter * self.diameter;
        (self.youngs_modulus * self.density).sqrt() * a
    }

    /// Wave speed [m/s].
    pub fn wave_speed(&self) -> f64 {
        (self.youngs_modulus / self.density).sqrt()
    }
}

/// Below this fraction of the first step the staircase of a heavy striker
/// is cut off.
pub const STRIKER_TAIL: f64 = 0.01;

/// The shape of the incident pulse.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum PulseShape {
    /// A striker. Impact of impedance Z_s on the bar's Z_b at velocity v
    /// sends F₀ = Z_s Z_b v/(Z_s + Z_b) into the bar for one round trip
    /// 2L_s/c_s of the striker; a lighter striker (Z_s ≤ Z_b) then leaves,
    /// a heavier one stays in contact and sends steps F₀rᵏ,
    /// r = (Z_s − Z_b)/(Z_s + Z_b), each a round trip long, cut off below
    /// [`STRIKER_TAIL`] of F₀. Same material and diameter: σ = −ρcv/2
    /// for 2L_s/c.
    Striker(Striker),
    /// Linear rise, plateau, linear fall; `amplitude` is the compressive
    /// stress [Pa], times in [s].
    Trapezoid {
        /// Compressive stress of the plateau [Pa].
        amplitude: f64,
        /// Whole duration [s].
        duration: f64,
        /// Rise time [s].
        rise: f64,
        /// Fall time [s].
        fall: f64,
    },
    /// −A sin(πt/τ).
    HalfSine {
        /// Compressive peak stress [Pa].
        amplitude: f64,
        /// Duration τ [s].
        duration: f64,
    },
    /// A recorded incident strain (tension positive), linear between the
    /// samples, its first sample taken as the front.
    Table {
        /// Times [s], increasing.
        time: Vec<f64>,
        /// Strains in the incident bar.
        strain: Vec<f64>,
    },
}

/// The incident pulse as it enters the incident bar, with an optional
/// pulse shaper.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pulse {
    /// Its shape.
    pub shape: PulseShape,
    /// Rise time given by a pulse shaper [s] (0: none): the pulse is
    /// multiplied by min(1, t/t_sh), a linear ramp of its front.
    pub shaper: f64,
}

impl Pulse {
    /// Duration of the pulse [s] in the bar `bar`.
    pub fn duration(&self, bar: &Bar) -> f64 {
        match &self.shape {
            PulseShape::Striker(s) => {
                let (steps, _, period) = striker_steps(s, bar);
                steps as f64 * period
            }
            PulseShape::Trapezoid { duration, .. } | PulseShape::HalfSine { duration, .. } => {
                *duration
            }
            PulseShape::Table { time, .. } => time.last().copied().unwrap_or(0.0) - time[0],
        }
    }

    /// Stress of the pulse in `bar` at time `t` after its front [Pa]
    /// (tension positive, so negative).
    pub fn stress(&self, t: f64, bar: &Bar) -> f64 {
        if t < 0.0 {
            return 0.0;
        }
        let s = match &self.shape {
            PulseShape::Striker(st) => {
                let (steps, r, period) = striker_steps(st, bar);
                let k = (t / period).floor() as u64;
                if k >= steps {
                    0.0
                } else {
                    let (zs, zb) = (st.impedance(), bar.impedance());
                    -zs * zb / (zs + zb) * st.velocity / bar.area() * r.powi(k as i32)
                }
            }
            PulseShape::Trapezoid {
                amplitude,
                duration,
                rise,
                fall,
            } => {
                if t > *duration {
                    0.0
                } else if t < *rise {
                    -amplitude * t / rise
                } else if t > duration - fall {
                    -amplitude * (duration - t) / fall
                } else {
                    -amplitude
                }
            }
            PulseShape::HalfSine {
                amplitude,
                duration,
            } => {
                if t > *duration {
                    0.0
                } else {
                    -amplitude * (PI * t / duration).sin()
                }
            }
            PulseShape::Table { time, strain } => {
                bar.youngs_modulus * interp(time, strain, t + time[0], 0.0, 0.0)
            }
        };
        if self.shaper > 0.0 && t < self.shaper {
            s * t / self.shaper
        } else {
            s
        }
    }

    /// Largest compressive stress of the pulse in `bar` [Pa] (positive),
    /// sampled at 4000 points.
    pub fn peak(&self, bar: &Bar) -> f64 {
        let tau = self.duration(bar);
        (0..=4000)
            .map(|k| -self.stress(tau * k as f64 / 4000.0, bar))
            .fold(0.0, f64::max)
    }
}

/// Steps of a striker's pulse, the ratio between steps and their length.
fn striker_steps(s: &Striker, bar: &Bar) -> (u64, f64, f64) {
    let (zs, zb) = (s.impedance(), bar.impedance());
    let r = (zs - zb) / (zs + zb);
    let period = 2.0 * s.length / s.wave_speed();
    let steps = if r <= 1e-12 {
        1
    } else {
        ((STRIKER_TAIL.ln() / r.ln()).ceil() as u64).max(1)
    };
    (steps, r, period)
}

/// Linear interpolation of (x, y) at `at` (x increasing); `before` and
/// `after` outside.
pub fn interp(x: &[f64], y: &[f64], at: f64, before: f64, after: f64) -> f64 {
    if x.is_empty() || at < x[0] {
        return before;
    }
    let last = x.len() - 1;
    if at > x[last] {
        return after;
    }
    let k = x.partition_point(|v| *v <= at);
    if k > last {
        return y[last];
    }
    let (x0, x1) = (x[k - 1], x[k]);
    let f = if x1 > x0 { (at - x0) / (x1 - x0) } else { 0.0 };
    y[k - 1] + f * (y[k] - y[k - 1])
}

/// The bars, the pulse and the specimen's dimensions: what the signals
/// and their analysis depend on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Shpb {
    /// The incident bar.
    pub incident: Bar,
    /// The transmitted bar.
    pub transmitted: Bar,
    /// The pulse entering the incident bar.
    pub pulse: Pulse,
    /// Specimen cross-section A_s [m²].
    pub specimen_area: f64,
    /// Specimen length L_s between the bar ends [m] (0: bars in contact).
    pub specimen_length: f64,
}

/// The face histories of a run: what the bars carried, step by step.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FaceRecord {
    /// Time at the start of each step t_n [s].
    pub time: Vec<f64>,
    /// Axial force of the incident bar on the specimen over the step,
    /// the reaction of the front layer at t_n (positive pushing into the
    /// specimen) [N].
    pub front_force: Vec<f64>,
    /// Axial force of the transmitted bar on the specimen, along +axis
    /// (negative pushing back) [N].
    pub back_force: Vec<f64>,
    /// Velocity of the front face over the step [m/s].
    pub front_velocity: Vec<f64>,
    /// Velocity of the back face over the step [m/s].
    pub back_velocity: Vec<f64>,
    /// The time step [s].
    pub dt: f64,
}

impl FaceRecord {
    /// The reflected wave at the incident bar's end (σ_R = −F₁/A₁ − σ_I)
    /// and the transmitted wave at the transmitted bar's end (σ_T = F₂/A₂),
    /// at the half steps [s, Pa, Pa].
    fn waves(&self, s: &Shpb) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let (a1, a2) = (s.incident.area(), s.transmitted.area());
        let mut t = Vec::with_capacity(self.time.len());
        let mut r = Vec::with_capacity(self.time.len());
        let mut tr = Vec::with_capacity(self.time.len());
        for k in 0..self.time.len() {
            let th = self.time[k] + 0.5 * self.dt;
            t.push(th);
            r.push(-self.front_force[k] / a1 - s.pulse.stress(th, &s.incident));
            tr.push(self.back_force[k] / a2);
        }
        (t, r, tr)
    }
}

/// Strain signals at the two gauges, on the laboratory's clock.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GaugeSignals {
    /// Laboratory time, 0 at the impact [s].
    pub time: Vec<f64>,
    /// Strain at the incident bar's gauge (incident plus reflected).
    pub incident_bar: Vec<f64>,
    /// Strain at the transmitted bar's gauge.
    pub transmitted_bar: Vec<f64>,
    /// The incident wave's part of `incident_bar`.
    pub incident: Vec<f64>,
    /// The reflected wave's part of `incident_bar`.
    pub reflected: Vec<f64>,
}

/// The specimen's histories as a laboratory works them out from the gauge
/// signals, beside what the simulation measures directly on the faces.
/// Tension positive; time is the simulation's.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FaceHistories {
    /// Time [s].
    pub time: Vec<f64>,
    /// Incident strain shifted to the specimen face.
    pub incident: Vec<f64>,
    /// Reflected strain shifted to the specimen face.
    pub reflected: Vec<f64>,
    /// Transmitted strain shifted to the specimen face.
    pub transmitted: Vec<f64>,
    /// Front face velocity c₁(ε_R − ε_I) [m/s].
    pub front_velocity: Vec<f64>,
    /// Back face velocity −c₂ε_T [m/s].
    pub back_velocity: Vec<f64>,
    /// One-wave stress E₂(A₂/A_s)ε_T [Pa].
    pub stress_one_wave: Vec<f64>,
    /// Three-wave stress, the mean of E₁A₁(ε_I + ε_R) and E₂A₂ε_T over
    /// A_s [Pa].
    pub stress_three_wave: Vec<f64>,
    /// One-wave strain rate −2c₁ε_R/L_s [1/s].
    pub strain_rate_one_wave: Vec<f64>,
    /// Three-wave strain rate (v₂ − v₁)/L_s [1/s].
    pub strain_rate_three_wave: Vec<f64>,
    /// Integral of the one-wave strain rate.
    pub strain_one_wave: Vec<f64>,
    /// Integral of the three-wave strain rate.
    pub strain_three_wave: Vec<f64>,
    /// Stress on the front face from the simulation: −F₁/A_s [Pa].
    pub front_stress: Vec<f64>,
    /// Stress on the back face from the simulation: F₂/A_s [Pa].
    pub back_stress: Vec<f64>,
    /// Strain of the specimen from the driven faces' displacements.
    pub face_strain: Vec<f64>,
    /// (σ_front − σ_back)/mean from the bar signals.
    pub equilibrium: Vec<f64>,
}

/// What `summary.json` reports of an SHPB test.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ShpbSummary {
    /// Largest |three-wave stress| [Pa].
    pub peak_stress: f64,
    /// Its time [s].
    pub peak_time: f64,
    /// |Three-wave strain| there.
    pub strain_at_peak: f64,
    /// Start of the window before the peak: the first time the three-wave
    /// stress reached half its peak [s].
    pub window_start: f64,
    /// |Mean three-wave strain rate| over the window [1/s].
    pub mean_strain_rate: f64,
    /// Largest |σ_front − σ_back|/|mean| over the window, from the bars.
    pub equilibrium_ratio: f64,
    /// The same from the forces on the faces in the simulation.
    pub face_equilibrium_ratio: f64,
    /// Largest |one-wave stress| [Pa].
    pub peak_stress_one_wave: f64,
    /// Largest |mean of the two face stresses| in the simulation [Pa].
    pub peak_face_stress: f64,
    /// Largest |ε_R| over largest |ε_I|.
    pub reflected_ratio: f64,
    /// Largest transmitted force over largest incident force.
    pub transmitted_ratio: f64,
}

/// Signals, histories and summary of an SHPB test.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Analysis {
    /// At the gauges.
    pub gauges: GaugeSignals,
    /// At the specimen.
    pub faces: FaceHistories,
    /// The numbers.
    pub summary: ShpbSummary,
}

impl Shpb {
    /// The incident wave arriving at the specimen at time t [Pa].
    pub fn incident_stress(&self, t: f64) -> f64 {
        self.pulse.stress(t, &self.incident)
    }

    /// The velocities of the front and back faces [m/s] from the
    /// characteristics, given the incident wave at time `t` and the forces
    /// the bars apply to the faces (`front` positive pushing into the
    /// specimen, `back` along +axis).
    pub fn face_velocities(&self, t: f64, front: f64, back: f64) -> (f64, f64) {
        let b1 = &self.incident;
        let v_in = -2.0 * self.incident_stress(t) / (b1.density * b1.wave_speed());
        (
            v_in - front / b1.impedance(),
            -back / self.transmitted.impedance(),
        )
    }

    /// Longest time after the incident front reaches the specimen for
    /// which no echo from a far end has reached the specimen or a gauge [s]:
    /// min over the bars of 2(L − gauge)/c.
    pub fn window(&self) -> f64 {
        [&self.incident, &self.transmitted]
            .iter()
            .map(|b| 2.0 * (b.length - b.gauge) / b.wave_speed())
            .fold(f64::INFINITY, f64::min)
    }

    /// Move the gauges to the nearest positions at which the signals need no
    /// interpolation with time step `dt`: the round trip 2g₁/c₁ and
    /// g₁/c₁ + g₂/c₂ whole numbers of steps (each moves by at most c Δt/2).
    /// Then the laboratory's shifts of the signals to the faces land on the
    /// samples, and a discontinuous pulse (a striker's) leaves no spike
    /// where the incident and reflected parts meet.
    pub fn align_gauges(&mut self, dt: f64) {
        let (c1, c2) = (self.incident.wave_speed(), self.transmitted.wave_speed());
        let n1 = (2.0 * self.incident.gauge / (c1 * dt)).round().max(1.0);
        self.incident.gauge = 0.5 * n1 * dt * c1;
        let d1 = self.incident.gauge / c1;
        let n2 = ((d1 + self.transmitted.gauge / c2) / dt)
            .round()
            .max((d1 / dt).floor() + 1.0);
        self.transmitted.gauge = (n2 * dt - d1) * c2;
    }

    /// Longest pulse whose incident and reflected waves do not overlap at
    /// the incident bar's gauge: 2 gauge/c₁ [s].
    pub fn gauge_separation(&self) -> f64 {
        2.0 * self.incident.gauge_delay()
    }

    /// The bars in direct contact (no specimen), for `duration` with steps
    /// `dt`: the interface moves with both bar ends, v₁ = v₂, so the force
    /// is F = Z₁Z₂/(Z₁+Z₂) v_in with v_in = −2σ_I/(ρ₁c₁). The record has
    /// the form of a run's, so its signals and analysis are those of a run.
    pub fn bars_in_contact(&self, dt: f64, duration: f64) -> FaceRecord {
        let (z1, z2) = (self.incident.impedance(), self.transmitted.impedance());
        let mut rec = FaceRecord {
            dt,
            ..Default::default()
        };
        let n = (duration / dt).ceil() as usize;
        for k in 0..n {
            let t = k as f64 * dt;
            let (v_in, _) = self.face_velocities(t + 0.5 * dt, 0.0, 0.0);
            let f = z1 * z2 / (z1 + z2) * v_in;
            rec.time.push(t);
            rec.front_force.push(f);
            rec.back_force.push(-f);
            rec.front_velocity.push(f / z2);
            rec.back_velocity.push(f / z2);
        }
        rec
    }

    /// The gauge signals of a record, the laboratory's analysis of them and
    /// the direct face measurements beside it.
    ///
    /// The gauges read ε₁(t_lab) = [σ_I(t_lab − (L₁ − g₁)/c₁) +
    /// σ_R(t_lab − (L₁ + g₁)/c₁)]/E₁ and ε₂(t_lab) = σ_T(t_lab − L₁/c₁ −
    /// g₂/c₂)/E₂ (exact on the characteristics), sampled every step from
    /// just before the incident front reaches the first gauge. The analysis
    /// then does what a laboratory does with them: it cuts ε₁ at the
    /// arrival of the reflected front (L₁ + g₁)/c₁ into the incident and
    /// reflected pulses, shifts the three to the specimen faces by the gauge
    /// distances, and applies the one- and three-wave formulas.
    pub fn analyse(&self, rec: &FaceRecord) -> Analysis {
        let (b1, b2) = (&self.incident, &self.transmitted);
        let (c1, c2) = (b1.wave_speed(), b2.wave_speed());
        let (d1, d2) = (b1.gauge_delay(), b2.gauge_delay());
        let to_face = b1.length / c1;
        let dt = rec.dt;
        let (tw, refl, trans) = rec.waves(self);
        let Some(&t_rec) = tw.last() else {
            return Analysis::default();
        };
        let face_wave = |w: &[f64], t: f64| -> f64 {
            if t < 0.0 {
                0.0
            } else {
                interp(&tw, w, t, w[0], w[w.len() - 1])
            }
        };
        // Gauge signals.
        // Sampled every step from a tenth of the pulse before the incident
        // front reaches the first gauge, at the times that reach the
        // specimen at its half steps (see [`Shpb::align_gauges`]).
        let tau = self.pulse.duration(b1);
        let k0 = ((0.1 * tau / dt).ceil()).min(((to_face - d1) / dt).floor().max(0.0));
        let t0 = to_face - d1 + (0.5 - k0) * dt;
        let t_end = to_face + d1.min(d2) + t_rec;
        let n = ((t_end - t0) / dt + 1e-9).floor() as usize + 1;
        let mut g = GaugeSignals::default();
        for k in 0..n {
            let t = t0 + k as f64 * dt;
            let inc = self.pulse.stress(t - (to_face - d1), b1) / b1.youngs_modulus;
            let re = face_wave(&refl, t - to_face - d1) / b1.youngs_modulus;
            g.time.push(t);
            g.incident.push(inc);
            g.reflected.push(re);
            g.incident_bar.push(inc + re);
            g.transmitted_bar
                .push(face_wave(&trans, t - to_face - d2) / b2.youngs_modulus);
        }
        // The laboratory's cut of the incident bar's signal.
        let split = to_face + d1;
        let lab_inc: Vec<f64> = (0..n)
            .map(|k| {
                if g.time[k] < split {
                    g.incident_bar[k]
                } else {
                    0.0
                }
            })
            .collect();
        let lab_ref: Vec<f64> = (0..n)
            .map(|k| {
                if g.time[k] >= split {
                    g.incident_bar[k]
                } else {
                    0.0
                }
            })
            .collect();
        // Shifted to the faces.
        let t_valid = t_rec - (d1 - d2).abs();
        let m = ((t_valid / dt - 0.5 + 1e-9).floor().max(0.0)) as usize + 1;
        let (ls, a_s) = (self.specimen_length, self.specimen_area);
        let (e1a1, e2a2) = (b1.youngs_modulus * b1.area(), b2.youngs_modulus * b2.area());
        let mut f = FaceHistories::default();
        let mut direct_strain = vec![0.0; rec.time.len()];
        for k in 1..rec.time.len() {
            direct_strain[k] = direct_strain[k - 1]
                + (rec.back_velocity[k - 1] - rec.front_velocity[k - 1]) * dt
                    / if ls > 0.0 { ls } else { f64::NAN };
        }
        for k in 0..m {
            let t = (k as f64 + 0.5) * dt;
            let ei = interp(&g.time, &lab_inc, t + to_face - d1, 0.0, 0.0);
            let er = interp(&g.time, &lab_ref, t + to_face + d1, 0.0, 0.0);
            let et = interp(&g.time, &g.transmitted_bar, t + to_face + d2, 0.0, 0.0);
            let sf = e1a1 * (ei + er) / a_s;
            let sb = e2a2 * et / a_s;
            let v1 = c1 * (er - ei);
            let v2 = -c2 * et;
            let (rate3, rate1) = if ls > 0.0 {
                ((v2 - v1) / ls, -2.0 * c1 * er / ls)
            } else {
                (f64::NAN, f64::NAN)
            };
            f.time.push(t);
            f.incident.push(ei);
            f.reflected.push(er);
            f.transmitted.push(et);
            f.front_velocity.push(v1);
            f.back_velocity.push(v2);
            f.stress_one_wave.push(sb);
            f.stress_three_wave.push(0.5 * (sf + sb));
            f.strain_rate_one_wave.push(rate1);
            f.strain_rate_three_wave.push(rate3);
            f.equilibrium.push((sf - sb) / (0.5 * (sf + sb)));
            let last = rec.time.len() - 1;
            f.front_stress
                .push(-interp(&rec.time, &rec.front_force, t, 0.0, rec.front_force[last]) / a_s);
            f.back_stress
                .push(interp(&rec.time, &rec.back_force, t, 0.0, rec.back_force[last]) / a_s);
            f.face_strain.push(interp(
                &rec.time,
                &direct_strain,
                t,
                0.0,
                direct_strain[last],
            ));
        }
        let integrate = |rate: &[f64]| -> Vec<f64> {
            let mut out = vec![0.0; rate.len()];
            for k in 1..rate.len() {
                out[k] = out[k - 1] + 0.5 * (rate[k - 1] + rate[k]) * dt;
            }
            out
        };
        f.strain_one_wave = integrate(&f.strain_rate_one_wave);
        f.strain_three_wave = integrate(&f.strain_rate_three_wave);
        let summary = summarise(&f, e1a1, e2a2);
        Analysis {
            gauges: g,
            faces: f,
            summary,
        }
    }
}

/// Fraction of the peak at which the window before the peak starts.
pub const WINDOW_FRACTION: f64 = 0.5;

/// The equilibrium ratio below which a test counts as in equilibrium.
pub const EQUILIBRIUM_TOLERANCE: f64 = 0.05;

fn summarise(f: &FaceHistories, e1a1: f64, e2a2: f64) -> ShpbSummary {
    let absmax = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let s3 = &f.stress_three_wave;
    let Some(kp) = (0..s3.len()).max_by(|&a, &b| s3[a].abs().total_cmp(&s3[b].abs())) else {
        return ShpbSummary::default();
    };
    let peak = s3[kp].abs();
    let kh = (0..=kp)
        .find(|&k| s3[k].abs() >= WINDOW_FRACTION * peak)
        .unwrap_or(kp);
    let ratio = |a: &[f64], b: &[f64]| -> f64 {
        (kh..=kp)
            .map(|k| (a[k] - b[k]).abs() / (0.5 * (a[k] + b[k])).abs())
            .fold(0.0, f64::max)
    };
    let front_lab: Vec<f64> = (0..s3.len())
        .map(|k| 2.0 * s3[k] - f.stress_one_wave[k])
        .collect();
    let e = &f.strain_three_wave;
    let rate = if kp > kh {
        ((e[kp] - e[kh]) / (f.time[kp] - f.time[kh])).abs()
    } else {
        f.strain_rate_three_wave[kp].abs()
    };
    let mean_face: Vec<f64> = (0..s3.len())
        .map(|k| 0.5 * (f.front_stress[k] + f.back_stress[k]))
        .collect();
    ShpbSummary {
        peak_stress: peak,
        peak_time: f.time[kp],
        strain_at_peak: e[kp].abs(),
        window_start: f.time[kh],
        mean_strain_rate: rate,
        equilibrium_ratio: ratio(&front_lab, &f.stress_one_wave),
        face_equilibrium_ratio: ratio(&f.front_stress, &f.back_stress),
        peak_stress_one_wave: absmax(&f.stress_one_wave),
        peak_face_stress: absmax(&mean_face),
        reflected_ratio: absmax(&f.reflected) / absmax(&f.incident),
        transmitted_ratio: e2a2 * absmax(&f.transmitted) / (e1a1 * absmax(&f.incident)),
    }
}

/// A run's SHPB: the bars and the specimen's driven faces.
#[derive(Clone, Debug, PartialEq)]
pub struct Setup {
    /// Bars, pulse and specimen dimensions.
    pub shpb: Shpb,
    /// Loading axis index.
    pub axis: usize,
    /// Group of the front face layer (incident bar side).
    pub front_group: usize,
    /// Group of the back face layer (transmitted bar side).
    pub back_group: usize,
    /// Driver of the front layer.
    pub front_driver: usize,
    /// Driver of the back layer.
    pub back_driver: usize,
    /// One P-wave transit of the specimen [s].
    pub transit_time: f64,
}

impl Setup {
    /// Before a step: set the faces' velocities for the step from the
    /// incident wave at its half step and the reactions at its start, and
    /// record them.
    pub fn couple(&self, sim: &mut Simulation, rec: &mut FaceRecord) {
        let a = self.axis;
        let front = sim.reaction(self.front_group)[a];
        let back = sim.reaction(self.back_group)[a];
        let (v1, v2) = self
            .shpb
            .face_velocities(sim.time + 0.5 * sim.dt, front, back);
        sim.drivers[self.front_driver].velocity[a] = Some(v1);
        sim.drivers[self.back_driver].velocity[a] = Some(v2);
        rec.time.push(sim.time);
        rec.front_force.push(front);
        rec.back_force.push(back);
        rec.front_velocity.push(v1);
        rec.back_velocity.push(v2);
        rec.dt = sim.dt;
    }
}

/// Axial stiffness between the elements of `group` and the rest of the
/// specimen [N/m]: Σ S M n_a²/r over the bonds that cross, with M the
/// P-wave modulus — the stiffness a driven face layer sees.
pub fn face_stiffness(sim: &Simulation, group: usize, axis: usize, modulus: f64) -> f64 {
    let mut inside = vec![false; sim.elements.len()];
    for &k in &sim.groups[group].members {
        inside[k as usize] = true;
    }
    let p = &sim.pairs;
    (0..p.len())
        .filter(|&k| inside[p.i[k] as usize] != inside[p.j[k] as usize])
        .map(|k| {
            let r = p.rvec[k].length();
            let n = p.rvec[k][axis] / r;
            p.area[k] * modulus * n * n / r
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn steel(length: f64) -> Bar {
        Bar {
            youngs_modulus: 200e9,
            density: 7850.0,
            diameter: 0.05,
            length,
            gauge: 0.5 * length,
        }
    }

    #[test]
    fn a_striker_of_the_bar_material_sends_half_its_velocity() {
        let bar = steel(2.0);
        let st = Striker {
            velocity: 10.0,
            length: 0.3,
            youngs_modulus: 200e9,
            density: 7850.0,
            diameter: 0.05,
        };
        let p = Pulse {
            shape: PulseShape::Striker(st.clone()),
            shaper: 0.0,
        };
        let c = bar.wave_speed();
        let tau = 2.0 * 0.3 / c;
        assert!((p.duration(&bar) / tau - 1.0).abs() < 1e-12);
        let want = -7850.0 * c * 10.0 / 2.0;
        assert!((p.stress(0.5 * tau, &bar) / want - 1.0).abs() < 1e-12);
        assert_eq!(p.stress(1.01 * tau, &bar), 0.0);
        // A heavier striker (twice the diameter) stays on and steps down by
        // r = (4 − 1)/(4 + 1) each round trip.
        let heavy = Striker {
            diameter: 0.1,
            ..st
        };
        let p = Pulse {
            shape: PulseShape::Striker(heavy),
            shaper: 0.0,
        };
        let z = bar.impedance();
        let f0 = 4.0 * z * z / (5.0 * z) * 10.0 / bar.area();
        assert!((p.stress(0.5 * tau, &bar) / -f0 - 1.0).abs() < 1e-12);
        assert!((p.stress(1.5 * tau, &bar) / -f0 - 0.6).abs() < 1e-12);
        assert!(p.duration(&bar) > 5.0 * tau);
    }

    #[test]
    fn a_pulse_shaper_ramps_the_front() {
        let bar = steel(2.0);
        let p = Pulse {
            shape: PulseShape::Trapezoid {
                amplitude: 100e6,
                duration: 100e-6,
                rise: 0.0,
                fall: 10e-6,
            },
            shaper: 20e-6,
        };
        assert!((p.stress(5e-6, &bar) + 25e6).abs() < 1e-3);
        assert!((p.stress(50e-6, &bar) + 100e6).abs() < 1e-3);
        assert!((p.stress(95e-6, &bar) + 50e6).abs() < 1e-3);
        assert!((p.peak(&bar) - 100e6).abs() < 1e-3);
    }

    #[test]
    fn interpolation_is_linear_and_bounded() {
        let x = [0.0, 1.0, 3.0];
        let y = [0.0, 2.0, 6.0];
        assert_eq!(interp(&x, &y, 2.0, -1.0, -2.0), 4.0);
        assert_eq!(interp(&x, &y, -0.5, -1.0, -2.0), -1.0);
        assert_eq!(interp(&x, &y, 3.5, -1.0, -2.0), -2.0);
        assert_eq!(interp(&x, &y, 3.0, -1.0, -2.0), 6.0);
    }
}
