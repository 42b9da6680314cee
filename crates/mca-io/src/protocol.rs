//! The `[test]` section: a standard test protocol turned into driven
//! platens, surface pressures or a loaded periodic cell, with the
//! measurements and the end of the run that go with it.

use crate::scenario::{Checker, Quantity, TestSection};
use crate::units::Dim;
use glam::{DMat3, DVec3};
use mca_core::loading::{Driver, Group, Selection, SurfaceLoad};
use mca_core::{Axis, Dimension, Material, Shape, Simulation, Specimen};
use mca_lab::protocol::{RatePlan, TestKind};
use mca_lab::Measures;
use toml::Spanned;

/// Default post-peak drop at which a test stops.
pub const DEFAULT_STOP_DROP: f64 = 0.5;
/// Default number of wave transits that makes a loading quasi-static.
pub const DEFAULT_MIN_TRANSITS: f64 = 100.0;
/// Default maximum strain, in estimated failure strains.
pub const MAX_STRAIN_FACTOR: f64 = 4.0;
/// Half-angle of the loaded arc of a Brazilian disc by default [degrees].
pub const BRAZILIAN_ARC_DEGREES: f64 = 15.0;

/// The `[test]` section, validated.
#[derive(Clone, Debug)]
pub struct TestParams {
    /// The protocol.
    pub kind: TestKind,
    /// Rate asked for in the file [1/s].
    pub strain_rate: Option<f64>,
    /// Loading axis, if given.
    pub axis: Option<Axis>,
    /// Platens bonded (lateral motion locked) rather than free-slip.
    pub bonded: bool,
    /// Driven layer thickness, if given [m].
    pub platen_depth: Option<f64>,
    /// Confining pressure [Pa].
    pub pressure: f64,
    /// Ramp time, if given [s].
    pub ramp: Option<f64>,
    /// Post-peak drop fraction at which to stop (0: never).
    pub stop_drop: f64,
    /// Largest strain, if given.
    pub max_strain: Option<f64>,
    /// Rates of a sweep [1/s].
    pub rates: Vec<f64>,
    /// Quasi-static reference rate of the DIF [1/s].
    pub reference_rate: Option<f64>,
    /// Scale slow rates.
    pub time_scaling: bool,
    /// Transits that make a loading quasi-static.
    pub min_transits: f64,
    /// Elements across the width.
    pub resolution: Option<f64>,
    /// The bars and the pulse of an SHPB test.
    pub shpb: Option<ShpbParams>,
}

/// The bars, the pulse and the sweep of an SHPB test, validated.
#[derive(Clone, Debug)]
pub struct ShpbParams {
    /// The incident bar.
    pub incident: mca_lab::shpb::Bar,
    /// The transmitted bar.
    pub transmitted: mca_lab::shpb::Bar,
    /// The pulse; a striker's velocity is 0 until the run's is known.
    pub pulse: mca_lab::shpb::Pulse,
    /// The striker's velocity as given in the file [m/s].
    pub velocity: Option<f64>,
    /// Striker velocities of a sweep [m/s].
    pub velocities: Vec<f64>,
    /// Simulated time, if given [s].
    pub duration: Option<f64>,
    /// Quasi-static strength of the DIF, if given [Pa].
    pub reference_strength: Option<f64>,
}

/// What a test resolved to; reported by `mca check` and in summary.json.
#[derive(Clone, Debug)]
pub struct TestSetup {
    /// The validated section.
    pub params: TestParams,
    /// The rate run and the factor on the kinetic times.
    pub rate: RatePlan,
    /// Estimated failure strain (from the element strength).
    pub strain_estimate: f64,
    /// One P-wave transit of the specimen along the loading axis [s].
    pub transit_time: f64,
    /// Ramp time used [s].
    pub ramp: f64,
    /// Strain at which the run stops at the latest.
    pub max_strain: f64,
    /// What was adjusted and why.
    pub notes: Vec<String>,
    /// The material's kinetic times as given, before any scaling.
    pub kinetics: Option<mca_core::kinetics::Kinetics>,
    /// The bars of an SHPB test, coupled to the built specimen.
    pub shpb: Option<ShpbRun>,
}

/// An SHPB test coupled to its specimen.
#[derive(Clone, Debug)]
pub struct ShpbRun {
    /// What the run loop needs.
    pub setup: mca_lab::shpb::Setup,
    /// Simulated time after the incident front reaches the specimen [s].
    pub duration: f64,
    /// k Δt / Z of the incident and transmitted bars (the explicit coupling
    /// is stable below 2; refused from 1).
    pub coupling: [f64; 2],
    /// P-wave impedance of the specimen ρ C_p A_s [kg/s].
    pub specimen_impedance: f64,
}

/// The warning for a rate at which the specimen fails after fewer than
/// [`MIN_EQUILIBRIUM_TRANSITS`](mca_lab::protocol::MIN_EQUILIBRIUM_TRANSITS)
/// wave transits, if it does.
pub fn inertia_warning(rate: f64, transits: f64) -> Option<String> {
    let min = mca_lab::protocol::MIN_EQUILIBRIUM_TRANSITS;
    (transits < min).then(|| {
        format!(
            "warning: at {} the specimen fails after about {transits:.1} wave transits (fewer than {min:.0}): it cannot reach stress equilibrium, so its strength reflects its inertia",
            crate::units::format_quantity(rate, Dim::Rate)
        )
    })
}

impl TestSetup {
    /// The time at which the platens have strained the specimen by
    /// `strain` at the simulated rate ε̇ [s]. The platen speed follows the
    /// sine ramp of [`mca_core::loading::ramp_factor`], so the strain is
    /// ε̇ (2 t_r/π)(1 − cos(π t/(2 t_r))) within the ramp t_r and
    /// ε̇ (t − t_r (1 − 2/π)) after it.
    pub fn time_to_strain(&self, strain: f64) -> f64 {
        let (rate, ramp) = (self.rate.simulated, self.ramp);
        let two_over_pi = 2.0 / std::f64::consts::PI;
        if strain >= rate * ramp * two_over_pi {
            strain / rate + ramp * (1.0 - two_over_pi)
        } else {
            ramp * two_over_pi * (1.0 - strain / (rate * ramp * two_over_pi)).acos()
        }
    }

