//! Estimating the three kinetic times from standard test data (spec §4.6).
//!
//! * t_br = d / c_R: the time a crack running at the Rayleigh speed takes to
//!   cross an element.
//! * t_inc: least squares on log DIF of the model's rate dependence under
//!   homogeneous uniaxial loading at constant strain rate (K-DIF1),
//!   DIF = 1 + E ε̇ t/(2σ_s) while E ε̇ t ≤ 2σ_s, √(2 E ε̇ t/σ_s) above, with
//!   σ_s the quasi-static strength of the mode of each point (σ_t in
//!   tension, σ_c in compression).
//! * t_rel: least squares of the overstress of dynamic yield points,
//!   Y_dyn − Y = E_eff ε̇ t_rel (K-DIF2), E_eff = (3G + 3αKΛ)/((1−α)(1−Λ/3))
//!   in compression and (3G + 3αKΛ)/((1+α)(1+Λ/3)) in tension.

use mca_core::kinetics::{Kinetics, TimeLaw};
use mca_core::Material;

/// Loading mode of a data point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Uniaxial tension.
    Tension,
    /// Uniaxial compression.
    Compression,
}

/// A measured dynamic increase factor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DifPoint {
    /// Mode.
    pub mode: Mode,
    /// Strain rate [1/s].
    pub strain_rate: f64,
    /// Dynamic strength over quasi-static strength [-].
    pub dif: f64,
}

/// A measured dynamic yield stress.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct YieldPoint {
    /// Mode.
    pub mode: Mode,
    /// Strain rate [1/s].
    pub strain_rate: f64,
    /// Dynamic yield stress, magnitude [Pa].
    pub stress: f64,
}

/// What calibration starts from.
#[derive(Clone, Debug)]
pub struct Data {
    /// Elastic constants and density.
    pub material: Material,
    /// Quasi-static compressive strength σ_c [Pa].
    pub compressive_strength: f64,
    /// Quasi-static tensile strength σ_t [Pa].
    pub tensile_strength: f64,
    /// Element size d [m].
    pub element_size: f64,
    /// Quasi-static uniaxial yield stresses (compression, tension) [Pa], if
    /// yield points are given.
    pub yield_stress: Option<(f64, f64)>,
    /// Dilatancy coefficient Λ of the plasticity model [-].
    pub dilatancy: f64,
    /// DIF points.
    pub dif: Vec<DifPoint>,
    /// Dynamic yield points.
    pub yields: Vec<YieldPoint>,
}

/// The times found, and how.
#[derive(Clone, Debug)]
pub struct Calibration {
    /// Relaxation time [s].
    pub relaxation_time: f64,
    /// Incubation time [s].
    pub incubation_time: f64,
    /// Breaking time [s].
    pub breaking_time: f64,
    /// One line per decision the data could not make.
    pub notes: Vec<String>,
    /// Per DIF point: the model's DIF at its rate.
    pub dif_fit: Vec<f64>,
    /// Per yield point: the model's dynamic yield stress [Pa].
    pub yield_fit: Vec<f64>,
}

/// The model's DIF at strain rate `rate` (K-DIF1).
pub fn model_dif(young: f64, strength: f64, rate: f64, t_inc: f64) -> f64 {
    let x = young * rate * t_inc / strength;
    if x <= 2.0 {
        1.0 + 0.5 * x
    } else {
        (2.0 * x).sqrt()
    }
}

/// E_eff of K-DIF2 for the mode.
pub fn effective_modulus(m: &Material, alpha: f64, dilatancy: f64, mode: Mode) -> f64 {
    let (g, k) = (m.shear_modulus(), m.bulk_modulus());
    let num = 3.0 * g + 3.0 * alpha * k * dilatancy;
    match mode {
        Mode::Compression => num / ((1.0 - alpha) * (1.0 - dilatancy / 3.0)),
        Mode::Tension => num / ((1.0 + alpha) * (1.0 + dilatancy / 3.0)),
    }
}

/// Minimize a unimodal function of log t by golden-section search.
fn golden(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64) -> f64 {
    let r = 0.5 * (5f64.sqrt() - 1.0);
    let (mut c, mut d) = (b - r * (b - a), a + r * (b - a));
    for _ in 0..200 {
        if f(c) < f(d) {
            b = d;
        } else {
            a = c;
        }
        c = b - r * (b - a);
        d = a + r * (b - a);
    }
    0.5 * (a + b)
}

