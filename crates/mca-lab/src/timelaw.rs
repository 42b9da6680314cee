//! Stress-dependent kinetic times built from a measured strength–rate curve
//! (spec §4.8 B; docs/model.md, "Time laws").
//!
//! With a law t_inc(x), x = σ_eq/σ_c, a pair nucleates when the window of
//! K2 with the length at the current ratio reaches 1:
//!
//! χ(t) = (1/t_inc(x(t))) ∫_{t−t_inc(x(t))}^{t} x ds ≥ 1.
//!
//! A constant law is K2 itself. Under homogeneous loading at a constant
//! rate, x = t/t_c with t_c = σ_s/(E ε̇) the time the stress takes to reach
//! the quasi-static strength σ_s of the mode, so
//!
//! χ(x) = x − t_inc(x)/(2t_c) while t_inc(x) ≤ x t_c, x² t_c/(2 t_inc(x)) above,
//!
//! and the DIF is the first x with χ(x) = 1 ([`dif_linear`]). For a law whose
//! times do not increase with stress, χ grows with x, so each measured
//! point (ε̇_k, DIF_k) fixes the time at its own ratio by K-DIF1 inverted,
//! t_k = 2(DIF_k − 1) t_c,k while DIF_k ≤ 2 and DIF_k² t_c,k/2 above
//! ([`incubation_from_dif`]), whatever the other points are: time counts
//! from the moment σ_eq first reaches σ_c, and DIF_k − 1 = t_k/(2t_c,k) is
//! half the time the window of length t_k spends above σ_c.

use mca_core::kinetics::TimeLaw;
use mca_core::{Lattice, Material, Shape, Simulation, Specimen, SpecimenSpec};

/// A (strain rate, DIF) point of a measured curve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RatePoint {
    /// Strain rate [1/s].
    pub strain_rate: f64,
    /// Dynamic strength over quasi-static strength [-].
    pub dif: f64,
}

/// Why a DIF table cannot give a time law.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LawError {
    /// Fewer than two points.
    #[error("has {0} point(s); a table law needs at least two")]
    TooFew(usize),
    /// A rate that is not positive.
    #[error("strain rate {0} 1/s must be positive")]
    Rate(f64),
    /// Two points at one rate.
    #[error("has two points at the strain rate {0} 1/s")]
    SameRate(f64),
    /// The DIF at the highest rate is below 1.
    #[error("DIF {dif} at the highest rate {rate} 1/s is below 1: the data show no strength increase to build a law from")]
    NoRise {
        /// The highest rate [1/s].
        rate: f64,
        /// Its DIF.
        dif: f64,
    },
    /// Fewer than two points above DIF 1.
    #[error("has {0} point(s) with DIF above 1; a table law needs at least two")]
    TooFewRising(usize),
    /// DIF not increasing with rate.
    #[error("DIF {dif} at {rate} 1/s is not above the DIF {before} at the lower rate before it; the DIF must increase with rate")]
    Decreasing {
        /// Rate [1/s].
        rate: f64,
        /// Its DIF.
        dif: f64,
        /// DIF at the rate before.
        before: f64,
    },
    /// A rise steeper than any time law that does not grow with stress.
    #[error("DIF {dif} at {rate} 1/s needs the time {time:.4e} s, above the {before:.4e} s of the point below it: the DIF rises faster than a law whose times do not increase with stress allows (keeping {before:.4e} s gives {reach:.4} there)")]
    TooSteep {
        /// Rate [1/s].
        rate: f64,
        /// Its DIF.
        dif: f64,
        /// The time the point needs [s].
        time: f64,
        /// The time at the point below [s].
        before: f64,
        /// The DIF the time below gives at this rate.
        reach: f64,
    },
}

/// χ at ratio `x` under linear loading with t_c.
fn chi_linear(law: &TimeLaw, x: f64, t_c: f64) -> f64 {
    let t = law.time(x);
    if t <= x * t_c {
        x - t / (2.0 * t_c)
    } else {
        x * x * t_c / (2.0 * t)
    }
}

