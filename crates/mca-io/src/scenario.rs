//! Scenario files (TOML): the schema, unit parsing, validation with line
//! numbers, and the resolved scenario with every default filled in.
//!
//! Quantities are numbers in SI or strings with units ("30 GPa", "2 mm",
//! "1 us", "100 /s"). Unknown keys are errors. Validation reports every
//! problem it finds, each naming the key, the value, what is allowed and the
//! line of the file.

use crate::units::{format_quantity, parse_quantity, Dim};
use serde::de::{self, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;
use toml::Spanned;

/// A number in SI or a string with a unit, as written in the file.
#[derive(Clone, Debug, PartialEq)]
pub enum Quantity {
    /// A plain number, SI.
    Number(f64),
    /// A string with a unit.
    Text(String),
}

impl fmt::Display for Quantity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Quantity::Number(v) => write!(f, "{v}"),
            Quantity::Text(s) => write!(f, "\"{s}\""),
        }
    }
}

impl<'de> Deserialize<'de> for Quantity {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = Quantity;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number (SI) or a string with a unit such as \"30 GPa\"")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Quantity, E> {
                Ok(Quantity::Number(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Quantity, E> {
                Ok(Quantity::Number(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Quantity, E> {
                Ok(Quantity::Number(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Quantity, E> {
                Ok(Quantity::Text(v.to_string()))
            }
        }
        d.deserialize_any(V)
    }
}

impl Serialize for Quantity {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Quantity::Number(v) => s.serialize_f64(*v),
            Quantity::Text(t) => s.serialize_str(t),
        }
    }
}

type Q = Spanned<Quantity>;

/// `[material]`: an isotropic elastic material.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialSection {
    /// Name used in outputs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Density.
    pub density: Q,
    /// Young's modulus.
    pub youngs_modulus: Q,
    /// Poisson's ratio.
    pub poisson_ratio: Q,
    /// Coulomb friction coefficient of contacts.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction: Option<Q>,
    /// Element plasticity.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plasticity: Option<Spanned<PlasticitySection>>,
    /// Fracture of bonds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fracture: Option<Spanned<FractureSection>>,
    /// The three kinetic times.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kinetics: Option<Spanned<KineticsSection>>,
}

/// `[material.kinetics]`: relaxation, incubation and breaking times (each
/// 0 by default, the quasi-static model).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct KineticsSection {
    /// Relaxation time of local stresses t_rel (K1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub relaxation_time: Option<Q>,
    /// Incubation time of crack nucleation t_inc (K2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub incubation_time: Option<Q>,
    /// Time of bond breaking t_br (K3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub breaking_time: Option<Q>,
    /// A stress-dependent relaxation time t_rel(σ_int/Y), instead of
    /// `relaxation_time`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub relaxation_law: Option<Spanned<TimeLawSection>>,
    /// A stress-dependent incubation time t_inc(σ_eq/σ_c), instead of
    /// `incubation_time`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub incubation_law: Option<Spanned<TimeLawSection>>,
}

/// `[material.kinetics.incubation_law]`, `[material.kinetics.relaxation_law]`:
/// times at stress ratios (`ratio`, `time`), or the (strain rate, DIF)
/// table of one mode they are built from (`mode`, `strain_rate`, `dif`).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TimeLawSection {
    /// Stress ratios σ_eq/σ_c (incubation) or σ_int/Y (relaxation).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ratio: Option<Vec<f64>>,
    /// Times at those ratios.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<Vec<Q>>,
    /// Mode of the DIF table: "compression" or "tension".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mode: Option<Spanned<String>>,
    /// Strain rates of the DIF table.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strain_rate: Option<Vec<Q>>,
    /// DIFs at those rates: strength (incubation) or yield stress
    /// (relaxation) over its quasi-static value.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dif: Option<Vec<f64>>,
}

/// `[material.plasticity]`: Nikolaevsky's model (Mises–Schleicher yield).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PlasticitySection {
    /// Yield stress Y (with `alpha`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub yield_stress: Option<Q>,
    /// Internal friction coefficient α (with `yield_stress`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha: Option<Q>,
    /// Uniaxial compressive yield stress Y_c (with `tensile_yield`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compressive_yield: Option<Q>,
    /// Uniaxial tensile yield stress Y_t (with `compressive_yield`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tensile_yield: Option<Q>,
    /// Dilatancy coefficient Λ.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dilatancy: Option<Q>,
    /// Linear hardening modulus H (negative softens).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hardening: Option<Q>,
    /// Tabulated yield stress against plastic strain.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hardening_table: Option<Spanned<HardeningTable>>,
}