    /// What `mca check` and `mca sweep` say of one rate: how it runs, and
    /// the inertia warning if it applies.
    pub fn describe_rate(&self, rate: f64) -> Vec<String> {
        let p = &self.params;
        let plan = mca_lab::protocol::plan_rate(
            rate,
            self.strain_estimate,
            self.transit_time,
            p.min_transits,
            p.time_scaling,
        );
        let q = |v: f64| crate::units::format_quantity(v, Dim::Rate);
        let mut lines = vec![if plan.scaled() {
            format!(
                "rate {}: scaled, simulated at {} with the kinetic times ×{:.3e} (directly it would take {:.0} wave transits, more than the {:.0} that make it quasi-static)",
                q(rate),
                q(plan.simulated),
                plan.time_scale,
                self.strain_estimate / rate / self.transit_time,
                p.min_transits
            )
        } else {
            format!(
                "rate {}: simulated directly ({:.1} wave transits to the estimated failure strain)",
                q(rate),
                plan.transits
            )
        }];
        lines.extend(inertia_warning(rate, plan.transits));
        lines
    }

    /// What determines the simulation of a requested rate besides the
    /// scenario: the simulated rate and the kinetic times it runs with.
    /// Rates with equal keys run the same simulation.
    pub fn run_key(&self, rate: f64) -> String {
        let p = &self.params;
        let plan = mca_lab::protocol::plan_rate(
            rate,
            self.strain_estimate,
            self.transit_time,
            p.min_transits,
            p.time_scaling,
        );
        let times: Vec<u64> = self
            .kinetics
            .iter()
            .flat_map(|k| {
                [&k.relaxation_time, &k.incubation_time, &k.breaking_time].map(|law| {
                    let t = law.min_time();
                    let t = if plan.scaled() {
                        mca_lab::protocol::scaled_time(t, plan.time_scale, self.transit_time)
                    } else {
                        t
                    };
                    t.to_bits()
                })
            })
            .collect();
        format!("{:x}|{times:?}", plan.simulated.to_bits())
    }
}

fn axis_name(a: Axis) -> &'static str {
    ["x", "y", "z"][a.index()]
}

/// Validate the section; `dir` is the scenario file's folder (for a pulse
/// file).
pub fn parse(
    c: &mut Checker,
    t: &Spanned<TestSection>,
    plane: bool,
    dir: &std::path::Path,
) -> Option<TestParams> {
    let s = t.get_ref();
    let kind = c
        .choice(&s.kind, "test.kind", &TestKind::NAMES)
        .and_then(TestKind::from_name);
    let shpb = match kind {
        Some(TestKind::Shpb) => parse_shpb(c, t, dir),
        Some(_) => {
            refuse_shpb_keys(c, s);
            None
        }
        None => None,
    };
    if kind == Some(TestKind::Shpb) && shpb.is_none() {
        return None;
    }
    let pos = |v: f64| v > 0.0;
    let strain_rate = s
        .strain_rate
        .as_ref()
        .and_then(|q| c.bounded(q, "test.strain_rate", Dim::Rate, pos, "must be positive"));
    let axis = match &s.axis {
        Some(a) => {
            let allowed: &[&str] = if plane { &["x", "y"] } else { &["x", "y", "z"] };
            c.choice(a, "test.axis", allowed).map(|a| match a {
                "x" => Axis::X,
                "y" => Axis::Y,
                _ => Axis::Z,
            })
        }
        None => None,
    };
    let bonded = match &s.platens {
        Some(p) => c.choice(p, "test.platens", &["free-slip", "bonded"]) == Some("bonded"),
        None => false,
    };
    let platen_depth = s
        .platen_depth
        .as_ref()
        .and_then(|q| c.bounded(q, "test.platen_depth", Dim::Length, pos, "must be positive"));
    let pressure = match (&s.confining_pressure, kind) {
        (Some(q), Some(TestKind::ConfinedCompression)) => c.bounded(
            q,
            "test.confining_pressure",
            Dim::Pressure,
            |v| v >= 0.0,
            "must not be negative (compression is positive)",
        ),
        (Some(q), Some(_)) => {
            c.bad_value(
                q.span(),
                "test.confining_pressure",
                q.get_ref().to_string(),
                "applies only to kind = \"confined-compression\"".into(),
            );
            None
        }
        (None, Some(TestKind::ConfinedCompression)) => {
            c.problem(
                t.span(),
                "test.confining_pressure",
                "missing key `confining_pressure` for kind = \"confined-compression\"".into(),
            );
            None
        }
        _ => Some(0.0),
    };
    let ramp = s.ramp.as_ref().and_then(|q| {
        c.bounded(
            q,
            "test.ramp",
            Dim::Time,
            |v| v >= 0.0,
            "must not be negative",
        )
    });
    let stop_drop = c.optional(
        &s.stop_drop,
        "test.stop_drop",
        Dim::Dimensionless,
        if kind == Some(TestKind::Shpb) {
            0.0
        } else {
            DEFAULT_STOP_DROP
        },
        |v| (0.0..1.0).contains(&v),
        "must be at least 0 (0: run to max_strain) and below 1",
    );
    let max_strain = s.max_strain.as_ref().and_then(|q| {
        c.bounded(
            q,
            "test.max_strain",
            Dim::Dimensionless,
            |v| v > 0.0 && v < 1.0,
            "must be between 0 and 1",
        )
    });
    let rates = match &s.rates {
        Some(r) => parse_rates(c, r, "test.rates").unwrap_or_default(),
        None => Vec::new(),
    };
    let reference_rate = s
        .reference_rate
        .as_ref()
        .and_then(|q| c.bounded(q, "test.reference_rate", Dim::Rate, pos, "must be positive"));
    let min_transits = c.optional(
        &s.min_transits,
        "test.min_transits",
        Dim::Dimensionless,
        DEFAULT_MIN_TRANSITS,
        |v| v >= 1.0,
        "must be at least 1",
    );
    let resolution = s.resolution.as_ref().and_then(|q| {
        c.bounded(
            q,
            "test.resolution",
            Dim::Dimensionless,
            |v| v >= 2.0,
            "must be at least 2 elements across",
        )
    });
    Some(TestParams {
        kind: kind?,
        strain_rate,
        axis,
        bonded,
        platen_depth,
        pressure: pressure?,
        ramp,
        stop_drop: stop_drop?,
        max_strain,
        rates,
        reference_rate,
        time_scaling: s.time_scaling.unwrap_or(true),
        min_transits: min_transits?,
        resolution,
        shpb,
    })
}

