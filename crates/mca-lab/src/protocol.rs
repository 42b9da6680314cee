//! Standard test protocols: what each one loads and measures, the strength
//! the element models predict for a homogeneous state under its stress path,
//! and the choice of simulated rate (spec §4.7: rates too slow to simulate
//! run at a faster rate at which inertia is still negligible, with every
//! kinetic time scaled by the same factor, since the response depends on
//! ε̇·t only).

use mca_core::Material;
use serde::Serialize;

/// A standard test.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum TestKind {
    /// Uniaxial compression between platens.
    UniaxialCompression,
    /// Uniaxial tension between bonded (glued) platens.
    UniaxialTension,
    /// Compression with a constant lateral pressure on the lateral surface.
    ConfinedCompression,
    /// Diametral compression of a disc (splitting tension).
    Brazilian,
    /// Simple shear of a periodic cell, v_x = γ̇ y.
    Shear,
    /// Split Hopkinson pressure bar: the specimen between an incident and a
    /// transmitted elastic bar, loaded by the incident pulse.
    Shpb,
}

impl TestKind {
    /// The names of the scenario key `test.kind`, in the order of [`TestKind::ALL`].
    pub const NAMES: [&'static str; 6] = [
        "uniaxial-compression",
        "uniaxial-tension",
        "confined-compression",
        "brazilian",
        "shear",
        "shpb",
    ];
    /// Every kind.
    pub const ALL: [TestKind; 6] = [
        TestKind::UniaxialCompression,
        TestKind::UniaxialTension,
        TestKind::ConfinedCompression,
        TestKind::Brazilian,
        TestKind::Shear,
        TestKind::Shpb,
    ];

    /// The kind called `name`.
    pub fn from_name(name: &str) -> Option<TestKind> {
        Self::NAMES
            .iter()
            .position(|n| *n == name)
            .map(|k| Self::ALL[k])
    }

    /// Its scenario name.
    pub fn name(self) -> &'static str {
        Self::NAMES[Self::ALL.iter().position(|k| *k == self).unwrap_or(0)]
    }

    /// Whether the platens pull (tension) rather than push.
    pub fn pulls(self) -> bool {
        self == TestKind::UniaxialTension
    }
}

/// Strength of a homogeneous state under the test's stress path as the
/// element models predict it [Pa]: the first of Drucker–Prager fracture
/// (F24) and Mises–Schleicher yield (F20, initial yield stress) that the
/// path reaches. Axial tests give the magnitude of the axial stress at
/// failure, the shear test the shear stress, the Brazilian test the tensile
/// strength. `None` if the material has neither model.
///
/// Paths (tension positive): uniaxial σ = diag(0, 0, ∓S) (the SHPB is
/// uniaxial compression); confined
/// σ = diag(−p, −p, −S) with S ≥ p, so σ_int = S − p and
/// σ_mean = −(2p + S)/3; shear σ_xy = τ, σ_int = √3 τ, σ_mean = 0. Then
/// * fracture, σ_eq = ½(ψ+1)σ_int + (3/2)(ψ−1)σ_mean = σ_c:
///   compression S = σ_c, tension S = σ_t, confined S = σ_c + p(3ψ−1)/2,
///   shear τ = 2σ_c/(√3(ψ+1));
/// * yield, σ_int + 3ασ_mean = Y: compression Y/(1−α), tension Y/(1+α),
///   confined S = (Y + p(1+2α))/(1−α), shear τ = Y/√3.
pub fn element_strength(material: &Material, kind: TestKind, pressure: f64) -> Option<f64> {
    let p = pressure;
    let s3 = 3f64.sqrt();
    let fracture = material.fracture.as_ref().map(|f| {
        let (sc, st, psi) = (f.compressive_strength, f.tensile_strength, f.psi());
        match kind {
            TestKind::UniaxialCompression | TestKind::Shpb => sc,
            TestKind::UniaxialTension | TestKind::Brazilian => st,
            TestKind::ConfinedCompression => sc + 0.5 * p * (3.0 * psi - 1.0),
            TestKind::Shear => 2.0 * sc / (s3 * (psi + 1.0)),
        }
    });
    let yielding = material.plasticity.as_ref().map(|pl| {
        let (y, a) = (pl.yield_at(0.0).0, pl.alpha);
        match kind {
            TestKind::UniaxialCompression | TestKind::Shpb => y / (1.0 - a),
            TestKind::UniaxialTension | TestKind::Brazilian => y / (1.0 + a),
            TestKind::ConfinedCompression => (y + p * (1.0 + 2.0 * a)) / (1.0 - a),
            TestKind::Shear => y / s3,
        }
    });
    match (fracture, yielding) {
        (Some(f), Some(y)) => Some(f.min(y)),
        (f, y) => f.or(y),
    }
}

/// The strain at which a test is expected to fail, from the element
/// strength: S/E for axial tests, τ/G in shear, 3σ_t/E for the diametral
/// strain of a Brazilian disc (which also takes the contact flattening).
pub fn strain_estimate(material: &Material, kind: TestKind, pressure: f64) -> Option<f64> {
    let s = element_strength(material, kind, pressure)?;
    Some(match kind {
        TestKind::Shear => s / material.shear_modulus(),
        TestKind::Brazilian => 3.0 * s / material.youngs_modulus,
        _ => s / material.youngs_modulus,
    })
}

/// The rate a test runs at, and the factor on its kinetic times.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RatePlan {
    /// Rate asked for [1/s].
    pub requested: f64,
    /// Rate simulated [1/s].
    pub simulated: f64,
    /// Factor on every kinetic time, requested/simulated (1 when direct).
    pub time_scale: f64,
    /// Wave transits of the specimen in the time to the estimated failure
    /// strain at the simulated rate.
    pub transits: f64,
}