/// A tabulated hardening curve.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct HardeningTable {
    /// Plastic strains, starting at 0 and increasing.
    pub plastic_strain: Vec<f64>,
    /// Yield stresses at those strains.
    pub yield_stress: Vec<Quantity>,
}

/// `[material.fracture]`: Drucker–Prager strengths of the bonds.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FractureSection {
    /// Element-scale compressive strength σ_c.
    pub compressive_strength: Q,
    /// Element-scale tensile strength σ_t.
    pub tensile_strength: Q,
    /// Weibull modulus of the scatter of bond strengths (omit for none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weibull_modulus: Option<Q>,
    /// Seed of the scatter.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<Spanned<i64>>,
}

/// `[specimen]`: shape, size and packing.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SpecimenSection {
    /// "box", "cylinder" or "disc".
    pub shape: Spanned<String>,
    /// Box edge lengths [x, y, z].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size: Option<Spanned<Vec<Quantity>>>,
    /// Cylinder or disc diameter.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diameter: Option<Q>,
    /// Cylinder length.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length: Option<Q>,
    /// Disc thickness.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thickness: Option<Q>,
    /// Axis of a cylinder or disc: "x", "y" or "z".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis: Option<Spanned<String>>,
    /// Element size d.
    pub element_size: Q,
    /// "fcc", "simple-cubic" or "jittered-fcc".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub packing: Option<Spanned<String>>,
    /// Jitter of a jittered packing, as a fraction of d.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jitter: Option<Q>,
    /// Seed of the jitter.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<Spanned<i64>>,
    /// Periodic axes, e.g. ["y", "z"].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub periodic: Option<Spanned<Vec<String>>>,
}

/// `select = {...}` of a boundary.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SelectSection {
    /// Every element.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub all: Option<bool>,
    /// "min" or "max": the layer at that end of `axis`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub side: Option<Spanned<String>>,
    /// Axis of the layer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis: Option<Spanned<String>>,
    /// Thickness of the layer, from the outermost centres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<Q>,
    /// Lower corner of a region.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min: Option<Spanned<Vec<Quantity>>>,
    /// Upper corner of a region.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max: Option<Spanned<Vec<Quantity>>>,
}

/// Prescribed velocity components; a missing component is free.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct VectorSection {
    /// x component.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x: Option<Q>,
    /// y component.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub y: Option<Q>,
    /// z component.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub z: Option<Q>,
}

impl VectorSection {
    /// The three components, x, y, z.
    pub fn components(&self) -> [&Option<Q>; 3] {
        [&self.x, &self.y, &self.z]
    }
}

/// `[[boundary]]`: a named group, free or driven.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct BoundarySection {
    /// Name of the group.
    pub name: Spanned<String>,
    /// Which elements.
    pub select: Spanned<SelectSection>,
    /// Prescribed velocity (omit for a free group).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity: Option<Spanned<VectorSection>>,
    /// Ramp time of the velocity.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ramp: Option<Q>,
    /// Time after which the group moves freely.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub release: Option<Q>,
    /// Hold the rotations at zero (bonded platen).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fix_rotation: Option<bool>,
}

/// `[cell]`: homogeneous deformation of a periodic cell.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CellSection {
    /// Velocity gradient L (rows), in 1/s: v_a = Σ_b L_ab x_b.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity_gradient: Option<Spanned<Vec<Vec<Quantity>>>>,
    /// Ramp time of the gradient.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ramp: Option<Q>,
    /// Average normal stresses to hold along axes (their diagonal rates are
    /// then controlled, not prescribed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stress: Option<Spanned<VectorSection>>,
    /// Response time of the stress control.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control_time: Option<Q>,
}

/// `[run]`: length and integration.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RunSection {
    /// Simulated time.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration: Option<Q>,
    /// Stop when the magnitude of the axial strain of `[measure]` reaches this.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axial_strain: Option<Q>,
    /// κ in Δt = κ d / C_p.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_step_factor: Option<Q>,
    /// Viscous damping rate (0 for dynamic runs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping: Option<Q>,
}

