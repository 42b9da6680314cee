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

/// Validate the section.
pub fn parse(c: &mut Checker, t: &Spanned<TestSection>, plane: bool) -> Option<TestParams> {
    let s = t.get_ref();
    let kind = c
        .choice(&s.kind, "test.kind", &TestKind::NAMES)
        .and_then(TestKind::from_name);
    let pos = |v: f64| v > 0.0;
    let strain_rate = match &s.strain_rate {
        Some(q) => c.bounded(q, "test.strain_rate", Dim::Rate, pos, "must be positive"),
        None => None,
    };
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
    let platen_depth = match &s.platen_depth {
        Some(q) => c.bounded(q, "test.platen_depth", Dim::Length, pos, "must be positive"),
        None => None,
    };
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
    let ramp = match &s.ramp {
        Some(q) => c.bounded(
            q,
            "test.ramp",
            Dim::Time,
            |v| v >= 0.0,
            "must not be negative",
        ),
        None => None,
    };
    let stop_drop = c.optional(
        &s.stop_drop,
        "test.stop_drop",
        Dim::Dimensionless,
        DEFAULT_STOP_DROP,
        |v| (0.0..1.0).contains(&v),
        "must be at least 0 (0: run to max_strain) and below 1",
    );
    let max_strain = match &s.max_strain {
        Some(q) => c.bounded(
            q,
            "test.max_strain",
            Dim::Dimensionless,
            |v| v > 0.0 && v < 1.0,
            "must be between 0 and 1",
        ),
        None => None,
    };
    let rates = match &s.rates {
        Some(r) => parse_rates(c, r, "test.rates").unwrap_or_default(),
        None => Vec::new(),
    };
    let reference_rate = match &s.reference_rate {
        Some(q) => c.bounded(q, "test.reference_rate", Dim::Rate, pos, "must be positive"),
        None => None,
    };
    let min_transits = c.optional(
        &s.min_transits,
        "test.min_transits",
        Dim::Dimensionless,
        DEFAULT_MIN_TRANSITS,
        |v| v >= 1.0,
        "must be at least 1",
    );
    let resolution = match &s.resolution {
        Some(q) => c.bounded(
            q,
            "test.resolution",
            Dim::Dimensionless,
            |v| v >= 2.0,
            "must be at least 2 elements across",
        ),
        None => None,
    };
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
    let cell = is_cell(specimen.spec.periodic, plane);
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
    for (k, (name, max)) in [("top", true), ("bottom", false)].into_iter().enumerate() {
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
    let v = 0.5 * rate * gauge0;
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