/// A list of positive rates (numbers in 1/s or quantities with units).
pub fn parse_rates(c: &mut Checker, r: &Spanned<Vec<Quantity>>, key: &str) -> Option<Vec<f64>> {
    let mut out = Vec::new();
    if r.get_ref().is_empty() {
        c.bad_value(
            r.span(),
            key,
            "[]".into(),
            "must list at least one rate".into(),
        );
        return None;
    }
    for q in r.get_ref() {
        let v = match q {
            Quantity::Number(v) => Ok(*v),
            Quantity::Text(t) => {
                crate::units::parse_quantity(t, Dim::Rate).map_err(|e| e.to_string())
            }
        };
        match v {
            Ok(v) if v > 0.0 && v.is_finite() => out.push(v),
            Ok(v) => {
                c.bad_value(
                    r.span(),
                    key,
                    v.to_string(),
                    "every rate must be positive".into(),
                );
                return None;
            }
            Err(e) => {
                c.bad_value(r.span(), key, q.to_string(), e);
                return None;
            }
        }
    }
    Some(out)
}

/// The loading axis of a test on `shape`: the given one, else the
/// specimen's axis (3D) or y (2D); for a Brazilian disc the default is the
/// first of y, z perpendicular to the disc axis.
pub fn load_axis(params: &TestParams, shape: &Shape, spec_axis: Axis, plane: bool) -> Axis {
    if let Some(a) = params.axis {
        return a;
    }
    match (params.kind, shape) {
        (TestKind::Brazilian, Shape::Disc { axis, .. }) => {
            if plane || *axis != Axis::Y {
                Axis::Y
            } else {
                Axis::Z
            }
        }
        (TestKind::Shear, _) => Axis::Y,
        _ if plane => Axis::Y,
        (_, Shape::Cylinder { axis, .. }) => *axis,
        _ => spec_axis,
    }
}

/// The width that `resolution` divides: the diameter of a round specimen,
/// else the smallest in-plane extent of a box.
pub fn width(shape: &Shape, plane: bool) -> f64 {
    match shape {
        Shape::Box { size } => {
            if plane {
                size.x.min(size.y)
            } else {
                size.min_element()
            }
        }
        Shape::Cylinder { diameter, .. } | Shape::Disc { diameter, .. } => *diameter,
    }
}

/// Whether the test runs in a periodic cell (the specimen is periodic
/// along every in-plane axis).
pub fn is_cell(periodic: [bool; 3], plane: bool) -> bool {
    let dims = if plane { 2 } else { 3 };
    periodic.iter().take(dims).all(|p| *p)
}