/// `[output]`: what is written.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSection {
    /// Steps between rows of history.csv.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub history_every: Option<Spanned<i64>>,
    /// Number of VTU frames over the run (0 for none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frames: Option<Spanned<i64>>,
    /// Also write the pairs as lines.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pairs: Option<bool>,
    /// Write a checkpoint every this many steps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint_every: Option<Spanned<i64>>,
    /// Write a checkpoint every this many minutes of wall time.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint_minutes: Option<Q>,
}

/// `wave_speed = {...}` of `[measure]`.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct WaveSection {
    /// Two station positions as fractions of the length along the axis.
    pub stations: Spanned<Vec<Quantity>>,
    /// Arrival level as a fraction of the driven velocity.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub level: Option<Q>,
}

/// `[measure]`: what the run measures.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MeasureSection {
    /// Loading axis.
    pub axis: Spanned<String>,
    /// Group at the max end of the axis (platen).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub top: Option<Spanned<String>>,
    /// Group at the min end of the axis (platen).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bottom: Option<Spanned<String>>,
    /// Fit E and ν to the stress–strain curve.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub moduli: Option<bool>,
    /// Time a wave between two stations.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wave_speed: Option<Spanned<WaveSection>>,
}

/// `[test]`: a standard test protocol, which sets up the boundaries, the
/// measurements and the end of the run itself.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TestSection {
    /// "uniaxial-compression", "uniaxial-tension", "confined-compression",
    /// "brazilian", "shear" or "shpb".
    pub kind: Spanned<String>,
    /// Nominal strain rate (axial; diametral for the Brazilian test;
    /// engineering shear for shear).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strain_rate: Option<Q>,
    /// Loading axis.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis: Option<Spanned<String>>,
    /// "free-slip" or "bonded".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub platens: Option<Spanned<String>>,
    /// Thickness of the driven layers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub platen_depth: Option<Q>,
    /// Lateral pressure of a confined test (compression positive).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confining_pressure: Option<Q>,
    /// Ramp time of the loading.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ramp: Option<Q>,
    /// Stop once the stress has fallen by this fraction of the peak.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop_drop: Option<Q>,
    /// Stop at this magnitude of strain.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_strain: Option<Q>,
    /// Rates of `mca sweep` when `--rates` is not given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rates: Option<Spanned<Vec<Quantity>>>,
    /// Quasi-static reference rate of the DIF.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_rate: Option<Q>,
    /// Run rates too slow to simulate at a faster rate with scaled kinetic
    /// times.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_scaling: Option<bool>,
    /// Wave transits of the specimen the loading must span to count as
    /// quasi-static.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_transits: Option<Q>,
    /// Elements across the specimen's width (sets the element size).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resolution: Option<Q>,
    /// SHPB: the incident bar.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub incident_bar: Option<Spanned<BarSection>>,
    /// SHPB: the transmitted bar (default: as the incident bar).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transmitted_bar: Option<Spanned<BarSection>>,
    /// SHPB: the striker that makes the incident pulse.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub striker: Option<Spanned<StrikerSection>>,
    /// SHPB: a prescribed incident pulse instead of a striker.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pulse: Option<Spanned<PulseSection>>,
    /// SHPB: rise time given to the pulse by a pulse shaper.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pulse_shaper: Option<Q>,
    /// SHPB: striker velocities of `mca sweep` when `--velocities` is not
    /// given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocities: Option<Spanned<Vec<Quantity>>>,
    /// SHPB: simulated time after the incident front reaches the specimen.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration: Option<Q>,
    /// SHPB: quasi-static strength the DIF of a sweep is taken against
    /// (default: the peak at the lowest velocity).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_strength: Option<Q>,
}

/// `[test.incident_bar]`, `[test.transmitted_bar]`: an elastic bar of an
/// SHPB.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct BarSection {
    /// Young's modulus.
    pub youngs_modulus: Q,
    /// Density.
    pub density: Q,
    /// Diameter.
    pub diameter: Q,
    /// Length.
    pub length: Q,
    /// Distance of the strain gauge from the specimen end (default: half
    /// the length).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gauge: Option<Q>,
}

/// `[test.striker]`: the striker bar of an SHPB.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct StrikerSection {
    /// Impact velocity (or the sweep's `velocities`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity: Option<Q>,
    /// Length.
    pub length: Q,
    /// Young's modulus (default: the incident bar's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub youngs_modulus: Option<Q>,
    /// Density (default: the incident bar's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub density: Option<Q>,
    /// Diameter (default: the incident bar's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diameter: Option<Q>,
}

