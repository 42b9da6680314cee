//! From a scenario file to a ready [`Plan`]: units, validation with every
//! problem reported, the specimen, the simulation and the measurements.

use crate::scenario::{
    parse, Checker, Quantity, ScenarioError, ScenarioFile, TimeLawSection, VectorSection,
};
use crate::units::Dim;
use glam::{DMat3, DVec3};
use mca_core::fracture::DruckerPrager;
use mca_core::geometry::GeometryReport;
use mca_core::kinetics::{Kinetics, TimeLaw};
use mca_core::loading::{Driver, Group, Selection};
use mca_core::plasticity::{Hardening, Nikolaevsky};
use mca_core::sim::{stability_limit, SimError};
use mca_core::specimen::SpecimenError;
use mca_core::{Axis, Dimension, Lattice, Material, Shape, Simulation, Specimen, SpecimenSpec};
use mca_lab::{Plan, WaveProbe};
use toml::Spanned;

/// Default time-step factor κ.
pub const DEFAULT_TIME_STEP_FACTOR: f64 = 0.15;
/// Default number of frames.
pub const DEFAULT_FRAMES: i64 = 10;
/// Largest number of elements a scenario may ask for.
pub const MAX_ELEMENTS: f64 = 5.0e7;

/// A scenario turned into a plan, with what `mca check` reports.
pub struct Built {
    /// The run.
    pub plan: Plan,
    /// The scenario with every default filled in, quantities in SI.
    pub resolved: String,
    /// Geometry quality of the packing.
    pub geometry: GeometryReport,
    /// Time-step factor and its stability limit.
    pub kappa: (f64, f64),
    /// P-wave speed of the material [m/s].
    pub p_wave_speed: f64,
    /// The material.
    pub material: Material,
    /// Specimen length along the measure axis (or largest extent) [m].
    pub length: f64,
    /// The standard test, if the scenario has a `[test]`.
    pub test: Option<crate::protocol::TestSetup>,
    /// Checkpoint every this many steps (`output.checkpoint_every`).
    pub checkpoint_every: Option<u64>,
    /// Checkpoint every this many minutes (`output.checkpoint_minutes`,
    /// default [`DEFAULT_CHECKPOINT_MINUTES`]).
    pub checkpoint_minutes: f64,
}

/// Default wall time between checkpoints [min].
pub const DEFAULT_CHECKPOINT_MINUTES: f64 = 10.0;

fn axis_of(c: &mut Checker, s: &Spanned<String>, key: &str) -> Option<Axis> {
    c.choice(s, key, &["x", "y", "z"]).map(|a| match a {
        "x" => Axis::X,
        "y" => Axis::Y,
        _ => Axis::Z,
    })
}

fn num(v: f64) -> Quantity {
    Quantity::Number(v)
}

fn sp<T>(v: T) -> Spanned<T> {
    Spanned::new(0..0, v)
}

fn vector(c: &mut Checker, v: &Spanned<Vec<Quantity>>, key: &str, dim: Dim) -> Option<DVec3> {
    if v.get_ref().len() != 3 {
        c.bad_value(
            v.span(),
            key,
            format!("{} values", v.get_ref().len()),
            "must have 3 values [x, y, z]".into(),
        );
        return None;
    }
    let mut out = DVec3::ZERO;
    let mut ok = true;
    for (a, q) in v.get_ref().iter().enumerate() {
        match q {
            Quantity::Number(x) if x.is_finite() => out[a] = *x,
            Quantity::Number(x) => {
                c.bad_value(
                    v.span(),
                    key,
                    x.to_string(),
                    "is not a finite number".into(),
                );
                ok = false;
            }
            Quantity::Text(t) => match crate::units::parse_quantity(t, dim) {
                Ok(x) => out[a] = x,
                Err(e) => {
                    c.bad_value(v.span(), key, format!("\"{t}\""), e.to_string());
                    ok = false;
                }
            },
        }
    }
    ok.then_some(out)
}

/// Bytes in a GiB.
pub const GIB: f64 = 1024.0 * 1024.0 * 1024.0;

/// The share of the machine's memory a run may take without
/// `allow_large_memory` (and a sweep's runs at a time together).
pub const MEMORY_SHARE: f64 = 0.8;

/// Peak memory of a run of `elements` elements [bytes]: 2.5 KiB per
/// element, over the peaks measured at 10⁶ elements (BENCHMARKS.md: 1.33 KiB
/// with the elastic law, the build of the packing and frames included;
/// 1.8 KiB with the full kinetic law) by room for the contacts a search
/// adds; a stress-dependent incubation time adds `rings` − 1 rings of 36
/// bytes per pair (about 7 pairs per element).
pub fn memory_estimate(elements: f64, rings: usize) -> f64 {
    elements * (2.5 * 1024.0 + 7.0 * 36.0 * rings.saturating_sub(1) as f64)
}

/// The rings per pair a material's incubation law needs (1 for a constant).
pub fn rings(kinetics: Option<&Kinetics>) -> usize {
    kinetics.map_or(1, |k| {
        mca_core::kinetics::incubation::levels(&k.incubation_time)
    })
}

/// Physical memory of this machine [bytes] (Linux; None elsewhere).
pub fn machine_memory() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024.0)
}

/// Choices that relax validation.
#[derive(Clone, Copy, Debug, Default)]
pub struct Options {
    /// Accept a time-step factor above the stability limit (for tests of
    /// the health check; the run will blow up).
    pub allow_unstable: bool,
    /// A lower cap on the number of elements than [`MAX_ELEMENTS`].
    pub max_elements: Option<f64>,
    /// Run even if the memory estimate exceeds 80% of the machine's.
    pub allow_large_memory: bool,
    /// The strain rate of a `[test]`, instead of the file's [1/s].
    pub strain_rate: Option<f64>,
    /// Elements across the specimen's width, instead of the element size.
    pub resolution: Option<f64>,
    /// The striker velocity of an SHPB `[test]`, instead of the file's
    /// [m/s].
    pub striker_velocity: Option<f64>,
}

/// Read, validate and build a scenario. `file` names it in messages.
pub fn build(text: &str, file: &str) -> Result<Built, ScenarioError> {
    build_with(text, file, Options::default())
}

/// Specimens kept for several builds of one scenario (a sweep's rates or
/// velocities): a build whose specimen has the specification of the one
/// held takes a copy of it instead of building it again. Building is
/// deterministic, so the copy has the bits a new build would have. Holds
/// one specimen, the last built (for the sweep's duration, beside its
/// runs: about 0.4 KiB per element).
#[derive(Debug, Default)]
pub struct Specimens {
    held: std::sync::Mutex<Option<Specimen>>,
    built: std::sync::atomic::AtomicUsize,
}

impl Specimens {
    /// A copy of the specimen of `spec`, built unless it is the one held.
    /// Concurrent builds of the same specimen wait for the first.
    fn get(&self, spec: &SpecimenSpec) -> Result<Specimen, SpecimenError> {
        let mut held = self.held.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(sp) = held.as_ref().filter(|sp| sp.spec == *spec) {
            return Ok(sp.clone());
        }
        let sp = Specimen::build(spec)?;
        self.built
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        *held = Some(sp.clone());
        Ok(sp)
    }

