//! Elastic material constants and the derived coefficients of the pair law.

use crate::fracture::DruckerPrager;
use crate::plasticity::Nikolaevsky;
use serde::{Deserialize, Serialize};

/// An isotropic elastic material.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Material {
    /// Name used in outputs.
    pub name: String,
    /// Density [kg/m³].
    pub density: f64,
    /// Young's modulus [Pa].
    pub youngs_modulus: f64,
    /// Poisson's ratio [-], in (−1, 0.5).
    pub poisson_ratio: f64,
    /// Element plasticity (None: elastic elements).
    #[serde(default)]
    pub plasticity: Option<Nikolaevsky>,
    /// Fracture of bonded pairs (None: bonds never break).
    #[serde(default)]
    pub fracture: Option<DruckerPrager>,
    /// Coulomb friction coefficient μ of unbonded contacts [-].
    #[serde(default)]
    pub friction: f64,
    /// The three kinetic times (None: the quasi-static models).
    #[serde(default)]
    pub kinetics: Option<crate::kinetics::Kinetics>,
}

impl Material {
    /// Shear modulus G = E / (2(1+ν)) [Pa].
    pub fn shear_modulus(&self) -> f64 {
        self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))
    }

    /// Bulk modulus K = E / (3(1−2ν)) [Pa].
    pub fn bulk_modulus(&self) -> f64 {
        self.youngs_modulus / (3.0 * (1.0 - 2.0 * self.poisson_ratio))
    }

    /// Lamé's first parameter λ = K − 2G/3 [Pa].
    pub fn lame_lambda(&self) -> f64 {
        self.bulk_modulus() - 2.0 * self.shear_modulus() / 3.0
    }

    /// P-wave modulus K + 4G/3 [Pa].
    pub fn p_wave_modulus(&self) -> f64 {
        self.bulk_modulus() + 4.0 * self.shear_modulus() / 3.0
    }

    /// Longitudinal (P) wave speed √((K+4G/3)/ρ) [m/s].
    pub fn p_wave_speed(&self) -> f64 {
        (self.p_wave_modulus() / self.density).sqrt()
    }

    /// Shear wave speed √(G/ρ) [m/s].
    pub fn shear_wave_speed(&self) -> f64 {
        (self.shear_modulus() / self.density).sqrt()
    }

    /// Thin-bar wave speed √(E/ρ) [m/s].
    pub fn bar_wave_speed(&self) -> f64 {
        (self.youngs_modulus / self.density).sqrt()
    }

    /// Rayleigh wave speed, Viktorov's approximation c_s (0.862 + 1.14ν)/(1+ν) [m/s].
    pub fn rayleigh_wave_speed(&self) -> f64 {
        let nu = self.poisson_ratio;
        self.shear_wave_speed() * (0.862 + 1.14 * nu) / (1.0 + nu)
    }

    /// Many-body coefficient D = λ/K = 1 − 2G/(3K) = 3ν/(1+ν) (spec F10, U1).
    pub fn many_body_coefficient(&self) -> f64 {
        1.0 - 2.0 * self.shear_modulus() / (3.0 * self.bulk_modulus())
    }

    /// The constants the pair law reads in its inner loop.
    pub fn elastic(&self) -> ElasticConstants {
        ElasticConstants {
            g: self.shear_modulus(),
            k: self.bulk_modulus(),
            d: self.many_body_coefficient(),
            nu: self.poisson_ratio,
            contact_modulus: self.p_wave_modulus(),
            friction: self.friction,
        }
    }
}

/// Derived elastic constants, one set per material, read by the pair law.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ElasticConstants {
    /// Shear modulus G [Pa].
    pub g: f64,
    /// Bulk modulus K [Pa].
    pub k: f64,
    /// Many-body coefficient D = 1 − 2G/(3K) [-].
    pub d: f64,
    /// Poisson's ratio [-] (the plane-strain σ_zz rule needs it).
    pub nu: f64,
    /// Normal stiffness of an unbonded contact, E_c = 2G + λ [Pa] (spec §1.11).
    pub contact_modulus: f64,
    /// Coulomb friction coefficient of contacts [-].
    pub friction: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(nu: f64) -> Material {
        Material {
            name: "t".into(),
            density: 2500.0,
            youngs_modulus: 30e9,
            poisson_ratio: nu,
            plasticity: None,
            fracture: None,
            friction: 0.0,
            kinetics: None,
        }
    }

    #[test]
    fn many_body_coefficient_is_lambda_over_k() {
        for nu in [0.0, 0.2, 0.3, 0.45] {
            let mat = m(nu);
            let d = mat.many_body_coefficient();
            assert!((d - 3.0 * nu / (1.0 + nu)).abs() < 1e-14);
            assert!((d - mat.lame_lambda() / mat.bulk_modulus()).abs() < 1e-14);
        }
    }
}