/// `[test.pulse]`: a prescribed incident pulse of an SHPB.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PulseSection {
    /// "trapezoid", "half-sine" or "table".
    pub shape: Spanned<String>,
    /// Compressive stress of the plateau or peak (trapezoid, half-sine).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub amplitude: Option<Q>,
    /// Duration (trapezoid, half-sine).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration: Option<Q>,
    /// Rise time (trapezoid).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rise: Option<Q>,
    /// Fall time (trapezoid; default: the rise time).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fall: Option<Q>,
    /// CSV file of time [s] and incident strain (table), relative to the
    /// scenario file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<Spanned<String>>,
    /// Times [s] of an inline table.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<Spanned<Vec<f64>>>,
    /// Incident strains of an inline table (tension positive).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strain: Option<Spanned<Vec<f64>>>,
}

/// A scenario file as written.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// 3 (default) or 2 (plane strain).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dimension: Option<Spanned<i64>>,
    /// Material.
    pub material: Spanned<MaterialSection>,
    /// Specimen.
    pub specimen: Spanned<SpecimenSection>,
    /// Boundaries.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub boundary: Vec<Spanned<BoundarySection>>,
    /// Periodic cell loading.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cell: Option<Spanned<CellSection>>,
    /// Run control.
    #[serde(default)]
    pub run: RunSection,
    /// Outputs.
    #[serde(default)]
    pub output: OutputSection,
    /// Measurements.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measure: Option<Spanned<MeasureSection>>,
    /// A standard test.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub test: Option<Spanned<TestSection>>,
}

/// One problem in a scenario file.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    /// Line (1-based) where the problem is, if known.
    pub line: Option<usize>,
    /// Dotted key path, e.g. `material.poisson_ratio`.
    pub key: String,
    /// The offending value as written, if the problem is with a value.
    pub value: Option<String>,
    /// What is wrong and what is allowed.
    pub message: String,
}

/// Every problem found in a scenario file.
#[derive(Clone, Debug, PartialEq)]
pub struct ScenarioError {
    /// File name for messages.
    pub file: String,
    /// The problems, in file order.
    pub problems: Vec<Problem>,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (k, p) in self.problems.iter().enumerate() {
            if k > 0 {
                writeln!(f)?;
            }
            match p.line {
                Some(l) => write!(f, "{}:{}", self.file, l)?,
                None => write!(f, "{}", self.file)?,
            }
            if !p.key.is_empty() {
                write!(f, ": {}", p.key)?;
            }
            if let Some(v) = &p.value {
                write!(f, " = {v}")?;
            }
            write!(f, ": {}", p.message)?;
        }
        Ok(())
    }
}

impl std::error::Error for ScenarioError {}

/// Line (1-based) of a byte offset.
pub fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// Parse the TOML of a scenario (syntax, types, unknown and missing keys).
pub fn parse(text: &str, file: &str) -> Result<ScenarioFile, ScenarioError> {
    parse_with(text, file)
}

/// Parse TOML into any schema, with the errors of [`parse`].
pub fn parse_with<T: serde::de::DeserializeOwned>(
    text: &str,
    file: &str,
) -> Result<T, ScenarioError> {
    let de = toml::Deserializer::new(text);
    serde_path_to_error::deserialize::<_, T>(de).map_err(|e| {
        // Spanned values add a private segment to the path: drop it.
        let path = e
            .path()
            .to_string()
            .split('.')
            .filter(|seg| !seg.starts_with("$__serde_spanned"))
            .collect::<Vec<_>>()
            .join(".");
        let inner = e.into_inner();
        let line = inner.span().map(|s| line_of(text, s.start));
        let mut message = inner
            .message()
            .trim()
            .lines()
            .map(str::trim)
            .collect::<Vec<_>>()
            .join("; ");
        if message.starts_with("missing field") {
            message = message.replacen("missing field", "missing key", 1);
        }
        if message.starts_with("unknown field") {
            message = message.replacen("unknown field", "unknown key", 1);
        }
        let key = if path == "." || path.is_empty() {
            String::new()
        } else {
            path
        };
        ScenarioError {
            file: file.to_string(),
            problems: vec![Problem {
                line,
                key,
                value: None,
                message,
            }],
        }
    })
}

/// Collects problems while a scenario is resolved.
pub struct Checker<'a> {
    text: &'a str,
    /// The problems so far.
    pub problems: Vec<Problem>,
}

impl<'a> Checker<'a> {
    /// A checker over the file text (for line numbers).
    pub fn new(text: &'a str) -> Self {
        Checker {
            text,
            problems: Vec::new(),
        }
    }