impl RatePlan {
    /// Whether the rate is simulated with scaled times.
    pub fn scaled(&self) -> bool {
        self.time_scale != 1.0
    }
}

/// The fastest rate at which loading to the failure strain `strain` spans
/// `min_transits` transits of `transit_time` [1/s].
pub fn quasi_static_rate(strain: f64, transit_time: f64, min_transits: f64) -> f64 {
    strain / (min_transits * transit_time)
}

/// How a requested rate is run: directly if it is at least the quasi-static
/// rate (or scaling is off), else at the quasi-static rate with the kinetic
/// times scaled by requested/simulated.
pub fn plan_rate(
    requested: f64,
    strain: f64,
    transit_time: f64,
    min_transits: f64,
    scaling: bool,
) -> RatePlan {
    let qs = quasi_static_rate(strain, transit_time, min_transits);
    let simulated = if scaling && requested < qs {
        qs
    } else {
        requested
    };
    RatePlan {
        requested,
        simulated,
        time_scale: requested / simulated,
        transits: strain / simulated / transit_time,
    }
}

/// Transits of the specimen below which a kinetic time is not scaled.
pub const KEEP_TRANSITS: f64 = 2.0;

/// A kinetic time at a scaled rate: t·scale, but not below
/// min(t, [`KEEP_TRANSITS`] · T) with T one wave transit of the specimen.
///
/// Scaling keeps ε̇·t, which is what the homogeneous response depends on
/// (K-DIF1, K-DIF2). But the times also act on the fracture cascade, whose
/// own time scale (a wave crossing an element, d/c) is not scaled. A
/// sandstone cylinder run at 1 1/s directly with t_br = 0.6 µs peaked 12%
/// above the same run with t_br scaled to 0; a plane-strain tension
/// specimen at a fixed slow rate peaks 6.5%, 9.1%, 10.2% and 12.4% above its
/// t_inc = 0 strength with t_inc = 0.5, 1, 1.6 and 5 transits. So a time is
/// scaled no further than two transits, which the loading at the
/// quasi-static rate (N transits to failure) sees as a homogeneous effect of
/// at most 2/N, and a shorter time is kept.
pub fn scaled_time(t: f64, scale: f64, transit_time: f64) -> f64 {
    (t * scale).max(t.min(KEEP_TRANSITS * transit_time))
}

/// Fewer transits than this before failure and the specimen is not in
/// stress equilibrium: its strength then reflects its inertia.
pub const MIN_EQUILIBRIUM_TRANSITS: f64 = 4.0;

#[cfg(test)]
mod tests {
    use super::*;
    use mca_core::fracture::DruckerPrager;
    use mca_core::plasticity::{Hardening, Nikolaevsky};

    fn rock() -> Material {
        Material {
            name: "rock".into(),
            density: 2500.0,
            youngs_modulus: 20e9,
            poisson_ratio: 0.25,
            plasticity: Some(Nikolaevsky::from_uniaxial(
                150e6,
                15e6,
                0.1,
                Hardening::Linear { modulus: 0.0 },
            )),
            fracture: Some(DruckerPrager {
                compressive_strength: 100e6,
                tensile_strength: 10e6,
                weibull_modulus: None,
                seed: 0,
            }),
            friction: 0.5,
            kinetics: None,
        }
    }

    #[test]
    fn strengths_follow_the_closed_forms() {
        let m = rock();
        let comp = element_strength(&m, TestKind::UniaxialCompression, 0.0).unwrap();
        assert!((comp - 100e6).abs() < 1e-6, "fracture before yield: {comp}");
        let ten = element_strength(&m, TestKind::UniaxialTension, 0.0).unwrap();
        assert!((ten - 10e6).abs() < 1e-6);
        // ψ = 10: fracture rises 14.5 p; yield (Y + p(1+2α))/(1−α) with
        // α = 135/165, Y = 2·150·15/165 MPa.
        let p = 5e6;
        let conf = element_strength(&m, TestKind::ConfinedCompression, p).unwrap();
        let a = 135.0 / 165.0;
        let y = 2.0 * 150e6 * 15e6 / 165e6;
        let yield_s = (y + p * (1.0 + 2.0 * a)) / (1.0 - a);
        assert!((conf - (100e6 + 14.5 * p).min(yield_s)).abs() < 1e-3);
        // A confined strength at p = 0 is the uniaxial one.
        let c0 = element_strength(&m, TestKind::ConfinedCompression, 0.0).unwrap();
        assert!((c0 - comp).abs() < 1e-6);
    }

    #[test]
    fn slow_rates_are_scaled_and_fast_ones_run_directly() {
        let (strain, transit) = (4e-3, 8e-6);
        let qs = quasi_static_rate(strain, transit, 100.0);
        assert!((qs - 5.0).abs() < 1e-12);
        let slow = plan_rate(1e-3, strain, transit, 100.0, true);
        assert_eq!(slow.simulated, qs);
        assert!((slow.time_scale - 2e-4).abs() < 1e-15);
        assert!((slow.transits - 100.0).abs() < 1e-9);
        let fast = plan_rate(50.0, strain, transit, 100.0, true);
        assert_eq!((fast.simulated, fast.time_scale), (50.0, 1.0));
        let off = plan_rate(1e-3, strain, transit, 100.0, false);
        assert_eq!((off.simulated, off.time_scale), (1e-3, 1.0));
        assert_eq!(TestKind::from_name("brazilian"), Some(TestKind::Brazilian));
        assert_eq!(TestKind::Shear.name(), "shear");
    }
}