/// Set up the loading and the measures of the test on `sim`. Problems go
/// to `c`; returns the measures, or None if the test cannot be built.
#[allow(clippy::too_many_arguments)]
pub fn setup(
    c: &mut Checker,
    span: std::ops::Range<usize>,
    params: &TestParams,
    axis: Axis,
    rate: f64,
    ramp: f64,
    sim: &mut Simulation,
    specimen: &Specimen,
    material: &Material,
    d: f64,
) -> Option<Measures> {
    let plane = sim.dimension == Dimension::PlaneStrain;
    let dims = if plane { 2 } else { 3 };
    let a = axis.index();
    let mut m = Measures::default();
    let cell = is_cell(specimen.spec.periodic, plane) && params.kind != TestKind::Shpb;
    let kind = params.kind;
    if kind == TestKind::Shear && !cell {
        c.problem(
            span,
            "test.kind",
            format!(
                "\"shear\" is the shear of a periodic cell: set specimen.periodic = [{}]",
                if plane {
                    "\"x\", \"y\""
                } else {
                    "\"x\", \"y\", \"z\""
                }
            ),
        );
        return None;
    }
    if kind == TestKind::Shpb {
        let a = axis.index();
        let round = matches!(specimen.spec.shape, Shape::Disc { .. });
        if specimen.spec.periodic[a] || round {
            c.problem(
                span,
                "test.kind",
                "\"shpb\" needs a cylinder or box specimen, not periodic along the loading axis"
                    .into(),
            );
            return None;
        }
    }
    if kind == TestKind::Brazilian {
        if cell || !matches!(specimen.spec.shape, Shape::Disc { .. }) {
            c.problem(
                span,
                "test.kind",
                "\"brazilian\" needs specimen.shape = \"disc\" (not periodic)".into(),
            );
            return None;
        }
        if let Shape::Disc { axis: da, .. } = specimen.spec.shape {
            if da == axis && !plane {
                c.problem(
                    span,
                    "test.axis",
                    format!(
                        "the Brazilian load must be across the disc, not along its axis {}",
                        axis_name(da)
                    ),
                );
                return None;
            }
        }
    }
    let sign = if kind.pulls() { 1.0 } else { -1.0 };
    if cell {
        if kind == TestKind::Shear {
            // v_x = γ̇ y.
            let mut l = DMat3::ZERO;
            l.col_mut(1)[0] = rate;
            sim.cell.velocity_gradient = l;
            m.cell_component = Some((0, 1));
            m.shear_modulus = true;
        } else {
            let mut l = DMat3::ZERO;
            l.col_mut(a)[a] = sign * rate;
            sim.cell.velocity_gradient = l;
            for b in 0..dims {
                if b != a {
                    sim.cell.stress_control[b] = Some(-params.pressure);
                }
            }
            sim.cell.control_modulus = material.p_wave_modulus();
            sim.cell.control_time = 20.0 * sim.dt;
            m.cell_component = Some((a, a));
            m.cell_lateral = (0..dims).find(|&b| b != a);
            m.moduli = kind != TestKind::ConfinedCompression;
        }
        sim.cell.ramp = ramp;
        m.axis = Some(axis);
        return Some(m);
    }
    // Platens: the outermost layers along the axis.
    let depth = params
        .platen_depth
        .unwrap_or_else(|| match &specimen.spec.shape {
            Shape::Disc { diameter, .. } if kind == TestKind::Brazilian => {
                (0.5 * diameter * (1.0 - BRAZILIAN_ARC_DEGREES.to_radians().cos())).max(0.5 * d)
            }
            _ => 0.5 * d,
        });
    let mut groups = [0usize; 2];
    let names = if kind == TestKind::Shpb {
        [("transmitted", true), ("incident", false)]
    } else {
        [("top", true), ("bottom", false)]
    };
    for (k, (name, max)) in names.into_iter().enumerate() {
        let members = Selection::Layer { axis, max, depth }.select(&sim.elements.pos0);
        groups[k] = sim.add_group(Group {
            name: name.into(),
            members,
        });
    }
    let gauge0 = (sim.group_position(groups[0]) - sim.group_position(groups[1]))[a];
    if gauge0 <= 2.0 * depth {
        c.problem(
            span,
            "test.platen_depth",
            "leaves no specimen between the platens".into(),
        );
        return None;
    }
    // The bars set the SHPB's face velocities step by step.
    let v = if kind == TestKind::Shpb {
        0.0
    } else {
        0.5 * rate * gauge0
    };
    for (k, g) in groups.iter().enumerate() {
        let mut vel = [None; 3];
        if params.bonded {
            for comp in vel.iter_mut().take(dims) {
                *comp = Some(0.0);
            }
        }
        let s = if k == 0 { 1.0 } else { -1.0 };
        vel[a] = Some(s * sign * v);
        sim.drivers.push(Driver {
            group: *g,
            velocity: vel,
            ramp,
            release: None,
            fix_rotation: params.bonded,
        });
    }
    m.axis = Some(axis);
    m.top = Some(groups[0]);
    m.bottom = Some(groups[1]);
    let length = specimen.length(axis);
    let (lo, hi) = (-length / 6.0, length / 6.0);
    let n = sim.elements.len() as u32;
    m.lateral = (0..n)
        .filter(|&k| {
            let x = sim.elements.pos0[k as usize][a];
            x >= lo && x <= hi
        })
        .collect();
    match kind {
        TestKind::Brazilian => {
            let (diameter, thickness, disc_axis) = match specimen.spec.shape {
                Shape::Disc {
                    diameter,
                    thickness,
                    axis,
                } => (diameter, thickness, axis),
                _ => unreachable!("checked above"),
            };
            let t = if plane { specimen.cell.z } else { thickness };
            // Nominal stress = force / area is then 2P/(πDt).
            m.area = 0.5 * std::f64::consts::PI * diameter * t;
            let across = (0..3)
                .find(|&b| b != a && (plane && b != 2 || !plane && b != disc_axis.index()))
                .unwrap_or(0);
            let centre = sim.elements.pos0.iter().map(|p| p[across]).sum::<f64>() / n as f64;
            m.band = Some((across, centre, diameter / 6.0));
        }
        _ => {
            m.area = specimen.cross_section(axis);
            m.moduli = kind != TestKind::ConfinedCompression;
        }
    }
    if kind == TestKind::ConfinedCompression && params.pressure > 0.0 {
        let e = axis.unit();
        let areas = sim.surface_area_vectors();
        let tiny = 1e-6 * d * d;
        let (mut members, mut area) = (Vec::new(), Vec::new());
        for (k, av) in areas.iter().enumerate() {
            let lat: DVec3 = *av - av.dot(e) * e;
            if lat.length() > tiny {
                members.push(k as u32);
                area.push(lat);
            }
        }
        sim.loads.push(SurfaceLoad {
            members,
            area,
            pressure: params.pressure,
            ramp,
        });
    }
    Some(m)
}

/// The keys of `[test]` that belong to an SHPB test only.
fn refuse_shpb_keys(c: &mut Checker, s: &TestSection) {
    let only = "applies only to kind = \"shpb\"".to_string();
    let spans = [
        (
            "test.incident_bar",
            s.incident_bar.as_ref().map(|v| v.span()),
        ),
        (
            "test.transmitted_bar",
            s.transmitted_bar.as_ref().map(|v| v.span()),
        ),
        ("test.striker", s.striker.as_ref().map(|v| v.span())),
        ("test.pulse", s.pulse.as_ref().map(|v| v.span())),
        ("test.velocities", s.velocities.as_ref().map(|v| v.span())),
    ];
    for (key, span) in spans {
        if let Some(span) = span {
            c.problem(span, key, only.clone());
        }
    }
    for (key, q) in [
        ("test.pulse_shaper", &s.pulse_shaper),
        ("test.duration", &s.duration),
        ("test.reference_strength", &s.reference_strength),
    ] {
        if let Some(q) = q {
            c.bad_value(q.span(), key, q.get_ref().to_string(), only.clone());
        }
    }
}