    /// Line of a span.
    pub fn line(&self, span: std::ops::Range<usize>) -> usize {
        line_of(self.text, span.start)
    }

    /// Record a problem at a span.
    pub fn problem(&mut self, span: std::ops::Range<usize>, key: &str, message: String) {
        let line = Some(self.line(span));
        self.problems.push(Problem {
            line,
            key: key.to_string(),
            value: None,
            message,
        });
    }

    /// Record a problem with a value at a span.
    pub fn bad_value(
        &mut self,
        span: std::ops::Range<usize>,
        key: &str,
        value: String,
        message: String,
    ) {
        let line = Some(self.line(span));
        self.problems.push(Problem {
            line,
            key: key.to_string(),
            value: Some(value),
            message,
        });
    }

    /// Parse a quantity, recording a problem on failure.
    pub fn quantity(&mut self, q: &Q, key: &str, dim: Dim) -> Option<f64> {
        let v = match q.get_ref() {
            Quantity::Number(v) => {
                if v.is_finite() {
                    Ok(*v)
                } else {
                    Err(format!("{v} is not a finite number"))
                }
            }
            Quantity::Text(t) => parse_quantity(t, dim).map_err(|e| {
                // The value is shown beside the key already.
                let m = e.to_string();
                m.strip_prefix(&format!("\"{t}\": "))
                    .map(str::to_string)
                    .unwrap_or(m)
            }),
        };
        match v {
            Ok(v) => Some(v),
            Err(m) => {
                self.bad_value(q.span(), key, q.get_ref().to_string(), m);
                None
            }
        }
    }

    /// Parse a quantity that must lie in a range; `what` says the range in
    /// words, e.g. "must be positive".
    pub fn bounded(
        &mut self,
        q: &Q,
        key: &str,
        dim: Dim,
        ok: impl Fn(f64) -> bool,
        what: &str,
    ) -> Option<f64> {
        let v = self.quantity(q, key, dim)?;
        if ok(v) {
            Some(v)
        } else {
            self.bad_value(q.span(), key, q.get_ref().to_string(), what.to_string());
            None
        }
    }

    /// An optional quantity with a default.
    pub fn optional(
        &mut self,
        q: &Option<Q>,
        key: &str,
        dim: Dim,
        default: f64,
        ok: impl Fn(f64) -> bool,
        what: &str,
    ) -> Option<f64> {
        match q {
            None => Some(default),
            Some(q) => self.bounded(q, key, dim, ok, what),
        }
    }

    /// One of a set of words.
    pub fn choice<'c>(
        &mut self,
        s: &Spanned<String>,
        key: &str,
        allowed: &[&'c str],
    ) -> Option<&'c str> {
        match allowed.iter().find(|a| **a == s.get_ref().as_str()) {
            Some(a) => Some(a),
            None => {
                self.bad_value(
                    s.span(),
                    key,
                    format!("\"{}\"", s.get_ref()),
                    format!(
                        "must be one of {}",
                        allowed
                            .iter()
                            .map(|a| format!("\"{a}\""))
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                );
                None
            }
        }
    }

    /// The density, Young's modulus and Poisson's ratio of a `[material]`
    /// section, each checked for its physical range.
    pub fn elastic(
        &mut self,
        density: &Q,
        young: &Q,
        nu: &Q,
    ) -> (Option<f64>, Option<f64>, Option<f64>) {
        let positive = |v: f64| v > 0.0;
        (
            self.bounded(
                density,
                "material.density",
                Dim::Density,
                positive,
                "must be positive",
            ),
            self.bounded(
                young,
                "material.youngs_modulus",
                Dim::Pressure,
                positive,
                "must be positive",
            ),
            self.bounded(
                nu,
                "material.poisson_ratio",
                Dim::Dimensionless,
                |v| v > -1.0 && v < 0.5,
                "must be greater than -1 and less than 0.5",
            ),
        )
    }

    /// Finish: an error if any problem was recorded.
    pub fn finish(mut self, file: &str) -> Result<(), ScenarioError> {
        if self.problems.is_empty() {
            Ok(())
        } else {
            self.problems.sort_by_key(|p| p.line.unwrap_or(usize::MAX));
            Err(ScenarioError {
                file: file.to_string(),
                problems: self.problems,
            })
        }
    }
}

/// Format an SI value for messages.
pub fn show(v: f64, dim: Dim) -> String {
    format_quantity(v, dim)
}