    /// How many specimens have been built (the others were copies).
    pub fn built(&self) -> usize {
        self.built.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// The memory the specimen held takes [bytes] (0 if none).
    pub fn bytes(&self) -> f64 {
        let held = self.held.lock().unwrap_or_else(|e| e.into_inner());
        held.as_ref().map_or(0.0, |sp| {
            let per_element = std::mem::size_of::<DVec3>() + std::mem::size_of::<f64>();
            (sp.positions.len() * per_element
                + sp.bonds.len() * std::mem::size_of::<mca_core::specimen::Bond>())
                as f64
        })
    }
}

/// [`build`] with options.
pub fn build_with(text: &str, file: &str, options: Options) -> Result<Built, ScenarioError> {
    build_on_pool(text, file, options, None)
}

/// [`build_with`], the specimen taken from `specimens` where it holds it.
pub fn build_with_specimens(
    text: &str,
    file: &str,
    options: Options,
    specimens: &Specimens,
) -> Result<Built, ScenarioError> {
    build_on_pool(text, file, options, Some(specimens))
}

/// The build, on a worker of rayon's pool: its parallel loops (the
/// packing's iterative solvers run thousands) then start there instead of
/// each being handed to the pool from outside and waited for, which took
/// more than half of the build of a small jittered specimen (BENCHMARKS.md,
/// "Building a specimen").
fn build_on_pool(
    text: &str,
    file: &str,
    options: Options,
    specimens: Option<&Specimens>,
) -> Result<Built, ScenarioError> {
    rayon::scope(|_| build_here(text, file, options, specimens))
}

fn build_here(
    text: &str,
    file: &str,
    options: Options,
    specimens: Option<&Specimens>,
) -> Result<Built, ScenarioError> {
    let mut sf = parse(text, file)?;
    let mut c = Checker::new(text);
    let scenario_dir = std::path::Path::new(file)
        .parent()
        .unwrap_or(std::path::Path::new(""));

    // Material.
    let m = sf.material.get_ref().clone();
    let (density, young, nu) = c.elastic(&m.density, &m.youngs_modulus, &m.poisson_ratio);

    let friction = c.optional(
        &m.friction,
        "material.friction",
        Dim::Dimensionless,
        0.5,
        |v| v >= 0.0,
        "must not be negative",
    );
    let plasticity = m.plasticity.as_ref().and_then(|p| plasticity(&mut c, p));
    let fracture = m.fracture.as_ref().and_then(|f| fracture(&mut c, f));
    let kinetics = m.kinetics.as_ref().and_then(|k| {
        let ks = k.get_ref();
        let key = "material.kinetics";
        let nn = |v: f64| v >= 0.0;
        let what = "must not be negative";
        let mut constant = |q: &Option<Spanned<Quantity>>, name: &str| {
            c.optional(q, &format!("{key}.{name}"), Dim::Time, 0.0, nn, what)
                .map(TimeLaw::Constant)
        };
        let t_rel = constant(&ks.relaxation_time, "relaxation_time");
        let t_inc = constant(&ks.incubation_time, "incubation_time");
        let t_br = c.optional(
            &ks.breaking_time,
            &format!("{key}.breaking_time"),
            Dim::Time,
            0.0,
            nn,
            what,
        );
        let law_of = |c: &mut Checker,
                      law: &Option<Spanned<TimeLawSection>>,
                      t: &Option<Spanned<Quantity>>,
                      relax: bool| {
            let Some(law) = law else {
                return Some(None);
            };
            let name = if relax { "relaxation" } else { "incubation" };
            if t.is_some() {
                c.problem(
                    law.span(),
                    &format!("{key}.{name}_law"),
                    format!("give either `{name}_time` or `{name}_law`, not both"),
                );
                return None;
            }
            let basis = LawBasis {
                young: young?,
                fracture: fracture.as_ref(),
                plasticity: plasticity.as_ref(),
                nu: nu?,
                density: density?,
            };
            time_law(c, law, &format!("{key}.{name}_law"), relax, &basis).map(Some)
        };
        let rel_law = law_of(&mut c, &ks.relaxation_law, &ks.relaxation_time, true);
        let inc_law = law_of(&mut c, &ks.incubation_law, &ks.incubation_time, false);
        Some(Kinetics {
            relaxation_time: rel_law?.unwrap_or(t_rel?),
            incubation_time: inc_law?.unwrap_or(t_inc?),
            breaking_time: TimeLaw::Constant(t_br?),
        })
    });

    // Specimen.
    let s = sf.specimen.get_ref().clone();
    let s_span = sf.specimen.span();
    let shape_name = c.choice(&s.shape, "specimen.shape", &["box", "cylinder", "disc"]);
    let mut d = c.bounded(
        &s.element_size,
        "specimen.element_size",
        Dim::Length,
        |v| v > 0.0,
        "must be positive",
    );
    let plane = match &sf.dimension {
        None => false,
        Some(v) if *v.get_ref() == 3 => false,
        Some(v) if *v.get_ref() == 2 => true,
        Some(v) => {
            c.bad_value(
                v.span(),
                "dimension",
                v.get_ref().to_string(),
                "must be 2 (plane strain) or 3".into(),
            );
            false
        }
    };
    let packings: &[&str] = if plane {
        &["hexagonal", "square", "jittered-hexagonal"]
    } else {
        &["fcc", "simple-cubic", "jittered-fcc"]
    };
    let packing = match &s.packing {
        None => Some(packings[0]),
        Some(p) => c.choice(p, "specimen.packing", packings),
    };
    let jittered = packing == Some(packings[2]);
    let jitter_default = if jittered { 0.05 } else { 0.0 };
    let jitter = c.optional(
        &s.jitter,
        "specimen.jitter",
        Dim::Dimensionless,
        jitter_default,
        |v| (0.0..=0.15).contains(&v),
        "must be between 0 and 0.15 (a fraction of the element size)",
    );
    if let (Some(j), Some(_)) = (&s.jitter, packing) {
        if !jittered && !matches!(j.get_ref(), Quantity::Number(v) if *v == 0.0) {
            c.bad_value(
                j.span(),
                "specimen.jitter",
                j.get_ref().to_string(),
                format!("applies only to packing = \"{}\"", packings[2]),
            );
        }
    }
    let seed = s.seed.as_ref().map(|v| *v.get_ref()).unwrap_or(1);
    if let Some(sd) = &s.seed {
        if *sd.get_ref() < 0 {
            c.bad_value(
                sd.span(),
                "specimen.seed",
                sd.get_ref().to_string(),
                "must be a non-negative integer".into(),
            );
        }
    }
    let axis = match &s.axis {
        None => Some(Axis::Z),
        Some(a) => axis_of(&mut c, a, "specimen.axis"),
    };
    let mut periodic = [false; 3];
    if let Some(p) = &s.periodic {
        for name in p.get_ref() {
            match name.as_str() {
                "x" => periodic[0] = true,
                "y" => periodic[1] = true,
                "z" => periodic[2] = true,
                other => c.bad_value(
                    p.span(),
                    "specimen.periodic",
                    format!("\"{other}\""),
                    "must list axes among \"x\", \"y\", \"z\"".into(),
                ),
            }
        }
    }
    let need = |c: &mut Checker, q: &Option<Spanned<Quantity>>, key: &str| -> Option<f64> {
        match q {
            Some(q) => c.bounded(q, key, Dim::Length, |v| v > 0.0, "must be positive"),
            None => {
                c.problem(
                    s_span.clone(),
                    key,
                    format!(
                        "missing key `{}` for this shape",
                        key.rsplit('.').next().unwrap()
                    ),
                );
                None
            }
        }
    };
    let shape = match shape_name {
        Some("box") => match &s.size {
            Some(v) => {
                // In 2D the size is [x, y], the thickness apart (default d).
                let v2;
                let v = if plane && v.get_ref().len() == 2 {
                    let th = match (&s.thickness, d) {
                        (Some(t), _) => t.get_ref().clone(),
                        (None, Some(d)) => Quantity::Number(d),
                        (None, None) => Quantity::Number(1.0),
                    };
                    let mut vals = v.get_ref().clone();
                    vals.push(th);
                    v2 = Spanned::new(v.span(), vals);
                    &v2
                } else {
                    v
                };
                let sz = vector(&mut c, v, "specimen.size", Dim::Length);
                if let Some(sz) = sz {
                    if sz.min_element() <= 0.0 {
                        c.bad_value(
                            v.span(),
                            "specimen.size",
                            format!("{:?}", sz.to_array()),
                            "every size must be positive".into(),
                        );
                    }
                }
                sz.map(|size| Shape::Box { size })
            }
            None => {
                c.problem(
                    s_span.clone(),
                    "specimen.size",
                    "missing key `size` for this shape".into(),
                );
                None
            }
        },
        Some("cylinder") if plane => {
            c.bad_value(
                s.shape.span(),
                "specimen.shape",
                "\"cylinder\"".into(),
                "is a 3D shape; in 2D use \"box\" (a rectangle) or \"disc\"".into(),
            );
            None
        }
        Some("cylinder") => {
            let dia = need(&mut c, &s.diameter, "specimen.diameter");
            let len = need(&mut c, &s.length, "specimen.length");
            match (dia, len, axis) {
                (Some(diameter), Some(length), Some(axis)) => Some(Shape::Cylinder {
                    diameter,
                    length,
                    axis,
                }),
                _ => None,
            }
        }
        Some("disc") => {
            let dia = need(&mut c, &s.diameter, "specimen.diameter");
            let th = need(&mut c, &s.thickness, "specimen.thickness");
            let axis = if plane { Some(Axis::Z) } else { axis };
            match (dia, th, axis) {
                (Some(diameter), Some(thickness), Some(axis)) => Some(Shape::Disc {
                    diameter,
                    thickness,
                    axis,
                }),
                _ => None,
            }
        }
        _ => None,
    };
    // The test protocol, and the element size its resolution asks for.
    let test = sf
        .test
        .as_ref()
        .and_then(|t| crate::protocol::parse(&mut c, t, plane, scenario_dir));
    let mut test = test;
    if let (Some(p), Some(t)) = (test.as_mut(), &sf.test) {
        crate::protocol::resolve_shpb(&mut c, t, p, options.striker_velocity);
    }
    if let Some(t) = &sf.test {
        for (present, what) in [
            (!sf.boundary.is_empty(), "[[boundary]]"),
            (sf.measure.is_some(), "[measure]"),
            (sf.cell.is_some(), "[cell]"),
            (sf.run.duration.is_some(), "run.duration"),
            (sf.run.axial_strain.is_some(), "run.axial_strain"),
        ] {
            if present {
                c.problem(
                    t.span(),
                    "test",
                    format!("sets up the loading and the end of the run itself; remove {what} (or the [test])"),
                );
            }
        }
    }
    let resolution = options
        .resolution
        .or(test.as_ref().and_then(|t| t.resolution));
    if let (Some(r), Some(shape)) = (resolution, &shape) {
        d = Some(crate::protocol::width(shape, plane) / r);
    }
    let lattice = match packing {
        Some("simple-cubic") => Lattice::SimpleCubic,
        Some("hexagonal") | Some("jittered-hexagonal") => Lattice::Hexagonal,
        Some("square") => Lattice::Square,
        _ => Lattice::Fcc,
    };
    let dimension = if plane {
        Dimension::PlaneStrain
    } else {
        Dimension::Three
    };
    // Absurd sizes are refused before anything is allocated.
    if let (Some(shape), Some(d)) = (&shape, d) {
        let e = shape.extent();
        let count = e.x * e.y * e.z / lattice.nominal_volume(d, e.z);
        let max = options.max_elements.unwrap_or(MAX_ELEMENTS);
        if count > max {
            c.bad_value(
                s.element_size.span(),
                "specimen.element_size",
                s.element_size.get_ref().to_string(),
                format!("gives about {count:.2e} elements; at most {max:.0e} are allowed"),
            );
        } else if let Some(total) = machine_memory() {
            let need = memory_estimate(count, rings(kinetics.as_ref()));
            if need > MEMORY_SHARE * total && !options.allow_large_memory {
                c.bad_value(
                    s.element_size.span(),
                    "specimen.element_size",
                    s.element_size.get_ref().to_string(),
                    format!(
                        "gives about {count:.2e} elements, which need about {:.1} GiB of memory; this machine has {:.1} GiB; use a larger element size, or pass --allow-large-memory to try anyway",
                        need / GIB,
                        total / GIB
                    ),
                );
            }
        }
    }

    // Run.
    let run = sf.run.clone();
    let kappa = c.optional(
        &run.time_step_factor,
        "run.time_step_factor",
        Dim::Dimensionless,
        DEFAULT_TIME_STEP_FACTOR,
        |v| v > 0.0,
        "must be positive",
    );
    let damping = c.optional(
        &run.damping,
        "run.damping",
        Dim::Rate,
        0.0,
        |v| v >= 0.0,
        "must not be negative",
    );
    let duration = run.duration.as_ref().and_then(|q| {
        c.bounded(
            q,
            "run.duration",
            Dim::Time,
            |v| v > 0.0,
            "must be positive",
        )
    });
    let stop_strain = run.axial_strain.as_ref().and_then(|q| {
        c.bounded(
            q,
            "run.axial_strain",
            Dim::Dimensionless,
            |v| v > 0.0 && v < 1.0,
            "must be between 0 and 1",
        )
    });
    if run.duration.is_none() && run.axial_strain.is_none() && sf.test.is_none() {
        c.problem(
            0..0,
            "run",
            "needs `duration` or `axial_strain` to know when to stop".into(),
        );
    }
    if run.axial_strain.is_some()
        && sf
            .measure
            .as_ref()
            .is_none_or(|m| m.get_ref().top.is_none() || m.get_ref().bottom.is_none())
    {
        c.problem(
            0..0,
            "run.axial_strain",
            "needs [measure] with `axis`, `top` and `bottom` groups".into(),
        );
    }

    // Output.
    let frames = sf
        .output
        .frames
        .as_ref()
        .map(|v| *v.get_ref())
        .unwrap_or(DEFAULT_FRAMES);
    if let Some(f) = &sf.output.frames {
        if !(0..=100_000).contains(f.get_ref()) {
            c.bad_value(
                f.span(),
                "output.frames",
                f.get_ref().to_string(),
                "must be between 0 and 100000".into(),
            );
        }
    }
    if let Some(h) = &sf.output.checkpoint_every {
        if *h.get_ref() < 1 {
            c.bad_value(
                h.span(),
                "output.checkpoint_every",
                h.get_ref().to_string(),
                "must be a positive number of steps".into(),
            );
        }
    }
    let checkpoint_minutes = c
        .optional(
            &sf.output.checkpoint_minutes,
            "output.checkpoint_minutes",
            Dim::Dimensionless,
            DEFAULT_CHECKPOINT_MINUTES,
            |v| v > 0.0,
            "must be a positive number of minutes",
        )
        .unwrap_or(DEFAULT_CHECKPOINT_MINUTES);
    if let Some(h) = &sf.output.history_every {
        if *h.get_ref() < 1 {
            c.bad_value(
                h.span(),
                "output.history_every",
                h.get_ref().to_string(),
                "must be a positive number of steps".into(),
            );
        }
    }

    // Stop here if the basics are wrong: the rest needs them.
    let (
        Some(density),
        Some(young),
        Some(nu),
        Some(d),
        Some(shape),
        Some(jitter),
        Some(kappa),
        Some(damping),
        Some(friction),
    ) = (
        density, young, nu, d, shape, jitter, kappa, damping, friction,
    )
    else {
        return Err(c.finish(file).unwrap_err());
    };
    if !c.problems.is_empty() {
        return Err(c.finish(file).unwrap_err());
    }
    let mut material = Material {
        name: m.name.clone().unwrap_or_else(|| "material".into()),
        density,
        youngs_modulus: young,
        poisson_ratio: nu,
        plasticity,
        fracture,
        friction,
        kinetics,
    };
    let mut kappa = kappa;
    let limit = stability_limit(&material, dimension);
    // The test's rate: slow ones run faster with scaled kinetic times.
    let axis_default = axis.unwrap_or(Axis::Z);
    let mut test_setup = None;
    if let (Some(params), Some(t)) = (&test, &sf.test) {
        let load_axis = crate::protocol::load_axis(params, &shape, axis_default, plane);
        let length = shape.extent()[load_axis.index()];
        let transit = length / material.p_wave_speed();
        let kind = params.kind;
        let estimate =
            mca_lab::protocol::strain_estimate(&material, kind, params.pressure).or(params
                .max_strain
                .map(|e| e / crate::protocol::MAX_STRAIN_FACTOR));
        let requested = options
            .strain_rate
            .or(params.strain_rate)
            .or(params.rates.first().copied());
        // An SHPB test has no strain rate of its own: the plan takes the
        // bound of the pulse's.
        let shpb = kind == mca_lab::protocol::TestKind::Shpb;
        let (estimate, requested) = if shpb {
            let (e, r) = crate::protocol::shpb_estimates(params, &material, length);
            (Some(e), Some(r))
        } else {
            (estimate, requested)
        };
        match (estimate, requested) {
            (None, _) => c.problem(
                t.span(),
                "test.max_strain",
                "is needed: the material has neither plasticity nor fracture to fail by".into(),
            ),
            (_, None) => c.problem(
                t.span(),
                "test.strain_rate",
                "missing key `strain_rate` (or give the rates to `mca sweep`)".into(),
            ),
            (Some(est), Some(req)) => {
                let rate = mca_lab::protocol::plan_rate(
                    req,
                    est,
                    transit,
                    params.min_transits,
                    params.time_scaling,
                );
                let mut notes = Vec::new();
                let kinetics = material.kinetics.clone();
                if rate.scaled() {
                    notes.push(format!(
                        "{} is too slow to simulate directly: it runs at {} (loading to the estimated failure strain {:.2e} spans {:.0} wave transits, so inertia is negligible) with the kinetic times multiplied by {:.3e}, none below the lesser of itself and two wave transits",
                        crate::units::format_quantity(req, Dim::Rate),
                        crate::units::format_quantity(rate.simulated, Dim::Rate),
                        est,
                        rate.transits,
                        rate.time_scale
                    ));
                    if let Some(kn) = material.kinetics.as_mut() {
                        for (law, name) in [
                            (&mut kn.relaxation_time, "relaxation_time"),
                            (&mut kn.incubation_time, "incubation_time"),
                            (&mut kn.breaking_time, "breaking_time"),
                        ] {
                            if law.max_time() <= 0.0 {
                                continue;
                            }
                            let scale = |t: f64| {
                                mca_lab::protocol::scaled_time(t, rate.time_scale, transit)
                            };
                            let q = |v: f64| crate::units::format_quantity(v, Dim::Time);
                            if !law.is_constant() {
                                let (a, b) = (law.max_time(), law.min_time());
                                *law = law.map_times(scale);
                                notes.push(format!(
                                    "{name} law from {} to {} scaled to {} to {}, each time as a constant time would be",
                                    q(a), q(b), q(law.max_time()), q(law.min_time())
                                ));
                                continue;
                            }
                            let t0 = law.max_time();
                            let t1 = scale(t0);
                            *law = TimeLaw::Constant(t1);
                            notes.push(if t1 == t0 {
                                format!("{name} {} kept: it is shorter than two wave transits ({}), so it shapes the crack dynamics and its effect at the simulated rate is below 2/{:.0}", q(t0), q(mca_lab::protocol::KEEP_TRANSITS * transit), rate.transits)
                            } else {
                                format!("{name} {} scaled to {}", q(t0), q(t1))
                            });
                        }
                    }
                }
                // (An SHPB's rate is only a bound; its run measures it.)
                if !shpb {
                    notes.extend(crate::protocol::inertia_warning(
                        rate.simulated,
                        rate.transits,
                    ));
                }
                let ramp = match &params.shpb {
                    Some(sh) => sh.pulse.shaper,
                    None => params
                        .ramp
                        .unwrap_or((10.0 * transit).min(0.2 * est / rate.simulated)),
                };
                let max_strain = match &params.shpb {
                    Some(_) => params.max_strain.unwrap_or(0.5),
                    None => params
                        .max_strain
                        .unwrap_or(crate::protocol::MAX_STRAIN_FACTOR * est),
                }
                .min(0.5);
                test_setup = Some(crate::protocol::TestSetup {
                    params: params.clone(),
                    rate,
                    strain_estimate: est,
                    transit_time: transit,
                    ramp,
                    max_strain,
                    notes,
                    kinetics,
                    shpb: None,
                });
            }
        }
        if !c.problems.is_empty() {
            return Err(c.finish(file).unwrap_err());
        }
    }
    if kappa > limit && !options.allow_unstable {
        let q = run.time_step_factor.as_ref().unwrap();
        c.bad_value(
            q.span(),
            "run.time_step_factor",
            q.get_ref().to_string(),
            format!("is above the stability limit {limit:.3} for this material; use at most {limit:.3} (0.1 to 0.2 recommended)"),
        );
    }
    // The time step must resolve the kinetic times (spec §4.7).
    // A scaled run instead drops a time whose effect ε̇ t / ε_f is below
    // 1e-3, or takes a smaller step to resolve it.
    let c_p = material.p_wave_speed();
    if let (Some(ts), Some(kn)) = (&mut test_setup, material.kinetics.as_mut()) {
        if ts.rate.scaled() {
            let rate = ts.rate.simulated;
            for (law, per, name) in [
                (&mut kn.incubation_time, 20.0, "incubation_time"),
                (&mut kn.breaking_time, 10.0, "breaking_time"),
            ] {
                let t = law.min_time();
                let dt = kappa.min(limit) * d / c_p;
                if t > 0.0 && dt > t / per * (1.0 + 1e-9) {
                    let effect = rate * t / ts.strain_estimate;
                    if effect < 1e-3 {
                        ts.notes.push(format!(
                            "the scaled {name} {} is below the time step and its effect ε̇·t/ε_f = {effect:.1e} is negligible: taken as 0",
                            crate::units::format_quantity(t, Dim::Time)
                        ));
                        *law = TimeLaw::Constant(0.0);
                    } else {
                        let k = kappa.min(limit) * (t / per) / dt;
                        ts.notes.push(format!(
                            "time_step_factor lowered from {kappa:.3} to {k:.4} to resolve the scaled {name} {}",
                            crate::units::format_quantity(t, Dim::Time)
                        ));
                        kappa = k;
                    }
                }
            }
        }
    }
    if let (Some(kn), Some(ks)) = (&material.kinetics, &m.kinetics) {
        let dt = kappa.min(limit) * d / material.p_wave_speed();
        let ks = ks.get_ref();
        for (t, per, q, name) in [
            (
                kn.incubation_time.min_time(),
                20.0,
                &ks.incubation_time,
                "incubation_time",
            ),
            (
                kn.breaking_time.min_time(),
                10.0,
                &ks.breaking_time,
                "breaking_time",
            ),
        ] {
            if t > 0.0 && dt > t / per * (1.0 + 1e-9) {
                // A law's shortest time stands for the law.
                let (span, key, value) = match (q, name, &ks.incubation_law) {
                    (Some(q), _, _) => (
                        q.span(),
                        format!("material.kinetics.{name}"),
                        q.get_ref().to_string(),
                    ),
                    (None, "incubation_time", Some(l)) => (
                        l.span(),
                        "material.kinetics.incubation_law".to_string(),
                        format!(
                            "(shortest time {})",
                            crate::units::format_quantity(t, Dim::Time)
                        ),
                    ),
                    _ => (0..0, format!("material.kinetics.{name}"), String::new()),
                };
                c.bad_value(
                    span,
                    &key,
                    value,
                    format!(
                        "is not resolved by the time step {}: it needs Δt ≤ {name}/{per:.0} = {}, {:.1} times smaller; lower run.time_step_factor to {:.3} or the element size",
                        crate::units::format_quantity(dt, Dim::Time),
                        crate::units::format_quantity(t / per, Dim::Time),
                        dt / (t / per),
                        kappa.min(limit) * (t / per) / dt
                    ),
                );
            }
        }
        if !c.problems.is_empty() {
            return Err(c.finish(file).unwrap_err());
        }
    }
    let spec = SpecimenSpec {
        lattice,
        element_size: d,
        shape: shape.clone(),
        jitter,
        seed: seed.max(0) as u64,
        periodic,
    };
    let specimen = match specimens.map_or_else(|| Specimen::build(&spec), |c| c.get(&spec)) {
        Ok(sp) => Some(sp),
        Err(e) => {
            let (key, q) = match &e {
                SpecimenError::ElementTooLarge { .. } => {
                    ("specimen.element_size", Some(&s.element_size))
                }
                SpecimenError::Geometry(_) => ("specimen.jitter", s.jitter.as_ref()),
                _ => ("specimen", None),
            };
            match q {
                Some(q) => c.bad_value(q.span(), key, q.get_ref().to_string(), e.to_string()),
                None => c.problem(s_span.clone(), key, e.to_string()),
            }
            None
        }
    };
    let Some(mut specimen) = specimen else {
        return Err(c.finish(file).unwrap_err());
    };
    let n = specimen.positions.len();
    let sim = Simulation::from_specimen(
        &mut specimen,
        vec![material.clone()],
        vec![0; n],
        kappa.min(limit),
    );
    let mut sim = match sim {
        Ok(sim) => sim,
        Err(SimError::Unstable { .. }) | Err(_) => return Err(c.finish(file).unwrap_err()),
    };
    sim.dt = kappa * d / material.p_wave_speed();
    sim.damping = damping;

    // The test's loading.
    let mut max_ramp = 0.0f64;
    let mut test_measures = None;
    let mut test_length = None;
    let mut shpb_run = None;
    if let (Some(ts), Some(t)) = (&test_setup, &sf.test) {
        let la = crate::protocol::load_axis(&ts.params, &shape, axis_default, plane);
        test_measures = crate::protocol::setup(
            &mut c,
            t.span(),
            &ts.params,
            la,
            ts.rate.simulated,
            ts.ramp,
            &mut sim,
            &specimen,
            &material,
            d,
        );
        if test_measures.is_none() {
            return Err(c.finish(file).unwrap_err());
        }
        max_ramp = ts.ramp;
        if let Some(m) = &test_measures {
            shpb_run = crate::protocol::shpb_setup(&mut c, t.span(), ts, m, &sim, &material, la);
            if ts.params.shpb.is_some() && shpb_run.is_none() {
                return Err(c.finish(file).unwrap_err());
            }
        }
        test_length = Some(shape.extent()[la.index()]);
    }

    if let (Some(ts), Some(r)) = (test_setup.as_mut(), &shpb_run) {
        ts.shpb = Some(r.clone());
    }

    // Boundaries.
    let mut names: Vec<String> = Vec::new();
    for (k, b) in sf.boundary.iter().enumerate() {
        let b = b.get_ref();
        let key = |f: &str| format!("boundary[{k}].{f}");
        let name = b.name.get_ref().clone();
        if names.contains(&name) {
            c.bad_value(
                b.name.span(),
                &key("name"),
                format!("\"{name}\""),
                "is used by another boundary".into(),
            );
        }
        names.push(name.clone());
        let sel = b.select.get_ref();
        let selection = if sel.all == Some(true) {
            Some(Selection::All)
        } else if let (Some(side), Some(ax)) = (&sel.side, &sel.axis) {
            let side = c.choice(side, &key("select.side"), &["min", "max"]);
            let ax = axis_of(&mut c, ax, &key("select.axis"));
            let depth = c.optional(
                &sel.depth,
                &key("select.depth"),
                Dim::Length,
                0.5 * d,
                |v| v >= 0.0,
                "must not be negative",
            );
            match (side, ax, depth) {
                (Some(side), Some(axis), Some(depth)) => Some(Selection::Layer {
                    axis,
                    max: side == "max",
                    depth,
                }),
                _ => None,
            }
        } else if let (Some(lo), Some(hi)) = (&sel.min, &sel.max) {
            match (
                vector(&mut c, lo, &key("select.min"), Dim::Length),
                vector(&mut c, hi, &key("select.max"), Dim::Length),
            ) {
                (Some(min), Some(max)) => Some(Selection::Region { min, max }),
                _ => None,
            }
        } else {
            c.problem(
                b.select.span(),
                &key("select"),
                "must be { all = true }, { side = \"min\"|\"max\", axis = \"x\"|\"y\"|\"z\", depth = ... } or { min = [...], max = [...] }".into(),
            );
            None
        };
        let Some(selection) = selection else { continue };
        let members = selection.select(&sim.elements.pos0);
        if members.is_empty() {
            c.problem(b.select.span(), &key("select"), "selects no element".into());
            continue;
        }
        let g = sim.add_group(Group { name, members });
        let ramp = c
            .optional(
                &b.ramp,
                &key("ramp"),
                Dim::Time,
                0.0,
                |v| v >= 0.0,
                "must not be negative",
            )
            .unwrap_or(0.0);
        let release = b.release.as_ref().and_then(|q| {
            c.bounded(
                q,
                &key("release"),
                Dim::Time,
                |v| v > 0.0,
                "must be positive",
            )
        });
        if let Some(v) = &b.velocity {
            let mut comps = [None; 3];
            for (a, q) in v.get_ref().components().iter().enumerate() {
                if let Some(q) = q {
                    comps[a] = c.quantity(
                        q,
                        &key(&format!("velocity.{}", ["x", "y", "z"][a])),
                        Dim::Velocity,
                    );
                }
            }
            max_ramp = max_ramp.max(ramp);
            sim.drivers.push(Driver {
                group: g,
                velocity: comps,
                ramp,
                release,
                fix_rotation: b.fix_rotation.unwrap_or(false),
            });
        } else if b.fix_rotation == Some(true) {
            sim.drivers.push(Driver {
                group: g,
                velocity: [None; 3],
                ramp,
                release,
                fix_rotation: true,
            });
        }
    }

    // Periodic cell.
    if let Some(cell) = &sf.cell {
        let cs = cell.get_ref();
        if !periodic.iter().any(|p| *p) {
            c.problem(
                cell.span(),
                "cell",
                "needs a specimen periodic along at least one axis (specimen.periodic)".into(),
            );
        }
        if let Some(l) = &cs.velocity_gradient {
            let rows = l.get_ref();
            if rows.len() != 3 || rows.iter().any(|r| r.len() != 3) {
                c.bad_value(
                    l.span(),
                    "cell.velocity_gradient",
                    "a table of other shape".into(),
                    "must be 3 rows of 3 rates".into(),
                );
            } else {
                let mut m = DMat3::ZERO;
                for (a, row) in rows.iter().enumerate() {
                    for (b, q) in row.iter().enumerate() {
                        let v = match q {
                            Quantity::Number(x) => Some(*x),
                            Quantity::Text(t) => crate::units::parse_quantity(t, Dim::Rate)
                                .map_err(|e| {
                                    c.bad_value(
                                        l.span(),
                                        "cell.velocity_gradient",
                                        format!("\"{t}\""),
                                        e.to_string(),
                                    )
                                })
                                .ok(),
                        };
                        if let Some(v) = v {
                            m.col_mut(b)[a] = v;
                        }
                    }
                }
                sim.cell.velocity_gradient = m;
            }
        }
        let ramp = c
            .optional(
                &cs.ramp,
                "cell.ramp",
                Dim::Time,
                0.0,
                |v| v >= 0.0,
                "must not be negative",
            )
            .unwrap_or(0.0);
        sim.cell.ramp = ramp;
        max_ramp = max_ramp.max(ramp);
        if let Some(st) = &cs.stress {
            for (a, q) in st.get_ref().components().iter().enumerate() {
                if let Some(q) = q {
                    sim.cell.stress_control[a] = c.quantity(
                        q,
                        &format!("cell.stress.{}", ["x", "y", "z"][a]),
                        Dim::Pressure,
                    );
                }
            }
            sim.cell.control_modulus = material.p_wave_modulus();
            sim.cell.control_time = c
                .optional(
                    &cs.control_time,
                    "cell.control_time",
                    Dim::Time,
                    20.0 * sim.dt,
                    |v| v > 0.0,
                    "must be positive",
                )
                .unwrap_or(20.0 * sim.dt);
        }
    }

    // Measurements.
    let mut measures = test_measures.unwrap_or_default();
    let mut length = test_length.unwrap_or(shape.extent().max_element());
    if let Some(ms) = &sf.measure {
        let ms = ms.get_ref();
        let axis = axis_of(&mut c, &ms.axis, "measure.axis");
        let group = |c: &mut Checker, g: &Option<Spanned<String>>, key: &str| -> Option<usize> {
            let g = g.as_ref()?;
            let found = sim.group_index(g.get_ref());
            if found.is_none() {
                c.bad_value(
                    g.span(),
                    key,
                    format!("\"{}\"", g.get_ref()),
                    "names no [[boundary]]".into(),
                );
            }
            found
        };
        measures.top = group(&mut c, &ms.top, "measure.top");
        measures.bottom = group(&mut c, &ms.bottom, "measure.bottom");
        if let Some(axis) = axis {
            let a = axis.index();
            measures.axis = Some(axis);
            measures.area = specimen.cross_section(axis);
            length = specimen.length(axis);
            let (lo, hi) = (-length / 6.0, length / 6.0);
            measures.lateral = (0..n as u32)
                .filter(|&k| {
                    let x = sim.elements.pos0[k as usize][a];
                    x >= lo && x <= hi
                })
                .collect();
            measures.moduli = ms.moduli.unwrap_or(false);
            if let Some(w) = &ms.wave_speed {
                let ws = w.get_ref();
                let st = ws.stations.get_ref();
                let fr: Vec<f64> = st
                    .iter()
                    .filter_map(|q| match q {
                        Quantity::Number(v) if (0.0..=1.0).contains(v) => Some(*v),
                        _ => None,
                    })
                    .collect();
                if fr.len() != 2 || fr[0] >= fr[1] {
                    c.bad_value(
                        ws.stations.span(),
                        "measure.wave_speed.stations",
                        format!("{st:?}"),
                        "must be two increasing fractions of the length between 0 and 1".into(),
                    );
                } else {
                    let level = c
                        .optional(
                            &ws.level,
                            "measure.wave_speed.level",
                            Dim::Dimensionless,
                            0.5,
                            |v| v > 0.0 && v < 1.0,
                            "must be between 0 and 1",
                        )
                        .unwrap_or(0.5);
                    let v_drive = sim
                        .drivers
                        .iter()
                        .find_map(|dr| dr.velocity[a])
                        .unwrap_or(0.0);
                    if v_drive == 0.0 {
                        c.problem(
                            w.span(),
                            "measure.wave_speed",
                            format!("needs a boundary driven along {axis:?}"),
                        );
                    }
                    let pos = &sim.elements.pos0;
                    let xmin = pos.iter().map(|p| p[a]).fold(f64::INFINITY, f64::min);
                    let xmax = pos.iter().map(|p| p[a]).fold(f64::NEG_INFINITY, f64::max);
                    let x = [xmin + fr[0] * (xmax - xmin), xmin + fr[1] * (xmax - xmin)];
                    let slab = |x0: f64| -> Vec<u32> {
                        (0..n as u32)
                            .filter(|&k| (pos[k as usize][a] - x0).abs() <= 0.75 * d)
                            .collect()
                    };
                    measures.wave = Some(WaveProbe {
                        axis,
                        stations: [slab(x[0]), slab(x[1])],
                        x,
                        level: level * v_drive,
                    });
                }
            }
        }
    }

    // Length of the run.
    let n_steps = match (duration, stop_strain, &test_setup) {
        (_, _, Some(_)) if shpb_run.is_some() => {
            let d = shpb_run.as_ref().map(|r| r.duration).unwrap_or(0.0);
            (d / sim.dt).ceil() as u64
        }
        (_, _, Some(ts)) => (1.02 * ts.time_to_strain(ts.max_strain) / sim.dt).ceil() as u64,
        (Some(t), _, _) => (t / sim.dt).ceil() as u64,
        (None, Some(eps), None) => {
            // Estimate from the driven separation rate; the strain stops it.
            let a = measures.axis.map(|a| a.index()).unwrap_or(2);
            let rate = sim
                .drivers
                .iter()
                .filter_map(|dr| dr.velocity[a])
                .map(f64::abs)
                .sum::<f64>()
                / length;
            if rate > 0.0 {
                (((eps / rate) + max_ramp) / sim.dt * 1.5).ceil() as u64
            } else {
                c.problem(
                    0..0,
                    "run.axial_strain",
                    "no boundary is driven along the measure axis".into(),
                );
                0
            }
        }
        _ => 0,
    };
    if n_steps > 1_000_000_000 {
        let key = if test_setup.is_some() {
            "test.strain_rate"
        } else {
            "run.duration"
        };
        c.problem(
            0..0,
            key,
            format!("needs {n_steps} steps; at most 1e9 are allowed"),
        );
    }
    let every = sf
        .output
        .history_every
        .as_ref()
        .map(|v| (*v.get_ref()).max(1) as u64)
        .unwrap_or((n_steps / 2000).max(1));
    c.finish(file)?;

    // The resolved scenario: defaults filled, quantities SI.
    {
        let ms = sf.material.get_mut();
        ms.name = Some(material.name.clone());
        ms.density = sp(num(density));
        ms.youngs_modulus = sp(num(young));
        ms.poisson_ratio = sp(num(nu));
        ms.friction = Some(sp(num(friction)));
        let norm = |q: &mut Option<Spanned<Quantity>>, dim: Dim| {
            if let Some(v) = q.as_ref().and_then(|q| si(q, dim)) {
                *q = Some(sp(num(v)));
            }
        };
        if let Some(pl) = ms.plasticity.as_mut() {
            let pl = pl.get_mut();
            norm(&mut pl.yield_stress, Dim::Pressure);
            norm(&mut pl.compressive_yield, Dim::Pressure);
            norm(&mut pl.tensile_yield, Dim::Pressure);
            norm(&mut pl.hardening, Dim::Pressure);
            if let Some(t) = pl.hardening_table.as_mut() {
                for q in t.get_mut().yield_stress.iter_mut() {
                    if let Quantity::Text(txt) = q {
                        if let Ok(v) = crate::units::parse_quantity(txt, Dim::Pressure) {
                            *q = num(v);
                        }
                    }
                }
            }
        }
        if let Some(kn) = ms.kinetics.as_mut() {
            let kn = kn.get_mut();
            let (rel_law, inc_law) = (kn.relaxation_law.is_some(), kn.incubation_law.is_some());
            for (q, law) in [
                (&mut kn.relaxation_time, rel_law),
                (&mut kn.incubation_time, inc_law),
                (&mut kn.breaking_time, false),
            ] {
                // A law stands instead of its constant time.
                if !law {
                    let v = q.as_ref().and_then(|q| si(q, Dim::Time)).unwrap_or(0.0);
                    *q = Some(sp(num(v)));
                }
            }
            for law in [&mut kn.relaxation_law, &mut kn.incubation_law]
                .into_iter()
                .flatten()
            {
                let l = law.get_mut();
                for (list, dim) in [(&mut l.time, Dim::Time), (&mut l.strain_rate, Dim::Rate)] {
                    for q in list.iter_mut().flatten() {
                        if let Some(v) = si(q, dim) {
                            *q = sp(num(v));
                        }
                    }
                }
            }
        }
        if let Some(fr) = ms.fracture.as_mut() {
            let fr = fr.get_mut();
            for q in [&mut fr.compressive_strength, &mut fr.tensile_strength] {
                if let Some(v) = si(q, Dim::Pressure) {
                    *q = sp(num(v));
                }
            }
        }
        let ss = sf.specimen.get_mut();
        ss.element_size = sp(num(d));
        ss.packing = Some(sp(packing.unwrap_or("fcc").to_string()));
        ss.jitter = Some(sp(num(jitter)));
        ss.seed = Some(sp(seed));
        match shape {
            Shape::Box { size } => ss.size = Some(sp(size.to_array().map(num).to_vec())),
            Shape::Cylinder {
                diameter,
                length,
                axis,
            } => {
                ss.diameter = Some(sp(num(diameter)));
                ss.length = Some(sp(num(length)));
                ss.axis = Some(sp(["x", "y", "z"][axis.index()].to_string()));
            }
            Shape::Disc {
                diameter,
                thickness,
                axis,
            } => {
                ss.diameter = Some(sp(num(diameter)));
                ss.thickness = Some(sp(num(thickness)));
                ss.axis = Some(sp(["x", "y", "z"][axis.index()].to_string()));
            }
        }
        sf.run.time_step_factor = Some(sp(num(kappa)));
        sf.run.damping = Some(sp(num(damping)));
        if let Some(t) = duration {
            sf.run.duration = Some(sp(num(t)));
        }
        if let (Some(ts), Some(t)) = (&test_setup, sf.test.as_mut()) {
            let t = t.get_mut();
            let p = &ts.params;
            if let Some(sh) = &p.shpb {
                crate::protocol::resolve_shpb_section(t, sh);
            } else {
                t.strain_rate = Some(sp(num(ts.rate.requested)));
                t.ramp = Some(sp(num(ts.ramp)));
            }
            t.platens = Some(sp(if p.bonded { "bonded" } else { "free-slip" }.to_string()));
            if p.kind == mca_lab::protocol::TestKind::ConfinedCompression {
                t.confining_pressure = Some(sp(num(p.pressure)));
            }
            t.stop_drop = Some(sp(num(p.stop_drop)));
            t.max_strain = Some(sp(num(ts.max_strain)));
            t.time_scaling = Some(p.time_scaling);
            t.min_transits = Some(sp(num(p.min_transits)));
            if let Some(r) = &mut t.reference_rate {
                *r = sp(num(p.reference_rate.unwrap_or(0.0)));
            }
            if !p.rates.is_empty() {
                t.rates = Some(sp(p.rates.iter().map(|r| num(*r)).collect()));
            }
        }
        sf.output.checkpoint_minutes = Some(sp(num(checkpoint_minutes)));
        sf.output.frames = Some(sp(frames));
        sf.output.history_every = Some(sp(every as i64));
        sf.output.pairs = Some(sf.output.pairs.unwrap_or(true));
        for b in sf.boundary.iter_mut() {
            let b = b.get_mut();
            if let Some(v) = b.velocity.as_mut() {
                normalize_vector(v.get_mut(), Dim::Velocity);
            }
            b.ramp = Some(sp(num(b
                .ramp
                .as_ref()
                .and_then(|q| si(q, Dim::Time))
                .unwrap_or(0.0))));
            b.fix_rotation = Some(b.fix_rotation.unwrap_or(false));
        }
    }
    let resolved = toml::to_string(&sf).unwrap_or_default();
    let pair_frames = sf.output.pairs.unwrap_or(true);
    let can_break = material.fracture.is_some();
    let plan = Plan {
        sim,
        n_steps,
        stop_strain: test_setup.as_ref().map(|t| t.max_strain).or(stop_strain),
        stop_drop: test_setup
            .as_ref()
            .map(|t| t.params.stop_drop)
            .filter(|d| *d > 0.0),
        fit_band: test_setup.as_ref().map(|_| (0.1, 0.5)),
        fragments: can_break,
        shpb: shpb_run.as_ref().map(|r| r.setup.clone()),
        history_every: every,
        frames: frames.max(0) as u64,
        pair_frames,
        measures,
        ramp: max_ramp,
    };
    Ok(Built {
        plan,
        resolved: format!(
            "# Resolved scenario: every default filled in, quantities in SI units.\n{resolved}"
        ),
        geometry: specimen.geometry.clone(),
        kappa: (kappa, limit),
        p_wave_speed: material.p_wave_speed(),
        material,
        length,
        test: test_setup,
        checkpoint_every: sf
            .output
            .checkpoint_every
            .as_ref()
            .map(|v| (*v.get_ref()).max(1) as u64),
        checkpoint_minutes,
    })
}

/// What a time law built from a DIF table needs of the material.
struct LawBasis<'a> {
    young: f64,
    nu: f64,
    density: f64,
    fracture: Option<&'a DruckerPrager>,
    plasticity: Option<&'a Nikolaevsky>,
}