/// The ratio σ/σ_s at nucleation under homogeneous loading at a constant
/// rate, with t_c = σ_s/(E ε̇) the time to reach σ_s (the model's DIF of
/// the element criterion). Infinite if the law gives none below 10⁶.
pub fn dif_linear(law: &TimeLaw, t_c: f64) -> f64 {
    if law.max_time() <= 0.0 {
        return 1.0;
    }
    let chi = |x: f64| chi_linear(law, x, t_c);
    // Scan up from 1 for the first crossing, then bisect.
    let (mut lo, mut hi) = (1.0, 1.0);
    while chi(hi) < 1.0 {
        lo = hi;
        hi *= 1.002;
        if hi > 1e6 {
            return f64::INFINITY;
        }
    }
    if hi == 1.0 {
        return 1.0;
    }
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if chi(mid) < 1.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The time t_c = σ_s/(E ε̇) of a rate.
pub fn time_to_strength(young: f64, strength: f64, rate: f64) -> f64 {
    strength / (young * rate)
}

/// Check a DIF table and sort it by rate.
fn sorted(points: &[RatePoint]) -> Result<Vec<RatePoint>, LawError> {
    if points.len() < 2 {
        return Err(LawError::TooFew(points.len()));
    }
    let mut p = points.to_vec();
    for q in &p {
        if !(q.strain_rate.is_finite() && q.strain_rate > 0.0) {
            return Err(LawError::Rate(q.strain_rate));
        }
    }
    p.sort_by(|a, b| a.strain_rate.total_cmp(&b.strain_rate));
    for w in p.windows(2) {
        if w[1].strain_rate == w[0].strain_rate {
            return Err(LawError::SameRate(w[0].strain_rate));
        }
    }
    let last = p[p.len() - 1];
    if last.dif.is_nan() || last.dif < 1.0 {
        return Err(LawError::NoRise {
            rate: last.strain_rate,
            dif: last.dif,
        });
    }
    Ok(p)
}

/// Points with a DIF below this above 1 carry no information on the time
/// beyond an upper bound: they are not made knots, only reported.
pub const FLAT_DIF: f64 = 1e-3;

/// The knots (DIFₖ, tₖ) of a law from a DIF table, with `time` the time a
/// point needs and `reach` the DIF a time gives at a point: sorted by rate,
/// points within [`FLAT_DIF`] of 1 left out, and refused if fewer than two
/// remain, if the DIF falls, or if a time would grow with stress.
fn knots(
    points: &[RatePoint],
    time: impl Fn(&RatePoint) -> f64,
    reach: impl Fn(&RatePoint, f64) -> f64,
) -> Result<TimeLaw, LawError> {
    let rising: Vec<RatePoint> = sorted(points)?
        .into_iter()
        .filter(|q| q.dif > 1.0 + FLAT_DIF)
        .collect();
    if rising.len() < 2 {
        return Err(LawError::TooFewRising(rising.len()));
    }
    let mut ratio: Vec<f64> = Vec::new();
    let mut times: Vec<f64> = Vec::new();
    for q in &rising {
        let t = time(q);
        if let (Some(&d), Some(&before)) = (ratio.last(), times.last()) {
            if q.dif <= d {
                return Err(LawError::Decreasing {
                    rate: q.strain_rate,
                    dif: q.dif,
                    before: d,
                });
            }
            if t > before {
                return Err(LawError::TooSteep {
                    rate: q.strain_rate,
                    dif: q.dif,
                    time: t,
                    before,
                    reach: reach(q, before),
                });
            }
        }
        ratio.push(q.dif);
        times.push(t);
    }
    Ok(TimeLaw::Table { ratio, time: times })
}

/// The incubation law t_inc(σ_eq/σ_c) that reproduces a DIF table of one
/// mode under homogeneous constant-rate loading, for Young's modulus
/// `young` and the mode's quasi-static strength `strength`: K-DIF1
/// inverted at each point. Points with DIF within [`FLAT_DIF`] of 1 are
/// left out of the knots.
pub fn incubation_from_dif(
    points: &[RatePoint],
    young: f64,
    strength: f64,
) -> Result<TimeLaw, LawError> {
    let t_c = |q: &RatePoint| time_to_strength(young, strength, q.strain_rate);
    knots(
        points,
        |q| {
            if q.dif <= 2.0 {
                2.0 * (q.dif - 1.0) * t_c(q)
            } else {
                q.dif * q.dif * t_c(q) / 2.0
            }
        },
        |q, t| dif_linear(&TimeLaw::Constant(t), t_c(q)),
    )
}

/// The relaxation law t_rel(σ_int/Y) from dynamic yield DIFs Y_dyn/Y of one
/// mode, by the steady overstress of K-DIF2 point by point:
/// t_rel(Y_dyn/Y) = (Y_dyn − Y)/(E_eff ε̇), with `yield_stress` the mode's
/// quasi-static uniaxial yield and `effective_modulus` its E_eff.
pub fn relaxation_from_dif(
    points: &[RatePoint],
    effective_modulus: f64,
    yield_stress: f64,
) -> Result<TimeLaw, LawError> {
    knots(
        points,
        |q| (q.dif - 1.0) * yield_stress / (effective_modulus * q.strain_rate),
        |q, t| 1.0 + effective_modulus * q.strain_rate * t / yield_stress,
    )
}

/// The time of nucleation under a history of the ratio x(t) = σ_eq/σ_c
/// (zero before t = 0), by marching the criterion on a grid of step `dt`
/// up to `t_end`; None if it does not nucleate.
pub fn nucleation_time(law: &TimeLaw, x: impl Fn(f64) -> f64, t_end: f64, dt: f64) -> Option<f64> {
    if law.max_time() <= 0.0 {
        return (0..=((t_end / dt).ceil() as usize))
            .map(|n| n as f64 * dt)
            .find(|&t| x(t) >= 1.0);
    }
    // G = ∫ x dt at the grid points.
    let mut g = vec![0.0f64];
    let mut chi_prev = 0.0;
    let steps = (t_end / dt).ceil() as usize;
    for n in 0..steps {
        let (ta, tb) = (n as f64 * dt, (n + 1) as f64 * dt);
        let xb = x(tb).max(0.0);
        g.push(g[n] + 0.5 * (x(ta).max(0.0) + xb) * dt);
        // G at t − t_inc(x), linear between grid points (0 before the start).
        let len = law.time(xb);
        let start = (tb - len) / dt;
        let gw = if start <= 0.0 {
            0.0
        } else {
            let k = start.floor() as usize;
            let f = start - k as f64;
            g[k] + f * (g[k + 1] - g[k])
        };
        let chi = (g[n + 1] - gw) / len;
        if chi >= 1.0 {
            let f = ((1.0 - chi_prev) / (chi - chi_prev)).clamp(0.0, 1.0);
            return Some(ta + f * dt);
        }
        chi_prev = chi;
    }
    None
}

/// A trapezoidal pulse of the ratio: rise over `rise`, hold at `peak`,
/// fall over `rise`, lasting `duration` in all.
pub fn trapezoid(peak: f64, rise: f64, duration: f64) -> impl Fn(f64) -> f64 {
    move |t: f64| {
        if t <= 0.0 || t >= duration {
            0.0
        } else if t < rise {
            peak * t / rise
        } else if t > duration - rise {
            peak * (duration - t) / rise
        } else {
            peak
        }
    }
}

/// The smallest peak ratio of a trapezoidal pulse (rise = fall = a quarter
/// of the duration) that nucleates a crack: the model's strength against
/// pulse duration.
pub fn pulse_threshold(law: &TimeLaw, duration: f64) -> f64 {
    let rise = 0.25 * duration;
    let dt = (duration / 4000.0).min(law.min_time().max(1e-30) / 40.0);
    let breaks =
        |peak: f64| nucleation_time(law, trapezoid(peak, rise, duration), duration, dt).is_some();
    let (mut lo, mut hi) = (1.0, 2.0);
    while !breaks(hi) {
        lo = hi;
        hi *= 2.0;
        if hi > 1e6 {
            return f64::INFINITY;
        }
    }
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if breaks(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Steps a homogeneous run takes at least to reach nucleation, and the
/// steps per incubation time at the ratios it visits.
const CELL_STEPS: f64 = 2000.0;
const STEPS_PER_TIME: f64 = 40.0;

/// Why a homogeneous run gave no strength.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CellError {
    /// The material has no fracture model.
    #[error("the material has no fracture model")]
    NoFracture,
    /// The cell could not be built.
    #[error("the homogeneous cell could not be built: {0}")]
    Build(String),
    /// No bond nucleated within the step budget.
    #[error("no bond nucleated within {0} steps")]
    NoNucleation(u64),
}

/// The DIF of a homogeneous run: a periodic fcc cell of `material`'s
/// elastic constants, fracture and incubation law, in uniaxial stress
/// (lateral stresses held at zero) at the axial strain rate `rate` in
/// compression or tension, loaded until the first bond nucleates; returns
/// σ_eq/σ_c at nucleation, which is σ/σ_s of the mode. Relaxation and
/// breaking are left out: they do not act before the first nucleation in
/// an elastic cell. The element size is chosen so that the time step
/// resolves the incubation times the run visits and nucleation takes at
/// least [`CELL_STEPS`] steps; a homogeneous cell has no length scale, so
/// the size does not change the result.
pub fn homogeneous_dif(
    material: &Material,
    compression: bool,
    rate: f64,
) -> Result<f64, CellError> {
    let dp = material.fracture.as_ref().ok_or(CellError::NoFracture)?;
    let law = material
        .kinetics
        .as_ref()
        .map(|k| k.incubation_time.clone())
        .unwrap_or(TimeLaw::Constant(0.0));
    let strength = if compression {
        dp.compressive_strength
    } else {
        dp.tensile_strength
    };
    let t_c = time_to_strength(material.youngs_modulus, strength, rate);
    let expect = dif_linear(&law, t_c).min(1e3);
    let visited = law.time(expect);
    let mut dt = expect * t_c / CELL_STEPS;
    if visited > 0.0 {
        dt = dt.min(visited / STEPS_PER_TIME);
    }
    let kappa = 0.15;
    let d = dt * material.p_wave_speed() / kappa;
    let mut m = material.clone();
    m.plasticity = None;
    m.fracture = Some(mca_core::fracture::DruckerPrager {
        weibull_modulus: None,
        ..dp.clone()
    });
    m.kinetics = Some(mca_core::kinetics::Kinetics {
        relaxation_time: TimeLaw::Constant(0.0),
        incubation_time: law,
        breaking_time: TimeLaw::Constant(0.0),
    });
    let spec = Specimen::build(&SpecimenSpec {
        lattice: Lattice::Fcc,
        element_size: d,
        shape: Shape::Box {
            size: glam::DVec3::splat(4.3 * d),
        },
        jitter: 0.0,
        seed: 1,
        periodic: [true; 3],
    })
    .map_err(|e| CellError::Build(e.to_string()))?;
    let n = spec.positions.len();
    let mut s = Simulation::new(&spec, vec![m], vec![0; n], kappa)
        .map_err(|e| CellError::Build(e.to_string()))?;
    s.cell.stress_control = [None, Some(0.0), Some(0.0)];
    s.cell.control_time = s.dt;
    s.cell.control_modulus = s.materials[0].p_wave_modulus();
    let signed = if compression { -rate } else { rate };
    s.cell.velocity_gradient = glam::DMat3::from_diagonal(glam::DVec3::new(signed, 0.0, 0.0));
    s.cell.ramp = 0.0;
    let budget = (20.0 * CELL_STEPS) as u64 + (expect * t_c / s.dt * 4.0) as u64;
    while s.steps < budget {
        s.step();
        if let Some(ev) = s.events.first() {
            return Ok(ev.sigma_eq / dp.compressive_strength);
        }
    }
    Err(CellError::NoNucleation(budget))
}

#[cfg(test)]
mod tests {
    use super::*;
    use mca_core::kinetics::incubation::nucleation_stress;

    #[test]
    fn a_constant_law_gives_the_closed_form() {
        let t = 1e-5;
        for tc in [1e-7, 1e-6, 5e-6, 2e-5, 1e-3] {
            let got = dif_linear(&TimeLaw::Constant(t), tc);
            let want = nucleation_stress(1.0, 1.0 / tc, t);
            assert!((got / want - 1.0).abs() < 1e-9, "t_c {tc}: {got} vs {want}");
        }
    }

    #[test]
    fn a_flat_table_is_the_constant_law() {
        let law = TimeLaw::table(vec![1.2, 3.0], vec![1e-5, 1e-5]).unwrap();
        for tc in [1e-7, 3e-6, 1e-4] {
            let a = dif_linear(&law, tc);
            let b = dif_linear(&TimeLaw::Constant(1e-5), tc);
            assert!((a / b - 1.0).abs() < 1e-12, "{a} vs {b}");
        }
    }

    #[test]
    fn the_grid_march_agrees_with_the_closed_form() {
        let law = TimeLaw::table(vec![1.05, 1.3, 2.0], vec![4e-5, 1e-5, 2e-6]).unwrap();
        for tc in [2e-6, 2e-5, 2e-4] {
            let want = dif_linear(&law, tc);
            let t = nucleation_time(&law, |t| t / tc, 10.0 * want * tc, tc / 20000.0).unwrap();
            assert!(
                (t / tc / want - 1.0).abs() < 2e-3,
                "t_c {tc}: {} vs {want}",
                t / tc
            );
        }
    }

    #[test]
    fn the_inversion_reproduces_its_table() {
        // A log-linear DIF curve, gentler than √.
        let pts: Vec<RatePoint> = [1.0, 10.0, 100.0, 1000.0]
            .iter()
            .zip([1.05, 1.25, 1.6, 2.3])
            .map(|(&r, d)| RatePoint {
                strain_rate: r,
                dif: d,
            })
            .collect();
        let (e, s) = (15e9, 60e6);
        let law = incubation_from_dif(&pts, e, s).unwrap();
        for p in &pts {
            let got = dif_linear(&law, time_to_strength(e, s, p.strain_rate));
            assert!((got / p.dif - 1.0).abs() < 1e-6, "{p:?}: {got}");
        }
        // Its times fall with stress.
        let TimeLaw::Table { time, .. } = &law else {
            panic!()
        };
        assert!(time.windows(2).all(|w| w[1] < w[0]), "{time:?}");
    }

    #[test]
    fn bad_tables_are_refused() {
        let p = |r: f64, d: f64| RatePoint {
            strain_rate: r,
            dif: d,
        };
        let e = |v: &[RatePoint]| incubation_from_dif(v, 30e9, 4e6).unwrap_err().to_string();
        assert_eq!(
            e(&[p(1.0, 1.2)]),
            "has 1 point(s); a table law needs at least two"
        );
        assert!(e(&[p(1.0, 1.2), p(10.0, 0.9)])
            .starts_with("DIF 0.9 at the highest rate 10 1/s is below 1"));
        assert!(e(&[p(1.0, 1.5), p(10.0, 1.4)])
            .starts_with("DIF 1.4 at 10 1/s is not above the DIF 1.5"));
        // A jump from 1.01 to 3 over a decade needs a time that grows.
        assert!(e(&[p(1.0, 1.01), p(10.0, 3.0)]).starts_with("DIF 3 at 10 1/s needs the time"));
        assert!(e(&[p(1.0, 1.2), p(-1.0, 1.4)]).starts_with("strain rate -1 1/s must be positive"));
    }
}