/// A list of positive quantities of dimension `dim` (numbers in SI or
/// strings with units); `what` names one in messages ("velocity").
pub fn parse_list(
    c: &mut Checker,
    r: &Spanned<Vec<Quantity>>,
    key: &str,
    dim: Dim,
    what: &str,
) -> Option<Vec<f64>> {
    if r.get_ref().is_empty() {
        c.bad_value(
            r.span(),
            key,
            "[]".into(),
            format!("must list at least one {what}"),
        );
        return None;
    }
    let mut out = Vec::new();
    for q in r.get_ref() {
        let v = match q {
            Quantity::Number(v) => Ok(*v),
            Quantity::Text(t) => crate::units::parse_quantity(t, dim).map_err(|e| e.to_string()),
        };
        match v {
            Ok(v) if v > 0.0 && v.is_finite() => out.push(v),
            Ok(v) => {
                c.bad_value(
                    r.span(),
                    key,
                    v.to_string(),
                    format!("every {what} must be positive"),
                );
                return None;
            }
            Err(e) => {
                c.bad_value(r.span(), key, q.to_string(), e);
                return None;
            }
        }
    }
    Some(out)
}

fn parse_bar(
    c: &mut Checker,
    b: &Spanned<crate::scenario::BarSection>,
    key: &str,
) -> Option<mca_lab::shpb::Bar> {
    let bs = b.get_ref();
    let pos = |v: f64| v > 0.0;
    let k = |f: &str| format!("{key}.{f}");
    let e = c.bounded(
        &bs.youngs_modulus,
        &k("youngs_modulus"),
        Dim::Pressure,
        pos,
        "must be positive",
    );
    let rho = c.bounded(
        &bs.density,
        &k("density"),
        Dim::Density,
        pos,
        "must be positive",
    );
    let dia = c.bounded(
        &bs.diameter,
        &k("diameter"),
        Dim::Length,
        pos,
        "must be positive",
    );
    let len = c.bounded(
        &bs.length,
        &k("length"),
        Dim::Length,
        pos,
        "must be positive",
    );
    let gauge = match (&bs.gauge, len) {
        (Some(q), Some(l)) => c.bounded(
            q,
            &k("gauge"),
            Dim::Length,
            |v| v > 0.0 && v < l,
            &format!(
                "must lie between the specimen end and the far end of the bar (0 < gauge < length = {})",
                crate::units::format_quantity(l, Dim::Length)
            ),
        ),
        (None, Some(l)) => Some(0.5 * l),
        _ => None,
    };
    Some(mca_lab::shpb::Bar {
        youngs_modulus: e?,
        density: rho?,
        diameter: dia?,
        length: len?,
        gauge: gauge?,
    })
}

/// Read a pulse table: two columns, time [s] and incident strain, comma
/// separated; a first line that is not two numbers is a header; blank
/// lines and lines starting with `#` are skipped.
pub fn read_pulse_csv(path: &std::path::Path) -> Result<(Vec<f64>, Vec<f64>), String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("cannot be read: {e}"))?;
    let (mut t, mut e) = (Vec::new(), Vec::new());
    let mut first = true;
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let cols: Vec<&str> = line.split(',').map(str::trim).collect();
        let nums: Option<Vec<f64>> = if cols.len() == 2 {
            cols.iter().map(|v| v.parse::<f64>().ok()).collect()
        } else {
            None
        };
        match nums {
            Some(v) if v.iter().all(|x| x.is_finite()) => {
                t.push(v[0]);
                e.push(v[1]);
            }
            _ if first => {}
            _ => {
                return Err(format!(
                    "line {}: {line:?} is not two numbers (time in s, strain)",
                    n + 1
                ))
            }
        }
        first = false;
    }
    Ok((t, e))
}

/// Check a pulse table: at least two points, increasing times, a
/// compressive (negative) pulse.
fn check_table(time: &[f64], strain: &[f64]) -> Result<(), String> {
    if time.len() != strain.len() || time.len() < 2 {
        return Err(format!(
            "needs times and strains of the same length, at least 2 points (has {} and {})",
            time.len(),
            strain.len()
        ));
    }
    if time.iter().chain(strain).any(|v| !v.is_finite()) {
        return Err("holds a value that is not a finite number".into());
    }
    if time.windows(2).any(|w| w[1] <= w[0]) {
        return Err("the times must increase strictly".into());
    }
    let big = strain
        .iter()
        .copied()
        .fold(0.0f64, |m, x| if x.abs() > m.abs() { x } else { m });
    if big >= 0.0 {
        return Err(
            "is not a compressive pulse: its largest strain must be negative (tension is positive)"
                .into(),
        );
    }
    Ok(())
}