impl Data {
    /// The quasi-static strength of a mode [Pa].
    pub fn strength(&self, mode: Mode) -> f64 {
        match mode {
            Mode::Tension => self.tensile_strength,
            Mode::Compression => self.compressive_strength,
        }
    }

    /// Estimate the three times.
    pub fn calibrate(&self) -> Calibration {
        let m = &self.material;
        let e = m.youngs_modulus;
        let mut notes = Vec::new();
        let t_br = self.element_size / m.rayleigh_wave_speed();
        // Points at DIF 1 say nothing about t_inc beyond an upper bound.
        let informative: Vec<&DifPoint> = self.dif.iter().filter(|p| p.dif > 1.0 + 1e-6).collect();
        let t_inc = if informative.is_empty() {
            notes.push(
                "no DIF point above 1: the data cannot determine the incubation time; took 0 (rate-independent strength)".into(),
            );
            0.0
        } else {
            let cost = |lt: f64| -> f64 {
                let t = lt.exp();
                informative
                    .iter()
                    .map(|p| {
                        (model_dif(e, self.strength(p.mode), p.strain_rate, t).ln() - p.dif.ln())
                            .powi(2)
                    })
                    .sum()
            };
            // Bracket: each point alone inverted, widened by a decade.
            let single: Vec<f64> = informative
                .iter()
                .map(|p| {
                    let s = self.strength(p.mode);
                    if p.dif <= 2.0 {
                        2.0 * s * (p.dif - 1.0) / (e * p.strain_rate)
                    } else {
                        s * p.dif * p.dif / (2.0 * e * p.strain_rate)
                    }
                })
                .collect();
            let lo = single.iter().cloned().fold(f64::INFINITY, f64::min).ln() - 2.3;
            let hi = single.iter().cloned().fold(0.0, f64::max).ln() + 2.3;
            golden(cost, lo, hi).exp()
        };
        let dif_fit = self
            .dif
            .iter()
            .map(|p| model_dif(e, self.strength(p.mode), p.strain_rate, t_inc))
            .collect();
        let (t_rel, yield_fit) = match (self.yield_stress, self.yields.is_empty()) {
            (Some((yc, yt)), false) => {
                let alpha = (yc - yt) / (yc + yt);
                let (mut num, mut den) = (0.0, 0.0);
                for p in &self.yields {
                    let x = effective_modulus(m, alpha, self.dilatancy, p.mode) * p.strain_rate;
                    let y0 = if p.mode == Mode::Compression { yc } else { yt };
                    num += x * (p.stress - y0);
                    den += x * x;
                }
                let t = (num / den).max(0.0);
                let fit = self
                    .yields
                    .iter()
                    .map(|p| {
                        let y0 = if p.mode == Mode::Compression { yc } else { yt };
                        y0 + effective_modulus(m, alpha, self.dilatancy, p.mode) * p.strain_rate * t
                    })
                    .collect();
                (t, fit)
            }
            _ => {
                notes.push(format!(
                    "no dynamic yield points: the data cannot determine the relaxation time; took t_rel = t_inc = {:.4e} s (spec §4.6)",
                    t_inc
                ));
                (t_inc, Vec::new())
            }
        };
        Calibration {
            relaxation_time: t_rel,
            incubation_time: t_inc,
            breaking_time: t_br,
            notes,
            dif_fit,
            yield_fit,
        }
    }
}

/// A calibration with a stress-dependent incubation law (spec §4.8 B).
#[derive(Clone, Debug)]
pub struct TableCalibration {
    /// The mode whose DIF points built the law.
    pub mode: Mode,
    /// t_inc(σ_eq/σ_c).
    pub incubation: TimeLaw,
    /// t_rel(σ_int/Y) from yield points of one mode, or the constant fit.
    pub relaxation: TimeLaw,
    /// The constant-time calibration of the same data, for comparison.
    pub constant: Calibration,
    /// Per DIF point: the DIF of a homogeneous run of the element models
    /// with the law (its own mode's points reproduce the data; the other
    /// mode's are predictions).
    pub runs: Vec<Result<f64, crate::timelaw::CellError>>,
    /// One line per decision.
    pub notes: Vec<String>,
}