/// A `[material.kinetics.*_law]` section: a table of times at stress
/// ratios, or the law built from a (strain rate, DIF) table of one mode
/// (incubation: the fracture strengths of the mode; relaxation: its yield
/// stress and the E_eff of K-DIF2).
fn time_law(
    c: &mut Checker,
    law: &Spanned<TimeLawSection>,
    key: &str,
    relax: bool,
    basis: &LawBasis,
) -> Option<TimeLaw> {
    let ls = law.get_ref();
    let span = law.span();
    match (&ls.ratio, &ls.time, &ls.mode, &ls.strain_rate, &ls.dif) {
        (Some(ratio), Some(time), None, None, None) => {
            let mut times = Vec::new();
            for (k, q) in time.iter().enumerate() {
                times.push(c.quantity(q, &format!("{key}.time[{}]", k + 1), Dim::Time));
            }
            let times: Option<Vec<f64>> = times.into_iter().collect();
            match TimeLaw::table(ratio.clone(), times?) {
                Ok(l) => Some(l),
                Err(e) => {
                    use mca_core::kinetics::TableError;
                    let t = |v: f64| crate::units::format_quantity(v, Dim::Time);
                    let message = match e {
                        TableError::Time { index, value } => {
                            format!("time {} at point {index} must be positive", t(value))
                        }
                        TableError::Increasing { ratio, value, before } => format!(
                            "time {} at ratio {ratio} is above the time {} at the ratio below it; times must not increase with stress",
                            t(value),
                            t(before)
                        ),
                        e => e.to_string(),
                    };
                    c.problem(span, key, message);
                    None
                }
            }
        }
        (None, None, Some(mode), Some(rates), Some(dif)) => {
            let mode_name = c.choice(mode, &format!("{key}.mode"), &["compression", "tension"])?;
            let compression = mode_name == "compression";
            if rates.len() != dif.len() {
                c.problem(
                    span,
                    key,
                    format!(
                        "has {} strain rates but {} DIFs; give one DIF per rate",
                        rates.len(),
                        dif.len()
                    ),
                );
                return None;
            }
            let mut pts = Vec::new();
            for (k, (q, d)) in rates.iter().zip(dif).enumerate() {
                let r = c.quantity(q, &format!("{key}.strain_rate[{}]", k + 1), Dim::Rate)?;
                pts.push(mca_lab::timelaw::RatePoint {
                    strain_rate: r,
                    dif: *d,
                });
            }
            let built = if relax {
                let Some(p) = basis.plasticity else {
                    c.problem(
                        span,
                        key,
                        "a relaxation law from yield DIFs needs [material.plasticity]".into(),
                    );
                    return None;
                };
                let m = Material {
                    name: String::new(),
                    density: basis.density,
                    youngs_modulus: basis.young,
                    poisson_ratio: basis.nu,
                    plasticity: None,
                    fracture: None,
                    friction: 0.0,
                    kinetics: None,
                };
                let (mode, y) = if compression {
                    (
                        mca_lab::calibrate::Mode::Compression,
                        p.yield_stress / (1.0 - p.alpha),
                    )
                } else {
                    (
                        mca_lab::calibrate::Mode::Tension,
                        p.yield_stress / (1.0 + p.alpha),
                    )
                };
                let e_eff = mca_lab::calibrate::effective_modulus(&m, p.alpha, p.dilatancy, mode);
                mca_lab::timelaw::relaxation_from_dif(&pts, e_eff, y)
            } else {
                let Some(f) = basis.fracture else {
                    c.problem(
                        span,
                        key,
                        "an incubation law from strength DIFs needs [material.fracture]".into(),
                    );
                    return None;
                };
                let s = if compression {
                    f.compressive_strength
                } else {
                    f.tensile_strength
                };
                mca_lab::timelaw::incubation_from_dif(&pts, basis.young, s)
            };
            match built {
                Ok(l) => Some(l),
                Err(e) => {
                    let t = |v: f64| crate::units::format_quantity(v, Dim::Time);
                    let message = match e {
                        mca_lab::timelaw::LawError::TooSteep { rate, dif, time, before, reach } => format!(
                            "DIF {dif} at {rate} 1/s needs the time {}, above the {} of the point below it: the DIF rises faster than a law whose times do not increase with stress allows (keeping {} gives {reach:.3} there)",
                            t(time),
                            t(before),
                            t(before)
                        ),
                        e => e.to_string(),
                    };
                    c.problem(span, key, format!("DIF table: {message}"));
                    None
                }
            }
        }
        _ => {
            c.problem(
                span,
                key,
                "give `ratio` and `time` (a table of times), or `mode`, `strain_rate` and `dif` (a DIF table to build it from)".into(),
            );
            None
        }
    }
}