fn parse_shpb(
    c: &mut Checker,
    t: &Spanned<TestSection>,
    dir: &std::path::Path,
) -> Option<ShpbParams> {
    let s = t.get_ref();
    let ok0 = c.problems.len();
    let shpb_only = |c: &mut Checker, q: &Option<Spanned<Quantity>>, key: &str, instead: &str| {
        if let Some(q) = q {
            c.bad_value(
                q.span(),
                key,
                q.get_ref().to_string(),
                format!("does not apply to kind = \"shpb\", which is loaded by its incident pulse; {instead}"),
            );
        }
    };
    shpb_only(
        c,
        &s.strain_rate,
        "test.strain_rate",
        "give the striker's velocity",
    );
    shpb_only(
        c,
        &s.reference_rate,
        "test.reference_rate",
        "give test.reference_strength",
    );
    shpb_only(c, &s.ramp, "test.ramp", "give test.pulse_shaper");
    if let Some(r) = &s.rates {
        c.bad_value(
            r.span(),
            "test.rates",
            "[...]".into(),
            "does not apply to kind = \"shpb\": it is swept over striker velocities, test.velocities".into(),
        );
    }
    let incident = match &s.incident_bar {
        Some(b) => parse_bar(c, b, "test.incident_bar"),
        None => {
            c.problem(
                t.span(),
                "test.incident_bar",
                "missing key `incident_bar` for kind = \"shpb\"".into(),
            );
            None
        }
    };
    let transmitted = match &s.transmitted_bar {
        Some(b) => parse_bar(c, b, "test.transmitted_bar"),
        None => incident.clone(),
    };
    let shaper = c.optional(
        &s.pulse_shaper,
        "test.pulse_shaper",
        Dim::Time,
        0.0,
        |v| v >= 0.0,
        "must not be negative (0: no pulse shaper)",
    );
    let duration = s.duration.as_ref().and_then(|q| {
        c.bounded(
            q,
            "test.duration",
            Dim::Time,
            |v| v > 0.0,
            "must be positive",
        )
    });
    let reference_strength = s.reference_strength.as_ref().and_then(|q| {
        c.bounded(
            q,
            "test.reference_strength",
            Dim::Pressure,
            |v| v > 0.0,
            "must be positive",
        )
    });
    let velocities = match &s.velocities {
        Some(v) => {
            parse_list(c, v, "test.velocities", Dim::Velocity, "velocity").unwrap_or_default()
        }
        None => Vec::new(),
    };
    let pos = |v: f64| v > 0.0;
    let mut velocity = None;
    let shape = match (&s.striker, &s.pulse) {
        (Some(_), Some(p)) => {
            c.problem(
                p.span(),
                "test.pulse",
                "give either [test.striker] or [test.pulse], not both".into(),
            );
            None
        }
        (None, None) => {
            c.problem(
                t.span(),
                "test",
                "kind = \"shpb\" needs a [test.striker] or a [test.pulse]".into(),
            );
            None
        }
        (Some(st), None) => {
            let ss = st.get_ref();
            let key = |f: &str| format!("test.striker.{f}");
            velocity = ss.velocity.as_ref().and_then(|q| {
                c.bounded(q, &key("velocity"), Dim::Velocity, pos, "must be positive")
            });
            let length = c.bounded(
                &ss.length,
                &key("length"),
                Dim::Length,
                pos,
                "must be positive",
            );
            let bar = incident.as_ref();
            let or_bar = |c: &mut Checker,
                          q: &Option<Spanned<Quantity>>,
                          f: &str,
                          dim: Dim,
                          dflt: Option<f64>| {
                match q {
                    Some(q) => c.bounded(q, &key(f), dim, pos, "must be positive"),
                    None => dflt,
                }
            };
            let e = or_bar(
                c,
                &ss.youngs_modulus,
                "youngs_modulus",
                Dim::Pressure,
                bar.map(|b| b.youngs_modulus),
            );
            let rho = or_bar(
                c,
                &ss.density,
                "density",
                Dim::Density,
                bar.map(|b| b.density),
            );
            let dia = or_bar(
                c,
                &ss.diameter,
                "diameter",
                Dim::Length,
                bar.map(|b| b.diameter),
            );
            match (length, e, rho, dia) {
                (Some(length), Some(youngs_modulus), Some(density), Some(diameter)) => {
                    Some(mca_lab::shpb::PulseShape::Striker(mca_lab::shpb::Striker {
                        velocity: velocity.unwrap_or(0.0),
                        length,
                        youngs_modulus,
                        density,
                        diameter,
                    }))
                }
                _ => None,
            }
        }
        (None, Some(p)) => {
            if let Some(v) = &s.velocities {
                c.bad_value(
                    v.span(),
                    "test.velocities",
                    "[...]".into(),
                    "applies only with a [test.striker]: a prescribed [test.pulse] has no striker velocity".into(),
                );
            }
            parse_pulse(c, p, dir)
        }
    };
    if c.problems.len() > ok0 {
        return None;
    }
    Some(ShpbParams {
        incident: incident?,
        transmitted: transmitted?,
        pulse: mca_lab::shpb::Pulse {
            shape: shape?,
            shaper: shaper?,
        },
        velocity,
        velocities,
        duration,
        reference_strength,
    })
}

fn parse_pulse(
    c: &mut Checker,
    p: &Spanned<crate::scenario::PulseSection>,
    dir: &std::path::Path,
) -> Option<mca_lab::shpb::PulseShape> {
    use mca_lab::shpb::PulseShape;
    let ps = p.get_ref();
    let shape = c.choice(
        &ps.shape,
        "test.pulse.shape",
        &["trapezoid", "half-sine", "table"],
    )?;
    let need = |c: &mut Checker, q: &Option<Spanned<Quantity>>, f: &str, dim: Dim| -> Option<f64> {
        match q {
            Some(q) => c.bounded(
                q,
                &format!("test.pulse.{f}"),
                dim,
                |v| v > 0.0,
                "must be positive",
            ),
            None => {
                c.problem(
                    p.span(),
                    &format!("test.pulse.{f}"),
                    format!("missing key `{f}` for shape = \"{shape}\""),
                );
                None
            }
        }
    };
    match shape {
        "trapezoid" | "half-sine" => {
            let amplitude = need(c, &ps.amplitude, "amplitude", Dim::Pressure);
            let duration = need(c, &ps.duration, "duration", Dim::Time);
            if shape == "half-sine" {
                return Some(PulseShape::HalfSine {
                    amplitude: amplitude?,
                    duration: duration?,
                });
            }
            let nn = |v: f64| v >= 0.0;
            let rise = match &ps.rise {
                Some(q) => c.bounded(q, "test.pulse.rise", Dim::Time, nn, "must not be negative"),
                None => need(c, &None, "rise", Dim::Time),
            };
            let fall = match &ps.fall {
                Some(q) => c.bounded(q, "test.pulse.fall", Dim::Time, nn, "must not be negative"),
                None => rise,
            };
            let (amplitude, duration, rise, fall) = (amplitude?, duration?, rise?, fall?);
            if rise + fall > duration {
                c.bad_value(
                    p.span(),
                    "test.pulse.duration",
                    crate::units::format_quantity(duration, Dim::Time),
                    format!(
                        "must be at least the rise and fall times together ({})",
                        crate::units::format_quantity(rise + fall, Dim::Time)
                    ),
                );
                return None;
            }
            Some(PulseShape::Trapezoid {
                amplitude,
                duration,
                rise,
                fall,
            })
        }
        _ => {
            let (time, strain, key, value, span) = match (&ps.file, &ps.time, &ps.strain) {
                (Some(f), None, None) => {
                    let path = dir.join(f.get_ref());
                    match read_pulse_csv(&path) {
                        Ok((t, e)) => (
                            t,
                            e,
                            "test.pulse.file",
                            format!("\"{}\"", f.get_ref()),
                            f.span(),
                        ),
                        Err(m) => {
                            c.bad_value(
                                f.span(),
                                "test.pulse.file",
                                format!("\"{}\"", f.get_ref()),
                                m,
                            );
                            return None;
                        }
                    }
                }
                (None, Some(t), Some(e)) => (
                    t.get_ref().clone(),
                    e.get_ref().clone(),
                    "test.pulse.strain",
                    "[...]".to_string(),
                    e.span(),
                ),
                _ => {
                    c.problem(
                        p.span(),
                        "test.pulse",
                        "shape = \"table\" needs `file` (a CSV of time and strain) or the inline `time` and `strain`, one of the two".into(),
                    );
                    return None;
                }
            };
            if let Err(m) = check_table(&time, &strain) {
                c.bad_value(span, key, value, m);
                return None;
            }
            Some(PulseShape::Table { time, strain })
        }
    }
}