impl Data {
    /// The material with its fracture strengths and the given kinetics.
    pub fn material_with(&self, kinetics: Kinetics) -> Material {
        let mut m = self.material.clone();
        m.fracture = Some(mca_core::fracture::DruckerPrager {
            compressive_strength: self.compressive_strength,
            tensile_strength: self.tensile_strength,
            weibull_modulus: None,
            seed: 0,
        });
        m.kinetics = Some(kinetics);
        m
    }

    /// Build the incubation law from the DIF points of the mode with more of
    /// them (compression on a tie), and the relaxation law from the yield
    /// points of one mode if there are two or more above 1; then run a
    /// homogeneous cell at every DIF point.
    pub fn calibrate_table(&self) -> Result<TableCalibration, String> {
        use crate::timelaw::{incubation_from_dif, relaxation_from_dif, RatePoint};
        let constant = self.calibrate();
        let count = |m: Mode| self.dif.iter().filter(|p| p.mode == m).count();
        let mode = if count(Mode::Tension) > count(Mode::Compression) {
            Mode::Tension
        } else {
            Mode::Compression
        };
        let name = |m: Mode| {
            if m == Mode::Tension {
                "tension"
            } else {
                "compression"
            }
        };
        let pts: Vec<RatePoint> = self
            .dif
            .iter()
            .filter(|p| p.mode == mode)
            .map(|p| RatePoint {
                strain_rate: p.strain_rate,
                dif: p.dif,
            })
            .collect();
        let incubation =
            incubation_from_dif(&pts, self.material.youngs_modulus, self.strength(mode))
                .map_err(|e| format!("the {} DIF points: {e}", name(mode)))?;
        let mut notes = vec![format!(
            "incubation law built from the {} {} DIF points",
            pts.len(),
            name(mode)
        )];
        if self.dif.iter().any(|p| p.mode != mode) {
            notes.push(format!(
                "the {} points are predictions of that law, not fitted",
                name(if mode == Mode::Tension {
                    Mode::Compression
                } else {
                    Mode::Tension
                })
            ));
        }
        let relaxation = match self.yield_stress {
            Some((yc, yt)) => {
                let alpha = (yc - yt) / (yc + yt);
                let best = [Mode::Compression, Mode::Tension]
                    .into_iter()
                    .max_by_key(|&m| self.yields.iter().filter(|p| p.mode == m).count())
                    .unwrap();
                let y0 = if best == Mode::Compression { yc } else { yt };
                let ypts: Vec<RatePoint> = self
                    .yields
                    .iter()
                    .filter(|p| p.mode == best)
                    .map(|p| RatePoint {
                        strain_rate: p.strain_rate,
                        dif: p.stress / y0,
                    })
                    .collect();
                let e_eff = effective_modulus(&self.material, alpha, self.dilatancy, best);
                match relaxation_from_dif(&ypts, e_eff, y0) {
                    Ok(law) => {
                        notes.push(format!(
                            "relaxation law built from the {} {} yield points (steady overstress of K-DIF2 at each)",
                            ypts.len(),
                            name(best)
                        ));
                        law
                    }
                    Err(e) => {
                        notes.push(format!(
                            "the yield points give no relaxation law ({e}); took the constant fit t_rel = {:.4e} s",
                            constant.relaxation_time
                        ));
                        TimeLaw::Constant(constant.relaxation_time)
                    }
                }
            }
            None => TimeLaw::Constant(constant.relaxation_time),
        };
        let m = self.material_with(Kinetics {
            relaxation_time: TimeLaw::Constant(0.0),
            incubation_time: incubation.clone(),
            breaking_time: TimeLaw::Constant(0.0),
        });
        let runs = self
            .dif
            .iter()
            .map(|p| {
                crate::timelaw::homogeneous_dif(&m, p.mode == Mode::Compression, p.strain_rate)
            })
            .collect();
        Ok(TableCalibration {
            mode,
            incubation,
            relaxation,
            constant,
            runs,
            notes,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_closed_form_is_continuous_at_its_knee() {
        let a = model_dif(30e9, 4e6, 2.0 * 4e6 / (30e9 * 1e-5) * (1.0 - 1e-12), 1e-5);
        let b = model_dif(30e9, 4e6, 2.0 * 4e6 / (30e9 * 1e-5) * (1.0 + 1e-12), 1e-5);
        assert!((a - 2.0).abs() < 1e-9 && (b - 2.0).abs() < 1e-9);
    }
}
