//! Nikolaevsky's non-associated plasticity with the Mises–Schleicher yield
//! criterion, returned to the surface by the modified Wilkins scheme.
//!
//! Source: the quasi-static element model of Grigoriev et al. (PNRPU
//! Mechanics Bulletin 2017; IJIE 2019), as reconstructed in spec §2
//! (F20–F23).
//!
//! * Yield function (F20): Φ = σ_int + 3α σ_mean − Y(ε^p), with σ_int the
//!   von Mises stress, σ_mean = tr σ / 3 (tension positive), α ∈ [0, 1).
//!   Uniaxial yield: compression Y/(1−α), tension Y/(1+α); conversely
//!   α = (Y_c − Y_t)/(Y_c + Y_t), Y = 2 Y_c Y_t/(Y_c + Y_t).
//! * Plastic potential (F21): g = σ_int + Λ σ_mean, so Δe^p = Δλ (3/2) s/σ_int
//!   and Δθ^p = Λ Δλ with Δλ = Δε^p_int; the flow is non-associated when
//!   Λ ≠ 3α.
//! * Return (F22): Δλ = Φ* / (3G + 3αKΛ + H), the deviator scaled by
//!   M = 1 − 3GΔλ/σ*_int and the mean shifted to σ*_mean − KΛΔλ; at the
//!   apex (M < 0) the deviator is removed and σ_mean = Y/(3α), a tension
//!   cut-off with Δε^p_int = σ*_int/(3G), Δθ^p = (σ*_mean − σ_mean)/K.
//!
//! Units: stresses and moduli [Pa], strains [-].

use crate::math::Sym;
use serde::{Deserialize, Serialize};

/// Hardening (or softening) of the yield stress with ε^p_int.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Hardening {
    /// Y = Y₀ + H ε^p (H < 0 softens; Y never drops below 0).
    Linear {
        /// Slope H [Pa].
        modulus: f64,
    },
    /// Piecewise linear Y(ε^p) through the points, constant beyond the last.
    /// The first plastic strain must be 0 and the strains must increase.
    Table {
        /// Plastic strains [-].
        plastic_strain: Vec<f64>,
        /// Yield stresses Y [Pa] at those strains.
        yield_stress: Vec<f64>,
    },
}

/// Parameters of the Nikolaevsky model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Nikolaevsky {
    /// Initial yield stress Y₀ [Pa] (ignored for a table, which starts it).
    pub yield_stress: f64,
    /// Internal friction coefficient α [-], 0 ≤ α < 1.
    pub alpha: f64,
    /// Dilatancy coefficient Λ = Δθ^p/Δε^p_int [-].
    pub dilatancy: f64,
    /// Hardening law.
    pub hardening: Hardening,
}

/// The outcome of a return to the yield surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Return {
    /// Factor on the deviator, M ∈ [0, 1].
    pub m: f64,
    /// Mean stress after the return [Pa].
    pub mean: f64,
    /// Increment of the equivalent plastic strain Δε^p_int [-].
    pub dlambda: f64,
    /// Increment of the plastic volumetric strain Δθ^p [-].
    pub dtheta: f64,
}

impl Nikolaevsky {
    /// Parameters from the uniaxial yield stresses in compression and tension
    /// (both positive, Y_c ≥ Y_t).
    pub fn from_uniaxial(yc: f64, yt: f64, dilatancy: f64, hardening: Hardening) -> Self {
        Nikolaevsky {
            yield_stress: 2.0 * yc * yt / (yc + yt),
            alpha: (yc - yt) / (yc + yt),
            dilatancy,
            hardening,
        }
    }

    /// Yield stress Y and its slope H at plastic strain `ep`.
    pub fn yield_at(&self, ep: f64) -> (f64, f64) {
        match &self.hardening {
            Hardening::Linear { modulus } => {
                let y = self.yield_stress + modulus * ep;
                if y > 0.0 {
                    (y, *modulus)
                } else {
                    (0.0, 0.0)
                }
            }
            Hardening::Table {
                plastic_strain: e,
                yield_stress: y,
            } => {
                if e.len() < 2 || ep >= e[e.len() - 1] {
                    return (*y.last().unwrap_or(&self.yield_stress), 0.0);
                }
                let k = e.partition_point(|v| *v <= ep).clamp(1, e.len() - 1);
                let h = (y[k] - y[k - 1]) / (e[k] - e[k - 1]);
                (y[k - 1] + h * (ep - e[k - 1]), h)
            }
        }
    }

    /// Yield function Φ of a stress at plastic strain `ep`.
    pub fn yield_function(&self, s: &Sym, ep: f64) -> f64 {
        s.von_mises() + 3.0 * self.alpha * s.mean() - self.yield_at(ep).0
    }