/// The factor kΔt/Z of the explicit coupling of a bar to a face layer from
/// which a test is refused (the bound of stability is 2).
pub const MAX_COUPLING: f64 = 1.0;

/// Specimen transits added to the pulse's duration for the default length
/// of an SHPB run.
pub const SHPB_TAIL_TRANSITS: f64 = 10.0;

/// Put the striker velocity of this run into an SHPB test's pulse: the
/// command line's (`mca sweep --velocities`), else the file's, else the
/// first of `test.velocities`.
pub fn resolve_shpb(
    c: &mut Checker,
    t: &Spanned<TestSection>,
    params: &mut TestParams,
    velocity: Option<f64>,
) {
    let Some(sh) = params.shpb.as_mut() else {
        if velocity.is_some() {
            c.problem(
                t.span(),
                "test.kind",
                "striker velocities apply only to kind = \"shpb\"; sweep other tests over strain rates (--rates)".into(),
            );
        }
        return;
    };
    params.time_scaling = false;
    let striker = match &mut sh.pulse.shape {
        mca_lab::shpb::PulseShape::Striker(s) => s,
        _ => {
            if velocity.is_some() {
                c.problem(
                    t.span(),
                    "test.pulse",
                    "a prescribed [test.pulse] has no striker velocity to vary: give a [test.striker] to sweep over velocities".into(),
                );
            }
            return;
        }
    };
    match velocity.or(sh.velocity).or(sh.velocities.first().copied()) {
        Some(v) => striker.velocity = v,
        None => c.problem(
            t.span(),
            "test.striker.velocity",
            "missing key `velocity` (or give test.velocities to `mca sweep`)".into(),
        ),
    }
}

/// What an SHPB test is expected to do, for the rate plan and `mca check`:
/// the failure strain (of the element strength, or the pulse's stress over
/// E for an elastic specimen) and an upper bound of the strain rate, the
/// free-end velocity 2|σ_I|/(ρc) of the incident bar over the specimen's
/// length.
pub fn shpb_estimates(params: &TestParams, material: &Material, length: f64) -> (f64, f64) {
    let Some(sh) = &params.shpb else {
        return (0.0, 0.0);
    };
    let b = &sh.incident;
    let peak = sh.pulse.peak(b);
    let strain = mca_lab::protocol::strain_estimate(material, TestKind::Shpb, 0.0)
        .unwrap_or(peak / material.youngs_modulus);
    let rate = 2.0 * peak / (b.density * b.wave_speed()) / length;
    (strain, rate)
}

impl TestSetup {
    /// What `mca check` and `mca sweep` say of one striker velocity of an
    /// SHPB test.
    pub fn describe_velocity(&self, velocity: f64) -> Vec<String> {
        let Some(sh) = &self.params.shpb else {
            return Vec::new();
        };
        let mut pulse = sh.pulse.clone();
        if let mca_lab::shpb::PulseShape::Striker(s) = &mut pulse.shape {
            s.velocity = velocity;
        }
        let peak = pulse.peak(&sh.incident);
        let b = &sh.incident;
        let length = self
            .shpb
            .as_ref()
            .map(|r| r.setup.shpb.specimen_length)
            .unwrap_or(f64::NAN);
        let rate = 2.0 * peak / (b.density * b.wave_speed()) / length;
        vec![format!(
            "striker velocity {}: incident stress {}, {} long; strain rate at most {} (a free end)",
            crate::units::format_quantity(velocity, Dim::Velocity),
            crate::units::format_quantity(peak, Dim::Pressure),
            crate::units::format_quantity(pulse.duration(b), Dim::Time),
            crate::units::format_quantity(rate, Dim::Rate)
        )]
    }
}