fn plasticity(
    c: &mut Checker,
    p: &Spanned<crate::scenario::PlasticitySection>,
) -> Option<Nikolaevsky> {
    let ps = p.get_ref();
    let key = "material.plasticity";
    let pos = |v: f64| v > 0.0;
    let lam = c.optional(
        &ps.dilatancy,
        &format!("{key}.dilatancy"),
        Dim::Dimensionless,
        0.0,
        |v| v > -3.0 && v < 3.0,
        "must be between -3 and 3",
    )?;
    let hardening = match (&ps.hardening, &ps.hardening_table) {
        (Some(_), Some(t)) => {
            c.problem(
                t.span(),
                &format!("{key}.hardening_table"),
                "give either `hardening` or `hardening_table`, not both".into(),
            );
            return None;
        }
        (Some(h), None) => Hardening::Linear {
            modulus: c.quantity(h, &format!("{key}.hardening"), Dim::Pressure)?,
        },
        (None, None) => Hardening::Linear { modulus: 0.0 },
        (None, Some(t)) => {
            let tk = format!("{key}.hardening_table");
            let tb = t.get_ref();
            if tb.plastic_strain.len() != tb.yield_stress.len() || tb.plastic_strain.len() < 2 {
                c.problem(t.span(), &tk, "needs `plastic_strain` and `yield_stress` of the same length, at least 2 points".into());
                return None;
            }
            if tb.plastic_strain[0] != 0.0
                || tb
                    .plastic_strain
                    .windows(2)
                    .any(|w| w[1] <= w[0] || w[1].is_nan())
            {
                c.bad_value(
                    t.span(),
                    &format!("{tk}.plastic_strain"),
                    format!("{:?}", tb.plastic_strain),
                    "must start at 0 and increase strictly".into(),
                );
                return None;
            }
            let mut ys = Vec::new();
            for q in &tb.yield_stress {
                let v = match q {
                    Quantity::Number(v) => Some(*v),
                    Quantity::Text(t) => crate::units::parse_quantity(t, Dim::Pressure).ok(),
                };
                match v {
                    Some(v) if v > 0.0 && v.is_finite() => ys.push(v),
                    _ => {
                        c.bad_value(
                            t.span(),
                            &format!("{tk}.yield_stress"),
                            q.to_string(),
                            "every yield stress must be a positive pressure".into(),
                        );
                        return None;
                    }
                }
            }
            Hardening::Table {
                plastic_strain: tb.plastic_strain.clone(),
                yield_stress: ys,
            }
        }
    };
    match (
        &ps.yield_stress,
        &ps.alpha,
        &ps.compressive_yield,
        &ps.tensile_yield,
    ) {
        (Some(y), a, None, None) => {
            let y = c.bounded(
                y,
                &format!("{key}.yield_stress"),
                Dim::Pressure,
                pos,
                "must be positive",
            )?;
            let alpha = c.optional(
                a,
                &format!("{key}.alpha"),
                Dim::Dimensionless,
                0.0,
                |v| (0.0..1.0).contains(&v),
                "must be at least 0 and less than 1",
            )?;
            let y = match &hardening {
                Hardening::Table { yield_stress, .. } => yield_stress[0],
                _ => y,
            };
            Some(Nikolaevsky {
                yield_stress: y,
                alpha,
                dilatancy: lam,
                hardening,
            })
        }
        (None, None, Some(yc), Some(yt)) => {
            let yc_v = c.bounded(
                yc,
                &format!("{key}.compressive_yield"),
                Dim::Pressure,
                pos,
                "must be positive",
            )?;
            let yt_v = c.bounded(
                yt,
                &format!("{key}.tensile_yield"),
                Dim::Pressure,
                pos,
                "must be positive",
            )?;
            if yt_v > yc_v {
                c.bad_value(
                    yt.span(),
                    &format!("{key}.tensile_yield"),
                    yt.get_ref().to_string(),
                    "must not exceed compressive_yield".into(),
                );
                return None;
            }
            Some(Nikolaevsky::from_uniaxial(yc_v, yt_v, lam, hardening))
        }
        _ => {
            c.problem(p.span(), key, "give either `yield_stress` (and `alpha`) or `compressive_yield` and `tensile_yield`".into());
            None
        }
    }
}