    /// Return a trial stress to the surface (F22); `None` if it is inside.
    /// `g`, `k` are the element's shear and bulk moduli.
    pub fn return_map(&self, trial: &Sym, ep: f64, g: f64, k: f64) -> Option<Return> {
        let s_int = trial.von_mises();
        let mean = trial.mean();
        let (y, h) = self.yield_at(ep);
        let phi = s_int + 3.0 * self.alpha * mean - y;
        if phi <= 0.0 {
            return None;
        }
        let lam = self.dilatancy;
        let dl = phi / (3.0 * g + 3.0 * self.alpha * k * lam + h);
        let m = if s_int > 0.0 {
            1.0 - 3.0 * g * dl / s_int
        } else {
            -1.0
        };
        if m >= 0.0 && dl > 0.0 {
            return Some(Return {
                m,
                mean: mean - k * lam * dl,
                dlambda: dl,
                dtheta: lam * dl,
            });
        }
        // Apex: remove the deviator and cut the mean stress off at the tip.
        let tip = if self.alpha > 0.0 {
            y / (3.0 * self.alpha)
        } else {
            mean.min(y)
        };
        let new_mean = mean.min(tip);
        Some(Return {
            m: 0.0,
            mean: new_mean,
            dlambda: s_int / (3.0 * g),
            dtheta: (mean - new_mean) / k,
        })
    }
}

impl Nikolaevsky {
    /// The kinetic return of spec K1 (ramp-exact form): the overstress
    /// relaxes over t_rel instead of vanishing. `phi_prev` is the overstress
    /// left after the previous step and `h` gives Δt/t_rel at a ratio σ_int/Y
    /// (the trial's is used). Returns the return
    /// (None if there is no flow this step) and the overstress left.
    pub fn relaxed_return(
        &self,
        trial: &Sym,
        ep: f64,
        g: f64,
        k: f64,
        phi_prev: f64,
        h: impl Fn(f64) -> f64,
    ) -> (Option<Return>, f64) {
        let s_int = trial.von_mises();
        let mean = trial.mean();
        let (y, hard) = self.yield_at(ep);
        let phi = s_int + 3.0 * self.alpha * mean - y;
        if phi <= 0.0 {
            return (None, 0.0);
        }
        // h = Δt/t_rel at the trial's ratio σ_int/Y (Mises–Schleicher).
        let h = h((phi + y) / y);
        let left = crate::kinetics::relaxation::overstress(phi_prev.min(phi), phi, h);
        let lam = self.dilatancy;
        let dl = (phi - left) / (3.0 * g + 3.0 * self.alpha * k * lam + hard);
        if dl <= 0.0 || s_int <= 0.0 {
            return (None, phi);
        }
        let m = (1.0 - 3.0 * g * dl / s_int).max(0.0);
        (
            Some(Return {
                m,
                mean: mean - k * lam * dl,
                dlambda: dl,
                dtheta: lam * dl,
            }),
            left,
        )
    }
}

/// Apply a return to a trial tensor: σ' = σ'_mean I + M s*.
pub fn corrected(trial: &Sym, r: &Return) -> Sym {
    trial.deviator().scale(r.m).add(&Sym::iso(r.mean))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(alpha: f64, lam: f64) -> Nikolaevsky {
        Nikolaevsky {
            yield_stress: 10e6,
            alpha,
            dilatancy: lam,
            hardening: Hardening::Linear { modulus: 0.0 },
        }
    }

    #[test]
    fn uniaxial_yields_follow_the_mapping() {
        let m = Nikolaevsky::from_uniaxial(30e6, 10e6, 0.1, Hardening::Linear { modulus: 0.0 });
        let c = Sym([-30e6, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let t = Sym([10e6, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(m.yield_function(&c, 0.0).abs() < 1e-6);
        assert!(m.yield_function(&t, 0.0).abs() < 1e-6);
        assert!((m.yield_stress / (1.0 - m.alpha) - 30e6).abs() < 1e-6);
    }

    #[test]
    fn return_lands_on_the_surface_with_the_dilatancy_ratio() {
        let m = model(0.3, 0.2);
        let (g, k) = (12e9, 16e9);
        let trial = Sym([-40e6, -5e6, 2e6, 3e6, 0.0, -1e6]);
        let r = m.return_map(&trial, 0.0, g, k).unwrap();
        let s = corrected(&trial, &r);
        assert!(m.yield_function(&s, r.dlambda).abs() < 1e-6 * 10e6);
        assert!((r.dtheta / r.dlambda - 0.2).abs() < 1e-12);
        // Consistency: the deviator shrank by 3GΔλ in σ_int.
        assert!((trial.von_mises() - s.von_mises() - 3.0 * g * r.dlambda).abs() < 1e-3);
    }

    #[test]
    fn table_hardening_interpolates() {
        let m = Nikolaevsky {
            hardening: Hardening::Table {
                plastic_strain: vec![0.0, 0.01, 0.02],
                yield_stress: vec![10e6, 12e6, 11e6],
            },
            ..model(0.0, 0.0)
        };
        assert_eq!(m.yield_at(0.005), (11e6, 2e8));
        assert_eq!(m.yield_at(0.015).0, 11.5e6);
        assert_eq!(m.yield_at(0.5), (11e6, 0.0));
    }

    #[test]
    fn apex_is_a_tension_cut_off() {
        let m = model(0.3, 0.0);
        let trial = Sym::iso(50e6);
        let r = m.return_map(&trial, 0.0, 12e9, 16e9).unwrap();
        assert_eq!(r.m, 0.0);
        assert!((r.mean - 10e6 / 0.9).abs() < 1e-6);
    }
}