/// Couple the bars of an SHPB test to the built specimen: the two driven
/// layers that [`setup`] made, the specimen's area and length between
/// them, the check of the explicit coupling, and the length of the run
/// within the bars' echo-free window.
#[allow(clippy::too_many_arguments)]
pub fn shpb_setup(
    c: &mut Checker,
    span: std::ops::Range<usize>,
    ts: &TestSetup,
    measures: &Measures,
    sim: &Simulation,
    material: &Material,
    axis: Axis,
) -> Option<ShpbRun> {
    let sh = ts.params.shpb.as_ref()?;
    let (front, back) = (measures.bottom?, measures.top?);
    let a = axis.index();
    let driver = |g: usize| sim.drivers.iter().position(|d| d.group == g);
    let (front_driver, back_driver) = (driver(front)?, driver(back)?);
    let length = (sim.group_position(back) - sim.group_position(front))[a];
    let mut shpb = mca_lab::shpb::Shpb {
        incident: sh.incident.clone(),
        transmitted: sh.transmitted.clone(),
        pulse: sh.pulse.clone(),
        specimen_area: measures.area,
        specimen_length: length,
    };
    shpb.align_gauges(sim.dt);
    let q = |v: f64| crate::units::format_quantity(v, Dim::Time);
    let tau = shpb.pulse.duration(&shpb.incident);
    let sep = shpb.gauge_separation();
    let pulse_key = match shpb.pulse.shape {
        mca_lab::shpb::PulseShape::Striker(_) => "test.striker.length",
        mca_lab::shpb::PulseShape::Table { .. } => "test.pulse",
        _ => "test.pulse.duration",
    };
    if tau > sep {
        c.problem(
            span.clone(),
            pulse_key,
            format!(
                "the incident pulse lasts {}, longer than the {} between the incident and the reflected wave at the incident bar's gauge ({} from the specimen): they would overlap there; place the gauge farther from the specimen (test.incident_bar.gauge, at least {}) or shorten the pulse",
                q(tau),
                q(sep),
                crate::units::format_quantity(shpb.incident.gauge, Dim::Length),
                crate::units::format_quantity(0.5 * tau * shpb.incident.wave_speed(), Dim::Length)
            ),
        );
        return None;
    }
    let window = shpb.window();
    let transit = length / material.p_wave_speed();
    if window < tau {
        c.problem(
            span.clone(),
            "test.incident_bar.length",
            format!(
                "the bars are too short for the pulse: echoes from their far ends reach the specimen or a gauge {} after the incident front, before the pulse of {} has passed; lengthen the bars beyond their gauges",
                q(window),
                q(tau)
            ),
        );
        return None;
    }
    let duration = match sh.duration {
        Some(d) if d > window => {
            c.problem(
                span.clone(),
                "test.duration",
                format!(
                    "{} is longer than the bars allow: echoes from their far ends reach the specimen or a gauge {} after the incident front (2(length − gauge)/c of the shorter bar)",
                    q(d),
                    q(window)
                ),
            );
            return None;
        }
        Some(d) => d,
        None => (tau + SHPB_TAIL_TRANSITS * transit).min(window),
    };
    let m = material.p_wave_modulus();
    let coupling = [
        mca_lab::shpb::face_stiffness(sim, front, a, m) * sim.dt / shpb.incident.impedance(),
        mca_lab::shpb::face_stiffness(sim, back, a, m) * sim.dt / shpb.transmitted.impedance(),
    ];
    for (k, name) in coupling.iter().zip(["incident", "transmitted"]) {
        if *k >= MAX_COUPLING {
            c.problem(
                span.clone(),
                "run.time_step_factor",
                format!(
                    "the {name} bar's coupling to the specimen would be unstable: its face layer's stiffness k gives k Δt / Z = {k:.2} (stable below 2; at most {MAX_COUPLING} is allowed): the specimen is too stiff for the bar's impedance; lower the time step factor by {:.1} or more, or use bars of larger impedance",
                    k / (0.5 * MAX_COUPLING)
                ),
            );
            return None;
        }
    }
    Some(ShpbRun {
        setup: mca_lab::shpb::Setup {
            shpb,
            axis: a,
            front_group: front,
            back_group: back,
            front_driver,
            back_driver,
            transit_time: transit,
        },
        duration,
        coupling,
        specimen_impedance: material.density * material.p_wave_speed() * measures.area,
    })
}

/// Write an SHPB test's keys in SI into its `[test]` section, the striker
/// velocity of the run and a pulse table inline (the resolved scenario
/// needs no other file).
pub fn resolve_shpb_section(t: &mut TestSection, sh: &ShpbParams) {
    use crate::scenario::{BarSection, PulseSection, StrikerSection};
    use mca_lab::shpb::PulseShape;
    let n = |v: f64| Spanned::new(0..0, Quantity::Number(v));
    let bar = |b: &mca_lab::shpb::Bar| {
        Spanned::new(
            0..0,
            BarSection {
                youngs_modulus: n(b.youngs_modulus),
                density: n(b.density),
                diameter: n(b.diameter),
                length: n(b.length),
                gauge: Some(n(b.gauge)),
            },
        )
    };
    t.incident_bar = Some(bar(&sh.incident));
    t.transmitted_bar = Some(bar(&sh.transmitted));
    t.pulse_shaper = Some(n(sh.pulse.shaper));
    if let Some(d) = sh.duration {
        t.duration = Some(n(d));
    }
    if let Some(r) = sh.reference_strength {
        t.reference_strength = Some(n(r));
    }
    if !sh.velocities.is_empty() {
        t.velocities = Some(Spanned::new(
            0..0,
            sh.velocities.iter().map(|v| Quantity::Number(*v)).collect(),
        ));
    }
    let empty = |shape: &str| PulseSection {
        shape: Spanned::new(0..0, shape.to_string()),
        amplitude: None,
        duration: None,
        rise: None,
        fall: None,
        file: None,
        time: None,
        strain: None,
    };
    match &sh.pulse.shape {
        PulseShape::Striker(s) => {
            t.striker = Some(Spanned::new(
                0..0,
                StrikerSection {
                    velocity: Some(n(s.velocity)),
                    length: n(s.length),
                    youngs_modulus: Some(n(s.youngs_modulus)),
                    density: Some(n(s.density)),
                    diameter: Some(n(s.diameter)),
                },
            ))
        }
        PulseShape::Trapezoid {
            amplitude,
            duration,
            rise,
            fall,
        } => {
            t.pulse = Some(Spanned::new(
                0..0,
                PulseSection {
                    amplitude: Some(n(*amplitude)),
                    duration: Some(n(*duration)),
                    rise: Some(n(*rise)),
                    fall: Some(n(*fall)),
                    ..empty("trapezoid")
                },
            ))
        }
        PulseShape::HalfSine {
            amplitude,
            duration,
        } => {
            t.pulse = Some(Spanned::new(
                0..0,
                PulseSection {
                    amplitude: Some(n(*amplitude)),
                    duration: Some(n(*duration)),
                    ..empty("half-sine")
                },
            ))
        }
        PulseShape::Table { time, strain } => {
            t.pulse = Some(Spanned::new(
                0..0,
                PulseSection {
                    time: Some(Spanned::new(0..0, time.clone())),
                    strain: Some(Spanned::new(0..0, strain.clone())),
                    ..empty("table")
                },
            ))
        }
    }
}
