//! Drucker–Prager fracture of bonded pairs.
//!
//! Source: the MCA papers of Psakhie, Shilko et al. (2013–2015), as
//! reconstructed in spec §3 (F24, F25).
//!
//! A bonded pair breaks when σ_eq ≥ σ_c, with
//! σ_eq = ½(ψ+1) σ_int + (3/2)(ψ−1) σ_mean, ψ = σ_c/σ_t,
//! evaluated on the pair tensor interpolated to the contact point,
//! σ^(ij) = (q_ji σ^i + q_ij σ^j)/r_ij (the mean of the two for equal
//! elements), after the plastic correction of the step. Uniaxial compression
//! gives σ_eq = |σ| (failure at σ_c), uniaxial tension σ_eq = ψσ (failure at
//! σ_t). Units: [Pa].

use crate::math::Sym;
use serde::{Deserialize, Serialize};

/// Element-scale strengths of the pairs of a material.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DruckerPrager {
    /// Compressive strength σ_c [Pa].
    pub compressive_strength: f64,
    /// Tensile strength σ_t [Pa], 0 < σ_t ≤ σ_c.
    pub tensile_strength: f64,
    /// Weibull modulus of the scatter of pair strengths (None: no scatter).
    pub weibull_modulus: Option<f64>,
    /// Seed of the scatter.
    pub seed: u64,
}

impl DruckerPrager {
    /// ψ = σ_c/σ_t.
    pub fn psi(&self) -> f64 {
        self.compressive_strength / self.tensile_strength
    }

    /// The equivalent stress σ_eq of a tensor (F24).
    #[inline]
    pub fn equivalent_stress(&self, s: &Sym) -> f64 {
        let psi = self.psi();
        0.5 * (psi + 1.0) * s.von_mises() + 1.5 * (psi - 1.0) * s.mean()
    }
}

/// The pair tensor at the contact point (F25).
#[inline]
pub fn pair_tensor(s_i: &Sym, s_j: &Sym, q_i: f64, q_j: f64) -> Sym {
    let r = q_i + q_j;
    s_i.scale(q_j / r).add(&s_j.scale(q_i / r))
}

/// Weibull strength factor for a uniform variate `u` ∈ (0, 1): the factors
/// have median 1, so the median pair strength is the nominal one.
pub fn weibull_factor(u: f64, modulus: f64) -> f64 {
    let u = u.clamp(1e-300, 1.0 - 1e-16);
    ((-(1.0 - u).ln()) / std::f64::consts::LN_2).powf(1.0 / modulus)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dp() -> DruckerPrager {
        DruckerPrager {
            compressive_strength: 40e6,
            tensile_strength: 4e6,
            weibull_modulus: None,
            seed: 0,
        }
    }

    #[test]
    fn uniaxial_strengths_are_recovered() {
        let d = dp();
        let c = Sym([-40e6, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let t = Sym([0.0, 4e6, 0.0, 0.0, 0.0, 0.0]);
        assert!((d.equivalent_stress(&c) - 40e6).abs() < 1e-6);
        assert!((d.equivalent_stress(&t) - 40e6).abs() < 1e-6);
    }

    #[test]
    fn weibull_median_is_one() {
        assert!((weibull_factor(0.5, 6.0) - 1.0).abs() < 1e-12);
        assert!(weibull_factor(0.9, 6.0) > 1.0 && weibull_factor(0.1, 6.0) < 1.0);
    }
}