fn fracture(
    c: &mut Checker,
    f: &Spanned<crate::scenario::FractureSection>,
) -> Option<DruckerPrager> {
    let fs = f.get_ref();
    let key = "material.fracture";
    let sc = c.bounded(
        &fs.compressive_strength,
        &format!("{key}.compressive_strength"),
        Dim::Pressure,
        |v| v > 0.0,
        "must be positive",
    );
    let st = c.bounded(
        &fs.tensile_strength,
        &format!("{key}.tensile_strength"),
        Dim::Pressure,
        |v| v > 0.0,
        "must be positive",
    );
    let wm = match &fs.weibull_modulus {
        Some(q) => Some(c.bounded(
            q,
            &format!("{key}.weibull_modulus"),
            Dim::Dimensionless,
            |v| v > 0.0,
            "must be positive",
        )?),
        None => None,
    };
    let (sc, st) = (sc?, st?);
    if sc < st {
        c.bad_value(
            fs.compressive_strength.span(),
            &format!("{key}.compressive_strength"),
            fs.compressive_strength.get_ref().to_string(),
            "must not be below tensile_strength".into(),
        );
        return None;
    }
    let seed = fs.seed.as_ref().map(|s| *s.get_ref()).unwrap_or(1).max(0) as u64;
    Some(DruckerPrager {
        compressive_strength: sc,
        tensile_strength: st,
        weibull_modulus: wm,
        seed,
    })
}

fn si(q: &Spanned<Quantity>, dim: Dim) -> Option<f64> {
    match q.get_ref() {
        Quantity::Number(v) => Some(*v),
        Quantity::Text(t) => crate::units::parse_quantity(t, dim).ok(),
    }
}

fn normalize_vector(v: &mut VectorSection, dim: Dim) {
    for q in [&mut v.x, &mut v.y, &mut v.z].into_iter().flatten() {
        if let Some(x) = si(q, dim) {
            *q = sp(num(x));
        }
    }
}

/// Read a scenario file from disk and build it.
pub fn build_file(path: &std::path::Path) -> Result<Built, ScenarioError> {
    build_file_with(path, Options::default())
}

/// [`build_file`] with options.
pub fn build_file_with(path: &std::path::Path, options: Options) -> Result<Built, ScenarioError> {
    let (text, name) = read_scenario(path)?;
    build_with(&text, &name, options)
}

/// How many strain rates or striker velocities the `[test]` of a
/// scenario's `text` lists (`test.rates`, `test.velocities`; the longer
/// list), read without building it (0 for none, or for text that does not
/// parse: the build says why).
pub fn listed_values(text: &str) -> usize {
    let Ok(t) = toml::from_str::<toml::Table>(text) else {
        return 0;
    };
    let len = |key: &str| Some(t.get("test")?.get(key)?.as_array()?.len());
    len("rates").max(len("velocities")).unwrap_or(0)
}

/// The text of the scenario file at `path`, and its name for messages.
pub fn read_scenario(path: &std::path::Path) -> Result<(String, String), ScenarioError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| ScenarioError {
        file: name.clone(),
        problems: vec![crate::scenario::Problem {
            line: None,
            key: String::new(),
            value: None,
            message: format!("cannot be read: {e}"),
        }],
    })?;
    let text = String::from_utf8(bytes).map_err(|_| ScenarioError {
        file: name.clone(),
        problems: vec![crate::scenario::Problem {
            line: None,
            key: String::new(),
            value: None,
            message: "is not UTF-8 text (is it a TOML scenario file?)".into(),
        }],
    })?;
    Ok((text, name))
}

/// Keep the ScenarioFile type reachable for tools that edit scenarios.
pub type File = ScenarioFile;
